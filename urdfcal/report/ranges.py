"""Where the data end: each joint's train range against its URDF limits, the accuracy a fit
predicts over the joint limits as well as at the train postures, and held-out rows that
lie outside the train ranges.

Joint values are in rad (revolute) or m (prismatic); the predicted errors in mm. A
revolute joint without limits (continuous) or with a range of a turn or more is
*circular*: its kinematics repeat every turn, so its train range is the shortest arc that
holds every train value, its limit range is the turn [−π, π], and a value's distance from
the train range is measured along the circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from urdfcal.errors import ReportError
from urdfcal.robot.chain import Chain
from urdfcal.simulate.truth import joint_ranges, random_configs

__all__ = [
    "EXTRAPOLATION_FACTOR",
    "LIMIT_CONFIGURATIONS",
    "LIMIT_SEED",
    "Excess",
    "JointRange",
    "Prediction",
    "format_excess",
    "format_prediction",
    "format_ranges",
    "outside_train_ranges",
    "predict_over_limits",
    "ranges_from_report",
    "train_ranges",
]

#: The joint-limit prediction is flagged when its RMS exceeds the train postures' by more
#: than this factor.
EXTRAPOLATION_FACTOR = 1.5
#: Configurations drawn uniformly within the joint limits for the prediction, and the seed.
LIMIT_CONFIGURATIONS = 2000
LIMIT_SEED = 0
#: The high percentile of the predicted errors reported next to their RMS.
PERCENTILE = 95
#: Held-out values within this (rad or m) of a train range count as inside it (unit
#: conversions may round the same reading differently).
TOLERANCE = 1e-9
TURN = 2.0 * math.pi


@dataclass(frozen=True)
class JointRange:
    """One joint's train range [``train_min``, ``train_max``] (rad or m; for a circular
    joint the shortest arc holding every train value, so ``train_max`` may pass π), its
    URDF limits ``lower``, ``upper`` (None where the URDF gives none, as for a continuous
    joint) and ``coverage``: the fraction of the limit range (one turn for a circular
    joint) that the train range covers, in [0, 1]."""

    name: str
    type: str  # "revolute", "continuous" or "prismatic"
    train_min: float
    train_max: float
    lower: float | None
    upper: float | None
    coverage: float

    @property
    def circular(self) -> bool:
        """True for a revolute joint without limits or with a range of a turn or more."""
        return _circular(self.type, self.lower, self.upper)

    @property
    def unit(self) -> str:
        """``m`` for a prismatic joint, ``rad`` otherwise."""
        return "m" if self.type == "prismatic" else "rad"

    def excess(self, q: np.ndarray) -> np.ndarray:
        """(N,) rad or m, ≥ 0: how far each value of ``q`` (N,) lies outside the train range
        (along the circle for a circular joint); 0 inside."""
        q = np.asarray(q, dtype=float)
        if not self.circular:
            return np.maximum(np.maximum(self.train_min - q, q - self.train_max), 0.0)
        arc = self.train_max - self.train_min
        d = np.mod(q - self.train_min, TURN)
        return np.where(d <= arc, 0.0, np.minimum(d - arc, TURN - d))

    def as_dict(self) -> dict:
        """The report's entry (see README, "The report": ``joint_ranges``)."""
        return {
            "name": self.name,
            "type": self.type,
            "unit": self.unit,
            "train_min": self.train_min,
            "train_max": self.train_max,
            "lower": self.lower,
            "upper": self.upper,
            "coverage": self.coverage,
        }


def _circular(kind: str, lower: float | None, upper: float | None) -> bool:
    if kind == "prismatic":
        return False
    return lower is None or upper is None or upper - lower >= TURN


def train_ranges(chain: Chain, q: np.ndarray) -> tuple[JointRange, ...]:
    """Per actuated joint of ``chain``, the range of the train joint values ``q`` (N, n),
    rad or m, against its URDF limits."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if len(q) == 0:
        return ()
    lo, hi = joint_ranges(chain)  # the range the joint-limit prediction samples
    out = []
    for k, joint in enumerate(chain.joints):
        kind = "continuous" if joint.continuous else joint.type
        values = q[:, k]
        if _circular(kind, joint.lower, joint.upper):
            start, end = _shortest_arc(values)
            coverage = (end - start) / TURN
        else:
            start, end = float(np.min(values)), float(np.max(values))
            coverage = max(min(end, hi[k]) - max(start, lo[k]), 0.0) / (hi[k] - lo[k])
        out.append(
            JointRange(
                joint.name,
                kind,
                start,
                end,
                joint.lower,
                joint.upper,
                float(min(coverage, 1.0)),
            )
        )
    return tuple(out)


def _shortest_arc(values: np.ndarray) -> tuple[float, float]:
    """(start, end) rad of the shortest arc of the circle holding every angle of
    ``values``: it leaves out the largest gap between neighbouring angles. Values that do
    not wrap keep their (min, max); otherwise the arc starts in [−π, π) and may end past
    π."""
    wrapped = np.sort(np.mod(values + math.pi, TURN) - math.pi)
    gaps = np.diff(wrapped, append=wrapped[0] + TURN)
    k = int(np.argmax(gaps))
    arc = float(TURN - gaps[k])
    if np.ptp(values) <= arc + 1e-12:
        return float(np.min(values)), float(np.max(values))
    start = float(wrapped[(k + 1) % len(wrapped)])
    return start, start + arc


@dataclass(frozen=True)
class Excess:
    """Checked rows outside one joint's train range: how many, and the largest distance
    (rad or m)."""

    joint: JointRange
    rows: int
    largest: float


def outside_train_ranges(
    ranges: tuple[JointRange, ...], names: tuple[str, ...] | list[str], q: np.ndarray
) -> tuple[np.ndarray, list[Excess]]:
    """Rows of ``q`` (N, n), rad or m, columns named ``names``, outside the train ranges
    (by more than TOLERANCE): a mask (N,) of the rows outside any, and per joint with such
    rows an :class:`Excess`. Joints the ranges do not name are not judged."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    outside = np.zeros(len(q), dtype=bool)
    per_joint = []
    for r in ranges:
        if r.name not in names:
            continue
        excess = r.excess(q[:, list(names).index(r.name)])
        beyond = excess > TOLERANCE
        if beyond.any():
            outside |= beyond
            per_joint.append(Excess(r, int(np.count_nonzero(beyond)), float(np.max(excess))))
    return outside, per_joint


def ranges_from_report(value, name: str) -> tuple[JointRange, ...] | None:
    """The report's ``joint_ranges`` (a list of :meth:`JointRange.as_dict` entries) read
    back; None when the report has none. Raises :class:`ReportError` (one line) when an
    entry is malformed."""
    if value is None:
        return None
    if not isinstance(value, list):
        raise ReportError(f"{name}: 'joint_ranges' must be a list of per-joint entries")
    out = []
    for entry in value:
        entry = entry if isinstance(entry, dict) else {}
        joint = entry.get("name")
        kind = entry.get("type")
        numbers = [entry.get(k) for k in ("train_min", "train_max", "coverage")]
        limits = [entry.get(k) for k in ("lower", "upper")]
        ok = (
            isinstance(joint, str)
            and kind in ("revolute", "continuous", "prismatic")
            and all(_number(x) for x in numbers)
            and all(x is None or _number(x) for x in limits)
            and numbers[0] <= numbers[1]
        )
        if not ok:
            raise ReportError(
                f"{name}: each 'joint_ranges' entry needs a 'name', a 'type' (revolute, "
                "continuous, prismatic), finite 'train_min' <= 'train_max' and 'coverage', "
                "and 'lower' / 'upper' numbers or null"
            )
        out.append(JointRange(joint, kind, *map(float, numbers[:2]), *limits, float(numbers[2])))
    return tuple(out)


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class Prediction:
    """The predicted 3-D position error std (mm) of the fitted model (tip, mean target or
    probe point: :meth:`~urdfcal.identify.least_squares.RefineResult.predicted_position_std`)
    at the train postures and over ``configurations`` configurations drawn uniformly within
    the joint limits (seed ``seed``): the RMS over the configurations and the PERCENTILE-th
    percentile of each."""

    train_rms_mm: float
    train_high_mm: float
    limits_rms_mm: float
    limits_high_mm: float
    train_postures: int
    configurations: int
    seed: int

    @property
    def ratio(self) -> float:
        """The joint-limit RMS over the train postures' (inf when the latter is 0)."""
        if self.train_rms_mm > 0:
            return self.limits_rms_mm / self.train_rms_mm
        return math.inf if self.limits_rms_mm > 0 else 1.0

    @property
    def extrapolates(self) -> bool:
        """The joint-limit RMS is more than EXTRAPOLATION_FACTOR times the train postures'."""
        return self.ratio > EXTRAPOLATION_FACTOR

    def as_dict(self) -> dict:
        """The report's ``prediction`` (see README, "The report")."""
        high = f"p{PERCENTILE}"
        return {
            "train_postures_mm": {
                "rms": self.train_rms_mm,
                high: self.train_high_mm,
                "postures": self.train_postures,
            },
            "joint_limits_mm": {
                "rms": self.limits_rms_mm,
                high: self.limits_high_mm,
                "configurations": self.configurations,
                "seed": self.seed,
            },
            "ratio": self.ratio if math.isfinite(self.ratio) else None,
            "factor": EXTRAPOLATION_FACTOR,
            "extrapolates": self.extrapolates,
        }


def predict_over_limits(
    std_of,
    chain: Chain,
    q_train: np.ndarray,
    *,
    configurations: int = LIMIT_CONFIGURATIONS,
    seed: int = LIMIT_SEED,
) -> Prediction:
    """The :class:`Prediction` of a fit whose predicted position std (m) at configurations
    (N, n), rad or m, is ``std_of`` (e.g. a RefineResult's ``predicted_position_std``), at
    the train postures ``q_train`` (N, n) and at ``configurations`` seeded uniform samples
    within ``chain``'s joint limits (:func:`urdfcal.simulate.truth.random_configs`, no margin)."""
    q_limits = random_configs(chain, configurations, np.random.default_rng(seed), margin=0.0)
    stats = []
    for q in (q_train, q_limits):
        std = np.asarray(std_of(q), dtype=float) * 1000.0
        stats += [float(np.sqrt(np.mean(std**2))), float(np.percentile(std, PERCENTILE))]
    return Prediction(*stats, len(q_train), configurations, seed)


# --- text -------------------------------------------------------------------------------


def _shown(value: float, unit: str, angle_unit: str, length_unit: str) -> tuple[float, str]:
    """``value`` (rad or m, per ``unit``) in the user's unit, and that unit."""
    if unit == "rad":
        return (math.degrees(value), "deg") if angle_unit == "deg" else (value, "rad")
    return (value * 1000.0, "mm") if length_unit == "mm" else (value, "m")


def _text(value: float, unit: str, angle_unit: str, length_unit: str) -> str:
    shown, name = _shown(value, unit, angle_unit, length_unit)
    return f"{shown:.2f}" if name in ("deg", "mm") else f"{shown:.4f}"


def format_ranges(
    entries: list[dict], *, angle_unit: str = "rad", length_unit: str = "m"
) -> list[str]:
    """The report's ``joint_ranges`` as table lines, in the user's units."""
    ranges = ranges_from_report(entries, "the report")
    lines = [
        "train range of each joint against its URDF limits:",
        f"{'joint':<28} {'unit':<4} {'train min':>10} {'train max':>10} {'lower':>10} "
        f"{'upper':>10} {'covered':>8}",
    ]
    for r in ranges or ():
        unit = _shown(0.0, r.unit, angle_unit, length_unit)[1]
        cells = [_text(v, r.unit, angle_unit, length_unit) for v in (r.train_min, r.train_max)]
        if r.lower is None or r.upper is None:  # the turn the prediction samples
            turn = "±" + _text(math.pi, r.unit, angle_unit, length_unit)
            limits = f"{'continuous' if r.type == 'continuous' else 'none':>10} {turn:>10}"
        else:
            limits = " ".join(
                f"{_text(v, r.unit, angle_unit, length_unit):>10}" for v in (r.lower, r.upper)
            )
        lines.append(
            f"{r.name:<28} {unit:<4} {cells[0]:>10} {cells[1]:>10} {limits} "
            f"{r.coverage * 100:>7.0f}%"
        )
    return lines


def format_prediction(entry: dict) -> list[str]:
    """The report's ``prediction`` in one or two plain lines."""
    high = f"p{PERCENTILE}"
    train, limits = entry["train_postures_mm"], entry["joint_limits_mm"]
    lines = [
        f"predicted position error std (from the fit's covariance): RMS {train['rms']:#.3g} mm "
        f"({PERCENTILE}th percentile {train[high]:#.3g}) at the {train['postures']} train "
        f"postures; RMS {limits['rms']:#.3g} mm ({PERCENTILE}th percentile "
        f"{limits[high]:#.3g}) over {limits['configurations']} random configurations within "
        "the joint limits"
    ]
    if entry["extrapolates"]:
        ratio = "many times" if entry["ratio"] is None else f"{entry['ratio']:.1f} times"
        lines.append(
            f"  over the joint limits the error is predicted {ratio} that at the train "
            f"postures (more than {entry['factor']:g}): the fit extrapolates beyond the train "
            "postures (postures spread over more of the joint ranges, and of their "
            "combinations, would narrow it)"
        )
    return lines


def format_excess(
    excess: list[Excess], outside: int, checked: int, *, angle_unit: str, length_unit: str
) -> str:
    """One warning line: ``outside`` of the ``checked`` rows lie outside the train ranges,
    and per joint how many and by how much at most (in the user's units)."""
    parts = []
    for e in excess:
        unit = _shown(0.0, e.joint.unit, angle_unit, length_unit)[1]
        by = _text(e.largest, e.joint.unit, angle_unit, length_unit)
        parts.append(f"{e.joint.name} {e.rows} row(s), by up to {by} {unit}")
    return (
        f"{outside} of the {checked} checked rows lie outside the fit's train ranges, where "
        f"the calibrated URDF extrapolates: {'; '.join(parts)}"
    )
