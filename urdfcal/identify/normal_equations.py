"""Least squares on many rows without the whole Jacobian: residuals and their derivatives
are evaluated on blocks of rows (:func:`urdfcal.identify.jacobian.evaluate` on each) and
reduced as they come, so memory grows with the rows only through the residual vector.

- The linearisation (rank, identifiable subspace, per-group statistics) accumulates the
  triangular factor R of each noise group's Jacobian by QR of ``[R; J_block]``, block after
  block: ``RᵀR = JᵀJ`` without forming JᵀJ, so the rank analysis keeps the precision of a
  QR of the full Jacobian.
- Each pass over the blocks runs on one BLAS thread (:func:`urdfcal.threads.one_thread`):
  their products are tall and thin, and two threads run them up to 40× slower while other
  processes keep the cores busy (measured on the 2-core machine at load average 13: 1.7 s
  on one thread, 66-82 s on two, for the normal equations of 10⁶ poses).
- The solver is Gauss-Newton (iteratively re-weighted for a robust loss) in the whitened
  coordinates of that analysis, where ``JᵀJ`` is close to the identity: the normal
  equations ``Σ J_bᵀ W J_b dy = −Σ J_bᵀ W z_b`` are well conditioned, and a step that
  raises the cost is halved.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from urdfcal.identify.identifiability import Identifiability, analyse_factor, stacked_factor
from urdfcal.identify.jacobian import Observations, evaluate
from urdfcal.identify.noise import GroupStats, robust_cost, robust_weights
from urdfcal.identify.parameters import Layout
from urdfcal.threads import one_thread

#: Data rows per block: a pose block's Jacobian of ~40 parameters is about 8 MB.
BLOCK_ROWS = 4096
#: Gauss-Newton stops when its step is below this, in standard deviations (far above the
#: round-off of the gradient, ~1e-10 for 10^5 rows), or stops shrinking below ROUND_OFF_STEP.
STEP_TOLERANCE = 1e-8
ROUND_OFF_STEP = 1e-6
#: A step that raises the cost is halved at most this many times.
MAX_HALVINGS = 30
#: A cost this much (relative) above the previous one is round-off, not an increase.
COST_ROUNDING = 1e-13


def row_blocks(obs: Observations, rows: int = BLOCK_ROWS) -> Iterator[tuple[slice, Observations]]:
    """(slice of the observations, the observations of the data rows in it) for consecutive
    blocks of ``rows`` data rows. Point observations are sorted by row (see
    :meth:`Observations.from_data`), so each block is a slice."""
    N = len(obs.q)
    for start in range(0, N, rows):
        stop = min(start + rows, N)
        torques = None if obs.torques is None else obs.torques[start:stop]
        if obs.pose:
            part = replace(
                obs,
                q=obs.q[start:stop],
                torques=torques,
                position=obs.position[start:stop],
                rotation_t=obs.rotation_t[start:stop],
            )
            yield slice(start, stop), part
            continue
        lo, hi = np.searchsorted(obs.row, [start, stop])
        part = replace(
            obs,
            q=obs.q[start:stop],
            torques=torques,
            row=obs.row[lo:hi] - start,
            target=obs.target[lo:hi],
            points=obs.points[lo:hi],
        )
        yield slice(lo, hi), part


def _groups(obs: Observations) -> int:
    return len(obs.groups())


def _coordinate_blocks(obs: Observations) -> int:
    """Blocks of 3 coordinates per observation: position (then orientation)."""
    return 2 if obs.pose else 1


def _observations(obs: Observations) -> int:
    return len(obs.q) if obs.pose else len(obs.row)


@dataclass(frozen=True)
class BlockedAnalysis:
    """The linearisation at θ = 0 (see :class:`urdfcal.identify.least_squares`): all
    normalised residuals ``z`` (m,), the rank analysis, the group statistics in whitened
    coordinates, and ``gram`` = (J·whitened)ᵀ(J·whitened) (rank, rank)."""

    z: np.ndarray
    ident: Identifiability
    stats: GroupStats
    gram: np.ndarray


def analyse(layout: Layout, obs: Observations, sigma: np.ndarray, loss: str) -> BlockedAnalysis:
    """Residuals, rank analysis and group statistics at the layout's θ = 0, block by block.

    ``sigma`` (groups,): noise stds (m, rad); ``loss``: the robust loss of the weights."""
    G, C, S = _groups(obs), _coordinate_blocks(obs), _observations(obs)
    theta = np.zeros(layout.size)
    z = np.empty((C, 3, S))
    R: list[np.ndarray | None] = [None] * G  # unweighted, for the rank
    Rw: list[np.ndarray | None] = [None] * G  # with the robust weights, for the stats
    b = [np.zeros(layout.size) for _ in range(G)]
    c = [0.0] * G
    with one_thread():
        for where, part in row_blocks(obs):
            zb, Jb = evaluate(layout, part, theta, sigma)
            z[:, :, where] = zb.reshape(C, 3, -1)
            w = robust_weights(zb, loss)
            for k, g in enumerate(part.groups()):
                Jg, zg = Jb[g], zb[g]
                R[k] = stacked_factor(R[k], Jg)
                wg = np.ones(len(zg)) if w is None else w[g]
                if w is not None:
                    Rw[k] = stacked_factor(Rw[k], Jg * np.sqrt(wg)[:, None])
                b[k] += Jg.T @ (wg * zg)
                c[k] += float(np.sum(wg * zg**2))
    Rw = R if loss == "linear" else Rw
    ident = analyse_factor(np.linalg.qr(np.concatenate(R), mode="r"))
    V = ident.whitened
    A = [(Rk @ V).T @ (Rk @ V) for Rk in Rw]
    z = z.reshape(-1)
    whole = obs.groups()
    n = [float(g.stop - g.start) for g in whole]
    groups = () if loss == "linear" else tuple(z[g] for g in whole)
    stats = GroupStats(A, [V.T @ bk for bk in b], c, n, loss, groups)
    RV = np.concatenate(R) @ V
    return BlockedAnalysis(z, ident, stats, RV.T @ RV)


def _normal_equations(layout, obs, theta, sigma, basis, loss):
    """(robust cost, JᵀWJ, JᵀWz) in the coordinates of ``basis`` at θ, over all blocks."""
    r = basis.shape[1]
    N, g, cost = np.zeros((r, r)), np.zeros(r), 0.0
    with one_thread():
        for _, part in row_blocks(obs):
            zb, Jb = evaluate(layout, part, theta, sigma, basis)
            w = robust_weights(zb, loss)
            WJ = Jb if w is None else Jb * w[:, None]
            N += WJ.T @ Jb
            g += WJ.T @ zb
            cost += robust_cost(zb, loss)
    return cost, N, g


def gauss_newton(
    layout: Layout,
    obs: Observations,
    basis: np.ndarray,
    sigma: np.ndarray,
    loss: str,
    max_passes: int,
    start: tuple[float, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, int, bool]:
    """Minimise the robust cost over θ = basis · y from y = 0; ``start``: (cost, JᵀWJ,
    JᵀWz) there, if known (else one more pass).

    Returns (y, passes over the data with derivatives, whether the step fell below
    STEP_TOLERANCE, or to round-off, within ``max_passes``)."""
    y = np.zeros(basis.shape[1])
    passes = 0
    if start is None:
        start = _normal_equations(layout, obs, basis @ y, sigma, basis, loss)
        passes = 1
    cost, N, g = start
    previous = np.inf
    while passes < max_passes:
        step = -np.linalg.lstsq(N, g, rcond=None)[0]
        size = float(np.linalg.norm(step))
        if size < STEP_TOLERANCE or (size < ROUND_OFF_STEP and size >= previous):
            return y + step, passes, True
        previous = size
        for _ in range(MAX_HALVINGS):
            trial = _normal_equations(layout, obs, basis @ (y + step), sigma, basis, loss)
            passes += 1
            # a step whose predicted decrease is below the cost's round-off cannot be
            # checked against the cost: taken as it is (halving it would only stall)
            predicted = -(g @ step + 0.5 * step @ N @ step)
            if trial[0] <= cost * (1.0 + COST_ROUNDING) or predicted <= COST_ROUNDING * cost:
                break
            step = step / 2.0
        else:
            return y, passes, True  # no descent left: at the optimum to round-off
        y = y + step
        cost, N, g = trial
    return y, passes, False
