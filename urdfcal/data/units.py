"""Units of the measurements CSV (rad or deg, m or mm) and the checks of read values: the
joints' limits (:class:`JointSpec`, what the readers need of a joint) and implausibly large
magnitudes (values in rad or m)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from urdfcal.errors import MeasurementError

__all__ = ["JointSpec"]


class JointSpec(Protocol):
    """What the reader needs of an actuated joint of the chain (read-only)."""

    @property
    def name(self) -> str: ...

    @property
    def type(self) -> str:  # "revolute" (includes continuous) or "prismatic"
        ...

    @property
    def lower(self) -> float | None:  # rad or m; None for continuous or no limit
        ...

    @property
    def upper(self) -> float | None: ...


REVOLUTE = ("revolute", "continuous")


_ANGLE_UNITS = ("rad", "deg")


_LENGTH_UNITS = ("m", "mm")


#: Readings beyond these (rad, m) are typos or overflows, whatever the joint limits.
MAX_READING_ANGLE = 1e6


MAX_READING_LENGTH = 1e4


def check_units(angle_unit: str, length_unit: str) -> None:
    if angle_unit not in _ANGLE_UNITS:
        raise MeasurementError(
            f"angle unit {angle_unit!r} is not one of: {', '.join(_ANGLE_UNITS)}"
        )
    if length_unit not in _LENGTH_UNITS:
        raise MeasurementError(
            f"length unit {length_unit!r} is not one of: {', '.join(_LENGTH_UNITS)}"
        )


def to_si(values: np.ndarray, unit: str) -> np.ndarray:
    """Values in ``unit`` ("rad", "deg", "m", "mm") converted to rad or m."""
    if unit == "deg":
        return np.radians(values)
    if unit == "mm":
        return values / 1000.0
    return values


def from_si(values: np.ndarray, unit: str) -> np.ndarray:
    """rad or m converted to ``unit``, choosing among neighbouring floats one that reads back
    exactly through :func:`to_si` when there is one."""
    if unit in ("rad", "m"):
        return values
    best = np.degrees(values) if unit == "deg" else values * 1000.0
    exact = to_si(best, unit) == values
    for step in (np.inf, -np.inf):
        candidate = np.nextafter(best, step)
        hit = ~exact & (to_si(candidate, unit) == values)
        best = np.where(hit, candidate, best)
        exact |= hit
    return best


def check_array(name: str, what: str, values: np.ndarray, limit: float) -> None:
    """A MeasurementError unless every value is finite and within ``limit``."""
    if not np.all(np.isfinite(values)):
        raise MeasurementError(f"{name}: {what} holds a NaN or infinite value")
    if values.size and np.abs(values).max() > limit:
        raise MeasurementError(f"{name}: {what} holds a value over {limit:g} (not SI units?)")


def check_magnitude(
    path: str, column: str, values: np.ndarray, lines: list[int], bound: float, unit: str
) -> None:
    """Error if a value (rad or m; NaN for an empty cell) exceeds ``bound`` in magnitude."""
    far = np.abs(values) > bound
    if far.any():
        k = int(np.argmax(far))
        raise MeasurementError(
            f"{path}: line {lines[k]}, column {column!r}: {values[k]:.6g} {unit} is implausibly "
            f"large (more than {bound:g} {unit}); check the value and its unit"
        )


def check_limits(
    path: str,
    joint: JointSpec,
    values: np.ndarray,
    lines: list[int],
    unit: str,
    revolute: bool,
    warnings: list[str],
) -> None:
    """Error if ``values`` (rad or m; NaN for an empty cell) leave the joint limits by far,
    warn if slightly."""
    lower = -np.inf if joint.lower is None else joint.lower
    upper = np.inf if joint.upper is None else joint.upper
    if np.isinf(lower) and np.isinf(upper):
        return
    span = upper - lower if np.isfinite(upper - lower) else 0.0
    margin = max(0.1 * span, 0.05 if revolute else 0.005)
    excess = np.maximum(lower - values, values - upper)
    shown = from_si(np.array([lower, upper]), unit)
    limits = f"[{shown[0]:.6g}, {shown[1]:.6g}] {unit}"
    far = excess > margin
    if far.any():
        k = int(np.argmax(far))
        largest = np.nanmax(np.abs(values))
        bound = max(abs(b) for b in (lower, upper) if np.isfinite(b))
        hint = ""
        if revolute and unit == "rad" and 2 * np.pi < largest <= 400:
            hint = "; looks like degrees: pass --angle-unit deg"
        elif not revolute and unit == "m" and largest > 20 * bound:
            hint = "; looks like millimetres: pass --length-unit mm"
        value = from_si(values[k : k + 1], unit)[0]
        if lower == upper:
            raise MeasurementError(
                f"{path}: line {lines[k]}: joint {joint.name!r} has no range (its <limit> has "
                f"lower = upper = {shown[0]:.6g} {unit}) and cannot be calibrated, but reads "
                f"{value:.6g} {unit}: fix the joint's limits"
            )
        raise MeasurementError(
            f"{path}: line {lines[k]}, joint {joint.name!r}: {value:.6g} {unit} is outside "
            f"the joint limits {limits} ({np.count_nonzero(far)} row(s) outside){hint}"
        )
    outside = excess > 0
    if outside.any():
        by = from_si(np.array([np.nanmax(excess)]), unit)[0]
        warnings.append(
            f"{path}: joint {joint.name!r} is slightly outside its limits {limits} on "
            f"{np.count_nonzero(outside)} row(s) (by up to {by:.3g} {unit}, first at line "
            f"{lines[int(np.argmax(outside))]}); accepted"
        )
