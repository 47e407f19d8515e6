"""A seeded "true" tree of chains (:mod:`urdfcal.robot.tree`) and its measured rows.

Every actuated joint origin of every chain and each chain's last tool joint origin are
perturbed as :func:`urdfcal.simulate.truth.perturb_robot` does for one chain (the shared
trunk's once); the true robot is the input URDF with those origins, in a random
measurement frame. Rows are split between the tips in turn; an observer tree's rows of
tip k are configurations in which the observer sees tip k (:func:`tree_configs_in_view`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from urdfcal.robot.document import parse_document
from urdfcal.robot.export import edit_urdf
from urdfcal.robot.tree import Tree
from urdfcal.simulate.camera import View, configurations_in_view
from urdfcal.simulate.path_truth import perturb_chain
from urdfcal.simulate.truth import random_configs


@dataclass(frozen=True)
class TrueTree:
    """The true tree (its chains read from ``text``, the true URDF bytes), its new own
    origins by joint name and ``world_T_base`` (4, 4), m."""

    tree: Tree
    text: bytes
    origins: dict[str, np.ndarray]
    world_T_base: np.ndarray

    def world_T_tip(self, k: int, q: np.ndarray) -> np.ndarray:
        """(N, 4, 4) tip k's true pose in the measurement frame at q (N, n_k)."""
        return self.world_T_base @ self.tree.chains[k].fk(q)

    def rows_T_tip(self, q: np.ndarray, tip: np.ndarray) -> np.ndarray:
        """(N, 4, 4) the true pose in the measurement frame of each row's tip: q (N, n) the
        tree's joint columns (:attr:`Tree.joints`), ``tip`` (N,) the tip index of each row."""
        poses = np.zeros((len(q), 4, 4))
        for k in range(len(self.tree.tips)):
            rows = tip == k
            poses[rows] = self.world_T_tip(k, q[rows][:, self.tree.columns(k)])
        return poses


def perturb_tree(
    tree: Tree, rng: np.random.Generator, *, offset_mm: float = 2.0, angle_deg: float = 0.5
) -> TrueTree:
    """A random true tree: each chain perturbed by :func:`perturb_robot` (a joint on
    several chains keeps the first chain's perturbation), in one random world_T_base;
    an observer tree's paths by :func:`~urdfcal.simulate.path_truth.perturb_path` (every
    origin on them, world_T_base = I: the observer's frame)."""
    origins: dict[str, np.ndarray] = {}
    world_T_base = None
    for chain in tree.chains:
        truth = perturb_chain(chain, rng, offset_mm=offset_mm, angle_deg=angle_deg)
        for name, origin in truth.origins.items():
            origins.setdefault(name, origin)
        world_T_base = truth.world_T_base if world_T_base is None else world_T_base
    text = edit_urdf(tree.document.data, origins=origins)
    document = parse_document(text, tree.document.path)
    true_tree = replace(tree.reread(document), document=document)
    return TrueTree(true_tree, text, origins, world_T_base)


def tree_configs(
    tree: Tree, count: int, rng: np.random.Generator, margin: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` random configurations (count, joints) of all the tree's joints (its
    :attr:`Tree.joints` order) inside the limits, and the tip index (count,) of each row:
    the tips in turn."""
    chains = tree.chains
    q = np.zeros((count, len(tree.joints)))
    for k, chain in enumerate(chains):
        q[:, tree.columns(k)] = random_configs(chain, count, rng, margin)
    return q, np.arange(count) % len(chains)


def tree_configs_in_view(
    truth: Tree, count: int, rng: np.random.Generator, margin: float, view: View
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`tree_configs` of an observer tree whose row of tip k is a configuration (of
    every joint) in which the observer (a camera, its optical axis +z) sees tip k's frame
    in ``view`` on the ``truth`` (the true tree: chain k gives observer_T_tip, m). Raises
    UrdfcalError (one line) when too few random configurations are in view."""
    tip = np.arange(count) % len(truth.chains)
    q = np.zeros((count, len(truth.joints)))
    for k, chain in enumerate(truth.chains):
        columns = truth.columns(k)
        q[tip == k] = configurations_in_view(
            lambda n: tree_configs(truth, n, rng, margin)[0],
            lambda q: chain.fk(q[:, columns]),  # noqa: B023 (used within the iteration)
            int(np.count_nonzero(tip == k)),
            view,
            what=f"tip '{chain.tip}'",
        )
    return q, tip
