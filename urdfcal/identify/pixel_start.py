"""The start of a pixel fit, with OpenCV (the optional ``camera`` extra, imported here
only): the intrinsics from ``cv2.calibrateCamera`` on the same corners, the board pose in
the camera frame of each image (camera_T_board, m) from ``cv2.solvePnP``, and from those
the nominal model with its base and measured frame fitted (as for camera pose rows).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.pixel_residuals import Corners
from urdfcal.identify.registration import base_and_tool_from_poses
from urdfcal.model.cpc import CpcModel
from urdfcal.model.pinhole import CameraIntrinsics
from urdfcal.model.spatial import invert_transforms, rotations_from_rotvecs, transforms_from

#: Corners an image needs for its own board pose (PnP) and for calibrateCamera.
MIN_PNP_CORNERS = 4
MIN_CALIBRATION_CORNERS = 6


def opencv():
    """The cv2 module, or an IdentificationError saying how to install it."""
    try:
        import cv2
    except ImportError:
        raise IdentificationError(
            "the pixel kind needs OpenCV: pip install 'urdfcal[camera]' (opencv-python-headless)"
        ) from None
    return cv2


def _per_image(corners: Corners, minimum: int) -> list[np.ndarray]:
    """The corner indices of every image with at least ``minimum`` corners."""
    order = np.argsort(corners.image, kind="stable")
    bounds = np.searchsorted(corners.image[order], np.arange(len(corners.q) + 1))
    groups = [order[bounds[k] : bounds[k + 1]] for k in range(len(corners.q))]
    return [g for g in groups if len(g) >= minimum]


def calibrate_camera(corners: Corners, size: tuple[int, int]) -> CameraIntrinsics:
    """Intrinsics (k1, k2, p1, p2, k3) from cv2.calibrateCamera on the images with at least
    MIN_CALIBRATION_CORNERS corners of a planar board (board_z = 0)."""
    cv2 = opencv()
    groups = _per_image(corners, MIN_CALIBRATION_CORNERS)
    if len(groups) < 3:
        raise IdentificationError(
            f"--fit-intrinsics needs at least 3 images with {MIN_CALIBRATION_CORNERS} corners or "
            f"more; {len(groups)} have them"
        )
    if np.any(corners.X[:, 2] != 0.0):
        raise IdentificationError(
            "--fit-intrinsics starts from cv2.calibrateCamera, which needs a planar board "
            "(board_z = 0): give --intrinsics"
        )
    objects = [corners.X[g].astype(np.float32) for g in groups]
    pixels = [corners.uv[g].astype(np.float32).reshape(-1, 1, 2) for g in groups]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    _, K, d, _, _ = cv2.calibrateCamera(objects, pixels, size, None, None, criteria=criteria)
    return CameraIntrinsics.from_matrix(size[0], size[1], K, d)


def board_poses(corners: Corners, intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """(images (k,), camera_T_board (k, 4, 4) m) by cv2.solvePnP (iterative, from the
    planar IPPE solution) for the images with at least MIN_PNP_CORNERS corners."""
    cv2 = opencv()
    K, d = intrinsics.matrix, intrinsics.distortion
    planar = bool(np.all(corners.X[:, 2] == 0.0))
    images, poses = [], []
    for g in _per_image(corners, MIN_PNP_CORNERS):
        X, uv = corners.X[g], corners.uv[g]
        method = cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_SQPNP
        ok, r, t = cv2.solvePnP(X, uv, K, d, flags=method)
        if ok:
            ok, r, t = cv2.solvePnP(X, uv, K, d, r, t, True, cv2.SOLVEPNP_ITERATIVE)
        if ok:
            images.append(int(corners.image[g[0]]))
            poses.append(transforms_from(rotations_from_rotvecs(r.reshape(1, 3))[0], t.ravel()))
    if len(images) < 3:
        raise IdentificationError(
            f"only {len(images)} images give a board pose (at least {MIN_PNP_CORNERS} corners "
            "each); a pixel fit needs at least 3"
        )
    return np.array(images), np.array(poses)


def measured_poses(camera_T_board: np.ndarray, camera_on: str) -> np.ndarray:
    """world_T_measured (k, 4, 4) of :mod:`urdfcal.identify.pixel_residuals` for board
    poses in the camera frame: board_T_camera (camera on the tip) or camera_T_board."""
    return invert_transforms(camera_T_board) if camera_on == "tip" else camera_T_board


def start_misfit(model: CpcModel, q: np.ndarray, camera_T_board: np.ndarray, camera_on: str):
    """RMS distance (m) between the board's origin in the camera frame as ``model`` (a
    :func:`start_model`) predicts it at q (k, n) and as PnP measured it."""
    predicted = model.fk(q)
    camera_T_board_model = predicted if camera_on == "world" else invert_transforms(predicted)
    error = camera_T_board_model[:, :3, 3] - camera_T_board[:, :3, 3]
    return float(np.sqrt(np.mean(np.sum(error * error, axis=1))))


def start_model(
    template: CpcModel, q: np.ndarray, camera_T_board: np.ndarray, camera_on: str
) -> CpcModel:
    """The template (base-link world) with its base and measured frame fitted to the board
    poses of the rows q (k, n): world_T_base and tip_T_measured by alternating SVD fits."""
    template = replace(template, tip_on_last_joint=False)
    world_T_measured = measured_poses(camera_T_board, camera_on)
    world_T_base, tip_T_measured = base_and_tool_from_poses(world_T_measured, template.fk(q))
    links = template.links.copy()
    links[-1] = links[-1] @ tip_T_measured
    return replace(template, world_T_joint1=world_T_base @ template.world_T_joint1, links=links)
