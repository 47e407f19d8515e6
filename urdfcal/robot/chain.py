"""Read the base→tip joint chain of a URDF (via yourdfpy, without meshes).

The chain reads ``base_T_tip(q) = O1 · M1(q1) · O2 · M2(q2) ··· On · Mn(qn) · O_tool``:
``Oi`` is joint i's ``<origin>`` with the fixed joints since the previous actuated joint
folded in on its left, ``Mi`` the rotation about (or translation along) the joint's unit
``<axis>`` in its child-link frame, and ``O_tool`` the fixed joints after the last actuated
joint. Lengths in metres, angles in radians.
"""

from __future__ import annotations

import difflib
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from lxml import etree

from urdfcal.errors import UrdfError
from urdfcal.robot.document import UrdfDocument, read_document
from urdfcal.robot.joints import JointNames

ACTUATED = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
#: Joint origins farther than this (m) are typos: no arm is 10 km long.
MAX_OFFSET = 1e4
#: Origin angles beyond this (rad) are typos or overflows.
MAX_ANGLE = 1e6
#: Joint limits beyond this (rad or m) overflow ranges (some URDFs write ±1e16 or ±3.4e38
#: for "no limit": those are accepted).
MAX_LIMIT = 1e300
#: Rows per block of :meth:`Chain.fk`.
FK_ROWS = 4096
URDF_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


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
    fixed_origins: tuple[np.ndarray, ...]  # their own <origin>s (4, 4), prefix = their product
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
class Chain(JointNames):
    """The actuated joints from ``base`` to ``tip`` and the fixed tool transform after them."""

    path: Path
    base: str
    tip: str
    joints: tuple[ChainJoint, ...]
    tool: np.ndarray  # (4, 4) last actuated child link -> tip link
    tool_joints: tuple[str, ...]  # the fixed joints folded into ``tool``, base to tip order
    tool_origins: tuple[np.ndarray, ...]  # their own <origin>s (4, 4)
    document: UrdfDocument | None = field(default=None, repr=False, compare=False)
    urdf: Any = field(default=None, repr=False, compare=False)  # its yourdfpy URDF, read once

    def reread(self, source: str | Path | UrdfDocument) -> Chain:
        """The same chain (base, tip) read from another URDF (a written one)."""
        return load_chain(source, base=self.base, tip=self.tip)

    def origin_entries(self) -> list[tuple[str, str, np.ndarray, np.ndarray | None]]:
        """(name, type, own nominal ``<origin>`` (4, 4), unit ``<axis>`` or None) per joint
        whose origin a calibration writes: actuated, then the fixed tool joints."""
        kinds = ["continuous" if j.continuous else j.type for j in self.joints]
        own = [(j.name, k, j.parent_T_joint, j.axis) for j, k in zip(self.joints, kinds)]
        return own + [(n, "fixed", o, None) for n, o in zip(self.tool_joints, self.tool_origins)]

    def fk(self, q: np.ndarray) -> np.ndarray:
        """base_T_tip (N, 4, 4) for joint values q (N, n), rad or m, FK_ROWS rows at a
        time with the rows last (see :func:`_rows_last_fk`)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        out = np.zeros((len(q), 4, 4))
        out[:, 3, 3] = 1.0
        for k in range(0, len(q), FK_ROWS):
            R, t = _rows_last_fk(self.joints, self.tool, q[k : k + FK_ROWS].T)
            out[k : k + FK_ROWS, :3, :3] = R.transpose(2, 0, 1)
            out[k : k + FK_ROWS, :3, 3] = t.T
        return out


def _rows_last_fk(
    joints: tuple[ChainJoint, ...], tool: np.ndarray, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """base_T_tip of joint values x (n, N) as R (3, 3, N) and t (3, N), every row's entry
    side by side: each joint's origin, then its motion, a turn by Rodrigues' formula
    (R·(I + sin x·K + (1 − cos x)·K²), K the axis's cross-product matrix) or a slide."""
    # contiguous, not a broadcast identity: einsum's results keep their operands' layout
    R = np.repeat(np.eye(3)[:, :, None], x.shape[1], axis=2)
    t = np.zeros((3, x.shape[1]))
    for i, joint in enumerate(joints):
        origin = joint.origin
        t = np.einsum("ajs,j->as", R, origin[:3, 3]) + t
        R = np.einsum("ajs,jk->aks", R, origin[:3, :3])
        if joint.prismatic:
            t += np.einsum("ajs,j->as", R, joint.axis) * x[i]
            continue
        a, b, c = joint.axis
        K = np.array([[0.0, -c, b], [c, 0.0, -a], [-b, a, 0.0]])
        R = (
            R
            + np.einsum("ajs,jk->aks", R, K) * np.sin(x[i])
            + np.einsum("ajs,jk->aks", R, K @ K) * (1.0 - np.cos(x[i]))
        )
    t = np.einsum("ajs,j->as", R, tool[:3, 3]) + t
    return np.einsum("ajs,jk->aks", R, tool[:3, :3]), t


def load_chain(
    source: str | Path | UrdfDocument, base: str | None = None, tip: str | None = None
) -> Chain:
    """Read the chain from ``base`` (default: the root link) to ``tip`` (default: the leaf
    link at the end of the path with the most actuated joints; an error lists the candidates
    when several tie). ``source``: a URDF file, or a document already read
    (:func:`urdfcal.robot.document.read_document`, e.g. an expanded xacro file)."""
    document = source if isinstance(source, UrdfDocument) else read_document(source)
    path = document.path
    _check_structure(document.root, path)
    urdf = load_yourdfpy(document)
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
    chain = f"{base} -> {tip}"  # for messages
    for joint in path_joints:
        origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)
        if joint.type == "fixed":
            pending = pending @ origin
            pending_names.append(joint.name)
            pending_origins.append(origin)
            continue
        actuated.append(
            _actuated(joint, origin, pending, pending_names, pending_origins, path, chain)
        )
        pending, pending_names, pending_origins = np.eye(4), [], []
    if not actuated:
        raise UrdfError(
            f"{path.name}: no actuated joint on the chain {base} -> {tip}; choose --base/--tip"
        )
    return Chain(
        path,
        base,
        tip,
        tuple(actuated),
        pending,
        tuple(pending_names),
        tuple(pending_origins),
        document,
        urdf,
    )


def _actuated(
    joint: Any,
    origin: np.ndarray,
    prefix: np.ndarray,
    fixed_before: list[str],
    fixed_origins: list[np.ndarray],
    path: Path,
    chain: str,
) -> ChainJoint:
    """The chain joint of an actuated yourdfpy ``joint`` (its ``origin`` (4, 4), m; after the
    fixed joints ``fixed_before`` whose origins multiply to ``prefix``), its type, axis and
    limits checked (``chain``: "base -> tip", for messages)."""
    if joint.type not in ACTUATED:
        raise UrdfError(
            f"{path.name}: joint '{joint.name}' on the chain {chain} is {joint.type}; "
            "only revolute, continuous, prismatic and fixed joints can be calibrated: "
            "choose a chain without it (--base/--tip)"
        )
    if joint.mimic is not None:
        raise UrdfError(
            f"{path.name}: joint '{joint.name}' on the chain {chain} mimics "
            f"'{joint.mimic.joint}'; calibrate a chain without mimic joints "
            "(choose --base/--tip)"
        )
    axis = np.array([1.0, 0.0, 0.0]) if joint.axis is None else np.asarray(joint.axis, float)
    with np.errstate(over="ignore"):
        norm = float(np.linalg.norm(axis))
    if np.isinf(norm):
        raise UrdfError(
            f"{path.name}: joint '{joint.name}' has an <axis> too long to normalise; "
            'give a unit vector, e.g. xyz="0 0 1"'
        )
    if not np.isfinite(norm) or norm < 1e-9:
        raise UrdfError(
            f"{path.name}: joint '{joint.name}' has a zero-length <axis> (xyz "
            f'{" ".join(f"{v:g}" for v in axis)}); give its direction, e.g. xyz="0 0 1"'
        )
    if joint.type == "prismatic" and abs(norm - 1.0) > 1e-9:
        # readers disagree on such an axis (yourdfpy moves q·axis, others q·axis/|axis|)
        raise UrdfError(
            f"{path.name}: prismatic joint '{joint.name}' has an <axis> of length "
            f"{norm:.6g}; URDF readers disagree on its meaning: write the unit vector "
            f'xyz="{" ".join(f"{v / norm:.9g}" for v in axis)}"'
        )
    limit = joint.limit
    continuous = joint.type == "continuous"
    # a <limit> without lower or upper means 0 there (URDF spec, as ROS's urdfdom reads it)
    lower = None if continuous or limit is None else float(limit.lower or 0.0)
    upper = None if continuous or limit is None else float(limit.upper or 0.0)
    if lower is not None and upper is not None and lower > upper:
        raise UrdfError(
            f"{path.name}: joint '{joint.name}' has <limit lower=\"{lower:g}\" "
            f'upper="{upper:g}">, lower above upper: swap them'
        )
    return ChainJoint(
        name=joint.name,
        type=ACTUATED[joint.type],
        continuous=continuous,
        axis=axis / norm,
        parent_T_joint=origin,
        prefix=prefix,
        fixed_before=tuple(fixed_before),
        fixed_origins=tuple(fixed_origins),
        parent=joint.parent,
        child=joint.child,
        lower=lower,
        upper=upper,
    )


def _check_structure(root: etree._Element, path: Path) -> None:
    """Names, types, numbers, links with two parents and loops: checked on the raw XML."""
    if not root.get("name"):
        raise UrdfError(f'{path.name}: the <robot> element has no name attribute; add name="..."')
    link_names = [link.get("name") for link in root.findall("link")]
    if not link_names:
        raise UrdfError(f"{path.name}: the robot has no <link> elements; not a complete URDF")
    if None in link_names or "" in link_names:
        line = root.findall("link")[[n or None for n in link_names].index(None)].sourceline
        raise UrdfError(f"{path.name}: line {line}: a <link> has no name attribute")
    known: set[str] = set()
    for name in link_names:
        if name in known:
            raise UrdfError(f"{path.name}: two links are named '{name}'; link names must be unique")
        known.add(name)
    seen: set[str] = set()
    for joint in root.findall("joint"):
        name = joint.get("name")
        if not name:
            raise UrdfError(
                f"{path.name}: line {joint.sourceline}: a <joint> has no name attribute"
            )
        if name in seen:
            raise UrdfError(
                f"{path.name}: two joints are named '{name}'; joint names must be unique"
            )
        seen.add(name)
        _check_joint(joint, path)
    parent_of: dict[str, str] = {}
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise UrdfError(
                f"{path.name}: joint '{joint.get('name')}' lacks a <parent link> or <child link>"
            )
        for role, link in (("parent", parent.get("link")), ("child", child.get("link"))):
            if link not in known:
                close = difflib.get_close_matches(link, link_names, n=3)
                hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
                raise UrdfError(
                    f"{path.name}: joint '{joint.get('name')}' has {role} link '{link}', "
                    f"but no <link> has that name{hint}"
                )
        c = child.get("link")
        if c in parent_of:
            raise UrdfError(f"{path.name}: link '{c}' has two parent joints; a URDF must be a tree")
        parent_of[c] = parent.get("link")
    done: set[str] = set()  # links known to lead up to a root: each link is walked once
    for start in parent_of:
        node, walk = start, set()
        while node in parent_of and node not in done:
            if node in walk:
                raise UrdfError(f"{path.name}: the joints form a loop through link '{node}'")
            walk.add(node)
            node = parent_of[node]
        done |= walk


def _check_joint(joint: etree._Element, path: Path) -> None:
    """A joint's type, and its <origin>, <axis> and <limit> numbers (3 finite numbers each)."""
    name, kind = joint.get("name"), joint.get("type")
    where = f"{path.name}: line {joint.sourceline}: joint '{name}'"
    if kind not in URDF_TYPES:
        close = difflib.get_close_matches(kind or "", URDF_TYPES, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        shown = "no type attribute" if kind is None else f"unknown type '{kind}'"
        raise UrdfError(f"{where} has {shown}{hint}; use one of {', '.join(URDF_TYPES)}")
    tags = [child.tag for child in joint]
    for tag in ("origin", "axis", "limit", "parent", "child", "mimic"):
        if tags.count(tag) > 1:
            raise UrdfError(f"{where} has {tags.count(tag)} <{tag}> elements; keep one")
    for tag, attributes in (("origin", ("xyz", "rpy")), ("axis", ("xyz",))):
        element = joint.find(tag)
        for attribute in attributes if element is not None else ():
            text = element.get(attribute)
            if text is None:
                if tag == "axis" and kind in ACTUATED:
                    raise UrdfError(
                        f'{where} has an <axis> without xyz; write <axis xyz="0 0 1"/> (the '
                        "joint's axis in its child link frame)"
                    )
                continue
            try:
                values = [float(word) for word in text.split()]
            except ValueError:
                values = []
            if len(values) != 3:
                raise UrdfError(
                    f'{where} has <{tag} {attribute}="{text}">, not 3 numbers: write 3 numbers '
                    "separated by spaces"
                )
            if not all(np.isfinite(values)):
                raise UrdfError(
                    f'{where} has <{tag} {attribute}="{text}"> with a non-finite number; '
                    "write finite numbers"
                )
            if attribute == "xyz" and tag == "origin" and max(map(abs, values)) > MAX_OFFSET:
                raise UrdfError(
                    f'{where} has <origin xyz="{text}">, more than {MAX_OFFSET:g} m: check the '
                    "value (URDF lengths are in metres)"
                )
            if attribute == "rpy" and max(map(abs, values)) > MAX_ANGLE:
                raise UrdfError(
                    f'{where} has <origin rpy="{text}">, more than {MAX_ANGLE:g} rad: check the '
                    "value (URDF angles are in radians)"
                )
    limit = joint.find("limit")
    for attribute in ("lower", "upper") if limit is not None else ():
        text = limit.get(attribute)
        if text is None:
            continue
        try:
            value = float(text)
        except ValueError:
            value = None
        if value is None or not np.isfinite(value):
            raise UrdfError(
                f'{where} has <limit {attribute}="{text}">, not a finite number: write the '
                "limit in rad or m (or make the joint continuous)"
            )
        if abs(value) > MAX_LIMIT:
            raise UrdfError(
                f'{where} has <limit {attribute}="{text}">, more than {MAX_LIMIT:g} (rad or m): '
                "check the value (or make the joint continuous)"
            )


def load_yourdfpy(document: UrdfDocument):
    """The yourdfpy ``URDF`` of the document's own bytes (no meshes, no scene)."""
    import yourdfpy

    path = document.path
    try:  # the document's own bytes: yourdfpy builds the tree the checks saw
        return yourdfpy.URDF.load(
            io.BytesIO(document.data),
            load_meshes=False,
            build_scene_graph=False,
            mesh_dir=str(path.parent),
        )
    except Exception as exc:  # yourdfpy raises assorted types on malformed files
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UrdfError(f"{path.name}: cannot be read as a URDF ({message})") from None


def _root_link(links: list[str], parent_joint: dict, path: Path) -> str:
    roots = [link for link in links if link not in parent_joint]
    if len(roots) != 1:
        shown = ", ".join(roots[:5]) + (f", ... ({len(roots) - 5} more)" if len(roots) > 5 else "")
        raise UrdfError(f"{path.name}: {len(roots)} root links ({shown}); pass --base")
    return roots[0]


def _check_link(name: str, links: list[str], role: str, path: Path) -> None:
    if name not in links:
        close = difflib.get_close_matches(name, links, n=3)
        hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
        raise UrdfError(f"{path.name}: no link named '{name}' for --{role}{hint}")


def ancestors(link: str, parent_joint: dict) -> list:
    """The yourdfpy joints from the root down to ``link`` (``parent_joint``: each link's
    joint to its parent, by child link name)."""
    out = []
    while link in parent_joint:
        joint = parent_joint[link]
        out.append(joint)
        link = joint.parent
    return out[::-1]


def _path(base: str, tip: str, parent_joint: dict, path: Path) -> list:
    joints = ancestors(tip, parent_joint)
    parents = [j.parent for j in joints]
    if base not in parents:
        swapped = tip in [j.parent for j in ancestors(base, parent_joint)]
        hint = " (--base and --tip swapped?)" if swapped else ""
        raise UrdfError(
            f"{path.name}: no chain from '{base}' down to '{tip}'; the tip must be a descendant "
            f"of the base{hint}"
        )
    return joints[parents.index(base) :]


def _default_tip(base: str, links: list[str], parent_joint: dict, path: Path) -> str:
    """The leaf below ``base`` at the end of the most actuated joints, never through a
    ``<mimic>`` joint or a joint that one follows (a gripper's fingers): those leaves are
    dropped, so the arm's end (e.g. a TCP link beside the fingers) is chosen. Ties are an
    error listing the candidates."""
    has_child = {j.parent for j in parent_joint.values()}
    leaders = {j.mimic.joint for j in parent_joint.values() if j.mimic is not None}
    best: list[str] = []
    best_count = 0
    excluded = ""
    gripper: list[str] = []
    for leaf in (link for link in links if link not in has_child):
        joints = ancestors(leaf, parent_joint)
        parents = [j.parent for j in joints]
        if base not in parents:
            continue
        joints = joints[parents.index(base) :]
        bad = [j for j in joints if j.mimic is not None or j.type not in (*ACTUATED, "fixed")]
        if bad:
            what = f"mimics '{bad[0].mimic.joint}'" if bad[0].mimic else f"is {bad[0].type}"
            excluded = excluded or f" (the chain to '{leaf}' has joint '{bad[0].name}' that {what})"
            continue
        if any(j.name in leaders for j in joints):
            gripper.append(leaf)
            continue
        count = sum(j.type in ACTUATED for j in joints)
        if count > best_count:
            best, best_count = [leaf], count
        elif count == best_count and count > 0:
            best.append(leaf)
    if not best and gripper:
        raise UrdfError(
            f"{path.name}: every chain below '{base}' runs through a joint that a <mimic> "
            f"follows (a gripper: {', '.join(gripper)}); pass --tip"
        )
    if not best and not excluded:
        raise UrdfError(
            f"{path.name}: no actuated joint below '{base}'; calibration needs revolute, "
            "continuous or prismatic joints: check --base"
        )
    if not best:
        raise UrdfError(
            f"{path.name}: no calibratable chain below '{base}'{excluded}; only revolute, "
            "continuous, prismatic and fixed joints without mimic can be calibrated: pass --tip"
        )
    if len(best) > 1:
        raise UrdfError(
            f"{path.name}: several tip links end a chain of {best_count} actuated joints "
            f"({', '.join(best)}); pass --tip"
        )
    return best[0]
