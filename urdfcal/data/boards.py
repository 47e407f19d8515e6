"""Calibration boards: spec strings, corner ids and object points, printable pictures.

A spec is one of (lengths in metres, DICT an OpenCV ArUco dictionary name)::

    charuco:<squaresX>x<squaresY>:<square_m>:<marker_m>:<DICT>
    checkerboard:<cornersX>x<cornersY>:<square_m>          (inner corners)
    arucogrid:<markersX>x<markersY>:<marker_m>:<sep_m>:<DICT>
    aruco:<id>:<marker_m>:<DICT>                           (one marker; AprilTag dicts too)

The board frame is OpenCV's: origin at the board's first corner (ChArUco, ArUco grid and
marker: the outer top-left corner of the printed pattern; checkerboard: the first inner
corner), x along the first row, y down the printed picture, z = x × y (into the board, away
from a camera that sees its face); every corner has z = 0. Corner ids: ChArUco, OpenCV's
chessboard-corner ids; checkerboard, ``row * cornersX + column``; ArUco grid, ``4 * i + k``
for corner k (top-left, top-right, bottom-right, bottom-left) of the grid's i-th marker
(dictionary id i); one marker, ``k``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from urdfcal.data.cv import cv2
from urdfcal.errors import ImageError
from urdfcal.inputs import MAX_YAML_BYTES, read_input

KINDS = {
    "charuco": "charuco:<squaresX>x<squaresY>:<square_m>:<marker_m>:<DICT>",
    "checkerboard": "checkerboard:<cornersX>x<cornersY>:<square_m>",
    "arucogrid": "arucogrid:<markersX>x<markersY>:<marker_m>:<sep_m>:<DICT>",
    "aruco": "aruco:<id>:<marker_m>:<DICT>",
}
#: Bounds that keep a spec's board (and its picture) small: squares or markers per side, m.
MAX_COUNT = 64
MAX_LENGTH_M = 10.0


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

    def object_points(self) -> np.ndarray:
        """(N, 3) every corner in the board frame, m (float64, as OpenCV's boards place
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

    def cv_board(self) -> Any:
        """The OpenCV board (``cv2.aruco.CharucoBoard`` or ``GridBoard``; none for a
        checkerboard)."""
        aruco = cv2().aruco
        words = aruco.getPredefinedDictionary(getattr(aruco, self.dictionary))
        if self.kind == "charuco":
            return aruco.CharucoBoard(self.counts, self.square_m, self.marker_m, words)
        if self.kind == "arucogrid":
            return aruco.GridBoard(self.counts, self.marker_m, self.sep_m, words)
        if self.kind == "aruco":
            ids = np.array([self.marker_id], dtype=np.int32)
            return aruco.GridBoard((1, 1), self.marker_m, self.marker_m, words, ids)
        raise ValueError("a checkerboard has no OpenCV board object")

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

    def picture(self, px_per_m: float, margin_px: int) -> np.ndarray:
        """The board printed at ``px_per_m`` (grey uint8, white background), ``margin_px``
        white pixels around the pattern: pixel (c, r) covers board x in
        ``x0 + (c - margin_px + [0, 1]) / px_per_m``, y likewise (see :meth:`extent`)."""
        x0, y0, x1, y1 = self.extent()
        w = round((x1 - x0) * px_per_m) + 2 * margin_px
        h = round((y1 - y0) * px_per_m) + 2 * margin_px
        if self.kind != "checkerboard":
            return self.cv_board().generateImage((w, h), marginSize=margin_px, borderBits=1)
        image = np.full((h, w), 255, dtype=np.uint8)
        edges_x = margin_px + np.round(np.arange(self.counts[0] + 2) * self.square_m * px_per_m)
        edges_y = margin_px + np.round(np.arange(self.counts[1] + 2) * self.square_m * px_per_m)
        for i in range(self.counts[0] + 1):
            for j in range(self.counts[1] + 1):
                if (i + j) % 2 == 0:  # the square at the origin's outer corner is black
                    ys, xs = (
                        slice(*edges_y[j : j + 2].astype(int)),
                        slice(*edges_x[i : i + 2].astype(int)),
                    )
                    image[ys, xs] = 0
        return image


#: The keys of a YAML board file, per kind, in spec-string order.
YAML_KEYS = {
    "charuco": ("squares", "square_m", "marker_m", "dictionary"),
    "checkerboard": ("corners", "square_m"),
    "arucogrid": ("markers", "marker_m", "sep_m", "dictionary"),
    "aruco": ("id", "marker_m", "dictionary"),
}


def parse_board(spec: str) -> Board:
    """The board of a spec string (module docstring) or of a small YAML file naming the
    same fields (``kind: charuco``, ``squares: [7, 5]``, ``square_m``, ``marker_m``,
    ``dictionary``; see :data:`YAML_KEYS`); a one-line :class:`ImageError` naming the spec
    and the expected form otherwise."""
    if spec.strip().lower().endswith((".yaml", ".yml")):
        spec = spec_from_yaml(spec.strip())
    kind, _, rest = spec.strip().partition(":")
    if kind not in KINDS:
        raise ImageError(
            f"board spec {spec!r}: unknown kind {kind!r}; expected one of "
            + ", ".join(KINDS.values())
        )
    fields = rest.split(":")
    expected = KINDS[kind].count(":")
    if len(fields) != expected:
        raise ImageError(
            f"board spec {spec!r}: expected {KINDS[kind]} ({expected} fields after the kind)"
        )
    if kind == "aruco":
        words = _dictionary(spec, fields[2])
        marker_id = _integer(spec, "the marker id", fields[0], 0, 2**20)
        _fits(spec, words, marker_id + 1, f"marker id {marker_id}")
        return Board(
            spec,
            kind,
            (1, 1),
            marker_m=_length(spec, "marker_m", fields[1]),
            dictionary=fields[2],
            marker_id=marker_id,
        )
    counts = _counts(spec, fields[0], 1 if kind == "arucogrid" else 2)
    if kind == "checkerboard":
        if sum(counts) % 2 == 0:
            raise ImageError(
                f"board spec {spec!r}: a checkerboard needs one even and one odd inner-corner "
                f"count (e.g. 9x6), so that its orientation can be told; got "
                f"{counts[0]}x{counts[1]}"
            )
        return Board(spec, kind, counts, square_m=_length(spec, "square_m", fields[1]))
    first, second = (
        _length(spec, fields_name(kind, 1), fields[1]),
        _length(spec, fields_name(kind, 2), fields[2]),
    )
    words = _dictionary(spec, fields[3])
    if kind == "charuco":
        if second >= first:
            raise ImageError(
                f"board spec {spec!r}: the marker ({second:g} m) must be smaller than the "
                f"square ({first:g} m)"
            )
        _fits(spec, words, counts[0] * counts[1] // 2, f"a {counts[0]}x{counts[1]} ChArUco board")
        return Board(spec, kind, counts, square_m=first, marker_m=second, dictionary=fields[3])
    _fits(spec, words, counts[0] * counts[1], f"a {counts[0]}x{counts[1]} grid")
    return Board(spec, kind, counts, marker_m=first, sep_m=second, dictionary=fields[3])


def spec_from_yaml(path: str) -> str:
    """The spec string of a YAML board file (:data:`YAML_KEYS`)."""
    import yaml

    try:
        text = read_input(path, limit=MAX_YAML_BYTES, what="a board YAML file", error=ImageError)
    except OSError as err:
        raise ImageError(f"board file {path}: cannot read it ({err.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ImageError(f"board file {path}: not YAML ({' '.join(str(err).split())})") from None
    kind = data.get("kind") if isinstance(data, dict) else None
    if kind not in YAML_KEYS:
        raise ImageError(f"board file {path}: 'kind' must be one of {', '.join(YAML_KEYS)}")
    missing = [key for key in YAML_KEYS[kind] if key not in data]
    if missing:
        raise ImageError(f"board file {path}: a {kind} board needs {', '.join(missing)}")
    fields = []
    for key in YAML_KEYS[kind]:
        value = data[key]
        if isinstance(value, list) and len(value) == 2:
            value = f"{value[0]}x{value[1]}"
        fields.append(str(value))
    return ":".join([kind, *fields])


def fields_name(kind: str, index: int) -> str:
    """The name of a spec's ``index``-th field (after the kind)."""
    return KINDS[kind].split(":")[index + 1].strip("<>")


def _counts(spec: str, text: str, least: int) -> tuple[int, int]:
    nx, sep, ny = text.partition("x")
    if not sep:
        raise ImageError(f"board spec {spec!r}: {text!r} is not <X>x<Y> (e.g. 7x5)")
    return (
        _integer(spec, "a count", nx, least, MAX_COUNT),
        _integer(spec, "a count", ny, least, MAX_COUNT),
    )


def _integer(spec: str, what: str, text: str, least: int, most: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise ImageError(f"board spec {spec!r}: {what} {text!r} is not an integer") from None
    if not least <= value <= most:
        raise ImageError(f"board spec {spec!r}: {what} {value} is outside {least}..{most}")
    return value


def _length(spec: str, what: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ImageError(
            f"board spec {spec!r}: {what} {text!r} is not a number of metres"
        ) from None
    if not (math.isfinite(value) and 0 < value <= MAX_LENGTH_M):
        raise ImageError(f"board spec {spec!r}: {what} {text} must be in (0, {MAX_LENGTH_M:g}] m")
    return value


def _dictionary(spec: str, name: str) -> Any:
    aruco = cv2().aruco
    if not name.startswith("DICT_") or not hasattr(aruco, name):
        raise ImageError(
            f"board spec {spec!r}: {name!r} is not an OpenCV ArUco dictionary (e.g. "
            "DICT_5X5_100, DICT_4X4_50, DICT_APRILTAG_36h11)"
        )
    return aruco.getPredefinedDictionary(getattr(aruco, name))


def _fits(spec: str, words: Any, needed: int, what: str) -> None:
    size = int(words.bytesList.shape[0])
    if needed > size:
        raise ImageError(
            f"board spec {spec!r}: {what} needs {needed} markers, the dictionary has {size}"
        )
