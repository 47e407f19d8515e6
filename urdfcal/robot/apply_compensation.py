"""Applying a compensation (:mod:`urdfcal.robot.compensation`) to joint values: arrays
(:func:`compensate`) and the joint columns of a CSV (:func:`compensate_csv`, ``urdfcal
compensate``), in either direction of :data:`~urdfcal.robot.compensation.DIRECTIONS`.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from urdfcal.data.csv_text import detect_delimiter, read_text
from urdfcal.data.joint_table import read_joint_table
from urdfcal.data.units import from_si
from urdfcal.errors import CompensationError, MeasurementError
from urdfcal.identify.compliance import Compliance
from urdfcal.robot.compensation import DIRECTIONS, CompensationFile

__all__ = ["MAX_DEFLECTION_RAD", "checked_deflection", "compensate", "compensate_csv"]

#: The largest joint deflection (rad) a compensation may give: gearboxes give milliradians
#: under an arm's own weight, so a term that turns a joint by a tenth of a radian is no
#: compliance but a wrong mass, gravity vector or coefficient in the file.
MAX_DEFLECTION_RAD = 0.1


def compensate(
    compliance: Compliance, q: np.ndarray, direction: str, lines: np.ndarray | None = None
) -> np.ndarray:
    """Joint values (N, n), rad or m, of rows q (N, n) in ``direction``:
    ``reading-to-true`` q + c·(τ(q) − τ̄), ``plan-to-command`` its inverse
    (:meth:`~urdfcal.identify.compliance.Compliance.command`); checked by
    :func:`checked_deflection` (``lines``: the rows' file lines, for its message)."""
    if direction == "reading-to-true":
        return checked_deflection(compliance, q, compliance.deflect(q), lines)
    if direction == "plan-to-command":
        return checked_deflection(compliance, q, compliance.command(q), lines)
    raise CompensationError(
        f"unknown direction '{direction}'; choose one of {', '.join(DIRECTIONS)}"
    )


def checked_deflection(
    compliance: Compliance, q: np.ndarray, new: np.ndarray, lines: np.ndarray | None = None
) -> np.ndarray:
    """``new`` (N, n), the rows q (N, n) compensated (rad or m), once every compliant
    joint's change is finite and at most MAX_DEFLECTION_RAD; else CompensationError naming
    the first such row (its file line when ``lines`` (N,) is given) and joint."""
    joints = list(compliance.joints)
    change = np.abs(np.asarray(new)[:, joints] - np.atleast_2d(q)[:, joints])
    bad = ~(change <= MAX_DEFLECTION_RAD)  # NaN and inf too
    if not bad.any():
        return new
    row, k = (int(i) for i in np.argwhere(bad)[0])
    where = f"line {int(lines[row])}" if lines is not None else f"row {row + 1}"
    raise CompensationError(
        f"the compensation turns joint '{compliance.gravity.names[joints[k]]}' by "
        f"{change[row, k]:.3g} rad at {where} ({int(bad.any(axis=1).sum())} row(s) beyond "
        f"{MAX_DEFLECTION_RAD:g} rad): no gearbox gives that under the arm's weight; check the "
        "file's compliance coefficients, masses and gravity vector"
    )


def compensate_csv(
    path: str | os.PathLike[str],
    compensation: CompensationFile,
    direction: str,
    *,
    angle_unit: str = "rad",
    length_unit: str = "m",
) -> tuple[str, int, list[str]]:
    """The text of the CSV at ``path`` (the measurements CSV, or any CSV with a column per
    joint of ``compensation``) with the compliant joints' cells rewritten in ``direction``
    (in the file's units: ``angle_unit`` for revolute joints, full float precision), every
    other byte as it was; the number of rows; and the reader's warnings. Raises
    CompensationError when the file lacks the compensation's joint columns."""
    name = os.fspath(path)
    try:
        header, _, lines, q, _, warnings = read_joint_table(
            name, compensation.joints, angle_unit, length_unit, measurements=False
        )
    except MeasurementError as exc:
        if "missing joint column" not in str(exc):
            raise
        raise CompensationError(
            f"{exc} ({compensation.path} is the compensation of robot '{compensation.robot}', "
            f"joints {', '.join(compensation.names)})"
        ) from None
    new = compensate(compensation.compliance, q, direction, np.asarray(lines))
    text = read_text(name)  # without its BOM, if it has one: that is written back
    bom = "\ufeff" if Path(name).read_bytes()[:3] == b"\xef\xbb\xbf" else ""
    rows = text.splitlines(keepends=True)
    delimiter = detect_delimiter(name, lines[0], _header_text(rows, header), [])
    columns = {header.index(compensation.names[j]): j for j in compensation.compliance.joints}
    units = {
        j: angle_unit if compensation.joints[j].type == "revolute" else length_unit
        for j in columns.values()
    }
    cells = {j: [repr(float(v)) for v in from_si(new[:, j], units[j])] for j in columns.values()}
    for k, number in enumerate(lines):
        row = rows[number - 1]
        body = row.rstrip("\r\n")
        raw = _split_raw(body, delimiter)
        if len(raw) != len(header):
            raise MeasurementError(f"{name}: line {number}: cannot split its cells")
        for column, j in columns.items():
            raw[column] = cells[j][k]
        rows[number - 1] = delimiter.join(raw) + row[len(body) :]
    return bom + "".join(rows), len(lines), warnings


def _header_text(rows: list[str], header: list[str]) -> str:
    """The header line's text (the first content line naming the header's columns)."""
    for row in rows:
        stripped = row.strip()
        if (
            stripped
            and not stripped.startswith("#")
            and not re.fullmatch(r'"?sep=[,;\t]"?[,;\t]*', stripped, re.IGNORECASE)
        ):
            return row
    return ",".join(header)


def _split_raw(line: str, delimiter: str) -> list[str]:
    """The cells of one CSV line as written (quotes and spaces kept), split at the
    delimiters outside quotes."""
    cells, start, quoted = [], 0, False
    for k, char in enumerate(line):
        if char == '"':
            quoted = not quoted
        elif char == delimiter and not quoted:
            cells.append(line[start:k])
            start = k + 1
    cells.append(line[start:])
    return cells
