"""Several tips of one URDF tree: a shared trunk and one branch per tip.

A tree of tips ``t_1 … t_K`` below one ``base`` is read as K serial chains base → t_k
(:func:`urdfcal.robot.chain.load_chain`). Their first ``trunk`` actuated joints are the
same joints (the trunk, e.g. a torso under two arms); the rest of chain k is its branch.
The branch starts at the trunk's split link: the child link of the trunk's last actuated
joint (the base link when no actuated joint is shared). Fixed joints between the split
link and a branch's first actuated joint stay part of that branch's first joint origin.
Lengths in metres, angles in radians.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from urdfcal.errors import UrdfError
from urdfcal.robot.chain import Chain, ChainJoint, ancestors, load_chain
from urdfcal.robot.document import UrdfDocument, read_document


@dataclass(frozen=True)
class Tree:
    """The chains base → tip of several tips that share their first ``trunk`` joints.

    ``chains[k]`` runs from ``base`` to ``tips[k]``; ``joints`` are the actuated joints of
    all chains, each once, in the order trunk, then branch by branch (the CSV columns)."""

    base: str
    tips: tuple[str, ...]
    chains: tuple[Chain, ...]
    trunk: int
    document: UrdfDocument

    @property
    def joints(self) -> tuple[ChainJoint, ...]:
        out = list(self.chains[0].joints[: self.trunk])
        for chain in self.chains:
            out += chain.joints[self.trunk :]
        return tuple(out)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(joint.name for joint in self.joints)

    @property
    def split_link(self) -> str:
        """The link where the branches part: the last trunk joint's child, or the base."""
        return self.chains[0].joints[self.trunk - 1].child if self.trunk else self.base

    def columns(self, k: int) -> np.ndarray:
        """(n_k,) indices into :attr:`joints` of chain k's joints, in chain order."""
        names = self.joint_names
        return np.array([names.index(name) for name in self.chains[k].names], dtype=int)

    def trunk_chain(self) -> Chain | None:
        """The chain base → split link (the trunk's joints), None without a trunk."""
        if not self.trunk:
            return None
        return load_chain(self.document, base=self.base, tip=self.split_link)

    def branch_chain(self, k: int) -> Chain:
        """The chain split link → tip k (branch k's own joints)."""
        return load_chain(self.document, base=self.split_link, tip=self.tips[k])

    def reread(self, source: str | Path | UrdfDocument) -> Tree:
        """The same base and tips read from another URDF (a written or true one)."""
        return load_tree(source, self.base, self.tips)


def load_tree(
    source: str | Path | UrdfDocument, base: str | None, tips: tuple[str, ...] | list[str]
) -> Tree:
    """Read the chains from ``base`` (default: the root link) to each of ``tips`` (two or
    more distinct links). Raises :class:`UrdfError` when a tip repeats, lies on the path to
    another tip, or adds no actuated joint of its own below the joints the tips share."""
    document = source if isinstance(source, UrdfDocument) else read_document(source)
    tips = distinct_tips(document, tips)
    chains = tuple(load_chain(document, base=base, tip=tip) for tip in tips)
    trunk = check_branches(document.path.name, chains)
    return Tree(chains[0].base, tips, chains, trunk, document)


def distinct_tips(document: UrdfDocument, tips: Iterable[str]) -> tuple[str, ...]:
    """``tips`` as a tuple: two or more (ValueError), none repeated (UrdfError, one line)."""
    tips = tuple(tips)
    if len(tips) < 2:
        raise ValueError("a tree needs two or more tips")
    repeated = sorted({tip for tip in tips if tips.count(tip) > 1})
    if repeated:
        raise UrdfError(
            f"{document.path.name}: --tip {repeated[0]} is given twice; name each tip once"
        )
    return tips


def check_branches(name: str, chains: tuple[Chain, ...]) -> int:
    """How many leading actuated joints ``chains`` (from one base, one per tip) share.
    Raises :class:`UrdfError` (one line, naming URDF file ``name``) when a tip lies on the
    URDF path from the base to another tip, or adds no actuated joint of its own below
    the shared ones: then its chain is no branch."""
    base = chains[0].base
    for a in chains:
        for b in chains:
            if a is not b and a.tip in path_links(b):
                raise UrdfError(
                    f"{name}: tip '{a.tip}' lies on the chain from '{base}' to tip '{b.tip}'; "
                    "give tips on separate branches (or fit that chain alone)"
                )
    trunk = shared_joints(chains)
    for chain in chains:
        if chain.n == trunk:
            raise UrdfError(
                f"{name}: tip '{chain.tip}' adds no actuated joint below the joints the chains "
                f"from '{base}' share ({', '.join(chain.names)}); give tips on separate branches"
            )
    return trunk


def path_links(chain: Chain) -> set[str]:
    """Every link of the URDF tree on the path from ``chain.base`` up to the deepest link
    it shares with ``chain.tip`` and down to the tip, but the tip itself (for a chain read
    base to tip: the base and every link below it on the way)."""
    assert chain.urdf is not None
    parent_joint = {joint.child: joint for joint in chain.urdf.robot.joints}
    up, down = (
        [*(joint.parent for joint in ancestors(link, parent_joint)), link]  # root first
        for link in (chain.base, chain.tip)
    )
    ancestor = [link for link in down if link in up][-1]
    return (set(up) ^ set(down) | {ancestor}) - {chain.tip}


def shared_joints(chains: tuple[Chain, ...]) -> int:
    """How many leading actuated joints all chains share."""
    count = 0
    for joints in zip(*(chain.joints for chain in chains)):
        if any(j.name != joints[0].name for j in joints):
            break
        count += 1
    return count
