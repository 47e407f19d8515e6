"""``fit``, ``simulate``, ``check`` and ``plan`` with ``--tip`` given more than once (a tree
of tips).

Parses nothing of its own: the subcommands' parsers hand over their arguments when
``args.tips`` holds two or more links. Options that a tree fit does not take are refused
with one line.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from urdfcal.errors import MeasurementError, ReportError
from urdfcal.robot.packages import package_map

if TYPE_CHECKING:
    from urdfcal.design.collision import CollisionModel
    from urdfcal.robot.tree import Tree

#: fit options (dest, default) a tree fit does not take.
_FIT_UNSUPPORTED = (
    ("method", "auto"),
    ("compliance", "auto"),
    ("probe", None),
    ("known_length", None),
    ("compensation", None),
    ("pose_of", "tip-in-world"),
    ("group_column", None),
)
#: simulate options (dest, default) of other kinds, which a tree does not take.
_SIMULATE_UNSUPPORTED = (
    ("kind", "tracker"),
    ("per_joint", None),
    ("poses", None),
    ("targets", None),
    ("true_cells", None),
    ("mount_mm", 80.0),
    ("mount_deg", 20.0),
    ("planes", None),
    ("points", None),
    ("rows", None),
    ("probe", None),
    ("plate_size", None),
    ("sigma_mm", None),
    ("joint_noise_deg", None),
    ("joint_noise_mm", None),
)
#: simulate's view options (dest, default): with --observer only.
_VIEW = (("fov_deg", 30.0), ("near_m", 0.2), ("far_m", 1.0))


def _tree(args: argparse.Namespace):
    """The tree of ``args.tips`` below ``--base`` of ``args.urdf``."""
    from urdfcal import load_tree_robot

    return load_tree_robot(
        args.urdf,
        args.base,
        args.tips,
        xacro=args.xacro,
        package_dirs=package_map(args.package_dirs),
        xacro_args=dict(args.xacro_args),
        xacro_env=args.xacro_env,
        observer=getattr(args, "observer", None),
    )


def _refuse(args: argparse.Namespace, unsupported) -> None:
    """One line for the first option given that a tree does not take."""
    for dest, default in unsupported:
        if getattr(args, dest, default) not in (default, None, []):
            flag = "--" + dest.replace("_", "-")
            raise MeasurementError(f"{flag} is not available with several --tip links")


def _known_base(given: str | None) -> np.ndarray | None:
    """``--world-T-base`` as a (4, 4) array (m), or None."""
    if given is None:
        return None
    from urdfcal.model.frames import read_world_T_base

    return read_world_T_base(given)


def run_fit(args: argparse.Namespace) -> int:
    """``urdfcal fit URDF DATA --tip A --tip B ...``."""
    from urdfcal import api, fitting, read_tree_measurements
    from urdfcal.cli.fit import fit_options

    _refuse(args, _FIT_UNSUPPORTED)
    tree = _tree(args)
    known = _known_base(args.world_T_base)
    output = args.output if args.output is not None else api.default_output(args.urdf)
    inputs = [args.urdf, args.data] + ([args.world_T_base] if known is not None else [])
    from urdfcal.output import check_output_path, per_tip_paths

    overlays = [args.overlay] if args.overlay is not None else []
    if overlays and args.overlay_format == "ur":  # one UR kinematics file per tip's arm
        overlays = list(per_tip_paths(args.overlay, tree.tips).values())
    for target in (output, args.report, *overlays, args.plot):
        if target is not None:
            check_output_path(target, inputs=inputs, force=args.force)
    measured = read_tree_measurements(
        args.data, tree, angle_unit=args.angle_unit, length_unit=args.length_unit
    )
    if isinstance(args.sigma_mm, tuple) and args.observer is None:  # (an observer's: x, y, z)
        raise MeasurementError("--sigma-mm takes one value (the tracker's) with several --tip")
    # the options refused above are at their defaults; --group-tol (the closed form's held
    # readings) does not apply to a tree fit and is left unused, as it always was
    options = replace(fit_options(args), world_T_base=known, group_tol=api.FitOptions.group_tol)
    cal = fitting.fit_tree_options(tree, measured, options, source=args.urdf)
    written = cal.write(
        output,
        report=args.report,
        overlay=args.overlay,
        plot=args.plot,
        force=args.force,
        inputs=inputs[1:],
    )
    if not args.quiet:
        for warning in cal.warnings:
            print(f"urdfcal: warning: {warning}", file=sys.stderr)
        print(format_tree_summary(cal.report))
        print(f"\nwrote {', '.join(written)}")
    return 0


def format_tree_summary(report: dict) -> str:
    """The per-tip lines of a tree fit's report."""
    tree = report["tree"]
    shared = ", ".join(tree["shared_joints"]) or "none"
    sigma = report["sigma"]
    where = f"seen by {tree['base']}" if "observer" in report else f"below {tree['base']}"
    axes = sigma.get("sigma_mm_camera")
    position = (
        "x, y, z " + ", ".join(f"{axes[a]:.4g}" for a in "xyz")
        if axes
        else f"{sigma['position_mm']:.4g}"
    )
    lines = [
        f"tree {where}: tips {', '.join(tree['tips'])}; shared joints (fitted once): {shared}",
        f"parameters: {report['parameters']['count']} (rank {report['parameters']['rank']}); "
        f"noise std {position} mm"
        + (f", {sigma['orientation_deg']:.4g} deg" if "orientation_deg" in sigma else "")
        + (" (estimated)" if sigma["estimated"] else ""),
        f"model: {report['selection']['decision']}",
    ]
    observer = report.get("observer", {}).get("observer", "")
    for tip, entry in report["tips"].items():
        for split in ("train", "test"):
            lines.append(f"  {tip} {split}: {_summary_text(entry[split])}")
            lines += _axes_lines(tip, split, entry[split], observer)
        lines.append(f"  {tip}: {len(entry['corrections'])} joint origins corrected")
    return "\n".join(lines)


def _summary_text(summary: dict) -> str:
    """One split's residuals of one tip, in a line."""
    if not summary["rows"]:
        return "no rows"
    text = (
        f"{summary['rows']} rows, position RMS {summary['position_rms_mm']:.4g} mm "
        f"(max {summary['position_max_mm']:.4g})"
    )
    if "rotation_rms_deg" in summary:
        text += (
            f", rotation RMS {summary['rotation_rms_deg']:.4g} deg "
            f"(max {summary['rotation_max_deg']:.4g})"
        )
    return text


def _axes_lines(tip: str, split: str, summary: dict, observer: str) -> list[str]:
    """The line under a split's residuals with an observer: RMS of the position error per
    axis of the observer frame, mm (none without)."""
    axes = summary.get("camera_mm")
    if not axes:
        return []
    rms = ", ".join(f"{axes[a]['rms']:.4g}" for a in "xyz")
    return [f"    {tip} {split} per axis of {observer}: RMS x, y, z {rms} mm"]


def run_simulate(args: argparse.Namespace) -> int:
    """``urdfcal simulate URDF -o DATA --tip A --tip B ...``."""
    from urdfcal import simulate_tree
    from urdfcal.output import atomic_write_bytes, atomic_write_text, check_output_path

    _refuse(args, _SIMULATE_UNSUPPORTED)
    if args.observer is None:
        for dest, default in _VIEW:
            if getattr(args, dest) != default:
                flag = "--" + dest.replace("_", "-")
                raise MeasurementError(f"{flag} is for --observer (a camera seeing the tips)")
    view = {dest: getattr(args, dest) for dest, _ in _VIEW} if args.observer else {}
    tree = _tree(args)
    for target in (args.output, args.true_urdf):
        if target is not None:
            check_output_path(target, inputs=[args.urdf], force=args.force)
    noise_mm = args.noise_mm if args.noise_mm is not None else 0.1
    if isinstance(noise_mm, tuple):
        raise MeasurementError("--noise-mm takes one value with several --tip links")
    simulation = simulate_tree(
        tree,
        rows=args.random or 60,
        test=max(args.test, 0),
        seed=args.seed,
        noise_mm=float(noise_mm),
        noise_deg=args.noise_deg if args.noise_deg is not None else 0.05,
        position_only=args.position_only,
        offset_mm=args.offset_mm,
        tilt_deg=args.tilt_deg,
        margin=args.margin,
        **view,
    )
    text = simulation.csv_text(
        args.output, angle_unit=args.angle_unit, length_unit=args.length_unit
    )
    atomic_write_text(args.output, text, inputs=[args.urdf], force=args.force)
    print(f"wrote {args.output} ({simulation.summary()})")
    if args.true_urdf:
        atomic_write_bytes(
            args.true_urdf, simulation.true_urdf(), inputs=[args.urdf], force=args.force
        )
        print(f"wrote {args.true_urdf} (the true robot)")
    return 0


def run_check(args: argparse.Namespace) -> int:
    """``urdfcal check URDF DATA --tip A --tip B ...``: residuals per tip."""
    from urdfcal import check_tree, read_tree_measurements

    _refuse(args, (("rows", None), ("compensation", None), ("group_column", None)))
    tree = _tree(args)
    measured = read_tree_measurements(
        args.data, tree, angle_unit=args.angle_unit, length_unit=args.length_unit
    )
    known, tools = (None, None)
    if args.report:
        known, tools = _report_base(args.report)
    if args.observer is not None:  # the rows are in the observer's frame: only the tools
        known = None
    result = check_tree(tree, measured, known, tools)
    how = "fitted to the train rows of all tips" if result["registered"] else "from the report"
    if args.observer is not None:
        how = f"the frame of {args.observer}"
    print(f"check {args.urdf} (tips {', '.join(tree.tips)}; world_T_base {how})")
    for tip, entry in result["tips"].items():
        for split in ("train", "test"):
            if args.split in ("all", split):
                print(f"  {tip} {split}: {_summary_text(entry[split])}")
                for line in _axes_lines(tip, split, entry[split], args.observer or ""):
                    print(line)
    return 0


def _report_base(path: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """world_T_base (4, 4) of a tree fit's ``--report`` JSON and each tip's estimated
    ``tip_T_measured`` (4, 4) it holds (``--measured-frame estimate``)."""
    try:
        with open(path, encoding="utf-8") as handle:
            report = json.load(handle)
        base = np.asarray(report["world_T_base"], dtype=float)
        tips = report.get("tips", {})
        tools = {
            tip: np.asarray(entry["tip_T_measured"], dtype=float)
            for tip, entry in tips.items()
            if isinstance(entry, dict) and entry.get("tip_T_measured") is not None
        }
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise ReportError(f"{path}: no world_T_base to read ({err})") from None
    for name, frame in (
        ("world_T_base", base),
        *((f"{t}'s tip_T_measured", X) for t, X in tools.items()),
    ):
        if frame.shape != (4, 4) or not np.all(np.isfinite(frame)):
            raise ReportError(f"{path}: {name} is not a 4x4 matrix of numbers")
    return base, tools


#: plan options (dest, default) a tree plan does not take.
_PLAN_UNSUPPORTED = (
    ("kind", "tracker"),
    ("per_joint", None),
    ("cells", None),
    ("rows", None),
    ("probe", None),
    ("angle_unit", "rad"),
    ("length_unit", "m"),
)


def _collision(args: argparse.Namespace, tree: Tree) -> CollisionModel | None:
    """The collision model of ``plan --avoid-collisions`` or ``--check`` (every joint of
    the tree moves it; the cell of --clearance, --floor, --keep-out), else None; the
    collision options without either are refused as for one chain."""
    from urdfcal.design.collision import Cell
    from urdfcal.design.tree_collision import load_tree_collision_model
    from urdfcal.planning import PlanOptions

    PlanOptions(
        avoid_collisions=args.avoid_collisions,
        clearance=args.clearance,
        floor=args.floor,
        keep_out=tuple(args.keep_out),
        ignore_missing_meshes=args.ignore_missing_meshes,
    ).checked(check=args.check is not None)
    if not (args.avoid_collisions or args.check is not None):
        return None
    cell = Cell(clearance=args.clearance / 1000.0, floor=args.floor, keep_out=tuple(args.keep_out))
    return load_tree_collision_model(
        tree,
        cell=cell,
        packages=dict(package_map(args.package_dirs)),
        ignore_missing_meshes=args.ignore_missing_meshes,
    )


def _run_check(args: argparse.Namespace, tree: Tree, collision: CollisionModel) -> int:
    """``plan --check ROWS.csv --tip A --tip B``: which rows collide, with every joint of
    the tree at the row's values."""
    from urdfcal.design.tree_collision import check_tree_rows
    from urdfcal.planning import PoseCheck

    if args.output is not None:
        raise MeasurementError("--check writes nothing: drop -o (or drop --check to plan)")
    lines, hits = check_tree_rows(tree, args.check, collision)
    if not args.quiet:
        for line in PoseCheck(args.check, lines, hits, collision).summary():
            print(line)
    for warning in collision.warnings if not args.quiet else ():
        print(f"urdfcal: warning: {warning}", file=sys.stderr)
    return 0


def run_plan(args: argparse.Namespace) -> int:
    """``urdfcal plan URDF -o ROWS.csv --tip A --tip B [--random N]``: D-optimal rows over
    the tree, the predicted accuracy per tip (``--avoid-collisions``: free of collisions,
    every joint given; ``--check ROWS.csv``: which rows collide)."""
    from urdfcal import plan_tree
    from urdfcal.output import atomic_write_text, check_output_path
    from urdfcal.planning import describe_cell

    _refuse(args, _PLAN_UNSUPPORTED)
    if isinstance(args.sigma_mm, tuple) and args.observer is None:  # (an observer's: x, y, z)
        raise MeasurementError("--sigma-mm takes one value (the tracker's) with several --tip")
    if args.check is None and args.output is None:
        raise MeasurementError("give -o ROWS.csv, the configurations file to write")
    tree = _tree(args)
    if args.output is not None:
        check_output_path(args.output, inputs=[args.urdf], force=args.force)
    collision = _collision(args, tree)
    if args.check is not None:
        assert collision is not None  # --check builds the model
        return _run_check(args, tree, collision)
    count = args.random or 40
    plan = plan_tree(
        tree,
        count,
        np.random.default_rng(args.seed),
        candidates=args.candidates or 1000,
        margin=args.margin,
        pose=not args.position_only,
        sigma_mm=args.sigma_mm,
        sigma_deg=args.sigma_deg or 0.05,
        fov_deg=args.fov_deg,
        range_m=args.range_m,
        facing_deg=args.facing_deg if args.facing_deg is not None else 60.0,
        collision=collision,
    )
    lines = [
        f"{name}: {int(np.sum(plan.tip == k))} rows, {plan.accuracy[name].describe(ascii=True)}"
        for k, name in enumerate(tree.tips)
    ]
    if collision is not None:
        lines += [describe_cell(collision), *plan.notes]
    head = f"urdfcal plan: {count} D-optimal rows over the tips {', '.join(tree.tips)}"
    atomic_write_text(
        args.output, plan.csv_text((head, *lines)), inputs=[args.urdf], force=args.force
    )
    if not args.quiet:
        print(f"wrote {args.output} ({count} rows)")
        for line in lines:
            print(f"  {line}")
    for warning in collision.warnings if collision is not None and not args.quiet else ():
        print(f"urdfcal: warning: {warning}", file=sys.stderr)
    return 0
