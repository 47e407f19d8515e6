"""The fit of tracker rows (poses, tip positions, targets, camera rows) as named stages:
register the nominal, choose the model, identify (closed form and/or least squares, the
BIC's last word on the prior and the offsets model), compliance, outliers, export (the
model the URDF gets). Models map joint values (rad, m) to world_T_tip (m)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.choice import ModelChoice, choose_model, free_set
from urdfcal.identify.closed_form import ClosedFormResult, identify_closed_form
from urdfcal.identify.compensate import add_compliance
from urdfcal.identify.least_squares import RefineResult, refine
from urdfcal.identify.outliers import drop_rows
from urdfcal.identify.prior import Prior
from urdfcal.identify.register import Registered, register_nominal
from urdfcal.identify.result import MOVE, Calibration, check_rank
from urdfcal.identify.selection import bic, screen_bic
from urdfcal.identify.settings import FitSettings
from urdfcal.identify.tip_link import refine_tip_on_axis
from urdfcal.model.cpc import CpcModel, hold_tip_frame
from urdfcal.robot.chain import Chain


@dataclass(frozen=True)
class Fitter:
    """One least-squares configuration: from ``start`` (with ``targets`` (K, 3) tip frame, m,
    or None), freeing ``names`` under ``prior``; called on rows (and a compliance term's
    joints and regressors, N·m) it returns their RefineResult."""

    settings: FitSettings
    tip: str
    pose: bool
    start: CpcModel
    targets: np.ndarray | None
    names: str | tuple[str, ...]
    prior: Prior | None

    def __call__(
        self, rows, joints: tuple[int, ...] = (), regressors: np.ndarray | None = None
    ) -> RefineResult:
        start, s = self.start, self.settings
        on_axis = start.tip_on_last_joint and self.pose and not start.prismatic[-1]
        fitter: Callable[..., RefineResult] = refine
        if on_axis and self.names == "all":  # the measured frame must sit on the axis
            fitter = partial(refine_tip_on_axis, tip=self.tip)
        return fitter(
            start,
            rows,
            targets=self.targets,
            loss=s.loss,
            free=self.names,
            prior=self.prior,
            compliance=None if not joints else (joints, regressors),
            progress=s.progress,
            sigma_mm=s.sigma_mm,
            sigma_deg=s.sigma_deg,
            outlier_threshold=s.outlier_threshold,
        )


@dataclass(frozen=True)
class Identified:
    """Stage 3's result: the least squares (None for ``--method closed-form``), the closed
    form it started from (or None), the path's reason, and the fitter the later stages
    refit with."""

    refinement: RefineResult | None
    closed_form: ClosedFormResult | None
    reason: str
    fitter: Fitter | None


def calibrate_tracker(chain: Chain, train, settings: FitSettings) -> Calibration:
    """The stages on tracker rows ``train`` (options validated), before the judge."""
    registered = register_nominal(chain, train, settings)
    choice = choose_model(registered, train, settings)
    found = identify(chain, train, settings, registered, choice)
    known = dict(world_T_base=settings.world_T_base, measured_frame=settings.measured_frame)
    nominal, nominal_targets = registered.nominal, registered.nominal_targets
    if found.refinement is None or found.fitter is None:  # --method closed-form
        assert found.closed_form is not None
        model = found.closed_form.model
        return Calibration(
            nominal,
            nominal_targets,
            model,
            None,
            "closed-form",
            found.reason,
            found.closed_form,
            None,
            **known,
        )
    pose, selection = train.poses is not None, choice.selection
    compensation = None
    if choice.compliance != "off":  # on the rows and from the geometric fit before any drop
        compensation, note = add_compliance(
            chain,
            train,
            found.refinement,
            found.fitter,
            found.fitter.names,
            required=choice.compliance == "on",
            drop_outliers=settings.drop_outliers,
            allow_unidentifiable=settings.allow_unidentifiable,
            hold=None if pose else nominal,
        )
        selection["compliance"] = note
    dropped: tuple[dict, ...] = ()
    refinement = found.refinement
    if settings.drop_outliers and refinement.outliers:
        dropped = refinement.outliers
        train, refinement = drop_rows(train, dropped, found.fitter)
    check_rank(refinement, settings.allow_unidentifiable, selection, MOVE)
    model_, targets = refinement.model, refinement.targets
    if not pose:  # a plain x, y, z file measures the tip origin itself
        model_, targets = hold_tip_frame(model_, nominal, None if train.tip_point else targets)
    path = "closed-form+refine" if found.closed_form is not None else "refine"
    reason = found.reason
    if found.closed_form is not None:
        reason += "; then least squares over all train rows"
    return Calibration(
        nominal,
        nominal_targets,
        model_,
        targets,
        path,
        reason,
        found.closed_form,
        refinement,
        **known,
        selection=selection,
        compensation=compensation,
        dropped=dropped,
    )


def identify(
    chain: Chain, train, settings: FitSettings, registered: Registered, choice: ModelChoice
) -> Identified:
    """Stage 3: the closed form when the data and the model allow it, then least squares
    from it (or from the registered nominal); with ``choice.automatic`` the BIC may drop
    the prior or prefer the offsets model."""
    closed_form, reason = _closed_form(registered.template, train, settings, choice)
    if settings.method == "closed-form":
        return Identified(None, closed_form, reason, None)
    fitter = Fitter(
        settings,
        chain.tip,
        train.poses is not None,
        closed_form.model if closed_form is not None else registered.guess,
        registered.guess_targets if closed_form is None else None,
        choice.names,
        choice.prior,
    )
    refinement = fitter(train)
    if choice.automatic and choice.prior is not None:  # the prior must also win by BIC
        fitter, refinement = _prior_by_bic(fitter, refinement, train, choice.selection)
    if choice.automatic:  # the offsets model instead, if the BIC prefers it
        offsets = _offsets_by_bic(fitter, refinement, train, registered, choice.selection)
        if offsets is not None:
            fitter, refinement = offsets
            closed_form = None
            reason = "the BIC prefers the offsets model: least squares from the nominal URDF"
    return Identified(refinement, closed_form, reason, fitter)


def _closed_form(
    template: CpcModel, train, settings: FitSettings, choice: ModelChoice
) -> tuple[ClosedFormResult | None, str]:
    """The closed form (Shih, Hung & Lin) when full poses and the complete model allow it,
    else None; and the reason of the path taken."""
    closed_form = None
    if train.poses is None:
        reason = (
            "position data: the closed form needs full poses, so least squares from the "
            "nominal URDF"
        )
    elif settings.method == "refine":
        reason = "--method refine: least squares from the nominal URDF with a fitted base"
    elif choice.names != "all" or choice.prior is not None:
        reason = (
            "a reduced or regularised model is fitted from the nominal URDF (the closed form "
            "identifies the complete model only)"
        )
    else:
        try:
            closed_form = identify_closed_form(
                template, train.q, train.poses, group_tol=settings.group_tol
            )
            reason = "full poses with per-joint groups: closed form (Shih, Hung & Lin 1995)"
        except IdentificationError as exc:
            if settings.method == "closed-form":
                if "--method refine" in str(exc):
                    raise
                raise IdentificationError(
                    f"{exc}; or use --method refine (least squares needs no per-joint groups)"
                ) from None
            reason = f"closed form not possible ({exc}), so least squares from the nominal URDF"
    if getattr(train, "pose_of", "tip-in-world") == "world-in-tip":
        reason = f"camera rows (world-in-tip, inverted to world_T_measured): {reason}"
    return closed_form, reason


def _prior_by_bic(
    fitter: Fitter, refinement: RefineResult, train, selection: dict
) -> tuple[Fitter, RefineResult]:
    """The evidence's prior, or none when the BIC prefers the unregularised full-rank fit."""
    plain = replace(fitter, prior=None)
    unregularised = plain(train)
    scores = {"prior": bic(refinement), "no prior": bic(unregularised)}
    selection["bic_prior"] = scores
    full_rank = unregularised.rank == unregularised.n_parameters
    if full_rank and scores["no prior"] < scores["prior"]:
        selection.pop("prior", None)
        selection["decision"] = "the BIC prefers the complete set without a prior"
        return plain, unregularised
    return fitter, refinement


def _offsets_by_bic(
    fitter: Fitter, refinement: RefineResult, train, registered: Registered, selection: dict
) -> tuple[Fitter, RefineResult] | None:
    """The offsets model's fitter and fit when the BIC prefers it to ``refinement``: its BIC
    after one Gauss-Newton step from the nominal URDF (an upper bound of its fitted BIC)
    against the fitted model's, then fitted if lower."""
    sigma = np.array(refinement.sigma)
    guess, guess_targets = registered.guess, registered.guess_targets
    names = free_set(guess, fitter.pose, "offsets", (), ())[0]
    offsets = replace(fitter, start=guess, targets=guess_targets, prior=None, names=names)
    scores = {
        "complete": bic(refinement),
        "offsets": screen_bic(guess, train, guess_targets, names, sigma)[0],
    }
    selection["bic"] = scores
    if scores["offsets"] >= scores["complete"]:
        return None
    try:
        alternative = offsets(train)
    except IdentificationError:
        return None
    full_rank = alternative.rank == alternative.n_parameters
    if not (full_rank and bic(alternative) < scores["complete"]):
        return None
    scores["offsets"] = bic(alternative)
    selection["decision"] = (
        "the BIC prefers encoder zero offsets, base and tool only to the complete set"
    )
    selection["chosen_model"] = "offsets"
    return offsets, alternative
