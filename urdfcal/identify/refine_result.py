"""What a least-squares refinement returns (:class:`RefineResult`): the fitted model (world_T_tip
of joint values, m, rad), the parameter stds and covariance, the rank, the undetermined
combinations and the outlier rows; and how it is built from a fit's final analysis."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from urdfcal.identify.diagnostics import hint_maker, outlier_rows, parameter_covariance
from urdfcal.identify.identifiability import describe_groups, null_space_groups
from urdfcal.identify.jacobian import moved_frames, point_derivatives
from urdfcal.identify.noise import robust_cost
from urdfcal.identify.parameters import Block, Layout
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import transforms_from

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
    the std of each noise group (m, then rad), and for camera rows (or ``axes`` rows: an
    observer's points) ``sigma_mm_camera`` the camera's x, y, z position stds (mm;
    ``sigma_mm`` is then their RMS).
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


def result_of(a, state, obs, data, pose, tip_point, fixed_tip, estimate, loss, threshold):
    """The RefineResult of a fit's final analysis ``a`` (an ``_Analysis`` of
    :mod:`urdfcal.identify.least_squares`) at its ``state``: names, covariance, stds,
    undetermined groups and outliers (over ``threshold`` stds); a plain tip point is moved
    into Vn."""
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
    axes = obs.camera or obs.axes  # a std per axis of the camera (measurement) frame
    position = 1000.0 * state.sigma[:3] if axes else 1000.0 * state.sigma[:1]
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
        sigma_mm_camera=tuple(float(v) for v in position) if axes else None,
        _blocks=layout.blocks,
        _point=point,
    )


def _effective_parameters(a) -> float:
    """tr((JᵀJ + JpᵀJp)⁻¹ JᵀJ): the parameters the data (not the prior) determine."""
    if a.prior_J is None:
        return float(a.ident.rank)
    data = a.J.T @ a.J
    return float(np.trace(np.linalg.solve(a.information, data)))
