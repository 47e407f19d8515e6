"""``urdfcal check`` on a corners CSV: a URDF with a pixel fit report's frames (the mount,
the fixed frame, via ``world_T_base`` and ``tip_T_measured``) and intrinsics, scored by the
reprojection RMS per pixel coordinate (px), per image and per split.

The measured frame of image i is world_T_base · base_T_tip(q_i) · tip_T_measured (m): the
camera in the board frame (``camera_on`` "tip") or the board in the camera frame
("world"), as in :mod:`urdfcal.identify.pixel_residuals`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from urdfcal.identify.pixels import frames_rms
from urdfcal.model.pinhole import INTRINSIC_NAMES, CameraIntrinsics
from urdfcal.report.base_report import read_base_report
from urdfcal.report.compare import ReportError, read_json

SPLITS = ("all", "train", "test")


@dataclass(frozen=True, eq=False)
class PixelReference:
    """What a check takes from a pixel fit report at ``path``: ``camera_on``, the frames
    ``world_T_base`` and ``tip_T_measured`` (4, 4) m, and the ``intrinsics``."""

    path: str
    camera_on: str
    world_T_base: np.ndarray
    tip_T_measured: np.ndarray
    intrinsics: CameraIntrinsics


def read_pixel_reference(path: str) -> PixelReference:
    """The frames and intrinsics of a pixel fit report; a one-line ReportError otherwise."""
    frames = read_base_report(path)
    report = read_json(path)
    if report.get("kind") != "pixels" or report.get("camera_on") not in ("tip", "world"):
        raise ReportError(f"{path}: not the report of `urdfcal fit` on a corners CSV (pixels)")
    entries = report.get("intrinsics")
    try:
        size = (int(entries["image_width"]), int(entries["image_height"]))
        values = np.array([float(entries[name]["value"]) for name in INTRINSIC_NAMES])
    except (KeyError, TypeError, ValueError):
        raise ReportError(f"{path}: 'intrinsics' lacks a width, height or value") from None
    if frames.tip_T_measured is None or not np.isfinite(values).all():
        raise ReportError(f"{path}: no tip_T_measured, or intrinsics that are not finite")
    intrinsics = CameraIntrinsics(size[0], size[1], values)
    return PixelReference(
        path, report["camera_on"], frames.world_T_base, frames.tip_T_measured, intrinsics
    )


@dataclass(frozen=True, eq=False)
class PixelCheck:
    """The reprojection of every image of ``data``: ``per_image`` (M,) RMS px, ``counts``
    (M,) corners, and the ``reference`` used."""

    data: object
    reference: PixelReference
    per_image: np.ndarray
    counts: np.ndarray

    def summary(self) -> dict[str, dict]:
        """{split: images, corners, rms_px (overall), max_image_rms_px} of the splits held."""
        out = {}
        split = np.asarray(self.data.split)
        for name in SPLITS:
            pick = np.ones(len(split), bool) if name == "all" else split == name
            if not pick.any():
                continue
            squares = 2 * self.counts[pick] * self.per_image[pick] ** 2
            out[name] = {
                "images": int(pick.sum()),
                "corners": int(self.counts[pick].sum()),
                "rms_px": float(np.sqrt(squares.sum() / (2 * self.counts[pick].sum()))),
                "max_image_rms_px": float(self.per_image[pick].max()),
            }
        return out

    def text(self) -> str:
        """The summary lines, then one line per image."""
        lines = ["reprojection RMS per pixel coordinate (px):"]
        for name, s in self.summary().items():
            lines.append(
                f"  {name:<5} {s['rms_px']:.4g} over {s['images']} images, {s['corners']} "
                f"corners (worst image {s['max_image_rms_px']:.4g})"
            )
        lines.append("per image:")
        for name, split, n, rms in zip(
            self.data.images, self.data.split, self.counts, self.per_image, strict=True
        ):
            lines.append(f"  {name} ({split}, {n} corners): {rms:.4g}")
        return "\n".join(lines)


def pixel_check(base_T_tip: np.ndarray, data, reference: PixelReference) -> PixelCheck:
    """Score corners ``data`` (PixelMeasurements) with the tip poses base_T_tip (M, 4, 4)
    of its images and the ``reference`` frames and intrinsics."""
    world_T_measured = reference.world_T_base @ base_T_tip @ reference.tip_T_measured
    per_image, _ = frames_rms(world_T_measured, reference.intrinsics, data, reference.camera_on)
    counts = np.bincount(data.image, minlength=len(data.images))
    return PixelCheck(data, reference, per_image, counts)
