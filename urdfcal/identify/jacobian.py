"""The measured rows as residuals of a CPC model, and their analytic Jacobian with respect
to the minimal parameter set (:mod:`urdfcal.identify.parameters`), vectorised over rows.

Residuals are divided by their noise std (σ_p for each position coordinate, σ_r for each
component of the orientation error ``rotvec(R_model R_measᵀ)``). The Jacobian is exact at
any parameter value.

Camera rows (an eye-in-hand camera seeing a fixed marker, ``pose_of="world-in-tip"``) have
their own residual kind (:func:`evaluate_camera`): the position residual is the one the
camera measures, the marker (world origin) in the camera (measured) frame, −R_mᵀ p_m of
the model minus −R_Mᵀ p_M of the measurement, in three noise groups (x, y, z of the
camera), each with its own std; the orientation residual is the pose path's. Rows with
``axes`` (:class:`Observations`) keep the plain residuals, each position coordinate of the
measurement frame divided by its own std (:func:`_per_axis`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from urdfcal.identify.noise import checked_stds
from urdfcal.identify.observations import Observations
from urdfcal.identify.parameters import (
    Layout,
    blocks_for,
    fixed_tip_origin,
    inverse_left_jacobians,
    rotvecs,
    target_basis,
)
from urdfcal.model.cpc import CpcModel

__all__ = [
    "Observations",
    "design_jacobian",
    "evaluate",
    "evaluate_camera",
    "moved_frames",
    "point_derivatives",
]


def moved_frames(
    model: CpcModel, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The moved joint frames ``B Q1 V1 ··· Qi`` and the tip, split into rotations and
    translations and laid out joint-major: R (n, N, 3, 3), t (n, N, 3), and R_tip
    (N, 3, 3), t_tip (N, 3). They are views of :meth:`CpcModel.rows_last_frames` (the rows
    last), so that products over rows run on contiguous memory."""
    R, t, R_tip, t_tip = model.rows_last_frames(q)
    return R.transpose(0, 3, 1, 2), t.transpose(0, 2, 1), R_tip.transpose(2, 0, 1), t_tip.T


def _rows_last(a: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """(..., S) contiguous: a (N, ...) with its first axis moved last (rows ``rows`` of it,
    every row when None); no copy for a view of such an array (see :func:`moved_frames`)."""
    moved = a.transpose(*range(1, a.ndim), 0)
    return np.ascontiguousarray(moved if rows is None else moved[..., rows])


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
    _derivatives_into(blocks, maps, base, R, t, rows, points, inverse_jacobians, dp, do)
    return dp, do


def _derivatives_into(blocks, maps, base, R, t, rows, points, inverse_jacobians, dp, do) -> None:
    """:func:`point_derivatives`, written into ``dp`` and ``do`` (P, 3, S) (``do`` None
    without ``inverse_jacobians``)."""
    p = _rows_last(points)  # (3, S)
    Ji = None if do is None else _rows_last(inverse_jacobians)  # (3, 3, S): J_l⁻¹[a, b]
    col = 0
    for block, M in zip(blocks, maps, strict=True):
        k = M.shape[1]
        cols = slice(col, col + k)
        if block.link < 0:
            Rf, tf = base[:3, :3], base[:3, 3]
            w = (Rf @ M[:3])[:, :, None]  # (3, k, 1)
            u = (Rf @ M[3:])[:, :, None]
            d = p - tf[:, None]
        else:
            # einsum, not BLAS (see moved_frames): R_F times the block's twists, (3, 2k, S)
            both = np.einsum(
                "jk,ajs->aks", np.hstack([M[:3], M[3:]]), _rows_last(R[block.link], rows)
            )
            w, u = both[:, :k], both[:, k:]
            d = p - _rows_last(t[block.link], rows)  # (3, S)
        for a in range(3):
            b, c = (a + 1) % 3, (a + 2) % 3
            out = dp[cols, a]
            np.multiply(w[b], d[c], out=out)
            out -= w[c] * d[b]
            out += u[a]
        if do is not None:
            np.einsum("abs,bks->kas", Ji, w, out=do[cols])
        col += k


def _deflected(layout: Layout, obs: Observations, theta: np.ndarray) -> np.ndarray:
    """(N, n) the rows' joint readings with the compliance term at θ added (rad or m)."""
    if not layout.compliant:
        return obs.q
    q = obs.q.copy()
    q[:, list(layout.compliant)] += obs.torques * layout.compliance_at(theta)
    return q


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
    if obs.camera:
        return evaluate_camera(layout, obs, theta, sigma, basis, jacobian)
    if obs.axes:
        return _per_axis(layout, obs, theta, sigma, basis, jacobian)
    model, targets = layout.apply(theta)
    q = _deflected(layout, obs, theta)
    R_rows_last, t_rows_last, tip_rotation, tip_position = model.rows_last_frames(q)
    R, t = R_rows_last.transpose(0, 3, 1, 2), t_rows_last.transpose(0, 2, 1)  # as moved_frames
    if obs.pose:
        rows = None
        measured_t = obs.rotation_t.transpose(1, 2, 0)  # R_measᵀ, rows last
        e = rotvecs(np.einsum("ajs,jbs->abs", tip_rotation, measured_t).transpose(2, 0, 1))
        z = np.concatenate(
            [((tip_position - obs.position.T) / sigma[0]).ravel(), (e.T / sigma[1]).ravel()]
        )
        p = tip_position.T
    else:
        rows = obs.row
        tip_rotation = tip_rotation[:, :, rows]
        local = targets[obs.target].T  # (3, S)
        p_rows_last = np.einsum("ijs,js->is", tip_rotation, local) + tip_position[:, rows]
        z = ((p_rows_last - obs.points.T) / sigma[0]).ravel()
        p = p_rows_last.T
    if not jacobian:
        return z
    S, n_xi = len(p), layout.n_xi
    groups = 2 if obs.pose else 1
    m = len(z)
    Jt = np.empty((layout.size if basis is None else n_xi, m))  # Jᵀ: J is a Fortran view
    derivatives = Jt[:n_xi].reshape(n_xi, groups, 3, S)
    _derivatives_into(
        layout.blocks,
        layout.twist_maps(theta),
        layout.model.world_T_joint1,
        R,
        t,
        rows,
        p,
        inverse_left_jacobians(e) if obs.pose else None,
        derivatives[:, 0],
        derivatives[:, 1] if obs.pose else None,
    )
    nz, nc = layout.n_target_moves, len(layout.compliant)
    dz = None
    if nz:
        per_target = layout.basis.reshape(-1, 3, nz)[obs.target]  # (S, 3, nz)
        dz = np.einsum("ijs,sjz->zis", tip_rotation, per_target).reshape(nz, 3 * S) / sigma[0]
    dc = None
    if nc:
        dc = _compliance_derivatives(layout, obs, R, t, rows, p, e if obs.pose else None, sigma)
    tail = [(n_xi, dz), (n_xi + nz, dc)]
    if basis is None:
        for k in range(groups):
            Jt[:n_xi, 3 * S * k : 3 * S * (k + 1)] /= sigma[k]
        for start, block in tail:
            if block is not None:
                Jt[start : start + len(block)] = block
        return z, Jt.T
    J = np.empty((m, basis.shape[1]))
    for k in range(groups):
        part = slice(3 * S * k, 3 * S * (k + 1))
        np.matmul(Jt[:, part].T, basis[:n_xi] / sigma[k], out=J[part])
    for start, block in tail:
        if block is not None:
            J += block.T @ basis[start : start + len(block)]
    return z, J


def _per_axis(layout: Layout, obs: Observations, theta, sigma, basis, jacobian: bool):
    """:func:`evaluate` of rows with a position std per axis of the measurement frame
    (``obs.axes``; ``sigma``: x, y, z, then the orientation's for pose rows): the plain
    residuals at a unit position std, each coordinate's rows then divided by its own."""
    unit = np.array([1.0, sigma[3]]) if obs.pose else np.ones(1)
    out = evaluate(layout, replace(obs, axes=False), theta, unit, basis, jacobian)
    scale = np.ones(obs.n_residuals)
    count = obs.n_residuals // (6 if obs.pose else 3)  # rows (or seen points) per coordinate
    scale[: 3 * count] = np.repeat(1.0 / np.asarray(sigma[:3], dtype=float), count)
    if not jacobian:
        return out * scale
    z, J = out
    return z * scale, J * scale[:, None]


def noise_group_names(obs: Observations) -> list[str]:
    """The names of the noise groups of :meth:`Observations.groups`, in order."""
    if obs.camera:
        return [f"camera {a} position" for a in "xyz"] + ["orientation"]
    if obs.axes:
        return [f"{a} position" for a in "xyz"] + (["orientation"] if obs.pose else [])
    return ["position", "orientation"] if obs.pose else ["position"]


def evaluate_camera(
    layout: Layout,
    obs: Observations,
    theta: np.ndarray,
    sigma: np.ndarray,
    basis: np.ndarray | None = None,
    jacobian: bool = True,
):
    """:func:`evaluate` for camera rows (``obs.camera``): ``sigma`` (4,) holds the stds of
    the camera's x, y, z position (m) and of the orientation (rad). Residuals: the marker in
    the camera frame, model minus measurement, c = −R_tipᵀ p_tip (x of every row, then y,
    then z), then the orientation error rotvec(R_tip R_measᵀ). With dφ the world-frame
    rotation of the tip and dp its move, dc = −R_tipᵀ (dp + p × dφ) (from d(Rᵀp) =
    Rᵀ(dp + [p]× dφ)) and de = J_l⁻¹ dφ."""
    model, _ = layout.apply(theta)
    q = _deflected(layout, obs, theta)
    R, t, R_tip, t_tip = moved_frames(model, q)
    N = len(q)
    measured = -np.einsum("nij,nj->ni", obs.rotation_t, obs.position)  # −R_Mᵀ p_M
    c = -np.einsum("nji,nj->ni", R_tip, t_tip)
    e = rotvecs(R_tip @ obs.rotation_t)
    scale = np.concatenate([np.asarray(sigma[:3], float), np.full(3, sigma[3])])
    z = (np.hstack([c - measured, e]) / scale).T.ravel()
    if not jacobian:
        return z
    n_xi, nc = layout.n_xi, len(layout.compliant)
    identity = np.broadcast_to(np.eye(3), (N, 3, 3))
    dp, dphi = point_derivatives(
        layout.blocks,
        layout.twist_maps(theta),
        layout.model.world_T_joint1,
        R,
        t,
        None,
        t_tip,
        identity,
    )
    D = np.empty((n_xi + nc, 6, N))
    D[:n_xi, :3] = _camera_rows(R_tip, t_tip, dp, dphi)
    inverse = inverse_left_jacobians(e)
    D[:n_xi, 3:] = _rotated(inverse, dphi)
    for k, j in enumerate(layout.compliant):  # ∂/∂q_j times the row's regressor
        axis = layout.model.signs[j] * R[j][:, :, 2]  # (N, 3) world direction of +q_j
        tau = obs.torques[:, k, None]
        if layout.model.prismatic[j]:
            move, turn = axis, np.zeros_like(axis)
        else:
            move, turn = np.cross(axis, t_tip - t[j]), axis
        D[n_xi + k, :3] = _camera_rows(R_tip, t_tip, (move * tau).T[None], (turn * tau).T[None])[0]
        D[n_xi + k, 3:] = np.einsum("nij,nj->in", inverse, turn * tau)
    D /= scale[None, :, None]
    Jt = D.reshape(n_xi + nc, 6 * N)
    return (z, Jt.T) if basis is None else (z, Jt.T @ basis)  # pose rows have no targets


def _camera_rows(R_tip, p, dp, dphi) -> np.ndarray:
    """(P, 3, N): −R_tipᵀ (dp + p × dφ) of world-frame moves dp and rotations dφ (P, 3, N)
    of the tip at p (N, 3): the derivatives of the marker position in the camera frame."""
    u = dp.copy()
    pt = p.T
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        u[:, a] += pt[b] * dphi[:, c] - pt[c] * dphi[:, b]
    return -_rotated(R_tip, u, transpose=True)


def _rotated(M: np.ndarray, v: np.ndarray, transpose: bool = False) -> np.ndarray:
    """(P, 3, N): M_n v[p, :, n] (or M_nᵀ v) for matrices M (N, 3, 3) and vectors v
    (P, 3, N), as nine broadcast products (einsum is slower here)."""
    out = np.zeros_like(v)
    for i in range(3):
        for j in range(3):
            out[:, i] += (M[:, j, i] if transpose else M[:, i, j]) * v[:, j]
    return out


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
        if e is not None:  # a slide turns nothing
            turn = np.zeros_like(axis) if layout.model.prismatic[j] else axis
            do = np.einsum("sij,sj->si", inverse_left_jacobians(e), turn) * tau[:, None]
            parts.append((do / sigma[1]).T.ravel())
        out.append(np.concatenate(parts))
    return np.array(out)


def design_jacobian(
    model: CpcModel,
    q: np.ndarray,
    *,
    pose: bool,
    targets: np.ndarray | None = None,
    sigma_mm: float | tuple[float, float, float] = 0.1,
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
    each orientation-error component; three ``sigma_mm`` (x, y, z of the measurement
    frame, an observer's) weight each position coordinate by its own (NoiseStdError, a
    ValueError, for stds that are not positive: :func:`~urdfcal.identify.noise.checked_stds`,
    three only for tracker rows). Rows k·r …
    (k+1)·r − 1 belong to configuration k, so that JᵀJ is the information matrix, the
    inverse covariance of the parameters that :func:`refine` would report for such data.
    Parameters: the twists as in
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
    tracker = contact_kind is None
    checked_stds(sigma_mm, sigma_deg if pose and tracker else None, three=tracker)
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
    position = np.ravel(np.asarray(sigma_mm, dtype=float))
    blocks = blocks_for(model, pose, "all")
    obs, layout, sigma, shape, extra = _design_rows(
        model, q, blocks, pose, targets, float(position[0]), sigma_deg
    )
    if position.size == 3:  # a std per axis of the measurement frame: the fit's noise groups
        obs = replace(obs, axes=True)
        sigma = np.concatenate([position / 1000.0, sigma[1:]])
    _, J = evaluate(layout, obs, np.zeros(layout.size), sigma)
    # refine's order (group, coordinate, observation) -> configuration, target, coordinate
    J = J.reshape(shape + (layout.size,)).transpose(1, 2, 0, 3).reshape(-1, layout.size)
    names = tuple(name for b in blocks for name in b.names) + tuple(extra)
    return np.ascontiguousarray(J), names


def _design_rows(
    model: CpcModel,
    q: np.ndarray,
    blocks: list,
    pose: bool,
    targets: np.ndarray | None,
    sigma_mm: float,
    sigma_deg: float,
) -> tuple[Observations, Layout, np.ndarray, tuple[int, int, int], list[str]]:
    """:func:`design_jacobian`'s noise-free observations at ``model`` (poses, or the tip
    origin / ``targets`` (K, 3) tip frame, m, seen in every row), their layout, the noise
    stds (m, rad), the residuals' (group, configuration, target) shape and the names of
    the point moves."""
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
    return obs, layout, sigma, shape, extra
