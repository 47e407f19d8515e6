"""The frames around the calibrated chain that the URDF itself does not hold.

- ``world_T_base`` (4, 4), m: maps base-link coordinates to measurement coordinates. When
  the user knows it (``fit --world-T-base identity|FILE``), joint 1's origin is calibrated
  and written; otherwise it is fitted, and it also holds joint 1's own origin error (its
  turn about and slide along the joint axis included), which no tip measurement can tell
  from the measurement frame.
- ``tip_T_measured`` (4, 4), m: maps the measured frame (a tracked probe or camera) to the
  tip link (``fit --measured-frame estimate``); by default the measured frame is the tip
  link's frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.errors import ReportError
from urdfcal.model.spatial import transforms_from
from urdfcal.robot.chain import Chain

MEASURED_FRAMES = ("tip", "estimate")
IDENTITY = "identity"
#: A given rotation orthonormal to this is used as it is (a fit report's, for instance).
EXACT = 1e-12
#: A calibrated joint 1 origin this far from nominal (mm, deg) suggests a wrong given frame.
SUSPECT_MM, SUSPECT_DEG = 50.0, 5.0


def read_world_T_base(text: str) -> np.ndarray:
    """world_T_base (4, 4) of ``fit --world-T-base``: ``identity`` (the data are in
    base-link coordinates) or a JSON file holding a 4x4 nested list (m), either bare or
    under a top-level ``world_T_base`` key (a fit report). The rotation is projected onto
    the nearest rotation matrix unless it is orthonormal to EXACT (it must be rigid to 1e-6
    already). Raises
    :class:`ReportError` (one line) when the file or its matrix is unusable."""
    if text == IDENTITY:
        return np.eye(4)
    from urdfcal.report.compare import read_json, rigid_matrix  # the library of `check` and `diff`

    value = read_json(text)
    if isinstance(value, dict):
        if "world_T_base" not in value:
            raise ReportError(
                f"{text}: no 'world_T_base' key; give a 4x4 nested list (m, row-major), bare "
                "or under 'world_T_base', or 'identity' for data in base-link coordinates"
            )
        value = value["world_T_base"]
    T = rigid_matrix(value, text)
    if np.max(np.abs(T[:3, :3].T @ T[:3, :3] - np.eye(3))) <= EXACT:
        return T
    # the nearest rotation (Markley's method), through a unit quaternion: orthonormal to
    # rounding whatever LAPACK's SVD kernel would leave
    return transforms_from(Rotation.from_matrix(T[:3, :3]).as_matrix(), T[:3, 3])


def turn_and_slide(world_T_base: np.ndarray, chain: Chain) -> tuple[float, float]:
    """What ``world_T_base`` holds about joint 1's axis, read as a screw about it: the turn
    (rad) of its rotation about the axis direction (the twist of a swing-twist split) and
    the slide (m) of its translation, in base-link axes, along the axis. Exact for a pure
    screw about any line parallel to the axis; a revolute first joint's turn is its zero
    offset, a slide the height of everything after it."""
    first = chain.joints[0]
    a = first.origin[:3, :3] @ first.axis  # joint 1's axis in base-link coordinates
    R, t = world_T_base[:3, :3], world_T_base[:3, 3]
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    turn = 2.0 * np.arctan2(float(np.dot([x, y, z], a)), float(w))
    turn = (turn + np.pi) % (2.0 * np.pi) - np.pi
    return float(turn), float(a @ (R.T @ t))


def change_warnings(joints: list[dict], given: str | None) -> list[str]:
    """The warnings of a fit's calibrated origins (report ``joints`` entries):
    :func:`base_warnings` of joint 1 when world_T_base was ``given`` (its name), then
    :func:`origin_warnings` of the others (and of joint 1 when world_T_base is fitted)."""
    if given is None:
        return origin_warnings(joints)
    return base_warnings(joints[0], given) + origin_warnings(joints[1:])


def origin_warnings(joints: list[dict]) -> list[str]:
    """A warning for each joint (a report ``joints`` entry) whose calibrated origin moves
    more than SUSPECT_MM, or whose axis tilts more than SUSPECT_DEG, from nominal: far more
    than a robot built to its URDF is off (a few mm, a fraction of a degree), as when the
    URDF is another robot's or another version's. Joint 1's origin when world_T_base is
    fitted (its change is held there) and its encoder zero offsets are left out."""
    out = []
    for joint in joints:
        change = joint["change"]
        moved, tilt = change["translation_mm"], change["axis_deg"]
        if change["in_world_T_base"] or (moved <= SUSPECT_MM and tilt <= SUSPECT_DEG):
            continue
        out.append(
            f"the calibration moves the origin of joint '{joint['name']}' {moved:.1f} mm and "
            f"tilts its axis {tilt:.2f} deg from nominal, far more than a robot built to its URDF "
            "is off: check that the URDF is this robot's (its meshes and collision shapes "
            "are not changed)"
        )
    return out


def base_warnings(first_joint: dict, given: str) -> list[str]:
    """A warning when joint 1's calibrated origin (a report ``joints`` entry) is further
    from nominal than SUSPECT_MM or SUSPECT_DEG, as when ``--world-T-base`` is not the
    frame the data were measured in; none otherwise."""
    change = first_joint["change"]
    if change["translation_mm"] <= SUSPECT_MM and change["rotation_deg"] <= SUSPECT_DEG:
        return []
    return [
        f"with --world-T-base {given}, {first_joint['name']}'s origin moves "
        f"{change['translation_mm']:.1f} mm and turns {change['rotation_deg']:.2f} deg from "
        "nominal: check that the data are measured in that frame (the fit itself is exact)"
    ]
