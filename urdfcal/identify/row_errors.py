"""A model's errors on tracker rows, from one forward-kinematics pass of FK_ROWS rows at a
time (no (N, 4, 4) array of all rows): what the judge scores.

Frames: positions are in the measurement (world) frame, m; angles rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from urdfcal.model.cpc import FK_ROWS, CpcModel
from urdfcal.model.spatial import rotation_angles


@dataclass(frozen=True)
class RowErrors:
    """A model on tracker rows: ``predicted`` and ``measured`` points (M, 3) (the tip origin
    of pose rows, else every seen target, row-major), ``row`` (M,) the row of each, ``tip``
    (N, 3) the predicted tip origins, and for pose rows ``angle`` (N,) the rotation angle
    between predicted and measured tip orientations (else None)."""

    predicted: np.ndarray
    measured: np.ndarray
    row: np.ndarray
    tip: np.ndarray
    angle: np.ndarray | None

    @property
    def distance(self) -> np.ndarray:
        """(M,) m: the distance of each predicted point from the measured one."""
        return np.linalg.norm(self.predicted - self.measured, axis=1)


def row_errors(model: CpcModel, data, targets: np.ndarray | None) -> RowErrors:
    """:class:`RowErrors` of ``model`` on the rows of ``data`` (``q`` (N, n), ``poses``
    (N, 4, 4) or ``points`` (N, K, 3) NaN where unseen); ``targets`` (K, 3): the targets in
    the tip frame, m (None: the tip origin)."""
    q = np.asarray(data.q, dtype=float)
    N = len(q)
    tip = np.empty((N, 3))
    pose = data.poses is not None
    angle = np.empty(N) if pose else None
    world = [] if not pose else None
    offsets = np.zeros((0 if pose else data.points.shape[1], 3)) if targets is None else targets
    for k in range(0, N, FK_ROWS):
        rows = slice(k, k + FK_ROWS)
        T = model.fk(q[rows])
        tip[rows] = T[:, :3, 3]
        if pose:
            relative = np.einsum("nji,njk->nik", T[:, :3, :3], data.poses[rows, :3, :3])
            angle[rows] = rotation_angles(relative)
        else:
            world.append(np.einsum("nij,kj->nki", T[:, :3, :3], offsets) + T[:, None, :3, 3])
    if pose:
        return RowErrors(tip, data.poses[:, :3, 3], np.arange(N), tip, angle)
    seen = np.all(np.isfinite(data.points), axis=2)
    predicted = np.concatenate(world) if world else np.empty((0,) + seen.shape[1:] + (3,))
    row = np.broadcast_to(np.arange(N)[:, None], seen.shape)[seen]
    return RowErrors(predicted[seen], data.points[seen], row, tip, None)
