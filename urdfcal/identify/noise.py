"""Noise weights for least squares: robust losses (scipy's, as IRLS weights) and the
variance-component estimate of the position and orientation noise stds; and the one check
(:func:`checked_stds`) of the stds a user gives (``sigma_mm``, ``sigma_deg``) that every
plan, design Jacobian and fit calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from urdfcal.errors import IdentificationError, NoiseStdError

LOSSES = ("linear", "huber", "soft_l1", "cauchy")
#: Where a robust loss starts to down-weight a residual, in units of its noise std.
ROBUST_SCALE = 2.0
#: 1 / Φ⁻¹(3/4): the median absolute value of normal noise is 1/MAD_FACTOR stds.
MAD_FACTOR = 1.482602218505602
#: The robust noise estimate keeps the residuals within this many MAD-scales ...
TRIM = 3.0
#: ... whose mean square is this fraction of the variance for normal noise (a normal
#: variable truncated at ±3: 1 − 6 φ(3) / (2 Φ(3) − 1)).
TRIMMED_VARIANCE = 1.0 - 6.0 * math.exp(-4.5) / math.sqrt(2.0 * math.pi) / math.erf(
    3.0 / math.sqrt(2.0)
)
#: Smallest estimated noise std (m or rad), far below any instrument's: noise-free data
#: reach it (and not the round-off of the residuals).
SIGMA_FLOOR = 1e-10
#: An estimated std is at least this fraction of the other group's (m against rad, i.e.
#: over a lever of 1 m).
SIGMA_RATIO_FLOOR = 1e-3


def robust_weights(z: np.ndarray, loss: str) -> np.ndarray | None:
    """IRLS weights ρ'((z/c)²) of scipy's losses with f_scale c = ROBUST_SCALE (None: linear)."""
    if loss == "linear":
        return None
    s = (z / ROBUST_SCALE) ** 2
    if loss == "huber":
        return 1.0 / np.sqrt(np.maximum(s, 1.0))
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + s)
    return 1.0 / (1.0 + s)


def robust_cost(z: np.ndarray, loss: str) -> float:
    """scipy's cost ½ Σ c² ρ((z/c)²) with c = ROBUST_SCALE."""
    s = (z / ROBUST_SCALE) ** 2
    if loss == "linear":
        rho = s
    elif loss == "huber":
        rho = np.where(s <= 1.0, s, 2.0 * np.sqrt(s) - 1.0)
    elif loss == "soft_l1":
        rho = 2.0 * (np.sqrt(1.0 + s) - 1.0)
    else:
        rho = np.log1p(s)
    return float(0.5 * ROBUST_SCALE**2 * np.sum(rho))


@dataclass(frozen=True)
class GroupStats:
    """Per noise group k, with the robust weights w: A_k = J_kᵀ w J_k (r, r), b_k = J_kᵀ w z_k
    (r,), c_k = Σ w z², n_k = the residual count; J (whitened) and z normalised by the
    current stds. ``z`` keeps each group's residuals for a robust loss."""

    A: list[np.ndarray]
    b: list[np.ndarray]
    c: list[float]
    n: list[float]
    loss: str = "linear"
    z: tuple[np.ndarray, ...] = ()
    prior_A: np.ndarray | float = 0.0  # a fixed term (a prior's JᵀJ), never re-weighted
    prior_b: np.ndarray | float = 0.0

    @classmethod
    def of(
        cls,
        J: np.ndarray,
        z: np.ndarray,
        groups: list[slice],
        loss: str,
        prior: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        """The stats of residuals z with Jacobian J; ``prior`` (Jp, zp): whitened prior rows,
        a fixed term of the normal equations."""
        w = robust_weights(z, loss)
        A, b, c, n = [], [], [], []
        for g in groups:
            Jg, zg = J[g], z[g]
            wg = np.ones(len(zg)) if w is None else w[g]
            WJ = Jg if w is None else Jg * wg[:, None]
            A.append(Jg.T @ WJ)
            b.append(WJ.T @ zg)
            c.append(float(np.sum(wg * zg**2)))
            n.append(float(len(zg)))
        fixed = (0.0, 0.0) if prior is None else (prior[0].T @ prior[0], prior[0].T @ prior[1])
        return cls(A, b, c, n, loss, () if w is None else tuple(z[g] for g in groups), *fixed)

    def normal(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normal matrix and gradient with group k's std multiplied by s_k."""
        lam = 1.0 / s**2
        N = sum(x * a for x, a in zip(lam, self.A, strict=True)) + self.prior_A
        g = sum(x * b for x, b in zip(lam, self.b, strict=True)) + self.prior_b
        return N, g

    def gauss_newton_step(self) -> np.ndarray:
        """The Gauss-Newton step from here (whitened units: standard deviations)."""
        N, g = self.normal(np.ones(len(self.A)))
        return -np.linalg.lstsq(N, g, rcond=None)[0]

    def sum_of_squares(self, k: int, s: float, dy: np.ndarray) -> float:
        """Group k's sum of squared residuals, in the current std units, with its std
        multiplied by s: after the linearised step dy (least squares), or robustly at this
        point for a robust loss: n times the mean square of the residuals within TRIM
        MAD-scales (MAD_FACTOR · median |z|), over its value for normal noise
        (TRIMMED_VARIANCE). Gross outliers in up to half of the residuals neither inflate
        it nor, unlike Huber's proposal 2 under a redescending loss (cauchy), drive it to
        zero; bounded noise (uniform) keeps its own std, all of it being inside."""
        if not self.z:
            return self.c[k] + 2.0 * self.b[k] @ dy + dy @ self.A[k] @ dy
        zk = np.abs(self.z[k])
        inside = zk[zk <= TRIM * MAD_FACTOR * float(np.median(zk))]
        if not len(inside):
            return 0.0
        return len(zk) * float(np.mean(inside**2)) / TRIMMED_VARIANCE


def variance_components(
    stats: GroupStats, estimate: list[bool], sigma: np.ndarray, names: list[str]
) -> np.ndarray:
    """Factors s_k for the group stds (σ_k ← s_k σ_k): the fixed point of σ_k² = RSS_k / r_k,
    r_k = n_k − tr(N⁻¹ N_k) (the redundancy of group k), on the problem linearised here."""
    s = np.ones(len(sigma))
    for _ in range(500):
        N, g = stats.normal(s)
        Ninv = np.linalg.pinv(N)
        dy = -Ninv @ g
        new = s.copy()
        for k in np.flatnonzero(estimate):
            rss = stats.sum_of_squares(k, s[k], dy)
            redundancy = stats.n[k] - np.trace(Ninv @ stats.A[k]) / s[k] ** 2
            if redundancy < 1.0:
                flag = "--sigma-mm" if "position" in names[k] else "--sigma-deg"
                raise IdentificationError(
                    f"too few measurements to estimate the {names[k]} noise "
                    f"({max(redundancy, 0.0):.1f} redundant residuals): measure more rows, "
                    f"or give the instrument's std with {flag}"
                )
            new[k] = max(math.sqrt(max(rss, 0.0) / redundancy), SIGMA_FLOOR / sigma[k])
        if "orientation" in names:  # exact orientations with noisy positions (or the
            # reverse) must not weigh one group 1e6 times the other: that would hide
            # parameters from the rank (camera rows: each axis against the orientation)
            other = _other_group_floors(sigma * new, names)
            for k in np.flatnonzero(estimate):
                new[k] = max(new[k], other[k] / sigma[k])
        if np.max(np.abs(new / s - 1.0)) < 1e-6:
            return new
        s = new
    return s


def _other_group_floors(stds: np.ndarray, names: list[str]) -> np.ndarray:
    """Per group, SIGMA_RATIO_FLOOR times the std of the other kind (m against rad): of the
    orientation for a position group, of the largest position group for the orientation."""
    orientation = names.index("orientation")
    positions = [k for k in range(len(names)) if k != orientation]
    floors = np.full(len(names), stds[orientation])
    floors[orientation] = max(stds[k] for k in positions)
    return floors * SIGMA_RATIO_FLOOR


#: A position noise std (mm), or three: x, y, z of a camera's or an observer's frame.
SigmaMm = float | tuple[float, float, float]


def checked_stds(
    sigma_mm: SigmaMm | None, sigma_deg: float | None = None, *, three: bool = True
) -> tuple[SigmaMm | None, float | None]:
    """The noise stds as floats: ``sigma_mm`` (mm) one, or three (x, y, z of a camera's or
    an observer's frame) where the caller takes them (``three``), and ``sigma_deg`` (deg)
    one; None (not given) passes. NoiseStdError (one line, :func:`std_refusal`) unless
    each is finite and > 0."""
    position, orientation = _floats(sigma_mm), _floats(sigma_deg)
    counts = (1, 3) if three else (1,)
    if sigma_mm is not None and not (
        position is not None and len(position) in counts and _positive(position)
    ):
        raise NoiseStdError(std_refusal("sigma_mm", sigma_mm, three))
    if sigma_deg is not None and not (
        orientation is not None and np.ndim(sigma_deg) == 0 and _positive(orientation)
    ):
        raise NoiseStdError(std_refusal("sigma_deg", sigma_deg))
    deg = None if orientation is None else orientation[0]
    if position is None or len(position) == 1:
        return None if position is None else position[0], deg
    return (position[0], position[1], position[2]), deg


def std_refusal(name: str, given: object, three: bool = False) -> str:
    """The one wording of a bad noise std ``name`` (``"sigma_mm"``, mm, with ``three``: or
    three of them; ``"sigma_deg"``, deg)."""
    if name == "sigma_deg":
        what = "one positive std (deg)"
    else:
        what = "one positive std (mm)" + (
            " or three (x, y, z of the camera or observer frame)" if three else ""
        )
    values = _floats(given)
    if values is None:
        shown = repr(given)
    elif np.ndim(given) == 0:
        shown = f"{values[0]:g}"
    else:
        shown = "(" + ", ".join(f"{v:g}" for v in values) + ")"
    return f"{name} takes {what}, not {shown}"


def _floats(given: object) -> list[float] | None:
    """``given`` as a flat list of floats (None: not numbers, or not given)."""
    if given is None or isinstance(given, (str, bytes)):
        return None
    try:
        return [float(v) for v in np.ravel(np.asarray(given, dtype=float))]
    except (TypeError, ValueError):
        return None


def _positive(values: list[float]) -> bool:
    return all(math.isfinite(v) and v > 0 for v in values)


def checked_sigma_mm(
    sigma_mm: SigmaMm | None, observer: bool, sigma_deg: float | None = None
) -> SigmaMm | None:
    """``sigma_mm`` as a tree fit or plan takes it (:func:`checked_stds`, with
    ``sigma_deg``): one std (mm) or, on an observer tree (``observer``), three (x, y, z of
    the observer frame); NoiseStdError otherwise."""
    checked, _ = checked_stds(sigma_mm, sigma_deg)
    if isinstance(checked, tuple) and not observer:
        raise NoiseStdError(
            "sigma_mm takes one value (the same std on every axis) with several tips below a "
            "world frame; three (x, y, z of a camera's frame) need an observer"
        )
    return checked
