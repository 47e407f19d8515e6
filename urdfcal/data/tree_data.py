"""The measurements CSV of several tips (``--tip A --tip B``).

The file has one column per actuated joint of every chain of the tree, the measurement
columns of a single chain (full poses, or the plain ``x, y, z`` of the tip, in the
measurement frame), and a ``tip`` column naming the tip link the row measures. A row gives
the joints of its tip's chain (the shared trunk's and its branch's own); the cells of the
other branches' own joints may be empty (NaN in ``q``). Units as
:func:`urdfcal.data.measurements.read_measurements` reads them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import numpy as np

from urdfcal.data.holdout import hold_out_split
from urdfcal.data.measurements import Measurements
from urdfcal.data.reader import read_measurements as _read_csv
from urdfcal.errors import MeasurementError
from urdfcal.output import StrPath
from urdfcal.robot.observer_tree import ObserverTree
from urdfcal.robot.tree import Tree

#: The column naming the tip link each row measures.
TIP_COLUMN = "tip"


@dataclass(frozen=True)
class TreeData:
    """A tree's measured rows: ``data`` over all its joints (:attr:`Tree.joints` order)
    and ``tip`` (N,) the index of the tip each row measures."""

    data: Measurements
    tip: np.ndarray

    def held_out(self, tree: Tree, fraction: float, seed: int) -> TreeData:
        """The rows with a seeded random ``fraction`` of each tip's train rows moved to the
        test split (``--holdout``), tip by tip; every tip keeps a train row or
        :class:`MeasurementError`."""
        rng, split = np.random.default_rng(seed), self.data.split.copy()
        for k, name in enumerate(tree.tips):
            rows = np.flatnonzero(self.tip == k)
            split[rows] = hold_out_split(split[rows], fraction, rng)
            if not np.any(split[rows] == "train"):
                raise MeasurementError(
                    f"--holdout {fraction:g} leaves tip '{name}' no train row: hold out less"
                )
        return TreeData(replace(self.data, split=split), self.tip)

    def targets_of(self, k: int) -> np.ndarray:
        """(K,) bool: the targets (``x_<id>`` columns) that tip k's train rows see."""
        train = self.data.points[(self.tip == k) & (self.data.split == "train")]
        return np.isfinite(train).all(axis=-1).any(axis=0)

    def of_tip(self, tree: Tree, k: int, split: str | None = "train") -> Measurements:
        """Tip k's rows (of ``split``; all for None), q in chain k's joint order; target
        data keep the targets tip k's train rows see."""
        mask = self.tip == k
        if split is not None:
            mask &= self.data.split == split
        rows = self.data.select(mask)
        if rows.kind == "targets":
            seen = self.targets_of(k)
            ids = tuple(t for t, keep in zip(rows.target_ids, seen, strict=True) if keep)
            rows = replace(rows, points=rows.points[:, seen], target_ids=ids)
        chain = tree.chains[k]
        return replace(
            rows,
            q=rows.q[:, tree.columns(k)],
            joint_names=tuple(chain.names),
            joint_types=tuple(j.type for j in chain.joints),
            groups=None,
        )


def read_tree_measurements(
    path: StrPath, tree: Tree, *, angle_unit: str = "rad", length_unit: str = "m"
) -> TreeData:
    """Read a tree's measurements CSV (see the module docstring); its warnings are in
    ``.data.warnings``. Raises :class:`MeasurementError` (a row naming another tip, a
    tip without train rows, targets or contact columns)."""
    try:
        data, warnings = _read_csv(
            path,
            tree.joints,
            angle_unit=angle_unit,
            length_unit=length_unit,
            group_column=TIP_COLUMN,
            optional_joints=frozenset(tree.joint_names[tree.trunk :]),
        )
    except MeasurementError as err:
        if "for --group-column" not in str(err):
            raise
        raise MeasurementError(
            f"{os.fspath(path)}: no '{TIP_COLUMN}' column; with several --tip links each row "
            f"names the tip link it measures in a '{TIP_COLUMN}' column"
        ) from None
    if data.kind not in ("pose", "position", "targets"):
        raise MeasurementError(
            f"{os.fspath(path)}: several tips fit full poses, the x, y, z of each tip or "
            f"targets (x_<id>, ...), not {data.kind} columns"
        )
    names = np.asarray(data.groups)
    unknown = [(line, name) for line, name in zip(data.lines, names) if name not in tree.tips]
    if unknown:
        line, name = unknown[0]
        raise MeasurementError(
            f"{os.fspath(path)}: line {line}: tip '{name}' is not one of the --tip links "
            f"({', '.join(tree.tips)})"
        )
    tip = np.array([tree.tips.index(name) for name in names], dtype=int)
    _check_own_joints(os.fspath(path), tree, data, tip)
    if data.kind == "targets":
        _check_targets(os.fspath(path), tree, TreeData(data, tip))
    for k, name in enumerate(tree.tips):
        if not np.any((tip == k) & (data.split == "train")):
            own = ", ".join(tree.chains[k].names[tree.trunk :])
            raise MeasurementError(
                f"{os.fspath(path)}: no train row measures tip '{name}': its joints ({own}) "
                f"cannot be identified; measure it, or leave --tip {name} out"
            )
    return TreeData(replace(data, warnings=tuple(warnings)), tip)


def _check_own_joints(path: str, tree: Tree, data: Measurements, tip: np.ndarray) -> None:
    """Raise MeasurementError at the first row that leaves a joint of its tip's chain
    empty (the other branches' own joints may be)."""
    for k, name in enumerate(tree.tips):
        columns = tree.columns(k)
        blank = (tip == k)[:, None] & np.isnan(data.q[:, columns])
        if blank.any():
            row, column = np.argwhere(blank)[0]
            joint = tree.joint_names[columns[column]]
            raise MeasurementError(
                f"{path}: line {data.lines[row]}, column {joint!r} is empty; a row of tip "
                f"'{name}' gives every joint of its chain ({', '.join(tree.chains[k].names)})"
            )


def _check_targets(path: str, tree: Tree, measured: TreeData) -> None:
    """Raise MeasurementError for a target that the train rows of two tips see (a target
    sits on one tip link); a target no train row sees is left out (as for one chain), or
    an error with an observer (as ``--observer`` with one tip)."""
    seen = np.array([measured.targets_of(k) for k in range(len(tree.tips))])
    never = [t for t, row in zip(measured.data.target_ids, seen.T, strict=True) if not row.any()]
    if never and isinstance(tree, ObserverTree):
        raise MeasurementError(
            f"{path}: target(s) {', '.join(never)} never seen by '{tree.observer}' in a train "
            "row, so their place on a tip link cannot be identified: drop their columns or "
            "measure them"
        )
    shared = np.flatnonzero(seen.sum(axis=0) > 1)
    if len(shared):
        target = measured.data.target_ids[shared[0]]
        tips = [name for name, row in zip(tree.tips, seen[:, shared[0]], strict=True) if row]
        raise MeasurementError(
            f"{path}: target '{target}' is seen in rows of tips {', '.join(tips)}; a target "
            "sits on one tip link: give each tip's targets their own ids"
        )
