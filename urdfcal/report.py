"""The ``fit`` report: a JSON-ready dict and a short text summary.

Matrices and offsets in the report are in metres and radians (URDF units); changes and
residuals are in millimetres and degrees, as their keys say.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal import __version__
from urdfcal.calibrate import Calibration
from urdfcal.chain import Chain
from urdfcal.cpc import UrdfOrigins
from urdfcal.export import origin_from_transform
from urdfcal.identify.diagnostics import robust_loss_helps
from urdfcal.residuals import orientation_errors, position_errors, summary


def residual_summary(model, targets, data) -> dict | None:
    """Position (mm) and orientation (deg) error statistics of ``model`` on ``data``."""
    if data is None or len(data.q) == 0:
        return None
    return {
        "position_mm": summary(position_errors(model, data, targets), 1000.0),
        "orientation_deg": summary(orientation_errors(model, data), np.degrees(1.0)),
    }


def _origin(T: np.ndarray) -> dict:
    xyz, rpy = origin_from_transform(T)
    return {"xyz": xyz.tolist(), "rpy": rpy.tolist()}


def joint_changes(chain: Chain, exported: UrdfOrigins) -> list[dict]:
    """Per chain joint (actuated, then the fixed tool joints): nominal and calibrated
    origin and axis, and the change (mm, deg)."""
    rows = []
    entries = [
        (j.name, "continuous" if j.continuous else j.type, j.parent_T_joint, j.axis)
        for j in chain.joints
    ]
    entries += [
        (name, "fixed", origin, None) for name, origin in zip(chain.tool_joints, chain.tool_origins)
    ]
    for name, kind, origin, axis in entries:
        new = exported.origins.get(name, origin)
        new_axis = exported.axes.get(name, axis)
        delta = np.linalg.inv(origin) @ new
        rows.append(
            {
                "name": name,
                "type": kind,
                "nominal": {**_origin(origin), "axis": None if axis is None else axis.tolist()},
                "calibrated": {
                    **_origin(new),
                    "axis": None if new_axis is None else new_axis.tolist(),
                },
                "change": {
                    "translation_mm": float(np.linalg.norm(new[:3, 3] - origin[:3, 3]) * 1000.0),
                    "rotation_deg": float(
                        np.degrees(Rotation.from_matrix(delta[:3, :3]).magnitude())
                    ),
                    "axis_deg": 0.0
                    if axis is None
                    else float(np.degrees(np.arccos(np.clip(axis @ new_axis, -1.0, 1.0)))),
                },
            }
        )
    return rows


def build_report(
    *,
    chain: Chain,
    calibration: Calibration,
    exported: UrdfOrigins,
    train,
    test,
    inputs: dict,
    method: str,
    warnings: list[str],
) -> dict:
    """The JSON report of a fit (see README, "Report")."""
    cal = calibration
    report: dict = {
        "urdfcal_version": __version__,
        "inputs": inputs,
        "chain": {"base": chain.base, "tip": chain.tip, "joints": chain.names},
        "data": {
            "kind": train.kind,
            "rows": {
                "train": int(len(train.q)),
                "test": int(len(test.q)) if test is not None else 0,
            },
            "ignored_columns": list(train.ignored_columns),
            "warnings": warnings,
        },
        "method": {"requested": method, "path": cal.path, "reason": cal.reason},
        "world_T_base": exported.world_T_base.tolist(),
        "joints": joint_changes(chain, exported),
        "residuals": {
            "train": {
                "nominal": residual_summary(cal.nominal, cal.nominal_targets, train),
                "calibrated": residual_summary(cal.model, cal.targets, train),
            },
            "test": {
                "nominal": residual_summary(cal.nominal, cal.nominal_targets, test),
                "calibrated": residual_summary(cal.model, cal.targets, test),
            },
        },
    }
    notes = []
    if train.poses is None:
        notes.append(
            "tool orientation: not observable from position data; the tip frame keeps its "
            "nominal orientation relative to the last link"
        )
    if not chain.tool_joints:
        notes.append(
            f"the tip link {chain.tip} is the last joint's own child: the measured frame is "
            "taken as that link's frame, so no tool offset is fitted (add a fixed tool link "
            "to the URDF to calibrate one)"
        )
    report["notes"] = notes
    if cal.targets is not None:
        report["targets"] = {
            tid: {"tip_xyz_m": t.tolist(), "nominal_fit_tip_xyz_m": n.tolist()}
            for tid, t, n in zip(train.target_ids, cal.targets, cal.nominal_targets)
        }
    if cal.closed_form is not None:
        report["closed_form"] = [
            {
                "joint": f.name,
                "pairs": f.pairs,
                "max_motion": f.max_motion,
                "rms_axis_residual": f.rms_axis_residual,
            }
            for f in cal.closed_form.joints
        ]
    if cal.refinement is not None:
        report["refinement"] = refinement_report(cal.refinement, train, test)
    return report


def refinement_report(result, train, test) -> dict:
    """Weights, identifiability, uncertainty and outliers of a least-squares fit."""
    stds = {}
    for name, std in zip(result.parameter_names, result.parameter_std):
        angular = ".rot_" in name
        stds[name + ("_deg" if angular else "_mm")] = (
            None if not np.isfinite(std) else float(np.degrees(std) if angular else std * 1000.0)
        )
    out = {
        "converged": bool(result.converged),
        "message": result.message,
        "iterations": int(result.iterations),
        "sigma_mm": result.sigma_mm,
        "sigma_deg": result.sigma_deg,
        "sigma_estimated": bool(result.sigma_estimated),
        "parameters": int(result.n_parameters),
        "rank": int(result.rank),
        "condition": float(result.condition),
        "unidentifiable": list(result.unidentifiable),
        "parameter_std": stds,
        "outliers": [dict(o) for o in result.outliers],
    }
    for label, data in (("train", train), ("test", test)):
        if data is not None and len(data.q):
            std = result.predicted_position_std(data.q) * 1000.0
            out[f"predicted_position_std_mm_{label}"] = {
                "mean": float(np.mean(std)),
                "max": float(np.max(std)),
            }
    return out


def format_summary(report: dict) -> str:
    """A short human-readable summary: per-joint changes and before/after residuals."""
    lines = [
        f"method: {report['method']['path']} ({report['method']['reason']})",
        "",
        f"{'joint':<28} {'type':<10} {'Δ origin mm':>12} {'Δ rot deg':>10} {'Δ axis deg':>10}",
    ]
    for j in report["joints"]:
        c = j["change"]
        lines.append(
            f"{j['name']:<28} {j['type']:<10} {c['translation_mm']:>12.3f} "
            f"{c['rotation_deg']:>10.4f} {c['axis_deg']:>10.4f}"
        )
    lines += [
        "",
        f"{'residuals':<28} {'rows':>6} {'mean mm':>9} {'rms mm':>9} {'max mm':>9} "
        f"{'mean deg':>9} {'max deg':>9}",
    ]
    for split in ("train", "test"):
        for which in ("nominal", "calibrated"):
            entry = report["residuals"][split][which]
            if entry is None:
                continue
            p, o = entry["position_mm"], entry["orientation_deg"]
            ori = f"{o['mean']:>9.4f} {o['max']:>9.4f}" if o else f"{'-':>9} {'-':>9}"
            lines.append(
                f"{split + ' ' + which:<28} {p['count']:>6d} {p['mean']:>9.4f} {p['rms']:>9.4f} "
                f"{p['max']:>9.4f} {ori}"
            )
    if report.get("notes"):
        lines += [""] + [f"note: {text}" for text in report["notes"]]
    ref = report.get("refinement")
    if ref:
        lines.append("")
        sig = f"σ = {ref['sigma_mm']:.4g} mm" + (
            f", {ref['sigma_deg']:.4g} deg" if ref.get("sigma_deg") is not None else ""
        )
        lines.append(
            "least squares: "
            f"{'converged' if ref['converged'] else 'NOT CONVERGED: ' + ref['message']}; "
            f"{sig} ({'estimated' if ref['sigma_estimated'] else 'given'}); rank {ref['rank']}/"
            f"{ref['parameters']}, condition {ref['condition']:.3g}"
        )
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
                + (
                    " (--loss huber limits their pull)"
                    if hint and ref.get("loss") == "linear"
                    else ""
                )
            )
    return "\n".join(lines)
