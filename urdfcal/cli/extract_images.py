"""``urdfcal extract robot.urdf IMAGES_DIR --joints joints.csv --board SPEC -o corners.csv``
and ``urdfcal extract robot.urdf BAG --image-topic TOPIC --board SPEC -o corners.csv``:
board corners in camera images (the options ``extract`` adds, and their run)."""

from __future__ import annotations

import argparse
import dataclasses
import os
from typing import Any

from urdfcal import __version__
from urdfcal.cli.common import chain_from_args, fraction, non_negative, print_warnings
from urdfcal.data.detect import Limits
from urdfcal.data.extract import Thresholds
from urdfcal.data.images import extract_corners, rejected_text
from urdfcal.errors import ImageError
from urdfcal.output import atomic_write_text, check_output_path
from urdfcal.progress import Progress


def recording_inputs(recording: str) -> list[str]:
    """The recording and, for a file of a ROS 2 bag folder (its metadata.yaml or a storage
    file), that folder: outputs may be written in none of them."""
    folder = os.path.dirname(os.path.abspath(recording))
    inside_bag = os.path.isfile(recording) and os.path.isfile(os.path.join(folder, "metadata.yaml"))
    return [recording, folder] if inside_bag else [recording]


def add_image_options(parser: argparse.ArgumentParser, source: Any) -> None:
    """``--board``, ``--joints``, ``--image-topic`` (in the measurement ``source`` group),
    ``--min-fraction`` and ``--min-sharpness``."""
    source.add_argument(
        "--image-topic",
        metavar="TOPIC",
        help="camera images in the bag (sensor_msgs/Image or CompressedImage), with --board",
    )
    parser.add_argument(
        "--board",
        metavar="SPEC",
        help="the calibration board seen in the images: charuco:7x5:0.04:0.03:DICT_5X5_100, "
        "checkerboard:9x6:0.03, arucogrid:4x3:0.05:0.01:DICT_4X4_50, aruco:ID:0.1:DICT, or a "
        "board YAML file",
    )
    parser.add_argument(
        "--joints",
        metavar="CSV",
        help="for a folder of images: the joints CSV (an image column of file names and one "
        "column per chain joint)",
    )
    parser.add_argument(
        "--min-fraction",
        type=fraction,
        default=Limits.min_fraction,
        metavar="F",
        help="reject an image where less than F of the board's corners (grid: markers) are "
        f"found (default {Limits.min_fraction})",
    )
    parser.add_argument(
        "--min-sharpness",
        type=non_negative,
        default=Limits.min_sharpness,
        metavar="V",
        help="reject an image whose sharpness over the board (the variance of the Laplacian "
        "less the noise's share, over the grey levels' variance) is below V (default "
        f"{Limits.min_sharpness:g}, about 2 px of blur; 0 keeps every image)",
    )


def uses_images(args: argparse.Namespace) -> bool:
    """Whether the command line asks for board corners (any of the image options), or for
    no measurement at all (then :func:`run_images` says what to give)."""
    measured = args.pose_topic or args.point_topic or args.tf
    return bool(args.board or args.joints or args.image_topic or not measured)


def plateau_thresholds(args: argparse.Namespace) -> Thresholds:
    """The plateau options of ``extract`` (``--still-rad``, ``--still-m``, ``--still-s``,
    ``--trim-s``, ``--lag``); the measurement's own steadiness keeps its default."""
    return Thresholds(
        still_rad=args.still_rad,
        still_m=args.still_m,
        still_s=args.still_s,
        trim_s=args.trim_s,
        lag_s=args.lag,
    )


def run_images(args: argparse.Namespace) -> int:
    """Detect the board in the folder's or bag's images and write the corners CSV."""
    if not args.board:
        if args.joints or args.image_topic:
            raise ImageError("--joints and --image-topic need --board SPEC (the board seen)")
        raise ImageError(
            "give what measures the robot: --pose-topic, --point-topic or --tf, or --board "
            "SPEC with --joints CSV (a folder of images) or --image-topic (a bag)"
        )
    if args.pose_topic or args.point_topic or args.tf or args.allow_partial:
        raise ImageError(
            "--board reads board corners: leave out --pose-topic, --point-topic, --tf and "
            "--allow-partial"
        )
    chain = chain_from_args(args)
    inputs = [args.urdf, *recording_inputs(args.recording), *([args.joints] if args.joints else [])]
    check_output_path(args.output, inputs=inputs, force=args.force)
    thresholds = plateau_thresholds(args)
    with Progress(f"reading {args.recording}", quiet=args.quiet) as progress:
        result = extract_corners(
            chain,
            args.recording,
            args.board,
            joints_csv=args.joints,
            image_topic=args.image_topic,
            joints_topic=args.joints_topic,
            limits=Limits(min_fraction=args.min_fraction, min_sharpness=args.min_sharpness),
            thresholds=thresholds,
            split_every=args.split_every,
            test_fraction=args.test_fraction,
            seed=args.seed,
            progress=progress.advance,
        )
    comments = [f"urdfcal {__version__} extract {args.urdf} {args.recording}", *result.comments]
    result = dataclasses.replace(result, comments=comments)
    atomic_write_text(args.output, result.csv_text(), inputs=inputs, force=args.force)
    counts = result.counts
    if not args.quiet:
        print(
            f"wrote {args.output}: {len(result.corners.corner)} corners from "
            f"{counts['accepted']} of {counts['images']} images (board {result.corners.board.spec})"
        )
    if counts["accepted"] < counts["images"]:
        rejected = counts["images"] - counts["accepted"]
        print_warnings([f"{rejected} image(s) rejected: {rejected_text(counts)}"], args.quiet)
    return 0
