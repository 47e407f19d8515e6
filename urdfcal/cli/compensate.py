"""``urdfcal compensate comp.yaml IN.csv -o OUT.csv``: apply a compensation to joint values."""

from __future__ import annotations

import argparse
import sys

from urdfcal.cli.common import add_unit_options, file_name
from urdfcal.output import atomic_write_text, check_output_path
from urdfcal.robot.apply_compensation import compensate_csv
from urdfcal.robot.compensation import DIRECTIONS, read_compensation


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "compensate",
        help="apply a compliance compensation (fit --compensation) to the joint columns of a CSV",
        description="Rewrite the compliant joints' columns of a CSV (the measurements CSV, or "
        "any CSV with one column per joint) with a compensation written by `fit "
        "--compensation`; every other column, comment and line is copied unchanged.",
    )
    parser.add_argument("compensation", help="the compensation YAML (fit --compensation)")
    parser.add_argument("data", help="CSV with a column per joint, named as in the URDF")
    parser.add_argument("-o", "--output", required=True, type=file_name, help="the CSV to write")
    parser.add_argument(
        "--direction",
        choices=DIRECTIONS,
        required=True,
        help="reading-to-true: encoder readings to the joint values the compensation's URDF "
        "sees; plan-to-command: planned joint values to the commands that land there once "
        "the arm deflects",
    )
    add_unit_options(parser, " (read and written)")
    parser.add_argument("--force", action="store_true", help="overwrite an existing output")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    inputs = [args.compensation, args.data]
    check_output_path(args.output, inputs=inputs, force=args.force)
    compensation = read_compensation(args.compensation)
    text, rows, warnings = compensate_csv(
        args.data,
        compensation,
        args.direction,
        angle_unit=args.angle_unit,
        length_unit=args.length_unit,
    )
    atomic_write_text(args.output, text, inputs=inputs, force=args.force)
    for warning in warnings:
        print(f"urdfcal: warning: {warning}", file=sys.stderr)
    if not args.quiet:
        names = compensation.names
        joints = ", ".join(names[j] for j in compensation.compliance.joints)
        print(f"{args.direction}: {rows} row(s), joints {joints}; wrote {args.output}")
    return 0
