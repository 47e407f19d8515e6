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
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np

from urdfcal.errors import IdentificationError, PoorFitError, UrdfError
from urdfcal.identify.closed_form import ClosedFormResult, base_by_svd, identify_closed_form
from urdfcal.identify.compliance import MIN_TORQUE_NM, Compliance, gravity_model
from urdfcal.identify.consensus import consensus_rows, row_outliers
from urdfcal.identify.judge import Verdict, judge_fit, unseen_joints
from urdfcal.identify.least_squares import LARGE_PROBLEM, RefineResult, refine
from urdfcal.identify.parameters import blocks_for, candidate_names, zero_offset_name
from urdfcal.identify.prior import Prior
from urdfcal.identify.registration import (
    base_and_targets_from_points,
    base_and_tool_from_poses,
    base_from_tip_points,
    targets_for_base,
    tool_from_poses,
)
from urdfcal.identify.selection import BIC_MARGIN, bic, evidence_prior, screen_bic
from urdfcal.identify.tip_link import refine_tip_on_axis
from urdfcal.model.cpc import FK_ROWS, CpcModel, hold_tip_frame
from urdfcal.model.frames import MEASURED_FRAMES
from urdfcal.model.spatial import invert_transforms, rotation_angles
from urdfcal.robot.chain import Chain
from urdfcal.robot.document import UrdfDocument

METHODS = ("auto", "closed-form", "refine")
MODELS = ("auto", "full", "offsets")
#: Above this many train rows the data determine the complete set: ``model="auto"`` tries
#: neither a prior nor the offsets model (the compliance term is still screened).
SELECTION_ROWS = 1000
COMPLIANCE = ("auto", "on", "off")
#: --drop-outliers: fits at most, each refitting the rows its predecessor did not flag.
DROP_ROUNDS = 4
#: Largest difference allowed between a written URDF (with world_T_base) and the model.
EXPORT_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Compensation:
    """A compliance term and the geometry fitted jointly with it (models map joint values to
    world_T_tip, m, rad): ``model`` predicts the robot at the joint values
    ``compliance.deflect(q)`` of the readings q, not at q itself. ``dropped``: rows its own
    drop_outliers refit left out."""

    model: CpcModel
    targets: np.ndarray | None  # (K, 3) tip frame, m
    compliance: Compliance
    refinement: RefineResult
    dropped: tuple[dict, ...] = ()

    def deflect(self, q: np.ndarray) -> np.ndarray:
        """The joint values (N, n), rad or m, that ``model`` sees at the readings q."""
        return self.compliance.deflect(q)

    def deflected(self, data):
        """``data`` (Measurements or None) with the joint values ``model`` sees."""
        return None if data is None else replace(data, q=self.compliance.deflect(data.q))


@dataclass(frozen=True)
class Calibration:
    """Everything ``fit`` identified. Models map joint values to world_T_tip (m, rad).
    ``model`` is the purely geometric fit (the URDF ``fit`` writes); a compliance term, when
    one is found, is in ``compensation`` with its own geometry."""

    nominal: CpcModel  # the URDF's own kinematics with the fitted base
    nominal_targets: np.ndarray | None  # (K, 3) tip frame, m, fitted with the nominal model
    model: CpcModel  # the calibrated model
    targets: np.ndarray | None
    path: str  # "closed-form", "closed-form+refine" or "refine"
    reason: str
    closed_form: ClosedFormResult | None
    refinement: RefineResult | None
    world_T_base: np.ndarray | None = None  # (4, 4) the known measurement frame, if given
    measured_frame: str = "tip"  # "estimate": the model's tip is a frame fixed to the tip link
    selection: dict = field(default_factory=dict)  # what the model frees and why (report)
    compensation: Compensation | None = None  # the compliance term and its geometry
    dropped: tuple[dict, ...] = ()  # rows left out by drop_outliers (row, line, residual)
    verdict: Verdict | None = None  # the judge's, for tracker rows


def calibrate(
    chain: Chain,
    train,
    *,
    method: str = "auto",
    group_tol: float = 1e-5,
    sigma_mm: float | tuple[float, float, float] | None = None,
    sigma_deg: float | None = None,
    loss: str = "linear",
    outlier_threshold: float = 3.0,
    allow_unidentifiable: bool = False,
    model: str = "auto",
    prior: Prior | None = None,
    free: tuple[str, ...] = (),
    fix: tuple[str, ...] = (),
    compliance: str = "auto",
    drop_outliers: bool = False,
    progress: Callable[[str], None] | None = None,
    world_T_base: np.ndarray | None = None,
    measured_frame: str = "tip",
    probe: np.ndarray | None = None,
    known_length: tuple[str, str, float] | None = None,
    accept_poor_fit: bool = False,
) -> Calibration:
    """Identify the chain from the train rows (a :class:`~urdfcal.data.measurements.Measurements`).

    ``model`` ("auto", "full", "offsets"), ``prior`` (set by hand), ``free`` / ``fix``
    (parameter names added to or taken from the model's set) and ``compliance`` ("auto",
    "on", "off") choose what the least squares fits; ``drop_outliers`` refits once without
    the rows over ``outlier_threshold``. Parameter combinations that the data leave
    undetermined are an IdentificationError unless ``allow_unidentifiable``: then they keep
    their starting (nominal or closed-form) values and the result lists them. ``progress``
    receives one-line notes on long steps. ``world_T_base`` (4, 4), m: the known pose of the
    base link in the measurement frame (the nominal model uses it instead of a fitted base;
    the model's B stays free, and export writes it into joint 1's origin).
    ``measured_frame="estimate"``: the measured frame is an unknown frame fixed to the tip
    link (pose data only), fitted as the last link Vn, also where the tip link is the last
    joint's child. Contact data (plane / point): see :func:`_calibrate_contact`; ``probe``
    (3,) tip frame, m, fixes the probe point, ``known_length`` (id, id, m) the scale.
    Tracker rows are then judged (:mod:`urdfcal.identify.judge`): a joint whose motion the
    rows cannot see above the noise is an IdentificationError (with
    ``allow_unidentifiable``, it is held at its median and its parameters stay nominal), and
    a fit that cannot be this robot's a PoorFitError unless ``accept_poor_fit``."""
    for value, allowed, what in (
        (method, METHODS, "method"),
        (model, MODELS, "model"),
        (compliance, COMPLIANCE, "compliance"),
        (measured_frame, MEASURED_FRAMES, "measured frame"),
    ):
        if value not in allowed:
            raise IdentificationError(
                f"unknown {what} '{value}'; choose one of {', '.join(allowed)}"
            )
    estimate = measured_frame == "estimate"
    options = dict(
        method=method,
        group_tol=group_tol,
        sigma_mm=sigma_mm,
        sigma_deg=sigma_deg,
        loss=loss,
        outlier_threshold=outlier_threshold,
        allow_unidentifiable=allow_unidentifiable,
        model=model,
        prior=prior,
        free=free,
        fix=fix,
        compliance=compliance,
        drop_outliers=drop_outliers,
        progress=progress,
        world_T_base=world_T_base,
        measured_frame=measured_frame,
    )
    if getattr(train, "contact_kind", None) is None and (
        probe is not None or known_length is not None
    ):
        flag = "--probe" if probe is not None else "--known-length"
        raise IdentificationError(
            f"{flag} is for plane or point contact data; these are {train.kind} data"
        )
    if getattr(train, "contact_kind", None) is not None:
        if estimate:
            raise IdentificationError(
                f"--measured-frame estimate needs full poses; these are {train.kind} contact "
                "data, whose probe point is already free on the tip link (reported as "
                "probe_xyz_m): leave the flag out"
            )
        contact = {k: v for k, v in options.items() if k not in ("group_tol", "measured_frame")}
        return _calibrate_contact(chain, train, **contact, probe=probe, known_length=known_length)
    if estimate and train.poses is None:
        raise IdentificationError(
            f"--measured-frame estimate needs full poses; these are {train.kind} data, whose "
            "measured points are already free on the tip link (plain x, y, z: the tip origin "
            "is moved onto the point; target columns x_<id>, y_<id>, z_<id> keep the tool "
            "joints and report each offset): leave the flag out"
        )
    if len(train.q) < 2:
        raise IdentificationError(
            f"{train.path}: {'only 1 train row' if len(train.q) else 'no train rows'}; "
            "calibration needs at least 2 (check the split column and --holdout)"
        )
    # the rank is checked below, after the excitation (which names the joint and its range)
    first = {**options, "allow_unidentifiable": True}
    kept = train  # the rows fitted
    automatic = model == "auto" and prior is None and not free and not fix
    if drop_outliers and method != "closed-form":  # (which refuses --drop-outliers itself)
        calibration, kept = _without_outliers(chain, train, first)
    elif loss != "linear" and automatic and method != "closed-form":
        calibration = _robust_choice(chain, train, first)
    else:
        calibration = _calibrate_tracker(chain, train, **first)
    verdict = judge_fit(calibration, train, chain)
    if verdict.mixed_up and not accept_poor_fit:  # a mix-up explains the residuals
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
    if unseen and not allow_unidentifiable:
        raise IdentificationError(
            f"{'; '.join(u.text() for u in unseen)}: the data cannot determine "
            f"{'its' if len(unseen) == 1 else 'their'} parameters; measure poses that move "
            f"{'it' if len(unseen) == 1 else 'them'} (see `urdfcal plan`), or pass "
            "--allow-unidentifiable to keep them nominal"
        )
    if unseen:  # held at the median: like a constant joint, its parameters stay nominal
        q = kept.q.copy()
        index = [chain.names.index(u.name) for u in unseen]
        q[:, index] = np.median(q[:, index], axis=0)
        held = {**options, "drop_outliers": False}
        calibration = replace(
            _calibrate_tracker(chain, replace(kept, q=q), **held), dropped=calibration.dropped
        )
        calibration.selection["unseen_joints"] = [
            {
                "joint": u.name,
                "low": u.low,
                "high": u.high,
                "unit": u.unit,
                "motion_in_noise_stds": u.snr,
                "kept": "held at its median in the fit: its parameters stay nominal",
            }
            for u in unseen
        ]
        verdict = judge_fit(calibration, train, chain)
    if calibration.refinement is not None:
        _check_rank(calibration.refinement, allow_unidentifiable, calibration.selection, _MOVE)
    if verdict.poor and not accept_poor_fit:
        raise PoorFitError(verdict.message())
    return replace(calibration, verdict=replace(verdict, accepted=verdict.poor))


def _robust_choice(chain: Chain, train, options: dict) -> Calibration:
    """A robust loss with ``model="auto"``: the model (prior, offsets or complete set, and
    the compliance term) is chosen on the rows that agree with a consensus registration
    of the nominal URDF (:func:`~urdfcal.identify.consensus.consensus_rows`), since the
    evidence and the BIC assume no gross outliers; then that model is fitted to every row
    under the robust loss."""
    keep = consensus_rows(CpcModel.from_chain(chain), train)
    if keep.all():
        return _calibrate_tracker(chain, train, **options)
    chosen = _calibrate_tracker(chain, train.select(keep), **options)
    entry = chosen.selection.get("prior")
    prior = None
    if entry is not None:
        length, angle = entry["length_mm"], entry["angle_deg"]
        prior = Prior(
            length_m=None if length is None else length / 1000.0,
            angle_rad=None if angle is None else float(np.radians(angle)),
        )
    picked = {
        **options,
        "model": chosen.selection.get("chosen_model", "full"),
        "prior": prior,
        "compliance": "off" if chosen.compensation is None else "on",
    }
    calibration = _calibrate_tracker(chain, train, **picked)
    selection = {
        **chosen.selection,
        "robust_choice": (
            f"--loss {options['loss']}: the model was chosen on the {int(keep.sum())} of "
            f"{len(keep)} train rows that agree with a consensus registration of the nominal "
            "URDF, then fitted to every row"
        ),
    }
    return replace(calibration, selection=selection)


def _without_outliers(chain: Chain, train, options: dict) -> tuple[Calibration, object]:
    """``--drop-outliers`` on tracker rows: from a robust start (the rows that agree with a
    consensus registration of the nominal URDF, :func:`~urdfcal.identify.consensus.
    consensus_rows`), fit, then flag every train row over the outlier threshold under that
    fit and refit the others, until the flagged rows repeat (at most DROP_ROUNDS fits).
    Returns the Calibration (``dropped`` lists the rows left out) and the kept rows."""
    threshold = options["outlier_threshold"]
    single = {**options, "drop_outliers": False}
    keep = consensus_rows(CpcModel.from_chain(chain), train)
    seen: list[bytes] = []
    for _ in range(DROP_ROUNDS):
        calibration = _calibrate_tracker(chain, train.select(keep), **single)
        seen.append(keep.tobytes())
        value = row_outliers(calibration, train)
        flagged = value > threshold
        if flagged.all() or flagged.sum() > len(flagged) - 2:
            raise IdentificationError("--drop-outliers would leave fewer than 2 train rows")
        if (~flagged).tobytes() in seen:
            keep = ~flagged
            if keep.tobytes() != seen[-1]:
                calibration = _calibrate_tracker(chain, train.select(keep), **single)
            break
        keep = ~flagged
    dropped = tuple(
        {"row": int(r), "line": int(train.lines[r]), "normalised_residual": float(value[r])}
        for r in np.flatnonzero(~keep)
    )
    return replace(calibration, dropped=dropped), train.select(keep)


def _calibrate_tracker(
    chain: Chain,
    train,
    *,
    method: str,
    group_tol: float,
    sigma_mm,
    sigma_deg,
    loss: str,
    outlier_threshold: float,
    allow_unidentifiable: bool,
    model: str,
    prior: Prior | None,
    free: tuple[str, ...],
    fix: tuple[str, ...],
    compliance: str,
    drop_outliers: bool,
    progress: Callable[[str], None] | None,
    world_T_base: np.ndarray | None,
    measured_frame: str,
) -> Calibration:
    """:func:`calibrate` of tracker rows (poses, tip positions, targets), before the judge."""
    estimate = measured_frame == "estimate"
    template = CpcModel.from_chain(chain)
    if estimate:  # the measured frame is free: a link Vn like the others
        template = replace(template, tip_on_last_joint=False)
    weights = dict(sigma_mm=sigma_mm, sigma_deg=sigma_deg, outlier_threshold=outlier_threshold)
    nominal, nominal_targets = _nominal_with_base(template, train, world_T_base, estimate)
    # least squares starts from a fitted base even when it is known: B is free either way,
    # and a fitted one is the closer start should the given frame be off
    guess, guess_targets = nominal, nominal_targets
    if world_T_base is not None:
        guess, guess_targets = _nominal_with_base(template, train, None, estimate)
    known = dict(world_T_base=world_T_base, measured_frame=measured_frame)
    pose = train.poses is not None
    custom = model != "auto" or prior is not None or free or fix or compliance == "on"
    if method == "closed-form" and (custom or drop_outliers):
        raise IdentificationError(
            "--method closed-form identifies the complete model only: drop --model, --prior-*, "
            "--free, --fix, --compliance on and --drop-outliers, or use --method auto"
        )
    names, selection = _free_set(guess, pose, model, free, fix)
    automatic = model == "auto" and prior is None and names == "all" and method != "closed-form"
    large = _plentiful(guess, train)
    if automatic and (large or len(train.q) > SELECTION_ROWS):  # the data determine the set
        automatic = False
        selection["decision"] = (
            f"plentiful data ({len(train.q)} train rows): the complete set, no prior"
        )
    if large and compliance == "auto":  # screening needs the whole Jacobian
        compliance = "off"
        selection["compliance"] = {
            "used": False,
            "reason": f"not tried above {LARGE_PROBLEM:,} residuals × parameters",
        }
    if automatic:
        if progress is not None:
            progress("choosing the model (evidence)")
        chosen = evidence_prior(guess, train, guess_targets)
        prior = chosen.prior
        selection.update(
            criterion="evidence (marginal likelihood of the linearised problem)",
            log_evidence=float(chosen.log_evidence),
            prior_std_mm=1000.0 * chosen.stds.get("length", float("nan")),
            prior_std_deg=float(np.degrees(chosen.stds.get("angle", float("nan")))),
            mean_shrinkage=chosen.shrinkage,
            decision=(
                "the data determine every link parameter: complete set, no prior"
                if prior is None
                else "few data for the complete set: a prior toward the nominal URDF with the "
                "evidence-optimal strengths"
            ),
        )
    elif prior is not None:
        selection["decision"] = "prior set by hand"
    if prior is not None:
        selection["prior"] = {
            "length_mm": None if prior.length_m is None else 1000.0 * prior.length_m,
            "angle_deg": None if prior.angle_rad is None else float(np.degrees(prior.angle_rad)),
        }
    closed_form = None
    if not pose:
        if method == "closed-form":
            raise IdentificationError(
                "the closed form needs full poses (x, y, z, qx, qy, qz, qw); these data are "
                "positions only: use --method refine (or auto)"
            )
        reason = (
            "position data: the closed form needs full poses, so least squares from the "
            "nominal URDF"
        )
    elif method == "refine":
        reason = "--method refine: least squares from the nominal URDF with a fitted base"
    elif names != "all" or prior is not None:
        reason = (
            "a reduced or regularised model is fitted from the nominal URDF (the closed form "
            "identifies the complete model only)"
        )
    else:
        try:
            closed_form = identify_closed_form(template, train.q, train.poses, group_tol=group_tol)
            reason = "full poses with per-joint groups: closed form (Shih, Hung & Lin 1995)"
        except IdentificationError as exc:
            if method == "closed-form":
                if "--method refine" in str(exc):
                    raise
                raise IdentificationError(
                    f"{exc}; or use --method refine (least squares needs no per-joint groups)"
                ) from None
            reason = f"closed form not possible ({exc}), so least squares from the nominal URDF"
    if getattr(train, "pose_of", "tip-in-world") == "world-in-tip":
        reason = f"camera rows (world-in-tip, inverted to world_T_measured): {reason}"
    if method == "closed-form":
        return Calibration(
            nominal,
            nominal_targets,
            closed_form.model,
            None,
            "closed-form",
            reason,
            closed_form,
            None,
            **known,
        )
    config = {
        "start": closed_form.model if closed_form is not None else guess,
        "targets": guess_targets if closed_form is None else None,
        "names": names,
        "prior": prior,
    }

    def fit(rows, joints=(), regressors=None, config=config):
        start = config["start"]
        on_axis = start.tip_on_last_joint and pose and not start.prismatic[-1]
        fitter = refine
        if on_axis and config["names"] == "all":  # the measured frame must sit on the axis
            fitter = partial(refine_tip_on_axis, tip=chain.tip)
        return fitter(
            start,
            rows,
            targets=config["targets"],
            loss=loss,
            free=config["names"],
            prior=config["prior"],
            compliance=None if not joints else (joints, regressors),
            progress=progress,
            **weights,
        )

    refinement = fit(train)
    if automatic and prior is not None:  # the prior must also win by BIC over none
        plain = {**config, "prior": None}
        unregularised = fit(train, config=plain)
        scores = {"prior": bic(refinement), "no prior": bic(unregularised)}
        selection["bic_prior"] = scores
        full_rank = unregularised.rank == unregularised.n_parameters
        if full_rank and scores["no prior"] < scores["prior"]:
            config.update(plain)
            prior, refinement = None, unregularised
            selection.pop("prior", None)
            selection["decision"] = "the BIC prefers the complete set without a prior"
    if automatic:  # the offsets model instead, if the BIC prefers it
        sigma = _sigmas(refinement)
        offsets = {"start": guess, "targets": guess_targets, "prior": None}
        offsets["names"] = _free_set(guess, pose, "offsets", (), ())[0]
        # the offsets model's BIC after one Gauss-Newton step from the nominal URDF (an
        # upper bound of its fitted BIC) against the fitted model's; fitted if lower
        scores = {
            "complete": bic(refinement),
            "offsets": screen_bic(guess, train, guess_targets, offsets["names"], sigma)[0],
        }
        selection["bic"] = scores
        if scores["offsets"] < scores["complete"]:
            try:
                alternative = fit(train, config=offsets)
            except IdentificationError:
                alternative = None
            full_rank = alternative is not None and alternative.rank == alternative.n_parameters
            if full_rank and bic(alternative) < scores["complete"]:
                scores["offsets"] = bic(alternative)
                config.update(offsets)
                refinement, closed_form = alternative, None
                reason = "the BIC prefers the offsets model: least squares from the nominal URDF"
                selection["decision"] = (
                    "the BIC prefers encoder zero offsets, base and tool only to the complete set"
                )
                selection["chosen_model"] = "offsets"
    compensation = None
    if compliance != "off":  # on the rows and from the geometric fit before any drop
        compensation, note = _with_compliance(
            chain,
            train,
            refinement,
            fit,
            config["names"],
            required=compliance == "on",
            drop_outliers=drop_outliers,
            allow_unidentifiable=allow_unidentifiable,
            hold=None if pose else nominal,
        )
        selection["compliance"] = note
    dropped: tuple[dict, ...] = ()
    if drop_outliers and refinement.outliers:
        dropped = refinement.outliers
        train, refinement = _drop_rows(train, dropped, fit)
    _check_rank(refinement, allow_unidentifiable, selection, _MOVE)
    model_, targets = refinement.model, refinement.targets
    if not pose:  # a plain x, y, z file measures the tip origin itself
        model_, targets = hold_tip_frame(model_, nominal, None if train.tip_point else targets)
    path = "closed-form+refine" if closed_form is not None else "refine"
    if closed_form is not None:
        reason += "; then least squares over all train rows"
    return Calibration(
        nominal,
        nominal_targets,
        model_,
        targets,
        path,
        reason,
        closed_form,
        refinement,
        **known,
        selection=selection,
        compensation=compensation,
        dropped=dropped,
    )


def _calibrate_contact(
    chain: Chain,
    train,
    *,
    method,
    sigma_mm,
    sigma_deg,
    loss,
    outlier_threshold,
    allow_unidentifiable,
    model,
    prior,
    free,
    fix,
    compliance,
    drop_outliers,
    progress,
    world_T_base,
    probe,
    known_length,
) -> Calibration:
    """Plane contact or fixed-point rows (:mod:`urdfcal.identify.contact`): least squares
    of the complete set from the nominal URDF, in the base link frame (the base stays
    nominal: the planes or points take any rigid motion of the whole arm). No model
    selection: the evidence prior, the offsets model and the compliance screening are
    written for tracker rows; ``model="auto"`` fits the complete set."""
    from urdfcal.identify.contact import nominal_contact, refine_contact

    kind = train.contact_kind
    for given, flag in (
        (method == "closed-form", "--method closed-form (it needs full poses)"),
        (model == "offsets", "--model offsets"),
        (prior is not None, "--prior-mm / --prior-deg"),
        (bool(free) or bool(fix), "--free / --fix"),
        (compliance == "on", "--compliance on"),
        (world_T_base is not None, "--world-T-base (the planes' frame is the base link)"),
    ):
        if given:
            raise IdentificationError(
                f"{flag} is not available for {kind} contact data, which fit the complete "
                "minimal set in the base link frame: leave it out"
            )
    template = CpcModel.from_chain(chain)
    if progress is not None:
        progress(f"fitting the probe and the {kind}s to the nominal URDF")
    nominal_geometry = nominal_contact(template, train, probe, loss)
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
            sigma_mm=sigma_mm,
            loss=loss,
            known_length=known_length,
            outlier_threshold=outlier_threshold,
            progress=progress,
        )

    refinement = fit(train)
    dropped: tuple[dict, ...] = ()
    if drop_outliers and refinement.outliers:
        dropped = refinement.outliers
        keep = np.ones(len(train.q), bool)
        keep[[o["row"] for o in dropped]] = False
        kept, lost = train.select(keep).trained_targets()
        if lost:
            raise IdentificationError(
                f"--drop-outliers would leave {kind}(s) {', '.join(lost)} with too few rows"
            )
        refinement = fit(kept, None)
    _check_rank(refinement, allow_unidentifiable, selection, "")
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


_MOVE = "measure poses that move these joints (see `urdfcal plan`), "


def _check_rank(refinement, allow_unidentifiable: bool, selection: dict, advice: str) -> None:
    """An IdentificationError naming the combinations the data leave undetermined (``advice``
    before the --allow-unidentifiable way out), unless allowed; the parameter counts go
    into ``selection``."""
    if refinement.rank < refinement.n_parameters and not allow_unidentifiable:
        missing = refinement.n_parameters - refinement.rank
        raise IdentificationError(
            f"the data do not determine {missing} parameter combination(s): "
            f"{'; '.join(refinement.unidentifiable)}; {advice}or pass --allow-unidentifiable "
            "to keep them nominal"
        )
    selection["effective_parameters"] = float(refinement.effective_parameters)
    selection["parameters"] = int(refinement.n_parameters)


def _plentiful(model: CpcModel, train) -> bool:
    """Whether the complete fit of ``train`` is a large problem (least squares by blocks of
    rows): then the data determine every parameter and model selection is not tried."""
    pose = train.poses is not None
    parameters = sum(len(b.directions) for b in blocks_for(model, pose, "all"))
    if pose:
        residuals = 6 * len(train.q)
    else:
        residuals = 3 * int(np.count_nonzero(np.all(np.isfinite(train.points), axis=-1)))
        parameters += 3 * train.points.shape[1]
    return residuals * parameters > LARGE_PROBLEM


def _free_set(model: CpcModel, pose: bool, which: str, free, fix) -> tuple:
    """The link parameters a fit frees ("all": the complete minimal set) for the model
    ``which`` with ``free`` names added and ``fix`` names taken away, and the report's
    start of a selection entry. Raises IdentificationError on an unknown name."""
    minimal = [n for b in blocks_for(model, pose, "all")[1:] for n in b.names]
    known = set(candidate_names(model, pose)) | set(minimal)
    for name in (*free, *fix):
        if name not in known:
            close = difflib.get_close_matches(name, sorted(known), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise IdentificationError(
                f"unknown parameter '{name}' for --free/--fix{hint}; names are those of the "
                "report's refinement.parameter_std, without the _mm/_deg unit"
            )
    if which == "offsets":
        n = model.n
        base = [zero_offset_name(model, i) for i in range(1, n) if pose or i < n - 1]
        if pose:  # the tool: every direction of Vn
            base += [
                nm
                for nm in candidate_names(model, pose)
                if nm.startswith(model.joint_names[-1] + ".")
            ]
        chosen = list(dict.fromkeys(base))
        entry = {"model": "offsets", "decision": "encoder zero offsets, base and tool only"}
    else:
        chosen = minimal
        entry = {"model": which, "decision": "the complete minimal set"}
    if not free and not fix and which != "offsets":
        return "all", entry
    chosen = [n for n in dict.fromkeys([*chosen, *free]) if n not in set(fix)]
    entry["free"] = list(free)
    entry["fix"] = list(fix)
    if free or fix:
        entry["decision"] += f", with {len(free)} parameter(s) freed and {len(fix)} fixed by hand"
    return tuple(chosen), entry


def _sigmas(result: RefineResult) -> np.ndarray:
    """The noise stds (m, then rad) a fit used, one per noise group."""
    return np.array(result.sigma)


def _drop_rows(train, dropped, fit, term: Compliance | None = None):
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


def _with_compliance(
    chain,
    train,
    geometric,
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
    calibrated model. Returns (Compensation or None, report note)."""
    try:
        gravity = gravity_model(chain)
    except UrdfError as exc:
        if required:
            raise
        return None, {"used": False, "reason": str(exc)}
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
        return None, {"used": False, "reason": "no joint carries a changing load"}
    note: dict = {
        "candidates": [chain.joints[i].name for i in joints],
        "torque_spread_nm": {j.name: float(s) for j, s in zip(chain.joints, spread)},
        "bic_margin": BIC_MARGIN,
    }
    sigma = _sigmas(geometric)
    model, targets = geometric.model, geometric.targets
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
    note["bic_gain"] = float(gain)
    if not joints or (not required and gain <= BIC_MARGIN):
        note.update(
            joints=[], used=False, reason="the compliance term does not lower the BIC enough"
        )
        return None, note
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
        gravity,
        tuple(joints),
        result.compliance.copy(),
        result.parameter_std[-k:].copy(),
        reference[joints],
    )
    dropped: tuple[dict, ...] = ()
    if drop_outliers and result.outliers:
        dropped = result.outliers
        kept, result = _drop_rows(train, dropped, fit, compliance)
        compliance = replace(
            compliance, coefficients=result.compliance, std=result.parameter_std[-k:]
        )
    if result.rank < result.n_parameters and not allow_unidentifiable:
        if required:
            _check_rank(result, False, {}, "")  # raises, naming the combinations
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


def _nominal_with_base(
    template: CpcModel, train, world_T_base: np.ndarray | None = None, estimate: bool = False
) -> tuple[CpcModel, np.ndarray | None]:
    """The nominal model with only the base (and, for target data, the target offsets)
    fitted to the train rows: the SVD base fit for poses, Kabsch for the tip origin,
    Gauss-Newton with minimum-norm steps for targets (an offset the data cannot tell from
    the base, as along the common axis of a planar arm, stays at the tip origin). A known
    ``world_T_base`` is used as it is (only target offsets are fitted); ``estimate`` fits
    the measured frame on the tip link too (pose data)."""
    base_T_tip = template.fk(train.q)  # the template's world is the base link
    if world_T_base is not None or estimate:
        return _nominal_in_known_frames(template, train, base_T_tip, world_T_base, estimate)
    if train.poses is not None:
        joint1_T_tip = invert_transforms(template.world_T_joint1) @ base_T_tip
        return replace(template, world_T_joint1=base_by_svd(train.poses, joint1_T_tip)), None
    if train.tip_point:
        seen = np.all(np.isfinite(train.points[:, 0]), axis=1)
        base = base_from_tip_points(train.points[seen, 0], base_T_tip[seen, :3, 3])
        return replace(template, world_T_joint1=base @ template.world_T_joint1), None
    world_T_base, targets = base_and_targets_from_points(train.points, base_T_tip)
    return replace(template, world_T_joint1=world_T_base @ template.world_T_joint1), targets


def _nominal_in_known_frames(template, train, base_T_tip, world_T_base, estimate):
    """:func:`_nominal_with_base` with a known base or an estimated measured frame."""
    if train.poses is not None:
        links = template.links.copy()
        if world_T_base is None:  # estimate: both the base and the measured frame
            world_T_base, tip_T_measured = base_and_tool_from_poses(train.poses, base_T_tip)
            links[-1] = links[-1] @ tip_T_measured
        elif estimate:
            links[-1] = links[-1] @ tool_from_poses(train.poses, world_T_base @ base_T_tip)
        base = world_T_base @ template.world_T_joint1
        return replace(template, world_T_joint1=base, links=links), None
    base = world_T_base @ template.world_T_joint1
    if train.tip_point:
        return replace(template, world_T_joint1=base), None
    targets = targets_for_base(world_T_base, train.points, base_T_tip)
    return replace(template, world_T_joint1=base), targets


def verify_urdf(
    path: Path | UrdfDocument,
    chain: Chain,
    world_T_base: np.ndarray,
    model: CpcModel,
    q: np.ndarray,
    tip_T_measured: np.ndarray | None = None,
) -> tuple[float, float]:
    """Reload a written URDF (a file, or its bytes parsed; yourdfpy) and compare
    world_T_base · base_T_tip (· tip_T_measured, when given) with the model on rows q
    (N, n). Returns (max position error m, max rotation error rad); raises RuntimeError
    (an internal error) when either exceeds EXPORT_TOLERANCE."""
    written = chain.reread(path)
    tool = np.eye(4) if tip_T_measured is None else tip_T_measured
    position = rotation = np.float64(0.0)  # np.maximum: a NaN stays
    for k in range(0, len(q), FK_ROWS):  # FK_ROWS rows at a time: no (N, 4, 4) arrays
        expected = model.fk(q[k : k + FK_ROWS])
        moved = np.einsum("njk,kl->njl", written.fk(q[k : k + FK_ROWS]), tool)
        got = np.einsum("ij,njk->nik", world_T_base, moved)
        if k == 0:  # and yourdfpy's own FK on the first rows
            rows = min(len(q), 8)
            mine = world_T_base @ _yourdfpy_fk(written, q[:rows]) @ tool
            position = np.max(np.abs(mine[:, :3, 3] - expected[:rows, :3, 3]))
        position = np.maximum(position, np.max(np.abs(got[:, :3, 3] - expected[:, :3, 3])))
        relative = np.einsum("nji,njk->nik", got[:, :3, :3], expected[:, :3, :3])
        rotation = np.maximum(rotation, np.max(rotation_angles(relative)))
    position, rotation = float(position), float(rotation)
    if not (position <= EXPORT_TOLERANCE and rotation <= EXPORT_TOLERANCE):  # NaN fails too
        raise RuntimeError(  # a bug, not bad input: exit status 1
            f"internal check failed: the written URDF differs from the identified model by "
            f"{position * 1000:.3g} mm / {np.degrees(rotation):.3g} deg (nothing was written)"
        )
    return position, rotation


def _yourdfpy_fk(chain: Chain, q: np.ndarray) -> np.ndarray:
    """base_T_tip (N, 4, 4) from yourdfpy's own forward kinematics (its scene graph, built
    on the robot that :func:`load_chain` read), row by row."""
    import yourdfpy

    urdf = yourdfpy.URDF(robot=chain.urdf.robot, build_scene_graph=True, load_meshes=False)
    out = np.empty((len(q), 4, 4))
    for k, row in enumerate(q):
        urdf.update_cfg(dict(zip(chain.names, row, strict=True)))
        out[k] = urdf.get_transform(chain.tip, chain.base)
    return out
