"""The measurement averaged over the plateau windows (measurement clock, s): per window the mean
pose (positions averaged, rotations by :meth:`Rotation.mean`) or target points (m), whether
it was seen and whether it stayed within ``still_mm``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.data.plateaus import _segment_mean
from urdfcal.data.tf_tree import _tf_series
from urdfcal.data.topics import Series, Source
from urdfcal.model.spatial import transforms_from


@dataclass(frozen=True)
class _Measured:
    """Per plateau: the averaged pose (P, 4, 4) or points (P, K, 3, NaN if unseen), whether
    it has a measurement at all and whether it is usable (seen and steady)."""

    poses: np.ndarray | None
    points: np.ndarray | None
    missing: np.ndarray
    usable: np.ndarray


def _measure(name, source: Source, streams, windows: np.ndarray, still: float) -> _Measured:
    """Average the measurement over ``windows`` (P, 2), measurement clock, s."""
    if source.point_topics:
        columns = [
            _average(_as_points(streams[topic]), windows, still) for _, topic in source.point_topics
        ]
        points = np.stack([c[0] for c in columns], axis=1)
        seen = np.stack([c[1] for c in columns], axis=1)
        steady = np.stack([c[2] for c in columns], axis=1)
        points[~(seen & steady)] = np.nan
        return _Measured(None, points, ~seen.any(axis=1), (seen & steady).any(axis=1))
    series = streams[source.pose_topic] if source.pose_topic else _tf_series(name, source, streams)
    poses, seen, steady = _average(series, windows, still)
    return _Measured(poses, None, ~seen, seen & steady)


def _average(series: Series, windows: np.ndarray, still: float):
    """Per window: the mean (transforms: positions averaged, rotations by
    :meth:`Rotation.mean`), whether any sample falls in it, and whether every position stays
    within ``still`` (m) of the mean."""
    a = np.searchsorted(series.t, windows[:, 0], side="left")
    b = np.searchsorted(series.t, windows[:, 1], side="right")
    seen = b > a
    pose = series.values.ndim == 3
    shape = (len(windows), 4, 4) if pose else (len(windows), 3)
    mean = np.full(shape, np.nan)
    steady = np.zeros(len(windows), dtype=bool)
    if not seen.any():
        return mean, seen, steady
    a, b = a[seen], b[seen]
    positions = series.values[:, :3, 3] if pose else series.values
    centre = _segment_mean(positions, a, b)
    counts = b - a
    rows = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    rows += np.repeat(a, counts)
    label = np.repeat(np.arange(len(a)), counts)
    deviation = np.linalg.norm(positions[rows] - centre[label], axis=1)
    steady[seen] = np.maximum.reduceat(deviation, np.r_[0, np.cumsum(counts)[:-1]]) <= still
    if pose:
        rotations = [
            Rotation.from_matrix(series.values[i:j, :3, :3]).mean().as_matrix()
            for i, j in zip(a, b, strict=True)
        ]
        mean[seen] = transforms_from(np.array(rotations), centre)
    else:
        mean[seen] = centre
    return mean, seen, steady


def _as_points(series: Series) -> Series:
    return series if series.values.ndim == 2 else Series(series.t, series.values[:, :3, 3])
