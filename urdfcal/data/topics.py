"""What a recording measures the robot with: the :class:`Source` (a pose topic, point topics
or a tf frame pair), the message types each role accepts, and the time series read from
them (seconds from the recording's first message; transforms or points in m)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
class Series:
    """Time-stamped samples: ``t`` (M,) seconds from the recording's first message, sorted;
    ``values`` (M, 4, 4) transforms or (M, 3) points, m."""

    t: np.ndarray
    values: np.ndarray
