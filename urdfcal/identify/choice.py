"""Stage 2 of a tracker fit, choose the model: which link parameters the least squares frees
(:mod:`urdfcal.identify.selection`: the complete minimal set, the offsets model, names freed
or fixed by hand) and whether a prior toward the nominal URDF is wanted (the evidence)."""

from __future__ import annotations

import difflib
from dataclasses import dataclass

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.least_squares import LARGE_PROBLEM
from urdfcal.identify.parameters import blocks_for, candidate_names, zero_offset_name
from urdfcal.identify.prior import Prior
from urdfcal.identify.register import Registered
from urdfcal.identify.selection import EvidencePrior, evidence_prior
from urdfcal.identify.settings import FitSettings
from urdfcal.model.cpc import CpcModel
from urdfcal.report.ranges import LIMIT_CONFIGURATIONS, LIMIT_SEED
from urdfcal.robot.chain import Chain
from urdfcal.simulate.truth import random_configs

#: Above this many train rows the data determine the complete set: ``model="auto"`` tries
#: neither a prior nor the offsets model (the compliance term is still screened).
SELECTION_ROWS = 1000


@dataclass(frozen=True)
class ModelChoice:
    """The model a tracker fit frees. ``names``: "all" (the complete minimal set) or the
    link parameter names; ``prior``: toward the nominal URDF, or None; ``automatic``:
    whether the BIC may still swap the prior or the offsets model (stage 3);
    ``compliance``: "auto", "on" or "off" (off above LARGE_PROBLEM); ``selection``: the
    report's entry, which the later stages add to; ``bic_prior``: whether the BIC may drop
    the prior (not when it is kept for the joint limits: the BIC sees the train rows only)."""

    names: str | tuple[str, ...]
    prior: Prior | None
    automatic: bool
    compliance: str
    selection: dict
    bic_prior: bool = True


def choose_model(
    registered: Registered, train, settings: FitSettings, chain: Chain | None = None
) -> ModelChoice:
    """The model for the tracker rows ``train`` from the registered start ``registered``
    (``chain``: its joint limits, for the predicted error over them)."""
    guess, pose = registered.guess, train.poses is not None
    names, selection = free_set(guess, pose, settings.model, settings.free, settings.fix)
    prior, compliance = settings.prior, settings.compliance
    automatic = (
        settings.model == "auto"
        and prior is None
        and names == "all"
        and settings.method != "closed-form"
    )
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
    bic_prior = True
    if automatic:
        settings.note("choosing the model (evidence)")
        prior, bic_prior = _evidence(registered, train, selection, chain)
    elif prior is not None:
        selection["decision"] = "prior set by hand"
    if prior is not None:
        selection["prior"] = {
            "length_mm": None if prior.length_m is None else 1000.0 * prior.length_m,
            "angle_deg": None if prior.angle_rad is None else float(np.degrees(prior.angle_rad)),
        }
    return ModelChoice(names, prior, automatic, compliance, selection, bic_prior)


def _evidence(
    registered: Registered, train, selection: dict, chain: Chain | None
) -> tuple[Prior | None, bool]:
    """The evidence-optimal prior (None: the data determine every link parameter) and
    whether the BIC may still drop it; its figures go into ``selection``."""
    limits = None
    if chain is not None:
        rng = np.random.default_rng(LIMIT_SEED)
        limits = random_configs(chain, LIMIT_CONFIGURATIONS, rng, margin=0.0)
    chosen = evidence_prior(registered.guess, train, registered.guess_targets, limits)
    if limits is not None:
        selection["predicted_limits_mm"] = {
            "prior": chosen.limits_prior_mm,
            "complete": chosen.limits_plain_mm,
            "prior_unbiased": chosen.limits_unbiased_mm,
        }
    selection.update(evidence_entry(chosen))
    return chosen.prior, not chosen.for_limits


def evidence_entry(chosen: EvidencePrior) -> dict:
    """The report's selection figures of the evidence-optimal prior ``chosen``."""
    prior = chosen.prior
    decision = (
        "the data determine every link parameter: complete set, no prior"
        if prior is None
        else "few data for the complete set: a prior toward the nominal URDF with the "
        "evidence-optimal strengths"
    )
    if chosen.for_limits:
        decision = (
            "the evidence prior lowers the predicted error over the joint limits: a prior "
            "toward the nominal URDF with the evidence-optimal strengths"
        )
    return dict(
        criterion="evidence (marginal likelihood of the linearised problem)",
        log_evidence=float(chosen.log_evidence),
        prior_std_mm=1000.0 * chosen.stds.get("length", float("nan")),
        prior_std_deg=float(np.degrees(chosen.stds.get("angle", float("nan")))),
        mean_shrinkage=chosen.shrinkage,
        decision=decision,
    )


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


def free_set(
    model: CpcModel, pose: bool, which: str, free: tuple[str, ...], fix: tuple[str, ...]
) -> tuple[str | tuple[str, ...], dict]:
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
        entry: dict = {"model": "offsets", "decision": "encoder zero offsets, base and tool only"}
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
