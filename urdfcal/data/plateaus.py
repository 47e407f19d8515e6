"""Static plateaus of joint samples: maximal runs of samples covered by windows of ``still_s``
seconds in which every joint stays within its tolerance (rad or m), and segment reductions
(mean, max, min) over index ranges."""

from __future__ import annotations

import numpy as np

from urdfcal.robot.chain import Chain


def find_plateaus(t: np.ndarray, q: np.ndarray, tol: np.ndarray, still_s: float) -> np.ndarray:
    """(P, 2) first and last sample index of each plateau of joint samples ``q`` (N, n) at
    times ``t`` (N,) sorted, s: maximal runs covered by windows of at least ``still_s``
    seconds over which every joint's range stays within ``tol`` (n,); a gap between samples
    longer than ``still_s / 4`` ends a run."""
    start, end, valid = _windows(t, still_s)
    span = _window_range(q, start, np.where(valid, end, start))
    still = valid & np.all(span <= tol, axis=1)
    cover = np.zeros(len(t) + 1, dtype=np.int64)
    np.add.at(cover, start[still], 1)
    np.add.at(cover, end[still] + 1, -1)
    covered = np.cumsum(cover[:-1]) > 0
    segment = _segments(t, still_s)
    joined = np.r_[False, covered[1:] & covered[:-1] & (segment[1:] == segment[:-1])]
    firsts = np.flatnonzero(covered & ~joined)
    lasts = np.flatnonzero(covered & ~np.r_[joined[1:], False])
    return np.stack([firsts, lasts], axis=1)


def _segments(t: np.ndarray, still_s: float) -> np.ndarray:
    """(N,) run number of each sample: a gap longer than ``still_s / 4`` starts a new one."""
    return np.r_[0, np.cumsum(np.diff(t) > still_s / 4)]


def _windows(t: np.ndarray, still_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample i: the window [i, end_i] (the first sample at least ``still_s`` later) and
    whether it exists without a gap."""
    start = np.arange(len(t))
    end = np.searchsorted(t, t + still_s, side="left")
    valid = end < len(t)
    end = np.minimum(end, len(t) - 1)
    segment = _segments(t, still_s)
    return start, end, valid & (segment[end] == segment)


#: Windows whose ranges are taken at once (the temporaries stay a few MB).
_BLOCK = 1 << 16


def _window_range(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """max − min of ``q`` (N, n) over the rows lo..hi (inclusive) of each window, (W, n): a
    sparse table built one power of two at a time (memory O(N·n))."""
    length = hi - lo + 1
    level = np.frexp(length)[1] - 1  # floor(log2(length))
    top, bottom = q.copy(), q.copy()  # max and min over rows [i, i + 2**k)
    out = np.empty((len(lo), q.shape[1]))
    for k in range(int(level.max()) + 1):
        picks = np.flatnonzero(level == k)
        for pick in np.split(picks, range(_BLOCK, len(picks), _BLOCK)):  # bounded temporaries
            a, b = lo[pick], hi[pick] - (1 << k) + 1
            out[pick] = np.maximum(top[a], top[b]) - np.minimum(bottom[a], bottom[b])
        step = 1 << k
        top = np.maximum(top[:-step], top[step:])
        bottom = np.minimum(bottom[:-step], bottom[step:])
    return out


def _no_plateau(chain: Chain, t: np.ndarray, q: np.ndarray, tol: np.ndarray, th) -> str:
    """Why no plateau was found: the largest joint motion in the quietest window."""
    start, end, valid = _windows(t, th.still_s)
    flags = f"--still-rad {th.still_rad:g} / --still-m {th.still_m:g}"
    if not valid.any():
        interval = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        return (
            f"no static plateau found: the joint messages ({len(t)}, median interval "
            f"{interval:.3g} s) never span --still-s {th.still_s:g} s without a gap longer than "
            f"{th.still_s / 4:g} s (a quarter of it); record longer stops or, for sparse "
            "messages, give a longer --still-s"
        )
    span = _window_range(q, start[valid], end[valid]) / tol
    worst = span.max(axis=1)
    w = int(np.argmin(worst))
    j = int(np.argmax(span[w]))
    joint = chain.joints[j]
    unit = "m" if joint.prismatic else "rad"
    return (
        f"no static plateau found: no {th.still_s:g} s window where every chain joint stays "
        f"within {flags}; the quietest window (at {t[start[valid][w]]:.3f} s) still moves "
        f"joint '{joint.name}' by {span[w, j] * tol[j]:.4g} {unit}: raise the thresholds or "
        "shorten --still-s"
    )


def _segment_bounds(values: np.ndarray, a: np.ndarray, b: np.ndarray):
    """Rows [a_k, b_k) of ``values`` as reduceat indices (on values padded with one row)."""
    padded = np.concatenate([values, values[-1:]])
    return padded, np.stack([a, b], axis=1).reshape(-1)


def _segment_mean(values: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean of rows [a_k, b_k) of ``values`` per k (every range non-empty, increasing)."""
    padded, idx = _segment_bounds(values, a, b)
    counts = (b - a).reshape((-1,) + (1,) * (values.ndim - 1))
    return np.add.reduceat(padded, idx, axis=0)[::2] / counts


def _segment_max(values: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    padded, idx = _segment_bounds(values, a, b)
    return np.maximum.reduceat(padded, idx, axis=0)[::2]


def _segment_min(values: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    padded, idx = _segment_bounds(values, a, b)
    return np.minimum.reduceat(padded, idx, axis=0)[::2]
