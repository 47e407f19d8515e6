"""Board-corner observations (the pixel kind of measurements) and their CSV text.

The corners CSV starts with ``# board: <SPEC>`` and ``# image_size: <W>,<H>`` lines (other
``#`` comments follow), then a header and one row per observed corner: ``image`` (the file
name, or ``<topic>@<stamp_ns>`` for a bag), one column per chain joint (rad, m), ``corner``
(the board's corner id), ``u``, ``v`` (pixels: x right, y down, the centre of the top-left
pixel at (0, 0)), ``board_x``, ``board_y``, ``board_z`` (the corner in the board frame, m)
and ``split`` (train/test, the same for all rows of an image).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from urdfcal.data.detect import Detection
from urdfcal.model.board import Board

CORNER_COLUMNS = ("corner", "u", "v", "board_x", "board_y", "board_z")


@dataclass(frozen=True)
class Corners:
    """Accepted images and their corners. Per image (M): ``images`` names, ``q`` (M, n)
    joints (rad, m) in ``joint_names`` order, ``split`` ("train"/"test"). Per corner (K):
    ``image`` (K,) the image's index, ``corner`` (K,) its board id, ``uv`` (K, 2) pixels.
    ``image_size`` is (width, height), pixels."""

    board: Board
    image_size: tuple[int, int]
    joint_names: tuple[str, ...]
    images: tuple[str, ...]
    q: np.ndarray
    split: tuple[str, ...]
    image: np.ndarray
    corner: np.ndarray
    uv: np.ndarray

    @classmethod
    def of_detections(
        cls,
        board: Board,
        image_size: tuple[int, int],
        joint_names: Sequence[str],
        images: Sequence[str],
        q: np.ndarray,
        split: Sequence[str],
        detections: Sequence[Detection],
    ) -> Corners:
        """The table of accepted ``detections`` (one per image, same order as ``images``)."""
        counts = [len(d.ids) for d in detections]
        return cls(
            board=board,
            image_size=image_size,
            joint_names=tuple(joint_names),
            images=tuple(images),
            q=np.asarray(q, dtype=float).reshape(len(images), len(joint_names)),
            split=tuple(split),
            image=np.repeat(np.arange(len(images)), counts),
            corner=np.concatenate([d.ids for d in detections] or [np.zeros(0, int)]),
            uv=np.concatenate([d.uv for d in detections] or [np.zeros((0, 2))]),
        )

    def csv_text(self, comments: Sequence[str] = ()) -> str:
        """The corners CSV (module docstring); ``comments`` follow the board and image size
        lines. Floats with ``repr`` precision."""
        out = io.StringIO()
        out.write(f"# board: {self.board.spec}\n")
        out.write(f"# image_size: {self.image_size[0]},{self.image_size[1]}\n")
        for line in comments:
            out.write(f"# {' '.join(line.splitlines())}\n")
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(["image", *self.joint_names, *CORNER_COLUMNS, "split"])
        points = self.board.points[self.corner]
        q = self.q[self.image].tolist()
        for k in range(len(self.corner)):
            i = self.image[k]
            writer.writerow(
                [
                    self.images[i],
                    *q[k],
                    int(self.corner[k]),
                    *self.uv[k].tolist(),
                    *points[k].tolist(),
                    self.split[i],
                ]
            )
        return out.getvalue()
