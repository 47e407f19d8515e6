"""``urdfcal simulate --kind pixels``: a corners CSV of a seeded random true robot, its
camera and board (the true board corners projected, Gaussian pixel noise, no images).

The true robot is ``simulate``'s (:func:`urdfcal.simulate.truth.perturb_robot`); the
camera sits on the tip (``camera_on="tip"``, the board fixed in the cell) or in the cell
(``"world"``, the board on the tip), at a random mount; configurations are drawn at random
until ``images + test`` of them see the whole board well (:class:`BoardView`). The CSV's
comments give the true frames (m, row-major) and intrinsics. Units: m, rad, pixels.
Nothing is written unless :meth:`PixelSimulation.write` is called.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from urdfcal import __version__
from urdfcal.api import Robot
from urdfcal.data.corners import PixelMeasurements, corners_csv
from urdfcal.data.intrinsics import camera_info_yaml
from urdfcal.errors import MeasurementError, OutputError
from urdfcal.identify.pixel_residuals import CAMERA_ON
from urdfcal.model.board import parse_board
from urdfcal.model.pinhole import CameraIntrinsics
from urdfcal.output import StrPath, atomic_output, check_output_path
from urdfcal.robot.export import write_urdf
from urdfcal.simulate.pixels import (
    DEFAULT_INTRINSICS,
    BoardView,
    PixelTruth,
    corner_measurements,
    simulate_corners,
)
from urdfcal.simulate.truth import TrueRobot, perturb_robot, random_configs

__all__ = ["PixelSimulation", "PixelSimulationOptions", "simulate_pixel_data"]


@dataclass(frozen=True)
class PixelSimulationOptions:
    """The options of ``simulate --kind pixels`` (flags of the same names): the true
    robot's ``offset_mm`` / ``tilt_deg`` and ``seed``, ``images`` train and ``test``
    held-out images, ``noise_px`` (std per pixel coordinate), ``board`` (a spec string),
    ``camera_on``, ``intrinsics`` (default: 640x480, fx = fy = 600 px, mild distortion),
    the mount (``mount_mm`` per axis, ``mount_deg``) and the ``view``."""

    seed: int = 0
    offset_mm: float = 2.0
    tilt_deg: float = 0.5
    margin: float = 0.05
    images: int = 30
    test: int = 10
    noise_px: float = 0.3
    board: str = "charuco:7x5:0.04:0.03:DICT_5X5_100"
    camera_on: str = "tip"
    intrinsics: CameraIntrinsics = DEFAULT_INTRINSICS
    mount_mm: float = 80.0
    mount_deg: float = 20.0
    view: BoardView = field(default_factory=BoardView)

    def check(self) -> None:
        """A one-line MeasurementError for options that cannot work."""
        if self.camera_on not in CAMERA_ON:
            raise MeasurementError(f"--camera-on {self.camera_on!r}: choose tip or world")
        if self.images < 3 or self.test < 0:
            raise MeasurementError("--images must be at least 3 and --test not negative")
        if not 0.0 < self.view.near_m < self.view.far_m:
            raise MeasurementError("--near-m must be positive and below --far-m")
        if not self.noise_px >= 0.0:
            raise MeasurementError("--noise-px must not be negative")


@dataclass(frozen=True, eq=False)
class PixelSimulation:
    """Simulated corners: ``data``, the ``truth`` (robot) and ``frames`` (mount, fixed
    frame, intrinsics), and the CSV's ``comments``."""

    robot: Robot
    options: PixelSimulationOptions
    truth: TrueRobot
    frames: PixelTruth
    data: PixelMeasurements
    comments: tuple[str, ...]

    def csv_text(self) -> str:
        """The corners CSV, the comments after its board and image size lines."""
        return corners_csv(self.data, self.comments)

    def write(
        self,
        output: StrPath,
        *,
        true_urdf: StrPath | None = None,
        camera_info: StrPath | None = None,
        force: bool = False,
    ) -> list[str]:
        """Write the CSV and, when given, the true URDF and the true intrinsics (CameraInfo
        YAML): all paths checked first, each file complete before any is renamed."""
        inputs = [self.robot.source]
        files = [(output, self.csv_text())]
        if camera_info is not None:
            files.append((camera_info, camera_info_yaml(self.frames.intrinsics)))
        paths = [output, *(p for p in (true_urdf, camera_info) if p is not None)]
        targets = [check_output_path(p, inputs=inputs, force=force) for p in paths]
        if len(set(targets)) < len(targets):
            raise OutputError("the same file is given as two outputs: give other paths")
        with contextlib.ExitStack() as stack:
            for path, text in files:
                tmp = stack.enter_context(atomic_output(path, inputs=inputs, force=force))
                try:
                    tmp.write_text(text, encoding="utf-8", newline="")
                except OSError as err:
                    raise OutputError(f"cannot write {path}: {err.strerror}") from err
            if true_urdf is not None:
                assert self.robot.chain.document is not None
                write_urdf(
                    self.robot.chain.document, true_urdf, origins=self.truth.origins, force=force
                )
        return [os.fspath(p) for p in paths]


def simulate_pixel_data(
    robot: Robot, options: PixelSimulationOptions | None = None
) -> PixelSimulation:
    """Corners of a true robot drawn from ``robot`` (seeded), as ``options`` say."""
    o = PixelSimulationOptions() if options is None else options
    o.check()
    board = parse_board(o.board)
    chain = robot.chain
    rng = np.random.default_rng(o.seed)
    truth = perturb_robot(chain, rng, offset_mm=o.offset_mm, angle_deg=o.tilt_deg)
    q, image, corner, uv, frames = simulate_corners(
        truth.chain.fk,
        lambda k: random_configs(chain, k, rng, o.margin),
        rng,
        board=board,
        camera_on=o.camera_on,
        intrinsics=o.intrinsics,
        images=o.images + o.test,
        noise_px=o.noise_px,
        mount_m=o.mount_mm / 1000.0,
        mount_deg=o.mount_deg,
        view=o.view,
    )
    size = (o.intrinsics.width, o.intrinsics.height)
    data = corner_measurements(chain.joints, q, image, corner, uv, board, size, o.test)
    return PixelSimulation(robot, o, truth, frames, data, _comments(robot, o, frames))


def _comments(robot: Robot, o: PixelSimulationOptions, frames: PixelTruth) -> tuple[str, ...]:
    def row_major(T: np.ndarray) -> str:
        return " ".join(repr(float(v)) for v in np.ravel(T))

    mount, fixed = (
        ("tip_T_camera", "base_T_board")
        if o.camera_on == "tip"
        else ("tip_T_board", "base_T_camera")
    )
    return (
        f"urdfcal {__version__} simulate {Path(robot.source).name} --kind pixels, seed "
        f"{o.seed}: camera on the {o.camera_on}, {o.images} train + {o.test} test images",
        f"noise: Gaussian, std {o.noise_px:g} px per pixel coordinate (fit --camera-on "
        f"{o.camera_on})",
        f"true {mount} (row-major): {row_major(frames.mount)}",
        f"true {fixed} (row-major): {row_major(frames.fixed)}",
        "true intrinsics fx fy cx cy k1 k2 p1 p2 k3: " + row_major(frames.intrinsics.values),
    )
