"""A step over row order in the residuals: the row where the measurement frame moved.

For every split row k, separate rigid registrations of the measured points onto the
predicted ones before and after k are scored from prefix sums of their moments (count,
Σa, Σb, Σ a bᵀ, Σ|a|²+|b|²), without refitting. On many rows, most splits are ruled out
without being scored: the sum of squares left by the registration of the rows before k,
B(k), can only grow with k, and that of the rows after k, A(k), only shrink, so no split
between two grid rows g < h scores below B(g) + A(h). Only the grid intervals whose bound
(less a round-off margin) could reach the step's threshold are scored row by row, with the
same prefix sums (sequential, as one cumulative sum of all rows gives them) and the same
arithmetic as a scan of every split: the result is the full scan's.

Frames: points in the measurement (world) frame, m.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from urdfcal.identify.registration import base_from_tip_points
from urdfcal.model.spatial import invert_transforms, rotvecs_from_rotations

#: A step over row order: fitting the measurement frame separately before and after a row
#: removes at least this fraction of the calibrated residuals' sum of squares, and more
#: than STEP_CHI2 squared noise stds (far beyond chance for the 6 parameters of a frame).
STEP_FRACTION = 0.75
STEP_CHI2 = 50.0
#: Candidate rows of the step scored at a time (each takes about 300 bytes of moments).
SPLIT_BLOCK = 65536
#: Rows between the grid splits whose scores bound those between them.
GRID_ROWS = 256
#: The round-off of the sums of squares, in units of ε·√M·Σ(|a|²+|b|²) over the M points
#: (a sum's rounding errors grow as √M; ×64 leaves a wide margin over them): the margin of
#: a bound, and the least gain of a split (residuals of noise-free data are round-off, and
#: so is any split of them: 1e-10 m² for 400 poses of a 1 m arm, 4e-5 m² for 10⁶).
ROUND_OFF = 64.0
#: Moments per row: count, Σa (3), Σb (3), Σ a bᵀ (9), Σ |a|² + |b|².
_WIDTH = 17


def frame_step(
    predicted: np.ndarray,
    measured: np.ndarray,
    row: np.ndarray,
    sigma: float = 0.0,
    *,
    prune: bool = True,
) -> tuple[int, float, float, float] | None:
    """Where the measurement frame moved: the first row k (0-based) of the split (each side
    keeping at least a tenth of the rows, and 5) for which separate rigid registrations of
    the ``measured`` points (M, 3) onto the ``predicted`` ones before and after k remove at
    least STEP_FRACTION of the sum of squares that one registration leaves (and more than
    STEP_CHI2 · ``sigma``², the position noise std, m, and than the round-off of those sums,
    ROUND_OFF · ε·√M·Σ(|a|²+|b|²)); with that fraction, the turn (rad) and shift (m) between
    the two frames. None: no such row. ``row`` (M,): each point's
    row, non-decreasing. ``prune=False`` scores every split (the reference the bounds are
    tested against; see the module docstring)."""
    n_rows = int(row[-1]) + 1 if len(row) else 0
    least = max(5, n_rows // 10)
    if n_rows < 2 * least:
        return None
    moments = _Moments(predicted, measured, row, n_rows)
    whole = float(_registration_rss(moments.total[None])[0])
    if not whole > 0.0:
        return None
    least_gain = max(STEP_CHI2 * sigma**2, moments.margin)  # a gain within round-off is none
    cap = min((1.0 - STEP_FRACTION) * whole, whole - least_gain)
    if cap < 0.0:  # whole ≤ the least gain: no split can remove more than that
        return None
    runs = moments.runs(least, n_rows - least, cap + 1e-9 * whole if prune else None)
    best = (-np.inf, -1, np.inf)  # (fraction, k, split)
    for k, prefix in runs:
        split = _registration_rss(prefix) + _registration_rss(moments.total - prefix)
        fraction = 1.0 - split / whole
        i = int(np.argmax(fraction))
        if fraction[i] > best[0]:  # runs come in row order: the first best is kept
            best = (float(fraction[i]), int(k[i]), float(split[i]))
    fraction, at, split = best
    if at < 0 or fraction < STEP_FRACTION or whole - split <= least_gain:
        return None
    return (at, fraction, *_turn_and_shift(predicted, measured, row, at))


def _turn_and_shift(predicted, measured, row, at: int) -> tuple[float, float]:
    """The turn (rad) and shift (m) between the frames registered before and after ``at``."""
    a = row < at
    first = base_from_tip_points(predicted[a], measured[a])
    second = base_from_tip_points(predicted[~a], measured[~a])
    relative = invert_transforms(first) @ second
    turn = float(np.linalg.norm(rotvecs_from_rotations(relative[None, :3, :3])[0]))
    return turn, float(np.linalg.norm(relative[:3, 3]))


class _Moments:
    """Prefix sums (over the points of rows < k) of the moments of point pairs (a, b),
    kept at the grid splits k = 0, GRID_ROWS, 2·GRID_ROWS, … and at k = N; those at any
    other split are summed again from the grid split before it, in the same order."""

    def __init__(self, a: np.ndarray, b: np.ndarray, row: np.ndarray, n_rows: int) -> None:
        self.a, self.b, self.row, self.n_rows = a, b, row, n_rows
        grid = [np.zeros(_WIDTH)]
        carry = grid[0]
        step = GRID_ROWS * max(1, SPLIT_BLOCK // GRID_ROWS)
        for start in range(0, n_rows, step):
            stop = min(start + step, n_rows)
            sums = np.cumsum(np.vstack([carry, self._per_row(start, stop)]), axis=0)
            grid.extend(sums[GRID_ROWS::GRID_ROWS])
            carry = sums[-1]
        if n_rows % GRID_ROWS:
            grid.append(carry)
        self.grid = np.array(grid)  # at min(g · GRID_ROWS, N)
        self.total = carry
        scale = float(np.sum(a**2) + np.sum(b**2))
        self.margin = ROUND_OFF * np.finfo(float).eps * math.sqrt(len(a)) * scale

    def _per_row(self, start: int, stop: int) -> np.ndarray:
        """(stop − start, 17): the moments of the points of each row in [start, stop)."""
        lo, hi = np.searchsorted(self.row, [start, stop])
        a, b, rows = self.a[lo:hi], self.b[lo:hi], self.row[lo:hi] - start
        count = stop - start
        outer = np.einsum("mi,mj->mij", a, b).reshape(len(a), 9)
        out = np.empty((count, _WIDTH))
        out[:, 0] = np.bincount(rows, minlength=count)
        for j in range(3):
            out[:, 1 + j] = np.bincount(rows, a[:, j], count)
            out[:, 4 + j] = np.bincount(rows, b[:, j], count)
        for j in range(9):
            out[:, 7 + j] = np.bincount(rows, outer[:, j], count)
        out[:, 16] = np.bincount(rows, np.sum(a**2 + b**2, axis=1), count)
        return out

    def _prefix(self, start: int, stop: int) -> np.ndarray:
        """(stop − start + 1, 17): the prefix sums at k = start … stop (start on the grid)."""
        first = self.grid[start // GRID_ROWS]
        return np.cumsum(np.vstack([first, self._per_row(start, stop)]), axis=0)

    def _intervals(self, low: int, high: int, cap: float | None) -> list[tuple[int, int]]:
        """The grid intervals [g, h] meeting the splits low … high whose bound B(g) + A(h),
        less the margin, is at most ``cap`` (all of them when ``cap`` is None)."""
        edges = np.minimum(np.arange(len(self.grid)) * GRID_ROWS, self.n_rows)
        first, last = low // GRID_ROWS, min(-(-high // GRID_ROWS), len(edges) - 1)
        g = np.arange(first, max(last, first + 1))
        if cap is not None:
            before = _registration_rss(self.grid[g])
            after = _registration_rss(self.total - self.grid[g + 1])
            g = g[before + after - self.margin <= cap]
        return [(int(edges[i]), int(edges[i + 1])) for i in g]

    def runs(
        self, low: int, high: int, cap: float | None
    ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(splits k, their prefix sums (len(k), 17)) for the splits low … high within the
        intervals of :meth:`_intervals`, in row order, at most about SPLIT_BLOCK at a time."""
        block = GRID_ROWS * max(1, SPLIT_BLOCK // GRID_ROWS)  # so that each starts on the grid
        for start, stop in self._merged(self._intervals(low, high, cap)):
            for s in range(start, stop, block):
                e = min(s + block, stop)
                prefix = self._prefix(s, e)
                k = np.arange(s, e + 1)
                keep = (k >= low) & (k <= high)
                if keep.any():
                    yield k[keep], prefix[keep]

    @staticmethod
    def _merged(intervals: list[tuple[int, int]]) -> list[tuple[int, int]]:
        """Adjacent intervals joined (each run starts on the grid)."""
        out: list[tuple[int, int]] = []
        for start, stop in intervals:
            if out and out[-1][1] == start:
                out[-1] = (out[-1][0], stop)
            else:
                out.append((start, stop))
        return out


def _registration_rss(m: np.ndarray) -> np.ndarray:
    """The sum of squares (S,) left by the best rigid motion of b onto a, from moments
    (S, 17) (see :class:`_Moments`)."""
    n = np.maximum(m[:, 0], 1.0)
    ma, mb = m[:, 1:4] / n[:, None], m[:, 4:7] / n[:, None]
    H = m[:, 7:16].reshape(-1, 3, 3) - n[:, None, None] * np.einsum("si,sj->sij", ma, mb)
    centred = m[:, 16] - n * (np.sum(ma**2, axis=1) + np.sum(mb**2, axis=1))
    s = np.linalg.svd(H, compute_uv=False)
    sign = np.sign(np.linalg.det(H))
    s[:, 2] *= np.where(sign == 0, 1.0, sign)
    return np.maximum(centred - 2.0 * np.sum(s, axis=1), 0.0)
