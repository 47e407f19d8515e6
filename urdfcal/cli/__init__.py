"""The ``urdfcal`` command line: one module per subcommand, each with
``add_parser(subparsers)`` and ``run(args) -> int``.

Exit status: 0 success, 2 bad input or usage (one line on stderr), 1 internal error;
130 on SIGINT, 128 + N on SIGTERM or SIGHUP (no temporary file is left: the signal
unwinds the run like an exception).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import logging
import os
import signal
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence

from urdfcal import __version__
from urdfcal.errors import UrdfcalError
from urdfcal.threads import BlasThreads

SUBCOMMANDS = ("fit", "show", "simulate", "plan", "check", "diff", "extract", "compensate")
#: Signals that end a run the way Ctrl-C does: unwinding, so that no temporary file stays.
_TERMINATING = (signal.SIGTERM, signal.SIGHUP)


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived (raised in the main thread, like KeyboardInterrupt)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"urdfcal: error: {message} (see `{self.prog} --help`)\n")


@functools.cache
def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``command``, only that subcommand's module is imported (the others
    get bare parsers: a run imports only what its command uses). Built once per process
    and command (parsing leaves it as it was)."""
    import importlib

    parser = _Parser(prog="urdfcal", description="Kinematic calibration of robot arms from a URDF.")
    parser.add_argument("--version", action="version", version=f"urdfcal {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in SUBCOMMANDS:
        if command in (None, name):
            importlib.import_module(f"urdfcal.cli.{name}").add_parser(sub)
        else:
            sub.add_parser(name)
    return parser


def _command(argv: list[str]) -> str | None:
    """The subcommand that ``argv`` runs (its first word that is not an option), if any."""
    word = next((a for a in argv if not a.startswith("-")), None)
    return word if word in SUBCOMMANDS else None


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (the console script exits with it)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command(argv))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage error (one line, status 2), --help or --version (0)
        return exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    try:
        # one BLAS thread unless a command allows more; SIGTERM/SIGHUP unwind like Ctrl-C
        with _quiet_libraries(args.debug), _unwind_on_signals(), BlasThreads():
            return int(args.func(args) or 0)
    except UrdfcalError as exc:
        if args.debug:
            raise
        print(f"urdfcal: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # a size the user asked for (rows, samples) does not fit
        if args.debug:
            raise
        print(
            f"urdfcal: error: not enough memory ({_one_line(exc) or 'MemoryError'}); use fewer "
            "rows, samples or poses",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("urdfcal: interrupted; no partial output was left", file=sys.stderr)
        return 130
    except Terminated as exc:
        print(f"urdfcal: stopped by {exc}; no partial output was left", file=sys.stderr)
        return 128 + exc.signum
    except BrokenPipeError:  # `urdfcal show robot.urdf | head`: the reader left, not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # a bug: say so, and how to see it
        if args.debug:
            raise
        print(
            f"urdfcal: internal error: {type(exc).__name__}: {_one_line(exc)} "
            "(please report it; rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return 1


def _one_line(exc: BaseException) -> str:
    """The exception's message on one line."""
    return " ".join(str(exc).split("\n")).replace("\r", " ")


@contextlib.contextmanager
def _unwind_on_signals() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`Terminated` while the command runs (main thread
    only; the previous handlers come back afterwards)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum: int, frame: object) -> None:
        raise Terminated(signum)

    previous = {sig: signal.signal(sig, terminate) for sig in _TERMINATING}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def _quiet_libraries(debug: bool) -> Iterator[None]:
    """Keep Python warnings and library log records (numpy, yourdfpy, trimesh) off stderr,
    so that a failed run prints exactly its one error line; ``--debug`` shows them."""
    if debug:
        yield
        return
    previous = logging.root.manager.disable
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        logging.disable(logging.CRITICAL)
        try:
            yield
        finally:
            logging.disable(previous)
