"""A one-line progress display on stderr, for steps that can take more than a second.

Nothing is written unless stderr is a terminal (so piped runs, logs and tests stay
clean, and an error stays one line); the line is redrawn at most 10 times a second with
a carriage return and erased when the step ends, also on an error.

    with Progress("reading data.csv", total=len(rows)) as progress:
        for row in rows:
            ...
            progress.update()
"""

from __future__ import annotations

import shutil
import sys
import time
from typing import TextIO


class Progress:
    """``label: 40% (400/1000) 2.1 s, 3.2 s left note`` (without `total`: ``label: 400 2.1 s
    note``); the time left assumes the rate so far.

    `quiet` or a `stream` (default: ``sys.stderr`` at construction) that is not a TTY
    turns it off; `interval` (s) is the least time between redraws.
    """

    def __init__(
        self,
        label: str,
        total: int | None = None,
        *,
        quiet: bool = False,
        stream: TextIO | None = None,
        interval: float = 0.1,
    ) -> None:
        self.label, self.total, self.count, self.interval = label, total, 0, interval
        self.stream = sys.stderr if stream is None else stream
        self.enabled = not quiet and _is_tty(self.stream)
        self.start = self.last = time.monotonic()
        self.width = 0  # characters drawn on the line (text and padding)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Erase the line (again on exit: harmless)."""
        self._write("")

    def advance(self, done: int, total: int | None = None) -> None:
        """Set the count to `done` (and the total, once known); redraw as :meth:`update`."""
        if total is not None:
            self.total = total
        self.update(done - self.count)

    def update(self, n: int = 1, note: str = "") -> None:
        """Count `n` more done; redraw if the last redraw is `interval` old."""
        self.count += n
        now = time.monotonic()
        if not self.enabled or now - self.last < self.interval:
            return
        self.last = now
        elapsed = now - self.start
        done = f"{self.count} {elapsed:.1f} s"
        if self.total:
            done = (
                f"{100 * self.count / self.total:.0f}% ({self.count}/{self.total}) {elapsed:.1f} s"
            )
            if 0 < self.count < self.total:
                done += f", {elapsed * (self.total - self.count) / self.count:.1f} s left"
        text = f"{self.label}: {done} {note}".rstrip()
        self._write(text[: shutil.get_terminal_size((80, 24)).columns - 1])

    def _write(self, text: str) -> None:
        """Replace the line by `text` (erase it with ``""``)."""
        if not self.enabled or (not text and not self.width):
            return
        try:
            self.stream.write("\r" + text.ljust(self.width) + ("\r" if not text else ""))
            self.stream.flush()
        except (OSError, ValueError):  # a closed or broken terminal: stop drawing
            self.enabled = False
        self.width = max(self.width, len(text)) if text else 0


def _is_tty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed file
        return False
