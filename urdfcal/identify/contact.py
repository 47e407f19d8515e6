"""Plane contact and fixed-point data: residuals, their analytic Jacobian and the fit.

In every contact row the probe point (``probe``, a point in the tip link frame, m) lies on
plane k (unit normal n_k, offset d_k: n_k·p = d_k) or coincides with fixed point c_k, all in
the URDF base (root) link frame, m. The world is the base link: the base block stays at
nominal (any rigid motion of the whole arm is absorbed by the planes or points). Residuals:
a plane row gives (n_k·p(q) − d_k)/σ_p, a point row (p(q) − c_k)/σ_p (three), with p(q) the
probe point in the base frame.

Parameters θ = (ξ of the links as for position data, the probe moves less what the last
joint's motion absorbs (:func:`~urdfcal.identify.parameters.target_basis`), 3 per plane: the
normal's tilt along two tangent directions and the offset (m), or 3 per point (m)).

Gauge: without prismatic joints the overall scale is unobservable (every length, the probe
and the plane / point distances scaled about joint frame 1's origin fit equally well, up to
the residuals' own scale). The fit keeps a scale functional F fixed: the spread (mean
squared distance from their centroid) of the origins of joint frames 2 … n−1 over
GAUGE_CONFIGURATIONS seeded random configurations, at its nominal value (it scales with
the arm, ignores rigid motions, and leaves out the last frame, whose origin the probe's
unobservable slide along the last axis moves), or, with a known length,
the distance between two planes (along their mean normal) or two points. Each round rescales
the state exactly onto F = F0 and constrains the step to ∇F·Δθ = 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg
import scipy.optimize

from urdfcal.errors import IdentificationError
from urdfcal.identify.identifiability import (
    PARTICIPATION_TOLERANCE,
    Identifiability,
    analyse_jacobian,
    describe_groups,
    null_space_groups,
)
from urdfcal.identify.jacobian import Observations, moved_frames, point_derivatives
from urdfcal.identify.noise import ROBUST_SCALE, GroupStats, robust_cost, variance_components
from urdfcal.identify.parameters import Layout, blocks_for, target_basis
from urdfcal.model.cpc import CpcModel

__all__ = [
    "CONTACT_KINDS",
    "ContactGeometry",
    "KnownLength",
    "contact_design_jacobian",
    "design_scale_constraint",
    "fit_geometry",
    "refine_contact",
    "scale_constraint",
]

CONTACT_KINDS = ("plane", "point")
#: Residuals per row.
ROWS_PER_CONTACT = {"plane": 1, "point": 3}
SIGMA_START = 1e-3
SIGMA_TOLERANCE = 1e-3
STEP_TOLERANCE = 1e-2
MAX_ROUNDS = 12
#: Random configurations (seed 0, every joint over a turn) over which the scale is held.
GAUGE_CONFIGURATIONS = 256


def gauge_configurations(n: int) -> np.ndarray:
    """(GAUGE_CONFIGURATIONS, n) the seeded configurations, rad, of the scale functional."""
    return np.random.default_rng(0).uniform(-np.pi, np.pi, (GAUGE_CONFIGURATIONS, n))


@dataclass(frozen=True)
class ContactGeometry:
    """The probe and the planes or points. ``probe`` (3,) tip frame, m; ``planes`` (K, 4):
    unit normal and offset (m) in the base frame; ``points`` (K, 3) base frame, m."""

    kind: str
    ids: tuple[str, ...]
    probe: np.ndarray
    planes: np.ndarray | None = None
    points: np.ndarray | None = None

    def probe_points(self, model: CpcModel, q: np.ndarray) -> np.ndarray:
        """(N, 3) the probe point in the base frame, m, at q (N, n)."""
        return _probe_points(model, np.atleast_2d(q), self.probe)

    def residuals(self, model: CpcModel, data) -> np.ndarray:
        """Signed distance to the plane (N,) or the offset from the point (N, 3), m."""
        p = self.probe_points(model, data.q)
        if self.kind == "plane":
            plane = self.planes[data.contact]
            return np.einsum("ni,ni->n", plane[:, :3], p) - plane[:, 3]
        return p - self.points[data.contact]

    def distances(self, model: CpcModel, data) -> np.ndarray:
        """(N,) m: each row's distance to its plane or point."""
        r = self.residuals(model, data)
        return np.abs(r) if self.kind == "plane" else np.linalg.norm(r, axis=1)


@dataclass(frozen=True)
class KnownLength:
    """An independently measured distance (m) between contacts ``a`` and ``b`` (indices):
    two points, or two planes along their mean normal through ``centre`` (base frame, m)."""

    a: int
    b: int
    length: float
    centre: np.ndarray | None = None


def fit_geometry(
    kind: str, ids: tuple[str, ...], probe: np.ndarray, points: np.ndarray, contact: np.ndarray
) -> ContactGeometry:
    """Each plane fitted (total least squares) / point averaged from the probe points
    (N, 3) m of its rows; a plane's normal points away from the base-frame origin."""
    K = len(ids)
    if kind == "point":
        centres = np.array([points[contact == k].mean(axis=0) for k in range(K)])
        return ContactGeometry(kind, ids, probe, points=centres)
    planes = np.empty((K, 4))
    for k in range(K):
        p = points[contact == k]
        centre = p.mean(axis=0)
        normal = np.linalg.svd(p - centre)[2][-1]
        if normal @ centre < 0:
            normal = -normal
        planes[k] = [*normal, normal @ centre]
    return ContactGeometry(kind, ids, probe, planes=planes)


def _tangents(normal: np.ndarray) -> np.ndarray:
    """(2, 3) an orthonormal basis of the plane normal to ``normal`` (unit)."""
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    return np.array([e1, np.cross(normal, e1)])


@dataclass(frozen=True)
class ContactLayout:
    """θ = (ξ of the links, probe moves along ``robot.basis``, 3 per contact) around
    ``robot`` (its ``targets`` (1, 3): the probe) and ``geometry``."""

    robot: Layout
    geometry: ContactGeometry

    @property
    def n_robot(self) -> int:
        return self.robot.size

    @property
    def size(self) -> int:
        return self.robot.size + 3 * len(self.geometry.ids)

    def tangents(self) -> np.ndarray | None:
        """(K, 2, 3) per plane, the tilt directions of its normal."""
        if self.geometry.kind != "plane":
            return None
        return np.array([_tangents(n) for n in self.geometry.planes[:, :3]])

    def apply(self, theta: np.ndarray) -> tuple[CpcModel, ContactGeometry]:
        robot = self.robot
        if robot.blocks:
            model, probe = robot.apply(theta[: self.n_robot])
        else:  # the probe and contacts only (Layout.split needs a block)
            model = robot.model
            probe = robot.targets + (robot.basis @ theta[: self.n_robot]).reshape(1, 3)
        g = self.geometry
        moves = theta[self.n_robot :].reshape(-1, 3)
        if g.kind == "point":
            return model, replace(g, probe=probe[0], points=g.points + moves)
        u = g.planes[:, :3] + np.einsum("ka,kai->ki", moves[:, :2], self.tangents())
        normals = u / np.linalg.norm(u, axis=1)[:, None]
        planes = np.column_stack([normals, g.planes[:, 3] + moves[:, 2]])
        return model, replace(g, probe=probe[0], planes=planes)


def layout_for(
    model: CpcModel, geometry: ContactGeometry, fixed_probe: bool, links: bool = True
) -> ContactLayout:
    """The contact layout at ``model`` and ``geometry``: links as for position data (no base,
    no last link; none unless ``links``), the probe free less the last joint's gauge (none
    when ``fixed_probe``)."""
    blocks = blocks_for(model, False, "all")[1:] if links else ()
    probe = geometry.probe[None]
    basis = np.zeros((3, 0)) if fixed_probe else target_basis(model, probe, True)
    return ContactLayout(Layout(model, blocks, probe, basis), geometry)


def evaluate_contact(
    layout: ContactLayout,
    obs: Observations,
    theta: np.ndarray,
    sigma: float,
    jacobian: bool = True,
):
    """Normalised residuals z (m,) at θ and, if asked, their Jacobian (m, size): plane rows
    one residual each; point rows x of every row, then y, then z."""
    model, g = layout.apply(theta)
    R, t, R_tip, t_tip = moved_frames(model, obs.q)
    p = R_tip @ g.probe + t_tip
    c = obs.contact
    if g.kind == "plane":
        normals = g.planes[c, :3]
        z = (np.einsum("ni,ni->n", normals, p) - g.planes[c, 3]) / sigma
    else:
        z = ((p - g.points[c]) / sigma).T.ravel()
    if not jacobian:
        return z
    robot = layout.robot
    N = len(obs.q)
    dp = np.zeros((0, 3, N))  # (n_xi, 3, N)
    if robot.blocks:
        maps = robot.twist_maps(theta[: layout.n_robot])
        dp, _ = point_derivatives(robot.blocks, maps, robot.model.world_T_joint1, R, t, None, p)
    dprobe = np.einsum("nij,jz->zin", R_tip, robot.basis)  # (nz, 3, N)
    dp = np.concatenate([dp, dprobe])
    if g.kind == "plane":
        J = np.zeros((N, layout.size))
        J[:, : layout.n_robot] = np.einsum("ni,pin->np", normals, dp)
        u = layout.geometry.planes[:, :3] + np.einsum(
            "ka,kai->ki", theta[layout.n_robot :].reshape(-1, 3)[:, :2], layout.tangents()
        )
        norm = np.linalg.norm(u, axis=1)
        tangents = layout.tangents()[c]  # (N, 2, 3)
        # d(u/|u|)/da = (I − n nᵀ) e_a / |u|
        along = (
            np.einsum("nai,ni->na", tangents, p)
            - np.einsum("nai,ni->na", tangents, normals)
            * np.einsum("ni,ni->n", normals, p)[:, None]
        )
        cols = layout.n_robot + 3 * c
        rows = np.arange(N)
        J[rows, cols] = along[:, 0] / norm[c]
        J[rows, cols + 1] = along[:, 1] / norm[c]
        J[rows, cols + 2] = -1.0
        return z, J / sigma
    J = np.zeros((3 * N, layout.size))
    J[:, : layout.n_robot] = dp.reshape(layout.n_robot, 3 * N).T
    for a in range(3):
        J[a * N + np.arange(N), layout.n_robot + 3 * c + a] = -1.0
    return z, J / sigma


def _spread_frames(n: int) -> range:
    """The joint frames (0-based) whose origins measure the scale: 2 … n−1 (1-based), or
    the last one on arms of fewer than 3 joints."""
    return range(1, n - 1) if n >= 3 else range(n - 1, n)


def _spread(model: CpcModel, q: np.ndarray) -> float:
    """Σ over :func:`_spread_frames` of the mean squared distance (m²) of the frame's
    origin over the rows q (N, n) from its centroid."""
    t = moved_frames(model, q)[1]
    return float(
        sum(
            np.mean(np.sum((t[i] - t[i].mean(axis=0)) ** 2, axis=1))
            for i in _spread_frames(model.n)
        )
    )


def _length(geometry: ContactGeometry, known: KnownLength) -> float:
    """The distance the known length measures, at ``geometry`` (m)."""
    if geometry.kind == "point":
        return float(np.linalg.norm(geometry.points[known.a] - geometry.points[known.b]))
    na, da = geometry.planes[known.a, :3], geometry.planes[known.a, 3]
    nb, db = geometry.planes[known.b, :3], geometry.planes[known.b, 3]
    if na @ nb < 0:
        nb, db = -nb, -db
    m = (na + nb) / np.linalg.norm(na + nb)
    ta = (da - na @ known.centre) / (na @ m)
    tb = (db - nb @ known.centre) / (nb @ m)
    return float(abs(tb - ta))


def scale_model(
    model: CpcModel, geometry: ContactGeometry, k: float
) -> tuple[CpcModel, ContactGeometry]:
    """The arm, probe and contacts scaled by k about joint frame 1's origin o (the base
    stays): every link translation but the last (V_n is held, the probe takes its share),
    the probe point's position relative to joint frame n, and every contact's offset from o.
    Probe points scale about o, so every residual scales by k."""
    o = model.world_T_joint1[:3, 3]
    links = model.links.copy()
    links[:-1, :3, 3] *= k
    Vn = model.links[-1]
    at = Vn[:3, :3] @ geometry.probe + Vn[:3, 3]  # the probe in joint frame n
    probe = Vn[:3, :3].T @ (k * at - Vn[:3, 3])
    g = replace(geometry, probe=probe)
    if geometry.kind == "point":
        g = replace(g, points=o + k * (geometry.points - o))
    else:
        n = geometry.planes[:, :3]
        offsets = n @ o + k * (geometry.planes[:, 3] - n @ o)
        g = replace(g, planes=np.column_stack([n, offsets]))
    return replace(model, links=links), g


def scale_constraint(layout: ContactLayout, known: KnownLength | None = None) -> np.ndarray:
    """(size,) ∇F at θ = 0: F the spread of joint frame origins over
    :func:`gauge_configurations` (:func:`_spread`) or the known length, the scale
    functional that the fit holds (a step Δθ with ∇F·Δθ = 0 keeps the scale to first
    order). Without prismatic joints the Jacobian's scale direction has ∇F·s ≠ 0, so
    ``J · null_space(∇Fᵀ)`` has that direction removed."""
    size = layout.size
    if known is None:
        robot = layout.robot
        R, t, _, _ = moved_frames(robot.model, gauge_configurations(robot.model.n))
        maps = robot.twist_maps(np.zeros(robot.size))
        ends = np.cumsum([len(b.directions) for b in robot.blocks])
        out = np.zeros(size)
        for i in _spread_frames(robot.model.n):  # the links before frame i move its origin
            before = [k for k, b in enumerate(robot.blocks) if b.link < i]
            if not before:
                continue
            p = t[i]
            blocks = [robot.blocks[k] for k in before]
            dp, _ = point_derivatives(
                blocks, [maps[k] for k in before], robot.model.world_T_joint1, R, t, None, p
            )
            out[: ends[before[-1]]] += 2.0 * np.einsum("ni,pin->p", p - p.mean(axis=0), dp) / len(p)
        return out
    step = 1e-7  # the length depends on the 6 contact parameters only: central differences
    out = np.zeros(size)
    for k in (known.a, known.b):
        for j in range(3):
            col = layout.n_robot + 3 * k + j
            e = np.zeros(size)
            e[col] = step
            plus = _length(layout.apply(e)[1], known)
            minus = _length(layout.apply(-e)[1], known)
            out[col] = (plus - minus) / (2 * step)
    return out


def contact_design_jacobian(
    model: CpcModel,
    q: np.ndarray,
    *,
    contact_kind: str,
    contact: np.ndarray,
    planes: np.ndarray | None = None,
    points: np.ndarray | None = None,
    probe: np.ndarray | None = None,
    sigma_mm: float = 0.1,
) -> tuple[np.ndarray, tuple[str, ...]]:
    """The weighted Jacobian (N·r, P) of noise-free contact rows at ``model`` (its base is
    the base-frame pose of joint frame 1), r = 1 (plane) or 3 (point, x, y, z) rows per
    configuration, and the P parameter names (links, ``probe.free_k``, then per contact k
    ``plane_k.rot_1, .rot_2, .offset`` (the normal's tilts, rad) or ``point_k.x, .y, .z``).
    Without prismatic joints J has the scale direction in its null space
    (:func:`scale_constraint` gives the constraint that removes it)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    contact = np.asarray(contact, dtype=np.int64)
    probe = np.zeros(3) if probe is None else np.asarray(probe, dtype=float)
    K = len(planes) if contact_kind == "plane" else len(points)
    ids = tuple(str(k + 1) for k in range(K))
    geometry = ContactGeometry(
        contact_kind,
        ids,
        probe,
        planes=None if planes is None else np.asarray(planes, dtype=float),
        points=None if points is None else np.asarray(points, dtype=float),
    )
    layout = layout_for(model, geometry, fixed_probe=False)
    obs = Observations.of_contact(q, contact, contact_kind, K)
    _, J = evaluate_contact(layout, obs, np.zeros(layout.size), sigma_mm / 1000.0)
    if contact_kind == "point":  # (coordinate, row) -> (row, coordinate)
        J = J.reshape(3, len(q), layout.size).transpose(1, 0, 2).reshape(-1, layout.size)
    return np.ascontiguousarray(J), _names(layout)


def design_scale_constraint(
    model: CpcModel,
    *,
    contact_kind: str,
    planes: np.ndarray | None = None,
    points: np.ndarray | None = None,
    probe: np.ndarray | None = None,
) -> np.ndarray | None:
    """(P,) the scale constraint on the columns of :func:`contact_design_jacobian` (same
    arguments), or None when a prismatic joint fixes the scale: for experiment design,
    ``J @ scipy.linalg.null_space(c[None])`` has the scale direction removed."""
    if np.any(model.prismatic):
        return None
    K = len(planes) if contact_kind == "plane" else len(points)
    geometry = ContactGeometry(
        contact_kind,
        tuple(str(k + 1) for k in range(K)),
        np.zeros(3) if probe is None else np.asarray(probe, dtype=float),
        planes=None if planes is None else np.asarray(planes, dtype=float),
        points=None if points is None else np.asarray(points, dtype=float),
    )
    return scale_constraint(layout_for(model, geometry, fixed_probe=False))


def _names(layout: ContactLayout) -> tuple[str, ...]:
    """The θ names (the probe by its free moves)."""
    robot = [n for b in layout.robot.blocks for n in b.names]
    robot += [f"probe.free_{k + 1}" for k in range(layout.robot.n_target_moves)]
    return tuple(robot) + _contact_names(layout.geometry)


def _contact_names(g: ContactGeometry) -> tuple[str, ...]:
    parts = ("rot_1", "rot_2", "offset") if g.kind == "plane" else ("x", "y", "z")
    return tuple(f"{g.kind}_{i}.{p}" for i in g.ids for p in parts)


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


def _solve(
    model,
    geometry,
    obs,
    *,
    links,
    fixed_probe,
    scale,
    known,
    sigma,
    estimate,
    loss,
    max_iterations,
    progress,
) -> _Solution:
    """Rounds of (hold the scale, linearise, re-weight, least squares) until the noise std
    settles and no Gauss-Newton step is left. ``links=False`` fits the probe and the
    contacts only; ``scale``: the value of the scale functional to hold (None: no gauge)."""
    kind = geometry.kind
    group = [slice(0, ROWS_PER_CONTACT[kind] * len(obs.q))]

    def analyse(m, g, s):
        if scale is not None:  # onto the scale functional exactly, then hold it to first order
            now = _spread(m, gauge_configurations(m.n)) if known is None else _length(g, known)
            k = math.sqrt(scale / now) if known is None else scale / now
            m, g = scale_model(m, g, k)
        lay = layout_for(m, g, fixed_probe, links)
        z, J = evaluate_contact(lay, obs, np.zeros(lay.size), s)
        if scale is not None:
            gauge = scipy.linalg.null_space(scale_constraint(lay, known)[None])
        else:
            gauge = np.eye(lay.size)
        ident = analyse_jacobian(J @ gauge)
        step_basis = gauge @ ident.whitened
        stats = GroupStats.of(J @ step_basis, z, group, loss)
        return m, g, lay, z, J, gauge, ident, step_basis, stats

    iterations, nfev, converged, message = 0, 0, False, ""
    stage = "links, probe and " if links else "probe and "
    for round_ in range(MAX_ROUNDS + 1):
        if progress is not None:
            progress(f"least squares ({stage}{kind}s), {len(obs.q)} rows: round {round_ + 1}")
        model, geometry, lay, z, J, gauge, ident, basis, stats = analyse(model, geometry, sigma)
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
        z0 = z / factor
        J0 = (J @ basis) / factor

        def fun(y, lay=lay, basis=basis, z0=z0, s=sigma):
            if not y.any():
                return z0
            return evaluate_contact(lay, obs, basis @ y, s, jacobian=False)

        def jac(y, lay=lay, basis=basis, J0=J0, s=sigma):
            if not y.any():
                return J0
            return evaluate_contact(lay, obs, basis @ y, s)[1] @ basis

        solution = scipy.optimize.least_squares(
            fun,
            np.zeros(basis.shape[1]),
            jac=jac,
            method="trf",
            tr_solver="exact",
            loss=loss,
            f_scale=ROBUST_SCALE,
            ftol=1e-10,
            xtol=1e-10,
            gtol=1e-10,
            max_nfev=max(max_iterations - nfev, 1),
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
    points = _probe_points(model, obs.q, start)
    geometry = fit_geometry(data.contact_kind, tuple(data.contact_ids), start, points, obs.contact)
    return _solve(
        model,
        geometry,
        obs,
        links=False,
        fixed_probe=probe is not None,
        scale=None,
        known=None,
        sigma=SIGMA_START,
        estimate=True,
        loss=loss,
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
    from urdfcal.identify.diagnostics import hint_maker, outlier_rows
    from urdfcal.identify.least_squares import RefineResult

    obs = Observations.from_data(data)
    kind, ids = data.contact_kind, tuple(data.contact_ids)
    fixed_probe = probe is not None
    prismatic = bool(np.any(model.prismatic))
    # a given probe, with the nominal tool joints, is a known length on the arm
    scale_free = not prismatic and not fixed_probe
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
    geometry = nominal_contact(model, data, probe, loss) if start is None else start
    known = None
    if known_length is not None:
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
                    f"--known-length: no {kind} {name!r} in the train rows (they have "
                    f"{', '.join(ids)})"
                )
        if a == b:
            raise IdentificationError(
                f"--known-length needs two different {kind}s, not {a!r} twice"
            )
        ia, ib = ids.index(a), ids.index(b)
        centre = None
        if kind == "plane":
            p = _probe_points(model, obs.q, geometry.probe)
            centre = p[np.isin(obs.contact, [ia, ib])].mean(axis=0)
            if abs(geometry.planes[ia, :3] @ geometry.planes[ib, :3]) < math.cos(np.radians(30)):
                raise IdentificationError(
                    f"--known-length: planes {a!r} and {b!r} are more than 30 deg from "
                    "parallel; their distance is measured along their mean normal, so give two "
                    "parallel faces (a gauge block)"
                )
        known = KnownLength(ia, ib, float(length), centre)
    scale = None
    if scale_free:
        scale = _spread(model, gauge_configurations(model.n)) if known is None else known.length
    estimate = sigma_mm is None
    fit_ = _solve(
        model,
        geometry,
        obs,
        links=True,
        fixed_probe=fixed_probe,
        scale=scale,
        known=known,
        sigma=SIGMA_START if estimate else sigma_mm / 1000.0,
        estimate=estimate,
        loss=loss,
        max_iterations=max_iterations,
        progress=progress,
    )
    lay, z, J, gauge, ident, basis = fit_.layout, fit_.z, fit_.J, fit_.gauge, fit_.ident, fit_.basis
    sigma, state_model, state_geometry = fit_.sigma, fit_.model, fit_.geometry
    converged, message, iterations = fit_.converged, fit_.message, fit_.iterations

    # covariance and stds over the named parameters: links, probe x, y, z, contacts
    robot = lay.robot
    n_xi, nz = robot.n_xi, robot.n_target_moves
    K = len(ids)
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
    robot_names = [n for b in robot.blocks for n in b.names] + [f"probe.{c}" for c in "xyz"]
    names = tuple(robot_names) + _contact_names(state_geometry)
    hint = _hint(kind, hint_maker(state_model, obs, False, False))
    unidentifiable = describe_groups(null_space_groups(null, names), hint)
    if prismatic:
        scale = "the prismatic joint readings determine the scale"
    elif fixed_probe:
        scale = (
            "the scale is determined by the given probe point (--probe) with the nominal tool "
            "joints, a lever that may be short next to the arm (see the stds)"
        )
    elif known is None:
        scale = (
            "the overall scale is not observable from contact data of an arm without "
            "prismatic joints: it is kept at nominal (the spread of the joint frame origins over "
            "random configurations)"
        )
    else:
        scale = (
            f"the overall scale is fixed by --known-length {ids[known.a]},{ids[known.b]},"
            f"{known.length:g} m"
        )
    fit = ContactFit(
        geometry=state_geometry,
        probe_std=std[n_xi : n_xi + 3],
        contact_std=std[n_xi + 3 :].reshape(K, 3),
        scale=scale,
    )
    return RefineResult(
        model=state_model,
        targets=None,
        parameter_names=names,
        parameter_std=std,
        sigma_mm=float(sigma * 1000.0),
        sigma_deg=None,
        sigma_estimated=estimate,
        rank=ident.rank,
        n_parameters=gauge.shape[1],
        condition=ident.condition,
        unidentifiable=unidentifiable,
        outliers=outlier_rows(z, obs, getattr(data, "lines", None), outlier_threshold),
        converged=converged,
        message=message,
        iterations=iterations,
        cost=robust_cost(z, loss),
        covariance=covariance,
        residual_ss=(float(np.sum((z * sigma) ** 2)),),
        residual_counts=(len(z),),
        effective_parameters=float(ident.rank),
        _blocks=robot.blocks,
        _point=state_geometry.probe,
        contact=fit,
    )


def _probe_points(model: CpcModel, q: np.ndarray, probe: np.ndarray) -> np.ndarray:
    T = model.fk(q)
    return T[:, :3, :3] @ probe + T[:, :3, 3]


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
