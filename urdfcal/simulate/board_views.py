"""Where a camera on a robot sees a calibration board: eye-in-hand (camera on the tip,
board fixed in the world) or eye-to-hand (camera fixed in the world, board on the tip).

Frames: ``base_T_tip`` from the chain's FK, ``tip_T_camera`` / ``world_T_camera`` the
camera mount (OpenCV camera frame: x right, y down, z forward), ``world_T_board`` /
``tip_T_board`` the board (its OpenCV frame, :mod:`urdfcal.data.boards`); the world is the
chain's base. Lengths in metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.data.boards import Board
from urdfcal.model.spatial import invert_transforms, transforms_from
from urdfcal.robot.chain import Chain
from urdfcal.simulate.render import Camera, project_corners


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
    """(N,) bool: every corner of the board projects at least ``margin_px`` inside the image,
    the board is in front of the camera and its face is turned at most ``max_tilt_deg``
    from the line of sight to its origin."""
    w, h = camera.size
    seen = np.zeros(len(camera_T_board), dtype=bool)
    for k, T in enumerate(camera_T_board):
        points = board.object_points() @ T[:3, :3].T + T[:3, 3]
        sight = T[:3, 3] / np.linalg.norm(T[:3, 3])
        if points[:, 2].min() <= 0.05 or sight @ T[:3, 2] < np.cos(np.radians(max_tilt_deg)):
            continue
        uv = project_corners(board, T, camera)
        inside = (uv >= margin_px) & (uv <= np.array([w - 1, h - 1]) - margin_px)
        seen[k] = bool(inside.all())
    return seen


def random_turn(rng: np.random.Generator, angle_deg: float) -> np.ndarray:
    """(4, 4) a rotation by ``angle_deg`` about a random axis."""
    axis = rng.normal(size=3)
    rotvec = np.radians(angle_deg) * axis / np.linalg.norm(axis)
    return transforms_from(Rotation.from_rotvec(rotvec).as_matrix(), np.zeros(3))
