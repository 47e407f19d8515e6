"""The calibration pipeline behind ``urdfcal fit``: choose the path, run the identifiers,
and check that a written URDF reproduces the identified model.

Paths: ``closed-form`` (Shih, Hung & Lin; full-pose data with per-joint groups),
``refine`` (least squares from the nominal URDF with its base fitted first), and ``auto``
(the closed form when the data allow it, then least squares from it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np

from urdfcal.chain import Chain, load_chain
from urdfcal.cpc import CpcModel, hold_tip_frame
from urdfcal.errors import IdentificationError
from urdfcal.identify.closed_form import ClosedFormResult, base_by_svd, identify_closed_form
from urdfcal.identify.least_squares import RefineResult, refine
from urdfcal.identify.registration import base_and_targets_from_points, base_from_tip_points
from urdfcal.identify.tip_link import refine_tip_on_axis
from urdfcal.spatial import invert_transforms, rotvecs_from_rotations

METHODS = ("auto", "closed-form", "refine")
#: Largest difference allowed between a written URDF (with world_T_base) and the model.
EXPORT_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Calibration:
    """Everything ``fit`` identified. Models map joint values to world_T_tip (m, rad)."""

    nominal: CpcModel  # the URDF's own kinematics with the fitted base
    nominal_targets: np.ndarray | None  # (K, 3) tip frame, m, fitted with the nominal model
    model: CpcModel  # the calibrated model
    targets: np.ndarray | None
    path: str  # "closed-form", "closed-form+refine" or "refine"
    reason: str
    closed_form: ClosedFormResult | None
    refinement: RefineResult | None


def calibrate(
    chain: Chain,
    train,
    *,
    method: str = "auto",
    group_tol: float = 1e-5,
    sigma_mm: float | None = None,
    sigma_deg: float | None = None,
    loss: str = "linear",
    outlier_threshold: float = 3.0,
    allow_unidentifiable: bool = False,
    progress: Callable[[str], None] | None = None,
) -> Calibration:
    """Identify the chain from the train rows (a :class:`~urdfcal.measurements.Measurements`).

    Parameter combinations that the data leave undetermined are an IdentificationError
    unless ``allow_unidentifiable``: then they keep their starting (nominal or closed-form)
    values and the result lists them. ``progress`` receives one-line notes on long steps."""
    if method not in METHODS:
        raise IdentificationError(f"unknown method '{method}'; choose one of {', '.join(METHODS)}")
    if len(train.q) < 2:
        raise IdentificationError(
            f"{train.path}: {'only 1 train row' if len(train.q) else 'no train rows'}; "
            "calibration needs at least 2 (check the split column and --holdout)"
        )
    template = CpcModel.from_chain(chain)
    weights = dict(sigma_mm=sigma_mm, sigma_deg=sigma_deg, outlier_threshold=outlier_threshold)
    nominal, nominal_targets = _nominal_with_base(template, train)
    closed_form = None
    if train.poses is None:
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
            reason = f"closed form not possible ({exc}); least squares from the nominal URDF"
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
        )
    start = closed_form.model if closed_form is not None else nominal
    on_axis = start.tip_on_last_joint and train.poses is not None and not start.prismatic[-1]
    refinement = (partial(refine_tip_on_axis, tip=chain.tip) if on_axis else refine)(
        start,
        train,
        targets=nominal_targets if closed_form is None else None,
        loss=loss,
        progress=progress,
        **weights,
    )
    if refinement.rank < refinement.n_parameters and not allow_unidentifiable:
        missing = refinement.n_parameters - refinement.rank
        raise IdentificationError(
            f"the data do not determine {missing} parameter combination(s): "
            f"{'; '.join(refinement.unidentifiable)}; measure poses that move these joints "
            "(see `urdfcal plan`), or pass --allow-unidentifiable to keep them nominal"
        )
    model, targets = refinement.model, refinement.targets
    if train.poses is None:  # a plain x, y, z file measures the tip origin itself
        model, targets = hold_tip_frame(model, nominal, None if train.tip_point else targets)
    path = "closed-form+refine" if closed_form is not None else "refine"
    reason += "; then least squares over all train rows"
    return Calibration(
        nominal,
        nominal_targets,
        model,
        targets,
        path,
        reason,
        closed_form,
        refinement,
    )


def _nominal_with_base(template: CpcModel, train) -> tuple[CpcModel, np.ndarray | None]:
    """The nominal model with only the base (and, for target data, the target offsets)
    fitted to the train rows: the SVD base fit for poses, Kabsch for the tip origin,
    Gauss-Newton with minimum-norm steps for targets (an offset the data cannot tell from
    the base, as along the common axis of a planar arm, stays at the tip origin)."""
    base_T_tip = template.fk(train.q)  # the template's world is the base link
    if train.poses is not None:
        joint1_T_tip = invert_transforms(template.world_T_joint1) @ base_T_tip
        return replace(template, world_T_joint1=base_by_svd(train.poses, joint1_T_tip)), None
    if train.tip_point:
        seen = np.all(np.isfinite(train.points[:, 0]), axis=1)
        base = base_from_tip_points(train.points[seen, 0], base_T_tip[seen, :3, 3])
        return replace(template, world_T_joint1=base @ template.world_T_joint1), None
    world_T_base, targets = base_and_targets_from_points(train.points, base_T_tip)
    return replace(template, world_T_joint1=world_T_base @ template.world_T_joint1), targets


def verify_urdf(
    path: Path, chain: Chain, world_T_base: np.ndarray, model: CpcModel, q: np.ndarray
) -> tuple[float, float]:
    """Reload a written URDF (yourdfpy) and compare world_T_base · base_T_tip with the
    model on rows q (N, n). Returns (max position error m, max rotation error rad); raises
    RuntimeError (an internal error) when either exceeds EXPORT_TOLERANCE."""
    written = load_chain(path, base=chain.base, tip=chain.tip)
    expected = model.fk(q)
    got = world_T_base @ written.fk(q)
    got_yourdfpy = world_T_base @ _yourdfpy_fk(path, written, q[: min(len(q), 8)])
    position = max(
        float(np.max(np.abs(got[:, :3, 3] - expected[:, :3, 3]))),
        float(np.max(np.abs(got_yourdfpy[:, :3, 3] - expected[: len(got_yourdfpy), :3, 3]))),
    )
    relative = np.einsum("nji,njk->nik", got[:, :3, :3], expected[:, :3, :3])
    rotation = float(np.max(np.linalg.norm(rotvecs_from_rotations(relative), axis=1)))
    if not (position <= EXPORT_TOLERANCE and rotation <= EXPORT_TOLERANCE):  # NaN fails too
        raise RuntimeError(  # a bug, not bad input: exit status 1
            f"internal check failed: the written URDF differs from the identified model by "
            f"{position * 1000:.3g} mm / {np.degrees(rotation):.3g} deg (nothing was written)"
        )
    return position, rotation


def _yourdfpy_fk(path: Path, chain: Chain, q: np.ndarray) -> np.ndarray:
    """base_T_tip (N, 4, 4) from yourdfpy's own forward kinematics, row by row."""
    import yourdfpy

    urdf = yourdfpy.URDF.load(str(path), load_meshes=False)
    out = np.empty((len(q), 4, 4))
    for k, row in enumerate(q):
        urdf.update_cfg(dict(zip(chain.names, row, strict=True)))
        out[k] = urdf.get_transform(chain.tip, chain.base)
    return out
