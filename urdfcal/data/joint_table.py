"""The joint columns of a CSV (measurements or configurations): the header, the data lines
and the joint values in rad or m, checked against the joint limits, and the split column."""

from __future__ import annotations

import csv
import itertools
import os
import re
from collections.abc import Sequence

import numpy as np

from urdfcal.data.columns import ROW_SPLITS, check_commented_header, check_joint_columns
from urdfcal.data.csv_text import (
    NumberedLines,
    check_header,
    data_chunks,
    detect_delimiter,
    parse_columns,
    parse_numbers,
    read_text,
)
from urdfcal.data.units import (
    MAX_READING_ANGLE,
    MAX_READING_LENGTH,
    REVOLUTE,
    JointSpec,
    check_limits,
    check_magnitude,
    check_units,
    to_si,
)
from urdfcal.errors import MeasurementError

__all__ = ["read_configurations", "read_configurations_with_lines"]


def read_configurations(
    path: str | os.PathLike[str],
    joints: Sequence[JointSpec],
    *,
    angle_unit: str = "rad",
    length_unit: str = "m",
) -> np.ndarray:
    """Joint configurations (N, n), rad or m, from a CSV with one column per joint (as
    ``urdfcal plan`` writes); other columns are ignored, the same checks as for
    measurements apply to the joint columns."""
    path = os.fspath(path)
    return read_joint_table(path, joints, angle_unit, length_unit, measurements=False)[3]


def read_configurations_with_lines(
    path: str | os.PathLike[str],
    joints: Sequence[JointSpec],
    *,
    angle_unit: str = "rad",
    length_unit: str = "m",
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`read_configurations` and the file line number (N,) of each row."""
    path = os.fspath(path)
    table = read_joint_table(path, joints, angle_unit, length_unit, measurements=False)
    return table[3], np.asarray(table[2], dtype=np.int64)


def read_joint_table(
    path,
    joints,
    angle_unit,
    length_unit,
    *,
    measurements: bool,
    text_columns=("split",),
    optional: frozenset[str] = frozenset(),
):
    """(header, cells by column, line numbers, q (N, n) SI, split (N,), warnings) of a CSV;
    empty cells of the ``optional`` joints are NaN (any other empty joint cell is an error)."""
    check_units(angle_unit, length_unit)
    warnings: list[str] = []
    # the lines are taken a chunk at a time: a list of all lines takes GBs for a large file
    numbered = NumberedLines(read_text(path))
    content = (
        (n, line) for n, line in numbered if line.strip() and not line.lstrip().startswith("#")
    )
    first = next(content, None)
    if first is None:
        raise MeasurementError(f"{path}: the file is empty; expected a header row and data rows")
    if re.fullmatch(r'\s*"?sep=[,;\t]"?[,;\t]*\s*', first[1], re.IGNORECASE):
        first = next(content, None)  # Excel's delimiter hint; the delimiter is detected below
        if first is None:
            raise MeasurementError(f"{path}: the file has no header row after its 'sep=' line")
    header_line, header_text = first
    before = numbered.before(header_line)  # every line before the header
    delimiter = detect_delimiter(path, header_line, header_text, warnings)
    try:
        header = [name.strip() for name in next(csv.reader([header_text], delimiter=delimiter))]
    except csv.Error as error:  # e.g. a field over csv's limit of 131 072 characters
        raise MeasurementError(f"{path}: line {header_line}: {error}") from None
    joint_names = tuple(joint.name for joint in joints)
    check_commented_header(path, header, joint_names, before, delimiter)
    check_header(path, header_line, header)
    chunks = data_chunks(numbered, delimiter)
    minimum = 2 if measurements else 1
    head = list(itertools.islice(chunks, 1))
    while sum(len(chunk[0]) for chunk in head) < minimum and (more := next(chunks, None)):
        head.append(more)
    if sum(len(chunk[0]) for chunk in head) < minimum:
        found = "no data rows" if not head else "only 1 data row"
        raise MeasurementError(
            f"{path}: {found} after the header; at least {minimum} "
            f"{'are' if minimum > 1 else 'is'} needed"
        )
    check_joint_columns(path, header, joint_names)
    cells, lines = parse_columns(
        path, itertools.chain(head, chunks), delimiter, header, set(text_columns)
    )
    q = np.empty((len(lines), len(joints)))
    for k, joint in enumerate(joints):
        revolute = joint.type in REVOLUTE
        unit = angle_unit if revolute else length_unit
        values = parse_numbers(
            path, joint.name, cells[joint.name], lines, allow_empty=joint.name in optional
        )
        q[:, k] = to_si(values, unit)
        check_limits(path, joint, q[:, k], lines, unit, revolute, warnings)
        bound = (MAX_READING_ANGLE, "rad") if revolute else (MAX_READING_LENGTH, "m")
        check_magnitude(path, joint.name, q[:, k], lines, *bound)
    if "split" in cells:
        split = cells["split"]  # as written, as nearly always: no cell to strip or lower
        split = np.array(
            split if set(split) <= set(ROW_SPLITS) else [c.strip().lower() for c in split]
        )
        bad = ~np.isin(split, ROW_SPLITS)
        if bad.any():
            k = int(np.argmax(bad))
            raise MeasurementError(
                f"{path}: line {lines[k]}, column 'split': {cells['split'][k].strip()!r} "
                "is not 'train' or 'test'"
            )
    else:
        split = np.full(len(lines), "train")
    return header, cells, lines, q, split, warnings
