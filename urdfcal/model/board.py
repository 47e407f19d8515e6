"""Calibration boards from their spec strings: the corner ids and their positions in the
board frame (m), OpenCV's object-point convention (origin at the board's first corner, x
along the first row, y down the board as printed, z = x × y into the board).

Specs: ``charuco:<squaresX>x<squaresY>:<square_m>:<marker_m>:<DICT>`` (the inner chessboard
corners, id = row·(squaresX−1) + column, at ((column+1)·square, (row+1)·square));
``checkerboard:<cornersX>x<cornersY>:<square_m>`` (inner corners, row by row from the
origin); ``arucogrid:<markersX>x<markersY>:<marker_m>:<sep_m>:<DICT>`` (the four corners of
each marker, clockwise from its top left, id = 4·marker id + k); ``aruco:<id>:<marker_m>:
<DICT>`` (one marker's four corners, ids 0-3, from its top left).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from urdfcal.errors import MeasurementError

_GRID = r"([1-9][0-9]*)x([1-9][0-9]*)"
_LENGTH = r"([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)"
_DICT = r"(DICT_[A-Za-z0-9_]+)"
_SPECS = {
    "charuco": re.compile(rf"charuco:{_GRID}:{_LENGTH}:{_LENGTH}:{_DICT}"),
    "checkerboard": re.compile(rf"checkerboard:{_GRID}:{_LENGTH}"),
    "arucogrid": re.compile(rf"arucogrid:{_GRID}:{_LENGTH}:{_LENGTH}:{_DICT}"),
    "aruco": re.compile(rf"aruco:([0-9]+):{_LENGTH}:{_DICT}"),
}
#: Corners a board may have at most.
MAX_CORNERS = 100_000


@dataclass(frozen=True)
class Board:
    """A board: its ``spec``, corner ``ids`` (K,) and ``points`` (K, 3), board frame, m."""

    spec: str
    ids: np.ndarray
    points: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        """(3,) the centre of the corners' bounding box, board frame, m."""
        return 0.5 * (self.points.min(axis=0) + self.points.max(axis=0))


def parse_board(spec: str) -> Board:
    """The board of a spec string; a MeasurementError (one line) for a malformed one."""
    kind = spec.split(":", 1)[0]
    pattern = _SPECS.get(kind)
    match = None if pattern is None else pattern.fullmatch(spec.strip())
    if match is None:
        raise MeasurementError(
            f"board spec {spec!r} is not one of charuco:<sx>x<sy>:<square_m>:<marker_m>:<DICT>, "
            "checkerboard:<cx>x<cy>:<square_m>, arucogrid:<mx>x<my>:<marker_m>:<sep_m>:<DICT>, "
            "aruco:<id>:<marker_m>:<DICT>"
        )
    groups = match.groups()
    if kind == "aruco":
        ids, points = _marker(0, float(groups[1]), np.zeros(2))
    else:
        nx, ny, size = int(groups[0]), int(groups[1]), float(groups[2])
        if nx * ny > MAX_CORNERS or size <= 0.0:
            raise MeasurementError(f"board spec {spec!r}: implausible size")
        ids, points = _GRIDS[kind](nx, ny, size, float(groups[3]) if len(groups) > 3 else 0.0)
    if len(ids) == 0:
        raise MeasurementError(f"board spec {spec!r} has no inner corners")
    return Board(spec.strip(), ids, points)


def _charuco(nx: int, ny: int, square: float, marker: float) -> tuple[np.ndarray, np.ndarray]:
    if not 0.0 < marker < square:
        raise MeasurementError("a ChArUco marker must be smaller than its square")
    return _checker(nx - 1, ny - 1, square, 0.0, start=square)


def _checker(
    nx: int, ny: int, square: float, _unused: float, start: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    column, row = np.meshgrid(np.arange(nx), np.arange(ny))
    xy = start + square * np.stack([column.ravel(), row.ravel()], axis=1)
    return np.arange(nx * ny), np.hstack([xy, np.zeros((nx * ny, 1))])


def _grid(nx: int, ny: int, marker: float, sep: float) -> tuple[np.ndarray, np.ndarray]:
    ids, points = [], []
    for k in range(nx * ny):
        origin = np.array([k % nx, k // nx]) * (marker + sep)
        i, p = _marker(k, marker, origin)
        ids.append(i)
        points.append(p)
    return np.concatenate(ids), np.concatenate(points)


def _marker(k: int, size: float, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The four corners of a marker, clockwise from the top left (y down)."""
    square = np.array([[0.0, 0.0], [size, 0.0], [size, size], [0.0, size]]) + origin
    return 4 * k + np.arange(4), np.hstack([square, np.zeros((4, 1))])


_GRIDS = {"charuco": _charuco, "checkerboard": _checker, "arucogrid": _grid}
