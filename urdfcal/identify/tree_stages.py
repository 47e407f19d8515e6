"""The stages of a fit of several tips, as :mod:`urdfcal.identify.calibrate` runs them for
one chain: fit every tip's train rows at once (:mod:`urdfcal.identify.tree_fit`), judge
each tip (:mod:`urdfcal.identify.tree_judge`), hold the joints no tip's rows see at their
median and refit (``allow_unidentifiable``), refuse a poor fit unless accepted.

Frames and units as in :mod:`urdfcal.identify.tree_fit`: rad or m for joints, m for poses;
world is the measurement frame.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from urdfcal.errors import IdentificationError, PoorFitError
from urdfcal.identify.excitation import UnseenJoint, unseen_message
from urdfcal.identify.prior import Prior
from urdfcal.identify.tree_fit import TreeFit, fit_tree
from urdfcal.identify.tree_judge import TreeVerdict, judge_tree
from urdfcal.robot.tree import Tree


@dataclass(frozen=True)
class TreeSettings:
    """The options of a tree fit (the flags of ``urdfcal fit`` with several ``--tip``):
    ``world_T_base`` (4, 4) m, known; ``sigma_mm`` / ``sigma_deg`` the instrument's stds
    (None: estimated); ``prior``, ``model``, ``free`` / ``fix`` as :func:`~urdfcal.identify.
    tree_fit.fit_tree` takes them; ``accept_poor_fit``, ``allow_unidentifiable`` and
    ``outlier_threshold`` (noise stds) as for one chain."""

    world_T_base: np.ndarray | None = None
    sigma_mm: float | None = None
    sigma_deg: float | None = None
    prior: Prior | None = None
    model: str = "auto"
    free: tuple[str, ...] = ()
    fix: tuple[str, ...] = ()
    accept_poor_fit: bool = False
    allow_unidentifiable: bool = False
    outlier_threshold: float = 3.0

    def fit(self, tree: Tree, train: list) -> TreeFit:
        """The least squares of :func:`~urdfcal.identify.tree_fit.fit_tree` on ``train``."""
        return fit_tree(
            tree,
            train,
            world_T_base=self.world_T_base,
            sigma_mm=self.sigma_mm,
            sigma_deg=self.sigma_deg,
            prior=self.prior,
            model=self.model,
            free=tuple(self.free),
            fix=tuple(self.fix),
            allow_unidentifiable=self.allow_unidentifiable,
        )


def run_tree_stages(tree: Tree, train: list, settings: TreeSettings) -> tuple[TreeFit, TreeVerdict]:
    """Fit and judge every tip's ``train`` rows (chain k's Measurements, q in its joint
    order): a mix-up or a poor fit is a PoorFitError unless ``accept_poor_fit``; a joint no
    tip's rows see an IdentificationError, or with ``allow_unidentifiable`` held at its
    median in a refit (its parameters stay nominal; ``fit.selection["unseen_joints"]``)."""
    fit = settings.fit(tree, train)
    verdict = judge_tree(tree, fit, train, settings.world_T_base, settings.outlier_threshold)
    if verdict.mixed_up and not settings.accept_poor_fit:  # a mix-up explains the residuals
        raise PoorFitError(verdict.message())
    if verdict.unseen and not settings.allow_unidentifiable:
        raise IdentificationError(unseen_message(list(verdict.unseen)))
    if verdict.unseen:
        fit, verdict = _hold_unseen(tree, train, verdict.unseen, settings)
    if verdict.poor and not settings.accept_poor_fit:
        raise PoorFitError(verdict.message())
    return fit, verdict.accepted()


def _hold_unseen(
    tree: Tree, train: list, unseen: tuple[UnseenJoint, ...], settings: TreeSettings
) -> tuple[TreeFit, TreeVerdict]:
    """The refit with the ``unseen`` joints held at their median over every tip's rows
    (like a constant joint, their parameters stay nominal), judged on ``train``."""
    median = {}
    for u in unseen:
        values = [
            d.q[:, c.names.index(u.name)] for c, d in zip(tree.chains, train) if u.name in c.names
        ]
        median[u.name] = float(np.median(np.concatenate(values)))
    held = []
    for chain, rows in zip(tree.chains, train, strict=True):
        q = rows.q.copy()
        for name, value in median.items():
            if name in chain.names:
                q[:, chain.names.index(name)] = value
        held.append(replace(rows, q=q))
    fit = settings.fit(tree, held)
    fit.selection["unseen_joints"] = [u.held() for u in unseen]
    verdict = judge_tree(tree, fit, train, settings.world_T_base, settings.outlier_threshold)
    return fit, replace(verdict, unseen=unseen)
