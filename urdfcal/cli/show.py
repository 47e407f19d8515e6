"""``urdfcal show robot.urdf``: the chain and its CPC parameters."""

from __future__ import annotations

import argparse

from urdfcal.cli.common import add_chain_options, robot_from_args


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "show",
        help="print the chain and its CPC parameters",
        description="Print the base→tip chain: joints, types, signs and CPC parameters.",
    )
    parser.add_argument("urdf", help="the robot's URDF")
    add_chain_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    print(robot_from_args(args, csv=False).describe())
    return 0
