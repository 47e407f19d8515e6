"""D-optimal selection of measurement rows: from candidates with weighted Jacobian blocks J_k
(r residuals each, parameters in rad and m), the ``count`` rows that maximise
log det(Σ JₖᵀJₖ).

Greedy forward selection (a small ridge until the rows determine every parameter), then
Fedorov-style exchange passes while log det improves; every step is a rank-r update of all
candidates at once (r = 6 residuals per pose, 3 per point), by the matrix determinant lemma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from urdfcal.errors import IdentificationError

__all__ = ["EXCHANGE_PASSES", "Progress", "Selection", "information_log_det", "select_d_optimal"]

#: Ridge on the column-scaled information matrix (one candidate adds a trace of P on
#: average) while the selected poses do not yet determine every parameter.
RIDGE = 1e-6
#: The selection determines every parameter once the smallest eigenvalue of its scaled
#: information matrix exceeds this fraction of the largest.
FULL_RANK = 1e-12
#: Exchange passes at most; a pass that raises log det by less than EXCHANGE_TOLERANCE
#: (a determinant ratio of 1.001) ends them.
EXCHANGE_PASSES = 4
EXCHANGE_TOLERANCE = 1e-3
#: Rank-r updates between fresh recomputations of the inverse and of every candidate's
#: quadratic form (keeps round-off from accumulating).
REFRESH = 64


class Progress(Protocol):
    """A progress bar: ``update`` after each step, ``note`` says which phase."""

    def update(self, n: int = 1, note: str = "") -> None: ...


@dataclass(frozen=True)
class Selection:
    """Rows chosen by :func:`select_d_optimal`: ``indices`` (count,) distinct candidate
    indices in the order selected (exchanges take the place of the pose they replace),
    ``log_det`` of their information matrix Σ J_kᵀ J_k (in the units of the blocks), the
    number of ``exchanges`` made in ``passes`` exchange passes."""

    indices: np.ndarray
    log_det: float
    exchanges: int
    passes: int


def _log_dets(A: np.ndarray) -> np.ndarray:
    """log det (m,) of symmetric positive definite matrices A (m, r, r); -inf where not."""
    sign, value = np.linalg.slogdet(A)
    return np.where(sign > 0, value, -np.inf)


def _best(D: np.ndarray, trace: np.ndarray, excluded: np.ndarray) -> tuple[int, float]:
    """The k maximising log det(I + D_k) over positive semidefinite D (m, r, r) with traces
    ``trace`` (m,), skipping ``excluded`` (m,) bool, and that value. Exact, but computed
    only where bounds from t = tr D_k and f = ‖D_k‖_F allow a win: log(1 + t) and
    t − f²/2 below, r·log(1 + t/r) and t − f²/2 + f³/3 above (log(1 + λ) ≤ λ − λ²/2 + λ³/3)."""
    r = D.shape[1]
    t = np.where(excluded, 0.0, np.maximum(trace, 0.0))
    f2 = np.einsum("kab,kab->k", D, D)
    quadratic = t - 0.5 * f2
    lower = np.maximum(np.log1p(t), quadratic)
    upper = np.minimum(r * np.log1p(t / r), quadratic + f2**1.5 / 3.0)
    lower[excluded] = upper[excluded] = -np.inf
    rows = np.flatnonzero(upper >= np.max(lower) - 1e-12)
    values = _log_dets(np.eye(r) + D[rows])
    k = int(np.argmax(values))
    return int(rows[k]), float(values[k])


class _Design:
    """A selection of candidates (X (m, r, P), column-scaled), M its information matrix
    (plus the ridge), M⁻¹ and, for every candidate k, D_k = X_k M⁻¹ X_kᵀ (r, r): adding k
    multiplies det M by det(I + D_k), removing a selected k by det(I − D_k) (the matrix
    determinant lemma). Each change is a rank-r update of M⁻¹ (Woodbury) and of every D_k."""

    def __init__(self, X: np.ndarray) -> None:
        self.X = X
        self.m, self.r, self.p = X.shape
        self.flat = X.reshape(self.m * self.r, self.p)
        self.eye = np.eye(self.r)
        self.ridge = RIDGE
        self.info = self.ridge * np.eye(self.p)
        self.selected: list[int] = []
        self.chosen = np.zeros(self.m, dtype=bool)
        self._refresh()

    def _refresh(self) -> None:
        """M⁻¹ and every D_k afresh from M."""
        Linv = np.linalg.inv(np.linalg.cholesky(self.info))
        self.Minv = Linv.T @ Linv
        G = (self.flat @ Linv.T).reshape(self.m, self.r, self.p)  # X_k L⁻ᵀ
        self.D = G @ G.transpose(0, 2, 1)
        self.trace = np.einsum("kii->k", self.D)
        self.updates = 0

    def _update(self, k: int, sign: float) -> None:
        """M ← M + sign·X_kᵀX_k, with M⁻¹ and every D_j."""
        W = np.linalg.cholesky(np.linalg.inv(self.eye + sign * self.D[k]))
        HW = self.Minv @ self.X[k].T @ W  # M⁻¹ −= sign·HW·HWᵀ
        F = (self.flat @ HW).reshape(self.m, self.r, self.r)  # D_j −= sign·F_j F_jᵀ
        FF = F @ F.transpose(0, 2, 1)
        if sign > 0:
            self.D -= FF
        else:
            self.D += FF
        self.trace = np.einsum("kii->k", self.D)
        self.Minv -= sign * (HW @ HW.T)
        self.info += sign * (self.X[k].T @ self.X[k])
        self.chosen[k] = sign > 0
        self.updates += 1
        if self.updates >= REFRESH:
            self._refresh()

    def greedy_step(self) -> None:
        """Add the candidate with the largest gain log det(I + D_k)."""
        k = _best(self.D, self.trace, self.chosen)[0]
        self._update(k, 1.0)
        self.selected.append(k)

    def full_rank(self) -> bool:
        """Whether the selection (without the ridge) determines every parameter."""
        if len(self.selected) * self.r < self.p:
            return False
        w = np.linalg.eigvalsh(self.info - self.ridge * np.eye(self.p))
        return bool(w[-1] > 0 and w[0] > FULL_RANK * w[-1])

    def drop_ridge(self) -> None:
        self.info -= self.ridge * np.eye(self.p)
        self.ridge = 0.0
        self._refresh()

    def exchange(self, position: int) -> float:
        """Replace the pose at ``position`` of the selection by the candidate that raises
        log det most, if any does; returns the increase (0 when nothing is swapped)."""
        i = self.selected[position]
        Di = self.D[i]
        rest = np.linalg.eigvalsh(self.eye - Di)
        if rest[0] < 1e-9:  # the others alone do not determine every parameter: keep i
            return 0.0
        loss = float(np.sum(np.log(rest)))
        # Without i, D_j grows at most by the factor 1 / (1 − λmax(D_i)) = 1 / rest[0], and
        # log det(I + D) ≤ r·log(1 + tr D / r): only candidates that may win are evaluated.
        bound = self.r * np.log1p(np.maximum(self.trace, 0.0) / (self.r * rest[0])) + loss
        bound[self.chosen] = -np.inf
        rows = np.flatnonzero(bound > 1e-9)
        if not rows.size:
            return 0.0
        W = np.linalg.cholesky(np.linalg.inv(self.eye - Di))
        F = self.X[rows] @ (self.Minv @ self.X[i].T @ W)
        gains = _log_dets(self.eye + self.D[rows] + F @ F.transpose(0, 2, 1))
        best = int(np.argmax(gains))
        change = loss + float(gains[best])
        if not change > 1e-9:
            return 0.0
        j = int(rows[best])
        self._update(i, -1.0)
        self._update(j, 1.0)
        self.selected[position] = j
        return change


def select_d_optimal(
    blocks: np.ndarray,
    count: int,
    *,
    passes: int = EXCHANGE_PASSES,
    progress: Progress | None = None,
) -> Selection:
    """Choose ``count`` distinct candidates maximising log det Σ_k J_kᵀ J_k.

    ``blocks`` (m, r, P): each candidate's weighted Jacobian J_k (r residuals). Columns
    are scaled to unit mean square first (log det then only shifts by a constant). Greedy
    forward selection with a ridge RIDGE·I until the selection determines every parameter,
    then at most ``passes`` exchange passes (each pose in turn swapped for the best
    unselected candidate while that raises log det). ``progress.update()`` is called once
    per step. Raises IdentificationError when ``count`` poses cannot determine the P
    parameters, saying how many the greedy selection needs."""
    blocks = np.asarray(blocks, dtype=float)
    m, r, p = blocks.shape
    if not 0 < count <= m:
        raise ValueError(f"count {count} is not between 1 and the {m} candidates")
    norms = np.sqrt(np.einsum("krp,krp->p", blocks, blocks) / m)
    scale = np.where(norms > 0.0, norms, 1.0)
    design = _Design(blocks / scale)
    while len(design.selected) < m:
        if design.ridge == 0.0 and len(design.selected) >= count:
            break
        design.greedy_step()
        if design.ridge and design.full_rank():
            design.drop_ridge()
        if progress is not None and len(design.selected) <= count:
            progress.update(note="greedy")
    if design.ridge:
        w = np.linalg.eigvalsh(design.info - design.ridge * np.eye(p))
        missing = int(np.sum(w <= FULL_RANK * w[-1]))
        raise IdentificationError(
            f"even all {m} candidate poses leave {missing} of the {p} parameters' "
            "combinations undetermined: widen the joint limits or reduce --margin"
        )
    if len(design.selected) > count:
        raise IdentificationError(
            f"{count} poses cannot determine the {p} parameters of the minimal set "
            f"({r} residuals per pose): plan at least {len(design.selected)} poses"
        )
    exchanges = done = 0
    for _ in range(passes if count < m else 0):
        done += 1
        gained = 0.0
        for position in range(count):
            change = design.exchange(position)
            gained += change
            exchanges += change > 0.0
            if progress is not None:
                progress.update(note=f"exchange pass {done}")
        if gained < EXCHANGE_TOLERANCE:
            break
    indices = np.array(design.selected)
    sign, log_det = np.linalg.slogdet(_information(blocks[indices]))
    return Selection(indices, float(log_det) if sign > 0 else -math.inf, exchanges, done)


def _information(blocks: np.ndarray) -> np.ndarray:
    """Σ_k J_kᵀ J_k (P, P) of blocks (k, r, P)."""
    flat = blocks.reshape(-1, blocks.shape[-1])
    return flat.T @ flat


def information_log_det(J: np.ndarray) -> float:
    """log det(JᵀJ), -inf when singular (scaled internally for accuracy)."""
    norms = np.linalg.norm(J, axis=0)
    scale = np.where(norms > 0.0, norms, 1.0)
    sign, value = np.linalg.slogdet((J / scale).T @ (J / scale))
    return float(value + 2.0 * np.sum(np.log(scale))) if sign > 0 else -math.inf
