"""Corner observations from a ROS bag: an image topic (``sensor_msgs/Image``: mono8,
mono16, bgr8, rgb8, bgra8, rgba8; or ``sensor_msgs/CompressedImage``, ``cv2.imdecode``)
paired with the still plateaus of the joint states.

The plateaus are found as for every other recording (:func:`urdfcal.data.extract.
find_plateaus`, the same thresholds, trimmed at each end); a plateau's joints are their
mean over the trimmed window, and its image the first one stamped inside that window
(robot clock: an image stamped t was taken at t − ``lag_s``). Each image is named
``<topic>@<stamp_ns>`` (its header stamp, the record time where that is zero). Two passes:
the joint states first, then the images, decoded one at a time (only the chosen ones).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from urdfcal.data.bag_files import (
    bag_path,
    bounded_mcap_chunks,
    check_files,
    check_index,
    one_line_error,
    open_reader,
)
from urdfcal.data.bag_reader import Sink, check_topic
from urdfcal.data.bagdecode import BatchDecoder, is_standard
from urdfcal.data.cv import cv2
from urdfcal.data.detect import Limits
from urdfcal.data.extract import Thresholds, plateau_rows
from urdfcal.data.images import (
    MAX_IMAGE_PIXELS,
    Collector,
    CornerExtraction,
    Splitting,
    decode_image,
)
from urdfcal.data.streams import joint_series
from urdfcal.data.topics import JOINT_STATE
from urdfcal.errors import RecordingError
from urdfcal.model.board import Board
from urdfcal.robot.chain import Chain

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
#: Channels of the raw image encodings read, and the conversion to grey.
ENCODINGS = {"mono8": 1, "mono16": 1, "bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4}


def extract_bag(
    chain: Chain,
    recording: str | os.PathLike[str],
    board: Board,
    image_topic: str,
    joints_topic: str,
    limits: Limits,
    th: Thresholds,
    splitting: Splitting,
    progress: Callable[[int, int], None] | None,
) -> CornerExtraction:
    """The corners of the plateaus' images (module docstring); :class:`RecordingError` for
    an unreadable bag, a missing topic or a wrong type, no plateau, no accepted image."""
    if joints_topic == image_topic:
        raise RecordingError(f"topic {image_topic} given for the joints and the images")
    name = os.fspath(recording)
    bag = bag_path(Path(recording))
    check_files(name, bag)
    with bounded_mcap_chunks():
        reader = open_reader(name, bag)
        try:
            check_index(name, reader)
            check_topic(name, reader.topics, joints_topic, (JOINT_STATE,))
            check_topic(name, reader.topics, image_topic, IMAGE_TYPES)
            counts = {
                t: (reader.topics[t].msgtype, reader.topics[t].msgcount)
                for t in (joints_topic, image_topic)
            }
            t0, t, q = _joints(name, reader, chain, joints_topic)
            plateaus = _plateaus(name, chain, t, q, th)
            collector = Collector(board, limits, RecordingError)
            taken = _images(name, reader, image_topic, t0, plateaus, th.lag_s, collector, progress)
        finally:
            reader.close()
    comments = [
        f"recording: {name}, chain {chain.base} -> {chain.tip}; joints topic {joints_topic} "
        f"({counts[joints_topic][1]} messages), images {image_topic} "
        f"({counts[image_topic][0]}, {counts[image_topic][1]} messages)",
        f"thresholds: still-rad {th.still_rad:g} rad, still-m {th.still_m:g} m, still-s "
        f"{th.still_s:g} s, trim-s {th.trim_s:g} s, lag {th.lag_s:g} s",
        f"plateaus: {len(plateaus.windows) + plateaus.drifting} found, {plateaus.drifting} "
        f"with drifting joints, {len(plateaus.windows) - taken} without an image",
    ]
    return collector.result(chain, name, comments, splitting)


class _Plateaus:
    """The usable plateaus: trimmed windows (P, 2), s from ``t0`` (robot clock), their mean
    joints (P, n), and how many plateaus were left out for drifting joints."""

    def __init__(self, windows: np.ndarray, q: np.ndarray, drifting: int) -> None:
        self.windows, self.q, self.drifting = windows, q, drifting


def _joints(name: str, reader: Any, chain: Chain, topic: str) -> tuple[int, np.ndarray, np.ndarray]:
    """t0 (ns, the first joint message's record time), times (N,) s from t0 and joint
    values (N, n) of ``topic``."""
    connections = [c for c in reader.connections if c.topic == topic]
    ros1 = not reader.is2
    sinks = [
        Sink(
            topic,
            BatchDecoder(
                c.msgtype,
                ros1,
                _deserialiser(reader, c.msgtype),
                is_standard(reader.typestore, c.msgtype, ros1),
            ),
        )
        for c in connections
    ]
    by_id = {c.id: sink for c, sink in zip(connections, sinks, strict=True)}
    t0, done = None, 0
    try:
        for connection, stamp, raw in reader.messages(connections=connections):
            t0 = stamp if t0 is None else t0
            sink = by_id[connection.id]
            sink.raws.append(raw)
            sink.records.append(stamp)
            sink.order.append(done)
            done += 1
        for sink in sinks:
            sink.flush(t0 or 0)
    except RecordingError as err:
        raise RecordingError(f"{name}: {err}") from None
    except Exception as err:  # noqa: BLE001 - any failure of rosbags on untrusted bytes
        raise RecordingError(
            f"{name}: cannot read the {topic} messages after {done} ({one_line_error(err)})"
        ) from None
    t, q = joint_series(name, chain, topic, sinks, {})
    return t0 or 0, t, q


def _deserialiser(reader: Any, msgtype: str) -> Callable[[bytes], Any]:
    return lambda raw: reader.deserialize(raw, msgtype)


def _plateaus(name: str, chain: Chain, t: np.ndarray, q: np.ndarray, th: Thresholds) -> _Plateaus:
    """The plateaus of the joint samples (:func:`~urdfcal.data.extract.plateau_rows`),
    trimmed, without those whose joints drift."""
    windows, q_mean, drifting, _ = plateau_rows(name, chain, t, q, th)
    keep = ~drifting
    return _Plateaus(windows[keep], q_mean[keep], int(drifting.sum()))


def _images(
    name: str,
    reader: Any,
    topic: str,
    t0: int,
    plateaus: _Plateaus,
    lag_s: float,
    collector: Collector,
    progress: Callable[[int, int], None] | None,
) -> int:
    """Feed ``collector`` the first image of each plateau window; the number of plateaus
    that got one."""
    connections = [c for c in reader.connections if c.topic == topic]
    total = sum(c.msgcount for c in connections)
    taken: set[int] = set()
    done = 0
    try:
        for connection, record, raw in reader.messages(connections=connections):
            done += 1
            message = reader.deserialize(raw, connection.msgtype)
            stamp = message.header.stamp
            ns = (stamp.sec * 1_000_000_000 + stamp.nanosec) or record
            at = (ns - t0) * 1e-9 - lag_s
            k = int(np.searchsorted(plateaus.windows[:, 0], at, side="right")) - 1
            if k >= 0 and k not in taken and at <= plateaus.windows[k, 1]:
                taken.add(k)
                collector.add(f"{topic}@{ns}", grey_image(message), plateaus.q[k])
            if progress is not None:
                progress(done, total)
    except RecordingError:
        raise
    except Exception as err:  # noqa: BLE001 - any failure of rosbags on untrusted bytes
        raise RecordingError(
            f"{name}: cannot read the {topic} messages after {done} of {total} "
            f"({one_line_error(err)})"
        ) from None
    return len(taken)


def grey_image(message: Any) -> np.ndarray | None:
    """The grey uint8 image (height, width) of an Image or CompressedImage message, or
    None when its encoding is not read or its sizes disagree with its data."""
    if hasattr(message, "format"):  # CompressedImage
        return decode_image(bytes(message.data))
    channels = ENCODINGS.get(message.encoding)
    h, w, step = int(message.height), int(message.width), int(message.step)
    depth = 2 if message.encoding == "mono16" else 1
    data = np.asarray(message.data, dtype=np.uint8)
    if channels is None or not 0 < h * w <= MAX_IMAGE_PIXELS or step < w * channels * depth:
        return None
    if len(data) < step * h:
        return None
    rows = data[: step * h].reshape(h, step)[:, : w * channels * depth]
    if depth == 2:
        order = ">u2" if message.is_bigendian else "<u2"
        return (rows.copy().view(order).reshape(h, w) >> 8).astype(np.uint8)
    pixels = rows.reshape(h, w, channels) if channels > 1 else rows.reshape(h, w)
    cv = cv2()
    codes = {
        "bgr8": cv.COLOR_BGR2GRAY,
        "rgb8": cv.COLOR_RGB2GRAY,
        "bgra8": cv.COLOR_BGRA2GRAY,
        "rgba8": cv.COLOR_RGBA2GRAY,
    }
    if message.encoding in codes:
        return cv.cvtColor(np.ascontiguousarray(pixels), codes[message.encoding])
    return np.ascontiguousarray(pixels)
