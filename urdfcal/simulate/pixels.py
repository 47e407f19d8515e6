"""Simulated board corners in pixels (``urdfcal simulate --kind pixels``): the true board
corners projected through the true robot, camera mount and intrinsics, with Gaussian pixel
noise (no images are rendered).

``camera_on="tip"``: a camera on the tip link (tip_T_camera) sees a board fixed in the
cell; ``"world"``: a camera fixed in the cell sees a board on the tip link (tip_T_board).
A configuration is kept only when its view is good (:class:`BoardView`): every corner in
the image (``margin_px`` from its edges), the board centre ``near_m`` to ``far_m`` deep,
and the board turned less than ``oblique_deg`` from facing the camera.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.data.corners import PixelMeasurements
from urdfcal.errors import MeasurementError, UrdfcalError
from urdfcal.model.board import Board
from urdfcal.model.pinhole import CameraIntrinsics, in_image, project
from urdfcal.model.spatial import invert_transforms, transforms_from

#: Configurations drawn at a time, and at most in all, when looking for good views.
DRAW_BATCH = 4096
MAX_DRAWS = 2_000_000
#: The default camera: 640x480, fx = fy = 600 px, a mild barrel distortion.
DEFAULT_INTRINSICS = CameraIntrinsics(
    640, 480, np.array([600.0, 600.0, 319.5, 239.5, -0.12, 0.08, 0.0008, -0.0005, -0.02])
)


@dataclass(frozen=True)
class BoardView:
    """What makes a good view of a board: depth range of its centre (m), the largest angle
    (deg) between its +z and the ray to its centre, corners ``margin_px`` inside the image."""

    near_m: float = 0.3
    far_m: float = 0.9
    oblique_deg: float = 45.0
    margin_px: float = 10.0

    def __post_init__(self) -> None:
        if not 0.0 < self.near_m < self.far_m:
            raise MeasurementError("--near-m must be positive and below --far-m")

    def sees(
        self, camera_T_board: np.ndarray, board: Board, intrinsics: CameraIntrinsics
    ) -> np.ndarray:
        """(N,) bool: whether each board pose in the camera frame (N, 4, 4) is a good view."""
        R, t = camera_T_board[:, :3, :3], camera_T_board[:, :3, 3]
        centre = R @ board.centre + t
        depth = centre[:, 2]
        ray = centre / np.linalg.norm(centre, axis=1, keepdims=True)
        facing = np.einsum("ni,ni->n", R[:, :, 2], ray) > np.cos(np.radians(self.oblique_deg))
        good = (depth >= self.near_m) & (depth <= self.far_m) & facing
        for points in (board.points[_outer(board.points)], board.points):  # quick test first
            if not good.any():
                return good
            P = np.einsum("nij,kj->nki", R[good], points) + t[good, None]
            uv = project(P.reshape(-1, 3), intrinsics.values).uv
            inside = in_image(uv, intrinsics.width, intrinsics.height, self.margin_px)
            good[np.flatnonzero(good)] = inside.reshape(len(P), -1).all(axis=1)
        return good


def _outer(points: np.ndarray) -> np.ndarray:
    """Indices of the board's outermost corners (extremes of x + y and x - y, board frame):
    a view missing one misses the board, which is found before projecting every corner."""
    s, d = points[:, 0] + points[:, 1], points[:, 0] - points[:, 1]
    return np.unique([s.argmin(), s.argmax(), d.argmin(), d.argmax()])


def facing_pose(board: Board, distance: float, spin: float) -> np.ndarray:
    """camera_T_board (4, 4): the board's centre ``distance`` m straight ahead, facing the
    camera (its +z along the optical axis), turned by ``spin`` rad about the axis."""
    R = Rotation.from_rotvec([0.0, 0.0, spin]).as_matrix()
    return transforms_from(R, np.array([0.0, 0.0, distance]) - R @ board.centre)


def random_mount(rng: np.random.Generator, offset_m: float, angle_deg: float) -> np.ndarray:
    """A rigid transform (4, 4): U[±offset_m] per axis, a turn of ``angle_deg`` about a
    random axis."""
    axis = rng.normal(size=3)
    turn = Rotation.from_rotvec(np.radians(angle_deg) * axis / np.linalg.norm(axis))
    return transforms_from(turn.as_matrix(), rng.uniform(-offset_m, offset_m, 3))


def camera_T_board_of(
    base_T_tip: np.ndarray, mount: np.ndarray, fixed: np.ndarray, camera_on: str
) -> np.ndarray:
    """camera_T_board (N, 4, 4) for the tip poses base_T_tip (N, 4, 4): ``mount`` is
    tip_T_camera and ``fixed`` base_T_board (camera on the tip), or tip_T_board and
    base_T_camera (camera fixed)."""
    if camera_on == "tip":
        return invert_transforms(base_T_tip @ mount) @ fixed
    return invert_transforms(fixed) @ base_T_tip @ mount


def good_configurations(
    draw: Callable[[int], np.ndarray],
    camera_T_board: Callable[[np.ndarray], np.ndarray],
    count: int,
    board: Board,
    intrinsics: CameraIntrinsics,
    view: BoardView,
) -> np.ndarray:
    """``count`` configurations (count, n) from ``draw(k)`` whose board pose in the camera
    frame is a good view; UrdfcalError when MAX_DRAWS draws do not give enough."""
    kept, found, drawn = [], 0, 0
    while found < count and drawn < MAX_DRAWS:
        q = draw(DRAW_BATCH)
        drawn += len(q)
        seen = q[view.sees(camera_T_board(q), board, intrinsics)]
        kept.append(seen)
        found += len(seen)
    if found < count:
        raise UrdfcalError(
            f"only {found} of {drawn} random configurations see the whole board well, {count} "
            "wanted: widen the view (--near-m, --far-m) or ask for fewer images"
        )
    return np.concatenate(kept)[:count]


def observe(
    camera_T_board: np.ndarray,
    board: Board,
    intrinsics: CameraIntrinsics,
    rng: np.random.Generator,
    noise_px: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(image (S,), corner ids (S,), pixels (S, 2)) of every board corner in every view
    (N, 4, 4), with N(0, noise_px) on each pixel coordinate."""
    N, K = len(camera_T_board), len(board.ids)
    P = np.einsum("nij,kj->nki", camera_T_board[:, :3, :3], board.points)
    P += camera_T_board[:, None, :3, 3]
    uv = project(P.reshape(-1, 3), intrinsics.values).uv
    uv = uv + rng.normal(size=uv.shape) * noise_px
    return np.repeat(np.arange(N), K), np.tile(board.ids, N), uv


@dataclass(frozen=True)
class PixelTruth:
    """The true frames of a simulation: ``mount`` (tip_T_camera or tip_T_board), ``fixed``
    (base_T_board or base_T_camera), both (4, 4) m in the true robot's base and tip links,
    and the ``intrinsics``."""

    camera_on: str
    mount: np.ndarray
    fixed: np.ndarray
    intrinsics: CameraIntrinsics


def simulate_corners(
    fk: Callable[[np.ndarray], np.ndarray],
    draw: Callable[[int], np.ndarray],
    rng: np.random.Generator,
    *,
    board: Board,
    camera_on: str = "tip",
    intrinsics: CameraIntrinsics = DEFAULT_INTRINSICS,
    images: int = 30,
    noise_px: float = 0.3,
    mount_m: float = 0.08,
    mount_deg: float = 20.0,
    view: BoardView = BoardView(),
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, PixelTruth]:
    """Corners seen by the true robot (``fk``: q (N, n) -> base_T_tip (N, 4, 4)) in
    ``images`` good views of configurations from ``draw``: (q (M, n), image (S,), corner
    ids (S,), pixels (S, 2), the truth). The fixed frame is placed so that the board
    faces the camera, at mid depth, in one random configuration."""
    mount = random_mount(rng, mount_m, mount_deg)
    q0 = draw(1)
    ahead = facing_pose(board, 0.5 * (view.near_m + view.far_m), rng.uniform(-np.pi, np.pi))
    if camera_on == "tip":
        fixed = fk(q0)[0] @ mount @ ahead
    else:
        fixed = fk(q0)[0] @ mount @ invert_transforms(ahead)

    def poses(q: np.ndarray) -> np.ndarray:
        return camera_T_board_of(fk(q), mount, fixed, camera_on)

    q = good_configurations(draw, poses, images, board, intrinsics, view)
    image, corner, uv = observe(poses(q), board, intrinsics, rng, noise_px)
    return q, image, corner, uv, PixelTruth(camera_on, mount, fixed, intrinsics)


def corner_measurements(
    joints, q: np.ndarray, image, corner, uv, board: Board, size: tuple[int, int], test: int
) -> PixelMeasurements:
    """The simulated corners as measurements (images ``img_0000`` …; the last ``test``
    images held out) of the chain's ``joints``."""
    M = len(q)
    split = np.array(["train"] * (M - test) + ["test"] * test)
    where = np.searchsorted(board.ids, corner)
    return PixelMeasurements(
        joint_names=tuple(j.name for j in joints),
        q=np.asarray(q, dtype=float),
        images=tuple(f"img_{k:04d}.png" for k in range(M)),
        split=split,
        lines=np.arange(M, dtype=np.int64),
        image=np.asarray(image, dtype=np.int64),
        corner=np.asarray(corner, dtype=np.int64),
        uv=np.asarray(uv, dtype=float),
        board_points=board.points[where],
        image_size=size,
        board=board.spec,
        path="<simulated>",
        joint_types=tuple(j.type for j in joints),
    )
