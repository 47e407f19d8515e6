"""Boards for detection: a spec string or a small YAML file parsed by the one board parser
(:mod:`urdfcal.model.board`, which holds the geometry and the board frame), its dictionary
checked against OpenCV's, OpenCV's board object and the printable picture.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from urdfcal.data.cv import cv2
from urdfcal.errors import ImageError
from urdfcal.inputs import MAX_YAML_BYTES, read_input, safe_yaml_loader
from urdfcal.model import board as board_model
from urdfcal.model.board import Board

__all__ = ["Board", "YAML_KEYS", "cv_board", "parse_board", "picture", "spec_from_yaml"]

#: The keys of a YAML board file, per kind, in spec-string order.
YAML_KEYS = {
    "charuco": ("squares", "square_m", "marker_m", "dictionary"),
    "checkerboard": ("corners", "square_m"),
    "arucogrid": ("markers", "marker_m", "sep_m", "dictionary"),
    "aruco": ("id", "marker_m", "dictionary"),
}


def parse_board(spec: str) -> Board:
    """The board of a spec string (:mod:`urdfcal.model.board`) or of a small YAML file
    naming the same fields (``kind: charuco``, ``squares: [7, 5]``, ``square_m``,
    ``marker_m``, ``dictionary``; see :data:`YAML_KEYS`), its dictionary one of OpenCV's
    with enough markers; a one-line :class:`ImageError` naming the spec otherwise."""
    if spec.strip().lower().endswith((".yaml", ".yml")):
        spec = spec_from_yaml(spec.strip())
    board = board_model.parse_board(spec, error=ImageError)
    if board.kind == "checkerboard":
        return board
    aruco = cv2().aruco
    if not hasattr(aruco, board.dictionary):
        raise ImageError(
            f"board spec {board.spec!r}: {board.dictionary!r} is not an OpenCV ArUco "
            "dictionary (e.g. DICT_5X5_100, DICT_4X4_50, DICT_APRILTAG_36h11)"
        )
    words = aruco.getPredefinedDictionary(getattr(aruco, board.dictionary))
    size, needed = int(words.bytesList.shape[0]), board.markers_needed()
    if needed > size:
        what = {
            "charuco": f"a {board.counts[0]}x{board.counts[1]} ChArUco board",
            "arucogrid": f"a {board.counts[0]}x{board.counts[1]} grid",
            "aruco": f"marker id {board.marker_id}",
        }[board.kind]
        raise ImageError(
            f"board spec {board.spec!r}: {what} needs {needed} markers, the dictionary has {size}"
        )
    return board


def spec_from_yaml(path: str) -> str:
    """The spec string of a YAML board file (:data:`YAML_KEYS`)."""
    import yaml

    try:
        text = read_input(path, limit=MAX_YAML_BYTES, what="a board YAML file", error=ImageError)
    except OSError as err:
        raise ImageError(f"board file {path}: cannot read it ({err.strerror})") from None
    try:
        data = yaml.load(text.decode("utf-8"), Loader=safe_yaml_loader())  # noqa: S506
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ImageError(f"board file {path}: not YAML ({' '.join(str(err).split())})") from None
    except RecursionError:
        raise ImageError(f"board file {path}: its YAML is nested too deeply to read") from None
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


def cv_board(board: Board) -> Any:
    """The OpenCV board (``cv2.aruco.CharucoBoard`` or ``GridBoard``; none for a
    checkerboard)."""
    aruco = cv2().aruco
    words = aruco.getPredefinedDictionary(getattr(aruco, board.dictionary))
    if board.kind == "charuco":
        return aruco.CharucoBoard(board.counts, board.square_m, board.marker_m, words)
    if board.kind == "arucogrid":
        return aruco.GridBoard(board.counts, board.marker_m, board.sep_m, words)
    if board.kind == "aruco":
        ids = np.array([board.marker_id], dtype=np.int32)
        return aruco.GridBoard((1, 1), board.marker_m, board.marker_m, words, ids)
    raise ValueError("a checkerboard has no OpenCV board object")


def picture(board: Board, px_per_m: float, margin_px: int) -> np.ndarray:
    """The board printed at ``px_per_m`` (grey uint8, white background), ``margin_px``
    white pixels around the pattern: pixel (c, r) covers board x in
    ``x0 + (c - margin_px + [0, 1]) / px_per_m``, y likewise (see :meth:`Board.extent`)."""
    x0, y0, x1, y1 = board.extent()
    w = round((x1 - x0) * px_per_m) + 2 * margin_px
    h = round((y1 - y0) * px_per_m) + 2 * margin_px
    if board.kind != "checkerboard":
        return cv_board(board).generateImage((w, h), marginSize=margin_px, borderBits=1)
    image = np.full((h, w), 255, dtype=np.uint8)
    nx, ny = board.counts
    edges_x = margin_px + np.round(np.arange(nx + 2) * board.square_m * px_per_m).astype(int)
    edges_y = margin_px + np.round(np.arange(ny + 2) * board.square_m * px_per_m).astype(int)
    for i in range(nx + 1):
        for j in range(ny + 1):
            if (i + j) % 2 == 0:  # the square at the origin's outer corner is black
                image[edges_y[j] : edges_y[j + 1], edges_x[i] : edges_x[i + 1]] = 0
    return image
