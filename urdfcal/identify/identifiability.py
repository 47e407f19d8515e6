"""Which parameters the data determine: rank, conditioning and the unobservable directions.

Everything works on the weighted Jacobian (residuals divided by their noise std) with its
columns scaled to unit norm, so that the rank, the condition number and the null space do
not depend on the units of the parameters (m, rad) nor on the measurement frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from urdfcal.threads import one_thread

#: Singular values below this fraction of the largest one count as zero.
RANK_TOLERANCE = 1e-8
#: A parameter whose unit move (in scaled units) has a larger share in the null space is
#: reported as undetermined (its standard deviation is NaN).
PARTICIPATION_TOLERANCE = 1e-4
#: Entries of a null vector below this fraction of its largest one are left out of its text.
DOMINANT_FRACTION = 0.1
#: Rows per block of the blocked QR factorisation: near cache size, and few LAPACK calls
#: (each one stalls when BLAS threads must share busy cores).
QR_BLOCK_ROWS = 16384
#: Columns per panel of LAPACK's blocked QR update (tpqrt): about 4x faster than geqrf,
#: which factors fewer than 32 columns unblocked, on blocks of 30-40 columns (measured).
QR_PANEL = 8


@dataclass(frozen=True)
class Identifiability:
    """The SVD of a column-scaled weighted Jacobian J (m, p).

    ``scale`` (p,): the column norms of J (1 for a zero column). ``singular_values`` (p,)
    of J / scale, largest first; ``rank`` of them count. ``whitened`` (p, rank): parameter
    steps (original units) spanning the identifiable subspace such that J · whitened has
    orthonormal columns, i.e. a unit step is one standard deviation. ``null`` (p, p − rank):
    the unobservable directions in scaled units (orthonormal)."""

    scale: np.ndarray
    singular_values: np.ndarray
    rank: int
    whitened: np.ndarray
    null: np.ndarray

    @property
    def condition(self) -> float:
        """σ_max / σ_rank of the column-scaled J (the identifiable part)."""
        s = self.singular_values
        return float(s[0] / s[self.rank - 1]) if self.rank else float("inf")


def stacked_factor(R: np.ndarray | None, rows: np.ndarray) -> np.ndarray:
    """The triangular factor (p, p) of a QR factorisation of ``[R; rows]`` (R (p, p) upper
    triangular, or None for ``rows`` (m, p) alone, then zero below row m), so that its
    Gram matrix is RᵀR + rowsᵀrows: LAPACK's triangular-pentagonal QR (tpqrt) updates R
    without factoring it again, on one BLAS thread (:func:`urdfcal.threads.one_thread`)."""
    p = rows.shape[1]
    top = np.zeros((p, p), order="F") if R is None else np.array(R, order="F")
    panel = max(1, min(QR_PANEL, p))
    with one_thread():
        out, _, _, info = lapack.dtpqrt(0, panel, top, rows, overwrite_a=True)
    if info:
        raise ValueError(f"LAPACK dtpqrt: illegal argument {-info}")
    return np.triu(out)


def triangular_factor(A: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """R (min(m, p), p) of a QR factorisation of A / scale (A (m, p), scale (p,)), by
    blocks of rows (so (A / scale)ᵀ(A / scale) = RᵀR, without an (m, p) copy)."""
    R = None
    for i in range(0, len(A), QR_BLOCK_ROWS):
        R = stacked_factor(R, A[i : i + QR_BLOCK_ROWS] / scale)
    return R[: min(len(A), A.shape[1])]


def analyse_jacobian(J: np.ndarray) -> Identifiability:
    """Numerical rank and identifiable subspace of a weighted Jacobian J (m, p).

    The columns are scaled to unit norm; the SVD of the QR factor R has the singular
    values and right vectors of the scaled J. A column that is round-off next to the
    largest (below RANK_TOLERANCE of it) counts as zero: scaling it up would make noise
    look like information."""
    J, scale = _live_columns(J)
    return _of_factor(triangular_factor(J, scale), scale)


def analyse_factor(R: np.ndarray) -> Identifiability:
    """As :func:`analyse_jacobian`, from the triangular factor R (p, p) of a QR
    factorisation of J (J = QR: the columns of R are those of J in an orthonormal basis, so
    they have the same norms, and scaling or zeroing columns commutes with Q)."""
    R, scale = _live_columns(R)
    return _of_factor(R / scale, scale)


def _live_columns(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A with its round-off columns (norm below RANK_TOLERANCE of the largest) zeroed, and
    the column scale: the norms, 1 for a zeroed column."""
    norms = np.sqrt(np.einsum("ij,ij->j", A, A))
    dead = norms <= RANK_TOLERANCE * (norms.max() if A.shape[1] else 0.0)
    if dead.any():
        A = np.where(dead, 0.0, A)
    return A, np.where(dead, 1.0, norms)


def _of_factor(R: np.ndarray, scale: np.ndarray) -> Identifiability:
    """The Identifiability of J / scale = Q R (R (k, p), k ≤ p or p rows)."""
    p = len(scale)
    _, s, Vt = np.linalg.svd(R)
    s = np.concatenate([s, np.zeros(p - len(s))])
    V = Vt.T if Vt.shape[0] == p else _complete(Vt.T)
    rank = int(np.sum(s > RANK_TOLERANCE * s[0])) if p and s[0] > 0 else 0
    return Identifiability(
        scale=scale,
        singular_values=s,
        rank=rank,
        whitened=V[:, :rank] / s[:rank] / scale[:, None],
        null=V[:, rank:],
    )


def _complete(V: np.ndarray) -> np.ndarray:
    """Extend orthonormal columns V (p, k) to an orthonormal basis (p, p)."""
    Q, _ = np.linalg.qr(V, mode="complete")
    return np.concatenate([V, Q[:, V.shape[1] :]], axis=1)


def null_space_groups(null: np.ndarray, names: tuple[str, ...]) -> list[tuple[list[str], int]]:
    """Split the unobservable directions (columns of ``null`` (p, d), one row per name)
    into groups of parameters that trade off against each other: [(names, directions)].

    The basis is made sparse first (reduced row echelon form, pivoting on the largest
    entry), so that each direction is dominated by a few parameters; directions sharing a
    dominant parameter form one group."""
    p, d = null.shape
    basis = null.T.copy()  # (d, p)
    free = np.ones(p)
    for row in range(d):
        col = int(np.argmax(np.max(np.abs(basis[row:]), axis=0) * free))
        best = row + int(np.argmax(np.abs(basis[row:, col])))
        basis[[row, best]] = basis[[best, row]]
        basis[row] /= basis[row, col]
        others = np.arange(d) != row
        basis[others] -= np.outer(basis[others, col], basis[row])
        free[col] = 0.0
    groups: list[tuple[set[int], int]] = []
    for b in basis:
        support = set(np.flatnonzero(np.abs(b) >= DOMINANT_FRACTION * np.max(np.abs(b))).tolist())
        count = 1
        for g in [g for g in groups if g[0] & support]:
            support |= g[0]
            count += g[1]
            groups.remove(g)
        groups.append((support, count))
    return [([names[j] for j in sorted(g)], count) for g, count in groups]


def describe_groups(
    groups: list[tuple[list[str], int]], hint: Callable[[list[str]], str]
) -> tuple[str, ...]:
    """One plain sentence per group of unobservable directions; ``hint(names)`` says what
    data would help."""
    out = []
    for names, count in groups:
        listed = ", ".join(names)
        determined = len(names) - count
        if determined <= 0:
            what = "not observable from these data"
        else:
            combos = "one combination" if determined == 1 else f"{determined} combinations"
            what = (
                f"only {combos} of these {len(names)} can be told from these data "
                "(they compensate each other)"
            )
        out.append(f"{listed}: {what}; {hint(names)}")
    return tuple(out)
