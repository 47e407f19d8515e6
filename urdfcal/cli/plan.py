"""``urdfcal plan robot.urdf -o poses.csv``: the joint configurations to measure."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from urdfcal import __version__, threads
from urdfcal.cli.common import (
    add_chain_options,
    add_quiet_option,
    chain_from_args,
    file_name,
    fraction,
    non_negative,
    positive,
    positive_int,
    print_warnings,
    xyz_m,
)
from urdfcal.errors import UrdfcalError
from urdfcal.output import atomic_write_text, check_output_path
from urdfcal.packages import package_map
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
        "-o", "--output", type=file_name, help="configurations CSV to write (not with --check)"
    )
    add_chain_options(parser)
    poses = parser.add_mutually_exclusive_group()
    poses.add_argument(
        "--per-joint",
        type=positive_int,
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
    contact = parser.add_argument_group("plane and point contact (--kind plane|point)")
    contact.add_argument(
        "--kind",
        choices=("tracker", "plane", "point"),
        default="tracker",
        help="tracker: poses or positions of the tip (default); plane: a probe on the tip "
        "link touching the plates of --cells; point: the probe on its fixed points",
    )
    contact.add_argument(
        "--cells",
        type=file_name,
        metavar="CELLS.yaml",
        help="the nominal plates (plane) or fixed points (point) and probe, base link frame "
        "(YAML: see the README)",
    )
    contact.add_argument(
        "--rows",
        type=positive_int,
        metavar="M",
        help="contact rows to choose, D-optimally from candidates on the plates or at the "
        "points (default 100)",
    )
    contact.add_argument(
        "--probe",
        type=xyz_m,
        metavar="X,Y,Z",
        help="the nominal probe point on the tip link, m (default: the cell file's probe, "
        "else the tip link origin)",
    )
    collisions = parser.add_argument_group("collisions")
    collisions.add_argument(
        "--avoid-collisions",
        action="store_true",
        help="plan only configurations free of self-collision (the URDF's <collision> "
        "geometry; neighbours and pairs touching at the default pose or always are allowed) "
        "and of the cell below",
    )
    collisions.add_argument(
        "--check",
        type=file_name,
        metavar="POSES.csv",
        help="write nothing: report which rows of a configurations file (as plan writes it, "
        "in --angle-unit / --length-unit) collide, and with what",
    )
    collisions.add_argument(
        "--clearance",
        type=non_negative,
        default=0.0,
        metavar="MM",
        help="smallest distance allowed between bodies that are checked, mm (default 0)",
    )
    collisions.add_argument(
        "--floor",
        type=finite,
        metavar="Z",
        help="a ground plane z = Z in base coordinates, m: every link except those touching "
        "it at the default pose stays above it",
    )
    collisions.add_argument(
        "--keep-out",
        dest="keep_out",
        action="append",
        type=box,
        default=[],
        metavar="X0,Y0,Z0,X1,Y1,Z1",
        help="a box no link may touch: two opposite corners in base coordinates, m "
        "(repeatable; write --keep-out=-1,... when it starts with a minus)",
    )
    collisions.add_argument(
        "--ignore-missing-meshes",
        action="store_true",
        help="check with the remaining geometry when a collision mesh file is missing "
        "(a warning names it) instead of stopping",
    )
    parser.add_argument("--force", action="store_true", help="overwrite an existing output")
    add_quiet_option(parser)
    parser.set_defaults(func=run)


def finite(text: str) -> float:
    """A finite number (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def box(text: str) -> tuple[float, ...]:
    """``X0,Y0,Z0,X1,Y1,Z1`` (argparse type): six finite numbers, m."""
    parts = text.split(",")
    if len(parts) != 6:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not X0,Y0,Z0,X1,Y1,Z1 (six numbers, m, separated by commas)"
        )
    return tuple(finite(part.strip()) for part in parts)


def _check_contact_flags(args: argparse.Namespace) -> None:
    """Flags of the other kind are errors; the tracker default filled in."""
    if args.kind == "tracker":
        for flag, value in (
            ("--cells", args.cells),
            ("--rows", args.rows),
            ("--probe", args.probe),
        ):
            if value is not None:
                raise UrdfcalError(f"{flag} is for --kind plane or point")
        args.per_joint = 7 if args.per_joint is None else args.per_joint
        return
    for flag, given in (
        ("--per-joint", args.per_joint is not None),
        ("--random", args.random is not None),
        ("--position-only", args.position_only),
        ("--avoid-collisions", args.avoid_collisions),
        ("--check", args.check is not None),
        ("--sigma-deg", args.sigma_deg is not None),
    ):
        if given:
            raise UrdfcalError(
                f"{flag} is for --kind tracker: --kind {args.kind} plans --rows M contacts "
                "on the cells of --cells"
            )
    if args.cells is None:
        what = "plates" if args.kind == "plane" else "fixed points"
        raise UrdfcalError(f"--kind {args.kind} needs --cells CELLS.yaml, the nominal {what}")


def _run_contact(args: argparse.Namespace) -> int:
    """``plan --kind plane|point --cells CELLS.yaml``: D-optimal contact rows."""
    from urdfcal.cells import read_cells
    from urdfcal.plan import plan_contact

    if args.output is None:
        raise UrdfcalError("give -o POSES.csv, the configurations file to write")
    if args.margin >= 0.5:
        raise UrdfcalError(
            f"--margin {args.margin:g} leaves no room between the limits: give less than 0.5"
        )
    chain = chain_from_args(args, csv=True)
    out = check_output_path(args.output, inputs=[args.urdf, args.cells], force=args.force)
    cells = read_cells(args.cells, args.kind)
    if args.probe is not None:
        probe, source = np.array(args.probe), "--probe"
    elif cells.probe is not None:
        probe, source = cells.probe, Path(args.cells).name
    else:
        probe, source = np.zeros(3), "the tip link origin"
    rows = args.rows or 100
    threads.allow((args.candidates or 2000) * 3 * (4 * chain.n + 6))
    with Progress("plan", quiet=args.quiet) as progress:
        plan = plan_contact(
            chain,
            args.kind,
            rows,
            np.random.default_rng(args.seed),
            probe=probe,
            plates=cells.plates,
            points=cells.points,
            point_ids=cells.point_ids,
            candidates=args.candidates,
            margin=args.margin,
            sigma_mm=args.sigma_mm,
            progress=progress,
        )
    probe_text = ", ".join(f"{v:g}" for v in probe)
    comments = _comments(args, chain, plan)
    comments[-1] = (
        f"columns: revolute joints in {args.angle_unit}, prismatic joints in "
        f"{args.length_unit}; {args.kind}: the {'plate' if args.kind == 'plane' else 'point'} "
        f"the probe touches (probe at {probe_text} m on {chain.tip}, from {source})"
    )
    comments[2:2] = [
        f"each row puts the nominal probe on its {'plate' if args.kind == 'plane' else 'point'} "
        f"of {Path(args.cells).name} (base link frame)",
        *plan.notes,
    ]
    ids = np.asarray(plan.contact_ids, dtype=object)[plan.contact]
    text = format_configurations(
        plan.q,
        chain,
        comments=comments,
        angle_unit=args.angle_unit,
        length_unit=args.length_unit,
        labels=(args.kind, [str(i) for i in ids]),
    )
    atomic_write_text(out, text, inputs=[args.urdf, args.cells], force=args.force)
    if not args.quiet:
        for line in _summary(args, plan):
            print(line)
        for note in plan.notes:
            print(f"note: {note}")
    print_warnings(plan.warnings, args.quiet)
    return 0


def run(args: argparse.Namespace) -> int:
    _check_contact_flags(args)
    if args.kind != "tracker":
        return _run_contact(args)
    args.sigma_deg = 0.05 if args.sigma_deg is None else args.sigma_deg
    checking = args.avoid_collisions or args.check is not None
    if not checking:
        given = [
            flag
            for flag, value in (
                ("--clearance", args.clearance > 0.0),
                ("--floor", args.floor is not None),
                ("--keep-out", bool(args.keep_out)),
                ("--ignore-missing-meshes", args.ignore_missing_meshes),
            )
            if value
        ]
        if given:
            raise UrdfcalError(f"{given[0]} is for --avoid-collisions or --check")
    if args.check is not None:
        if args.output is not None:
            raise UrdfcalError("--check writes nothing: drop -o (or drop --check to plan)")
        return _check_poses(args)
    if args.output is None:
        raise UrdfcalError("give -o POSES.csv, the configurations file to write (or --check FILE)")
    if args.candidates is not None and args.random is None:
        raise UrdfcalError(
            "--candidates is for --random N: the per-joint protocol draws no candidates"
        )
    if args.margin >= 0.5:
        raise UrdfcalError(
            f"--margin {args.margin:g} leaves no room between the limits: give less than 0.5"
        )
    chain = chain_from_args(args, csv=True)
    out = check_output_path(args.output, inputs=[args.urdf], force=args.force)
    rng = np.random.default_rng(args.seed)
    pose = not args.position_only
    noise = dict(sigma_mm=args.sigma_mm, sigma_deg=args.sigma_deg)
    collision = _collision_model(args, chain) if args.avoid_collisions else None
    if collision is not None:
        noise["free"] = collision.free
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
    comments = _comments(args, chain, plan, collision)
    text = format_configurations(
        plan.q,
        chain,
        comments=comments,
        angle_unit=args.angle_unit,
        length_unit=args.length_unit,
    )
    atomic_write_text(out, text, inputs=[args.urdf], force=args.force)
    if not args.quiet:
        for line in _summary(args, plan, collision):
            print(line)
    print_warnings((collision.warnings if collision else []) + list(plan.warnings), args.quiet)
    return 0


def _what(plan: Plan, ascii: bool) -> str:
    """How the poses were chosen, in a few words."""
    if plan.protocol == "per-joint":
        return (
            f"{len(plan.q)} poses, the per-joint protocol of Shih, Hung & Lin (1995): "
            f"{plan.blocks} per joint, joint 1's block first"
        )
    kind = "full poses" if plan.pose else "positions"
    if plan.kind != "tracker":
        what = "plates" if plan.kind == "plane" else "fixed points"
        return (
            f"{len(plan.q)} rows, D-optimal for {plan.kind} contact from {plan.candidates} "
            f"candidates on {len(plan.contact_ids)} {what} (greedy, then {plan.passes} exchange "
            f"pass{'es' if plan.passes != 1 else ''} with {plan.exchanges} "
            f"swap{'s' if plan.exchanges != 1 else ''})"
        )
    return (
        f"{len(plan.q)} poses, D-optimal for {kind} from {plan.candidates} random candidates "
        f"(greedy, then {plan.passes} exchange pass{'es' if plan.passes != 1 else ''} with "
        f"{plan.exchanges} swap{'s' if plan.exchanges != 1 else ''})"
    )


def _information(plan: Plan, ascii: bool) -> str:
    kind = "full poses" if plan.pose else "positions"
    if plan.kind != "tracker":
        kind = f"{plan.kind} contact"
    det = "log det(J^T J)" if ascii else "log det(JᵀJ)"
    text = f"minimal set: {plan.n_parameters} parameters ({kind})"
    if plan.rank < plan.n_parameters:
        text += f", {plan.rank} combinations of them determinable"
    text += f"; {det} {plan.log_det:.1f}"
    if plan.random_log_det is not None:
        rows = "rows" if plan.kind != "tracker" else "poses"
        text += f" ({len(plan.q)} random {rows}: {plan.random_log_det:.1f})"
    return text + f"; condition {plan.condition:.3g}"


def _note(plan: Plan) -> str:
    return "for the least-squares fit" if plan.protocol == "per-joint" else ""


def _collision_model(args: argparse.Namespace, chain):
    """The CollisionModel of the URDF with the cell of the options."""
    from urdfcal.collision import Cell, load_collision_model

    cell = Cell(clearance=args.clearance / 1000.0, floor=args.floor, keep_out=tuple(args.keep_out))
    return load_collision_model(
        chain,
        cell=cell,
        packages=package_map(args.package_dirs),
        ignore_missing_meshes=args.ignore_missing_meshes,
    )


def _cell(model) -> str:
    """The collision check in one line: allowed pairs and the cell."""
    counts: dict[str, int] = {}
    for reason in model.allowed.values():
        counts[reason] = counts.get(reason, 0) + 1
    allowed = ", ".join(f"{counts.get(r, 0)} {r}" for r in ("adjacent", "default", "always"))
    links = len({s.link for s in model.shapes})
    text = f"collision check: {links} links with geometry; allowed pairs: {allowed}"
    cell = model.cell
    if cell.clearance:
        text += f"; clearance {cell.clearance * 1000.0:g} mm"
    if cell.floor is not None:
        touching = ", ".join(sorted(model.on_floor)) or "none"
        text += f"; floor z = {cell.floor:g} m (touching it at the default pose: {touching})"
    if cell.keep_out:
        text += f"; {len(cell.keep_out)} keep-out box(es)"
    return text


def _check_poses(args: argparse.Namespace) -> int:
    """``plan --check FILE``: which rows collide, and with what."""
    from urdfcal.measurements import read_configurations_with_lines

    chain = chain_from_args(args)
    q, lines = read_configurations_with_lines(
        args.check, chain.joints, angle_unit=args.angle_unit, length_unit=args.length_unit
    )
    collision = _collision_model(args, chain)
    with Progress("check", total=len(q), quiet=args.quiet) as progress:
        hits = []
        for start in range(0, len(q), 100):
            hits += collision.collisions(q[start : start + 100])
            progress.update(min(100, len(q) - start))
    bad = [(line, what) for line, what in zip(lines, hits, strict=True) if what]
    if not args.quiet:
        print(f"{args.check}: {len(bad)} of {len(q)} rows collide")
        print(_cell(collision))
        for line, what in bad:
            print(f"line {line}: {'; '.join(what)}")
    print_warnings(collision.warnings, args.quiet)
    return 0


def _comments(args: argparse.Namespace, chain, plan: Plan, collision=None) -> list[str]:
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
    if collision is not None:
        lines[-1:-1] = [_cell(collision), plan.collisions]
    if plan.protocol == "per-joint":
        lines.insert(
            2,
            "in block i the joints before i stay at one home configuration, joint i moves "
            "over its range, the later joints are random",
        )
    return lines


def _summary(args: argparse.Namespace, plan: Plan, collision=None) -> list[str]:
    lines = [
        f"wrote {args.output}: {_what(plan, ascii=False)}",
        _information(plan, ascii=False),
        plan.accuracy.describe(note=_note(plan)),
    ]
    if collision is not None:
        lines += [_cell(collision), plan.collisions]
    return lines
