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

Contact plans choose D-optimal rows that put the probe on the plates or points of a cell.
With a collision check (``free``), both tracker plans draw only collision-free
configurations (:mod:`urdfcal.design.free_poses`). Each plan carries the accuracy that a
least-squares fit from it would reach (:mod:`urdfcal.design.prediction`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import numpy as np
import scipy.linalg

from urdfcal.design.contact_poses import (
    Contacts,
    Plate,
    plane_contacts,
    point_contacts,
    spread_counts,
)
from urdfcal.design.d_optimal import (
    EXCHANGE_PASSES,
    Progress,
    information_log_det,
    select_d_optimal,
)
from urdfcal.design.free_poses import Free, free_configs, free_protocol
from urdfcal.design.prediction import (
    ACCURACY_POSES,
    Accuracy,
    accuracy_from,
    few_residuals,
    identifiable,
    predict_accuracy,
    weighted_jacobian,
)
from urdfcal.errors import IdentificationError
from urdfcal.identify.contact import ROWS_PER_CONTACT, design_scale_constraint
from urdfcal.identify.identifiability import analyse_jacobian
from urdfcal.identify.jacobian import design_jacobian
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import Chain
from urdfcal.simulate.truth import joint_ranges, protocol_configs, random_configs

__all__ = ["Plan", "plan_contact", "plan_d_optimal", "plan_per_joint"]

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
    poses were kept free of collisions ("" without a check). ``warnings``: one-line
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


def _check(margin: float, sigma_mm: float, sigma_deg: float) -> None:
    if not 0.0 <= margin < 0.5:
        raise ValueError(f"margin {margin!r} is not in [0, 0.5)")
    for name, value in (("sigma_mm", sigma_mm), ("sigma_deg", sigma_deg)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, not {value!r}")


def _summary(model, q, pose, sigma_mm, sigma_deg, rng, margin, chain, basis, advice, free=None):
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
    sigma_mm: float = 0.1,
    sigma_deg: float = 0.05,
    free: Free | None = None,
) -> Plan:
    """The paper's protocol, ``per_joint`` poses per joint (see the module docstring), with
    the accuracy that a least-squares fit from it would reach; only poses that ``free``
    accepts, when given (colliding poses redrawn or skipped). Raises IdentificationError
    below 2 poses per joint (the closed form pairs poses) or when the poses do not
    determine what configurations within the limits can."""
    _check(margin, sigma_mm, sigma_deg)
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
    sigma_mm: float = 0.1,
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
    poses cannot determine the others (saying how many can)."""
    _check(margin, sigma_mm, sigma_deg)
    candidates = max(2000, 20 * count) if candidates is None else candidates
    if count > candidates:
        raise IdentificationError(
            f"{count} poses cannot be chosen from {candidates} candidates: give at least "
            f"{count} candidates"
        )
    model = CpcModel.from_chain(chain)
    pool, drawn = free_configs(chain, candidates, rng, margin, free)
    note = (
        f"collision-free: the {candidates} candidates are the free ones of {drawn} random "
        f"configurations ({100.0 * candidates / drawn:.0f} %)"
        if free is not None
        else ""
    )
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


def plan_contact(
    chain: Chain,
    kind: str,
    count: int,
    rng: np.random.Generator,
    *,
    probe: np.ndarray,
    plates: tuple[Plate, ...] | list[Plate] = (),
    points: np.ndarray | None = None,
    point_ids: tuple[str, ...] | list[str] = (),
    candidates: int | None = None,
    margin: float = 0.05,
    sigma_mm: float = 0.1,
    passes: int = EXCHANGE_PASSES,
    progress: Progress | None = None,
) -> Plan:
    """``count`` plane (``kind`` "plane": ``plates``) or fixed-point (``"point"``:
    ``points`` (K, 3), m, named ``point_ids``) contact rows chosen D-optimally
    (:func:`select_d_optimal`) from ``candidates`` configurations (default max(2000,
    20·count) for plates, max(500, 10·count) for points, spread evenly over them) that
    put the nominal ``probe`` (3,) (tip link frame, m) on the nominal plates or at the
    points (:mod:`urdfcal.design.contact_poses`); base link frame. The information is that of
    the contact fit (links, the probe, 3 parameters per plate or point; σ ``sigma_mm`` per
    residual: the distance to the plane, each coordinate from the point); the overall
    scale, which contact data of an arm without prismatic joints cannot see, is left out
    with a note (planned in the gauge of fit's scale constraint). The accuracy is that of
    the probe over random configurations, in the base frame with the scale held. Raises
    IdentificationError naming a plate or point out of reach, or when ``count`` rows
    cannot determine the parameters."""
    _check(margin, sigma_mm, 1.0)
    ids, geometry = _contact_geometry(kind, plates, points, point_ids)
    pool, candidates = _contact_pool(
        chain, kind, count, candidates, rng, probe, plates, ids, geometry, margin
    )
    model = CpcModel.from_chain(chain)

    jacobian = partial(
        design_jacobian, model, pose=False, sigma_mm=sigma_mm, contact_kind=kind, probe=probe
    )
    J, names = jacobian(pool.q, contact=pool.contact, **geometry)
    basis, warning, notes = _contact_basis(model, J, names, kind, probe, geometry)
    Jb = J if basis is None else J @ basis
    r = ROWS_PER_CONTACT[kind]
    blocks = Jb.reshape(len(pool.q), r, -1)
    selection = select_d_optimal(blocks, count, passes=passes, progress=progress)
    q, contact = pool.q[selection.indices], pool.contact[selection.indices]
    Js = jacobian(q, contact=contact, **geometry)[0]
    ident = analyse_jacobian(Js)
    rank = Jb.shape[1]
    Jsb = Js if basis is None else Js @ basis
    whitened = analyse_jacobian(Jsb).whitened
    robot = len(names) - 3 * len(ids)  # the links and the probe, the same in both layouts
    accuracy = _probe_accuracy(
        model, chain, rng, margin, sigma_mm, probe, names[:robot], basis, whitened @ whitened.T
    )
    warnings = [warning] if warning else []
    warnings += few_residuals(count, r, rank, "rows", "")
    random_rows = rng.choice(len(pool.q), count, replace=False)
    return Plan(
        q=q,
        protocol="d-optimal",
        pose=False,
        parameter_names=names,
        log_det=information_log_det(Jsb),
        random_log_det=information_log_det(blocks[random_rows].reshape(count * r, -1)),
        rank=rank,
        condition=float(ident.singular_values[0] / ident.singular_values[rank - 1]),
        accuracy=accuracy,
        candidates=candidates,
        exchanges=selection.exchanges,
        passes=selection.passes,
        warnings=tuple(warnings),
        kind=kind,
        contact=contact,
        contact_ids=ids,
        notes=tuple(notes),
    )


def _contact_geometry(
    kind: str,
    plates: tuple[Plate, ...] | list[Plate],
    points: np.ndarray | None,
    point_ids: tuple[str, ...] | list[str],
) -> tuple[tuple[str, ...], dict[str, np.ndarray]]:
    """The ids of the plates or points and design_jacobian's geometry keyword: ``planes``
    (K, 4) (unit normal, offset m) or ``points`` (K, 3) m, base link frame."""
    if kind == "plane":
        ids = tuple(plate.id for plate in plates)
        return ids, {"planes": np.array([[*plate.normal, plate.offset] for plate in plates])}
    return tuple(point_ids), {"points": np.asarray(points, dtype=float).reshape(-1, 3)}


def _contact_pool(
    chain: Chain,
    kind: str,
    count: int,
    candidates: int | None,
    rng: np.random.Generator,
    probe: np.ndarray,
    plates: tuple[Plate, ...] | list[Plate],
    ids: tuple[str, ...],
    geometry: dict[str, np.ndarray],
    margin: float,
) -> tuple[Contacts, int]:
    """``candidates`` (default max(2000, 20·count) for plates, max(500, 10·count) for points)
    configurations spread evenly over the plates or points that put the nominal ``probe``
    (3,) (tip link frame, m) on them (:mod:`urdfcal.design.contact_poses`), and their number.
    Raises IdentificationError when there are fewer than ``count``."""
    default = max(2000, 20 * count) if kind == "plane" else max(500, 10 * count)
    candidates = default if candidates is None else candidates
    if count > candidates:
        raise IdentificationError(
            f"{count} rows cannot be chosen from {candidates} candidates: give at least "
            f"{count} candidates"
        )
    spread = spread_counts(candidates, len(ids))
    if kind == "plane":
        pool = plane_contacts(chain, probe, list(plates), spread, rng, margin=margin)
    else:
        pool = point_contacts(
            chain, probe, geometry["points"], spread, rng, margin=margin, ids=list(ids)
        )
    return pool, candidates


def _contact_basis(
    model: CpcModel,
    J: np.ndarray,
    names: tuple[str, ...],
    kind: str,
    probe: np.ndarray,
    geometry: dict[str, np.ndarray],
) -> tuple[np.ndarray | None, str | None, list[str]]:
    """(basis, warning) as :func:`urdfcal.design.prediction.identifiable` gives them for the
    candidates' contact Jacobian J, and notes; when only the overall scale is unseen (no
    prismatic joint), the basis is the gauge of fit's scale constraint, with a note."""
    scale = design_scale_constraint(model, contact_kind=kind, probe=probe, **geometry)
    basis, warning = identifiable(model, J, names, pose=False, tip_point=False)
    if scale is None or basis is None or basis.shape[1] != len(names) - 1:
        return basis, warning, []
    note = (
        f"{kind} contact cannot see the arm's overall scale (no prismatic joint): planned "
        f"for the other {len(names) - 1} parameter combinations; fit keeps the scale at "
        "nominal unless --known-length gives a measured distance"
    )
    return scipy.linalg.null_space(scale[None]), None, [note]


def _probe_accuracy(
    model: CpcModel,
    chain: Chain,
    rng: np.random.Generator,
    margin: float,
    sigma_mm: float,
    probe: np.ndarray,
    robot_names: tuple[str, ...],
    basis: np.ndarray | None,
    covariance: np.ndarray,
) -> Accuracy:
    """The accuracy of the ``probe`` (3,) (tip link frame, m) in the base frame over
    ACCURACY_POSES random configurations, for the ``covariance`` of the robot parameters
    ``robot_names`` (the links and the probe; along ``basis`` when given)."""
    q_test = random_configs(chain, ACCURACY_POSES, rng, margin)
    Jp, point_names = design_jacobian(
        model,
        q_test,
        pose=False,
        sigma_mm=sigma_mm,
        contact_kind="point",
        contact=np.zeros(len(q_test), dtype=int),
        points=np.zeros((1, 3)),
        probe=probe,
    )
    robot = len(robot_names)
    assert point_names[:robot] == robot_names
    G = Jp[:, :robot] if basis is None else Jp[:, :robot] @ basis[:robot]
    G = G.reshape(len(q_test), 3, -1) * (sigma_mm / 1000.0)
    return accuracy_from(G, covariance, sigma_mm, None)
