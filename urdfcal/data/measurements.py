"""Read and write the measurements CSV: joint readings and measured tip poses or points.

The format (the user contract):

- A header row, then one data row per measured robot posture. Lines starting with ``#`` are
  comments (anywhere, also before the header); blank lines are ignored. The file is UTF-8
  (a BOM is accepted), with LF or CRLF line endings. The delimiter is a comma; a semicolon
  or a tab is detected from the header and accepted with a warning; mixing them is an
  error. Surrounding whitespace in names and cells is stripped.
- One column per actuated joint of the chain, named exactly as in the URDF: radians for
  revolute and continuous joints, metres for prismatic joints. A value beyond the joint
  limits by more than max(10 % of the range, 0.05 rad or 5 mm) is an error; slightly
  beyond, a warning.
- The measurement, in the measurement frame, in one of three forms:

  * full pose: ``x, y, z`` (position of the tip link origin, m) and ``qx, qy, qz, qw``
    (unit quaternion of the tip link orientation, scalar last, either sign; a norm off by
    up to 1e-3 is normalised silently, up to 0.1 with a warning);
  * position only: ``x, y, z`` of the tip link origin;
  * targets on the tip link: ``x_<id>, y_<id>, z_<id>`` per target (``<id>`` any non-empty
    text without ``,`` or ``;``, e.g. ``1``). Three empty cells mean the target was not
    seen in that row; each row must see at least one target;
  * contact (no position columns): ``plane`` (the id of the plane the probe point touches
    in that row) or ``point`` (the id of the fixed point it sits on); a non-empty id per
    row; a plane needs at least 3 rows, a point 2.

- ``pose_of="world-in-tip"`` (an eye-in-hand camera): the full pose columns hold
  measured_T_world, the world (marker) frame seen from the measured (camera) frame, the
  inverse of the usual ``tip-in-world``; it is inverted when read (``poses`` always holds
  world_T_measured) and inverted back when written.
- Optional ``split`` column: ``train`` or ``test`` (case-insensitive); without it every row
  is ``train``.
- Any other column is ignored (with a warning).

``angle_unit="deg"`` reads revolute joint columns in degrees; ``length_unit="mm"`` reads
prismatic joint columns and all position columns in millimetres. :class:`Measurements`
always holds SI units (rad, m).
"""

from __future__ import annotations

import csv
import difflib
import io
import itertools
import math
import os
import re
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from urdfcal.errors import MeasurementError, OutputError, UrdfError
from urdfcal.inputs import MAX_CSV_BYTES, read_input, shown
from urdfcal.model.spatial import invert_transforms

__all__ = [
    "POSE_OF",
    "JointSpec",
    "Measurements",
    "read_configurations",
    "read_configurations_with_lines",
    "read_measurements",
    "write_measurements",
]

_POSITION = ("x", "y", "z")
_QUATERNION = ("qx", "qy", "qz", "qw")
_TARGET = re.compile(r"([xyz])_(.+)")
_SPLITS = ("train", "test")
#: Contact columns and the fewest rows an id needs (a plane has 3 parameters, a point 3).
_CONTACT = {"plane": 3, "point": 2}
#: What the pose columns hold: the measured frame in the world (tracker), or the world
#: (a marker) in the measured frame (an eye-in-hand camera).
POSE_OF = ("tip-in-world", "world-in-tip")
_REVOLUTE = ("revolute", "continuous")
_DELIMITERS = (",", ";", "\t")
_ANGLE_UNITS = ("rad", "deg")
_LENGTH_UNITS = ("m", "mm")
#: Readings beyond these (rad, m) are typos or overflows, whatever the joint limits.
_MAX_ANGLE = 1e6
_MAX_LENGTH = 1e4
#: Data lines split into cells at a time (the cells of a whole large file take GBs as text).
CHUNK_ROWS = 16384
#: Characters of the file's text split into lines at a time.
TEXT_PIECE = 1 << 22
#: ASCII characters that mark a piece of text as more than plain data lines (comments,
#: quotes, line breaks of str.splitlines other than "\n" and "\r\n").
_ODD = ("#", '"', "\x0b", "\x0c", "\x1c", "\x1d", "\x1e")


def check_column_names(joint_names: Sequence[str], urdf: str) -> None:
    """Raise :class:`UrdfError` if a joint has the name of a column the CSV contract
    reserves (``x``, ``qw``, ``split``, ``x_<id>``...): its column would be read as the
    measurement (or the split), and a written file would hold the two under one name."""
    reserved = {*_POSITION, *_QUATERNION, "split", *_CONTACT}
    for name in joint_names:
        if name in reserved or _TARGET.fullmatch(name):
            raise UrdfError(
                f"{urdf}: joint {name!r} has the name of a measurements CSV column (x, y, z, "
                "qx, qy, qz, qw, split, plane, point and x_<id>, y_<id>, z_<id> are reserved); "
                "rename the joint in the URDF"
            )


class JointSpec(Protocol):
    """What the reader needs of an actuated joint of the chain (read-only)."""

    @property
    def name(self) -> str: ...

    @property
    def type(self) -> str:  # "revolute" (includes continuous) or "prismatic"
        ...

    @property
    def lower(self) -> float | None:  # rad or m; None for continuous or no limit
        ...

    @property
    def upper(self) -> float | None: ...


@dataclass(frozen=True, eq=False)
class Measurements:
    """Measured rows in SI units.

    ``q``: (N, n) joint readings, rad (revolute) or m (prismatic), columns in
    ``joint_names`` order. Exactly one of ``poses`` ((N, 4, 4) measured
    ``world_T_tip``, m; world = the measurement frame) and ``points`` ((N, K, 3)
    positions of the K targets in the measurement frame, m; NaN where a target was
    not seen) is set, except for contact data: ``contact_kind`` ``"plane"`` or ``"point"``,
    ``contact`` (N,) int indexing ``contact_ids`` (the plane or fixed point each row's
    probe point touches), with ``poses`` and ``points`` None. ``split``: (N,) ``"train"``
    or ``"test"``; ``lines``: (N,) 1-based line numbers in ``path``. ``joint_types`` (as
    :attr:`JointSpec.type`, same order as ``joint_names``) is needed only to write revolute
    or prismatic columns in deg or mm. ``pose_of``: what the file's pose columns held
    (:data:`POSE_OF`); ``poses`` is world_T_measured either way.
    """

    joint_names: tuple[str, ...]
    q: np.ndarray
    poses: np.ndarray | None
    points: np.ndarray | None
    target_ids: tuple[str, ...]
    tip_point: bool
    split: np.ndarray
    lines: np.ndarray
    ignored_columns: tuple[str, ...]
    path: str
    joint_types: tuple[str, ...] = ()
    groups: np.ndarray | None = None  # (N,) str: the values of a --group-column, or None
    contact_kind: str | None = None  # "plane" | "point" for contact data
    contact: np.ndarray | None = None  # (N,) int: index into contact_ids
    contact_ids: tuple[str, ...] = ()
    pose_of: str = "tip-in-world"
    warnings: tuple[str, ...] = ()  # one-line warnings of reading (the CLI prints them)

    @property
    def kind(self) -> str:
        """``"pose"``, ``"position"`` (plain x, y, z of the tip), ``"targets"``, ``"plane"``
        or ``"point"``."""
        if self.contact_kind is not None:
            return self.contact_kind
        if self.poses is not None:
            return "pose"
        return "position" if self.tip_point else "targets"

    def select(self, mask: np.ndarray) -> Measurements:
        """The rows picked by ``mask`` ((N,) bool, or row indices)."""
        mask = np.asarray(mask)
        return replace(
            self,
            q=self.q[mask],
            poses=None if self.poses is None else self.poses[mask],
            points=None if self.points is None else self.points[mask],
            split=self.split[mask],
            lines=self.lines[mask],
            groups=None if self.groups is None else self.groups[mask],
            contact=None if self.contact is None else self.contact[mask],
        )

    @property
    def train(self) -> Measurements:
        """The rows whose split is ``"train"``."""
        return self.select(self.split == "train")

    @property
    def test(self) -> Measurements:
        """The rows whose split is ``"test"``."""
        return self.select(self.split == "test")

    @classmethod
    def of_rows(
        cls,
        joints: Sequence[JointSpec],
        q: np.ndarray,
        *,
        poses: np.ndarray | None = None,
        points: np.ndarray | None = None,
        target_ids: tuple[str, ...] = ("tip",),
        split: np.ndarray | None = None,
        path: str = "<memory>",
        contact: np.ndarray | None = None,
        contact_ids: tuple[str, ...] = (),
        contact_kind: str | None = None,
        pose_of: str = "tip-in-world",
    ) -> Measurements:
        """Rows made in memory (simulated), numbered from 1; all train unless ``split``.
        ``points`` with the default ``("tip",)`` are the tip origin (a plain x, y, z file);
        ``poses`` are world_T_measured also when ``pose_of`` is ``"world-in-tip"``.
        Contact rows: ``contact_kind`` ("plane" | "point"), ``contact`` (N,) int indices into
        ``contact_ids``, no poses or points."""
        if contact_kind is not None and contact_kind not in _CONTACT:
            raise ValueError(f"contact_kind must be 'plane' or 'point', not {contact_kind!r}")
        return cls(
            joint_names=tuple(j.name for j in joints),
            q=q,
            poses=poses,
            points=points,
            target_ids=target_ids,
            tip_point=target_ids == ("tip",),
            split=np.full(len(q), "train") if split is None else split,
            lines=np.arange(len(q)) + 1,
            ignored_columns=(),
            path=path,
            joint_types=tuple(j.type for j in joints),
            contact_kind=contact_kind,
            contact=None if contact is None else np.asarray(contact, dtype=np.int64),
            contact_ids=tuple(contact_ids),
            pose_of=pose_of,
        )

    @classmethod
    def from_arrays(
        cls,
        q: ArrayLike,
        *,
        joint_names: Sequence[str],
        poses: ArrayLike | None = None,
        points: ArrayLike | None = None,
        target_ids: Sequence[str] | None = None,
        planes: ArrayLike | None = None,
        contact_points: ArrayLike | None = None,
        split: ArrayLike | None = None,
        joint_types: Sequence[str] = (),
        pose_of: str = "tip-in-world",
        name: str = "<arrays>",
    ) -> Measurements:
        """Rows from arrays (or pandas DataFrames: ``q``'s columns picked by name), SI units.

        ``q`` (N, n): joint values, rad or m, columns in ``joint_names`` order; and exactly
        one of: ``poses`` (N, 4, 4) world_T_tip (m; measured_T_world with ``pose_of``
        ``"world-in-tip"``), ``points`` (N, 3) tip positions or (N, K, 3) positions of
        the K ``target_ids`` (NaN: not seen) in the world frame (m), ``planes`` (N,) the id
        of the plane each row's probe touches, ``contact_points`` (N,) the id of the fixed
        point it touches. ``split``: (N,) ``"train"`` / ``"test"`` (default all train).
        Raises :class:`MeasurementError` with one line.

        >>> q, xyz = np.zeros((2, 1)), np.ones((2, 3))
        >>> rows = Measurements.from_arrays(q, joint_names=["j"], points=xyz)
        >>> rows.kind
        'position'
        """
        names = tuple(joint_names)
        if hasattr(q, "columns"):  # a DataFrame: its joint columns by name
            missing = [n for n in names if n not in q.columns]
            if missing:
                raise MeasurementError(f"{name}: missing joint column(s) {', '.join(missing)}")
            q = q[list(names)]
        q = np.array(q, dtype=float, ndmin=2)
        if q.ndim != 2 or q.shape[1] != len(names) or not len(q):
            raise MeasurementError(
                f"{name}: q must be (N, {len(names)}) with N >= 1, got {q.shape}"
            )
        _check_array(name, "q", q, _MAX_ANGLE)
        given = [
            k
            for k, v in (
                ("poses", poses),
                ("points", points),
                ("planes", planes),
                ("contact_points", contact_points),
            )
            if v is not None
        ]
        if len(given) != 1:
            raise MeasurementError(
                f"{name}: give exactly one of poses, points, planes, contact_points (got "
                f"{', '.join(given) or 'none'})"
            )
        rows = len(q)
        split_ = np.full(rows, "train") if split is None else np.asarray(split, dtype=str)
        if split_.shape != (rows,) or not np.isin(split_, ("train", "test")).all():
            raise MeasurementError(f"{name}: split must be ({rows},) of 'train' or 'test'")
        if pose_of not in POSE_OF:
            raise MeasurementError(f"{name}: pose_of must be one of {', '.join(POSE_OF)}")
        common = dict(
            joint_names=names,
            q=q,
            split=split_,
            lines=np.arange(1, rows + 1),
            ignored_columns=(),
            path=name,
            joint_types=tuple(joint_types),
        )
        if planes is not None or contact_points is not None:
            kind = "plane" if planes is not None else "point"
            ids = np.asarray(planes if planes is not None else contact_points).astype(str)
            if ids.shape != (rows,):
                raise MeasurementError(f"{name}: {given[0]} must be ({rows},), got {ids.shape}")
            contact, contact_ids = _contact_ids(name, kind, ids.tolist(), list(common["lines"]))
            return cls(
                **common,
                poses=None,
                points=None,
                target_ids=(),
                tip_point=False,
                contact_kind=kind,
                contact=contact,
                contact_ids=contact_ids,
            )
        if poses is not None:
            poses_ = np.array(poses, dtype=float)
            if poses_.shape != (rows, 4, 4):
                raise MeasurementError(f"{name}: poses must be ({rows}, 4, 4), got {poses_.shape}")
            _check_array(name, "poses", poses_, _MAX_LENGTH)
            rotations = poses_[:, :3, :3]
            error = np.abs(np.einsum("nji,njk->nik", rotations, rotations) - np.eye(3)).max()
            bottom = np.abs(poses_[:, 3] - [0.0, 0.0, 0.0, 1.0]).max()
            if error > 1e-6 or bottom > 0 or np.linalg.det(rotations).min() < 0:
                raise MeasurementError(
                    f"{name}: poses must be rigid transforms (rotation, then 0 0 0 1)"
                )
            if pose_of == "world-in-tip":
                poses_ = invert_transforms(poses_)
            return cls(
                **common,
                poses=poses_,
                points=None,
                target_ids=("tip",),
                tip_point=False,
                pose_of=pose_of,
            )
        if pose_of == "world-in-tip":
            raise MeasurementError(f"{name}: pose_of world-in-tip needs poses")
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
        return cls(**common, poses=None, points=points_, target_ids=ids, tip_point=ids == ("tip",))

    def trained_targets(self) -> tuple[Measurements, tuple[str, ...]]:
        """These data without the targets that no train row sees (their offsets cannot be
        identified, so they can be neither fitted nor predicted), and the dropped ids. For
        contact data: without the rows of the planes (points) that fewer than 3 (2) train
        rows touch, the ids renumbered."""
        if self.contact_kind is not None:
            return self._trained_contacts()
        if self.points is None or self.tip_point:
            return self, ()
        train = self.points[self.split == "train"]
        keep = np.isfinite(train).all(axis=-1).any(axis=0)
        if keep.all():
            return self, ()
        dropped = tuple(t for t, k in zip(self.target_ids, keep, strict=True) if not k)
        kept = tuple(t for t, k in zip(self.target_ids, keep, strict=True) if k)
        return replace(self, points=self.points[:, keep], target_ids=kept), dropped

    def _trained_contacts(self) -> tuple[Measurements, tuple[str, ...]]:
        counts = np.bincount(self.contact[self.split == "train"], minlength=len(self.contact_ids))
        keep = counts >= _CONTACT[self.contact_kind]
        if keep.all():
            return self, ()
        dropped = tuple(c for c, k in zip(self.contact_ids, keep, strict=True) if not k)
        kept = tuple(c for c, k in zip(self.contact_ids, keep, strict=True) if k)
        data = self.select(keep[self.contact])
        renumber = np.cumsum(keep) - 1
        return replace(data, contact=renumber[data.contact], contact_ids=kept), dropped


def _check_array(name: str, what: str, values: np.ndarray, limit: float) -> None:
    """A MeasurementError unless every value is finite and within ``limit``."""
    if not np.all(np.isfinite(values)):
        raise MeasurementError(f"{name}: {what} holds a NaN or infinite value")
    if values.size and np.abs(values).max() > limit:
        raise MeasurementError(f"{name}: {what} holds a value over {limit:g} (not SI units?)")


def read_measurements(
    path: str | os.PathLike[str],
    joints: Sequence[JointSpec],
    *,
    angle_unit: str = "rad",
    length_unit: str = "m",
    group_column: str | None = None,
    pose_of: str = "tip-in-world",
) -> tuple[Measurements, list[str]]:
    """Read and validate a measurements CSV (format: see the module docstring).

    ``joints`` are the chain's actuated joints in chain order; ``group_column`` names a
    column whose values group the rows for per-group residuals; ``pose_of`` (one of
    :data:`POSE_OF`) says what the pose columns hold (world-in-tip poses are inverted).
    Returns the data in SI units and one-line warnings for the CLI to print. Raises
    :class:`MeasurementError` with a one-line message naming the file, line and column of
    the first problem.
    """
    path = os.fspath(path)
    text_columns = ("split", "image", *_CONTACT)  # image: of a corners CSV
    text_columns += () if group_column is None else (group_column,)
    if pose_of not in POSE_OF:
        raise ValueError(f"pose_of {pose_of!r} is not one of {', '.join(POSE_OF)}")
    table = _read_joint_table(
        path, joints, angle_unit, length_unit, measurements=True, text_columns=text_columns
    )
    header, cells, lines, q, split, warnings = table
    if "u" in header and "v" in header:  # board corners in pixels: urdfcal.data.corners
        from urdfcal.data.corners import corners_from_table

        return corners_from_table(path, table, joints, pose_of, group_column), warnings
    joint_names = tuple(joint.name for joint in joints)
    n_rows = len(lines)
    contact_kind = _contact_column(path, header, joint_names, group_column)
    if contact_kind is not None:
        targets = {}
        measured = {contact_kind}
    else:
        targets = _measurement_columns(path, header, joint_names)
        measured = {name for columns in targets.values() for name in columns}
        measured |= set(_QUATERNION) & set(header)  # all four or none (checked above)
    reserved = measured | {"split"} | ({group_column} if group_column else set())
    if group_column is not None and group_column not in header:
        raise MeasurementError(
            f"{path}: no column {group_column!r} for --group-column; the header has "
            f"{', '.join(header)}"
        )
    if group_column is not None and (group_column in joint_names or group_column in measured):
        raise MeasurementError(
            f"{path}: --group-column {group_column!r} is a joint or measurement column"
        )
    ignored = tuple(name for name in header if name not in joint_names and name not in reserved)
    if ignored:
        more = f" and {len(ignored) - 20} more" if len(ignored) > 20 else ""
        warnings.append(f"{path}: ignoring columns: {', '.join(ignored[:20])}{more}")
    groups = None if group_column is None else np.array([c.strip() for c in cells[group_column]])
    if contact_kind is not None:
        if pose_of == "world-in-tip":
            raise MeasurementError(
                f"{path}: --pose-of world-in-tip needs full poses (x, y, z, qx, qy, qz, qw: the "
                f"marker seen from the camera); these are {contact_kind} contact rows: leave "
                "the flag out"
            )
        contact, contact_ids = _contact_ids(path, contact_kind, cells[contact_kind], lines)
        measurements = Measurements(
            joint_names=joint_names,
            q=q,
            poses=None,
            points=None,
            target_ids=(),
            tip_point=False,
            split=split,
            lines=np.asarray(lines, dtype=np.int64),
            ignored_columns=ignored,
            path=path,
            joint_types=tuple(joint.type for joint in joints),
            groups=groups,
            contact_kind=contact_kind,
            contact=contact,
            contact_ids=contact_ids,
        )
        return measurements, warnings

    tip_point = targets == {"tip": _POSITION}
    allow_empty = not tip_point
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

    poses = None
    if "qw" in cells:
        quaternions = np.stack([_numbers(path, c, cells[c], lines) for c in _QUATERNION], axis=-1)
        poses = np.tile(np.eye(4), (n_rows, 1, 1))
        poses[:, :3, :3] = _rotations(path, quaternions, lines, warnings)
        poses[:, :3, 3] = points[:, 0]
        points = None
        if pose_of == "world-in-tip":  # measured_T_world -> world_T_measured
            poses = invert_transforms(poses)
    elif pose_of == "world-in-tip":
        raise MeasurementError(
            f"{path}: --pose-of world-in-tip needs full poses (x, y, z, qx, qy, qz, qw: the "
            "marker seen from the camera); these are "
            f"{'position' if tip_point else 'target'} columns: leave the flag out"
        )

    measurements = Measurements(
        joint_names=joint_names,
        q=q,
        poses=poses,
        points=points,
        target_ids=tuple(targets),
        tip_point=tip_point,
        split=split,
        lines=np.asarray(lines, dtype=np.int64),
        ignored_columns=ignored,
        path=path,
        joint_types=tuple(joint.type for joint in joints),
        groups=groups,
        pose_of=pose_of,
    )
    return measurements, warnings


def _contact_column(
    path: str, header: list[str], joint_names: tuple[str, ...], group_column: str | None
) -> str | None:
    """``"plane"`` or ``"point"`` when the header has that contact column, else None; an
    error when it has both, or one with position, quaternion or target columns."""
    found = [name for name in _CONTACT if name in header and name != group_column]
    if not found:
        return None
    if len(found) > 1:
        raise MeasurementError(
            f"{path}: the header has both 'plane' and 'point' columns; a file holds one kind "
            "of contact data: split it into a plane file and a point file"
        )
    measured = [
        name
        for name in header
        if name not in joint_names
        and (name in _POSITION or name in _QUATERNION or _TARGET.fullmatch(name))
    ]
    if measured:
        raise MeasurementError(
            f"{path}: the header mixes {found[0]!r} (contact data) with measured positions "
            f"({', '.join(measured)}); contact rows have joint columns and {found[0]!r} only"
        )
    return found[0]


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


def read_configurations(
    path: str | os.PathLike[str],
    joints: Sequence[JointSpec],
    *,
    angle_unit: str = "rad",
    length_unit: str = "m",
) -> np.ndarray:
    """Joint configurations (N, n), rad or m, from a CSV with one column per joint (as
    ``urdfcal plan`` writes); other columns are ignored, the same checks as for
    measurements apply to the joint columns."""
    path = os.fspath(path)
    return _read_joint_table(path, joints, angle_unit, length_unit, measurements=False)[3]


def read_configurations_with_lines(
    path: str | os.PathLike[str],
    joints: Sequence[JointSpec],
    *,
    angle_unit: str = "rad",
    length_unit: str = "m",
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`read_configurations` and the file line number (N,) of each row."""
    path = os.fspath(path)
    table = _read_joint_table(path, joints, angle_unit, length_unit, measurements=False)
    return table[3], np.asarray(table[2], dtype=np.int64)


def _read_joint_table(
    path, joints, angle_unit, length_unit, *, measurements: bool, text_columns=("split",)
):
    """(header, cells by column, line numbers, q (N, n) SI, split (N,), warnings) of a CSV."""
    _check_units(angle_unit, length_unit)
    warnings: list[str] = []
    # the lines are taken a chunk at a time: a list of all lines takes GBs for a large file
    numbered = _NumberedLines(_read_text(path))
    content = (
        (n, line) for n, line in numbered if line.strip() and not line.lstrip().startswith("#")
    )
    first = next(content, None)
    if first is None:
        raise MeasurementError(f"{path}: the file is empty; expected a header row and data rows")
    if re.fullmatch(r'\s*"?sep=[,;\t]"?[,;\t]*\s*', first[1], re.IGNORECASE):
        first = next(content, None)  # Excel's delimiter hint; the delimiter is detected below
        if first is None:
            raise MeasurementError(f"{path}: the file has no header row after its 'sep=' line")
    header_line, header_text = first
    before = numbered.before(header_line)  # every line before the header
    delimiter = _detect_delimiter(path, header_line, header_text, warnings)
    try:
        header = [name.strip() for name in next(csv.reader([header_text], delimiter=delimiter))]
    except csv.Error as error:  # e.g. a field over csv's limit of 131 072 characters
        raise MeasurementError(f"{path}: line {header_line}: {error}") from None
    joint_names = tuple(joint.name for joint in joints)
    _check_commented_header(path, header, joint_names, before, delimiter)
    _check_header(path, header_line, header)
    chunks = _data_chunks(numbered, delimiter)
    minimum = 2 if measurements else 1
    head = list(itertools.islice(chunks, 1))
    while sum(len(chunk[0]) for chunk in head) < minimum and (more := next(chunks, None)):
        head.append(more)
    if sum(len(chunk[0]) for chunk in head) < minimum:
        found = "no data rows" if not head else "only 1 data row"
        raise MeasurementError(
            f"{path}: {found} after the header; at least {minimum} "
            f"{'are' if minimum > 1 else 'is'} needed"
        )
    _check_joint_columns(path, header, joint_names)
    cells, lines = _parse_columns(
        path, itertools.chain(head, chunks), delimiter, header, set(text_columns)
    )
    q = np.empty((len(lines), len(joints)))
    for k, joint in enumerate(joints):
        revolute = joint.type in _REVOLUTE
        unit = angle_unit if revolute else length_unit
        values = _numbers(path, joint.name, cells[joint.name], lines)
        q[:, k] = _to_si(values, unit)
        _check_limits(path, joint, q[:, k], lines, unit, revolute, warnings)
        bound = (_MAX_ANGLE, "rad") if revolute else (_MAX_LENGTH, "m")
        _check_magnitude(path, joint.name, q[:, k], lines, *bound)
    if "split" in cells:
        split = cells["split"]  # as written, as nearly always: no cell to strip or lower
        split = np.array(
            split if set(split) <= set(_SPLITS) else [c.strip().lower() for c in split]
        )
        bad = ~np.isin(split, _SPLITS)
        if bad.any():
            k = int(np.argmax(bad))
            raise MeasurementError(
                f"{path}: line {lines[k]}, column 'split': {cells['split'][k].strip()!r} "
                "is not 'train' or 'test'"
            )
    else:
        split = np.full(len(lines), "train")
    return header, cells, lines, q, split, warnings


def write_measurements(
    path: str | os.PathLike[str],
    m: Measurements,
    *,
    comments: Sequence[str] = (),
    angle_unit: str = "rad",
    length_unit: str = "m",
    extra_columns: Mapping[str, np.ndarray] | None = None,
) -> str:
    """Return the CSV text of ``m`` (the caller writes it to ``path``).

    Floats are written with ``repr`` precision, so reading the text back gives the same
    numbers (in deg or mm: whenever the value has an exact decimal in that unit, as when
    it was read from such a file; otherwise within 1 ulp; rotations within a few ulp).
    ``comments`` become ``#`` lines before the header; ``extra_columns`` ((N,) arrays)
    follow the split column. ``path`` only names the file in messages. The poses of
    ``m.pose_of == "world-in-tip"`` data are written as measured_T_world.
    """
    path = os.fspath(path)
    _check_units(angle_unit, length_unit)
    types = m.joint_types
    if len(types) != len(m.joint_names):
        if (angle_unit, length_unit) != ("rad", "m"):
            raise ValueError("writing joints in deg or mm needs m.joint_types")
        types = ("revolute",) * len(m.joint_names)  # in rad and m the type does not matter
    columns: dict[str, list[object]] = {}
    for k, (name, kind) in enumerate(zip(m.joint_names, types, strict=True)):
        unit = angle_unit if kind in _REVOLUTE else length_unit
        columns[name] = _cells(_from_si(m.q[:, k], unit))
    if m.contact_kind is not None:
        ids = np.asarray(m.contact_ids, dtype=object)
        positions, names = np.zeros((len(m.q), 0)), ()
        columns[m.contact_kind] = [str(c) for c in ids[m.contact]]
    elif m.poses is not None:
        poses = invert_transforms(m.poses) if m.pose_of == "world-in-tip" else m.poses
        positions = poses[:, :3, 3]
        quaternions = Rotation.from_matrix(poses[:, :3, :3]).as_quat(canonical=True)
        names = _POSITION
    else:
        positions = m.points.reshape(len(m.q), -1)
        names = _POSITION if m.tip_point else tuple(f"{a}_{i}" for i in m.target_ids for a in "xyz")
    for j, name in enumerate(names):
        columns[name] = _cells(_from_si(positions[:, j], length_unit))
    if m.poses is not None:
        for j, name in enumerate(_QUATERNION):
            columns[name] = _cells(quaternions[:, j])
    columns["split"] = [str(s) for s in m.split]
    for name, values in (extra_columns or {}).items():
        if name in columns:
            raise OutputError(f"{path}: extra column {name!r} clashes with a measurement column")
        values = np.asarray(values)
        if values.shape != (len(m.q),):
            raise ValueError(
                f"extra column {name!r} has shape {values.shape}, expected ({len(m.q)},)"
            )
        columns[name] = _cells(values)

    out = io.StringIO()
    for comment in comments:
        out.writelines(f"# {line}\n" for line in comment.splitlines() or [""])
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(zip(*columns.values(), strict=True))
    return out.getvalue()


def _check_units(angle_unit: str, length_unit: str) -> None:
    if angle_unit not in _ANGLE_UNITS:
        raise MeasurementError(
            f"angle unit {angle_unit!r} is not one of: {', '.join(_ANGLE_UNITS)}"
        )
    if length_unit not in _LENGTH_UNITS:
        raise MeasurementError(
            f"length unit {length_unit!r} is not one of: {', '.join(_LENGTH_UNITS)}"
        )


def _to_si(values: np.ndarray, unit: str) -> np.ndarray:
    """Values in ``unit`` ("rad", "deg", "m", "mm") converted to rad or m."""
    if unit == "deg":
        return np.radians(values)
    if unit == "mm":
        return values / 1000.0
    return values


def _from_si(values: np.ndarray, unit: str) -> np.ndarray:
    """rad or m converted to ``unit``, choosing among neighbouring floats one that reads back
    exactly through :func:`_to_si` when there is one."""
    if unit in ("rad", "m"):
        return values
    best = np.degrees(values) if unit == "deg" else values * 1000.0
    exact = _to_si(best, unit) == values
    for step in (np.inf, -np.inf):
        candidate = np.nextafter(best, step)
        hit = ~exact & (_to_si(candidate, unit) == values)
        best = np.where(hit, candidate, best)
        exact |= hit
    return best


def _cells(values: np.ndarray) -> list[object]:
    """(N,) values as CSV cells: Python floats (the csv writer uses ``repr``; NaN becomes an
    empty cell), anything else as ``str``."""
    if values.dtype.kind != "f":
        return [str(v) for v in values.tolist()]
    cells: list[object] = values.tolist()
    for k in np.flatnonzero(np.isnan(values)):
        cells[k] = None
    return cells


def _read_text(path: str) -> str:
    """The file's text (UTF-8, BOM removed); a regular file of at most MAX_CSV_BYTES."""
    try:
        raw = read_input(path, limit=MAX_CSV_BYTES, what="a CSV file", error=MeasurementError)
    except FileNotFoundError:
        raise MeasurementError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise MeasurementError(f"{path}: is a directory, expected a CSV file") from None
    except OSError as error:
        raise MeasurementError(f"{path}: cannot read the file ({error.strerror})") from None
    if raw.startswith(b"PK\x03\x04"):
        raise MeasurementError(
            f"{path}: is a zip archive (an Excel .xlsx workbook?); save the sheet as CSV (UTF-8)"
        )
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise MeasurementError(f"{path}: the file is UTF-16 text; save it as UTF-8 CSV")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = raw[: error.start].count(b"\n") + 1
        raise MeasurementError(
            f"{path}: line {line}: not UTF-8 text (byte 0x{raw[error.start]:02x}); "
            "save the file as UTF-8 CSV"
        ) from None
    if "\0" in text:
        line = text[: text.index("\0")].count("\n") + 1
        raise MeasurementError(f"{path}: line {line}: NUL byte, this is not a text file")
    return text


def _detect_delimiter(path: str, line: int, header: str, warnings: list[str]) -> str:
    found = [d for d in (",", ";") if d in header]
    if len(found) > 1:
        raise MeasurementError(
            f"{path}: line {line}: the header mixes ',' and ';' delimiters; use one throughout"
        )
    delimiter = found[0] if found else "\t" if "\t" in header else ","
    if delimiter != ",":
        warnings.append(f"{path}: delimiter {delimiter!r} detected")
    return delimiter


def _check_header(path: str, line: int, header: list[str]) -> None:
    if len(header) == 1:
        raise MeasurementError(
            f"{path}: line {line}: the header has a single column {header[0]!r}; "
            "separate the column names with ','"
        )
    if "" in header:
        trailing = all(not name for name in header[header.index("") :])
        hint = "; remove the trailing delimiters (empty columns)" if trailing else ""
        raise MeasurementError(
            f"{path}: line {line}: header column {header.index('') + 1} has no name{hint}"
        )
    counts = Counter(header)  # in header order: linear, also for 100 000 columns
    duplicates = [name for name, count in counts.items() if count > 1]
    if duplicates:
        names = ", ".join(repr(name) for name in duplicates)
        raise MeasurementError(
            f"{path}: line {line}: duplicate column(s) {names} in the header; rename or remove "
            "the extra one"
        )


def _check_commented_header(
    path: str, header: list[str], joint_names: tuple[str, ...], before: list[str], delimiter: str
) -> None:
    """Error if the header has no joint column but a comment in ``before`` (the lines before
    the header) names them all, as ``numpy.savetxt(header=...)`` writes it."""
    if set(header) & set(joint_names):
        return
    for number, line in enumerate(before, 1):
        names = {cell.strip() for cell in line.lstrip().lstrip("#").split(delimiter)}
        if names.issuperset(joint_names):
            raise MeasurementError(
                f"{path}: line {number}: the header row is commented out: remove the '#'"
            )


def _check_joint_columns(path: str, header: list[str], joint_names: tuple[str, ...]) -> None:
    """Error listing the joints without a column, with close names present in the header."""
    missing = [name for name in joint_names if name not in header]
    if not missing:
        return
    others = [name for name in header if name not in joint_names]
    described = []
    for name in missing:
        same = [other for other in others if other.lower() == name.lower()]  # J1 for j1
        close = same + [c for c in difflib.get_close_matches(name, others, n=3) if c not in same]
        hint = f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
        described.append(name + hint)
    raise MeasurementError(
        f"{path}: missing joint column(s) {', '.join(described)}; "
        "name one column per actuated joint as in the URDF"
    )


def _measurement_columns(
    path: str, header: list[str], joint_names: tuple[str, ...]
) -> dict[str, tuple[str, str, str]]:
    """Target id -> its (x, y, z) column names; ``{"tip": ("x", "y", "z")}`` for plain x, y, z
    (with or without a quaternion)."""
    free = [name for name in header if name not in joint_names]
    plain = [name for name in _POSITION if name in free]
    quaternion = [name for name in _QUATERNION if name in free]
    axes: dict[str, dict[str, str]] = {}
    for name in free:
        match = _TARGET.fullmatch(name)
        if match and name not in _POSITION:
            axes.setdefault(match[2], {})[match[1]] = name
    if axes and (plain or quaternion):
        raise MeasurementError(
            f"{path}: the header mixes {', '.join(plain + quaternion)} with target columns "
            "x_<id>, y_<id>, z_<id>; use plain x, y, z (optionally with qx, qy, qz, qw) "
            "or targets, not both"
        )
    if axes:
        for target, found in axes.items():
            lacking = [f"{a}_{target}" for a in "xyz" if a not in found]
            if lacking:
                raise MeasurementError(
                    f"{path}: target {target!r} has no column(s) {', '.join(lacking)}; "
                    "each target needs x_<id>, y_<id>, z_<id>"
                )
        return {target: (f["x"], f["y"], f["z"]) for target, f in axes.items()}
    if quaternion and len(plain) < 3:
        raise MeasurementError(
            f"{path}: quaternion columns need the position columns x, y, z, "
            f"but the header has {', '.join(plain) or 'none of them'}"
        )
    if 0 < len(quaternion) < 4:
        lacking = [name for name in _QUATERNION if name not in quaternion]
        raise MeasurementError(
            f"{path}: partial quaternion: no column(s) {', '.join(lacking)}; "
            "a pose needs qx, qy, qz, qw (scalar last)"
        )
    if 0 < len(plain) < 3:
        lacking = [name for name in _POSITION if name not in plain]
        raise MeasurementError(
            f"{path}: partial position: no column(s) {', '.join(lacking)}; a position needs x, y, z"
        )
    if not plain:
        raise MeasurementError(
            f"{path}: no measurement columns; expected x, y, z (position), "
            "x, y, z, qx, qy, qz, qw (pose), x_<id>, y_<id>, z_<id> per target, or a plane "
            "or point column (contact)"
        )
    return {"tip": _POSITION}


def _parse_rows(
    path: str, numbers: list[int], texts: list[str], delimiter: str, width: int, plain: bool
) -> list[list[str]]:
    """Split the data lines (their line numbers and texts) into cells, one row per line;
    ``plain`` lines (no quote: see :meth:`_NumberedLines._plain`) at the delimiter only."""
    if plain:
        rows = [text.split(delimiter) for text in texts]
        return _checked_widths(path, numbers, texts, rows, delimiter, width)
    reader = csv.reader(texts, delimiter=delimiter, strict=True)
    try:
        rows = list(reader)
    except csv.Error as error:
        rows, problem = [], f"line {numbers[min(reader.line_num, len(texts)) - 1]}: {error}"
    else:
        problem = "a quoted cell spans several lines"
    if len(rows) != len(texts):
        line = next((n for n, text in zip(numbers, texts) if text.count('"') % 2), None)
        raise MeasurementError(
            f"{path}: line {line}: unclosed quote '\"'" if line else f"{path}: {problem}"
        )
    return _checked_widths(path, numbers, texts, rows, delimiter, width)


def _checked_widths(
    path: str,
    numbers: list[int],
    texts: list[str],
    rows: list[list[str]],
    delimiter: str,
    width: int,
) -> list[list[str]]:
    """``rows`` (the cells of the lines ``texts``), or an error naming the first line
    without ``width`` cells."""
    widths = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    if np.any(widths != width):
        k = int(np.argmax(widths != width))
        line, text = numbers[k], texts[k]
        others = [d for d in _DELIMITERS if d != delimiter and len(text.split(d)) == width]
        if others:
            raise MeasurementError(
                f"{path}: line {line}: mixed delimiters: this line uses {others[0]!r}, "
                f"the header {delimiter!r}"
            )
        raise MeasurementError(
            f"{path}: line {line} has {widths[k]} cells but the header has {width} columns"
        )
    return rows


class _Column:
    """One column's cells as floats, read chunk by chunk (so that a large file never holds
    all its cells as text): NaN where a cell is not a finite number, and of those cells the
    row indices of the empty ones and the first other one with its text."""

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []
        self.rows = 0
        self.empty: list[int] = []
        self.invalid: tuple[int, str] | None = None

    def extend(self, cells: list[str]) -> None:
        try:
            values = np.fromiter(map(float, cells), dtype=float, count=len(cells))
        except ValueError:  # an empty or non-numeric cell: convert one by one
            values = np.array([_float_or_nan(c) for c in cells])
        for k in np.flatnonzero(~np.isfinite(values)):
            if not cells[k].strip():
                self.empty.append(self.rows + int(k))
            elif self.invalid is None:
                self.invalid = (self.rows + int(k), cells[k])
        self._parts.append(values)
        self.rows += len(cells)

    def values(self) -> np.ndarray:
        return np.concatenate(self._parts) if self._parts else np.empty(0)


def _float_or_nan(cell: str) -> float:
    try:
        return float(cell)
    except ValueError:
        return math.nan


def _parse_columns(
    path: str,
    chunks: Iterable[tuple[np.ndarray, list[str], bool]],
    delimiter: str,
    header: list[str],
    text: set[str],
) -> tuple[dict[str, _Column | list[str]], np.ndarray]:
    """The data lines (line numbers, texts, whether plain), in chunks, split into columns: the
    ``text`` columns (``split``, a group column) as their cells, every other one as a
    :class:`_Column`; and the line numbers (N,). A text cell is kept as the first equal one
    (text columns hold few values): no cell of a chunk outlives it but those, so that the
    memory of the others goes back to the system."""
    columns: dict[str, _Column | list[str]] = {
        name: [] if name in text else _Column() for name in header
    }
    seen: dict[str, str] = {}
    lines: list[np.ndarray] = []
    for numbers, texts, plain in chunks:
        rows = _parse_rows(path, numbers, texts, delimiter, len(header), plain)
        for name, cells in zip(header, zip(*rows, strict=True), strict=True):
            if name in text:
                cells = [seen.setdefault(cell, cell) for cell in cells]
            columns[name].extend(cells)
        lines.append(numbers)
    return columns, np.concatenate(lines) if lines else np.empty(0, dtype=np.int64)


def _data_chunks(
    numbered: _NumberedLines, delimiter: str
) -> Iterator[tuple[np.ndarray, list[str], bool]]:
    """(line numbers, texts, whether plain) of the data lines not yet taken from
    ``numbered``, at most CHUNK_ROWS at a time: blank lines (also of delimiters only) and
    comments left out."""
    blank = delimiter + " \t"
    for first, piece, plain in numbered.pieces(delimiter):
        keep = (
            range(len(piece))
            if plain
            else [
                k
                for k, line in enumerate(piece)
                if line.strip(blank) and line.strip() and not line.lstrip().startswith("#")
            ]
        )
        for i in range(0, len(keep), CHUNK_ROWS):
            part = keep[i : i + CHUNK_ROWS]
            if plain:
                numbers = np.arange(first + part.start, first + part.stop, dtype=np.int64)
                yield numbers, piece[part.start : part.stop], True
            else:
                numbers = first + np.array(part, dtype=np.int64)
                yield numbers, [piece[k] for k in part], False


class _NumberedLines:
    """(1-based number, line) of ``text.splitlines()``, split piece by piece (pieces end at
    a newline, where splitlines always ends a line), remembering the first lines."""

    def __init__(self, text: str) -> None:
        self._text = text
        self._start = 0
        self._number = 0
        self._first: list[str] | None = []
        self._text_piece = ""
        self._piece: list[str] = []  # the lines of the current piece
        self._next = 0  # the first of them not yet taken

    def _load(self) -> bool:
        """Split the next piece into lines; False at the end of the text."""
        text = self._text
        if self._start >= len(text):
            return False
        cut = text.find("\n", self._start + TEXT_PIECE)
        stop = len(text) if cut < 0 else cut + 1
        self._text_piece = text[self._start : stop]
        self._piece, self._next = self._text_piece.splitlines(), 0
        self._start = stop
        return True

    def _plain(self, delimiter: str) -> bool:
        """Whether the current piece is ASCII with no comment, no blank line (nor one of
        delimiters, spaces and tabs only), no quote, and no line break but "\n" or
        "\r\n": then its lines are all data lines, to be split at the delimiter only."""
        text, lines = self._text_piece, self._piece
        if not text.isascii() or any(c in text for c in _ODD):
            return False
        if text.count("\r") != text.count("\r\n"):
            return False
        between = re.compile(rf"\n[ \t{re.escape(delimiter)}]*\r?\n")  # ASCII: no other space
        ends = (lines[0], lines[-1])
        blank = delimiter + " \t"
        return between.search(text) is None and all(line.strip(blank) for line in ends)

    def __iter__(self) -> Iterator[tuple[int, str]]:
        while self._next < len(self._piece) or self._load():
            line = self._piece[self._next]
            self._next += 1
            self._number += 1
            if self._first is not None:
                self._first.append(line)
            yield self._number, line

    def pieces(self, delimiter: str) -> Iterator[tuple[int, list[str], bool]]:
        """(number of the first, lines, whether all are data lines: see :meth:`_plain`) of
        the lines not yet taken, a piece at a time (not remembered)."""
        while self._next < len(self._piece) or self._load():
            lines, first = self._piece[self._next :], self._number + 1
            plain = self._plain(delimiter)
            self._next = len(self._piece)
            self._number += len(lines)
            yield first, lines, plain

    def before(self, number: int) -> list[str]:
        """The lines before line ``number`` (read so far); stops remembering lines."""
        first, self._first = self._first, None
        return first[: number - 1]


def _numbers(
    path: str, column: str, cells: _Column, lines: list[int], *, allow_empty: bool = False
) -> np.ndarray:
    """(N,) finite floats of one column; NaN for empty cells when ``allow_empty``. The error
    names the first cell in row order that is not a finite number (nor allowed empty)."""
    first_empty = cells.empty[0] if cells.empty and not allow_empty else None
    if first_empty is not None and (cells.invalid is None or first_empty < cells.invalid[0]):
        _number(path, column, "", lines[first_empty], allow_empty)  # raises: empty
    if cells.invalid is not None:
        k, text = cells.invalid
        _number(path, column, text, lines[k], allow_empty)  # raises: not a finite number
    return cells.values()


def _number(path: str, column: str, cell: str, line: int, allow_empty: bool) -> float:
    """One cell as a finite float (NaN if empty and ``allow_empty``)."""
    where = f"{path}: line {line}, column {column!r}"
    cell = cell.strip()
    if not cell:
        if allow_empty:
            return math.nan
        raise MeasurementError(f"{where} is empty")
    try:
        value = float(cell)
    except ValueError:
        hint = " (use '.' as the decimal separator)" if "," in cell else ""
        raise MeasurementError(f"{where}: {shown(cell)} is not a number{hint}") from None
    if not math.isfinite(value):
        raise MeasurementError(f"{where}: {shown(cell)} is not a finite number")
    return value


def _check_magnitude(
    path: str, column: str, values: np.ndarray, lines: list[int], bound: float, unit: str
) -> None:
    """Error if a value (rad or m; NaN for an empty cell) exceeds ``bound`` in magnitude."""
    far = np.abs(values) > bound
    if far.any():
        k = int(np.argmax(far))
        raise MeasurementError(
            f"{path}: line {lines[k]}, column {column!r}: {values[k]:.6g} {unit} is implausibly "
            f"large (more than {bound:g} {unit}); check the value and its unit"
        )


def _check_limits(
    path: str,
    joint: JointSpec,
    values: np.ndarray,
    lines: list[int],
    unit: str,
    revolute: bool,
    warnings: list[str],
) -> None:
    """Error if ``values`` (rad or m) leave the joint limits by far, warn if slightly."""
    lower = -np.inf if joint.lower is None else joint.lower
    upper = np.inf if joint.upper is None else joint.upper
    if np.isinf(lower) and np.isinf(upper):
        return
    span = upper - lower if np.isfinite(upper - lower) else 0.0
    margin = max(0.1 * span, 0.05 if revolute else 0.005)
    excess = np.maximum(lower - values, values - upper)
    shown = _from_si(np.array([lower, upper]), unit)
    limits = f"[{shown[0]:.6g}, {shown[1]:.6g}] {unit}"
    far = excess > margin
    if far.any():
        k = int(np.argmax(far))
        largest = np.max(np.abs(values))
        bound = max(abs(b) for b in (lower, upper) if np.isfinite(b))
        hint = ""
        if revolute and unit == "rad" and 2 * np.pi < largest <= 400:
            hint = "; looks like degrees: pass --angle-unit deg"
        elif not revolute and unit == "m" and largest > 20 * bound:
            hint = "; looks like millimetres: pass --length-unit mm"
        value = _from_si(values[k : k + 1], unit)[0]
        if lower == upper:
            raise MeasurementError(
                f"{path}: line {lines[k]}: joint {joint.name!r} has no range (its <limit> has "
                f"lower = upper = {shown[0]:.6g} {unit}) and cannot be calibrated, but reads "
                f"{value:.6g} {unit}: fix the joint's limits"
            )
        raise MeasurementError(
            f"{path}: line {lines[k]}, joint {joint.name!r}: {value:.6g} {unit} is outside "
            f"the joint limits {limits} ({np.count_nonzero(far)} row(s) outside){hint}"
        )
    outside = excess > 0
    if outside.any():
        by = _from_si(np.array([np.max(excess)]), unit)[0]
        warnings.append(
            f"{path}: joint {joint.name!r} is slightly outside its limits {limits} on "
            f"{np.count_nonzero(outside)} row(s) (by up to {by:.3g} {unit}, first at line "
            f"{lines[int(np.argmax(outside))]}); accepted"
        )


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
