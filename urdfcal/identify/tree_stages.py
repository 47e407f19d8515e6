"""The stages of a fit of several tips, as :mod:`urdfcal.identify.calibrate` runs them for
one chain: fit every tip's train rows at once (:mod:`urdfcal.identify.tree_fit`; with
``drop_outliers`` or a robust loss, :mod:`urdfcal.identify.tree_outliers`), judge each tip
(:mod:`urdfcal.identify.tree_judge`), hold the joints no tip's rows see at their median
and refit (``allow_unidentifiable``), refuse a poor fit unless accepted.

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
from urdfcal.identify.tree_outliers import robust_choice, without_outliers
from urdfcal.robot.tree import Tree


@dataclass(frozen=True)
class TreeSettings:
    """The options of a tree fit (the flags of ``urdfcal fit`` with several ``--tip``):
    ``world_T_base`` (4, 4) m, known; ``sigma_mm`` / ``sigma_deg`` the instrument's stds
    (None: estimated; three ``sigma_mm``: x, y, z of an observer's frame); ``prior``,
    ``model``, ``free`` / ``fix`` and ``loss`` as
    :func:`~urdfcal.identify.tree_fit.fit_tree` takes them; ``accept_poor_fit``,
    ``allow_unidentifiable``, ``outlier_threshold`` (noise stds), ``drop_outliers`` and
    ``estimate`` (``--measured-frame estimate``) as for one chain."""

    world_T_base: np.ndarray | None = None
    sigma_mm: float | tuple[float, float, float] | None = None
    sigma_deg: float | None = None
    prior: Prior | None = None
    model: str = "auto"
    free: tuple[str, ...] = ()
    fix: tuple[str, ...] = ()
    accept_poor_fit: bool = False
    allow_unidentifiable: bool = False
    outlier_threshold: float = 3.0
    loss: str = "linear"
    drop_outliers: bool = False
    estimate: bool = False  # --measured-frame estimate

    def fit(self, tree: Tree, train: list, **given) -> TreeFit:
        """The least squares of :func:`~urdfcal.identify.tree_fit.fit_tree` on ``train``
        (``given``: ``prior`` and ``model`` instead of the settings')."""
        return fit_tree(
            tree,
            train,
            world_T_base=self.world_T_base,
            sigma_mm=self.sigma_mm,
            sigma_deg=self.sigma_deg,
            prior=given.get("prior", self.prior),
            model=given.get("model", self.model),
            free=tuple(self.free),
            fix=tuple(self.fix),
            allow_unidentifiable=self.allow_unidentifiable,
            loss=self.loss,
            estimate=self.estimate,
        )

    @property
    def default_model(self) -> bool:
        """The model is the evidence's to choose (no prior, --free or --fix by hand)."""
        by_hand = self.prior is not None and self.prior.active
        return self.model == "auto" and not (by_hand or self.free or self.fix)


@dataclass(frozen=True)
class TreeStages:
    """What :func:`run_tree_stages` found: the ``fit``, the judge's ``verdict``, each tip's
    ``kept`` rows (those fitted) and ``dropped`` rows (``--drop-outliers``: ``row`` in its
    train rows, ``line``, ``normalised_residual``)."""

    fit: TreeFit
    verdict: TreeVerdict
    kept: list
    dropped: list[tuple[dict, ...]]


def run_tree_stages(tree: Tree, train: list, settings: TreeSettings) -> TreeStages:
    """Fit and judge every tip's ``train`` rows (chain k's Measurements, q in its joint
    order): a mix-up or a poor fit is a PoorFitError unless ``accept_poor_fit``; a joint no
    tip's rows see an IdentificationError, or with ``allow_unidentifiable`` held at its
    median in a refit (its parameters stay nominal; ``fit.selection["unseen_joints"]``)."""
    fit, kept, dropped = _fitted(tree, train, settings)
    judged = (settings.world_T_base, settings.outlier_threshold, dropped, settings.estimate)
    verdict = judge_tree(tree, fit, train, *judged, kept=kept)
    if verdict.mixed_up and not settings.accept_poor_fit:  # a mix-up explains the residuals
        raise PoorFitError(verdict.message())
    if verdict.unseen and not settings.allow_unidentifiable:
        raise IdentificationError(unseen_message(list(verdict.unseen)))
    if verdict.unseen:
        fit = _hold_unseen(tree, kept, verdict.unseen, settings)
        verdict = replace(judge_tree(tree, fit, train, *judged, kept=kept), unseen=verdict.unseen)
    if verdict.poor and not settings.accept_poor_fit:
        raise PoorFitError(verdict.message())
    return TreeStages(fit, verdict.accepted(), kept, dropped)


def _fitted(tree: Tree, train: list, settings: TreeSettings) -> tuple[TreeFit, list, list]:
    """The fit of the ``train`` rows, each tip's rows fitted and dropped."""

    def fit_rows(rows: list, **given) -> TreeFit:
        return settings.fit(tree, rows, **given)

    if settings.drop_outliers:
        threshold = settings.outlier_threshold
        known = (settings.world_T_base, settings.estimate)
        return without_outliers(tree, train, fit_rows, threshold, *known)
    none: list[tuple[dict, ...]] = [() for _ in train]
    if settings.loss != "linear" and settings.default_model:
        return robust_choice(tree, train, fit_rows, settings.loss), train, none
    return fit_rows(train), train, none


def _hold_unseen(
    tree: Tree, kept: list, unseen: tuple[UnseenJoint, ...], settings: TreeSettings
) -> TreeFit:
    """The refit of the ``kept`` rows with the ``unseen`` joints held at their median over
    every tip's rows (like a constant joint, their parameters stay nominal)."""
    median = {}
    for u in unseen:
        values = [
            rows.q[:, chain.names.index(u.name)]
            for chain, rows in zip(tree.chains, kept, strict=True)
            if u.name in chain.names
        ]
        median[u.name] = float(np.median(np.concatenate(values)))
    held = []
    for chain, rows in zip(tree.chains, kept, strict=True):
        q = rows.q.copy()
        for name, value in median.items():
            if name in chain.names:
                q[:, chain.names.index(name)] = value
        held.append(replace(rows, q=q))
    fit = settings.fit(tree, held)
    fit.selection["unseen_joints"] = [u.held() for u in unseen]
    return fit
