"""Least squares over a tree of chains (:mod:`urdfcal.identify.tree_layout`): every tip's
rows in one weighted fit, the shared joints fitted once.

The start is the nominal URDF with world_T_base registered in closed form on all tips'
rows (the SVD fit of tip poses, Kabsch for tip positions). The stds of the noise groups
(position, m, or one per axis x, y, z of the measurement frame when three are given;
orientation, rad) are the instrument's, the same for every tip: given, or estimated by
variance components (:func:`urdfcal.identify.noise.variance_components`) between fits, as
a single chain's refinement does. A :class:`~urdfcal.identify.prior.Prior`
(``--prior-mm``, ``--prior-deg``) adds its rows ``θ / std`` for the link parameters (the
base has none), as a single chain's MAP fit does. Rank and the unobservable combinations
come from :mod:`urdfcal.identify.identifiability`; the covariance is ``(JᵀJ)⁻¹`` of the
whitened Jacobian (with the prior's rows) at the solution.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.identifiability import analyse_jacobian, describe_groups, null_space_groups
from urdfcal.identify.jacobian import noise_group_names
from urdfcal.identify.noise import (
    LOSSES,
    GroupStats,
    robust_cost,
    robust_weights,
    variance_components,
)
from urdfcal.identify.observations import Observations
from urdfcal.identify.parameters import rotvecs
from urdfcal.identify.prior import Prior
from urdfcal.identify.refine_setup import start_sigma
from urdfcal.identify.registration import (
    base_and_targets_from_points,
    base_and_tool_from_poses,
    base_from_tip_points,
    base_from_tip_poses,
    targets_for_base,
    tool_from_poses,
)
from urdfcal.identify.tree_layout import TreeLayout, tree_models
from urdfcal.identify.tree_selection import TREE_MODELS, choose_tree_prior
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.tree import Tree
from urdfcal.threads import one_thread

#: Estimated noise stds start at refine_setup.SIGMA_START (m, rad) and are re-estimated
#: until they change by less than SIGMA_TOLERANCE, in at most MAX_ROUNDS fits.
SIGMA_TOLERANCE = 1e-3
MAX_ROUNDS = 12
#: A fit ends after a step that lowers the squared normalised residuals by less than
#: COST_TOLERANCE of them, or moves them by less than STEP_TOLERANCE (std units, relative to
#: their norm above 1), or after MAX_REJECTED rejected steps in a row; MAX_STEPS at most.
COST_TOLERANCE = 1e-12
STEP_TOLERANCE = 1e-10
MAX_REJECTED = 8
MAX_STEPS = 200
#: Alternations of the shared base and the tips' measured frames in the start of
#: ``estimate`` (each lowers the misfit; the least squares finishes).
MEASURED_ROUNDS = 5


@dataclass(frozen=True)
class TreeFit:
    """The fitted tree: ``models[k]`` is chain k's CPC model (world = the measurement
    frame), ``world_T_base`` (4, 4) the registered start's base pose; ``names`` (P,) the
    parameters, ``theta`` their values (rad, m) relative to the registered nominal model,
    ``std`` (P,) and ``covariance`` (P, P) with the stds ``sigma`` (m, then rad; per
    noise group of :func:`noise_group_names`)
    (``sigma_estimated``); ``residuals[k]`` (N_k, 3 or 6): chain k's rows, model minus
    measurement (m, then rad); ``rank``, ``condition`` of the column-scaled Jacobian;
    ``selection``: the model chosen (the report's entry, :mod:`~urdfcal.identify
    .tree_selection`) and ``prior`` the prior fitted with (None: none); ``targets[k]``
    (K_k, 3) tip k's targets in its tip frame (m; None unless target data), whose rows'
    residuals are (N_k, 3 K_k), NaN where a target is not seen."""

    tips: tuple[str, ...]
    models: tuple[CpcModel, ...]
    world_T_base: np.ndarray
    names: tuple[str, ...]
    theta: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    sigma: tuple[float, ...]
    sigma_estimated: bool
    residuals: tuple[np.ndarray, ...]
    rank: int
    condition: float
    rounds: int
    converged: bool
    stalled: bool = False  # a Levenberg-Marquardt run took MAX_STEPS steps without settling
    selection: dict = field(default_factory=dict)
    prior: Prior | None = None
    targets: tuple[np.ndarray | None, ...] = ()
    unidentifiable: tuple[str, ...] = ()  # the combinations kept nominal (allowed)
    loss: str = "linear"


def register_base(tree: Tree, data: list) -> np.ndarray:
    """world_T_base (4, 4) that puts the nominal tips onto all tips' measured rows in
    closed form (:func:`register_tree`)."""
    return register_tree(tree, data)[0]


def register_tree(
    tree: Tree, data: list, world_T_base: np.ndarray | None = None
) -> tuple[np.ndarray, list[np.ndarray | None]]:
    """world_T_base (4, 4) and each tip's target offsets ((K_k, 3) in its tip frame, m;
    None unless target data) that put the nominal tips onto all tips' measured rows: the
    SVD fit of poses, Kabsch for plain tip positions, the single chain's base-and-targets
    fit for targets, on the rows of every tip at once (``data[k]``: chain k's rows, ``q``
    (N_k, n_k), ``poses`` (N_k, 4, 4) or ``points`` (N_k, K_k, 3), m, NaN: not seen). A
    known ``world_T_base`` is kept (the targets are then fitted for it)."""
    chains = tree.chains
    none: list[np.ndarray | None] = [None] * len(data)
    if world_T_base is not None:
        if data[0].poses is not None or data[0].tip_point:
            return world_T_base, none
        fitted = [targets_for_base(world_T_base, d.points, c.fk(d.q)) for c, d in zip(chains, data)]
        return world_T_base, fitted
    base_T_tip = np.concatenate([chain.fk(d.q) for chain, d in zip(chains, data, strict=True)])
    if data[0].poses is not None:
        return base_from_tip_poses(np.concatenate([d.poses for d in data]), base_T_tip), none
    if data[0].tip_point:
        points = np.concatenate([d.points[:, 0] for d in data])
        seen = np.all(np.isfinite(points), axis=1)
        return base_from_tip_points(points[seen], base_T_tip[seen, :3, 3]), none
    sizes = [d.points.shape[1] for d in data]
    ends = np.cumsum([0, *sizes])
    points = np.full((len(base_T_tip), ends[-1], 3), np.nan)  # each tip's targets, block-wise
    row = 0
    for d, start, end in zip(data, ends[:-1], ends[1:], strict=True):
        points[row : row + len(d.q), start:end] = d.points
        row += len(d.q)
    base, targets = base_and_targets_from_points(points, base_T_tip)
    return base, [targets[a:b] for a, b in zip(ends[:-1], ends[1:], strict=True)]


def measured_frames(
    tree: Tree, data: list, world_T_base: np.ndarray | None = None
) -> tuple[np.ndarray, list[np.ndarray]]:
    """world_T_base (4, 4) and each tip's tip_T_measured (4, 4), m, that put the nominal
    tips' measured frames onto all tips' pose rows: each tip's frame from its own rows
    (the single chain's base-and-tool fit), then the base on all tips' rows and each
    frame for it, alternately, MEASURED_ROUNDS times. A known ``world_T_base`` is kept."""
    fk = [chain.fk(d.q) for chain, d in zip(tree.chains, data, strict=True)]
    tools = [base_and_tool_from_poses(d.poses, T)[1] for d, T in zip(data, fk, strict=True)]
    base = world_T_base
    for _ in range(MEASURED_ROUNDS):
        if world_T_base is None:
            measured = np.concatenate([T @ X for T, X in zip(fk, tools, strict=True)])
            base = base_from_tip_poses(np.concatenate([d.poses for d in data]), measured)
        tools = [tool_from_poses(d.poses, base @ T) for d, T in zip(data, fk, strict=True)]
    return base, tools


def start_models(
    tree: Tree, data: list, world_T_base: np.ndarray | None = None, estimate: bool = False
) -> tuple[np.ndarray, list[CpcModel], list[np.ndarray | None]]:
    """The start of :func:`fit_tree`, the nominal tree registered on every tip's rows
    ``data``: world_T_base (4, 4), each chain's CPC model (world = the measurement frame;
    with ``estimate``, its tip the measured frame of :func:`measured_frames`) and each
    tip's target offsets ((K_k, 3) tip frame, m; None unless target data)."""
    if not estimate:
        base, targets = register_tree(tree, data, world_T_base)
        return base, tree_models(tree, base), targets
    base, tools = measured_frames(tree, data, world_T_base)
    models = [_with_tool(m, X) for m, X in zip(tree_models(tree, base), tools, strict=True)]
    return base, models, [None] * len(data)


def _with_tool(model: CpcModel, tip_T_measured: np.ndarray) -> CpcModel:
    """``model`` whose tip is the measured frame ``tip_T_measured`` (4, 4) on its tip link,
    a free last link Vn."""
    links = model.links.copy()
    links[-1] = links[-1] @ tip_T_measured
    return replace(model, links=links, tip_on_last_joint=False)


def fit_tree(
    tree: Tree,
    data: list,
    *,
    world_T_base: np.ndarray | None = None,
    sigma_mm: float | tuple[float, float, float] | None = None,
    sigma_deg: float | None = None,
    prior: Prior | None = None,
    model: str = "auto",
    free: tuple[str, ...] = (),
    fix: tuple[str, ...] = (),
    allow_unidentifiable: bool = False,
    loss: str = "linear",
    estimate: bool = False,
) -> TreeFit:
    """Fit every joint of the tree to ``data[k]``, chain k's rows (pose or plain tip
    position :class:`~urdfcal.data.measurements.Measurements`, q in chain k's joint order).
    A known ``world_T_base`` (4, 4) is the start's; otherwise it is registered; ``prior``:
    a Gaussian prior on the link parameters' departures from nominal; ``model``: "auto"
    (without ``prior``, the evidence's prior or none) or "full" (the complete set);
    ``free``/``fix``: tree parameter names freed or held nominal (then no evidence). Raises
    :class:`IdentificationError` naming the combinations the rows cannot tell apart (the
    rows alone, unless a prior is given by hand), unless ``allow_unidentifiable``: then the
    least squares steps within the combinations the start's rows determine, the others
    keep their nominal values and ``unidentifiable`` names them. ``loss``: one of LOSSES
    (scale ROBUST_SCALE noise stds) on the rows' normalised residuals, as for one chain
    (the prior's rows stay squared). ``estimate``: each tip's measured frame is an unknown
    frame fixed to its tip link (full poses only), fitted as its last link Vn (the start's
    from :func:`measured_frames`), as ``--measured-frame estimate`` for one chain.
    ``sigma_mm`` / ``sigma_deg``: the noise stds (mm, deg; None: estimated); three
    ``sigma_mm`` values are the stds of x, y and z of the measurement frame (an observer
    tree's camera), each position coordinate its own noise group."""
    if model not in TREE_MODELS:
        raise IdentificationError(
            f"--model {model} is not available with several --tip links; "
            f"use one of {', '.join(TREE_MODELS)}"
        )
    if loss not in LOSSES:
        raise IdentificationError(f"--loss {loss} is not one of {', '.join(LOSSES)}")
    pose = data[0].poses is not None
    if estimate and not pose:
        raise IdentificationError(
            "--measured-frame estimate needs full poses; these are position data, whose "
            "measured points are free already"
        )
    base, models, targets = start_models(tree, data, world_T_base, estimate)
    layout = TreeLayout.of(tree, models, pose, frozenset(free), frozenset(fix), targets)
    axes = sigma_mm is not None and np.ndim(sigma_mm) == 1  # a std per measurement axis
    observations = [replace(Observations.from_data(d), axes=axes) for d in data]
    names = noise_group_names(observations[0])
    sigma, estimate = start_sigma(observations[0], names, sigma_mm, sigma_deg)
    count = sum(obs.n_residuals for obs in observations)
    if count < layout.size:
        raise IdentificationError(
            f"{count} residuals for {layout.size} parameters: measure more rows of every tip"
        )
    allow = allow_unidentifiable
    with one_thread():
        if prior is None or not prior.active:  # the rows alone must determine the tree
            _check_rank(tree, _Problem(layout, observations, None), sigma, data, allow)
        prior, selection = choose_tree_prior(layout, observations, model, prior, (free, fix))
        root = None if prior is None else layout.prior_root(prior)
        problem = _Problem(layout, observations, root, loss)
        fit = _fit(tree, problem, data, sigma, estimate, names, base, allow)
    if fit.unidentifiable:  # what the decision leaves at nominal
        kept = len(fit.names) - fit.rank
        selection["decision"] += f"; {kept} combination(s) kept nominal (--allow-unidentifiable)"
    return replace(fit, selection=selection, prior=prior, loss=loss)


@dataclass(frozen=True)
class _Problem:
    """The stacked rows of all tips and, with a prior, its rows: ``root`` (P,) holds
    1/std of each parameter's prior (0: none); ``loss`` on the rows (not the prior's)."""

    layout: TreeLayout
    observations: list[Observations]
    root: np.ndarray | None
    loss: str = "linear"

    def cost(self, z: np.ndarray) -> float:
        """The squared normalised residuals ``z`` (rows, then the prior's), under the loss
        on the rows: Σ c² ρ((z/c)²) (the plain Σ z² when linear)."""
        if self.loss == "linear":
            return float(z @ z)
        n = len(z) - self._prior_count
        return 2.0 * robust_cost(z[:n], self.loss) + float(z[n:] @ z[n:])

    def normal(self, z: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Gauss-Newton normal matrix and gradient of :meth:`cost` at ``z`` (Jacobian
        ``J``), the rows weighted by the loss's IRLS weights (none when linear)."""
        weights = robust_weights(z[: len(z) - self._prior_count], self.loss)
        if weights is None:
            return J.T @ J, J.T @ z
        weighted = J * np.concatenate([weights, np.ones(self._prior_count)])[:, None]
        return J.T @ weighted, weighted.T @ z

    @property
    def _prior_count(self) -> int:
        return 0 if self.root is None else int(np.count_nonzero(self.root))

    def prior_rows(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The prior's residuals root·θ and Jacobian diag(root), on its parameters."""
        rows = np.flatnonzero(self.root) if self.root is not None else np.zeros(0, int)
        Jp = np.zeros((len(rows), self.layout.size))
        Jp[np.arange(len(rows)), rows] = self.root[rows] if len(rows) else 0.0
        return (self.root[rows] * theta[rows] if len(rows) else np.zeros(0)), Jp

    def evaluate(self, theta: np.ndarray, sigma: np.ndarray, jacobian: bool = True):
        """Normalised residuals of the rows, then the prior's, (and their Jacobian)."""
        zp, Jp = self.prior_rows(theta)
        out = self.layout.evaluate(self.observations, theta, sigma, jacobian=jacobian)
        if not jacobian:
            return np.concatenate([out, zp])
        return np.concatenate([out[0], zp]), np.vstack([out[1], Jp])


def _fit(tree, problem: _Problem, data, sigma, estimate, names, base, allow) -> TreeFit:
    """:func:`fit_tree` from the registered start: fit, re-estimate the stds, repeat (with
    ``allow``, within the combinations the start determines) until they settle, or after
    a fit that did not (it is refused as not converged)."""
    layout, observations = problem.layout, problem.observations
    theta = np.zeros(layout.size)
    unidentifiable, basis = [], None
    if problem.root is not None or allow:  # (the rows alone are checked before the prior)
        unidentifiable, basis = _check_rank(tree, problem, sigma, data, allow)
    groups = layout.groups(observations)
    converged, stalled, rounds = False, False, 0
    while rounds < MAX_ROUNDS:
        rounds += 1
        theta, settled = _solve(problem, theta, sigma, basis)
        stalled = stalled or not settled
        if not any(estimate):
            converged = True
            break
        z, J = layout.evaluate(observations, theta, sigma)
        Jp, zp = problem.prior_rows(theta)[::-1]
        if basis is not None:  # the fit's degrees of freedom: the combinations it steps in
            J, Jp = J @ basis, Jp @ basis
        stats = GroupStats.of(J, z, groups, problem.loss, prior=(Jp, zp))
        factors = variance_components(stats, estimate, sigma, names)
        sigma = sigma * factors
        if np.max(np.abs(factors - 1.0)) < SIGMA_TOLERANCE:
            converged = True
            break
        if stalled:  # a fit that did not settle is refused: more rounds cannot change that
            break
    fit = _result(tree, problem, theta, sigma, base, any(estimate), rounds, converged)
    return replace(
        fit,
        converged=converged and not stalled,
        stalled=stalled,
        unidentifiable=tuple(unidentifiable),
    )


def _solve(
    problem: _Problem, theta: np.ndarray, sigma: np.ndarray, basis: np.ndarray | None = None
) -> tuple[np.ndarray, bool]:
    """θ minimising the squared normalised residuals from θ: Levenberg-Marquardt on the
    normal equations (the column-scaled damping of Moré), to machine precision; steps
    within the columns of ``basis`` (P, r) when given. Also whether it settled (False:
    MAX_STEPS steps still lowered the cost)."""
    damping, rejected = 1e-3, 0
    z, J = problem.evaluate(theta, sigma)
    cost = problem.cost(z)
    settled = False
    for _ in range(MAX_STEPS):
        N, g = problem.normal(z, J if basis is None else J @ basis)
        scale = np.maximum(np.diag(N), 1e-300)
        reduced = -np.linalg.solve(N + damping * np.diag(scale), g)
        step = reduced if basis is None else basis @ reduced
        z_new = problem.evaluate(theta + step, sigma, jacobian=False)
        new_cost = problem.cost(z_new)
        if new_cost > cost:
            damping, rejected = damping * 10.0, rejected + 1
            if rejected > MAX_REJECTED:  # no step lowers the cost: at the minimum
                settled = True
                break
            continue
        theta, rejected = theta + step, 0
        done = new_cost >= cost * (1.0 - COST_TOLERANCE) or float(
            np.sqrt(reduced @ N @ reduced)
        ) < STEP_TOLERANCE * (1.0 + np.sqrt(cost))
        cost = new_cost
        if done:
            settled = True
            break
        z, J = problem.evaluate(theta, sigma)
        damping = max(damping / 10.0, 1e-12)
    return theta, settled


def _check_rank(
    tree, problem: _Problem, sigma, data, allow: bool = False
) -> tuple[list[str], np.ndarray | None]:
    """Raise IdentificationError naming the parameter combinations that the rows (and the
    prior) cannot determine at the start (with the joints that never move); with
    ``allow``, return those sentences and a basis (P, rank) of the combinations they
    determine (([], None) when they determine all)."""
    layout = problem.layout
    _, J = problem.evaluate(np.zeros(layout.size), sigma)
    ident = analyse_jacobian(J)
    if ident.rank == layout.size:
        return [], None
    groups = null_space_groups(ident.null, layout.names)
    still = _still_joints(tree, data)
    before = {c.names[i]: c.names[i - 1] for c in tree.chains for i in range(1, c.n)}
    on_axis = [c.tip for c in tree.chains if not c.tool_joints and not c.joints[-1].prismatic]
    position = data[0].poses is None

    def hint(names: list[str]) -> str:
        owners = {name.rsplit(".", 1)[0].split("@")[0] for name in names}
        near = sorted(j for j in still if j in owners or before.get(j) in owners)
        if near:
            return f"{', '.join(near)} never move(s) in these rows: measure poses that move it"
        if position and on_axis:
            return (
                f"the measured point of {', '.join(on_axis)} lies on its last joint's axis, "
                "which therefore cannot be seen: measure full poses or a point off that axis"
            )
        return "measure poses that move these joints over wider ranges and in more combinations"

    sentences = describe_groups(groups, hint)
    if allow:
        return sentences, ident.whitened
    raise IdentificationError(
        f"the rows cannot identify {layout.size - ident.rank} combination(s) of the tree's "
        f"parameters: {' | '.join(sentences)}; or pass --allow-unidentifiable to keep them "
        "nominal"
    )


def _still_joints(tree: Tree, data: list) -> set[str]:
    """The joints (and their links' names) that never move in the rows that see them."""
    moving: dict[str, bool] = {}
    for chain, d in zip(tree.chains, data, strict=True):
        for i, name in enumerate(chain.names):
            moving[name] = moving.get(name, False) or bool(np.ptp(d.q[:, i]) > 1e-9)
    return {name for name, moves in moving.items() if not moves}


def _result(tree, problem: _Problem, theta, sigma, base, estimated, rounds, converged):
    """The TreeFit at θ: covariance from the whitened Jacobian, residuals per chain."""
    layout, observations = problem.layout, problem.observations
    _, J = problem.evaluate(theta, sigma)
    ident = analyse_jacobian(J)
    covariance = ident.whitened @ ident.whitened.T
    models, targets = layout.models(theta), layout.targets(theta)
    residuals = []
    for model, obs, local in zip(models, observations, targets, strict=True):
        T = model.fk(obs.q)
        if obs.pose:
            e = rotvecs(T[:, :3, :3] @ obs.rotation_t)
            residuals.append(np.hstack([T[:, :3, 3] - obs.position, e]))
        elif local is None:
            residuals.append(T[obs.row, :3, 3] - obs.points)
        else:  # (N_k, 3 K_k), NaN where a target is not seen
            rows = np.full((len(obs.q), len(local), 3), np.nan)
            at = np.einsum("sij,sj->si", T[obs.row, :3, :3], local[obs.target])
            rows[obs.row, obs.target] = at + T[obs.row, :3, 3] - obs.points
            residuals.append(rows.reshape(len(obs.q), -1))
    return TreeFit(
        tips=tree.tips,
        models=tuple(models),
        world_T_base=base,
        names=layout.names,
        theta=theta,
        std=np.sqrt(np.diag(covariance)),
        covariance=covariance,
        sigma=tuple(float(s) for s in sigma),
        sigma_estimated=estimated,
        residuals=tuple(residuals),
        rank=ident.rank,
        condition=ident.condition,
        rounds=rounds,
        converged=converged,
        targets=tuple(targets),
    )
