"""``urdfcal plan robot.urdf -o poses.csv``: the joint configurations to measure."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from urdfcal import __version__, threads
from urdfcal.cli.common import (
    add_chain_options,
    chain_from_args,
    file_name,
    fraction,
    positive,
    positive_int,
)
from urdfcal.errors import UrdfcalError
from urdfcal.output import atomic_write_text, check_output_path
from urdfcal.plan import Plan, format_configurations, plan_d_optimal, plan_per_joint
from urdfcal.progress import Progress


def add_parser(sub: argparse._SubParsersAction) -> None:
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
        "-o", "--output", type=file_name, required=True, help="configurations CSV to write"
    )
    add_chain_options(parser)
    poses = parser.add_mutually_exclusive_group()
    poses.add_argument(
        "--per-joint",
        type=positive_int,
        default=7,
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
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--sigma-mm",
        type=positive,
        default=0.1,
        metavar="S",
        help="measurement noise std of each position coordinate, mm (default 0.1)",
    )
    parser.add_argument(
        "--sigma-deg",
        type=positive,
        default=0.05,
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
    parser.add_argument("--force", action="store_true", help="overwrite an existing output")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.candidates is not None and args.random is None:
        raise UrdfcalError(
            "--candidates is for --random N: the per-joint protocol draws no candidates"
        )
    if args.margin >= 0.5:
        raise UrdfcalError(
            f"--margin {args.margin:g} leaves no room between the limits: give less than 0.5"
        )
    chain = chain_from_args(args)
    out = check_output_path(args.output, inputs=[args.urdf], force=args.force)
    rng = np.random.default_rng(args.seed)
    pose = not args.position_only
    noise = dict(sigma_mm=args.sigma_mm, sigma_deg=args.sigma_deg)
    if args.random is not None:
        pool = args.candidates or max(2000, 20 * args.random)  # plan_d_optimal's default
        threads.allow(pool * (6 if pose else 3) * (4 * chain.n + 6))
        with Progress("plan", quiet=args.quiet) as progress:
            plan = plan_d_optimal(
                chain,
                args.random,
                rng,
                candidates=args.candidates,
                margin=args.margin,
                pose=pose,
                progress=progress,
                **noise,
            )
    else:
        plan = plan_per_joint(chain, args.per_joint, rng, margin=args.margin, pose=pose, **noise)
    comments = _comments(args, chain, plan)
    text = format_configurations(
        plan.q,
        chain,
        comments=comments,
        angle_unit=args.angle_unit,
        length_unit=args.length_unit,
    )
    atomic_write_text(out, text, inputs=[args.urdf], force=args.force)
    if not args.quiet:
        for line in _summary(args, plan):
            print(line)
    for warning in plan.warnings:  # after success only
        print(f"urdfcal: warning: {warning}", file=sys.stderr)
    return 0


def _what(plan: Plan, ascii: bool) -> str:
    """How the poses were chosen, in a few words."""
    if plan.protocol == "per-joint":
        return (
            f"{len(plan.q)} poses, the per-joint protocol of Shih, Hung & Lin (1995): "
            f"{plan.blocks} per joint, joint 1's block first"
        )
    kind = "full poses" if plan.pose else "positions"
    return (
        f"{len(plan.q)} poses, D-optimal for {kind} from {plan.candidates} random candidates "
        f"(greedy, then {plan.passes} exchange pass{'es' if plan.passes != 1 else ''} with "
        f"{plan.exchanges} swap{'s' if plan.exchanges != 1 else ''})"
    )


def _information(plan: Plan, ascii: bool) -> str:
    kind = "full poses" if plan.pose else "positions"
    det = "log det(J^T J)" if ascii else "log det(JᵀJ)"
    text = f"minimal set: {plan.n_parameters} parameters ({kind})"
    if plan.rank < plan.n_parameters:
        text += f", {plan.rank} combinations of them determinable"
    text += f"; {det} {plan.log_det:.1f}"
    if plan.random_log_det is not None:
        text += f" ({len(plan.q)} random poses: {plan.random_log_det:.1f})"
    return text + f"; condition {plan.condition:.3g}"


def _note(plan: Plan) -> str:
    return "for the least-squares fit" if plan.protocol == "per-joint" else ""


def _comments(args: argparse.Namespace, chain, plan: Plan) -> list[str]:
    units = f"revolute joints in {args.angle_unit}, prismatic joints in {args.length_unit}"
    lines = [
        f"urdfcal {__version__} plan {Path(args.urdf).name} (chain {chain.base} -> "
        f"{chain.tip}), seed {args.seed}: joint configurations to measure, in this order",
        _what(plan, ascii=True),
        f"within the joint limits less {args.margin:g} of each range",
        _information(plan, ascii=True),
        plan.accuracy.describe(ascii=True, note=_note(plan)),
        f"columns: {units}",
    ]
    if plan.protocol == "per-joint":
        lines.insert(
            2,
            "in block i the joints before i stay at one home configuration, joint i moves "
            "over its range, the later joints are random",
        )
    return lines


def _summary(args: argparse.Namespace, plan: Plan) -> list[str]:
    return [
        f"wrote {args.output}: {_what(plan, ascii=False)}",
        _information(plan, ascii=False),
        plan.accuracy.describe(note=_note(plan)),
    ]
