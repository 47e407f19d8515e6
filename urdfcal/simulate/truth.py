"""Synthetic calibration data: a seeded "true" robot, the paper's protocol, its noise.

The true robot differs from the nominal URDF in every joint origin on the chain (offsets,
axis tilts, encoder zero offsets), and is written as a URDF of its own. Measurements are
taken in a random measurement frame, with the paper's noise: independent uniform errors
U[−θ, θ] on the tool's Z-Y-Z Euler angles and U[−τ, τ] on each position coordinate, or
with Gaussian noise in the measurement frame (:func:`add_gaussian_pose_noise`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.errors import UrdfcalError, UrdfError
from urdfcal.model.spatial import transforms_from
from urdfcal.robot.chain import Chain, ChainJoint


@dataclass(frozen=True)
class TrueRobot:
    """The perturbed chain, its new own origins by joint name, and world_T_base (4, 4)."""

    chain: Chain
    origins: dict[str, np.ndarray]
    world_T_base: np.ndarray


#: Relative distance (of the joint range) within which a protocol spread value is set to
#: the home value: see :func:`protocol_configs`.
HOME_SNAP = 1e-3
#: The most configurations drawn at once (rows of a simulation, test rows, candidates): a
#: CSV of more would pass the 1 GiB that ``fit`` reads.
MAX_CONFIGS = 2_000_000


def joint_ranges(chain: Chain, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper joint values (n,) inside the limits by ``margin`` (a fraction of the
    range). Continuous or unlimited revolute joints span [−π, π]; a revolute range wider
    than a turn is cut to the turn nearest to zero inside it (further turns add nothing)."""
    for joint in chain.joints:
        if joint.lower is not None and joint.lower == joint.upper:
            raise UrdfError(
                f"{chain.path.name}: joint '{joint.name}' has no range (its <limit> has lower = "
                f"upper = {joint.lower:g}) and cannot be calibrated: fix its limits"
            )
    lo = np.array([-np.pi if j.lower is None else j.lower for j in chain.joints])
    hi = np.array([np.pi if j.upper is None else j.upper for j in chain.joints])
    wide = np.array([not j.prismatic for j in chain.joints]) & (hi - lo > 2 * np.pi)
    centre = np.clip(0.0, lo + np.pi, hi - np.pi)
    lo = np.where(wide, centre - np.pi, lo)
    hi = np.where(wide, centre + np.pi, hi)
    pad = margin * (hi - lo)
    return lo + pad, hi - pad


def random_configs(chain: Chain, count: int, rng: np.random.Generator, margin: float = 0.05):
    """``count`` configurations (count, n) drawn uniformly inside the limits."""
    lo, hi = joint_ranges(chain, margin)
    return rng.uniform(lo, hi, size=(count, chain.n))


def random_rows(chain: Chain, count: int, rng: np.random.Generator, margin: float = 0.05):
    """:func:`random_configs` for the rows of a simulation: at most :data:`MAX_CONFIGS`."""
    check_count(count)
    return random_configs(chain, count, rng, margin)


def check_count(count: int, what: str = "configurations") -> None:
    """An error (one line) for more than :data:`MAX_CONFIGS` configurations (or ``what``)
    at once."""
    if count > MAX_CONFIGS:
        raise UrdfcalError(
            f"{count:,} {what} asked for: at most {MAX_CONFIGS:,} at once (the measurements "
            "CSV of more would pass the 1 GiB fit reads); ask for fewer rows"
        )


def protocol_configs(
    chain: Chain, per_joint: int, rng: np.random.Generator, margin: float = 0.05
) -> np.ndarray:
    """The paper's protocol, (n·per_joint, n): for joint i, ``per_joint`` poses with joints
    before i held at one home configuration, joint i spread over its whole range (large
    moves) and the joints after it random. A spread value within HOME_SNAP of the range
    of joint i's home value is set to it exactly, so that a row is held at the home
    joints either exactly or far from it (the closed form pairs rows whose held joints
    agree within a tolerance, ``--group-tol``)."""
    check_count(per_joint * chain.n)
    lo, hi = joint_ranges(chain, margin)
    home = rng.uniform(lo, hi)
    rows = []
    for i in range(chain.n):
        block = rng.uniform(lo, hi, size=(per_joint, chain.n))
        block[:, :i] = home[:i]
        spread = np.linspace(lo[i], hi[i], per_joint)
        spread[np.abs(spread - home[i]) < HOME_SNAP * (hi[i] - lo[i])] = home[i]
        block[:, i] = rng.permutation(spread)
        rows.append(block)
    return np.concatenate(rows)


def perturb_robot(
    chain: Chain, rng: np.random.Generator, *, offset_mm: float = 2.0, angle_deg: float = 0.5
) -> TrueRobot:
    """A random true robot: every actuated joint origin and the last tool joint origin get
    a translation U[±offset_mm] per axis and a rotation of up to ``angle_deg`` about a
    random axis (tilting the joint axis and shifting its zero), plus a random world_T_base."""
    offset, angle = offset_mm / 1000.0, np.deg2rad(angle_deg)

    def jitter(origin: np.ndarray) -> np.ndarray:
        rotvec = rng.normal(size=3)
        rotvec *= rng.uniform(0.2, 1.0) * angle / np.linalg.norm(rotvec)
        delta = transforms_from(
            Rotation.from_rotvec(rotvec).as_matrix(), rng.uniform(-offset, offset, 3)
        )
        return origin @ delta

    origins: dict[str, np.ndarray] = {}
    joints: list[ChainJoint] = []
    for joint in chain.joints:
        new = jitter(joint.parent_T_joint)
        origins[joint.name] = new
        joints.append(replace(joint, parent_T_joint=new))
    tool_origins = list(chain.tool_origins)
    if tool_origins:
        tool_origins[-1] = jitter(tool_origins[-1])
        origins[chain.tool_joints[-1]] = tool_origins[-1]
    tool = np.eye(4)
    for origin in tool_origins:
        tool = tool @ origin
    true_chain = replace(chain, joints=tuple(joints), tool=tool, tool_origins=tuple(tool_origins))
    world_T_base = transforms_from(
        Rotation.random(random_state=rng).as_matrix(), rng.uniform(-1, 1, 3)
    )
    return TrueRobot(true_chain, origins, world_T_base)


def add_pose_noise(
    world_T_tip: np.ndarray, rng: np.random.Generator, noise_deg: float, noise_mm: float
) -> np.ndarray:
    """The paper's noise: U[±noise_deg] on each Z-Y-Z (intrinsic) Euler angle of the tool and
    U[±noise_mm] on each position coordinate. (N, 4, 4) -> (N, 4, 4)."""
    euler = Rotation.from_matrix(world_T_tip[:, :3, :3]).as_euler("ZYZ")
    euler += rng.uniform(-1.0, 1.0, euler.shape) * np.deg2rad(noise_deg)
    position = world_T_tip[:, :3, 3] + rng.uniform(-1.0, 1.0, (len(euler), 3)) * noise_mm / 1000.0
    return transforms_from(Rotation.from_euler("ZYZ", euler).as_matrix(), position)


def add_gaussian_pose_noise(
    frame_T_pose: np.ndarray,
    rng: np.random.Generator,
    *,
    sigma_mm: float | tuple[float, float, float],
    sigma_deg: float,
) -> np.ndarray:
    """frame_T_pose (N, 4, 4) with Gaussian noise in the frame it is expressed in (a
    tracker's, a camera's): std ``sigma_mm`` (mm; one value, or x, y, z of that frame) on
    each position coordinate, and a turn on the left whose rotation vector has std
    ``sigma_deg`` (deg) per component. The position draws (N, 3) come first."""
    N = len(frame_T_pose)
    position = frame_T_pose[:, :3, 3] + rng.normal(size=(N, 3)) * np.asarray(sigma_mm) / 1000.0
    turn = Rotation.from_rotvec(rng.normal(size=(N, 3)) * np.radians(sigma_deg)).as_matrix()
    return transforms_from(turn @ frame_T_pose[:, :3, :3], position)


def add_point_noise(points: np.ndarray, rng: np.random.Generator, noise_mm: float) -> np.ndarray:
    """U[±noise_mm] on each coordinate of points (..., 3), m."""
    return points + rng.uniform(-1.0, 1.0, points.shape) * noise_mm / 1000.0


def add_joint_noise(
    chain: Chain, q: np.ndarray, rng: np.random.Generator, sigma_deg: float, sigma_mm: float
) -> np.ndarray:
    """Joint readings (N, n): q plus N(0, sigma_deg) on each revolute joint and N(0,
    sigma_mm) on each prismatic joint (encoder noise), rad or m."""
    sigma = np.where([j.prismatic for j in chain.joints], sigma_mm / 1000.0, np.deg2rad(sigma_deg))
    return q + rng.normal(size=q.shape) * sigma
