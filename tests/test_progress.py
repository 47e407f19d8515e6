"""Progress: silent unless stderr is a terminal; one carriage-return line, erased at the end."""

from __future__ import annotations

import io

import pytest

from urdfcal.progress import Progress


class FakeTty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_silent_when_not_a_tty():
    stream = io.StringIO()
    with Progress("reading", total=10, stream=stream, interval=0.0) as progress:
        for _ in range(10):
            progress.update(note="row")
    assert stream.getvalue() == ""


def test_default_stream_is_stderr_and_silent_under_capture(capsys):
    with Progress("refining", interval=0.0) as progress:
        progress.update(5)
    assert capsys.readouterr().err == ""


def test_quiet_is_silent_on_a_tty():
    stream = FakeTty()
    with Progress("reading", stream=stream, quiet=True, interval=0.0) as progress:
        progress.update()
    assert stream.getvalue() == ""


def test_draws_and_clears_on_a_tty():
    stream = FakeTty()
    with Progress("reading data.csv", total=4, stream=stream, interval=0.0) as progress:
        progress.update(note="first")
        progress.update(3)
    out = stream.getvalue()
    assert "\n" not in out
    assert out.startswith("\rreading data.csv: 25% (1/4) ")
    assert "first" in out
    assert "100% (4/4)" in out
    # the last write blanks the longest line drawn and returns to its start
    last = out[out.rindex("\r", 0, len(out) - 1) :]
    assert last.strip() == "" and last.endswith("\r")
    assert len(last) - 2 >= max(len(part) for part in out.split("\r"))


def test_without_total_shows_the_count():
    stream = FakeTty()
    with Progress("refining", stream=stream, interval=0.0) as progress:
        progress.update(7)
    assert "\rrefining: 7 " in stream.getvalue()


def test_rate_limited(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr("urdfcal.progress.time.monotonic", lambda: clock[0])
    stream = FakeTty()
    with Progress("x", total=1000, stream=stream) as progress:
        for _ in range(1000):  # 1000 updates in 1 s: at most 10 redraws
            clock[0] += 0.001
            progress.update()
    draws = [part for part in stream.getvalue().split("\r") if part.strip()]
    assert 1 <= len(draws) <= 10


def test_nothing_drawn_for_a_quick_step():
    stream = FakeTty()
    with Progress("quick", stream=stream) as progress:  # default interval: 0.1 s
        progress.update()
    assert stream.getvalue() == ""


def test_cleared_when_the_step_fails():
    stream = FakeTty()
    with pytest.raises(RuntimeError, match="boom"):
        with Progress("reading", stream=stream, interval=0.0) as progress:
            progress.update()
            raise RuntimeError("boom")
    out = stream.getvalue()
    assert out.endswith("\r") and out[out.rindex("\r", 0, len(out) - 1) :].strip() == ""


def test_closed_stream_stops_drawing():
    stream = FakeTty()
    progress = Progress("reading", stream=stream, interval=0.0)
    stream.close()
    progress.update()  # no exception
    progress.__exit__(None, None, None)
    assert not progress.enabled


def test_advance_sets_the_total_and_shows_the_time_left(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr("urdfcal.progress.time.monotonic", lambda: clock[0])
    stream = FakeTty()
    with Progress("reading", stream=stream, interval=0.0) as progress:
        clock[0] = 2.0
        progress.advance(250, 1000)  # a quarter in 2 s: 6 s left at that rate
        clock[0] = 8.0
        progress.advance(1000)
    out = stream.getvalue()
    assert "\rreading: 25% (250/1000) 2.0 s, 6.0 s left" in out
    assert "100% (1000/1000) 8.0 s" in out and "8.0 s," not in out
