"""Random and protocol joint configurations that a collision check accepts (``free``: a
function of configurations (N, n), rad or m, giving (N,) bool, e.g.
:meth:`urdfcal.design.collision.CollisionModel.free`): random ones are drawn until enough
are free; in the protocol, a colliding pose has its later (random) joints drawn again, up
to RESAMPLE times, and is skipped if it still collides. A :class:`Sampler` (itself a
``free``) also says how the candidates are drawn and what being kept means (``plan
--observer``: aimed at the target, kept in view, :mod:`urdfcal.design.aim`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.robot.chain import Chain
from urdfcal.simulate.truth import joint_ranges, random_configs

__all__ = ["Free", "Sampler", "free_configs", "free_protocol"]

#: Redraws of a protocol pose's later joints while it collides; draws of random
#: configurations at most, per free one needed.
RESAMPLE = 50
MAX_DRAWS = 100

#: Which configurations (N, n) are collision-free, (N,) bool.
Free = Callable[[np.ndarray], np.ndarray]
#: Candidates (count, n) drawn for a chain: (chain, count, rng, margin) -> configurations.
Draw = Callable[[Chain, int, np.random.Generator, float], np.ndarray]


@dataclass(frozen=True)
class Sampler:
    """A ``free`` that also says how candidates are drawn (``draw``; uniform inside the
    limits by default) and, for messages, what they are (``drawn``), what being accepted
    means (``kept``; ``label``, ``ones`` and ``short`` in a plan's note) and what to check
    when few are (``advice``)."""

    accept: Free
    draw: Draw = random_configs
    drawn: str = "random configurations within the joint limits"
    kept: str = "free of collisions"
    label: str = "collision-free"
    ones: str = "free ones"
    short: str = "random configurations"
    advice: str = "check the floor, keep-out boxes and clearance (plan --check shows what collides)"

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """(N,) bool: which configurations q (N, n) are accepted."""
        return self.accept(q)

    def note(self, candidates: int, drawn: int) -> str:
        """A plan's note on its candidates: how many of how many drawn were accepted."""
        return (
            f"{self.label}: the {candidates} candidates are the {self.ones} of {drawn} "
            f"{self.short} ({100.0 * candidates / drawn:.0f} %)"
        )


def sampler(free: Free) -> Sampler:
    """``free`` as a :class:`Sampler` (a plain collision check: uniform candidates)."""
    return free if isinstance(free, Sampler) else Sampler(free)


def free_configs(
    chain: Chain, count: int, rng: np.random.Generator, margin: float, free: Free | None
) -> tuple[np.ndarray, int]:
    """``count`` configurations (count, n) drawn uniformly inside the limits that ``free``
    accepts (all, without it), and how many were drawn. Raises IdentificationError when
    fewer than one in MAX_DRAWS is free (judged after 1000 draws at least)."""
    if free is None:
        return random_configs(chain, count, rng, margin), count
    s = sampler(free)
    kept: list[np.ndarray] = []
    have = drawn = 0
    while have < count:
        if drawn >= MAX_DRAWS * count or (drawn >= 1000 and have * MAX_DRAWS < drawn):
            raise IdentificationError(f"only {have} of {drawn} {s.drawn} are {s.kept}: {s.advice}")
        rate = max(have / drawn, 0.02) if drawn else 1.0
        batch = s.draw(chain, int(math.ceil(1.1 * (count - have) / rate)), rng, margin)
        drawn += len(batch)
        batch = batch[s(batch)]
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
                f"'{joint.name}' are {sampler(free).kept} (earlier joints at the home "
                f"configuration): try another --seed, or {sampler(free).advice}"
            )
        rows.append(block[ok])
    note = f"{sampler(free).label}: {resampled} pose(s) had their later joints drawn again"
    if skipped:
        listed = ", ".join(f"{name} {count}" for name, count in skipped.items())
        note += f"; colliding values skipped ({listed})"
    return np.concatenate(rows), note
