"""urdfcal: kinematic calibration of serial robot arms from a URDF.

The flow, by folder::

    read       robot/ (URDF, xacro → chain)         data/ (CSV, bags → rows)
                 │      or: design/ (poses to measure) → simulate/ (a true robot's rows)
    identify   identify/ (register, choose the model, fit) on model/ (CPC, frames)
                 │
    write      robot/ (export, overlay, compensation)   report/ (report, plots, check, diff)

Above the stages sit the public functions below (:mod:`urdfcal.api`, ``fitting`` (the one
:func:`fit` of every layout), ``calibrated``, ``checking``, ``diffing``, ``planning``,
``simulating``), which return objects and bytes,
and above them :mod:`urdfcal.cli`, which parses, calls them and prints. Imports run one
way, cli → API → stages, with no circles. Only :meth:`Calibrated.write` and the
``write_*`` methods write files.

>>> import urdfcal
>>> robot = urdfcal.load_robot("sample_robots/puma560.urdf")
>>> data = urdfcal.read_measurements("sample_robots/puma560.csv", robot)
>>> cal = urdfcal.fit(robot, data, urdfcal.FitOptions(model="full"))
>>> cal.urdf_text.startswith(b"<?xml")
True

The public names are imported on first use, so ``import urdfcal`` stays quick.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from urdfcal.errors import (
    IdentificationError,
    MeasurementError,
    OutputError,
    PoorFitError,
    UrdfcalError,
    UrdfError,
)

__version__ = "0.1.0"

#: Public name -> the module that defines it (imported on first access); ``extract``'s
#: twin is ``extract_measurements`` (``urdfcal.data.extract`` is its module).
_RENAMED = {"extract_measurements": ("urdfcal.data.extract", "extract")}
_LAZY = {
    "Calibrated": "urdfcal.api",
    "FitOptions": "urdfcal.api",
    "Outputs": "urdfcal.api",
    "Robot": "urdfcal.api",
    "Written": "urdfcal.api",
    "fit": "urdfcal.fitting",
    "load_robot": "urdfcal.api",
    "read_measurements": "urdfcal.api",
    "Measurements": "urdfcal.data.measurements",
    "CheckResult": "urdfcal.checking",
    "Reference": "urdfcal.checking",
    "check": "urdfcal.checking",
    "read_reference": "urdfcal.checking",
    "diff_urdfs": "urdfcal.diffing",
    "fit_observer": "urdfcal.observing",
    "load_observer_robot": "urdfcal.observing",
    "CompensationFile": "urdfcal.robot.compensation",
    "compensate_csv": "urdfcal.robot.apply_compensation",
    "read_compensation": "urdfcal.robot.compensation",
    "plan_contact": "urdfcal.design.contact_plan",
    "plan_d_optimal": "urdfcal.design.plan",
    "plan_per_joint": "urdfcal.design.plan",
    "PlanOptions": "urdfcal.planning",
    "PlannedPoses": "urdfcal.planning",
    "PoseCheck": "urdfcal.planning",
    "check_poses": "urdfcal.planning",
    "plan_poses": "urdfcal.planning",
    "SimulateOptions": "urdfcal.simulating",
    "Simulation": "urdfcal.simulating",
    "simulate_measurements": "urdfcal.simulating",
    "Source": "urdfcal.data.topics",
    "Thresholds": "urdfcal.data.extract",
    "extract_corners": "urdfcal.data.images",
    "CornerExtraction": "urdfcal.data.images",
    "Limits": "urdfcal.data.detect",
    "parse_board": "urdfcal.data.boards",
    # several tips in one fit (README: Several tips in one fit)
    "TreeData": "urdfcal.data.tree_data",
    "read_tree_measurements": "urdfcal.data.tree_data",
    "TreeCalibrated": "urdfcal.identify.tree_calibrated",
    "fit_tree": "urdfcal.identify.tree_calibrated",
    "load_tree_robot": "urdfcal.identify.tree_calibrated",
    "check_tree": "urdfcal.report.tree_report",
    "TreePlan": "urdfcal.design.tree_plan",
    "plan_tree": "urdfcal.design.tree_plan",
    "TreeSimulation": "urdfcal.simulate.tree_simulation",
    "simulate_tree": "urdfcal.simulate.tree_simulation",
    # the pixel kind (board corners in camera images)
    "CameraIntrinsics": "urdfcal.model.pinhole",
    "PixelCalibrated": "urdfcal.pixel_calibration",
    "PixelMeasurements": "urdfcal.data.corners",
    "PixelOptions": "urdfcal.pixel_calibration",
    "PixelPlanOptions": "urdfcal.pixel_planning",
    "PixelSimulationOptions": "urdfcal.pixel_simulation",
    "check_pixel_data": "urdfcal.pixel_calibration",
    "fit_pixel_data": "urdfcal.pixel_calibration",
    "plan_pixel_views": "urdfcal.pixel_planning",
    "read_intrinsics": "urdfcal.data.intrinsics",
    "simulate_pixel_data": "urdfcal.pixel_simulation",
}

__all__ = [
    "Calibrated",
    "CheckResult",
    "CompensationFile",
    "CornerExtraction",
    "FitOptions",
    "IdentificationError",
    "Limits",
    "MeasurementError",
    "Measurements",
    "OutputError",
    "Outputs",
    "PlanOptions",
    "PlannedPoses",
    "PoorFitError",
    "PoseCheck",
    "SimulateOptions",
    "Simulation",
    "Source",
    "Thresholds",
    "TreeCalibrated",
    "TreeData",
    "TreePlan",
    "TreeSimulation",
    "Reference",
    "Robot",
    "UrdfError",
    "UrdfcalError",
    "Written",
    "__version__",
    "check",
    "check_poses",
    "check_tree",
    "compensate_csv",
    "diff_urdfs",
    "extract_corners",
    "extract_measurements",
    "fit",
    "fit_observer",
    "fit_tree",
    "load_observer_robot",
    "load_robot",
    "load_tree_robot",
    "parse_board",
    "plan_contact",
    "plan_d_optimal",
    "plan_per_joint",
    "plan_poses",
    "plan_tree",
    "read_compensation",
    "read_measurements",
    "read_reference",
    "read_tree_measurements",
    "simulate_measurements",
    "simulate_tree",
    # the pixel kind
    "CameraIntrinsics",
    "PixelCalibrated",
    "PixelMeasurements",
    "PixelOptions",
    "PixelPlanOptions",
    "PixelSimulationOptions",
    "check_pixel_data",
    "fit_pixel_data",
    "plan_pixel_views",
    "read_intrinsics",
    "simulate_pixel_data",
]

if TYPE_CHECKING:
    from urdfcal.api import (
        Calibrated,
        FitOptions,
        Outputs,
        Robot,
        Written,
        load_robot,
        read_measurements,
    )
    from urdfcal.checking import CheckResult, Reference, check, read_reference
    from urdfcal.data.boards import parse_board
    from urdfcal.data.corners import PixelMeasurements
    from urdfcal.data.detect import Limits
    from urdfcal.data.extract import Thresholds
    from urdfcal.data.extract import extract as extract_measurements
    from urdfcal.data.images import CornerExtraction, extract_corners
    from urdfcal.data.intrinsics import read_intrinsics
    from urdfcal.data.measurements import Measurements
    from urdfcal.data.topics import Source
    from urdfcal.data.tree_data import TreeData, read_tree_measurements
    from urdfcal.design.contact_plan import plan_contact
    from urdfcal.design.plan import plan_d_optimal, plan_per_joint
    from urdfcal.diffing import diff_urdfs
    from urdfcal.fitting import fit
    from urdfcal.identify.tree_calibrated import TreeCalibrated, fit_tree, load_tree_robot
    from urdfcal.model.pinhole import CameraIntrinsics
    from urdfcal.observing import fit_observer, load_observer_robot
    from urdfcal.pixel_calibration import (
        PixelCalibrated,
        PixelOptions,
        check_pixel_data,
        fit_pixel_data,
    )
    from urdfcal.pixel_planning import PixelPlanOptions, plan_pixel_views
    from urdfcal.pixel_simulation import PixelSimulationOptions, simulate_pixel_data
    from urdfcal.planning import PlannedPoses, PlanOptions, PoseCheck, check_poses, plan_poses
    from urdfcal.report.tree_report import check_tree
    from urdfcal.robot.apply_compensation import compensate_csv
    from urdfcal.robot.compensation import CompensationFile, read_compensation
    from urdfcal.simulate.tree_simulation import TreeSimulation, simulate_tree
    from urdfcal.simulating import SimulateOptions, Simulation, simulate_measurements


def __getattr__(name: str) -> Any:
    """The public API's names, each imported from its module on first use."""
    module, attribute = _RENAMED.get(name, (_LAZY.get(name), name))
    if module is None:
        raise AttributeError(f"module 'urdfcal' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | set(_RENAMED))
