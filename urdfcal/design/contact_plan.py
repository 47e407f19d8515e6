"""Contact plans (``urdfcal plan --kind plane|point``): D-optimal rows that put the nominal
probe on the nominal plates or at the fixed points of a cell (base link frame, m), with the
accuracy of the probe that a contact fit from them would reach.

>>> from urdfcal.design.contact_poses import DEFAULT_PROBE, random_plates
>>> plates = random_plates(robot.chain, DEFAULT_PROBE, 4, np.random.default_rng(0))
>>> plan = plan_contact(
...     robot.chain, "plane", 40, np.random.default_rng(0), probe=DEFAULT_PROBE,
...     plates=plates, candidates=200,
... )
>>> plan.q.shape, plan.kind, plan.contact_ids
((40, 6), 'plane', ('A', 'B', 'C', 'D'))
"""

from __future__ import annotations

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
from urdfcal.design.plan import Plan, check_plan_options
from urdfcal.design.prediction import (
    ACCURACY_POSES,
    Accuracy,
    accuracy_from,
    few_residuals,
    identifiable,
)
from urdfcal.design.sizes import check_plan_size
from urdfcal.errors import IdentificationError
from urdfcal.identify.contact import ROWS_PER_CONTACT, design_scale_constraint
from urdfcal.identify.identifiability import analyse_jacobian
from urdfcal.identify.jacobian import design_jacobian
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import Chain
from urdfcal.simulate.truth import random_configs

__all__ = ["plan_contact"]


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
    check_plan_options(margin, sigma_mm, 1.0)
    ids, planes, points = _contact_geometry(kind, plates, points, point_ids)
    pool, candidates = _contact_pool(
        chain, kind, count, candidates, rng, probe, plates, ids, points, margin
    )
    model = CpcModel.from_chain(chain)

    geometry = {"probe": probe, "planes": planes, "points": points}
    J, names = _contact_jacobian(model, pool.q, pool.contact, kind, sigma_mm, **geometry)
    basis, warning, notes = _contact_basis(model, J, names, kind, probe, planes, points)
    Jb = J if basis is None else J @ basis
    r = ROWS_PER_CONTACT[kind]
    blocks = Jb.reshape(len(pool.q), r, -1)
    selection = select_d_optimal(blocks, count, passes=passes, progress=progress)
    q, contact = pool.q[selection.indices], pool.contact[selection.indices]
    Js = _contact_jacobian(model, q, contact, kind, sigma_mm, **geometry)[0]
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
) -> tuple[tuple[str, ...], np.ndarray | None, np.ndarray | None]:
    """The ids of the plates or points and their geometry, base link frame: ``planes``
    (K, 4) (unit normal, offset m) for plates, else ``points`` (K, 3) m (the other None)."""
    if kind == "plane":
        ids = tuple(plate.id for plate in plates)
        return ids, np.array([[*plate.normal, plate.offset] for plate in plates]), None
    return tuple(point_ids), None, np.asarray(points, dtype=float).reshape(-1, 3)


def _contact_pool(
    chain: Chain,
    kind: str,
    count: int,
    candidates: int | None,
    rng: np.random.Generator,
    probe: np.ndarray,
    plates: tuple[Plate, ...] | list[Plate],
    ids: tuple[str, ...],
    points: np.ndarray | None,
    margin: float,
) -> tuple[Contacts, int]:
    """``candidates`` (default max(2000, 20·count) for plates, max(500, 10·count) for points)
    configurations spread evenly over the plates or points that put the nominal ``probe``
    (3,) (tip link frame, m) on them (:mod:`urdfcal.design.contact_poses`), and their number.
    Raises IdentificationError when there are fewer than ``count``."""
    default = max(2000, 20 * count) if kind == "plane" else max(500, 10 * count)
    candidates = default if candidates is None else candidates
    check_plan_size(count, candidates)
    if count > candidates:
        raise IdentificationError(
            f"{count} rows cannot be chosen from {candidates} candidates: give at least "
            f"{count} candidates"
        )
    spread = spread_counts(candidates, len(ids))
    if kind == "plane":
        pool = plane_contacts(chain, probe, list(plates), spread, rng, margin=margin)
    else:
        assert points is not None
        pool = point_contacts(chain, probe, points, spread, rng, margin=margin, ids=list(ids))
    return pool, candidates


def _contact_jacobian(
    model: CpcModel,
    q: np.ndarray,
    contact: np.ndarray,
    kind: str,
    sigma_mm: float,
    *,
    probe: np.ndarray | None,
    planes: np.ndarray | None,
    points: np.ndarray | None,
) -> tuple[np.ndarray, tuple[str, ...]]:
    """design_jacobian of contact rows at ``q`` (N, n) touching ``contact`` (N,) of the
    ``planes`` or ``points`` (base link frame, m) with the ``probe`` (3,) (tip link frame, m)."""
    return design_jacobian(
        model,
        q,
        pose=False,
        sigma_mm=sigma_mm,
        contact_kind=kind,
        contact=contact,
        planes=planes,
        points=points,
        probe=probe,
    )


def _contact_basis(
    model: CpcModel,
    J: np.ndarray,
    names: tuple[str, ...],
    kind: str,
    probe: np.ndarray,
    planes: np.ndarray | None,
    points: np.ndarray | None,
) -> tuple[np.ndarray | None, str | None, list[str]]:
    """(basis, warning) as :func:`urdfcal.design.prediction.identifiable` gives them for the
    candidates' contact Jacobian J, and notes; when only the overall scale is unseen (no
    prismatic joint), the basis is the gauge of fit's scale constraint, with a note."""
    scale = design_scale_constraint(
        model, contact_kind=kind, probe=probe, planes=planes, points=points
    )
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
