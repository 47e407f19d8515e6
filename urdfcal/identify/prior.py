"""A Gaussian prior toward the starting (nominal) model, for fits from few postures.

Each link parameter of a fit (:mod:`urdfcal.identify.parameters`) gets a zero-mean normal
prior on its departure from the start, with one std per kind: ``length_m`` for the
translations (``x, y, z``; m), ``angle_rad`` for the axis tilts (``rot_x, rot_y``; rad) and
``zero_rad`` / ``length_m`` for the encoder zero offsets (``rot_z`` of a revolute joint's
block, rad; a prismatic joint's ``z`` counts as a length). The base and the targets carry
no prior. A std of None (or inf) leaves that kind free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from urdfcal.identify.parameters import Block
from urdfcal.model.cpc import CpcModel

__all__ = ["Prior", "prior_kinds"]

#: The kinds of link parameter a prior distinguishes.
KINDS = ("length", "angle", "zero")


@dataclass(frozen=True)
class Prior:
    """Prior stds per kind of parameter (m, rad); None: no prior on that kind."""

    length_m: float | None = None
    angle_rad: float | None = None
    zero_rad: float | None = None

    def stds(self) -> dict[str, float]:
        out = {"length": self.length_m, "angle": self.angle_rad, "zero": self.zero_rad}
        return {k: math.inf if v is None else float(v) for k, v in out.items()}

    def precisions(self, blocks: tuple[Block, ...], model: CpcModel) -> np.ndarray:
        """(n_ξ,) the prior precision 1/std² of every ξ component of ``blocks`` (0: free)."""
        stds = self.stds()
        kinds = prior_kinds(blocks, model)
        out = np.zeros(len(kinds))
        for k, kind in enumerate(kinds):
            if kind is not None and math.isfinite(stds[kind]):
                out[k] = 1.0 / stds[kind] ** 2
        return out

    @property
    def active(self) -> bool:
        return any(math.isfinite(v) for v in self.stds().values())


def prior_kinds(blocks: tuple[Block, ...], model: CpcModel) -> list[str | None]:
    """The kind of every ξ component of ``blocks`` ("length", "angle", "zero"; None for
    the base)."""
    kinds: list[str | None] = []
    for block in blocks:
        for d in block.directions:
            if block.link < 0:
                kinds.append(None)
            elif d == 2 and not model.prismatic[block.link]:
                kinds.append("zero")
            elif d < 3:
                kinds.append("angle")
            else:
                kinds.append("length")
    return kinds
