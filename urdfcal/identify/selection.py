"""How much of the model the train rows can support (``fit --model auto``), decided on the
train rows alone.

- **Prior strengths by evidence.** On the problem linearised at the starting (nominal)
  model, the noise stds and one prior std per kind of link parameter (lengths, angles; see
  :mod:`urdfcal.identify.prior`) maximise the marginal likelihood (evidence) of the data,
  the base and the targets under a flat prior (MacKay 1992). When the data determine the
  link parameters so well that the best prior shrinks them by less than
  ``NEGLIGIBLE_SHRINKAGE`` on average, the complete minimal set is fitted without prior,
  unless the prior lowers the predicted error over the joint limits (the posterior
  covariance against the complete set's, propagated to configurations drawn within the
  limits) by more than ``LIMITS_GAIN``: a parameter the train rows see only through a
  narrow range can matter far outside it, where a few poorly determined directions weigh
  little in the mean shrinkage.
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

__all__ = [
    "BIC_MARGIN",
    "LIMITS_GAIN",
    "NEGLIGIBLE_SHRINKAGE",
    "EvidencePrior",
    "bic",
    "evidence_of",
    "evidence_prior",
    "screen_bic",
]

#: Mean shrinkage of the link parameters below which the prior is dropped (fraction)...
NEGLIGIBLE_SHRINKAGE = 0.1
#: ... unless it lowers the predicted RMS error over the joint limits by more than this
#: fraction.
LIMITS_GAIN = 0.10
#: A compliance term must lower the BIC by more than this.
BIC_MARGIN = 10.0
#: Bounds of the noise and prior stds searched, as factors of the starting values.
SEARCH_DECADES = 6.0


@dataclass(frozen=True)
class EvidencePrior:
    """The evidence-optimal prior: ``prior`` (None when negligible), the log evidence at the
    optimum, the mean ``shrinkage`` of the link parameters, ``effective`` (the number of
    link parameters the data determine, of ``n_link``), and the predicted RMS 3-D position
    error over the joint limits (mm) with the prior (``limits_prior_mm``, the posterior's) and
    without (``limits_plain_mm``, the complete set's), and the prior's unbiased estimate
    that assumes no prior (``limits_unbiased_mm``); NaN when no configurations were given."""

    prior: Prior | None
    stds: dict[str, float]
    log_evidence: float
    shrinkage: float
    effective: float
    n_link: int
    limits_prior_mm: float = math.nan
    limits_plain_mm: float = math.nan
    limits_unbiased_mm: float = math.nan

    @property
    def for_limits(self) -> bool:
        """Whether the prior is kept for the joint limits alone (its mean shrinkage is
        negligible, but it lowers the predicted error over the limits by over LIMITS_GAIN)."""
        return self.prior is not None and self.shrinkage < NEGLIGIBLE_SHRINKAGE


@dataclass(frozen=True)
class _Evidence:
    """The linearised problem of :func:`evidence_prior`: its Gram matrices per noise group
    (of the Jacobian whitened by 1 mm / 1 mrad), the prior's kinds and columns."""

    grams: list[tuple[np.ndarray, np.ndarray, float]]
    n: np.ndarray
    names: list[str]
    columns: dict[str, np.ndarray]
    prior_cols: np.ndarray

    def solve(self, params: np.ndarray):
        """(−2 log evidence, x, L, λ, d) at ``params`` (log noise scales per group, then log
        prior stds per kind): the MAP step x, the Cholesky factor L of the posterior
        precision A = JwᵀJw + Λ scaled by d to a unit diagonal."""
        k = len(self.grams)
        s2 = np.exp(2.0 * params[:k])
        P = self.grams[0][0].shape[0]
        lam = np.zeros(P)
        for j, name in enumerate(self.names):
            lam[self.columns[name]] = math.exp(-2.0 * params[k + j])
        JJ = sum(A / v for (A, _, _), v in zip(self.grams, s2))  # JwᵀJw, whitened problem
        Jy = sum(b / v for (_, b, _), v in zip(self.grams, s2))
        d = np.sqrt(np.diag(JJ) + lam)
        d[d == 0.0] = 1.0
        A = (JJ + np.diag(lam)) / np.outer(d, d)
        try:
            L = np.linalg.cholesky(A + 1e-12 * np.eye(P))
        except np.linalg.LinAlgError:
            return 1e300, None, None, lam, d
        x = lapack.dpotrs(L, Jy / d, lower=True)[0] / d  # scipy's cho_solve, without its checks
        rr = sum((c - 2.0 * x @ b + x @ A_g @ x) / v for (A_g, b, c), v in zip(self.grams, s2))
        logdet = 2.0 * float(np.sum(np.log(np.diag(L)))) + 2.0 * float(np.sum(np.log(d)))
        value = (
            float(rr + x @ (lam * x))
            + logdet
            + float(np.sum(self.n * np.log(s2)))
            - float(np.sum(np.log(lam[self.prior_cols])))
        )
        return value, x, L, lam, d

    def value_and_gradient(self, params: np.ndarray) -> tuple[float, np.ndarray]:
        """(−2 log evidence, its gradient) at ``params``. x minimises the data and prior
        terms, so their derivatives are the partial ones at fixed x; with Σ = A⁻¹, a noise
        scale's (s² = e^{2p}) is 2n − 2(r + tr(Σ Aᵍ))/s², r its group's squared residuals,
        and a prior std's (λ = e^{−2p} on its columns) Σᵢ 2 − 2λ(xᵢ² + Σᵢᵢ)."""
        value, x, L, lam, d = self.solve(params)
        gradient = np.zeros_like(params)
        if L is None:
            return value, gradient
        k = len(self.grams)
        s2 = np.exp(2.0 * params[:k])
        cov = scipy.linalg.cho_solve((L, True), np.eye(len(lam))) / np.outer(d, d)
        for g, ((A_g, b, c), v) in enumerate(zip(self.grams, s2)):
            r = c - 2.0 * x @ b + x @ A_g @ x
            gradient[g] = 2.0 * self.n[g] - 2.0 * (r + float(np.sum(cov * A_g))) / v
        for j, name in enumerate(self.names):
            cols = self.columns[name]
            terms = lam[cols] * (x[cols] ** 2 + np.diag(cov)[cols])
            gradient[k + j] = float(np.sum(2.0 - 2.0 * terms))
        return value, gradient

    def score(self, params: np.ndarray) -> np.ndarray:
        """JᵀWy of the data (per m, rad) with the noise scales of ``params``."""
        s2 = np.exp(2.0 * params[: len(self.grams)])
        return sum(b / v for (_, b, _), v in zip(self.grams, s2))

    def information(self, params: np.ndarray) -> np.ndarray:
        """JᵀWJ of the data (per m², rad²) with the noise scales of ``params``."""
        s2 = np.exp(2.0 * params[: len(self.grams)])
        return sum(A / v for (A, _, _), v in zip(self.grams, s2))


#: The noise std (m, rad) the evidence's Jacobian is whitened with (its start).
SIGMA0 = 1e-3


def evidence_prior(
    model: CpcModel, data, targets: np.ndarray | None, q_limits: np.ndarray | None = None
) -> EvidencePrior:
    """Prior strengths for the complete minimal set at ``model`` (with its base fitted to
    ``data``; ``targets`` (K, 3) the nominal target offsets for point data), by maximising
    the evidence of the problem linearised there; with ``q_limits`` (M, n) configurations
    within the joint limits (rad, m), the predicted error there with and without it."""
    sigma0 = np.full(len(Observations.from_data(data).groups()), SIGMA0)
    obs, layout, z, J = _linearised(model, data, targets, "all", sigma0)
    kinds = prior_kinds(layout.blocks, model) + [None] * (layout.size - layout.n_xi)
    G = None if q_limits is None else _position_jacobian(layout, obs, q_limits)
    return evidence_of(z, J, obs.groups(), kinds, G)


def evidence_of(
    z: np.ndarray,
    J: np.ndarray,
    groups: list[slice],
    kinds: list[str | None],
    G: np.ndarray | None = None,
) -> EvidencePrior:
    """:func:`evidence_prior` of any linearised problem: residuals ``z`` (m,) and Jacobian
    ``J`` (m, P) whitened by SIGMA0 (m, rad) per noise group (``groups``, slices of z) at
    the start, ``kinds[p]`` the prior kind of parameter p (None: no prior, e.g. the base);
    ``G`` (3·M, P), m per parameter: positions over the joint limits, for the predicted
    error there (:func:`_position_jacobian`)."""
    names = sorted({k for k in kinds if k is not None})
    y = -z
    problem = _Evidence(
        [(J[g].T @ J[g], J[g].T @ y[g], float(y[g] @ y[g])) for g in groups],
        np.array([g.stop - g.start for g in groups]),
        names,
        {k: np.array([c == k for c in kinds]) for k in names},
        np.array([k is not None for k in kinds]),
    )
    # parameter units: 1 mm and 1 mrad start; J is per m / rad, so the prior starts at 1e-3
    start = np.concatenate([np.zeros(len(groups)), np.full(len(names), math.log(1e-3))])
    width = SEARCH_DECADES * math.log(10.0)
    bounds = [(v - width, v + width) for v in start]
    found = scipy.optimize.minimize(
        problem.value_and_gradient, start, jac=True, method="L-BFGS-B", bounds=bounds
    )
    value, _, L, lam, d = problem.solve(found.x)
    posterior = scipy.linalg.cho_solve((L, True), np.eye(len(lam))) / np.outer(d, d)
    shrink = lam * np.diag(posterior)  # per parameter, 0 (free) to 1 (prior only)
    prior_cols = problem.prior_cols
    n_link = int(prior_cols.sum())
    effective = float(n_link - shrink[prior_cols].sum())
    stds = {name: math.exp(found.x[len(groups) + k]) for k, name in enumerate(names)}
    mean_shrinkage = float(shrink[prior_cols].mean()) if n_link else 0.0
    limits = (math.nan, math.nan, math.nan)
    if G is not None:
        limits = _limits_risks(problem, found.x, lam, posterior, G)
    prior = None
    if mean_shrinkage >= NEGLIGIBLE_SHRINKAGE or limits[0] < (1.0 - LIMITS_GAIN) * limits[1]:
        prior = Prior(length_m=stds.get("length"), angle_rad=stds.get("angle"))
    return EvidencePrior(prior, stds, -0.5 * value, mean_shrinkage, effective, n_link, *limits)


def _pseudo_inverse(information: np.ndarray) -> np.ndarray:
    """The covariance (JᵀWJ)⁺ of the unregularised fit, scaled to a unit diagonal for
    stability (undetermined directions left out)."""
    d = np.sqrt(np.diag(information))
    d[d == 0.0] = 1.0
    return np.linalg.pinv(information / np.outer(d, d), rcond=1e-10, hermitian=True) / np.outer(
        d, d
    )


def _limits_risks(problem: _Evidence, params, lam, posterior, G: np.ndarray) -> tuple:
    """The predicted RMS 3-D position errors (mm) over the points of ``G`` (3·M, size; m
    per parameter, :func:`_position_jacobian`) of the linearised problem: with the prior
    (the posterior covariance ``posterior``, under the prior's belief), of the complete set
    (its covariance, for any truth), and the prior's unbiased (SURE-type) estimate, which
    assumes no prior: its bias ‖G A⁻¹Λ x₀‖², less the part of it that is noise, plus its
    variance, with x₀ the complete set's step and A the posterior precision."""
    information = problem.information(params)
    plain = _pseudo_inverse(information)
    gram = G.T @ G  # Σ over the points of a covariance's position variance = tr(cov GᵀG)
    shrink = posterior * lam  # A⁻¹Λ: the MAP step is x₀ − A⁻¹Λx₀
    bias = shrink @ (plain @ problem.score(params))
    risks = (
        np.sum(posterior * gram),
        np.sum(plain * gram),
        bias @ gram @ bias
        - np.sum((shrink @ plain @ shrink.T) * gram)
        + np.sum((posterior @ information @ posterior) * gram),
    )
    points = len(G) / 3
    return tuple(1000.0 * math.sqrt(max(float(r), 0.0) / points) for r in risks)


def _position_jacobian(layout: Layout, obs: Observations, q: np.ndarray) -> np.ndarray:
    """(3·M, size) derivatives (m per parameter) of the world position of the tip (pose rows)
    or of target m mod K (point rows, K targets) at configurations ``q`` (M, n)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    M = len(q)
    if obs.pose:
        eye = np.broadcast_to(np.eye(3), (M, 3, 3))
        pseudo = Observations(q, np.zeros((M, 3)), eye, None, None, None, 0)
    else:  # one target per configuration, in turn: the mean over targets, M points only
        row, target = np.arange(M), np.arange(M) % obs.n_targets
        pseudo = Observations(q, None, None, row, target, np.zeros((M, 3)), obs.n_targets)
    _, J = evaluate(layout, pseudo, np.zeros(layout.size), np.ones(len(pseudo.groups())))
    return np.asarray(J)[pseudo.groups()[0]]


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
