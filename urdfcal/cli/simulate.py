"""``urdfcal simulate robot.urdf -o data.csv``: synthetic measurements of a random true robot."""

from __future__ import annotations

import argparse

from urdfcal.cli import pixels
from urdfcal.cli.common import (
    add_chain_options,
    add_observer_option,
    add_unit_options,
    file_name,
    fraction,
    non_negative,
    non_negative_int,
    non_negative_one_or_three,
    positive,
    positive_int,
    robot_from_args,
    several_tips,
    xyz_m,
)
from urdfcal.cli.pixels import add_simulate_options, check_not_pixel_kind
from urdfcal.simulating import (
    KINDS,
    SimulateOptions,
    check_output,
    option_names,
    simulate_measurements,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``simulate`` command and its flags (in the order of ``urdfcal simulate --help``)."""
    parser = sub.add_parser(
        "simulate",
        help="make synthetic measurements of a randomly perturbed robot",
        description="Measure a seeded random 'true' robot (perturbed origins, axis tilts and "
        "zero offsets) in a random measurement frame, with the paper's noise.",
    )
    parser.add_argument("urdf", help="the nominal URDF")
    parser.add_argument(
        "-o", "--output", type=file_name, required=True, help="measurements CSV to write"
    )
    add_chain_options(parser)
    add_observer_option(parser)
    add_unit_options(parser, " of the --poses FILE and of the written CSV")
    parser.add_argument(
        "--true-urdf", type=file_name, metavar="PATH", help="also write the true robot's URDF"
    )
    parser.add_argument(
        "--seed", type=non_negative_int, default=0, help="random seed, an integer >= 0 (default 0)"
    )
    _add_pose_options(parser)
    _add_noise_options(parser)
    _add_camera_options(parser)
    _add_kind_options(parser)
    _add_contact_options(parser)
    add_simulate_options(parser)  # --kind pixels: urdfcal.cli.pixels
    parser.add_argument("--force", action="store_true", help="overwrite existing outputs")
    parser.set_defaults(func=run)


def _add_pose_options(parser: argparse.ArgumentParser) -> None:
    """Where to measure: --per-joint, --random or --poses, and --test."""
    poses = parser.add_mutually_exclusive_group()
    poses.add_argument(
        "--per-joint",
        type=positive_int,
        metavar="K",
        help="the paper's protocol: K poses per joint (default 7; --kind camera: 42 random "
        "poses in view instead)",
    )
    poses.add_argument("--random", type=positive_int, metavar="N", help="N random poses instead")
    poses.add_argument(
        "--poses",
        type=file_name,
        metavar="FILE",
        help="measure at the joint configurations of FILE (e.g. from plan)",
    )
    parser.add_argument(
        "--test",
        type=non_negative_int,
        default=32,
        metavar="N",
        help="extra random held-out poses, split=test (default 32)",
    )


def _add_noise_options(parser: argparse.ArgumentParser) -> None:
    """The tracker's noise (--noise-deg, --noise-mm) and the true robot's errors
    (--offset-mm, --tilt-deg)."""
    parser.add_argument(
        "--noise-deg",
        type=non_negative,
        metavar="θ",
        help="U[-θ, θ] on each Z-Y-Z Euler angle of the tool (default 0)",
    )
    parser.add_argument(
        "--noise-mm",
        type=non_negative_one_or_three,
        metavar="τ",
        help="U[-τ, τ] on each position coordinate (default 0); --kind camera: the Gaussian "
        "std in the camera frame, one value or three (X,Y,Z)",
    )
    parser.add_argument(
        "--offset-mm",
        type=non_negative,
        default=2.0,
        help="true robot: origin offsets up to this per axis (default 2)",
    )
    parser.add_argument(
        "--tilt-deg",
        type=turn_deg,
        default=0.5,
        help="true robot: origin rotations (tilts, zero offsets) up to this (default 0.5)",
    )


def _add_camera_options(parser: argparse.ArgumentParser) -> None:
    """The group of the camera kind: its mount and its view."""
    camera = parser.add_argument_group(
        "--kind camera (the view also with --observer and several --tip)"
    )
    camera.add_argument(
        "--mount-mm",
        type=non_negative,
        default=80.0,
        help="the camera's offset from the tip link, up to this per axis (default 80)",
    )
    camera.add_argument(
        "--mount-deg",
        type=turn_deg,
        default=20.0,
        help="the camera's turn from the tip link's axes (default 20)",
    )
    camera.add_argument(
        "--fov-deg",
        type=positive,
        default=30.0,
        help="half angle of the camera's view cone (default 30)",
    )
    camera.add_argument(
        "--near-m", type=positive, default=0.2, help="nearest marker distance (default 0.2)"
    )
    camera.add_argument(
        "--far-m", type=positive, default=1.0, help="farthest marker distance (default 1.0)"
    )


def _add_kind_options(parser: argparse.ArgumentParser) -> None:
    """What is measured: --position-only or --targets, --margin, --kind."""
    kind = parser.add_mutually_exclusive_group()
    kind.add_argument("--position-only", action="store_true", help="measure the tip origin only")
    kind.add_argument(
        "--targets",
        type=positive_int,
        metavar="K",
        help="measure K targets at random offsets (up to 0.1 m) on the tip link",
    )
    parser.add_argument(
        "--margin",
        type=fraction,
        default=0.05,
        help="keep poses this fraction of each range inside the limits (default 0.05)",
    )
    parser.add_argument(
        "--kind",
        choices=(*KINDS, "pixels"),
        default="tracker",
        help="tracker: the tip measured by a tracker (full poses, --position-only or "
        "--targets; default); plane: a touch probe on the tip link touching plates; point: "
        "the probe brought onto fixed points; camera: a camera on the tip sees a marker "
        "fixed in the cell (the world frame), rows written as world-in-tip poses (fit "
        "--pose-of world-in-tip --measured-frame estimate); pixels: board corners in "
        "pixels, a corners CSV (below)",
    )


def _add_contact_options(parser: argparse.ArgumentParser) -> None:
    """The group of the plane and point contact kinds: plates or points, rows, probe, noise."""
    contact = parser.add_argument_group("plane and point contact (--kind plane|point)")
    contact.add_argument(
        "--planes", type=positive_int, metavar="K", help="random plates in reach (default 4)"
    )
    contact.add_argument(
        "--points", type=positive_int, metavar="K", help="fixed points in reach (default 3)"
    )
    contact.add_argument(
        "--rows",
        type=positive_int,
        metavar="M",
        help="train rows, spread evenly over the plates or points (default 100)",
    )
    contact.add_argument(
        "--probe",
        type=xyz_m,
        metavar="X,Y,Z",
        help="the probe point on the tip link, m (default 0.012,-0.018,0.045)",
    )
    contact.add_argument(
        "--plate-size",
        type=positive,
        metavar="M",
        help="plate diameter, m (default 0.4 of the probe's RMS distance from its mean over "
        "the workspace)",
    )
    contact.add_argument(
        "--sigma-mm",
        type=non_negative,
        metavar="S",
        help="contact noise std, mm: the touch probe triggering off the plate along its "
        "normal; the probe centre off the point, per axis (default 0)",
    )
    contact.add_argument(
        "--joint-noise-deg",
        type=non_negative,
        metavar="S",
        help="noise std of each revolute joint reading, deg (default 0)",
    )
    contact.add_argument(
        "--joint-noise-mm",
        type=non_negative,
        metavar="S",
        help="noise std of each prismatic joint reading, mm (default 0)",
    )
    contact.add_argument(
        "--true-cells",
        type=file_name,
        metavar="PATH",
        help="also write the true plates or points and probe (YAML, as plan --cells reads it)",
    )


def turn_deg(text: str) -> float:
    """A turn of at most half a revolution (argparse type): 0 to 180 deg."""
    value = non_negative(text)
    if value > 180.0:
        raise argparse.ArgumentTypeError(f"must be at most 180 (deg, half a turn), got {text}")
    return value


def run(args: argparse.Namespace) -> int:
    if several_tips(args):  # --tip given more than once: a tree (cli/trees.py)
        from urdfcal.cli.trees import run_simulate

        return run_simulate(args)
    if args.kind == "pixels":
        return pixels.run_simulate(args, robot_from_args(args))
    check_not_pixel_kind(args)
    options = SimulateOptions(**{name: getattr(args, name) for name in option_names()})
    options.checked(true_cells=args.true_cells is not None)  # its errors before the URDF's
    robot = robot_from_args(args)
    check_output(
        args.output,
        true_urdf=args.true_urdf,
        true_cells=args.true_cells,
        contact=options.kind in ("plane", "point"),
        inputs=[args.urdf, *options.input_files()],
        force=args.force,
    )
    simulation = simulate_measurements(robot, options)
    written = simulation.write(
        args.output, true_urdf=args.true_urdf, true_cells=args.true_cells, force=args.force
    )
    for path, what in written:
        print(f"wrote {path} ({what})")
    return 0
