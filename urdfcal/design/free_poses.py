"""Random and protocol joint configurations that a collision check accepts (``free``: a
function of configurations (N, n), rad or m, giving (N,) bool, e.g.
:meth:`urdfcal.design.collision.CollisionModel.free`): random ones are drawn until enough
are free; in the protocol, a colliding pose has its later (random) joints drawn again, up
to RESAMPLE times, and is skipped if it still collides.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.robot.chain import Chain
from urdfcal.simulate.truth import joint_ranges, random_configs

__all__ = ["Free", "free_configs", "free_protocol"]

#: Redraws of a protocol pose's later joints while it collides; draws of random
#: configurations at most, per free one needed.
RESAMPLE = 50
MAX_DRAWS = 100

#: Which configurations (N, n) are collision-free, (N,) bool.
Free = Callable[[np.ndarray], np.ndarray]


def free_configs(
    chain: Chain, count: int, rng: np.random.Generator, margin: float, free: Free | None
) -> tuple[np.ndarray, int]:
    """``count`` configurations (count, n) drawn uniformly inside the limits that ``free``
    accepts (all, without it), and how many were drawn. Raises IdentificationError when
    fewer than one in MAX_DRAWS is free (judged after 1000 draws at least)."""
    if free is None:
        return random_configs(chain, count, rng, margin), count
    kept: list[np.ndarray] = []
    have = drawn = 0
    while have < count:
        if drawn >= MAX_DRAWS * count or (drawn >= 1000 and have * MAX_DRAWS < drawn):
            raise IdentificationError(
                f"only {have} of {drawn} random configurations within the joint limits are "
                "free of collisions: check the floor, keep-out boxes and clearance (plan "
                "--check shows what collides)"
            )
        rate = max(have / drawn, 0.02) if drawn else 1.0
        batch = random_configs(chain, int(math.ceil(1.1 * (count - have) / rate)), rng, margin)
        drawn += len(batch)
        batch = batch[free(batch)]
        kept.append(batch)
        have += len(batch)
    return np.concatenate(kept)[:count], drawn


def free_protocol(
    chain: Chain, per_joint: int, rng: np.random.Generator, margin: float, free: Free
) -> tuple[np.ndarray, str]:
    """The paper's protocol (:func:`urdfcal.simulate.truth.protocol_configs`) with only free
    poses: a free home configuration; a colliding pose has its later joints drawn again
    (up to RESAMPLE times) and is skipped if it still collides. Returns the poses and a
    sentence saying what was changed. Raises IdentificationError when a joint keeps fewer
    than 2 poses."""
    lo, hi = joint_ranges(chain, margin)
    home = free_configs(chain, 1, rng, margin, free)[0][0]
    rows, resampled, skipped = [], 0, {}
    for i, joint in enumerate(chain.joints):
        block = rng.uniform(lo, hi, size=(per_joint, chain.n))
        block[:, :i] = home[:i]
        block[:, i] = rng.permutation(np.linspace(lo[i], hi[i], per_joint))
        ok = free(block)
        first = ok.copy()
        for _ in range(RESAMPLE if i < chain.n - 1 else 0):
            bad = np.flatnonzero(~ok)
            if not bad.size:
                break
            block[bad, i + 1 :] = rng.uniform(lo[i + 1 :], hi[i + 1 :], (bad.size, chain.n - i - 1))
            ok[bad] = free(block[bad])
        resampled += int(np.sum(ok & ~first))
        if not ok.all():
            skipped[joint.name] = int(np.sum(~ok))
        if ok.sum() < 2:
            raise IdentificationError(
                f"only {int(ok.sum())} of the {per_joint} protocol poses of joint "
                f"'{joint.name}' are free of collisions (earlier joints at the home "
                "configuration): try another --seed, or check the floor, keep-out boxes and "
                "clearance"
            )
        rows.append(block[ok])
    note = f"collision-free: {resampled} pose(s) had their later joints drawn again"
    if skipped:
        listed = ", ".join(f"{name} {count}" for name, count in skipped.items())
        note += f"; colliding values skipped ({listed})"
    return np.concatenate(rows), note
