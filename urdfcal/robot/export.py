"""Write the corrected URDF by editing the original XML text.

lxml parses the original and finds the joints; the new values are then spliced
into the original bytes at the offsets of their elements (found with expat), so
everything not edited (formatting, quotes, line endings, comments, declaration,
DOCTYPE, tags urdfcal does not know) stays byte for byte. Never write a URDF
through yourdfpy: its writer drops tags and rewrites numbers.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from xml.parsers import expat

import numpy as np
from lxml import etree
from scipy.spatial.transform import Rotation

from urdfcal.errors import UrdfError
from urdfcal.inputs import read_input
from urdfcal.output import atomic_write_bytes
from urdfcal.robot.document import MAX_BYTES, UrdfDocument

_NO_AXES: Mapping[str, np.ndarray] = MappingProxyType({})
_TOLERANCE = 1e-15  # a new value this close to the old one keeps the original text
_TINY = 1e-15  # |x| below this is written as 0
_GIMBAL_LOCK = 1e-14  # |cos(pitch)| below this: roll is set to 0
_DEFAULT_AXIS = np.array([1.0, 0.0, 0.0])  # URDF default when <axis> is absent
# A start tag of a well-formed document: name, attributes, space, "/" if empty.
_START_TAG = re.compile(rb"""<([^\s/>]+)((?:\s+[^\s=/>]+\s*=\s*(?:"[^"]*"|'[^']*'))*)(\s*)(/?)>""")
_ATTRIBUTE = re.compile(rb"""(\s+)([^\s=/>]+)\s*=\s*(["'])(.*?)\3""", re.DOTALL)
_LEADING_SPACE = re.compile(rb"[ \t\r\n]*")
_ASCII_PROBE = "<>/=\"' \t\r\n!-?.:_azAZ09"

# An edit of the original bytes: replace src[start:end] with the new bytes.
_Edit = tuple[int, int, bytes]


def transform_from_origin(xyz: Sequence[float], rpy: Sequence[float]) -> np.ndarray:
    """parent_T_child (4, 4) of a URDF ``<origin xyz rpy>``: xyz in m, rpy in rad.

    URDF rpy are fixed-axis x-y-z angles: rotation = Rz(yaw) @ Ry(pitch) @ Rx(roll).
    """
    parent_T_child = np.eye(4)
    parent_T_child[:3, :3] = Rotation.from_euler("xyz", np.asarray(rpy, float)).as_matrix()
    parent_T_child[:3, 3] = np.asarray(xyz, float)
    return parent_T_child


def origin_from_transform(
    parent_T_child: np.ndarray, near: Sequence[float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """URDF origin (xyz (3,) in m, rpy (3,) in rad) of a rigid transform parent_T_child (4, 4).

    Exact to rounding also at and near gimbal lock (pitch = ±pi/2), where scipy's
    ``as_euler`` (through a quaternion) loses about 1e-7 rad. Without ``near``: roll, yaw
    in [-pi, pi], pitch in [-pi/2, pi/2], roll 0 at gimbal lock. With ``near`` (rpy, rad,
    e.g. the nominal): of the equivalent forms (the two branches, each angle up to turns,
    and at gimbal lock every roll and yaw with the same sum or difference) the one closest
    to ``near``. Raises ValueError if `parent_T_child` is not a finite rigid transform.
    """
    T = np.asarray(parent_T_child, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"expected a finite (4, 4) transform, got shape {T.shape}")
    R = T[:3, :3]
    rigid = np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
    if not rigid or not np.allclose(T[3], [0, 0, 0, 1], rtol=0, atol=1e-12):
        raise ValueError("expected a rigid transform (rotation matrix, last row 0 0 0 1)")
    # R = Rz(y) Ry(p) Rx(r). Take the yaw from the first column (or, at gimbal lock,
    # with roll = 0, from the second), then pitch and roll from Rz(y).T @ R = Ry(p) Rx(r),
    # whose entries used here are all of order 1, so any error in the yaw is absorbed.
    locked = bool(np.hypot(R[0, 0], R[1, 0]) < _GIMBAL_LOCK)
    if locked:
        yaw = np.arctan2(-R[0, 1], R[1, 1])
    else:
        yaw = np.arctan2(R[1, 0], R[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    N = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
    pitch = np.arctan2(-N[2, 0], N[0, 0])
    roll = np.arctan2(-N[1, 2], N[1, 1])
    rpy = np.array([roll, pitch, yaw])
    if near is None:
        return T[:3, 3].copy(), rpy
    return T[:3, 3].copy(), _closest_rpy(rpy, np.asarray(near, dtype=float), locked)


def _closest_rpy(rpy: np.ndarray, near: np.ndarray, locked: bool) -> np.ndarray:
    """Of the rpy forms of the same rotation as ``rpy`` (rad), the one closest to ``near``."""

    def wrap(angles: np.ndarray, to: np.ndarray) -> np.ndarray:  # the turn nearest to `to`
        return angles + 2.0 * np.pi * np.round((to - angles) / (2.0 * np.pi))

    roll, pitch, yaw = rpy
    if locked:  # pitch ±pi/2: only roll - yaw (pitch > 0) or roll + yaw (pitch < 0) counts
        sign = -1.0 if pitch > 0 else 1.0
        kept = wrap(np.array([roll + sign * yaw]), np.array([near[0] + sign * near[2]]))[0]
        r = 0.5 * (kept + near[0] - sign * near[2])
        return np.array([r, wrap(np.array([pitch]), near[1:2])[0], sign * (kept - r)])
    forms = np.array([[roll, pitch, yaw], [roll + np.pi, np.pi - pitch, yaw + np.pi]])
    forms = wrap(forms, near)
    return forms[np.argmin(np.sum((forms - near) ** 2, axis=1))]


def format_vector(v: Sequence[float]) -> str:
    """Space-separated shortest round-trip text of each float: "0.1 0 -1.5707963267948966".

    |x| < 1e-15 is written as 0 (never "-0"), integral values without ".0".
    Raises ValueError for a non-finite value.
    """
    words = []
    for x in map(float, v):
        if not np.isfinite(x):
            raise ValueError(f"cannot write a non-finite number {x} in a URDF")
        text = "0" if abs(x) < _TINY else repr(x)
        words.append(text.removesuffix(".0"))
    return " ".join(words)


def edit_urdf(
    src_text: bytes,
    *,
    origins: Mapping[str, np.ndarray],
    axes: Mapping[str, np.ndarray] = _NO_AXES,
    comment: str | None = None,
) -> bytes:
    """Return the URDF `src_text` with new joint origins and axes; nothing else changes.

    origins: joint name -> new parent_T_child (4, 4) (m) for the joint's ``<origin>``.
    axes: joint name -> new unit axis (3,) in the joint frame for its ``<axis xyz>``.
    Only the ``xyz``/``rpy`` attributes of those ``<origin>`` and the ``xyz`` of those
    ``<axis>`` are rewritten; a missing ``<origin>`` or ``<axis>`` is created as the
    joint's first child (origin before axis), a missing attribute is added last. A value
    equal to the old one (or the URDF default if absent) to 1e-15 keeps its original
    text; rpy are compared as rotation matrices. `comment`, if given, is inserted as
    ``<!-- comment -->`` on its own line right after the ``<robot>`` start tag (newlines
    become spaces, "--" becomes "- -"). Raises :class:`UrdfError` (one line) if the XML
    is not well formed, its root is not ``<robot>``, a named joint is missing or defined
    twice, or an attribute to edit is not 3 finite numbers.
    """
    root = _parse(src_text)
    encoding = root.getroottree().docinfo.encoding
    _check_ascii_compatible(encoding)
    starts = _start_offsets(src_text, root)
    newline = b"\r\n" if b"\r\n" in src_text else b"\n"
    ns = etree.QName(root).namespace
    prefix = f"{root.prefix}:".encode() if root.prefix else b""
    edits: list[_Edit] = []
    for name, joint in _find_joints(root, [*origins, *axes]).items():
        new_children = []
        if name in origins:
            origin = joint.find(f"{{{ns}}}origin" if ns else "origin")
            values = _origin_values(origin, origins[name], name)
            if origin is not None:
                edits += _set_attributes(src_text, starts[origin], values)
            elif values:
                xyz, rpy = map(format_vector, origin_from_transform(origins[name], np.zeros(3)))
                values = {b"xyz": xyz.encode(), b"rpy": rpy.encode()}
                new_children.append(_empty_element(prefix + b"origin", values))
        if name in axes:
            axis = joint.find(f"{{{ns}}}axis" if ns else "axis")
            values = _axis_values(axis, axes[name], name)
            if axis is not None:
                edits += _set_attributes(src_text, starts[axis], values)
            elif values:
                new_children.append(_empty_element(prefix + b"axis", values))
        if new_children:
            edits.append(_insert_first(src_text, starts[joint], new_children, newline))
    if comment is not None:
        text = comment.replace("\r", " ").replace("\n", " ")
        while "--" in text:
            text = text.replace("--", "- -")
        node = b"<!-- " + text.encode(encoding, "xmlcharrefreplace") + b" -->"
        edits.append(_insert_first(src_text, starts[root], [node], newline, own_line=True))
    out = bytearray(src_text)
    for start, end, new_bytes in sorted(edits, reverse=True):
        out[start:end] = new_bytes
    return bytes(out)


def write_urdf(
    src: str | os.PathLike[str] | UrdfDocument,
    dst_path: str | os.PathLike[str],
    *,
    origins: Mapping[str, np.ndarray],
    axes: Mapping[str, np.ndarray] = _NO_AXES,
    comment: str | None = None,
    force: bool = False,
) -> Path:
    """Write the URDF `src` (a file, or a document already read: its bytes, e.g. an expanded
    xacro file) edited by :func:`edit_urdf` to `dst_path` atomically; return its path.

    Raises :class:`UrdfError` (naming the source) or :class:`OutputError`; `dst_path` may
    not be the source file, nor an existing file unless `force`.
    """
    if isinstance(src, UrdfDocument):
        src_path, src_text = src.path, src.data
    else:
        src_path = src
        try:
            src_text = read_input(
                src_path, limit=MAX_BYTES, what="a URDF file", error=UrdfError, fifo=True
            )
        except OSError as err:
            raise UrdfError(f"cannot read URDF {os.fspath(src_path)}: {err.strerror}") from err
    try:
        dst_text = edit_urdf(src_text, origins=origins, axes=axes, comment=comment)
    except UrdfError as err:
        raise UrdfError(f"{os.fspath(src_path)}: {err}") from err
    return atomic_write_bytes(dst_path, dst_text, inputs=[src_path], force=force)


def _parse(src_text: bytes) -> etree._Element:
    """The root <robot> element, parsed keeping comments, entities and blank text."""
    parser = etree.XMLParser(remove_blank_text=False, remove_comments=False, resolve_entities=False)
    try:
        root = etree.fromstring(src_text, parser)
    except etree.XMLSyntaxError as err:
        raise UrdfError(f"not well-formed XML: {' '.join(str(err).split())}: fix it") from err
    if etree.QName(root).localname != "robot":
        raise UrdfError(f"the root element is <{root.tag}>, not <robot>: give a URDF file")
    return root


def _check_ascii_compatible(encoding: str) -> None:
    """Raise UrdfError unless the XML markup in `encoding` is plain ASCII bytes."""
    try:
        compatible = _ASCII_PROBE.encode(encoding) == _ASCII_PROBE.encode("ascii")
    except LookupError:
        compatible = False
    if not compatible:
        raise UrdfError(f"the URDF is encoded in {encoding}: save it as UTF-8 (as ROS expects)")


def _start_offsets(src_text: bytes, root: etree._Element) -> dict[etree._Element, int]:
    """Byte offset in `src_text` of the start tag of every element of `root`."""
    starts: list[int] = []
    parser = expat.ParserCreate()

    def start_element(name: str, attributes: dict[str, str]) -> None:
        starts.append(parser.CurrentByteIndex)

    def default(data: str) -> None:
        """Setting a default handler stops expat from expanding entities, as lxml does."""

    parser.StartElementHandler = start_element
    parser.DefaultHandler = default
    try:
        parser.Parse(src_text, True)
    except expat.ExpatError as err:
        raise UrdfError(f"not well-formed XML: {err}: fix it") from err
    elements = list(root.iter(etree.Element))
    if len(elements) != len(starts):
        raise UrdfError("cannot locate the elements of the URDF in its text: expand its entities")
    return dict(zip(elements, starts, strict=True))


def _find_joints(root: etree._Element, names: Sequence[str]) -> dict[str, etree._Element]:
    """The <joint> children of <robot> with the given names, each defined exactly once."""
    ns = etree.QName(root).namespace
    by_name: dict[str, list[etree._Element]] = {}
    for joint in root.iterchildren(f"{{{ns}}}joint" if ns else "joint"):
        by_name.setdefault(joint.get("name"), []).append(joint)
    found = {}
    for name in names:
        joints = by_name.get(name, [])
        if not joints:
            known = ", ".join(map(str, list(by_name)[:8])) + (", ..." if len(by_name) > 8 else "")
            raise UrdfError(f"no joint named {name!r} (joints: {known or 'none'}): check the name")
        if len(joints) > 1:
            lines = ", ".join(str(joint.sourceline) for joint in joints)
            raise UrdfError(
                f"joint {name!r} is defined {len(joints)} times (lines {lines}): rename one"
            )
        found[name] = joints[0]
    return found


def _read_vector(
    element: etree._Element | None, attribute: str, joint: str, *, default: np.ndarray
) -> np.ndarray:
    """The 3 numbers of `element`'s `attribute`, `default` if the element or attribute is absent."""
    text = None if element is None else element.get(attribute)
    if text is None:
        return default
    try:
        values = np.array([float(word) for word in text.split()])
    except ValueError:
        values = np.array([])
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        tag = etree.QName(element).localname
        raise UrdfError(
            f'line {element.sourceline}: joint {joint!r} has <{tag} {attribute}="{text}">, '
            "not 3 numbers: write 3 numbers separated by spaces"
        )
    return values


def _origin_values(
    origin: etree._Element | None, parent_T_child: np.ndarray, joint: str
) -> dict[bytes, bytes]:
    """New text of the ``xyz``/``rpy`` of `origin` that differ from their old values."""
    old_xyz = _read_vector(origin, "xyz", joint, default=np.zeros(3))
    old_rpy = _read_vector(origin, "rpy", joint, default=np.zeros(3))
    xyz, rpy = origin_from_transform(parent_T_child, old_rpy)
    values = {}
    if not _close(xyz, old_xyz):
        values[b"xyz"] = format_vector(xyz).encode()
    rotation = np.asarray(parent_T_child, dtype=float)[:3, :3]
    if not _close(rotation, Rotation.from_euler("xyz", old_rpy).as_matrix()):
        values[b"rpy"] = format_vector(rpy).encode()
    return values


def _axis_values(
    axis: etree._Element | None, new_axis: np.ndarray, joint: str
) -> dict[bytes, bytes]:
    """New text of the ``xyz`` of `axis` if it differs from the old (or default) axis."""
    v = np.asarray(new_axis, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or abs(np.linalg.norm(v) - 1) > 1e-9:
        raise ValueError(f"axis of joint {joint!r} is not a finite unit 3-vector: {new_axis}")
    if _close(v, _read_vector(axis, "xyz", joint, default=_DEFAULT_AXIS)):
        return {}
    return {b"xyz": format_vector(v).encode()}


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(np.abs(a - b) <= _TOLERANCE))


def _empty_element(tag: bytes, attributes: Mapping[bytes, bytes]) -> bytes:
    return b"<" + tag + b"".join(b' %s="%s"' % kv for kv in attributes.items()) + b"/>"


def _set_attributes(src_text: bytes, start: int, values: Mapping[bytes, bytes]) -> list[_Edit]:
    """Edits setting attributes of the start tag at `start`, keeping its quotes and layout.

    An existing attribute gets only its value replaced; a new one goes after the last,
    with the same spacing and quote character.
    """
    tag = _START_TAG.match(src_text, start)
    attributes = list(_ATTRIBUTE.finditer(src_text, tag.end(1), tag.end(2)))
    by_name = {attribute[2]: attribute for attribute in attributes}
    space, quote = (attributes[-1][1], attributes[-1][3]) if attributes else (b" ", b'"')
    edits: list[_Edit] = []
    added = b""
    for name, value in values.items():
        if name in by_name:
            edits.append((by_name[name].start(4), by_name[name].end(4), value))
        else:
            added += space + name + b"=" + quote + value + quote
    if added:
        edits.append((tag.end(2), tag.end(2), added))
    return edits


def _insert_first(
    src_text: bytes, start: int, nodes: list[bytes], newline: bytes, *, own_line: bool = False
) -> _Edit:
    """Edit inserting `nodes` as the first children of the element starting at `start`.

    Each node goes on its own line with the indentation of the line after the start
    tag; if that is on the same line, the nodes are inline (or on new lines of their
    own if `own_line`). An empty element ``<a/>`` becomes ``<a>nodes</a>``.
    """
    tag = _START_TAG.match(src_text, start)
    empty = tag[4] == b"/"
    lead = b"" if empty else _LEADING_SPACE.match(src_text, tag.end())[0]
    if b"\n" in lead:
        indent = lead[lead.rfind(b"\n") + 1 :]
        text = b"".join(newline + indent + node for node in nodes)
    elif own_line:
        text = b"".join(newline + node for node in nodes) + newline
    else:
        text = b"".join(nodes)
    if empty:
        return (tag.start(3), tag.end(), b">" + text + b"</" + tag[1] + b">")
    return (tag.end(), tag.end(), text)
