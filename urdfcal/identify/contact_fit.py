"""The stages on plane contact or fixed-point rows (:mod:`urdfcal.identify.contact`): the
nominal registered by fitting the probe and the planes or points to the nominal URDF, the
complete minimal set (no model choice, no compliance), least squares, the outliers refit,
and the export hold of the last joint's unobservable turn on the probe. Frame: the base
link (the base stays nominal: the planes or points take any rigid motion of the arm)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.result import Calibration, check_rank
from urdfcal.identify.settings import FitSettings
from urdfcal.model.cpc import CpcModel, hold_tip_frame
from urdfcal.robot.chain import Chain


def calibrate_contact(chain: Chain, train, settings: FitSettings) -> Calibration:
    """Least squares of the complete set from the nominal URDF on contact rows ``train``
    (options validated). No model selection: the evidence prior, the offsets model and the
    compliance screening are written for tracker rows; ``model="auto"`` fits the complete
    set."""
    from urdfcal.identify.contact_solver import nominal_contact, refine_contact

    kind, probe = train.contact_kind, settings.probe
    template = CpcModel.from_chain(chain)
    settings.note(f"fitting the probe and the {kind}s to the nominal URDF")
    nominal_geometry = nominal_contact(template, train, probe, settings.loss)
    selection = {
        "model": "full",
        "decision": (
            f"{kind} contact data: the complete minimal set, no model selection (the evidence "
            "prior, the offsets model and the compliance screening are written for tracker "
            "rows)"
        ),
        "compliance": {"used": False, "reason": f"not screened for {kind} contact data"},
    }

    def fit(rows, start=nominal_geometry):
        return refine_contact(
            template,
            rows,
            start=start,
            probe=probe,
            sigma_mm=settings.sigma_mm,
            loss=settings.loss,
            known_length=settings.known_length,
            outlier_threshold=settings.outlier_threshold,
            progress=settings.progress,
        )

    refinement = fit(train)
    dropped: tuple[dict, ...] = ()
    if settings.drop_outliers and refinement.outliers:
        dropped = refinement.outliers
        refinement = fit(_kept_rows(train, dropped, kind), None)
    check_rank(refinement, settings.allow_unidentifiable, selection, "")
    # the last joint's unobservable turn about (and slide along) its axis goes to a fitted
    # probe (a given one stays as given, and the links hold them)
    geometry, model_ = refinement.contact.geometry, refinement.model
    if probe is None:
        model_, held = hold_tip_frame(model_, template, geometry.probe[None])
        geometry = replace(geometry, probe=held[0])
        refinement = replace(refinement, contact=replace(refinement.contact, geometry=geometry))
    return Calibration(
        template,
        nominal_geometry,
        model_,
        geometry,
        "refine",
        f"{kind} contact data: least squares from the nominal URDF (the closed form needs "
        "full poses)",
        None,
        refinement,
        selection=selection,
        dropped=dropped,
    )


def _kept_rows(train, dropped: tuple[dict, ...], kind: str):
    """``train`` without the ``dropped`` rows; an error if a plane or point loses too many."""
    keep = np.ones(len(train.q), bool)
    keep[[o["row"] for o in dropped]] = False
    kept, lost = train.select(keep).trained_targets()
    if lost:
        raise IdentificationError(
            f"--drop-outliers would leave {kind}(s) {', '.join(lost)} with too few rows"
        )
    return kept
