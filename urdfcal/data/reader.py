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

import os
from collections.abc import Sequence

import numpy as np

from urdfcal.data.columns import (
    CONTACT,
    POSE_OF,
    POSITION,
    QUATERNION,
    check_group_column,
    contact_column,
    measurement_columns,
)
from urdfcal.data.joint_table import read_joint_table
from urdfcal.data.measurements import Measurements
from urdfcal.data.row_kinds import read_contact_ids, target_points, tip_poses
from urdfcal.data.units import JointSpec
from urdfcal.errors import MeasurementError
from urdfcal.model.spatial import invert_transforms

__all__ = ["read_measurements"]


def read_measurements(
    path: str | os.PathLike[str],
    joints: Sequence[JointSpec],
    *,
    angle_unit: str = "rad",
    length_unit: str = "m",
    group_column: str | None = None,
    pose_of: str = "tip-in-world",
    optional_joints: frozenset[str] = frozenset(),
) -> tuple[Measurements, list[str]]:
    """Read and validate a measurements CSV (format: see the module docstring).

    ``joints`` are the chain's actuated joints in chain order; ``group_column`` names a
    column whose values group the rows for per-group residuals; ``pose_of`` (one of
    :data:`POSE_OF`) says what the pose columns hold (world-in-tip poses are inverted);
    empty cells of the ``optional_joints`` are NaN in q (several tips: another chain's own).
    Returns the data in SI units and one-line warnings for the CLI to print. Raises
    :class:`MeasurementError` with a one-line message naming the file, line and column of
    the first problem.
    """
    path = os.fspath(path)
    text_columns = ("split", "image", *CONTACT)  # image: of a corners CSV
    text_columns += () if group_column is None else (group_column,)
    if pose_of not in POSE_OF:
        raise ValueError(f"pose_of {pose_of!r} is not one of {', '.join(POSE_OF)}")
    check_group_column(path, group_column, [joint.name for joint in joints])
    table = read_joint_table(
        path,
        joints,
        angle_unit,
        length_unit,
        measurements=True,
        text_columns=text_columns,
        optional=optional_joints,
    )
    header, cells, lines, q, split, warnings = table
    if "u" in header and "v" in header:  # board corners in pixels: urdfcal.data.corners
        from urdfcal.data.corners import corners_from_table

        return corners_from_table(path, table, joints, pose_of, group_column), warnings
    joint_names = tuple(joint.name for joint in joints)
    contact_kind, targets, ignored = _header_kind(path, header, joint_names, group_column, warnings)
    groups = None if group_column is None else np.array([c.strip() for c in cells[group_column]])
    common = dict(
        joint_names=joint_names,
        q=q,
        split=split,
        lines=np.asarray(lines, dtype=np.int64),
        ignored_columns=ignored,
        path=path,
        joint_types=tuple(joint.type for joint in joints),
        groups=groups,
    )
    if contact_kind is not None:
        return _contact_rows(path, common, contact_kind, cells[contact_kind], pose_of), warnings
    tip_point = targets == {"tip": POSITION}
    points = target_points(path, targets, cells, lines, length_unit, warnings)
    poses = None
    if "qw" in cells:
        poses = tip_poses(path, cells, points[:, 0], lines, warnings)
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
        **common,
        poses=poses,
        points=points,
        target_ids=tuple(targets),
        tip_point=tip_point,
        pose_of=pose_of,
    )
    return measurements, warnings


def _header_kind(
    path: str,
    header: list[str],
    joint_names: tuple[str, ...],
    group_column: str | None,
    warnings: list[str],
) -> tuple[str | None, dict[str, tuple[str, str, str]], tuple[str, ...]]:
    """What the header's columns measure: the contact kind (or None), the target id -> its
    (x, y, z) columns (empty for contact), and the ignored columns (warned about)."""
    contact_kind = contact_column(path, header, joint_names, group_column)
    if contact_kind is not None:
        targets = {}
        measured = {contact_kind}
    else:
        targets = measurement_columns(path, header, joint_names)
        measured = {name for columns in targets.values() for name in columns}
        measured |= set(QUATERNION) & set(header)  # all four or none (checked above)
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
    return contact_kind, targets, ignored


def _contact_rows(
    path: str, common: dict, kind: str, cells: list[str], pose_of: str
) -> Measurements:
    """The contact rows (``kind`` "plane" | "point", ``cells`` its column) with the fields
    ``common`` to every kind."""
    if pose_of == "world-in-tip":
        raise MeasurementError(
            f"{path}: --pose-of world-in-tip needs full poses (x, y, z, qx, qy, qz, qw: the "
            f"marker seen from the camera); these are {kind} contact rows: leave "
            "the flag out"
        )
    contact, contact_ids = read_contact_ids(path, kind, cells, common["lines"])
    return Measurements(
        **common,
        poses=None,
        points=None,
        target_ids=(),
        tip_point=False,
        contact_kind=kind,
        contact=contact,
        contact_ids=contact_ids,
    )
