"""Nonlinear least-squares refinement of a CPC model over all measured rows.

The parameters are the complete minimal CPC set (:mod:`urdfcal.identify.parameters`);
residuals and their Jacobian come from :mod:`urdfcal.identify.jacobian`, noise weights from
:mod:`urdfcal.identify.noise`, the covariance and outlier lists from
:mod:`urdfcal.identify.diagnostics`.

A fit runs in rounds: linearise at the current model (rank and identifiable subspace from
the column-scaled SVD, :mod:`urdfcal.identify.identifiability`), re-estimate the stds on
the linearised problem, then let ``scipy.optimize.least_squares`` (trf) minimise over the
identifiable subspace in whitened coordinates; until the stds settle and no Gauss-Newton
step is left. Large problems are solved by blocks of rows without the whole Jacobian
(:mod:`urdfcal.identify.normal_equations`), after a warm start on a seeded subset.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from urdfcal.identify import normal_equations
from urdfcal.identify.identifiability import (
    Identifiability,
    analyse_jacobian,
)
from urdfcal.identify.jacobian import (
    evaluate,
    noise_group_names,
)
from urdfcal.identify.noise import (
    LOSSES,
    ROBUST_SCALE,
    GroupStats,
    robust_cost,
    variance_components,
)
from urdfcal.identify.parameters import (
    Layout,
    blocks_for,
    candidate_names,
    fixed_tip_origin,
    target_basis,
)
from urdfcal.identify.prior import Prior
from urdfcal.identify.refine_result import RefineResult, result_of
from urdfcal.identify.refine_setup import (
    check_count,
    check_options,
    first_targets,
    observations_of,
    start_sigma,
)
from urdfcal.model.cpc import CpcModel

__all__ = ["LOSSES", "RefineResult", "refine"]

#: Noise stds (m, rad) are estimated until they change by less than this fraction.
SIGMA_TOLERANCE = 1e-3
#: The fit has converged when the Gauss-Newton step left is below this, in std units.
STEP_TOLERANCE = 1e-2
#: Fit-and-reweight rounds at most.
MAX_ROUNDS = 12
#: Above this many rows, a seeded subset of WARM_START_ROWS rows is fitted first.
WARM_START_ROWS = 2000
#: Residuals × parameters above which the problem is solved by blocks of rows
#: (normal equations, :mod:`urdfcal.identify.normal_equations`), not on its whole Jacobian.
LARGE_PROBLEM = 2_000_000
# --- the fit ----------------------------------------------------------------------------


@dataclass
class _State:
    """Where a fit stands: the model, targets and noise stds, and the solver's work."""

    model: CpcModel
    targets: np.ndarray | None
    sigma: np.ndarray
    iterations: int = 0
    nfev: int = 0
    converged: bool = False
    message: str = ""
    deviation: np.ndarray | None = None  # (n_ξ,) the ξ moved since the start (the prior's)
    compliance: np.ndarray | None = None  # (k,) rad/(N·m)


@dataclass(frozen=True)
class _Analysis:
    """The linearisation at a layout's θ = 0: residuals, rank, whitened Jacobian, stats.
    A large problem keeps no Jacobian, only its ``gram`` JᵀJ (rank, rank)."""

    layout: Layout
    z: np.ndarray
    ident: Identifiability
    J: np.ndarray | None  # (m, rank): Jacobian · ident.whitened
    stats: GroupStats
    prior_J: np.ndarray | None = None  # (p, rank): the prior's rows · ident.whitened
    data_ident: Identifiability | None = None  # with a prior: what the data alone determine
    gram: np.ndarray | None = None  # a large problem's JᵀJ (rank, rank), J being None

    @property
    def information(self) -> np.ndarray:
        """(rank, rank) JᵀJ of the data and the prior, in whitened units."""
        info = self.gram if self.J is None else self.J.T @ self.J
        return info if self.prior_J is None else info + self.prior_J.T @ self.prior_J


class _Fit:
    """Rounds of (linearise, analyse, re-weight, least squares) until the noise stds settle
    and no Gauss-Newton step is left."""

    def __init__(
        self,
        obs,
        blocks,
        estimate,
        group_names,
        loss,
        fixed_tip,
        remove_gauge,
        precision=None,
        compliant=(),
    ):
        self.obs, self.blocks, self.estimate, self.compliant = obs, blocks, estimate, compliant
        self.group_names, self.loss = group_names, loss
        self.fixed_tip, self.remove_gauge, self.precision = fixed_tip, remove_gauge, precision
        # the prior: sqrt of the precisions of the ξ that carry one, and which those are
        self.prior_rows = None if precision is None else np.flatnonzero(precision > 0)
        self.prior_root = None if precision is None else np.sqrt(precision[self.prior_rows])

    def prior(self, layout: Layout, deviation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The whitened prior rows at θ = 0: Jp (p, size) and zp (p,) = √w·(ξ moved so far)."""
        Jp = np.zeros((len(self.prior_rows), layout.size))
        Jp[np.arange(len(self.prior_rows)), self.prior_rows] = self.prior_root
        return Jp, self.prior_root * deviation[self.prior_rows]

    def layout(self, state: _State) -> Layout:
        model, targets = state.model, state.targets
        extra = dict(compliant=self.compliant, compliance=state.compliance)
        if targets is None:
            return Layout(model, self.blocks, None, None, **extra)
        if self.fixed_tip:
            return Layout(model, self.blocks, targets, np.zeros((3, 0)), **extra)
        basis = target_basis(model, targets, self.remove_gauge)
        return Layout(model, self.blocks, targets, basis, **extra)

    def analyse(self, state: _State) -> _Analysis:
        layout = self.layout(state)
        if self.prior_rows is None and self.obs.n_residuals * layout.size > LARGE_PROBLEM:
            b = normal_equations.analyse(layout, self.obs, state.sigma, self.loss)
            return _Analysis(layout, b.z, b.ident, None, b.stats, gram=b.gram)
        z, J = evaluate(layout, self.obs, np.zeros(layout.size), state.sigma)
        if self.prior_rows is None:
            ident = analyse_jacobian(J)
            J = J @ ident.whitened
            return _Analysis(layout, z, ident, J, GroupStats.of(J, z, self.obs.groups(), self.loss))
        Jp, zp = self.prior(layout, state.deviation)
        data_ident = analyse_jacobian(J)
        ident = analyse_jacobian(np.vstack([J, Jp]))
        J, Jp = J @ ident.whitened, Jp @ ident.whitened
        stats = GroupStats.of(J, z, self.obs.groups(), self.loss, (Jp, zp))
        return _Analysis(layout, z, ident, J, stats, Jp, data_ident)

    def run(
        self, state: _State, max_nfev: int, progress: Callable[[str], None] | None = None
    ) -> tuple[_State, _Analysis]:
        for round_ in range(MAX_ROUNDS):
            if progress is not None:
                progress(
                    f"least squares, {len(self.obs.q)} rows: round {round_ + 1}, "
                    f"{state.iterations} iterations"
                )
            a = self.analyse(state)
            factors = np.ones(len(state.sigma))
            if any(self.estimate):
                factors = variance_components(a.stats, self.estimate, state.sigma, self.group_names)
            step = float(np.linalg.norm(a.stats.gauss_newton_step()))
            if np.all(np.abs(factors - 1.0) < SIGMA_TOLERANCE) and step < STEP_TOLERANCE:
                state.converged = True
                state.message = f"converged after {state.iterations} iterations"
                return state, a
            if state.nfev >= max_nfev:
                state.message = (
                    f"stopped after {state.iterations} iterations (max_iterations={max_nfev}) "
                    f"before converging ({step:.2g} standard deviations from the optimum)"
                )
                return state, a
            state.sigma = state.sigma * factors
            N, g = a.stats.normal(factors)
            reach = float(np.linalg.norm(np.linalg.lstsq(N, g, rcond=None)[0]))
            start = [a.layout, a.z, a.J, a.ident.whitened, (N, g)]
            del a  # _solve releases the start Jacobian as soon as scipy has its own
            self._solve(state, start, factors, reach, max_nfev)
        a = self.analyse(state)
        state.message = f"the fit did not settle in {MAX_ROUNDS} rounds of fitting and re-weighting"
        return state, a

    def _solve(
        self, state: _State, start: list, factors: np.ndarray, reach: float, max_nfev: int
    ) -> None:
        """scipy's least_squares over the identifiable subspace in whitened coordinates y
        (θ = basis · y, a unit step is one standard deviation), from y = 0 with the stds
        re-weighted by ``factors``. ``start``: [layout, z, J · basis, basis, (JᵀJ, Jᵀz)] at
        y = 0, emptied here (J None: a large problem, solved by blocks of rows); ``reach``: the
        length of the Gauss-Newton step from there."""
        layout, z0, J0, basis, (N0, g0) = start
        start.clear()
        obs, sigma = self.obs, state.sigma
        for g, f in zip(obs.groups(), factors, strict=True):  # in place, as J0 below
            z0[g] /= f
        if J0 is None:
            budget = max(max_nfev - state.nfev, 1)
            y, passes, done = normal_equations.gauss_newton(
                layout, obs, basis, sigma, self.loss, budget, (robust_cost(z0, self.loss), N0, g0)
            )
            state.iterations += passes
            state.nfev = state.nfev + passes if done else max_nfev
            theta = basis @ y
            state.model, state.targets = layout.apply(theta)
            state.compliance = layout.compliance_at(theta)
            return
        for g, f in zip(obs.groups(), factors, strict=True):
            J0[g] /= f
        cached = {"J": J0}
        del J0

        if self.prior_rows is not None:  # the prior's rows: √w·(ξ moved so far + θ)
            Jp, zp = self.prior(layout, state.deviation)
            Jp = Jp @ basis
            z0 = np.concatenate([z0, zp])
            cached["J"] = np.vstack([cached["J"], Jp])

        def fun(y: np.ndarray) -> np.ndarray:
            if not y.any():
                return z0
            z = evaluate(layout, obs, basis @ y, sigma, jacobian=False)
            return z if self.prior_rows is None else np.concatenate([z, zp + Jp @ y])

        def jac(y: np.ndarray):
            J = cached.pop("J") if not y.any() and cached else None
            if J is None:
                J = evaluate(layout, obs, basis @ y, sigma, basis)[1]
                if self.prior_rows is not None:
                    J = np.vstack([J, Jp])
            return J

        solution = scipy.optimize.least_squares(
            fun,
            np.zeros(basis.shape[1]),
            jac=jac,
            method="trf",
            tr_solver="exact",
            loss=self.loss if self.prior_rows is None else _data_loss(self.loss, len(z0) - len(zp)),
            f_scale=ROBUST_SCALE,
            x_scale=2.0 * reach + 1.0,  # a first trust region that holds the first step
            ftol=1e-10,
            xtol=1e-10,
            gtol=1e-10,
            max_nfev=max(max_nfev - state.nfev, 1),
        )
        state.iterations += solution.njev
        state.nfev = max_nfev if solution.status == 0 else state.nfev + solution.nfev
        theta = basis @ solution.x
        state.model, state.targets = layout.apply(theta)
        state.compliance = layout.compliance_at(theta)
        if state.deviation is not None:
            state.deviation = state.deviation + theta[: layout.n_xi]


def _data_loss(loss: str, n_data: int):
    """scipy's ``loss`` on the first ``n_data`` residuals and the plain square on the rest
    (a prior's rows): the objective whose optimum the convergence test (robust weights on
    the data, a quadratic prior) looks for. Returns scipy's rho (3, m) of z = (f/c)²."""
    if loss == "linear":
        return loss

    def rho(z: np.ndarray) -> np.ndarray:
        out = np.empty((3, len(z)))
        out[0], out[1], out[2] = z, 1.0, 0.0
        d = z[:n_data]
        if loss == "huber":
            big = d > 1.0
            root = np.sqrt(np.where(big, d, 1.0))
            out[0, :n_data] = np.where(big, 2.0 * root - 1.0, d)
            out[1, :n_data] = np.where(big, 1.0 / root, 1.0)
            out[2, :n_data] = np.where(big, -0.5 / root**3, 0.0)
        elif loss == "soft_l1":
            t = 1.0 + d
            out[0, :n_data] = 2.0 * (np.sqrt(t) - 1.0)
            out[1, :n_data] = 1.0 / np.sqrt(t)
            out[2, :n_data] = -0.5 * t**-1.5
        else:  # cauchy
            out[0, :n_data] = np.log1p(d)
            out[1, :n_data] = 1.0 / (1.0 + d)
            out[2, :n_data] = -1.0 / (1.0 + d) ** 2
        return out

    return rho


def refine(
    model: CpcModel,
    data,
    *,
    targets: np.ndarray | None = None,
    sigma_mm: float | tuple[float, float, float] | None = None,
    sigma_deg: float | None = None,
    loss: str = "linear",
    free: str | Collection[str] = "all",
    prior: Prior | None = None,
    compliance: tuple[tuple[int, ...], np.ndarray] | None = None,
    outlier_threshold: float = 3.0,
    max_iterations: int = 100,
    progress: Callable[[str], None] | None = None,
) -> RefineResult:
    """Weighted nonlinear least squares from ``model`` over every row of ``data``.

    ``data`` has ``q`` (N, n) rad or m, ``poses`` (N, 4, 4) world_T_tip or None, ``points``
    (N, K, 3) m in the measurement (world) frame with NaN where unseen, ``tip_point`` and
    ``lines`` (N,). ``targets`` (K, 3): starting target points in the tip frame, m
    (default 0). ``sigma_mm`` / ``sigma_deg``: noise std of each position coordinate and of
    each orientation-error component; a missing one is estimated. Camera rows
    (``data.pose_of == "world-in-tip"``) and rows with a std per axis of the measurement
    frame (``data.axes``: an observer's points) take three ``sigma_mm`` (x, y, z of the
    camera) or one for all three, and estimate each axis's std on its own. ``loss``: one
    of LOSSES, its scale ROBUST_SCALE stds. ``free="base"`` fits the base (and the targets) only;
    a collection of names (from :func:`~urdfcal.identify.parameters.candidate_names`) fits
    the base, the targets and those link parameters. ``prior``: a Gaussian prior on the link
    parameters' departures from ``model`` (MAP estimate; the covariance is the posterior's).
    ``compliance`` (joints, regressors (N, k) N·m): fit a compliance coefficient per listed
    joint, the joint seen at q + c·regressor (:mod:`urdfcal.identify.compliance`).
    Rows
    whose normalised residual exceeds ``outlier_threshold`` are listed, never dropped.
    ``max_iterations`` bounds the solver's function evaluations in all (scipy's
    ``max_nfev``; beyond WARM_START_ROWS·2 rows a seeded subset is fitted first).
    ``progress`` is called with a one-line note at each round. Raises
    IdentificationError when there are fewer residuals than parameters. Contact data
    (``data.contact_kind``) go to :func:`urdfcal.identify.contact_solver.refine_contact`, with
    ``targets`` as its fixed ``probe`` (3,) when given.
    """
    check_options(loss, free, sigma_mm, sigma_deg, outlier_threshold)
    if getattr(data, "contact_kind", None) is not None:  # plane / point contact rows
        if free != "all" or prior is not None or compliance is not None:
            raise ValueError("contact data fit the complete set only (no free, prior, compliance)")
        return _refine_contact(
            model, data, targets, sigma_mm, loss, outlier_threshold, max_iterations, progress
        )
    obs, compliant = observations_of(data, model, compliance)
    pose = obs.pose
    tip_point = bool(getattr(data, "tip_point", False)) and not pose
    # the nominal URDF's tip origin is the measured point: a base-only fit keeps it there
    fixed_tip = tip_point and (free == "base" or fixed_tip_origin(model))
    start_targets = first_targets(obs, targets, fixed_tip)
    group_names = noise_group_names(obs)
    sigma, estimate = start_sigma(obs, group_names, sigma_mm, sigma_deg)
    if not isinstance(free, str):
        unknown = sorted(set(free) - set(candidate_names(model, pose)))
        if unknown:
            raise ValueError(f"unknown parameter names: {', '.join(unknown)}")
    blocks = blocks_for(model, pose, free)
    precision = prior.precisions(blocks, model) if prior is not None and prior.active else None
    remove_gauge = (isinstance(free, str) and free == "all") or model.n == 1
    fit = _Fit(
        obs, blocks, estimate, group_names, loss, fixed_tip, remove_gauge, precision, compliant
    )
    n_xi = sum(len(b.directions) for b in blocks)
    state = _State(
        model,
        start_targets,
        sigma,
        deviation=np.zeros(n_xi),
        compliance=np.zeros(len(compliant)),
    )
    check_count(obs, fit.layout(state).size)
    if len(obs.q) > 2 * WARM_START_ROWS:
        state = _warm_start(fit, state, max_iterations, progress)
    state, final = fit.run(state, max_iterations, progress)
    return result_of(
        final, state, obs, data, pose, tip_point, fixed_tip, estimate, loss, outlier_threshold
    )


def _refine_contact(
    model: CpcModel,
    data,
    probe: np.ndarray | None,
    sigma_mm,
    loss: str,
    outlier_threshold: float,
    max_iterations: int,
    progress: Callable[[str], None] | None,
) -> RefineResult:
    """:func:`refine` of contact rows: :func:`urdfcal.identify.contact_solver.refine_contact`
    with ``probe`` (3,) tip frame, m, fixed when given."""
    from urdfcal.identify.contact_solver import refine_contact

    return refine_contact(
        model,
        data,
        probe=probe,
        sigma_mm=sigma_mm,
        loss=loss,
        outlier_threshold=outlier_threshold,
        max_iterations=max_iterations,
        progress=progress,
    )


def _warm_start(
    fit: _Fit, state: _State, max_iterations: int, progress: Callable[[str], None] | None
) -> _State:
    """The state after a fit of WARM_START_ROWS seeded rows (the solver's count kept)."""
    obs = fit.obs
    rows = np.sort(np.random.default_rng(0).choice(len(obs.q), WARM_START_ROWS, replace=False))
    warm = _Fit(
        obs.select(rows),
        fit.blocks,
        fit.estimate,
        fit.group_names,
        fit.loss,
        fit.fixed_tip,
        fit.remove_gauge,
        fit.precision,
        fit.compliant,
    )
    state, _ = warm.run(state, max_iterations, progress)
    return _State(
        state.model,
        state.targets,
        state.sigma,
        state.iterations,
        state.nfev,
        deviation=state.deviation,
        compliance=state.compliance,
    )
