"""The only way urdfcal reads an input file: a regular file, at most a stated size.

Every input (measurements CSV, ``--world-T-base`` and report JSON, cell YAML, the URDF) is
read once through one descriptor by :func:`read_input`. Devices (``/dev/zero``), sockets
and FIFOs are refused before anything is read, so that no input can make urdfcal read
without end or wait forever; only the URDF may come from a FIFO or ``/dev/stdin`` (read
until the writer closes it, still within its cap). A file over its cap is refused with
one line saying so, also when it grows while it is read.
"""

from __future__ import annotations

import errno
import math
import os
import reprlib
import stat
from functools import cache

from urdfcal.errors import UrdfcalError

StrPath = str | os.PathLike[str]

#: Caps in bytes: a measurements CSV (about four million full-pose rows), a JSON report or
#: ``--world-T-base`` file, a YAML file (cells). A URDF's is
#: :data:`urdfcal.robot.document.MAX_BYTES`.
MAX_CSV_BYTES = 2**30
MAX_JSON_BYTES = 64 * 2**20
MAX_YAML_BYTES = 2**20

#: Bytes asked of the system per read once a file's size is exceeded (or unknown).
_CHUNK = 16 * 2**20


def read_input(
    path: StrPath,
    *,
    limit: int,
    what: str,
    error: type[UrdfcalError],
    fifo: bool = False,
    typical: str = "",
) -> bytes:
    """The bytes of the input file `path` (a symlink is followed), at most `limit` bytes.

    `what` names the expected input in messages (``"a CSV file"``); `typical` may add a
    hint to the too-large message (``" (a URDF is rarely over 5 MB)"``). Raises `error`
    (one line) for a device, socket or, unless `fifo`, a FIFO (``/dev/stdin`` of a pipe
    included), and for more than `limit` bytes. OSError from the system propagates for the
    caller's own message: FileNotFoundError, IsADirectoryError for a folder, and others.
    """
    name = os.fspath(path)
    _check_kind(name, os.stat(name).st_mode, what, error, fifo)
    flags = os.O_RDONLY | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0)
    if not fifo:  # a FIFO swapped in after the check cannot block the open
        flags |= getattr(os, "O_NONBLOCK", 0)
    fd = os.open(name, flags)
    try:
        info = os.fstat(fd)  # what was opened is what is read
        _check_kind(name, info.st_mode, what, error, fifo)
        if stat.S_ISREG(info.st_mode) and info.st_size > limit:
            raise error(_too_large(name, limit, what, typical))
        # a regular file in one read of its size (+1 to see it grow), a FIFO by chunks
        size = info.st_size + 1 if stat.S_ISREG(info.st_mode) else _CHUNK
        chunks, total = [], 0
        while total <= limit:
            chunk = os.read(fd, min(size, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            size = _CHUNK
    finally:
        os.close(fd)
    if total > limit:
        raise error(_too_large(name, limit, what, typical))
    return b"".join(chunks)


def require_file(path: StrPath, *, what: str, error: type[UrdfcalError]) -> None:
    """Raise `error` (one line) unless `path` is a regular file (a symlink is followed), for
    a reader that streams a file read before (e.g. to hash it); OSError propagates."""
    name = os.fspath(path)
    _check_kind(name, os.stat(name).st_mode, what, error, fifo=False)


def _check_kind(name: str, mode: int, what: str, error: type[UrdfcalError], fifo: bool) -> None:
    """Raise `error` unless `mode` is a regular file (or, with `fifo`, a FIFO); a folder
    is IsADirectoryError, for the caller's own message."""
    if stat.S_ISREG(mode) or (fifo and stat.S_ISFIFO(mode)):
        return
    if stat.S_ISDIR(mode):
        raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), name)
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        raise error(f"{name}: is a device, not a file: give {what}")
    kind = "a pipe (FIFO)" if stat.S_ISFIFO(mode) else "a socket or special file"
    raise error(f"{name}: is {kind}, not a file: save the stream to {what} first")


def _too_large(name: str, limit: int, what: str, typical: str) -> str:
    return (
        f"{name}: is larger than {limit // 2**20} MB, the most urdfcal reads for {what}"
        f"{typical}: is it the right file?"
    )


class _Short(reprlib.Repr):
    """reprlib's bounded repr (a few items per level, a few levels: a YAML alias bomb is
    shown in a line), with integers too long for ``repr`` shown by their size."""

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 1000:
            return f"<an integer of about {int(x.bit_length() * math.log10(2))} digits>"
        return super().repr_int(x, level)


_SHORT = _Short()
_SHORT.maxlevel, _SHORT.maxlist, _SHORT.maxdict = 2, 4, 4
_SHORT.maxstring = _SHORT.maxother = 60


def shown(value: object) -> str:
    """A short repr of a value read from an input file, for messages: bounded in length
    and time whatever the value (nested lists, huge integers, shared references)."""
    return _SHORT.repr(value)


#: The most digits of an integer read from JSON or YAML: any such integer fits a float.
MAX_DIGITS = 300


def check_digits(text: str) -> None:
    """ValueError if the integer literal `text` (JSON or YAML) has more than MAX_DIGITS
    digits: a number of thousands of digits is not a measurement, and converting it (or a
    float of it) fails or takes long."""
    digits = sum(c.isalnum() for c in text)
    if digits > MAX_DIGITS:
        raise ValueError(f"an integer of {digits} digits (at most {MAX_DIGITS} are read)")


@cache
def safe_yaml_loader(long_integers_as_floats: bool = False) -> type:
    """PyYAML's safe loader (plain data, no tags that make objects; libyaml's parser where
    installed) whose mappings have no duplicate keys (readers disagree on which one wins,
    so it could hide another value) and whose integers have at most MAX_DIGITS digits, or
    with ``long_integers_as_floats`` are read as floats beyond (inf past 1.8e308, for the
    reader's own "must be a number"). Errors are ``yaml.constructor.ConstructorError`` (a
    MarkedYAMLError) naming the line; yaml is imported on first use, so that a command
    reading no YAML never pays for it."""
    import yaml

    class Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
        def construct_mapping(self, node, deep=False):  # type: ignore[no-untyped-def]
            if isinstance(node, yaml.MappingNode):
                _unique_keys(self, node)
            return super().construct_mapping(node, deep)

    def _unique_keys(loader: yaml.SafeLoader, node: yaml.MappingNode) -> None:
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # (a key given beside a merge key overrides it, as YAML says)
            key = loader.construct_object(key_node, deep=True)
            if isinstance(key, list | dict | set):
                continue  # PyYAML's own error says it is unhashable
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {shown(key)}", key_node.start_mark
                )
            seen.add(key)

    def integer(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> int | float:
        try:
            check_digits(str(node.value))
        except ValueError as err:
            if long_integers_as_floats and str(node.value).lstrip("+-").isdigit():
                return float(str(node.value))
            raise yaml.constructor.ConstructorError(None, None, str(err), node.start_mark) from None
        return yaml.SafeLoader.construct_yaml_int(loader, node)

    Loader.add_constructor("tag:yaml.org,2002:int", integer)
    return Loader
