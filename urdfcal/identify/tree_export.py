"""A fitted tree (:mod:`urdfcal.identify.tree_fit`) written into one URDF.

The trunk is written first: the chain base → split link with the fitted base and trunk
links and, as its tool, the nominal last link Vm (the split link's frame seen from trunk
joint frame m), through :func:`urdfcal.model.cpc.urdf_from_cpc`. That fixes the split link's
frame; each branch is then the chain split link → tip whose base is the identity and whose
first link is ``Vm_nominal⁻¹ · Vm⁽ᵏ⁾``, written the same way (its first joint's origin, the
branch's mount, is calibrated). Without a trunk, each chain is written from the base with
the first chain's world_T_base. Every chain's FK in the written bytes is then checked
against its model (:func:`urdfcal.identify.calibrate.verify_urdf`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from urdfcal.identify.tree_path_export import path_tree_origins
from urdfcal.identify.verify import verify_urdf
from urdfcal.model.cpc import CpcModel, UrdfOrigins, urdf_from_cpc
from urdfcal.model.spatial import invert_transforms
from urdfcal.robot.document import parse_document
from urdfcal.robot.export import edit_urdf
from urdfcal.robot.observer_tree import ObserverTree
from urdfcal.robot.tree import Tree


@dataclass(frozen=True)
class TreeExport:
    """The written URDF ``text`` (bytes), every new joint ``origins`` (4, 4) and ``axes``
    (3,) by joint name, ``world_T_base`` (4, 4), the measurement frame's pose of the base
    link, the FK check per tip (max position error m, max rotation error rad) and, for an
    estimated measured frame, each tip's ``tip_T_measured`` (4, 4), m."""

    text: bytes
    origins: dict[str, np.ndarray]
    axes: dict[str, np.ndarray]
    world_T_base: np.ndarray
    check: dict[str, tuple[float, float]]
    tip_T_measured: dict[str, np.ndarray] = field(default_factory=dict)


def tree_origins(
    tree: Tree,
    models: tuple[CpcModel, ...],
    *,
    pose: bool,
    world_T_base: np.ndarray | None,
    tools: dict[str, np.ndarray] | None = None,
    hold_tool: bool = False,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
    """New origins and axes of every calibrated joint of the tree, and world_T_base: the
    given one (joint 1's origin then is calibrated), else the one the trunk (or the first
    chain) absorbs. ``tools`` (given: the models' tips are estimated measured frames)
    receives each tip's tip_T_measured; the tool joints then keep their origins.
    ``hold_tool``: each branch's tool joints kept nominal where the fit allows (the UR
    layout, :func:`~urdfcal.model.cpc.urdf_from_cpc`)."""
    origins: dict[str, np.ndarray] = {}
    axes: dict[str, np.ndarray] = {}
    estimate = tools is not None
    m = tree.trunk
    branch_base = world_T_base
    if m:
        trunk, nominal_last = _trunk_model(tree, models[0])
        written = urdf_from_cpc(trunk, tree.trunk_chain(), world_T_base=world_T_base)
        _collect(written, origins, axes)
        world_T_base, branch_base = written.world_T_base, np.eye(4)
    for k, model in enumerate(models):
        chain = tree.branch_chain(k) if m else tree.chains[k]
        if m:
            model = _branch_model(model, m, nominal_last)
        written = urdf_from_cpc(
            model,
            chain,
            hold_last_link=not pose,
            world_T_base=branch_base,
            measured_frame=estimate,
            hold_tool=hold_tool,
        )
        _collect(written, origins, axes)
        if tools is not None:
            tools[tree.tips[k]] = written.tip_T_measured
        if not m and branch_base is None:
            world_T_base = branch_base = written.world_T_base
    return origins, axes, world_T_base


def _collect(written: UrdfOrigins, origins: dict, axes: dict) -> None:
    origins.update(written.origins)
    axes.update(written.axes)


def _trunk_model(tree: Tree, first: CpcModel) -> tuple[CpcModel, np.ndarray]:
    """The CPC model of the chain base → split link at the fitted trunk of ``first`` (chain
    0's model), and its last link: the nominal split-link frame in trunk joint frame m."""
    m = tree.trunk
    nominal = CpcModel.from_chain(tree.trunk_chain()).with_signs(first.signs[:m])
    last = nominal.links[m - 1]
    links = np.concatenate([first.links[: m - 1], last[None]])
    return replace(nominal, world_T_joint1=first.world_T_joint1, links=links), last


def _branch_model(model: CpcModel, m: int, nominal_last: np.ndarray) -> CpcModel:
    """Chain k's model past the trunk, in the split link's frame."""
    return CpcModel(
        joint_names=model.joint_names[m:],
        prismatic=model.prismatic[m:],
        signs=model.signs[m:],
        world_T_joint1=invert_transforms(nominal_last) @ model.links[m - 1],
        links=model.links[m:],
        tip_on_last_joint=model.tip_on_last_joint,
    )


def export_tree(
    tree: Tree,
    models: tuple[CpcModel, ...],
    q: list[np.ndarray],
    *,
    pose: bool,
    world_T_base: np.ndarray | None = None,
    estimate: bool = False,
    hold_tool: bool = False,
) -> TreeExport:
    """The input URDF with every calibrated joint of the tree rewritten (every other byte
    kept), checked by FK on every chain at its rows ``q[k]`` (N_k, n_k) (through each tip's
    tip_T_measured when ``estimate``: the models' tips are estimated measured frames;
    ``hold_tool``: the UR layout's gauge, :func:`tree_origins`)."""
    tools: dict[str, np.ndarray] | None = {} if estimate else None
    if isinstance(tree, ObserverTree):  # the measurement frame is the observer link's
        base = np.eye(4)
        origins, axes = path_tree_origins(tree, models, pose=pose, tools=tools)
    else:
        origins, axes, base = tree_origins(
            tree, models, pose=pose, world_T_base=world_T_base, tools=tools, hold_tool=hold_tool
        )
    text = edit_urdf(tree.document.data, origins=origins, axes=axes)
    document = parse_document(text, tree.document.path)
    tools = tools or {}
    check = {
        tip: verify_urdf(document, chain, base, model, rows, tools.get(tip))
        for tip, chain, model, rows in zip(tree.tips, tree.chains, models, q, strict=True)
    }
    return TreeExport(text, origins, axes, base, check, tools)
