"""``urdfcal simulate robot.urdf -o data.csv``: synthetic measurements of a random true robot."""

from __future__ import annotations

import argparse
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from urdfcal import __version__
from urdfcal.camera import (
    View,
    add_camera_noise,
    configurations_in_view,
    place_marker,
    random_mount,
)
from urdfcal.cli.common import (
    add_chain_options,
    add_unit_options,
    chain_from_args,
    file_name,
    fraction,
    non_negative,
    non_negative_int,
    non_negative_one_or_three,
    positive,
    positive_int,
    xyz_m,
)
from urdfcal.errors import MeasurementError, OutputError, UrdfcalError
from urdfcal.export import write_urdf
from urdfcal.measurements import Measurements, read_configurations, write_measurements
from urdfcal.output import atomic_output, check_output_path
from urdfcal.simulate import (
    add_joint_noise,
    add_point_noise,
    add_pose_noise,
    perturb_robot,
    protocol_configs,
    random_configs,
)
from urdfcal.spatial import invert_transforms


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
        metavar="K",
        help="the paper's protocol: K poses per joint (default 7; --kind camera: 42 random "
        "poses in view instead)",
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
        metavar="θ",
        help="U[-θ, θ] on each Z-Y-Z Euler angle of the tool (default 0)",
    )
    parser.add_argument(
        "--noise-mm",
        type=non_negative_one_or_three,
        metavar="τ",
        help="U[-τ, τ] on each position coordinate (default 0); --kind camera: the Gaussian "
        "std in the camera frame, one value or three (X,Y,Z)",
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
    camera = parser.add_argument_group("--kind camera")
    camera.add_argument(
        "--mount-mm",
        type=non_negative,
        default=80.0,
        help="the camera's offset from the tip link, up to this per axis (default 80)",
    )
    camera.add_argument(
        "--mount-deg",
        type=non_negative,
        default=20.0,
        help="the camera's turn from the tip link's axes (default 20)",
    )
    camera.add_argument(
        "--fov-deg",
        type=positive,
        default=30.0,
        help="half angle of the camera's view cone (default 30)",
    )
    camera.add_argument(
        "--near-m", type=positive, default=0.2, help="nearest marker distance (default 0.2)"
    )
    camera.add_argument(
        "--far-m", type=positive, default=1.0, help="farthest marker distance (default 1.0)"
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
    parser.add_argument(
        "--kind",
        choices=("tracker", "plane", "point", "camera"),
        default="tracker",
        help="tracker: the tip measured by a tracker (full poses, --position-only or "
        "--targets; default); plane: a touch probe on the tip link touching plates; point: "
        "the probe brought onto fixed points; camera: a camera on the tip sees a marker "
        "fixed in the cell (the world frame), rows written as world-in-tip poses (fit "
        "--pose-of world-in-tip --measured-frame estimate)",
    )
    contact = parser.add_argument_group("plane and point contact (--kind plane|point)")
    contact.add_argument(
        "--planes", type=positive_int, metavar="K", help="random plates in reach (default 4)"
    )
    contact.add_argument(
        "--points", type=positive_int, metavar="K", help="fixed points in reach (default 3)"
    )
    contact.add_argument(
        "--rows",
        type=positive_int,
        metavar="M",
        help="train rows, spread evenly over the plates or points (default 100)",
    )
    contact.add_argument(
        "--probe",
        type=xyz_m,
        metavar="X,Y,Z",
        help="the probe point on the tip link, m (default 0.012,-0.018,0.045)",
    )
    contact.add_argument(
        "--plate-size",
        type=positive,
        metavar="M",
        help="plate diameter, m (default 0.4 of the probe's RMS distance from its mean over "
        "the workspace)",
    )
    contact.add_argument(
        "--sigma-mm",
        type=non_negative,
        metavar="S",
        help="contact noise std, mm: the touch probe triggering off the plate along its "
        "normal; the probe centre off the point, per axis (default 0)",
    )
    contact.add_argument(
        "--joint-noise-deg",
        type=non_negative,
        metavar="S",
        help="noise std of each revolute joint reading, deg (default 0)",
    )
    contact.add_argument(
        "--joint-noise-mm",
        type=non_negative,
        metavar="S",
        help="noise std of each prismatic joint reading, mm (default 0)",
    )
    contact.add_argument(
        "--true-cells",
        type=file_name,
        metavar="PATH",
        help="also write the true plates or points and probe (YAML, as plan --cells reads it)",
    )
    parser.add_argument("--force", action="store_true", help="overwrite existing outputs")
    parser.set_defaults(func=run)


_TRACKER_ONLY = (
    "per_joint",
    "random",
    "poses",
    "noise_deg",
    "noise_mm",
    "targets",
)
_CONTACT_ONLY = (
    "planes",
    "points",
    "rows",
    "probe",
    "plate_size",
    "sigma_mm",
    "joint_noise_deg",
    "joint_noise_mm",
    "true_cells",
)


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def _check_kind_flags(args: argparse.Namespace) -> None:
    """Flags of another kind are errors; tracker and camera defaults filled in."""
    if args.kind in ("tracker", "camera"):
        given = [d for d in _CONTACT_ONLY if getattr(args, d) is not None]
        if given:
            raise UrdfcalError(f"{_flag(given[0])} is for --kind plane or point")
        if args.kind == "tracker" and isinstance(args.noise_mm, tuple):
            raise MeasurementError(
                "--noise-mm with three values (x, y, z in the camera frame) needs --kind camera"
            )
        if args.kind == "camera":
            _check_camera_options(args)
        args.per_joint = 7 if args.per_joint is None else args.per_joint
        args.noise_deg = 0.0 if args.noise_deg is None else args.noise_deg
        args.noise_mm = 0.0 if args.noise_mm is None else args.noise_mm
        return
    given = [d for d in _TRACKER_ONLY if getattr(args, d) is not None]
    if args.position_only:
        given.insert(0, "position_only")
    if given:
        hint = {"noise_mm": " (give --sigma-mm)", "noise_deg": " (give --joint-noise-deg)"}
        raise UrdfcalError(
            f"{_flag(given[0])} is for --kind tracker{hint.get(given[0], '')}: --kind "
            f"{args.kind} draws its own configurations"
        )
    other = "points" if args.kind == "plane" else "planes"
    if getattr(args, other) is not None:
        raise UrdfcalError(f"--{other} is for --kind {other[:-1]}")


def _check_camera_options(args: argparse.Namespace) -> None:
    """Options that --kind camera cannot take: an error naming them."""
    for flag, given in (
        ("--position-only", args.position_only),
        ("--targets", args.targets),
        ("--poses", args.poses),
        ("--per-joint", args.per_joint),
    ):
        if given:
            raise MeasurementError(
                f"--kind camera draws random configurations that see the marker: drop {flag} "
                "(use --random N)"
            )
    if not args.near_m < args.far_m:
        raise MeasurementError(f"--near-m {args.near_m:g} must be below --far-m {args.far_m:g}")


def run(args: argparse.Namespace) -> int:
    _check_kind_flags(args)
    if args.kind in ("plane", "point"):
        return _run_contact(args)
    chain = chain_from_args(args, csv=True)
    inputs = [args.urdf] + ([args.poses] if args.poses else [])
    out = check_output_path(args.output, inputs=inputs, force=args.force)
    if args.true_urdf:
        if check_output_path(args.true_urdf, inputs=inputs, force=args.force) == out:
            raise OutputError(f"--true-urdf {args.true_urdf} is the -o output: give another path")
    rng = np.random.default_rng(args.seed)
    truth = perturb_robot(chain, rng, offset_mm=args.offset_mm, angle_deg=args.tilt_deg)
    if args.kind == "camera":
        return _camera(args, chain, truth, rng, out, inputs)
    if args.poses:
        q_train = read_configurations(
            args.poses, chain.joints, angle_unit=args.angle_unit, length_unit=args.length_unit
        )
        protocol = f"poses from {Path(args.poses).name}"
    elif args.random:
        q_train = random_configs(chain, args.random, rng, args.margin)
        protocol = f"{args.random} random poses"
    else:
        per_joint = args.per_joint or 7
        q_train = protocol_configs(chain, per_joint, rng, args.margin)
        protocol = f"{per_joint} poses per joint (Shih, Hung & Lin protocol)"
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
    _write(args, chain, truth, out, inputs, data, comments)
    return 0


def _write(args, chain, truth, out, inputs, data, comments, extra=()) -> None:
    """Write the CSV, the ``extra`` (path or None, text, what) files and the true URDF:
    every output complete before any is renamed into place."""
    if (args.angle_unit, args.length_unit) != ("rad", "m"):
        lengths = "prismatic joints" + (" and positions" if data.contact_kind is None else "")
        comments.append(
            f"units: revolute joints in {args.angle_unit}, {lengths} in {args.length_unit} "
            f"(fit --angle-unit {args.angle_unit} --length-unit {args.length_unit})"
        )
    text = write_measurements(
        out, data, comments=comments, angle_unit=args.angle_unit, length_unit=args.length_unit
    )
    files = [(out, text)] + [(path, content) for path, content, _ in extra if path]
    with ExitStack() as stack:
        for path, content in files:
            tmp = stack.enter_context(atomic_output(path, inputs=inputs, force=args.force))
            try:
                tmp.write_text(content, encoding="utf-8", newline="")
            except OSError as err:
                raise OutputError(f"cannot write {path}: {err.strerror}") from err
        if args.true_urdf:
            write_urdf(
                chain.document,
                args.true_urdf,
                origins=truth.origins,
                force=args.force,
                comment=f"true robot simulated by urdfcal {__version__} from "
                f"{Path(args.urdf).name}, seed {args.seed}",
            )
    kind = "camera (world-in-tip pose)" if data.pose_of == "world-in-tip" else data.kind
    train, test = len(data.train.q), len(data.test.q)
    print(f"wrote {out} ({train} train + {test} test rows, {kind} data)")
    for path, what in [(args.true_urdf, "the true robot")] + [(p, w) for p, _, w in extra]:
        if path:
            print(f"wrote {path} ({what})")


def _camera(args, chain, truth, rng, out, inputs) -> int:
    """--kind camera: a camera on the tip sees a marker fixed in the cell (the world)."""
    view = View(fov_deg=args.fov_deg, near_m=args.near_m, far_m=args.far_m)
    tip_T_camera = random_mount(rng, args.mount_mm / 1000.0, args.mount_deg)

    def base_T_camera(q: np.ndarray) -> np.ndarray:
        return truth.chain.fk(q) @ tip_T_camera

    base_T_marker = place_marker(
        base_T_camera(random_configs(chain, 1, rng, args.margin))[0], rng, view
    )
    n_train = args.random or 42
    q = configurations_in_view(
        lambda k: random_configs(chain, k, rng, args.margin),
        base_T_camera,
        base_T_marker,
        n_train + args.test,
        view,
    )
    split = np.array(["train"] * n_train + ["test"] * args.test)
    marker_T_base = invert_transforms(base_T_marker)
    sigma_mm = args.noise_mm if isinstance(args.noise_mm, tuple) else (args.noise_mm,) * 3
    camera_T_marker = invert_transforms(marker_T_base @ base_T_camera(q))
    noisy = add_camera_noise(camera_T_marker, rng, sigma_mm, args.noise_deg)
    data = Measurements.of_rows(
        chain.joints,
        q,
        poses=invert_transforms(noisy),
        split=split,
        path=str(out),
        pose_of="world-in-tip",
    )

    def row_major(T: np.ndarray) -> str:
        return " ".join(repr(float(v)) for v in T.reshape(-1))

    comments = [
        f"urdfcal {__version__} simulate {Path(args.urdf).name} "
        f"(chain {chain.base} -> {chain.tip}), seed {args.seed}: a camera on the tip sees a "
        f"marker (the world frame); {n_train} random poses in view, {args.test} test poses",
        "rows: measured_T_world, the marker in the camera frame (fit --pose-of world-in-tip "
        "--measured-frame estimate)",
        f"view: within {args.fov_deg:g} deg of the optical axis, {args.near_m:g} to "
        f"{args.far_m:g} m, the marker facing the camera within {view.facing_deg:g} deg",
        "noise: Gaussian in the camera frame, std x, y, z "
        + ", ".join(f"{v:g}" for v in sigma_mm)
        + f" mm, {args.noise_deg:g} deg per rotation component",
        "true world_T_base (row-major): " + row_major(marker_T_base),
        "true tip_T_measured (row-major): " + row_major(tip_T_camera),
    ]
    _write(args, chain, truth, out, inputs, data, comments)
    return 0


def _run_contact(args: argparse.Namespace) -> int:
    """``simulate --kind plane|point``: a touch probe on plates, or on fixed points."""
    from urdfcal.cells import format_cells
    from urdfcal.contact_poses import (
        DEFAULT_PROBE,
        plane_contacts,
        point_contacts,
        random_plates,
        random_points,
        spread_counts,
    )

    chain = chain_from_args(args, csv=True)
    inputs = [args.urdf]
    out = check_output_path(args.output, inputs=inputs, force=args.force)
    extra = [p for p in (args.true_urdf, args.true_cells) if p]
    seen = {out}
    for path in extra:
        target = check_output_path(path, inputs=inputs, force=args.force)
        if target in seen:
            raise OutputError(f"{path} is given as two outputs: give another path")
        seen.add(target)
    plane = args.kind == "plane"
    count = (args.planes or 4) if plane else (args.points or 3)
    rows = args.rows or 100
    least = 3 if plane else 2  # fit drops the planes (points) with fewer train rows
    what = "plate" if plane else "point"
    if rows < least * count:
        raise UrdfcalError(
            f"--rows {rows} gives {count} {what}s fewer than {least} rows each: give at least "
            f"{least * count} rows (or fewer {what}s)"
        )
    rng = np.random.default_rng(args.seed)
    truth = perturb_robot(chain, rng, offset_mm=args.offset_mm, angle_deg=args.tilt_deg)
    probe = np.array(args.probe if args.probe is not None else DEFAULT_PROBE, dtype=float)
    sigma_m = (args.sigma_mm or 0.0) / 1000.0
    split_counts = [
        (spread_counts(rows, count), "train"),
        (spread_counts(args.test, count), "test"),
    ]
    if plane:
        plates = random_plates(
            truth.chain, probe, count, rng, size=args.plate_size, margin=args.margin
        )
        ids = tuple(plate.id for plate in plates)
        pieces = [
            (
                plane_contacts(
                    truth.chain, probe, plates, c, rng, margin=args.margin, sigma_m=sigma_m
                ),
                s,
            )
            for c, s in split_counts
            if c.sum()
        ]
        cells = format_cells(plates=plates, probe=probe, comment=_truth_comment(args, chain))
    else:
        points = random_points(truth.chain, probe, count, rng, margin=args.margin)
        ids = tuple(f"P{k + 1}" for k in range(count))
        pieces = [
            (
                point_contacts(
                    truth.chain,
                    probe,
                    points,
                    c,
                    rng,
                    margin=args.margin,
                    sigma_m=sigma_m,
                    ids=list(ids),
                ),
                s,
            )
            for c, s in split_counts
            if c.sum()
        ]
        cells = format_cells(
            points=points, point_ids=ids, probe=probe, comment=_truth_comment(args, chain)
        )
    q = np.concatenate([c.q for c, _ in pieces])
    q = add_joint_noise(chain, q, rng, args.joint_noise_deg or 0.0, args.joint_noise_mm or 0.0)
    data = Measurements.of_rows(
        chain.joints,
        q,
        split=np.concatenate([np.full(len(c.q), s) for c, s in pieces]),
        path=str(out),
        contact=np.concatenate([c.contact for c, _ in pieces]),
        contact_ids=ids,
        contact_kind=args.kind,
    )
    noise = (
        f"noise: N(0, {args.sigma_mm or 0:g} mm) "
        + (
            "along each plate's normal (touch probe trigger)"
            if plane
            else "per axis of the probe centre"
        )
        + f"; joint readings N(0, {args.joint_noise_deg or 0:g} deg) revolute, "
        f"N(0, {args.joint_noise_mm or 0:g} mm) prismatic"
    )
    comments = [
        f"urdfcal {__version__} simulate {Path(args.urdf).name} (chain {chain.base} -> "
        f"{chain.tip}), seed {args.seed}: {args.kind} contact, {count} {what}s, {rows} train "
        f"+ {args.test} test rows",
        noise,
        "true probe on the tip link (m): " + " ".join(repr(float(v)) for v in probe),
        *_cell_comments(cells),
    ]
    _write(
        args, chain, truth, out, inputs, data, comments, [(args.true_cells, cells, "the true cell")]
    )
    return 0


def _truth_comment(args: argparse.Namespace, chain) -> str:
    return (
        f"true {'plates' if args.kind == 'plane' else 'fixed points'} and probe of urdfcal "
        f"{__version__} simulate {Path(args.urdf).name}, seed {args.seed}; in the base link "
        f"frame ({chain.base}) of the true robot, m"
    )


def _cell_comments(cells: str) -> list[str]:
    """The true cell YAML as CSV comment lines (its own comments left out)."""
    return ["true cell (YAML, base link frame, m):"] + [
        "  " + line for line in cells.splitlines() if not line.startswith("#")
    ]
