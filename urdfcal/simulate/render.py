"""Rendered camera images of a calibration board, for tests and scripts.

The board's picture (:func:`urdfcal.data.boards.picture`) is seen by a pinhole camera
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

from urdfcal.data.boards import picture
from urdfcal.data.cv import cv2
from urdfcal.model.board import Board

#: Picture resolution (px per m) and its white margin (px) used for rendering.
PX_PER_M = 5000.0
MARGIN_PX = 8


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
        board.points,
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
    docstring); the background is white. ``rng`` draws the noise (default: seeded 0);
    ``supersample`` samples per output pixel along each axis."""
    cv = cv2()
    w, h = camera.size
    image = np.full((h, w), 255.0)
    rays = _Rays(camera)
    box = rays.board_box(board, camera_T_board)
    if box is not None:
        (c0, r0), (c1, r1) = box
        offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
        u = (np.arange(c0, c1)[:, None] + offsets).ravel()
        v = (np.arange(r0, r1)[:, None] + offsets).ravel()
        map_x, map_y = _board_map(board, camera_T_board, *rays.at(u, v))
        fine = cv.remap(
            picture(board, PX_PER_M, MARGIN_PX).astype(np.float32),
            map_x,
            map_y,
            cv.INTER_LINEAR,
            borderMode=cv.BORDER_CONSTANT,
            borderValue=255.0,
        )
        shape = (r1 - r0, supersample, c1 - c0, supersample)
        image[r0:r1, c0:c1] = fine.reshape(shape).mean(axis=(1, 3))
    if look.blur_px > 0:
        image = cv.GaussianBlur(image, (0, 0), look.blur_px)
    image = look.gain * image + look.offset
    if look.noise > 0:
        image = image + (rng or np.random.default_rng(0)).normal(0.0, look.noise, image.shape)
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def _to_board(
    camera_T_board: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the rays (x, y, 1) (camera frame) meet the board plane: board x, y (m) and
    whether they do (in front of the camera)."""
    R, t = camera_T_board[:3, :3], camera_T_board[:3, 3]
    normal = R[:, 2]
    along = x * normal[0] + y * normal[1] + normal[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (normal @ t) / along
    hit = np.isfinite(depth) & (depth > 0)
    depth = np.where(hit, depth, 0.0)
    # board = R^T (depth * ray - t)
    bx, by = (depth * (R[0, a] * x + R[1, a] * y + R[2, a]) - R[:, a] @ t for a in (0, 1))
    return bx, by, hit


def _board_map(
    board: Board, camera_T_board: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions in the board's picture (float32 maps for ``cv2.remap``, far outside where
    a ray misses the board plane) of the rays (x, y, 1)."""
    bx, by, hit = _to_board(camera_T_board, x, y)
    x0, y0, _, _ = board.extent()
    maps = []
    for value, origin in ((bx, x0), (by, y0)):
        pixel = (value - origin) * PX_PER_M + MARGIN_PX - 0.5
        maps.append(np.where(hit, pixel, -1e6).astype(np.float32))
    return maps[0], maps[1]


#: The undistortion is computed on a grid of this step (output px) and interpolated by a
#: bicubic spline (scipy's ``RectBivariateSpline``; error far below 1e-3 px).
RAY_STEP_PX = 4


class _Rays:
    """The camera's rays: undistorted on a coarse pixel grid, splined in between."""

    def __init__(self, camera: Camera) -> None:
        from scipy.interpolate import RectBivariateSpline

        w, h = camera.size
        step = RAY_STEP_PX
        self.gu = np.arange(-2 * step, w + 3 * step, step, dtype=float)
        self.gv = np.arange(-2 * step, h + 3 * step, step, dtype=float)
        grid = np.stack(np.meshgrid(self.gu, self.gv), axis=-1).reshape(-1, 1, 2)
        rays = undistort(grid, camera).reshape(len(self.gv), len(self.gu), 2)
        self.x, self.y = rays[..., 0], rays[..., 1]
        self._splines = [RectBivariateSpline(self.gv, self.gu, r) for r in (self.x, self.y)]
        self.size = camera.size

    def at(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x/z, y/z (len(v), len(u)) of the pixel grid ``u`` x ``v``."""
        return self._splines[0](v, u), self._splines[1](v, u)

    def board_box(
        self, board: Board, camera_T_board: np.ndarray
    ) -> tuple[tuple[int, int], tuple[int, int]] | None:
        """((c0, r0), (c1, r1)): the output pixels that may see the board's picture (a
        grid step around it), or None."""
        bx, by, hit = _to_board(camera_T_board, self.x, self.y)
        x0, y0, x1, y1 = board.extent()
        pad = (MARGIN_PX + 1) / PX_PER_M
        inside = hit & (bx >= x0 - pad) & (bx <= x1 + pad) & (by >= y0 - pad) & (by <= y1 + pad)
        if not inside.any():
            return None
        rows, cols = np.nonzero(inside)
        w, h = self.size
        c0 = int(np.clip(self.gu[max(cols.min() - 1, 0)], 0, w))
        c1 = int(np.clip(self.gu[min(cols.max() + 1, len(self.gu) - 1)], 0, w))
        r0 = int(np.clip(self.gv[max(rows.min() - 1, 0)], 0, h))
        r1 = int(np.clip(self.gv[min(rows.max() + 1, len(self.gv) - 1)], 0, h))
        return ((c0, r0), (c1, r1)) if c1 > c0 and r1 > r0 else None


def undistort(pixels: np.ndarray, camera: Camera) -> np.ndarray:
    """(N, 2) normalised image coordinates (x/z, y/z) of ``pixels`` (N, 1, 2), iterated to
    convergence (OpenCV 4's ``undistortPointsIter``, OpenCV 5's ``undistortPoints``)."""
    cv = cv2()
    criteria = (cv.TERM_CRITERIA_COUNT | cv.TERM_CRITERIA_EPS, 40, 1e-12)
    args = (pixels, camera.matrix, camera.distortion, None, None)
    if hasattr(cv, "undistortPointsIter"):
        return cv.undistortPointsIter(*args, criteria).reshape(-1, 2)
    return cv.undistortPoints(*args, criteria=criteria).reshape(-1, 2)
