"""Corner observations from camera images: a folder of images with a joints CSV, or a ROS
bag's image topic paired with the still plateaus of its joint states
(:mod:`urdfcal.data.image_bag`).

The joints CSV (UTF-8, comma-separated, ``#`` comments) has an ``image`` column (file
names in the folder) and one column per chain joint (rad, m); an optional ``split`` column
(train/test) is copied to the image's rows. Images are read as grey (``cv2.imdecode``);
every image must have a joint row and every joint row an image. The result is a
:class:`~urdfcal.data.corner_table.Corners` table of the accepted images' corners
(:mod:`urdfcal.data.detect` rejects and counts the others).
"""

from __future__ import annotations

import csv
import math
import os
import stat
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from urdfcal.data.boards import parse_board
from urdfcal.data.columns import CORNERS
from urdfcal.data.corner_table import Corners
from urdfcal.data.cv import MAX_IMAGE_PIXELS, cv2
from urdfcal.data.detect import REASONS, Detection, Detector, Limits
from urdfcal.data.extract import Thresholds, split_rows
from urdfcal.errors import ImageError
from urdfcal.inputs import MAX_CSV_BYTES, read_input
from urdfcal.model.board import Board
from urdfcal.robot.chain import Chain

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")
#: Largest image file read, bytes (the largest decoded image: :data:`cv.MAX_IMAGE_PIXELS`).
MAX_IMAGE_BYTES = 64 * 2**20
UNREADABLE = "unreadable"
#: (split_every, test_fraction, seed), as ``extract`` takes them.
Splitting = tuple[int | None, float | None, int]


@dataclass(frozen=True)
class CornerExtraction:
    """The accepted images' corners, the ``#`` comment lines for the CSV, the image counts
    ({"images", "accepted", reason: count}) and the rejected images ({name: reason})."""

    corners: Corners
    comments: list[str]
    counts: dict[str, int]
    rejected: dict[str, str]

    def csv_text(self) -> str:
        """The corners CSV with this extraction's comments."""
        return self.corners.csv_text(self.comments)


def extract_corners(
    chain: Chain,
    recording: str | os.PathLike[str],
    board: Board | str,
    *,
    joints_csv: str | os.PathLike[str] | None = None,
    image_topic: str | None = None,
    joints_topic: str = "/joint_states",
    limits: Limits | None = None,
    thresholds: Thresholds | None = None,
    split_every: int | None = None,
    test_fraction: float | None = None,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> CornerExtraction:
    """Board corners seen in ``recording``: a folder of images with ``joints_csv``, or a ROS
    bag with ``image_topic`` (``sensor_msgs/Image`` or ``CompressedImage``) paired with the
    plateaus of ``joints_topic`` (``thresholds``: stillness, trim and the camera clock's
    lag; default :class:`Thresholds`), ``limits`` the rejection thresholds (default
    :class:`Limits`). ``split_every`` / ``test_fraction`` (seeded) make accepted images test. Raises
    :class:`ImageError` (folder) or :class:`RecordingError` (bag), one line, for a bad
    board spec, unreadable inputs, images without joint rows (or rows without images),
    images of different sizes, and no accepted detection at all. ``progress`` receives the
    images read so far and their total."""
    board = parse_board(board) if isinstance(board, str) else board
    limits, thresholds = limits or Limits(), thresholds or Thresholds()
    if (joints_csv is None) == (image_topic is None):
        raise ImageError("give --joints (a folder of images) or --image-topic (a bag), exactly one")
    if image_topic is not None:
        from urdfcal.data.image_bag import extract_bag

        return extract_bag(
            chain,
            recording,
            board,
            image_topic,
            joints_topic,
            limits,
            thresholds,
            (split_every, test_fraction, seed),
            progress,
        )
    assert joints_csv is not None
    return _extract_folder(
        chain,
        Path(recording),
        Path(joints_csv),
        board,
        limits,
        (split_every, test_fraction, seed),
        progress,
    )


class Collector:
    """Detections image by image, with the joints of each, the counts and the image size
    (all images one size)."""

    def __init__(self, board: Board, limits: Limits, error: type[Exception]) -> None:
        self.board, self.limits, self.error = board, limits, error
        self.detector = Detector(board, limits)
        self.names: list[str] = []
        self.q: list[np.ndarray] = []
        self.split: list[str] = []
        self.detections: list[Detection] = []
        self.rejected: dict[str, str] = {}
        self.read = 0
        self.size: tuple[int, int] | None = None

    def add(self, name: str, image: np.ndarray | None, q: np.ndarray, split: str = "") -> None:
        """Detect the board in ``image`` (grey, or None: unreadable) taken at joints ``q``."""
        self.read += 1
        if image is None:
            self.rejected[name] = UNREADABLE
            return
        size = (int(image.shape[1]), int(image.shape[0]))
        if self.size is None:
            self.size = size
        elif size != self.size:
            raise self.error(
                f"image {name} is {size[0]}x{size[1]} pixels, the images before it "
                f"{self.size[0]}x{self.size[1]}: give the images of one camera"
            )
        found = self.detector.detect(image)
        if found.reason:
            self.rejected[name] = found.reason
            return
        self.names.append(name)
        self.q.append(q)
        self.split.append(split)
        self.detections.append(found)

    def counts(self) -> dict[str, int]:
        """{"images", "accepted", reason: count}."""
        counts = {"images": self.read, "accepted": len(self.names)}
        for reason in (*REASONS, UNREADABLE):
            counts[reason] = sum(1 for why in self.rejected.values() if why == reason)
        return counts

    def result(
        self, chain: Chain, source: str, comments: list[str], splitting: Splitting
    ) -> CornerExtraction:
        """The extraction; :attr:`error` when no image was accepted."""
        counts = self.counts()
        if not self.names:
            raise self.error(
                f"{source}: no image of {self.read} gave an accepted detection of board "
                f"{self.board.spec} ({rejected_text(counts)}); check --board, the focus, "
                "--min-fraction and --min-sharpness"
            )
        split = _image_split(self.split, splitting, self.error)
        assert self.size is not None
        corners = Corners.of_detections(
            self.board,
            self.size,
            chain.names,
            self.names,
            np.array(self.q),
            split,
            self.detections,
        )
        lines = [
            *comments,
            f"board {self.board.spec}; limits: min-fraction {self.limits.min_fraction:g}, "
            f"min-sharpness {self.limits.min_sharpness:g}",
            f"images: {counts['images']} read, {counts['accepted']} accepted, "
            f"{len(corners.corner)} corners; rejected: {rejected_text(counts)}",
        ]
        if self.rejected:
            lines.append(
                "rejected images: "
                + ", ".join(f"{name} ({why})" for name, why in self.rejected.items())
            )
        return CornerExtraction(corners, lines, counts, dict(self.rejected))


def rejected_text(counts: dict[str, int]) -> str:
    """The rejected images by reason, in words."""
    return ", ".join(f"{counts[why]} {why}" for why in (*REASONS, UNREADABLE))


def _image_split(given: list[str], splitting: Splitting, error: type[Exception]) -> list[str]:
    """The images' splits: the joints CSV's, else every K-th or a seeded fraction test."""
    every, fraction, seed = splitting
    if any(given):
        if every or fraction:
            raise error(
                "the joints CSV has a split column: leave out --split-every and --test-fraction"
            )
        return given
    return list(split_rows(len(given), every, fraction, seed))


def _extract_folder(
    chain: Chain,
    folder: Path,
    joints_csv: Path,
    board: Board,
    limits: Limits,
    splitting: Splitting,
    progress: Callable[[int, int], None] | None,
) -> CornerExtraction:
    """The corners of the folder's images with the joints CSV's rows."""
    if not folder.is_dir():
        raise ImageError(f"{folder}: not a folder of images (a bag needs --image-topic)")
    files = image_files(folder)
    rows = read_joints_csv(joints_csv, chain)
    missing = [name for name in files if name not in rows]
    if missing:
        raise ImageError(
            f"{joints_csv}: no joint row for {len(missing)} image(s) of {folder}: " + _some(missing)
        )
    absent = [name for name in rows if name not in files]
    if absent:
        raise ImageError(
            f"{folder}: {len(absent)} image(s) of {joints_csv} not in the folder: " + _some(absent)
        )
    collector = Collector(board, limits, ImageError)
    for k, (name, (q, split)) in enumerate(rows.items()):
        collector.add(name, read_image(files[name]), q, split)
        if progress is not None:
            progress(k + 1, len(rows))
    comments = [
        f"images: {folder} ({len(files)} files), joints from {joints_csv}; chain "
        f"{chain.base} -> {chain.tip}"
    ]
    return collector.result(chain, os.fspath(folder), comments, splitting)


def _some(names: Sequence[str]) -> str:
    shown = ", ".join(names[:3])
    return shown + (f", ... ({len(names) - 3} more)" if len(names) > 3 else "")


def image_files(folder: Path) -> dict[str, Path]:
    """The folder's image files (by suffix, any case) by name; other files are ignored,
    device files and FIFOs too. An image that is a symbolic link resolving outside the
    folder is an :class:`ImageError` (only the named folder is read)."""
    found = {}
    inside = folder.resolve()
    for entry in sorted(os.scandir(folder), key=lambda e: e.name):
        if not entry.name.lower().endswith(IMAGE_SUFFIXES):
            continue
        try:
            mode = os.stat(entry.path).st_mode
        except OSError:
            continue
        if not stat.S_ISREG(mode):
            continue
        target = Path(entry.path).resolve()
        if not target.is_relative_to(inside):
            raise ImageError(
                f"{folder}: image {entry.name} is a symbolic link to {target}, outside the "
                "folder: copy the image into the folder"
            )
        found[entry.name] = target  # read where it was checked
    return found


def read_image(path: Path) -> np.ndarray | None:
    """The image at ``path`` as grey uint8 (height, width), or None when it cannot be
    decoded or is larger than :data:`MAX_IMAGE_BYTES` / :data:`MAX_IMAGE_PIXELS`."""
    try:
        data = read_input(path, limit=MAX_IMAGE_BYTES, what="an image", error=ImageError)
    except (OSError, ImageError):
        return None
    return decode_image(data)


def decode_image(data: bytes) -> np.ndarray | None:
    """Encoded image bytes (PNG, JPEG, ...) as grey uint8, or None when undecodable."""
    cv = cv2()
    buffer = np.frombuffer(data, dtype=np.uint8)
    try:
        image = cv.imdecode(buffer, cv.IMREAD_GRAYSCALE)
    except cv.error:
        return None
    if image is None or image.size > MAX_IMAGE_PIXELS:
        return None
    return image


def read_joints_csv(path: Path, chain: Chain) -> dict[str, tuple[np.ndarray, str]]:
    """{image name: (joints (n,) rad/m in chain order, split or "")} from the joints CSV,
    in file order; :class:`ImageError` (naming the line and column) otherwise."""
    try:
        data = read_input(path, limit=MAX_CSV_BYTES, what="a joints CSV", error=ImageError)
        text = data.decode("utf-8-sig")
    except OSError as err:
        raise ImageError(f"{path}: cannot read the joints CSV ({err.strerror})") from None
    except UnicodeDecodeError as err:
        raise ImageError(f"{path}: not UTF-8 text (byte {err.start})") from None
    lines = [(k + 1, line) for k, line in enumerate(text.splitlines())]
    lines = [(k, line) for k, line in lines if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise ImageError(f"{path}: the joints CSV is empty (expected a header with image, joints)")
    try:
        table = list(csv.reader([line for _, line in lines]))
    except csv.Error as err:
        raise ImageError(f"{path}: {err}") from None
    header = [name.strip() for name in table[0]]
    where = _columns(path, header, chain)
    rows: dict[str, tuple[np.ndarray, str]] = {}
    for (line, _), cells in zip(lines[1:], table[1:], strict=True):
        rows.update(_joint_row(path, line, cells, header, where, chain, rows))
    if not rows:
        raise ImageError(f"{path}: the joints CSV has a header but no rows")
    return rows


def _columns(path: Path, header: list[str], chain: Chain) -> dict[str, int]:
    twice = sorted({name for name in header if header.count(name) > 1})
    if twice:
        raise ImageError(f"{path}: column(s) {', '.join(twice)} appear twice")
    reserved = [j for j in chain.names if j in ("split", *CORNERS)]
    if reserved:
        raise ImageError(f"{path}: chain joint {reserved[0]!r} has a reserved column name")
    missing = [name for name in ("image", *chain.names) if name not in header]
    if missing:
        raise ImageError(
            f"{path}: no column(s) {', '.join(missing)} (the header has {', '.join(header)}); "
            "expected image and one column per chain joint"
        )
    return {name: header.index(name) for name in ("image", *chain.names, "split") if name in header}


def _joint_row(
    path: Path,
    line: int,
    cells: list[str],
    header: list[str],
    where: dict[str, int],
    chain: Chain,
    rows: dict[str, tuple[np.ndarray, str]],
) -> dict[str, tuple[np.ndarray, str]]:
    """One joints-CSV row as {image name: (joints, split)}."""
    if len(cells) != len(header):
        raise ImageError(f"{path}: line {line}: {len(cells)} cells, the header has {len(header)}")
    name = cells[where["image"]].strip()
    if not name or name in rows:
        problem = "no image name" if not name else f"image {name} appears twice"
        raise ImageError(f"{path}: line {line}: {problem}")
    values = []
    for joint in chain.names:
        cell = cells[where[joint]].strip()
        try:
            value = float(cell)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise ImageError(
                f"{path}: line {line}, column {joint}: {cell!r} is not a finite number"
            )
        values.append(value)
    split = cells[where["split"]].strip() if "split" in where else ""
    if split not in ("", "train", "test") or ("split" in where and not split):
        raise ImageError(f"{path}: line {line}, column split: {split!r} is not train or test")
    return {name: (np.array(values), split)}
