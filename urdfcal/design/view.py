"""Where an observer (a camera link) sees its target (``plan --observer --fov-deg H,V
--range-m MIN,MAX``): the target inside the observer frame's field of view about its +z
axis, within a distance range, and facing the observer."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from urdfcal.errors import UrdfcalError
from urdfcal.robot.chain import Chain
from urdfcal.robot.path import PathChain


@dataclass(frozen=True)
class FieldOfView:
    """``fov_deg`` (H, V): the full horizontal (about the observer's y, in x) and vertical
    (in y) field of view about the observer frame's +z, deg; ``range_m`` (min, max): the
    target origin's distance from the observer origin, m; ``facing_deg``: the largest angle
    between the target frame's +z and the direction from the target to the observer."""

    fov_deg: tuple[float, float]
    range_m: tuple[float, float]
    facing_deg: float = 60.0

    def __post_init__(self) -> None:
        h, v = self.fov_deg
        if not (0.0 < h < 180.0 and 0.0 < v < 180.0):
            raise UrdfcalError(f"--fov-deg {h:g},{v:g}: give angles between 0 and 180 deg")
        near, far = self.range_m
        if not 0.0 <= near < far:
            raise UrdfcalError(f"--range-m {near:g},{far:g}: give 0 <= MIN < MAX (m)")
        if not 0.0 < self.facing_deg <= 180.0:
            raise UrdfcalError(f"--facing-deg {self.facing_deg:g}: give 0 < angle <= 180")

    def sees(self, observer_T_tip: np.ndarray) -> np.ndarray:
        """(N,) bool: whether each target pose (N, 4, 4), m, in the observer frame is in view."""
        p = observer_T_tip[:, :3, 3]
        h, v = np.radians(self.fov_deg) / 2.0
        ahead = p[:, 2] > 0.0
        across = np.abs(p[:, 0]) <= np.tan(h) * p[:, 2]
        upright = np.abs(p[:, 1]) <= np.tan(v) * p[:, 2]
        distance = np.linalg.norm(p, axis=1)
        inside = (distance >= self.range_m[0]) & (distance <= self.range_m[1])
        normal = observer_T_tip[:, :3, 2]  # the target's +z against the direction to us (-p)
        facing = -np.einsum("ni,ni->n", normal, p) >= distance * np.cos(np.radians(self.facing_deg))
        return ahead & across & upright & inside & facing


def in_view(
    fk: Callable[[np.ndarray], np.ndarray],
    view: FieldOfView,
    free: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Callable[[np.ndarray], np.ndarray]:
    """A filter of configurations q (N, n) -> (N,) bool: the target in ``view`` at
    ``fk(q)`` (observer_T_tip (N, 4, 4)), and ``free`` too when given (collisions)."""

    def accepted(q: np.ndarray) -> np.ndarray:
        seen = view.sees(fk(q))
        if free is not None and seen.any():
            seen[seen] = free(q[seen])
        return seen

    return accepted


def observer_view(
    chain: Chain,
    fov_deg: tuple[float, float] | None,
    range_m: tuple[float, float] | None,
    facing_deg: float = 60.0,
) -> FieldOfView | None:
    """The field of view of ``plan --fov-deg --range-m`` (both or neither), for an
    observer chain only; None when not asked."""
    if fov_deg is None and range_m is None:
        return None
    if not isinstance(chain, PathChain):
        raise UrdfcalError("--fov-deg and --range-m are for --observer (a camera link)")
    if fov_deg is None or range_m is None:
        raise UrdfcalError("--fov-deg and --range-m go together: give both")
    return FieldOfView(tuple(fov_deg), tuple(range_m), facing_deg)
