"""The measured rows as the residuals see them (:class:`Observations`): poses, points (tip
origin, targets), camera rows or contact rows, each with its noise groups. Frames: the
measurement (world) frame, or the base link for contact rows; m, rad."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Observations:
    """The measured rows, ready for residuals.

    Pose data: ``position`` (N, 3) m and ``rotation_t`` (N, 3, 3) = R_measᵀ (any layout;
    :meth:`from_data` makes it a view of a rows-last array, as :func:`evaluate` reads it).
    Point data: one observation per seen point, ``row`` (S,), ``target`` (S,), ``points``
    (S, 3) m.
    Contact data: ``contact_kind`` ("plane" | "point") and ``contact`` (N,) the plane or
    point of each row (:mod:`urdfcal.identify.contact`), ``n_targets`` their count.
    ``torques`` (N, k): the compliance regressors of the rows (see
    :mod:`urdfcal.identify.compliance`), N·m, or None. ``camera``: pose rows of an
    eye-in-hand camera (world-in-tip data), scored by :func:`evaluate_camera`. ``axes``:
    the position residuals (pose or point rows) in three noise groups, x, y and z of the
    measurement frame (an observer's camera: ``data.axes``, or at the base of an observer
    tree), each with its own std."""

    q: np.ndarray
    position: np.ndarray | None
    rotation_t: np.ndarray | None
    row: np.ndarray | None
    target: np.ndarray | None
    points: np.ndarray | None
    n_targets: int
    torques: np.ndarray | None = None
    contact_kind: str | None = None
    contact: np.ndarray | None = None
    camera: bool = False
    axes: bool = False

    @property
    def pose(self) -> bool:
        return self.rotation_t is not None

    @property
    def n_residuals(self) -> int:
        if self.contact_kind is not None:
            return len(self.q) * (1 if self.contact_kind == "plane" else 3)
        return 6 * len(self.q) if self.pose else 3 * len(self.row)

    def groups(self) -> list[slice]:
        """Residual slices of the noise groups: position (then orientation); for camera
        rows (and ``axes``) the x, y, z positions, then orientation (pose rows)."""
        if self.camera or self.axes:
            N = len(self.q) if self.pose else len(self.row)
            axes = [slice(k * N, (k + 1) * N) for k in range(3)]
            return axes + ([slice(3 * N, 6 * N)] if self.pose else [])
        if self.pose:
            N = len(self.q)
            return [slice(0, 3 * N), slice(3 * N, 6 * N)]
        return [slice(0, self.n_residuals)]

    def residual_rows(self) -> np.ndarray:
        """(m,) the data row of every residual."""
        if self.pose:
            return np.tile(np.arange(len(self.q)), 6)
        if self.contact_kind is not None:
            return np.tile(np.arange(len(self.q)), self.n_residuals // len(self.q))
        return np.tile(self.row, 3)

    def select(self, rows: np.ndarray) -> Observations:
        """The observations of the given data rows (sorted indices), renumbered."""
        torques = None if self.torques is None else self.torques[rows]
        if self.contact_kind is not None:
            return replace(self, q=self.q[rows], torques=torques, contact=self.contact[rows])
        if self.pose:
            return replace(
                self,
                q=self.q[rows],
                position=self.position[rows],
                rotation_t=self.rotation_t[rows],
                torques=torques,
            )
        keep = np.isin(self.row, rows)
        return replace(
            self,
            q=self.q[rows],
            torques=torques,
            row=np.searchsorted(rows, self.row[keep]),
            target=self.target[keep],
            points=self.points[keep],
        )

    @classmethod
    def of_contact(cls, q: np.ndarray, contact: np.ndarray, kind: str, count: int) -> Observations:
        """Contact rows: q (N, n), ``contact`` (N,) indices of ``count`` planes or points."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        contact = np.asarray(contact, dtype=np.int64)
        return cls(q, None, None, None, None, None, count, contact_kind=kind, contact=contact)

    @classmethod
    def from_data(cls, data) -> Observations:
        q = np.atleast_2d(np.asarray(data.q, dtype=float))
        if getattr(data, "contact_kind", None) is not None:
            return cls.of_contact(q, data.contact, data.contact_kind, len(data.contact_ids))
        axes = bool(getattr(data, "axes", False))  # a std per axis of the measurement frame
        if data.poses is not None:
            poses = np.asarray(data.poses, dtype=float)
            # R_measᵀ as a view of an array holding the rows last, as evaluate reads it
            rotation_t = np.ascontiguousarray(poses[:, :3, :3].transpose(2, 1, 0))
            rotation_t = rotation_t.transpose(2, 0, 1)
            camera = getattr(data, "pose_of", "tip-in-world") == "world-in-tip"
            return cls(
                q, poses[:, :3, 3].copy(), rotation_t, None, None, None, 0, camera=camera, axes=axes
            )
        points = np.asarray(data.points, dtype=float)
        if points.ndim == 2:
            points = points[:, None, :]
        seen = np.all(np.isfinite(points), axis=2)
        row, target = np.nonzero(seen)
        return cls(q, None, None, row, target, points[row, target], points.shape[1], axes=axes)
