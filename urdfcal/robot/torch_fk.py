"""Forward kinematics of a URDF's base→tip chain through pytorch-kinematics, in float64.

An independent second opinion on :mod:`urdfcal.robot.chain`: the URDF document (the one
:func:`urdfcal.robot.document.read_document` read, so both see the same elements) is walked with
lxml (not yourdfpy), the base→tip path is copied into a minimal URDF (only its links and the
``<parent>``, ``<child>``, ``<origin>``, ``<axis>`` and ``<limit>`` of its joints), that copy
is parsed by pytorch-kinematics' own URDF parser, and its frames are built in float64 with
pytorch-kinematics' classes (``Frame``, ``Joint``, ``Transform3d``,
``quaternion_from_euler``, ``Chain``); its batched FK kernel does the rest.

The frames form a serial chain already, so they go into a ``Chain``, not a ``SerialChain``
(whose constructor deep-copies every ancestor's subtree: quadratic, and recursive beyond
Python's default limit at ~170 joints). ``Chain``'s own walks are recursive too: they run
under a raised recursion limit, restored afterwards, for chains up to
:data:`MAX_TORCH_LINKS` links; longer ones are refused with a clear error.

Why not ``pytorch_kinematics.build_serial_chain_from_urdf``: in pytorch-kinematics 0.10.0
it converts origins and axes to float32 while parsing (``.to(torch.float64)`` afterwards
does not bring the lost digits back: FK differs by ~1e-7 m), it treats a missing
``<axis>`` as z (the URDF spec says x), it ignores ``<mimic>``, and it raises KeyError on
floating or planar joints anywhere in the file. Here a missing ``<axis>`` is x, and a
mimic, floating or planar joint on the chain is a :class:`~urdfcal.errors.UrdfError`
(off the chain, they are dropped with the rest of the tree).

torch is imported inside the functions, so importing this module is cheap.

:func:`second_opinion` is ``check``'s use of it: pytorch-kinematics computes every row up
to :data:`SECOND_OPINION_ROWS` rows; beyond, a seeded sample of that many rows (each
joint's smallest and largest value among them) checks urdfcal's own FK, which then gives
every row (a reader that sees another robot differs on almost every configuration, so the
sample finds it; torch's FK costs about 6 µs a row, five times urdfcal's).
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from lxml import etree

from urdfcal.errors import UrdfError
from urdfcal.robot.document import UrdfDocument, read_document

__all__ = [
    "MAX_TORCH_LINKS",
    "SecondOpinion",
    "TorchChain",
    "second_opinion",
    "torch_chain",
    "torch_fk",
]

#: Rows per batched forward-kinematics call: small enough for the cache (8192 rows take
#: 0.6x the CPU time of 65536 on the 2-core machine, 300 000 rows of the PUMA 560).
BATCH_ROWS = 8192

_SUPPORTED = ("revolute", "continuous", "prismatic", "fixed")
#: Longest chain (joints, fixed ones included) handed to pytorch-kinematics: building its
#: ``Chain`` costs time quadratic in the links (about 3 s for 300 on the 2-core machine).
MAX_TORCH_LINKS = 500
#: Rows whose FK pytorch-kinematics computes in a second opinion at most (a seeded sample
#: beyond); and the rows per block of its comparison with urdfcal's FK.
SECOND_OPINION_ROWS = 65536
#: urdfcal's own FK and pytorch-kinematics' may differ by rounding only (m).
FK_AGREEMENT = 1e-9


@dataclass(frozen=True)
class TorchChain:
    """A float64 ``pytorch_kinematics.Chain`` of the frames from ``base`` to ``tip``.

    ``joint_names``: the actuated joints on the chain, base to tip: the column order of
    the joint values ``q`` that :meth:`fk` takes.
    """

    serial: Any  # pytorch_kinematics.Chain (float64, CPU) holding only the serial chain
    base: str
    tip: str
    joint_names: tuple[str, ...]

    def fk(self, q: np.ndarray) -> np.ndarray:
        """base_T_tip (N, 4, 4), float64, m, for joint values q (N, n), rad or m, in
        ``joint_names`` order; one batched call per BATCH_ROWS rows (pytorch-kinematics
        keeps several (N, 4, 4) tensors per joint), on one torch thread (its small batched
        products run 2x slower on 2 threads while other processes keep the cores busy)."""
        import torch

        q = np.asarray(q, dtype=np.float64)
        q = q.reshape(1, -1) if q.ndim == 1 else q
        if q.ndim != 2 or q.shape[1] != len(self.joint_names):
            raise ValueError(
                f"q has shape {q.shape}; expected (N, {len(self.joint_names)}) for the joints "
                f"{', '.join(self.joint_names)}"
            )
        if len(q) == 0:
            return np.empty((0, 4, 4))
        out = np.empty((len(q), 4, 4))
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        with (
            torch.no_grad(),
            _recursion_limit(len(self.serial.get_frame_names())),
            _restored_threads(threads),
        ):
            tip = self.serial.get_frame_indices(self.tip)
            for start in range(0, len(q), BATCH_ROWS):
                th = torch.as_tensor(q[start : start + BATCH_ROWS], dtype=torch.float64)
                frames = self.serial.forward_kinematics(th, frame_indices=tip)
                out[start : start + BATCH_ROWS] = frames[self.tip].get_matrix().detach().numpy()
        return out


@contextlib.contextmanager
def _restored_threads(threads: int) -> Iterator[None]:
    """torch's intra-op threads set back to ``threads`` on leaving."""
    import torch

    try:
        yield
    finally:
        torch.set_num_threads(threads)


def torch_chain(source: str | Path | UrdfDocument, base: str, tip: str) -> TorchChain:
    """The chain ``base`` → ``tip`` of a URDF (a file, or a document already read) as a
    float64 pytorch-kinematics chain.

    Raises :class:`UrdfError` when the file cannot be read, a link is missing, ``tip``
    is not below ``base``, a joint on the chain is mimic, floating or planar, or the chain
    has more than :data:`MAX_TORCH_LINKS` joints.
    """
    document = source if isinstance(source, UrdfDocument) else read_document(source)
    path, root = document.path, document.root
    joints = _path_joints(root, base, tip, path)
    pruned = _pruned_urdf(root, base, joints)
    return _build(pruned, base, tip, path)


def torch_fk(source: str | Path | UrdfDocument, base: str, tip: str, q: np.ndarray) -> np.ndarray:
    """base_T_tip (N, 4, 4), float64, m: FK of the URDF's chain ``base`` → ``tip`` through
    pytorch-kinematics for joint values q (N, n), rad or m, columns in chain order (the
    actuated joints from base to tip, as :func:`urdfcal.robot.chain.load_chain` orders them)."""
    return torch_chain(source, base, tip).fk(q)


@dataclass(frozen=True)
class SecondOpinion:
    """base_T_tip (N, 4, 4) of every row, m; ``difference``: the largest entry (m) of
    |pytorch-kinematics − urdfcal's FK| over the ``rows`` rows pytorch-kinematics computed
    (all of them, or a seeded sample); ``by_torch``: whether base_T_tip is
    pytorch-kinematics' (every row computed, or the two disagree beyond FK_AGREEMENT) or
    urdfcal's."""

    base_T_tip: np.ndarray
    difference: float
    rows: int
    by_torch: bool


def second_opinion(
    chain: Any, q: np.ndarray, seed: int = 0, fk: Callable[[np.ndarray], np.ndarray] | None = None
) -> SecondOpinion:
    """The FK of ``chain`` (a :class:`~urdfcal.robot.chain.Chain` read from a document) at
    joint values q (N, n), rad or m, with pytorch-kinematics' opinion (``fk``: its FK of
    rows, (M, n) to (M, 4, 4); default the chain's base→tip by :func:`torch_chain`): on
    every row up to SECOND_OPINION_ROWS rows, else on a ``seed``-ed sample of that many
    (each joint's extreme rows among them) beside urdfcal's FK of every row; all rows by
    pytorch-kinematics when the two disagree beyond FK_AGREEMENT."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if fk is None:
        fk = torch_chain(chain.document, chain.base, chain.tip).fk
    if len(q) <= SECOND_OPINION_ROWS:
        base_T_tip = fk(q)
        return SecondOpinion(base_T_tip, _largest_difference(base_T_tip, chain, q), len(q), True)
    extremes = np.unique(np.concatenate([np.argmin(q, axis=0), np.argmax(q, axis=0)]))
    others = np.setdiff1d(np.arange(len(q)), extremes, assume_unique=True)
    drawn = np.random.default_rng(seed).choice(
        others, SECOND_OPINION_ROWS - len(extremes), replace=False
    )
    rows = np.sort(np.concatenate([extremes, drawn]))
    base_T_tip = chain.fk(q)
    difference = float(np.max(np.abs(fk(q[rows]) - base_T_tip[rows])))  # NaN stays NaN
    if difference > FK_AGREEMENT:
        return SecondOpinion(fk(q), difference, len(rows), True)
    return SecondOpinion(base_T_tip, difference, len(rows), False)


def _largest_difference(base_T_tip: np.ndarray, chain: Any, q: np.ndarray) -> float:
    """The largest entry (m) of |base_T_tip − urdfcal's FK of q|, by blocks of
    SECOND_OPINION_ROWS rows (no (N, 4, 4) temporaries)."""
    largest = np.float64(0.0)  # np.maximum: a NaN stays
    for k in range(0, len(q), SECOND_OPINION_ROWS):
        rows = slice(k, k + SECOND_OPINION_ROWS)
        largest = np.maximum(largest, np.max(np.abs(base_T_tip[rows] - chain.fk(q[rows]))))
    return float(largest)


# --- reading and pruning the URDF --------------------------------------------------------


def _path_joints(root: etree._Element, base: str, tip: str, path: Path) -> list[etree._Element]:
    """The <joint> elements from ``base`` down to ``tip``, in that order."""
    links = {link.get("name") for link in root.findall("link")}
    for name, role in ((base, "base"), (tip, "tip")):
        if name not in links:
            raise UrdfError(f"{path.name}: no link named '{name}' for --{role}")
    parent_joint: dict[str, etree._Element] = {}
    for joint in root.findall("joint"):
        child = joint.find("child")
        if child is None or joint.find("parent") is None:
            raise UrdfError(
                f"{path.name}: joint '{joint.get('name')}' lacks a <parent link> or <child link>"
            )
        name = child.get("link")
        if name in parent_joint:
            raise UrdfError(
                f"{path.name}: link '{name}' has two parent joints; a URDF must be a tree"
            )
        parent_joint[name] = joint
    chain: list[etree._Element] = []
    link = tip
    while link != base:
        joint = parent_joint.get(link)
        if joint is None or len(chain) > len(parent_joint):
            raise UrdfError(
                f"{path.name}: no chain from '{base}' down to '{tip}'; the tip must be a "
                "descendant of the base"
            )
        chain.append(joint)
        link = joint.find("parent").get("link")
    chain.reverse()
    if len(chain) > MAX_TORCH_LINKS:
        raise UrdfError(
            f"{path.name}: the chain {base} -> {tip} has {len(chain)} joints; pytorch-kinematics "
            f"builds chains of at most {MAX_TORCH_LINKS} here (its builder is recursive and "
            "quadratic): choose a shorter chain (--base/--tip)"
        )
    for joint in chain:
        kind = joint.get("type")
        if kind not in _SUPPORTED:
            raise UrdfError(
                f"{path.name}: joint '{joint.get('name')}' on the chain {base} -> {tip} is "
                f"{kind}; only revolute, continuous, prismatic and fixed joints are supported"
            )
        if kind != "fixed" and joint.find("mimic") is not None:
            raise UrdfError(
                f"{path.name}: joint '{joint.get('name')}' on the chain {base} -> {tip} is a "
                "<mimic> joint; choose a chain without mimic joints (--base/--tip)"
            )
    return chain


def _pruned_urdf(root: etree._Element, base: str, joints: list[etree._Element]) -> bytes:
    """A minimal URDF holding only the chain: bare links, and per joint its parent, child,
    origin (xyz, rpy), axis (written out; x when missing, as the URDF spec says) and limit."""
    robot = etree.Element("robot", name=root.get("name") or "robot")
    etree.SubElement(robot, "link", name=base)
    for joint in joints:
        etree.SubElement(robot, "link", name=joint.find("child").get("link"))
    for joint in joints:
        kind = joint.get("type")
        out = etree.SubElement(robot, "joint", name=joint.get("name"), type=kind)
        etree.SubElement(out, "parent", link=joint.find("parent").get("link"))
        etree.SubElement(out, "child", link=joint.find("child").get("link"))
        origin = joint.find("origin")
        if origin is not None:
            attributes = {k: origin.get(k) for k in ("xyz", "rpy") if origin.get(k) is not None}
            etree.SubElement(out, "origin", **attributes)
        if kind != "fixed":
            axis = joint.find("axis")
            xyz = axis.get("xyz") if axis is not None and axis.get("xyz") is not None else "1 0 0"
            etree.SubElement(out, "axis", xyz=xyz)
        limit = joint.find("limit")
        if limit is not None:
            etree.SubElement(out, "limit", **{k: v for k, v in limit.attrib.items()})
    return etree.tostring(robot)


# --- building the float64 chain ------------------------------------------------------------


def _build(pruned: bytes, base: str, tip: str, path: Path) -> TorchChain:
    import pytorch_kinematics as pk
    import torch
    from pytorch_kinematics.urdf_parser_py import urdf as pk_urdf
    from pytorch_kinematics.urdf_parser_py.xml_reflection import core as pk_xml

    dtype = torch.float64
    messages: list[str] = []
    previous = pk_xml.on_error
    pk_xml.on_error = messages.append  # the parser's warnings go to stderr otherwise
    try:
        robot = pk_urdf.URDF.from_xml_string(pruned)
    except Exception as exc:  # the parser raises assorted types on values it cannot read
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UrdfError(
            f"{path.name}: pytorch-kinematics cannot read the chain ({detail})"
        ) from None
    finally:
        pk_xml.on_error = previous

    def transform(origin) -> Any:
        if origin is None:
            return pk.Transform3d(dtype=dtype)
        rpy = torch.tensor([float(v) for v in (origin.rpy or (0.0, 0.0, 0.0))], dtype=dtype)
        xyz = [float(v) for v in (origin.xyz or (0.0, 0.0, 0.0))]
        return pk.Transform3d(rot=pk.quaternion_from_euler(rpy, "sxyz"), pos=xyz, dtype=dtype)

    root = pk.Frame(base, link=pk.Link(base), joint=pk.Joint(dtype=dtype))
    root.children = []
    frame = root
    names: list[str] = []
    for joint in robot.joints:  # already in base -> tip order
        kind = {"continuous": "revolute"}.get(joint.type, joint.type)
        axis = None if kind == "fixed" else [float(v) for v in joint.axis]
        if axis is not None:
            norm = float(np.linalg.norm(axis))
            if not np.isfinite(norm) or norm < 1e-9:
                raise UrdfError(f"{path.name}: joint '{joint.name}' has a zero-length <axis>")
            names.append(joint.name)
        limits = None
        if joint.limit is not None and joint.type != "continuous":
            limits = (joint.limit.lower, joint.limit.upper)
        child = pk.Frame(joint.child)
        child.children = []
        child.link = pk.Link(joint.child)
        child.joint = pk.Joint(
            joint.name,
            offset=transform(joint.origin),
            joint_type=kind,
            axis=axis if axis is not None else (0.0, 0.0, 1.0),
            dtype=dtype,
            limits=limits,
        )
        frame.children = [child]
        frame = child
    if not names:
        raise UrdfError(f"{path.name}: no actuated joint on the chain {base} -> {tip}")
    with _recursion_limit(len(robot.joints) + 1):
        serial = pk.Chain(root, dtype=dtype)
        got = tuple(serial.get_joint_parameter_names())
    if got != tuple(names):  # the kernel's column order must be the chain order
        raise UrdfError(f"{path.name}: pytorch-kinematics orders the joints {got}, not {names}")
    return TorchChain(serial, base, tip, tuple(names))


@contextlib.contextmanager
def _recursion_limit(frames: int) -> Iterator[None]:
    """Python's recursion limit raised for pytorch-kinematics' recursive walks of a chain
    of ``frames`` frames (a few calls per frame), restored on exit."""
    previous = sys.getrecursionlimit()
    sys.setrecursionlimit(max(previous, 1000 + 10 * frames))
    try:
        yield
    finally:
        sys.setrecursionlimit(previous)
