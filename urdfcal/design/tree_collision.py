"""Collisions of a tree of tips (``plan --tip A --tip B --avoid-collisions``).

A tree row measures one tip, but the robot stands in one configuration of all its joints:
the collision model moves every link by every actuated joint of the tree
(:attr:`urdfcal.robot.tree.Tree.joints`, the CSV's columns; the other joints of the URDF at
0 or the limit nearest to it). Tip k's candidates are whole-tree configurations: chain k's
joints drawn as for that chain alone (uniformly, or with the observer aimed at tip k,
:mod:`urdfcal.design.aim`), the other branches' joints uniformly inside their limits less
the margin; a candidate is kept when the whole robot is free (and tip k in view). The cell
(floor, keep-out boxes) is in the tree's base frame, or the root link's for an observer
tree (as ``plan --observer`` for one tip). Joint values rad or m, lengths m.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from urdfcal.design.aim import aimed_configs, observer_sampler
from urdfcal.design.collision import SAMPLES, Cell, CollisionModel, JointSet, load_collision_model
from urdfcal.design.free_poses import Sampler
from urdfcal.design.view import FieldOfView, in_view
from urdfcal.errors import MeasurementError
from urdfcal.robot.path import PathChain, root_link
from urdfcal.robot.tree import Tree
from urdfcal.simulate.truth import random_configs

__all__ = ["check_tree_rows", "load_tree_collision_model", "tree_joint_set", "tree_sampler"]


def tree_joint_set(tree: Tree) -> JointSet:
    """Every actuated joint of ``tree`` in its column order, the cell in the base frame (the
    root link's for an observer tree, whose base is the observer)."""
    chain = tree.chains[0]
    base = root_link(chain) if isinstance(chain, PathChain) else tree.base
    return JointSet(tree.document.path, base, tree.joints, tree.document, chain.urdf)


def load_tree_collision_model(
    tree: Tree,
    *,
    cell: Cell | None = None,
    packages: dict[str, Path] | None = None,
    ignore_missing_meshes: bool = False,
    samples: int = SAMPLES,
) -> CollisionModel:
    """The collision model of the tree's URDF document moved by all of the tree's joints
    in ``cell`` (default: none)
    (:func:`urdfcal.design.collision.load_collision_model`, the same errors)."""
    return load_collision_model(
        tree_joint_set(tree),
        cell=Cell() if cell is None else cell,
        packages=packages,
        ignore_missing_meshes=ignore_missing_meshes,
        samples=samples,
    )


def tree_sampler(
    tree: Tree, k: int, collision: CollisionModel, view: FieldOfView | None
) -> Sampler:
    """How tip k's candidates are drawn and kept: whole-tree configurations (N, J) over
    :attr:`Tree.joints` (see the module docstring), kept when ``collision`` finds them free
    and, with ``view``, tip k is in it."""
    chain, columns = tree.chains[k], tree.columns(k)
    joints = collision.chain

    def draw(_: object, count: int, rng: np.random.Generator, margin: float) -> np.ndarray:
        q = random_configs(joints, count, rng, margin)  # type: ignore[arg-type]
        if view is not None:
            assert isinstance(chain, PathChain)
            q[:, columns] = aimed_configs(chain, view, count, rng, margin)
        return q

    if view is None:
        return Sampler(
            accept=collision.free,
            draw=draw,
            drawn="random configurations of every joint of the tree within the joint limits",
            short="random configurations of the whole tree",
        )
    assert isinstance(chain, PathChain)
    accept = in_view(lambda q: chain.fk(q[:, columns]), view, collision.free)
    return replace(observer_sampler(chain, view, collision.free), accept=accept, draw=draw)


def check_tree_rows(
    tree: Tree, path: str | Path, collision: CollisionModel
) -> tuple[list[int], list[list[str]]]:
    """``plan --check ROWS.csv`` for a tree: the file line of each row of a configurations
    file over :attr:`Tree.joints` (rad and m, as ``plan`` writes it; its ``tip`` and
    ``split`` columns, if any, ignored) and what collides in it
    (:meth:`CollisionModel.collisions`). Every joint must be given: an empty cell is an
    error (MeasurementError) naming it."""
    from urdfcal.data.joint_table import read_joint_table
    from urdfcal.data.tree_data import TIP_COLUMN

    table = read_joint_table(
        str(path),
        tree.joints,
        "rad",
        "m",
        measurements=False,
        text_columns=("split", TIP_COLUMN),
        optional=frozenset(tree.joint_names),
    )
    q, lines = table[3], [int(line) for line in table[2]]
    if np.isnan(q).any():
        row, column = np.argwhere(np.isnan(q))[0]
        raise MeasurementError(
            f"{path}: line {lines[row]}, column '{tree.joint_names[column]}' is empty: the "
            "collision check needs every joint of the tree (plan --avoid-collisions writes them)"
        )
    hits: list[list[str]] = []
    for start in range(0, len(q), 100):
        hits += collision.collisions(q[start : start + 100])
    return lines, hits
