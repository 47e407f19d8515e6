"""The ``fit`` report: a JSON-ready dict (its text summary: :mod:`urdfcal.report.summary`).

Matrices and offsets in the report are in metres and radians (URDF units); changes and
residuals are in millimetres and degrees, as their keys say.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal import __version__
from urdfcal.identify.calibrate import Calibration
from urdfcal.model.cpc import UrdfOrigins
from urdfcal.model.frames import turn_and_slide
from urdfcal.report.observer_notes import observer_frames_note
from urdfcal.report.ranges import (
    predict_over_limits,
    train_ranges,
)
from urdfcal.report.residuals import (
    camera_errors,
    camera_summary,
    pose_errors,
    position_errors,
    summary,
)
from urdfcal.robot.chain import Chain
from urdfcal.robot.export import origin_from_transform
from urdfcal.robot.path import PathChain


def residual_summary(model, targets, data, errors=None) -> dict | None:
    """Position (mm) and orientation (deg) error statistics of ``model`` on ``data``; for
    world-in-tip (camera) data also ``camera_mm``, the marker position error in the camera
    frame per axis and in all (:func:`~urdfcal.report.residuals.camera_summary`), for an
    observer's points with a std per axis (``data.axes``) that of the points.
    ``errors``: the per-row (position, orientation) errors (m, rad) of pose rows, if known."""
    if data is None or len(data.q) == 0:
        return None
    if errors is not None:
        position, orientation = errors
    elif data.poses is not None:
        position, orientation = pose_errors(model, data)  # one FK pass for both
    else:
        position, orientation = position_errors(model, data, targets), None
    out = {
        "position_mm": summary(position, 1000.0),
        "orientation_deg": summary(orientation, np.degrees(1.0)),
    }
    camera = camera_errors(model, data, targets)
    if camera is not None:
        out["camera_mm"] = camera_summary(camera)
    return out


def _origin(T: np.ndarray, near: list[float] | None = None) -> dict:
    """xyz (m) and rpy (rad) of T; of the equivalent rpy, the one closest to ``near``."""
    xyz, rpy = origin_from_transform(T, near)
    return {"xyz": xyz.tolist(), "rpy": rpy.tolist()}


def joint_changes(chain: Chain, exported: UrdfOrigins, *, base_known: bool = True) -> list[dict]:
    """Per chain joint (actuated, then the fixed tool joints): nominal and calibrated
    origin and axis, and the change (mm, deg): ``axis_deg`` is the tilt of the joint axis
    in the parent link frame (what the new origin and axis express together), and
    ``in_world_T_base`` says that the joint's origin is kept because world_T_base holds
    its error (joint 1, unless ``base_known``: a given world_T_base, or contact data, which
    have none)."""
    rows = []
    for k, (name, kind, origin, axis) in enumerate(chain.origin_entries()):
        new = exported.origins.get(name, origin)
        new_axis = exported.axes.get(name, axis)
        delta = np.linalg.inv(origin) @ new
        tilt = 0.0
        if axis is not None:  # the angle from atan2, accurate also when tiny
            u, v = origin[:3, :3] @ axis, new[:3, :3] @ new_axis
            tilt = float(np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v)), u @ v)))
        nominal = _origin(origin)
        rows.append(
            {
                "name": name,
                "type": kind,
                "nominal": {**nominal, "axis": None if axis is None else axis.tolist()},
                "calibrated": {
                    **_origin(new, nominal["rpy"]),
                    "axis": None if new_axis is None else new_axis.tolist(),
                },
                "change": {
                    "translation_mm": float(np.linalg.norm(new[:3, 3] - origin[:3, 3]) * 1000.0),
                    "rotation_deg": float(
                        np.degrees(Rotation.from_matrix(delta[:3, :3]).magnitude())
                    ),
                    "axis_deg": tilt,
                    "in_world_T_base": k == 0 and not base_known,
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
    compensation_base: np.ndarray | None = None,
) -> dict:
    """The JSON report of a fit (see README, "Report"); ``compensation_base`` (4, 4): the
    world_T_base of the compensation's exported URDF, when there is one."""
    cal = calibration
    report = _report_head(chain, cal, exported, train, test, inputs, method, warnings)
    if cal.compensation is not None:
        report["compensation"] = compensation_report(cal, compensation_base)
    breakdowns = residual_breakdowns(cal, test)
    if breakdowns:
        report["residuals"]["test_by"] = breakdowns
    if cal.dropped:
        report["dropped_rows"] = [dict(o) for o in cal.dropped]
    if cal.verdict is not None:
        report["judgement"] = cal.verdict.report()
    if exported.tip_T_measured is not None:
        report["tip_T_measured"] = exported.tip_T_measured.tolist()
    contact = getattr(train, "contact_kind", None) is not None
    if contact:
        report.update(contact_report(cal, exported.world_T_base))
    report["notes"] = _notes(chain, cal, exported, train, report["frames"], contact)
    if cal.targets is not None and not contact:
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
    std_of = None if cal.refinement is None else _once_on(cal.refinement, train.q)
    if cal.refinement is not None:
        report["refinement"] = refinement_report(cal.refinement, train, test, std_of)
    report["joint_ranges"] = [r.as_dict() for r in train_ranges(chain, train.q)]
    if std_of is not None:  # the covariance comes from the least squares
        predicted = predict_over_limits(std_of, chain, train.q)
        report["prediction"] = predicted.as_dict()  # of the written URDF (no compliance)
    return report


def _judged(cal: Calibration, rows, which: str) -> tuple | None:
    """The judge's per-row errors (position m, orientation rad) of the ``which`` model
    ("calibrated" or "nominal") on ``rows``, when it computed them for these very rows and
    model (:attr:`~urdfcal.identify.judge.Verdict.errors`); else None."""
    errors = {} if cal.verdict is None else cal.verdict.errors
    if errors.get("rows") is not rows or rows is None:
        return None
    model, position, orientation = errors[which]
    return (
        (position, orientation)
        if model is (cal.model if which == "calibrated" else cal.nominal)
        else None
    )


def _once_on(result, q_train: np.ndarray):
    """``result.predicted_position_std``, computed once for the train rows ``q_train`` (the
    refinement entry and the prediction both take it: a pass over every row each)."""
    memo: list[np.ndarray] = []

    def std_of(q: np.ndarray) -> np.ndarray:
        if q is not q_train:
            return result.predicted_position_std(q)
        if not memo:
            memo.append(result.predicted_position_std(q))
        return memo[0]

    return std_of


def _report_head(
    chain: Chain,
    cal: Calibration,
    exported: UrdfOrigins,
    train,
    test,
    inputs: dict,
    method: str,
    warnings: list[str],
) -> dict:
    """The report's first keys, in order: version, inputs, chain, data, method,
    world_T_base (4, 4, m), frames, joints, residuals (mm, deg) and model."""
    return {
        "urdfcal_version": __version__,
        "inputs": inputs,
        "chain": {"base": chain.base, "tip": chain.tip, "joints": chain.names},
        "data": {
            "kind": train.kind,
            "pose_of": getattr(train, "pose_of", "tip-in-world"),
            "rows": {
                "train": int(len(train.q)),
                "test": int(len(test.q)) if test is not None else 0,
            },
            "ignored_columns": list(train.ignored_columns),
            "warnings": warnings,
        },
        "method": {"requested": method, "path": cal.path, "reason": cal.reason},
        "world_T_base": exported.world_T_base.tolist(),
        "frames": frames_report(chain, cal, exported),
        # contact data have no measurement frame: joint 1's error is in the contacts' poses
        "joints": joint_changes(
            chain,
            exported,
            base_known=cal.world_T_base is not None
            or getattr(train, "contact_kind", None) is not None,
        ),
        "residuals": {
            split: {
                "nominal": residual_summary(
                    cal.nominal, cal.nominal_targets, rows, _judged(cal, rows, "nominal")
                ),
                "calibrated": residual_summary(
                    cal.model, cal.targets, rows, _judged(cal, rows, "calibrated")
                ),
                **(
                    {"compensated": _compensated(cal, rows)} if cal.compensation is not None else {}
                ),
            }
            for split, rows in (("train", train), ("test", test))
        },
        "model": model_report(cal),
    }


def _notes(
    chain: Chain,
    cal: Calibration,
    exported: UrdfOrigins,
    train,
    frames: dict,
    contact: bool,
) -> list[str]:
    """The report's notes: what the frames (or the contacts) leave to world_T_base, what
    position data cannot show, and what a tip link without a tool offset means."""
    if contact:
        notes = [contact_note(chain, cal)]
    elif isinstance(chain, PathChain):  # an observer's: its own words
        camera = getattr(train, "pose_of", "") == "world-in-tip"
        notes = [observer_frames_note(chain, frames, camera=camera)]
    else:
        notes = [frames_note(chain, frames)]
    if not contact and train.poses is None:
        notes.append(
            "tool orientation: not observable from position data; the tip frame keeps its "
            "nominal orientation relative to the last link"
        )
    if not chain.tool_joints and cal.measured_frame == "tip":
        last = chain.joints[-1].name
        notes.append(
            f"the tip link {chain.tip} is the last joint's own child: the measured frame is "
            f"taken as that link's frame, whose origin a URDF puts on the axis of {last}, so "
            "no tool offset is fitted (add a fixed tool link to the URDF to calibrate one)"
        )
        if last in exported.axes:
            notes.append(
                f"the <axis> of {last} is rewritten: the measured {chain.tip} frame is tilted "
                "to that joint's axis, and only the axis can hold the tilt"
            )
    return notes


def contact_note(chain: Chain, cal: Calibration) -> str:
    """Plain words on what contact data cannot see: the base, the probe's share of the last
    joint, and (without prismatic joints) the scale."""
    kind = cal.targets.kind
    return (
        f"{kind} contact data: the {kind}s are fitted in the {chain.base} frame, whose pose in "
        f"the cell is not observed: {chain.joints[0].name}'s origin (its zero offset and "
        f"height included) is kept nominal (any rigid motion of the arm moves the {kind}s "
        "with it); the probe point's turn about and slide along the last joint's axis are "
        f"not observable (the probe is reported, not written); {cal.refinement.contact.scale}"
    )


def contact_report(cal: Calibration, world_T_base: np.ndarray) -> dict:
    """``probe_xyz_m``, ``probe_std_m`` and ``planes`` (id -> normal, offset_m, std:
    tilt_deg, offset_m) or ``points`` (id -> xyz_m, std_m) of a contact fit, in the written
    URDF's base link frame (the model's world is ``world_T_base`` of it: the export may
    spend a turn about and a slide along joint 1's axis there)."""
    fit = cal.refinement.contact
    g = fit.geometry
    R, t = world_T_base[:3, :3], world_T_base[:3, 3]
    if g.kind == "plane":
        normals = g.planes[:, :3] @ R  # Rᵀ n
        g = replace(g, planes=np.column_stack([normals, g.planes[:, 3] - g.planes[:, :3] @ t]))
    else:
        g = replace(g, points=(g.points - t) @ R)

    def number(v: float, scale: float = 1.0) -> float | None:
        return None if not np.isfinite(v) else float(v * scale)

    out: dict = {"probe_xyz_m": g.probe.tolist(), "probe_std_m": [number(v) for v in fit.probe_std]}
    if g.kind == "plane":
        out["planes"] = {
            cid: {
                "normal": plane[:3].tolist(),
                "offset_m": float(plane[3]),
                "std": {
                    "tilt_deg": number(np.hypot(std[0], std[1]), float(np.degrees(1.0))),
                    "offset_m": number(std[2]),
                },
            }
            for cid, plane, std in zip(g.ids, g.planes, fit.contact_std, strict=True)
        }
    else:
        out["points"] = {
            cid: {"xyz_m": point.tolist(), "std_m": [number(v) for v in std]}
            for cid, point, std in zip(g.ids, g.points, fit.contact_std, strict=True)
        }
    return out


def model_report(cal: Calibration) -> dict:
    """What the least squares freed and why (``Calibration.selection``)."""
    return dict(cal.selection)


def _compensated(cal: Calibration, rows) -> dict | None:
    """Residuals of the compensation (its URDF at the deflected joint values) on ``rows``."""
    comp = cal.compensation
    return residual_summary(comp.model, comp.targets, comp.deflected(rows))


def compensation_report(cal: Calibration, world_T_base: np.ndarray | None) -> dict:
    """The compliance term and how its joint fit went: per joint ``deg_per_nm``,
    ``std_deg_per_nm``, ``reference_torque_nm``; the compensated URDF's ``world_T_base``;
    ``sigma_mm``, ``sigma_deg``, ``rank``, ``parameters``, ``converged`` and the rows its
    --drop-outliers refit left out."""
    comp = cal.compensation
    c, fit = comp.compliance, comp.refinement
    names = [cal.nominal.joint_names[j] for j in c.joints]
    return {
        "compliance_terms": {
            name: {
                "deg_per_nm": float(np.degrees(k)),
                "std_deg_per_nm": float(np.degrees(s)),
                "reference_torque_nm": float(r),
            }
            for name, k, s, r in zip(names, c.coefficients, c.std, c.reference, strict=True)
        },
        "note": (
            "joint i is seen at q_i + c_i (tau_i(q) - reference_i), tau the gravity torque of "
            "the URDF's link masses (gravity along -z of the base link), with the geometry "
            "fitted jointly with the term: a controller applies it (fit --compensation, "
            "urdfcal compensate); the -o URDF is the fit without the term"
        ),
        "world_T_base": None if world_T_base is None else world_T_base.tolist(),
        "sigma_mm": fit.sigma_mm,
        "sigma_deg": fit.sigma_deg,
        "rank": int(fit.rank),
        "parameters": int(fit.n_parameters),
        "converged": bool(fit.converged),
        "dropped_rows": [dict(o) for o in comp.dropped],
    }


def residual_breakdowns(cal: Calibration, test) -> dict:
    """Held-out residuals of the calibrated model (the URDF alone) per target (target data)
    and per value of the --group-column (``groups``, also of the compensation when there is
    one): {"target" | "group": {id: summary}}."""
    out: dict = {}
    if test is None or len(test.q) == 0:
        return out
    if test.points is not None and not test.tip_point and len(test.target_ids) > 1:
        rows = test
        per = {}
        for k, tid in enumerate(test.target_ids):
            one = replace(rows, points=rows.points[:, k : k + 1], target_ids=(tid,))
            entry = residual_summary(cal.model, cal.targets[k : k + 1], one)
            if entry is not None and entry["position_mm"] is not None:
                per[tid] = entry
        out["target"] = per
    if getattr(test, "contact_kind", None) is not None:
        rows = test
        out[test.contact_kind] = {
            cid: residual_summary(cal.model, cal.targets, rows.select(rows.contact == k))
            for k, cid in enumerate(test.contact_ids)
            if np.any(rows.contact == k)
        }
    if test.groups is not None:
        per = {}
        for value in dict.fromkeys(test.groups.tolist()):
            rows = test.select(test.groups == value)
            per[value] = {
                "nominal": residual_summary(cal.nominal, cal.nominal_targets, rows),
                "calibrated": residual_summary(cal.model, cal.targets, rows),
            }
            if cal.compensation is not None:
                per[value]["compensated"] = _compensated(cal, rows)
        out["group"] = per
    return out


def frames_report(chain: Chain, cal: Calibration, exported: UrdfOrigins) -> dict:
    """Where world_T_base and the measured frame come from (``given`` / ``fitted``, ``tip``
    / ``estimate``) and, for a fitted world_T_base, the turn (deg) about and the slide (mm)
    along joint 1's axis that it holds (:func:`urdfcal.model.frames.turn_and_slide`)."""
    out: dict = {
        "world_T_base": "fitted" if cal.world_T_base is None else "given",
        "measured_frame": cal.measured_frame,
        "joint1_turn_deg": None,
        "joint1_slide_mm": None,
    }
    if cal.world_T_base is None:
        turn, slide = turn_and_slide(exported.world_T_base, chain)
        out["joint1_turn_deg"], out["joint1_slide_mm"] = float(np.degrees(turn)), slide * 1000.0
    return out


def frames_note(chain: Chain, frames: dict) -> str:
    """Plain words on what the written URDF holds of the base and of the measured frame."""
    first = chain.joints[0].name
    if frames["world_T_base"] == "given":
        written = chain.origin_entries()[0][0]  # joint 1's (an observer's: its mount joint)
        text = (
            f"world_T_base was given: {written}'s origin is calibrated and written, so the URDF "
            f"alone places the tip relative to the physical {chain.base}"
        )
    else:
        text = (
            f"the calibrated base link differs from the physical {chain.base} by what "
            f"world_T_base holds: {first}'s origin (its zero offset and height included) cannot "
            "be told from the measurement frame, so it is kept nominal and world_T_base takes "
            f"its error; world_T_base turns {frames['joint1_turn_deg']:.4f} deg about {first}'s "
            "axis and slides "
            f"{frames['joint1_slide_mm']:.3f} mm along it; use the URDF with world_T_base, or "
            "pass --world-T-base identity|FILE if the measurement frame is known"
        )
    if frames["measured_frame"] == "estimate":
        text += (
            "; the measured frame is estimated as tip_T_measured (fixed to the tip link): the "
            "tool joints keep their origins, so the URDF's tip is not the measured frame; its "
            "turn about and slide along the last joint's axis are not measured but chosen to "
            "keep the last link frame nominal (the uncertainty of its tilt and offset across "
            "that axis: the last joint's rot_x, rot_y, x, y in refinement.parameter_std)"
        )
    return text


def refinement_report(result, train, test, std_of=None) -> dict:
    """Weights, identifiability, uncertainty and outliers of a least-squares fit; ``std_of``:
    the predicted position std (m) at configurations (default the result's own)."""
    std_of = result.predicted_position_std if std_of is None else std_of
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
        **(
            {"sigma_mm_camera": dict(zip("xyz", result.sigma_mm_camera, strict=True))}
            if result.sigma_mm_camera is not None
            else {}
        ),
        "parameters": int(result.n_parameters),
        "rank": int(result.rank),
        "condition": float(result.condition),
        "unidentifiable": list(result.unidentifiable),
        "parameter_std": stds,
        "outliers": [dict(o) for o in result.outliers],
    }
    for label, data in (("train", train), ("test", test)):
        if data is not None and len(data.q):
            std = std_of(data.q) * 1000.0
            out[f"predicted_position_std_mm_{label}"] = {
                "mean": float(np.mean(std)),
                "max": float(np.max(std)),
            }
    return out
