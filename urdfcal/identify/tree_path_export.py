"""A fitted observer tree (:mod:`urdfcal.robot.observer_tree`) written into one URDF.

The first tip's composite chain is written as one observer → tip chain is
(:func:`urdfcal.model.cpc.urdf_from_cpc`, then :func:`urdfcal.robot.export_path
.path_origins`): the camera mount, the head's reversed joints (the gauge at the common
ancestor taken by the observer's side), the shared joints below the ancestor, the first
branch and its target. That fixes the URDF frame after the trunk's last joint; every other
branch is then the chain from that frame to its tip, whose base is the fitted link from
the trunk's last joint frame to the branch's first one, written the same way with every
origin the earlier paths decided kept (its own first joint origin takes its mount).
With estimated measured frames (``--measured-frame estimate``) every path's tool joints
keep their origins and each tip's measured frame is returned as its ``tip_T_measured``.
Frames: the measurement frame is the observer link's (world_T_base = identity); origins
are parent link to child link at q = 0 (m, rad).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from urdfcal.model.cpc import CpcModel, UrdfOrigins, urdf_from_cpc
from urdfcal.model.spatial import invert_transforms
from urdfcal.robot.export_path import path_origins
from urdfcal.robot.observer_tree import ObserverTree
from urdfcal.robot.path import PathChain


def path_tree_origins(
    tree: ObserverTree,
    models: tuple[CpcModel, ...],
    *,
    pose: bool,
    tools: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """New own origins and axes of every calibrated joint of every path, each once.
    ``tools`` (given: the models' tips are estimated measured frames) receives each tip's
    tip_T_measured (4, 4), m; the tool joints then keep their origins."""
    m, first = tree.trunk, tree.paths[0]
    estimate = tools is not None
    options = {"hold_last_link": not pose, "world_T_base": np.eye(4), "measured_frame": estimate}
    written = urdf_from_cpc(models[0], first, **options)
    if tools is not None:
        tools[first.tip] = written.tip_T_measured
    frame = _trunk_frame(first, models[0], written, m)
    mine = path_origins(first, written)
    origins, axes = dict(mine.origins), dict(mine.axes)
    decided = _decided(first, origins)
    for chain, model in zip(tree.paths[1:], models[1:], strict=True):
        branch = _branch_chain(chain, m)
        sub = _branch_model(model, m, frame)
        written = urdf_from_cpc(sub, branch, **options)
        if tools is not None:
            tools[chain.tip] = written.tip_T_measured
        mine = path_origins(branch, written, fixed=decided)
        origins.update(mine.origins)
        axes.update(mine.axes)
        decided.update(_decided(chain, origins))
    return origins, axes


def _decided(chain: PathChain, origins: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every joint origin on ``chain``'s path: its written one, else its nominal one."""
    out = {}
    for element in (e for group in chain.groups for e in group):
        out[element.joint] = origins.get(element.joint, element.origin)
    return out


def _trunk_frame(chain: PathChain, model: CpcModel, written: UrdfOrigins, m: int) -> np.ndarray:
    """(4, 4) the model's joint frame m (after its motion) in the written URDF's frame
    after the trunk's last joint (the identity without a trunk): constant in q, as the
    two differ by turns about and slides along joint m's axis only."""
    if not m:
        return np.eye(4)
    urdf = np.eye(4)
    for joint in chain.joints[:m]:
        urdf = urdf @ written.origins[joint.name]
    cpc = model.world_T_joint1.copy()
    for link in model.links[: m - 1]:
        cpc = cpc @ link
    return invert_transforms(urdf) @ cpc


def _branch_chain(chain: PathChain, m: int) -> PathChain:
    """``chain`` past its first ``m`` (shared) joints: from the URDF frame after joint m."""
    return replace(chain, joints=chain.joints[m:], groups=chain.groups[m:])


def _branch_model(model: CpcModel, m: int, frame: np.ndarray) -> CpcModel:
    """Chain k's model past the trunk, in the URDF frame after the trunk's last joint."""
    if not m:
        return model
    return CpcModel(
        joint_names=model.joint_names[m:],
        prismatic=model.prismatic[m:],
        signs=model.signs[m:],
        world_T_joint1=frame @ model.links[m - 1],
        links=model.links[m:],
        tip_on_last_joint=model.tip_on_last_joint,
    )
