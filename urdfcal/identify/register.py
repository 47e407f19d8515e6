"""Stage 1 of a tracker fit, register the nominal: the URDF's own kinematics with only the
base (and, for target data, the target offsets) fitted to the train rows. Frames: the
template's world is the base link; the fitted models' world is the measurement frame (m)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from urdfcal.identify.closed_form import base_by_svd
from urdfcal.identify.registration import (
    base_and_targets_from_points,
    base_and_tool_from_poses,
    base_from_tip_points,
    targets_for_base,
    tool_from_poses,
)
from urdfcal.identify.settings import FitSettings
from urdfcal.model.cpc import FK_ROWS, CpcModel
from urdfcal.model.spatial import invert_transforms
from urdfcal.robot.chain import Chain


@dataclass(frozen=True)
class Registered:
    """The nominal model registered to the rows. ``template``: the URDF's kinematics (world
    = base link; with an estimated measured frame its tip is a free link Vn); ``nominal`` /
    ``nominal_targets``: with the base (a known ``world_T_base`` as given) and the target
    offsets ((K, 3) tip frame, m, or None) fitted; ``guess`` / ``guess_targets``: the
    least squares' start, the same with a fitted base even when one is known (B is free
    either way, and a fitted one is the closer start should the given frame be off)."""

    template: CpcModel
    nominal: CpcModel
    nominal_targets: np.ndarray | None
    guess: CpcModel
    guess_targets: np.ndarray | None


def register_nominal(chain: Chain, train, settings: FitSettings) -> Registered:
    """The nominal model of ``chain`` registered to the tracker rows ``train``."""
    template = CpcModel.from_chain(chain)
    if settings.estimate:  # the measured frame is free: a link Vn like the others
        template = replace(template, tip_on_last_joint=False)
    known, estimate = settings.world_T_base, settings.estimate
    nominal, nominal_targets = nominal_with_base(template, train, known, estimate)
    guess, guess_targets = nominal, nominal_targets
    if known is not None:
        guess, guess_targets = nominal_with_base(template, train, None, estimate)
    return Registered(template, nominal, nominal_targets, guess, guess_targets)


def nominal_with_base(
    template: CpcModel, train, world_T_base: np.ndarray | None = None, estimate: bool = False
) -> tuple[CpcModel, np.ndarray | None]:
    """The nominal model with only the base (and, for target data, the target offsets)
    fitted to the train rows: the SVD base fit for poses, Kabsch for the tip origin,
    Gauss-Newton with minimum-norm steps for targets (an offset the data cannot tell from
    the base, as along the common axis of a planar arm, stays at the tip origin). A known
    ``world_T_base`` is used as it is (only target offsets are fitted); ``estimate`` fits
    the measured frame on the tip link too (pose data)."""
    if train.poses is not None and world_T_base is None and not estimate:
        joint1_T_tip = _joint1_T_tip(template, train.q)
        return replace(template, world_T_joint1=base_by_svd(train.poses, joint1_T_tip)), None
    base_T_tip = template.fk(train.q)  # the template's world is the base link
    if world_T_base is not None or estimate:
        return _nominal_in_known_frames(template, train, base_T_tip, world_T_base, estimate)
    if train.tip_point:
        seen = np.all(np.isfinite(train.points[:, 0]), axis=1)
        base = base_from_tip_points(train.points[seen, 0], base_T_tip[seen, :3, 3])
        return replace(template, world_T_joint1=base @ template.world_T_joint1), None
    world_T_base, targets = base_and_targets_from_points(train.points, base_T_tip)
    return replace(template, world_T_joint1=world_T_base @ template.world_T_joint1), targets


def _joint1_T_tip(template: CpcModel, q: np.ndarray) -> np.ndarray:
    """joint1_T_tip (N, 4, 4) of the template at q (N, n), FK_ROWS rows at a time (no second
    (N, 4, 4) array of base_T_tip)."""
    joint1_T_base = invert_transforms(template.world_T_joint1)
    out = np.empty((len(q), 4, 4))
    for k in range(0, len(q), FK_ROWS):
        out[k : k + FK_ROWS] = joint1_T_base @ template.fk(q[k : k + FK_ROWS])
    return out


def _nominal_in_known_frames(
    template: CpcModel,
    train,
    base_T_tip: np.ndarray,
    world_T_base: np.ndarray | None,
    estimate: bool,
) -> tuple[CpcModel, np.ndarray | None]:
    """:func:`nominal_with_base` with a known base or an estimated measured frame."""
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
