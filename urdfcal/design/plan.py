"""Which joint configurations to measure: the plans of ``urdfcal plan``.

Two kinds of tracker plan, both within the joint limits less a margin (a fraction of each
range):

- the per-joint protocol of Shih, Hung & Lin (1995), which the closed form needs: one
  block of poses per joint, joint 1's first; in block i the joints before i are held at
  one home configuration, joint i is spread over its range (large moves) and the joints
  after it are random (:func:`urdfcal.simulate.truth.protocol_configs`);
- a D-optimal pose set for the least-squares fit (:mod:`urdfcal.design.d_optimal`): from
  uniformly random candidates, the poses that maximise log det(JᵀJ), J the weighted
  Jacobian of the complete minimal parameter set
  (:func:`urdfcal.identify.jacobian.design_jacobian`) at the nominal model.

Contact plans (:mod:`urdfcal.design.contact_plan`) choose D-optimal rows that put the probe
on the plates or points of a cell.
With a collision check (``free``), both tracker plans draw only collision-free
configurations (:mod:`urdfcal.design.free_poses`). Each plan carries the accuracy that a
least-squares fit from it would reach (:mod:`urdfcal.design.prediction`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from urdfcal.design.d_optimal import (
    EXCHANGE_PASSES,
    Progress,
    information_log_det,
    select_d_optimal,
)
from urdfcal.design.free_poses import Free, free_configs, free_protocol, sampler
from urdfcal.design.prediction import (
    ACCURACY_POSES,
    Accuracy,
    few_residuals,
    identifiable,
    predict_accuracy,
    weighted_jacobian,
)
from urdfcal.design.sizes import check_plan_size
from urdfcal.errors import IdentificationError
from urdfcal.identify.identifiability import analyse_jacobian
from urdfcal.identify.jacobian import design_jacobian
from urdfcal.identify.noise import SigmaMm as Sigma
from urdfcal.identify.noise import checked_stds
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import Chain
from urdfcal.simulate.truth import joint_ranges, protocol_configs, random_configs

__all__ = ["Plan", "check_plan_options", "plan_d_optimal", "plan_per_joint"]

#: Below these joint motions (rad, m) the closed form's axis of that joint is poorly
#: determined (the paper: larger motions give better conditioning).
WEAK_MOTION_RAD = math.radians(30.0)
WEAK_MOTION_M = 0.05


@dataclass(frozen=True)
class Plan:
    """Joint configurations ``q`` (N, n), rad or m, in measuring order, and what they
    determine.

    ``protocol``: ``"per-joint"`` (``blocks``: the block size, one block per joint, joint 1
    first) or ``"d-optimal"`` (``candidates`` random candidates, ``exchanges`` swaps in
    ``passes`` passes). ``pose``: planned for full poses (else positions of the tip
    origin). ``parameter_names``: the minimal set; ``rank``: how many combinations of them
    the plan determines (all, unless no configuration within the limits can: the plan is
    then for the others, and a warning names them, or a note for what the data kind cannot
    see). ``kind``: ``"tracker"``, or ``"plane"`` / ``"point"`` contact, whose rows touch
    ``contact_ids[contact[k]]`` (``protocol`` ``"d-optimal"``). ``log_det``: log det(JᵀJ) of the
    weighted Jacobian on those (σ as in ``accuracy``; parameters in rad and m);
    ``random_log_det``: the same for as many random candidates (d-optimal only).
    ``condition`` as ``fit`` reports it (column-scaled Jacobian). ``collisions``: how the
    poses were kept free of collisions or in view ("" without a check). ``warnings``: one-line
    remarks for the user."""

    q: np.ndarray
    protocol: str
    pose: bool
    parameter_names: tuple[str, ...]
    log_det: float
    random_log_det: float | None
    rank: int
    condition: float
    accuracy: Accuracy
    blocks: int = 0
    candidates: int = 0
    exchanges: int = 0
    passes: int = 0
    collisions: str = ""
    warnings: tuple[str, ...] = ()
    kind: str = "tracker"
    contact: np.ndarray | None = None
    contact_ids: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def n_parameters(self) -> int:
        return len(self.parameter_names)


def check_plan_options(margin: float, sigma_mm: Sigma, sigma_deg: float) -> None:
    """ValueError unless ``margin`` is in [0, 0.5); NoiseStdError (a ValueError too) unless
    the noise stds (mm, deg) are positive (:func:`~urdfcal.identify.noise.checked_stds`:
    ``sigma_mm`` one, or three: x, y, z of an observer's frame)."""
    if not 0.0 <= margin < 0.5:
        raise ValueError(f"margin {margin!r} is not in [0, 0.5)")
    checked_stds(sigma_mm, sigma_deg)


def _summary(
    model: CpcModel,
    q: np.ndarray,
    pose: bool,
    sigma_mm: Sigma,
    sigma_deg: float,
    rng: np.random.Generator,
    margin: float,
    chain: Chain,
    basis: np.ndarray | None,
    advice: str,
    free: Free | None = None,
) -> tuple[float, int, float, Accuracy]:
    """(log det, rank, condition, accuracy) of the poses q; the accuracy over random
    configurations that ``free`` accepts."""
    J = weighted_jacobian(model, q, pose, sigma_mm, sigma_deg)
    ident = analyse_jacobian(J)  # the condition as fit reports it
    rank = len(ident.scale) if basis is None else basis.shape[1]
    if basis is not None:
        J = J @ basis
    if analyse_jacobian(J).rank < rank:
        raise IdentificationError(
            f"these {len(q)} poses leave {rank - analyse_jacobian(J).rank} of the {rank} "
            f"parameters' combinations undetermined: {advice}"
        )
    q_test = free_configs(chain, ACCURACY_POSES, rng, margin, free)[0]
    accuracy = predict_accuracy(
        model, q, q_test, pose=pose, sigma_mm=sigma_mm, sigma_deg=sigma_deg, basis=basis
    )
    condition = float(ident.singular_values[0] / ident.singular_values[rank - 1])
    return information_log_det(J), rank, condition, accuracy


def _motion_warnings(chain: Chain, margin: float) -> list[str]:
    """Joints whose range (less the margin) is small for the closed form."""
    out = []
    lo, hi = joint_ranges(chain, margin)
    for joint, motion in zip(chain.joints, hi - lo, strict=True):
        if joint.prismatic:
            shown, weak = f"{motion * 1000:.3g} mm", motion < WEAK_MOTION_M
        else:
            shown, weak = f"{math.degrees(motion):.3g}°", motion < WEAK_MOTION_RAD
        if weak:
            out.append(
                f"joint '{joint.name}' moves only {shown} within its limits and the margin: "
                "the closed form determines its axis poorly"
            )
    return out


def plan_per_joint(
    chain: Chain,
    per_joint: int,
    rng: np.random.Generator,
    *,
    margin: float = 0.05,
    pose: bool = True,
    sigma_mm: Sigma = 0.1,
    sigma_deg: float = 0.05,
    free: Free | None = None,
) -> Plan:
    """The paper's protocol, ``per_joint`` poses per joint (see the module docstring), with
    the accuracy that a least-squares fit from it would reach; only poses that ``free``
    accepts, when given (colliding poses redrawn or skipped). Raises IdentificationError
    below 2 poses per joint (the closed form pairs poses) or when the poses do not
    determine what configurations within the limits can.

    >>> plan = plan_per_joint(robot.chain, 3, np.random.default_rng(0))
    >>> plan.q.shape, plan.protocol, plan.rank == len(plan.parameter_names)
    ((18, 6), 'per-joint', True)
    """
    check_plan_options(margin, sigma_mm, sigma_deg)
    check_plan_size(per_joint * chain.n)
    if per_joint < 2:
        raise IdentificationError(
            f"{per_joint} pose per joint gives the closed form no pair of poses to compare: "
            "plan at least 2 per joint (7 in the paper)"
        )
    model = CpcModel.from_chain(chain)
    if free is None:
        q, note = protocol_configs(chain, per_joint, rng, margin), ""
    else:
        q, note = free_protocol(chain, per_joint, rng, margin, free)
    J, names = design_jacobian(model, q, pose=pose, sigma_mm=sigma_mm, sigma_deg=sigma_deg)
    basis, warning = None, None
    if analyse_jacobian(J).rank < len(names):  # the protocol's fault, or the robot's?
        many = random_configs(chain, 2000, np.random.default_rng(0), margin)
        basis, warning = identifiable(
            model, weighted_jacobian(model, many, pose, sigma_mm, sigma_deg), names, pose
        )
    log_det, rank, condition, accuracy = _summary(
        model,
        q,
        pose,
        sigma_mm,
        sigma_deg,
        rng,
        margin,
        chain,
        basis,
        "plan more poses per joint",
        free,
    )
    warnings = [warning] if warning else []
    if pose:
        warnings += _motion_warnings(chain, margin)
    else:
        warnings.append(
            "position data: fit uses least squares (the closed form needs full poses), for "
            "which the per-joint blocks are not needed; --random N plans for it directly"
        )
    return Plan(
        q=q,
        protocol="per-joint",
        pose=pose,
        parameter_names=names,
        log_det=log_det,
        random_log_det=None,
        rank=rank,
        condition=condition,
        accuracy=accuracy,
        blocks=per_joint,
        collisions=note,
        warnings=tuple(warnings),
    )


def plan_d_optimal(
    chain: Chain,
    count: int,
    rng: np.random.Generator,
    *,
    candidates: int | None = None,
    margin: float = 0.05,
    pose: bool = True,
    sigma_mm: Sigma = 0.1,
    sigma_deg: float = 0.05,
    passes: int = EXCHANGE_PASSES,
    progress: Progress | None = None,
    free: Free | None = None,
) -> Plan:
    """``count`` poses chosen D-optimally (:func:`select_d_optimal`) from ``candidates``
    (default max(2000, 20·count)) uniformly random configurations (only ones that
    ``free`` accepts, when given), with the accuracy a least-squares fit from them would
    reach. Parameter combinations that no candidate
    determines are left out, with a warning. Raises IdentificationError when ``count``
    poses cannot determine the others (saying how many can).

    >>> plan = plan_d_optimal(robot.chain, 30, np.random.default_rng(0), candidates=200)
    >>> plan.q.shape, plan.protocol
    ((30, 6), 'd-optimal')
    """
    check_plan_options(margin, sigma_mm, sigma_deg)
    candidates = max(2000, 20 * count) if candidates is None else candidates
    check_plan_size(count, candidates)
    if count > candidates:
        raise IdentificationError(
            f"{count} poses cannot be chosen from {candidates} candidates: give at least "
            f"{count} candidates"
        )
    model = CpcModel.from_chain(chain)
    pool, drawn = free_configs(chain, candidates, rng, margin, free)
    note = sampler(free).note(candidates, drawn) if free is not None else ""
    J, names = design_jacobian(model, pool, pose=pose, sigma_mm=sigma_mm, sigma_deg=sigma_deg)
    basis, warning = identifiable(model, J, names, pose)
    if basis is not None:
        J = J @ basis
    blocks = J.reshape(candidates, -1, J.shape[1])
    selection = select_d_optimal(blocks, count, passes=passes, progress=progress)
    q = pool[selection.indices]
    log_det, rank, condition, accuracy = _summary(
        model, q, pose, sigma_mm, sigma_deg, rng, margin, chain, basis, "plan more poses", free
    )
    r = blocks.shape[1]
    warnings = [warning] if warning else []
    warnings += few_residuals(count, r, rank, "poses", " and --sigma-deg" if pose else "")
    return Plan(
        q=q,
        protocol="d-optimal",
        pose=pose,
        parameter_names=names,
        log_det=log_det,
        random_log_det=information_log_det(J[: count * r]),
        rank=rank,
        condition=condition,
        accuracy=accuracy,
        candidates=candidates,
        exchanges=selection.exchanges,
        passes=selection.passes,
        collisions=note,
        warnings=tuple(warnings),
    )
