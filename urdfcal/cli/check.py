"""``urdfcal check robot.urdf data.csv``: how well a URDF predicts the measurements.

The forward kinematics come from pytorch-kinematics (:mod:`urdfcal.torch_fk`), a reader
independent of the one ``fit`` uses, so ``check`` can vouch for any URDF: a calibrated
one, a hand-edited one, a vendor's. The base frame is fitted to the train rows, freeing
what ``fit``'s nominal fit frees (the SVD fit for poses; for positions Kabsch then least
squares with the target offsets, or the measured point of plain x, y, z data, in the tip
frame), or taken from a fit report (``--world-T-base report.json``, which also gives the
target offsets). So ``check`` on the nominal URDF reproduces the report's ``nominal``
residuals, and on the calibrated URDF with ``--world-T-base`` its ``calibrated`` ones.
Plane and point contact rows are scored by the probe point's distance to its plane or
point, with the report's probe and planes / points (refitted to the train rows, the probe
at the tip link origin, without a report).
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.chain import load_chain
from urdfcal.cli.common import (
    add_chain_options,
    add_pose_of_option,
    add_unit_options,
    document_from_args,
    file_name,
)
from urdfcal.compare import (
    ReportError,
    RowResiduals,
    read_base_report,
    residual_summaries,
    row_residuals,
)
from urdfcal.errors import MeasurementError
from urdfcal.identify.registration import (
    base_and_targets_from_points,
    base_from_tip_points,
    base_from_tip_poses,
)
from urdfcal.measurements import check_column_names, read_measurements
from urdfcal.output import atomic_write_text, check_output_path
from urdfcal.ranges import format_excess, outside_train_ranges

SPLITS = ("all", "train", "test")
#: urdfcal's own FK and pytorch-kinematics' may differ by rounding only (m).
FK_AGREEMENT = 1e-9
#: Rows per block of that comparison.
CROSS_CHECK_ROWS = 65536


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
    from urdfcal.torch_fk import torch_fk  # imports torch (~2 s): only when checking

    compensation = None
    if args.compensation:
        from urdfcal.compensation import read_compensation

        if args.report:
            raise ReportError(
                "--compensation carries the world_T_base of its own fit: leave --world-T-base out"
            )
        compensation = read_compensation(args.compensation)
        report = compensation.base_report()
    else:
        report = read_base_report(args.report) if args.report else None
    base, tip = _chain_ends(args, report)
    chain = load_chain(document_from_args(args), base=base, tip=tip)
    check_column_names(chain.names, chain.path.name)
    if compensation is not None:
        compensation.check_chain(chain)
    if report is not None:
        report.check_joints(chain.names)
    inputs = [args.urdf, args.data] + [p for p in (args.report, args.compensation) if p]
    if args.rows:
        check_output_path(args.rows, inputs=inputs, force=args.force)
    data, warnings = read_measurements(
        args.data,
        chain.joints,
        angle_unit=args.angle_unit,
        length_unit=args.length_unit,
        group_column=args.group_column,
        pose_of=args.pose_of,
    )
    q = data.q
    if compensation is not None:
        if data.contact_kind is not None:
            raise ReportError(
                f"{args.compensation}: a compensation comes from a tracker fit; these are "
                f"{data.kind} contact data"
            )
        q = compensation.compliance.deflect(q)
        if not _same_file(args.urdf, compensation.urdf):
            warnings.append(
                f"{args.urdf} is not the URDF of {args.compensation} ({compensation.urdf.name}),"
                " whose geometry was fitted with the term"
            )

    base_T_tip = torch_fk(chain.document, chain.base, chain.tip, q)
    cross_check = _largest_difference(base_T_tip, chain, q)
    if cross_check > FK_AGREEMENT:
        warnings.append(
            f"pytorch-kinematics and urdfcal's URDF reader disagree by {cross_check:.3g} m on "
            "this chain (please report it); the residuals use pytorch-kinematics"
        )
    if data.contact_kind is not None:
        data, geometry, source, more = _contact_geometry(data, report, base_T_tip, args)
        warnings += more
        residuals = contact_residuals(data, geometry, base_T_tip)
        world_T_base, targets = np.eye(4), None
    elif report is not None:
        world_T_base = report.world_T_base
        targets = report.target_offsets(data.target_ids, data.kind)
        source = f"from {args.report or args.compensation}"
        if report.tip_T_measured is not None:  # the measured frame of an `estimate` fit
            base_T_tip = base_T_tip @ report.tip_T_measured
            source += f" (with its tip_T_measured: {_pose_text(report.tip_T_measured)})"
    else:
        data, dropped = data.trained_targets()
        if dropped:
            warnings.append(
                f"target(s) {', '.join(dropped)} never seen in a train row: their offsets "
                "cannot be fitted, so they are left out"
            )
        world_T_base, targets, source = _fit_base(data, base_T_tip)
    if data.contact_kind is None:
        residuals = row_residuals(data, world_T_base, base_T_tip, targets)
    groups, checked = data.groups, data.q
    if args.split != "all":
        chosen = residuals.split == args.split
        if not chosen.any():
            raise MeasurementError(f"{args.data}: no {args.split} rows (see its split column)")
        residuals = residuals.select(chosen)
        groups = None if groups is None else groups[chosen]
        checked = checked[chosen]
    if report is not None and report.ranges:  # where the calibrated URDF extrapolates
        outside, excess = outside_train_ranges(report.ranges, chain.names, checked)
        if excess:
            units = {"angle_unit": args.angle_unit, "length_unit": args.length_unit}
            text = format_excess(excess, int(outside.sum()), len(checked), **units)
            warnings.append(f"{text} (train ranges from {args.report})")
    header = (
        f"check {args.urdf} ({chain.base} -> {chain.tip}, {chain.n} joints; FK by "
        f"pytorch-kinematics, max difference to urdfcal's own FK {cross_check:.2g} m) "
        f"against {args.data} ({data.kind} data"
        + (", world-in-tip: errors in the camera frame" if args.pose_of == "world-in-tip" else "")
        + ")"
    )
    print(header)
    if data.contact_kind is not None:
        print(source)
    else:
        print(f"world_T_base {source}: {_pose_text(world_T_base)}")
    if compensation is not None:
        c = compensation.compliance
        terms = ", ".join(
            f"{chain.names[j]} {np.degrees(k):.4g} deg/N·m"
            for j, k in zip(c.joints, c.coefficients)
        )
        print(
            f"compensation from {args.compensation}: {terms} (readings turned into the joint "
            "values its URDF sees, q + c (tau(q) - tau_ref))"
        )
    if targets is not None:
        for tid, t in zip(data.target_ids, targets, strict=True):
            xyz = ", ".join(f"{v * 1000:+.4f}" for v in t)
            print(f"  target {tid}: ({xyz}) mm in the {chain.tip} frame")
    print()
    print(format_table(residuals))
    if groups is not None:
        print(f"\nper {args.group_column} (all its rows)")
        values = list(dict.fromkeys(groups.tolist()))
        width = max([12, *map(len, values)])
        for value in values:
            stats = residual_summaries(residuals.select(groups == value))
            pose = residuals.orientation is not None
            print(
                f"{value:<{width}} {_stats(stats['position_mm'])}"
                + (f" {_stats(stats['orientation_deg'], count=False)}" if pose else "")
            )
    if args.rows:
        atomic_write_text(args.rows, rows_csv(residuals), inputs=inputs, force=args.force)
        print(f"\nwrote {args.rows}")
    for warning in warnings:  # after success only: a failed run prints its one error line
        print(f"urdfcal: warning: {warning}", file=sys.stderr)
    return 0


def _contact_geometry(data, report, base_T_tip: np.ndarray, args):
    """(data, ContactGeometry, what it is, warnings) for contact rows: the report's probe and
    planes / points, or, without a report, planes / points refitted to the train rows with
    the probe at the tip link origin."""
    from urdfcal.identify.contact import ContactGeometry, fit_geometry

    kind = data.contact_kind
    if report is not None:
        geometry = report.contact_geometry(kind, data.contact_ids)
        xyz = ", ".join(f"{v * 1000:+.4f}" for v in geometry.probe)
        return data, geometry, f"probe ({xyz}) mm and the {kind}s from {args.report}", []
    data, dropped = data.trained_targets()
    warnings = []
    if dropped:
        warnings.append(
            f"{kind}(s) {', '.join(dropped)} touched by too few train rows to be refitted: left out"
        )
    rows = data.split == "train"
    label = f"the {np.count_nonzero(rows)} train rows"
    if not rows.any():
        rows, label = np.ones(len(data.q), dtype=bool), f"all {len(data.q)} rows (none is train)"
    sub = data.select(rows)
    geometry: ContactGeometry = fit_geometry(
        kind, data.contact_ids, np.zeros(3), base_T_tip[rows, :3, 3], sub.contact
    )
    text = (
        f"no report: the {kind}s are refitted to {label} with the probe at the {args.tip or 'tip'}"
        " link origin (give the fit's report with --world-T-base REPORT to use its probe and "
        f"{kind}s)"
    )
    return data, geometry, text, warnings


def contact_residuals(data, geometry, base_T_tip: np.ndarray) -> RowResiduals:
    """Per contact row, the distance (m) of the probe point (base_T_tip (N, 4, 4) · probe)
    to its plane or point."""
    p = base_T_tip[:, :3, :3] @ geometry.probe + base_T_tip[:, :3, 3]
    if geometry.kind == "plane":
        plane = geometry.planes[data.contact]
        distance = np.abs(np.einsum("ni,ni->n", plane[:, :3], p) - plane[:, 3])
    else:
        distance = np.linalg.norm(p - geometry.points[data.contact], axis=1)
    return RowResiduals(
        data.kind,
        tuple(data.contact_ids),
        np.asarray(data.lines),
        np.asarray(data.split),
        distance,
        None,
        np.asarray(data.contact),
    )


def _same_file(a, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _largest_difference(base_T_tip: np.ndarray, chain, q: np.ndarray) -> float:
    """The largest entry (m) of |base_T_tip − urdfcal's FK of q|, by blocks of
    CROSS_CHECK_ROWS rows (no (N, 4, 4) temporaries)."""
    largest = np.float64(0.0)  # np.maximum: a NaN stays
    for k in range(0, len(q), CROSS_CHECK_ROWS):
        rows = slice(k, k + CROSS_CHECK_ROWS)
        largest = np.maximum(largest, np.max(np.abs(base_T_tip[rows] - chain.fk(q[rows]))))
    return float(largest)


def _chain_ends(args: argparse.Namespace, report) -> tuple[str | None, str | None]:
    """--base/--tip, defaulting to the report's chain; an error if they contradict it."""
    base, tip = args.base, args.tip
    if report is None:
        return base, tip
    for given, fitted, role in ((base, report.base, "base"), (tip, report.tip, "tip")):
        if given is not None and fitted is not None and given != fitted:
            raise ReportError(
                f"{report.path}: was fitted on the chain {report.base} -> {report.tip}, but "
                f"--{role} is {given}; leave --{role} out to use the report's"
            )
    return base or report.base, tip or report.tip


def _fit_base(data, base_T_tip: np.ndarray):
    """(world_T_base, targets or None, description) fitted to the train rows (all rows when
    none is train), freeing what ``fit``'s nominal fit frees: the base, and the target
    offsets of target data (plain position data measure the tip link origin itself)."""
    rows = data.split == "train"
    label = f"fitted to the {np.count_nonzero(rows)} train rows"
    if not rows.any():
        rows = np.ones(len(data.q), dtype=bool)
        label = f"fitted to all {len(data.q)} rows (none is train)"
    if data.kind == "pose":
        return base_from_tip_poses(data.poses[rows], base_T_tip[rows]), None, label + " (SVD)"
    if data.kind == "position":
        seen = rows & np.all(np.isfinite(data.points[:, 0]), axis=1)
        world_T_base = base_from_tip_points(data.points[seen, 0], base_T_tip[seen, :3, 3])
        return world_T_base, None, label + " (Kabsch; the tip link origin is measured)"
    world_T_base, targets = base_and_targets_from_points(data.points[rows], base_T_tip[rows])
    return world_T_base, targets, f"{label} with the target offsets (least squares)"


def _pose_text(T: np.ndarray) -> str:
    xyz = ", ".join(f"{v:+.6f}" for v in T[:3, 3])
    rpy = ", ".join(f"{v:+.6f}" for v in Rotation.from_matrix(T[:3, :3]).as_euler("xyz"))
    return f"xyz ({xyz}) m, rpy ({rpy}) rad"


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


def rows_csv(residuals: RowResiduals) -> str:
    """Per-row residuals as CSV text: ``line, split`` and ``position_mm`` (pose and position
    data) and ``orientation_deg`` (pose data), or ``position_mm_<id>`` per target (empty
    where the target was not seen); camera rows add ``camera_x_mm`` ... (signed, the
    camera frame; ``position_mm`` is then their norm). Full float precision."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    if residuals.contact is not None:
        writer.writerow(["line", "split", residuals.kind, "distance_mm"])
        for k in range(len(residuals.lines)):
            writer.writerow(
                [
                    int(residuals.lines[k]),
                    str(residuals.split[k]),
                    residuals.target_ids[residuals.contact[k]],
                    repr(float(residuals.position[k] * 1000.0)),
                ]
            )
        return out.getvalue()
    camera = residuals.camera
    if residuals.kind == "targets":
        writer.writerow(["line", "split", *(f"position_mm_{t}" for t in residuals.target_ids)])
    else:
        writer.writerow(
            ["line", "split", "position_mm"]
            + (["orientation_deg"] if residuals.kind == "pose" else [])
            + ([f"camera_{a}_mm" for a in "xyz"] if camera is not None else [])
        )
    for k in range(len(residuals.lines)):
        position = np.atleast_1d(residuals.position[k]) * 1000.0
        cells = ["" if not np.isfinite(v) else repr(float(v)) for v in position]
        if residuals.orientation is not None:
            cells.append(repr(float(np.degrees(residuals.orientation[k]))))
        if camera is not None:
            cells += [repr(float(v * 1000.0)) for v in camera[k]]
        writer.writerow([int(residuals.lines[k]), str(residuals.split[k]), *cells])
    return out.getvalue()
