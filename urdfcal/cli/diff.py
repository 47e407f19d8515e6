"""``urdfcal diff a.urdf b.urdf``: how far apart two URDFs of the same arm put the tip,
and which joint origins or axes differ."""

from __future__ import annotations

import argparse

import numpy as np

from urdfcal.chain import load_chain
from urdfcal.cli.common import add_chain_options, document_from_args, file_name, positive_int
from urdfcal.compare import (
    ORIGIN_TOLERANCE,
    JointDifference,
    JointOrigin,
    check_same_joints,
    origin_differences,
    tip_difference,
)
from urdfcal.export import origin_from_transform
from urdfcal.frames import IDENTITY, read_world_T_base
from urdfcal.output import atomic_write_text, check_output_path, strict_json
from urdfcal.simulate import random_configs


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
    parser.add_argument("--seed", type=int, default=0, help="seed of the samples (default 0)")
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


def compare_urdfs(
    a,
    b,
    *,
    base=None,
    tip=None,
    samples: int = 1000,
    seed: int = 0,
    world_T_bases: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """The comparison as a JSON-ready dict (lengths in mm, angles in deg): ``chain``,
    ``samples``, ``seed``, ``world_T_base`` ({a, b}: the 4x4 lists of ``world_T_bases``, the
    base links' poses (m) in the frame of the tip difference, or null: the base link's
    frame), ``tip_difference`` ({position_mm, rotation_deg}: {mean, rms, max}) and
    ``joints`` (one entry per differing joint; see :func:`joint_entry`)."""
    chain_a = load_chain(a, base=base, tip=tip)
    chain_b = load_chain(b, base=chain_a.base, tip=chain_a.tip)
    check_same_joints(chain_a, chain_b, str(chain_a.path), str(chain_b.path))
    q = random_configs(chain_a, samples, np.random.default_rng(seed), margin=0.0)
    position, rotation = tip_difference(chain_a, chain_b, q, world_T_bases)
    return {
        "a": str(chain_a.path),
        "b": str(chain_b.path),
        "chain": {"base": chain_a.base, "tip": chain_a.tip, "joints": chain_a.names},
        "samples": samples,
        "seed": seed,
        "world_T_base": None
        if world_T_bases is None
        else {"a": world_T_bases[0].tolist(), "b": world_T_bases[1].tolist()},
        "tip_difference": {
            "position_mm": _stats(position * 1000.0),
            "rotation_deg": _stats(np.degrees(rotation)),
        },
        "tolerance": ORIGIN_TOLERANCE,
        "joints": [joint_entry(d) for d in origin_differences(chain_a, chain_b)],
    }


def _stats(values: np.ndarray) -> dict:
    return {
        "mean": float(np.mean(values)),
        "rms": float(np.sqrt(np.mean(values**2))),
        "max": float(np.max(values)),
    }


def joint_entry(d: JointDifference) -> dict:
    """One differing joint: name, status, types, a's and b's origin and axis, and the change
    (translation_mm (3,) in the parent frame and its norm, rotation_deg, axis_deg)."""
    entry = {
        "name": d.name,
        "status": d.status,
        "a": _origin(d.a),
        "b": _origin(d.b),
    }
    if d.status == "changed":
        entry["change"] = {
            "translation_mm": (d.translation * 1000.0).tolist(),
            "distance_mm": float(np.linalg.norm(d.translation) * 1000.0),
            "rotation_deg": float(np.degrees(d.rotation)),
            "axis_deg": float(np.degrees(d.axis_angle)),
        }
    return entry


def _origin(j: JointOrigin | None) -> dict | None:
    if j is None:
        return None
    xyz, rpy = origin_from_transform(j.origin)
    return {
        "type": j.type,
        "xyz": (xyz + 0.0).tolist(),  # + 0.0: no -0.0 in the JSON
        "rpy": (rpy + 0.0).tolist(),
        "axis": None if j.axis is None else j.axis.tolist(),
    }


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
    result = compare_urdfs(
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
