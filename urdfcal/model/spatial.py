"""Batched rigid-transform helpers (float64, shape (..., 4, 4)).

Transforms are named ``a_T_b``: they map coordinates in frame b to frame a. Rotations
come from :mod:`scipy.spatial.transform`; this module only stacks and inverts them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

Z_AXIS = np.array([0.0, 0.0, 1.0])


def transforms_from(rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """Stack rotations (..., 3, 3) and translations (..., 3) into transforms (..., 4, 4)."""
    rotations = np.asarray(rotations, dtype=float)
    shape = np.broadcast_shapes(rotations.shape[:-2], np.shape(translations)[:-1])
    out = np.zeros(shape + (4, 4))
    out[..., :3, :3] = rotations
    out[..., :3, 3] = translations
    out[..., 3, 3] = 1.0
    return out


def invert_transforms(a_T_b: np.ndarray) -> np.ndarray:
    """b_T_a from a_T_b, for any leading shape (..., 4, 4)."""
    rotation_t = np.swapaxes(a_T_b[..., :3, :3], -1, -2)
    translation = -np.einsum("...ij,...j->...i", rotation_t, a_T_b[..., :3, 3])
    return transforms_from(rotation_t, translation)


def rot_x_pi() -> np.ndarray:
    """The half turn about x, (4, 4): it maps z to -z and conjugates Rot_z(x) to Rot_z(-x)."""
    return np.diag([1.0, -1.0, -1.0, 1.0])


def rotations_from_rotvecs(rotvecs: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from rotation vectors (..., 3), rad."""
    rotvecs = np.asarray(rotvecs, dtype=float)
    flat = Rotation.from_rotvec(rotvecs.reshape(-1, 3)).as_matrix()
    return flat.reshape(rotvecs.shape[:-1] + (3, 3))


def rotvecs_from_rotations(rotations: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3), rad, from rotation matrices (..., 3, 3)."""
    rotations = np.asarray(rotations, dtype=float)
    flat = Rotation.from_matrix(rotations.reshape(-1, 3, 3)).as_rotvec()
    return flat.reshape(rotations.shape[:-2] + (3,))


def rotation_angles(rotations: np.ndarray) -> np.ndarray:
    """Rotation angles (...,), rad in [0, π], of rotation matrices (..., 3, 3):
    atan2(‖axial part‖, trace − 1), from the antisymmetric part 2 sin θ·axis and the trace
    1 + 2 cos θ, accurate to round-off at any angle (as the norm of
    :func:`rotvecs_from_rotations`, without its conversion through quaternions)."""
    R = np.asarray(rotations, dtype=float)
    axial = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]]
    )
    trace = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    return np.arctan2(np.sqrt(np.sum(axial**2, axis=0)), trace - 1.0)


def axis_motions(axes: np.ndarray, prismatic: bool, q: np.ndarray) -> np.ndarray:
    """URDF joint motions (N, 4, 4): rotation about, or translation along, the unit
    ``axes`` (3,) by q (N,), rad or m."""
    q = np.asarray(q, dtype=float)
    if prismatic:
        return transforms_from(np.broadcast_to(np.eye(3), q.shape + (3, 3)), q[:, None] * axes)
    return transforms_from(rotations_from_rotvecs(q[:, None] * axes), np.zeros(q.shape + (3,)))


def rigid_fit(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """target_T_source (4, 4) minimising Σ ‖T·source_k − target_k‖² over points (M, 3), m
    (Kabsch, with the determinant correction; no scale)."""
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    U, _, Vt = np.linalg.svd((target - ct).T @ (source - cs))
    rotation = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return transforms_from(rotation, ct - rotation @ cs)
