"""``--holdout F``: a seeded random fraction of the train rows moved to the test split."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from urdfcal.data.measurements import Measurements


def hold_out_split(split: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """A copy of ``split`` (N,) ("train"/"test") with round(fraction · train rows) of its
    train rows, drawn by ``rng`` without replacement, marked "test"."""
    train_rows = np.flatnonzero(split == "train")
    count = int(round(fraction * len(train_rows)))
    chosen = rng.choice(train_rows, size=count, replace=False)
    out = split.copy()
    out[chosen] = "test"
    return out


def hold_out(data: Measurements, fraction: float, seed: int) -> Measurements:
    """``data`` with a ``seed``-ed random ``fraction`` of its train rows moved to the test
    split (:func:`hold_out_split`)."""
    return replace(data, split=hold_out_split(data.split, fraction, np.random.default_rng(seed)))
