"""The measurements CSV's column names: the reserved ones, and what a header's columns say
the rows measure (a pose, a position, targets or contact), with the header errors."""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence

from urdfcal.errors import MeasurementError, UrdfError

__all__ = ["CORNERS", "POSE_OF", "check_column_names"]

POSITION = ("x", "y", "z")


QUATERNION = ("qx", "qy", "qz", "qw")


_TARGET = re.compile(r"([xyz])_(.+)")


ROW_SPLITS = ("train", "test")


#: Contact columns and the fewest rows an id needs (a plane has 3 parameters, a point 3).
CONTACT = {"plane": 3, "point": 2}


#: What the pose columns hold: the measured frame in the world (tracker), or the world
#: (a marker) in the measured frame (an eye-in-hand camera).
POSE_OF = ("tip-in-world", "world-in-tip")


#: The columns of a corners CSV besides the joints (:mod:`urdfcal.data.corners`).
CORNERS = ("image", "corner", "u", "v", "board_x", "board_y", "board_z")


def check_column_names(joint_names: Sequence[str], urdf: str) -> None:
    """Raise :class:`UrdfError` if a joint has the name of a column the CSV contract
    reserves (``x``, ``qw``, ``split``, ``x_<id>``...): its column would be read as the
    measurement (or the split), and a written file would hold the two under one name."""
    reserved = {*POSITION, *QUATERNION, "split", *CONTACT, *CORNERS}
    for name in joint_names:
        if name in reserved or _TARGET.fullmatch(name):
            raise UrdfError(
                f"{urdf}: joint {name!r} has the name of a measurements CSV column (x, y, z, "
                "qx, qy, qz, qw, split, plane, point, x_<id>, y_<id>, z_<id> and a corners "
                "CSV's image, corner, u, v, board_x, board_y, board_z are reserved); rename the "
                "joint in the URDF"
            )


def check_group_column(path: str, group_column: str | None, joint_names: Sequence[str]) -> None:
    """Raise :class:`MeasurementError` if ``--group-column`` names a joint or a numeric
    measurement column (x, qw, x_<id>, u...): those are read as numbers, not as groups."""
    if group_column is None:
        return
    numeric = {*POSITION, *QUATERNION, *CORNERS} - {"image"}
    if group_column in joint_names or group_column in numeric or _TARGET.fullmatch(group_column):
        raise MeasurementError(
            f"{path}: --group-column {group_column!r} is a joint or measurement column"
        )


def check_commented_header(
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


def check_joint_columns(path: str, header: list[str], joint_names: tuple[str, ...]) -> None:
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


def measurement_columns(
    path: str, header: list[str], joint_names: tuple[str, ...]
) -> dict[str, tuple[str, str, str]]:
    """Target id -> its (x, y, z) column names; ``{"tip": ("x", "y", "z")}`` for plain x, y, z
    (with or without a quaternion)."""
    free = [name for name in header if name not in joint_names]
    plain = [name for name in POSITION if name in free]
    quaternion = [name for name in QUATERNION if name in free]
    axes: dict[str, dict[str, str]] = {}
    for name in free:
        match = _TARGET.fullmatch(name)
        if match and name not in POSITION:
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
        lacking = [name for name in QUATERNION if name not in quaternion]
        raise MeasurementError(
            f"{path}: partial quaternion: no column(s) {', '.join(lacking)}; "
            "a pose needs qx, qy, qz, qw (scalar last)"
        )
    if 0 < len(plain) < 3:
        lacking = [name for name in POSITION if name not in plain]
        raise MeasurementError(
            f"{path}: partial position: no column(s) {', '.join(lacking)}; a position needs x, y, z"
        )
    if not plain:
        raise MeasurementError(
            f"{path}: no measurement columns; expected x, y, z (position), "
            "x, y, z, qx, qy, qz, qw (pose), x_<id>, y_<id>, z_<id> per target, or a plane "
            "or point column (contact)"
        )
    return {"tip": POSITION}


def contact_column(
    path: str, header: list[str], joint_names: tuple[str, ...], group_column: str | None
) -> str | None:
    """``"plane"`` or ``"point"`` when the header has that contact column, else None; an
    error when it has both, or one with position, quaternion or target columns."""
    found = [name for name in CONTACT if name in header and name != group_column]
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
        and (name in POSITION or name in QUATERNION or _TARGET.fullmatch(name))
    ]
    if measured:
        raise MeasurementError(
            f"{path}: the header mixes {found[0]!r} (contact data) with measured positions "
            f"({', '.join(measured)}); contact rows have joint columns and {found[0]!r} only"
        )
    return found[0]
