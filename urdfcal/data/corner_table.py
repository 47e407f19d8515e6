"""Board corners found by extraction (the pixel kind of measurements): per accepted image
its joints and split, per corner its image, id and pixels; written as the corners CSV of
:mod:`urdfcal.data.corners` (its format, and its one writer :func:`corners_csv`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from urdfcal.data.corners import PixelMeasurements, corners_csv
from urdfcal.data.detect import Detection
from urdfcal.model.board import Board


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

    def measurements(self) -> PixelMeasurements:
        """The table as the fit reads it (board points from the board's geometry)."""
        return PixelMeasurements(
            joint_names=self.joint_names,
            q=self.q,
            images=self.images,
            split=np.array(self.split),
            lines=np.arange(len(self.images), dtype=np.int64),
            image=self.image,
            corner=self.corner,
            uv=self.uv,
            board_points=self.board.points[self.corner],
            image_size=self.image_size,
            board=self.board.spec,
            path="<extracted>",
        )

    def csv_text(self, comments: Sequence[str] = ()) -> str:
        """The corners CSV (:func:`urdfcal.data.corners.corners_csv`); ``comments`` follow
        the board and image size lines."""
        return corners_csv(self.measurements(), comments)
