"""Joint configurations that put a probe on a plate or at a fixed point.

A probe is a point on the tip link (``probe`` (3,), m, tip link frame: a touch-probe ball
centre, a sharp tip). Plates and points are in the chain's base (root) link frame, m.

- Plane contact: a plate is a disc on the plane n·p = d (unit normal n, offset d = n·centre)
  of diameter ``size``. Rows are random configurations within the limits whose probe lies
  near the plate; each is brought onto the plane by solving for one joint, the one whose
  motion moves the probe most along the normal (bracketed root finding,
  :func:`scipy.optimize.elementwise.find_root`, all rows at once). Rows whose contact lies
  off the disc or whose root leaves the joint limits are dropped.
- Fixed points: random configurations whose probe lies near the point are the starts (so
  the wrist takes many orientations) of a bounded least-squares solve of all joints
  (:func:`scipy.optimize.least_squares`, every start at once with a block-diagonal
  Jacobian); starts that do not reach the point within the limits are dropped.

Both can aim at a given deviation instead of the exact contact (the instrument's error:
the touch probe triggering off the plane along its normal, the probe centre off the
point), and draw more random configurations until every plate or point has its rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.optimize import least_squares
from scipy.optimize.elementwise import find_root

from urdfcal.errors import IdentificationError
from urdfcal.model.spatial import axis_motions
from urdfcal.robot.chain import Chain
from urdfcal.simulate.truth import joint_ranges, random_configs

__all__ = [
    "DEFAULT_PROBE",
    "Contacts",
    "Plate",
    "normals_spread",
    "plane_contacts",
    "point_contacts",
    "probe_jacobian",
    "probe_positions",
    "random_plates",
    "random_points",
    "spread_counts",
    "workspace_spread",
]

#: The simulated probe on the tip link (m): off every axis, so that the last joint moves it.
DEFAULT_PROBE = np.array([0.012, -0.018, 0.045])
#: A contact is exact when the probe is this close to the plane or the point (m).
EXACT_M = 1e-12
#: Random configurations drawn per batch, and batches at most per plate or point.
BATCH = 4096
MAX_BATCHES = 50
#: After this many batches, a plate or point that no configuration has touched is out of reach.
HOPELESS = 5
#: The one joint solved onto a plate moves at most this far from the random configuration:
#: a fraction of its range (radians at most PLANE_STEP_RAD).
PLANE_STEP = 0.25
PLANE_STEP_RAD = 0.5
#: Starts solved onto fixed points per least-squares problem (one trust region for all of
#: them: a few badly conditioned starts slow a large problem down).
SOLVE_CHUNK = 256
#: Starts that come this close to their point (m) in the coarse solve are solved exactly.
SOLVE_NEAR_M = 1e-5


@dataclass(frozen=True)
class Plate:
    """A flat plate in the base link frame: ``centre`` (3,) m, unit ``normal`` (3,), a disc
    of diameter ``size`` (m) about the centre; ``id`` names it in the CSV."""

    id: str
    centre: np.ndarray
    normal: np.ndarray
    size: float

    @property
    def offset(self) -> float:
        """d of the plane n·p = d, m."""
        return float(self.normal @ self.centre)


@dataclass(frozen=True)
class Contacts:
    """Configurations ``q`` (N, n), rad or m, and the plate or point index ``contact`` (N,)
    that row k touches; ``deviation``: the probe's aimed offset from the exact contact,
    m: (N,) along the plate normal, or (N, 3) from the point."""

    q: np.ndarray
    contact: np.ndarray
    deviation: np.ndarray


def probe_positions(chain: Chain, q: np.ndarray, probe: np.ndarray) -> np.ndarray:
    """base_p_probe (N, 3), m, at configurations q (N, n)."""
    T = chain.fk(q)
    return T[:, :3, :3] @ probe + T[:, :3, 3]


def probe_jacobian(chain: Chain, q: np.ndarray, probe: np.ndarray) -> np.ndarray:
    """∂ base_p_probe / ∂q (N, 3, n) at configurations q (N, n): a revolute joint moves the
    probe by axis × (probe − joint origin), a prismatic one along its axis (base frame)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    p = probe_positions(chain, q, probe)
    J = np.empty((len(q), 3, chain.n))
    T = np.broadcast_to(np.eye(4), (len(q), 4, 4))
    for i, joint in enumerate(chain.joints):
        T = T @ joint.origin  # base_T_joint frame before its motion
        axis = T[:, :3, :3] @ joint.axis
        J[:, :, i] = axis if joint.prismatic else np.cross(axis, p - T[:, :3, 3])
        T = T @ axis_motions(joint.axis, joint.prismatic, q[:, i])
    return J


def workspace_spread(chain: Chain, probe: np.ndarray, rng: np.random.Generator) -> float:
    """RMS distance (m) of the probe from its mean over random configurations: the size of
    the workspace, for default plate sizes and search radii."""
    p = probe_positions(chain, random_configs(chain, 2000, rng), probe)
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


def normals_spread(normals: np.ndarray) -> float:
    """How independent unit normals (K, 3) are: the smallest singular value of the
    normals matrix over that of K normals spread evenly (√(K/3)); 0 when they do not span
    space (fewer than 3, or all parallel to one plane)."""
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    if len(normals) < 3:
        return 0.0
    return float(np.linalg.svd(normals, compute_uv=False)[2] / math.sqrt(len(normals) / 3))


def _reachable_positions(
    chain: Chain,
    probe: np.ndarray,
    count: int,
    rng: np.random.Generator,
    radius: float,
    margin: float,
) -> np.ndarray:
    """``count`` probe positions (count, 3), m, where the workspace is dense (so that many
    configurations reach them): of the probe positions at random configurations, those
    with at least the median number of others within ``radius``, picked in random order
    at least ``radius`` apart (closer ones when too few are)."""
    p = probe_positions(chain, random_configs(chain, 2000, rng, margin), probe)
    candidates = p[:400]
    density = np.sum(np.linalg.norm(candidates[:, None] - p[None], axis=2) < radius, axis=1)
    order = rng.permutation(np.flatnonzero(density >= np.median(density)))
    picked: list[int] = []
    for k in order:
        if all(np.linalg.norm(candidates[k] - candidates[j]) >= radius for j in picked):
            picked.append(int(k))
        if len(picked) == count:
            break
    picked += [int(k) for k in order if k not in picked][: count - len(picked)]
    return candidates[picked]


def random_plates(
    chain: Chain,
    probe: np.ndarray,
    count: int,
    rng: np.random.Generator,
    *,
    size: float | None = None,
    margin: float = 0.05,
    min_spread: float = 0.5,
) -> list[Plate]:
    """``count`` plates in reach: centres where the workspace is dense, at least a plate
    size apart where possible; normals random, redrawn until their
    :func:`normals_spread` reaches ``min_spread`` (3 plates or more); ``size`` (m)
    defaults to 0.4 of the :func:`workspace_spread`. Ids ``A``, ``B``, …"""
    size = 0.4 * workspace_spread(chain, probe, rng) if size is None else size
    centres = _reachable_positions(chain, probe, count, rng, size, margin)
    while True:
        normals = rng.normal(size=(count, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        if count < 3 or normals_spread(normals) >= min_spread:
            break
    return [Plate(_letters(k), centres[k], normals[k], float(size)) for k in range(count)]


def random_points(
    chain: Chain, probe: np.ndarray, count: int, rng: np.random.Generator, *, margin: float = 0.05
) -> np.ndarray:
    """``count`` fixed points in reach (K, 3), m: where the workspace is dense (so that
    many wrist orientations reach them), 0.4 of the :func:`workspace_spread` apart where
    possible."""
    radius = 0.4 * workspace_spread(chain, probe, rng)
    return _reachable_positions(chain, probe, count, rng, radius, margin)


def _letters(k: int) -> str:
    """A, B, …, Z, AA, AB, …"""
    out = ""
    k += 1
    while k:
        k, r = divmod(k - 1, 26)
        out = chr(ord("A") + r) + out
    return out


def plane_contacts(
    chain: Chain,
    probe: np.ndarray,
    plates: list[Plate],
    counts: np.ndarray,
    rng: np.random.Generator,
    *,
    margin: float = 0.05,
    sigma_m: float = 0.0,
) -> Contacts:
    """``counts[k]`` configurations touching plate k (see the module docstring), the probe
    aimed at N(0, ``sigma_m``) from the plane along its normal (0: exactly on it), the
    rows grouped by plate. Raises IdentificationError naming a plate that MAX_BATCHES
    batches of random configurations do not reach often enough."""
    counts = np.asarray(counts, dtype=int)
    lo, hi = joint_ranges(chain, margin)
    step = np.where(
        [j.prismatic for j in chain.joints],
        PLANE_STEP * (hi - lo),
        np.minimum(PLANE_STEP * (hi - lo), PLANE_STEP_RAD),
    )
    normals = np.array([plate.normal for plate in plates])
    offsets = np.array([plate.offset for plate in plates])

    def near(p: np.ndarray, k: int) -> np.ndarray:
        plate = plates[k]
        h = p @ plate.normal - plate.offset
        radial = np.linalg.norm(p - plate.centre - h[:, None] * plate.normal, axis=1)
        return np.flatnonzero((np.abs(h) < 0.5 * plate.size) & (radial < 0.5 * plate.size))

    def solve(q: np.ndarray, which: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        eps = rng.normal(0.0, sigma_m, len(q))
        q, ok = _solve_plane(chain, probe, q, normals[which], offsets[which] + eps, lo, hi, step)
        p = probe_positions(chain, q, probe)
        h = np.einsum("ka,ka->k", normals[which], p) - offsets[which]
        centres = np.array([plates[k].centre for k in which])
        radial = np.linalg.norm(p - centres - h[:, None] * normals[which], axis=1)
        sizes = np.array([plates[k].size for k in which])
        ok &= np.abs(h - eps) <= EXACT_M
        ok &= radial <= 0.5 * sizes
        return q, eps, ok

    ids = [plate.id for plate in plates]
    return _gather(chain, probe, counts, ids, "plate", rng, margin, near, 3, solve)


def _solve_plane(
    chain: Chain,
    probe: np.ndarray,
    q: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    step: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Configurations q (M, n) with one joint each moved (within ``step`` of its value and
    the limits [lo, hi]) until normals[k]·probe = offsets[k] (M, 3), (M,); the joint is the
    one that moves the probe most along the normal. Returns the new configurations and
    (M,) whether a root was found (the others are returned unchanged)."""
    g = np.einsum("ka,kaj->kj", normals, probe_jacobian(chain, q, probe))
    joint = np.argmax(np.abs(g), axis=1)
    start = q[np.arange(len(q)), joint]

    def height(x: np.ndarray, index: np.ndarray) -> np.ndarray:
        index = index.astype(int)
        moved = q[index].copy()
        moved[np.arange(len(index)), joint[index]] = x
        p = probe_positions(chain, moved, probe)
        return np.einsum("ka,ka->k", normals[index], p) - offsets[index]

    bracket = (
        np.maximum(lo[joint], start - step[joint]),
        np.minimum(hi[joint], start + step[joint]),
    )
    root = find_root(height, bracket, args=(np.arange(len(q), dtype=float),))
    ok = root.success & np.isfinite(root.x)
    q = q.copy()
    q[np.arange(len(q)), joint] = np.where(ok, root.x, start)
    return q, ok


def point_contacts(
    chain: Chain,
    probe: np.ndarray,
    points: np.ndarray,
    counts: np.ndarray,
    rng: np.random.Generator,
    *,
    margin: float = 0.05,
    sigma_m: float = 0.0,
    ids: list[str] | None = None,
) -> Contacts:
    """``counts[k]`` configurations with the probe at point k (K, 3) (see the module
    docstring), aimed at N(0, ``sigma_m``) per coordinate from it (0: exactly at it), the
    rows grouped by point. Raises IdentificationError naming a point that the arm does
    not reach often enough from MAX_BATCHES batches of starts."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    counts = np.asarray(counts, dtype=int)
    ids = ids or [str(k + 1) for k in range(len(points))]
    lo, hi = joint_ranges(chain, margin)
    radius = 0.3 * workspace_spread(chain, probe, np.random.default_rng(0))

    def near(p: np.ndarray, k: int) -> np.ndarray:
        return np.flatnonzero(np.linalg.norm(p - points[k], axis=1) < radius)

    def solve(q: np.ndarray, which: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        eps = rng.normal(0.0, sigma_m, (len(q), 3))
        q = np.concatenate(
            [
                _solve_points(chain, probe, q[s], points[which[s]] + eps[s], lo, hi)
                for s in _chunks(len(q), SOLVE_CHUNK)
            ]
        )
        error = np.linalg.norm(probe_positions(chain, q, probe) - points[which] - eps, axis=1)
        return q, eps, error <= EXACT_M

    return _gather(chain, probe, counts, ids, "point", rng, margin, near, 2, solve)


def _solve_points(
    chain: Chain, probe: np.ndarray, q0: np.ndarray, targets: np.ndarray, lo, hi
) -> np.ndarray:
    """Configurations (M, n) from the starts q0 (M, n) that put the probe at targets
    (M, 3) within [lo, hi], where they reach them (the others are returned unsolved): a
    bounded least-squares problem over all starts, whose Jacobian is block diagonal (3
    residuals × n joints per start), solved coarsely, then once more to round-off for the
    starts that came within SOLVE_NEAR_M (a start that cannot reach its target would hold
    the others' trust region back)."""
    q = np.clip(q0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    q = _least_squares_points(chain, probe, q, targets, lo, hi, tight=False)
    near = np.linalg.norm(probe_positions(chain, q, probe) - targets, axis=1) < SOLVE_NEAR_M
    if near.any():
        q[near] = _least_squares_points(chain, probe, q[near], targets[near], lo, hi, tight=True)
    return q


def _least_squares_points(chain, probe, q0, targets, lo, hi, *, tight: bool) -> np.ndarray:
    """One least_squares run of :func:`_solve_points`: ``tight`` to round-off, else coarse."""
    m, n = q0.shape
    indptr = np.arange(0, 3 * m * n + 1, n)
    indices = np.tile(np.arange(m * n).reshape(m, 1, n), (1, 3, 1)).reshape(-1)

    def residuals(x: np.ndarray) -> np.ndarray:
        return (probe_positions(chain, x.reshape(m, n), probe) - targets).reshape(-1)

    def jacobian(x: np.ndarray) -> sparse.csr_matrix:
        data = probe_jacobian(chain, x.reshape(m, n), probe).reshape(-1)
        return sparse.csr_matrix((data, indices, indptr), shape=(3 * m, m * n))

    tolerance = 1e-15 if tight else 1e-8
    result = least_squares(
        residuals,
        np.clip(q0, lo, hi).reshape(-1),
        jac=jacobian,
        bounds=(np.tile(lo, m), np.tile(hi, m)),
        method="trf",
        tr_solver="lsmr",
        ftol=tolerance,
        xtol=tolerance,
        gtol=tolerance,
        max_nfev=50 if tight else 30,
    )
    return result.x.reshape(m, n)


def spread_counts(total: int, count: int) -> np.ndarray:
    """``total`` rows over ``count`` plates or points, (count,), as evenly as possible."""
    counts = np.full(count, total // count)
    counts[: total % count] += 1
    return counts


def _chunks(count: int, size: int) -> list[slice]:
    return [slice(start, min(start + size, count)) for start in range(0, count, size)]


def _gather(
    chain: Chain,
    probe: np.ndarray,
    counts: np.ndarray,
    ids: list[str],
    what: str,
    rng: np.random.Generator,
    margin: float,
    near: Callable[[np.ndarray, int], np.ndarray],
    spare: int,
    solve: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> Contacts:
    """``counts[k]`` contacts with contact k, in batches of BATCH random configurations:
    ``near(p, k)`` picks the rows whose probe positions p (BATCH, 3) lie close to contact
    k (up to ``spare`` times the rows it still needs), ``solve(q, which)`` moves them onto
    their contacts and returns (q, the aimed deviation, whether each row got there); rows
    outside the limits are dropped. Raises IdentificationError (``what`` '<id>' out of
    reach) when MAX_BATCHES batches do not give enough."""
    lo, hi = joint_ranges(chain, margin)
    found: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in ids]
    have = np.zeros(len(ids), dtype=int)
    drawn = 0
    for batch in range(MAX_BATCHES):
        need = np.flatnonzero(have < counts)
        if not need.size or (batch >= HOPELESS and np.any(have[need] == 0)):
            break
        q = random_configs(chain, BATCH, rng, margin)
        drawn += BATCH
        p = probe_positions(chain, q, probe)
        rows, which = [], []
        for k in need:
            rows.append(near(p, k)[: spare * (counts[k] - have[k])])
            which.append(np.full(len(rows[-1]), k))
        rows, which = np.concatenate(rows), np.concatenate(which)
        if not rows.size:
            continue
        q, eps, ok = solve(q[rows], which)
        ok &= np.all((q >= lo) & (q <= hi), axis=1)
        for k in need:
            take = np.flatnonzero(ok & (which == k))[: counts[k] - have[k]]
            found[k].append((q[take], eps[take]))
            have[k] += len(take)
    _check_found(have, counts, ids, what, drawn)
    return _collect(found)


def _check_found(
    have: np.ndarray, counts: np.ndarray, ids: list[str], what: str, drawn: int
) -> None:
    short = np.flatnonzero(have < counts)
    if short.size:
        k = int(short[0])
        raise IdentificationError(
            f"{what} '{ids[k]}' is out of reach: {have[k]} of the {counts[k]} contacts wanted "
            f"found from {drawn} random configurations within the joint limits; "
            f"move it nearer the arm's workspace, or reduce the margin"
        )


def _collect(found: list[list[tuple[np.ndarray, np.ndarray]]]) -> Contacts:
    """Contacts from per-contact lists of (q, deviation) pieces, grouped by contact."""
    q = np.concatenate([piece[0] for pieces in found for piece in pieces])
    deviation = np.concatenate([piece[1] for pieces in found for piece in pieces])
    contact = np.concatenate(
        [np.full(sum(len(piece[0]) for piece in pieces), k) for k, pieces in enumerate(found)]
    )
    return Contacts(q, contact.astype(int), deviation)
