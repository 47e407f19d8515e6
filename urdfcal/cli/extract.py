"""``urdfcal extract robot.urdf RECORDING -o data.csv``: measurement rows from a ROS bag."""

from __future__ import annotations

import argparse
import dataclasses
import math

from urdfcal import __version__
from urdfcal.cli.common import (
    add_chain_options,
    add_quiet_option,
    chain_from_args,
    file_name,
    fraction,
    non_negative,
    non_negative_int,
    positive,
    positive_int,
    print_warnings,
)
from urdfcal.cli.extract_images import (
    add_image_options,
    plateau_thresholds,
    recording_inputs,
    run_images,
    uses_images,
)
from urdfcal.data.extract import Thresholds, extract, messages_text, skipped_text
from urdfcal.data.topics import Source
from urdfcal.data.writer import write_measurements
from urdfcal.output import atomic_write_text, check_output_path
from urdfcal.progress import Progress


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "extract",
        help="make a measurements CSV from a ROS 1 or ROS 2 recording or camera images",
        description="Find the static plateaus of the chain's joints in a ROS 1 bag or ROS 2 "
        "bag (sqlite3, MCAP) and write one row per plateau: the joints and the measurement "
        "averaged over it. With --board: the board corners seen in a folder of images "
        "(--joints) or a bag's --image-topic, one row per corner.",
    )
    _add_inputs(parser)
    _add_source(parser)
    _add_thresholds(parser)
    _add_split(parser)
    add_quiet_option(parser)
    parser.set_defaults(func=run)


def _add_inputs(parser: argparse.ArgumentParser) -> None:
    """The URDF, the recording, the output, the chain and the joints topic."""
    parser.add_argument("urdf", help="the robot's URDF (names the chain's joints)")
    parser.add_argument(
        "recording",
        help="a ROS 1 .bag file or a ROS 2 bag folder, or a folder of images (with --joints)",
    )
    parser.add_argument(
        "-o", "--output", type=file_name, required=True, help="measurements CSV to write"
    )
    parser.add_argument("--force", action="store_true", help="overwrite an existing output")
    add_chain_options(parser)
    parser.add_argument(
        "--joints-topic",
        default="/joint_states",
        metavar="TOPIC",
        help="sensor_msgs/JointState topic (default /joint_states)",
    )


def _add_source(parser: argparse.ArgumentParser) -> None:
    """What measures the robot: a pose topic, point topics or a tf frame pair (one), or a
    board seen in camera images (:mod:`urdfcal.cli.extract_images`)."""
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--pose-topic",
        metavar="TOPIC",
        help="measured tip pose (PoseStamped, PoseWithCovarianceStamped, TransformStamped, "
        "Odometry)",
    )
    source.add_argument(
        "--point-topic",
        action="append",
        type=_point_topic,
        metavar="ID=TOPIC",
        help="measured target ID on the tip link (PointStamped; repeatable: x_ID columns)",
    )
    source.add_argument(
        "--tf",
        type=_frame_pair,
        metavar="PARENT:CHILD",
        help="measured frame pair, looked up through /tf and /tf_static",
    )
    add_image_options(parser, source)


def _add_thresholds(parser: argparse.ArgumentParser) -> None:
    """The plateau thresholds (rad, m, s, mm) and the measurement clock's lag (s)."""
    parser.add_argument(
        "--still-rad",
        type=positive,
        default=Thresholds.still_rad,
        metavar="R",
        help=f"revolute joints move less than R rad in a plateau (default {Thresholds.still_rad})",
    )
    parser.add_argument(
        "--still-m",
        type=positive,
        default=Thresholds.still_m,
        metavar="M",
        help=f"prismatic joints move less than M m in a plateau (default {Thresholds.still_m})",
    )
    parser.add_argument(
        "--still-s",
        type=positive,
        default=Thresholds.still_s,
        metavar="S",
        help=f"... over windows of S seconds, the shortest plateau (default {Thresholds.still_s})",
    )
    parser.add_argument(
        "--trim-s",
        type=non_negative,
        default=Thresholds.trim_s,
        metavar="S",
        help=f"average a plateau without S seconds at each end (default {Thresholds.trim_s})",
    )
    parser.add_argument(
        "--lag",
        type=_seconds,
        default=0.0,
        metavar="S",
        help="the measurement clock is S seconds ahead of the robot's (default 0)",
    )
    parser.add_argument(
        "--still-mm",
        type=positive,
        default=Thresholds.still_mm,
        metavar="MM",
        help="skip a plateau whose measured position moves more than MM from its mean "
        f"(default {Thresholds.still_mm})",
    )


def _add_split(parser: argparse.ArgumentParser) -> None:
    """The train/test split of the rows and --allow-partial."""
    split = parser.add_mutually_exclusive_group()
    split.add_argument(
        "--split-every", type=positive_int, metavar="K", help="make every K-th row split=test"
    )
    split.add_argument(
        "--test-fraction",
        type=fraction,
        metavar="F",
        help="make a seeded random fraction F of the rows split=test",
    )
    parser.add_argument(
        "--seed",
        type=non_negative_int,
        default=0,
        help="seed for --test-fraction, an integer >= 0 (default 0)",
    )
    parser.add_argument(
        "--allow-partial",
        action="store_true",
        help="use a damaged or truncated recording's readable messages (warns with the counts) "
        "instead of stopping",
    )


def run(args: argparse.Namespace) -> int:
    if uses_images(args):
        return run_images(args)
    chain = chain_from_args(args)
    inputs = [args.urdf, *recording_inputs(args.recording)]
    check_output_path(args.output, inputs=inputs, force=args.force)
    source = Source(
        pose_topic=args.pose_topic, point_topics=tuple(args.point_topic or ()), tf=args.tf
    )
    thresholds = dataclasses.replace(plateau_thresholds(args), still_mm=args.still_mm)
    with Progress(f"reading {args.recording}", quiet=args.quiet) as progress:
        result = extract(
            chain,
            args.recording,
            source,
            joints_topic=args.joints_topic,
            thresholds=thresholds,
            split_every=args.split_every,
            test_fraction=args.test_fraction,
            seed=args.seed,
            progress=progress.advance,
            allow_partial=args.allow_partial,
        )
    comments = [f"urdfcal {__version__} extract {args.urdf} {args.recording}", *result.comments]
    text = write_measurements(args.output, result.data, comments=comments)
    atomic_write_text(args.output, text, inputs=inputs, force=args.force)
    counts = result.counts
    warnings = [f"PARTIAL RECORDING: {result.partial}"] if result.partial else []
    if result.skipped:
        total = sum(result.skipped.values())
        warnings.append(f"{total} message(s) skipped: {messages_text(result.skipped)}")
    print_warnings(warnings, args.quiet)  # the CSV's comments keep them under --quiet too
    if not args.quiet:
        print(
            f"wrote {args.output}: {counts['rows']} rows ({result.data.kind} data) from "
            f"{counts['plateaus']} plateaus"
        )
    if counts["rows"] < counts["plateaus"]:
        skipped = counts["plateaus"] - counts["rows"]
        print_warnings([f"{skipped} plateau(s) skipped: {skipped_text(counts)}"], args.quiet)
    return 0


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def _point_topic(text: str) -> tuple[str, str]:
    target, sep, topic = text.partition("=")
    if not sep or not target or not topic or any(c in target for c in ",;"):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not ID=TOPIC (e.g. 1=/mocap/marker1; an ID without ',' or ';')"
        )
    return target, topic


def _frame_pair(text: str) -> tuple[str, str]:
    parent, sep, child = text.partition(":")
    if not sep or not parent or not child:
        raise argparse.ArgumentTypeError(f"{text!r} is not PARENT:CHILD (e.g. world:marker)")
    return parent.lstrip("/"), child.lstrip("/")
