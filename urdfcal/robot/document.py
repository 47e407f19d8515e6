"""The one URDF document every reader sees: the file's bytes, read once, checked, parsed.

:func:`read_document` reads the file once (a regular file, a FIFO or ``/dev/stdin``: the
bytes, never reopened by name), expands xacro (only a ``*.xacro`` file or with
``--xacro``; in the sandbox of :mod:`urdfcal.robot.xacro_sandbox`), refuses what would let two
readers see different robots (XML entities: urdfcal's checks, yourdfpy, pytorch-kinematics
and the exporter must all read the same elements), bounds the size, and parses. The chain
reader, yourdfpy, ``check``'s pytorch-kinematics path and ``fit``'s exporter all take
:attr:`UrdfDocument.data` or :attr:`UrdfDocument.root`.
"""

from __future__ import annotations

import argparse
import io
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from lxml import etree

from urdfcal.errors import UrdfError
from urdfcal.inputs import read_input

#: Larger files are refused before parsing (bytes); real URDFs are well under 5 MB.
MAX_BYTES = 50 * 2**20
#: More XML elements than this are refused while parsing (a URDF of 10 000 links has ~60 000).
MAX_ELEMENTS = 1_000_000
XACRO_NAMESPACE = "http://www.ros.org/wiki/xacro"


@dataclass(frozen=True, eq=False)
class UrdfDocument:
    """A URDF as every reader sees it.

    ``path``: the file as given (messages, xacro includes, output names); ``data``: the
    URDF bytes (for a xacro file, its expansion); ``root``: the ``<robot>`` element parsed
    from ``data`` (entities refused, so every parser of ``data`` builds the same tree);
    ``xacro``: whether ``data`` is an expansion.
    """

    path: Path
    data: bytes
    root: etree._Element
    xacro: bool

    @property
    def name(self) -> str:
        return self.path.name


def xacro_arg(text: str) -> tuple[str, str]:
    """argparse type of ``--xacro-arg NAME:=VALUE``: (NAME, VALUE)."""
    name, sep, value = text.partition(":=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME:=VALUE (e.g. prefix:=left_)")
    return name.strip(), value


def read_document(
    path: str | os.PathLike[str],
    *,
    packages: Mapping[str, Path] | None = None,
    xacro_args: Mapping[str, str] | None = None,
    strict: bool = True,
    xacro: bool = False,
    xacro_env: bool = False,
) -> UrdfDocument:
    """Read, expand (xacro) and parse a URDF. The file is expanded as xacro when its name
    ends in ``.xacro`` or ``xacro`` is set (``--xacro``), in the sandbox of
    :mod:`urdfcal.robot.xacro_sandbox`: ``packages`` {NAME: DIR} for ``$(find NAME)`` (and the
    folders it may read), ``xacro_args`` {NAME: VALUE} for ``$(arg NAME)``, ``xacro_env``
    for ``$(env)``. Any other file that uses xacro (elements in its namespace, ``${...}``
    or ``$(...)`` in attributes) is an error, as is ``xacro_args`` for a file not expanded
    (with ``strict``). Raises :class:`UrdfError` with one line."""
    path = Path(path)
    data = _read_bytes(path)
    root = parse_xml(data, path)
    expand = xacro or path.suffix.lower() == ".xacro"
    if expand:
        from urdfcal.robot.xacro_sandbox import expand as expand_xacro

        data = expand_xacro(data, path, dict(packages or {}), dict(xacro_args or {}), env=xacro_env)
        root = parse_xml(data, path, expanded=True)
    else:
        line = _xacro_line(data, root)
        if line is not None:
            raise UrdfError(
                f"{path.name}: line {line} uses xacro (${{...}}, $(...) or a xacro element), "
                "but the file is not named *.xacro; a xacro file is a program: pass --xacro "
                "to expand it if you trust it"
            )
        if xacro_args and strict:
            raise UrdfError(f"{path.name}: is not a xacro file, so --xacro-arg does not apply")
    _check_root(root, path)
    return UrdfDocument(path, data, root, expand)


def _read_bytes(path: Path) -> bytes:
    if path.is_dir():
        raise UrdfError(f"{path}: is a folder, expected a URDF file")
    try:  # FIFOs and /dev/stdin too: read once, never reopened; devices refused
        data = read_input(
            path,
            limit=MAX_BYTES,
            what="a URDF file",
            error=UrdfError,
            fifo=True,
            typical=" (a URDF is rarely over 5 MB)",
        )
    except FileNotFoundError:
        raise UrdfError(f"{path}: no such file") from None
    except OSError as exc:
        raise UrdfError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not data.strip():
        raise UrdfError(f"{path.name}: is empty; expected a URDF")
    if data.startswith((b"\xff\xfe", b"\xfe\xff", b"\0\0\xfe\xff", b"<\0", b"\0<", b"\0\0")):
        raise UrdfError(f"{path.name}: is UTF-16 or UTF-32 text; save it as UTF-8 (as ROS expects)")
    if data.startswith(b"\x1f\x8b"):
        raise UrdfError(f"{path.name}: is gzip-compressed; decompress it first (gunzip)")
    return data


def parse_document(data: bytes, path: str | os.PathLike[str]) -> UrdfDocument:
    """A URDF held in memory (e.g. one urdfcal wrote), parsed as :func:`read_document`
    parses a file named ``path`` that is not xacro."""
    path = Path(path)
    root = parse_xml(data, path)
    _check_root(root, path)
    return UrdfDocument(path, data, root, False)


def parse_xml(data: bytes, path: Path, *, expanded: bool = False) -> etree._Element:
    """The root element of ``data``, counting elements as they are built (at most
    :data:`MAX_ELEMENTS`); entity declarations and references are refused."""
    source = f"{path.name} (expanded by xacro)" if expanded else path.name
    events = etree.iterparse(
        io.BytesIO(data),
        events=("start",),
        resolve_entities=False,
        load_dtd=False,
        no_network=True,
        huge_tree=False,
        remove_comments=False,
    )
    count = 0
    try:
        for _ in events:
            count += 1
            if count > MAX_ELEMENTS:
                raise UrdfError(
                    f"{source}: has more than {MAX_ELEMENTS:,} XML elements, the most urdfcal "
                    "reads (a URDF of 10 000 links has about 60 000): is it the right file?"
                )
    except etree.XMLSyntaxError as exc:
        raise UrdfError(f"{source}: {_syntax_message(exc, path)}") from None
    except MemoryError:
        raise UrdfError(f"{source}: not enough memory to parse it ({len(data):,} bytes)") from None
    root = events.root
    dtd = root.getroottree().docinfo.internalDTD
    declared = sorted({entity.name for entity in dtd.iterentities()}) if dtd is not None else []
    if declared:
        raise UrdfError(
            f"{source}: its DOCTYPE declares the XML entities {', '.join(declared)}; URDF "
            "readers disagree on entities, so urdfcal refuses them: write their text out"
        )
    for entity in root.iter(etree.Entity):
        raise UrdfError(
            f"{source}: line {entity.sourceline}: the entity {entity.text} is not defined in "
            "the file (external DTDs are never read): write its text out"
        )
    return root


def _syntax_message(exc: etree.XMLSyntaxError, path: Path) -> str:
    """What went wrong, said plainly: out of memory, or the parser's own message."""
    codes = {entry.type for entry in exc.error_log} | {exc.code}
    if etree.ErrorTypes.ERR_NO_MEMORY in codes or "Memory allocation failed" in exc.msg:
        return "not enough memory to parse it (the XML parser ran out of memory)"
    where = "" if "line" in exc.msg else f", line {exc.lineno}"
    hint = (
        "; is this the measurements file? give the URDF first"
        if path.suffix.lower() in (".csv", ".txt")
        else ""
    )
    return f"not well-formed XML ({exc.msg}{where}){hint}"


def _xacro_line(data: bytes, root: etree._Element) -> int | None:
    """The first line that uses xacro: an element in its namespace or a ${...} / $(...)
    substitution in an attribute (a declared but unused xmlns:xacro does not count)."""
    if not any(mark in data for mark in (b"${", b"$(", XACRO_NAMESPACE.encode())):
        return None  # the common case, decided without walking the tree
    for element in root.iter(etree.Element):
        if element.tag.startswith(f"{{{XACRO_NAMESPACE}}}"):
            return element.sourceline
        if any("${" in v or "$(" in v for v in element.attrib.values()):
            return element.sourceline
    return None


def _check_root(root: etree._Element, path: Path) -> None:
    name = etree.QName(root)
    if name.localname == "robot" and name.namespace:
        raise UrdfError(
            f"{path.name}: the <robot> element is in the XML namespace {name.namespace}; "
            "remove its xmlns attribute (URDF has no namespace)"
        )
    if root.tag != "robot":
        raise UrdfError(f"{path.name}: root element is <{root.tag}>, not <robot>: not a URDF")
