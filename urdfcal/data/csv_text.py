"""The text of a CSV file split into lines, cells and numeric columns, chunk by chunk (a large
file never holds all its cells as text), with the errors naming file, line and column."""

from __future__ import annotations

import csv
import math
import re
from collections import Counter
from collections.abc import Iterable, Iterator
from operator import methodcaller

import fastnumbers
import numpy as np

from urdfcal.errors import MeasurementError
from urdfcal.inputs import MAX_CSV_BYTES, read_input, shown

_DELIMITERS = (",", ";", "\t")


#: Data lines split into cells at a time (the cells of a whole large file take GBs as text).
CHUNK_ROWS = 16384


#: Characters of the file's text split into lines at a time.
TEXT_PIECE = 1 << 22


#: ASCII characters that mark a piece of text as more than plain data lines (comments,
#: quotes, line breaks of str.splitlines other than "\n" and "\r\n").
_ODD = ("#", '"', "\x0b", "\x0c", "\x1c", "\x1d", "\x1e")


def read_text(path: str) -> str:
    """The file's text (UTF-8, BOM removed); a regular file of at most MAX_CSV_BYTES."""
    try:
        raw = read_input(path, limit=MAX_CSV_BYTES, what="a CSV file", error=MeasurementError)
    except FileNotFoundError:
        raise MeasurementError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise MeasurementError(f"{path}: is a directory, expected a CSV file") from None
    except OSError as error:
        raise MeasurementError(f"{path}: cannot read the file ({error.strerror})") from None
    if raw.startswith(b"PK\x03\x04"):
        raise MeasurementError(
            f"{path}: is a zip archive (an Excel .xlsx workbook?); save the sheet as CSV (UTF-8)"
        )
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise MeasurementError(f"{path}: the file is UTF-16 text; save it as UTF-8 CSV")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = raw[: error.start].count(b"\n") + 1
        raise MeasurementError(
            f"{path}: line {line}: not UTF-8 text (byte 0x{raw[error.start]:02x}); "
            "save the file as UTF-8 CSV"
        ) from None
    if "\0" in text:
        line = text[: text.index("\0")].count("\n") + 1
        raise MeasurementError(f"{path}: line {line}: NUL byte, this is not a text file")
    return text


def detect_delimiter(path: str, line: int, header: str, warnings: list[str]) -> str:
    found = [d for d in (",", ";") if d in header]
    if len(found) > 1:
        raise MeasurementError(
            f"{path}: line {line}: the header mixes ',' and ';' delimiters; use one throughout"
        )
    delimiter = found[0] if found else "\t" if "\t" in header else ","
    if delimiter != ",":
        warnings.append(f"{path}: delimiter {delimiter!r} detected")
    return delimiter


def check_header(path: str, line: int, header: list[str]) -> None:
    if len(header) == 1:
        raise MeasurementError(
            f"{path}: line {line}: the header has a single column {header[0]!r}; "
            "separate the column names with ','"
        )
    if "" in header:
        trailing = all(not name for name in header[header.index("") :])
        hint = "; remove the trailing delimiters (empty columns)" if trailing else ""
        raise MeasurementError(
            f"{path}: line {line}: header column {header.index('') + 1} has no name{hint}"
        )
    counts = Counter(header)  # in header order: linear, also for 100 000 columns
    duplicates = [name for name, count in counts.items() if count > 1]
    if duplicates:
        names = ", ".join(repr(name) for name in duplicates)
        raise MeasurementError(
            f"{path}: line {line}: duplicate column(s) {names} in the header; rename or remove "
            "the extra one"
        )


def _parse_rows(
    path: str, numbers: list[int], texts: list[str], delimiter: str, width: int, plain: bool
) -> list[list[str]]:
    """Split the data lines (their line numbers and texts) into cells, one row per line;
    ``plain`` lines (no quote: see :meth:`NumberedLines._plain`) at the delimiter only."""
    if plain:
        rows = [text.split(delimiter) for text in texts]
        return _checked_widths(path, numbers, texts, rows, delimiter, width)
    reader = csv.reader(texts, delimiter=delimiter, strict=True)
    try:
        rows = list(reader)
    except csv.Error as error:
        rows, problem = [], f"line {numbers[min(reader.line_num, len(texts)) - 1]}: {error}"
    else:
        problem = "a quoted cell spans several lines"
    if len(rows) != len(texts):
        line = next((n for n, text in zip(numbers, texts) if text.count('"') % 2), None)
        raise MeasurementError(
            f"{path}: line {line}: unclosed quote '\"'" if line else f"{path}: {problem}"
        )
    return _checked_widths(path, numbers, texts, rows, delimiter, width)


def _checked_widths(
    path: str,
    numbers: list[int],
    texts: list[str],
    rows: list[list[str]],
    delimiter: str,
    width: int,
) -> list[list[str]]:
    """``rows`` (the cells of the lines ``texts``), or an error naming the first line
    without ``width`` cells."""
    widths = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    if np.any(widths != width):
        k = int(np.argmax(widths != width))
        line, text = numbers[k], texts[k]
        others = [d for d in _DELIMITERS if d != delimiter and len(text.split(d)) == width]
        if others:
            raise MeasurementError(
                f"{path}: line {line}: mixed delimiters: this line uses {others[0]!r}, "
                f"the header {delimiter!r}"
            )
        raise MeasurementError(
            f"{path}: line {line} has {widths[k]} cells but the header has {width} columns"
        )
    return rows


class Column:
    """One column's cells as floats, read chunk by chunk (so that a large file never holds
    all its cells as text): NaN where a cell is not a finite number, and of those cells the
    row indices of the empty ones and the first other one with its text."""

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []
        self.rows = 0
        self.empty: list[int] = []
        self.invalid: tuple[int, str] | None = None

    def extend(self, cells: list[str]) -> None:
        try:  # Python's float() of each cell, in C (fastnumbers; tests/test_speed.py)
            values = fastnumbers.try_array(cells, dtype=np.float64, allow_underscores=True)
        except ValueError:  # an empty or non-numeric cell: convert one by one
            values = np.array([_float_or_nan(c) for c in cells])
        for k in np.flatnonzero(~np.isfinite(values)):
            if not cells[k].strip():
                self.empty.append(self.rows + int(k))
            elif self.invalid is None:
                self.invalid = (self.rows + int(k), cells[k])
        self._parts.append(values)
        self.rows += len(cells)

    def extend_finite(self, values: np.ndarray) -> None:
        """Append cells already converted, every one a finite number."""
        self._parts.append(np.array(values))
        self.rows += len(values)

    def values(self) -> np.ndarray:
        return np.concatenate(self._parts) if self._parts else np.empty(0)


def _float_or_nan(cell: str) -> float:
    try:
        return float(cell)
    except ValueError:
        return math.nan


def parse_columns(
    path: str,
    chunks: Iterable[tuple[np.ndarray, list[str], bool]],
    delimiter: str,
    header: list[str],
    text: set[str],
) -> tuple[dict[str, Column | list[str]], np.ndarray]:
    """The data lines (line numbers, texts, whether plain), in chunks, split into columns: the
    ``text`` columns (``split``, a group column) as their cells, every other one as a
    :class:`Column`; and the line numbers (N,). A text cell is kept as the first equal one
    (text columns hold few values): no cell of a chunk outlives it but those, so that the
    memory of the others goes back to the system."""
    columns: dict[str, Column | list[str]] = {
        name: [] if name in text else Column() for name in header
    }
    seen: dict[str, str] = {}
    lines: list[np.ndarray] = []
    for numbers, texts, plain in chunks:
        cells = _plain_cells(texts, delimiter, len(header)) if plain else None
        if cells is not None:
            _extend_plain(columns, header, text, seen, cells)
        else:
            rows = _parse_rows(path, numbers, texts, delimiter, len(header), plain)
            for name, column in zip(header, zip(*rows, strict=True), strict=True):
                if name in text:
                    column = [seen.setdefault(cell, cell) for cell in column]
                columns[name].extend(column)
        lines.append(numbers)
    return columns, np.concatenate(lines) if lines else np.empty(0, dtype=np.int64)


def _plain_cells(texts: list[str], delimiter: str, width: int) -> list[str] | None:
    """The cells of plain lines (see :meth:`NumberedLines._plain`), row after row, from one
    split of the joined lines: what splitting each line at the delimiter gives when every
    line has ``width`` cells; else None (the lines are then split one by one, which names
    the first line of another width)."""
    counts = np.fromiter(map(methodcaller("count", delimiter), texts), np.int64, len(texts))
    if len(texts) == 0 or np.any(counts != width - 1):
        return None
    return delimiter.join(texts).split(delimiter)


def _extend_plain(
    columns: dict, header: list[str], text: set[str], seen: dict[str, str], cells: list[str]
) -> None:
    """:func:`parse_columns` of one chunk's ``cells`` (row after row): every cell's float()
    at once (NaN where it has none); a column of finite numbers is taken as it is, any other
    one converted again, cell by cell, by :meth:`Column.extend` (its empty and invalid
    cells)."""
    width = len(header)
    values = fastnumbers.try_array(
        cells, dtype=np.float64, allow_underscores=True, on_fail=np.nan
    ).reshape(-1, width)
    finite = np.isfinite(values).all(axis=0)
    for j, name in enumerate(header):
        if name in text:
            columns[name].extend([seen.setdefault(c, c) for c in cells[j::width]])
        elif finite[j]:
            columns[name].extend_finite(values[:, j])
        else:
            columns[name].extend(cells[j::width])


def data_chunks(
    numbered: NumberedLines, delimiter: str
) -> Iterator[tuple[np.ndarray, list[str], bool]]:
    """(line numbers, texts, whether plain) of the data lines not yet taken from
    ``numbered``, at most CHUNK_ROWS at a time: blank lines (also of delimiters only) and
    comments left out."""
    blank = delimiter + " \t"
    for first, piece, plain in numbered.pieces(delimiter):
        keep = (
            range(len(piece))
            if plain
            else [
                k
                for k, line in enumerate(piece)
                if line.strip(blank) and line.strip() and not line.lstrip().startswith("#")
            ]
        )
        for i in range(0, len(keep), CHUNK_ROWS):
            part = keep[i : i + CHUNK_ROWS]
            if plain:
                numbers = np.arange(first + part.start, first + part.stop, dtype=np.int64)
                yield numbers, piece[part.start : part.stop], True
            else:
                numbers = first + np.array(part, dtype=np.int64)
                yield numbers, [piece[k] for k in part], False


class NumberedLines:
    """(1-based number, line) of ``text.splitlines()``, split piece by piece (pieces end at
    a newline, where splitlines always ends a line), remembering the first lines."""

    def __init__(self, text: str) -> None:
        self._text = text
        self._start = 0
        self._number = 0
        self._first: list[str] | None = []
        self._text_piece = ""
        self._piece: list[str] = []  # the lines of the current piece
        self._next = 0  # the first of them not yet taken

    def _load(self) -> bool:
        """Split the next piece into lines; False at the end of the text."""
        text = self._text
        if self._start >= len(text):
            return False
        cut = text.find("\n", self._start + TEXT_PIECE)
        stop = len(text) if cut < 0 else cut + 1
        self._text_piece = text[self._start : stop]
        self._piece, self._next = self._text_piece.splitlines(), 0
        self._start = stop
        return True

    def _plain(self, delimiter: str) -> bool:
        """Whether the current piece is ASCII with no comment, no blank line (nor one of
        delimiters, spaces and tabs only), no quote, and no line break but "\n" or
        "\r\n": then its lines are all data lines, to be split at the delimiter only."""
        text, lines = self._text_piece, self._piece
        if not text.isascii() or any(c in text for c in _ODD):
            return False
        if text.count("\r") != text.count("\r\n"):
            return False
        between = re.compile(rf"\n[ \t{re.escape(delimiter)}]*\r?\n")  # ASCII: no other space
        ends = (lines[0], lines[-1])
        blank = delimiter + " \t"
        return between.search(text) is None and all(line.strip(blank) for line in ends)

    def __iter__(self) -> Iterator[tuple[int, str]]:
        while self._next < len(self._piece) or self._load():
            line = self._piece[self._next]
            self._next += 1
            self._number += 1
            if self._first is not None:
                self._first.append(line)
            yield self._number, line

    def pieces(self, delimiter: str) -> Iterator[tuple[int, list[str], bool]]:
        """(number of the first, lines, whether all are data lines: see :meth:`_plain`) of
        the lines not yet taken, a piece at a time (not remembered)."""
        while self._next < len(self._piece) or self._load():
            lines, first = self._piece[self._next :], self._number + 1
            plain = self._plain(delimiter)
            self._next = len(self._piece)
            self._number += len(lines)
            yield first, lines, plain

    def before(self, number: int) -> list[str]:
        """The lines before line ``number`` (read so far); stops remembering lines."""
        first, self._first = self._first, None
        return first[: number - 1]


def parse_numbers(
    path: str, column: str, cells: Column, lines: list[int], *, allow_empty: bool = False
) -> np.ndarray:
    """(N,) finite floats of one column; NaN for empty cells when ``allow_empty``. The error
    names the first cell in row order that is not a finite number (nor allowed empty)."""
    first_empty = cells.empty[0] if cells.empty and not allow_empty else None
    if first_empty is not None and (cells.invalid is None or first_empty < cells.invalid[0]):
        _number(path, column, "", lines[first_empty], allow_empty)  # raises: empty
    if cells.invalid is not None:
        k, text = cells.invalid
        _number(path, column, text, lines[k], allow_empty)  # raises: not a finite number
    return cells.values()


def _number(path: str, column: str, cell: str, line: int, allow_empty: bool) -> float:
    """One cell as a finite float (NaN if empty and ``allow_empty``)."""
    where = f"{path}: line {line}, column {column!r}"
    cell = cell.strip()
    if not cell:
        if allow_empty:
            return math.nan
        raise MeasurementError(f"{where} is empty")
    try:
        value = float(cell)
    except ValueError:
        hint = " (use '.' as the decimal separator)" if "," in cell else ""
        raise MeasurementError(f"{where}: {shown(cell)} is not a number{hint}") from None
    if not math.isfinite(value):
        raise MeasurementError(f"{where}: {shown(cell)} is not a finite number")
    return value
