"""``urdfcal simulate robot.urdf -o data.csv``: synthetic measurements of a random true robot."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from urdfcal import __version__
from urdfcal.cli.common import (
    add_chain_options,
    add_unit_options,
    chain_from_args,
    file_name,
    fraction,
    non_negative,
    non_negative_int,
    positive_int,
)
from urdfcal.errors import OutputError
from urdfcal.export import write_urdf
from urdfcal.measurements import Measurements, read_configurations, write_measurements
from urdfcal.output import atomic_output, atomic_write_text, check_output_path
from urdfcal.simulate import (
    add_point_noise,
    add_pose_noise,
    perturb_robot,
    protocol_configs,
    random_configs,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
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
    add_unit_options(parser, " of the --poses FILE and of the written CSV")
    parser.add_argument(
        "--true-urdf", type=file_name, metavar="PATH", help="also write the true robot's URDF"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    poses = parser.add_mutually_exclusive_group()
    poses.add_argument(
        "--per-joint",
        type=positive_int,
        default=7,
        metavar="K",
        help="the paper's protocol: K poses per joint (default 7)",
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
    parser.add_argument(
        "--noise-deg",
        type=non_negative,
        default=0.0,
        metavar="θ",
        help="U[-θ, θ] on each Z-Y-Z Euler angle of the tool (default 0)",
    )
    parser.add_argument(
        "--noise-mm",
        type=non_negative,
        default=0.0,
        metavar="τ",
        help="U[-τ, τ] on each position coordinate (default 0)",
    )
    parser.add_argument(
        "--offset-mm",
        type=non_negative,
        default=2.0,
        help="true robot: origin offsets up to this per axis (default 2)",
    )
    parser.add_argument(
        "--tilt-deg",
        type=non_negative,
        default=0.5,
        help="true robot: origin rotations (tilts, zero offsets) up to this (default 0.5)",
    )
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
    parser.add_argument("--force", action="store_true", help="overwrite existing outputs")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    chain = chain_from_args(args, csv=True)
    inputs = [args.urdf] + ([args.poses] if args.poses else [])
    out = check_output_path(args.output, inputs=inputs, force=args.force)
    if args.true_urdf:
        if check_output_path(args.true_urdf, inputs=inputs, force=args.force) == out:
            raise OutputError(f"--true-urdf {args.true_urdf} is the -o output: give another path")
    rng = np.random.default_rng(args.seed)
    truth = perturb_robot(chain, rng, offset_mm=args.offset_mm, angle_deg=args.tilt_deg)
    if args.poses:
        q_train = read_configurations(
            args.poses, chain.joints, angle_unit=args.angle_unit, length_unit=args.length_unit
        )
        protocol = f"poses from {Path(args.poses).name}"
    elif args.random:
        q_train = random_configs(chain, args.random, rng, args.margin)
        protocol = f"{args.random} random poses"
    else:
        q_train = protocol_configs(chain, args.per_joint, rng, args.margin)
        protocol = f"{args.per_joint} poses per joint (Shih, Hung & Lin protocol)"
    q = np.concatenate([q_train, random_configs(chain, max(args.test, 0), rng, args.margin)])
    split = np.array(["train"] * len(q_train) + ["test"] * max(args.test, 0))
    world_T_tip = truth.world_T_base @ truth.chain.fk(q)
    comments = [
        f"urdfcal {__version__} simulate {Path(args.urdf).name} "
        f"(chain {chain.base} -> {chain.tip}), seed {args.seed}: {protocol}, "
        f"{args.test} test poses",
        f"noise: U[±{args.noise_deg}] deg on Z-Y-Z Euler angles, U[±{args.noise_mm}] mm per axis",
        "true world_T_base (row-major): "
        + " ".join(repr(float(v)) for v in truth.world_T_base.reshape(-1)),
    ]
    poses = points = None
    target_ids: tuple[str, ...] = ("tip",)
    if args.targets:
        offsets = rng.uniform(-0.1, 0.1, size=(args.targets, 3))
        target_ids = tuple(str(k + 1) for k in range(args.targets))
        points = (
            np.einsum("nij,kj->nki", world_T_tip[:, :3, :3], offsets) + world_T_tip[:, None, :3, 3]
        )
        points = add_point_noise(points, rng, args.noise_mm)
        comments.append(
            "true target offsets in the tip frame (m): "
            + "; ".join(
                f"{i}: " + " ".join(repr(float(v)) for v in o)
                for i, o in zip(target_ids, offsets, strict=True)
            )
        )
    elif args.position_only:
        points = add_point_noise(world_T_tip[:, None, :3, 3], rng, args.noise_mm)
    else:
        poses = add_pose_noise(world_T_tip, rng, args.noise_deg, args.noise_mm)
    data = Measurements.of_rows(
        chain.joints,
        q,
        poses=poses,
        points=points,
        target_ids=target_ids,
        split=split,
        path=str(out),
    )
    if (args.angle_unit, args.length_unit) != ("rad", "m"):
        comments.append(
            f"units: revolute joints in {args.angle_unit}, prismatic joints and positions in "
            f"{args.length_unit} (fit --angle-unit {args.angle_unit} --length-unit "
            f"{args.length_unit})"
        )
    text = write_measurements(
        out, data, comments=comments, angle_unit=args.angle_unit, length_unit=args.length_unit
    )
    if not args.true_urdf:
        atomic_write_text(out, text, inputs=inputs, force=args.force)
    else:  # both complete before either is renamed into place
        with atomic_output(out, inputs=inputs, force=args.force) as tmp:
            try:
                tmp.write_text(text, encoding="utf-8", newline="")
            except OSError as err:
                raise OutputError(f"cannot write {args.output}: {err.strerror}") from err
            write_urdf(
                chain.document,
                args.true_urdf,
                origins=truth.origins,
                force=args.force,
                comment=f"true robot simulated by urdfcal {__version__} from "
                f"{Path(args.urdf).name}, seed {args.seed}",
            )
    print(f"wrote {out} ({len(q_train)} train + {args.test} test rows, {data.kind} data)")
    if args.true_urdf:
        print(f"wrote {args.true_urdf} (the true robot)")
    return 0
