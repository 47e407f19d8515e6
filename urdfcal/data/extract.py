"""Measurement rows from a ROS recording: static plateaus of the joints, with the measurement
averaged over each plateau.

Recordings are ROS 1 bags (``.bag``) or ROS 2 bag folders (sqlite3 or MCAP storage, with
their ``metadata.yaml``), read with ``rosbags``' :class:`~rosbags.highlevel.AnyReader`.
Times are the messages' header stamps (the bag's record time where a stamp is zero), in
seconds from the first message. The joints come from ``sensor_msgs/JointState``; the
measurement (in the measurement frame, m) is one of

- a pose topic (``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``,
  ``TransformStamped``, ``nav_msgs/Odometry``): ``world_T_tip`` rows;
- point topics, one per target (``geometry_msgs/PointStamped``, or the position of a pose
  topic): ``x_<id>, y_<id>, z_<id>`` rows;
- a frame pair looked up in ``/tf`` and ``/tf_static``: ``parent_T_child``, composed along
  the tree of transforms between the two frames.

A plateau is a maximal run of joint samples covered by windows of ``still_s`` seconds in
which every chain joint stays within ``still_rad`` (revolute) or ``still_m`` (prismatic);
samples further apart than ``still_s / 4`` (dropped messages) break a run. Joints and the
measurement are averaged over the plateau minus ``trim_s`` at each end; a measurement stamped
t was taken at robot time t − ``lag_s``.

Only the chosen topics are read, in one pass, their messages decoded in batches by
:mod:`urdfcal.data.bagdecode`; what is kept is the samples (times, joint values, measurements),
not the messages. Messages that cannot be used (a joint not finite, a zero quaternion, ...)
are skipped and counted; a recording that gives fewer messages than its index lists is an
error unless ``allow_partial``.
"""

from __future__ import annotations

import contextlib
import functools
import os
import stat
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.data.bagdecode import BatchDecoder, Joints, Samples, is_standard
from urdfcal.data.measurements import Measurements
from urdfcal.errors import RecordingError
from urdfcal.model.spatial import invert_transforms, transforms_from
from urdfcal.robot.chain import Chain

JOINT_STATE = "sensor_msgs/msg/JointState"
POINT_TYPES = ("geometry_msgs/msg/PointStamped",)
#: Pose message types and the attribute path to their (position, orientation) parent.
POSE_TYPES = {
    "geometry_msgs/msg/PoseStamped": ("pose",),
    "geometry_msgs/msg/PoseWithCovarianceStamped": ("pose", "pose"),
    "nav_msgs/msg/Odometry": ("pose", "pose"),
    "geometry_msgs/msg/TransformStamped": ("transform",),
}
TF_TYPE = "tf2_msgs/msg/TFMessage"
TF_TOPICS = ("/tf", "/tf_static")


@dataclass(frozen=True)
class Thresholds:
    """Plateau detection: joint stillness (rad, m) over ``still_s`` seconds, ``trim_s``
    seconds dropped at each end before averaging, the measurement clock's ``lag_s`` (s) and
    the largest measurement motion accepted in a plateau, ``still_mm`` (mm)."""

    still_rad: float = 1e-3
    still_m: float = 1e-4
    still_s: float = 1.0
    trim_s: float = 0.2
    lag_s: float = 0.0
    still_mm: float = 1.0


@dataclass(frozen=True)
class Source:
    """What measures the robot: exactly one of a pose topic, point topics (target id ->
    topic) or a ``(parent, child)`` frame pair of the tf tree."""

    pose_topic: str | None = None
    point_topics: tuple[tuple[str, str], ...] = ()
    tf: tuple[str, str] | None = None

    def describe(self) -> str:
        if self.pose_topic:
            return f"pose topic {self.pose_topic}"
        if self.point_topics:
            return "point topics " + ", ".join(f"{i}={t}" for i, t in self.point_topics)
        assert self.tf is not None
        return f"tf {self.tf[0]} -> {self.tf[1]}"


@dataclass(frozen=True)
class Extraction:
    """The rows found, the ``#`` comment lines for the CSV, the plateau counts, the messages
    skipped ({"topic: reason": count}) and, for a partial recording read with
    ``allow_partial``, what is missing ("" otherwise)."""

    data: Measurements
    comments: list[str]
    counts: dict[str, int]
    skipped: dict[str, int]
    partial: str


@dataclass(frozen=True)
class Series:
    """Time-stamped samples: ``t`` (M,) seconds from the recording's first message, sorted;
    ``values`` (M, 4, 4) transforms or (M, 3) points, m."""

    t: np.ndarray
    values: np.ndarray


def extract(
    chain: Chain,
    recording: str | os.PathLike[str],
    source: Source,
    *,
    joints_topic: str = "/joint_states",
    thresholds: Thresholds = Thresholds(),
    split_every: int | None = None,
    test_fraction: float | None = None,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    allow_partial: bool = False,
) -> Extraction:
    """Rows of ``chain``'s joints and the measurement at every static plateau of
    ``recording``. Raises :class:`RecordingError` (one line) for an unreadable recording, a
    missing topic or frame, a wrong message type, a chain joint the messages never carry,
    fewer than two usable plateaus, or a recording that gives fewer messages than its index
    lists (with ``allow_partial``: the rows from what was read, and ``partial`` says so).
    ``progress`` receives the messages read so far and the total the index lists."""
    th = thresholds
    if not th.trim_s <= th.still_s / 4:  # then every averaging window holds a sample
        raise RecordingError(
            f"--trim-s {th.trim_s:g} must be at most a quarter of --still-s {th.still_s:g}"
        )
    name = os.fspath(recording)
    if sum((bool(source.pose_topic), bool(source.point_topics), source.tf is not None)) != 1:
        raise RecordingError("give exactly one of --pose-topic, --point-topic or --tf")
    ids = [target for target, _ in source.point_topics]
    if len(set(ids)) < len(ids):
        twice = sorted({i for i in ids if ids.count(i) > 1})
        raise RecordingError(f"--point-topic: target id(s) {', '.join(twice)} given twice")
    read = _read(Path(recording), chain, source, joints_topic, progress, allow_partial)
    streams, storage, kinds = read.streams, read.storage, read.kinds
    t, q = streams.pop(joints_topic)
    topics = ", ".join(
        f"{topic} ({kind}, {count} messages)" for topic, (kind, count) in kinds.items()
    )
    tol = np.array([th.still_m if j.prismatic else th.still_rad for j in chain.joints])
    runs = find_plateaus(t, q, tol, th.still_s)
    if not len(runs):
        raise RecordingError(f"{name}: {_no_plateau(chain, t, q, tol, th)}")
    a = np.searchsorted(t, t[runs[:, 0]] + th.trim_s, side="left")
    b = np.searchsorted(t, t[runs[:, 1]] - th.trim_s, side="right")
    spans = _segment_max(q, a, b) - _segment_min(q, a, b)
    drifting = np.any(spans > tol, axis=1)
    windows = np.stack([t[runs[:, 0]] + th.trim_s, t[runs[:, 1]] - th.trim_s], axis=1)
    q_mean = _segment_mean(q, a, b)
    continuous = np.array([j.continuous for j in chain.joints])
    q_mean[:, continuous] = np.angle(np.exp(1j * q_mean[:, continuous]))
    counts = {"plateaus": len(runs), "joints_drifting": int(drifting.sum())}
    counts["messages_skipped"] = sum(read.skipped.values())

    measured = _measure(name, source, streams, windows + th.lag_s, th.still_mm / 1000.0)
    keep = ~drifting & measured.usable
    counts["no_measurement"] = int((~drifting & measured.missing).sum())
    counts["measurement_moving"] = int((~drifting & ~measured.missing & ~measured.usable).sum())
    counts["rows"] = int(keep.sum())
    if counts["rows"] < 2:
        raise RecordingError(
            f"{name}: {counts['plateaus']} plateau(s) found but only {counts['rows']} with a "
            f"steady measurement ({skipped_text(counts)}; messages skipped: "
            f"{messages_text(read.skipped)}); a fit needs at least 2: check the measurement "
            "source, --lag and --still-mm"
        )
    split = _split(counts["rows"], split_every, test_fraction, seed)
    poses = measured.poses[keep] if measured.poses is not None else None
    points = measured.points[keep] if measured.points is not None else None
    target_ids = tuple(i for i, _ in source.point_topics) or ("tip",)
    data = Measurements.of_rows(
        chain.joints,
        q_mean[keep],
        poses=poses,
        points=points,
        target_ids=target_ids,
        split=split,
        path=name,
    )
    comments = [
        f"recording: {name} ({storage}), chain {chain.base} -> {chain.tip}",
        f"joints topic {joints_topic}, measurement from {source.describe()}; topics read: "
        + topics,
        f"thresholds: still-rad {th.still_rad:g} rad, still-m {th.still_m:g} m, still-s "
        f"{th.still_s:g} s, trim-s {th.trim_s:g} s, lag {th.lag_s:g} s, still-mm "
        f"{th.still_mm:g} mm",
        f"plateaus: {counts['plateaus']} found, {counts['rows']} rows; skipped: "
        + skipped_text(counts),
        "messages skipped: " + messages_text(read.skipped),
        *([f"PARTIAL RECORDING (--allow-partial): {read.partial}"] if read.partial else []),
        "plateau windows (s from the first message, robot clock): "
        + " ".join(f"{w0:.3f}-{w1:.3f}" for w0, w1 in windows[keep]),
    ]
    if split_every:
        comments.append(
            f"split: rows {split_every}, {2 * split_every}, ... are test (--split-every "
            f"{split_every})"
        )
    elif test_fraction:
        comments.append(f"split: a fraction {test_fraction:g} of the rows is test, seed {seed}")
    return Extraction(
        data=data,
        comments=comments,
        counts=counts,
        skipped=read.skipped,
        partial=read.partial,
    )


def find_plateaus(t: np.ndarray, q: np.ndarray, tol: np.ndarray, still_s: float) -> np.ndarray:
    """(P, 2) first and last sample index of each plateau of joint samples ``q`` (N, n) at
    times ``t`` (N,) sorted, s: maximal runs covered by windows of at least ``still_s``
    seconds over which every joint's range stays within ``tol`` (n,); a gap between samples
    longer than ``still_s / 4`` ends a run."""
    start, end, valid = _windows(t, still_s)
    span = _window_range(q, start, np.where(valid, end, start))
    still = valid & np.all(span <= tol, axis=1)
    cover = np.zeros(len(t) + 1, dtype=np.int64)
    np.add.at(cover, start[still], 1)
    np.add.at(cover, end[still] + 1, -1)
    covered = np.cumsum(cover[:-1]) > 0
    segment = _segments(t, still_s)
    joined = np.r_[False, covered[1:] & covered[:-1] & (segment[1:] == segment[:-1])]
    firsts = np.flatnonzero(covered & ~joined)
    lasts = np.flatnonzero(covered & ~np.r_[joined[1:], False])
    return np.stack([firsts, lasts], axis=1)


def _segments(t: np.ndarray, still_s: float) -> np.ndarray:
    """(N,) run number of each sample: a gap longer than ``still_s / 4`` starts a new one."""
    return np.r_[0, np.cumsum(np.diff(t) > still_s / 4)]


def _windows(t: np.ndarray, still_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample i: the window [i, end_i] (the first sample at least ``still_s`` later) and
    whether it exists without a gap."""
    start = np.arange(len(t))
    end = np.searchsorted(t, t + still_s, side="left")
    valid = end < len(t)
    end = np.minimum(end, len(t) - 1)
    segment = _segments(t, still_s)
    return start, end, valid & (segment[end] == segment)


#: Windows whose ranges are taken at once (the temporaries stay a few MB).
_BLOCK = 1 << 16


def _window_range(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """max − min of ``q`` (N, n) over the rows lo..hi (inclusive) of each window, (W, n): a
    sparse table built one power of two at a time (memory O(N·n))."""
    length = hi - lo + 1
    level = np.frexp(length)[1] - 1  # floor(log2(length))
    top, bottom = q.copy(), q.copy()  # max and min over rows [i, i + 2**k)
    out = np.empty((len(lo), q.shape[1]))
    for k in range(int(level.max()) + 1):
        picks = np.flatnonzero(level == k)
        for pick in np.split(picks, range(_BLOCK, len(picks), _BLOCK)):  # bounded temporaries
            a, b = lo[pick], hi[pick] - (1 << k) + 1
            out[pick] = np.maximum(top[a], top[b]) - np.minimum(bottom[a], bottom[b])
        step = 1 << k
        top = np.maximum(top[:-step], top[step:])
        bottom = np.minimum(bottom[:-step], bottom[step:])
    return out


def _no_plateau(chain: Chain, t: np.ndarray, q: np.ndarray, tol: np.ndarray, th) -> str:
    """Why no plateau was found: the largest joint motion in the quietest window."""
    start, end, valid = _windows(t, th.still_s)
    flags = f"--still-rad {th.still_rad:g} / --still-m {th.still_m:g}"
    if not valid.any():
        interval = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        return (
            f"no static plateau found: the joint messages ({len(t)}, median interval "
            f"{interval:.3g} s) never span --still-s {th.still_s:g} s without a gap longer than "
            f"{th.still_s / 4:g} s (a quarter of it); record longer stops or, for sparse "
            "messages, give a longer --still-s"
        )
    span = _window_range(q, start[valid], end[valid]) / tol
    worst = span.max(axis=1)
    w = int(np.argmin(worst))
    j = int(np.argmax(span[w]))
    joint = chain.joints[j]
    unit = "m" if joint.prismatic else "rad"
    return (
        f"no static plateau found: no {th.still_s:g} s window where every chain joint stays "
        f"within {flags}; the quietest window (at {t[start[valid][w]]:.3f} s) still moves "
        f"joint '{joint.name}' by {span[w, j] * tol[j]:.4g} {unit}: raise the thresholds or "
        "shorten --still-s"
    )


def skipped_text(counts: dict[str, int]) -> str:
    """The skipped plateaus by reason, in words."""
    return (
        f"{counts['joints_drifting']} with drifting joints, {counts['no_measurement']} "
        f"without a measurement, {counts['measurement_moving']} with the measurement "
        "moving more than --still-mm"
    )


def messages_text(skipped: dict[str, int]) -> str:
    """The skipped messages by topic and reason, in words ("none" if none)."""
    return ", ".join(f"{count} ({why})" for why, count in skipped.items()) or "none"


def _split(rows: int, every: int | None, fraction: float | None, seed: int) -> np.ndarray:
    """(rows,) "train" / "test": every ``every``-th row test, or a seeded random fraction."""
    split = np.full(rows, "train")
    if every:
        split[every - 1 :: every] = "test"
    elif fraction:
        count = int(round(fraction * rows))
        split[np.random.default_rng(seed).choice(rows, size=count, replace=False)] = "test"
    return split


def _segment_bounds(values: np.ndarray, a: np.ndarray, b: np.ndarray):
    """Rows [a_k, b_k) of ``values`` as reduceat indices (on values padded with one row)."""
    padded = np.concatenate([values, values[-1:]])
    return padded, np.stack([a, b], axis=1).reshape(-1)


def _segment_mean(values: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean of rows [a_k, b_k) of ``values`` per k (every range non-empty, increasing)."""
    padded, idx = _segment_bounds(values, a, b)
    counts = (b - a).reshape((-1,) + (1,) * (values.ndim - 1))
    return np.add.reduceat(padded, idx, axis=0)[::2] / counts


def _segment_max(values: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    padded, idx = _segment_bounds(values, a, b)
    return np.maximum.reduceat(padded, idx, axis=0)[::2]


def _segment_min(values: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    padded, idx = _segment_bounds(values, a, b)
    return np.minimum.reduceat(padded, idx, axis=0)[::2]


# --- the measurement over the plateau windows ---------------------------------------------


@dataclass(frozen=True)
class _Measured:
    """Per plateau: the averaged pose (P, 4, 4) or points (P, K, 3, NaN if unseen), whether
    it has a measurement at all and whether it is usable (seen and steady)."""

    poses: np.ndarray | None
    points: np.ndarray | None
    missing: np.ndarray
    usable: np.ndarray


def _measure(name, source: Source, streams, windows: np.ndarray, still: float) -> _Measured:
    """Average the measurement over ``windows`` (P, 2), measurement clock, s."""
    if source.point_topics:
        columns = [
            _average(_as_points(streams[topic]), windows, still) for _, topic in source.point_topics
        ]
        points = np.stack([c[0] for c in columns], axis=1)
        seen = np.stack([c[1] for c in columns], axis=1)
        steady = np.stack([c[2] for c in columns], axis=1)
        points[~(seen & steady)] = np.nan
        return _Measured(None, points, ~seen.any(axis=1), (seen & steady).any(axis=1))
    series = streams[source.pose_topic] if source.pose_topic else _tf_series(name, source, streams)
    poses, seen, steady = _average(series, windows, still)
    return _Measured(poses, None, ~seen, seen & steady)


def _average(series: Series, windows: np.ndarray, still: float):
    """Per window: the mean (transforms: positions averaged, rotations by
    :meth:`Rotation.mean`), whether any sample falls in it, and whether every position stays
    within ``still`` (m) of the mean."""
    a = np.searchsorted(series.t, windows[:, 0], side="left")
    b = np.searchsorted(series.t, windows[:, 1], side="right")
    seen = b > a
    pose = series.values.ndim == 3
    shape = (len(windows), 4, 4) if pose else (len(windows), 3)
    mean = np.full(shape, np.nan)
    steady = np.zeros(len(windows), dtype=bool)
    if not seen.any():
        return mean, seen, steady
    a, b = a[seen], b[seen]
    positions = series.values[:, :3, 3] if pose else series.values
    centre = _segment_mean(positions, a, b)
    counts = b - a
    rows = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    rows += np.repeat(a, counts)
    label = np.repeat(np.arange(len(a)), counts)
    deviation = np.linalg.norm(positions[rows] - centre[label], axis=1)
    steady[seen] = np.maximum.reduceat(deviation, np.r_[0, np.cumsum(counts)[:-1]]) <= still
    if pose:
        rotations = [
            Rotation.from_matrix(series.values[i:j, :3, :3]).mean().as_matrix()
            for i, j in zip(a, b, strict=True)
        ]
        mean[seen] = transforms_from(np.array(rotations), centre)
    else:
        mean[seen] = centre
    return mean, seen, steady


# --- reading the recording ----------------------------------------------------------------

#: Messages decoded together (per connection); the raw bytes held at once stay this small.
BATCH = 8192
#: Largest chunk (uncompressed bytes) a recording's index may declare, and largest
#: metadata.yaml read.
CHUNK_LIMIT = 256 * 2**20
METADATA_LIMIT = 16 * 2**20


@dataclass
class _Read:
    """What one pass over the recording gave: joint samples (t, q) for the chain, the
    measurement streams ({topic: Series}; tf topics as lists of Samples), the storage, the
    topics read ({topic: (type, count in the index)}), the messages skipped by reason, and
    the partial-recording warning ("" if every indexed message was read)."""

    streams: dict
    storage: str
    kinds: dict[str, tuple[str, int]]
    skipped: dict[str, int]
    partial: str


class _Sink:
    """One connection's messages waiting to be decoded in a batch, and what was decoded."""

    def __init__(self, topic: str, decoder: BatchDecoder) -> None:
        self.topic, self.decoder = topic, decoder
        self.raws: list[bytes] = []
        self.records: list[int] = []  # record time, ns
        self.order: list[int] = []  # arrival number in the whole pass
        self.joints: list[Joints] = []
        self.samples: list[Samples] = []
        self.mismatched: dict[tuple[str, ...], int] = {}
        self.read = self.undecodable = 0

    def flush(self, t0: int) -> None:
        """Decode the waiting messages: stamps become seconds from ``t0`` (ns; the record time
        where a stamp is zero), indices arrival numbers."""
        if not self.raws:
            return
        try:
            decoded = self.decoder.decode(self.raws, 0)
        except Exception as err:  # noqa: BLE001 - rosbags' deserialiser on untrusted bytes
            raise RecordingError(
                f"cannot decode a {self.topic} message ({_one_line(err)})"
            ) from None
        records = np.array(self.records, dtype=np.int64)
        order = np.array(self.order, dtype=np.int64)
        for part in (*decoded.joints, *decoded.samples):
            ns = np.where(part.ns != 0, part.ns, records[part.index])
            part.ns = (ns - t0).astype(float) * 1e-9  # now seconds
            part.index = order[part.index]
        self.joints += decoded.joints
        self.samples += decoded.samples
        self.undecodable += decoded.undecodable
        for names, count in decoded.mismatched.items():
            self.mismatched[names] = self.mismatched.get(names, 0) + count
        self.read += len(self.raws)
        self.raws, self.records, self.order = [], [], []


def _read(
    path: Path, chain: Chain, source: Source, joints_topic: str, progress, allow_partial: bool
) -> _Read:
    """One pass over the recording, decoding only the wanted topics in batches (MCAP chunks
    inflated to their declared size at most)."""
    with _bounded_mcap_chunks():
        return _read_bag(path, chain, source, joints_topic, progress, allow_partial)


def _read_bag(
    path: Path, chain: Chain, source: Source, joints_topic: str, progress, allow_partial: bool
) -> _Read:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    name = os.fspath(path)
    bag = _bag_path(path)
    roles = [("--joints-topic", joints_topic, (JOINT_STATE,))]
    if source.pose_topic:
        roles.append(("--pose-topic", source.pose_topic, tuple(POSE_TYPES)))
    roles += [("--point-topic", t, POINT_TYPES + tuple(POSE_TYPES)) for _, t in source.point_topics]
    wanted = {topic: types for _, topic, types in roles}
    if len(wanted) < len(roles):
        topics = [topic for _, topic, _ in roles]
        twice = sorted({topic for topic in topics if topics.count(topic) > 1})
        raise RecordingError(f"topic(s) {', '.join(twice)} given for two roles: give each once")
    _check_files(name, bag)
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except Exception as err:  # noqa: BLE001 - any failure of rosbags on untrusted bytes
        raise RecordingError(
            f"{name}: cannot read the recording ({_one_line(err)}); expected a ROS 1 .bag file "
            "or a ROS 2 bag folder with its metadata.yaml"
        ) from None
    try:
        _check_index(name, reader)
        topics = reader.topics
        for topic, types in wanted.items():
            _check_topic(name, topics, topic, types)
        if source.tf is not None:
            present = [topic for topic in TF_TOPICS if topic in topics]
            if not present:
                raise RecordingError(
                    f"{name}: no /tf or /tf_static topic for --tf; the recording has: "
                    f"{_listing(topics)}"
                )
            for topic in present:
                _check_topic(name, topics, topic, (TF_TYPE,))
                wanted[topic] = (TF_TYPE,)
        connections = [c for c in reader.connections if c.topic in wanted]
        ros1 = not reader.is2
        sinks = {
            c.id: _Sink(
                c.topic,
                BatchDecoder(
                    c.msgtype,
                    ros1,
                    _deserialiser(reader, c.msgtype),
                    is_standard(reader.typestore, c.msgtype, ros1),
                    skip_bad=allow_partial,
                ),
            )
            for c in connections
        }
        kinds = {topic: (topics[topic].msgtype, topics[topic].msgcount) for topic in wanted}
        total = sum(count for _, count in kinds.values())
        t0, done, stopped = None, 0, ""
        try:
            for connection, stamp, raw in reader.messages(connections=connections):
                if t0 is None:
                    t0 = stamp
                sink = sinks[connection.id]
                sink.raws.append(raw)
                sink.records.append(stamp)
                sink.order.append(done)
                done += 1
                if len(sink.raws) >= BATCH:
                    sink.flush(t0)
                if progress is not None and not done % 4096:
                    progress(done, total)
        except RecordingError as err:
            raise RecordingError(f"{name}: {err}") from None
        except Exception as err:  # noqa: BLE001 - any failure of rosbags on untrusted bytes
            if not allow_partial:
                raise RecordingError(
                    f"{name}: cannot read the messages after {done} of {total} "
                    f"({_one_line(err)}); --allow-partial uses the messages read before"
                ) from None
            stopped = f"reading stopped after {done} messages ({_one_line(err)})"
        try:
            for sink in sinks.values():
                sink.flush(t0 or 0)
        except RecordingError as err:
            raise RecordingError(f"{name}: {err}") from None
        if progress is not None:
            progress(done, total)
    finally:
        reader.close()
    partial = _partial(name, sinks, kinds, stopped, allow_partial)
    storage = "ROS 1 bag"
    if bag.is_dir():
        files = {f.suffix for f in bag.iterdir()}
        storage = "ROS 2 bag, " + ("MCAP" if ".mcap" in files else "sqlite3") + " storage"
    skipped: dict[str, int] = {}
    streams: dict = {}
    for topic in wanted:
        mine = [s for s in sinks.values() if s.topic == topic]
        if sum(s.undecodable for s in mine):
            skipped[f"{topic}: undecodable (--allow-partial)"] = sum(s.undecodable for s in mine)
        if topic == joints_topic:
            streams[topic] = _joint_series(name, chain, topic, mine, skipped)
        elif topic in TF_TOPICS:
            streams[topic] = _valid([x for s in mine for x in s.samples], topic, True, skipped)
        else:
            samples = _valid(
                [x for s in mine for x in s.samples], topic, _is_pose(source, topic), skipped
            )
            streams[topic] = _to_series(samples, _is_pose(source, topic))
    return _Read(streams, storage, kinds, skipped, partial)


def _deserialiser(reader, msgtype: str):
    """rosbags' deserialiser of ``msgtype`` messages for ``reader``."""
    return lambda raw: reader.deserialize(raw, msgtype)


def _is_pose(source: Source, topic: str) -> bool:
    return topic == source.pose_topic


def _partial(name: str, sinks, kinds, stopped: str, allow: bool) -> str:
    """ "" when every message the index lists was read; else an error or, with ``allow``,
    the warning's text with the counts."""
    read: dict[str, int] = {}
    for sink in sinks.values():
        read[sink.topic] = read.get(sink.topic, 0) + sink.read
    short = [
        f"{topic} {read.get(topic, 0)} of {count}"
        for topic, (_, count) in kinds.items()
        if read.get(topic, 0) < count
    ]
    if not short and not stopped:
        return ""
    counts = ", ".join(short) or "every topic complete"
    text = (
        "the recording is damaged or ends early: messages read per topic against its "
        f"index: {counts}"
    )
    if stopped:
        text += f"; {stopped}"
    if not allow:
        raise RecordingError(f"{name}: {text}; --allow-partial uses what was read")
    return text


def _check_files(name: str, bag: Path) -> None:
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


def _check_index(name: str, reader) -> None:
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
                raise RecordingError(f"{name}: the chunk at byte {pos}: {_one_line(err)}") from None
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
def _bounded_mcap_chunks():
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


def _bag_path(path: Path) -> Path:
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


def _listing(topics) -> str:
    return ", ".join(f"{t} ({info.msgtype})" for t, info in sorted(topics.items())) or "no topics"


def _check_topic(name: str, topics, topic: str, types: Sequence[str]) -> None:
    if topic not in topics:
        raise RecordingError(f"{name}: no topic {topic}; the recording has: {_listing(topics)}")
    found = topics[topic].msgtype
    if found not in types:
        raise RecordingError(
            f"{name}: topic {topic} carries {found}, expected {' or '.join(types)}"
        )


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def _concat(samples: list[Samples]) -> Samples:
    """The samples of one topic in arrival order (batches decode out of order)."""
    if not samples:
        empty = np.zeros((0, 3))
        return Samples(np.zeros(0, dtype=np.int64), np.zeros(0), empty, np.zeros((0, 4)), [])
    index = np.concatenate([s.index for s in samples])
    order = np.argsort(index, kind="stable")
    frames = [f for s in samples for f in (s.frames or [None] * len(s.index))]
    return Samples(
        index[order],
        np.concatenate([s.ns for s in samples])[order],
        np.concatenate([s.xyz for s in samples])[order],
        np.concatenate([s.xyzw for s in samples])[order],
        [frames[i] for i in order],
    )


def _valid(parts: list[Samples], topic: str, pose: bool, skipped: dict[str, int]) -> Samples:
    """The samples in arrival order without those whose position (and, for a pose, quaternion)
    is not finite or whose quaternion is zero; those are counted in ``skipped``."""
    samples = _concat(parts)
    good = np.isfinite(samples.xyz).all(axis=1)
    if pose:
        norm = np.linalg.norm(samples.xyzw, axis=1)
        good &= np.isfinite(norm) & (norm > 0)
    bad = int((~good).sum())
    if bad:
        what = (
            "position or quaternion not finite, or a zero quaternion"
            if pose
            else "position not finite"
        )
        skipped[f"{topic}: {what}"] = bad
        keep = np.flatnonzero(good)
        samples = Samples(
            samples.index[keep],
            samples.ns[keep],
            samples.xyz[keep],
            samples.xyzw[keep],
            [samples.frames[i] for i in keep],
        )
    return samples


def _to_series(samples: Samples, pose: bool) -> Series:
    """Series of a measurement topic, sorted by time (stable: arrival order within a time):
    transforms for the pose topic, points otherwise (a pose topic read as a point: its
    position)."""
    order = np.argsort(samples.ns, kind="stable")
    if not pose:
        return Series(samples.ns[order], samples.xyz[order])
    poses = transforms_from(Rotation.from_quat(samples.xyzw).as_matrix(), samples.xyz)
    return Series(samples.ns[order], poses[order])


def _as_points(series: Series) -> Series:
    return series if series.values.ndim == 2 else Series(series.t, series.values[:, :3, 3])


def _joint_series(
    name: str, chain: Chain, topic: str, sinks: list[_Sink], skipped: dict[str, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Times (N,) sorted and chain joint values (N, n) from JointState samples; messages
    that lack a chain joint (another publisher's joints), carry a position count unlike their
    name count or a non-finite chain joint are left out and counted in ``skipped``, other
    joints are ignored. Continuous joints are unwrapped over time."""
    wanted = chain.names
    groups: dict[tuple[str, ...], list[Joints]] = {}
    for part in sorted((p for s in sinks for p in s.joints), key=lambda p: int(p.index[0])):
        groups.setdefault(part.names, []).append(part)
    seen: set[str] = set()
    lacking = 0
    for sink in sinks:
        for names, count in sink.mismatched.items():
            seen.update(names)
            key = f"{topic}: position count unlike the name count"
            skipped[key] = skipped.get(key, 0) + count
    times, values = [], []
    for names, parts in groups.items():
        seen.update(names)
        count = sum(len(p.index) for p in parts)
        if not set(wanted) <= set(names):
            lacking += count
            continue
        index = np.concatenate([p.index for p in parts])
        order = np.argsort(index, kind="stable")
        times.append(np.concatenate([p.ns for p in parts])[order])
        columns = [names.index(j) for j in wanted]
        values.append(np.concatenate([p.positions for p in parts])[order][:, columns])
    if lacking:
        skipped[f"{topic}: not naming every chain joint"] = lacking
    if not times:
        if not groups and not seen:
            raise RecordingError(f"{name}: topic {topic} has no messages")
        missing = [j for j in wanted if j not in seen]
        if missing:
            raise RecordingError(
                f"{name}: the {topic} messages never name chain joint(s) "
                f"{', '.join(missing)} (they name {', '.join(sorted(seen))}); check the URDF "
                "and --base/--tip"
            )
        raise RecordingError(
            f"{name}: no {topic} message carries the positions of all chain joints "
            f"{', '.join(wanted)} at once"
        )
    t = np.concatenate(times)
    q = np.concatenate(values)
    order = np.argsort(t, kind="stable")
    t, q = t[order], q[order]
    bad = ~np.isfinite(q).all(axis=1)
    if bad.any():
        skipped[f"{topic}: a chain joint not finite"] = int(bad.sum())
    t, q = t[~bad], q[~bad]
    continuous = [j.continuous for j in chain.joints]
    q[:, continuous] = np.unwrap(q[:, continuous], axis=0)
    return t, q


def _tf_series(name: str, source: Source, streams) -> Series:
    """parent_T_child at the stamps of the busiest moving transform on the path between the
    two frames (the other moving transforms taken at their latest sample before)."""
    assert source.tf is not None
    parent, child = source.tf
    edges: dict[tuple[str, str], list[tuple[Samples, np.ndarray, bool]]] = {}
    for topic in TF_TOPICS:
        if topic not in streams:
            continue
        samples = streams[topic]
        pairs = [(p.lstrip("/"), c.lstrip("/")) for p, c in samples.frames]
        members: dict[tuple[str, str], list[int]] = {}
        for k, pair in enumerate(pairs):
            members.setdefault(pair, []).append(k)
        for pair, rows in members.items():
            edges.setdefault(pair, []).append((samples, np.array(rows), topic == "/tf_static"))
    frames = {f for edge in edges for f in edge}
    for frame in (parent, child):
        if frame not in frames:
            raise RecordingError(
                f"{name}: no frame '{frame}' in /tf or /tf_static; the frames are: "
                f"{', '.join(sorted(frames)) or 'none'}"
            )
    path = _tree_path(edges, parent, child)
    if path is None:
        raise RecordingError(
            f"{name}: the tf frames '{parent}' and '{child}' are not connected by transforms"
        )
    series = []
    for edge, forward in path:
        parts = edges[edge]
        static = all(part[2] for part in parts)
        t = np.concatenate([samples.ns[rows] for samples, rows, _ in parts])
        poses = transforms_from(
            Rotation.from_quat(
                np.concatenate([samples.xyzw[rows] for samples, rows, _ in parts])
            ).as_matrix(),
            np.concatenate([samples.xyz[rows] for samples, rows, _ in parts]),
        )
        order = np.argsort(t, kind="stable")
        t, poses = t[order], poses[order]
        if not forward:
            poses = invert_transforms(poses)
        series.append((static, t, poses))
    moving = [s for s in series if not s[0]]
    if not moving:
        raise RecordingError(
            f"{name}: every transform from '{parent}' to '{child}' is static: it cannot measure "
            "the robot"
        )
    t = max(moving, key=lambda s: len(s[1]))[1]
    t = t[t >= max(s[1][0] for s in moving)]
    out = np.broadcast_to(np.eye(4), (len(t), 4, 4))
    for static, times, poses in series:
        at = len(times) - 1 if static else np.searchsorted(times, t, side="right") - 1
        out = out @ poses[at]
    return Series(t, np.array(out))


def _tree_path(edges, start: str, goal: str):
    """[(edge, forward)] from ``start`` to ``goal`` through the tf edges (parent, child), or
    None: breadth-first over the frames, an edge walked child-to-parent is inverted."""
    links: dict[str, list] = {}
    for parent, child in edges:
        links.setdefault(parent, []).append(((parent, child), True, child))
        links.setdefault(child, []).append(((parent, child), False, parent))
    previous: dict[str, tuple | None] = {start: None}
    frontier = [start]
    while frontier and goal not in previous:
        following = []
        for frame in frontier:
            for edge, forward, other in links.get(frame, []):
                if other not in previous:
                    previous[other] = (frame, edge, forward)
                    following.append(other)
        frontier = following
    if goal not in previous:
        return None
    path = []
    frame = goal
    while previous[frame] is not None:
        before, edge, forward = previous[frame]
        path.append((edge, forward))
        frame = before
    return path[::-1]
