"""``urdfcal diff a.urdf b.urdf``: how far apart two URDFs of the same arm put the tip,
and which joint origins or axes differ."""

from __future__ import annotations

import argparse

from urdfcal.cli.common import (
    add_chain_options,
    document_from_args,
    file_name,
    non_negative_int,
    positive_int,
)
from urdfcal.diffing import diff_urdfs
from urdfcal.model.frames import IDENTITY, read_world_T_base
from urdfcal.output import atomic_write_text, check_output_path, strict_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "diff",
        help="compare two URDFs: tip difference and changed joint origins",
        description="Compare the base->tip chains of two URDFs with the same actuated joints: "
        "the tip difference over random configurations within a's limits (in the base "
        "link's frame, or with --world-T-base in the measurement frame), and the joints whose "
        "origin or axis differ.",
    )
    parser.add_argument("a", help="the first URDF (its joint limits bound the samples)")
    parser.add_argument("b", help="the second URDF")
    add_chain_options(parser)
    parser.add_argument(
        "--samples",
        type=positive_int,
        default=1000,
        metavar="N",
        help="random configurations (default 1000)",
    )
    parser.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of the samples (default 0)"
    )
    parser.add_argument(
        "--world-T-base",
        nargs=2,
        metavar=("A", "B"),
        help="compare the tips in one measurement frame: where a's and b's base links are in "
        "it, each 'identity' or a JSON file with a 4x4 world_T_base (bare, or under "
        "'world_T_base' as in a fit report), e.g. a true robot's frame and its calibration's "
        "report",
    )
    parser.add_argument(
        "--json", type=file_name, metavar="PATH", help="also write the comparison as JSON"
    )
    parser.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    parser.set_defaults(func=run)


def format_comparison(result: dict) -> str:
    """The comparison as a short text: the tip difference and a table of the joints."""
    tipd = result["tip_difference"]
    p, r = tipd["position_mm"], tipd["rotation_deg"]
    chain = result["chain"]
    frame = f"the {chain['base']} frame"
    if result["world_T_base"] is not None:
        frame = "the measurement frame (--world-T-base)"
    lines = [
        f"a: {result['a']}",
        f"b: {result['b']}",
        f"chain {chain['base']} -> {chain['tip']}: {len(chain['joints'])} actuated joints",
        "",
        f"tip of b relative to a over {result['samples']} random configurations within a's "
        f"limits (seed {result['seed']}), in {frame}:",
        f"  position: mean {p['mean']:.6f} mm, max {p['max']:.6f} mm",
        f"  rotation: mean {r['mean']:.6f} deg, max {r['max']:.6f} deg",
        "",
    ]
    joints = result["joints"]
    if not joints:
        lines.append(f"no joint origin or axis differs (tolerance {result['tolerance']:g})")
        return "\n".join(lines)
    lines += [
        "joints that differ (Δ origin in the parent link frame, b minus a; axis in the child "
        "link frame):",
        f"{'joint':<28} {'type':<22} {'Δx mm':>10} {'Δy mm':>10} {'Δz mm':>10} "
        f"{'|Δ| mm':>10} {'Δrot deg':>10} {'Δaxis deg':>10}",
    ]
    for j in joints:
        if j["status"] != "changed":
            kind = (j["a"] or j["b"])["type"]
            lines.append(f"{j['name']:<28} {kind:<22} {j['status']}")
            continue
        ta, tb = j["a"]["type"], j["b"]["type"]
        kind = ta if ta == tb else f"{ta} -> {tb}"
        c = j["change"]
        dx, dy, dz = c["translation_mm"]
        lines.append(
            f"{j['name']:<28} {kind:<22} {dx:>+10.4f} {dy:>+10.4f} {dz:>+10.4f} "
            f"{c['distance_mm']:>10.4f} {c['rotation_deg']:>10.5f} {c['axis_deg']:>10.5f}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    inputs = [args.a, args.b] + [p for p in args.world_T_base or () if p != IDENTITY]
    if args.json:
        check_output_path(args.json, inputs=inputs, force=args.force)
    world_T_bases = None
    if args.world_T_base is not None:
        world_T_bases = tuple(read_world_T_base(p) for p in args.world_T_base)
    a, b = (document_from_args(args, path, strict=False) for path in (args.a, args.b))
    if args.xacro_args and not (a.xacro or b.xacro):
        document_from_args(args, args.a)  # the error: --xacro-arg given for no xacro file
    result = diff_urdfs(
        a,
        b,
        base=args.base,
        tip=args.tip,
        samples=args.samples,
        seed=args.seed,
        world_T_bases=world_T_bases,
    )
    print(format_comparison(result))
    if args.json:
        text = strict_json(result)
        atomic_write_text(args.json, text, inputs=inputs, force=args.force)
        print(f"\nwrote {args.json}")
    return 0
