"""The measured rows in memory (SI units): joint readings and, per row, the measured tip pose,
target positions or contact id; built from a CSV (:mod:`urdfcal.data.reader`), from arrays
(:meth:`Measurements.from_arrays`) or in simulation (:meth:`Measurements.of_rows`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from urdfcal.data.columns import CONTACT, POSE_OF
from urdfcal.data.row_kinds import contact_array, point_array, pose_array
from urdfcal.data.units import MAX_READING_ANGLE, JointSpec, check_array
from urdfcal.errors import MeasurementError

__all__ = ["Measurements"]


@dataclass(frozen=True, eq=False)
class Measurements:
    """Measured rows in SI units.

    ``q``: (N, n) joint readings, rad (revolute) or m (prismatic), columns in
    ``joint_names`` order. Exactly one of ``poses`` ((N, 4, 4) measured
    ``world_T_tip``, m; world = the measurement frame) and ``points`` ((N, K, 3)
    positions of the K targets in the measurement frame, m; NaN where a target was
    not seen) is set, except for contact data: ``contact_kind`` ``"plane"`` or ``"point"``,
    ``contact`` (N,) int indexing ``contact_ids`` (the plane or fixed point each row's
    probe point touches), with ``poses`` and ``points`` None. ``split``: (N,) ``"train"``
    or ``"test"``; ``lines``: (N,) 1-based line numbers in ``path``. ``joint_types`` (as
    :attr:`JointSpec.type`, same order as ``joint_names``) is needed only to write revolute
    or prismatic columns in deg or mm. ``pose_of``: what the file's pose columns held
    (:data:`POSE_OF`); ``poses`` is world_T_measured either way. ``axes``: the position
    noise has a std per axis (x, y, z) of the measurement frame, fitted as three noise
    groups (an observer's camera, whose depth noise is larger than its image noise).
    """

    joint_names: tuple[str, ...]
    q: np.ndarray
    poses: np.ndarray | None
    points: np.ndarray | None
    target_ids: tuple[str, ...]
    tip_point: bool
    split: np.ndarray
    lines: np.ndarray
    ignored_columns: tuple[str, ...]
    path: str
    joint_types: tuple[str, ...] = ()
    groups: np.ndarray | None = None  # (N,) str: the values of a --group-column, or None
    contact_kind: str | None = None  # "plane" | "point" for contact data
    contact: np.ndarray | None = None  # (N,) int: index into contact_ids
    contact_ids: tuple[str, ...] = ()
    pose_of: str = "tip-in-world"
    axes: bool = False
    warnings: tuple[str, ...] = ()  # one-line warnings of reading (the CLI prints them)

    @property
    def kind(self) -> str:
        """``"pose"``, ``"position"`` (plain x, y, z of the tip), ``"targets"``, ``"plane"``
        or ``"point"``."""
        if self.contact_kind is not None:
            return self.contact_kind
        if self.poses is not None:
            return "pose"
        return "position" if self.tip_point else "targets"

    def select(self, mask: np.ndarray) -> Measurements:
        """The rows picked by ``mask`` ((N,) bool, or row indices)."""
        mask = np.asarray(mask)
        return replace(
            self,
            q=self.q[mask],
            poses=None if self.poses is None else self.poses[mask],
            points=None if self.points is None else self.points[mask],
            split=self.split[mask],
            lines=self.lines[mask],
            groups=None if self.groups is None else self.groups[mask],
            contact=None if self.contact is None else self.contact[mask],
        )

    @property
    def train(self) -> Measurements:
        """The rows whose split is ``"train"``."""
        return self.select(self.split == "train")

    @property
    def test(self) -> Measurements:
        """The rows whose split is ``"test"``."""
        return self.select(self.split == "test")

    @classmethod
    def of_rows(
        cls,
        joints: Sequence[JointSpec],
        q: np.ndarray,
        *,
        poses: np.ndarray | None = None,
        points: np.ndarray | None = None,
        target_ids: tuple[str, ...] = ("tip",),
        split: np.ndarray | None = None,
        path: str = "<memory>",
        contact: np.ndarray | None = None,
        contact_ids: tuple[str, ...] = (),
        contact_kind: str | None = None,
        pose_of: str = "tip-in-world",
    ) -> Measurements:
        """Rows made in memory (simulated), numbered from 1; all train unless ``split``.
        ``points`` with the default ``("tip",)`` are the tip origin (a plain x, y, z file);
        ``poses`` are world_T_measured also when ``pose_of`` is ``"world-in-tip"``.
        Contact rows: ``contact_kind`` ("plane" | "point"), ``contact`` (N,) int indices into
        ``contact_ids``, no poses or points."""
        if contact_kind is not None and contact_kind not in CONTACT:
            raise ValueError(f"contact_kind must be 'plane' or 'point', not {contact_kind!r}")
        return cls(
            joint_names=tuple(j.name for j in joints),
            q=q,
            poses=poses,
            points=points,
            target_ids=target_ids,
            tip_point=target_ids == ("tip",),
            split=np.full(len(q), "train") if split is None else split,
            lines=np.arange(len(q)) + 1,
            ignored_columns=(),
            path=path,
            joint_types=tuple(j.type for j in joints),
            contact_kind=contact_kind,
            contact=None if contact is None else np.asarray(contact, dtype=np.int64),
            contact_ids=tuple(contact_ids),
            pose_of=pose_of,
        )

    @classmethod
    def from_arrays(
        cls,
        q: ArrayLike,
        *,
        joint_names: Sequence[str],
        poses: ArrayLike | None = None,
        points: ArrayLike | None = None,
        target_ids: Sequence[str] | None = None,
        planes: ArrayLike | None = None,
        contact_points: ArrayLike | None = None,
        split: ArrayLike | None = None,
        joint_types: Sequence[str] = (),
        pose_of: str = "tip-in-world",
        name: str = "<arrays>",
    ) -> Measurements:
        """Rows from arrays (or pandas DataFrames: ``q``'s columns picked by name), SI units.

        ``q`` (N, n): joint values, rad or m, columns in ``joint_names`` order; and exactly
        one of: ``poses`` (N, 4, 4) world_T_tip (m; measured_T_world with ``pose_of``
        ``"world-in-tip"``), ``points`` (N, 3) tip positions or (N, K, 3) positions of
        the K ``target_ids`` (NaN: not seen) in the world frame (m), ``planes`` (N,) the id
        of the plane each row's probe touches, ``contact_points`` (N,) the id of the fixed
        point it touches. ``split``: (N,) ``"train"`` / ``"test"`` (default all train).
        Raises :class:`MeasurementError` with one line.

        >>> q, xyz = np.zeros((2, 1)), np.ones((2, 3))
        >>> rows = Measurements.from_arrays(q, joint_names=["j"], points=xyz)
        >>> rows.kind
        'position'
        """
        names = tuple(joint_names)
        q = _joint_array(name, q, names)
        given = _given_kind(name, poses, points, planes, contact_points)
        rows = len(q)
        split_ = _split_array(name, split, rows)
        if pose_of not in POSE_OF:
            raise MeasurementError(f"{name}: pose_of must be one of {', '.join(POSE_OF)}")
        common = dict(
            joint_names=names,
            q=q,
            split=split_,
            lines=np.arange(1, rows + 1),
            ignored_columns=(),
            path=name,
            joint_types=tuple(joint_types),
        )
        if planes is not None or contact_points is not None:
            kind = "plane" if planes is not None else "point"
            ids = planes if planes is not None else contact_points
            contact, contact_ids = contact_array(name, kind, given, ids, common["lines"])
            return cls(
                **common,
                poses=None,
                points=None,
                target_ids=(),
                tip_point=False,
                contact_kind=kind,
                contact=contact,
                contact_ids=contact_ids,
            )
        if poses is not None:
            poses_ = pose_array(name, poses, rows, pose_of)
            return cls(
                **common,
                poses=poses_,
                points=None,
                target_ids=("tip",),
                tip_point=False,
                pose_of=pose_of,
            )
        if pose_of == "world-in-tip":
            raise MeasurementError(f"{name}: pose_of world-in-tip needs poses")
        points_, ids_ = point_array(name, points, target_ids, rows)
        return cls(
            **common, poses=None, points=points_, target_ids=ids_, tip_point=ids_ == ("tip",)
        )

    def trained_targets(self) -> tuple[Measurements, tuple[str, ...]]:
        """These data without the targets that no train row sees (their offsets cannot be
        identified, so they can be neither fitted nor predicted), and the dropped ids. For
        contact data: without the rows of the planes (points) that fewer than 3 (2) train
        rows touch, the ids renumbered."""
        if self.contact_kind is not None:
            return self._trained_contacts()
        if self.points is None or self.tip_point:
            return self, ()
        train = self.points[self.split == "train"]
        keep = np.isfinite(train).all(axis=-1).any(axis=0)
        if keep.all():
            return self, ()
        dropped = tuple(t for t, k in zip(self.target_ids, keep, strict=True) if not k)
        kept = tuple(t for t, k in zip(self.target_ids, keep, strict=True) if k)
        return replace(self, points=self.points[:, keep], target_ids=kept), dropped

    def _trained_contacts(self) -> tuple[Measurements, tuple[str, ...]]:
        counts = np.bincount(self.contact[self.split == "train"], minlength=len(self.contact_ids))
        keep = counts >= CONTACT[self.contact_kind]
        if keep.all():
            return self, ()
        dropped = tuple(c for c, k in zip(self.contact_ids, keep, strict=True) if not k)
        kept = tuple(c for c, k in zip(self.contact_ids, keep, strict=True) if k)
        data = self.select(keep[self.contact])
        renumber = np.cumsum(keep) - 1
        return replace(data, contact=renumber[data.contact], contact_ids=kept), dropped


def _joint_array(name: str, q: ArrayLike, names: tuple[str, ...]) -> np.ndarray:
    """(N, n) float joint values (rad or m) of ``q`` (a DataFrame: its joint columns by name),
    checked finite and plausible, N >= 1."""
    if hasattr(q, "columns"):  # a DataFrame: its joint columns by name
        missing = [n for n in names if n not in q.columns]
        if missing:
            raise MeasurementError(f"{name}: missing joint column(s) {', '.join(missing)}")
        q = q[list(names)]
    q = np.array(q, dtype=float, ndmin=2)
    if q.ndim != 2 or q.shape[1] != len(names) or not len(q):
        raise MeasurementError(f"{name}: q must be (N, {len(names)}) with N >= 1, got {q.shape}")
    check_array(name, "q", q, MAX_READING_ANGLE)
    return q


def _given_kind(name: str, poses: object, points: object, planes: object, contacts: object) -> str:
    """The name of the one measurement argument given (an error unless exactly one is)."""
    given = [
        k
        for k, v in (
            ("poses", poses),
            ("points", points),
            ("planes", planes),
            ("contact_points", contacts),
        )
        if v is not None
    ]
    if len(given) != 1:
        raise MeasurementError(
            f"{name}: give exactly one of poses, points, planes, contact_points (got "
            f"{', '.join(given) or 'none'})"
        )
    return given[0]


def _split_array(name: str, split: ArrayLike | None, rows: int) -> np.ndarray:
    """(N,) ``"train"`` / ``"test"`` of a given split (all train when None)."""
    split_ = np.full(rows, "train") if split is None else np.asarray(split, dtype=str)
    if split_.shape != (rows,) or not np.isin(split_, ("train", "test")).all():
        raise MeasurementError(f"{name}: split must be ({rows},) of 'train' or 'test'")
    return split_
