"""The text summary that ``urdfcal fit`` prints: per-joint changes, before/after residuals,
the model, the train ranges and predicted accuracy, the notes and the least squares, all
read from the report dict of :func:`urdfcal.report.report.build_report` (mm, deg, and the
joint units asked for)."""

from __future__ import annotations

import numpy as np

from urdfcal.identify.diagnostics import robust_loss_helps
from urdfcal.report.ranges import format_prediction, format_ranges
from urdfcal.robot.export import origin_from_transform

__all__ = ["format_summary"]


def format_summary(report: dict, *, angle_unit: str = "rad", length_unit: str = "m") -> str:
    """A short human-readable summary: per-joint changes and before/after residuals, the
    train ranges (joint values in ``angle_unit`` and ``length_unit``) and the predicted
    accuracy."""
    lines = [
        f"method: {report['method']['path']} ({report['method']['reason']})",
        "",
        *_joint_lines(report),
        "",
        *_residual_lines(report),
        *_model_lines(report),
    ]
    if report.get("dropped_rows"):
        rows = ", ".join(str(o["line"]) for o in report["dropped_rows"][:10])
        lines.append(f"  dropped outliers (file lines): {rows}")
    if report.get("joint_ranges"):
        lines += [
            "",
            *format_ranges(report["joint_ranges"], angle_unit=angle_unit, length_unit=length_unit),
        ]
    if report.get("prediction"):
        lines += format_prediction(report["prediction"])
    if report.get("tip_T_measured") is not None:
        xyz, rpy = origin_from_transform(np.array(report["tip_T_measured"]))
        lines += [
            "",
            f"tip_T_measured (the measured frame in {report['chain']['tip']}): xyz "
            f"{' '.join(f'{v:.6f}' for v in xyz)} m, rpy {' '.join(f'{v:.6f}' for v in rpy)} rad",
        ]
    if report.get("probe_xyz_m") is not None:
        lines += ["", _contact_lines(report)]
    if report.get("notes"):
        lines += [""] + [f"note: {text}" for text in report["notes"]]
    if report.get("refinement"):
        lines += ["", *_refinement_lines(report)]
    return "\n".join(lines)


def _joint_lines(report: dict) -> list[str]:
    """The per-joint table: origin change (mm), rotation and axis tilt (deg)."""
    lines = [
        f"{'joint':<28} {'type':<10} {'Δ origin mm':>12} {'Δ rot deg':>10} {'axis tilt deg':>13}"
    ]
    kind = report["data"]["kind"]
    for k, j in enumerate(report["joints"]):
        c = j["change"]
        if k == 0 and kind in ("plane", "point"):
            lines.append(
                f"{j['name']:<28} {j['type']:<10} kept nominal: not separable from where the "
                f"{kind}s are (see the note below)"
            )
            continue
        if c.get("in_world_T_base"):
            lines.append(
                f"{j['name']:<28} {j['type']:<10} in world_T_base: not separable from the "
                "measurement frame (see the note below)"
            )
            continue
        lines.append(
            f"{j['name']:<28} {j['type']:<10} {c['translation_mm']:>12.3f} "
            f"{c['rotation_deg']:>10.4f} {c['axis_deg']:>13.4f}"
        )
    return lines


def _residual_row(label: str, entry: dict | None) -> list[str]:
    """One residual line (mm, deg) and, for camera data, its camera-frame line; none when
    ``entry`` has no positions."""
    if entry is None or entry["position_mm"] is None:
        return []
    p, o = entry["position_mm"], entry["orientation_deg"]
    ori = f"{o['mean']:>9.4f} {o['max']:>9.4f}" if o else f"{'-':>9} {'-':>9}"
    lines = [
        f"{label:<28} {p['count']:>6d} {p['mean']:>9.4f} {p['rms']:>9.4f} {p['max']:>9.4f} {ori}"
    ]
    camera = entry.get("camera_mm")
    if camera:
        lines.append(
            "  in the camera frame, rms x, y, z "
            + ", ".join(f"{camera[a]['rms']:.4f}" for a in "xyz")
            + f" mm; 3-D mean {camera['total']['mean']:.4f} mm"
        )
    return lines


def _residual_lines(report: dict) -> list[str]:
    """The residual table: train and test, nominal / calibrated (/ compensated), then the
    held-out rows by target, plane, point and group."""
    lines = [
        f"{'residuals':<28} {'rows':>6} {'mean mm':>9} {'rms mm':>9} {'max mm':>9} "
        f"{'mean deg':>9} {'max deg':>9}",
    ]
    compensated = "compensated" in report["residuals"]["train"]
    labels = {
        "nominal": "nominal",
        "calibrated": "calibrated URDF alone" if compensated else "calibrated",
        "compensated": "compensated URDF+term",
    }
    for split in ("train", "test"):
        for which, label in labels.items():
            lines += _residual_row(f"{split} {label}", report["residuals"][split].get(which))
    by = report["residuals"].get("test_by", {})
    if by:
        lines.append("held-out, calibrated, by target / plane / point / group:")
    for tid, entry in by.get("target", {}).items():
        lines += _residual_row(f"  target {tid}", entry)
    for kind in ("plane", "point"):
        for cid, entry in by.get(kind, {}).items():
            lines += _residual_row(f"  {kind} {cid}", entry)
    for value, entry in by.get("group", {}).items():
        lines += _residual_row(f"  {value} nominal"[:28], entry["nominal"])
        lines += _residual_row(f"  {value} calibrated"[:28], entry["calibrated"])
        if "compensated" in entry:
            lines += _residual_row(f"  {value} compensated"[:28], entry["compensated"])
    return lines


def _model_lines(report: dict) -> list[str]:
    """The model decision and its parameter count, and the compliance terms of the
    compensation (deg per N·m)."""
    lines = []
    model = report.get("model", {})
    if model.get("decision"):
        effective = model.get("effective_parameters")
        count = (
            f"; {model['parameters']} parameters, {effective:.1f} effective"
            if effective is not None and "parameters" in model
            else ""
        )
        lines += ["", f"model: {model['decision']}{count}"]
    terms = report.get("compensation", {}).get("compliance_terms", {})
    if terms:
        lines.append(
            "  compensation (not in the -o URDF: fit --compensation writes it with its own "
            "URDF; urdfcal compensate applies it):"
        )
    for name, term in terms.items():
        lines.append(
            f"    compliance {name}: {term['deg_per_nm']:.4g} ± {term['std_deg_per_nm']:.2g} "
            "deg/N·m"
        )
    return lines


def _contact_lines(report: dict) -> str:
    """The probe and the planes / points of a contact fit, with their stds, as text."""

    def mm(values) -> str:
        return " ".join("?" if v is None else f"{v * 1000:.4f}" for v in values)

    tip = report["chain"]["tip"]
    lines = [
        f"probe (in {tip}): {mm(report['probe_xyz_m'])} mm, std {mm(report['probe_std_m'])} mm"
    ]
    for cid, plane in report.get("planes", {}).items():
        std = plane["std"]
        tilt = "?" if std["tilt_deg"] is None else f"{std['tilt_deg']:.4f}"
        offset = "?" if std["offset_m"] is None else f"{std['offset_m'] * 1000:.4f}"
        normal = " ".join(f"{v:+.6f}" for v in plane["normal"])
        lines.append(
            f"  plane {cid}: normal {normal}, offset {plane['offset_m'] * 1000:.4f} mm "
            f"(std {tilt} deg, {offset} mm)"
        )
    for cid, point in report.get("points", {}).items():
        lines.append(f"  point {cid}: {mm(point['xyz_m'])} mm (std {mm(point['std_m'])} mm)")
    return "\n".join(lines)


def _refinement_lines(report: dict) -> list[str]:
    """The least squares: convergence, noise (mm, deg), rank and condition, what is not
    identifiable and the outliers' file lines."""
    ref = report["refinement"]
    axes = ref.get("sigma_mm_camera")
    sig = (
        "σ camera x, y, z = " + ", ".join(f"{axes[a]:.4g}" for a in "xyz") + " mm"
        if axes
        else f"σ = {ref['sigma_mm']:.4g} mm"
    ) + (f", {ref['sigma_deg']:.4g} deg" if ref.get("sigma_deg") is not None else "")
    lines = [
        "least squares: "
        f"{'converged' if ref['converged'] else 'NOT CONVERGED: ' + ref['message']}; "
        f"{sig} ({'estimated' if ref['sigma_estimated'] else 'given'}); rank {ref['rank']}/"
        f"{ref['parameters']}, condition {ref['condition']:.3g}"
    ]
    for text in ref["unidentifiable"]:
        lines.append(f"  not identifiable: {text}")
    if ref["outliers"]:
        rows = ", ".join(str(o["line"]) for o in ref["outliers"][:10])
        more = "" if len(ref["outliers"]) <= 10 else f" and {len(ref['outliers']) - 10} more"
        hint = robust_loss_helps(
            [o["normalised_residual"] for o in ref["outliers"]],
            ref.get("outlier_threshold", 3.0),
            report["data"]["rows"]["train"],
        )
        lines.append(
            f"  outliers (file lines): {rows}{more}; they are kept in the fit"
            + (" (--loss huber limits their pull)" if hint and ref.get("loss") == "linear" else "")
        )
    return lines
