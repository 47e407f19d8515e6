"""Whether a fit can be this robot's, judged before anything is written.

Tracker rows (poses, tip positions, targets) only; every figure is on the train rows.

* :func:`~urdfcal.identify.excitation.unseen_joints`: joints whose motion in the rows moves
  the measured frame by less than MIN_MOTION_SNR noise stds in all.
* :func:`judge_fit`: the calibrated residuals against what an instrument and an unmodelled
  robot effect can give (PLAUSIBLE_FRACTION of the reach, PLAUSIBLE_ANGLE_DEG), against
  the nominal URDF's, the change the fit made to the robot (CHANGE_FACTOR times the nominal
  error), convergence, and a step over row order (the measurement frame moved,
  :func:`~urdfcal.identify.frame_step.frame_step`). A poor fit is then explained, when one
  of the usual mix-ups (:mod:`urdfcal.identify.mix_ups`) makes the nominal URDF fit the
  rows MIX_UP_GAIN times better.

Each model's errors come from one forward-kinematics pass over the rows
(:func:`~urdfcal.identify.row_errors.row_errors`). Frames: positions are in the measurement
(world) frame, m; angles rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from urdfcal.identify.excitation import (
    MIN_MOTION_SNR,
    PLAUSIBLE_ANGLE_DEG,
    UnseenJoint,
    unseen_joints,
)
from urdfcal.identify.frame_step import frame_step
from urdfcal.identify.mix_ups import MIX_UP_GAIN, likely_cause
from urdfcal.identify.row_errors import RowErrors, row_errors
from urdfcal.model.cpc import CpcModel

__all__ = ["MIN_MOTION_SNR", "MIX_UP_GAIN", "UnseenJoint", "Verdict", "judge_fit", "unseen_joints"]

#: A calibrated train RMS position error above this fraction of the reach (largest distance
#: of a measured point from joint 1's origin) comes from no instrument nor unmodelled effect
#: of a robot (laser trackers give 0.01-0.1 mm, cameras and motion capture 0.1-1 mm,
#: compliance and backlash up to a few mm on a 1 m arm); for the RMS orientation error,
#: PLAUSIBLE_ANGLE_DEG (markers and cameras: 0.01-0.5 deg).
PLAUSIBLE_FRACTION = 0.01
#: A fit that moves the predicted tip by more than this many times the nominal URDF's train
#: RMS error, and by more than CHANGE_FRACTION of the reach, over configurations within the
#: train rows' joint ranges, changed the robot rather than calibrating it (a calibration
#: corrects the error it sees, not ten times more).
CHANGE_FACTOR = 10.0
CHANGE_FRACTION = 0.1
#: Measured points that spread about their centre this many times more (or less) than the
#: nominal URDF's tip over the same joint values are at another scale than the robot (metres
#: read as millimetres are 1000 times too small, inches 25.4 times too large): a fit that
#: matches them resizes the arm rather than calibrating it.
SCALE_FACTOR = 2.0
#: Configurations drawn within the train rows' joint ranges for the change (seeded).
CHANGE_SAMPLES = 256
#: No instrument resolves less than this (m) over a robot's reach: smaller residuals are
#: round-off, whatever noise std a fit of noise-free data reports.
MIN_NOISE_M = 1e-7


@dataclass(frozen=True)
class Verdict:
    """What the judge found. ``poor``: the fit cannot be this robot's (nothing is written
    unless accepted); ``findings``: one clause each; ``cause``: the mix-up that fits, if
    any; ``figures``: the numbers behind them (mm, deg; for the report); ``frame_moved_row``:
    0-based train row where the measurement frame moved, or None; ``mixed_up``: the cause is
    a mix-up of the data or of --tip."""

    poor: bool
    findings: tuple[str, ...] = ()
    cause: str | None = None
    figures: dict = field(default_factory=dict)
    frame_moved_row: int | None = None
    accepted: bool = False
    mixed_up: bool = False  # the cause is a mix-up of the data (or of --tip), not outliers
    #: pose rows: {"rows": the train rows, "calibrated" / "nominal": (the model, position
    #: errors (N,) m, orientation errors (N,) rad)}, the per-row errors the judge computed
    #: (the report's train residuals take them instead of another FK pass each)
    errors: dict = field(default_factory=dict, repr=False, compare=False)

    def summary(self) -> str:
        """One line: what was found and the likely cause."""
        cause = f"; likely cause: {self.cause}" if self.cause else ""
        return f"the fit cannot be this robot's: {'; '.join(self.findings)}{cause}"

    def message(self) -> str:
        """The error line: :meth:`summary` and the way out."""
        return f"{self.summary()} (nothing written; --accept-poor-fit writes it anyway)"

    def report(self) -> dict:
        """The report's ``judgement`` entry."""
        return {
            "poor_fit": self.poor,
            "accepted_poor_fit": self.accepted,
            "findings": list(self.findings),
            "likely_cause": self.cause,
            "frame_moved_at_row": self.frame_moved_row,
            **self.figures,
        }


def judge_fit(calibration, train, chain=None) -> Verdict:
    """Judge a tracker-row :class:`~urdfcal.identify.calibrate.Calibration` on its ``train`` rows
    (see the module docstring), less those it dropped or flagged as outliers; ``chain``
    (its :class:`~urdfcal.robot.chain.Chain`) lets the mix-ups include another tip link of the
    URDF and name joint columns the file has beyond the tip."""
    flagged = _flagged(calibration, train)
    dropped = np.zeros(len(train.q), bool)
    dropped[[o["row"] for o in calibration.dropped]] = True
    judged = ~(flagged | dropped)  # the step is sought on every row: a moved frame's rows
    cal = row_errors(calibration.model, train, calibration.targets)  # are the others' outliers
    nom = row_errors(calibration.nominal, train, calibration.nominal_targets)
    figures, findings, residual_poor = _residuals(calibration, cal, nom, judged)
    nominal_rms = figures["nominal_rms_mm"] / 1000.0
    change = _change(calibration.nominal, calibration.model, train.q[judged], cal, nom, judged)
    figures["change_rms_mm"] = 1000.0 * change
    if change > max(CHANGE_FACTOR * nominal_rms, CHANGE_FRACTION * figures["reach_m"]):
        findings.append(
            f"the fit moves the tip by {1000 * change:.4g} mm RMS from the nominal URDF within "
            f"the measured joint ranges, over {CHANGE_FACTOR:g} times the nominal error "
            f"({1000 * nominal_rms:.4g} mm) and {CHANGE_FRACTION:.0%} of the reach: it changed "
            "the robot rather than calibrating it"
        )
    scale = _scale(cal, nom, judged)
    if scale is not None:
        findings.append(scale)
    refinement = calibration.refinement
    if refinement is not None and not refinement.converged:
        findings.append(f"least squares did not converge ({refinement.message})")
    sigma = max(_noise_std(calibration), MIN_NOISE_M)
    step = frame_step(cal.predicted, cal.measured, cal.row, sigma)
    moved = None
    if step is not None:
        moved, fraction, turn, shift = step
        line = int(train.lines[moved])
        figures["frame_step"] = {"row": moved, "line": line, "fraction": fraction}
        findings.append(
            f"the measurement frame moved at row {moved + 1} (line {line}): a frame fitted "
            f"separately before and after it removes {fraction:.0%} of the residuals (it turns "
            f"{np.degrees(turn):.3g} deg and shifts {1000 * shift:.3g} mm)"
        )
    errors = {}
    if train.poses is not None:
        errors = {"rows": train, "calibrated": (calibration.model, cal.distance, cal.angle)}
        errors["nominal"] = (calibration.nominal, nom.distance, nom.angle)
    if not findings:
        return Verdict(False, figures=figures, errors=errors)
    cause = None
    if residual_poor:
        cause = likely_cause(calibration, train.select(np.flatnonzero(judged)), chain, figures)
    mixed_up = cause is not None
    if cause is None and flagged.any() and step is None:  # (a moved frame's rows are flagged)
        lines = ", ".join(str(int(line)) for line in train.lines[flagged][:5])
        cause = (
            f"{int(flagged.sum())} train row(s) are outliers (file lines {lines}"
            f"{', …' if flagged.sum() > 5 else ''}), which pull the fit: pass --drop-outliers"
        )
    return Verdict(True, tuple(findings), cause, figures, moved, mixed_up=mixed_up, errors=errors)


def _residuals(
    calibration, cal: RowErrors, nom: RowErrors, judged: np.ndarray
) -> tuple[dict, list[str], bool]:
    """(figures, findings, whether the residuals alone are poor) of the calibrated and the
    nominal errors on the ``judged`` rows (N,) bool."""
    points = judged[cal.row]
    cal_err, nom_err = cal.distance[points], nom.distance[points]
    origin = calibration.nominal.world_T_joint1[:3, 3]
    reach = float(np.max(np.linalg.norm(nom.predicted[points] - origin, axis=1)))
    bound = PLAUSIBLE_FRACTION * reach
    rms = float(np.sqrt(np.mean(cal_err**2)))
    nominal_rms = float(np.sqrt(np.mean(nom_err**2)))
    figures: dict = {
        "train_rms_mm": 1000.0 * rms,
        "nominal_rms_mm": 1000.0 * nominal_rms,
        "reach_m": reach,
        "plausible_rms_mm": 1000.0 * bound,
    }
    findings: list[str] = []
    if rms > bound:
        findings.append(
            f"train RMS {1000 * rms:.4g} mm (nominal URDF {1000 * nominal_rms:.4g} mm), above "
            f"the {1000 * bound:.3g} mm that an instrument can give ({PLAUSIBLE_FRACTION:.0%} of "
            f"the {reach:.3g} m reach)"
        )
    refinement = calibration.refinement
    if refinement is not None and refinement.sigma_mm is not None:
        figures["sigma_mm"] = refinement.sigma_mm
        if refinement.sigma_mm / 1000.0 > bound:
            findings.append(
                f"the estimated noise std {refinement.sigma_mm:.4g} mm is above the "
                f"{1000 * bound:.3g} mm an instrument can give"
            )
    noise = _noise_std(calibration)
    if np.median(cal_err) > np.median(nom_err) and rms > 2.0 * math.sqrt(3.0) * noise:
        findings.append(
            f"the calibrated model fits the train rows worse than the nominal URDF (median "
            f"{1000 * np.median(cal_err):.4g} mm against {1000 * np.median(nom_err):.4g} mm)"
        )
    if cal.angle is not None:
        angle = float(np.degrees(np.sqrt(np.mean(cal.angle[judged] ** 2))))
        nominal_angle = float(np.degrees(np.sqrt(np.mean(nom.angle[judged] ** 2))))
        figures.update(train_rms_deg=angle, nominal_rms_deg=nominal_angle)
        if angle > PLAUSIBLE_ANGLE_DEG:
            findings.append(
                f"train RMS orientation error {angle:.3g} deg (nominal URDF "
                f"{nominal_angle:.3g} deg), above the {PLAUSIBLE_ANGLE_DEG:g} deg an "
                "instrument can give"
            )
    return figures, findings, bool(findings)


def _scale(cal: RowErrors, nom: RowErrors, judged: np.ndarray) -> str | None:
    """The finding when the measured points of the ``judged`` rows (N,) bool spread (RMS
    distance from their centre, m) SCALE_FACTOR times more or less than the points the
    nominal URDF predicts at the same joint values; else None."""
    points = judged[cal.row]
    measured, predicted = cal.measured[points], nom.predicted[points]
    spread = float(np.sqrt(np.mean(np.sum((measured - measured.mean(axis=0)) ** 2, axis=1))))
    robot = float(np.sqrt(np.mean(np.sum((predicted - predicted.mean(axis=0)) ** 2, axis=1))))
    if not robot > 0.0 or 1.0 / SCALE_FACTOR <= spread / robot <= SCALE_FACTOR:
        return None
    return (
        f"the measured points spread {1000 * spread:.4g} mm about their centre, the nominal "
        f"URDF's tip {1000 * robot:.4g} mm over the same joint values: the data are "
        f"{spread / robot:.3g} times the robot's size (lengths in another unit? check "
        "--length-unit)"
    )


def _flagged(calibration, train) -> np.ndarray:
    """(N,) bool: the train rows the fit flagged as outliers (none when it dropped rows, or
    when they are half of the rows or more: then they are the data)."""
    flagged = np.zeros(len(train.q), bool)
    refinement = calibration.refinement
    if refinement is None or calibration.dropped or not refinement.outliers:
        return flagged
    flagged[[o["row"] for o in refinement.outliers]] = True
    return flagged if 2 * flagged.sum() < len(flagged) else np.zeros_like(flagged)


def _noise_std(calibration) -> float:
    """The position noise std (m) of the fit (per coordinate), 0 when unknown."""
    refinement = calibration.refinement
    if refinement is None or refinement.sigma_mm is None:
        return 0.0
    return refinement.sigma_mm / 1000.0


def _change(
    nominal: CpcModel,
    model: CpcModel,
    q: np.ndarray,
    cal: RowErrors,
    nom: RowErrors,
    judged: np.ndarray,
) -> float:
    """RMS distance (m) between the tip origins the two models predict, over the judged
    train rows ``q`` (their tips in ``cal`` and ``nom``) and CHANGE_SAMPLES seeded
    configurations uniform within their joint ranges."""
    low, high = q.min(axis=0), q.max(axis=0)
    drawn = np.random.default_rng(0).uniform(low, high, (CHANGE_SAMPLES, q.shape[1]))
    d = np.concatenate(
        [nom.tip[judged] - cal.tip[judged], nominal.fk(drawn)[:, :3, 3] - model.fk(drawn)[:, :3, 3]]
    )
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))
