"""The cell geometry file: nominal plates and fixed points for contact data (YAML).

::

    probe: [0.012, -0.018, 0.045]   # optional: the probe point on the tip link, m
    plates:                         # plane contact: round plates in the base link frame
      - id: A                       # the CSV's plane id
        centre: [0.5, 0.0, 0.3]     # m
        normal: [0.0, 0.0, 1.0]     # any length but zero (normalised when read)
        size: 0.3                   # the plate's diameter, m
    points:                         # fixed points in the base link frame
      - id: P1                      # the CSV's point id
        xyz: [0.4, 0.2, 0.3]        # m

``simulate --true-cells`` writes the true plates, points and probe in this format, which
``plan --cells`` reads.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import yaml

from urdfcal.design.contact_poses import Plate
from urdfcal.errors import CellError
from urdfcal.inputs import MAX_YAML_BYTES, read_input, safe_yaml_loader, shown

__all__ = ["Cells", "format_cells", "read_cells"]

_TOP = {"probe", "plates", "points"}
_PLATE = {"id", "centre", "normal", "size"}
_POINT = {"id", "xyz"}


@dataclass(frozen=True)
class Cells:
    """``plates``; fixed ``points`` (K, 3), m, with their ``point_ids``; the ``probe`` (3,)
    on the tip link, m, or None when the file does not give it. Base link frame."""

    plates: tuple[Plate, ...]
    points: np.ndarray
    point_ids: tuple[str, ...]
    probe: np.ndarray | None


def read_cells(path: str | os.PathLike[str], kind: str) -> Cells:
    """Read the cell file at ``path`` for ``kind`` ``"plane"`` (it must list plates) or
    ``"point"`` (points). Raises CellError with one line naming the file and the entry."""
    name = os.fspath(path)
    try:
        raw = read_input(name, limit=MAX_YAML_BYTES, what="a YAML cell file", error=CellError)
    except OSError as err:
        raise CellError(f"cannot read cell file {name}: {err.strerror}") from err
    try:
        document = yaml.load(raw.decode("utf-8"), Loader=safe_yaml_loader())  # noqa: S506
    except yaml.MarkedYAMLError as err:  # what is wrong, and where
        where = f" (line {err.problem_mark.line + 1})" if err.problem_mark else ""
        problem = err.problem or str(err).splitlines()[0]
        raise CellError(f"{name} is not a YAML file: {problem}{where}") from err
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise CellError(f"{name} is not a YAML file: {str(err).splitlines()[0]}") from err
    except RecursionError:
        raise CellError(f"{name}: its YAML is nested too deeply to read") from None
    if not isinstance(document, dict):
        raise CellError(f"{name}: expected a mapping with 'plates' or 'points' (and 'probe')")
    _known(name, "the file", document, _TOP)
    probe = None if document.get("probe") is None else _vector(name, "probe", document["probe"])
    entries = "plates" if kind == "plane" else "points"
    listed = document.get(entries)
    if not isinstance(listed, list) or not listed:
        raise CellError(
            f"{name} lists no {entries}: {kind} contacts need a '{entries}:' list "
            f"(see the README's cell file format)"
        )
    plates: list[Plate] = []
    points: list[np.ndarray] = []
    ids: list[str] = []
    for k, entry in enumerate(listed):
        where = f"{entries}[{k}]"
        if not isinstance(entry, dict):
            raise CellError(f"{name}: {where} is not a mapping")
        _known(name, where, entry, _PLATE if kind == "plane" else _POINT)
        ident = entry.get("id")
        if isinstance(ident, list | dict):
            raise CellError(f"{name}: {where} id must be a name or number, not {shown(ident)}")
        if ident is None or str(ident).strip() == "":
            raise CellError(f"{name}: {where} has no id")
        ident = str(ident).strip()
        if ident in ids:
            raise CellError(f"{name}: {where} repeats the id {ident!r}")
        ids.append(ident)
        where = f"{entries}[{k}] ({ident})"
        if kind == "plane":
            centre = _vector(name, f"{where} centre", entry.get("centre"))
            normal = _vector(name, f"{where} normal", entry.get("normal"))
            length = float(np.linalg.norm(normal))
            if length < 1e-9:
                raise CellError(f"{name}: {where} normal is zero")
            size = entry.get("size")
            if (
                isinstance(size, bool)
                or not isinstance(size, int | float)
                or not (math.isfinite(size) and size > 0)
            ):
                raise CellError(
                    f"{name}: {where} size must be a positive number (m), not {shown(size)}"
                )
            if abs(length - 1.0) > 1e-12:  # a unit normal is kept bit for bit
                normal = normal / length
            plates.append(Plate(ident, centre, normal, float(size)))
        else:
            points.append(_vector(name, f"{where} xyz", entry.get("xyz")))
    return Cells(
        tuple(plates),
        np.array(points).reshape(-1, 3),
        tuple(ids) if kind == "point" else (),
        probe,
    )


def format_cells(
    plates: list[Plate] | tuple[Plate, ...] = (),
    points: np.ndarray | None = None,
    point_ids: tuple[str, ...] | list[str] = (),
    probe: np.ndarray | None = None,
    comment: str = "",
) -> str:
    """YAML text of a cell file (the format :func:`read_cells` reads), floats at ``repr``
    precision; ``comment`` lines go first as ``#`` lines."""
    document: dict[str, object] = {}
    if probe is not None:
        document["probe"] = [float(v) for v in probe]
    if plates:
        document["plates"] = [
            {
                "id": plate.id,
                "centre": [float(v) for v in plate.centre],
                "normal": [float(v) for v in plate.normal],
                "size": float(plate.size),
            }
            for plate in plates
        ]
    if points is not None and len(points):
        document["points"] = [
            {"id": ident, "xyz": [float(v) for v in xyz]}
            for ident, xyz in zip(point_ids, points, strict=True)
        ]
    head = "".join(f"# {line}\n" for line in comment.splitlines())
    return head + yaml.safe_dump(document, sort_keys=False, default_flow_style=None)


def _known(name: str, where: str, mapping: dict, keys: set[str]) -> None:
    unknown = sorted(str(k) for k in mapping if k not in keys)
    if unknown:
        raise CellError(
            f"{name}: {where} has unknown key(s) {', '.join(unknown)}; expected "
            f"{', '.join(sorted(keys))}"
        )


def _vector(name: str, where: str, value: object) -> np.ndarray:
    """Three finite numbers, or CellError."""
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        or not all(math.isfinite(v) for v in value)
    ):
        raise CellError(
            f"{name}: {where} must be three finite numbers [x, y, z], not {shown(value)}"
        )
    return np.array(value, dtype=float)
