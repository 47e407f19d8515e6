"""The compliance stage: a compliance term on the joints whose gravity load (from the URDF's
link inertials, N·m) changes over the train rows, fitted jointly with the geometry when it
is asked for or when it lowers the BIC (:mod:`urdfcal.identify.compliance`). The term never
changes the calibrated model: it and its geometry are a separate Compensation."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from urdfcal.errors import IdentificationError, UrdfError
from urdfcal.identify.choice import SELECTION_ROWS
from urdfcal.identify.compliance import MIN_TORQUE_NM, Compliance, GravityModel, gravity_model
from urdfcal.identify.least_squares import RefineResult
from urdfcal.identify.outliers import drop_rows
from urdfcal.identify.result import Compensation, check_rank
from urdfcal.identify.selection import BIC_MARGIN, screen_bic
from urdfcal.model.cpc import CpcModel, hold_tip_frame
from urdfcal.robot.chain import Chain


@dataclass(frozen=True)
class _Loads:
    """The gravity torques (N, n) N·m over the rows, their mean and rms change (n,) N·m, and
    the loaded joints (indices into the chain; the stages below drop some)."""

    gravity: GravityModel
    torques: np.ndarray
    reference: np.ndarray
    spread: np.ndarray
    joints: list[int]


def add_compliance(
    chain: Chain,
    train,
    geometric: RefineResult,
    fit,
    names,
    *,
    required: bool,
    drop_outliers: bool,
    allow_unidentifiable: bool,
    hold: CpcModel | None,
) -> tuple[Compensation | None, dict]:
    """The compensation (a compliance term on the loaded joints and the geometry fitted
    jointly with it, from the geometric fit) when it is needed (``required``) or when it
    lowers the BIC by more than BIC_MARGIN (judged after one Gauss-Newton step from the
    geometric fit, :func:`~urdfcal.identify.selection.screen_bic`), with the negative
    coefficients dropped one by one; ``drop_outliers`` refits it once without its own
    outliers, ``hold`` (the nominal model, position data) gets the tip frame as for the
    calibrated model. ``fit`` (rows, joints, regressors) is the geometric fit's least
    squares, ``names`` what it frees. Returns (Compensation or None, report note)."""
    loads = _loads(chain, train, required)
    if isinstance(loads, dict):
        return None, loads
    note: dict = {
        "candidates": [chain.joints[i].name for i in loads.joints],
        "torque_spread_nm": {j.name: float(s) for j, s in zip(chain.joints, loads.spread)},
        "bic_margin": BIC_MARGIN,
    }
    joints = loads.joints
    gain = _screen(train, geometric, names, loads)
    note["bic_gain"] = float(gain)
    if not joints or (not required and gain <= BIC_MARGIN):
        note.update(
            joints=[], used=False, reason="the compliance term does not lower the BIC enough"
        )
        return None, note
    return _fit_term(
        chain, train, fit, loads, note, required, drop_outliers, allow_unidentifiable, hold
    )


def _loads(chain: Chain, train, required: bool) -> _Loads | dict:
    """The gravity loads over the rows, or the report note of why there is no term."""
    try:
        gravity = gravity_model(chain)
    except UrdfError as exc:
        if required:
            raise
        return {"used": False, "reason": str(exc)}
    torques = gravity.torques(train.q)
    reference = torques.mean(axis=0)
    spread = np.sqrt(np.mean((torques - reference) ** 2, axis=0))
    joints = [i for i in range(chain.n) if spread[i] > MIN_TORQUE_NM]
    if not joints:
        if required:
            raise IdentificationError(
                f"no joint's gravity load changes by more than {MIN_TORQUE_NM} N·m over the "
                "train rows: --compliance on has nothing to fit"
            )
        return {"used": False, "reason": "no joint carries a changing load"}
    return _Loads(gravity, torques, reference, spread, joints)


def _screen(train, geometric: RefineResult, names, loads: _Loads) -> float:
    """The BIC gain of the term (on SELECTION_ROWS seeded rows at most), one step from the
    geometric fit; the joints whose coefficient comes out negative are dropped from
    ``loads.joints`` (a joint does not stiffen under load). -inf when none is left."""
    sigma = np.array(geometric.sigma)
    model, targets = geometric.model, geometric.targets
    joints, torques, reference = loads.joints, loads.torques, loads.reference
    rows = np.arange(len(train.q))  # many rows: screened on a seeded subset of them
    if len(rows) > SELECTION_ROWS:
        rows = np.sort(np.random.default_rng(0).choice(rows, SELECTION_ROWS, replace=False))
    screened = train.select(rows)
    without = screen_bic(model, screened, targets, names, sigma)[0]
    gain = -np.inf
    while joints:  # screen: one step from the geometric fit, negative terms dropped
        regressors = torques[rows][:, joints] - reference[joints]
        term = (tuple(joints), regressors)
        value, c = screen_bic(model, screened, targets, names, sigma, term)
        if np.min(c) >= 0.0:
            gain = without - value
            break
        joints.pop(int(np.argmin(c)))  # not physical: a joint does not stiffen under load
    return gain


def _fit_term(
    chain: Chain,
    train,
    fit,
    loads: _Loads,
    note: dict,
    required: bool,
    drop_outliers: bool,
    allow_unidentifiable: bool,
    hold: CpcModel | None,
) -> tuple[Compensation | None, dict]:
    """The least squares with the term on the screened joints (negative coefficients
    dropped one by one), its own outlier refit and rank check; (Compensation or None,
    ``note`` completed)."""
    joints, torques, reference = loads.joints, loads.torques, loads.reference
    result = None
    while joints:
        result = fit(train, tuple(joints), torques[:, joints] - reference[joints])
        negative = int(np.argmin(result.compliance))
        if result.compliance[negative] >= 0.0:
            break
        joints.pop(negative)
        result = None
    if result is None:
        note.update(joints=[], used=False, reason="every compliance coefficient came out negative")
        return None, note
    k = len(joints)
    compliance = Compliance(
        loads.gravity,
        tuple(joints),
        result.compliance.copy(),
        result.parameter_std[-k:].copy(),
        reference[joints],
    )
    dropped: tuple[dict, ...] = ()
    if drop_outliers and result.outliers:
        dropped = result.outliers
        kept, result = drop_rows(train, dropped, fit, compliance)
        compliance = replace(
            compliance, coefficients=result.compliance, std=result.parameter_std[-k:]
        )
    if result.rank < result.n_parameters and not allow_unidentifiable:
        if required:
            check_rank(result, False, {}, "")  # raises, naming the combinations
        note.update(
            joints=[],
            used=False,
            reason="with the term, the data do not determine every parameter combination",
        )
        return None, note
    model_, targets_ = result.model, result.targets
    if hold is not None:  # position data: as for the calibrated model
        model_, targets_ = hold_tip_frame(model_, hold, None if train.tip_point else targets_)
    note.update(
        joints=[chain.joints[i].name for i in joints],
        used=True,
        reason="required" if required else "lowers the BIC by more than the margin",
    )
    return Compensation(model_, targets_, compliance, result, dropped), note
