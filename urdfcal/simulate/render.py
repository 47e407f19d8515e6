"""Rendered camera images of a calibration board, for tests and scripts.

The board's picture (:meth:`urdfcal.data.boards.Board.picture`) is seen by a pinhole camera
with OpenCV's radial-tangential distortion: every output pixel is undistorted to a ray, the
ray meets the board plane, and the board point is looked up in the picture (``cv2.remap``,
bilinear), on a grid ``supersample`` times finer than the output, then averaged down to
the output pixels (area sampling). Optical blur (Gaussian, sigma in output pixels), a
lighting gain and offset, and Gaussian grey-level noise follow. Pixels follow OpenCV: x
right, y down, the centre of the top-left pixel at (0, 0). ``camera_T_board`` (4, 4) is the
board frame in the camera frame (x right, y down, z forward), m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from urdfcal.data.boards import Board
from urdfcal.data.cv import cv2

#: Picture resolution (px per m) and its white margin (px) used for rendering.
PX_PER_M = 5000.0
MARGIN_PX = 400


@dataclass(frozen=True)
class Camera:
    """Intrinsics: ``matrix`` (3, 3) K in pixels, ``distortion`` (5,) k1 k2 p1 p2 k3 and the
    image ``size`` (width, height), pixels."""

    matrix: np.ndarray
    distortion: np.ndarray
    size: tuple[int, int]


@dataclass(frozen=True)
class Look:
    """How an image degrades: Gaussian blur sigma (output px), lighting ``gain`` and
    ``offset`` (grey levels), Gaussian noise sigma (grey levels)."""

    blur_px: float = 0.0
    gain: float = 1.0
    offset: float = 0.0
    noise: float = 0.0


def project_corners(board: Board, camera_T_board: np.ndarray, camera: Camera) -> np.ndarray:
    """(N, 2) the board's corners (id order) in the image, pixels (the truth a detector
    should find)."""
    cv = cv2()
    rvec = cv.Rodrigues(np.asarray(camera_T_board[:3, :3], dtype=float))[0]
    uv, _ = cv.projectPoints(
        board.object_points(),
        rvec,
        camera_T_board[:3, 3].astype(float),
        camera.matrix,
        camera.distortion,
    )
    return uv.reshape(-1, 2)


def render(
    board: Board,
    camera_T_board: np.ndarray,
    camera: Camera,
    look: Look = Look(),
    *,
    rng: np.random.Generator | None = None,
    supersample: int = 3,
) -> np.ndarray:
    """The grey image (height, width) uint8 the camera takes of the board (module
    docstring); the background beyond the picture's margin is white."""
    cv = cv2()
    picture = board.picture(PX_PER_M, MARGIN_PX)
    map_x, map_y = _board_map(board, camera_T_board, camera, supersample)
    fine = cv.remap(
        picture.astype(np.float32),
        map_x,
        map_y,
        cv.INTER_LINEAR,
        borderMode=cv.BORDER_CONSTANT,
        borderValue=255.0,
    )
    w, h = camera.size
    image = fine.reshape(h, supersample, w, supersample).mean(axis=(1, 3))
    if look.blur_px > 0:
        image = cv.GaussianBlur(image, (0, 0), look.blur_px)
    image = look.gain * image + look.offset
    if look.noise > 0:
        image = image + (rng or np.random.default_rng(0)).normal(0.0, look.noise, image.shape)
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def _board_map(
    board: Board, camera_T_board: np.ndarray, camera: Camera, supersample: int
) -> tuple[np.ndarray, np.ndarray]:
    """For every sample of the fine output grid, its position in the board's picture
    (float32 maps for ``cv2.remap``; far outside where the ray misses the board plane)."""
    w, h = camera.size
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    u = (np.arange(w)[:, None] + offsets).ravel()
    v = (np.arange(h)[:, None] + offsets).ravel()
    x, y = _rays(camera, u, v)
    R, t = camera_T_board[:3, :3], camera_T_board[:3, 3]
    normal = R[:, 2]
    along = x * normal[0] + y * normal[1] + normal[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (normal @ t) / along
    hit = np.isfinite(depth) & (depth > 0)
    depth = np.where(hit, depth, 0.0)
    x0, y0, _, _ = board.extent()
    maps = []
    for axis, origin in ((0, x0), (1, y0)):  # board = R^T (depth * ray - t)
        along_axis = depth * (R[0, axis] * x + R[1, axis] * y + R[2, axis]) - R[:, axis] @ t
        pixel = (along_axis - origin) * PX_PER_M + MARGIN_PX - 0.5
        maps.append(np.where(hit, pixel, -1e6).astype(np.float32))
    return maps[0], maps[1]


#: The undistortion is computed on a grid of this step (output px) and interpolated by a
#: bicubic spline (scipy's ``RectBivariateSpline``; error far below 1e-3 px).
RAY_STEP_PX = 4


def _rays(camera: Camera, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates x/z, y/z (len(v), len(u)) of the pixel grid ``u`` x ``v``."""
    from scipy.interpolate import RectBivariateSpline

    w, h = camera.size
    step = RAY_STEP_PX
    gu = np.arange(-2 * step, w + 3 * step, step, dtype=float)
    gv = np.arange(-2 * step, h + 3 * step, step, dtype=float)
    grid = np.stack(np.meshgrid(gu, gv), axis=-1).reshape(-1, 1, 2)
    rays = undistort(grid, camera).reshape(len(gv), len(gu), 2)
    x = RectBivariateSpline(gv, gu, rays[..., 0])(v, u)
    y = RectBivariateSpline(gv, gu, rays[..., 1])(v, u)
    return x, y


def undistort(pixels: np.ndarray, camera: Camera) -> np.ndarray:
    """(N, 2) normalised image coordinates (x/z, y/z) of ``pixels`` (N, 1, 2), iterated to
    convergence (OpenCV 4's ``undistortPointsIter``, OpenCV 5's ``undistortPoints``)."""
    cv = cv2()
    criteria = (cv.TERM_CRITERIA_COUNT | cv.TERM_CRITERIA_EPS, 40, 1e-12)
    args = (pixels, camera.matrix, camera.distortion, None, None)
    if hasattr(cv, "undistortPointsIter"):
        return cv.undistortPointsIter(*args, criteria).reshape(-1, 2)
    return cv.undistortPoints(*args, criteria=criteria).reshape(-1, 2)
