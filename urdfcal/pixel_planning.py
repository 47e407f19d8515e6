"""``urdfcal plan --kind pixels``: the configurations to photograph the board in, as a
library call (:mod:`urdfcal.design.pixel_plan`). Joint values in rad or m; nothing is
written unless :meth:`PlannedViews.write` is called.

The frames file (``--frames``) is a JSON file holding the mount and the fixed frame as
4x4 nested lists (m), as a pixel fit report's ``frames`` section does (the report itself
is accepted): ``tip_T_camera`` and ``base_T_board`` for ``camera_on="tip"``,
``tip_T_board`` and ``base_T_camera`` for ``"world"``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from urdfcal import __version__
from urdfcal.api import Robot
from urdfcal.data.intrinsics import read_intrinsics
from urdfcal.design.configurations import format_configurations
from urdfcal.design.pixel_plan import ViewPlan, plan_views
from urdfcal.errors import MeasurementError, ReportError
from urdfcal.identify.pixel_residuals import CAMERA_ON
from urdfcal.model.board import parse_board
from urdfcal.model.cpc import CpcModel
from urdfcal.output import StrPath, atomic_write_text
from urdfcal.simulate.pixels import DEFAULT_INTRINSICS, BoardView
from urdfcal.simulate.truth import random_configs

__all__ = ["PixelPlanOptions", "PlannedViews", "plan_pixel_views", "read_frames"]

_KEYS = {"tip": ("tip_T_camera", "base_T_board"), "world": ("tip_T_board", "base_T_camera")}


@dataclass(frozen=True)
class PixelPlanOptions:
    """The options of ``plan --kind pixels``: ``views`` to choose among ``candidates`` good
    ones, ``frames`` (the JSON file above), ``board`` (spec), ``intrinsics`` (a YAML path;
    None: 640x480, fx = fy = 600 px), ``camera_on``, ``view`` (depth range, obliqueness,
    margin), ``fit_intrinsics`` (plan for fitting them too), ``seed``, ``margin`` (of the
    joint ranges)."""

    frames: str
    views: int = 30
    candidates: int = 1000
    board: str = "charuco:7x5:0.04:0.03:DICT_5X5_100"
    intrinsics: str | None = None
    camera_on: str = "tip"
    view: BoardView = field(default_factory=BoardView)
    fit_intrinsics: bool = True
    seed: int = 0
    margin: float = 0.05

    def input_files(self) -> list[str]:
        """The files these options read."""
        return [self.frames, *([self.intrinsics] if self.intrinsics else [])]


def read_frames(path: str, camera_on: str) -> tuple[np.ndarray, np.ndarray]:
    """(mount, fixed) (4, 4) m from the frames JSON; ReportError (one line) otherwise."""
    from urdfcal.report.compare import read_json, rigid_matrix

    value = read_json(path)
    if isinstance(value, dict) and isinstance(value.get("frames"), dict):
        value = value["frames"]
    keys = _KEYS[camera_on]
    if not isinstance(value, dict) or any(key not in value for key in keys):
        raise ReportError(
            f"{path}: needs {keys[0]} and {keys[1]} (4x4 nested lists, m) for --camera-on "
            f"{camera_on}, as a pixel fit report's frames hold them"
        )
    return rigid_matrix(value[keys[0]], path, keys[0]), rigid_matrix(value[keys[1]], path, keys[1])


@dataclass(frozen=True, eq=False)
class PlannedViews:
    """The chosen views (:class:`~urdfcal.design.pixel_plan.ViewPlan`) of ``robot``."""

    robot: Robot
    options: PixelPlanOptions
    plan: ViewPlan

    def comments(self) -> list[str]:
        o, p = self.options, self.plan
        return [
            f"urdfcal {__version__} plan {Path(self.robot.source).name} --kind pixels: "
            f"{len(p.q)} views of {o.board}, camera on the {o.camera_on}, seed {o.seed}",
            f"chosen D-optimally among {p.candidates} random configurations where the whole "
            f"board is in view, {o.view.near_m:g} to {o.view.far_m:g} m deep, at most "
            f"{o.view.oblique_deg:g} deg oblique",
            f"log det of the information of {p.parameters} parameters: {p.log_det:.2f} "
            f"({p.random_log_det:.2f} for as many random views: their stds are "
            f"{np.exp((p.log_det - p.random_log_det) / (2 * p.parameters)):.2f} times these, "
            "geometric mean)",
        ]

    def csv_text(self) -> str:
        """The poses CSV (``#`` comments, one column per joint, rad and m)."""
        return format_configurations(self.plan.q, self.robot.chain, comments=self.comments())

    def write(self, path: StrPath, force: bool = False) -> None:
        """Write :meth:`csv_text` atomically (never over an input)."""
        inputs = [self.robot.source, *self.options.input_files()]
        atomic_write_text(path, self.csv_text(), inputs=inputs, force=force)


def plan_pixel_views(robot: Robot, options: PixelPlanOptions) -> PlannedViews:
    """Choose the views. Raises one-line :class:`UrdfcalError` s."""
    o = options
    if o.camera_on not in CAMERA_ON:
        raise MeasurementError(f"--camera-on {o.camera_on!r}: choose tip or world")
    if o.views < 1 or o.candidates < o.views:
        raise MeasurementError("--views must be positive and --candidates at least as many")
    mount, fixed = read_frames(os.fspath(o.frames), o.camera_on)
    intrinsics = DEFAULT_INTRINSICS if o.intrinsics is None else read_intrinsics(o.intrinsics)
    rng = np.random.default_rng(o.seed)
    plan = plan_views(
        CpcModel.from_chain(robot.chain),
        lambda k: random_configs(robot.chain, k, rng, o.margin),
        o.views,
        board=parse_board(o.board),
        intrinsics=intrinsics,
        mount=mount,
        fixed=fixed,
        camera_on=o.camera_on,
        view=o.view,
        candidates=o.candidates,
        fit_intrinsics=o.fit_intrinsics or o.intrinsics is None,
        rng=rng,
    )
    return PlannedViews(robot, o, plan)
