"""One pass over a ROS 1 or ROS 2 recording (rosbags' ``AnyReader``): only the wanted topics,
their types checked, messages decoded in batches by :mod:`urdfcal.data.bagdecode`, and the
samples kept as joint and measurement streams (times in seconds from the first message)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from urdfcal.data.bag_files import (
    bag_path,
    bounded_mcap_chunks,
    check_files,
    check_index,
    one_line_error,
    open_reader,
)
from urdfcal.data.bagdecode import BatchDecoder, Joints, Samples, is_standard
from urdfcal.data.streams import joint_series, to_series, valid_samples
from urdfcal.data.topics import JOINT_STATE, POINT_TYPES, POSE_TYPES, TF_TOPICS, TF_TYPE, Source
from urdfcal.errors import RecordingError
from urdfcal.robot.chain import Chain

#: Messages decoded together (per connection); the raw bytes held at once stay this small.
BATCH = 8192


@dataclass
class RecordingRead:
    """What one pass over the recording gave: joint samples (t, q) for the chain, the
    measurement streams ({topic: Series}; tf topics as lists of Samples), the storage, the
    topics read ({topic: (type, count in the index)}), the messages skipped by reason, and
    the partial-recording warning ("" if every indexed message was read)."""

    streams: dict
    storage: str
    kinds: dict[str, tuple[str, int]]
    skipped: dict[str, int]
    partial: str


class Sink:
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
                f"cannot decode a {self.topic} message ({one_line_error(err)})"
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


def read_recording(
    path: Path, chain: Chain, source: Source, joints_topic: str, progress, allow_partial: bool
) -> RecordingRead:
    """One pass over the recording, decoding only the wanted topics in batches (MCAP chunks
    inflated to their declared size at most)."""
    with bounded_mcap_chunks():
        return _read_bag(path, chain, source, joints_topic, progress, allow_partial)


def _read_bag(
    path: Path, chain: Chain, source: Source, joints_topic: str, progress, allow_partial: bool
) -> RecordingRead:
    name = os.fspath(path)
    bag = bag_path(path)
    wanted = _wanted(source, joints_topic)
    check_files(name, bag)
    reader = open_reader(name, bag)
    try:
        check_index(name, reader)
        topics = reader.topics
        _check_topics(name, topics, wanted, source)
        connections = [c for c in reader.connections if c.topic in wanted]
        sinks = _sinks(reader, connections, allow_partial)
        kinds = {topic: (topics[topic].msgtype, topics[topic].msgcount) for topic in wanted}
        total = sum(count for _, count in kinds.values())
        stopped = _pass(name, reader, connections, sinks, total, progress, allow_partial)
    finally:
        reader.close()
    partial = _partial(name, sinks, kinds, stopped, allow_partial)
    storage = "ROS 1 bag"
    if bag.is_dir():
        files = {f.suffix for f in bag.iterdir()}
        storage = "ROS 2 bag, " + ("MCAP" if ".mcap" in files else "sqlite3") + " storage"
    streams, skipped = _streams(name, chain, source, joints_topic, wanted, sinks)
    return RecordingRead(streams, storage, kinds, skipped, partial)


def _wanted(source: Source, joints_topic: str) -> dict[str, tuple[str, ...]]:
    """{topic: the message types its role accepts}; an error for a topic given two roles."""
    roles = [("--joints-topic", joints_topic, (JOINT_STATE,))]
    if source.pose_topic:
        roles.append(("--pose-topic", source.pose_topic, tuple(POSE_TYPES)))
    roles += [("--point-topic", t, POINT_TYPES + tuple(POSE_TYPES)) for _, t in source.point_topics]
    wanted = {topic: types for _, topic, types in roles}
    if len(wanted) < len(roles):
        topics = [topic for _, topic, _ in roles]
        twice = sorted({topic for topic in topics if topics.count(topic) > 1})
        raise RecordingError(f"topic(s) {', '.join(twice)} given for two roles: give each once")
    return wanted


def _check_topics(name: str, topics, wanted: dict[str, tuple[str, ...]], source: Source) -> None:
    """Every wanted topic present with an accepted type; for ``source.tf`` the tf topics
    present join ``wanted``."""
    for topic, types in wanted.items():
        check_topic(name, topics, topic, types)
    if source.tf is not None:
        present = [topic for topic in TF_TOPICS if topic in topics]
        if not present:
            raise RecordingError(
                f"{name}: no /tf or /tf_static topic for --tf; the recording has: "
                f"{_listing(topics)}"
            )
        for topic in present:
            check_topic(name, topics, topic, (TF_TYPE,))
            wanted[topic] = (TF_TYPE,)


def _sinks(reader, connections, allow_partial: bool) -> dict[int, Sink]:
    """A sink per connection id, decoding its message type."""
    ros1 = not reader.is2
    return {
        c.id: Sink(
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


def _pass(
    name: str, reader, connections, sinks: dict[int, Sink], total: int, progress, allow: bool
) -> str:
    """Read the connections' messages into the sinks, decoding them in batches of
    :data:`BATCH`; "" or, with ``allow`` (partial), why reading stopped early."""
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
        if not allow:
            raise RecordingError(
                f"{name}: cannot read the messages after {done} of {total} "
                f"({one_line_error(err)}); --allow-partial uses the messages read before"
            ) from None
        stopped = f"reading stopped after {done} messages ({one_line_error(err)})"
    try:
        for sink in sinks.values():
            sink.flush(t0 or 0)
    except RecordingError as err:
        raise RecordingError(f"{name}: {err}") from None
    if progress is not None:
        progress(done, total)
    return stopped


def _streams(
    name: str, chain: Chain, source: Source, joints_topic: str, wanted, sinks: dict[int, Sink]
) -> tuple[dict, dict[str, int]]:
    """The streams by topic ({topic: Series}, the joints as (t, q), tf topics as Samples)
    and the messages skipped by reason."""
    skipped: dict[str, int] = {}
    streams: dict = {}
    for topic in wanted:
        mine = [s for s in sinks.values() if s.topic == topic]
        if sum(s.undecodable for s in mine):
            skipped[f"{topic}: undecodable (--allow-partial)"] = sum(s.undecodable for s in mine)
        if topic == joints_topic:
            streams[topic] = joint_series(name, chain, topic, mine, skipped)
        elif topic in TF_TOPICS:
            streams[topic] = valid_samples(
                [x for s in mine for x in s.samples], topic, True, skipped
            )
        else:
            samples = valid_samples(
                [x for s in mine for x in s.samples], topic, _is_pose(source, topic), skipped
            )
            streams[topic] = to_series(samples, _is_pose(source, topic))
    return streams, skipped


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


def _listing(topics) -> str:
    return ", ".join(f"{t} ({info.msgtype})" for t, info in sorted(topics.items())) or "no topics"


def check_topic(name: str, topics, topic: str, types: Sequence[str]) -> None:
    if topic not in topics:
        raise RecordingError(f"{name}: no topic {topic}; the recording has: {_listing(topics)}")
    found = topics[topic].msgtype
    if found not in types:
        raise RecordingError(
            f"{name}: topic {topic} carries {found}, expected {' or '.join(types)}"
        )
