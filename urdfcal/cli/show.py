"""``urdfcal show robot.urdf``: the chain and its CPC parameters."""

from __future__ import annotations

import argparse

import numpy as np

from urdfcal.cli.common import add_chain_options, chain_from_args
from urdfcal.cpc import CpcModel


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "show",
        help="print the chain and its CPC parameters",
        description="Print the base→tip chain: joints, types, signs and CPC parameters.",
    )
    parser.add_argument("urdf", help="the robot's URDF")
    add_chain_options(parser)
    parser.set_defaults(func=run)


def format_chain(chain, model: CpcModel) -> str:
    """A readable table: per joint its type, sign, URDF axis, the next axis direction b seen
    from its joint frame, and the offset t of the next frame (mm)."""
    rows = [
        f"chain {chain.base} -> {chain.tip}: {chain.n} actuated joints "
        f"({''.join('P' if j.prismatic else 'R' for j in chain.joints)})",
        "",
        f"{'joint':<24} {'type':<10} {'sign':>4}  {'URDF axis':<27} {'b (next axis)':<27} "
        f"{'t (mm)':<30} fixed joints folded in",
    ]
    next_names = list(model.joint_names[1:]) + [chain.tip]
    for i, joint in enumerate(chain.joints):
        V = model.links[i]
        b = V[:3, 2]
        t = V[:3, 3] * 1000.0
        kind = "continuous" if joint.continuous else joint.type
        rows.append(
            f"{joint.name:<24} {kind:<10} {int(model.signs[i]):>+4d}  {_vec(joint.axis):<27} "
            f"{_vec(b):<27} {_vec(t, 2):<30} {', '.join(joint.fixed_before) or '-'}"
        )
    rows.append(
        f"{'(tool)':<24} {'fixed':<10} {'':>4}  {'':<27} {'':<27} {'':<30} "
        f"{', '.join(chain.tool_joints) or '- (tip is the last joint child)'}"
    )
    rows += [
        "",
        "b: the z axis of the next joint frame (last row: the tip frame) in this joint's "
        f"frame; t: the origin of that frame (mm). next frames: {', '.join(next_names)}",
    ]
    return "\n".join(rows)


def _vec(v: np.ndarray, digits: int = 4) -> str:
    return "(" + ", ".join(f"{x:+.{digits}f}" for x in v) + ")"


def run(args: argparse.Namespace) -> int:
    chain = chain_from_args(args)
    print(format_chain(chain, CpcModel.from_chain(chain)))
    return 0
