"""Prediction errors of a model against measured rows, in the measurement frame.

Positions in metres, angles in radians. Pose rows give one position error (the tip
origin) and one orientation error per row; target rows give one position error per seen
target.
"""

from __future__ import annotations

import numpy as np

from urdfcal.cpc import CpcModel
from urdfcal.spatial import rotvecs_from_rotations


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
        return np.linalg.norm(model.fk(data.q)[:, :3, 3] - data.poses[:, :3, 3], axis=1)
    offsets = np.zeros((data.points.shape[1], 3)) if targets is None else targets
    diff = predicted_points(model, data.q, offsets) - data.points
    err = np.linalg.norm(diff, axis=2)
    return err[np.isfinite(err)]


def orientation_errors(model: CpcModel, data) -> np.ndarray | None:
    """Rotation angle (N,) in rad between predicted and measured tip orientation, or None
    for position data."""
    if data.poses is None:
        return None
    R = np.einsum("nji,njk->nik", model.fk(data.q)[:, :3, :3], data.poses[:, :3, :3])
    return np.linalg.norm(rotvecs_from_rotations(R), axis=1)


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
