"""A frame pair looked up in ``/tf`` and ``/tf_static``: ``parent_T_child`` (m) composed along
the tree of transforms between the two frames, at the stamps of its busiest moving edge."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.data.bagdecode import Samples
from urdfcal.data.topics import TF_TOPICS, Series, Source
from urdfcal.errors import RecordingError
from urdfcal.model.spatial import invert_transforms, transforms_from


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
