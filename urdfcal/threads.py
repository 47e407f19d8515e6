"""BLAS threads of a command run, chosen from the size of its problem (threadpoolctl).

Multi-threaded BLAS pays only on large products, and only when the other cores are free:
while other processes keep the cores busy, its threads wait for each other on every call.
Measured with ``scripts/bench.py --threads`` on the 2-core machine with the other core
busy: the 42-pose PUMA 560 fit gains nothing from 2 threads, and fits of 1 000 to 100 000
poses take 2-4× longer with 2 threads than with 1. So a run starts with one BLAS thread
(:class:`BlasThreads`, entered by the CLI), and a command raises the limit only for a
problem of at least PARALLEL_WORK residuals × parameters, and only to the cores that the
load average leaves idle. (PARALLEL_WORK, 100 000 poses of a 6-joint arm, is where
the block products of :mod:`urdfcal.identify.normal_equations` are large enough for a
second thread; the development machine was never idle to measure it.)"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

import numpy as np

#: Residuals × parameters from which more BLAS threads pay (when the cores are idle).
PARALLEL_WORK = 18_000_000


def threads_for(work: int) -> int:
    """BLAS threads for a problem of ``work`` residuals × parameters: 1 below PARALLEL_WORK,
    else the cores that the 1-minute load average leaves idle (at least 1)."""
    cores = os.cpu_count() or 1
    if work < PARALLEL_WORK or cores == 1:
        return 1
    busy = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    return max(1, min(cores, round(cores - busy + 0.5)))


class BlasThreads(contextlib.AbstractContextManager):
    """One BLAS thread inside the block (for the libraries loaded at entry, or at the
    outermost block's entry when nested; scipy.linalg's is loaded first); :func:`allow`
    raises the limit for a large problem; the libraries' own settings come back on exit."""

    def __init__(self) -> None:
        self._controller: Any = None
        self._limiters: list[Any] = []

    def __enter__(self) -> BlasThreads:
        import scipy.linalg  # noqa: F401  (its own BLAS, beside numpy's)
        from threadpoolctl import ThreadpoolController

        # nested inside another (a command run from a caller's block): its libraries
        self._controller = _active[-1]._controller if _active else ThreadpoolController()
        self._limit(1)
        _active.append(self)
        return self

    def use(self, work: int) -> int:
        """Allow the BLAS threads :func:`threads_for` ``work``; returns their number."""
        threads = threads_for(work)
        if threads > 1:
            self._limit(threads)
        return threads

    def _limit(self, threads: int) -> None:
        self._limiters.append(self._controller.limit(limits=threads, user_api="blas"))

    def __exit__(self, *exc: object) -> None:
        _active.remove(self)
        while self._limiters:
            self._limiters.pop().restore_original_limits()


_active: list[BlasThreads] = []


def allow(work: int) -> int | None:
    """Let the innermost active :class:`BlasThreads` use the threads for a problem of
    ``work`` residuals × parameters; returns the BLAS threads (None: no limit active)."""
    return _active[-1].use(work) if _active else None


def fit_work(data, n_joints: int) -> int:
    """Residuals × parameters of a least-squares fit of measurements ``data`` (see
    :class:`~urdfcal.data.measurements.Measurements`) on a chain of ``n_joints`` joints (4 per
    joint, 6 for the base, 3 per target: an upper bound)."""
    if data.poses is not None:
        return 6 * len(data.q) * (4 * n_joints + 6)
    if getattr(data, "contact_kind", None) is not None:
        return 3 * len(data.q) * (4 * n_joints + 3 + 3 * len(data.contact_ids))
    seen = int(np.count_nonzero(np.all(np.isfinite(data.points), axis=-1)))
    return 3 * seen * (4 * n_joints + 6 + 3 * data.points.shape[1])


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """One BLAS thread inside the block, whatever the limit outside: for LAPACK's thin QR
    updates (:func:`urdfcal.identify.identifiability.stacked_factor`), which run 3-8×
    slower on 2 threads than on 1 while other processes keep the cores busy (measured on
    the 2-core machine) and gain little from a second thread when they are idle."""
    global _controller
    if _controller is None:
        import scipy.linalg  # noqa: F401  (its own BLAS, beside numpy's)
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    limiter = _controller.limit(limits=1, user_api="blas")
    try:
        yield
    finally:
        limiter.restore_original_limits()


_controller: Any = None


@contextlib.contextmanager
def blas_threads(work: int = 0) -> Iterator[int]:
    """A :class:`BlasThreads` block for a problem of ``work`` residuals × parameters;
    yields the BLAS threads it allows."""
    with BlasThreads() as threads:
        yield threads.use(work)
