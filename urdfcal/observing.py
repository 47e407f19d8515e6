"""An observer link watching a tip link on another chain of the tree (issue 20).

``--observer LINK`` (a head camera) with ``--tip LINK`` (a target on the gripper): the
rows are ``observer_T_tip`` (pose data, m) or points in the observer link's frame, and
the joint columns are every actuated joint on both paths. The chain runs from the
observer up to the common ancestor and down to the tip (:mod:`urdfcal.robot.path`) and
is fitted as one serial chain; the written URDF carries both paths' joints
(:mod:`urdfcal.robot.export_path`: the gauge at the ancestor and which origin takes each
change). ``measured_frame="tip"`` (default): the measurements are in the observer link's
own frame and of the tip link's own frame, so the fixed joints to both are calibrated;
``"estimate"``: the sensor's mount on the observer link and (pose data) the measured
frame on the tip link are fitted and reported instead (``world_T_base``: the observer
link in the sensor frame; ``tip_T_measured``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np

from urdfcal.api import Calibrated, FitOptions, ProgressFn, Robot, fit_chain
from urdfcal.data.columns import check_column_names
from urdfcal.data.holdout import hold_out
from urdfcal.data.measurements import Measurements
from urdfcal.errors import IdentificationError, MeasurementError, UrdfError
from urdfcal.model.frames import base_warnings
from urdfcal.model.spatial import invert_transforms
from urdfcal.output import StrPath
from urdfcal.robot.document import read_document
from urdfcal.robot.path import PathChain, load_path

__all__ = [
    "camera_rows",
    "check_observer_pose_of",
    "check_targets_seen",
    "fit_observer",
    "load_observer_robot",
    "observer_notes",
    "observer_options",
]


def load_observer_robot(
    path: StrPath,
    observer: str,
    tip: str | None,
    *,
    xacro: bool = False,
    package_dirs: Mapping[str, StrPath] | Iterable[tuple[str, StrPath]] = (),
    xacro_args: Mapping[str, str] | Iterable[tuple[str, str]] = (),
    xacro_env: bool = False,
    csv: bool = True,
    camera: bool = False,
) -> Robot:
    """The chain from ``observer`` to ``tip`` of a URDF (or xacro, as :func:`load_robot`
    reads it). ``camera``: the chain from ``tip`` to ``observer`` instead, for rows read as
    a camera's (``pose_of="world-in-tip"``: the observer is the camera on that chain's tip,
    the target its world), whose noise has a std per camera axis. Raises :class:`UrdfError`."""
    if tip is None:
        raise UrdfError("--observer needs --tip: the link the observer sees (the target's)")
    pairs = dict(package_dirs.items() if isinstance(package_dirs, Mapping) else package_dirs)
    packages = {name: Path(folder) for name, folder in pairs.items()}
    arguments = dict(xacro_args.items() if isinstance(xacro_args, Mapping) else xacro_args)
    document = read_document(
        Path(path), packages=packages, xacro_args=arguments, xacro=xacro, xacro_env=xacro_env
    )
    chain = load_path(document, tip, observer) if camera else load_path(document, observer, tip)
    if csv:
        check_column_names(chain.names, chain.path.name)
    return Robot(chain, os.fspath(path), default_tip=False, packages=packages)


def check_observer_pose_of(pose_of: str) -> None:
    """MeasurementError unless observer rows are read as they are (``"tip-in-world"``: the
    pose columns are observer_T_tip); :func:`fit_observer` reads pose rows with a std per
    camera axis as a camera's itself (:func:`camera_rows`)."""
    if pose_of != "tip-in-world":
        raise MeasurementError(
            "with --observer the pose columns are observer_T_tip (the tip in the observer "
            "frame): leave --pose-of out (three --sigma-mm values give a std per camera axis)"
        )


def camera_rows(robot: Robot, data: Measurements) -> tuple[Robot, Measurements]:
    """Observer pose rows (observer_T_tip, m) of ``robot`` (:func:`load_observer_robot`) as
    a camera's: the chain from the tip to the observer (``camera=True``) and the rows as
    ``pose_of="world-in-tip"`` reads them (``poses`` = tip_T_observer), whose position
    noise has a std per axis of the observer (camera) frame. The q columns keep their
    order (:func:`urdfcal.fit` puts them in the chain's)."""
    chain = robot.chain
    if not isinstance(chain, PathChain) or data.poses is None or data.pose_of != "tip-in-world":
        raise MeasurementError("camera_rows takes an observer's pose rows, as read (tip-in-world)")
    assert chain.document is not None  # (load_observer_robot reads one)
    camera = load_path(chain.document, chain.tip, chain.observer)
    rows = replace(data, poses=invert_transforms(data.poses), pose_of="world-in-tip")
    return Robot(camera, robot.source, default_tip=False, packages=robot.packages), rows


def _per_axis(robot: Robot, data: Measurements, options: FitOptions) -> tuple[Robot, Measurements]:
    """``robot`` and ``data`` as a fit with three ``sigma_mm`` (x, y, z of the observer
    frame) reads them: pose rows as a camera's (:func:`camera_rows`, unless read so
    already), points as they are with a std per axis (``data.axes``); MeasurementError
    for contact rows."""
    if not isinstance(options.sigma_mm, tuple):
        return robot, data
    if data.kind in ("position", "targets"):
        return robot, replace(data, axes=True)
    if data.kind == "pose" and data.pose_of == "tip-in-world":
        return camera_rows(robot, data)
    if data.kind in ("plane", "point"):
        raise MeasurementError(
            "--sigma-mm with three values (x, y, z of the observer frame) needs pose or point "
            f"rows; these are {data.kind} contact data: give one value"
        )
    return robot, data


def observer_options(options: FitOptions, data: Measurements | None = None) -> FitOptions:
    """``options`` for the composite chain: the measurement frame is the observer link's
    (a known ``world_T_base`` = identity) unless ``measured_frame="estimate"`` frees the
    sensor mount (and, for pose data, the measured frame on the tip). No compliance term:
    its gravity torques need a level base link, and the chain's base is the observer."""
    if options.compliance == "on":
        raise MeasurementError(
            "--compliance on computes gravity torques in a level base link; with --observer "
            "the chain starts at the observer link: leave it out"
        )
    options = replace(options, compliance="off")
    if options.world_T_base is not None:
        raise MeasurementError(
            "--world-T-base is for a world observer; with --observer the measurements are in "
            "the observer link's frame (pass --measured-frame estimate for an unknown mount)"
        )
    if options.measured_frame != "estimate":
        return replace(options, world_T_base=np.eye(4))
    if data is not None and data.poses is None:  # points: the targets are free already
        return replace(options, measured_frame="tip")
    return options


def observer_notes(chain: PathChain) -> list[str]:
    """What the composite chain leaves alone (joints above the common ancestor)."""
    if not chain.above:
        return []
    return [
        f"joint(s) {', '.join(chain.above)} above '{chain.ancestor}', the link that "
        f"'{chain.observer}' and '{chain.tip}' share, do not change what is measured: left "
        "alone (nominal in the written URDF)"
    ]


def fit_observer(
    robot: Robot,
    data: Measurements,
    options: FitOptions | None = None,
    *,
    progress: ProgressFn | None = None,
) -> Calibrated:
    """:func:`urdfcal.fit` of observer rows on the composite chain of ``robot``
    (:func:`load_observer_robot`); the report gains an ``observer`` entry. Three
    ``options.sigma_mm`` (x, y, z of the observer frame, mm) weigh each axis by its own
    std: pose rows are fitted as a camera's (:func:`camera_rows`), points (tip position or
    targets, in the observer frame) as they are (``data.axes``). Raises as
    :func:`urdfcal.fit` does."""
    if not isinstance(robot.chain, PathChain):
        raise UrdfError("fit_observer needs a robot read by load_observer_robot")
    options = FitOptions() if options is None else options
    robot, data = _per_axis(robot, data, options)
    chain = robot.chain
    assert isinstance(chain, PathChain)
    options = observer_options(options, data)
    if options.world_T_base is not None and not chain.groups[0]:
        raise UrdfError(
            f"'{chain.base}' is the child of joint '{chain.joints[0].name}', so its frame is "
            "that joint's and cannot hold a calibrated sensor frame: measure in a link fixed "
            "below it (an optical frame) or pass --measured-frame estimate"
        )
    if not options.allow_unidentifiable:
        check_targets_seen(chain, data, options)
    calibrated = fit_chain(robot, data, options, progress=progress)
    notes = tuple(observer_notes(chain))
    camera = data.pose_of == "world-in-tip"
    calibrated._report["observer"] = observer_report(chain, camera=camera)
    calibrated = _reworded(calibrated, chain.tip if camera else chain.observer)
    return replace(calibrated, warnings=notes + calibrated.warnings)


def _reworded(calibrated: Calibrated, observer: str) -> Calibrated:
    """``calibrated`` with the single chain's warning on a far-moved first origin (which
    names ``--world-T-base``, refused with --observer) in the observer's words."""
    report = calibrated._report
    first = report["joints"][0]
    said = base_warnings(first, "(an array)")
    if not said:
        return calibrated
    change = first["change"]
    words = (
        f"{first['name']}'s origin moves {change['translation_mm']:.1f} mm and turns "
        f"{change['rotation_deg']:.2f} deg from nominal: check that the rows are in "
        f"{observer}'s own frame, or pass --measured-frame estimate (the fit itself is exact)"
    )
    report["data"]["warnings"][:] = [words if w in said else w for w in report["data"]["warnings"]]
    return replace(
        calibrated, warnings=tuple(words if w in said else w for w in calibrated.warnings)
    )


def check_targets_seen(chain: PathChain, data: Measurements, options: FitOptions) -> None:
    """IdentificationError (one line) naming the ``x_<id>`` targets that no train row sees
    (after ``options.holdout``): the observer never saw them, so nothing determines where
    they sit on the tip link (a single chain leaves them out with a warning instead)."""
    held = hold_out(data, options.holdout, options.seed) if options.holdout else data
    _, never = held.trained_targets()
    if never:
        raise IdentificationError(
            f"{data.path}: target(s) {', '.join(never)} never seen by '{chain.observer}' in a "
            f"train row, so their place on '{chain.tip}' cannot be identified: drop their "
            "columns, measure them, or pass --allow-unidentifiable to leave them out"
        )


def observer_report(chain: PathChain, *, camera: bool = False) -> dict:
    """The report's ``observer`` entry: the path, and the gauge at the common ancestor
    (``camera``: the chain runs from the tip to the observer, see
    :func:`load_observer_robot`)."""
    first_down = next((j.name for j in chain.joints if j.name not in chain.reversed), None)
    return {
        "observer": chain.tip if camera else chain.observer,
        "tip": chain.observer if camera else chain.tip,
        "chain": f"{chain.base} -> {chain.ancestor} -> {chain.tip}",
        "common_ancestor": chain.ancestor,
        "reversed_joints": list(chain.reversed),
        "joints": [name for name, *_ in chain.origin_entries()],
        "left_alone": list(chain.above),
        "gauge": (
            f"at '{chain.ancestor}': {first_down or 'the far side'} keeps its nominal origin, "
            f"the first joint below the ancestor towards '{chain.base}' (or its fixed mount) "
            "takes the change"
        ),
    }
