"""Whether the rows see each joint's motion: a joint whose motion moves the measured frame
by less than MIN_MOTION_SNR noise stds over all rows cannot have its parameters determined
(its axis would have a std above 1/MIN_MOTION_SNR rad), whatever a prior makes of it.

Frames: positions are in the measurement (world) frame, m; angles rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import rotvecs_from_rotations

#: A joint must move the measured frame by this many noise stds over all train rows
#: (root of the sum of squares), or its axis has a std above 1/MIN_MOTION_SNR rad.
MIN_MOTION_SNR = 10.0
#: A joint whose values span less than this (rad or m) is constant: an exact rank defect,
#: which the rank check reports.
CONSTANT = 1e-9
#: Above this many rows the excitation is measured on a seeded subset of them.
EXCITATION_ROWS = 20000
#: The orientation std (deg) above which no instrument gives (markers and cameras:
#: 0.01-0.5 deg); the judge's bound on the RMS orientation error.
PLAUSIBLE_ANGLE_DEG = 2.0


@dataclass(frozen=True)
class UnseenJoint:
    """A joint whose motion the rows cannot see: its range (rad or m) and the motion's
    size in noise stds (root of the sum over rows of the squared normalised displacement)."""

    name: str
    low: float
    high: float
    unit: str
    snr: float

    def text(self) -> str:
        return (
            f"joint '{self.name}' moves only {self.high - self.low:.3g} {self.unit} (from "
            f"{self.low:.6g} to {self.high:.6g} {self.unit}) over the train rows: "
            f"{self.snr:.3g} noise stds of motion in all, below {MIN_MOTION_SNR:g}"
        )

    def held(self) -> dict:
        """The report's entry of the joint held at its median (``--allow-unidentifiable``)."""
        return {
            "joint": self.name,
            "low": self.low,
            "high": self.high,
            "unit": self.unit,
            "motion_in_noise_stds": self.snr,
            "kept": "held at its median in the fit: its parameters stay nominal",
        }


def unseen_joints(
    model: CpcModel, data, sigma: tuple[float, ...], plausible_m: float = np.inf
) -> list[UnseenJoint]:
    """The joints (not constant) whose motion over the rows of ``data`` (q (N, n)) moves
    the tip frame by less than MIN_MOTION_SNR noise stds in all: each joint in turn is held
    at its median, and the tip pose's displacement under ``model`` is divided by ``sigma``
    (the position stds, m, then for pose rows the orientation's, rad, as
    :class:`~urdfcal.identify.least_squares.RefineResult.sigma`), each at most what an
    instrument gives (``plausible_m``, PLAUSIBLE_ANGLE_DEG): larger residuals are not noise
    and must not hide a joint's motion. Position rows count the turn against the position
    std over the reach, so that a joint is judged by its range, not by where the measured
    point sits (a point on the last axis is the rank check's)."""
    q = np.asarray(data.q, dtype=float)
    scale = 1.0
    if len(q) > EXCITATION_ROWS:  # a seeded subset, its sum scaled to all rows
        rows = np.sort(np.random.default_rng(0).choice(len(q), EXCITATION_ROWS, replace=False))
        scale = math.sqrt(len(q) / EXCITATION_ROWS)
        q = q[rows]
    pose = data.poses is not None
    position_std = float(np.sqrt(np.mean(np.square(sigma[:-1] if pose else sigma))))
    position_std = min(position_std, plausible_m)
    reference = model.fk(q)
    if pose:
        angle_std = min(float(sigma[-1]), np.radians(PLAUSIBLE_ANGLE_DEG))
    else:
        reach = np.max(np.linalg.norm(reference[:, :3, 3] - model.world_T_joint1[:3, 3], axis=1))
        angle_std = position_std / max(float(reach), 1e-3)
    out = []
    for i in range(q.shape[1]):
        if np.ptp(q[:, i]) < CONSTANT:  # the rank check names it ("never moves")
            continue
        held = q.copy()
        held[:, i] = np.median(q[:, i])
        moved = model.fk(held)
        dp = np.sum((moved[:, :3, 3] - reference[:, :3, 3]) ** 2) / position_std**2
        R = np.einsum("nji,njk->nik", moved[:, :3, :3], reference[:, :3, :3])
        dr = np.sum(np.linalg.norm(rotvecs_from_rotations(R), axis=1) ** 2) / angle_std**2
        snr = scale * float(np.sqrt(dp + dr))
        if snr < MIN_MOTION_SNR:
            unit = "m" if model.prismatic[i] else "rad"
            name = model.joint_names[i]
            out.append(UnseenJoint(name, float(q[:, i].min()), float(q[:, i].max()), unit, snr))
    return out


def unseen_message(unseen: list[UnseenJoint]) -> str:
    """The error line of joints whose motion the rows cannot see (with the way out)."""
    one = len(unseen) == 1
    return (
        f"{'; '.join(u.text() for u in unseen)}: the data cannot determine "
        f"{'its' if one else 'their'} parameters; measure poses that move "
        f"{'it' if one else 'them'} (see `urdfcal plan`), or pass "
        "--allow-unidentifiable to keep them nominal"
    )
