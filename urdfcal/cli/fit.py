"""``urdfcal fit robot.urdf data.csv``: identify the robot and write a corrected URDF."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from urdfcal import api, fitting
from urdfcal.cli.common import (
    add_chain_options,
    add_observer_option,
    add_pose_of_option,
    add_quiet_option,
    add_unit_options,
    file_name,
    fraction,
    measurements_from_args,
    non_negative_int,
    positive,
    print_warnings,
    robot_from_args,
    several_tips,
    sigma_deg_arg,
    sigma_mm_arg,
)
from urdfcal.cli.pixels import add_fit_options, check_not_pixels, run_fit
from urdfcal.model.frames import MEASURED_FRAMES
from urdfcal.observing import check_observer_pose_of
from urdfcal.progress import Progress
from urdfcal.report.summary import format_summary
from urdfcal.robot.overlay import FORMATS as OVERLAY_FORMATS

LOSSES = ("linear", "huber", "soft_l1", "cauchy")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``fit`` command and its flags (in the order of ``urdfcal fit --help``)."""
    parser = sub.add_parser(
        "fit",
        help="identify the kinematics from measurements and write a corrected URDF",
        description="Identify the true kinematic parameters from measured tip poses or "
        "positions and write a corrected URDF (only joint origins change, and the last "
        "joint's axis when the tip link is its child).",
    )
    parser.add_argument("urdf", help="the nominal URDF (never modified)")
    parser.add_argument("data", help="measurements CSV (see README: the CSV format)")
    parser.add_argument(
        "-o",
        "--output",
        type=file_name,
        metavar="PATH",
        help="corrected URDF (default: <name>_calibrated.urdf in the current folder)",
    )
    parser.add_argument("--report", type=file_name, metavar="PATH", help="write a JSON report")
    parser.add_argument("--force", action="store_true", help="overwrite existing outputs")
    add_chain_options(parser)
    add_observer_option(parser)
    add_unit_options(parser)
    _add_frame_options(parser)
    _add_noise_options(parser)
    _add_model_options(parser)
    _add_row_options(parser)
    _add_output_options(parser)
    _add_contact_options(parser)
    add_fit_options(parser)  # a corners CSV: urdfcal.cli.pixels
    add_quiet_option(parser)
    parser.set_defaults(func=run)


def _add_frame_options(parser: argparse.ArgumentParser) -> None:
    """The method and the frames: --method, --world-T-base, --measured-frame, --pose-of."""
    parser.add_argument(
        "--method",
        choices=api.METHODS,
        default="auto",
        help="closed-form, refine, or auto: closed form when the data allow it, "
        "then least squares (default auto)",
    )
    parser.add_argument(
        "--world-T-base",
        metavar="identity|FILE",
        help="the measurement frame is known: 'identity' (data in base-link coordinates) or "
        "a JSON file with a 4x4 world_T_base (bare, or under 'world_T_base' as in a fit "
        "report); joint 1's origin is then calibrated and written into the URDF",
    )
    parser.add_argument(
        "--measured-frame",
        choices=MEASURED_FRAMES,
        default="tip",
        help="tip (default): the measured frame is the tip link's; estimate: an unknown frame "
        "fixed to the tip link (a tracked probe), reported as tip_T_measured, while the tool "
        "joints keep their origins (pose data)",
    )
    add_pose_of_option(parser)


def _add_noise_options(parser: argparse.ArgumentParser) -> None:
    """Held readings and noise: --group-tol, --sigma-mm, --sigma-deg, --loss,
    --outlier-threshold."""
    parser.add_argument(
        "--group-tol",
        type=positive,
        default=1e-5,
        metavar="TOL",
        help="joint readings within TOL (rad or m) count as held (default 1e-5)",
    )
    parser.add_argument(
        "--sigma-mm",
        type=sigma_mm_arg,
        metavar="S|X,Y,Z",
        help="position noise std of the instrument (default: estimated); three values for "
        "--pose-of world-in-tip: x, y, z of the camera frame (with --observer: of the "
        "observer frame)",
    )
    parser.add_argument(
        "--sigma-deg",
        type=sigma_deg_arg,
        metavar="S",
        help="orientation noise std of the instrument (default: estimated)",
    )
    parser.add_argument(
        "--loss",
        choices=LOSSES,
        default="linear",
        help="robust loss for least squares (default linear)",
    )
    parser.add_argument(
        "--outlier-threshold",
        type=positive,
        default=3.0,
        metavar="K",
        help="list rows whose normalised residual exceeds K (default 3)",
    )


def _add_model_options(parser: argparse.ArgumentParser) -> None:
    """The parameter set: --model, the priors, --free, --fix, --compliance, --compensation."""
    parser.add_argument(
        "--model",
        choices=api.MODELS,
        default="auto",
        help="auto: the complete set, with a prior toward the nominal URDF when the evidence "
        "asks for one; full: the complete minimal set; offsets: encoder zero offsets, base and "
        "tool only (default auto)",
    )
    parser.add_argument(
        "--prior-mm",
        type=positive,
        metavar="S",
        help="a Gaussian prior of std S (mm) on every length parameter's change from nominal",
    )
    parser.add_argument(
        "--prior-deg",
        type=positive,
        metavar="S",
        help="a Gaussian prior of std S (deg) on every angle parameter's change from nominal",
    )
    parser.add_argument(
        "--free",
        nargs="+",
        action="extend",
        default=[],
        metavar="NAME",
        help="also free these parameters (names as in the report, e.g. arm_3_joint.rot_z: "
        "joint arm_3's zero offset)",
    )
    parser.add_argument(
        "--fix",
        nargs="+",
        action="extend",
        default=[],
        metavar="NAME",
        help="keep these parameters at their nominal values",
    )
    parser.add_argument(
        "--compliance",
        choices=api.COMPLIANCE,
        default="auto",
        help="joint compliance under the links' gravity load (URDF inertials): auto when the "
        "BIC asks for it, on, off (default auto); it never changes the -o URDF (see "
        "--compensation)",
    )
    parser.add_argument(
        "--compensation",
        type=file_name,
        metavar="PATH.yaml",
        help="write the compliance term (coefficients, reference torques, gravity model, "
        "provenance) to this YAML and the geometry fitted with it to a URDF beside it "
        "(PATH with .urdf), for a controller that applies it (`urdfcal compensate`); an "
        "error when no term is found",
    )


def _add_row_options(parser: argparse.ArgumentParser) -> None:
    """Which rows count: --drop-outliers, --group-column, the two overrides, --holdout, --seed."""
    parser.add_argument(
        "--drop-outliers",
        action="store_true",
        help="drop the rows over --outlier-threshold and refit once (the report lists them)",
    )
    parser.add_argument(
        "--group-column",
        metavar="NAME",
        help="a CSV column (e.g. session) whose values group the held-out residuals",
    )
    parser.add_argument(
        "--allow-unidentifiable",
        action="store_true",
        help="keep parameter combinations the data do not determine at their "
        "nominal values (listed in the report) instead of stopping",
    )
    parser.add_argument(
        "--accept-poor-fit",
        action="store_true",
        help="write the URDF even when the fit cannot be this robot's (mixed-up data, a "
        "moved tracker, no convergence); the report's judgement says so",
    )
    parser.add_argument(
        "--holdout",
        type=fraction,
        metavar="F",
        help="hold out a random fraction F of the train rows for validation",
    )
    parser.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed for --holdout (default 0)"
    )


def _add_output_options(parser: argparse.ArgumentParser) -> None:
    """More outputs: --plot, --overlay, --overlay-format."""
    parser.add_argument(
        "--plot",
        metavar="PATH",
        type=file_name,
        help="write a figure of the residuals and corrections (.png; .html for a page)",
    )
    parser.add_argument(
        "--overlay",
        type=file_name,
        metavar="PATH",
        help="write the calibrated joint origins as YAML for xacro's load_yaml",
    )
    parser.add_argument(
        "--overlay-format",
        choices=OVERLAY_FORMATS,
        default="urdfcal",
        help="urdfcal (origins by joint name, world_T_base, provenance) or ur (Universal "
        "Robots' calibration YAML, for ur_description's kinematics_params; the last joint's "
        "zero and slide keep the tool joints nominal where the fit allows) (default urdfcal)",
    )


def _add_contact_options(parser: argparse.ArgumentParser) -> None:
    """Plane / point contact data: --probe, --known-length."""
    parser.add_argument(
        "--probe",
        type=_probe,
        metavar="X,Y,Z",
        help="plane / point contact data: the probe point in the tip link frame (m), fixed "
        "(default: fitted, from the tip link origin)",
    )
    parser.add_argument(
        "--known-length",
        type=_known_length,
        metavar="A,B,L",
        help="plane / point contact data: the distance L (m) between planes A and B (along "
        "their mean normal; parallel faces) or points A and B, measured independently: fixes "
        "the scale, which contact data cannot see on an arm without prismatic joints",
    )


def _probe(text: str) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        values = np.array([])
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected X,Y,Z (three numbers, m), got {text!r}")
    if np.max(np.abs(values)) > 10.0:
        raise argparse.ArgumentTypeError(f"{text!r}: more than 10 m from the tip link: give metres")
    return values


def _known_length(text: str) -> tuple[str, str, float]:
    parts = [p.strip() for p in text.rsplit(",", 2)]
    try:
        length = float(parts[2]) if len(parts) == 3 else float("nan")
    except ValueError:
        length = float("nan")
    if len(parts) != 3 or not parts[0] or not parts[1] or not (0 < length < 100):
        raise argparse.ArgumentTypeError(
            f"expected A,B,L (two plane or point ids and their distance in m, 0 < L < 100), "
            f"got {text!r}"
        )
    return parts[0], parts[1], length


def run(args: argparse.Namespace) -> int:
    if several_tips(args):  # --tip given more than once: a tree (cli/trees.py)
        from urdfcal.cli.trees import run_fit

        return run_fit(args)
    with Progress("fit", total=4, quiet=args.quiet) as progress:
        return _run(args, progress)


def fit_options(args: argparse.Namespace) -> api.FitOptions:
    """The flags as :class:`urdfcal.FitOptions` (a tree's fit too, ``cli/trees.py``)."""
    return api.FitOptions(
        method=args.method,
        world_T_base=args.world_T_base,
        measured_frame=args.measured_frame,
        group_tol=args.group_tol,
        sigma_mm=args.sigma_mm,
        sigma_deg=args.sigma_deg,
        loss=args.loss,
        outlier_threshold=args.outlier_threshold,
        model=args.model,
        prior_mm=args.prior_mm,
        prior_deg=args.prior_deg,
        free=tuple(args.free),
        fix=tuple(args.fix),
        compliance=args.compliance,
        drop_outliers=args.drop_outliers,
        allow_unidentifiable=args.allow_unidentifiable,
        accept_poor_fit=args.accept_poor_fit,
        holdout=args.holdout,
        seed=args.seed,
        overlay_format=args.overlay_format,
        probe=None if args.probe is None else tuple(float(v) for v in args.probe),
        known_length=args.known_length,
    )


def _run(args: argparse.Namespace, progress: Progress) -> int:
    options = fit_options(args)
    if args.observer is not None:  # rows as read; three stds: fit_observer reads them per axis
        check_observer_pose_of(args.pose_of)
    else:
        options.check(args.pose_of)
    robot = robot_from_args(args)
    options.known_base()  # a bad --world-T-base file: its error before the outputs' checks
    output = Path(args.output) if args.output is not None else api.default_output(args.urdf)
    outputs = api.Outputs(output, args.report, args.plot, args.overlay, args.compensation)
    inputs = [args.urdf, args.data, *options.input_files()]
    outputs.check(inputs, force=args.force, compliance=options.compliance)
    data = measurements_from_args(args, robot)
    if data.kind == "pixels":
        return run_fit(args, robot, data, output, progress)
    check_not_pixels(args, data.kind)
    cal = fitting.fit(robot, data, options, progress=progress.update)
    written = cal.write(
        output,
        report=args.report,
        force=args.force,
        plot=args.plot,
        overlay=args.overlay,
        compensation=args.compensation,
        progress=progress.update,
    )
    progress.close()  # the summary below starts on a clean line
    poor = cal.poor_fit_warning  # said last, after the overlay's
    warnings = [w for w in cal.warnings if w != poor] + list(written.warnings)
    print_warnings(warnings + ([poor] if poor else []), args.quiet)  # after success only
    if not args.quiet:
        report = cal.report_for(output, args.compensation)
        print(format_summary(report, angle_unit=args.angle_unit, length_unit=args.length_unit))
        print(f"\nwrote {', '.join(written.paths)}")
        refinement = cal.calibration.refinement
        if refinement is not None and not refinement.converged:
            print(
                "urdfcal: warning: least squares did not converge; see the report", file=sys.stderr
            )
    return 0
