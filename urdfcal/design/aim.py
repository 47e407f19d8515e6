"""Candidate configurations that aim an observer at its target (``plan --observer``).

The joints on the observer's path below the common ancestor (a head's pan and tilt: the
chain's reversed joints) turn the observer; the others (the arm, the target's side) are
drawn uniformly inside the limits. Per candidate, a few damped Gauss-Newton steps on the
observer's joints bring the direction to the target origin onto a random direction inside
the field of view about the observer frame's +z (the optical axis), vectorised over the
candidates with a forward-difference Jacobian; joint values stay inside the limits less
the margin. Which candidates are then kept is judged by the exact FK, as before
(:func:`urdfcal.design.view.in_view`). Joint values rad or m, positions m.
"""

from __future__ import annotations

import numpy as np

from urdfcal.design.free_poses import Free, Sampler
from urdfcal.design.view import FieldOfView, in_view
from urdfcal.robot.path import PathChain
from urdfcal.simulate.truth import joint_ranges, random_configs

__all__ = ["aimed_configs", "observer_joints", "observer_sampler"]

#: Gauss-Newton steps per candidate, their damping, and the forward-difference step (rad, m).
AIM_STEPS = 6
DAMPING = 1e-6
DELTA = 1e-6
#: The aimed directions are drawn over this fraction of the image (not on its very edge).
INSET = 0.9


def observer_joints(chain: PathChain) -> np.ndarray:
    """Indices (k,) of the chain's joints on the observer's path below the common ancestor."""
    return np.array([i for i, j in enumerate(chain.joints) if j.name in chain.reversed], dtype=int)


def _directions(view: FieldOfView, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 3) unit directions in the observer frame, uniform over the image (tangent
    plane z = 1) within INSET of the field of view."""
    half = np.tan(np.radians(view.fov_deg) / 2.0) * INSET
    d = np.column_stack([rng.uniform(-half, half, (count, 2)), np.ones(count)])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _bearing(chain: PathChain, q: np.ndarray) -> np.ndarray:
    """(N, 3) unit direction from the observer origin to the target origin."""
    p = chain.fk(q)[:, :3, 3]
    return p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-12)


def aim(
    chain: PathChain, q: np.ndarray, direction: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """``q`` (N, n) with the observer's joints moved so that the target origin lies along
    ``direction`` (N, 3) in the observer frame, as nearly as AIM_STEPS damped Gauss-Newton
    steps inside [lo, hi] get it."""
    head = observer_joints(chain)
    q = q.copy()
    for _ in range(AIM_STEPS):
        u = _bearing(chain, q)
        J = np.empty((len(q), 3, head.size))
        for k, i in enumerate(head):
            moved = q.copy()
            moved[:, i] += DELTA
            J[:, :, k] = (_bearing(chain, moved) - u) / DELTA
        JtJ = np.einsum("nik,nil->nkl", J, J) + DAMPING * np.eye(head.size)
        step = np.linalg.solve(JtJ, np.einsum("nik,ni->nk", J, direction - u)[..., None])
        q[:, head] = np.clip(q[:, head] + step[..., 0], lo[head], hi[head])
    return q


def aimed_configs(
    chain: PathChain, view: FieldOfView, count: int, rng: np.random.Generator, margin: float
) -> np.ndarray:
    """``count`` configurations (count, n): the target's side uniform inside the limits
    less ``margin``, the observer's joints aimed at a random point of ``view`` (uniform as
    well when the observer's path has no actuated joint)."""
    q = random_configs(chain, count, rng, margin)
    if not observer_joints(chain).size:
        return q
    lo, hi = joint_ranges(chain, margin)
    return aim(chain, q, _directions(view, count, rng), lo, hi)


def observer_sampler(chain: PathChain, view: FieldOfView, free: Free | None = None) -> Sampler:
    """The candidates of ``plan --observer``: aimed (:func:`aimed_configs`), kept when the
    target is in ``view`` (and ``free`` accepts them: collisions)."""
    head = [chain.joints[i].name for i in observer_joints(chain)]
    aimed = f"with {', '.join(head)} aimed at {chain.tip}" if head else "(no joint to aim)"
    h, v = view.fov_deg
    kept = (
        f"in view of {chain.base} (field of view {h:g} x {v:g} deg, {view.range_m[0]:g} to "
        f"{view.range_m[1]:g} m, facing it within {view.facing_deg:g} deg)"
    )
    advice = (
        f"widen --fov-deg, --range-m or --facing-deg, or check that {chain.tip} can be held "
        f"in front of {chain.base} within the joint limits"
    )
    if free is not None:
        kept += " and free of collisions"
        advice += (
            "; check the floor, keep-out boxes and clearance (plan --check shows what collides)"
        )
    return Sampler(
        accept=in_view(chain.fk, view, free),
        draw=lambda c, n, rng, margin: aimed_configs(chain, view, n, rng, margin),
        drawn=f"configurations within the joint limits {aimed}",
        kept=kept,
        label="in view",
        ones="accepted ones",
        short=f"configurations {aimed}",
        advice=advice,
    )
