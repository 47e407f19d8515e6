"""The corners CSV: board corners seen in camera images, in pixels (the pixel kind).

The format (README "The measurements CSV"): comment lines ``# board: <SPEC>`` and
``# image_size: <W>,<H>`` (pixels) before the header; then one row per observed corner:
``image`` (the image's file name, or ``<topic>@<stamp_ns>``), one column per chain joint
(as any measurements CSV), ``corner`` (integer id on the board), ``u``, ``v`` (pixels,
x right, y down, the centre of the top-left pixel at (0, 0)), ``board_x``, ``board_y``,
``board_z`` (the corner in the board frame, m) and an optional ``split`` (by image). All
rows of one image hold the same joint values and split. The ``u``, ``v`` columns mark the
kind: :func:`urdfcal.data.reader.read_measurements` hands such a table here.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from urdfcal.data.columns import CORNERS
from urdfcal.errors import MeasurementError
from urdfcal.inputs import MAX_CSV_BYTES, read_input

__all__ = ["CORNER_COLUMNS", "PixelMeasurements", "corners_from_table", "corners_csv"]

#: The columns of a corners CSV besides the joints (``split`` optional).
CORNER_COLUMNS = CORNERS
_SIZE = re.compile(r"#\s*image_size\s*:\s*([0-9]+)\s*[,x ]\s*([0-9]+)\s*$")
_BOARD = re.compile(r"#\s*board\s*:\s*(\S+)\s*$")
#: Bytes of the file searched for the comment lines before the header.
HEAD_BYTES = 1 << 16
#: The largest corner id accepted.
MAX_CORNER_ID = 1 << 30
#: The largest image side accepted (pixels).
MAX_SIDE = 1 << 16


@dataclass(frozen=True)
class PixelMeasurements:
    """Board corners seen in images, SI units.

    Per image (M): ``images`` (names), ``q`` (M, n) joint readings (rad or m), ``split``
    ("train"/"test"), ``lines`` (the file line of its first row). Per corner (S):
    ``image`` (index into the images), ``corner`` (board id), ``uv`` (S, 2) pixels,
    ``board_points`` (S, 3) m in the board frame. ``image_size`` (width, height) pixels;
    ``board`` the spec string (or None)."""

    joint_names: tuple[str, ...]
    q: np.ndarray
    images: tuple[str, ...]
    split: np.ndarray
    lines: np.ndarray
    image: np.ndarray
    corner: np.ndarray
    uv: np.ndarray
    board_points: np.ndarray
    image_size: tuple[int, int]
    board: str | None
    path: str
    joint_types: tuple[str, ...] = ()
    ignored_columns: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()

    kind = "pixels"

    def select(self, mask: np.ndarray) -> PixelMeasurements:
        """The images picked by ``mask`` ((M,) bool), their corners renumbered."""
        keep = np.flatnonzero(mask)
        new_index = np.full(len(self.images), -1)
        new_index[keep] = np.arange(len(keep))
        rows = np.isin(self.image, keep)
        return replace(
            self,
            q=self.q[keep],
            images=tuple(self.images[k] for k in keep),
            split=self.split[keep],
            lines=self.lines[keep],
            image=new_index[self.image[rows]],
            corner=self.corner[rows],
            uv=self.uv[rows],
            board_points=self.board_points[rows],
        )

    @property
    def train(self) -> PixelMeasurements:
        return self.select(self.split == "train")

    @property
    def test(self) -> PixelMeasurements:
        return self.select(self.split == "test")


def corners_from_table(
    path: str, table, joints, pose_of: str = "tip-in-world", group_column: str | None = None
) -> PixelMeasurements:
    """The corners of a table (header, cells, lines, q, split, warnings) parsed by the
    measurements reader from the file ``path``, for the chain's ``joints``; ``pose_of`` and
    ``group_column`` (options of other kinds) must be left at their defaults."""
    header, cells, lines, q, split, warnings = table
    if pose_of != "tip-in-world" or group_column is not None:
        flag = "--pose-of" if pose_of != "tip-in-world" else "--group-column"
        raise MeasurementError(f"{path}: {flag} is not for a corners CSV (pixels): leave it out")
    missing = [c for c in CORNER_COLUMNS if c not in header]
    if missing:
        raise MeasurementError(
            f"{path}: a corners CSV (u, v columns) needs the column(s) {', '.join(missing)}"
        )
    lines = np.asarray(lines, dtype=np.int64)
    names = np.array([c.strip() for c in cells["image"]])
    empty = np.flatnonzero(names == "")
    if len(empty):
        raise MeasurementError(f"{path}: line {lines[empty[0]]}, column 'image' is empty")
    numbers = {c: _column(path, c, cells[c], lines) for c in CORNER_COLUMNS[1:]}
    corner = numbers["corner"]
    bad = (corner != np.round(corner)) | (corner < 0) | (corner > MAX_CORNER_ID)
    if bad.any():
        k = int(np.argmax(bad))
        raise MeasurementError(
            f"{path}: line {lines[k]}, column 'corner': {corner[k]:g} is not a corner id (an "
            f"integer from 0 to {MAX_CORNER_ID})"
        )
    images, first, image = np.unique(names, return_index=True, return_inverse=True)
    order = np.argsort(first)  # images in file order
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    image = rank[image]
    first = first[order]
    _check_constant(path, "joint values", q, image, first, lines, names)
    _check_constant(path, "split", split, image, first, lines, names)
    key = image * (int(corner.max()) + 1) + corner.astype(np.int64)
    _, where, counts = np.unique(key, return_index=True, return_counts=True)
    if np.any(counts > 1):
        k = int(where[np.argmax(counts > 1)])
        raise MeasurementError(
            f"{path}: line {lines[k]}: corner {int(corner[k])} of image {names[k]!r} appears "
            "more than once"
        )
    joint_names = tuple(j.name for j in joints)
    known = set(joint_names) | set(CORNER_COLUMNS) | {"split"}
    ignored = tuple(c for c in header if c not in known)
    if ignored:
        warnings.append(f"{path}: ignoring columns: {', '.join(ignored)}")
    board, size = _comments(path, _head(path))
    return PixelMeasurements(
        joint_names=joint_names,
        q=q[first],
        images=tuple(str(images[k]) for k in order),
        split=np.asarray(split)[first],
        lines=lines[first],
        image=image,
        corner=corner.astype(np.int64),
        uv=np.stack([numbers["u"], numbers["v"]], axis=1),
        board_points=np.stack([numbers[f"board_{a}"] for a in "xyz"], axis=1),
        image_size=size,
        board=board,
        path=path,
        joint_types=tuple(j.type for j in joints),
        ignored_columns=ignored,
        warnings=tuple(warnings),
    )


def _column(path: str, name: str, column, lines: np.ndarray) -> np.ndarray:
    """(S,) finite floats of one parsed column (the reader's column object)."""
    values = column.values()
    bad = ~np.isfinite(values)
    if bad.any():
        k = int(np.argmax(bad))
        raise MeasurementError(f"{path}: line {lines[k]}, column {name!r} is not a finite number")
    return values


def _check_constant(path, what, values, image, first, lines, names) -> None:
    """Error naming the first image whose rows differ in ``values`` (S, ...)."""
    values = np.asarray(values)
    same = values == values[first][image]
    if values.ndim > 1:
        same = same.all(axis=tuple(range(1, values.ndim)))
    if not same.all():
        k = int(np.argmax(~same))
        raise MeasurementError(
            f"{path}: line {lines[k]}: image {names[k]!r} has rows with different {what}; "
            f"all rows of one image must agree"
        )


def _head(path: str) -> list[str]:
    """The lines of the file before its first line that is neither blank nor a comment."""
    text = read_input(path, limit=MAX_CSV_BYTES, what="a CSV file", error=MeasurementError)
    head = []
    for line in text[:HEAD_BYTES].decode("utf-8-sig", errors="replace").splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            break
        head.append(line)
    return head


def _comments(path: str, head: list[str]) -> tuple[str | None, tuple[int, int]]:
    """The board spec (or None) and image size of the comment lines before the header."""
    board, size = None, None
    for line in head:
        text = line.strip()
        if (match := _SIZE.match(text)) is not None:
            size = (int(match[1]), int(match[2]))
        elif (found := _BOARD.match(text)) is not None:
            board = found[1]
    if size is None:
        raise MeasurementError(
            f"{path}: no '# image_size: <W>,<H>' comment before the header; a corners CSV "
            "states its image size in pixels"
        )
    if not (0 < size[0] <= MAX_SIDE and 0 < size[1] <= MAX_SIDE):
        raise MeasurementError(f"{path}: image_size {size[0]}x{size[1]} is not a plausible size")
    return board, size


def corners_csv(data: PixelMeasurements, comments: Sequence[str] = ()) -> str:
    """The corners CSV text of ``data`` (joint values in rad / m; 17 significant digits, so
    that reading it back gives the same numbers); ``comments`` (one ``#`` line each) follow
    the board and image size lines."""
    out = io.StringIO()
    rows = csv.writer(out, lineterminator="\n")
    if data.board is not None:
        out.write(f"# board: {data.board}\n")
    out.write(f"# image_size: {data.image_size[0]},{data.image_size[1]}\n")
    for line in comments:
        out.write(f"# {' '.join(line.splitlines())}\n")
    rows.writerow(("image", *data.joint_names, *CORNER_COLUMNS[1:], "split"))
    for s in range(len(data.image)):
        k = data.image[s]
        cells = [
            data.images[k],
            *(repr(float(x)) for x in data.q[k]),
            str(int(data.corner[s])),
            *(repr(float(x)) for x in data.uv[s]),
            *(repr(float(x)) for x in data.board_points[s]),
            str(data.split[k]),
        ]
        rows.writerow(cells)
    return out.getvalue()
