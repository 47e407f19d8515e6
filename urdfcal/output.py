"""The only way urdfcal writes files: checked first, then written atomically.

Every output goes to a hidden temporary file in the target's folder
(``.name.XXXXXXXX.tmp``), created new (``O_EXCL``) and written through the descriptor
that created it (never reopened by its name, so a file or symlink swapped in at that name
cannot redirect the write), flushed to disk, and renamed onto the target, so a reader sees
either the old file or the complete new one, never a partial file. Without ``force`` the
file is put in place by a hard link, which fails if the target exists, so two writers
cannot both create it (where the file system has no hard links, the check and the rename
are separate steps). A symlink at the target is replaced, never written through. A
temporary name that no longer holds the file written is an error, and nothing is put in
place.
"""

from __future__ import annotations

import errno
import json
import math
import os
import secrets
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path

from urdfcal.errors import OutputError

StrPath = str | os.PathLike[str]

#: The top-level key of :func:`strict_json` output listing the numbers written as null.
NON_FINITE_KEY = "non_finite"


def check_output_path(
    path: StrPath, *, inputs: Sequence[StrPath] = (), force: bool = False
) -> Path:
    """Check that `path` may be written; return the path to write: `path` in its real
    folder (symlinked folders resolved, a symlink at `path` itself kept: it is replaced by
    the new file, its target is never written).

    Raises :class:`OutputError` if the folder is missing or not writable, `path` is a
    folder or not a regular file, `path` is the same file as one of `inputs` (also
    through symlinks and hard links) or a file already inside one that is a folder (a ROS 2
    bag, images: never overwritten, even with `force`), or `path` exists and `force` is False.
    """
    given = os.fspath(path)
    if not given:
        raise OutputError("output path is empty: give a file name")
    try:
        return _checked_output_path(given, inputs, force)
    except OSError as err:  # a name too long, a loop of symlinks, a folder not searchable
        raise OutputError(f"cannot write {given}: {err.strerror}") from None


def _checked_output_path(given: str, inputs: Sequence[StrPath], force: bool) -> Path:
    """:func:`check_output_path` of a non-empty path (OSError propagates)."""
    if given.endswith(("/", os.sep)) or os.path.isdir(given):
        raise OutputError(f"output {given} is a folder: give a file name")
    folder = Path(os.path.realpath(os.path.dirname(os.path.abspath(given))))
    target = folder / os.path.basename(given)
    if not folder.exists():
        raise OutputError(f"output folder {folder} does not exist: create it first")
    if not folder.is_dir():
        raise OutputError(f"output folder {folder} is not a folder: choose another output path")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"output folder {folder} is not writable: choose another folder")
    for source in inputs:
        if _same_file(target, source):
            raise OutputError(
                f"output {given} is the input file {os.fspath(source)}: choose another output path"
            )
        inside = os.path.isdir(source) and target.is_relative_to(os.path.realpath(source))
        if inside and os.path.lexists(given):
            raise OutputError(
                f"output {given} is a file of the input folder {os.fspath(source)}: choose a "
                "path outside it (or a new file name)"
            )
    if os.path.lexists(given):
        if not force:
            raise OutputError(f"output {given} exists: pass --force to overwrite")
        if not target.is_symlink() and target.exists() and not target.is_file():
            raise OutputError(f"output {given} is not a regular file: give a file path")
    return target


def per_tip_paths(path: StrPath, tips: Sequence[str]) -> dict[str, str]:
    """``{tip: path}`` of one file per tip: ``path`` with ``.<tip>`` before its extension
    (``cell.yaml`` -> ``cell.left_tool0.yaml``), in the same folder. Raises
    :class:`OutputError` for a tip name that cannot be part of a file name."""
    given = os.fspath(path)
    folder, name = os.path.split(given)
    stem, suffix = os.path.splitext(name)
    paths = {}
    for tip in tips:
        if not tip or tip in (".", "..") or any(c in tip for c in "/\\\0"):
            raise OutputError(f"tip '{tip}' cannot be part of a file name next to {given}")
        paths[tip] = os.path.join(folder, f"{stem}.{tip}{suffix}")
    return paths


def atomic_write_bytes(
    path: StrPath, data: bytes, *, inputs: Sequence[StrPath] = (), force: bool = False
) -> Path:
    """Write `data` to `path` atomically after :func:`check_output_path`; return the real path."""
    target = check_output_path(path, inputs=inputs, force=force)
    with atomic_output(path, inputs=inputs, force=force) as tmp:
        try:
            tmp.write_bytes(data)
        except OSError as err:
            raise OutputError(f"cannot write {os.fspath(path)}: {err.strerror}") from err
    return target


def atomic_write_text(
    path: StrPath, text: str, *, inputs: Sequence[StrPath] = (), force: bool = False
) -> Path:
    """Write `text` as UTF-8 (newlines as given) to `path` atomically; return the real path."""
    return atomic_write_bytes(path, text.encode("utf-8"), inputs=inputs, force=force)


class TemporaryOutput:
    """The new temporary file of an output, open for writing. ``path`` is its name (for
    messages, and for readers that check what was written); every write goes through the
    descriptor that created the file, never through the name."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self.fd = fd

    def write_bytes(self, data: bytes) -> int:
        """Append `data` to the file; return its length (OSError, e.g. disk full, propagates)."""
        view = memoryview(data).cast("B")
        while view:
            view = view[os.write(self.fd, view) :]
        return len(data)

    def write_text(self, text: str, encoding: str = "utf-8", newline: str | None = None) -> int:
        """Append `text` encoded; ``newline`` as for :meth:`pathlib.Path.write_text` (None:
        ``\\n`` becomes the platform's line separator; ``""`` or ``"\\n"``: kept)."""
        newline = os.linesep if newline is None else newline
        if newline not in ("", "\n"):
            text = text.replace("\n", newline)
        return self.write_bytes(text.encode(encoding))

    def holds_the_file_at(self, path: Path) -> bool:
        """Whether the name `path` (not followed if a symlink) is this open file."""
        try:
            named = os.lstat(path)
        except OSError:
            return False
        opened = os.fstat(self.fd)
        return (named.st_dev, named.st_ino) == (opened.st_dev, opened.st_ino)


def strict_json(document: dict, *, indent: int | None = 2) -> str:
    """`document` as strict JSON (RFC 8259), the text ending with a newline when indented.

    JSON has no NaN or Infinity: each float that is not finite is written as ``null`` and
    the top-level key :data:`NON_FINITE_KEY` (added only then) maps its JSON Pointer (RFC
    6901, e.g. ``/model/compliance/bic_gain``) to what it was: ``"NaN"``, ``"Infinity"``
    or ``"-Infinity"``. Serialised with ``allow_nan=False``, so a value this walk misses
    is a ValueError (a bug), never invalid JSON.
    """
    found: dict[str, str] = {}

    def finite(value: object, pointer: str) -> object:
        if isinstance(value, dict):
            return {
                key: finite(item, f"{pointer}/{str(key).replace('~', '~0').replace('/', '~1')}")
                for key, item in value.items()
            }
        if isinstance(value, list | tuple):
            return [finite(item, f"{pointer}/{k}") for k, item in enumerate(value)]
        if isinstance(value, float) and not math.isfinite(value):
            found[pointer] = "NaN" if math.isnan(value) else f"{'-' if value < 0 else ''}Infinity"
            return None
        return value

    clean = finite(document, "")
    if found:
        if NON_FINITE_KEY in clean:
            raise ValueError(f"the document already has a top-level {NON_FINITE_KEY!r} key")
        clean[NON_FINITE_KEY] = found
    separators = None if indent is not None else (",", ":")
    text = json.dumps(clean, indent=indent, separators=separators, allow_nan=False)
    return text + "\n" if indent is not None else text


@contextmanager
def atomic_output(
    path: StrPath, *, inputs: Sequence[StrPath] = (), force: bool = False, suffix: str = ""
) -> Iterator[TemporaryOutput]:
    """Yield a new empty temporary file to write (:class:`TemporaryOutput`); on success it
    replaces `path` atomically.

    The temporary file is in the target's folder and ends with ``.tmp`` + `suffix` (e.g.
    ``".urdf"``, for readers that check the written file by its name). On normal exit it
    is fsynced and renamed onto `path`, unless its name no longer holds the file written
    (something was swapped in: :class:`OutputError`); on any exception (KeyboardInterrupt
    too) it is removed, `path` is left as it was, and the exception propagates.
    Everything is checked (:func:`check_output_path`) before anything is written.
    """
    target = check_output_path(path, inputs=inputs, force=force)
    tmp = _create_temporary(target, suffix)
    try:
        yield tmp
        _commit(tmp, target, given=os.fspath(path), force=force)
    except BaseException:
        if tmp.holds_the_file_at(tmp.path):  # never remove what someone else put there
            with suppress(OSError):
                tmp.path.unlink()
        raise
    finally:
        os.close(tmp.fd)


def _same_file(target: Path, source: StrPath) -> bool:
    """Whether the output `target` is the file `source` (same real path or same inode)."""
    if target == Path(os.path.realpath(source)):
        return True
    try:
        return os.path.samefile(target, source)
    except OSError:  # one of them does not exist
        return False


def _create_temporary(target: Path, suffix: str) -> TemporaryOutput:
    """Create a new empty hidden file next to `target`, open for writing; its mode follows
    the umask. ``O_NOFOLLOW``: a symlink planted at the new name is never followed."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        tmp = target.with_name(f".{target.name[:64]}.{secrets.token_hex(4)}.tmp{suffix}")
        try:
            fd = os.open(tmp, flags, 0o666)
        except FileExistsError:
            continue
        except OSError as err:
            raise OutputError(f"cannot write in {target.parent}: {err.strerror}") from err
        return TemporaryOutput(tmp, fd)
    raise OutputError(f"cannot create a temporary file in {target.parent}: remove its .*.tmp files")


def _commit(tmp: TemporaryOutput, target: Path, *, given: str, force: bool) -> None:
    """Flush `tmp` to disk and put it at `target`: renamed over it with `force` (a symlink
    there is replaced), else hard-linked, which fails if a file was created meanwhile.
    Checked before and after: the name moved is the file written."""
    try:
        os.fsync(tmp.fd)
        if not tmp.holds_the_file_at(tmp.path):
            raise OutputError(_SWAPPED.format(tmp=tmp.path, given=given))
        if force:
            os.replace(tmp.path, target)
        else:
            _create(tmp.path, target, given)
    except OSError as err:
        raise OutputError(f"cannot write {given}: {err.strerror}") from err
    if not tmp.holds_the_file_at(target):  # swapped between the check and the rename
        with suppress(OSError):
            target.unlink()
        raise OutputError(_SWAPPED.format(tmp=tmp.path, given=given))
    with suppress(OSError):  # make the new name durable where the platform allows it
        fd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


_SWAPPED = (
    "the temporary file {tmp} was replaced by another file while urdfcal wrote it, so "
    "{given} was not written: is another program writing in that folder?"
)


#: os.link errors meaning "this file system has no hard links", not "the target exists".
_NO_HARD_LINKS = {errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EXDEV, errno.EMLINK}
_NO_HARD_LINKS.add(getattr(errno, "ENOSYS", errno.EPERM))


def _create(tmp: Path, target: Path, given: str) -> None:
    """Give `tmp` the name `target` unless `target` exists (then OutputError), atomically
    with a hard link; on file systems without hard links, check then rename."""
    try:
        os.link(tmp, target, follow_symlinks=False)
    except FileExistsError:
        raise OutputError(f"output {given} exists: pass --force to overwrite") from None
    except OSError as err:
        if err.errno not in _NO_HARD_LINKS:
            raise
        if os.path.lexists(target):
            raise OutputError(f"output {given} exists: pass --force to overwrite") from None
        os.replace(tmp, target)
        return
    with suppress(OSError):
        tmp.unlink()
