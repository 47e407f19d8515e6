"""``urdfcal fit robot.urdf data.csv``: identify the robot and write a corrected URDF."""

from __future__ import annotations

import argparse
import contextlib
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from urdfcal import threads
from urdfcal.calibrate import COMPLIANCE, METHODS, MODELS, calibrate, verify_urdf
from urdfcal.cli.common import (
    add_chain_options,
    add_pose_of_option,
    add_quiet_option,
    add_unit_options,
    chain_from_args,
    file_name,
    fraction,
    one_or_three,
    positive,
    print_warnings,
)
from urdfcal.cpc import urdf_from_cpc
from urdfcal.errors import IdentificationError, MeasurementError, OutputError, UrdfError
from urdfcal.export import edit_urdf
from urdfcal.frames import IDENTITY, MEASURED_FRAMES, base_warnings, read_world_T_base
from urdfcal.identify.prior import Prior
from urdfcal.measurements import read_measurements
from urdfcal.output import TemporaryOutput, atomic_output, check_output_path, strict_json
from urdfcal.overlay import FORMATS as OVERLAY_FORMATS
from urdfcal.overlay import overlay_yaml
from urdfcal.progress import Progress
from urdfcal.report import build_report, format_summary
from urdfcal.residuals import camera_errors, orientation_errors, position_errors

LOSSES = ("linear", "huber", "soft_l1", "cauchy")


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "fit",
        help="identify the kinematics from measurements and write a corrected URDF",
        description="Identify the true kinematic parameters from measured tip poses or "
        "positions and write a corrected URDF (only joint origins change, and the last "
        "joint's axis when the tip link is its child).",
    )
    parser.add_argument("urdf", help="the nominal URDF (never modified)")
    parser.add_argument("data", help="measurements CSV (see README: the CSV format)")
    parser.add_argument(
        "-o",
        "--output",
        type=file_name,
        metavar="PATH",
        help="corrected URDF (default: <name>_calibrated.urdf in the current folder)",
    )
    parser.add_argument("--report", type=file_name, metavar="PATH", help="write a JSON report")
    parser.add_argument("--force", action="store_true", help="overwrite existing outputs")
    add_chain_options(parser)
    add_unit_options(parser)
    parser.add_argument(
        "--method",
        choices=METHODS,
        default="auto",
        help="closed-form, refine, or auto: closed form when the data allow it, "
        "then least squares (default auto)",
    )
    parser.add_argument(
        "--world-T-base",
        metavar="identity|FILE",
        help="the measurement frame is known: 'identity' (data in base-link coordinates) or "
        "a JSON file with a 4x4 world_T_base (bare, or under 'world_T_base' as in a fit "
        "report); joint 1's origin is then calibrated and written into the URDF",
    )
    parser.add_argument(
        "--measured-frame",
        choices=MEASURED_FRAMES,
        default="tip",
        help="tip (default): the measured frame is the tip link's; estimate: an unknown frame "
        "fixed to the tip link (a tracked probe), reported as tip_T_measured, while the tool "
        "joints keep their origins (pose data)",
    )
    add_pose_of_option(parser)
    parser.add_argument(
        "--group-tol",
        type=positive,
        default=1e-5,
        metavar="TOL",
        help="joint readings within TOL (rad or m) count as held (default 1e-5)",
    )
    parser.add_argument(
        "--sigma-mm",
        type=one_or_three,
        metavar="S|X,Y,Z",
        help="position noise std of the instrument (default: estimated); three values for "
        "--pose-of world-in-tip: x, y, z of the camera frame",
    )
    parser.add_argument(
        "--sigma-deg",
        type=positive,
        metavar="S",
        help="orientation noise std of the instrument (default: estimated)",
    )
    parser.add_argument(
        "--loss",
        choices=LOSSES,
        default="linear",
        help="robust loss for least squares (default linear)",
    )
    parser.add_argument(
        "--outlier-threshold",
        type=positive,
        default=3.0,
        metavar="K",
        help="list rows whose normalised residual exceeds K (default 3)",
    )
    parser.add_argument(
        "--model",
        choices=MODELS,
        default="auto",
        help="auto: the complete set, with a prior toward the nominal URDF when the evidence "
        "asks for one; full: the complete minimal set; offsets: encoder zero offsets, base and "
        "tool only (default auto)",
    )
    parser.add_argument(
        "--prior-mm",
        type=positive,
        metavar="S",
        help="a Gaussian prior of std S (mm) on every length parameter's change from nominal",
    )
    parser.add_argument(
        "--prior-deg",
        type=positive,
        metavar="S",
        help="a Gaussian prior of std S (deg) on every angle parameter's change from nominal",
    )
    parser.add_argument(
        "--free",
        nargs="+",
        action="extend",
        default=[],
        metavar="NAME",
        help="also free these parameters (names as in the report, e.g. arm_3_joint.rot_z: "
        "joint arm_3's zero offset)",
    )
    parser.add_argument(
        "--fix",
        nargs="+",
        action="extend",
        default=[],
        metavar="NAME",
        help="keep these parameters at their nominal values",
    )
    parser.add_argument(
        "--compliance",
        choices=COMPLIANCE,
        default="auto",
        help="joint compliance under the links' gravity load (URDF inertials): auto when the "
        "BIC asks for it, on, off (default auto); it never changes the -o URDF (see "
        "--compensation)",
    )
    parser.add_argument(
        "--compensation",
        type=file_name,
        metavar="PATH.yaml",
        help="write the compliance term (coefficients, reference torques, gravity model, "
        "provenance) to this YAML and the geometry fitted with it to a URDF beside it "
        "(PATH with .urdf), for a controller that applies it (`urdfcal compensate`); an "
        "error when no term is found",
    )
    parser.add_argument(
        "--drop-outliers",
        action="store_true",
        help="drop the rows over --outlier-threshold and refit once (the report lists them)",
    )
    parser.add_argument(
        "--group-column",
        metavar="NAME",
        help="a CSV column (e.g. session) whose values group the held-out residuals",
    )
    parser.add_argument(
        "--allow-unidentifiable",
        action="store_true",
        help="keep parameter combinations the data do not determine at their "
        "nominal values (listed in the report) instead of stopping",
    )
    parser.add_argument(
        "--accept-poor-fit",
        action="store_true",
        help="write the URDF even when the fit cannot be this robot's (mixed-up data, a "
        "moved tracker, no convergence); the report's judgement says so",
    )
    parser.add_argument(
        "--holdout",
        type=fraction,
        metavar="F",
        help="hold out a random fraction F of the train rows for validation",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed for --holdout (default 0)")
    parser.add_argument(
        "--plot",
        metavar="PATH",
        type=file_name,
        help="write a figure of the residuals and corrections (.png; .html for a page)",
    )
    parser.add_argument(
        "--overlay",
        type=file_name,
        metavar="PATH",
        help="write the calibrated joint origins as YAML for xacro's load_yaml",
    )
    parser.add_argument(
        "--overlay-format",
        choices=OVERLAY_FORMATS,
        default="urdfcal",
        help="urdfcal (origins by joint name, world_T_base, provenance) or ur (Universal "
        "Robots' calibration YAML, for ur_description's kinematics_params; the last joint's "
        "zero and slide keep the tool joints nominal where the fit allows) (default urdfcal)",
    )
    parser.add_argument(
        "--probe",
        type=_probe,
        metavar="X,Y,Z",
        help="plane / point contact data: the probe point in the tip link frame (m), fixed "
        "(default: fitted, from the tip link origin)",
    )
    parser.add_argument(
        "--known-length",
        type=_known_length,
        metavar="A,B,L",
        help="plane / point contact data: the distance L (m) between planes A and B (along "
        "their mean normal; parallel faces) or points A and B, measured independently: fixes "
        "the scale, which contact data cannot see on an arm without prismatic joints",
    )
    add_quiet_option(parser)
    parser.set_defaults(func=run)


def _probe(text: str) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        values = np.array([])
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected X,Y,Z (three numbers, m), got {text!r}")
    if np.max(np.abs(values)) > 10.0:
        raise argparse.ArgumentTypeError(f"{text!r}: more than 10 m from the tip link: give metres")
    return values


def _known_length(text: str) -> tuple[str, str, float]:
    parts = [p.strip() for p in text.rsplit(",", 2)]
    try:
        length = float(parts[2]) if len(parts) == 3 else float("nan")
    except ValueError:
        length = float("nan")
    if len(parts) != 3 or not parts[0] or not parts[1] or not (0 < length < 100):
        raise argparse.ArgumentTypeError(
            f"expected A,B,L (two plane or point ids and their distance in m, 0 < L < 100), "
            f"got {text!r}"
        )
    return parts[0], parts[1], length


def run(args: argparse.Namespace) -> int:
    with Progress("fit", total=4, quiet=args.quiet) as progress:
        return _run(args, progress)


def _run(args: argparse.Namespace, progress: Progress) -> int:
    if isinstance(args.sigma_mm, tuple) and args.pose_of != "world-in-tip":
        raise MeasurementError(
            "--sigma-mm with three values (x, y, z in the camera frame) needs --pose-of "
            "world-in-tip (a camera on the tip seeing a marker); give one value for "
            "tracker data"
        )
    chain = chain_from_args(args, csv=True)
    inputs = [args.urdf, args.data]
    known_base = None
    if args.world_T_base is not None:
        known_base = read_world_T_base(args.world_T_base)
        if args.world_T_base != IDENTITY:
            inputs.append(args.world_T_base)
    output = (
        Path(args.output)
        if args.output is not None
        else Path.cwd() / f"{_stem(Path(args.urdf))}_calibrated.urdf"
    )
    real_output = check_output_path(output, inputs=inputs, force=args.force)
    compensation_urdf = None
    if args.compensation:
        if args.compliance == "off":
            raise IdentificationError(
                "--compensation writes a compliance term: drop --compliance off (or --compensation)"
            )
        compensation_urdf = _compensation_urdf(args.compensation)
    others = {}
    for flag, path in (
        ("--report", args.report),
        ("--plot", args.plot),
        ("--overlay", args.overlay),
        ("--compensation", args.compensation),
        ("--compensation's URDF", compensation_urdf),
    ):
        if path:
            real = check_output_path(path, inputs=inputs, force=args.force)
            if real == real_output:
                raise OutputError(f"{flag} {path} is the -o output: give another path")
            for other, seen in others.items():
                if real == seen:
                    raise OutputError(f"{flag} {path} is the {other} output: give another path")
            others[flag] = real
    try:
        data, warnings = read_measurements(
            args.data,
            chain.joints,
            angle_unit=args.angle_unit,
            length_unit=args.length_unit,
            group_column=args.group_column,
            pose_of=args.pose_of,
        )
    except MeasurementError as exc:
        if args.tip is None and "missing joint column" in str(exc):  # the default tip?
            raise MeasurementError(
                f"{exc} (the chain runs {chain.base} -> {chain.tip}: pass --tip if the data "
                "measure another link)"
            ) from None
        raise
    if args.holdout:
        data = _hold_out(data, args.holdout, args.seed)
    if args.sigma_deg is not None and data.poses is None:
        kind = "contact" if data.contact_kind is not None else "position"
        warnings.append(f"--sigma-deg is not used: {kind} data have no orientation")
    data, dropped = data.trained_targets()
    if dropped and data.contact_kind is not None:
        warnings.append(
            f"{data.contact_kind}(s) {', '.join(dropped)} touched by too few train rows to be "
            "fitted: left out of the fit and of the residuals"
        )
    elif dropped:
        warnings.append(
            f"target(s) {', '.join(dropped)} never seen in a train row: left out of the fit "
            "and of the residuals"
        )
    train, test = data.train, data.test
    test = test if len(test.q) else None
    progress.update(note="identifying")
    threads.allow(threads.fit_work(train, chain.n))
    calibration = calibrate(
        chain,
        train,
        method=args.method,
        group_tol=args.group_tol,
        sigma_mm=args.sigma_mm,
        sigma_deg=args.sigma_deg,
        loss=args.loss,
        outlier_threshold=args.outlier_threshold,
        allow_unidentifiable=args.allow_unidentifiable,
        accept_poor_fit=args.accept_poor_fit,
        model=args.model,
        prior=_prior(args),
        free=tuple(args.free),
        fix=tuple(args.fix),
        compliance=args.compliance,
        drop_outliers=args.drop_outliers,
        progress=lambda note: progress.update(0, note),
        world_T_base=known_base,
        measured_frame=args.measured_frame,
        probe=args.probe,
        known_length=args.known_length,
    )
    compensation = calibration.compensation
    if args.compensation and compensation is None:
        reason = calibration.selection.get("compliance", {}).get("reason", "")
        raise IdentificationError(
            f"--compensation {args.compensation}: no compliance term was found"
            + (f" ({reason})" if reason else "")
            + "; nothing to write: leave --compensation out, or pass --compliance on"
        )
    progress.update(note="exporting")
    exported, text = _export(calibration.model, chain, train, known_base, args)
    if compensation is not None:
        comp_exported, comp_text = _export(compensation.model, chain, train, known_base, args)
    report = build_report(
        chain=chain,
        calibration=calibration,
        exported=exported,
        train=train,
        test=test,
        inputs={"urdf": str(args.urdf), "data": str(args.data), "output": str(output)},
        method=args.method,
        warnings=warnings,
        compensation_base=None if compensation is None else comp_exported.world_T_base,
    )
    if compensation is not None:
        report["compensation"]["files"] = (
            {"yaml": str(args.compensation), "urdf": str(compensation_urdf)}
            if args.compensation
            else None
        )
    if known_base is not None:
        warnings += base_warnings(report["joints"][0], args.world_T_base)
    if "refinement" in report:
        report["refinement"].update(loss=args.loss, outlier_threshold=args.outlier_threshold)
    if args.holdout:
        report["data"]["holdout_lines"] = data.lines[data.split == "test"].tolist()
    if args.overlay:  # before anything is written: a chain the layout cannot hold is an error
        overlay_text, overlay_warnings = overlay_yaml(
            args.overlay_format, chain.document.data, text, chain, exported, report
        )
        warnings.extend(overlay_warnings)
    progress.update(note="checking the written URDF")
    # both files are complete before either is renamed into place: no run leaves one alone
    with atomic_output(output, inputs=inputs, force=args.force, suffix=".urdf") as tmp:
        _write(tmp, text, output)
        position, rotation = verify_urdf(
            tmp.path,
            chain,
            exported.world_T_base,
            calibration.model,
            data.q,
            exported.tip_T_measured,
        )
        report["export_check"] = {
            "max_position_mm": position * 1000.0,
            "max_rotation_deg": float(np.degrees(rotation)),
        }
        with contextlib.ExitStack() as stack:  # the report and plot are renamed first
            if args.report:
                report_text = strict_json(report).encode("utf-8")
                report_tmp = stack.enter_context(
                    atomic_output(args.report, inputs=inputs, force=args.force)
                )
                _write(report_tmp, report_text, args.report)
            if args.compensation:
                _write_compensation(
                    stack,
                    args,
                    inputs,
                    chain,
                    train,
                    compensation,
                    comp_exported,
                    comp_text,
                    compensation_urdf,
                    data.q,
                )
            if args.overlay:
                overlay_tmp = stack.enter_context(
                    atomic_output(args.overlay, inputs=inputs, force=args.force)
                )
                _write(overlay_tmp, overlay_text.encode("utf-8"), args.overlay)
            if args.plot:
                from urdfcal.plots import plot_fit

                errors = {"train": _plot_errors(calibration, train)}
                if test is not None:
                    errors["test"] = _plot_errors(calibration, test)
                scene = None
                if str(args.plot).lower().endswith(".html") and data.contact_kind is None:
                    scene = _scene(chain, tmp.path, calibration, exported, data)
                plot_fit(
                    args.plot,
                    report=report,
                    errors=errors,
                    inputs=inputs,
                    force=args.force,
                    scene=scene,
                )
    progress.close()  # the summary below starts on a clean line
    if calibration.verdict is not None and calibration.verdict.poor:
        warnings.append(f"written with --accept-poor-fit: {calibration.verdict.summary()}")
    print_warnings(warnings, args.quiet)  # after success only: a failed run prints one line
    if not args.quiet:
        print(format_summary(report, angle_unit=args.angle_unit, length_unit=args.length_unit))
        written = [str(output)] + [
            str(p)
            for p in (args.report, args.plot, args.overlay, args.compensation, compensation_urdf)
            if p
        ]
        print(f"\nwrote {', '.join(written)}")
        if calibration.refinement is not None and not calibration.refinement.converged:
            print(
                "urdfcal: warning: least squares did not converge; see the report", file=sys.stderr
            )
    return 0


def _scene(chain, written: Path, calibration, exported, data) -> dict:
    """The 3-D view's data: the chain of the URDF as given and as written to ``written``."""
    from urdfcal.chain import load_chain
    from urdfcal.view3d import build_scene

    return build_scene(
        chain=chain,
        calibrated_chain=load_chain(written, base=chain.base, tip=chain.tip),
        nominal=calibration.nominal,
        calibrated=calibration.model,
        world_T_base=exported.world_T_base,
        data=data,
        nominal_targets=calibration.nominal_targets,
        targets=calibration.targets,
    )


def _plot_errors(calibration, data) -> dict:
    """Per-observation errors of the nominal and calibrated models for :func:`plot_fit`:
    {"nominal" | "calibrated": {position_mm (M,), orientation_deg (N,) | None, lines (M,)}};
    position_mm of camera rows (world-in-tip) is the marker's error in the camera frame."""
    if data.poses is not None or data.contact_kind is not None:
        lines = data.lines
    else:  # one entry per seen target, row-major like position_errors
        seen = np.all(np.isfinite(data.points), axis=2)
        lines = np.broadcast_to(data.lines[:, None], seen.shape)[seen]
    out = {}
    for which, model, targets, rows in (
        ("nominal", calibration.nominal, calibration.nominal_targets, data),
        ("calibrated", calibration.model, calibration.targets, data),
    ):
        orientation = orientation_errors(model, rows)
        camera = camera_errors(model, rows)  # camera rows: the marker in the camera frame
        out[which] = {
            "position_mm": 1000.0
            * (
                position_errors(model, rows, targets)
                if camera is None
                else np.linalg.norm(camera, axis=1)
            ),
            "orientation_deg": None if orientation is None else np.degrees(orientation),
            "lines": lines,
        }
    return out


def _export(model, chain, train, known_base, args):
    """(UrdfOrigins, URDF bytes) of ``model``: the input URDF with the new origins and axes
    (no comment is added: every byte off the edited origins stays the input's)."""
    exported = urdf_from_cpc(
        model,
        chain,
        hold_last_link=train.poses is None,
        world_T_base=known_base,
        measured_frame=args.measured_frame == "estimate",
        hold_tool=args.overlay_format == "ur",  # the UR layout has no tool entries
    )
    try:
        text = edit_urdf(chain.document.data, origins=exported.origins, axes=exported.axes)
    except UrdfError as err:
        raise UrdfError(f"{args.urdf}: {err}") from None
    return exported, text


def _compensation_urdf(path: str) -> Path:
    """The compensated URDF's path: the YAML's, with ``.urdf`` for its suffix."""
    yaml_path = Path(path)
    if yaml_path.suffix.lower() == ".urdf":
        raise OutputError(
            f"--compensation {path}: give the YAML's path (e.g. comp.yaml); its URDF is "
            "written beside it"
        )
    return yaml_path.with_suffix(".urdf")


def _write_compensation(
    stack, args, inputs, chain, train, compensation, exported, text, urdf_path, q
) -> None:
    """Write the compensated URDF (checked against its model on rows q like the -o URDF)
    and the compensation YAML, each complete before the -o output is renamed into place."""
    from urdfcal.compensation import compensation_yaml  # imports yaml: only when asked

    urdf_tmp = stack.enter_context(
        atomic_output(urdf_path, inputs=inputs, force=args.force, suffix=".urdf")
    )
    _write(urdf_tmp, text, urdf_path)
    verify_urdf(
        urdf_tmp.path, chain, exported.world_T_base, compensation.model, q, exported.tip_T_measured
    )
    targets = None
    if compensation.targets is not None:
        targets = dict(zip(train.target_ids, compensation.targets, strict=True))
    yaml_text = compensation_yaml(
        compensation.compliance,
        chain,
        urdf=urdf_path.name,
        world_T_base=exported.world_T_base,
        tip_T_measured=exported.tip_T_measured,
        targets=targets,
        inputs={"urdf": args.urdf, "data": args.data},
    )
    yaml_tmp = stack.enter_context(
        atomic_output(args.compensation, inputs=inputs, force=args.force)
    )
    _write(yaml_tmp, yaml_text.encode("utf-8"), args.compensation)


def _prior(args: argparse.Namespace) -> Prior | None:
    """The prior set by hand with --prior-mm / --prior-deg, or None."""
    if args.prior_mm is None and args.prior_deg is None:
        return None
    return Prior(
        length_m=None if args.prior_mm is None else args.prior_mm / 1000.0,
        angle_rad=None if args.prior_deg is None else float(np.deg2rad(args.prior_deg)),
        zero_rad=None if args.prior_deg is None else float(np.deg2rad(args.prior_deg)),
    )


def _stem(path: Path) -> str:
    """The file name without ``.xacro`` and ``.urdf``: robot.urdf.xacro -> robot."""
    name = path.name
    for suffix in (".xacro", ".urdf"):
        name = name[: -len(suffix)] if name.lower().endswith(suffix) and name != suffix else name
    return name


def _write(tmp: TemporaryOutput, data: bytes, target) -> None:
    try:
        tmp.write_bytes(data)
    except OSError as err:
        raise OutputError(f"cannot write {target}: {err.strerror}") from err


def _hold_out(data, fraction_: float, seed: int):
    """Move a seeded random fraction of the train rows to the test split."""
    train_rows = np.flatnonzero(data.split == "train")
    count = int(round(fraction_ * len(train_rows)))
    chosen = np.random.default_rng(seed).choice(train_rows, size=count, replace=False)
    split = data.split.copy()
    split[chosen] = "test"
    return replace(data, split=split)
