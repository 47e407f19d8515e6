"""Prediction errors of a model against measured rows, in the measurement frame.

Positions in metres, angles in radians. Pose rows give one position error (the tip
origin) and one orientation error per row; target rows give one position error per seen
target. Camera rows (world-in-tip data) also give the error of the marker position in the
camera frame, per axis, and an observer's point rows with a std per axis that of each
point in the observer frame (:func:`camera_errors`).
"""

from __future__ import annotations

import numpy as np

from urdfcal.model.cpc import FK_ROWS, CpcModel
from urdfcal.model.spatial import rotation_angles


def predicted_points(model: CpcModel, q: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """World positions (N, K, 3) of targets (K, 3) given in the tip frame (m)."""
    tip = model.fk(q)
    return np.einsum("nij,kj->nki", tip[:, :3, :3], targets) + tip[:, None, :3, 3]


def position_errors(model: CpcModel, data, targets: np.ndarray | None = None) -> np.ndarray:
    """3-D position errors (M,) in m, one per observed point: the tip origin of pose rows,
    or every seen target of target rows (``targets`` (K, 3) in the tip frame; default the
    tip origin for a plain position file). Contact rows: each row's distance to its plane
    or point, ``targets`` being the :class:`~urdfcal.identify.contact.ContactGeometry`."""
    if getattr(data, "contact_kind", None) is not None:
        return targets.distances(model, data)
    if data.poses is not None:
        return pose_errors(model, data)[0]
    offsets = np.zeros((data.points.shape[1], 3)) if targets is None else targets
    diff = predicted_points(model, data.q, offsets) - data.points
    err = np.linalg.norm(diff, axis=2)
    return err[np.isfinite(err)]


def orientation_errors(model: CpcModel, data) -> np.ndarray | None:
    """Rotation angle (N,) in rad between predicted and measured tip orientation, or None
    for position data."""
    if data.poses is None:
        return None
    return pose_errors(model, data)[1]


def pose_errors(model: CpcModel, data) -> tuple[np.ndarray, np.ndarray]:
    """Tip position errors (N,) m and orientation errors (N,) rad of pose rows, from one
    forward kinematics pass of FK_ROWS rows at a time (no (N, 4, 4) array)."""
    N = len(data.q)
    position, orientation = np.empty(N), np.empty(N)
    for k in range(0, N, FK_ROWS):
        rows = slice(k, k + FK_ROWS)
        tip, measured = model.fk(data.q[rows]), data.poses[rows]
        position[rows] = np.linalg.norm(tip[:, :3, 3] - measured[:, :3, 3], axis=1)
        relative = np.einsum("nji,njk->nik", tip[:, :3, :3], measured[:, :3, :3])
        orientation[rows] = rotation_angles(relative)
    return position, orientation


def camera_errors(model: CpcModel, data, targets: np.ndarray | None = None) -> np.ndarray | None:
    """Position errors per camera axis, model minus measurement, m: (N, 3) of the marker
    (world origin) in the camera (measured) frame for world-in-tip data; (M, 3) of every
    seen point (``targets`` (K, 3) in the tip frame, default the tip origin; row-major as
    :func:`position_errors`) in the measurement frame for point rows with a std per axis
    of it (``data.axes``: an observer camera's frame); else None."""
    if data.poses is None and getattr(data, "axes", False):
        offsets = np.zeros((data.points.shape[1], 3)) if targets is None else targets
        diff = predicted_points(model, data.q, offsets) - data.points
        return diff[np.all(np.isfinite(diff), axis=2)]
    if data.poses is None or getattr(data, "pose_of", "tip-in-world") != "world-in-tip":
        return None
    return camera_error_of(model.fk(data.q), data.poses)


def camera_error_of(world_T_model: np.ndarray, world_T_measured: np.ndarray) -> np.ndarray:
    """(N, 3) m: −R_mᵀ p_m − (−R_Mᵀ p_M), the marker in the camera frame of the model
    (N, 4, 4) less that of the measurement (N, 4, 4), both world_T_measured."""

    def marker(T: np.ndarray) -> np.ndarray:
        return -np.einsum("nji,nj->ni", T[:, :3, :3], T[:, :3, 3])

    return marker(world_T_model) - marker(world_T_measured)


def camera_summary(errors: np.ndarray | None) -> dict | None:
    """{"x", "y", "z": summary of |error| per camera axis, "total": of the 3-D error}, mm,
    of camera errors (N, 3) m, or None."""
    if errors is None or len(errors) == 0:
        return None
    out = {a: summary(np.abs(errors[:, k]), 1000.0) for k, a in enumerate("xyz")}
    out["total"] = summary(np.linalg.norm(errors, axis=1), 1000.0)
    return out


def summary(values: np.ndarray | None, scale: float) -> dict | None:
    """mean / RMS / max of ``values`` times ``scale`` (e.g. 1000 for mm), or None."""
    if values is None or len(values) == 0:
        return None
    v = np.asarray(values) * scale
    return {
        "mean": float(np.mean(v)),
        "rms": float(np.sqrt(np.mean(v**2))),
        "max": float(np.max(v)),
        "count": int(len(v)),
    }
