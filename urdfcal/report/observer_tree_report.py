"""The report's ``observer`` entry and notes of an observer tree fit (``--observer LINK``
with several ``--tip``, :mod:`urdfcal.robot.observer_tree`): the paths, their common
ancestors, the reversed joints, what is left alone and the gauges."""

from __future__ import annotations

import numpy as np

from urdfcal.errors import MeasurementError, UrdfError
from urdfcal.robot.observer_tree import ObserverTree
from urdfcal.robot.tree import Tree


def observer_frame(tree: Tree, world_T_base: np.ndarray | None) -> np.ndarray | None:
    """The measurement frame's pose of the chains' base: the identity for an observer
    tree (the rows are in the observer link's own frame), ``world_T_base`` otherwise.
    MeasurementError when one is given with an observer; UrdfError when the observer is
    an actuated joint's child (its frame is that joint's: no fixed joint holds the
    calibrated sensor frame)."""
    if not isinstance(tree, ObserverTree):
        return world_T_base
    first = tree.paths[0]
    if not first.groups[0]:
        raise UrdfError(
            f"'{tree.observer}' is the child of joint '{first.joints[0].name}', so its frame "
            "is that joint's and cannot hold a calibrated sensor frame: measure in a link "
            "fixed below it (an optical frame)"
        )
    if world_T_base is not None:
        raise MeasurementError(
            "--world-T-base is for a world observer; with --observer the measurements are in "
            "the observer link's frame"
        )
    return np.eye(4)


def observer_tree_notes(tree: ObserverTree) -> list[str]:
    """What the paths leave alone (actuated joints above every common ancestor)."""
    if not tree.above:
        return []
    ancestors = sorted({chain.ancestor for chain in tree.paths})
    return [
        f"joint(s) {', '.join(tree.above)} above {', '.join(ancestors)} (shared by "
        f"'{tree.observer}' and the tips) do not change what is measured: left alone "
        "(nominal in the written URDF)"
    ]


def observer_tree_entry(tree: ObserverTree) -> dict:
    """The report's ``observer`` entry: per tip its path and common ancestor; the joints
    crossed child to parent, those left alone, and the gauges."""
    first = tree.paths[0]
    paths = {
        chain.tip: {
            "chain": f"{chain.base} -> {chain.ancestor} -> {chain.tip}",
            "common_ancestor": chain.ancestor,
            "joints": [name for name, *_ in chain.origin_entries()],
        }
        for chain in tree.paths
    }
    trunk = first.names[: tree.trunk]
    return {
        "observer": tree.observer,
        "tips": list(tree.tips),
        "paths": paths,
        "shared_joints": list(trunk),
        "reversed_joints": sorted({n for chain in tree.paths for n in chain.reversed}),
        "left_alone": list(tree.above),
        "gauge": (
            f"the path to '{first.tip}' is written as one observer chain (at each common "
            "ancestor the first joint below it towards the observer, or its fixed mount, "
            "takes the change); every other tip's first own joint origin takes its mount"
        ),
    }
