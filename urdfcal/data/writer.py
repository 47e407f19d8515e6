"""Write measurements as CSV text (the format :mod:`urdfcal.data.reader` reads), in rad or deg,
m or mm, with floats that read back to the same numbers."""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.data.columns import _POSITION, _QUATERNION
from urdfcal.data.measurements import Measurements
from urdfcal.data.units import _REVOLUTE, _check_units, _from_si
from urdfcal.errors import OutputError
from urdfcal.model.spatial import invert_transforms

__all__ = ["write_measurements"]


def write_measurements(
    path: str | os.PathLike[str],
    m: Measurements,
    *,
    comments: Sequence[str] = (),
    angle_unit: str = "rad",
    length_unit: str = "m",
    extra_columns: Mapping[str, np.ndarray] | None = None,
) -> str:
    """Return the CSV text of ``m`` (the caller writes it to ``path``).

    Floats are written with ``repr`` precision, so reading the text back gives the same
    numbers (in deg or mm: whenever the value has an exact decimal in that unit, as when
    it was read from such a file; otherwise within 1 ulp; rotations within a few ulp).
    ``comments`` become ``#`` lines before the header; ``extra_columns`` ((N,) arrays)
    follow the split column. ``path`` only names the file in messages. The poses of
    ``m.pose_of == "world-in-tip"`` data are written as measured_T_world.
    """
    path = os.fspath(path)
    _check_units(angle_unit, length_unit)
    types = m.joint_types
    if len(types) != len(m.joint_names):
        if (angle_unit, length_unit) != ("rad", "m"):
            raise ValueError("writing joints in deg or mm needs m.joint_types")
        types = ("revolute",) * len(m.joint_names)  # in rad and m the type does not matter
    columns: dict[str, list[object]] = {}
    for k, (name, kind) in enumerate(zip(m.joint_names, types, strict=True)):
        unit = angle_unit if kind in _REVOLUTE else length_unit
        columns[name] = _cells(_from_si(m.q[:, k], unit))
    if m.contact_kind is not None:
        ids = np.asarray(m.contact_ids, dtype=object)
        positions, names = np.zeros((len(m.q), 0)), ()
        columns[m.contact_kind] = [str(c) for c in ids[m.contact]]
    elif m.poses is not None:
        poses = invert_transforms(m.poses) if m.pose_of == "world-in-tip" else m.poses
        positions = poses[:, :3, 3]
        quaternions = Rotation.from_matrix(poses[:, :3, :3]).as_quat(canonical=True)
        names = _POSITION
    else:
        positions = m.points.reshape(len(m.q), -1)
        names = _POSITION if m.tip_point else tuple(f"{a}_{i}" for i in m.target_ids for a in "xyz")
    for j, name in enumerate(names):
        columns[name] = _cells(_from_si(positions[:, j], length_unit))
    if m.poses is not None:
        for j, name in enumerate(_QUATERNION):
            columns[name] = _cells(quaternions[:, j])
    columns["split"] = [str(s) for s in m.split]
    for name, values in (extra_columns or {}).items():
        if name in columns:
            raise OutputError(f"{path}: extra column {name!r} clashes with a measurement column")
        values = np.asarray(values)
        if values.shape != (len(m.q),):
            raise ValueError(
                f"extra column {name!r} has shape {values.shape}, expected ({len(m.q)},)"
            )
        columns[name] = _cells(values)

    out = io.StringIO()
    for comment in comments:
        out.writelines(f"# {line}\n" for line in comment.splitlines() or [""])
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(zip(*columns.values(), strict=True))
    return out.getvalue()


def _cells(values: np.ndarray) -> list[object]:
    """(N,) values as CSV cells: Python floats (the csv writer uses ``repr``; NaN becomes an
    empty cell), anything else as ``str``."""
    if values.dtype.kind != "f":
        return [str(v) for v in values.tolist()]
    cells: list[object] = values.tolist()
    for k in np.flatnonzero(np.isnan(values)):
        cells[k] = None
    return cells
