"""The pixel kind's flags and runs of ``fit``, ``simulate --kind pixels`` and ``plan --kind
pixels`` (a corners CSV of board corners in camera images; README "The pixel kind")."""

from __future__ import annotations

import argparse

from urdfcal.cli.common import file_name, non_negative, positive, print_warnings
from urdfcal.errors import MeasurementError
from urdfcal.output import check_output_path
from urdfcal.pixel_calibration import (
    PixelOptions,
    check_pixel_data,
    fit_pixel_data,
    format_pixel_summary,
)

CAMERA_ON = ("tip", "world")
#: ``plan --kind pixels``' own flags and their defaults.
PLAN_DEFAULTS = {
    "board": "charuco:7x5:0.04:0.03:DICT_5X5_100",
    "camera_on": "tip",
    "near_m": 0.3,
    "far_m": 0.9,
    "oblique_deg": 45.0,
}
#: ``simulate --kind pixels``' own flags and their defaults.
SIMULATE_DEFAULTS = {
    "board": "charuco:7x5:0.04:0.03:DICT_5X5_100",
    "noise_px": 0.3,
    "camera_on": "tip",
    "oblique_deg": 45.0,
}
#: fit flags that do not apply to pixel data, with their defaults.
_NOT_FOR_PIXELS = {
    "world_T_base": None,
    "pose_of": "tip-in-world",
    "sigma_mm": None,
    "sigma_deg": None,
    "loss": "linear",
    "method": "auto",
    "model": "auto",
    "prior_mm": None,
    "prior_deg": None,
    "free": [],
    "fix": [],
    "compliance": "auto",
    "compensation": None,
    "drop_outliers": False,
    "group_column": None,
    "accept_poor_fit": False,
    "holdout": None,
    "plot": None,
    "overlay": None,
    "probe": None,
    "known_length": None,
}


def add_fit_options(parser: argparse.ArgumentParser) -> None:
    """``fit``'s flags for a corners CSV."""
    group = parser.add_argument_group("corners CSV (pixels)")
    group.add_argument(
        "--camera-on",
        choices=CAMERA_ON,
        help="tip: the camera is on the tip link, the board fixed in the cell (eye-in-hand, "
        "the default); world: the camera is fixed, the board on the tip link",
    )
    group.add_argument(
        "--intrinsics",
        type=file_name,
        metavar="FILE",
        help="the camera's intrinsics: a ROS CameraInfo YAML or OpenCV's YAML (default: "
        "fitted, from cv2.calibrateCamera on the same corners)",
    )
    group.add_argument(
        "--fit-intrinsics",
        action="store_true",
        help="fit the --intrinsics further with the kinematics",
    )
    group.add_argument(
        "--camera-info-out",
        type=file_name,
        metavar="PATH",
        help="write the calibrated intrinsics as a ROS CameraInfo YAML",
    )


def pixel_flags_given(args: argparse.Namespace) -> list[str]:
    """The pixel flags given on the command line (errors for other data)."""
    names = ("camera_on", "intrinsics", "camera_info_out")
    given = [f"--{n.replace('_', '-')}" for n in names if getattr(args, n, None) is not None]
    return given + (["--fit-intrinsics"] if getattr(args, "fit_intrinsics", False) else [])


def check_not_pixels(args: argparse.Namespace, kind: str) -> None:
    """Error when a pixel flag is given for data of another ``kind``."""
    given = pixel_flags_given(args)
    if given:
        raise MeasurementError(
            f"{', '.join(given)}: for a corners CSV (u, v columns); these are {kind} data"
        )


def _check_flags(args: argparse.Namespace) -> None:
    for name, default in _NOT_FOR_PIXELS.items():
        if getattr(args, name, default) != default:
            flag = "--" + name.replace("_", "-")
            raise MeasurementError(f"{flag} is not for a corners CSV (pixel data): leave it out")


def run_fit(args: argparse.Namespace, robot, data, output, progress) -> int:
    """``fit`` on a corners CSV: fit, write the URDF (and report, CameraInfo), summarise."""
    _check_flags(args)
    inputs = [args.urdf, args.data] + ([args.intrinsics] if args.intrinsics else [])
    for path in (args.camera_info_out,):
        if path is not None:
            check_output_path(path, inputs=inputs, force=args.force)
    options = PixelOptions(
        camera_on=args.camera_on or "tip",
        intrinsics=args.intrinsics,
        fit_intrinsics=args.fit_intrinsics,
        allow_unidentifiable=args.allow_unidentifiable,
    )
    progress.update(1, "identifying (pixels)")
    cal = fit_pixel_data(robot, data, options)
    progress.update(1, "writing")
    written = cal.write(
        output, report=args.report, camera_info=args.camera_info_out, force=args.force
    )
    progress.close()
    print_warnings(list(cal.warnings), args.quiet)
    if not args.quiet:
        print(format_pixel_summary(cal.report))
        print(f"\nwrote {', '.join(written)}")
    return 0


def add_simulate_options(parser: argparse.ArgumentParser) -> None:
    """``simulate --kind pixels``' own flags (with --random, --test, --mount-mm, --mount-deg,
    --near-m, --far-m of the camera kind)."""
    group = parser.add_argument_group("--kind pixels")
    group.add_argument(
        "--board", metavar="SPEC", help=f"the board (default {SIMULATE_DEFAULTS['board']})"
    )
    group.add_argument("--noise-px", type=non_negative, help="pixel noise std (default 0.3)")
    group.add_argument("--camera-on", choices=CAMERA_ON, help="where the camera is (default tip)")
    group.add_argument("--oblique-deg", type=positive, help="largest board tilt (default 45)")
    group.add_argument(
        "--true-camera-info", type=file_name, metavar="PATH", help="write the true intrinsics"
    )


def check_not_pixel_kind(args: argparse.Namespace) -> None:
    """Error when a ``--kind pixels`` flag is given for another kind."""
    for name in (*SIMULATE_DEFAULTS, "true_camera_info"):
        if getattr(args, name) is not None:
            flag = "--" + name.replace("_", "-")
            raise MeasurementError(f"{flag} is for --kind pixels; this is --kind {args.kind}")


def run_simulate(args: argparse.Namespace, robot) -> int:
    """``simulate --kind pixels``: write the corners CSV (and the true URDF, intrinsics)."""
    for name, default in SIMULATE_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, default)
    from urdfcal.pixel_simulation import BoardView, PixelSimulationOptions, simulate_pixel_data

    if args.poses is not None or args.per_joint is not None:
        raise MeasurementError("--kind pixels draws random views: give --random N, not --poses")
    options = PixelSimulationOptions(
        seed=args.seed,
        offset_mm=args.offset_mm,
        tilt_deg=args.tilt_deg,
        margin=args.margin,
        images=args.random or 30,
        test=args.test,
        noise_px=args.noise_px,
        board=args.board,
        camera_on=args.camera_on,
        mount_mm=args.mount_mm,
        mount_deg=args.mount_deg,
        view=BoardView(near_m=args.near_m, far_m=args.far_m, oblique_deg=args.oblique_deg),
    )
    sim = simulate_pixel_data(robot, options)
    written = sim.write(
        args.output,
        true_urdf=args.true_urdf,
        camera_info=args.true_camera_info,
        force=args.force,
    )
    data = sim.data
    print(
        f"wrote {written[0]}: {len(data.train.images)} train + {len(data.test.images)} test "
        f"images, {len(data.image)} corners" + "".join(f", {p}" for p in written[1:])
    )
    return 0


def add_plan_options(parser: argparse.ArgumentParser) -> None:
    """``plan --kind pixels``' own flags (with --random N views, --candidates M)."""
    group = parser.add_argument_group("--kind pixels")
    group.add_argument(
        "--frames",
        type=file_name,
        metavar="FILE",
        help="JSON with the mount and the fixed frame (4x4, m): tip_T_camera and "
        "base_T_board (--camera-on tip) or tip_T_board and base_T_camera (world), as a pixel "
        "fit report holds them",
    )
    group.add_argument(
        "--board", metavar="SPEC", help=f"the board (default {PLAN_DEFAULTS['board']})"
    )
    group.add_argument(
        "--intrinsics",
        type=file_name,
        metavar="FILE",
        help="CameraInfo or OpenCV YAML (default 640x480, fx = fy = 600 px; then the views "
        "are chosen for fitting the intrinsics too)",
    )
    group.add_argument("--camera-on", choices=CAMERA_ON, help="where the camera is (default tip)")
    group.add_argument("--near-m", type=positive, help="nearest board depth, m (default 0.3)")
    group.add_argument("--far-m", type=positive, help="farthest board depth, m (default 0.9)")
    group.add_argument("--oblique-deg", type=positive, help="largest board tilt (default 45)")


def check_not_pixel_plan(args: argparse.Namespace) -> None:
    """Error when a ``plan --kind pixels`` flag is given for another kind."""
    for name in (*PLAN_DEFAULTS, "frames", "intrinsics"):
        if getattr(args, name) is not None:
            flag = "--" + name.replace("_", "-")
            raise MeasurementError(f"{flag} is for --kind pixels; this is --kind {args.kind}")


def run_plan(args: argparse.Namespace, robot) -> int:
    """``plan --kind pixels``: choose and write the views."""
    from urdfcal.pixel_planning import BoardView, PixelPlanOptions, plan_pixel_views

    for name, default in PLAN_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, default)

    if args.frames is None:
        raise MeasurementError("--kind pixels needs --frames FILE (the mount and the board pose)")
    if args.output is None:
        raise MeasurementError("--kind pixels needs -o PATH")
    views = args.random or 30
    options = PixelPlanOptions(
        frames=args.frames,
        views=views,
        candidates=args.candidates or max(1000, 20 * views),
        board=args.board,
        intrinsics=args.intrinsics,
        camera_on=args.camera_on,
        view=BoardView(near_m=args.near_m, far_m=args.far_m, oblique_deg=args.oblique_deg),
        fit_intrinsics=args.intrinsics is None,
        seed=args.seed,
        margin=args.margin,
    )
    check_output_path(args.output, inputs=[args.urdf, *options.input_files()], force=args.force)
    planned = plan_pixel_views(robot, options)
    planned.write(args.output, force=args.force)
    if not args.quiet:
        print("\n".join(planned.comments()[1:]))
        print(f"wrote {args.output}: {len(planned.plan.q)} views")
    return 0


def run_check(args: argparse.Namespace, robot, data) -> int:
    """``urdfcal check`` on a corners CSV: the reprojection with a pixel fit's report."""
    for flag, given in (
        ("--rows", args.rows),
        ("--compensation", args.compensation),
        ("--group-column", args.group_column),
    ):
        if given:
            raise MeasurementError(f"{flag} is not for a corners CSV (pixel data): leave it out")
    if args.report is None:
        raise MeasurementError(
            f"{args.data}: checking corners needs --world-T-base REPORT, the report of `urdfcal "
            "fit` on corners (its mount, fixed frame and intrinsics)"
        )
    if args.split != "all":
        if not (data.split == args.split).any():
            raise MeasurementError(f"{args.data}: no {args.split} images (see its split column)")
        data = data.select(data.split == args.split)
    result = check_pixel_data(robot, data, args.report)
    chain = robot.chain
    print(
        f"check {args.urdf} ({chain.base} -> {chain.tip}, {chain.n} joints; FK by "
        f"pytorch-kinematics) against {args.data} (corners, camera on the "
        f"{result.reference.camera_on}; mount, fixed frame and intrinsics from {args.report})"
    )
    print(result.text())
    print_warnings(data.warnings, False)
    return 0
