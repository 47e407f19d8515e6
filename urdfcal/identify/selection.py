"""How much of the model the train rows can support (``fit --model auto``), decided on the
train rows alone.

- **Prior strengths by evidence.** On the problem linearised at the starting (nominal)
  model, the noise stds and one prior std per kind of link parameter (lengths, angles; see
  :mod:`urdfcal.identify.prior`) maximise the marginal likelihood (evidence) of the data,
  the base and the targets under a flat prior (MacKay 1992). When the data determine the
  link parameters so well that the best prior shrinks them by less than
  ``NEGLIGIBLE_SHRINKAGE`` on average, the complete minimal set is fitted without prior.
- **Compliance by BIC.** Joints whose gravity load changes by more than
  :data:`~urdfcal.identify.compliance.MIN_TORQUE_NM` over the train rows get a compliance
  term when it lowers the Bayesian information criterion of the fit by more than
  ``BIC_MARGIN`` ("very strong" evidence on the Kass & Raftery scale); terms whose
  coefficient comes out negative (not physical) are dropped one by one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg
import scipy.optimize
from scipy.linalg import lapack

from urdfcal.identify.jacobian import Observations, evaluate
from urdfcal.identify.parameters import Layout, blocks_for, fixed_tip_origin, target_basis
from urdfcal.identify.prior import Prior, prior_kinds
from urdfcal.model.cpc import CpcModel

__all__ = ["BIC_MARGIN", "EvidencePrior", "bic", "evidence_of", "evidence_prior", "screen_bic"]

#: Mean shrinkage of the link parameters below which the prior is dropped (fraction).
NEGLIGIBLE_SHRINKAGE = 0.1
#: A compliance term must lower the BIC by more than this.
BIC_MARGIN = 10.0
#: Bounds of the noise and prior stds searched, as factors of the starting values.
SEARCH_DECADES = 6.0


@dataclass(frozen=True)
class EvidencePrior:
    """The evidence-optimal prior: ``prior`` (None when negligible), the log evidence at the
    optimum, the mean ``shrinkage`` of the link parameters, and ``effective`` (the number of
    link parameters the data determine, of ``n_link``)."""

    prior: Prior | None
    stds: dict[str, float]
    log_evidence: float
    shrinkage: float
    effective: float
    n_link: int


def evidence_prior(model: CpcModel, data, targets: np.ndarray | None) -> EvidencePrior:
    """Prior strengths for the complete minimal set at ``model`` (with its base fitted to
    ``data``; ``targets`` (K, 3) the nominal target offsets for point data), by maximising
    the evidence of the problem linearised there."""
    sigma0 = np.full(len(Observations.from_data(data).groups()), 1e-3)
    obs, layout, z, J = _linearised(model, data, targets, "all", sigma0)
    kinds = prior_kinds(layout.blocks, model) + [None] * (layout.size - layout.n_xi)
    return evidence_of(z, J, obs.groups(), kinds)


def evidence_of(
    z: np.ndarray, J: np.ndarray, groups: list[slice], kinds: list[str | None]
) -> EvidencePrior:
    """:func:`evidence_prior` of any linearised problem: residuals ``z`` (m,) and Jacobian
    ``J`` (m, P) whitened by 1e-3 (m, rad) per noise group (``groups``, slices of z) at
    the start, ``kinds[p]`` the prior kind of parameter p (None: no prior, e.g. the base)."""
    names = sorted({k for k in kinds if k is not None})
    columns = {k: np.array([c == k for c in kinds]) for k in names}
    prior_cols = np.array([k is not None for k in kinds])
    y = -z
    P = J.shape[1]
    # parameter units: 1 mm and 1 mrad start; J is per m / rad, so the prior starts at 1e-3
    start = np.concatenate([np.zeros(len(groups)), np.full(len(names), math.log(1e-3))])

    grams = [(J[g].T @ J[g], J[g].T @ y[g], float(y[g] @ y[g])) for g in groups]
    n = np.array([g.stop - g.start for g in groups])
    jitter = 1e-12 * np.eye(P)

    def solve(params):
        s2 = np.exp(2.0 * params[: len(groups)])
        lam = np.zeros(P)
        for k, name in enumerate(names):
            lam[columns[name]] = math.exp(-2.0 * params[len(groups) + k])
        JJ = sum(A / v for (A, _, _), v in zip(grams, s2))  # JwᵀJw of the whitened problem
        Jy = sum(b / v for (_, b, _), v in zip(grams, s2))
        # A = JwᵀJw + Λ, scaled to unit diagonal for a stable Cholesky factor
        d = np.sqrt(np.diag(JJ) + lam)
        d[d == 0.0] = 1.0
        A = (JJ + np.diag(lam)) / np.outer(d, d)
        try:
            L = np.linalg.cholesky(A + jitter)
        except np.linalg.LinAlgError:
            return 1e300, None, None, lam, d
        x = lapack.dpotrs(L, Jy / d, lower=True)[0] / d  # scipy's cho_solve, without its checks
        rr = sum((c - 2.0 * x @ b + x @ A_g @ x) / v for (A_g, b, c), v in zip(grams, s2))
        logdet = 2.0 * float(np.sum(np.log(np.diag(L)))) + 2.0 * float(np.sum(np.log(d)))
        value = (
            float(rr + x @ (lam * x))
            + logdet
            + float(np.sum(n * np.log(s2)))
            - float(np.sum(np.log(lam[prior_cols])))
        )
        return value, x, L, lam, d

    width = SEARCH_DECADES * math.log(10.0)
    bounds = [(v - width, v + width) for v in start]
    found = scipy.optimize.minimize(lambda p: solve(p)[0], start, method="L-BFGS-B", bounds=bounds)
    value, _, L, lam, d = solve(found.x)
    inverse = scipy.linalg.cho_solve((L, True), np.eye(P)) / np.outer(d, d)
    shrink = lam * np.diag(inverse)  # per parameter, 0 (free) to 1 (prior only)
    n_link = int(prior_cols.sum())
    effective = float(n_link - shrink[prior_cols].sum())
    stds = {name: math.exp(found.x[len(groups) + k]) for k, name in enumerate(names)}
    mean_shrinkage = float(shrink[prior_cols].mean()) if n_link else 0.0
    prior = None
    if mean_shrinkage >= NEGLIGIBLE_SHRINKAGE:
        prior = Prior(length_m=stds.get("length"), angle_rad=stds.get("angle"))
    return EvidencePrior(prior, stds, -0.5 * value, mean_shrinkage, effective, n_link)


def bic(result, parameters: float | None = None) -> float:
    """The Bayesian information criterion of a :class:`RefineResult`: Σ_g n_g log(RSS_g/n_g)
    + k log n over its noise groups, k its effective number of parameters (or
    ``parameters``), n the residual count."""
    n = np.array(result.residual_counts, dtype=float)
    rss = np.maximum(np.array(result.residual_ss), 1e-300)
    k = result.effective_parameters if parameters is None else parameters
    return float(np.sum(n * np.log(rss / n)) + k * math.log(n.sum()))


def screen_bic(
    model: CpcModel,
    data,
    targets: np.ndarray | None,
    free,
    sigma: np.ndarray,
    compliance: tuple[tuple[int, ...], np.ndarray] | None = None,
) -> tuple[float, np.ndarray]:
    """The BIC of ``free`` (and a compliance term: joints, regressors (N, k)) after one
    Gauss-Newton step from ``model`` with the noise stds ``sigma`` (m, rad), and the
    compliance coefficients of that step: a cheap stand-in for a full fit when comparing
    models near their optimum (one Jacobian, two residual evaluations). The layout follows
    :func:`~urdfcal.identify.least_squares.refine`'s."""
    obs, layout, z, J = _linearised(model, data, targets, free, sigma, compliance)
    joints = layout.compliant
    step, _, rank, _ = np.linalg.lstsq(J, -z, rcond=None)
    z = evaluate(layout, obs, step, sigma, jacobian=False)
    groups = obs.groups()
    n = np.array([g.stop - g.start for g in groups], dtype=float)
    rss = np.array([np.sum((z[g] * s) ** 2) for g, s in zip(groups, sigma)])
    value = float(np.sum(n * np.log(np.maximum(rss, 1e-300) / n)) + rank * math.log(n.sum()))
    return value, step[layout.size - len(joints) :]


def _linearised(model: CpcModel, data, targets, free, sigma, compliance=None):
    """(observations, layout, z, J) of ``data`` at ``model`` for the parameters ``free``
    (and a compliance term: joints, regressors (N, k)), laid out as
    :func:`~urdfcal.identify.least_squares.refine` lays them out: point targets free less
    the last joint's gauge for the complete set, none for a plain tip on the last axis."""
    obs = Observations.from_data(data)
    joints: tuple[int, ...] = ()
    if compliance is not None:
        joints = tuple(compliance[0])
        obs = replace(obs, torques=np.asarray(compliance[1], float).reshape(len(obs.q), -1))
    blocks = blocks_for(model, obs.pose, free)
    extra = dict(compliant=joints, compliance=np.zeros(len(joints)))
    if obs.pose:
        layout = Layout(model, blocks, None, None, **extra)
    else:
        start = np.zeros((obs.n_targets, 3)) if targets is None else np.asarray(targets, float)
        if getattr(data, "tip_point", False) and fixed_tip_origin(model):
            basis = np.zeros((3, 0))
        else:
            whole = isinstance(free, str) and free == "all"
            basis = target_basis(model, start, whole or model.n == 1)
        layout = Layout(model, blocks, start, basis, **extra)
    z, J = evaluate(layout, obs, np.zeros(layout.size), sigma)
    return obs, layout, z, np.asarray(J)
