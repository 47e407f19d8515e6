"""Which joint configurations to measure, and how accurate a calibration from them will be.

Two kinds of plan, both within the joint limits less a margin (a fraction of each range):

- the per-joint protocol of Shih, Hung & Lin (1995), which the closed form needs: one
  block of poses per joint, joint 1's first; in block i the joints before i are held at
  one home configuration, joint i is spread over its range (large moves) and the joints
  after it are random (:func:`urdfcal.simulate.truth.protocol_configs`);
- a D-optimal pose set for the least-squares fit: from uniformly random candidates, the
  poses that maximise log det(JᵀJ), J the weighted Jacobian of the complete minimal
  parameter set (:func:`urdfcal.identify.least_squares.design_jacobian`) at the nominal
  model. Greedy forward selection (a small ridge until the poses determine every
  parameter), then Fedorov-style exchange passes while log det improves; every step is a
  rank-r update of all candidates at once (r = 6 residuals per pose, 3 per point), by the
  matrix determinant lemma.

With a collision check (``free``: a function of configurations (N, n) giving (N,) bool,
e.g. :meth:`urdfcal.design.collision.CollisionModel.free`), both plans draw only collision-free
configurations: the D-optimal candidates and the prediction's random poses are drawn until
enough are free; in the protocol, a colliding pose has its later (random) joints drawn
again, up to RESAMPLE times, and is skipped if it still collides.

The prediction is that of the least-squares fit at the nominal model with the stated
noise: the parameter covariance (JᵀJ)⁻¹ mapped to the 3-D tip position error at random
configurations (linearised; the true robot is close to the nominal one). Parameter
combinations that no configuration within the limits determines (a measured point on the
last joint's axis hides that joint from position data) are left out of both, with a
warning: they do not move the measured point either.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.linalg

from urdfcal.design.contact_poses import Plate, plane_contacts, point_contacts, spread_counts
from urdfcal.errors import IdentificationError
from urdfcal.identify.contact import ROWS_PER_CONTACT, design_scale_constraint
from urdfcal.identify.identifiability import analyse_jacobian, null_space_groups
from urdfcal.identify.jacobian import design_jacobian
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import Chain
from urdfcal.simulate.truth import joint_ranges, protocol_configs, random_configs

__all__ = [
    "Accuracy",
    "Plan",
    "Selection",
    "format_configurations",
    "plan_contact",
    "plan_d_optimal",
    "plan_per_joint",
    "predict_accuracy",
    "select_d_optimal",
]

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
#: Random configurations of the accuracy prediction, and normal samples per configuration.
ACCURACY_POSES = 1000
ACCURACY_SAMPLES = 4000
#: Redraws of a protocol pose's later joints while it collides; draws of random
#: configurations at most, per free one needed.
RESAMPLE = 50
MAX_DRAWS = 100

#: Which configurations (N, n) are collision-free, (N,) bool.
Free = Callable[[np.ndarray], np.ndarray]

#: Below these joint motions (rad, m) the closed form's axis of that joint is poorly
#: determined (the paper: larger motions give better conditioning).
WEAK_MOTION_RAD = math.radians(30.0)
WEAK_MOTION_M = 0.05


class _Progress(Protocol):
    def update(self, n: int = 1, note: str = "") -> None: ...


@dataclass(frozen=True)
class Accuracy:
    """Predicted 3-D position error (mm) of the measured point (the tip origin) after a
    least-squares calibration, over ``poses`` random configurations: ``mean`` (the expected
    error, averaged over the configurations), ``rms`` and ``max`` (the largest
    per-configuration RMS). ``sigma_mm``, ``sigma_deg`` (None for position data): the noise
    stds assumed."""

    mean_mm: float
    rms_mm: float
    max_mm: float
    poses: int
    sigma_mm: float
    sigma_deg: float | None

    def describe(self, *, ascii: bool = False, note: str = "") -> str:
        """``predicted after calibration (σ = 0.1 mm, 0.05°): mean … over 1000 random poses``;
        ``note`` goes inside the parentheses, ``ascii`` spells σ and ° out."""
        sigma, deg = ("sigma", " deg") if ascii else ("σ", "°")
        noise = f"{sigma} = {self.sigma_mm:g} mm"
        if self.sigma_deg is not None:
            noise += f", {self.sigma_deg:g}{deg}"
        if note:
            noise += f"; {note}"
        return (
            f"predicted after calibration ({noise}): mean {self.mean_mm:.2g} mm, "
            f"RMS {self.rms_mm:.2g} mm, max {self.max_mm:.2g} mm over {self.poses} random poses"
        )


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


@dataclass(frozen=True)
class Plan:
    """Joint configurations ``q`` (N, n), rad or m, in measuring order, and what they
    determine.

    ``protocol``: ``"per-joint"`` (``blocks``: the block size, one block per joint, joint 1
    first) or ``"d-optimal"`` (``candidates`` random candidates, ``exchanges`` swaps in
    ``passes`` passes). ``pose``: planned for full poses (else positions of the tip
    origin). ``parameter_names``: the minimal set; ``rank``: how many combinations of them
    the plan determines (all, unless no configuration within the limits can: the plan is
    then for the others, and a warning names them, or a note for what the data kind cannot
    see). ``kind``: ``"tracker"``, or ``"plane"`` / ``"point"`` contact, whose rows touch
    ``contact_ids[contact[k]]`` (``protocol`` ``"d-optimal"``). ``log_det``: log det(JᵀJ) of the
    weighted Jacobian on those (σ as in ``accuracy``; parameters in rad and m);
    ``random_log_det``: the same for as many random candidates (d-optimal only).
    ``condition`` as ``fit`` reports it (column-scaled Jacobian). ``collisions``: how the
    poses were kept free of collisions ("" without a check). ``warnings``: one-line
    remarks for the user."""

    q: np.ndarray
    protocol: str
    pose: bool
    parameter_names: tuple[str, ...]
    log_det: float
    random_log_det: float | None
    rank: int
    condition: float
    accuracy: Accuracy
    blocks: int = 0
    candidates: int = 0
    exchanges: int = 0
    passes: int = 0
    collisions: str = ""
    warnings: tuple[str, ...] = ()
    kind: str = "tracker"
    contact: np.ndarray | None = None
    contact_ids: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def n_parameters(self) -> int:
        return len(self.parameter_names)


# --- D-optimal selection ----------------------------------------------------------------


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
    progress: _Progress | None = None,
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


def _log_det(J: np.ndarray) -> float:
    """log det(JᵀJ), -inf when singular (scaled internally for accuracy)."""
    norms = np.linalg.norm(J, axis=0)
    scale = np.where(norms > 0.0, norms, 1.0)
    sign, value = np.linalg.slogdet((J / scale).T @ (J / scale))
    return float(value + 2.0 * np.sum(np.log(scale))) if sign > 0 else -math.inf


# --- the accuracy prediction ------------------------------------------------------------


def predict_accuracy(
    model: CpcModel,
    q: np.ndarray,
    q_test: np.ndarray,
    *,
    pose: bool = True,
    sigma_mm: float = 0.1,
    sigma_deg: float = 0.05,
    basis: np.ndarray | None = None,
) -> Accuracy:
    """The 3-D position error of the tip origin at ``q_test`` (K, n) expected after a
    least-squares calibration from measurements at ``q`` (N, n) (rad or m) with noise stds
    ``sigma_mm`` per position coordinate and ``sigma_deg`` per orientation component (full
    poses; ignored with ``pose=False``). Linearised at ``model``: the parameter covariance
    (JᵀJ)⁻¹ of the weighted Jacobian, mapped to each configuration's tip position (3, 3);
    the mean error ‖δp‖ by Monte Carlo over ACCURACY_SAMPLES normal samples (seeded).
    ``basis`` (P, r): only the parameter moves it spans are estimated (the others cannot be,
    and do not move the measured point). Raises IdentificationError when the poses do not
    determine them."""
    J = _jacobian(model, q, pose, sigma_mm, sigma_deg, basis)
    ident = analyse_jacobian(J)
    if ident.rank < J.shape[1]:
        raise IdentificationError(
            f"{len(q)} poses leave {J.shape[1] - ident.rank} of the {J.shape[1]} parameters' "
            "combinations undetermined: plan more poses"
        )
    covariance = ident.whitened @ ident.whitened.T  # (JᵀJ)⁻¹
    Jt = _jacobian(model, q_test, pose, sigma_mm, sigma_deg, basis)
    r = 6 if pose else 3
    G = Jt.reshape(len(q_test), r, -1)[:, :3] * (sigma_mm / 1000.0)  # m per parameter unit
    return _accuracy(G, covariance, sigma_mm, sigma_deg if pose else None)


def _accuracy(
    G: np.ndarray, covariance: np.ndarray, sigma_mm: float, sigma_deg: float | None
) -> Accuracy:
    """The Accuracy of points whose moves per parameter unit are G (K, 3, P), m, for the
    parameter covariance (P, P)."""
    cov = np.einsum("kip,pq,kjq->kij", G, covariance, G)
    lam = np.clip(np.linalg.eigvalsh(cov), 0.0, None)  # (K, 3) m²
    z2 = np.random.default_rng(0).standard_normal((ACCURACY_SAMPLES, 3)) ** 2
    mean = float(np.mean(np.sqrt(lam @ z2.T)))
    trace = lam.sum(axis=1)
    return Accuracy(
        mean_mm=mean * 1000.0,
        rms_mm=float(np.sqrt(np.mean(trace))) * 1000.0,
        max_mm=float(np.sqrt(np.max(trace))) * 1000.0,
        poses=len(G),
        sigma_mm=float(sigma_mm),
        sigma_deg=None if sigma_deg is None else float(sigma_deg),
    )


def _jacobian(model, q, pose, sigma_mm, sigma_deg, basis=None) -> np.ndarray:
    """design_jacobian (N·r, P), or its moves along ``basis`` (N·r, k)."""
    J, _ = design_jacobian(model, q, pose=pose, sigma_mm=sigma_mm, sigma_deg=sigma_deg)
    return J if basis is None else J @ basis


# --- the two plans ----------------------------------------------------------------------


def _check(margin: float, sigma_mm: float, sigma_deg: float) -> None:
    if not 0.0 <= margin < 0.5:
        raise ValueError(f"margin {margin!r} is not in [0, 0.5)")
    for name, value in (("sigma_mm", sigma_mm), ("sigma_deg", sigma_deg)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, not {value!r}")


def _identifiable(
    model: CpcModel, J: np.ndarray, names: tuple[str, ...], pose: bool, tip_point: bool = True
) -> tuple[np.ndarray | None, str | None]:
    """What configurations within the limits can determine, from the Jacobian J of many
    random ones: (None, None) when every parameter; else an orthonormal basis (P, rank),
    in rad and m, of the parameter moves orthogonal to those that no configuration shows
    (they do not move the measured point either), and a warning naming them (``tip_point``:
    position data measure the tip origin, which the warning checks against the last axis)."""
    ident = analyse_jacobian(J)
    if ident.rank == len(names):
        return None, None
    null = ident.null / ident.scale[:, None]  # the unobservable moves, rad and m
    Q, _ = np.linalg.qr(null, mode="complete")
    basis = Q[:, null.shape[1] :]
    groups = null_space_groups(ident.null, names)
    involved = {n for group, _ in groups for n in group}
    owners = list(dict.fromkeys(n.rsplit(".", 1)[0] for n in names if n in involved))
    missing = len(names) - ident.rank
    what = (
        f"{missing} parameter combination(s) of {', '.join(owners)} cannot be determined "
        f"within the joint limits; planned for the other {ident.rank} (fit needs "
        "--allow-unidentifiable)"
    )
    if not pose and tip_point and not model.prismatic[-1]:
        c = model.links[-1][:3, 3]  # the tip origin in joint frame n
        if math.hypot(c[0], c[1]) < 1e-6:
            what = (
                f"the tip origin lies on the axis of '{model.joint_names[-1]}', which its "
                f"positions cannot show: {what}; plan for full poses, or measure a point off "
                "that axis"
            )
    return basis, what


def _summary(model, q, pose, sigma_mm, sigma_deg, rng, margin, chain, basis, advice, free=None):
    """(log det, rank, condition, accuracy) of the poses q; the accuracy over random
    configurations that ``free`` accepts."""
    J = _jacobian(model, q, pose, sigma_mm, sigma_deg)
    ident = analyse_jacobian(J)  # the condition as fit reports it
    rank = len(ident.scale) if basis is None else basis.shape[1]
    if basis is not None:
        J = J @ basis
    if analyse_jacobian(J).rank < rank:
        raise IdentificationError(
            f"these {len(q)} poses leave {rank - analyse_jacobian(J).rank} of the {rank} "
            f"parameters' combinations undetermined: {advice}"
        )
    q_test = _free_configs(chain, ACCURACY_POSES, rng, margin, free)[0]
    accuracy = predict_accuracy(
        model, q, q_test, pose=pose, sigma_mm=sigma_mm, sigma_deg=sigma_deg, basis=basis
    )
    condition = float(ident.singular_values[0] / ident.singular_values[rank - 1])
    return _log_det(J), rank, condition, accuracy


def _free_configs(
    chain: Chain, count: int, rng: np.random.Generator, margin: float, free: Free | None
) -> tuple[np.ndarray, int]:
    """``count`` configurations (count, n) drawn uniformly inside the limits that ``free``
    accepts (all, without it), and how many were drawn. Raises IdentificationError when
    fewer than one in MAX_DRAWS is free (judged after 1000 draws at least)."""
    if free is None:
        return random_configs(chain, count, rng, margin), count
    kept: list[np.ndarray] = []
    have = drawn = 0
    while have < count:
        if drawn >= MAX_DRAWS * count or (drawn >= 1000 and have * MAX_DRAWS < drawn):
            raise IdentificationError(
                f"only {have} of {drawn} random configurations within the joint limits are "
                "free of collisions: check the floor, keep-out boxes and clearance (plan "
                "--check shows what collides)"
            )
        rate = max(have / drawn, 0.02) if drawn else 1.0
        batch = random_configs(chain, int(math.ceil(1.1 * (count - have) / rate)), rng, margin)
        drawn += len(batch)
        batch = batch[free(batch)]
        kept.append(batch)
        have += len(batch)
    return np.concatenate(kept)[:count], drawn


def _free_protocol(
    chain: Chain, per_joint: int, rng: np.random.Generator, margin: float, free: Free
) -> tuple[np.ndarray, str]:
    """The paper's protocol (:func:`urdfcal.simulate.truth.protocol_configs`) with only free
    poses: a free home configuration; a colliding pose has its later joints drawn again
    (up to RESAMPLE times) and is skipped if it still collides. Returns the poses and a
    sentence saying what was changed. Raises IdentificationError when a joint keeps fewer
    than 2 poses."""
    lo, hi = joint_ranges(chain, margin)
    home = _free_configs(chain, 1, rng, margin, free)[0][0]
    rows, resampled, skipped = [], 0, {}
    for i, joint in enumerate(chain.joints):
        block = rng.uniform(lo, hi, size=(per_joint, chain.n))
        block[:, :i] = home[:i]
        block[:, i] = rng.permutation(np.linspace(lo[i], hi[i], per_joint))
        ok = free(block)
        first = ok.copy()
        for _ in range(RESAMPLE if i < chain.n - 1 else 0):
            bad = np.flatnonzero(~ok)
            if not bad.size:
                break
            block[bad, i + 1 :] = rng.uniform(lo[i + 1 :], hi[i + 1 :], (bad.size, chain.n - i - 1))
            ok[bad] = free(block[bad])
        resampled += int(np.sum(ok & ~first))
        if not ok.all():
            skipped[joint.name] = int(np.sum(~ok))
        if ok.sum() < 2:
            raise IdentificationError(
                f"only {int(ok.sum())} of the {per_joint} protocol poses of joint "
                f"'{joint.name}' are free of collisions (earlier joints at the home "
                "configuration): try another --seed, or check the floor, keep-out boxes and "
                "clearance"
            )
        rows.append(block[ok])
    note = f"collision-free: {resampled} pose(s) had their later joints drawn again"
    if skipped:
        listed = ", ".join(f"{name} {count}" for name, count in skipped.items())
        note += f"; colliding values skipped ({listed})"
    return np.concatenate(rows), note


def _motion_warnings(chain: Chain, margin: float) -> list[str]:
    """Joints whose range (less the margin) is small for the closed form."""
    out = []
    lo, hi = joint_ranges(chain, margin)
    for joint, motion in zip(chain.joints, hi - lo, strict=True):
        if joint.prismatic:
            shown, weak = f"{motion * 1000:.3g} mm", motion < WEAK_MOTION_M
        else:
            shown, weak = f"{math.degrees(motion):.3g}°", motion < WEAK_MOTION_RAD
        if weak:
            out.append(
                f"joint '{joint.name}' moves only {shown} within its limits and the margin: "
                "the closed form determines its axis poorly"
            )
    return out


def plan_per_joint(
    chain: Chain,
    per_joint: int,
    rng: np.random.Generator,
    *,
    margin: float = 0.05,
    pose: bool = True,
    sigma_mm: float = 0.1,
    sigma_deg: float = 0.05,
    free: Free | None = None,
) -> Plan:
    """The paper's protocol, ``per_joint`` poses per joint (see the module docstring), with
    the accuracy that a least-squares fit from it would reach; only poses that ``free``
    accepts, when given (colliding poses redrawn or skipped). Raises IdentificationError
    below 2 poses per joint (the closed form pairs poses) or when the poses do not
    determine what configurations within the limits can."""
    _check(margin, sigma_mm, sigma_deg)
    if per_joint < 2:
        raise IdentificationError(
            f"{per_joint} pose per joint gives the closed form no pair of poses to compare: "
            "plan at least 2 per joint (7 in the paper)"
        )
    model = CpcModel.from_chain(chain)
    if free is None:
        q, note = protocol_configs(chain, per_joint, rng, margin), ""
    else:
        q, note = _free_protocol(chain, per_joint, rng, margin, free)
    J, names = design_jacobian(model, q, pose=pose, sigma_mm=sigma_mm, sigma_deg=sigma_deg)
    basis, warning = None, None
    if analyse_jacobian(J).rank < len(names):  # the protocol's fault, or the robot's?
        many = random_configs(chain, 2000, np.random.default_rng(0), margin)
        basis, warning = _identifiable(
            model, _jacobian(model, many, pose, sigma_mm, sigma_deg), names, pose
        )
    log_det, rank, condition, accuracy = _summary(
        model,
        q,
        pose,
        sigma_mm,
        sigma_deg,
        rng,
        margin,
        chain,
        basis,
        "plan more poses per joint",
        free,
    )
    warnings = [warning] if warning else []
    if pose:
        warnings += _motion_warnings(chain, margin)
    else:
        warnings.append(
            "position data: fit uses least squares (the closed form needs full poses), for "
            "which the per-joint blocks are not needed; --random N plans for it directly"
        )
    return Plan(
        q=q,
        protocol="per-joint",
        pose=pose,
        parameter_names=names,
        log_det=log_det,
        random_log_det=None,
        rank=rank,
        condition=condition,
        accuracy=accuracy,
        blocks=per_joint,
        collisions=note,
        warnings=tuple(warnings),
    )


def plan_d_optimal(
    chain: Chain,
    count: int,
    rng: np.random.Generator,
    *,
    candidates: int | None = None,
    margin: float = 0.05,
    pose: bool = True,
    sigma_mm: float = 0.1,
    sigma_deg: float = 0.05,
    passes: int = EXCHANGE_PASSES,
    progress: _Progress | None = None,
    free: Free | None = None,
) -> Plan:
    """``count`` poses chosen D-optimally (:func:`select_d_optimal`) from ``candidates``
    (default max(2000, 20·count)) uniformly random configurations (only ones that
    ``free`` accepts, when given), with the accuracy a least-squares fit from them would
    reach. Parameter combinations that no candidate
    determines are left out, with a warning. Raises IdentificationError when ``count``
    poses cannot determine the others (saying how many can)."""
    _check(margin, sigma_mm, sigma_deg)
    candidates = max(2000, 20 * count) if candidates is None else candidates
    if count > candidates:
        raise IdentificationError(
            f"{count} poses cannot be chosen from {candidates} candidates: give at least "
            f"{count} candidates"
        )
    model = CpcModel.from_chain(chain)
    pool, drawn = _free_configs(chain, candidates, rng, margin, free)
    note = (
        f"collision-free: the {candidates} candidates are the free ones of {drawn} random "
        f"configurations ({100.0 * candidates / drawn:.0f} %)"
        if free is not None
        else ""
    )
    J, names = design_jacobian(model, pool, pose=pose, sigma_mm=sigma_mm, sigma_deg=sigma_deg)
    basis, warning = _identifiable(model, J, names, pose)
    if basis is not None:
        J = J @ basis
    blocks = J.reshape(candidates, -1, J.shape[1])
    selection = select_d_optimal(blocks, count, passes=passes, progress=progress)
    q = pool[selection.indices]
    log_det, rank, condition, accuracy = _summary(
        model, q, pose, sigma_mm, sigma_deg, rng, margin, chain, basis, "plan more poses", free
    )
    r = blocks.shape[1]
    warnings = [warning] if warning else []
    warnings += _few_residuals(count, r, rank, "poses", " and --sigma-deg" if pose else "")
    return Plan(
        q=q,
        protocol="d-optimal",
        pose=pose,
        parameter_names=names,
        log_det=log_det,
        random_log_det=_log_det(J[: count * r]),
        rank=rank,
        condition=condition,
        accuracy=accuracy,
        candidates=candidates,
        exchanges=selection.exchanges,
        passes=selection.passes,
        collisions=note,
        warnings=tuple(warnings),
    )


def _few_residuals(count: int, per_row: int, rank: int, unit: str, more: str) -> list[str]:
    """The warning (a list of 0 or 1) when ``count`` rows of ``per_row`` residuals leave
    fewer than twice the ``rank`` parameters for the noise estimate; ``more``: flags
    beside fit's --sigma-mm that fix the noise instead."""
    spare = count * per_row - rank
    if spare >= 2 * rank:
        return []
    return [
        f"{count} {unit} give only {spare} residuals beyond the {rank} parameters: fit "
        f"estimates the noise from these; plan more {unit}, or give fit --sigma-mm{more}"
    ]


def plan_contact(
    chain: Chain,
    kind: str,
    count: int,
    rng: np.random.Generator,
    *,
    probe: np.ndarray,
    plates: tuple[Plate, ...] | list[Plate] = (),
    points: np.ndarray | None = None,
    point_ids: tuple[str, ...] | list[str] = (),
    candidates: int | None = None,
    margin: float = 0.05,
    sigma_mm: float = 0.1,
    passes: int = EXCHANGE_PASSES,
    progress: _Progress | None = None,
) -> Plan:
    """``count`` plane (``kind`` "plane": ``plates``) or fixed-point (``"point"``:
    ``points`` (K, 3), m, named ``point_ids``) contact rows chosen D-optimally
    (:func:`select_d_optimal`) from ``candidates`` configurations (default max(2000,
    20·count) for plates, max(500, 10·count) for points, spread evenly over them) that
    put the nominal ``probe`` (3,) (tip link frame, m) on the nominal plates or at the
    points (:mod:`urdfcal.design.contact_poses`); base link frame. The information is that of
    the contact fit (links, the probe, 3 parameters per plate or point; σ ``sigma_mm`` per
    residual: the distance to the plane, each coordinate from the point); the overall
    scale, which contact data of an arm without prismatic joints cannot see, is left out
    with a note (planned in the gauge of fit's scale constraint). The accuracy is that of
    the probe over random configurations, in the base frame with the scale held. Raises
    IdentificationError naming a plate or point out of reach, or when ``count`` rows
    cannot determine the parameters."""
    _check(margin, sigma_mm, 1.0)
    if kind == "plane":
        ids = tuple(plate.id for plate in plates)
        geometry = {"planes": np.array([[*plate.normal, plate.offset] for plate in plates])}
    else:
        ids = tuple(point_ids)
        geometry = {"points": np.asarray(points, dtype=float).reshape(-1, 3)}
    default = max(2000, 20 * count) if kind == "plane" else max(500, 10 * count)
    candidates = default if candidates is None else candidates
    if count > candidates:
        raise IdentificationError(
            f"{count} rows cannot be chosen from {candidates} candidates: give at least "
            f"{count} candidates"
        )
    spread = spread_counts(candidates, len(ids))
    if kind == "plane":
        pool = plane_contacts(chain, probe, list(plates), spread, rng, margin=margin)
    else:
        pool = point_contacts(
            chain, probe, geometry["points"], spread, rng, margin=margin, ids=list(ids)
        )
    model = CpcModel.from_chain(chain)

    def jacobian(q: np.ndarray, contact: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
        return design_jacobian(
            model,
            q,
            pose=False,
            sigma_mm=sigma_mm,
            contact_kind=kind,
            contact=contact,
            probe=probe,
            **geometry,
        )

    J, names = jacobian(pool.q, pool.contact)
    scale = design_scale_constraint(model, contact_kind=kind, probe=probe, **geometry)
    basis, warning = _identifiable(model, J, names, pose=False, tip_point=False)
    notes = []
    if scale is not None and basis is not None and basis.shape[1] == len(names) - 1:
        basis, warning = scipy.linalg.null_space(scale[None]), None  # fit's scale gauge
        notes.append(
            f"{kind} contact cannot see the arm's overall scale (no prismatic joint): planned "
            f"for the other {len(names) - 1} parameter combinations; fit keeps the scale at "
            "nominal unless --known-length gives a measured distance"
        )
    Jb = J if basis is None else J @ basis
    r = ROWS_PER_CONTACT[kind]
    blocks = Jb.reshape(len(pool.q), r, -1)
    selection = select_d_optimal(blocks, count, passes=passes, progress=progress)
    q, contact = pool.q[selection.indices], pool.contact[selection.indices]
    Js = jacobian(q, contact)[0]
    ident = analyse_jacobian(Js)
    rank = Jb.shape[1]
    Jsb = Js if basis is None else Js @ basis
    whitened = analyse_jacobian(Jsb).whitened
    q_test = random_configs(chain, ACCURACY_POSES, rng, margin)
    Jp, point_names = design_jacobian(
        model,
        q_test,
        pose=False,
        sigma_mm=sigma_mm,
        contact_kind="point",
        contact=np.zeros(len(q_test), dtype=int),
        points=np.zeros((1, 3)),
        probe=probe,
    )
    robot = len(names) - 3 * len(ids)  # the links and the probe, the same in both layouts
    assert point_names[:robot] == names[:robot]
    G = Jp[:, :robot] if basis is None else Jp[:, :robot] @ basis[:robot]
    G = G.reshape(len(q_test), 3, -1) * (sigma_mm / 1000.0)
    accuracy = _accuracy(G, whitened @ whitened.T, sigma_mm, None)
    warnings = [warning] if warning else []
    warnings += _few_residuals(count, r, rank, "rows", "")
    random_rows = rng.choice(len(pool.q), count, replace=False)
    return Plan(
        q=q,
        protocol="d-optimal",
        pose=False,
        parameter_names=names,
        log_det=_log_det(Jsb),
        random_log_det=_log_det(blocks[random_rows].reshape(count * r, -1)),
        rank=rank,
        condition=float(ident.singular_values[0] / ident.singular_values[rank - 1]),
        accuracy=accuracy,
        candidates=candidates,
        exchanges=selection.exchanges,
        passes=selection.passes,
        warnings=tuple(warnings),
        kind=kind,
        contact=contact,
        contact_ids=ids,
        notes=tuple(notes),
    )


def format_configurations(
    q: np.ndarray,
    chain: Chain,
    *,
    comments: list[str] | tuple[str, ...] = (),
    angle_unit: str = "rad",
    length_unit: str = "m",
    labels: tuple[str, list[str]] | None = None,
) -> str:
    """CSV text of configurations q (N, n), rad or m: ``#`` comment lines, a header of the
    chain's joint names and one row per configuration, revolute (and continuous) joints in
    ``angle_unit`` (rad or deg), prismatic ones in ``length_unit`` (m or mm), floats at
    ``repr`` precision; as :func:`urdfcal.data.measurements.read_configurations` reads it.
    ``labels``: (column name, N strings), a last column (the plate or point of contact
    rows)."""
    if angle_unit not in ("rad", "deg") or length_unit not in ("m", "mm"):
        raise ValueError(f"units {angle_unit!r}, {length_unit!r}: expected rad|deg and m|mm")
    q = np.atleast_2d(np.asarray(q, dtype=float))
    values = q.copy()
    for k, joint in enumerate(chain.joints):
        if joint.prismatic and length_unit == "mm":
            values[:, k] = _converted(q[:, k], "mm")
        elif not joint.prismatic and angle_unit == "deg":
            values[:, k] = _converted(q[:, k], "deg")
    out = io.StringIO()
    for comment in comments:
        out.writelines(f"# {line}\n" for line in comment.splitlines() or [""])
    writer = csv.writer(out, lineterminator="\n")
    if labels is None:
        writer.writerow(chain.names)
        writer.writerows(values.tolist())
    else:
        writer.writerow([*chain.names, labels[0]])
        writer.writerows(
            [*row, label] for row, label in zip(values.tolist(), labels[1], strict=True)
        )
    return out.getvalue()


def _converted(values: np.ndarray, unit: str) -> np.ndarray:
    """rad or m values (N,) in ``unit`` ("deg" or "mm"), choosing among neighbouring floats
    one that reads back exactly (``np.radians``, ``/ 1000``) when there is one."""
    to, back = (
        (np.degrees, np.radians) if unit == "deg" else (lambda v: v * 1000.0, lambda v: v / 1000.0)
    )
    best = to(values)
    exact = back(best) == values
    for step in (np.inf, -np.inf):
        candidate = np.nextafter(best, step)
        hit = ~exact & (back(candidate) == values)
        best = np.where(hit, candidate, best)
        exact |= hit
    return best
