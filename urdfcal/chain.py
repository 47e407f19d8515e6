"""Read the base→tip joint chain of a URDF (via yourdfpy, without meshes).

The chain reads ``base_T_tip(q) = O1 · M1(q1) · O2 · M2(q2) ··· On · Mn(qn) · O_tool``:
``Oi`` is joint i's ``<origin>`` with the fixed joints since the previous actuated joint
folded in on its left, ``Mi`` the rotation about (or translation along) the joint's unit
``<axis>`` in its child-link frame, and ``O_tool`` the fixed joints after the last actuated
joint. Lengths in metres, angles in radians.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lxml import etree

from urdfcal.errors import UrdfError
from urdfcal.spatial import axis_motions

ACTUATED = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}


@dataclass(frozen=True)
class ChainJoint:
    """One actuated joint on the chain.

    ``axis`` (3,) is the unit axis in the child-link frame; ``parent_T_joint`` (4, 4) the
    joint's own ``<origin>``; ``prefix`` (4, 4) the product of the origins of the fixed
    joints ``fixed_before`` between the previous actuated joint's child link (or the base
    link) and this joint's parent link.
    """

    name: str
    type: str  # "revolute" (also continuous) or "prismatic"
    continuous: bool
    axis: np.ndarray
    parent_T_joint: np.ndarray
    prefix: np.ndarray
    fixed_before: tuple[str, ...]
    parent: str
    child: str
    lower: float | None
    upper: float | None

    @property
    def origin(self) -> np.ndarray:
        """O_i (4, 4): previous actuated child link (or base) to this joint's frame at q = 0."""
        return self.prefix @ self.parent_T_joint

    @property
    def prismatic(self) -> bool:
        return self.type == "prismatic"


@dataclass(frozen=True)
class Chain:
    """The actuated joints from ``base`` to ``tip`` and the fixed tool transform after them."""

    path: Path
    base: str
    tip: str
    joints: tuple[ChainJoint, ...]
    tool: np.ndarray  # (4, 4) last actuated child link -> tip link
    tool_joints: tuple[str, ...]  # the fixed joints folded into ``tool``, base to tip order
    tool_origins: tuple[np.ndarray, ...]  # their own <origin>s (4, 4)

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def n(self) -> int:
        return len(self.joints)

    def fk(self, q: np.ndarray) -> np.ndarray:
        """base_T_tip (N, 4, 4) for joint values q (N, n), rad or m."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        out = np.broadcast_to(np.eye(4), (q.shape[0], 4, 4))
        for i, joint in enumerate(self.joints):
            out = out @ joint.origin @ axis_motions(joint.axis, joint.prismatic, q[:, i])
        return out @ self.tool


def load_chain(path: str | Path, base: str | None = None, tip: str | None = None) -> Chain:
    """Read the chain from ``base`` (default: the root link) to ``tip`` (default: the leaf
    link at the end of the path with the most actuated joints; an error lists the candidates
    when several tie)."""
    path = Path(path)
    root = _parse_xml(path)
    _check_structure(root, path)
    urdf = _load_yourdfpy(path)
    parent_joint = {j.child: j for j in urdf.robot.joints}
    links = [link.name for link in urdf.robot.links]
    base = base if base is not None else _root_link(links, parent_joint, path)
    _check_link(base, links, "base", path)
    if tip is None:
        tip = _default_tip(base, links, parent_joint, path)
    _check_link(tip, links, "tip", path)
    path_joints = _path(base, tip, parent_joint, path)
    actuated: list[ChainJoint] = []
    pending = np.eye(4)
    pending_names: list[str] = []
    pending_origins: list[np.ndarray] = []
    for joint in path_joints:
        origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)
        if joint.type == "fixed":
            pending = pending @ origin
            pending_names.append(joint.name)
            pending_origins.append(origin)
            continue
        if joint.type not in ACTUATED:
            raise UrdfError(
                f"{path.name}: joint '{joint.name}' on the chain {base} -> {tip} is {joint.type}; "
                "only revolute, continuous, prismatic and fixed joints can be calibrated"
            )
        if joint.mimic is not None:
            raise UrdfError(
                f"{path.name}: joint '{joint.name}' on the chain {base} -> {tip} mimics "
                f"'{joint.mimic.joint}'; calibrate a chain without mimic joints (choose --base/--tip)"
            )
        axis = np.array([1.0, 0.0, 0.0]) if joint.axis is None else np.asarray(joint.axis, float)
        norm = float(np.linalg.norm(axis))
        if not np.isfinite(norm) or norm < 1e-9:
            raise UrdfError(f"{path.name}: joint '{joint.name}' has a zero-length <axis>")
        limit = joint.limit
        continuous = joint.type == "continuous"
        lower = None if continuous or limit is None or limit.lower is None else float(limit.lower)
        upper = None if continuous or limit is None or limit.upper is None else float(limit.upper)
        if lower is not None and upper is not None and lower >= upper:
            lower = upper = None  # an unset <limit lower="0" upper="0">: no range to check
        actuated.append(
            ChainJoint(
                name=joint.name,
                type=ACTUATED[joint.type],
                continuous=continuous,
                axis=axis / norm,
                parent_T_joint=origin,
                prefix=pending,
                fixed_before=tuple(pending_names),
                parent=joint.parent,
                child=joint.child,
                lower=lower,
                upper=upper,
            )
        )
        pending, pending_names, pending_origins = np.eye(4), [], []
    if not actuated:
        raise UrdfError(
            f"{path.name}: no actuated joint on the chain {base} -> {tip}; choose --base/--tip"
        )
    return Chain(
        path, base, tip, tuple(actuated), pending, tuple(pending_names), tuple(pending_origins)
    )


def _parse_xml(path: Path) -> etree._Element:
    if not path.is_file():
        raise UrdfError(f"{path}: no such file")
    try:
        root = etree.parse(str(path), etree.XMLParser(resolve_entities=False)).getroot()
    except etree.XMLSyntaxError as exc:
        raise UrdfError(f"{path.name}: not well-formed XML ({exc.msg}, line {exc.lineno})") from None
    except OSError as exc:
        raise UrdfError(f"{path}: cannot be read ({exc})") from None
    # generated URDFs often keep xmlns:xacro; only xacro elements or ${...} mean "not expanded"
    if any(
        isinstance(el.tag, str)
        and ("xacro" in el.tag or any("${" in v for v in el.attrib.values()))
        for el in root.iter()
    ):
        raise UrdfError(
            f"{path.name}: is a xacro file; expand it first: xacro {path.name} > robot.urdf"
        )
    if root.tag != "robot":
        raise UrdfError(f"{path.name}: root element is <{root.tag}>, not <robot>: not a URDF")
    return root


def _check_structure(root: etree._Element, path: Path) -> None:
    """Duplicate names, links with two parents and loops: checked on the raw XML."""
    seen: set[str] = set()
    for joint in root.findall("joint"):
        name = joint.get("name")
        if name in seen:
            raise UrdfError(f"{path.name}: two joints are named '{name}'; joint names must be unique")
        seen.add(name)
    link_names = [link.get("name") for link in root.findall("link")]
    dupes = sorted({n for n in link_names if link_names.count(n) > 1})
    if dupes:
        raise UrdfError(f"{path.name}: two links are named '{dupes[0]}'; link names must be unique")
    parent_of: dict[str, str] = {}
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise UrdfError(
                f"{path.name}: joint '{joint.get('name')}' lacks a <parent link> or <child link>"
            )
        c = child.get("link")
        if c in parent_of:
            raise UrdfError(
                f"{path.name}: link '{c}' has two parent joints; a URDF must be a tree"
            )
        parent_of[c] = parent.get("link")
    for start in parent_of:
        node, visited = start, set()
        while node in parent_of:
            if node in visited:
                raise UrdfError(f"{path.name}: the joints form a loop through link '{node}'")
            visited.add(node)
            node = parent_of[node]


def _load_yourdfpy(path: Path):
    import yourdfpy

    try:
        return yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=False)
    except Exception as exc:  # yourdfpy raises assorted types on malformed files
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UrdfError(f"{path.name}: cannot be read as a URDF ({message})") from None


def _root_link(links: list[str], parent_joint: dict, path: Path) -> str:
    roots = [link for link in links if link not in parent_joint]
    if len(roots) != 1:
        raise UrdfError(f"{path.name}: {len(roots)} root links ({', '.join(roots)}); pass --base")
    return roots[0]


def _check_link(name: str, links: list[str], role: str, path: Path) -> None:
    if name not in links:
        close = difflib.get_close_matches(name, links, n=3)
        hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
        raise UrdfError(f"{path.name}: no link named '{name}' for --{role}{hint}")


def _ancestors(link: str, parent_joint: dict) -> list:
    """Joints from the root down to ``link``."""
    out = []
    while link in parent_joint:
        joint = parent_joint[link]
        out.append(joint)
        link = joint.parent
    return out[::-1]


def _path(base: str, tip: str, parent_joint: dict, path: Path) -> list:
    joints = _ancestors(tip, parent_joint)
    parents = [j.parent for j in joints]
    if base not in parents:
        raise UrdfError(
            f"{path.name}: no chain from '{base}' down to '{tip}'; the tip must be a descendant "
            "of the base"
        )
    return joints[parents.index(base) :]


def _default_tip(base: str, links: list[str], parent_joint: dict, path: Path) -> str:
    has_child = {j.parent for j in parent_joint.values()}
    best: list[str] = []
    best_count = 0
    for leaf in (link for link in links if link not in has_child):
        joints = _ancestors(leaf, parent_joint)
        parents = [j.parent for j in joints]
        if base not in parents:
            continue
        joints = joints[parents.index(base) :]
        if any(j.mimic is not None or j.type not in (*ACTUATED, "fixed") for j in joints):
            continue
        count = sum(j.type in ACTUATED for j in joints)
        if count > best_count:
            best, best_count = [leaf], count
        elif count == best_count and count > 0:
            best.append(leaf)
    if not best:
        raise UrdfError(f"{path.name}: no calibratable chain below '{base}'; pass --tip")
    if len(best) > 1:
        raise UrdfError(
            f"{path.name}: several tip links end a chain of {best_count} actuated joints "
            f"({', '.join(best)}); pass --tip"
        )
    return best[0]
