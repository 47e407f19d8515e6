"""The composite chain from an observer link to a tip link (issue 20): a camera on one
chain of a URDF tree watching a target on another.

The measurement ``observer_T_tip(q)`` runs from the observer link up to the deepest link
that the observer and the tip share (the *ancestor*) and down to the tip. A joint on the
observer's side is traversed child to parent: ``inv(o M(q)) = M(−q)·inv(o)`` with ``o``
its own ``<origin>`` and ``M`` its motion, and ``M(−q)`` about (along) the axis ``a`` is
``M(q)`` about (along) ``−a``. So the whole path is one serial chain in the form of
:class:`~urdfcal.robot.chain.Chain` (``O1 M1(q1) ··· On Mn(qn) O_tool``) whose reversed
joints have negated axes and their origins on the other side of the motion. Each ``Oi``
(and ``O_tool``) is a product of *elements*: joint ``<origin>``s (fixed or actuated) on
the path, each used as it is (traversed parent to child) or inverted. Joints above the
ancestor do not change the measurement and are not on the chain. Lengths in m, angles rad.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from urdfcal.errors import UrdfError
from urdfcal.model.spatial import invert_transforms
from urdfcal.robot.chain import (
    ACTUATED,
    Chain,
    ChainJoint,
    _check_structure,
    ancestors,
    load_chain,
    load_yourdfpy,
)
from urdfcal.robot.document import UrdfDocument, read_document


@dataclass(frozen=True)
class Element:
    """One joint ``<origin>`` on the path: ``joint`` its URDF name, ``inverse`` whether
    the path crosses it child to parent (the observer's side), ``origin`` (4, 4) its own
    nominal ``<origin>`` (parent link to child link at q = 0, m)."""

    joint: str
    inverse: bool
    origin: np.ndarray

    @property
    def transform(self) -> np.ndarray:
        """What the element contributes to the chain's product (4, 4)."""
        return invert_transforms(self.origin) if self.inverse else self.origin


@dataclass(frozen=True)
class PathChain(Chain):
    """A :class:`Chain` from ``base`` = the observer link to ``tip`` through ``ancestor``.

    ``groups`` holds, per actuated joint of the chain and then for the tool, the elements
    whose product is that joint's ``Oi`` (its ``parent_T_joint``; its ``prefix`` is the
    identity) or ``O_tool``; ``reversed`` names the actuated joints crossed child to parent;
    ``above`` the actuated joints above the ancestor, which the chain leaves alone.
    """

    ancestor: str = ""
    groups: tuple[tuple[Element, ...], ...] = ()
    reversed: tuple[str, ...] = ()
    above: tuple[str, ...] = ()

    @property
    def observer(self) -> str:
        """The observer link: the frame of the measurements."""
        return self.base

    def reread(self, source: str | Path | UrdfDocument) -> PathChain:
        """The same path read from another URDF (a written one)."""
        return load_path(source, self.observer, self.tip)

    def origin_entries(self) -> list[tuple[str, str, np.ndarray, np.ndarray | None]]:
        """Per URDF joint on the path (observer to tip order): (name, type, own nominal
        ``<origin>`` (4, 4), its URDF unit ``<axis>`` or None for a fixed joint)."""
        moving = {j.name: j for j in self.joints}
        out = []
        for element in (e for group in self.groups for e in group):
            joint = moving.get(element.joint)
            if joint is None:
                out.append((element.joint, "fixed", element.origin, None))
                continue
            kind = "continuous" if joint.continuous else joint.type
            axis = -joint.axis if joint.name in self.reversed else joint.axis
            out.append((joint.name, kind, element.origin, axis))
        return out


def load_path(source: str | Path | UrdfDocument, observer: str, tip: str) -> PathChain:
    """The composite chain from ``observer`` to ``tip`` (both links of the URDF, the tip
    not the observer). Raises :class:`UrdfError` with one line."""
    document = source if isinstance(source, UrdfDocument) else read_document(source)
    name = document.path.name
    _check_structure(document.root, document.path)
    urdf = load_yourdfpy(document)
    parent_joint = {j.child: j for j in urdf.robot.joints}
    links = {link.name for link in urdf.robot.links}
    for role, link in (("observer", observer), ("tip", tip)):
        if link not in links:
            raise UrdfError(f"{name}: no link named '{link}' for --{role}")
    if observer == tip:
        raise UrdfError(f"{name}: --observer and --tip are the same link '{tip}'")
    up, down = ancestors(observer, parent_joint), ancestors(tip, parent_joint)
    shared = 0
    while shared < min(len(up), len(down)) and up[shared] is down[shared]:
        shared += 1
    root_up = up[0].parent if up else observer
    root_down = down[0].parent if down else tip
    if root_up != root_down:
        raise UrdfError(
            f"{name}: links '{observer}' and '{tip}' hang from different roots "
            f"({root_up}, {root_down}); they share no link"
        )
    ancestor = up[shared - 1].child if shared else root_up
    up_path, down_path = up[shared:], down[shared:]
    actuated = {j.name: j for j in _actuated(document, ancestor, observer, up_path)} | {
        j.name: j for j in _actuated(document, ancestor, tip, down_path)
    }
    elements: list[tuple[Element, ChainJoint | None]] = []
    for joint in reversed(up_path):  # observer up to the ancestor: motion, then inv(origin)
        if joint.name in actuated:
            elements.append((None, _reversed(actuated[joint.name])))  # type: ignore[arg-type]
        elements.append((Element(joint.name, True, _origin(joint)), None))
    for joint in down_path:  # ancestor down to the tip: origin, then motion
        elements.append((Element(joint.name, False, _origin(joint)), None))
        if joint.name in actuated:
            elements.append((None, actuated[joint.name]))  # type: ignore[arg-type]
    above = tuple(j.name for j in up[:shared] if j.type in ACTUATED)
    crossed = tuple(j.name for j in reversed(up_path) if j.name in actuated)
    return _assemble(document, (observer, tip, ancestor), elements, crossed, above, urdf)


def _assemble(document, links, elements, crossed, above, urdf) -> PathChain:
    """The chain of the ordered (element, None) / (None, joint) sequence; ``links``:
    (observer, tip, ancestor)."""
    observer, tip, ancestor = links
    joints: list[ChainJoint] = []
    groups: list[tuple[Element, ...]] = []
    pending: list[Element] = []
    for element, joint in elements:
        if element is not None:
            pending.append(element)
            continue
        groups.append(tuple(pending))
        joints.append(
            ChainJoint(
                name=joint.name,
                type=joint.type,
                continuous=joint.continuous,
                axis=joint.axis,
                parent_T_joint=_product(pending),
                prefix=np.eye(4),
                fixed_before=(),
                fixed_origins=(),
                parent=joint.parent,
                child=joint.child,
                lower=joint.lower,
                upper=joint.upper,
            )
        )
        pending = []
    groups.append(tuple(pending))
    if not joints:
        raise UrdfError(f"{document.path.name}: no actuated joint between '{observer}' and '{tip}'")
    return PathChain(
        path=document.path,
        base=observer,
        tip=tip,
        joints=tuple(joints),
        tool=_product(pending),
        tool_joints=tuple(_tool_name(e) for e in pending),
        tool_origins=tuple(e.transform for e in pending),
        document=document,
        urdf=urdf,
        ancestor=ancestor,
        groups=tuple(groups),
        reversed=crossed,
        above=above,
    )


def _tool_name(element: Element) -> str:
    """The name a tool element is listed by: its joint's, marked when inverted."""
    return f"{element.joint} (reversed)" if element.inverse else element.joint


def _origin(joint) -> np.ndarray:
    return np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)


def _actuated(document: UrdfDocument, ancestor: str, link: str, path: list) -> tuple:
    """The checked :class:`ChainJoint`s from the ancestor down to ``link`` (those of
    :func:`load_chain`, which refuses floating, planar and mimic joints); () when the
    path has only fixed joints (an error for any other type)."""
    for joint in path:
        if joint.type not in (*ACTUATED, "fixed"):
            raise UrdfError(
                f"{document.path.name}: joint '{joint.name}' between '{ancestor}' and "
                f"'{link}' is {joint.type}; only revolute, continuous, prismatic and fixed "
                "joints can be calibrated"
            )
    if not any(j.type in ACTUATED for j in path):
        return ()
    return load_chain(document, base=ancestor, tip=link).joints


def _reversed(joint: ChainJoint) -> ChainJoint:
    """``joint`` crossed child to parent: ``M(−q)`` about ``a`` is ``M(q)`` about ``−a``;
    its parent and child links swap (the chain's direction)."""
    return ChainJoint(
        name=joint.name,
        type=joint.type,
        continuous=joint.continuous,
        axis=-joint.axis,
        parent_T_joint=np.eye(4),
        prefix=np.eye(4),
        fixed_before=(),
        fixed_origins=(),
        parent=joint.child,
        child=joint.parent,
        lower=joint.lower,
        upper=joint.upper,
    )


def _product(elements: list[Element] | tuple[Element, ...]) -> np.ndarray:
    out = np.eye(4)
    for element in elements:
        out = out @ element.transform
    return out


def root_link(chain: Chain) -> str:
    """The root link of the URDF tree the chain was read from."""
    assert chain.urdf is not None
    children = {joint.child for joint in chain.urdf.robot.joints}
    return next(link.name for link in chain.urdf.robot.links if link.name not in children)
