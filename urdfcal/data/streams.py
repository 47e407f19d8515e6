"""Decoded message samples into time series: one topic's samples in arrival order without the
unusable ones (counted), measurement series (transforms or points, m) and the chain's joint
series (rad or m, continuous joints unwrapped), times in seconds sorted."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.data.bagdecode import Joints, Samples
from urdfcal.data.topics import Series
from urdfcal.errors import RecordingError
from urdfcal.model.spatial import transforms_from
from urdfcal.robot.chain import Chain

if TYPE_CHECKING:
    from urdfcal.data.bag_reader import Sink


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


def valid_samples(parts: list[Samples], topic: str, pose: bool, skipped: dict[str, int]) -> Samples:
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


def to_series(samples: Samples, pose: bool) -> Series:
    """Series of a measurement topic, sorted by time (stable: arrival order within a time):
    transforms for the pose topic, points otherwise (a pose topic read as a point: its
    position)."""
    order = np.argsort(samples.ns, kind="stable")
    if not pose:
        return Series(samples.ns[order], samples.xyz[order])
    poses = transforms_from(Rotation.from_quat(samples.xyzw).as_matrix(), samples.xyz)
    return Series(samples.ns[order], poses[order])


def joint_series(
    name: str, chain: Chain, topic: str, sinks: list[Sink], skipped: dict[str, int]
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
    if not len(t):
        raise RecordingError(
            f"{name}: every {topic} message has a chain joint that is not finite (NaN or inf)"
        )
    continuous = [j.continuous for j in chain.joints]
    q[:, continuous] = np.unwrap(q[:, continuous], axis=0)
    return t, q
