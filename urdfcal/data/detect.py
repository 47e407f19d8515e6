"""Board corners found in camera images with OpenCV, and the images rejected, with why.

- ChArUco: ``cv2.aruco.CharucoDetector`` (markers, then the chessboard corners between
  them, refined to sub-pixel by OpenCV);
- checkerboard: ``cv2.findChessboardCornersSB`` (normalised image), then
  ``cv2.cornerSubPix``, ordered to the board's ids (a front view keeps the board's
  handedness; the black square at the origin's outer corner fixes the 180° turn);
- ArUco grid and single marker: ``cv2.aruco.ArucoDetector`` (and
  ``refineDetectedMarkers`` for a grid), each marker's corners then refined from its four
  fitted edges (:mod:`urdfcal.data.marker_edges`); markers of other ids, or seen twice,
  are ignored.

An image is rejected, and counted by reason, when no board is found, when fewer than
``min_fraction`` of the board's corners (ArUco grid: markers) are found ("partial"), or
when the sharpness over the detected corners' bounding box is below ``min_sharpness``
("blurred"): the variance of the Laplacian less the noise's share, over the variance of
the grey levels (:func:`sharpness`). Pixels follow OpenCV: x right,
y down, the centre of the top-left pixel at (0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from urdfcal.data.boards import cv_board
from urdfcal.data.cv import cv2
from urdfcal.data.marker_edges import refine_marker
from urdfcal.model.board import Board

NOT_FOUND, PARTIAL, BLURRED = "no board found", "partial", "blurred"
REASONS = (NOT_FOUND, PARTIAL, BLURRED)
#: What a detector finds: corner ids (N,), pixels (N, 2), the fraction of the board found.
Found = tuple[np.ndarray, np.ndarray, float]


@dataclass(frozen=True)
class Limits:
    """Rejection thresholds: the least fraction of the board's corners (ArUco grid: its
    markers) found, and the least :func:`sharpness` over the board (0 accepts any; the
    default rejects a Gaussian blur of about 2 px or more, sharp boards give 0.2 - 1.5)."""

    min_fraction: float = 0.5
    min_sharpness: float = 0.06


@dataclass(frozen=True)
class Detection:
    """One image's corners: ``ids`` (N,) board corner ids, increasing; ``uv`` (N, 2) pixels;
    ``reason`` "" when accepted, else one of :data:`REASONS`; ``sharpness`` over the
    corners' bounding box (:func:`sharpness`; nan when no board was found)."""

    ids: np.ndarray
    uv: np.ndarray
    reason: str
    sharpness: float


class Detector:
    """Finds one board's corners in grey images (uint8, height x width)."""

    def __init__(self, board: Board, limits: Limits = Limits()) -> None:
        cv = cv2()
        self.board, self.limits, self.total = board, limits, len(board.points)
        if board.kind == "checkerboard":
            return
        self._cv_board = cv_board(board)
        params = cv.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv.aruco.CORNER_REFINE_SUBPIX
        if board.kind == "charuco":
            self._charuco = cv.aruco.CharucoDetector(
                self._cv_board, cv.aruco.CharucoParameters(), params
            )
        else:
            words = self._cv_board.getDictionary()
            self._aruco = cv.aruco.ArucoDetector(words, params, cv.aruco.RefineParameters())
            self._ids = np.asarray(self._cv_board.getIds()).ravel()

    def detect(self, image: np.ndarray) -> Detection:
        """The board's corners in ``image`` (module docstring), accepted or with a reason."""
        found = {"charuco": self._detect_charuco, "checkerboard": self._detect_checkerboard}.get(
            self.board.kind, self._detect_markers
        )(image)
        if found is None or not len(found[0]):
            return Detection(np.zeros(0, dtype=int), np.zeros((0, 2)), NOT_FOUND, float("nan"))
        ids, uv, fraction = found
        order = np.argsort(ids)
        ids, uv = ids[order], uv[order]
        sharp = sharpness(image, uv)
        reason = ""
        if fraction < self.limits.min_fraction:
            reason = PARTIAL
        elif sharp < self.limits.min_sharpness:
            reason = BLURRED
        return Detection(ids, uv, reason, sharp)

    def _detect_charuco(self, image: np.ndarray) -> Found | None:
        corners, ids, _, _ = self._charuco.detectBoard(image)
        if ids is None or corners is None:
            return None
        ids = np.asarray(ids, dtype=int).ravel()
        return ids, np.asarray(corners, dtype=float).reshape(-1, 2), len(ids) / self.total

    def _detect_markers(self, image: np.ndarray) -> Found | None:
        corners, ids, rejected = self._aruco.detectMarkers(image)
        if self.board.kind == "arucogrid" and ids is not None:
            corners, ids, _, _ = self._aruco.refineDetectedMarkers(
                image, self._cv_board, corners, ids, rejected
            )
        if ids is None:
            return None
        ids = np.asarray(ids, dtype=int).ravel()
        unique, counts = np.unique(ids, return_counts=True)
        once = set(unique[counts == 1].tolist())
        keep = [i for i, marker in enumerate(ids) if marker in once and marker in self._ids]
        position = {int(marker): i for i, marker in enumerate(self._ids)}
        corner_ids = [4 * position[int(ids[i])] + k for i in keep for k in range(4)]
        bits = self._cv_board.getDictionary().markerSize
        quads = [np.asarray(corners[i], dtype=float).reshape(4, 2) for i in keep]
        uv = np.asarray([refine_marker(image, quad, bits) for quad in quads]).reshape(-1, 2)
        return np.asarray(corner_ids, dtype=int), uv, len(keep) / len(self._ids)

    def _detect_checkerboard(self, image: np.ndarray) -> Found | None:
        cv = cv2()
        pattern = self.board.counts
        flags = cv.CALIB_CB_NORMALIZE_IMAGE
        ok, corners = cv.findChessboardCornersSB(image, pattern, flags=flags)
        if not ok or corners is None:
            return None
        uv = checkerboard_order(image, corners.reshape(-1, 2).astype(float), self.board)
        spacing = np.min(
            np.linalg.norm(np.diff(uv.reshape(pattern[1], pattern[0], 2), axis=1), axis=2)
        )
        half = int(np.clip(spacing / 4, 2, 10))
        criteria = (cv.TERM_CRITERIA_EPS | cv.TERM_CRITERIA_COUNT, 50, 1e-4)
        refined = cv.cornerSubPix(
            image, uv.astype(np.float32).reshape(-1, 1, 2), (half, half), (-1, -1), criteria
        )
        return np.arange(self.total), refined.reshape(-1, 2).astype(float), 1.0


def checkerboard_order(image: np.ndarray, uv: np.ndarray, board: Board) -> np.ndarray:
    """``uv`` (N, 2) found row by row, reordered to the board's corner ids: rows reversed
    when the grid's handedness is that of the board seen from behind, then turned 180° when
    the square at the origin's outer corner is lighter than its neighbour along x."""
    cx, cy = board.counts
    grid = uv.reshape(cy, cx, 2)
    a, b = grid[0, 1] - grid[0, 0], grid[1, 0] - grid[0, 0]
    if a[0] * b[1] - a[1] * b[0] < 0:  # board x, y map to image x, y turned, not mirrored
        grid = grid[:, ::-1]
    cv = cv2()
    homography, _ = cv.findHomography(board.points[:, :2], grid.reshape(-1, 2))
    s = board.square_m
    probes = np.array([[[-s / 2, -s / 2], [s / 2, -s / 2]]])
    at = cv.perspectiveTransform(probes, homography).reshape(2, 2)
    outer, beside = (_grey_at(image, p) for p in at)
    if outer > beside:  # the origin's outer square must be the black one
        grid = grid[::-1, ::-1]
    return grid.reshape(-1, 2)


def _grey_at(image: np.ndarray, uv: np.ndarray) -> float:
    """Mean grey level of the 3 x 3 pixels around ``uv`` (clipped to the image)."""
    h, w = image.shape[:2]
    c, r = int(np.clip(round(uv[0]), 1, w - 2)), int(np.clip(round(uv[1]), 1, h - 2))
    return float(image[r - 1 : r + 2, c - 1 : c + 2].mean())


#: Immerkær's noise kernel (its squared coefficients sum to 36) and the Laplacian's (20).
_NOISE_KERNEL = np.array([[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]])
_LAPLACIAN_GAIN = 20.0


def sharpness(image: np.ndarray, uv: np.ndarray) -> float:
    """Sharpness of ``image`` over the bounding box of the points ``uv`` (N, 2): the
    variance of its Laplacian (3 x 3 aperture) less the part the pixel noise explains,
    over the variance of its grey levels (dimensionless: a gain or offset of the lighting
    leaves it unchanged; it falls as the cube of the blur's width). The noise is estimated
    from the median of Immerkær's kernel over the box (robust to the board's edges)."""
    cv = cv2()
    h, w = image.shape[:2]
    lo = np.clip(np.floor(uv.min(axis=0)).astype(int), 0, [w - 1, h - 1])
    hi = np.clip(np.ceil(uv.max(axis=0)).astype(int) + 1, lo + 1, [w, h])
    region = image[lo[1] : hi[1], lo[0] : hi[0]].astype(float)
    if min(region.shape) < 3:
        return 0.0
    noise = np.median(np.abs(cv.filter2D(region, -1, _NOISE_KERNEL)[1:-1, 1:-1])) / (0.6745 * 6)
    laplacian = cv.Laplacian(region, cv.CV_64F)[1:-1, 1:-1].var() - _LAPLACIAN_GAIN * noise**2
    return float(max(laplacian, 0.0) / max(region.var(), 1.0))
