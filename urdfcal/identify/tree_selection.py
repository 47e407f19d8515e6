"""``--model auto`` for a tree of tips: the single chain's evidence-optimal prior
(:func:`urdfcal.identify.selection.evidence_of`) on the stacked problem of every tip.

On the problem linearised at the registered nominal tree (:mod:`urdfcal.identify
.tree_layout`), the noise stds (one per group, the instrument's, as for the fit) and one
prior std per kind of link parameter (lengths, angles, zero offsets; the bases have none)
maximise the evidence of all tips' rows. When the best prior shrinks the link parameters
by less than :data:`~urdfcal.identify.selection.NEGLIGIBLE_SHRINKAGE` on average, the
complete set is fitted without prior; so is it with plentiful data (over
:data:`~urdfcal.identify.choice.SELECTION_ROWS` rows, or a problem over
:data:`~urdfcal.identify.least_squares.LARGE_PROBLEM` residuals × parameters), as for a
single chain.
"""

from __future__ import annotations

import numpy as np

from urdfcal.identify.choice import SELECTION_ROWS, evidence_entry
from urdfcal.identify.least_squares import LARGE_PROBLEM
from urdfcal.identify.observations import Observations
from urdfcal.identify.prior import Prior, prior_kinds
from urdfcal.identify.selection import evidence_of
from urdfcal.identify.tree_layout import TreeLayout

#: The models a tree fit takes (``--model``): auto (the evidence) or the complete set.
TREE_MODELS = ("auto", "full")
#: The noise std (m, rad) the evidence's Jacobian is whitened with, as evidence_prior's.
SIGMA0 = 1e-3


def tree_kinds(layout: TreeLayout) -> list[str | None]:
    """The prior kind of every tree parameter ("length", "angle", "zero"; None for the
    bases and the tip points), each chain's blocks as :func:`prior_kinds` names them."""
    kinds: list[str | None] = [None] * layout.size
    for chain, cols in zip(layout.layouts, layout.columns, strict=True):
        for col, kind in zip(cols[: chain.n_xi], prior_kinds(chain.blocks, chain.model)):
            kinds[col] = kind
    return kinds


def choose_tree_prior(
    layout: TreeLayout,
    observations: list[Observations],
    model: str,
    prior: Prior | None,
    by_hand: tuple[tuple[str, ...], tuple[str, ...]] = ((), ()),
) -> tuple[Prior | None, dict]:
    """The prior of a tree fit and the report's ``selection`` entry: ``prior`` when one is
    given, none for ``model="full"`` or names freed / fixed ``by_hand`` (--free, --fix),
    else the evidence's (see the module docstring)."""
    entry: dict = {"model": model, "decision": "the complete minimal set"}
    free, fix = by_hand
    if free or fix:
        entry.update(free=list(free), fix=list(fix))
        entry["decision"] += f", with {len(free)} parameter(s) freed and {len(fix)} fixed by hand"
    if prior is not None and prior.active:
        entry["decision"] = "prior set by hand"
    elif model == "auto" and not (free or fix):
        rows = sum(len(obs.q) for obs in observations)
        residuals = sum(obs.n_residuals for obs in observations)
        if rows > SELECTION_ROWS or residuals * layout.size > LARGE_PROBLEM:
            entry["decision"] = f"plentiful data ({rows} train rows): the complete set, no prior"
            return None, entry
        sigma = np.full(len(observations[0].groups()), SIGMA0)
        z, J = layout.evaluate(observations, np.zeros(layout.size), sigma)
        chosen = evidence_of(z, J, layout.groups(observations), tree_kinds(layout))
        entry.update(evidence_entry(chosen))
        prior = chosen.prior
    if prior is not None and prior.active:
        entry["prior"] = {
            "length_mm": None if prior.length_m is None else 1000.0 * prior.length_m,
            "angle_deg": None if prior.angle_rad is None else float(np.degrees(prior.angle_rad)),
        }
    return prior, entry
