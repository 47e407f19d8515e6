"""Nonlinear least-squares refinement of a CPC model over all measured rows.

The parameters are the complete minimal CPC set (METHOD.md §1), as small rigid
perturbations ``E(ω, v) = [Rot(ω), v]`` (ω a rotation vector, rad; v in m):

- the base, ``B ← B·E(ξ0)``: 6 parameters ``base.rot_x … base.z``, a twist in joint frame 1
  (so that nothing depends on the measurement frame);
- every link, ``Vi ← E(ξi)·Vi`` with ξi in joint frame i after its motion, restricted to
  the directions that do not commute with Qi: ``<joint>.rot_x, .rot_y, .x, .y`` for a
  revolute joint, ``<joint>.rot_x, .rot_y`` for a prismatic one;
- the tip: with full poses Vn is a link like the others, except that a tip link that is
  the last revolute joint's child keeps its origin on that axis (only ``rot_x, rot_y``,
  turning the tip frame about its own origin). With positions, Vn stays fixed and the
  measured points ``t_k`` (tip frame, m) are free, less the motions of joint n that
  commute with Qn (they move all points together and are absorbed by the frames to the
  left).

Residuals are divided by their noise std (σ_p for each position coordinate, σ_r for each
component of the orientation error ``rotvec(R_model R_measᵀ)``); unknown stds are found by
variance-component estimation. The Jacobian is analytic and exact at any parameter value.

A fit runs in rounds: linearise at the current model (rank and identifiable subspace from
the column-scaled SVD, :mod:`urdfcal.identify.identifiability`), re-estimate the stds on
the linearised problem, then let ``scipy.optimize.least_squares`` (trf) minimise over the
identifiable subspace in whitened coordinates; until the stds settle and no Gauss-Newton
step is left. Large problems take LSMR steps, after a warm start on a seeded subset.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cache

import numpy as np
import scipy.optimize
import scipy.sparse.linalg
import scipy.stats
from scipy.spatial.transform import Rotation

from urdfcal.cpc import CpcModel
from urdfcal.errors import IdentificationError
from urdfcal.identify.identifiability import (
    PARTICIPATION_TOLERANCE,
    Identifiability,
    analyse_jacobian,
    describe_groups,
    null_space_groups,
)
from urdfcal.residuals import predicted_points
from urdfcal.spatial import rigid_fit, rotvecs_from_rotations, transforms_from

__all__ = ["LOSSES", "RefineResult", "base_from_points", "design_jacobian", "refine"]

LOSSES = ("linear", "huber", "soft_l1", "cauchy")
#: Where a robust loss starts to down-weight a residual, in units of its noise std.
ROBUST_SCALE = 2.0
#: Noise stds (m, rad) are estimated until they change by less than this fraction.
SIGMA_TOLERANCE = 1e-3
#: Smallest estimated noise std (m or rad), far below any instrument's: noise-free data
#: reach it (and not the round-off of the residuals).
SIGMA_FLOOR = 1e-10
#: An estimated std is at least this fraction of the other group's (m against rad, i.e.
#: over a lever of 1 m).
SIGMA_RATIO_FLOOR = 1e-3
#: Starting stds (m, rad) before estimation.
SIGMA_START = 1e-3
#: The fit has converged when the Gauss-Newton step left is below this, in std units.
STEP_TOLERANCE = 1e-2
#: Fit-and-reweight rounds at most.
MAX_ROUNDS = 12
#: Above this many rows, a seeded subset of WARM_START_ROWS rows is fitted first.
WARM_START_ROWS = 2000
#: Residuals × parameters above which the solver's steps come from LSMR, not an SVD.
LARGE_PROBLEM = 2_000_000
#: Twist components, in the order of a twist vector (ω, v).
DIRECTIONS = ("rot_x", "rot_y", "rot_z", "x", "y", "z")
REVOLUTE_DIRECTIONS = (0, 1, 3, 4)
PRISMATIC_DIRECTIONS = (0, 1)


# --- SO(3) helpers ----------------------------------------------------------------------


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]× (..., 3, 3) for vectors (..., 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def left_jacobian(w: np.ndarray) -> np.ndarray:
    """J_l(ω) (3, 3) of SO(3): d Rot(ω) · Rot(ω)ᵀ = (J_l(ω) dω)^, ω (3,) rad."""
    theta = float(np.linalg.norm(w))
    K = _skew(np.asarray(w, dtype=float))
    if theta < 1e-4:
        a, b = 0.5 - theta**2 / 24.0, 1.0 / 6.0 - theta**2 / 120.0
    else:
        a = (1.0 - math.cos(theta)) / theta**2
        b = (theta - math.sin(theta)) / theta**3
    return np.eye(3) + a * K + b * (K @ K)


def inverse_left_jacobians(e: np.ndarray) -> np.ndarray:
    """J_l(e)⁻¹ (N, 3, 3) for rotation vectors e (N, 3): log(exp(δ) exp(e)) ≈ e + J_l⁻¹ δ."""
    theta = np.linalg.norm(e, axis=1)
    small = theta < 1e-3
    t = np.where(small, 1.0, theta)
    exact = 1.0 / t**2 - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t))
    c = np.where(small, 1.0 / 12.0 + theta**2 / 720.0 + theta**4 / 30240.0, exact)
    K = _skew(e)
    return np.eye(3) - 0.5 * K + c[:, None, None] * (K @ K)


def _rotvecs(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3), rad, of rotations R (N, 3, 3): from the skew part for angles
    below 90° (fast and exact for the small errors of a fit), scipy beyond."""
    v = 0.5 * np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1
    )
    s = np.linalg.norm(v, axis=1)  # sin θ
    c = 0.5 * (np.einsum("nii->n", R) - 1.0)  # cos θ
    small = s < 1e-8
    out = v * np.where(small, 1.0 + s**2 / 6.0, np.arctan2(s, c) / np.where(small, 1.0, s))[:, None]
    wide = c < 0.0
    if wide.any():
        out[wide] = rotvecs_from_rotations(R[wide])
    return out


def _exp(xi: np.ndarray) -> np.ndarray:
    """E(ω, v) = [Rot(ω), v] (4, 4) for a twist vector (6,)."""
    return transforms_from(Rotation.from_rotvec(xi[:3]).as_matrix(), xi[3:])


# --- the parameter layout ---------------------------------------------------------------


@dataclass(frozen=True)
class _Block:
    """The parameters of one transform: the base (``link = -1``) or Vi (``link = i``).

    ``directions`` index the twist components (ω, v) that are free."""

    name: str
    link: int
    directions: tuple[int, ...]

    @property
    def names(self) -> list[str]:
        return [f"{self.name}.{DIRECTIONS[d]}" for d in self.directions]


def _twist_map(block: _Block, xi: np.ndarray) -> np.ndarray:
    """(6, p): the twist dE·E⁻¹ (ω, v), in the block's frame, of a unit step of each
    parameter at ξ."""
    full = np.zeros(6)
    full[list(block.directions)] = xi
    omega, centre = full[:3], full[3:]
    Jl = left_jacobian(omega)
    M = np.zeros((6, len(block.directions)))
    for j, d in enumerate(block.directions):
        if d < 3:
            M[:3, j] = Jl[:, d]
            M[3:, j] = -np.cross(Jl[:, d], centre)
        else:
            M[3 + d - 3, j] = 1.0
    return M


def _blocks_for(model: CpcModel, pose: bool, free: str) -> tuple[_Block, ...]:
    """The minimal set for full poses or for positions (no Vn block: the points are free
    instead); only the base with ``free="base"``. A tip link that is the last joint's
    child gets no Vn block either: it is that link's frame, which the joint's URDF
    ``<axis>`` fixes up to the gauge of the frames to its left."""
    blocks = [_Block("base", -1, tuple(range(6)))]
    if free == "base":
        return tuple(blocks)
    n = model.n
    for i, name in enumerate(model.joint_names):
        dirs = PRISMATIC_DIRECTIONS if model.prismatic[i] else REVOLUTE_DIRECTIONS
        if i == n - 1 and (not pose or model.tip_on_last_joint):
            continue
        blocks.append(_Block(name, i, dirs))
    return tuple(blocks)


def _fixed_tip(model: CpcModel) -> bool:
    """A plain tip position that must stay the origin of a link on the last revolute axis."""
    return bool(model.tip_on_last_joint and not model.prismatic[-1])


def _target_basis(model: CpcModel, targets: np.ndarray, remove_gauge: bool) -> np.ndarray:
    """(3K, nz): the free target moves (tip frame), orthogonal to the gauge motions of
    joint n (about and along its axis; any slide for a prismatic joint)."""
    K = len(targets)
    if not remove_gauge:
        return np.eye(3 * K)
    Vn = model.links[-1]
    c = targets @ Vn[:3, :3].T + Vn[:3, 3]  # (K, 3) joint frame n
    slides = np.eye(3) if model.prismatic[-1] else np.eye(3)[2:]
    moves = [np.cross([0.0, 0.0, 1.0], c)] + [np.tile(a, (K, 1)) for a in slides]
    G = np.stack([(m @ Vn[:3, :3]).reshape(-1) for m in moves], axis=1)  # in the tip frame
    U, s, _ = np.linalg.svd(G, full_matrices=True)
    rank = int(np.sum(s > 1e-8 * s[0]))
    return U[:, rank:]


@dataclass(frozen=True)
class _Observations:
    """The measured rows, ready for residuals.

    Pose data: ``position`` (N, 3) m and ``rotation_t`` (N, 3, 3) = R_measᵀ. Point data:
    one observation per seen point, ``row`` (S,), ``target`` (S,), ``points`` (S, 3) m."""

    q: np.ndarray
    position: np.ndarray | None
    rotation_t: np.ndarray | None
    row: np.ndarray | None
    target: np.ndarray | None
    points: np.ndarray | None
    n_targets: int

    @property
    def pose(self) -> bool:
        return self.rotation_t is not None

    @property
    def n_residuals(self) -> int:
        return 6 * len(self.q) if self.pose else 3 * len(self.row)

    def groups(self) -> list[slice]:
        """Residual slices of the noise groups: position (then orientation)."""
        if self.pose:
            N = len(self.q)
            return [slice(0, 3 * N), slice(3 * N, 6 * N)]
        return [slice(0, self.n_residuals)]

    def residual_rows(self) -> np.ndarray:
        """(m,) the data row of every residual."""
        if self.pose:
            return np.tile(np.arange(len(self.q)), 6)
        return np.tile(self.row, 3)

    def select(self, rows: np.ndarray) -> _Observations:
        """The observations of the given data rows (sorted indices), renumbered."""
        if self.pose:
            return replace(
                self, q=self.q[rows], position=self.position[rows], rotation_t=self.rotation_t[rows]
            )
        keep = np.isin(self.row, rows)
        return replace(
            self,
            q=self.q[rows],
            row=np.searchsorted(rows, self.row[keep]),
            target=self.target[keep],
            points=self.points[keep],
        )

    @classmethod
    def from_data(cls, data) -> _Observations:
        q = np.atleast_2d(np.asarray(data.q, dtype=float))
        if data.poses is not None:
            poses = np.asarray(data.poses, dtype=float)
            rotation_t = np.ascontiguousarray(np.swapaxes(poses[:, :3, :3], 1, 2))
            return cls(q, poses[:, :3, 3].copy(), rotation_t, None, None, None, 0)
        points = np.asarray(data.points, dtype=float)
        if points.ndim == 2:
            points = points[:, None, :]
        seen = np.all(np.isfinite(points), axis=2)
        row, target = np.nonzero(seen)
        return cls(q, None, None, row, target, points[row, target], points.shape[1])


@dataclass(frozen=True)
class _Layout:
    """The parameter vector θ = (ξ of every block, z) around ``model`` and ``targets``
    (K, 3) (None for pose data): targets = start + basis · z, basis (3K, nz)."""

    model: CpcModel
    blocks: tuple[_Block, ...]
    targets: np.ndarray | None
    basis: np.ndarray | None

    @property
    def n_xi(self) -> int:
        return sum(len(b.directions) for b in self.blocks)

    @property
    def size(self) -> int:
        return self.n_xi + (0 if self.basis is None else self.basis.shape[1])

    def split(self, theta: np.ndarray) -> list[np.ndarray]:
        bounds = np.cumsum([len(b.directions) for b in self.blocks])
        return np.split(theta[: self.n_xi], bounds[:-1])

    def apply(self, theta: np.ndarray) -> tuple[CpcModel, np.ndarray | None]:
        """The model and targets at θ."""
        base = self.model.world_T_joint1
        links = self.model.links.copy()
        for block, xi in zip(self.blocks, self.split(theta), strict=True):
            full = np.zeros(6)
            full[list(block.directions)] = xi
            if block.link < 0:
                base = base @ _exp(full)
            else:
                links[block.link] = _exp(full) @ links[block.link]
        model = replace(self.model, world_T_joint1=base, links=links)
        if self.targets is None:
            return model, None
        return model, self.targets + (self.basis @ theta[self.n_xi :]).reshape(-1, 3)

    def twist_maps(self, theta: np.ndarray) -> list[np.ndarray]:
        """Per block, the twists (6, p) of its unit parameter steps at θ."""
        return [
            _twist_map(block, xi) for block, xi in zip(self.blocks, self.split(theta), strict=True)
        ]


def _frames(
    model: CpcModel, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The moved joint frames and the tip, as :meth:`CpcModel.frames` but split into
    rotations and translations and laid out joint-major (faster on many rows):
    R (n, N, 3, 3), t (n, N, 3) of ``B Q1 V1 ··· Qi``, and R_tip (N, 3, 3), t_tip (N, 3)."""
    x = q * model.signs
    N, n = x.shape
    R = np.empty((n, N, 3, 3))
    t = np.empty((n, N, 3))
    base = model.world_T_joint1
    Rc = np.broadcast_to(base[:3, :3], (N, 3, 3))
    tc = np.broadcast_to(base[:3, 3], (N, 3))
    for i in range(n):
        Ri, ti, xi = R[i], t[i], x[:, i, None]
        if model.prismatic[i]:
            Ri[...] = Rc
            np.multiply(Rc[:, :, 2], xi, out=ti)
            ti += tc
        else:
            c, s = np.cos(xi), np.sin(xi)
            np.multiply(c, Rc[:, :, 0], out=Ri[:, :, 0])
            Ri[:, :, 0] += s * Rc[:, :, 1]
            np.multiply(c, Rc[:, :, 1], out=Ri[:, :, 1])
            Ri[:, :, 1] -= s * Rc[:, :, 0]
            Ri[:, :, 2] = Rc[:, :, 2]
            ti[...] = tc
        # einsum, not BLAS: tall-skinny BLAS calls stall when its threads share busy cores
        Rc = np.einsum("nij,jk->nik", Ri, model.links[i][:3, :3])
        tc = np.einsum("nij,j->ni", Ri, model.links[i][:3, 3]) + ti
    return R, t, Rc, tc


def _point_derivatives(
    blocks, maps, base, R, t, rows, points, inverse_jacobians=None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Derivatives of world points (S, 3) m with respect to the ξ of all blocks, laid out
    (parameter, coordinate, observation) = (P, 3, S); with ``inverse_jacobians`` (S, 3, 3)
    (J_l⁻¹ of the orientation errors) also those of the orientation errors, (P, 3, S).
    ``R``, ``t`` are the moved joint frames (see :func:`_frames`); observation s sits in
    row ``rows[s]`` (every row once when None). A twist (ω', v') of frame F moves a world
    point p by R_F (ω' × R_Fᵀ(p − p_F) + v') and the orientation error by J_l⁻¹ R_F ω'."""
    S = len(points)
    P = sum(M.shape[1] for M in maps)
    dp = np.empty((P, 3, S))
    do = None if inverse_jacobians is None else np.empty((P, 3, S))
    col = 0
    for block, M in zip(blocks, maps, strict=True):
        k = M.shape[1]
        cols = slice(col, col + k)
        if block.link < 0:
            Rf, tf = base[:3, :3], base[:3, 3]
            w = (Rf @ M[:3])[:, :, None]  # (3, k, 1)
            u = (Rf @ M[3:])[:, :, None]
        else:
            Rf = R[block.link] if rows is None else R[block.link][rows]
            tf = t[block.link] if rows is None else t[block.link][rows]
            columns = np.ascontiguousarray(Rf.transpose(1, 2, 0))  # (3, 3, S): R_F[a, j, s]
            # einsum, not BLAS (see _frames): R_F times the block's twists, (3, 2k, S)
            both = np.einsum("jk,ajs->aks", np.hstack([M[:3], M[3:]]), columns)
            w, u = both[:, :k], both[:, k:]
        d = np.ascontiguousarray((points - tf).T)  # (3, S)
        for a in range(3):
            b, c = (a + 1) % 3, (a + 2) % 3
            out = dp[cols, a]
            np.multiply(w[b], d[c], out=out)
            out -= w[c] * d[b]
            out += u[a]
        if do is not None:
            rotated = np.ascontiguousarray(np.matmul(inverse_jacobians, Rf).transpose(1, 2, 0))
            np.einsum("jk,ajs->kas", M[:3], rotated, out=do[cols])
        col += k
    return dp, do


def _evaluate(
    layout: _Layout,
    obs: _Observations,
    theta: np.ndarray,
    sigma: np.ndarray,
    basis: np.ndarray | None = None,
    jacobian: bool = True,
):
    """Normalised residuals z (m,) at θ and, if asked, their Jacobian (m, size) (Fortran
    order), or Jacobian · basis when ``basis`` (size, r) is given. Residuals are ordered by
    noise group, then coordinate (x of every observation, then y, then z)."""
    model, targets = layout.apply(theta)
    R, t, R_tip, t_tip = _frames(model, obs.q)
    if obs.pose:
        p = t_tip
        e = _rotvecs(R_tip @ obs.rotation_t)
        z = np.concatenate([((p - obs.position) / sigma[0]).T.ravel(), (e / sigma[1]).T.ravel()])
        rows = None
    else:
        rows = obs.row
        R_tip = R_tip[rows]
        p = np.einsum("sij,sj->si", R_tip, targets[obs.target]) + t_tip[rows]
        z = ((p - obs.points) / sigma[0]).T.ravel()
    if not jacobian:
        return z
    S, n_xi = len(p), layout.n_xi
    dp, do = _point_derivatives(
        layout.blocks,
        layout.twist_maps(theta),
        layout.model.world_T_joint1,
        R,
        t,
        rows,
        p,
        inverse_left_jacobians(e) if obs.pose else None,
    )
    parts = [(dp, sigma[0])] if do is None else [(dp, sigma[0]), (do, sigma[1])]
    nz = layout.size - n_xi
    dz = None
    if nz:
        per_target = layout.basis.reshape(-1, 3, nz)[obs.target]  # (S, 3, nz)
        dz = np.einsum("sij,sjz->zis", R_tip, per_target).reshape(nz, 3 * S) / sigma[0]
    if basis is None:
        Jt = np.empty((layout.size, len(z)))  # Jᵀ, so that J is a Fortran-ordered view
        for k, (part, s) in enumerate(parts):
            np.divide(part.reshape(n_xi, 3 * S), s, out=Jt[:n_xi, 3 * S * k : 3 * S * (k + 1)])
        if dz is not None:
            Jt[n_xi:] = dz
        return z, Jt.T
    J = np.empty((len(z), basis.shape[1]))
    for k, (part, s) in enumerate(parts):
        np.matmul(part.reshape(n_xi, 3 * S).T, basis[:n_xi] / s, out=J[3 * S * k : 3 * S * (k + 1)])
    if dz is not None:
        J += dz.T @ basis[n_xi:]
    return z, J


# --- results ----------------------------------------------------------------------------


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
    (robust) squared normalised residuals; ``iterations``: Jacobian evaluations.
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
    _blocks: tuple[_Block, ...] = field(default=(), repr=False)
    _point: np.ndarray = field(default_factory=lambda: np.zeros(3), repr=False)

    def predicted_position_std(self, q: np.ndarray) -> np.ndarray:
        """(N,) m: std of the predicted 3-D position (sqrt of the trace of its covariance)
        of the tip (pose data) or of the mean target, at configurations q (N, n) rad or m.
        Directions the data do not determine count as known."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        layout = _Layout(self.model, self._blocks, None, None)
        R, t, R_tip, t_tip = _frames(self.model, q)
        p = R_tip @ self._point + t_tip
        maps = layout.twist_maps(np.zeros(layout.size))
        G, _ = _point_derivatives(layout.blocks, maps, self.model.world_T_joint1, R, t, None, p)
        n_targets = (len(self.covariance) - layout.n_xi) // 3
        if n_targets:
            per_target = np.tile(R_tip.transpose(2, 1, 0) / n_targets, (n_targets, 1, 1))
            G = np.concatenate([G, per_target])
        var = np.einsum("pin,pq,qin->n", G, self.covariance, G)
        return np.sqrt(np.maximum(var, 0.0))


# --- the fit ----------------------------------------------------------------------------


def _robust_weights(z: np.ndarray, loss: str) -> np.ndarray | None:
    """IRLS weights ρ'((z/c)²) of scipy's losses with f_scale c = ROBUST_SCALE (None: linear)."""
    if loss == "linear":
        return None
    s = (z / ROBUST_SCALE) ** 2
    if loss == "huber":
        return 1.0 / np.sqrt(np.maximum(s, 1.0))
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + s)
    return 1.0 / (1.0 + s)


def _robust_cost(z: np.ndarray, loss: str) -> float:
    """scipy's cost ½ Σ c² ρ((z/c)²) with c = ROBUST_SCALE."""
    s = (z / ROBUST_SCALE) ** 2
    if loss == "linear":
        rho = s
    elif loss == "huber":
        rho = np.where(s <= 1.0, s, 2.0 * np.sqrt(s) - 1.0)
    elif loss == "soft_l1":
        rho = 2.0 * (np.sqrt(1.0 + s) - 1.0)
    else:
        rho = np.log1p(s)
    return float(0.5 * ROBUST_SCALE**2 * np.sum(rho))


@cache
def _psi_squared_mean(loss: str) -> float:
    """E[ψ(z)²] for z ~ N(0, 1), ψ(z) = ρ'((z/c)²)·z the influence of a normalised residual:
    the consistency factor of the robust noise estimate."""
    z = np.linspace(-12.0, 12.0, 240_001)
    w = _robust_weights(z, loss)
    pdf = np.exp(-0.5 * z**2) / math.sqrt(2.0 * math.pi)
    return float(np.sum((w * z) ** 2 * pdf) * (z[1] - z[0]))


@dataclass(frozen=True)
class _GroupStats:
    """Per noise group k, with the robust weights w: A_k = J_kᵀ w J_k (r, r), b_k = J_kᵀ w z_k
    (r,), c_k = Σ w z², n_k = the residual count; J (whitened) and z normalised by the
    current stds. ``z`` keeps each group's residuals for a robust loss."""

    A: list[np.ndarray]
    b: list[np.ndarray]
    c: list[float]
    n: list[float]
    loss: str = "linear"
    z: tuple[np.ndarray, ...] = ()

    @classmethod
    def of(cls, J: np.ndarray, z: np.ndarray, groups: list[slice], loss: str):
        w = _robust_weights(z, loss)
        A, b, c, n = [], [], [], []
        for g in groups:
            Jg, zg = J[g], z[g]
            wg = np.ones(len(zg)) if w is None else w[g]
            WJ = Jg if w is None else Jg * wg[:, None]
            A.append(Jg.T @ WJ)
            b.append(WJ.T @ zg)
            c.append(float(np.sum(wg * zg**2)))
            n.append(float(len(zg)))
        return cls(A, b, c, n, loss, () if w is None else tuple(z[g] for g in groups))

    def normal(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normal matrix and gradient with group k's std multiplied by s_k."""
        lam = 1.0 / s**2
        N = sum(x * a for x, a in zip(lam, self.A, strict=True))
        g = sum(x * b for x, b in zip(lam, self.b, strict=True))
        return N, g

    def gauss_newton_step(self) -> np.ndarray:
        """The Gauss-Newton step from here (whitened units: standard deviations)."""
        N, g = self.normal(np.ones(len(self.A)))
        return -np.linalg.lstsq(N, g, rcond=None)[0]

    def sum_of_squares(self, k: int, s: float, dy: np.ndarray) -> float:
        """Group k's sum of squared residuals, in the current std units, with its std
        multiplied by s: after the linearised step dy (least squares), or robustly at this
        point, s² Σ ψ(z/s)² / E[ψ²] (Huber's proposal 2, for a robust loss)."""
        if not self.z:
            return self.c[k] + 2.0 * self.b[k] @ dy + dy @ self.A[k] @ dy
        zk = self.z[k] / s
        psi = _robust_weights(zk, self.loss) * zk
        return s**2 * float(psi @ psi) / _psi_squared_mean(self.loss)


def _variance_components(
    stats: _GroupStats, estimate: list[bool], sigma: np.ndarray, names: list[str]
) -> np.ndarray:
    """Factors s_k for the group stds (σ_k ← s_k σ_k): the fixed point of σ_k² = RSS_k / r_k,
    r_k = n_k − tr(N⁻¹ N_k) (the redundancy of group k), on the problem linearised here."""
    s = np.ones(len(sigma))
    for _ in range(500):
        N, g = stats.normal(s)
        Ninv = np.linalg.pinv(N)
        dy = -Ninv @ g
        new = s.copy()
        for k in np.flatnonzero(estimate):
            rss = stats.sum_of_squares(k, s[k], dy)
            redundancy = stats.n[k] - np.trace(Ninv @ stats.A[k]) / s[k] ** 2
            if redundancy < 1.0:
                flag = "--sigma-mm" if names[k] == "position" else "--sigma-deg"
                raise IdentificationError(
                    f"too few measurements to estimate the {names[k]} noise "
                    f"({max(redundancy, 0.0):.1f} redundant residuals): measure more rows, "
                    f"or give the instrument's std with {flag}"
                )
            new[k] = max(math.sqrt(max(rss, 0.0) / redundancy), SIGMA_FLOOR / sigma[k])
        if len(new) == 2:  # exact orientations with noisy positions (or the reverse) must not
            # weigh one group 1e6 times the other: that would hide parameters from the rank
            other = (sigma * new)[::-1] * SIGMA_RATIO_FLOOR
            for k in np.flatnonzero(estimate):
                new[k] = max(new[k], other[k] / sigma[k])
        if np.max(np.abs(new / s - 1.0)) < 1e-6:
            return new
        s = new
    return s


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


@dataclass(frozen=True)
class _Analysis:
    """The linearisation at a layout's θ = 0: residuals, rank, whitened Jacobian, stats."""

    layout: _Layout
    z: np.ndarray
    ident: Identifiability
    J: np.ndarray  # (m, rank): Jacobian · ident.whitened
    stats: _GroupStats


class _Fit:
    """Rounds of (linearise, analyse, re-weight, least squares) until the noise stds settle
    and no Gauss-Newton step is left."""

    def __init__(self, obs, blocks, estimate, group_names, loss, fixed_tip, remove_gauge):
        self.obs, self.blocks, self.estimate = obs, blocks, estimate
        self.group_names, self.loss = group_names, loss
        self.fixed_tip, self.remove_gauge = fixed_tip, remove_gauge

    def layout(self, model: CpcModel, targets: np.ndarray | None) -> _Layout:
        if targets is None:
            return _Layout(model, self.blocks, None, None)
        if self.fixed_tip:
            return _Layout(model, self.blocks, targets, np.zeros((3, 0)))
        return _Layout(
            model, self.blocks, targets, _target_basis(model, targets, self.remove_gauge)
        )

    def analyse(self, state: _State) -> _Analysis:
        layout = self.layout(state.model, state.targets)
        z, J = _evaluate(layout, self.obs, np.zeros(layout.size), state.sigma)
        ident = analyse_jacobian(J)
        J = J @ ident.whitened
        stats = _GroupStats.of(J, z, self.obs.groups(), self.loss)
        return _Analysis(layout, z, ident, J, stats)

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
                factors = _variance_components(
                    a.stats, self.estimate, state.sigma, self.group_names
                )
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
            start = [a.layout, a.z, a.J, a.ident.whitened]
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
        re-weighted by ``factors``. ``start``: [layout, z, J · basis, basis] at y = 0, emptied
        here; ``reach``: the length of the Gauss-Newton step from there."""
        layout, z0, J0, basis = start
        start.clear()
        obs, sigma = self.obs, state.sigma
        rescale = np.concatenate(
            [np.full(g.stop - g.start, f) for g, f in zip(obs.groups(), factors, strict=True)]
        )
        z0 = z0 / rescale
        J0 /= rescale[:, None]
        large = len(z0) * basis.shape[1] > LARGE_PROBLEM
        cached = {"J": J0}
        del J0

        def fun(y: np.ndarray) -> np.ndarray:
            if not y.any():
                return z0
            return _evaluate(layout, obs, basis @ y, sigma, jacobian=False)

        def jac(y: np.ndarray):
            J = cached.pop("J") if not y.any() and cached else None
            if J is None:
                J = _evaluate(layout, obs, basis @ y, sigma, basis)[1]
            # a LinearOperator keeps scipy from copying a large Jacobian
            return scipy.sparse.linalg.aslinearoperator(J) if large else J

        solution = scipy.optimize.least_squares(
            fun,
            np.zeros(basis.shape[1]),
            jac=jac,
            method="trf",
            tr_solver="lsmr" if large else "exact",
            tr_options={"regularize": False} if large else {},
            loss=self.loss,
            f_scale=ROBUST_SCALE,
            x_scale=2.0 * reach + 1.0,  # a first trust region that holds the first step
            ftol=1e-10,
            xtol=1e-10,
            gtol=1e-10,
            max_nfev=max(max_nfev - state.nfev, 1),
        )
        state.iterations += solution.njev
        state.nfev = max_nfev if solution.status == 0 else state.nfev + solution.nfev
        state.model, state.targets = layout.apply(basis @ solution.x)


def _check_options(loss: str, free: str, sigma_mm, sigma_deg, outlier_threshold) -> None:
    if loss not in LOSSES:
        raise ValueError(f"loss {loss!r} is not one of: {', '.join(LOSSES)}")
    if free not in ("all", "base"):
        raise ValueError(f"free {free!r} is not 'all' or 'base'")
    for name, value in (("sigma_mm", sigma_mm), ("sigma_deg", sigma_deg)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, not {value!r}")
    if not outlier_threshold > 0:
        raise ValueError("outlier_threshold must be positive")


def refine(
    model: CpcModel,
    data,
    *,
    targets: np.ndarray | None = None,
    sigma_mm: float | None = None,
    sigma_deg: float | None = None,
    loss: str = "linear",
    free: str = "all",
    outlier_threshold: float = 3.0,
    max_iterations: int = 100,
    progress: Callable[[str], None] | None = None,
) -> RefineResult:
    """Weighted nonlinear least squares from ``model`` over every row of ``data``.

    ``data`` has ``q`` (N, n) rad or m, ``poses`` (N, 4, 4) world_T_tip or None, ``points``
    (N, K, 3) m in the measurement (world) frame with NaN where unseen, ``tip_point`` and
    ``lines`` (N,). ``targets`` (K, 3): starting target points in the tip frame, m
    (default 0). ``sigma_mm`` / ``sigma_deg``: noise std of each position coordinate and of
    each orientation-error component; a missing one is estimated. ``loss``: one of LOSSES,
    its scale ROBUST_SCALE stds. ``free="base"`` fits the base (and the targets) only. Rows
    whose normalised residual exceeds ``outlier_threshold`` are listed, never dropped.
    ``max_iterations`` bounds the solver's function evaluations in all (scipy's
    ``max_nfev``; beyond WARM_START_ROWS·2 rows a seeded subset is fitted first).
    ``progress`` is called with a one-line note at each round. Raises
    IdentificationError when there are fewer residuals than parameters.
    """
    _check_options(loss, free, sigma_mm, sigma_deg, outlier_threshold)
    obs = _Observations.from_data(data)
    if obs.q.shape[1] != model.n:
        raise ValueError(f"q has {obs.q.shape[1]} columns for {model.n} joints")
    pose = obs.pose
    tip_point = bool(getattr(data, "tip_point", False)) and not pose
    # the nominal URDF's tip origin is the measured point: a base-only fit keeps it there
    fixed_tip = tip_point and (free == "base" or _fixed_tip(model))
    if pose:
        start_targets = None
    elif targets is not None and not fixed_tip:
        start_targets = np.array(targets, dtype=float).reshape(obs.n_targets, 3)
    else:
        start_targets = np.zeros((obs.n_targets, 3))
    group_names = ["position", "orientation"] if pose else ["position"]
    given = [sigma_mm, sigma_deg] if pose else [sigma_mm]
    sigma = np.array(
        [
            SIGMA_START if g is None else (g / 1000.0 if k == 0 else float(np.deg2rad(g)))
            for k, g in enumerate(given)
        ]
    )
    estimate = [g is None for g in given]
    blocks = _blocks_for(model, pose, free)
    fit = _Fit(obs, blocks, estimate, group_names, loss, fixed_tip, free == "all" or model.n == 1)
    size = fit.layout(model, start_targets).size
    if obs.n_residuals < size:
        per_row = 6 if pose else 3
        more = math.ceil((size - obs.n_residuals) / per_row)
        raise IdentificationError(
            f"{obs.n_residuals} residuals for {size} parameters: measure at least {more} more "
            f"{'pose' if pose else 'point'}{'s' if more > 1 else ''}"
        )

    state = _State(model, start_targets, sigma)
    if len(obs.q) > 2 * WARM_START_ROWS:
        rows = np.sort(np.random.default_rng(0).choice(len(obs.q), WARM_START_ROWS, replace=False))
        warm = _Fit(
            obs.select(rows), blocks, estimate, group_names, loss, fixed_tip, fit.remove_gauge
        )
        state, _ = warm.run(state, max_iterations, progress)
        state = _State(state.model, state.targets, state.sigma, state.iterations, state.nfev)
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
    names = tuple(names)
    covariance, std, null = _covariance(a, obs, state.sigma, fixed_tip)
    unidentifiable = describe_groups(
        null_space_groups(null, names), _hint_maker(layout.model, obs, pose, fixed_tip)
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
    return RefineResult(
        model=model,
        targets=targets,
        parameter_names=names,
        parameter_std=std,
        sigma_mm=float(state.sigma[0] * 1000.0),
        sigma_deg=float(np.rad2deg(state.sigma[1])) if pose else None,
        sigma_estimated=any(estimate),
        rank=a.ident.rank,
        n_parameters=layout.size,
        condition=a.ident.condition,
        unidentifiable=unidentifiable,
        outliers=_outliers(a.z, obs, getattr(data, "lines", None), threshold),
        converged=state.converged,
        message=state.message,
        iterations=state.iterations,
        cost=_robust_cost(a.z, loss),
        covariance=covariance,
        _blocks=layout.blocks,
        _point=point,
    )


def _covariance(a: _Analysis, obs: _Observations, sigma: np.ndarray, fixed_tip: bool):
    """Covariance (P, P), stds (P,) NaN where undetermined, and the unobservable directions
    (P, d) in scaled units, over the named parameters (the ξ, then target coordinates)."""
    layout, ident = a.layout, a.ident
    cov_theta = ident.whitened @ np.linalg.pinv(a.J.T @ a.J) @ ident.whitened.T
    n_xi = layout.n_xi
    if layout.basis is None or fixed_tip:
        A, null = np.eye(n_xi), ident.null[:n_xi]
    else:
        basis = layout.basis
        A = np.zeros((n_xi + len(basis), layout.size))
        A[:n_xi, :n_xi] = np.eye(n_xi)
        A[n_xi:, n_xi:] = basis
        # a target coordinate's column norm: sqrt(times seen) / σ_p (R_tip is orthonormal)
        seen = np.bincount(obs.target, minlength=obs.n_targets)
        norms = np.repeat(np.sqrt(seen), 3) / sigma[0]
        moves = basis @ (ident.null[n_xi:] / ident.scale[n_xi:, None])
        null = np.concatenate([ident.null[:n_xi], moves * norms[:, None]])
    covariance = A @ cov_theta @ A.T
    std = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    std[np.linalg.norm(null, axis=1) > PARTICIPATION_TOLERANCE] = np.nan
    return covariance, std, null


def _hint_maker(model: CpcModel, obs: _Observations, pose: bool, on_axis: bool):
    """hint(names) -> what data would determine that group of parameters; ``on_axis``: the
    one measured point is the tip origin on the last revolute axis."""
    still = [i for i in range(model.n) if np.ptp(obs.q[:, i]) < 1e-9]

    def hint(names: list[str]) -> str:
        owners = {n.rsplit(".", 1)[0] for n in names}
        links = {i for i, j in enumerate(model.joint_names) if j in owners}
        near = [i for i in still if i in links or i - 1 in links]
        if near:
            which = ", ".join(model.joint_names[i] for i in near)
            if len(near) == 1:
                return f"{which} never moves in these data: measure poses that move it"
            return f"{which} never move in these data: measure poses that move them"
        if on_axis:
            return (
                f"the measured point lies on the axis of {model.joint_names[-1]}, which "
                "therefore cannot be seen: measure a point off that axis, or full poses"
            )
        if not pose:
            return (
                "position data do not show the tool orientation: measure full poses, or "
                "several targets spread over the tool and away from the last axis"
            )
        joints = ", ".join(sorted(owners))
        return f"measure poses that move {joints} over wider ranges and in more combinations"

    return hint


def _outliers(z: np.ndarray, obs: _Observations, lines, threshold: float) -> tuple[dict, ...]:
    """Rows whose normalised residual sqrt(χ²/dof) exceeds ``threshold``.

    The residuals are in units of the fitted noise stds, which gross outliers inflate
    when the loss is linear; so they are rescaled by a robust scale first (the median
    row value over its expectation for normal noise, never below 1), which clean data
    leave at 1."""
    rows = obs.residual_rows()
    n_rows = len(obs.q)
    chi2 = np.bincount(rows, weights=z**2, minlength=n_rows)
    dof = np.bincount(rows, minlength=n_rows)
    value = np.sqrt(chi2 / np.maximum(dof, 1))
    seen = dof > 0
    if seen.any():
        typical = float(np.median(np.sqrt(scipy.stats.chi2.median(dof[seen]) / dof[seen])))
        scale = float(np.median(value[seen])) / typical
        value = value / min(max(scale, 1e-12), 1.0) if scale < 1.0 else value
    return tuple(
        {
            "row": int(r),
            "line": int(lines[r]) if lines is not None else int(r) + 1,
            "normalised_residual": float(value[r]),
        }
        for r in np.flatnonzero(value > threshold)
    )


def base_from_points(
    model: CpcModel, q: np.ndarray, points: np.ndarray, targets: np.ndarray | None = None
) -> np.ndarray:
    """B (4, 4), world_T_joint1, that puts the model's predicted points onto measured ones.

    The rigid transform F (Kabsch, no scale) minimising Σ ‖F·p_pred − p_meas‖² over the
    seen points goes on the left of the model's B. ``q`` (N, n) rad or m; ``points`` (N, 3)
    or (N, K, 3) m in the measurement frame, NaN where unseen; ``targets`` (K, 3) in the
    tip frame (default: the tip origin). Raises IdentificationError below 3 points."""
    points = np.asarray(points, dtype=float)
    if points.ndim == 2:
        points = points[:, None, :]
    local = np.zeros((points.shape[1], 3)) if targets is None else np.asarray(targets, float)
    predicted = predicted_points(model, np.atleast_2d(q), local)
    seen = np.all(np.isfinite(points), axis=2)
    a, b = predicted[seen], points[seen]
    if len(a) < 3:
        raise IdentificationError(
            f"{len(a)} measured points cannot place the robot; measure at least 3 poses"
        )
    return rigid_fit(a, b) @ model.world_T_joint1


def design_jacobian(
    model: CpcModel,
    q: np.ndarray,
    *,
    pose: bool,
    targets: np.ndarray | None = None,
    sigma_mm: float = 0.1,
    sigma_deg: float = 0.05,
) -> tuple[np.ndarray, tuple[str, ...]]:
    """The weighted Jacobian (N·r, P) of noise-free measurements at ``model`` with respect
    to the complete minimal parameter set that :func:`refine` fits, and the P parameter
    names: for experiment design (``urdfcal plan``).

    ``q`` (N, n) rad or m. ``pose=True``: full poses, r = 6 residuals per configuration
    (tip position x, y, z / σ_p, then the orientation error ω_x, ω_y, ω_z / σ_r);
    ``pose=False``: points seen in every configuration, the tip origin (``targets`` None)
    or the K ``targets`` (K, 3) in the tip frame, m; r = 3K (target by target, x, y, z,
    / σ_p). ``sigma_mm``, ``sigma_deg``: the noise std of each position coordinate and of
    each orientation-error component. Rows k·r … (k+1)·r − 1 belong to configuration k,
    so that JᵀJ is the information matrix, the inverse covariance of the parameters that
    :func:`refine` would report for such data. Parameters: the twists as in
    :attr:`RefineResult.parameter_names` (rad, m), then, for points, the free moves of the
    points in the tip frame (m) less those that the last joint's motion absorbs, named
    ``tip.free_1`` … (the tip origin) or ``targets.free_1`` ….
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[1] != model.n:
        raise ValueError(f"q has {q.shape[1]} columns for {model.n} joints")
    _check_options("linear", "all", sigma_mm, sigma_deg if pose else None, 1.0)
    blocks = _blocks_for(model, pose, "all")
    N = len(q)
    world_T_tip = model.fk(q)
    if pose:
        sigma = np.array([sigma_mm / 1000.0, np.deg2rad(sigma_deg)])
        obs = _Observations(
            q,
            world_T_tip[:, :3, 3].copy(),
            np.ascontiguousarray(np.swapaxes(world_T_tip[:, :3, :3], 1, 2)),
            None,
            None,
            None,
            0,
        )
        layout = _Layout(model, blocks, None, None)
        shape = (6, N, 1)
        extra: list[str] = []
    else:
        sigma = np.array([sigma_mm / 1000.0])
        tip_point = targets is None
        local = np.zeros((1, 3)) if tip_point else np.asarray(targets, dtype=float).reshape(-1, 3)
        K = len(local)
        if tip_point and _fixed_tip(model):
            basis = np.zeros((3, 0))
        else:
            basis = _target_basis(model, local, True)
        points = (
            np.einsum("nij,kj->nki", world_T_tip[:, :3, :3], local) + world_T_tip[:, None, :3, 3]
        )
        row, target = np.repeat(np.arange(N), K), np.tile(np.arange(K), N)
        obs = _Observations(q, None, None, row, target, points.reshape(-1, 3), K)
        layout = _Layout(model, blocks, local, basis)
        shape = (3, N, K)
        owner = "tip" if tip_point else "targets"
        extra = [f"{owner}.free_{k + 1}" for k in range(basis.shape[1])]
    _, J = _evaluate(layout, obs, np.zeros(layout.size), sigma)
    # refine's order (group, coordinate, observation) -> configuration, target, coordinate
    J = J.reshape(shape + (layout.size,)).transpose(1, 2, 0, 3).reshape(-1, layout.size)
    names = tuple(name for b in blocks for name in b.names) + tuple(extra)
    return np.ascontiguousarray(J), names
