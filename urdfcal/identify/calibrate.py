"""The calibration pipeline behind ``urdfcal fit``: choose the path, run the identifiers,
and check that a written URDF reproduces the identified model.

Paths: ``closed-form`` (Shih, Hung & Lin; full-pose data with per-joint groups),
``refine`` (least squares from the nominal URDF with its base fitted first), and ``auto``
(the closed form when the data allow it, then least squares from it).

Models (how much the least squares frees; :mod:`urdfcal.identify.selection`): ``full``
(the complete minimal set), ``offsets`` (encoder zero offsets, base and tool), ``auto``
(the complete set, with a prior toward the nominal URDF when the evidence asks for one);
and a compliance term when the gravity load of the URDF's links explains the data
(``compliance="auto"``, by BIC) or when asked (``"on"``). The compliance term never
changes the calibrated model (the URDF that ``fit`` writes, the fit without the term): it
and the geometry fitted jointly with it are a separate :class:`Compensation`, for a
controller that applies the term.

The stages (each a short function with a small result object): register the nominal
(:mod:`~urdfcal.identify.register`), choose the model (:mod:`~urdfcal.identify.choice`),
identify (:mod:`~urdfcal.identify.tracker`; contact rows: :mod:`~urdfcal.identify.
contact_fit`; camera rows are tracker rows), compliance (:mod:`~urdfcal.identify.
compensate`), outliers (:mod:`~urdfcal.identify.outliers`), the judge, then export and
verify (:mod:`~urdfcal.identify.verify`, run by :func:`urdfcal.fit` on the URDF bytes).
The options are validated once, before any stage (:class:`~urdfcal.identify.settings.
FitSettings`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from urdfcal.errors import IdentificationError, PoorFitError
from urdfcal.identify.consensus import consensus_rows
from urdfcal.identify.contact_fit import calibrate_contact
from urdfcal.identify.excitation import unseen_message
from urdfcal.identify.judge import Verdict, judge_fit, unseen_joints
from urdfcal.identify.outliers import without_outliers
from urdfcal.identify.prior import Prior
from urdfcal.identify.result import MOVE, Calibration, Compensation, check_rank
from urdfcal.identify.settings import COMPLIANCE, METHODS, MODELS, FitSettings
from urdfcal.identify.tracker import calibrate_tracker
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import Chain

__all__ = [
    "COMPLIANCE",
    "METHODS",
    "MODELS",
    "Calibration",
    "Compensation",
    "FitSettings",
    "calibrate",
    "run_stages",
]


def calibrate(
    chain: Chain, train, settings: FitSettings | None = None, /, **options: Any
) -> Calibration:
    """Identify the chain from the train rows (a :class:`~urdfcal.data.measurements.Measurements`).

    ``options`` are the fields of :class:`~urdfcal.identify.settings.FitSettings` (the flags
    of ``urdfcal fit``), validated here against the rows; or ``settings``, validated once
    by the caller (:meth:`FitSettings.validate`, as :func:`urdfcal.fit` does). ``model``
    ("auto", "full", "offsets"), ``prior`` (set by hand), ``free`` / ``fix`` (parameter
    names added to or taken from the model's set) and ``compliance`` ("auto", "on", "off")
    choose what the least squares fits; ``drop_outliers`` refits once without the rows over
    ``outlier_threshold``. Parameter combinations that the data leave undetermined are an
    IdentificationError unless ``allow_unidentifiable``: then they keep their starting
    (nominal or closed-form) values and the result lists them. ``progress`` receives
    one-line notes on long steps. ``world_T_base`` (4, 4), m: the known pose of the base
    link in the measurement frame (the nominal model uses it instead of a fitted base; the
    model's B stays free, and export writes it into joint 1's origin).
    ``measured_frame="estimate"``: the measured frame is an unknown frame fixed to the tip
    link (pose data only), fitted as the last link Vn, also where the tip link is the last
    joint's child. Contact data (plane / point): see :mod:`~urdfcal.identify.contact_fit`;
    ``probe`` (3,) tip frame, m, fixes the probe point, ``known_length`` (id, id, m) the
    scale. Tracker rows are then judged (:mod:`urdfcal.identify.judge`): a joint whose
    motion the rows cannot see above the noise is an IdentificationError (with
    ``allow_unidentifiable``, it is held at its median and its parameters stay nominal), and
    a fit that cannot be this robot's a PoorFitError unless ``accept_poor_fit``."""
    if settings is None:
        settings = FitSettings(**options)
        settings.validate(train)
    elif options:
        raise TypeError("calibrate takes either validated settings or options, not both")
    return run_stages(chain, train, settings)


def run_stages(chain: Chain, train, settings: FitSettings) -> Calibration:
    """The stages of :func:`calibrate` on the train rows, with ``settings`` already
    validated (:meth:`FitSettings.validate`): the contact branch, or the tracker stages
    (first fitted with every combination allowed, the rank is checked after the judge,
    which names an unseen joint and its range)."""
    if getattr(train, "contact_kind", None) is not None:
        return calibrate_contact(chain, train, settings)
    first = replace(settings, allow_unidentifiable=True)
    kept = train  # the rows fitted
    closed = settings.method == "closed-form"  # (which refuses --drop-outliers itself)
    if settings.drop_outliers and not closed:
        single = replace(first, drop_outliers=False)
        calibration, kept = without_outliers(
            chain,
            train,
            settings.outlier_threshold,
            lambda rows: calibrate_tracker(chain, rows, single),
        )
    elif settings.loss != "linear" and settings.default_model and not closed:
        calibration = _robust_choice(chain, train, first)
    else:
        calibration = calibrate_tracker(chain, train, first)
    return _judged(chain, train, kept, calibration, settings)


def _judged(
    chain: Chain, train, kept, calibration: Calibration, settings: FitSettings
) -> Calibration:
    """The judge's stage (:mod:`urdfcal.identify.judge`) on tracker rows: a mix-up or a poor
    fit is a PoorFitError unless accepted; a joint the ``kept`` rows cannot see is an
    IdentificationError, or (allowed) held at its median in a refit; then the rank check."""
    verdict = judge_fit(calibration, train, chain)
    if verdict.mixed_up and not settings.accept_poor_fit:  # a mix-up explains the residuals
        raise PoorFitError(verdict.message())
    unseen = []
    if calibration.refinement is not None and not verdict.mixed_up:  # no mix-up explains
        # the residuals: judge the excitation on the data (not through the prior)
        unseen = unseen_joints(
            calibration.nominal,
            kept,
            calibration.refinement.sigma,
            verdict.figures["plausible_rms_mm"] / 1000.0,
        )
    if unseen and not settings.allow_unidentifiable:
        raise IdentificationError(unseen_message(unseen))
    if unseen:
        calibration, verdict = _hold_unseen(chain, train, kept, calibration, unseen, settings)
    if calibration.refinement is not None:
        check_rank(
            calibration.refinement, settings.allow_unidentifiable, calibration.selection, MOVE
        )
    if verdict.poor and not settings.accept_poor_fit:
        raise PoorFitError(verdict.message())
    return replace(calibration, verdict=replace(verdict, accepted=verdict.poor))


def _hold_unseen(
    chain: Chain, train, kept, calibration: Calibration, unseen: list, settings: FitSettings
) -> tuple[Calibration, Verdict]:
    """The refit with the ``unseen`` joints held at their median over the ``kept`` rows (like
    a constant joint, their parameters stay nominal), and its verdict on ``train``."""
    q = kept.q.copy()
    index = [chain.names.index(u.name) for u in unseen]
    q[:, index] = np.median(q[:, index], axis=0)
    held = replace(settings, drop_outliers=False)
    calibration = replace(
        calibrate_tracker(chain, replace(kept, q=q), held), dropped=calibration.dropped
    )
    calibration.selection["unseen_joints"] = [u.held() for u in unseen]
    return calibration, judge_fit(calibration, train, chain)


def _robust_choice(chain: Chain, train, settings: FitSettings) -> Calibration:
    """A robust loss with ``model="auto"``: the model (prior, offsets or complete set, and
    the compliance term) is chosen on the rows that agree with a consensus registration
    of the nominal URDF (:func:`~urdfcal.identify.consensus.consensus_rows`), since the
    evidence and the BIC assume no gross outliers; then that model is fitted to every row
    under the robust loss."""
    keep = consensus_rows(CpcModel.from_chain(chain), train)
    if keep.all():
        return calibrate_tracker(chain, train, settings)
    chosen = calibrate_tracker(chain, train.select(keep), settings)
    entry = chosen.selection.get("prior")
    prior = None
    if entry is not None:
        length, angle = entry["length_mm"], entry["angle_deg"]
        prior = Prior(
            length_m=None if length is None else length / 1000.0,
            angle_rad=None if angle is None else float(np.radians(angle)),
        )
    picked = replace(
        settings,
        model=chosen.selection.get("chosen_model", "full"),
        prior=prior,
        compliance="off" if chosen.compensation is None else "on",
    )
    calibration = calibrate_tracker(chain, train, picked)
    selection = {
        **chosen.selection,
        "robust_choice": (
            f"--loss {settings.loss}: the model was chosen on the {int(keep.sum())} of "
            f"{len(keep)} train rows that agree with a consensus registration of the nominal "
            "URDF, then fitted to every row"
        ),
    }
    return replace(calibration, selection=selection)
