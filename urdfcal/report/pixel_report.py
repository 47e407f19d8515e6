"""The JSON report of a pixel fit (README "The pixel kind"), and its printed summary.

Keys: ``kind`` ("pixels"), ``camera_on``, ``inputs``, ``data`` (images, corners, image
size, board), ``intrinsics`` (by name: value, std, start; pixels and unitless distortion),
``frames`` (the mount, tip_T_camera or tip_T_board, and the fixed frame, base_T_board or
base_T_camera, 4x4 m; ``world_T_base``: the base link in the model's world, the board's
or the camera's frame), ``joints`` (the calibrated joint origins, as in tracker fits),
``reprojection`` (RMS per pixel coordinate, px, of the nominal and the calibrated
kinematics, train and held out, overall and per image), ``refinement`` (sigma_px, rank,
parameters and their stds), ``export_check``.
"""

from __future__ import annotations

import numpy as np

from urdfcal.identify.pixels import PixelFit, PixelPass, image_rms
from urdfcal.model.cpc import UrdfOrigins
from urdfcal.model.pinhole import INTRINSIC_NAMES
from urdfcal.model.spatial import invert_transforms
from urdfcal.report.report import joint_changes
from urdfcal.robot.chain import Chain


def _rms(result: PixelPass, data, camera_on: str) -> dict | None:
    """Overall and per-image RMS reprojection (px) of a pass on ``data`` (None if empty)."""
    if not len(data.images):
        return None
    per_image, overall = image_rms(result.model, result.intrinsics, data, camera_on)
    counts = np.bincount(data.image, minlength=len(data.images))
    return {
        "rms_px": overall,
        "max_image_rms_px": float(np.max(per_image)),
        "per_image": [
            {"image": name, "corners": int(c), "rms_px": float(r)}
            for name, c, r in zip(data.images, counts, per_image, strict=True)
        ],
    }


def _intrinsics(fit: PixelFit) -> dict:
    result = fit.calibrated
    std = result.intrinsics_std
    return {
        "fitted": fit.fit_intrinsics,
        "image_width": result.intrinsics.width,
        "image_height": result.intrinsics.height,
        **{
            name: {
                "value": float(result.intrinsics.values[k]),
                "std": float(std[k]) if fit.fit_intrinsics else 0.0,
                "start": float(fit.start.values[k]),
            }
            for k, name in enumerate(INTRINSIC_NAMES)
        },
    }


def _frames(fit: PixelFit, origins: UrdfOrigins) -> dict:
    """The mount and the fixed frame, in the calibrated URDF's base and tip links."""
    mount = origins.tip_T_measured
    fixed = invert_transforms(origins.world_T_base)
    names = (
        ("tip_T_camera", "base_T_board")
        if fit.camera_on == "tip"
        else ("tip_T_board", "base_T_camera")
    )
    return {
        names[0]: mount.tolist(),
        names[1]: fixed.tolist(),
        "world": "board" if fit.camera_on == "tip" else "camera",
        "world_T_base": origins.world_T_base.tolist(),
        "tip_T_measured": mount.tolist(),
    }


def _refinement(result: PixelPass) -> dict:
    return {
        "sigma_px": result.sigma_px,
        "rank": result.rank,
        "parameters": result.size,
        "evaluations": result.evaluations,
        "std": {
            name: (None if not np.isfinite(s) else float(s))
            for name, s in zip(result.names, result.std, strict=True)
        },
    }


def pixel_report(
    chain: Chain, fit: PixelFit, origins: UrdfOrigins, train, test, inputs: dict, warnings: list
) -> dict:
    """The report of ``fit`` exported as ``origins`` (train and held-out corners)."""
    return {
        "kind": "pixels",
        "camera_on": fit.camera_on,
        "inputs": inputs,
        "data": {
            "train_images": len(train.images),
            "test_images": len(test.images),
            "train_corners": len(train.image),
            "test_corners": len(test.image),
            "image_size": list(train.image_size),
            "board": train.board,
            "warnings": list(warnings),
        },
        "intrinsics": _intrinsics(fit),
        "frames": _frames(fit, origins),
        "world_T_base": origins.world_T_base.tolist(),  # as in the reports of other kinds
        "tip_T_measured": origins.tip_T_measured.tolist(),
        "joints": joint_changes(chain, origins, base_known=False),
        "reprojection": {
            stage: {
                "train": _rms(result, train, fit.camera_on),
                "test": _rms(result, test, fit.camera_on),
            }
            for stage, result in (("nominal", fit.nominal), ("calibrated", fit.calibrated))
        },
        "refinement": _refinement(fit.calibrated),
    }


def format_pixel_summary(report: dict) -> str:
    """A few lines: reprojection before and after, the intrinsics with their stds."""
    lines = [
        f"pixel fit, camera on the {report['camera_on']}: reprojection RMS (px per coordinate)"
    ]
    for split in ("train", "test"):
        before = report["reprojection"]["nominal"][split]
        after = report["reprojection"]["calibrated"][split]
        if after is not None:
            lines.append(
                f"  {split:<5} nominal {before['rms_px']:.4g} -> calibrated {after['rms_px']:.4g} "
                f"(worst image {after['max_image_rms_px']:.4g})"
            )
    intrinsics = report["intrinsics"]
    kind = "fitted" if intrinsics["fitted"] else "given"
    lines.append(f"intrinsics ({kind}):")
    for name in INTRINSIC_NAMES:
        entry = intrinsics[name]
        std = f" ± {entry['std']:.3g}" if intrinsics["fitted"] else ""
        lines.append(f"  {name:<3} {entry['value']:.6g}{std}")
    lines.append(f"sigma {report['refinement']['sigma_px']:.4g} px")
    return "\n".join(lines)
