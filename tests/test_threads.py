"""BLAS threads: one inside a command run unless a large problem on idle cores allows more."""

from __future__ import annotations

import os

import scipy.linalg  # noqa: F401  (loads scipy's own BLAS, as every command does)
from threadpoolctl import threadpool_info, threadpool_limits

from urdfcal import threads


def _blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_a_run_is_single_threaded_and_restores_the_setting(monkeypatch):
    with threadpool_limits(2, user_api="blas"):
        with threads.BlasThreads():
            assert set(_blas_threads()) == {1}
            assert threads.allow(1000) == 1  # small: stays at one thread
            assert set(_blas_threads()) == {1}
        assert set(_blas_threads()) == {2}
    monkeypatch.setattr(threads, "_active", [])  # outside the suite's own block (conftest)
    assert threads.allow(10**12) is None  # no run active: nothing to change


def test_large_problems_use_the_idle_cores(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert threads.threads_for(threads.PARALLEL_WORK - 1) == 1
    monkeypatch.setattr(os, "getloadavg", lambda: (0.2, 0.0, 0.0))
    assert threads.threads_for(threads.PARALLEL_WORK) == 2
    monkeypatch.setattr(os, "getloadavg", lambda: (1.7, 0.0, 0.0))  # the other core is busy
    assert threads.threads_for(threads.PARALLEL_WORK) == 1
    with threadpool_limits(1, user_api="blas"), threads.BlasThreads():
        monkeypatch.setattr(os, "getloadavg", lambda: (0.2, 0.0, 0.0))
        assert threads.allow(threads.PARALLEL_WORK) == 2
        assert set(_blas_threads()) == {2}
