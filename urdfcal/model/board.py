"""Calibration boards: the spec strings, their one parser, the corner ids and positions.

A spec is one of (lengths in metres, DICT an OpenCV ArUco dictionary name)::

    charuco:<squaresX>x<squaresY>:<square_m>:<marker_m>:<DICT>
    checkerboard:<cornersX>x<cornersY>:<square_m>          (inner corners)
    arucogrid:<markersX>x<markersY>:<marker_m>:<sep_m>:<DICT>
    aruco:<id>:<marker_m>:<DICT>                           (one marker; AprilTag dicts too)

The board frame is OpenCV's: origin at the board's first corner (ChArUco, ArUco grid and
marker: the outer top-left corner of the printed pattern; checkerboard: the first inner
corner), x along the first row, y down the printed picture, z = x × y (into the board, away
from a camera that sees its face); every corner has z = 0. Corner ids: ChArUco, OpenCV's
chessboard-corner ids (row·(squaresX−1) + column); checkerboard, ``row * cornersX +
column``; ArUco grid, ``4 * i + k`` for corner k (top-left, top-right, bottom-right,
bottom-left) of the grid's i-th marker (dictionary id i); one marker, ``k``.

This module needs no OpenCV: whether the dictionary exists and holds enough markers is
checked where the markers are detected (:func:`urdfcal.data.boards.parse_board`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from urdfcal.errors import MeasurementError, UrdfcalError

KINDS = {
    "charuco": "charuco:<squaresX>x<squaresY>:<square_m>:<marker_m>:<DICT>",
    "checkerboard": "checkerboard:<cornersX>x<cornersY>:<square_m>",
    "arucogrid": "arucogrid:<markersX>x<markersY>:<marker_m>:<sep_m>:<DICT>",
    "aruco": "aruco:<id>:<marker_m>:<DICT>",
}
#: Bounds that keep a spec's board (and its picture) small: squares or markers per side, m.
MAX_COUNT = 64
MAX_LENGTH_M = 10.0
#: The smallest square, marker or gap (m): OpenCV holds lengths as float32, which a tiny
#: length underflows to 0.
MIN_LENGTH_M = 1e-4
MAX_MARKER_ID = 2**20


@dataclass(frozen=True)
class Board:
    """A parsed board spec: ``counts`` (squares, inner corners or markers along x and y),
    ``square_m`` (ChArUco and checkerboard squares), ``marker_m``, ``sep_m`` (ArUco grid
    gaps), ``dictionary`` (an OpenCV name, "" for a checkerboard) and ``marker_id`` (one
    marker)."""

    spec: str
    kind: str
    counts: tuple[int, int]
    square_m: float = 0.0
    marker_m: float = 0.0
    sep_m: float = 0.0
    dictionary: str = ""
    marker_id: int = 0

    @cached_property
    def points(self) -> np.ndarray:
        """(K, 3) every corner in the board frame, m (float64, as OpenCV's boards place
        them); row i is corner id i."""
        nx, ny = self.counts
        if self.kind in ("checkerboard", "charuco"):
            first = 0 if self.kind == "checkerboard" else 1  # ChArUco: inner corners only
            rows, cols = np.divmod(np.arange((nx - first) * (ny - first)), nx - first)
            return np.stack([cols + first, rows + first, 0 * rows], axis=1) * self.square_m
        step, side = self.marker_m + self.sep_m, self.marker_m
        rows, cols = np.divmod(np.arange(nx * ny), nx)
        corner = np.array([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]])
        xy = np.stack([cols, rows], axis=1)[:, None, :] * step + corner[None]
        return np.concatenate([xy.reshape(-1, 2), np.zeros((4 * nx * ny, 1))], axis=1)

    @property
    def ids(self) -> np.ndarray:
        """(K,) the corner ids, 0 .. K-1 (the rows of :attr:`points`)."""
        return np.arange(len(self.points))

    @property
    def centre(self) -> np.ndarray:
        """(3,) the centre of the corners' bounding box, board frame, m."""
        return 0.5 * (self.points.min(axis=0) + self.points.max(axis=0))

    def extent(self) -> tuple[float, float, float, float]:
        """The printed pattern's (x0, y0, x1, y1) in the board frame, m."""
        nx, ny = self.counts
        if self.kind == "checkerboard":
            s = self.square_m
            return (-s, -s, nx * s, ny * s)
        if self.kind == "charuco":
            return (0.0, 0.0, nx * self.square_m, ny * self.square_m)
        step = self.marker_m + self.sep_m
        return (0.0, 0.0, nx * step - self.sep_m, ny * step - self.sep_m)

    def markers_needed(self) -> int:
        """How many dictionary entries the board uses (0 for a checkerboard)."""
        nx, ny = self.counts
        return {"charuco": nx * ny // 2, "arucogrid": nx * ny, "aruco": self.marker_id + 1}.get(
            self.kind, 0
        )


def parse_board(spec: str, error: type[UrdfcalError] = MeasurementError) -> Board:
    """The board of a spec string (module docstring); a one-line ``error`` naming the spec
    and the expected form otherwise."""
    spec = spec.strip()
    kind, _, rest = spec.partition(":")
    if kind not in KINDS:
        raise error(
            f"board spec {spec!r}: unknown kind {kind!r}; expected one of "
            + ", ".join(KINDS.values())
        )
    fields = rest.split(":")
    expected = KINDS[kind].count(":")
    if len(fields) != expected:
        raise error(
            f"board spec {spec!r}: expected {KINDS[kind]} ({expected} fields after the kind)"
        )
    read = _Fields(spec, kind, fields, error)
    if kind == "aruco":
        marker_id = read.integer("the marker id", fields[0], 0, MAX_MARKER_ID)
        marker_m = read.length(1)
        return Board(
            spec, kind, (1, 1), marker_m=marker_m, dictionary=read.word(2), marker_id=marker_id
        )
    counts = read.counts(1 if kind == "arucogrid" else 2)
    if kind == "checkerboard":
        if sum(counts) % 2 == 0:
            raise error(
                f"board spec {spec!r}: a checkerboard needs one even and one odd inner-corner "
                f"count (e.g. 9x6), so that its orientation can be told; got "
                f"{counts[0]}x{counts[1]}"
            )
        return Board(spec, kind, counts, square_m=read.length(1))
    first, second, words = read.length(1), read.length(2), read.word(3)
    if kind == "charuco":
        if second >= first:
            raise error(
                f"board spec {spec!r}: the marker ({second:g} m) must be smaller than the "
                f"square ({first:g} m)"
            )
        return Board(spec, kind, counts, square_m=first, marker_m=second, dictionary=words)
    return Board(spec, kind, counts, marker_m=first, sep_m=second, dictionary=words)


@dataclass(frozen=True)
class _Fields:
    """The fields of one spec after its kind, read with one-line errors naming the spec."""

    spec: str
    kind: str
    fields: list[str]
    error: type[UrdfcalError]

    def counts(self, least: int) -> tuple[int, int]:
        text = self.fields[0]
        nx, sep, ny = text.partition("x")
        if not sep:
            raise self.error(f"board spec {self.spec!r}: {text!r} is not <X>x<Y> (e.g. 7x5)")
        return (
            self.integer("a count", nx, least, MAX_COUNT),
            self.integer("a count", ny, least, MAX_COUNT),
        )

    def integer(self, what: str, text: str, least: int, most: int) -> int:
        try:
            value = int(text)
        except ValueError:
            raise self.error(
                f"board spec {self.spec!r}: {what} {text!r} is not an integer"
            ) from None
        if not least <= value <= most:
            raise self.error(f"board spec {self.spec!r}: {what} {value} is outside {least}..{most}")
        return value

    def length(self, index: int) -> float:
        what, text = fields_name(self.kind, index), self.fields[index]
        try:
            value = float(text)
        except ValueError:
            raise self.error(
                f"board spec {self.spec!r}: {what} {text!r} is not a number of metres"
            ) from None
        if not (math.isfinite(value) and 0 < value <= MAX_LENGTH_M):
            raise self.error(
                f"board spec {self.spec!r}: {what} {text} must be in (0, {MAX_LENGTH_M:g}] m"
            )
        if value < MIN_LENGTH_M:
            raise self.error(
                f"board spec {self.spec!r}: {what} {text} m is below {MIN_LENGTH_M:g} m (0.1 mm)"
            )
        return value

    def word(self, index: int) -> str:
        name = self.fields[index]
        if not name.startswith("DICT_") or not name[5:].replace("_", "").isalnum():
            raise self.error(
                f"board spec {self.spec!r}: {name!r} is not an OpenCV ArUco dictionary (e.g. "
                "DICT_5X5_100, DICT_4X4_50, DICT_APRILTAG_36h11)"
            )
        return name


def fields_name(kind: str, index: int) -> str:
    """The name of a spec's ``index``-th field (after the kind)."""
    return KINDS[kind].split(":")[index + 1].strip("<>")
