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
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.chain import Chain
from urdfcal.errors import RecordingError
from urdfcal.measurements import Measurements
from urdfcal.spatial import invert_transforms, transforms_from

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
    """The rows found, the ``#`` comment lines for the CSV and the plateau counts."""

    data: Measurements
    comments: list[str]
    counts: dict[str, int]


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
    progress: Callable[[int], None] | None = None,
) -> Extraction:
    """Rows of ``chain``'s joints and the measurement at every static plateau of
    ``recording``. Raises :class:`RecordingError` (one line) for an unreadable recording, a
    missing topic or frame, a wrong message type, a chain joint the messages never carry, or
    fewer than two usable plateaus. ``progress`` receives the count of messages read."""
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
    streams, storage, kinds = _read(Path(recording), chain, source, joints_topic, progress)
    t, q = _joint_series(name, chain, joints_topic, streams.pop(joints_topic))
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

    measured = _measure(name, source, streams, windows + th.lag_s, th.still_mm / 1000.0)
    keep = ~drifting & measured.usable
    counts["no_measurement"] = int((~drifting & measured.missing).sum())
    counts["measurement_moving"] = int((~drifting & ~measured.missing & ~measured.usable).sum())
    counts["rows"] = int(keep.sum())
    if counts["rows"] < 2:
        raise RecordingError(
            f"{name}: {counts['plateaus']} plateau(s) found but only {counts['rows']} with a "
            f"steady measurement ({skipped_text(counts)}); a fit needs at least 2: check the "
            "measurement source, --lag and --still-mm"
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
    return Extraction(data=data, comments=comments, counts=counts)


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


def _window_range(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """max − min of ``q`` (N, n) over the rows lo..hi (inclusive) of each window, (W, n): a
    sparse table built one power of two at a time (memory O(N·n))."""
    length = hi - lo + 1
    level = np.frexp(length)[1] - 1  # floor(log2(length))
    top, bottom = q.copy(), q.copy()  # max and min over rows [i, i + 2**k)
    out = np.empty((len(lo), q.shape[1]))
    for k in range(int(level.max()) + 1):
        pick = np.flatnonzero(level == k)
        if len(pick):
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


def _read(path: Path, chain: Chain, source: Source, joints_topic: str, progress):
    """One pass over the recording: {topic: Series} for the measurement topics, the joint
    topic as [(t, names, positions)] and the tf topics as [(t, parent, child, xyz, xyzw,
    static)] per message; the storage ("ROS 1 bag", ...) and {topic: (type, count)}."""
    from rosbags.highlevel import AnyReader, AnyReaderError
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
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as err:
        raise RecordingError(
            f"{name}: cannot read the recording ({_one_line(err)}); expected a ROS 1 .bag file "
            "or a ROS 2 bag folder with its metadata.yaml"
        ) from None
    try:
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
        samples: dict[str, list] = {topic: [] for topic in wanted}
        decoders = {topic: _decoder(topic, joints_topic) for topic in wanted}
        t0 = None
        try:
            for connection, stamp, raw in reader.messages(connections=connections):
                message = reader.deserialize(raw, connection.msgtype)
                t0 = stamp if t0 is None else t0
                decoders[connection.topic](samples[connection.topic], message, stamp, t0)
                if progress is not None:
                    progress(1)
        except (AnyReaderError, OSError, ValueError, KeyError, EOFError) as err:
            raise RecordingError(f"{name}: cannot read the messages ({_one_line(err)})") from None
        kinds = {topic: (topics[topic].msgtype, topics[topic].msgcount) for topic in wanted}
    finally:
        reader.close()
    storage = "ROS 1 bag"
    if bag.is_dir():
        files = {f.suffix for f in bag.iterdir()}
        storage = "ROS 2 bag, " + ("MCAP" if ".mcap" in files else "sqlite3") + " storage"
    streams = {}
    for topic, rows in samples.items():
        if topic == joints_topic or topic in TF_TOPICS:
            streams[topic] = rows
        else:
            streams[topic] = _to_series(rows)
    return streams, storage, kinds


def _bag_path(path: Path) -> Path:
    """The path AnyReader opens: a .bag file, or the ROS 2 bag folder (also when given one of
    its storage files or its metadata.yaml)."""
    if path.is_file() and path.suffix in (".db3", ".mcap", ".yaml"):
        if (path.parent / "metadata.yaml").exists():
            return path.parent
    if not path.exists():
        raise RecordingError(f"{path}: no such file or folder")
    if path.is_file() and path.suffix != ".bag":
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


def _stamp(message, record: int, t0: int) -> float:
    """Seconds from the first message: the header stamp, or the record time if it is zero."""
    stamp = message.header.stamp
    ns = stamp.sec * 1_000_000_000 + stamp.nanosec
    return ((ns if ns else record) - t0) * 1e-9


def _decoder(topic: str, joints_topic: str):
    """A function appending one message's samples to its topic's list."""
    if topic == joints_topic:

        def joints(rows, message, record, t0):
            rows.append((_stamp(message, record, t0), tuple(message.name), message.position))

        return joints
    if topic in TF_TOPICS:
        static = topic == "/tf_static"

        def tf(rows, message, record, t0):
            for tr in message.transforms:
                rows.append(
                    (
                        _stamp(tr, record, t0),
                        tr.header.frame_id.lstrip("/"),
                        tr.child_frame_id.lstrip("/"),
                        _vector(tr.transform.translation),
                        _quaternion(tr.transform.rotation),
                        static,
                    )
                )

        return tf

    def measurement(rows, message, record, t0):
        kind = message.__msgtype__
        if kind in POINT_TYPES:
            rows.append((_stamp(message, record, t0), _vector(message.point), None))
            return
        body = message
        for attribute in POSE_TYPES[kind]:
            body = getattr(body, attribute)
        if kind == "geometry_msgs/msg/TransformStamped":
            position, orientation = body.translation, body.rotation
        else:
            position, orientation = body.position, body.orientation
        rows.append((_stamp(message, record, t0), _vector(position), _quaternion(orientation)))

    return measurement


def _vector(v) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _quaternion(r) -> tuple[float, float, float, float]:
    return (r.x, r.y, r.z, r.w)


def _to_series(rows: list) -> Series:
    """Series of the decoded measurement samples, sorted by time: points (a point topic, or
    a pose topic read as a point) or transforms."""
    t = np.array([row[0] for row in rows], dtype=float)
    positions = np.array([row[1] for row in rows], dtype=float).reshape(-1, 3)
    order = np.argsort(t, kind="stable")
    if not rows or rows[0][2] is None:
        return Series(t[order], positions[order])
    quaternions = np.array([row[2] for row in rows], dtype=float)
    poses = transforms_from(Rotation.from_quat(quaternions).as_matrix(), positions)
    return Series(t[order], poses[order])


def _as_points(series: Series) -> Series:
    return series if series.values.ndim == 2 else Series(series.t, series.values[:, :3, 3])


def _joint_series(name: str, chain: Chain, topic: str, rows: list) -> tuple[np.ndarray, np.ndarray]:
    """Times (N,) sorted and chain joint values (N, n) from JointState samples; messages
    that lack a chain joint (another publisher's joints) are left out, other joints are
    ignored. Continuous joints are unwrapped over time."""
    wanted = chain.names
    times, values = [], []
    seen: set[str] = set()
    groups: dict[tuple[str, ...], list[int]] = {}
    for k, (_, names, _) in enumerate(rows):
        groups.setdefault(names, []).append(k)
    for names, members in groups.items():
        seen.update(names)
        if not set(wanted) <= set(names):
            continue
        index = [names.index(j) for j in wanted]
        positions = [rows[k][2] for k in members if len(rows[k][2]) == len(names)]
        if positions:
            times.append(np.array([rows[k][0] for k in members if len(rows[k][2]) == len(names)]))
            values.append(np.asarray(positions, dtype=float)[:, index])
    if not times:
        if not rows:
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
    t, q = t[~bad], q[~bad]
    continuous = [j.continuous for j in chain.joints]
    q[:, continuous] = np.unwrap(q[:, continuous], axis=0)
    return t, q


def _tf_series(name: str, source: Source, streams) -> Series:
    """parent_T_child at the stamps of the busiest moving transform on the path between the
    two frames (the other moving transforms taken at their latest sample before)."""
    assert source.tf is not None
    parent, child = source.tf
    rows = [row for topic in TF_TOPICS for row in streams.get(topic, [])]
    edges: dict[tuple[str, str], list] = {}
    for row in rows:
        edges.setdefault((row[1], row[2]), []).append(row)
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
        samples = edges[edge]
        static = all(s[5] for s in samples)
        t = np.array([s[0] for s in samples])
        poses = transforms_from(
            Rotation.from_quat(np.array([s[4] for s in samples])).as_matrix(),
            np.array([s[3] for s in samples]),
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
