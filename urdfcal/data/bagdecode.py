"""Batch decoding of fixed-layout ROS messages straight from their raw bytes, with numpy.

A batch of one topic's raw messages (ROS 2 little-endian CDR, or ROS 1 serialisation) is
split by byte length; within a length, the first message is walked once in Python to find
its layout (where the stamps, strings and float64 fields lie) and every message whose
length prefixes, counts and (for names and frame ids) string bytes equal the first's has
that layout, so its fields are read for all of them at once with numpy. Messages of another
layout take the next template; after a few templates the rest, and any message the walk
cannot read, go to ``rosbags``' deserialiser. Only the standard definitions are decoded
here (their ROS 1 MD5 / ROS 2 RIHS01 hash is checked against ``rosbags``' stores); any other
definition of a type is deserialised message by message.

Decoded values: header stamps in ns (int64), positions in m, quaternions (x, y, z, w).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cache

import numpy as np

JOINT_STATE = "sensor_msgs/msg/JointState"
POINT = "geometry_msgs/msg/PointStamped"
TF = "tf2_msgs/msg/TFMessage"
#: Pose types and the attribute path to their (position, orientation) parent.
POSES = {
    "geometry_msgs/msg/PoseStamped": ("pose",),
    "geometry_msgs/msg/PoseWithCovarianceStamped": ("pose", "pose"),
    "nav_msgs/msg/Odometry": ("pose", "pose"),
    "geometry_msgs/msg/TransformStamped": ("transform",),
}
#: Types with a child_frame_id string after the header.
_CHILD = {"geometry_msgs/msg/TransformStamped", "nav_msgs/msg/Odometry"}
#: Float64 values after the 7 pose values, per type (the layout's fixed tail).
_TAIL = {
    "geometry_msgs/msg/PoseStamped": 0,
    "geometry_msgs/msg/PoseWithCovarianceStamped": 36,
    "geometry_msgs/msg/TransformStamped": 0,
    "nav_msgs/msg/Odometry": 36 + 6 + 36,
    POINT: 0,
}
#: Layouts tried per byte length before the rest goes to rosbags' deserialiser.
TEMPLATES = 4


@dataclass
class Joints:
    """JointState messages of one name list: message index (M,), stamp ns (M,), positions
    (M, N) in the order of ``names``."""

    names: tuple[str, ...]
    index: np.ndarray
    ns: np.ndarray
    positions: np.ndarray


@dataclass
class Samples:
    """Pose or point samples (one per message; per transform for tf): message index (M,),
    stamp ns (M,), position (M, 3) m, quaternion (M, 4) x, y, z, w (NaN for a point), and
    for tf the frame pair (parent, child) per sample (slashes kept)."""

    index: np.ndarray
    ns: np.ndarray
    xyz: np.ndarray
    xyzw: np.ndarray
    frames: list[tuple[str, str]] = field(default_factory=list)


@dataclass
class Decoded:
    """One batch decoded: JointState groups (joint topic), or samples."""

    joints: list[Joints] = field(default_factory=list)
    samples: list[Samples] = field(default_factory=list)
    #: messages whose position count differs from their name count, per name list
    mismatched: dict[tuple[str, ...], int] = field(default_factory=dict)
    #: messages decoded by rosbags' deserialiser (no batch layout)
    deserialised: int = 0
    #: messages rosbags could not deserialise either (skipped with ``skip_bad``)
    undecodable: int = 0


class _Walk:
    """A cursor over one raw message: ROS 2 CDR (alignment from byte 4) or ROS 1."""

    def __init__(self, raw: bytes, ros1: bool) -> None:
        self.raw, self.ros1 = raw, ros1
        self.base = 0 if ros1 else 4
        self.pos = self.base
        self.checks: list[tuple[int, int]] = []  # byte ranges every message must share

    def align(self, n: int) -> None:
        if not self.ros1:
            self.pos += -(self.pos - self.base) % n

    def u32(self) -> int:
        self.align(4)
        (value,) = struct.unpack_from("<I", self.raw, self.pos)
        self.checks.append((self.pos, self.pos + 4))
        self.pos += 4
        return value

    def string(self, shared: bool = False) -> tuple[int, int]:
        """The byte range of a string's text; ``shared``: its text must match too."""
        size = self.u32()
        start = self.pos
        end = start + (size if self.ros1 else max(size - 1, 0))
        if start + size > len(self.raw):
            raise struct.error("string beyond the message")
        self.pos += size
        if shared:
            self.checks.append((start, end))
        return start, end

    def stamp(self) -> int:
        """Offset of a builtin_interfaces/Time (sec int32, nanosec uint32)."""
        self.align(4)
        offset = self.pos
        self.pos += 8
        return offset

    def header(self) -> tuple[int, tuple[int, int]]:
        """std_msgs/Header (ROS 1: with seq first): the stamp's offset, the frame id's range."""
        if self.ros1:
            self.pos += 4
        offset = self.stamp()
        return offset, self.string()

    def f64(self, count: int) -> int:
        if count:
            self.align(8)
        offset = self.pos
        self.pos += 8 * count
        return offset

    def done(self) -> bool:
        """The whole message was walked (CDR: up to 3 bytes of padding after it)."""
        end = len(self.raw)
        return self.pos == end if self.ros1 else self.pos <= end <= self.pos + 3


@dataclass
class _Layout:
    checks: list[tuple[int, int]]
    stamps: list[int]  # one per item (per transform for tf)
    values: list[int]  # offset of the item's float64 values (7: pose, 3: point, N: joints)
    count: int  # float64 values per item
    strings: list[tuple[int, int]]  # names (JointState) or (parent, child) per transform


def _layout(msgtype: str, raw: bytes, ros1: bool) -> _Layout | None:
    """The layout of one message, or None where the walk fails (rosbags decides)."""
    walk = _Walk(raw, ros1)
    try:
        if not ros1:
            walk.checks.append((0, 2))  # the encapsulation: little-endian CDR
            if raw[:2] != b"\x00\x01":
                return None
        stamps, values, strings = [], [], []
        if msgtype == JOINT_STATE:
            stamps.append(walk.header()[0])
            strings = [walk.string(shared=True) for _ in range(walk.u32())]
            count = walk.u32()
            values.append(walk.f64(count))
            for _ in range(2):  # velocity, effort
                walk.f64(walk.u32())
        elif msgtype == TF:
            count = 7
            for _ in range(walk.u32()):
                stamp, frame = walk.header()
                stamps.append(stamp)
                strings += [frame, walk.string()]
                values.append(walk.f64(7))
        else:
            stamps.append(walk.header()[0])
            if msgtype in _CHILD:
                walk.string()
            count = 3 if msgtype == POINT else 7
            values.append(walk.f64(count))
            walk.f64(_TAIL[msgtype])
        if not walk.done():
            return None
    except (struct.error, IndexError):
        return None
    return _Layout(_merge(walk.checks), stamps, values, count, strings)


def _merge(ranges: list[tuple[int, int]]) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for a, b in sorted(ranges):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        elif b > a:
            out.append((a, b))
    return out


def _columns(ranges: list[tuple[int, int]]) -> np.ndarray:
    """The byte columns of ``ranges``, repeated at the end to a multiple of 8 (compared as
    uint64 words)."""
    columns = np.concatenate([np.arange(a, b) for a, b in ranges])
    return np.r_[columns, np.full(-len(columns) % 8, columns[-1])]


def _column(rows: np.ndarray, offset: int, size: int, dtype: str) -> np.ndarray:
    """(M, size / itemsize) values at byte ``offset`` of each row of ``rows`` (M, L),
    C-contiguous: a strided read, copied (the rows' buffer is not kept)."""
    itemsize = np.dtype(dtype).itemsize
    shape, strides = (len(rows), size // itemsize), (rows.shape[1], itemsize)
    return np.ndarray(shape, dtype, buffer=rows, offset=offset, strides=strides).copy()


def _stamps(rows: np.ndarray, offset: int) -> np.ndarray:
    sec = _column(rows, offset, 4, "<i4")[:, 0].astype(np.int64)
    return sec * 1_000_000_000 + _column(rows, offset + 4, 4, "<u4")[:, 0]


def _text(row: np.ndarray, span: tuple[int, int]) -> str:
    return row[span[0] : span[1]].tobytes().decode()


class BatchDecoder:
    """Decodes batches of one connection's raw messages; ``deserialise(raw)`` is rosbags'
    deserialiser for messages without a batch layout (and for every message when
    ``batch`` is False: a non-standard definition). A message it rejects raises, or with
    ``skip_bad`` is counted in :attr:`Decoded.undecodable`."""

    def __init__(
        self,
        msgtype: str,
        ros1: bool,
        deserialise: Callable[[bytes], object],
        batch: bool,
        skip_bad: bool = False,
    ) -> None:
        self.msgtype, self.ros1, self.deserialise, self.batch = msgtype, ros1, deserialise, batch
        self.skip_bad = skip_bad

    def decode(self, raws: Sequence[bytes], first: int) -> Decoded:
        """Decode ``raws``, the messages numbered ``first``, ``first + 1``, ... ."""
        out = Decoded()
        lengths = np.fromiter(map(len, raws), dtype=np.int64, count=len(raws))
        rest: list[int] = []
        if not self.batch:
            rest = list(range(len(raws)))
        else:
            for length in np.unique(lengths):
                members = np.flatnonzero(lengths == length)
                rest += self._by_layout(raws, members, int(length), first, out)
        for k in sorted(rest):
            try:
                message = self.deserialise(raws[k])
            except Exception:
                if not self.skip_bad:
                    raise
                out.undecodable += 1
                continue
            self._one(message, first + k, out)
            out.deserialised += 1
        return out

    def _by_layout(self, raws, members: np.ndarray, length: int, first: int, out: Decoded):
        """Decode the messages ``members`` (all ``length`` bytes) by template; returns the
        ones left to the deserialiser."""
        rows = np.frombuffer(b"".join([raws[k] for k in members.tolist()]), dtype=np.uint8)
        rows = rows.reshape(len(members), length)
        left = np.arange(len(members))
        for _ in range(TEMPLATES):
            if not len(left):
                break
            layout = _layout(self.msgtype, raws[members[left[0]]], self.ros1)
            if layout is None:
                break
            template = rows[left[0]]
            columns = _columns(layout.checks)
            candidates = rows if len(left) == len(rows) else rows[left]
            shared = np.ascontiguousarray(candidates[:, columns]).view("<u8")
            match = (shared == template[columns].view("<u8")).all(axis=1)
            chosen = slice(None) if match.all() else match
            try:
                self._emit(candidates[chosen], members[left[chosen]] + first, layout, template, out)
            except UnicodeDecodeError:  # a name or frame id that is not UTF-8: rosbags says so
                break
            left = left[~match]
        return [int(k) for k in members[left]]

    def _emit(self, rows, index, layout: _Layout, template, out: Decoded) -> None:
        """Append the fields of ``rows`` (messages ``index``, all of ``layout``) to ``out``."""
        if self.msgtype == JOINT_STATE:
            names = tuple(_text(template, s) for s in layout.strings)
            if layout.count != len(names):
                out.mismatched[names] = out.mismatched.get(names, 0) + len(rows)
                return
            values = _column(rows, layout.values[0], 8 * layout.count, "<f8")
            out.joints.append(Joints(names, index, _stamps(rows, layout.stamps[0]), values))
            return
        parts = []  # appended once all decoded: a frame id not UTF-8 leaves ``out`` as it was
        for item, (stamp, offset) in enumerate(zip(layout.stamps, layout.values, strict=True)):
            values = _column(rows, offset, 8 * layout.count, "<f8")
            xyzw = values[:, 3:7] if layout.count == 7 else np.full((len(rows), 4), np.nan)
            samples = Samples(index, _stamps(rows, stamp), values[:, :3], xyzw)
            if self.msgtype == TF:
                spans = layout.strings[2 * item : 2 * item + 2]
                keys = np.concatenate([rows[:, a:b] for a, b in spans], axis=1)
                unique, inverse = np.unique(keys, axis=0, return_inverse=True)
                cut = spans[0][1] - spans[0][0]
                names = [(u[:cut].tobytes().decode(), u[cut:].tobytes().decode()) for u in unique]
                samples.frames = [names[i] for i in inverse.reshape(-1)]
            parts.append(samples)
        out.samples += parts

    def _one(self, message, index: int, out: Decoded) -> None:
        """One deserialised message, as the batch path gives it."""
        at = np.array([index])
        if self.msgtype == JOINT_STATE:
            names = tuple(message.name)
            positions = np.asarray(message.position, dtype=float)
            if len(positions) != len(names):
                out.mismatched[names] = out.mismatched.get(names, 0) + 1
                return
            out.joints.append(Joints(names, at, np.array([_ns(message)]), positions[None]))
            return
        if self.msgtype == TF:
            for tr in message.transforms:
                body = tr.transform
                samples = Samples(
                    at,
                    np.array([_ns(tr)]),
                    np.array([_vector(body.translation)]),
                    np.array([_quaternion(body.rotation)]),
                    [(tr.header.frame_id, tr.child_frame_id)],
                )
                out.samples.append(samples)
            return
        if self.msgtype == POINT:
            xyz, xyzw = _vector(message.point), (np.nan,) * 4
        else:
            body = message
            for attribute in POSES[self.msgtype]:
                body = getattr(body, attribute)
            if self.msgtype == "geometry_msgs/msg/TransformStamped":
                xyz, xyzw = _vector(body.translation), _quaternion(body.rotation)
            else:
                xyz, xyzw = _vector(body.position), _quaternion(body.orientation)
        out.samples.append(
            Samples(at, np.array([_ns(message)]), np.array([xyz]), np.array([xyzw], dtype=float))
        )


def _ns(message) -> int:
    stamp = message.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _vector(v) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _quaternion(r) -> tuple[float, float, float, float]:
    return (r.x, r.y, r.z, r.w)


@cache
def _standard(ros1: bool):
    """rosbags' store of the standard definitions (ROS 1 Noetic with tf2_msgs, or the
    latest ROS 2)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if not ros1:
        return get_typestore(Stores.LATEST)
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF))
    return store


def is_standard(typestore, msgtype: str, ros1: bool) -> bool:
    """Whether the recording's definition of ``msgtype`` is the standard one (the layouts
    here assume it)."""
    standard = _standard(ros1)
    try:
        if ros1:
            return typestore.generate_msgdef(msgtype)[1] == standard.generate_msgdef(msgtype)[1]
        return typestore.hash_rihs01(msgtype) == standard.hash_rihs01(msgtype)
    except Exception:  # noqa: BLE001 - a type rosbags cannot hash: not the standard one
        return False
