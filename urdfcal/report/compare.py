"""The library behind ``urdfcal check`` (a URDF against measurements) and ``urdfcal diff``
(two URDFs against each other); the fit report ``check`` reads is in
:mod:`urdfcal.report.base_report`.

Transforms are named ``a_T_b`` (they map b coordinates to a coordinates); ``world`` is the
measurement frame, ``base`` the chain's base link. Lengths in metres and angles in radians,
except where a name says ``_mm`` or ``_deg``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from urdfcal.data.units import MAX_READING_LENGTH
from urdfcal.errors import ReportError, UrdfError
from urdfcal.inputs import MAX_JSON_BYTES, check_digits, read_input
from urdfcal.report.residuals import camera_error_of, camera_summary, summary
from urdfcal.robot.chain import Chain

__all__ = [
    "JointDifference",
    "JointOrigin",
    "ReportError",
    "RowResiduals",
    "angle_between",
    "check_same_joints",
    "chain_joint_origins",
    "origin_differences",
    "read_json",
    "rigid_matrix",
    "residual_summaries",
    "rotation_angles",
    "row_residuals",
    "tip_difference",
]

#: Largest deviation of a report's world_T_base from a rigid transform.
RIGID_TOLERANCE = 1e-6
#: Origins or axes that differ by more than this (any element, m or unit-vector component)
#: count as changed.
ORIGIN_TOLERANCE = 1e-12


# --- rotations ---------------------------------------------------------------------------


def rotation_angles(a_R: np.ndarray, b_R: np.ndarray) -> np.ndarray:
    """Angles (...,) in rad of the rotations a_Rᵀ b_R between rotation matrices (..., 3, 3).

    From the chord ‖a_R − b_R‖_F = 2√2 sin(θ/2): exactly 0 for equal matrices and accurate
    for small angles.
    """
    chord = np.linalg.norm(np.asarray(a_R) - np.asarray(b_R), axis=(-2, -1))
    return 2.0 * np.arcsin(np.clip(chord / (2.0 * np.sqrt(2.0)), 0.0, 1.0))


# --- reading JSON ------------------------------------------------------------------------


def read_json(name: str):
    """The parsed JSON of the file ``name`` (a regular file of at most MAX_JSON_BYTES);
    :class:`ReportError` (one line) when it is missing, a folder, a device or FIFO, too
    large, unreadable, not JSON, nested too deeply or holds an integer too long to read."""
    try:
        text = read_input(name, limit=MAX_JSON_BYTES, what="a JSON file", error=ReportError).decode(
            "utf-8"
        )
    except FileNotFoundError:
        raise ReportError(f"{name}: no such file (give the JSON report of `urdfcal fit`)") from None
    except IsADirectoryError:
        raise ReportError(f"{name}: is a directory, expected a JSON report") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"{name}: cannot be read ({exc})") from None
    try:
        return json.loads(text, parse_int=_integer)
    except json.JSONDecodeError as exc:
        raise ReportError(f"{name}: not JSON ({exc.msg}, line {exc.lineno})") from None
    except RecursionError:
        raise ReportError(
            f"{name}: its JSON is nested too deeply to read (a fit report nests a few levels)"
        ) from None
    except ValueError as exc:  # from _integer
        raise ReportError(f"{name}: not usable JSON: {exc}") from None


def _integer(text: str) -> int:
    """A JSON integer of at most MAX_DIGITS digits (ValueError beyond)."""
    check_digits(text)
    return int(text)


def rigid_matrix(value, name: str, key: str = "world_T_base") -> np.ndarray:
    """The rigid transform (4, 4) held as a 4x4 nested list of numbers under ``key`` of
    the file ``name``; :class:`ReportError` (one line) when it is not one."""
    shape_ok = (
        isinstance(value, list)
        and len(value) == 4
        and all(isinstance(row, list) and len(row) == 4 for row in value)
    )
    numbers = shape_ok and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for row in value for x in row
    )
    if not numbers:
        shape = _shape(value)
        raise ReportError(
            f"{name}: '{key}' must be a 4x4 nested list of numbers (row-major), got {shape}"
        )
    T = np.array(value, dtype=float)
    if not np.all(np.isfinite(T)):
        raise ReportError(f"{name}: '{key}' holds non-finite numbers")
    if np.max(np.abs(T[:3, 3])) > MAX_READING_LENGTH:
        raise ReportError(
            f"{name}: '{key}' has a translation of {np.max(np.abs(T[:3, 3])):.3g} m, more "
            f"than {MAX_READING_LENGTH:g} m: check the value (lengths are in metres)"
        )
    R = T[:3, :3]
    off = max(
        float(np.max(np.abs(R.T @ R - np.eye(3)))), float(np.max(np.abs(T[3] - [0, 0, 0, 1])))
    )
    if off > RIGID_TOLERANCE or np.linalg.det(R) < 0:
        raise ReportError(
            f"{name}: '{key}' is not a rigid transform (off by {off:.3g}"
            + (", a reflection" if np.linalg.det(R) < 0 else "")
            + ")"
        )
    return T


def _shape(value) -> str:
    """What a JSON value that should be a matrix is: its shape, or its type."""
    if not isinstance(value, list):
        return type(value).__name__
    try:
        return str(np.shape(value))
    except ValueError:  # rows of different lengths
        return f"a ragged list of {len(value)} rows"


# --- residuals (check) ----------------------------------------------------------------------


@dataclass(frozen=True)
class RowResiduals:
    """Per-row prediction errors in the measurement frame.

    ``position`` (N,) m for pose and plain position rows, or (N, K) m per target (NaN
    where unseen) for target rows; ``orientation`` (N,) rad for pose rows, else None.
    ``lines`` (N,) file line numbers, ``split`` (N,) ``"train"``/``"test"``. Camera rows
    (world-in-tip data) are scored in the camera frame: ``camera`` (N, 3) m, the marker
    position error per camera axis (model minus measurement), and ``position`` its norm.
    """

    kind: str
    target_ids: tuple[str, ...]
    lines: np.ndarray
    split: np.ndarray
    position: np.ndarray
    orientation: np.ndarray | None
    contact: np.ndarray | None = None  # contact rows: (N,) index into target_ids
    camera: np.ndarray | None = None

    def select(self, mask: np.ndarray) -> RowResiduals:
        """The rows picked by ``mask`` ((N,) bool)."""
        return RowResiduals(
            self.kind,
            self.target_ids,
            self.lines[mask],
            self.split[mask],
            self.position[mask],
            None if self.orientation is None else self.orientation[mask],
            None if self.contact is None else self.contact[mask],
            None if self.camera is None else self.camera[mask],
        )


def row_residuals(
    data, world_T_base: np.ndarray, base_T_tip: np.ndarray, targets: np.ndarray | None = None
) -> RowResiduals:
    """Errors of the predictions world_T_base · base_T_tip (N, 4, 4) against ``data`` (a
    :class:`~urdfcal.data.measurements.Measurements` with the same N rows). ``targets`` (K, 3)
    in the tip frame, m, for target data (default: every target at the tip origin)."""
    # einsum: a stacked (4, 4) @ (N, 4, 4) product runs one small BLAS call per row
    world_T_tip = np.einsum(
        "ij,njk->nik", np.asarray(world_T_base, float), np.asarray(base_T_tip, float)
    )
    camera = None
    if data.poses is not None and getattr(data, "pose_of", "tip-in-world") == "world-in-tip":
        camera = camera_error_of(world_T_tip, data.poses)
        position = np.linalg.norm(camera, axis=1)
        orientation = rotation_angles(world_T_tip[:, :3, :3], data.poses[:, :3, :3])
    elif data.poses is not None:
        position = np.linalg.norm(world_T_tip[:, :3, 3] - data.poses[:, :3, 3], axis=1)
        orientation = rotation_angles(world_T_tip[:, :3, :3], data.poses[:, :3, :3])
    else:
        offsets = np.zeros((data.points.shape[1], 3)) if targets is None else np.asarray(targets)
        predicted = (
            np.einsum("nij,kj->nki", world_T_tip[:, :3, :3], offsets) + world_T_tip[:, None, :3, 3]
        )
        position = np.linalg.norm(predicted - data.points, axis=2)  # NaN where unseen
        orientation = None
        if data.kind == "position":
            position = position[:, 0]
    return RowResiduals(
        data.kind,
        tuple(data.target_ids),
        np.asarray(data.lines),
        np.asarray(data.split),
        position,
        orientation,
        camera=camera,
    )


def residual_summaries(residuals: RowResiduals) -> dict:
    """``{"position_mm": {mean, rms, max, count} | None, "orientation_deg": ... | None}``
    over the rows (every seen target of target rows counts once), as in the fit report;
    target data add ``"targets_mm": {id: summary | None}``, camera rows ``"camera_mm"``
    (:func:`~urdfcal.report.residuals.camera_summary`)."""
    position = residuals.position[np.isfinite(residuals.position)]
    out = {
        "position_mm": summary(position, 1000.0),
        "orientation_deg": summary(residuals.orientation, float(np.degrees(1.0))),
    }
    if residuals.kind == "targets":
        out["targets_mm"] = {
            tid: summary(column[np.isfinite(column)], 1000.0)
            for tid, column in zip(residuals.target_ids, residuals.position.T, strict=True)
        }
    if residuals.contact is not None:  # per plane / point (as targets_mm)
        out["targets_mm"] = {
            cid: summary(residuals.position[residuals.contact == k], 1000.0)
            for k, cid in enumerate(residuals.target_ids)
        }
    if residuals.camera is not None:
        out["camera_mm"] = camera_summary(residuals.camera)
    return out


# --- diff ----------------------------------------------------------------------------------


def check_same_joints(chain_a: Chain, chain_b: Chain, name_a: str = "a", name_b: str = "b") -> None:
    """Raise :class:`UrdfError` (one line, listing the differences) unless both chains have
    the same actuated joints in the same order."""
    a, b = chain_a.names, chain_b.names
    if a == b:
        return
    only_a = [n for n in a if n not in b]
    only_b = [n for n in b if n not in a]
    where = f"{chain_a.base} -> {chain_a.tip}"
    if not only_a and not only_b:
        raise UrdfError(
            f"{name_a} and {name_b} order the actuated joints on {where} differently: "
            f"{', '.join(a)} vs {', '.join(b)}"
        )
    parts = []
    if only_a:
        parts.append(f"only in {name_a}: {', '.join(only_a)}")
    if only_b:
        parts.append(f"only in {name_b}: {', '.join(only_b)}")
    raise UrdfError(f"the actuated joints on {where} differ: {'; '.join(parts)}")


def tip_difference(
    chain_a: Chain,
    chain_b: Chain,
    q: np.ndarray,
    world_T_bases: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(position (N,) m, rotation (N,) rad): how far b's tip is from a's for joint values q
    (N, n), rad or m, both in the base-link frame (the chains share the base link's name
    and their actuated joints, see :func:`check_same_joints`), or, given ``world_T_bases``
    (each chain's base link in one measurement frame, (4, 4), m), in that frame."""
    T_a, T_b = chain_a.fk(q), chain_b.fk(q)
    if world_T_bases is not None:
        T_a, T_b = world_T_bases[0] @ T_a, world_T_bases[1] @ T_b
    position = np.linalg.norm(T_b[:, :3, 3] - T_a[:, :3, 3], axis=1)
    return position, rotation_angles(T_a[:, :3, :3], T_b[:, :3, :3])


@dataclass(frozen=True)
class JointOrigin:
    """One joint on a chain: its type (``revolute``, ``continuous``, ``prismatic`` or
    ``fixed``), its own ``<origin>`` parent_T_joint (4, 4) and its unit axis (3,) in the
    child frame (None for fixed joints)."""

    name: str
    type: str
    origin: np.ndarray
    axis: np.ndarray | None


def chain_joint_origins(chain: Chain) -> list[JointOrigin]:
    """Every joint on the chain, base to tip: the actuated ones, the fixed ones folded into
    their prefixes, and the tool joints."""
    out: list[JointOrigin] = []
    for joint in chain.joints:
        for name, origin in zip(joint.fixed_before, joint.fixed_origins, strict=True):
            out.append(JointOrigin(name, "fixed", origin, None))
        kind = "continuous" if joint.continuous else joint.type
        out.append(JointOrigin(joint.name, kind, joint.parent_T_joint, joint.axis))
    for name, origin in zip(chain.tool_joints, chain.tool_origins, strict=True):
        out.append(JointOrigin(name, "fixed", origin, None))
    return out


@dataclass(frozen=True)
class JointDifference:
    """A joint whose origin, axis or type differs between chain a and chain b, or that is on
    only one of them (``status`` ``"changed"``, ``"only in a"``, ``"only in b"``).

    ``translation`` (3,) m is b's origin position minus a's, in the parent link frame;
    ``rotation`` rad the angle between the origins' rotations; ``axis_angle`` rad the
    angle between the axes (0 for fixed joints). They are None unless ``changed``.
    """

    name: str
    status: str
    a: JointOrigin | None
    b: JointOrigin | None
    translation: np.ndarray | None
    rotation: float | None
    axis_angle: float | None


def origin_differences(
    chain_a: Chain, chain_b: Chain, tol: float = ORIGIN_TOLERANCE
) -> list[JointDifference]:
    """The joints on the chains (actuated and fixed, matched by name) whose origin or axis
    differs by more than ``tol`` in any element, or whose type differs; then those on only
    one chain. In a's order, then b's."""
    joints_a, joints_b = chain_joint_origins(chain_a), chain_joint_origins(chain_b)
    by_name_b = {j.name: j for j in joints_b}
    names_a = {j.name for j in joints_a}
    out: list[JointDifference] = []
    for ja in joints_a:
        jb = by_name_b.get(ja.name)
        if jb is None:
            out.append(JointDifference(ja.name, "only in a", ja, None, None, None, None))
            continue
        origin_off = float(np.max(np.abs(ja.origin - jb.origin)))
        both_axes = ja.axis is not None and jb.axis is not None
        axis_off = float(np.max(np.abs(ja.axis - jb.axis))) if both_axes else 0.0
        if origin_off <= tol and axis_off <= tol and ja.type == jb.type:
            continue
        axis_angle = 0.0
        if both_axes:
            axis_angle = float(angle_between(ja.axis, jb.axis))
        out.append(
            JointDifference(
                ja.name,
                "changed",
                ja,
                jb,
                jb.origin[:3, 3] - ja.origin[:3, 3],
                float(rotation_angles(ja.origin[:3, :3], jb.origin[:3, :3])),
                axis_angle,
            )
        )
    for jb in joints_b:
        if jb.name not in names_a:
            out.append(JointDifference(jb.name, "only in b", None, jb, None, None, None))
    return out


def angle_between(u: np.ndarray, v: np.ndarray) -> float:
    """Angle (rad) between unit vectors u, v (3,), accurate also for tiny angles."""
    return float(2.0 * np.arcsin(np.clip(np.linalg.norm(u - v) / 2.0, 0.0, 1.0)))
