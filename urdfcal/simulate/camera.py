"""Simulated eye-in-hand camera data (``urdfcal simulate --kind camera``): a camera fixed
to the tip link (tip_T_camera) sees a marker fixed in the cell, whose frame is the world.

A row is the marker seen from the camera, camera_T_marker = measured_T_world, taken only
in configurations where the marker is in view: in front of the camera, inside the cone of
half angle ``fov_deg`` about its optical (+z) axis, between ``near_m`` and ``far_m`` away,
and facing the camera (its +z within ``facing_deg`` of the direction to the camera).
Cameras measure depth worse than the image plane: the noise is Gaussian in the camera
frame, with a std per axis (x, y, z) and a small rotation noise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.errors import UrdfcalError
from urdfcal.model.spatial import transforms_from
from urdfcal.simulate.truth import add_gaussian_pose_noise

#: Configurations drawn at a time, and at most in all, when looking for views of the marker.
DRAW_BATCH = 20_000
MAX_DRAWS = 2_000_000


@dataclass(frozen=True)
class View:
    """Where the camera sees the marker: cone half angle (deg) about the camera's +z,
    distance range (m), and the largest angle (deg) between the marker's +z and the
    direction from the marker to the camera."""

    fov_deg: float = 30.0
    near_m: float = 0.2
    far_m: float = 1.0
    facing_deg: float = 60.0

    def sees(self, camera_T_marker: np.ndarray) -> np.ndarray:
        """(N,) bool: whether each camera_T_marker (N, 4, 4) is in view."""
        p = camera_T_marker[:, :3, 3]
        distance = np.linalg.norm(p, axis=1)
        cone = p[:, 2] > distance * np.cos(np.radians(self.fov_deg))
        near = (distance >= self.near_m) & (distance <= self.far_m)
        # the marker's +z in the camera frame against the direction marker -> camera (-p)
        normal = camera_T_marker[:, :3, 2]
        facing = -np.einsum("ni,ni->n", normal, p) > distance * np.cos(np.radians(self.facing_deg))
        return cone & near & facing

    def comment(self, target: str = "the target") -> str:
        """The view as a line of the simulated CSV's comments."""
        return (
            f"view: within {self.fov_deg:g} deg of the optical axis (+z), {self.near_m:g} to "
            f"{self.far_m:g} m, {target}'s +z facing the camera within {self.facing_deg:g} deg"
        )


def random_mount(rng: np.random.Generator, offset_m: float, angle_deg: float) -> np.ndarray:
    """tip_T_camera (4, 4): an offset U[±offset_m] per axis and a rotation of
    ``angle_deg`` about a random axis."""
    axis = rng.normal(size=3)
    rotvec = np.radians(angle_deg) * axis / np.linalg.norm(axis)
    return transforms_from(
        Rotation.from_rotvec(rotvec).as_matrix(), rng.uniform(-offset_m, offset_m, 3)
    )


def place_marker(base_T_camera: np.ndarray, rng: np.random.Generator, view: View) -> np.ndarray:
    """base_T_marker (4, 4): the marker straight ahead of a camera pose (4, 4), halfway
    through the distance range, facing the camera, turned at random about its +z."""
    distance = 0.5 * (view.near_m + view.far_m)
    spin = Rotation.from_rotvec([0.0, 0.0, rng.uniform(-np.pi, np.pi)]).as_matrix()
    flip = np.diag([1.0, -1.0, -1.0])  # the marker's +z points back at the camera
    camera_T_marker = transforms_from(flip @ spin, [0.0, 0.0, distance])
    return base_T_camera @ camera_T_marker


def configurations_in_view(
    draw: Callable[[int], np.ndarray],
    camera_T_marker: Callable[[np.ndarray], np.ndarray],
    count: int,
    view: View,
    *,
    what: str = "the marker",
) -> np.ndarray:
    """``count`` configurations (count, n) from ``draw(k)`` (k random configurations)
    in which the camera sees the marker (``camera_T_marker(q)``, (k, 4, 4), m); raises
    UrdfcalError naming ``what`` is seen when MAX_DRAWS draws do not give enough."""
    kept: list[np.ndarray] = []
    found = drawn = 0
    while found < count and drawn < MAX_DRAWS:
        q = draw(DRAW_BATCH)
        drawn += len(q)
        seen = q[view.sees(camera_T_marker(q))]
        kept.append(seen)
        found += len(seen)
    if found < count:
        raise UrdfcalError(
            f"only {found} of {drawn} random configurations see {what}, {count} wanted: "
            "widen the view (--fov-deg, --near-m, --far-m) or ask for fewer rows"
        )
    return np.concatenate(kept)[:count]


def add_camera_noise(
    camera_T_marker: np.ndarray,
    rng: np.random.Generator,
    sigma_mm: tuple[float, float, float],
    sigma_deg: float,
) -> np.ndarray:
    """camera_T_marker (N, 4, 4) with Gaussian noise in the camera frame: std
    ``sigma_mm`` (x, y, z) on the marker position and ``sigma_deg`` on each component of a
    rotation vector applied on the left (a turn of the camera): :func:`add_gaussian_pose_noise`
    with the camera as the frame."""
    return add_gaussian_pose_noise(camera_T_marker, rng, sigma_mm=sigma_mm, sigma_deg=sigma_deg)
