"""The measured rows as residuals of a CPC model, and their analytic Jacobian with respect
to the minimal parameter set (:mod:`urdfcal.identify.parameters`), vectorised over rows.

Residuals are divided by their noise std (σ_p for each position coordinate, σ_r for each
component of the orientation error ``rotvec(R_model R_measᵀ)``). The Jacobian is exact at
any parameter value.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from urdfcal.cpc import CpcModel
from urdfcal.identify.parameters import (
    Layout,
    blocks_for,
    fixed_tip_origin,
    inverse_left_jacobians,
    rotvecs,
    target_basis,
)

__all__ = ["Observations", "design_jacobian", "evaluate", "moved_frames", "point_derivatives"]


@dataclass(frozen=True)
class Observations:
    """The measured rows, ready for residuals.

    Pose data: ``position`` (N, 3) m and ``rotation_t`` (N, 3, 3) = R_measᵀ. Point data:
    one observation per seen point, ``row`` (S,), ``target`` (S,), ``points`` (S, 3) m.
    Contact data: ``contact_kind`` ("plane" | "point") and ``contact`` (N,) the plane or
    point of each row (:mod:`urdfcal.identify.contact`), ``n_targets`` their count.
    ``torques`` (N, k): the compliance regressors of the rows (see
    :mod:`urdfcal.identify.compliance`), N·m, or None."""

    q: np.ndarray
    position: np.ndarray | None
    rotation_t: np.ndarray | None
    row: np.ndarray | None
    target: np.ndarray | None
    points: np.ndarray | None
    n_targets: int
    torques: np.ndarray | None = None
    contact_kind: str | None = None
    contact: np.ndarray | None = None

    @property
    def pose(self) -> bool:
        return self.rotation_t is not None

    @property
    def n_residuals(self) -> int:
        if self.contact_kind is not None:
            return len(self.q) * (1 if self.contact_kind == "plane" else 3)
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
        if self.contact_kind is not None:
            return np.tile(np.arange(len(self.q)), self.n_residuals // len(self.q))
        return np.tile(self.row, 3)

    def select(self, rows: np.ndarray) -> Observations:
        """The observations of the given data rows (sorted indices), renumbered."""
        torques = None if self.torques is None else self.torques[rows]
        if self.contact_kind is not None:
            return replace(self, q=self.q[rows], torques=torques, contact=self.contact[rows])
        if self.pose:
            return replace(
                self,
                q=self.q[rows],
                position=self.position[rows],
                rotation_t=self.rotation_t[rows],
                torques=torques,
            )
        keep = np.isin(self.row, rows)
        return replace(
            self,
            q=self.q[rows],
            torques=torques,
            row=np.searchsorted(rows, self.row[keep]),
            target=self.target[keep],
            points=self.points[keep],
        )

    @classmethod
    def of_contact(cls, q: np.ndarray, contact: np.ndarray, kind: str, count: int) -> Observations:
        """Contact rows: q (N, n), ``contact`` (N,) indices of ``count`` planes or points."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        contact = np.asarray(contact, dtype=np.int64)
        return cls(q, None, None, None, None, None, count, contact_kind=kind, contact=contact)

    @classmethod
    def from_data(cls, data) -> Observations:
        q = np.atleast_2d(np.asarray(data.q, dtype=float))
        if getattr(data, "contact_kind", None) is not None:
            return cls.of_contact(q, data.contact, data.contact_kind, len(data.contact_ids))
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


def moved_frames(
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


def point_derivatives(
    blocks, maps, base, R, t, rows, points, inverse_jacobians=None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Derivatives of world points (S, 3) m with respect to the ξ of all blocks, laid out
    (parameter, coordinate, observation) = (P, 3, S); with ``inverse_jacobians`` (S, 3, 3)
    (J_l⁻¹ of the orientation errors) also those of the orientation errors, (P, 3, S).
    ``R``, ``t`` are the moved joint frames (see :func:`moved_frames`); observation s sits in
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
            # einsum, not BLAS (see moved_frames): R_F times the block's twists, (3, 2k, S)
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


def evaluate(
    layout: Layout,
    obs: Observations,
    theta: np.ndarray,
    sigma: np.ndarray,
    basis: np.ndarray | None = None,
    jacobian: bool = True,
):
    """Normalised residuals z (m,) at θ and, if asked, their Jacobian (m, size) (Fortran
    order), or Jacobian · basis when ``basis`` (size, r) is given. Residuals are ordered by
    noise group, then coordinate (x of every observation, then y, then z)."""
    model, targets = layout.apply(theta)
    q = obs.q
    if layout.compliant:
        q = q.copy()
        q[:, list(layout.compliant)] += obs.torques * layout.compliance_at(theta)
    R, t, R_tip, t_tip = moved_frames(model, q)
    if obs.pose:
        p = t_tip
        e = rotvecs(R_tip @ obs.rotation_t)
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
    dp, do = point_derivatives(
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
    nz, nc = layout.n_target_moves, len(layout.compliant)
    dz = None
    if nz:
        per_target = layout.basis.reshape(-1, 3, nz)[obs.target]  # (S, 3, nz)
        dz = np.einsum("sij,sjz->zis", R_tip, per_target).reshape(nz, 3 * S) / sigma[0]
    dc = None
    if nc:
        dc = _compliance_derivatives(layout, obs, R, t, rows, p, e if obs.pose else None, sigma)
    tail = [(n_xi, dz), (n_xi + nz, dc)]
    if basis is None:
        Jt = np.empty((layout.size, len(z)))  # Jᵀ, so that J is a Fortran-ordered view
        for k, (part, s) in enumerate(parts):
            np.divide(part.reshape(n_xi, 3 * S), s, out=Jt[:n_xi, 3 * S * k : 3 * S * (k + 1)])
        for start, block in tail:
            if block is not None:
                Jt[start : start + len(block)] = block
        return z, Jt.T
    J = np.empty((len(z), basis.shape[1]))
    for k, (part, s) in enumerate(parts):
        np.matmul(part.reshape(n_xi, 3 * S).T, basis[:n_xi] / s, out=J[3 * S * k : 3 * S * (k + 1)])
    for start, block in tail:
        if block is not None:
            J += block.T @ basis[start : start + len(block)]
    return z, J


def _compliance_derivatives(layout, obs, R, t, rows, p, e, sigma) -> np.ndarray:
    """(k, m): derivatives of the normalised residuals with respect to the compliance
    coefficients: ∂/∂q_j of the point (and orientation error) times the row's regressor."""
    out = []
    for k, j in enumerate(layout.compliant):
        Rj = R[j] if rows is None else R[j][rows]
        axis = layout.model.signs[j] * Rj[:, :, 2]  # (S, 3) world direction of +q_j
        tau = obs.torques[:, k] if rows is None else obs.torques[rows, k]
        if layout.model.prismatic[j]:
            dp = axis
        else:
            tj = t[j] if rows is None else t[j][rows]
            dp = np.cross(axis, p - tj)
        parts = [(dp * tau[:, None] / sigma[0]).T.ravel()]
        if e is not None:
            do = np.einsum("sij,sj->si", inverse_left_jacobians(e), axis) * tau[:, None]
            parts.append((do / sigma[1]).T.ravel())
        out.append(np.concatenate(parts))
    return np.array(out)


def design_jacobian(
    model: CpcModel,
    q: np.ndarray,
    *,
    pose: bool,
    targets: np.ndarray | None = None,
    sigma_mm: float = 0.1,
    sigma_deg: float = 0.05,
    contact_kind: str | None = None,
    contact: np.ndarray | None = None,
    planes: np.ndarray | None = None,
    points: np.ndarray | None = None,
    probe: np.ndarray | None = None,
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

    Contact data (``contact_kind`` "plane" or "point", ``pose`` ignored): ``contact`` (N,)
    the plane / point index of each configuration, ``planes`` (K, 4) unit normal and offset
    (m) or ``points`` (K, 3) m in the base frame (``model``'s world), ``probe`` (3,) tip
    frame, m (default the tip origin); see
    :func:`urdfcal.identify.contact.contact_design_jacobian` (r = 1 or 3; no base block).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[1] != model.n:
        raise ValueError(f"q has {q.shape[1]} columns for {model.n} joints")
    if contact_kind is not None:
        from urdfcal.identify.contact import contact_design_jacobian

        return contact_design_jacobian(
            model,
            q,
            contact_kind=contact_kind,
            contact=contact,
            planes=planes,
            points=points,
            probe=probe,
            sigma_mm=sigma_mm,
        )
    for name, value in (("sigma_mm", sigma_mm), ("sigma_deg", sigma_deg if pose else 1.0)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, not {value!r}")
    blocks = blocks_for(model, pose, "all")
    N = len(q)
    world_T_tip = model.fk(q)
    if pose:
        sigma = np.array([sigma_mm / 1000.0, np.deg2rad(sigma_deg)])
        obs = Observations(
            q,
            world_T_tip[:, :3, 3].copy(),
            np.ascontiguousarray(np.swapaxes(world_T_tip[:, :3, :3], 1, 2)),
            None,
            None,
            None,
            0,
        )
        layout = Layout(model, blocks, None, None)
        shape = (6, N, 1)
        extra: list[str] = []
    else:
        sigma = np.array([sigma_mm / 1000.0])
        tip_point = targets is None
        local = np.zeros((1, 3)) if tip_point else np.asarray(targets, dtype=float).reshape(-1, 3)
        K = len(local)
        if tip_point and fixed_tip_origin(model):
            basis = np.zeros((3, 0))
        else:
            basis = target_basis(model, local, True)
        points = (
            np.einsum("nij,kj->nki", world_T_tip[:, :3, :3], local) + world_T_tip[:, None, :3, 3]
        )
        row, target = np.repeat(np.arange(N), K), np.tile(np.arange(K), N)
        obs = Observations(q, None, None, row, target, points.reshape(-1, 3), K)
        layout = Layout(model, blocks, local, basis)
        shape = (3, N, K)
        owner = "tip" if tip_point else "targets"
        extra = [f"{owner}.free_{k + 1}" for k in range(basis.shape[1])]
    _, J = evaluate(layout, obs, np.zeros(layout.size), sigma)
    # refine's order (group, coordinate, observation) -> configuration, target, coordinate
    J = J.reshape(shape + (layout.size,)).transpose(1, 2, 0, 3).reshape(-1, layout.size)
    names = tuple(name for b in blocks for name in b.names) + tuple(extra)
    return np.ascontiguousarray(J), names
