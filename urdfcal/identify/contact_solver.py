"""The least squares of plane contact and fixed-point rows (:mod:`urdfcal.identify.contact`):
rounds of (hold the scale, linearise, re-weight, solve) from the nominal URDF, and the
RefineResult with its stds and undetermined combinations. Frame: the base link, m."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from urdfcal.errors import IdentificationError
from urdfcal.identify.contact import (
    ROWS_PER_CONTACT,
    ContactGeometry,
    ContactLayout,
    KnownLength,
    contact_names,
    evaluate_contact,
    fit_geometry,
    layout_for,
    probe_points,
)
from urdfcal.identify.contact_scale import (
    gauge_configurations,
    known_length_of,
    scale_constraint,
    scale_model,
    spread,
)
from urdfcal.identify.identifiability import (
    PARTICIPATION_TOLERANCE,
    Identifiability,
    analyse_jacobian,
    describe_groups,
    null_space_groups,
)
from urdfcal.identify.noise import ROBUST_SCALE, GroupStats, robust_cost, variance_components
from urdfcal.identify.observations import Observations
from urdfcal.model.cpc import CpcModel

SIGMA_START = 1e-3
SIGMA_TOLERANCE = 1e-3
STEP_TOLERANCE = 1e-2
MAX_ROUNDS = 12


@dataclass(frozen=True)
class ContactFit:
    """What :func:`refine_contact` adds to a RefineResult: the fitted geometry, the stds of
    the probe (3,) m and of each contact (K, 3): plane tilts (rad) and offset (m), or point
    coordinates (m), NaN where undetermined; and the gauge in plain words."""

    geometry: ContactGeometry
    probe_std: np.ndarray
    contact_std: np.ndarray
    scale: str


@dataclass
class _Solution:
    """Where a contact fit ended: the state, the last linearisation and how it went."""

    model: CpcModel
    geometry: ContactGeometry
    layout: ContactLayout
    z: np.ndarray
    J: np.ndarray
    gauge: np.ndarray  # (size, size or size − 1): the steps the scale gauge allows
    ident: Identifiability
    basis: np.ndarray  # gauge · ident.whitened
    sigma: float
    converged: bool
    message: str
    iterations: int


@dataclass(frozen=True)
class _Problem:
    """What stays fixed over the rounds of :func:`_solve`: the rows, what is fitted
    (``links``, ``fixed_probe``), the scale functional to hold (None: no gauge; m² or m, with
    ``known``) and the loss."""

    obs: Observations
    links: bool
    fixed_probe: bool
    scale: float | None
    known: KnownLength | None
    loss: str

    def analyse(self, m: CpcModel, g: ContactGeometry, s: float) -> tuple:
        """At (m, g), noise std s (m): the state moved onto the scale functional exactly,
        its layout, residuals z, Jacobian J, the gauge's step basis, the identifiability
        of J within it, the whitened step basis and the noise statistics."""
        scale, known, obs = self.scale, self.known, self.obs
        if scale is not None:  # onto the scale functional exactly, then hold it to first order
            now = (
                spread(m, gauge_configurations(m.n)) if known is None else known_length_of(g, known)
            )
            k = math.sqrt(scale / now) if known is None else scale / now
            m, g = scale_model(m, g, k)
        lay = layout_for(m, g, self.fixed_probe, self.links)
        z, J = evaluate_contact(lay, obs, np.zeros(lay.size), s)
        if scale is not None:
            gauge = scipy.linalg.null_space(scale_constraint(lay, known)[None])
        else:
            gauge = np.eye(lay.size)
        ident = analyse_jacobian(J @ gauge)
        step_basis = gauge @ ident.whitened
        group = [slice(0, ROWS_PER_CONTACT[g.kind] * len(obs.q))]
        stats = GroupStats.of(J @ step_basis, z, group, self.loss)
        return m, g, lay, z, J, gauge, ident, step_basis, stats

    def step(
        self,
        lay: ContactLayout,
        basis: np.ndarray,
        z0: np.ndarray,
        J0: np.ndarray,
        s: float,
        max_nfev: int,
    ):
        """scipy's least squares over the whitened steps y (θ = basis·y) from y = 0, where
        the residuals are z0 and their Jacobian J0."""
        obs = self.obs

        def fun(y):
            if not y.any():
                return z0
            return evaluate_contact(lay, obs, basis @ y, s, jacobian=False)

        def jac(y):
            if not y.any():
                return J0
            return evaluate_contact(lay, obs, basis @ y, s)[1] @ basis

        return scipy.optimize.least_squares(
            fun,
            np.zeros(basis.shape[1]),
            jac=jac,
            method="trf",
            tr_solver="exact",
            loss=self.loss,
            f_scale=ROBUST_SCALE,
            ftol=1e-10,
            xtol=1e-10,
            gtol=1e-10,
            max_nfev=max_nfev,
        )


def _solve(
    model: CpcModel,
    geometry: ContactGeometry,
    problem: _Problem,
    *,
    sigma: float,
    estimate: bool,
    max_iterations: int,
    progress: Callable[[str], None] | None,
) -> _Solution:
    """Rounds of (hold the scale, linearise, re-weight, least squares) until the noise std
    (m; estimated when ``estimate``) settles and no Gauss-Newton step is left."""
    kind, obs = geometry.kind, problem.obs
    iterations, nfev, converged, message = 0, 0, False, ""
    stage = "links, probe and " if problem.links else "probe and "
    for round_ in range(MAX_ROUNDS + 1):
        if progress is not None:
            progress(f"least squares ({stage}{kind}s), {len(obs.q)} rows: round {round_ + 1}")
        model, geometry, lay, z, J, gauge, ident, basis, stats = problem.analyse(
            model, geometry, sigma
        )
        factor = 1.0
        if estimate:
            factor = float(variance_components(stats, [True], np.array([sigma]), ["position"])[0])
        step = float(np.linalg.norm(stats.gauss_newton_step()))
        if abs(factor - 1.0) < SIGMA_TOLERANCE and step < STEP_TOLERANCE:
            converged, message = True, f"converged after {iterations} iterations"
            break
        if round_ == MAX_ROUNDS:
            message = f"the fit did not settle in {MAX_ROUNDS} rounds of fitting and re-weighting"
            break
        if nfev >= max_iterations:
            message = (
                f"stopped after {iterations} iterations (max_iterations={max_iterations}) "
                f"before converging ({step:.2g} standard deviations from the optimum)"
            )
            break
        sigma *= factor
        solution = problem.step(
            lay, basis, z / factor, (J @ basis) / factor, sigma, max(max_iterations - nfev, 1)
        )
        iterations += solution.njev
        nfev = max_iterations if solution.status == 0 else nfev + solution.nfev
        model, geometry = lay.apply(basis @ solution.x)
    return _Solution(
        model, geometry, lay, z, J, gauge, ident, basis, sigma, converged, message, iterations
    )


def nominal_contact(
    model: CpcModel, data, probe: np.ndarray | None = None, loss: str = "linear"
) -> ContactGeometry:
    """The probe (free from the tip origin, or ``probe`` (3,) m fixed) and the planes or
    points that fit ``model`` best, its links held: the start of :func:`refine_contact`
    and the geometry of the nominal URDF's residuals. Planes and points start from a
    linear fit to the probe points of their rows."""
    obs = Observations.from_data(data)
    start = np.zeros(3) if probe is None else np.asarray(probe, dtype=float)
    points = probe_points(model, obs.q, start)
    geometry = fit_geometry(data.contact_kind, tuple(data.contact_ids), start, points, obs.contact)
    return _solve(
        model,
        geometry,
        _Problem(obs, False, probe is not None, None, None, loss),
        sigma=SIGMA_START,
        estimate=True,
        max_iterations=100,
        progress=None,
    ).geometry


def refine_contact(
    model: CpcModel,
    data,
    *,
    probe: np.ndarray | None = None,
    sigma_mm: float | None = None,
    loss: str = "linear",
    known_length: tuple[str, str, float] | None = None,
    outlier_threshold: float = 3.0,
    max_iterations: int = 100,
    progress: Callable[[str], None] | None = None,
    start: ContactGeometry | None = None,
):
    """Weighted least squares of contact rows from ``model`` (base = the base link frame).

    ``probe`` (3,) tip frame, m: fixed when given, else free. ``start``: the starting probe
    and contacts (default :func:`nominal_contact`). ``known_length`` (id a, id b, m) fixes
    the scale of an arm without prismatic joints; without it the scale is held at nominal.
    Returns a :class:`~urdfcal.identify.least_squares.RefineResult` whose ``contact`` is a
    :class:`ContactFit`."""
    obs = Observations.from_data(data)
    kind, ids = data.contact_kind, tuple(data.contact_ids)
    fixed_probe = probe is not None
    prismatic = bool(np.any(model.prismatic))
    # a given probe, with the nominal tool joints, is a known length on the arm
    scale_free = not prismatic and not fixed_probe
    _check_size(model, obs, kind, ids, fixed_probe, scale_free)
    geometry = nominal_contact(model, data, probe, loss) if start is None else start
    known = None
    if known_length is not None:
        known = _known_length(model, obs, geometry, kind, ids, known_length, prismatic, scale_free)
    scale = None
    if scale_free:
        scale = spread(model, gauge_configurations(model.n)) if known is None else known.length
    estimate = sigma_mm is None
    fit_ = _solve(
        model,
        geometry,
        _Problem(obs, True, fixed_probe, scale, known, loss),
        sigma=SIGMA_START if estimate else sigma_mm / 1000.0,
        estimate=estimate,
        max_iterations=max_iterations,
        progress=progress,
    )
    scale_text = _scale_text(prismatic, fixed_probe, known, ids)
    return _result(fit_, data, obs, estimate, loss, outlier_threshold, scale_text)


def _result(
    fit_: _Solution,
    data,
    obs: Observations,
    estimate: bool,
    loss: str,
    outlier_threshold: float,
    scale_text: str,
):
    """The RefineResult (with its ContactFit) of the solved contact fit ``fit_``."""
    from urdfcal.identify.diagnostics import hint_maker, outlier_rows
    from urdfcal.identify.least_squares import RefineResult

    kind, ids = data.contact_kind, tuple(data.contact_ids)
    covariance, std, null = _named_covariance(fit_, len(ids))
    robot = fit_.layout.robot
    n_xi = robot.n_xi
    robot_names = [n for b in robot.blocks for n in b.names] + [f"probe.{c}" for c in "xyz"]
    names = tuple(robot_names) + contact_names(fit_.geometry)
    hint = _hint(kind, hint_maker(fit_.model, obs, False, False))
    unidentifiable = describe_groups(null_space_groups(null, names), hint)
    fit = ContactFit(
        geometry=fit_.geometry,
        probe_std=std[n_xi : n_xi + 3],
        contact_std=std[n_xi + 3 :].reshape(len(ids), 3),
        scale=scale_text,
    )
    z, sigma, ident = fit_.z, fit_.sigma, fit_.ident
    return RefineResult(
        model=fit_.model,
        targets=None,
        parameter_names=names,
        parameter_std=std,
        sigma_mm=float(sigma * 1000.0),
        sigma_deg=None,
        sigma_estimated=estimate,
        rank=ident.rank,
        n_parameters=fit_.gauge.shape[1],
        condition=ident.condition,
        unidentifiable=unidentifiable,
        outliers=outlier_rows(z, obs, getattr(data, "lines", None), outlier_threshold),
        converged=fit_.converged,
        message=fit_.message,
        iterations=fit_.iterations,
        cost=robust_cost(z, loss),
        covariance=covariance,
        residual_ss=(float(np.sum((z * sigma) ** 2)),),
        residual_counts=(len(z),),
        effective_parameters=float(ident.rank),
        _blocks=robot.blocks,
        _point=fit_.geometry.probe,
        contact=fit,
    )


def _check_size(
    model: CpcModel,
    obs: Observations,
    kind: str,
    ids: tuple[str, ...],
    fixed_probe: bool,
    scale_free: bool,
) -> None:
    """An IdentificationError when the rows give fewer residuals than parameters."""
    dummy = ContactGeometry(kind, ids, np.zeros(3), np.tile([0.0, 0.0, 1.0, 0.0], (len(ids), 1)))
    size = layout_for(model, dummy, fixed_probe).size
    size -= 1 if scale_free else 0
    residuals = ROWS_PER_CONTACT[kind] * len(obs.q)
    if residuals < size:
        more = math.ceil((size - residuals) / ROWS_PER_CONTACT[kind])
        raise IdentificationError(
            f"{residuals} residuals for {size} parameters: measure at least {more} more "
            f"{kind} contact row{'s' if more > 1 else ''}"
        )


def _known_length(
    model: CpcModel,
    obs: Observations,
    geometry: ContactGeometry,
    kind: str,
    ids: tuple[str, ...],
    known_length: tuple[str, str, float],
    prismatic: bool,
    scale_free: bool,
) -> KnownLength:
    """``--known-length`` (id a, id b, m) checked against the arm and the contacts; for
    planes, with the centre (base frame, m) of their rows' probe points."""
    if not scale_free:
        why = (
            "the arm has a prismatic joint, whose readings (m) already fix the scale"
            if prismatic
            else "--probe gives the probe point, which with the nominal tool fixes the scale"
        )
        raise IdentificationError(f"--known-length: {why}; leave the flag out")
    a, b, length = known_length
    for name in (a, b):
        if name not in ids:
            raise IdentificationError(
                f"--known-length: no {kind} {name!r} in the train rows (they have {', '.join(ids)})"
            )
    if a == b:
        raise IdentificationError(f"--known-length needs two different {kind}s, not {a!r} twice")
    ia, ib = ids.index(a), ids.index(b)
    centre = None
    if kind == "plane":
        p = probe_points(model, obs.q, geometry.probe)
        centre = p[np.isin(obs.contact, [ia, ib])].mean(axis=0)
        if abs(geometry.planes[ia, :3] @ geometry.planes[ib, :3]) < math.cos(np.radians(30)):
            raise IdentificationError(
                f"--known-length: planes {a!r} and {b!r} are more than 30 deg from "
                "parallel; their distance is measured along their mean normal, so give two "
                "parallel faces (a gauge block)"
            )
    return KnownLength(ia, ib, float(length), centre)


def _named_covariance(fit_: _Solution, K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The covariance and stds over the named parameters (links, probe x, y, z m, the K
    contacts; NaN where undetermined) and the undetermined directions over them, in
    column-scaled units."""
    lay, J, gauge, ident, basis = fit_.layout, fit_.J, fit_.gauge, fit_.ident, fit_.basis
    robot = lay.robot
    n_xi, nz = robot.n_xi, robot.n_target_moves
    A = np.zeros((n_xi + 3 + 3 * K, lay.size))
    A[:n_xi, :n_xi] = np.eye(n_xi)
    A[n_xi : n_xi + 3, n_xi : n_xi + nz] = robot.basis
    A[n_xi + 3 :, lay.n_robot :] = np.eye(3 * K)
    cov_theta = basis @ basis.T
    covariance = A @ cov_theta @ A.T
    std = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    # the undetermined directions over the named parameters, in column-scaled units
    J_named = J @ np.linalg.pinv(A)
    norms = np.linalg.norm(J_named, axis=0)
    norms[norms == 0] = 1.0
    null = A @ gauge @ (ident.null / ident.scale[:, None]) * norms[:, None]
    if null.shape[1]:
        null = np.linalg.qr(null)[0]
    std[np.linalg.norm(null, axis=1) > PARTICIPATION_TOLERANCE] = np.nan
    return covariance, std, null


def _scale_text(
    prismatic: bool, fixed_probe: bool, known: KnownLength | None, ids: tuple[str, ...]
) -> str:
    """What fixes the overall scale, in plain words (the report's)."""
    if prismatic:
        return "the prismatic joint readings determine the scale"
    if fixed_probe:
        return (
            "the scale is determined by the given probe point (--probe) with the nominal tool "
            "joints, a lever that may be short next to the arm (see the stds)"
        )
    if known is None:
        return (
            "the overall scale is not observable from contact data of an arm without "
            "prismatic joints: it is kept at nominal (the spread of the joint frame origins over "
            "random configurations)"
        )
    return (
        f"the overall scale is fixed by --known-length {ids[known.a]},{ids[known.b]},"
        f"{known.length:g} m"
    )


def _hint(kind: str, still: Callable[[list[str]], str]) -> Callable[[list[str]], str]:
    """What would determine a group of parameters: ``still``'s hint when a joint near them
    never moves, else more contacts."""

    def hint(names: list[str]) -> str:
        text = still(names)
        if "never move" in text:
            return text
        if kind == "plane":
            return (
                "touch at least 4 planes with independent normals, each in widely varied "
                "configurations (or fix the probe with --probe)"
            )
        return "reach each point in more, widely varied wrist orientations, or add points"

    return hint
