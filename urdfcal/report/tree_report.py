"""The report and the overlay of a fit of several tips (:mod:`urdfcal.identify.tree_calibrated`).

Per tip: its rows' residuals (train and test: RMS and largest, mm and deg), the corrections
of the joints on its chain (shift mm, turn deg of each new ``<origin>`` from nominal) and
the fitted parameters it owns with their stds (mm, deg). The shared joints appear under
every tip and once under ``joints``. :func:`check_tree` scores any URDF of the tree on
such rows, tip by tip, in the measurement frame given (``world_T_base``) or registered in
closed form on all tips' train rows at once (with each tip's targets for target data).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from urdfcal.data.tree_data import TreeData
from urdfcal.identify.registration import base_from_tip_poses
from urdfcal.identify.tree_export import TreeExport
from urdfcal.identify.tree_fit import TreeFit, register_tree
from urdfcal.model.gauge import origin_changes
from urdfcal.report.residuals import camera_summary
from urdfcal.robot.export import format_vector, origin_from_transform
from urdfcal.robot.observer_tree import ObserverTree
from urdfcal.robot.overlay import changed_joints, overlay_text
from urdfcal.robot.path import PathChain
from urdfcal.robot.tree import Tree


def residual_summary(model, data, targets: np.ndarray | None = None, axes: bool = False) -> dict:
    """RMS and largest 3-D position error (mm) and rotation error (deg) of ``data``'s rows
    predicted by ``model`` (measurement frame); for target data, of every seen target at
    ``targets`` (K, 3; tip frame, m). ``axes`` (an observer tree, whose measurement frame
    is the observer's): also ``camera_mm``, the position error per axis of that frame
    (``x``, ``y``, ``z``: mean, RMS, max of |error|, and ``total``, mm; as one camera's
    report gives it, :func:`urdfcal.report.residuals.camera_summary`)."""
    if not len(data.q):
        return {"rows": 0}
    T = model.fk(data.q)
    if targets is not None:
        rows, ks = np.nonzero(np.isfinite(data.points).all(axis=-1))
        at = np.einsum("sij,sj->si", T[rows, :3, :3], targets[ks]) + T[rows, :3, 3]
        position, angle = at - data.points[rows, ks], None
    elif data.poses is not None:
        position = T[:, :3, 3] - data.poses[:, :3, 3]
        relative = np.swapaxes(data.poses[:, :3, :3], 1, 2) @ T[:, :3, :3]
        angle = np.degrees(
            np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1) / 2, -1, 1))
        )
    else:
        position, angle = T[:, :3, 3] - data.points[:, 0], None
    error = np.linalg.norm(position, axis=1) * 1000.0
    out = {
        "rows": int(len(data.q)),
        "position_rms_mm": float(np.sqrt(np.mean(error**2))),
        "position_max_mm": float(np.max(error)),
    }
    if angle is not None:
        out["rotation_rms_deg"] = float(np.sqrt(np.mean(angle**2)))
        out["rotation_max_deg"] = float(np.max(angle))
    if axes:
        out["camera_mm"] = camera_summary(position)
    return out


def _corrections(tree: Tree, export: TreeExport) -> dict[str, dict]:
    """Every rewritten joint: its new origin (xyz m, rpy rad) and its shift (mm) and turn
    (deg) from the nominal one."""
    nominal = {}
    for chain in tree.chains:
        if isinstance(chain, PathChain):  # an observer's path: every joint's own origin
            nominal.update({name: origin for name, _, origin, _ in chain.origin_entries()})
            continue
        for joint in chain.joints:
            nominal[joint.name] = joint.parent_T_joint
        for name, origin in zip(chain.tool_joints, chain.tool_origins, strict=True):
            nominal[name] = origin
    out = {}
    for name, origin in export.origins.items():
        shift, turn = origin_changes(nominal[name], origin)
        xyz, rpy = origin_from_transform(origin)
        out[name] = {
            "xyz": format_vector(xyz),
            "rpy": format_vector(rpy),
            "shift_mm": float(shift[0] * 1000.0),
            "turn_deg": float(np.degrees(turn[0])),
        }
        if name in export.axes:
            out[name]["axis"] = format_vector(export.axes[name])
    return out


def _parameters(fit: TreeFit, names: list[str]) -> dict[str, dict]:
    """The named parameters' values and stds (mm for lengths, deg for angles)."""
    out = {}
    for name in names:
        i = fit.names.index(name)
        angle = name.rsplit(".", 1)[-1].startswith("rot_")
        factor = np.degrees(1.0) if angle else 1000.0
        unit = "deg" if angle else "mm"
        out[name] = {
            f"value_{unit}": float(fit.theta[i] * factor),
            f"std_{unit}": float(fit.std[i] * factor),
        }
    return out


def tree_report(
    tree: Tree,
    fit: TreeFit,
    export: TreeExport,
    train,
    test,
    source: str,
) -> dict:
    """The JSON-ready report of a tree fit (see the module docstring)."""
    corrections = _corrections(tree, export)
    axes = isinstance(tree, ObserverTree)  # residuals in the observer's frame, per axis
    tips = {}
    for k, (tip, chain, model) in enumerate(zip(tree.tips, tree.chains, fit.models, strict=True)):
        joints = [*chain.names, *chain.tool_joints]
        owned = [n for n in fit.names if _owner(n, tree, k)]
        targets = fit.targets[k] if fit.targets else None
        tips[tip] = {
            "joints": list(chain.names),
            "train": residual_summary(model, train[k], targets, axes),
            "test": residual_summary(model, test[k], targets, axes),
            "corrections": {name: corrections[name] for name in joints if name in corrections},
            "parameters": _parameters(fit, owned),
            "export_check": {
                "max_position_mm": export.check[tip][0] * 1000.0,
                "max_rotation_deg": float(np.degrees(export.check[tip][1])),
            },
        }
        if tip in export.tip_T_measured:  # the estimated measured frame on the tip link, m
            tips[tip]["tip_T_measured"] = export.tip_T_measured[tip].tolist()
        if targets is not None:  # in the tip link's frame, mm
            ids = train[k].target_ids
            tips[tip]["targets"] = {i: format_vector(t * 1000.0) for i, t in zip(ids, targets)}
    return {
        "inputs": {"urdf": source, "data": None, "output": None},
        "tree": {
            "base": tree.base,
            "tips": list(tree.tips),
            "shared_joints": list(tree.chains[0].names[: tree.trunk]),
            "split_link": tree.split_link,
        },
        "world_T_base": export.world_T_base.tolist(),
        "sigma": _sigma_entry(fit, train[0].poses is not None),
        "parameters": {"count": len(fit.names), "rank": fit.rank, "condition": fit.condition},
        "converged": fit.converged,
        "tips": tips,
        "joints": corrections,
    }


def _owner(name: str, tree: Tree, k: int) -> bool:
    """Whether parameter ``name`` moves chain k (the shared ones move every chain)."""
    owner = name.rsplit(".", 1)[0]
    if owner == tree.tips[k]:
        return True
    if "@" in owner:
        return owner.split("@", 1)[1] == tree.tips[k]
    return owner == "base" or owner in tree.chains[k].names


def tree_overlay(tree: Tree, export: TreeExport, source: str) -> str:
    """The ``urdfcal`` overlay YAML (:mod:`urdfcal.robot.overlay`) of every joint the fit
    changed on any chain, and world_T_base."""
    joints: dict[str, dict[str, str]] = {}
    for chain in tree.chains:
        for name, entry in changed_joints(tree.document.data, export.text, chain).items():
            joints.setdefault(name, entry)
    xyz, rpy = origin_from_transform(export.world_T_base)
    overlay = {
        "urdfcal_overlay": 1,
        "provenance": {"source": source, "tips": list(tree.tips)},
        "world_T_base": {"xyz": format_vector(xyz), "rpy": format_vector(rpy)},
        "joints": joints,
    }
    return overlay_text(overlay, [f"urdfcal calibration of {', '.join(tree.tips)}"])


def check_tree(
    tree: Tree,
    measured: TreeData,
    world_T_base: np.ndarray | None = None,
    tip_T_measured: dict[str, np.ndarray] | None = None,
) -> dict:
    """Per tip, the residuals of its train and test rows predicted by the tree's URDF:
    ``{"world_T_base", "registered", "tips": {tip: {"train": summary, "test": summary}}}``
    (mm, deg; :func:`residual_summary`); the base is registered on all tips' train rows
    unless given (an observer tree's rows are in the observer link's frame: the identity,
    and each summary adds ``camera_mm``, per axis of that frame). Pose rows of a tip in
    ``tip_T_measured`` (4, 4), m, measure that frame on its tip link (a fit's
    ``--measured-frame estimate``)."""
    if world_T_base is None and isinstance(tree, ObserverTree):
        world_T_base = np.eye(4)
    count = len(tree.tips)
    train = [measured.of_tip(tree, k) for k in range(count)]
    tools = [
        np.eye(4) if tip not in (tip_T_measured or {}) else tip_T_measured[tip] for tip in tree.tips
    ]
    if tip_T_measured and measured.data.poses is not None:
        base = world_T_base
        if base is None:  # the SVD fit of the measured frames' poses on all tips' rows
            frames = [c.fk(d.q) @ X for c, d, X in zip(tree.chains, train, tools, strict=True)]
            poses = np.concatenate([d.poses for d in train])
            base = base_from_tip_poses(poses, np.concatenate(frames))
        targets: list = [None] * count
    else:
        base, targets = register_tree(tree, train, world_T_base)
    tips = {}
    for k, (tip, chain) in enumerate(zip(tree.tips, tree.chains, strict=True)):
        placed = _Placed(chain, base, tools[k])
        tips[tip] = {
            split: residual_summary(
                placed, measured.of_tip(tree, k, split), targets[k], isinstance(tree, ObserverTree)
            )
            for split in ("train", "test")
        }
    return {"world_T_base": base.tolist(), "registered": world_T_base is None, "tips": tips}


@dataclass(frozen=True)
class _Placed:
    """A chain placed in the measurement frame: ``fk`` is world_T_tip (N, 4, 4)."""

    chain: object
    world_T_base: np.ndarray
    tool: np.ndarray  # (4, 4) the measured frame on the tip link

    def fk(self, q: np.ndarray) -> np.ndarray:
        return self.world_T_base @ self.chain.fk(q) @ self.tool


def _sigma_entry(fit: TreeFit, pose: bool) -> dict:
    """The report's ``sigma``: ``position_mm`` (with a std per axis of the observer frame,
    the RMS of the three), whether the stds were ``estimated``, ``orientation_deg`` (pose
    rows) and with a std per axis ``sigma_mm_camera`` (x, y, z, mm, as one camera's report
    names them)."""
    position = np.array(fit.sigma[:-1] if pose else fit.sigma) * 1000.0
    rms = float(position[0]) if len(position) == 1 else float(np.sqrt(np.mean(position**2)))
    sigma: dict = {"position_mm": rms, "estimated": fit.sigma_estimated}
    if pose:
        sigma["orientation_deg"] = float(np.degrees(fit.sigma[-1]))
    if len(position) == 3:
        sigma["sigma_mm_camera"] = dict(zip("xyz", map(float, position), strict=True))
    return sigma
