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

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from urdfcal.data.averaging import measure_plateaus
from urdfcal.data.bag_reader import RecordingRead, read_recording
from urdfcal.data.measurements import Measurements
from urdfcal.data.plateaus import (
    find_plateaus,
    no_plateau,
    segment_max,
    segment_mean,
    segment_min,
)
from urdfcal.data.topics import Source
from urdfcal.errors import RecordingError
from urdfcal.robot.chain import Chain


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
class Extraction:
    """The rows found, the ``#`` comment lines for the CSV, the plateau counts, the messages
    skipped ({"topic: reason": count}) and, for a partial recording read with
    ``allow_partial``, what is missing ("" otherwise)."""

    data: Measurements
    comments: list[str]
    counts: dict[str, int]
    skipped: dict[str, int]
    partial: str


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
    ``progress`` receives the messages read so far and the total the index lists.

    >>> extract(robot.chain, "missing.mcap", Source(pose_topic="/tracker/tool"))
    Traceback (most recent call last):
    urdfcal.errors.RecordingError: missing.mcap: no such file or folder
    """
    th = thresholds
    if not th.trim_s <= th.still_s / 4:  # then every averaging window holds a sample
        raise RecordingError(
            f"--trim-s {th.trim_s:g} must be at most a quarter of --still-s {th.still_s:g}"
        )
    name = os.fspath(recording)
    _check_source(source)
    read = read_recording(Path(recording), chain, source, joints_topic, progress, allow_partial)
    t, q = read.streams.pop(joints_topic)
    windows, q_mean, drifting, plateaus = plateau_rows(name, chain, t, q, th)
    counts = {"plateaus": plateaus, "joints_drifting": int(drifting.sum())}
    counts["messages_skipped"] = sum(read.skipped.values())

    measured = measure_plateaus(
        name, source, read.streams, windows + th.lag_s, th.still_mm / 1000.0
    )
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
    split = split_rows(counts["rows"], split_every, test_fraction, seed)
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
    comments = _comments(name, chain, source, joints_topic, th, read, counts, windows[keep])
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


def _check_source(source: Source) -> None:
    """An error unless ``source`` names exactly one measurement, its target ids once each."""
    if sum((bool(source.pose_topic), bool(source.point_topics), source.tf is not None)) != 1:
        raise RecordingError("give exactly one of --pose-topic, --point-topic or --tf")
    ids = [target for target, _ in source.point_topics]
    if len(set(ids)) < len(ids):
        twice = sorted({i for i in ids if ids.count(i) > 1})
        raise RecordingError(f"--point-topic: target id(s) {', '.join(twice)} given twice")


def plateau_rows(
    name: str, chain: Chain, t: np.ndarray, q: np.ndarray, th: Thresholds
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Per plateau of the joint samples (``t`` (N,) s, ``q`` (N, n) rad or m): its averaging
    window (P, 2) (robot clock, s; trimmed by ``trim_s``), the mean joint values (P, n)
    (continuous joints wrapped to (-pi, pi]), whether a joint drifts in the window (P,), and
    the plateau count P; an error when there is no plateau."""
    tol = np.array([th.still_m if j.prismatic else th.still_rad for j in chain.joints])
    runs = find_plateaus(t, q, tol, th.still_s)
    if not len(runs):
        raise RecordingError(f"{name}: {no_plateau(chain, t, q, tol, th)}")
    a = np.searchsorted(t, t[runs[:, 0]] + th.trim_s, side="left")
    b = np.searchsorted(t, t[runs[:, 1]] - th.trim_s, side="right")
    spans = segment_max(q, a, b) - segment_min(q, a, b)
    drifting = np.any(spans > tol, axis=1)
    windows = np.stack([t[runs[:, 0]] + th.trim_s, t[runs[:, 1]] - th.trim_s], axis=1)
    q_mean = segment_mean(q, a, b)
    continuous = np.array([j.continuous for j in chain.joints])
    q_mean[:, continuous] = np.angle(np.exp(1j * q_mean[:, continuous]))
    return windows, q_mean, drifting, len(runs)


def _comments(
    name: str,
    chain: Chain,
    source: Source,
    joints_topic: str,
    th: Thresholds,
    read: RecordingRead,
    counts: dict[str, int],
    windows: np.ndarray,
) -> list[str]:
    """The CSV's ``#`` lines: the recording, topics, thresholds, counts and the kept plateau
    ``windows`` (P, 2) (s from the first message, robot clock)."""
    topics = ", ".join(
        f"{topic} ({kind}, {count} messages)" for topic, (kind, count) in read.kinds.items()
    )
    return [
        f"recording: {name} ({read.storage}), chain {chain.base} -> {chain.tip}",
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
        + " ".join(f"{w0:.3f}-{w1:.3f}" for w0, w1 in windows),
    ]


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


def split_rows(rows: int, every: int | None, fraction: float | None, seed: int) -> np.ndarray:
    """(rows,) "train" / "test": every ``every``-th row test, or a seeded random fraction."""
    split = np.full(rows, "train")
    if every:
        split[every - 1 :: every] = "test"
    elif fraction:
        count = int(round(fraction * rows))
        split[np.random.default_rng(seed).choice(rows, size=count, replace=False)] = "test"
    return split
