"""Simulated calibration sessions, written as real ROS bags with ``rosbags``' writers.

A session holds the robot still at each configuration for ``hold_s`` seconds and moves to
the next over ``move_s`` seconds (a cosine blend: zero speed at both ends), sampled at
``rate_hz`` on the robot clock. :func:`write_bag` writes joint states, measurement topics and
tf transforms as a ROS 1 bag or a ROS 2 bag (sqlite3 or MCAP storage), the recordings
``urdfcal extract`` reads. Times in seconds, lengths in metres.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

STORAGES = ("ros1", "sqlite3", "mcap")
#: Stamps start here (ns): 2023-11-14, as on a real clock.
EPOCH_NS = 1_700_000_000_000_000_000
TF_MESSAGE = "tf2_msgs/msg/TFMessage"


def session(
    configs: np.ndarray, *, hold_s: float, move_s: float, rate_hz: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint samples of a session through ``configs`` (K, n): times (N,), values (N, n) and
    the hold windows (K, 2), s from the start."""
    period = hold_s + move_s
    total = len(configs) * period - move_s
    t = np.arange(0.0, total, 1.0 / rate_hz)
    k = np.minimum((t // period).astype(int), len(configs) - 1)
    phase = np.clip((t - k * period - hold_s) / move_s, 0.0, 1.0)
    weight = (1.0 - np.cos(np.pi * phase))[:, None] / 2.0
    following = configs[np.minimum(k + 1, len(configs) - 1)]
    q = configs[k] + weight * (following - configs[k])
    starts = np.arange(len(configs)) * period
    return t, q, np.stack([starts, starts + hold_s], axis=1)


@dataclass(frozen=True)
class Topic:
    """Samples for one topic: ``t`` (M,) s; ``values`` (M, 4, 4) poses or (M, 3) points;
    ``msgtype`` a pose or point type (``geometry_msgs/msg/PoseStamped``, ...)."""

    name: str
    msgtype: str
    t: np.ndarray
    values: np.ndarray
    frame_id: str = "world"


@dataclass(frozen=True)
class Transform:
    """A tf edge ``parent_T_child``: one pose (4, 4) on /tf_static when ``t`` is None, else
    samples (M, 4, 4) at times ``t`` (M,) on /tf."""

    parent: str
    child: str
    poses: np.ndarray
    t: np.ndarray | None = None


@dataclass(frozen=True)
class Images:
    """Camera images for one topic: ``t`` (M,) s and ``images`` M uint8 arrays (height,
    width) grey or (height, width, 3) BGR; ``encoding`` mono8, bgr8 or rgb8 for
    ``sensor_msgs/msg/Image``, png or jpeg for ``sensor_msgs/msg/CompressedImage``."""

    name: str
    t: np.ndarray
    images: Sequence[np.ndarray]
    encoding: str = "mono8"
    frame_id: str = "camera"


@dataclass(frozen=True)
class Recording:
    """What a bag holds: JointState samples (``names`` of the ``positions`` columns, which
    may include joints outside the chain) and measurement topics and tf edges."""

    t: np.ndarray
    names: Sequence[str]
    positions: np.ndarray
    topics: Sequence[Topic] = ()
    transforms: Sequence[Transform] = ()
    joints_topic: str = "/joint_states"
    extra: dict[str, str] = field(default_factory=dict)  # topic -> msgtype, no messages
    images: Sequence[Images] = ()


def write_bag(
    path: str | os.PathLike[str], recording: Recording, storage: str, *, compress: bool = False
) -> Path:
    """Write ``recording`` as a ``storage`` bag ("ros1": a .bag file; "sqlite3" or "mcap":
    a ROS 2 bag folder) at ``path``, which must not exist; returns the path. ``compress``:
    lz4 chunks (ROS 1), zstd chunks (MCAP) or zstd messages (sqlite3)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if storage not in STORAGES:
        raise ValueError(f"storage {storage!r} is not one of {STORAGES}")
    path = Path(path)
    ros1 = storage == "ros1"
    typestore = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:  # rosbags' Noetic store lacks tf2_msgs
        tf = get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE)
        typestore.register(tf)
    if ros1:
        writer = Writer1(path)
        if compress:
            writer.set_compression(Writer1.CompressionFormat.LZ4)
    else:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
        if compress:
            mode = CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE
            writer.set_compression(mode, CompressionFormat.ZSTD)
    serialize = typestore.serialize_ros1 if ros1 else typestore.serialize_cdr
    messages = _Messages(typestore, ros1)
    outbox: list[tuple[int, object, bytes]] = []
    with writer:
        connections = {}

        def connection(topic: str, msgtype: str):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=typestore)
            return connections[topic]

        joints = connection(recording.joints_topic, "sensor_msgs/msg/JointState")
        for t, row in zip(recording.t, recording.positions, strict=True):
            message = messages.joint_state(t, recording.names, row)
            outbox.append((_ns(t), joints, serialize(message, message.__msgtype__)))
        for topic in recording.topics:
            link = connection(topic.name, topic.msgtype)
            for t, value in zip(topic.t, topic.values, strict=True):
                message = messages.measurement(topic.msgtype, t, value, topic.frame_id)
                outbox.append((_ns(t), link, serialize(message, topic.msgtype)))
        for edge in recording.transforms:
            static = edge.t is None
            link = connection("/tf_static" if static else "/tf", TF_MESSAGE)
            times = np.zeros(1) if static else edge.t
            poses = edge.poses[None] if static else edge.poses
            for t, pose in zip(times, poses, strict=True):
                message = messages.tf(t, edge.parent, edge.child, pose)
                outbox.append((_ns(t), link, serialize(message, message.__msgtype__)))
        for topic in recording.images:
            msgtype = (
                f"sensor_msgs/msg/{'Compressed' if topic.encoding in ('png', 'jpeg') else ''}Image"
            )
            link = connection(topic.name, msgtype)
            for t, image in zip(topic.t, topic.images, strict=True):
                message = messages.image(t, image, topic.encoding, topic.frame_id)
                outbox.append((_ns(t), link, serialize(message, msgtype)))
        for topic, msgtype in recording.extra.items():
            connection(topic, msgtype)
        for stamp, link, raw in sorted(outbox, key=lambda item: item[0]):
            writer.write(link, stamp, raw)
    return path


def _ns(t: float) -> int:
    return EPOCH_NS + int(round(t * 1e9))


class _Messages:
    """Message objects of one typestore (ROS 1 headers carry a ``seq``)."""

    def __init__(self, typestore, ros1: bool) -> None:
        self.types, self.ros1, self.seq = typestore.types, ros1, 0

    def header(self, t: float, frame_id: str):
        ns = _ns(t)
        stamp = self.types["builtin_interfaces/msg/Time"](
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
        )
        header = self.types["std_msgs/msg/Header"]
        self.seq += 1
        if self.ros1:
            return header(seq=self.seq, stamp=stamp, frame_id=frame_id)
        return header(stamp=stamp, frame_id=frame_id)

    def joint_state(self, t: float, names: Sequence[str], positions: np.ndarray):
        empty = np.zeros(0)
        return self.types["sensor_msgs/msg/JointState"](
            header=self.header(t, ""),
            name=list(names),
            position=np.asarray(positions, dtype=np.float64),
            velocity=empty,
            effort=empty,
        )

    def point(self, p: np.ndarray):
        return self.types["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2])

    def pose(self, T: np.ndarray):
        x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
        quaternion = self.types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)
        return self.types["geometry_msgs/msg/Pose"](
            position=self.point(T[:3, 3]), orientation=quaternion
        )

    def transform(self, T: np.ndarray):
        pose = self.pose(T)
        p = pose.position
        translation = self.types["geometry_msgs/msg/Vector3"](x=p.x, y=p.y, z=p.z)
        return self.types["geometry_msgs/msg/Transform"](
            translation=translation, rotation=pose.orientation
        )

    def tf(self, t: float, parent: str, child: str, T: np.ndarray):
        stamped = self.types["geometry_msgs/msg/TransformStamped"](
            header=self.header(t, parent), child_frame_id=child, transform=self.transform(T)
        )
        return self.types["tf2_msgs/msg/TFMessage"](transforms=[stamped])

    def image(self, t: float, image: np.ndarray, encoding: str, frame_id: str):
        """An Image (mono8, bgr8, rgb8) or CompressedImage (png, jpeg) message."""
        header = self.header(t, frame_id)
        if encoding in ("png", "jpeg"):
            import cv2

            data = cv2.imencode(f".{encoding}", image)[1].ravel()
            kind = self.types["sensor_msgs/msg/CompressedImage"]
            return kind(header=header, format=encoding, data=data)
        pixels = image[..., ::-1] if encoding == "rgb8" else image
        h, w = image.shape[:2]
        step = w * (1 if image.ndim == 2 else image.shape[2])
        return self.types["sensor_msgs/msg/Image"](
            header=header,
            height=h,
            width=w,
            encoding=encoding,
            is_bigendian=0,
            step=step,
            data=np.ascontiguousarray(pixels).ravel(),
        )

    def measurement(self, msgtype: str, t: float, value: np.ndarray, frame_id: str):
        header = self.header(t, frame_id)
        kind = self.types[msgtype]
        if msgtype == "geometry_msgs/msg/PointStamped":
            return kind(header=header, point=self.point(value))
        if msgtype == "geometry_msgs/msg/PoseStamped":
            return kind(header=header, pose=self.pose(value))
        if msgtype == "geometry_msgs/msg/TransformStamped":
            return kind(header=header, child_frame_id="tip", transform=self.transform(value))
        covariance = self.types["geometry_msgs/msg/PoseWithCovariance"](
            pose=self.pose(value), covariance=np.zeros(36)
        )
        if msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
            return kind(header=header, pose=covariance)
        if msgtype == "nav_msgs/msg/Odometry":
            twist = self.types["geometry_msgs/msg/TwistWithCovariance"](
                twist=self.types["geometry_msgs/msg/Twist"](
                    linear=self.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    angular=self.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                ),
                covariance=np.zeros(36),
            )
            return kind(header=header, child_frame_id="tip", pose=covariance, twist=twist)
        raise ValueError(f"cannot write a {msgtype} measurement")
