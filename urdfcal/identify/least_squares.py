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

import math
from collections.abc import Callable, Collection
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.optimize

from urdfcal.errors import IdentificationError
from urdfcal.identify import normal_equations
from urdfcal.identify.diagnostics import hint_maker, outlier_rows, parameter_covariance
from urdfcal.identify.identifiability import (
    Identifiability,
    analyse_jacobian,
    describe_groups,
    null_space_groups,
)
from urdfcal.identify.jacobian import (
    Observations,
    evaluate,
    moved_frames,
    noise_group_names,
    point_derivatives,
)
from urdfcal.identify.noise import (
    LOSSES,
    ROBUST_SCALE,
    GroupStats,
    robust_cost,
    variance_components,
)
from urdfcal.identify.parameters import (
    Block,
    Layout,
    blocks_for,
    candidate_names,
    fixed_tip_origin,
    target_basis,
)
from urdfcal.identify.prior import Prior
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import transforms_from

__all__ = ["LOSSES", "RefineResult", "refine"]

#: Noise stds (m, rad) are estimated until they change by less than this fraction.
SIGMA_TOLERANCE = 1e-3
#: Starting stds (m, rad) before estimation.
SIGMA_START = 1e-3
#: The fit has converged when the Gauss-Newton step left is below this, in std units.
STEP_TOLERANCE = 1e-2
#: Fit-and-reweight rounds at most.
MAX_ROUNDS = 12
#: Above this many rows, a seeded subset of WARM_START_ROWS rows is fitted first.
WARM_START_ROWS = 2000
#: Residuals × parameters above which the problem is solved by blocks of rows
#: (normal equations, :mod:`urdfcal.identify.normal_equations`), not on its whole Jacobian.
LARGE_PROBLEM = 2_000_000
#: Configurations per batch of :meth:`RefineResult.predicted_position_std`.
PREDICTION_ROWS = 4096


@dataclass(frozen=True)
class RefineResult:
    """A refined model, what the data determine about it, and how the fit went.

    ``targets`` (K, 3): the measured points in the tip frame, m (None for pose data; for a
    plain tip position the tip frame is moved onto the point, so it is (0, 0, 0)).
    ``parameter_names`` name the minimal set (twists of the base in joint frame 1 and of
    each link in its joint frame, rad and m; see the module docstring), then each target
    coordinate (``target_<id>.x``, or ``tip.x`` for a plain tip position).
    ``parameter_std`` (same order; m or rad) is NaN where the data do not determine the
    parameter. ``covariance`` (same order): ``(JᵀWJ)⁺`` with W the inverse noise variances
    (given or estimated) at the solution, the unidentifiable directions left out.
    ``rank`` of ``n_parameters`` (the minimal set; targets less their gauge moves) and
    ``condition`` (of the column-scaled weighted Jacobian on the identifiable subspace), at
    the solution. ``sigma_mm`` / ``sigma_deg``: the noise stds used, estimated when
    ``sigma_estimated``; ``sigma_deg`` is None for position data. ``outliers``: rows whose
    normalised residual sqrt(χ²/dof) exceeds the threshold. ``cost``: half the sum of the
    (robust) squared normalised residuals; ``iterations``: Jacobian evaluations. ``sigma``:
    the std of each noise group (m, then rad), and for camera rows ``sigma_mm_camera`` the
    camera's x, y, z position stds (mm; ``sigma_mm`` is then their RMS).
    """

    model: CpcModel
    targets: np.ndarray | None
    parameter_names: tuple[str, ...]
    parameter_std: np.ndarray
    sigma_mm: float | None
    sigma_deg: float | None
    sigma_estimated: bool
    rank: int
    n_parameters: int
    condition: float
    unidentifiable: tuple[str, ...]
    outliers: tuple[dict, ...]
    converged: bool
    message: str
    iterations: int
    cost: float
    covariance: np.ndarray
    compliance: np.ndarray = field(default_factory=lambda: np.zeros(0))  # rad/(N·m)
    residual_ss: tuple[float, ...] = ()  # per noise group: Σ residual² (m², then rad²)
    residual_counts: tuple[int, ...] = ()
    effective_parameters: float = 0.0  # trace of the hat matrix (below the rank with a prior)
    sigma: tuple[float, ...] = ()  # per noise group (m, then rad)
    sigma_mm_camera: tuple[float, float, float] | None = None  # camera rows: x, y, z (mm)
    _blocks: tuple[Block, ...] = field(default=(), repr=False)
    _point: np.ndarray = field(default_factory=lambda: np.zeros(3), repr=False)
    contact: object | None = None  # contact data: a urdfcal.identify.contact_solver.ContactFit

    def predicted_position_std(self, q: np.ndarray) -> np.ndarray:
        """(N,) m: std of the predicted 3-D position (sqrt of the trace of its covariance)
        of the tip (pose data) or of the mean target, at configurations q (N, n) rad or m.
        Directions the data do not determine and the compliance coefficients count as
        known."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if len(q) > PREDICTION_ROWS:  # in batches: the derivatives take (P, 3, N) floats
            return np.concatenate(
                [
                    self.predicted_position_std(q[i : i + PREDICTION_ROWS])
                    for i in range(0, len(q), PREDICTION_ROWS)
                ]
            )
        layout = Layout(self.model, self._blocks, None, None)
        R, t, R_tip, t_tip = moved_frames(self.model, q)
        p = R_tip @ self._point + t_tip
        maps = layout.twist_maps(np.zeros(layout.size))
        G, _ = point_derivatives(layout.blocks, maps, self.model.world_T_joint1, R, t, None, p)
        size = len(self.covariance) - len(self.compliance)
        if self.contact is not None:  # the probe point: links, then probe x, y, z
            size = layout.n_xi + 3
        n_targets = (size - layout.n_xi) // 3
        if n_targets:
            per_target = np.tile(R_tip.transpose(2, 1, 0) / n_targets, (n_targets, 1, 1))
            G = np.concatenate([G, per_target])
        cov = self.covariance[:size, :size]
        spread = (cov @ G.reshape(len(G), -1)).reshape(G.shape)  # one product, not einsum's
        var = np.einsum("pin,pin->n", G, spread)
        return np.sqrt(np.maximum(var, 0.0))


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
        self.fixed_tip, self.remove_gauge = fixed_tip, remove_gauge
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


def _check_options(loss: str, free, sigma_mm, sigma_deg, outlier_threshold) -> None:
    if loss not in LOSSES:
        raise ValueError(f"loss {loss!r} is not one of: {', '.join(LOSSES)}")
    if isinstance(free, str) and free not in ("all", "base"):
        raise ValueError(f"free {free!r} is not 'all', 'base' or a collection of names")
    if sigma_mm is not None and np.ndim(sigma_mm) == 1 and len(sigma_mm) == 3:
        values = [("sigma_mm", float(v)) for v in sigma_mm]
    else:
        values = [("sigma_mm", sigma_mm)]
    for name, value in (*values, ("sigma_deg", sigma_deg)):
        if value is not None and not (np.isscalar(value) and np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number (or 3 of them), not {value!r}")
    if not outlier_threshold > 0:
        raise ValueError("outlier_threshold must be positive")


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
    (``data.pose_of == "world-in-tip"``) take three ``sigma_mm`` (x, y, z of the camera)
    or one for all three, and estimate each axis's std on its own. ``loss``: one of LOSSES,
    its scale ROBUST_SCALE stds. ``free="base"`` fits the base (and the targets) only;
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
    _check_options(loss, free, sigma_mm, sigma_deg, outlier_threshold)
    if getattr(data, "contact_kind", None) is not None:  # plane / point contact rows
        from urdfcal.identify.contact_solver import refine_contact

        if free != "all" or prior is not None or compliance is not None:
            raise ValueError("contact data fit the complete set only (no free, prior, compliance)")
        return refine_contact(
            model,
            data,
            probe=targets,
            sigma_mm=sigma_mm,
            loss=loss,
            outlier_threshold=outlier_threshold,
            max_iterations=max_iterations,
            progress=progress,
        )
    obs = Observations.from_data(data)
    compliant: tuple[int, ...] = ()
    if compliance is not None:
        compliant = tuple(int(j) for j in compliance[0])
        obs = replace(obs, torques=np.asarray(compliance[1], dtype=float).reshape(len(obs.q), -1))
    if obs.q.shape[1] != model.n:
        raise ValueError(f"q has {obs.q.shape[1]} columns for {model.n} joints")
    pose = obs.pose
    tip_point = bool(getattr(data, "tip_point", False)) and not pose
    # the nominal URDF's tip origin is the measured point: a base-only fit keeps it there
    fixed_tip = tip_point and (free == "base" or fixed_tip_origin(model))
    if pose:
        start_targets = None
    elif targets is not None and not fixed_tip:
        start_targets = np.array(targets, dtype=float).reshape(obs.n_targets, 3)
    else:
        start_targets = np.zeros((obs.n_targets, 3))
    group_names = noise_group_names(obs)
    axes = sigma_mm is not None and np.ndim(sigma_mm) == 1
    if axes and not obs.camera:
        raise ValueError("three sigma_mm values (x, y, z) need camera (world-in-tip) rows")
    if obs.camera:
        given = [*(sigma_mm if axes else [sigma_mm] * 3), sigma_deg]
    else:
        given = [sigma_mm, sigma_deg] if pose else [sigma_mm]
    sigma = np.array(
        [
            SIGMA_START
            if g is None
            else (g / 1000.0 if "position" in name else float(np.deg2rad(g)))
            for name, g in zip(group_names, given, strict=True)
        ]
    )
    estimate = [g is None for g in given]
    if not isinstance(free, str):
        unknown = sorted(set(free) - set(candidate_names(model, pose)))
        if unknown:
            raise ValueError(f"unknown parameter names: {', '.join(unknown)}")
    blocks = blocks_for(model, pose, free)
    precision = None
    if prior is not None and prior.active:
        precision = prior.precisions(blocks, model)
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
    size = fit.layout(state).size
    if obs.n_residuals < size:
        per_row = 6 if pose else 3
        more = math.ceil((size - obs.n_residuals) / per_row)
        raise IdentificationError(
            f"{obs.n_residuals} residuals for {size} parameters: measure at least {more} more "
            f"{'pose' if pose else 'point'}{'s' if more > 1 else ''}"
        )

    if len(obs.q) > 2 * WARM_START_ROWS:
        rows = np.sort(np.random.default_rng(0).choice(len(obs.q), WARM_START_ROWS, replace=False))
        warm = _Fit(
            obs.select(rows),
            blocks,
            estimate,
            group_names,
            loss,
            fixed_tip,
            fit.remove_gauge,
            precision,
            compliant,
        )
        state, _ = warm.run(state, max_iterations, progress)
        state = _State(
            state.model,
            state.targets,
            state.sigma,
            state.iterations,
            state.nfev,
            deviation=state.deviation,
            compliance=state.compliance,
        )
    state, final = fit.run(state, max_iterations, progress)
    return _result(
        final, state, obs, data, pose, tip_point, fixed_tip, estimate, loss, outlier_threshold
    )


def _result(a, state, obs, data, pose, tip_point, fixed_tip, estimate, loss, threshold):
    """The RefineResult of the final analysis ``a`` (a plain tip point is moved into Vn)."""
    layout = a.layout
    names = [name for b in layout.blocks for name in b.names]
    if tip_point:
        names += [] if fixed_tip else [f"tip.{c}" for c in "xyz"]
    elif not pose:
        ids = tuple(getattr(data, "target_ids", ()) or ())
        if len(ids) != obs.n_targets:
            ids = tuple(str(k + 1) for k in range(obs.n_targets))
        names += [f"target_{i}.{c}" for i in ids for c in "xyz"]
    names += [f"{layout.model.joint_names[j]}.compliance" for j in layout.compliant]
    names = tuple(names)
    covariance, std, null = parameter_covariance(
        a.layout, a.ident, a.information, obs, state.sigma, fixed_tip
    )
    data_ident = a.ident if a.data_ident is None else a.data_ident
    if a.data_ident is not None:  # a prior determines everything: report what the data do not
        null = parameter_covariance(
            a.layout, data_ident, np.eye(data_ident.rank), obs, state.sigma, fixed_tip
        )[2]
    unidentifiable = describe_groups(
        null_space_groups(null, names), hint_maker(layout.model, obs, pose, fixed_tip)
    )
    model, targets = layout.model, layout.targets
    point = np.zeros(3)
    if tip_point:
        if not fixed_tip:
            links = model.links.copy()
            links[-1] = links[-1] @ transforms_from(np.eye(3), targets[0])
            model = replace(model, links=links)
        targets = np.zeros((1, 3))
    elif not pose:
        point = targets.mean(axis=0)
    position = 1000.0 * state.sigma[:3] if obs.camera else 1000.0 * state.sigma[:1]
    return RefineResult(
        model=model,
        targets=targets,
        parameter_names=names,
        parameter_std=std,
        sigma_mm=float(np.sqrt(np.mean(position**2))),
        sigma_deg=float(np.rad2deg(state.sigma[-1])) if pose else None,
        sigma_estimated=any(estimate),
        rank=data_ident.rank,
        n_parameters=layout.size,
        condition=data_ident.condition,
        unidentifiable=unidentifiable,
        outliers=outlier_rows(a.z, obs, getattr(data, "lines", None), threshold),
        converged=state.converged,
        message=state.message,
        iterations=state.iterations,
        cost=robust_cost(a.z, loss),
        covariance=covariance,
        compliance=np.array(state.compliance, dtype=float),
        residual_ss=tuple(
            float(np.sum((a.z[g] * s) ** 2)) for g, s in zip(obs.groups(), state.sigma, strict=True)
        ),
        residual_counts=tuple(g.stop - g.start for g in obs.groups()),
        effective_parameters=_effective_parameters(a),
        sigma=tuple(float(v) for v in state.sigma),
        sigma_mm_camera=tuple(float(v) for v in position) if obs.camera else None,
        _blocks=layout.blocks,
        _point=point,
    )


def _effective_parameters(a: _Analysis) -> float:
    """tr((JᵀJ + JpᵀJp)⁻¹ JᵀJ): the parameters the data (not the prior) determine."""
    if a.prior_J is None:
        return float(a.ident.rank)
    data = a.J.T @ a.J
    return float(np.trace(np.linalg.solve(a.information, data)))
