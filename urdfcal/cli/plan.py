"""``urdfcal plan robot.urdf -o poses.csv``: the joint configurations to measure."""

from __future__ import annotations

import argparse

import numpy as np

from urdfcal.cli.common import (
    add_chain_options,
    add_observer_option,
    add_quiet_option,
    file_name,
    fraction,
    non_negative,
    non_negative_int,
    positive,
    positive_int,
    print_warnings,
    robot_from_args,
    several_tips,
    sigma_deg_arg,
    sigma_mm_arg,
    xyz_m,
)
from urdfcal.cli.pixels import add_plan_options, check_not_pixel_plan, run_plan
from urdfcal.errors import UrdfcalError
from urdfcal.output import check_output_path
from urdfcal.planning import KINDS, THREE_SIGMAS, PlanOptions, check_poses, plan_poses
from urdfcal.progress import Progress


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``plan`` command and its flags (in the order of ``urdfcal plan --help``)."""
    parser = sub.add_parser(
        "plan",
        help="choose the joint configurations to measure, and predict the accuracy",
        description="Write the joint configurations to measure: the per-joint protocol of "
        "Shih, Hung & Lin, which the closed form needs (default), or with --random N a "
        "D-optimal pose set for the least-squares fit. Prints the accuracy to expect after "
        "calibration for the stated measurement noise. Joint limits are respected; "
        "self-collisions and workspace limits are not checked.",
    )
    parser.add_argument("urdf", help="the nominal URDF")
    parser.add_argument(
        "-o", "--output", type=file_name, help="configurations CSV to write (not with --check)"
    )
    add_chain_options(parser)
    add_observer_option(parser)
    _add_pose_options(parser)
    _add_contact_options(parser)
    add_view_options(parser)
    _add_collision_options(parser)
    parser.add_argument("--force", action="store_true", help="overwrite an existing output")
    add_quiet_option(parser)
    add_plan_options(parser)  # --kind pixels: urdfcal.cli.pixels
    parser.set_defaults(func=run)


def _add_pose_options(parser: argparse.ArgumentParser) -> None:
    """The tracker plan: --per-joint or --random, candidates, margin, seed, noise, units."""
    poses = parser.add_mutually_exclusive_group()
    poses.add_argument(
        "--per-joint",
        type=positive_int,
        metavar="K",
        help="the paper's protocol: K poses per joint, joint 1's block first; in block i the "
        "joints before i stay at one home configuration, joint i moves over its range, the "
        "later joints are random (default 7)",
    )
    poses.add_argument(
        "--random",
        type=positive_int,
        metavar="N",
        help="N poses chosen for identifiability: greedy then exchange D-optimal selection "
        "from random candidates on the full minimal parameter set",
    )
    parser.add_argument(
        "--candidates",
        type=positive_int,
        metavar="M",
        help="with --random: random candidate configurations (default max(2000, 20 N))",
    )
    parser.add_argument(
        "--margin",
        type=fraction,
        default=0.05,
        metavar="F",
        help="stay this fraction of each joint range inside the limits (default 0.05)",
    )
    parser.add_argument(
        "--seed", type=non_negative_int, default=0, help="random seed, an integer >= 0 (default 0)"
    )
    parser.add_argument(
        "--sigma-mm",
        type=sigma_mm_arg,
        default=0.1,
        metavar="S|X,Y,Z",
        help="measurement noise std of each position coordinate, mm (default 0.1); three "
        "values (x, y, z of the observer frame) with --observer",
    )
    parser.add_argument(
        "--sigma-deg",
        type=sigma_deg_arg,
        metavar="S",
        help="measurement noise std of each orientation component, degrees (default 0.05)",
    )
    parser.add_argument(
        "--position-only",
        action="store_true",
        help="plan for position data (the tip origin): the minimal set without the tool "
        "orientation",
    )
    parser.add_argument(
        "--angle-unit",
        choices=("rad", "deg"),
        default="rad",
        help="unit of the revolute joint columns written (default rad)",
    )
    parser.add_argument(
        "--length-unit",
        choices=("m", "mm"),
        default="m",
        help="unit of the prismatic joint columns written (default m)",
    )


def _add_contact_options(parser: argparse.ArgumentParser) -> None:
    """The group of the plane and point contact kinds: --kind, --cells, --rows, --probe."""
    contact = parser.add_argument_group("plane and point contact (--kind plane|point)")
    contact.add_argument(
        "--kind",
        choices=(*KINDS, "pixels"),
        default="tracker",
        help="tracker: poses or positions of the tip (default); plane: a probe on the tip "
        "link touching the plates of --cells; point: the probe on its fixed points; pixels: "
        "views of a board from a camera (below)",
    )
    contact.add_argument(
        "--cells",
        type=file_name,
        metavar="CELLS.yaml",
        help="the nominal plates (plane) or fixed points (point) and probe, base link frame "
        "(YAML: see the README)",
    )
    contact.add_argument(
        "--rows",
        type=positive_int,
        metavar="M",
        help="contact rows to choose, D-optimally from candidates on the plates or at the "
        "points (default 100)",
    )
    contact.add_argument(
        "--probe",
        type=xyz_m,
        metavar="X,Y,Z",
        help="the nominal probe point on the tip link, m (default: the cell file's probe, "
        "else the tip link origin)",
    )


def _add_collision_options(parser: argparse.ArgumentParser) -> None:
    """The group of the collision check and its cell: --avoid-collisions, --check,
    --clearance, --floor, --keep-out, --ignore-missing-meshes."""
    collisions = parser.add_argument_group("collisions")
    collisions.add_argument(
        "--avoid-collisions",
        action="store_true",
        help="plan only configurations free of self-collision (the URDF's <collision> "
        "geometry; neighbours and pairs touching at the default pose or always are allowed) "
        "and of the cell below",
    )
    collisions.add_argument(
        "--check",
        type=file_name,
        metavar="POSES.csv",
        help="write nothing: report which rows of a configurations file (as plan writes it, "
        "in --angle-unit / --length-unit) collide, and with what",
    )
    collisions.add_argument(
        "--clearance",
        type=non_negative,
        default=0.0,
        metavar="MM",
        help="smallest distance allowed between bodies that are checked, mm (default 0)",
    )
    collisions.add_argument(
        "--floor",
        type=finite,
        metavar="Z",
        help="a ground plane z = Z in base coordinates, m: every link except those touching "
        "it at the default pose stays above it",
    )
    collisions.add_argument(
        "--keep-out",
        dest="keep_out",
        action="append",
        type=box,
        default=[],
        metavar="X0,Y0,Z0,X1,Y1,Z1",
        help="a box no link may touch: two opposite corners in base coordinates, m "
        "(repeatable; write --keep-out=-1,... when it starts with a minus)",
    )
    collisions.add_argument(
        "--ignore-missing-meshes",
        action="store_true",
        help="check with the remaining geometry when a collision mesh file is missing "
        "(a warning names it) instead of stopping",
    )


def add_view_options(parser: argparse.ArgumentParser) -> None:
    """--fov-deg, --range-m, --facing-deg: where the --observer sees the target."""
    view = parser.add_argument_group("observer view (with --observer)")
    view.add_argument(
        "--fov-deg",
        type=pair,
        metavar="H,V",
        help="plan only configurations whose target (the --tip link origin) is inside the "
        "observer frame's field of view about its +z: H horizontal (x), V vertical (y), deg",
    )
    view.add_argument(
        "--range-m",
        type=pair,
        metavar="MIN,MAX",
        help="with --fov-deg: the target's distance from the observer origin, m",
    )
    view.add_argument(
        "--facing-deg",
        type=positive,
        default=60.0,
        help="with --fov-deg: the largest angle between the target's +z and the direction "
        "to the observer (default 60)",
    )


def pair(text: str) -> tuple[float, float]:
    """``A,B`` (argparse type): two finite numbers."""
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"{text!r} is not two numbers separated by a comma")
    first, second = (finite(part.strip()) for part in parts)
    return first, second


def finite(text: str) -> float:
    """A finite number (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def box(text: str) -> tuple[float, ...]:
    """``X0,Y0,Z0,X1,Y1,Z1`` (argparse type): six finite numbers, m."""
    parts = text.split(",")
    if len(parts) != 6:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not X0,Y0,Z0,X1,Y1,Z1 (six numbers, m, separated by commas)"
        )
    return tuple(finite(part.strip()) for part in parts)


def _options(args: argparse.Namespace) -> PlanOptions:
    """The flags as :class:`urdfcal.PlanOptions`."""
    return PlanOptions(
        kind=args.kind,
        seed=args.seed,
        per_joint=args.per_joint,
        random=args.random,
        candidates=args.candidates,
        margin=args.margin,
        sigma_mm=args.sigma_mm,
        sigma_deg=args.sigma_deg,
        position_only=args.position_only,
        angle_unit=args.angle_unit,
        length_unit=args.length_unit,
        cells=args.cells,
        rows=args.rows,
        probe=args.probe,
        avoid_collisions=args.avoid_collisions,
        clearance=args.clearance,
        floor=args.floor,
        keep_out=tuple(args.keep_out),
        ignore_missing_meshes=args.ignore_missing_meshes,
        fov_deg=args.fov_deg,
        range_m=args.range_m,
        facing_deg=args.facing_deg,
    )


def run(args: argparse.Namespace) -> int:
    if several_tips(args):  # --tip given more than once: a tree (cli/trees.py)
        from urdfcal.cli.trees import run_plan as run_tree_plan

        return run_tree_plan(args)
    if isinstance(args.sigma_mm, tuple) and args.kind == "pixels":
        raise UrdfcalError(THREE_SIGMAS)
    if args.kind == "pixels":
        return run_plan(args, robot_from_args(args))
    check_not_pixel_plan(args)
    options = _options(args).checked(
        check=args.check is not None, observer=args.observer is not None
    )
    if args.check is not None:
        if args.output is not None:
            raise UrdfcalError("--check writes nothing: drop -o (or drop --check to plan)")
        robot = robot_from_args(args, csv=False)
        with Progress("check", quiet=args.quiet) as progress:
            checked = check_poses(robot, args.check, options, progress=progress.advance)
        if not args.quiet:
            for line in checked.summary():
                print(line)
        print_warnings(checked.collision.warnings, args.quiet)
        return 0
    if args.output is None:
        what = " (or --check FILE)" if options.kind == "tracker" else ""
        raise UrdfcalError(f"give -o POSES.csv, the configurations file to write{what}")
    options.check_ranges()
    robot = robot_from_args(args)
    check_output_path(args.output, inputs=[args.urdf, *options.input_files()], force=args.force)
    with Progress("plan", quiet=args.quiet) as progress:
        planned = plan_poses(robot, options, progress=progress)
    planned.write(args.output, force=args.force)
    if not args.quiet:
        for line in planned.summary(args.output):
            print(line)
        for note in planned.plan.notes if options.kind != "tracker" else ():
            print(f"note: {note}")
    print_warnings(planned.warnings, args.quiet)
    return 0
