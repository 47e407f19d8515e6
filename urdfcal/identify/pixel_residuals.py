"""Board corners reprojected through the CPC model and a pinhole camera: residuals in
pixels and their exact Jacobian with respect to the kinematic parameters (the complete
minimal set of :mod:`urdfcal.identify.parameters`, the measured frame estimated) and the
intrinsics.

The model's measured frame M (``world_T_measured = model.fk(q)``) depends on where the
camera is:

- ``camera_on="tip"`` (eye-in-hand): the world is the board frame, M the camera frame; a
  board corner X (board frame, m) is at P = R_Mᵀ (X − t_M) in the camera frame;
- ``camera_on="world"``: the world is the camera frame, M the board frame on the tip
  link; P = R_M X + t_M.

With (dφ, dp) the world-frame turn and move of M, dP = dp + dφ × (P − t_M) for the board
on the tip, and dP = −R_Mᵀ (dp + dφ × (X − t_M)) for the camera on it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from urdfcal.identify.jacobian import moved_frames, point_derivatives
from urdfcal.identify.parameters import Layout
from urdfcal.model.pinhole import project

CAMERA_ON = ("tip", "world")


@dataclass(frozen=True)
class Corners:
    """The observations: per image (M) the joint readings ``q`` (M, n); per corner (S) its
    ``image`` index, pixels ``uv`` (S, 2) and board point ``X`` (S, 3), m."""

    q: np.ndarray
    image: np.ndarray
    uv: np.ndarray
    X: np.ndarray

    @classmethod
    def of(cls, data) -> Corners:
        """From :class:`urdfcal.data.corners.PixelMeasurements`."""
        return cls(np.asarray(data.q, float), data.image, data.uv, data.board_points)


@dataclass(frozen=True)
class PixelLayout:
    """θ = (ξ of the kinematic blocks, the free intrinsics): ``kinematics`` the kinematic
    layout, ``intrinsics`` (9,) the start, ``free`` the indices of the fitted entries."""

    kinematics: Layout
    intrinsics: np.ndarray
    free: tuple[int, ...] = ()

    @property
    def size(self) -> int:
        return self.kinematics.n_xi + len(self.free)

    def apply(self, theta: np.ndarray):
        """(model, intrinsics vector (9,)) at θ."""
        n_xi = self.kinematics.n_xi
        model, _ = self.kinematics.apply(theta[:n_xi])
        values = self.intrinsics.copy()
        values[list(self.free)] = values[list(self.free)] + theta[n_xi:]
        return model, values

    def moved(self, theta: np.ndarray) -> PixelLayout:
        """The same layout around its values at θ (θ = 0 there)."""
        model, values = self.apply(theta)
        return replace(self, kinematics=replace(self.kinematics, model=model), intrinsics=values)


def camera_points(world_T_measured: np.ndarray, corners: Corners, camera_on: str) -> np.ndarray:
    """(S, 3) the corners in the camera frame, m, for the measured frames (M, 4, 4)."""
    R = world_T_measured[corners.image, :3, :3]
    t = world_T_measured[corners.image, :3, 3]
    if camera_on == "world":
        return np.einsum("sij,sj->si", R, corners.X) + t
    return np.einsum("sji,sj->si", R, corners.X - t)


def reprojection(layout: PixelLayout, corners: Corners, theta: np.ndarray, camera_on: str):
    """(S, 2) predicted minus measured pixels at θ (NaN for a corner behind the camera)."""
    model, values = layout.apply(theta)
    P = camera_points(model.fk(corners.q), corners, camera_on)
    return project(P, values).uv - corners.uv


def evaluate(
    layout: PixelLayout, corners: Corners, theta: np.ndarray, camera_on: str, jacobian=True
):
    """Residuals z (2S,) in pixels (u of every corner, then v) at θ and, if asked, their
    Jacobian (2S, size). A corner behind the camera gets a large finite residual (1e6 px)
    and a zero Jacobian row, so that no solver step is taken into such a state."""
    model, values = layout.apply(theta)
    R_all, t_all, R_tip, t_tip = moved_frames(model, corners.q)
    k = corners.image
    R, t = R_tip[k], t_tip[k]
    if camera_on == "world":
        offset = np.einsum("sij,sj->si", R, corners.X)  # P − t_M, world (= camera) frame
        P = offset + t
    else:
        offset = corners.X - t  # X − t_M, world (= board) frame
        P = np.einsum("sji,sj->si", R, offset)
    projection = project(P, values, jacobians=jacobian)
    z = projection.uv - corners.uv
    behind = ~np.isfinite(z).all(axis=1)
    z[behind] = 1e6
    z = z.T.ravel()
    if not jacobian:
        return z
    kin = layout.kinematics
    M = len(corners.q)
    dp, dphi = point_derivatives(
        kin.blocks,
        kin.twist_maps(theta[: kin.n_xi]),
        kin.model.world_T_joint1,
        R_all,
        t_all,
        None,
        t_tip,
        np.broadcast_to(np.eye(3), (M, 3, 3)),
    )
    dP = _point_moves(dp[:, :, k], dphi[:, :, k], offset, R, camera_on)  # (P, 3, S)
    J = np.empty((2, len(k), layout.size))
    J[:, :, : kin.n_xi] = np.einsum("sai,pis->asp", projection.d_point, dP)
    if layout.free:
        J[:, :, kin.n_xi :] = projection.d_intrinsics[:, :, list(layout.free)].transpose(1, 0, 2)
    J[:, behind] = 0.0
    return z, J.reshape(2 * len(k), layout.size)


def _point_moves(dp, dphi, offset, R, camera_on: str) -> np.ndarray:
    """(P, 3, S) camera-frame moves of the corners for world-frame moves dp and turns dφ
    (P, 3, S) of the measured frame; ``offset`` (S, 3) the corner less t_M, world axes."""
    o = offset.T[None]  # (1, 3, S)
    cross = np.stack(
        [
            dphi[:, 1] * o[:, 2] - dphi[:, 2] * o[:, 1],
            dphi[:, 2] * o[:, 0] - dphi[:, 0] * o[:, 2],
            dphi[:, 0] * o[:, 1] - dphi[:, 1] * o[:, 0],
        ],
        axis=1,
    )
    move = dp + cross
    if camera_on == "world":
        return move
    return -np.einsum("sji,pjs->pis", R, move)
