"""The outliers stage (``--drop-outliers``): refits without the rows a fit flags as over the
outlier threshold (normalised residual, in noise stds)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.compliance import Compliance
from urdfcal.identify.consensus import consensus_rows, row_outliers
from urdfcal.identify.result import Calibration
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import Chain

#: --drop-outliers: fits at most, each refitting the rows its predecessor did not flag.
DROP_ROUNDS = 4


def drop_rows(
    train, dropped: tuple[dict, ...], fit: Callable, term: Compliance | None = None
) -> tuple[object, object]:
    """(train without the ``dropped`` rows, the refit on them: ``fit`` with the joints and
    regressors of ``term``, when given)."""
    keep = np.ones(len(train.q), bool)
    keep[[o["row"] for o in dropped]] = False
    if keep.sum() < 2:
        raise IdentificationError("--drop-outliers would leave fewer than 2 train rows")
    kept = train.select(keep)
    if term is None:
        return kept, fit(kept)
    return kept, fit(kept, term.joints, term.regressors(kept.q))


def without_outliers(
    chain: Chain, train, threshold: float, fit_rows: Callable[[object], Calibration]
) -> tuple[Calibration, object]:
    """``--drop-outliers`` on tracker rows: from a robust start (the rows that agree with a
    consensus registration of the nominal URDF, :func:`~urdfcal.identify.consensus.
    consensus_rows`), fit (``fit_rows``: the rows to their Calibration), then flag every
    train row over ``threshold`` under that fit and refit the others, until the flagged
    rows repeat (at most DROP_ROUNDS fits). Returns the Calibration (``dropped`` lists the
    rows left out) and the kept rows."""
    keep = consensus_rows(CpcModel.from_chain(chain), train)
    seen: list[bytes] = []
    for _ in range(DROP_ROUNDS):
        calibration = fit_rows(train.select(keep))
        seen.append(keep.tobytes())
        value = row_outliers(calibration, train)
        flagged = value > threshold
        if flagged.all() or flagged.sum() > len(flagged) - 2:
            raise IdentificationError("--drop-outliers would leave fewer than 2 train rows")
        if (~flagged).tobytes() in seen:
            keep = ~flagged
            if keep.tobytes() != seen[-1]:
                calibration = fit_rows(train.select(keep))
            break
        keep = ~flagged
    dropped = tuple(
        {"row": int(r), "line": int(train.lines[r]), "normalised_residual": float(value[r])}
        for r in np.flatnonzero(~keep)
    )
    return replace(calibration, dropped=dropped), train.select(keep)
