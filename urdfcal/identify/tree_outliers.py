"""Outliers in a fit of several tips, as one chain handles them
(:mod:`urdfcal.identify.outliers`, :func:`urdfcal.identify.calibrate.run_stages`):

* ``--drop-outliers``: from a robust start (each tip's rows that agree with a consensus
  registration of its nominal chain, :func:`~urdfcal.identify.consensus.consensus_rows`),
  fit, flag every tip's train rows over the threshold under that fit
  (:func:`~urdfcal.identify.tree_judge.tip_calibration`) and refit the others, until the
  flagged rows repeat (at most DROP_ROUNDS fits);
* a robust ``--loss`` with ``--model auto``: the model (the evidence's prior, or none) is
  chosen on the consensus rows, since the evidence assumes no gross outliers, then fitted
  to every row under the loss.

Frames and units as in :mod:`urdfcal.identify.tree_fit`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.consensus import consensus_rows
from urdfcal.identify.outliers import DROP_ROUNDS
from urdfcal.identify.tree_fit import TreeFit
from urdfcal.identify.tree_judge import tip_calibration
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.tree import Tree


def consensus_masks(tree: Tree, train: list) -> list[np.ndarray]:
    """(N_k,) bool per tip: its rows that agree with a consensus registration of its
    nominal chain."""
    return [
        consensus_rows(CpcModel.from_chain(chain), rows)
        for chain, rows in zip(tree.chains, train, strict=True)
    ]


def _select(train: list, keep: list[np.ndarray]) -> list:
    return [rows.select(mask) for rows, mask in zip(train, keep, strict=True)]


def without_outliers(
    tree: Tree,
    train: list,
    fit_rows: Callable[[list], TreeFit],
    threshold: float,
    world_T_base: np.ndarray | None = None,
    estimate: bool = False,
) -> tuple[TreeFit, list, list[tuple[dict, ...]]]:
    """``--drop-outliers`` on every tip's ``train`` rows (see the module docstring):
    ``fit_rows`` fits a list of tip rows. Returns the fit, each tip's kept rows and its
    dropped rows (``row`` in its train rows, file ``line``, ``normalised_residual``)."""
    keep = consensus_masks(tree, train)
    seen: list[bytes] = []
    for _ in range(DROP_ROUNDS):
        fit = fit_rows(_select(train, keep))
        seen.append(b"".join(mask.tobytes() for mask in keep))
        flagged = _flagged(tree, fit, train, threshold, world_T_base, estimate)
        unflagged = [~mask for mask, _ in flagged]
        key = b"".join(mask.tobytes() for mask in unflagged)
        if key in seen:
            if key != seen[-1]:
                fit = fit_rows(_select(train, unflagged))
            keep = unflagged
            break
        keep = unflagged
    dropped = [
        tuple(o for o in outliers if not mask[o["row"]])
        for mask, (_, outliers) in zip(keep, flagged, strict=True)
    ]
    return fit, _select(train, keep), dropped


def _flagged(
    tree: Tree, fit: TreeFit, train: list, threshold: float, world_T_base, estimate: bool
) -> list[tuple[np.ndarray, tuple[dict, ...]]]:
    """Per tip: its train rows over ``threshold`` under ``fit`` ((N_k,) bool, and their
    entries); an IdentificationError when fewer than 2 of a tip's rows would be left."""
    out = []
    for k, rows in enumerate(train):
        judged = tip_calibration(tree, fit, k, rows, world_T_base, threshold, (), estimate)
        outliers = judged.refinement.outliers
        mask = np.zeros(len(rows.q), bool)
        mask[[o["row"] for o in outliers]] = True
        if mask.sum() > len(mask) - 2:
            raise IdentificationError(
                f"--drop-outliers would leave fewer than 2 train rows of tip '{tree.tips[k]}'"
            )
        out.append((mask, outliers))
    return out


def robust_choice(tree: Tree, train: list, fit_rows: Callable[..., TreeFit], loss: str) -> TreeFit:
    """A robust ``loss`` with ``--model auto`` (see the module docstring): ``fit_rows(rows,
    prior=, model=)`` fits tip rows with the prior and model given (the defaults: the
    settings')."""
    keep = consensus_masks(tree, train)
    if all(mask.all() for mask in keep):
        return fit_rows(train)
    chosen = fit_rows(_select(train, keep))
    fit = fit_rows(train, prior=chosen.prior, model="auto" if chosen.prior else "full")
    kept, rows = sum(int(m.sum()) for m in keep), sum(len(m) for m in keep)
    selection = {
        **chosen.selection,
        "robust_choice": (
            f"--loss {loss}: the model was chosen on the {kept} of {rows} train rows that "
            "agree with a consensus registration of each tip's nominal chain, then fitted "
            "to every row"
        ),
    }
    return replace(fit, selection=selection)
