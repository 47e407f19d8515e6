"""A robust start for ``--drop-outliers``: which rows are gross outliers, before any fit.

The nominal model's base is registered to random minimal subsets of rows (a consensus
sample, as RANSAC; scored by the median error over all rows, as least median of squares),
so that up to half of the rows may be gross outliers. Rows within CONSENSUS_FACTOR times
the best registration's median error are kept. Frames: the measurement (world) frame, m;
angles rad.
"""

from __future__ import annotations

import numpy as np
import scipy.special

from urdfcal.identify.closed_form import base_by_svd
from urdfcal.identify.registration import base_from_tip_points
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import invert_transforms, rotvecs_from_rotations
from urdfcal.report.residuals import predicted_points

#: Random subsets tried (seeded): with 40 % outliers, a 3-row subset is clean with
#: probability 0.216, so all 64 miss with probability 2e-7.
SAMPLES = 64
#: Above this many rows, the subsets are drawn from and scored on a seeded sample of rows.
SCORE_ROWS = 2000
#: Rows per subset: the fewest that fix a base from tip positions (3 points).
SUBSET = 3
#: A row is kept when its error under the best registration is at most this many times the
#: median error (the nominal URDF's error on a clean row is its typical size).
CONSENSUS_FACTOR = 3.0


def consensus_rows(model: CpcModel, data, seed: int = 0) -> np.ndarray:
    """(N,) bool: the rows of ``data`` (pose or tip-position rows; target rows are all kept)
    that agree with the best base registration of ``model`` to random SUBSET-row subsets;
    the error of a pose row counts the orientation error times the reach (m)."""
    n = len(data.q)
    if n < 2 * SUBSET or (data.poses is None and not data.tip_point):
        return np.ones(n, bool)
    joint1_T_tip = invert_transforms(model.world_T_joint1) @ model.fk(data.q)
    rng = np.random.default_rng(seed)
    if data.poses is not None:
        seen = np.ones(n, bool)
    else:
        seen = np.all(np.isfinite(data.points[:, 0]), axis=1)
    rows = np.flatnonzero(seen)
    if len(rows) < 2 * SUBSET:
        return np.ones(n, bool)
    reach = float(np.max(np.linalg.norm(joint1_T_tip[:, :3, 3], axis=1)))
    if len(rows) > SCORE_ROWS:  # subsets are drawn and scored on a seeded sample of rows
        rows = np.sort(rng.choice(rows, SCORE_ROWS, replace=False))
    best, best_score = None, np.inf
    for _ in range(SAMPLES):
        subset = rng.choice(rows, SUBSET, replace=False)
        try:
            base = _register(data, joint1_T_tip, subset)
        except np.linalg.LinAlgError:
            continue
        errors = _errors(data, joint1_T_tip[rows], base, reach, rows)
        score = float(np.median(errors))
        if score < best_score:
            best, best_score = base, score
    if best is None:
        return np.ones(n, bool)
    errors = _errors(data, joint1_T_tip, best, reach)
    keep = seen & (errors <= CONSENSUS_FACTOR * best_score)
    if keep.sum() >= 2 * SUBSET:  # once more, registered to every kept row
        base = _register(data, joint1_T_tip, np.flatnonzero(keep))
        errors = _errors(data, joint1_T_tip, base, reach)
        keep = seen & (errors <= CONSENSUS_FACTOR * float(np.median(errors[keep])))
    return keep


def _register(data, joint1_T_tip: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """world_T_joint1 (4, 4) fitted to ``rows``: SVD for poses, Kabsch for tip points."""
    if data.poses is not None:
        return base_by_svd(data.poses[rows], joint1_T_tip[rows])
    return base_from_tip_points(data.points[rows, 0], joint1_T_tip[rows, :3, 3])


def _errors(
    data, joint1_T_tip: np.ndarray, base: np.ndarray, reach: float, rows=slice(None)
) -> np.ndarray:
    """m: the position error (plus reach × orientation error for poses) under the base
    ``base`` of the ``rows`` of ``data`` (``joint1_T_tip`` already of those rows); NaN for
    an unseen point."""
    predicted = base @ joint1_T_tip
    if data.poses is None:
        return np.linalg.norm(predicted[:, :3, 3] - data.points[rows, 0], axis=1)
    measured = data.poses[rows]
    position = np.linalg.norm(predicted[:, :3, 3] - measured[:, :3, 3], axis=1)
    R = np.einsum("nji,njk->nik", predicted[:, :3, :3], measured[:, :3, :3])
    angle = np.linalg.norm(rotvecs_from_rotations(R), axis=1)
    return np.hypot(position, reach * angle)


def row_outliers(calibration, data) -> np.ndarray:
    """(N,) the normalised residual sqrt(χ²/dof) of every row of ``data`` under a tracker
    :class:`~urdfcal.identify.calibrate.Calibration`, with the noise stds its fit estimated (the
    position std the RMS of a camera's three), on a robust scale (:func:`_robustly_scaled`):
    rows above the outlier threshold are outliers."""
    refinement = calibration.refinement
    rows = data
    model = calibration.model
    sigma_p = refinement.sigma_mm / 1000.0
    if data.poses is not None:
        tip = model.fk(rows.q)
        dp = np.sum((tip[:, :3, 3] - data.poses[:, :3, 3]) ** 2, axis=1) / sigma_p**2
        R = np.einsum("nji,njk->nik", tip[:, :3, :3], data.poses[:, :3, :3])
        dr = np.sum(rotvecs_from_rotations(R) ** 2, axis=1) / np.radians(refinement.sigma_deg) ** 2
        return _robustly_scaled(dp + dr, np.full(len(dp), 6))
    targets = calibration.targets
    offsets = np.zeros((data.points.shape[1], 3)) if targets is None else targets
    d = np.sum((predicted_points(model, rows.q, offsets) - data.points) ** 2, axis=2)
    seen = np.isfinite(d)
    chi2 = np.where(seen, d, 0.0).sum(axis=1) / sigma_p**2
    return _robustly_scaled(chi2, 3 * seen.sum(axis=1))


def _robustly_scaled(chi2: np.ndarray, dof: np.ndarray) -> np.ndarray:
    """sqrt(χ²/dof) per row, divided by the median row's value over its expectation for
    normal noise when that is below 1 (outliers in the fit inflated its stds), as
    :func:`~urdfcal.identify.diagnostics.outlier_rows` does."""
    value = np.sqrt(chi2 / np.maximum(dof, 1))
    seen = dof > 0
    if not seen.any():
        return value
    typical = np.sqrt(scipy.special.chdtri(dof[seen], 0.5) / dof[seen])
    scale = float(np.median(value[seen] / typical))
    return value / max(scale, 1e-12) if scale < 1.0 else value
