"""The calibration pipeline behind ``urdfcal fit``: choose the path, run the identifiers,
and check that a written URDF reproduces the identified model.

Paths: ``closed-form`` (Shih, Hung & Lin; full-pose data with per-joint groups),
``refine`` (least squares from the nominal URDF with its base fitted first), and ``auto``
(the closed form when the data allow it, then least squares from it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from urdfcal.chain import Chain, load_chain
from urdfcal.cpc import CpcModel, hold_tip_frame
from urdfcal.errors import IdentificationError
from urdfcal.frames import MEASURED_FRAMES
from urdfcal.identify.closed_form import ClosedFormResult, base_by_svd, identify_closed_form
from urdfcal.identify.least_squares import RefineResult, refine
from urdfcal.identify.registration import (
    base_and_targets_from_points,
    base_and_tool_from_poses,
    base_from_tip_points,
    targets_for_base,
    tool_from_poses,
)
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
    world_T_base: np.ndarray | None = None  # (4, 4) the known measurement frame, if given
    measured_frame: str = "tip"  # "estimate": the model's tip is a frame fixed to the tip link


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
    world_T_base: np.ndarray | None = None,
    measured_frame: str = "tip",
) -> Calibration:
    """Identify the chain from the train rows (a :class:`~urdfcal.measurements.Measurements`).

    Parameter combinations that the data leave undetermined are an IdentificationError
    unless ``allow_unidentifiable``: then they keep their starting (nominal or closed-form)
    values and the result lists them. ``progress`` receives one-line notes on long steps.
    ``world_T_base`` (4, 4), m: the known pose of the base link in the measurement frame
    (the nominal model uses it instead of a fitted base; the model's B stays free, and
    export writes it into joint 1's origin). ``measured_frame="estimate"``: the measured
    frame is an unknown frame fixed to the tip link (pose data only), fitted as the last
    link Vn, also where the tip link is the last joint's child."""
    if method not in METHODS:
        raise IdentificationError(f"unknown method '{method}'; choose one of {', '.join(METHODS)}")
    if measured_frame not in MEASURED_FRAMES:
        raise IdentificationError(
            f"unknown measured frame '{measured_frame}'; choose one of {', '.join(MEASURED_FRAMES)}"
        )
    estimate = measured_frame == "estimate"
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
            **known,
        )
    start = closed_form.model if closed_form is not None else guess
    refinement = refine(
        start,
        train,
        targets=guess_targets if closed_form is None else None,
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
        **known,
    )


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
    path: Path,
    chain: Chain,
    world_T_base: np.ndarray,
    model: CpcModel,
    q: np.ndarray,
    tip_T_measured: np.ndarray | None = None,
) -> tuple[float, float]:
    """Reload a written URDF (yourdfpy) and compare world_T_base · base_T_tip (·
    tip_T_measured, when given) with the model on rows q (N, n). Returns (max position
    error m, max rotation error rad); raises RuntimeError (an internal error) when either
    exceeds EXPORT_TOLERANCE."""
    written = load_chain(path, base=chain.base, tip=chain.tip)
    expected = model.fk(q)
    tool = np.eye(4) if tip_T_measured is None else tip_T_measured
    got = world_T_base @ written.fk(q) @ tool
    got_yourdfpy = world_T_base @ _yourdfpy_fk(path, written, q[: min(len(q), 8)]) @ tool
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
