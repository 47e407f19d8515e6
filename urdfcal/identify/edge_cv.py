"""Range-edge cross-validation: how a model extrapolates beyond the train postures, model
error included, measured on the train rows alone.

A covariance (the evidence, a predicted error over the joint limits) assumes the model is
right; leave-one-posture-out holds out postures inside the train ranges. Edge folds hold out
the train postures at the edges of one joint's train range instead: for each joint and side,
the rows whose value lies in the outer ``EDGE_FRACTION`` of the joint's train range. Each
candidate model is fitted to the other rows and scored by the RMS 3-D position error of the
held-out rows (tip position or every target, m). Everything runs on the problem linearised
at the registered nominal model (one Jacobian; each fold and candidate a small least
squares), with the noise groups weighted by the complete fit's residual stds.

A candidate is a set of fixed link parameter columns (held at the nominal) and a prior
precision per column (1/std², 1/m² or 1/rad²; zero: free). :func:`edge_choice` scores the
complete set, the evidence-optimal prior and physically scaled priors (``PRIOR_SCALES`` ×
5 mm / 1°), and keeps a prior only when its score is lower than the complete set's by more
than ``EDGE_GAIN``: where the data cover the ranges the complete set extrapolates as well
as any prior (a few per cent either way), while a model that absorbs model error into
parameters it sees through a narrow range loses far more at the edges.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from urdfcal.identify.observations import Observations
from urdfcal.identify.prior import Prior, prior_kinds
from urdfcal.identify.selection import SIGMA0, linearised
from urdfcal.model.cpc import CpcModel

__all__ = [
    "EDGE_FRACTION",
    "EDGE_GAIN",
    "MIN_FOLD_ROWS",
    "PRIOR_SCALES",
    "Candidate",
    "EdgeChoice",
    "EdgeProblem",
    "edge_choice",
    "edge_folds",
    "edge_problem",
]

#: The outer fraction of a joint's train range that an edge fold holds out.
EDGE_FRACTION = 0.2
#: An edge fold holds out at least this many rows, and leaves at least this fraction.
MIN_FOLD_ROWS = 3
MIN_KEPT = 0.6
#: A prior replaces the complete set only when its edge score is lower by this fraction.
EDGE_GAIN = 0.2
#: The physically scaled priors: these factors times (UNIT_LENGTH_M, UNIT_ANGLE_RAD).
PRIOR_SCALES = (0.1, 0.3, 1.0)
UNIT_LENGTH_M = 5e-3
UNIT_ANGLE_RAD = math.radians(1.0)


@dataclass(frozen=True)
class Candidate:
    """One model: ``name``, the link columns held at the nominal (``fixed``, bool (P,)) and
    the prior precisions (``precision`` (P,), 1/m² or 1/rad²)."""

    name: str
    fixed: np.ndarray
    precision: np.ndarray


def edge_folds(q: np.ndarray, fraction: float = EDGE_FRACTION) -> list[np.ndarray]:
    """The held-out row masks (N,) bool: per joint of ``q`` (N, n) and side, the rows in the
    outer ``fraction`` of its train range; folds holding out fewer than MIN_FOLD_ROWS rows
    or more than 1 − MIN_KEPT of them are left out, and so are duplicates."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    lo, hi = q.min(axis=0), q.max(axis=0)
    width = hi - lo
    folds: list[np.ndarray] = []
    seen: set[bytes] = set()
    for j in np.flatnonzero(width > 0):
        for mask in (
            q[:, j] <= lo[j] + fraction * width[j],
            q[:, j] >= hi[j] - fraction * width[j],
        ):
            key = np.packbits(mask).tobytes()
            if MIN_FOLD_ROWS <= mask.sum() <= (1.0 - MIN_KEPT) * len(q) and key not in seen:
                seen.add(key)
                folds.append(mask)
    return folds


@dataclass(frozen=True)
class EdgeProblem:
    """The linearised problem: residuals ``z`` (m,) and Jacobian ``J`` (m, P), whitened by
    ``scale`` (m,) (the residual units: z·scale is m or rad), the data row of each residual
    (``rows``), and which residuals are positions (``position``, bool (m,))."""

    z: np.ndarray
    J: np.ndarray
    scale: np.ndarray
    rows: np.ndarray
    position: np.ndarray

    def step(self, keep: np.ndarray, candidate: Candidate) -> np.ndarray:
        """The candidate's least-squares step (P,) on the residuals ``keep`` (bool (m,))."""
        free = ~candidate.fixed
        J = self.J[keep][:, free]
        A = J.T @ J + np.diag(candidate.precision[free])
        b = -J.T @ self.z[keep]
        x = np.zeros(self.J.shape[1])
        x[free] = np.linalg.lstsq(A, b, rcond=1e-12)[0]
        return x

    def fold_errors(self, fold: np.ndarray, candidate: Candidate) -> np.ndarray:
        """The held-out position residuals (m) of the fold (bool (N,) rows held out)."""
        out = fold[self.rows]
        x = self.step(~out, candidate)
        test = out & self.position
        return (self.z[test] + self.J[test] @ x) * self.scale[test]

    def score(self, folds: list[np.ndarray], candidate: Candidate) -> float:
        """The RMS 3-D position error (m) of the held-out rows over every fold."""
        errors = np.concatenate([self.fold_errors(f, candidate) for f in folds])
        return float(np.sqrt(3.0 * np.mean(errors**2)))


@dataclass(frozen=True)
class EdgeChoice:
    """The edge-CV's verdict: ``prior`` (None: the complete set), the ``chosen`` candidate's
    name, every candidate's score (RMS 3-D position error of the held-out edge rows, mm) and
    the number of folds."""

    prior: Prior | None
    chosen: str
    scores_mm: dict[str, float]
    folds: int


def edge_problem(
    model: CpcModel, data, targets: np.ndarray | None
) -> tuple[EdgeProblem, list[str | None]] | None:
    """The complete set's problem linearised at ``model`` (``targets`` (K, 3) the nominal
    target offsets of point data), each noise group whitened by the complete fit's residual
    RMS, and the prior kind of each column; None for camera rows (their positions are in
    the camera frame)."""
    obs = Observations.from_data(data)
    if obs.camera:
        return None
    groups = obs.groups()
    obs, layout, z, J = linearised(model, data, targets, "all", np.full(len(groups), SIGMA0))
    r = z + J @ np.linalg.lstsq(J, -z, rcond=1e-12)[0]
    scale, position = np.empty(len(z)), np.zeros(len(z), dtype=bool)
    for k, g in enumerate(groups):
        s = max(math.sqrt(float(np.mean(r[g] ** 2))), 1e-12)
        z[g], J[g], scale[g], position[g] = z[g] / s, J[g] / s, SIGMA0 * s, k == 0
    kinds = prior_kinds(layout.blocks, model) + [None] * (layout.size - layout.n_xi)
    return EdgeProblem(z, J, scale, obs.residual_rows(), position), kinds


def _candidates(kinds: list[str | None], evidence: Prior | None) -> dict[str, Prior | None]:
    """The priors tried, by name: none (the complete set), the evidence's, the scaled ones."""
    out: dict[str, Prior | None] = {"complete": None}
    if evidence is not None and evidence.active:
        out["evidence"] = evidence
    for s in PRIOR_SCALES:
        name = f"{1000 * s * UNIT_LENGTH_M:g} mm / {math.degrees(s * UNIT_ANGLE_RAD):g} deg"
        out[name] = Prior(length_m=s * UNIT_LENGTH_M, angle_rad=s * UNIT_ANGLE_RAD)
    return out


def _candidate(kinds: list[str | None], prior: Prior | None) -> Candidate:
    """The linearised problem's candidate of ``prior`` (columns per m or rad, residuals
    whitened by their noise std: precisions 1/std²)."""
    precision = np.zeros(len(kinds))
    if prior is not None:
        stds = prior.stds()
        for p, kind in enumerate(kinds):
            if kind is not None and math.isfinite(stds[kind]):
                precision[p] = 1.0 / stds[kind] ** 2
    return Candidate("", np.zeros(len(kinds), dtype=bool), precision)


def edge_choice(
    model: CpcModel, data, targets: np.ndarray | None, evidence: Prior | None = None
) -> EdgeChoice | None:
    """The edge-CV's choice among the complete set, ``evidence`` (the evidence-optimal
    prior) and the scaled priors for ``data`` at ``model``; None when there are no two folds
    or for camera rows."""
    folds = edge_folds(data.q, EDGE_FRACTION)
    built = None if len(folds) < 2 else edge_problem(model, data, targets)
    if built is None:
        return None
    problem, kinds = built
    priors = _candidates(kinds, evidence)
    scores = {n: 1000.0 * problem.score(folds, _candidate(kinds, p)) for n, p in priors.items()}
    best = min(scores, key=lambda n: scores[n])
    if not scores[best] < (1.0 - EDGE_GAIN) * scores["complete"]:
        best = "complete"
    return EdgeChoice(priors[best], best, scores, len(folds))
