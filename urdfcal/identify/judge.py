"""Whether a fit can be this robot's, judged before anything is written.

Tracker rows (poses, tip positions, targets) only; every figure is on the train rows.

* :func:`unseen_joints`: joints whose motion in the rows moves the measured frame by less
  than MIN_MOTION_SNR noise stds in all (their axis would have a std above 1/MIN_MOTION_SNR
  rad): the data cannot determine their parameters, whatever a prior makes of it.
* :func:`judge_fit`: the calibrated residuals against what an instrument and an unmodelled
  robot effect can give (PLAUSIBLE_FRACTION of the reach, PLAUSIBLE_ANGLE_DEG), against
  the nominal URDF's, the change the fit made to the robot (CHANGE_FACTOR times the nominal
  error), convergence, and a step over row order (the measurement frame moved). A poor fit
  is then explained, when one of the usual mix-ups (:func:`mix_ups`) makes the nominal URDF
  fit the rows MIX_UP_GAIN times better.

Frames: positions are in the measurement (world) frame, m; angles rad.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from urdfcal.identify.closed_form import base_by_svd
from urdfcal.identify.registration import base_and_targets_from_points, base_from_tip_points
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import invert_transforms, rotvecs_from_rotations
from urdfcal.report.residuals import predicted_points

#: A joint must move the measured frame by this many noise stds over all train rows
#: (root of the sum of squares), or its axis has a std above 1/MIN_MOTION_SNR rad.
MIN_MOTION_SNR = 10.0
#: A joint whose values span less than this (rad or m) is constant: an exact rank defect,
#: which the rank check reports.
CONSTANT = 1e-9
#: Above this many rows the excitation is measured on a seeded subset of them.
EXCITATION_ROWS = 20000
#: A calibrated train RMS position error above this fraction of the reach (largest distance
#: of a measured point from joint 1's origin) comes from no instrument nor unmodelled effect
#: of a robot (laser trackers give 0.01-0.1 mm, cameras and motion capture 0.1-1 mm,
#: compliance and backlash up to a few mm on a 1 m arm).
PLAUSIBLE_FRACTION = 0.01
#: The same for the RMS orientation error, degrees (markers and cameras: 0.01-0.5 deg).
PLAUSIBLE_ANGLE_DEG = 2.0
#: A fit that moves the predicted tip by more than this many times the nominal URDF's train
#: RMS error, and by more than CHANGE_FRACTION of the reach, over configurations within the
#: train rows' joint ranges, changed the robot rather than calibrating it (a calibration
#: corrects the error it sees, not ten times more).
CHANGE_FACTOR = 10.0
CHANGE_FRACTION = 0.1
#: Configurations drawn within the train rows' joint ranges for the change (seeded).
CHANGE_SAMPLES = 256
#: A step over row order: fitting the measurement frame separately before and after a row
#: removes at least this fraction of the calibrated residuals' sum of squares, and more
#: than STEP_CHI2 squared noise stds (far beyond chance for the 6 parameters of a frame).
STEP_FRACTION = 0.75
STEP_CHI2 = 50.0
#: Candidate rows of the step scored at a time (each takes about 300 bytes of moments).
SPLIT_BLOCK = 65536
#: No instrument resolves less than this (m) over a robot's reach: smaller residuals are
#: round-off, whatever noise std a fit of noise-free data reports.
MIN_NOISE_M = 1e-7
#: A mix-up is named when the nominal URDF fits the rows with it at least this many times
#: better (RMS position error, or orientation error) than as given.
MIX_UP_GAIN = 3.0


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


# --- excitation ---------------------------------------------------------------------------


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
    position_std = float(np.sqrt(np.mean(np.square(sigma[:-1] if pose else sigma[:1]))))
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


# --- the verdict --------------------------------------------------------------------------


def judge_fit(calibration, train, chain=None) -> Verdict:
    """Judge a tracker-row :class:`~urdfcal.identify.calibrate.Calibration` on its ``train`` rows
    (see the module docstring), less those it dropped or flagged as outliers; ``chain``
    (its :class:`~urdfcal.robot.chain.Chain`) lets the mix-ups include another tip link of the
    URDF and name joint columns the file has beyond the tip."""
    nominal, model = calibration.nominal, calibration.model
    flagged = _flagged(calibration, train)
    outlier_lines = [int(line) for line in train.lines[flagged]]
    dropped = np.zeros(len(train.q), bool)
    dropped[[o["row"] for o in calibration.dropped]] = True
    every = train  # the step over row order is sought on every row: a moved frame's rows
    judged = np.flatnonzero(~(flagged | dropped))  # are outliers of the others' fit
    train = train.select(judged)
    rows = train
    cal_p, meas_p = _points(model, rows, calibration.targets)
    nom_p, _ = _points(nominal, train, calibration.nominal_targets)
    cal_err = np.linalg.norm(cal_p - meas_p, axis=1)
    nom_err = np.linalg.norm(nom_p - meas_p, axis=1)
    origin = nominal.world_T_joint1[:3, 3]
    reach = float(np.max(np.linalg.norm(nom_p - origin, axis=1)))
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
    residual_poor = False
    if rms > bound:
        residual_poor = True
        findings.append(
            f"train RMS {1000 * rms:.4g} mm (nominal URDF {1000 * nominal_rms:.4g} mm), above "
            f"the {1000 * bound:.3g} mm that an instrument can give ({PLAUSIBLE_FRACTION:.0%} of "
            f"the {reach:.3g} m reach)"
        )
    refinement = calibration.refinement
    if refinement is not None and refinement.sigma_mm is not None:
        figures["sigma_mm"] = refinement.sigma_mm
        if refinement.sigma_mm / 1000.0 > bound:
            residual_poor = True
            findings.append(
                f"the estimated noise std {refinement.sigma_mm:.4g} mm is above the "
                f"{1000 * bound:.3g} mm an instrument can give"
            )
    noise = _noise_std(calibration)
    if np.median(cal_err) > np.median(nom_err) and rms > 2.0 * math.sqrt(3.0) * noise:
        residual_poor = True
        findings.append(
            f"the calibrated model fits the train rows worse than the nominal URDF (median "
            f"{1000 * np.median(cal_err):.4g} mm against {1000 * np.median(nom_err):.4g} mm)"
        )
    if train.poses is not None:
        angle = float(np.degrees(np.sqrt(np.mean(_angles(model, rows) ** 2))))
        nominal_angle = float(np.degrees(np.sqrt(np.mean(_angles(nominal, train) ** 2))))
        figures.update(train_rms_deg=angle, nominal_rms_deg=nominal_angle)
        if angle > PLAUSIBLE_ANGLE_DEG:
            residual_poor = True
            findings.append(
                f"train RMS orientation error {angle:.3g} deg (nominal URDF "
                f"{nominal_angle:.3g} deg), above the {PLAUSIBLE_ANGLE_DEG:g} deg an "
                "instrument can give"
            )
    change = _change(nominal, model, train)
    figures["change_rms_mm"] = 1000.0 * change
    if change > max(CHANGE_FACTOR * nominal_rms, CHANGE_FRACTION * reach):
        findings.append(
            f"the fit moves the tip by {1000 * change:.4g} mm RMS from the nominal URDF within "
            f"the measured joint ranges, over {CHANGE_FACTOR:g} times the nominal error "
            f"({1000 * nominal_rms:.4g} mm) and {CHANGE_FRACTION:.0%} of the reach: it changed "
            "the robot rather than calibrating it"
        )
    if refinement is not None and not refinement.converged:
        findings.append(f"least squares did not converge ({refinement.message})")
    sigma = max(noise, MIN_NOISE_M)
    step = frame_step(*_points(model, every, calibration.targets), _row_index(every), sigma)
    moved = None
    if step is not None:
        moved, fraction, turn, shift = step
        line = int(every.lines[moved])
        figures["frame_step"] = {"row": moved, "line": line, "fraction": fraction}
        findings.append(
            f"the measurement frame moved at row {moved + 1} (line {line}): a frame fitted "
            f"separately before and after it removes {fraction:.0%} of the residuals (it turns "
            f"{np.degrees(turn):.3g} deg and shifts {1000 * shift:.3g} mm)"
        )
    if not findings:
        return Verdict(False, figures=figures)
    cause = None
    if residual_poor:
        cause = _likely_cause(calibration, train, chain, figures)
    mixed_up = cause is not None
    if cause is None and flagged.any() and step is None:  # (a moved frame's rows are flagged)
        lines = ", ".join(str(line) for line in outlier_lines[:5])
        cause = (
            f"{int(flagged.sum())} train row(s) are outliers (file lines {lines}"
            f"{', …' if flagged.sum() > 5 else ''}), which pull the fit: pass --drop-outliers"
        )
    return Verdict(True, tuple(findings), cause, figures, moved, mixed_up=mixed_up)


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


def _points(model: CpcModel, data, targets) -> tuple[np.ndarray, np.ndarray]:
    """Predicted and measured points (M, 3) in the measurement frame, m: the tip origin of
    pose rows, else every seen target (row-major)."""
    if data.poses is not None:
        return model.fk(data.q)[:, :3, 3], data.poses[:, :3, 3]
    offsets = np.zeros((data.points.shape[1], 3)) if targets is None else targets
    predicted = predicted_points(model, data.q, offsets)
    seen = np.all(np.isfinite(data.points), axis=2)
    return predicted[seen], data.points[seen]


def _row_index(data) -> np.ndarray:
    """The row of each point of :func:`_points` (M,)."""
    if data.poses is not None:
        return np.arange(len(data.q))
    seen = np.all(np.isfinite(data.points), axis=2)
    return np.broadcast_to(np.arange(len(data.q))[:, None], seen.shape)[seen]


def _angles(model: CpcModel, data) -> np.ndarray:
    """Rotation angle (N,) rad between predicted and measured tip orientations."""
    R = np.einsum("nji,njk->nik", model.fk(data.q)[:, :3, :3], data.poses[:, :3, :3])
    return np.linalg.norm(rotvecs_from_rotations(R), axis=1)


def _change(nominal: CpcModel, model: CpcModel, train) -> float:
    """RMS distance (m) between the tip origins the two models predict, over the train rows
    and CHANGE_SAMPLES seeded configurations uniform within the train rows' joint ranges."""
    q = np.asarray(train.q, dtype=float)
    low, high = q.min(axis=0), q.max(axis=0)
    drawn = np.random.default_rng(0).uniform(low, high, (CHANGE_SAMPLES, q.shape[1]))
    both = np.concatenate([q, drawn])
    d = nominal.fk(both)[:, :3, 3] - model.fk(both)[:, :3, 3]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


# --- a step over row order ----------------------------------------------------------------


def frame_step(
    predicted: np.ndarray, measured: np.ndarray, row: np.ndarray, sigma: float = 0.0
) -> tuple[int, float, float, float] | None:
    """Where the measurement frame moved: the first row k (0-based) of the split (each side
    keeping at least a tenth of the rows, and 5) for which separate rigid registrations of
    the ``measured`` points (M, 3) onto the ``predicted`` ones before and after k remove at
    least STEP_FRACTION of the sum of squares that one registration leaves (and more than
    STEP_CHI2 · ``sigma``², the position noise std, m); with that
    fraction, the turn (rad) and shift (m) between the two frames. None: no such row.
    ``row`` (M,): each point's row, non-decreasing. All splits at once, from prefix sums."""
    n_rows = int(row[-1]) + 1 if len(row) else 0
    least = max(5, n_rows // 10)
    if n_rows < 2 * least:
        return None
    sums = _prefix_moments(predicted, measured, row, n_rows)
    total = {k: v[-1] for k, v in sums.items()}
    whole = _registration_rss({k: v[None] for k, v in total.items()})[0]
    if not whole > 0.0:
        return None
    k = np.arange(least, n_rows - least + 1)
    split = np.empty(len(k))
    for i in range(0, len(k), SPLIT_BLOCK):  # by blocks of candidates: bounded memory
        before = {name: v[k[i : i + SPLIT_BLOCK]] for name, v in sums.items()}  # rows < k
        after = {name: total[name] - before[name] for name in sums}
        split[i : i + SPLIT_BLOCK] = _registration_rss(before) + _registration_rss(after)
    fraction = 1.0 - split / whole
    best = int(np.argmax(fraction))
    if fraction[best] < STEP_FRACTION or whole - split[best] <= STEP_CHI2 * sigma**2:
        return None
    at = int(k[best])
    a = row < at
    first = _register(measured[a], predicted[a])
    second = _register(measured[~a], predicted[~a])
    relative = invert_transforms(first) @ second
    turn = float(np.linalg.norm(rotvecs_from_rotations(relative[None, :3, :3])[0]))
    shift = float(np.linalg.norm(relative[:3, 3]))
    return at, float(fraction[best]), turn, shift


def _prefix_moments(a: np.ndarray, b: np.ndarray, row: np.ndarray, n_rows: int) -> dict:
    """Sums over the points of rows < k, for k = 0..n_rows: count, Σa, Σb, Σ a bᵀ, Σ|a|²+|b|²."""
    outer = np.einsum("mi,mj->mij", a, b).reshape(len(a), 9)
    per_row = {
        "n": np.bincount(row, minlength=n_rows).astype(float)[:, None],
        "a": np.stack([np.bincount(row, a[:, j], n_rows) for j in range(3)], axis=1),
        "b": np.stack([np.bincount(row, b[:, j], n_rows) for j in range(3)], axis=1),
        "ab": np.stack([np.bincount(row, outer[:, j], n_rows) for j in range(9)], axis=1),
        "ss": np.bincount(row, np.sum(a**2 + b**2, axis=1), n_rows)[:, None],
    }
    return {
        k: np.concatenate([np.zeros((1, v.shape[1])), np.cumsum(v, axis=0)])
        for k, v in per_row.items()
    }


def _registration_rss(m: dict) -> np.ndarray:
    """The sum of squares (S,) left by the best rigid motion of b onto a, from moments (S, …)."""
    n = np.maximum(m["n"][:, 0], 1.0)
    ma, mb = m["a"] / n[:, None], m["b"] / n[:, None]
    H = m["ab"].reshape(-1, 3, 3) - n[:, None, None] * np.einsum("si,sj->sij", ma, mb)
    centred = m["ss"][:, 0] - n * (np.sum(ma**2, axis=1) + np.sum(mb**2, axis=1))
    s = np.linalg.svd(H, compute_uv=False)
    sign = np.sign(np.linalg.det(H))
    s[:, 2] *= np.where(sign == 0, 1.0, sign)
    return np.maximum(centred - 2.0 * np.sum(s, axis=1), 0.0)


def _register(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The rigid motion T (4, 4) minimising Σ |T b − a|² (Kabsch)."""
    return base_from_tip_points(a, b)


# --- the usual mix-ups ----------------------------------------------------------------------


def _likely_cause(calibration, train, chain, figures: dict) -> str | None:
    """The mix-up under which the nominal URDF (base fitted) fits the rows MIX_UP_GAIN times
    better than as given, or the joint columns the file has beyond the tip; else None."""
    template = calibration.nominal
    given = _nominal_fit(template, train)
    best = None
    for text, candidate, model in mix_ups(train, template, chain):
        try:
            errors = _nominal_fit(model, candidate)
        except (ValueError, np.linalg.LinAlgError):
            continue
        gains = [g / max(e, 1e-12) for g, e in zip(given, errors) if g is not None]
        if max(gains) >= MIX_UP_GAIN and min(gains) >= 1.0:
            if best is None or errors[0] < best[1][0]:
                best = (text, errors)
    if best is not None:
        figures["mix_up"] = {"cause": best[0], "nominal_rms_mm": 1000.0 * best[1][0]}
        return f"{best[0]} (then the nominal URDF fits the rows to {1000 * best[1][0]:.3g} mm RMS)"
    beyond = _columns_beyond_tip(train, chain)
    if beyond:
        return (
            f"the file has columns for joint(s) {', '.join(beyond)} beyond the tip link "
            f"'{chain.tip}': the data measure a link further out (check --tip)"
        )
    return None


def _nominal_fit(model: CpcModel, data) -> tuple[float, float | None]:
    """RMS position error (m) and orientation error (rad, None for positions) of ``model``
    with only its base (and targets) fitted to ``data``."""
    base_T_tip = invert_transforms(model.world_T_joint1) @ model.fk(data.q)
    if data.poses is not None:
        fitted = replace(model, world_T_joint1=base_by_svd(data.poses, base_T_tip))
        tip = fitted.fk(data.q)
        position = np.linalg.norm(tip[:, :3, 3] - data.poses[:, :3, 3], axis=1)
        R = np.einsum("nji,njk->nik", tip[:, :3, :3], data.poses[:, :3, :3])
        angle = np.linalg.norm(rotvecs_from_rotations(R), axis=1)
        return float(np.sqrt(np.mean(position**2))), float(np.sqrt(np.mean(angle**2)))
    if data.tip_point:
        seen = np.all(np.isfinite(data.points[:, 0]), axis=1)
        base = base_from_tip_points(data.points[seen, 0], base_T_tip[seen, :3, 3])
        d = base_T_tip[seen, :3, 3] @ base[:3, :3].T + base[:3, 3] - data.points[seen, 0]
    else:
        base, targets = base_and_targets_from_points(data.points, base_T_tip)
        fitted = replace(model, world_T_joint1=base)
        predicted, measured = _points(fitted, data, targets)
        d = predicted - measured
    return float(np.sqrt(np.mean(np.sum(d**2, axis=-1)))), None


def mix_ups(train, model: CpcModel, chain=None) -> Iterator[tuple[str, object, CpcModel]]:
    """The usual mix-ups, undone on the rows: (what was mixed up, the rows as they would
    be, the nominal model to judge them with). Joint columns swapped; the quaternion order
    (w, x, y, z read as x, y, z, w, and the reverse); conjugated quaternions; rows shifted
    by one against the joints; one position axis or one joint column in another unit (mm
    against m, deg against rad); the other pose mode (--pose-of); another tip link reached
    through fixed joints."""
    q, n = np.asarray(train.q, float), train.q.shape[1]
    names = train.joint_names
    for i in range(n):
        for j in range(i + 1, n):
            swapped = q.copy()
            swapped[:, [i, j]] = q[:, [j, i]]
            yield (
                f"joint columns {names[i]} and {names[j]} are swapped",
                replace(train, q=swapped),
                model,
            )
    for i in range(n):
        factors = (1000.0, 0.001) if model.prismatic[i] else (180.0 / np.pi, np.pi / 180.0)
        wrong = ("mm", "m") if model.prismatic[i] else ("rad", "deg")
        for factor, unit in zip(factors, wrong):
            scaled = q.copy()
            scaled[:, i] *= factor
            yield (
                f"joint column {names[i]} is in {unit}, unlike the others (check --angle-unit / "
                "--length-unit)",
                replace(train, q=scaled),
                model,
            )
    for step, text in (
        (1, "the measurements lag the joints by one row"),
        (-1, "the joints lag the measurements by one row"),
    ):
        rows = np.arange(len(q) - 1)
        joints, measured = (rows, rows + 1) if step == 1 else (rows + 1, rows)
        shifted = train.select(measured)
        yield f"rows are shifted by one: {text}", replace(shifted, q=q[joints]), model
    if train.poses is not None:
        yield from _pose_mix_ups(train, model)
    else:
        for axis in range(3):
            for factor, unit in ((1000.0, "m"), (0.001, "mm")):
                points = train.points.copy()
                points[..., axis] *= factor
                yield (
                    f"the {'xyz'[axis]} column is in {unit}, unlike the other axes (check "
                    "--length-unit)",
                    replace(train, points=points),
                    model,
                )
    if chain is not None:
        yield from _tip_mix_ups(train, model, chain)


def _pose_mix_ups(train, model: CpcModel) -> Iterator[tuple[str, object, CpcModel]]:
    """Quaternion order and sign, position units per axis and the pose mode of pose rows."""
    from scipy.spatial.transform import Rotation

    camera = getattr(train, "pose_of", "tip-in-world") == "world-in-tip"
    raw = invert_transforms(train.poses) if camera else train.poses  # as the file held them

    def rows(poses: np.ndarray, flip: bool = False):
        inverted = camera != flip
        return replace(train, poses=invert_transforms(poses) if inverted else poses)

    read = Rotation.from_matrix(raw[:, :3, :3]).as_quat()  # x, y, z, w as read
    for order, text in (
        ([1, 2, 3, 0], "the quaternion is written w, x, y, z (the columns need qx, qy, qz, qw)"),
        ([3, 0, 1, 2], "the quaternion columns hold x, y, z, w in another order"),
    ):
        fixed = raw.copy()
        fixed[:, :3, :3] = Rotation.from_quat(read[:, order]).as_matrix()
        yield text, rows(fixed), model
    conjugate = raw.copy()
    conjugate[:, :3, :3] = np.transpose(raw[:, :3, :3], (0, 2, 1))
    yield "the quaternions are conjugated (inverse rotations)", rows(conjugate), model
    for axis in range(3):
        for factor, unit in ((1000.0, "m"), (0.001, "mm")):
            scaled = raw.copy()
            scaled[:, axis, 3] *= factor
            yield (
                f"the {'xyz'[axis]} column is in {unit}, unlike the other axes (check "
                "--length-unit)",
                rows(scaled),
                model,
            )
    other = "tip-in-world" if camera else "world-in-tip"
    flipped = replace(rows(raw, flip=True), pose_of=other)
    yield f"the rows are {other} poses: pass --pose-of {other}", flipped, model


def _tip_mix_ups(train, model: CpcModel, chain) -> Iterator[tuple[str, object, CpcModel]]:
    """Other tip links of the URDF with the same actuated joints (fixed joints apart)."""
    from urdfcal.errors import UrdfcalError
    from urdfcal.robot.chain import load_chain

    if chain.document is None:
        return
    for link in chain.urdf.robot.links:
        if link.name == chain.tip:
            continue
        try:
            other = load_chain(chain.document, base=chain.base, tip=link.name)
        except UrdfcalError:
            continue
        if other.names != chain.names:
            continue
        candidate = CpcModel.from_chain(other)
        yield (
            f"the data measure link '{link.name}', not '{chain.tip}' (pass --tip {link.name})",
            train,
            candidate,
        )


def _columns_beyond_tip(train, chain) -> list[str]:
    """The ignored columns that name movable joints of the URDF."""
    if chain is None or chain.urdf is None:
        return []
    movable = {j.name for j in chain.urdf.robot.joints if j.type != "fixed"}
    return [c for c in getattr(train, "ignored_columns", ()) if c in movable]
