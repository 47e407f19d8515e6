"""``urdfcal fit`` on a corners CSV (the pixel kind): the library side, returning objects
and bytes; nothing is written unless :meth:`PixelCalibrated.write` is called.

Frames and units: the model's world is the board frame (``camera_on="tip"``, eye-in-hand)
or the camera frame (``camera_on="world"``); the measured frame on the tip link is the
camera or the board (``tip_T_measured``, m). Pixels as in :mod:`urdfcal.model.pinhole`.

>>> import urdfcal
>>> robot = urdfcal.load_robot("sample_robots/puma560.urdf")
>>> PixelOptions(camera_on="world").camera_on
'world'
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, replace

import numpy as np

from urdfcal.api import Robot, chain_order
from urdfcal.data.corners import PixelMeasurements
from urdfcal.data.intrinsics import camera_info_yaml, check_resolution, read_intrinsics
from urdfcal.errors import MeasurementError, OutputError, UrdfError
from urdfcal.identify.pixel_residuals import CAMERA_ON
from urdfcal.identify.pixels import PixelFit, fit_pixels
from urdfcal.identify.verify import verify_urdf
from urdfcal.model.cpc import CpcModel, UrdfOrigins, urdf_from_cpc
from urdfcal.model.pinhole import CameraIntrinsics
from urdfcal.output import StrPath, atomic_output, check_output_path, strict_json
from urdfcal.report.pixel_check import PixelCheck, pixel_check, read_pixel_reference
from urdfcal.report.pixel_report import format_pixel_summary, pixel_report
from urdfcal.robot.document import parse_document
from urdfcal.robot.export import edit_urdf

__all__ = [
    "PixelCalibrated",
    "PixelOptions",
    "check_pixel_data",
    "fit_pixel_data",
    "format_pixel_summary",
]


@dataclass(frozen=True)
class PixelOptions:
    """The pixel kind's options of ``urdfcal fit``: ``camera_on`` ("tip" or "world"),
    ``intrinsics`` (a CameraInfo / OpenCV YAML path, or :class:`CameraIntrinsics`; None:
    fitted from cv2.calibrateCamera's start), ``fit_intrinsics`` (fit given ones further),
    ``allow_unidentifiable`` (keep undetermined combinations at their start)."""

    camera_on: str = "tip"
    intrinsics: str | CameraIntrinsics | None = None
    fit_intrinsics: bool = False
    allow_unidentifiable: bool = False

    def check(self) -> None:
        """Raise :class:`MeasurementError` for an unknown ``camera_on``."""
        if self.camera_on not in CAMERA_ON:
            raise MeasurementError(
                f"--camera-on {self.camera_on!r}: choose tip (eye-in-hand) or world"
            )

    def given_intrinsics(self, size: tuple[int, int], what: str) -> CameraIntrinsics | None:
        """The given intrinsics (read from their file), checked against the image size."""
        given = self.intrinsics
        if given is None:
            return None
        intrinsics = read_intrinsics(given) if isinstance(given, str | os.PathLike) else given
        check_resolution(intrinsics, size, what)
        return intrinsics

    def input_files(self) -> list[str]:
        """The files these options read (the intrinsics YAML)."""
        given = self.intrinsics
        return [os.fspath(given)] if isinstance(given, str | os.PathLike) else []


@dataclass(frozen=True, eq=False)
class PixelCalibrated:
    """A pixel fit, exported: ``fit`` (:class:`~urdfcal.identify.pixels.PixelFit`),
    ``origins`` (the URDF terms of the calibrated model), ``urdf_text`` (the corrected
    URDF, checked by forward kinematics), ``report`` (JSON-ready), ``warnings``."""

    robot: Robot
    data: PixelMeasurements
    options: PixelOptions
    fit: PixelFit
    origins: UrdfOrigins
    urdf_text: bytes
    report: dict
    warnings: tuple[str, ...] = ()

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The calibrated intrinsics (the given ones unless fitted)."""
        return self.fit.calibrated.intrinsics

    def camera_info(self) -> str:
        """The calibrated intrinsics as a ROS CameraInfo YAML text."""
        return camera_info_yaml(self.intrinsics)

    def input_files(self) -> list[str]:
        """The files the fit read: never overwritten."""
        return [self.robot.source, self.data.path, *self.options.input_files()]

    def write(
        self,
        path: StrPath,
        report: StrPath | None = None,
        camera_info: StrPath | None = None,
        force: bool = False,
    ) -> list[str]:
        """Write the corrected URDF to ``path`` and, when given, the report JSON and the
        CameraInfo YAML: every path checked first, each file complete before any is renamed
        into place; an existing file is an :class:`OutputError` unless ``force``. Returns
        the paths written."""
        inputs = self.input_files()
        given = [(path, self.urdf_text)]
        if report is not None:
            full = {**self.report, "inputs": {**self.report["inputs"], "output": os.fspath(path)}}
            given.append((report, strict_json(full).encode("utf-8")))
        if camera_info is not None:
            given.append((camera_info, self.camera_info().encode("utf-8")))
        targets = [check_output_path(p, inputs=inputs, force=force) for p, _ in given]
        if len(set(targets)) < len(targets):
            raise OutputError("the same file is given as two outputs: give other paths")
        with contextlib.ExitStack() as stack:
            for target, content in given:
                tmp = stack.enter_context(atomic_output(target, inputs=inputs, force=force))
                try:
                    tmp.write_bytes(content)
                except OSError as err:
                    raise OutputError(f"cannot write {os.fspath(target)}: {err.strerror}") from err
        return [os.fspath(p) for p, _ in given]


def fit_pixel_data(
    robot: Robot, data: PixelMeasurements, options: PixelOptions | None = None
) -> PixelCalibrated:
    """Fit ``robot`` to the train images of ``data`` and build the corrected URDF (checked
    by forward kinematics) and the report. Raises one-line :class:`UrdfcalError` s."""
    options = PixelOptions() if options is None else options
    options.check()
    data = _in_chain_order(data, robot)
    train, test = data.train, data.test
    if len(train.images) < 3:
        raise MeasurementError(
            f"{data.path}: {len(train.images)} train images; a pixel fit needs at least 3"
        )
    intrinsics = options.given_intrinsics(data.image_size, data.path)
    fit = fit_pixels(
        CpcModel.from_chain(robot.chain),
        train,
        camera_on=options.camera_on,
        intrinsics=intrinsics,
        fit_intrinsics=options.fit_intrinsics or intrinsics is None,
        allow_unidentifiable=options.allow_unidentifiable,
    )
    model = fit.calibrated.model
    origins = urdf_from_cpc(model, robot.chain, measured_frame=True)
    try:
        text = edit_urdf(robot.urdf_bytes, origins=origins.origins, axes=origins.axes)
    except UrdfError as err:
        raise UrdfError(f"{robot.source}: {err}") from None
    document = parse_document(text, robot.chain.path)
    position, rotation = verify_urdf(
        document, robot.chain, origins.world_T_base, model, data.q, origins.tip_T_measured
    )
    inputs = {"urdf": robot.source, "data": data.path, "output": None}
    inputs["intrinsics"] = options.input_files()[0] if options.input_files() else None
    warnings = list(data.warnings)
    report = pixel_report(robot.chain, fit, origins, train, test, inputs, warnings)
    report["export_check"] = {
        "max_position_mm": position * 1000.0,
        "max_rotation_deg": float(np.degrees(rotation)),
    }
    return PixelCalibrated(robot, data, options, fit, origins, text, report, tuple(warnings))


def _in_chain_order(data: PixelMeasurements, robot: Robot) -> PixelMeasurements:
    """``data`` with its q columns in the robot's joint order."""
    order = chain_order(data.joint_names, robot, data.path)
    if order is None:
        return data
    return replace(data, q=data.q[:, order], joint_names=robot.joint_names)


def check_pixel_data(robot: Robot, data: PixelMeasurements, report: StrPath) -> PixelCheck:
    """The reprojection (px per coordinate, per image and per split) of the corners ``data``
    by ``robot``'s URDF (pytorch-kinematics FK, as ``check``) with the mount, fixed frame
    and intrinsics of the pixel fit ``report``. Raises ReportError or MeasurementError."""
    from urdfcal.robot.torch_fk import torch_fk  # imports torch: only when checking

    reference = read_pixel_reference(os.fspath(report))
    check_resolution(reference.intrinsics, data.image_size, data.path)
    chain = robot.chain
    assert chain.document is not None
    base_T_tip = torch_fk(chain.document, chain.base, chain.tip, np.asarray(data.q, float))
    return pixel_check(base_T_tip, data, reference)
