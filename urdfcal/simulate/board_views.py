"""Where a camera on a robot sees a calibration board: eye-in-hand (camera on the tip,
board fixed in the world) or eye-to-hand (camera fixed in the world, board on the tip).

Frames: ``base_T_tip`` from the chain's FK, ``tip_T_camera`` / ``world_T_camera`` the
camera mount (OpenCV camera frame: x right, y down, z forward), ``world_T_board`` /
``tip_T_board`` the board (its OpenCV frame, :mod:`urdfcal.data.boards`); the world is the
chain's base. Lengths in metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.path import Path as MplPath
from scipy.spatial.transform import Rotation

from urdfcal.data.corner_table import Corners
from urdfcal.data.detect import Detection
from urdfcal.model.board import Board
from urdfcal.model.spatial import invert_transforms, transforms_from
from urdfcal.robot.chain import Chain
from urdfcal.simulate.render import Camera, project_corners, undistort


def board_ahead(world_T_camera: np.ndarray, board: Board, distance_m: float) -> np.ndarray:
    """world_T_board (4, 4): the board's centre ``distance_m`` straight ahead of the camera,
    its face towards the camera (its +z along the camera's +z), its x along the camera's."""
    x0, y0, x1, y1 = board.extent()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    camera_T_board = transforms_from(np.eye(3), np.array([0.0, 0.0, distance_m]) - centre)
    return world_T_camera @ camera_T_board


def camera_T_board_eye_in_hand(
    chain: Chain, q: np.ndarray, tip_T_camera: np.ndarray, world_T_board: np.ndarray
) -> np.ndarray:
    """(N, 4, 4) the board in the camera frame for configurations ``q`` (N, n)."""
    world_T_camera = chain.fk(q) @ tip_T_camera
    return invert_transforms(world_T_camera) @ world_T_board


def camera_T_board_eye_to_hand(
    chain: Chain, q: np.ndarray, world_T_camera: np.ndarray, tip_T_board: np.ndarray
) -> np.ndarray:
    """(N, 4, 4) the board (on the tip) in the fixed camera's frame for ``q`` (N, n)."""
    return invert_transforms(world_T_camera)[None] @ chain.fk(q) @ tip_T_board


def whole_board_in_view(
    board: Board,
    camera_T_board: np.ndarray,
    camera: Camera,
    *,
    margin_px: float = 10.0,
    max_tilt_deg: float = 50.0,
) -> np.ndarray:
    """(N,) bool: the whole printed board (its corners and outline) lies at least
    ``margin_px`` inside the image, in front of the camera, its face turned at most
    ``max_tilt_deg`` from the line of sight to its origin. The check is made on the rays
    (inside the undistorted image outline), not on projected pixels: beyond the image a
    distortion polynomial folds back, and a point far outside would project inside."""
    polygon = image_outline(camera, margin_px)
    x0, y0, x1, y1 = board.extent()
    corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    points = np.concatenate([board.points, corners])
    R, t = camera_T_board[:, :3, :3], camera_T_board[:, :3, 3]
    p = np.einsum("nij,pj->npi", R, points) + t[:, None, :]  # (N, P, 3), camera frame
    sight = t / np.linalg.norm(t, axis=1, keepdims=True)
    facing = np.einsum("ni,ni->n", sight, R[:, :, 2]) >= np.cos(np.radians(max_tilt_deg))
    ahead = p[..., 2].min(axis=1) > 0.05
    return facing & ahead & _inside(polygon, p).all(axis=1)


def image_outline(camera: Camera, margin_px: float) -> MplPath:
    """The image's outline, ``margin_px`` inside its edge pixels, as normalised image
    coordinates (x/z, y/z): the rays that land inside the image."""
    w, h = camera.size
    edge = np.linspace(0.0, 1.0, 33)
    lo, hi = np.array([margin_px, margin_px]), np.array([w - 1.0, h - 1.0]) - margin_px
    sides = [
        np.stack([lo[0] + edge * (hi[0] - lo[0]), np.full(33, lo[1])], axis=1),
        np.stack([np.full(33, hi[0]), lo[1] + edge * (hi[1] - lo[1])], axis=1),
        np.stack([hi[0] - edge * (hi[0] - lo[0]), np.full(33, hi[1])], axis=1),
        np.stack([np.full(33, lo[0]), hi[1] - edge * (hi[1] - lo[1])], axis=1),
    ]
    return MplPath(undistort(np.concatenate(sides)[:, None, :], camera))


def _inside(polygon: MplPath, points: np.ndarray) -> np.ndarray:
    """(..., ) bool: points (..., 3) in the camera frame, in front of it, whose rays fall
    inside ``polygon`` (:func:`image_outline`)."""
    z = points[..., 2:]
    rays = points[..., :2] / np.where(z > 0, z, 1.0)
    inside = polygon.contains_points(rays.reshape(-1, 2)).reshape(rays.shape[:-1])
    return inside & (z[..., 0] > 0)


def random_turn(rng: np.random.Generator, angle_deg: float) -> np.ndarray:
    """(4, 4) a rotation by ``angle_deg`` about a random axis."""
    axis = rng.normal(size=3)
    rotvec = np.radians(angle_deg) * axis / np.linalg.norm(axis)
    return transforms_from(Rotation.from_rotvec(rotvec).as_matrix(), np.zeros(3))


def exact_corners(
    board: Board,
    camera: Camera,
    camera_T_board: np.ndarray,
    q: np.ndarray,
    joint_names: Sequence[str],
    *,
    names: Sequence[str] | None = None,
    split: Sequence[str] | None = None,
) -> Corners:
    """The corners table of views ``camera_T_board`` (N, 4, 4) at joints ``q`` (N, n), with
    every corner that projects inside the image exactly where the camera model puts it (no
    image, no detection): noise-free data for a fit. ``names`` default to view_000, ...;
    ``split`` to train."""
    polygon = image_outline(camera, 0.0)
    detections = []
    for T in camera_T_board:
        ids = np.flatnonzero(_inside(polygon, board.points @ T[:3, :3].T + T[:3, 3]))
        detections.append(Detection(ids, project_corners(board, T, camera)[ids], "", math.nan))
    names = names or [f"view_{k:03d}" for k in range(len(q))]
    return Corners.of_detections(
        board, camera.size, joint_names, names, q, split or ["train"] * len(q), detections
    )
