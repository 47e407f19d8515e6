"""The measurement of each row by kind: contact ids, target points and pose rotations, as read
from cells or given as arrays, with their checks (positions in m, the measurement frame)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from urdfcal.data.columns import _CONTACT, _POSITION, _QUATERNION
from urdfcal.data.csv_text import _Column, _numbers
from urdfcal.data.units import _MAX_LENGTH, _check_array, _check_magnitude, _to_si
from urdfcal.errors import MeasurementError
from urdfcal.model.spatial import invert_transforms


def _contact_ids(
    path: str, kind: str, cells: list[str], lines: list[int]
) -> tuple[np.ndarray, tuple[str, ...]]:
    """(N,) int indices into the ids (in order of first appearance) of a contact column;
    errors for an empty id and for an id with too few rows."""
    ids = [cell.strip() for cell in cells]
    if "" in ids:
        k = ids.index("")
        raise MeasurementError(
            f"{path}: line {lines[k]}, column {kind!r} is empty; every row needs the id of "
            f"the {kind} its probe point touches"
        )
    unique, first, index, counts = np.unique(
        np.array(ids), return_index=True, return_inverse=True, return_counts=True
    )
    order = np.argsort(first)  # ids in order of first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    minimum = _CONTACT[kind]
    few = [k for k in order if counts[k] < minimum]
    if few:
        shown = ", ".join(f"{str(unique[k])!r} ({counts[k]})" for k in few)
        raise MeasurementError(
            f"{path}: {kind}(s) {shown} have fewer than {minimum} rows; each {kind} needs at "
            f"least {minimum} rows (its {'normal and offset' if kind == 'plane' else 'position'}"
            " are fitted)"
        )
    return rank[index.ravel()].astype(np.int64), tuple(str(unique[k]) for k in order)


def _check_targets(
    path: str,
    targets: dict[str, tuple[str, str, str]],
    points: np.ndarray,
    lines: list[int],
    warnings: list[str],
) -> None:
    """``points``: (N, K, 3), NaN for empty cells; each target all-or-nothing per row."""
    empty = np.isnan(points)
    unseen = empty.all(axis=-1)
    partial = empty.any(axis=-1) & ~unseen
    if partial.any():
        row, k = np.argwhere(partial)[0]
        columns = targets[list(targets)[k]]
        blank = [c for c, e in zip(columns, empty[row, k], strict=True) if e]
        filled = [c for c in columns if c not in blank]
        raise MeasurementError(
            f"{path}: line {lines[row]}: target {list(targets)[k]!r} has {', '.join(blank)} "
            f"empty but {', '.join(filled)} set; leave all three empty when the target "
            "was not seen"
        )
    blind = unseen.all(axis=1)
    if blind.any():
        raise MeasurementError(
            f"{path}: line {lines[int(np.argmax(blind))]}: no target seen (all target cells "
            "are empty); each row needs at least one target"
        )
    never = [target for target, u in zip(targets, unseen.all(axis=0), strict=True) if u]
    if never:
        warnings.append(f"{path}: target(s) {', '.join(never)} never seen")


def _rotations(
    path: str, quaternions: np.ndarray, lines: list[int], warnings: list[str]
) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) quaternions (x, y, z, w), checked near unit."""
    norms = np.linalg.norm(quaternions, axis=-1)
    deviation = np.abs(norms - 1.0)
    bad = ~(deviation < 0.1)
    if bad.any():
        k = int(np.argmax(bad))
        raise MeasurementError(
            f"{path}: line {lines[k]}: quaternion (qx, qy, qz, qw) has norm {norms[k]:.4g}; "
            "expected a unit quaternion"
        )
    off = deviation > 1e-3
    if off.any():
        warnings.append(
            f"{path}: normalised {np.count_nonzero(off)} quaternion(s) with norm off by up to "
            f"{np.max(deviation):.2g} (first at line {lines[int(np.argmax(off))]})"
        )
    return Rotation.from_quat(quaternions).as_matrix()


def _contact_array(
    name: str, kind: str, what: str, ids: ArrayLike, lines: np.ndarray
) -> tuple[np.ndarray, tuple[str, ...]]:
    """:func:`_contact_ids` of (N,) given ids (``what``: the argument's name, for messages)."""
    ids = np.asarray(ids).astype(str)
    if ids.shape != (len(lines),):
        raise MeasurementError(f"{name}: {what} must be ({len(lines)},), got {ids.shape}")
    return _contact_ids(name, kind, ids.tolist(), list(lines))


def _pose_array(name: str, poses: ArrayLike, rows: int, pose_of: str) -> np.ndarray:
    """(N, 4, 4) world_T_measured (m) of given poses, checked rigid; inverted when
    ``pose_of`` is ``"world-in-tip"`` (they hold measured_T_world)."""
    poses_ = np.array(poses, dtype=float)
    if poses_.shape != (rows, 4, 4):
        raise MeasurementError(f"{name}: poses must be ({rows}, 4, 4), got {poses_.shape}")
    _check_array(name, "poses", poses_, _MAX_LENGTH)
    rotations = poses_[:, :3, :3]
    error = np.abs(np.einsum("nji,njk->nik", rotations, rotations) - np.eye(3)).max()
    bottom = np.abs(poses_[:, 3] - [0.0, 0.0, 0.0, 1.0]).max()
    if error > 1e-6 or bottom > 0 or np.linalg.det(rotations).min() < 0:
        raise MeasurementError(f"{name}: poses must be rigid transforms (rotation, then 0 0 0 1)")
    if pose_of == "world-in-tip":
        poses_ = invert_transforms(poses_)
    return poses_


def _point_array(
    name: str, points: ArrayLike, target_ids: Sequence[str] | None, rows: int
) -> tuple[np.ndarray, tuple[str, ...]]:
    """(N, K, 3) positions (m, the measurement frame; NaN: not seen) of given (N, 3) tip or
    (N, K, 3) target points, and their ids (``("tip",)`` for tip points)."""
    points_ = np.array(points, dtype=float)
    tip = points_.shape == (rows, 3)
    points_ = points_[:, None] if tip else points_
    ids = ("tip",) if tip and target_ids is None else tuple(target_ids or ())
    if (
        points_.ndim != 3
        or points_.shape[0] != rows
        or points_.shape[2] != 3
        or len(ids) != points_.shape[1]
    ):
        raise MeasurementError(
            f"{name}: points must be ({rows}, 3), or ({rows}, K, 3) with K target_ids"
        )
    seen = np.isfinite(points_).all(axis=-1)
    if (tip and not seen.all()) or not seen.any(axis=1).all():
        raise MeasurementError(f"{name}: every row needs a finite point")
    _check_array(name, "points", points_[seen], _MAX_LENGTH)
    return points_, ids


def _target_points(
    path: str,
    targets: dict[str, tuple[str, str, str]],
    cells: dict[str, _Column | list[str]],
    lines: list[int],
    length_unit: str,
    warnings: list[str],
) -> np.ndarray:
    """(N, K, 3) positions (m, the measurement frame) of the ``targets``' x, y, z columns;
    NaN where a target was not seen (empty cells allowed unless plain tip x, y, z)."""
    allow_empty = targets != {"tip": _POSITION}
    points = np.stack(
        [
            np.stack(
                [_numbers(path, c, cells[c], lines, allow_empty=allow_empty) for c in columns],
                axis=-1,
            )
            for columns in targets.values()
        ],
        axis=1,
    )
    points = _to_si(points, length_unit)
    if allow_empty:
        _check_targets(path, targets, points, lines, warnings)
    if length_unit == "m":
        median = np.nanmedian(np.linalg.norm(points, axis=-1))
        if median > 20.0:
            raise MeasurementError(
                f"{path}: positions look like millimetres (median distance {median:.4g} m "
                "from the measurement frame origin): pass --length-unit mm"
            )
    for columns, values in zip(targets.values(), np.moveaxis(points, 1, 0), strict=True):
        for column, v in zip(columns, values.T, strict=True):
            _check_magnitude(path, column, v, lines, _MAX_LENGTH, "m")
    return points


def _tip_poses(
    path: str,
    cells: dict[str, _Column | list[str]],
    positions: np.ndarray,
    lines: list[int],
    warnings: list[str],
) -> np.ndarray:
    """(N, 4, 4) poses of the quaternion columns (x, y, z, w, checked near unit) and the
    (N, 3) ``positions`` (m), as the file's columns hold them."""
    quaternions = np.stack([_numbers(path, c, cells[c], lines) for c in _QUATERNION], axis=-1)
    poses = np.tile(np.eye(4), (len(lines), 1, 1))
    poses[:, :3, :3] = _rotations(path, quaternions, lines, warnings)
    poses[:, :3, 3] = positions
    return poses
