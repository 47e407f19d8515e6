"""``urdfcal check robot.urdf data.csv``: how well a URDF predicts the measurements.

The work is :func:`urdfcal.check` (:mod:`urdfcal.checking`); this module parses the flags
and prints the residual tables.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from urdfcal.cli.common import (
    add_chain_options,
    add_observer_option,
    add_pose_of_option,
    add_unit_options,
    file_name,
    measurements_from_args,
    robot_from_args,
    several_tips,
)
from urdfcal.output import check_output_path
from urdfcal.report.compare import RowResiduals, residual_summaries

SPLITS = ("all", "train", "test")


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "check",
        help="residuals of any URDF against measurements (pytorch-kinematics FK)",
        description="Predict the measured tip poses or positions with a URDF (forward "
        "kinematics by pytorch-kinematics) and print the residuals: position (mm) and "
        "orientation (deg) for poses, per target for target data. The base frame is fitted "
        "to the train rows, or taken from a fit report.",
    )
    parser.add_argument("urdf", help="the URDF to check (any: nominal, calibrated, edited)")
    parser.add_argument("data", help="measurements CSV (the format `fit` reads)")
    add_chain_options(parser)
    add_observer_option(parser)
    add_unit_options(parser)
    parser.add_argument(
        "--world-T-base",
        type=file_name,
        metavar="REPORT",
        dest="report",
        help="take world_T_base (and the target offsets, tip_T_measured, or a contact fit's "
        "probe and planes / points) from this "
        "`fit --report` JSON instead of fitting them; its chain's base and tip are the "
        "default --base/--tip",
    )
    parser.add_argument(
        "--rows",
        type=file_name,
        metavar="PATH",
        help="write per-row residuals as CSV (line, split, mm, deg)",
    )
    parser.add_argument(
        "--split",
        choices=SPLITS,
        default="all",
        help="rows to check (default all); a fitted base always uses the train rows",
    )
    parser.add_argument(
        "--group-column",
        metavar="NAME",
        help="a CSV column (e.g. session) whose values get their own residual lines",
    )
    parser.add_argument(
        "--compensation",
        type=file_name,
        metavar="PATH.yaml",
        help="apply this compensation (`fit --compensation`) to the joint readings, with "
        "its world_T_base and target offsets: check its URDF (named in the YAML) with it",
    )
    add_pose_of_option(parser)
    parser.add_argument("--force", action="store_true", help="overwrite an existing --rows file")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if several_tips(args):  # --tip given more than once: a tree (cli/trees.py)
        from urdfcal.cli.trees import run_check

        return run_check(args)
    from urdfcal.checking import check, pose_text, read_reference

    reference = read_reference(args.report, args.compensation)
    base, tip = reference.chain_ends(args.base, args.tip)
    robot = robot_from_args(args, base=base, tip=tip)
    reference.check_robot(robot)
    inputs = [args.urdf, args.data, *reference.input_files()]
    if args.rows:
        check_output_path(args.rows, inputs=inputs, force=args.force)
    data = measurements_from_args(args, robot)
    if data.kind == "pixels":
        from urdfcal.cli.pixels import run_check

        return run_check(args, robot, data)
    result = check(
        robot,
        data,
        reference,
        split=args.split,
        angle_unit=args.angle_unit,
        length_unit=args.length_unit,
    )
    chain = robot.chain
    header = (
        f"check {args.urdf} ({chain.base} -> {chain.tip}, {chain.n} joints; {_fk_source(result)}) "
        f"against {args.data} ({result.data.kind} data"
        + (", world-in-tip: errors in the camera frame" if args.pose_of == "world-in-tip" else "")
        + ")"
    )
    print(header)
    if result.data.contact_kind is not None:
        print(result.source)
    else:
        print(f"world_T_base {result.source}: {pose_text(result.world_T_base)}")
    if reference.compensation is not None:
        c = reference.compensation.compliance
        terms = ", ".join(
            f"{chain.names[j]} {np.degrees(k):.4g} deg/N·m"
            for j, k in zip(c.joints, c.coefficients)
        )
        print(
            f"compensation from {args.compensation}: {terms} (readings turned into the joint "
            "values its URDF sees, q + c (tau(q) - tau_ref))"
        )
    if result.targets is not None:
        for tid, t in zip(result.data.target_ids, result.targets, strict=True):
            xyz = ", ".join(f"{v * 1000:+.4f}" for v in t)
            print(f"  target {tid}: ({xyz}) mm in the {chain.tip} frame")
    print()
    print(format_table(result.residuals))
    groups = result.group_summaries()
    if result.groups is not None:
        print(f"\nper {args.group_column} (all its rows)")
        width = max([12, *map(len, groups)])
        pose = result.residuals.orientation is not None
        for value, stats in groups.items():
            print(
                f"{value:<{width}} {_stats(stats['position_mm'])}"
                + (f" {_stats(stats['orientation_deg'], count=False)}" if pose else "")
            )
    if args.rows:
        result.write_rows(args.rows, force=args.force)
        print(f"\nwrote {args.rows}")
    for warning in result.warnings:  # after success only: a failed run prints its one error line
        print(f"urdfcal: warning: {warning}", file=sys.stderr)
    return 0


def _fk_source(result) -> str:
    """Whose forward kinematics the residuals use, and how far the two readers differ."""
    if result.sampled_rows is None:
        return (
            "FK by pytorch-kinematics, max difference to urdfcal's own FK "
            f"{result.fk_difference:.2g} m"
        )
    return (
        f"FK by urdfcal's own reader, max difference to pytorch-kinematics' FK "
        f"{result.fk_difference:.2g} m on {result.sampled_rows} seeded rows"
    )


def format_table(residuals: RowResiduals) -> str:
    """Summary per split present (train, test) and over all the rows: count, mean / RMS /
    max of the position (mm) and orientation (deg) errors; for target data also per
    target."""
    groups = [(s, residuals.split == s) for s in ("train", "test")]
    groups = [(s, m) for s, m in groups if m.any()]
    if len(groups) != 1:
        groups.append(("all", np.ones(len(residuals.split), dtype=bool)))
    pose = residuals.orientation is not None
    head = f"{'rows':<12} {'count':>6} {'mean mm':>10} {'rms mm':>10} {'max mm':>10}"
    if pose:
        head += f" {'mean deg':>10} {'rms deg':>10} {'max deg':>10}"
    lines = [head]
    per_target: list[str] = []
    per_axis: list[str] = []
    for label, mask in groups:
        stats = residual_summaries(residuals.select(mask))
        lines.append(
            f"{label:<12} {_stats(stats['position_mm'])}"
            + (f" {_stats(stats['orientation_deg'], count=False)}" if pose else "")
        )
        for tid, entry in stats.get("targets_mm", {}).items():
            if entry is not None:  # a target this split never sees has no line
                per_target.append(f"{label + ' ' + tid:<12} {_stats(entry)}")
        for axis in "xyz" if stats.get("camera_mm") else "":
            per_axis.append(f"{label + ' ' + axis:<12} {_stats(stats['camera_mm'][axis])}")
    if per_target:
        what = "target" if residuals.contact is None else residuals.kind
        lines += ["", f"per {what} (mm{', distance' if residuals.contact is not None else ''})"]
        lines += per_target
    if per_axis:
        lines += ["", "marker position error per camera axis, |error| (mm)", *per_axis]
    return "\n".join(lines)


def _stats(entry: dict | None, count: bool = True) -> str:
    if entry is None:
        return (f"{0:>6} " if count else "") + " ".join(f"{'-':>10}" for _ in range(3))
    text = f"{entry['mean']:>10.4f} {entry['rms']:>10.4f} {entry['max']:>10.4f}"
    return f"{entry['count']:>6} {text}" if count else text
