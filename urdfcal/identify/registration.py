"""Registration: the base frame (world_T_base) and target offsets that put a model's
predicted tip onto the measurements, with the kinematics held fixed. Used by ``fit`` for the
nominal model and by ``check``.

Transforms are named ``a_T_b`` (they map b coordinates to a coordinates); ``world`` is the
measurement frame. Lengths in metres.
"""

from __future__ import annotations

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.closed_form import base_by_svd
from urdfcal.identify.parameters import skew
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import (
    invert_transforms,
    rigid_fit,
    rotations_from_rotvecs,
    transforms_from,
)
from urdfcal.report.residuals import predicted_points

__all__ = [
    "base_and_targets_from_points",
    "base_and_tool_from_poses",
    "base_from_points",
    "base_from_tip_points",
    "base_from_tip_poses",
    "targets_for_base",
    "tool_from_poses",
]

#: Alternations of the base and tool fits at most (each lowers the rotation misfit).
MAX_ALTERNATIONS = 500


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


def base_from_tip_poses(world_T_tip: np.ndarray, base_T_tip: np.ndarray) -> np.ndarray:
    """world_T_base (4, 4) that best maps the predicted tip poses base_T_tip (N, 4, 4) onto
    the measured world_T_tip (N, 4, 4): the SVD base fit of
    :func:`urdfcal.identify.closed_form.base_by_svd` (rotation from the rotations, then the
    mean translation)."""
    return base_by_svd(np.asarray(world_T_tip, float), np.asarray(base_T_tip, float))


def base_from_tip_points(world_p: np.ndarray, base_p: np.ndarray) -> np.ndarray:
    """world_T_base (4, 4) minimising Σ ‖world_T_base · base_p_n − world_p_n‖² (Kabsch):
    the same points (N, 3), m, in the base and in the measurement frame. Raises
    :class:`IdentificationError` for fewer than 3 points."""
    world_p, base_p = np.asarray(world_p, float), np.asarray(base_p, float)
    if len(world_p) < 3:
        raise IdentificationError(
            f"{len(world_p)} measured points cannot place the robot; measure at least 3"
        )
    return rigid_fit(base_p, world_p)


def base_and_targets_from_points(
    points: np.ndarray, base_T_tip: np.ndarray, *, max_iterations: int = 100
) -> tuple[np.ndarray, np.ndarray]:
    """world_T_base (4, 4) and the targets (K, 3) in the tip frame (m) minimising
    Σ ‖world_T_base · base_T_tip_n · target_k − points_nk‖² over the seen targets.

    ``points`` (N, K, 3) measured target positions in the measurement frame, m, NaN where a
    target was not seen; ``base_T_tip`` (N, 4, 4) predicted tip poses. Start: Kabsch on
    the tip origins with every target at the tip origin, then the targets for that base;
    then Gauss-Newton (minimum-norm steps, so offsets that the data cannot tell from the
    base, as when the tip never turns, stay small) until the steps vanish.
    """
    points = np.asarray(points, float)
    base_T_tip = np.asarray(base_T_tip, float)
    seen = np.isfinite(points).all(axis=-1)  # (N, K)
    rows, ks = np.nonzero(seen)
    y = points[rows, ks]  # (M, 3)
    R_tip, p_tip = base_T_tip[rows, :3, :3], base_T_tip[rows, :3, 3]
    K = points.shape[1]
    world_T_base = base_from_tip_points(y, p_tip)
    targets = _targets_for_base(world_T_base, R_tip, p_tip, y, ks, K)

    def residual(W: np.ndarray, t: np.ndarray) -> np.ndarray:
        x = np.einsum("mij,mj->mi", R_tip, t[ks]) + p_tip
        return x @ W[:3, :3].T + W[:3, 3] - y

    r = residual(world_T_base, targets)
    cost = float(np.sum(r**2))
    for _ in range(max_iterations):
        x_world = (np.einsum("mij,mj->mi", R_tip, targets[ks]) + p_tip) @ world_T_base[:3, :3].T
        J = np.zeros((len(y), 3, 6 + 3 * K))
        J[:, :, :3] = -skew(x_world)  # left perturbation exp(δω) of the base rotation
        J[:, :, 3:6] = np.eye(3)
        block = np.einsum("ij,mjk->mik", world_T_base[:3, :3], R_tip)
        for k in range(K):
            J[ks == k, :, 6 + 3 * k : 9 + 3 * k] = block[ks == k]
        step = np.linalg.lstsq(J.reshape(-1, J.shape[-1]), -r.reshape(-1), rcond=None)[0]
        for halving in range(30):  # the full Gauss-Newton step, halved until the cost drops
            scale = 0.5**halving
            W = transforms_from(
                rotations_from_rotvecs(scale * step[:3]) @ world_T_base[:3, :3],
                world_T_base[:3, 3] + scale * step[3:6],
            )
            t = targets + scale * step[6:].reshape(K, 3)
            r_new = residual(W, t)
            new_cost = float(np.sum(r_new**2))
            if new_cost <= cost:
                break
        else:
            break  # no step lowers the cost: at the minimum to rounding
        decrease = cost - new_cost
        world_T_base, targets, r, cost = W, t, r_new, new_cost
        if scale * np.max(np.abs(step)) < 1e-15 or decrease <= 1e-15 * cost:
            break
    return world_T_base, targets


def _targets_for_base(W, R_tip, p_tip, y, ks, K) -> np.ndarray:
    """Targets (K, 3) in the tip frame that best explain the points for a fixed base."""
    local = np.einsum("mji,mj->mi", R_tip, (y - W[:3, 3]) @ W[:3, :3] - p_tip)
    out = np.zeros((K, 3))
    for k in range(K):
        if np.any(ks == k):
            out[k] = local[ks == k].mean(axis=0)
    return out


def targets_for_base(
    world_T_base: np.ndarray, points: np.ndarray, base_T_tip: np.ndarray
) -> np.ndarray:
    """Targets (K, 3) in the tip frame (m) minimising Σ ‖world_T_base · base_T_tip_n ·
    target_k − points_nk‖² for a known world_T_base (4, 4): the mean of each target's seen
    points mapped into the tip frame. ``points`` (N, K, 3), NaN where unseen."""
    points = np.asarray(points, float)
    seen = np.isfinite(points).all(axis=-1)
    rows, ks = np.nonzero(seen)
    R_tip, p_tip = base_T_tip[rows, :3, :3], base_T_tip[rows, :3, 3]
    return _targets_for_base(world_T_base, R_tip, p_tip, points[rows, ks], ks, points.shape[1])


def tool_from_poses(world_T_measured: np.ndarray, world_T_tip: np.ndarray) -> np.ndarray:
    """tip_T_measured (4, 4) minimising Σ ‖world_T_tip_n · X − world_T_measured_n‖ (the
    measured frame fixed to the tip link): rotation from the SVD of Σ R_tipᵀ R_meas,
    translation as the mean of R_tipᵀ (t_meas − t_tip). Both (N, 4, 4), m."""
    local = invert_transforms(world_T_tip) @ world_T_measured
    return transforms_from(_svd_rotation(local[:, :3, :3].sum(axis=0)), local[:, :3, 3].mean(0))


def base_and_tool_from_poses(
    world_T_measured: np.ndarray, base_T_tip: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(world_T_base, tip_T_measured) (4, 4) with world_T_base · base_T_tip_n ·
    tip_T_measured ≈ world_T_measured_n (N, 4, 4): the rotations by alternating the two
    SVD fits (each lowers Σ ‖R_W R_n R_X − R_meas‖²) until they settle, then both
    translations at once by linear least squares."""
    R_meas, t_meas = world_T_measured[:, :3, :3], world_T_measured[:, :3, 3]
    R, t = base_T_tip[:, :3, :3], base_T_tip[:, :3, 3]
    R_X = np.eye(3)
    for _ in range(MAX_ALTERNATIONS):
        R_W = _svd_rotation(np.einsum("nij,nkj->ik", R_meas, R @ R_X))
        new = _svd_rotation(np.einsum("nji,njk->ik", R_W @ R, R_meas))
        settled = np.max(np.abs(new - R_X)) < 1e-15
        R_X = new
        if settled:
            break
    # t_meas − R_W t = t_W + R_W R_n t_X: 3N equations in (t_W, t_X)
    lhs = np.concatenate([np.broadcast_to(np.eye(3), R.shape), R_W @ R], axis=2)
    rhs = t_meas - t @ R_W.T
    solution = np.linalg.lstsq(lhs.reshape(-1, 6), rhs.reshape(-1), rcond=None)[0]
    return transforms_from(R_W, solution[:3]), transforms_from(R_X, solution[3:])


def _svd_rotation(C: np.ndarray) -> np.ndarray:
    """The rotation R (3, 3) maximising trace(Rᵀ C) (with the determinant correction)."""
    U, _, Vt = np.linalg.svd(C)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
