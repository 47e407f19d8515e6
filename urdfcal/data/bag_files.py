"""A recording's files checked before and while rosbags reads them (untrusted input): regular
files only, a bounded metadata.yaml, every indexed chunk inside its file and inflated to its
declared size at most (ROS 1 lz4/bz2, MCAP lz4/zstd)."""

from __future__ import annotations

import contextlib
import functools
import stat
from pathlib import Path

from urdfcal.errors import RecordingError

#: Largest chunk (uncompressed bytes) a recording's index may declare, and largest
#: metadata.yaml read.
CHUNK_LIMIT = 256 * 2**20


METADATA_LIMIT = 16 * 2**20


def bag_path(path: Path) -> Path:
    """The path AnyReader opens: a .bag file, or the ROS 2 bag folder (also when given one of
    its storage files or its metadata.yaml)."""
    if path.is_file() and path.suffix in (".db3", ".mcap", ".yaml"):
        if (path.parent / "metadata.yaml").exists():
            return path.parent
    if not path.exists():
        raise RecordingError(f"{path}: no such file or folder")
    if path.suffix != ".bag" and not path.is_dir():
        raise RecordingError(
            f"{path}: not a ROS 1 .bag file; a ROS 2 recording is the folder with metadata.yaml"
        )
    return path


def check_files(name: str, bag: Path) -> None:
    """Refuse device files, FIFOs and sockets (read until memory runs out, or forever) and an
    oversized metadata.yaml, before rosbags opens anything."""
    files = [bag]
    if bag.is_dir():  # rosbags opens the files its metadata.yaml names, in this folder
        files = [f for f in bag.iterdir() if not f.is_dir()]
    for f in files:
        try:
            info = f.stat()
        except OSError:  # a dangling link: rosbags says so if it needs the file
            continue
        if not stat.S_ISREG(info.st_mode):
            raise RecordingError(f"{name}: {f} is not a regular file (a device, FIFO or socket)")
        if f.name == "metadata.yaml" and info.st_size > METADATA_LIMIT:
            raise RecordingError(
                f"{name}: {f} is {info.st_size} bytes, over the {METADATA_LIMIT} bytes a bag's "
                "metadata can need"
            )


def open_reader(name: str, bag: Path):
    """rosbags' AnyReader of ``bag`` (checked by :func:`check_files`), opened; a one-line
    RecordingError when rosbags cannot open it."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except Exception as err:  # noqa: BLE001 - any failure of rosbags on untrusted bytes
        raise RecordingError(
            f"{name}: cannot read the recording ({one_line_error(err)}); expected a ROS 1 .bag "
            "file or a ROS 2 bag folder with its metadata.yaml"
        ) from None
    return reader


def check_index(name: str, reader) -> None:
    """Every chunk the index lists lies inside its file and declares at most
    :data:`CHUNK_LIMIT` bytes uncompressed (so no chunk is read past the file's end or
    inflated without bound)."""
    for sub in reader.readers:
        if not reader.is2:
            _check_ros1_chunks(name, sub)
            continue
        for storage in sub.storage.storages:
            size = storage.path.stat().st_size
            for chunk in getattr(storage, "chunks", ()):
                end = chunk.chunk_start_offset + chunk.chunk_length
                if end > size or chunk.compressed_size > chunk.chunk_length:
                    raise RecordingError(
                        f"{name}: a chunk at byte {chunk.chunk_start_offset} claims "
                        f"{chunk.chunk_length} bytes, past the end of the file ({size} bytes)"
                    )
                if chunk.uncompressed_size > CHUNK_LIMIT:
                    raise RecordingError(
                        f"{name}: a chunk at byte {chunk.chunk_start_offset} claims "
                        f"{chunk.uncompressed_size} bytes uncompressed, over {CHUNK_LIMIT}"
                    )


def _check_ros1_chunks(name: str, reader) -> None:
    """A ROS 1 bag's chunks lie inside the file and declare at most :data:`CHUNK_LIMIT`
    bytes; each is then inflated to its declared size at most (a chunk that inflates further
    fails to read)."""
    from rosbags.rosbag1.reader import Header, ReaderError, RecordType

    size = reader.path.stat().st_size
    with reader.path.open("rb") as bio:
        for pos, chunk in reader.chunks.items():
            if chunk.datapos + chunk.datasize > size:
                raise RecordingError(
                    f"{name}: the chunk at byte {pos} claims {chunk.datasize} bytes, past the end "
                    f"of the file ({size} bytes)"
                )
            bio.seek(pos)
            try:
                header = Header.read(bio, RecordType.CHUNK)
                declared, compression = header.get_uint32("size"), header.get_string("compression")
            except ReaderError as err:
                raise RecordingError(
                    f"{name}: the chunk at byte {pos}: {one_line_error(err)}"
                ) from None
            if declared > CHUNK_LIMIT:
                raise RecordingError(
                    f"{name}: the chunk at byte {pos} claims {declared} bytes uncompressed, over "
                    f"{CHUNK_LIMIT}"
                )
            if compression in ("lz4", "bz2"):
                bounded = functools.partial(_inflate, compression, declared)
                reader.chunks[pos] = chunk._replace(decompressor=bounded)


def _inflate(compression: str, size: int, data: bytes) -> bytes:
    """``data`` (a chunk, lz4, bz2 or zstd) inflated to at most ``size`` bytes, its declared
    size; ValueError if it holds more or less."""
    out = inflate_at_most(compression, size + 1, data)
    if len(out) != size:
        raise ValueError(f"a chunk inflates to other than its declared {size} bytes")
    return out


def inflate_at_most(compression: str, limit: int, data: bytes) -> bytes:
    """The first ``limit`` bytes at most of ``data`` inflated (lz4 frame, bz2 or zstd)."""
    import bz2

    import lz4.frame

    if compression == "lz4":
        return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=limit)
    if compression == "bz2":
        return bz2.BZ2Decompressor().decompress(data, max_length=limit)
    try:
        from compression import zstd  # type: ignore[import-not-found]
    except ImportError:  # before Python 3.14: the backport rosbags uses
        from backports import zstd  # type: ignore[import-not-found,no-redef]
    return zstd.ZstdDecompressor().decompress(data, max_length=limit)


@contextlib.contextmanager
def bounded_mcap_chunks():
    """While open: rosbags inflates an MCAP chunk to one byte beyond the size its index
    declares at most (then reports the mismatch), not without bound."""
    from rosbags.rosbag2 import storage_mcap

    table = storage_mcap.DECOMPRESSORS
    saved = dict(table)
    for kind in ("lz4", "zstd"):
        table[kind] = functools.partial(_mcap_inflate, kind)
    try:
        yield
    finally:
        table.clear()
        table.update(saved)


def _mcap_inflate(compression: str, data: bytes, size: int) -> bytes:
    return inflate_at_most(compression, size + 1, data)


def one_line_error(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__
