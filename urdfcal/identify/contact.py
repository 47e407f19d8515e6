"""Plane contact and fixed-point data: the geometry, the residuals and their analytic Jacobian
(the scale gauge: :mod:`~urdfcal.identify.contact_scale`; the fit:
:mod:`~urdfcal.identify.contact_solver`).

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

from dataclasses import dataclass, replace

import numpy as np

from urdfcal.identify.contact_scale import scale_constraint
from urdfcal.identify.jacobian import Observations, moved_frames, point_derivatives
from urdfcal.identify.parameters import Layout, blocks_for, target_basis
from urdfcal.model.cpc import CpcModel

__all__ = [
    "CONTACT_KINDS",
    "ContactGeometry",
    "KnownLength",
    "contact_design_jacobian",
    "design_scale_constraint",
    "fit_geometry",
    "layout_for",
    "scale_constraint",
]

CONTACT_KINDS = ("plane", "point")
#: Residuals per row.
ROWS_PER_CONTACT = {"plane": 1, "point": 3}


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
        return probe_points(model, np.atleast_2d(q), self.probe)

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
    return tuple(robot) + contact_names(layout.geometry)


def contact_names(g: ContactGeometry) -> tuple[str, ...]:
    """The names of the contacts' parameters (the planes' tilts and offsets, the points)."""
    parts = ("rot_1", "rot_2", "offset") if g.kind == "plane" else ("x", "y", "z")
    return tuple(f"{g.kind}_{i}.{p}" for i in g.ids for p in parts)


def probe_points(model: CpcModel, q: np.ndarray, probe: np.ndarray) -> np.ndarray:
    """(N, 3) the probe point ``probe`` (3,) tip frame, m, in the base frame at q (N, n)."""
    T = model.fk(q)
    return T[:, :3, :3] @ probe + T[:, :3, 3]
