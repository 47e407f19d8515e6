"""One observer link watching several tip links (issue 20): both grippers seen by one head
camera, ``--observer LINK --tip A --tip B``.

Chain k is the composite chain observer → common ancestor → tip k of
:mod:`urdfcal.robot.path` (a :class:`~urdfcal.robot.path.PathChain`: the observer's
joints crossed child to parent, with negated axes). The chains start with the same
joints (the observer's reversed head joints, and the actuated joints below the common
ancestor that the tips share, e.g. a torso yaw under two arms): those are the tree's
trunk (:class:`~urdfcal.robot.tree.Tree`), fitted once; the rest of chain k is its
branch. The measurements are in the observer link's own frame. Joints above every
common ancestor do not change what is measured and are left alone. Lengths in metres,
angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

from urdfcal.robot.document import UrdfDocument, read_document
from urdfcal.robot.path import PathChain, load_path
from urdfcal.robot.tree import Tree, check_branches, distinct_tips


@dataclass(frozen=True)
class ObserverTree(Tree):
    """A :class:`Tree` whose ``base`` is the observer link and whose ``chains`` are the
    composite :class:`PathChain` s observer → tip k."""

    @property
    def observer(self) -> str:
        """The observer link: the frame of the measurements."""
        return self.base

    @property
    def paths(self) -> tuple[PathChain, ...]:
        """The composite chains, observer → tip k."""
        return self.chains  # type: ignore[return-value]

    @property
    def above(self) -> tuple[str, ...]:
        """The actuated joints above every common ancestor (left alone), root first."""
        out: list[str] = []
        for chain in self.paths:
            out += [name for name in chain.above if name not in out]
        moving = set(self.joint_names)
        return tuple(name for name in out if name not in moving)

    @property
    def split_link(self) -> str:
        """The link where the branches part: the last trunk joint's child (its parent for
        a joint crossed child to parent), or the observer."""
        return self.chains[0].joints[self.trunk - 1].child if self.trunk else self.base

    def reread(self, source: str | Path | UrdfDocument) -> ObserverTree:
        """The same observer and tips read from another URDF (a written one)."""
        return load_observer_tree(source, self.observer, self.tips)

    def trunk_chain(self) -> NoReturn:
        """No chain from a base to the split link: the paths start at the observer."""
        raise NotImplementedError("an observer tree is written by its paths")

    def branch_chain(self, k: int) -> NoReturn:
        """No chain from the split link: the paths are written whole (tree_path_export)."""
        raise NotImplementedError("an observer tree is written by its paths")


def load_observer_tree(
    source: str | Path | UrdfDocument, observer: str, tips: tuple[str, ...] | list[str]
) -> ObserverTree:
    """The composite chains from ``observer`` to each of ``tips`` (two or more distinct
    links, none of them the observer). Raises :class:`UrdfError` with one line when a tip
    repeats, lies on the path to another tip or to the observer, or adds no actuated joint
    of its own below the joints the paths share."""
    document = source if isinstance(source, UrdfDocument) else read_document(source)
    tips = distinct_tips(document, tips)
    chains = tuple(load_path(document, observer, tip) for tip in tips)
    trunk = check_branches(document.path.name, chains)
    return ObserverTree(observer, tips, chains, trunk, document)
