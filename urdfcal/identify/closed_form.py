"""The per-joint closed-form identification of Shih, Hung & Lin (1995).

Joints are solved from the tip inward. For joint i, every pair of rows (a, b) in which
joints 1 … i−1 read the same values gives, with ``K(q) = Q(i+1) V(i+1) ··· Qn Vn`` known,

    A = K(q_a) · T_a⁻¹ · T_b · K(q_b)⁻¹,    Vi · A = Qi(si Δq) · Vi      (eq. 10)

whose rotation and translation parts (eqs. 11-12) are solved in closed form: eqs. (16)-(18)
for a prismatic joint, eqs. (21)-(25) for a revolute one. The base B follows from the
"rotation of subspaces" SVD (eqs. 26-27). See METHOD.md §2. The redundant parameters (a
turn about, and a slide along, each joint axis) are set to zero: Vi = [R(b), (tx, ty, 0)].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.model.cpc import CpcModel, cpc_rotation, joint_motions
from urdfcal.model.spatial import invert_transforms, rotvecs_from_rotations, transforms_from

#: Smallest joint motion a pair must have to be used: 1° (revolute), 1 mm (prismatic).
MIN_MOTION_RAD = np.deg2rad(1.0)
MIN_MOTION_M = 1e-3
#: Pairs used per joint at most (a seeded random sample beyond that).
MAX_PAIRS = 20000


# --- the paper's equations, one function each -----------------------------------------


def revolute_axis(rotations_A: np.ndarray) -> np.ndarray:
    """Eq. (24): the joint axis u (3,) seen from frame i+1, as the unit eigenvector of
    Σ (R_A − I)ᵀ (R_A − I) with the smallest eigenvalue, signed so that u_z ≥ 0.
    ``rotations_A`` (M, 3, 3)."""
    D = rotations_A - np.eye(3)
    _, vectors = np.linalg.eigh(np.einsum("mji,mjk->ik", D, D))
    u = vectors[:, 0]
    return -u if u[2] < 0 else u


def revolute_rotation(u: np.ndarray) -> np.ndarray:
    """R_Vi (3, 3) = R(b) with b = (−u_x, −u_y, u_z): it takes the axis u to z."""
    return cpc_rotation(np.array([-u[0], -u[1], u[2]]))


def revolute_sign(rotation_V: np.ndarray, rotations_A: np.ndarray, dq: np.ndarray) -> float:
    """si from Rot_z(si Δq) = R_Vi R_A R_Viᵀ (eq. 21), compared through sines so that joint
    moves larger than π do not reverse it. ``dq`` (M,) rad."""
    rotated = np.einsum("ij,mjk,lk->mil", rotation_V, rotations_A, rotation_V)
    score = np.sum(np.sin(dq) * rotated[:, 1, 0])
    if abs(score) < 1e-9 * max(1.0, len(dq)):
        raise IdentificationError(
            "the sense of rotation cannot be told from moves of exactly 0 or 180 degrees"
        )
    return 1.0 if score > 0 else -1.0


def revolute_translation(
    rotation_V: np.ndarray, translations_A: np.ndarray, dq: np.ndarray, sign: float
) -> np.ndarray:
    """Eq. (25): the two components (tx, ty) of t_Vi perpendicular to the joint axis, by least
    squares over all pairs of ``(Rot_z(si Δq) − I)[:2, :2] · t = (R_Vi t_A)[:2]``."""
    c, s = np.cos(sign * dq), np.sin(sign * dq)
    lhs = np.stack(
        [np.stack([c - 1.0, -s], axis=-1), np.stack([s, c - 1.0], axis=-1)], axis=1
    ).reshape(-1, 2)
    rhs = (translations_A @ rotation_V.T)[:, :2].reshape(-1)
    return np.linalg.lstsq(lhs, rhs, rcond=None)[0]


def prismatic_axis(translations_A: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, float]:
    """Eqs. (16)-(18): with t_A = si Δq u, the unit u (3,) ∝ Σ Δq t_A is the exact
    constrained least-squares solution; si makes u_z ≥ 0. ``dq`` (M,) m."""
    w = dq @ translations_A
    u = w / np.linalg.norm(w)
    return (-u, -1.0) if u[2] < 0 else (u, 1.0)


def base_by_svd(world_T_tip: np.ndarray, joint1_T_tip: np.ndarray) -> np.ndarray:
    """Eqs. (26)-(27): B (4, 4) minimising Σ ‖T_j − B K0_j‖ over rows; rotation from the SVD
    of Σ R_Tj R_K0jᵀ with the determinant correction, translation as the mean residual."""
    C = np.tensordot(world_T_tip[:, :3, :3], joint1_T_tip[:, :3, :3], axes=([0, 2], [0, 2]))
    U, _, Vt = np.linalg.svd(C)
    rotation = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    t = np.mean(world_T_tip[:, :3, 3] - joint1_T_tip[:, :3, 3] @ rotation.T, axis=0)
    return transforms_from(rotation, t)


# --- the procedure --------------------------------------------------------------------


@dataclass(frozen=True)
class JointFit:
    """What the closed form used for one joint: pairs, their spread, consistency."""

    name: str
    pairs: int
    max_motion: float  # largest |Δq| used, rad or m
    rms_axis_residual: float  # revolute: RMS of ‖(R_A − I) u‖; prismatic: RMS rotation of R_A, rad


@dataclass(frozen=True)
class ClosedFormResult:
    model: CpcModel
    joints: tuple[JointFit, ...]


def find_pairs(q: np.ndarray, i: int, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Row pairs (a, b), a < b, whose joints 0 … i−1 agree within ``tol`` (rad or m).

    Rows are grouped by rounding the held joints to ``tol``. Every pair of a group is
    used while there are at most ``MAX_PAIRS`` in all; beyond that, a seeded random
    sample of that many, spread over the groups in proportion to their pair counts."""
    n_rows = q.shape[0]
    order = np.arange(n_rows)
    starts = np.zeros(1, dtype=np.int64)
    if i > 0:  # sorted by the rounded held joints (stable: by row within a group)
        held = np.round(q[:, :i] / tol).astype(np.int64)
        if not _repeats(held):  # no two rows alike: no group (without the slower lexsort)
            return np.empty(0, dtype=int), np.empty(0, dtype=int)
        order = np.lexsort(held.T[::-1])
        ordered = held[order]
        changes = np.flatnonzero(np.any(ordered[1:] != ordered[:-1], axis=1)) + 1
        starts = np.concatenate([starts, changes])
    stops = np.append(starts[1:], n_rows)
    several = stops - starts > 1
    groups = [order[a:b] for a, b in zip(starts[several], stops[several], strict=True)]
    counts = np.array([len(g) * (len(g) - 1) // 2 for g in groups], dtype=np.int64)
    if not groups:
        return np.empty(0, dtype=int), np.empty(0, dtype=int)
    rng = np.random.default_rng(0)
    a_list, b_list = [], []
    for group, count in zip(groups, counts):
        if counts.sum() <= MAX_PAIRS:
            ia, ib = np.triu_indices(len(group), k=1)
        else:
            k = max(1, int(round(MAX_PAIRS * count / counts.sum())))
            ia = rng.integers(len(group), size=k)
            ib = rng.integers(len(group) - 1, size=k)
            ib = ib + (ib >= ia)
            ia, ib = np.minimum(ia, ib), np.maximum(ia, ib)
        a_list.append(group[ia])
        b_list.append(group[ib])
    return np.concatenate(a_list), np.concatenate(b_list)


def _repeats(held: np.ndarray) -> bool:
    """Whether two rows of ``held`` (N, i) int64 may be equal: equal rows have equal 64-bit
    hashes, so no repeated hash means no repeated row."""
    h = np.zeros(len(held), dtype=np.uint64)
    for column in held.T:
        h = h * np.uint64(0x9E3779B97F4A7C15) + column.view(np.uint64)  # wraps modulo 2⁶⁴
    h.sort()
    return bool(np.any(h[1:] == h[:-1]))


def identify_closed_form(
    template: CpcModel, q: np.ndarray, world_T_tip: np.ndarray, *, group_tol: float = 1e-5
) -> ClosedFormResult:
    """Identify every Vi (tip inward) and B from full-pose rows.

    ``template`` supplies only the joint names, types and signs; no nominal value is
    used, except when the tip link is the last joint's child: that link's frame relative
    to the joint axis is then given by the URDF (``template.links[-1]``). ``q`` (N, n)
    rad or m; ``world_T_tip`` (N, 4, 4) measured poses, m. Raises IdentificationError
    naming the joint and what to measure when a joint has no usable pair.
    """
    n = template.n
    names = template.joint_names
    links = np.empty((n, 4, 4))
    signs = np.ones(n)
    tail = np.broadcast_to(np.eye(4), (q.shape[0], 4, 4))  # K(q) for the current joint
    fits: list[JointFit] = []
    for i in range(n - 1, -1, -1):
        if template.tip_on_last_joint and i == n - 1:
            # the tip link is this joint's child: its frame relative to the joint axis is
            # fixed by the URDF <axis>, up to the gauge that V(n-1) absorbs
            links[i], signs[i] = template.links[i], template.signs[i]
            fits.append(JointFit(names[i], 0, 0.0, 0.0))
        else:
            links[i], signs[i], fit = _identify_joint(template, i, q, tail, world_T_tip, group_tol)
            fits.append(fit)
        motion_i = joint_motions(q[:, i : i + 1], signs[i : i + 1], template.prismatic[i : i + 1])
        tail = motion_i[:, 0] @ links[i] @ tail
    model = CpcModel(
        joint_names=names,
        prismatic=template.prismatic.copy(),
        signs=signs,
        world_T_joint1=base_by_svd(world_T_tip, tail),
        links=links,
        tip_on_last_joint=template.tip_on_last_joint,
    )
    return ClosedFormResult(model=model, joints=tuple(reversed(fits)))


def _identify_joint(
    template: CpcModel, i: int, q, tail, world_T_tip, group_tol: float
) -> tuple[np.ndarray, float, JointFit]:
    """Vi (4, 4), si and what was used, from the pairs of rows that hold joints 0 … i−1;
    ``tail`` (N, 4, 4) is K(q) of the joints after i (only the paired rows' poses are
    inverted)."""
    names = template.joint_names
    prismatic = bool(template.prismatic[i])
    a, b = find_pairs(q, i, group_tol)
    dq = q[b, i] - q[a, i]
    motion = np.abs(dq) if prismatic else 2.0 * np.abs(np.sin(dq / 2.0))
    threshold = MIN_MOTION_M if prismatic else 2.0 * np.sin(MIN_MOTION_RAD / 2.0)
    usable = motion >= threshold
    if not usable.any():
        raise IdentificationError(_no_pair_message(names, i, prismatic, len(a), dq))
    a, b, dq = a[usable], b[usable], dq[usable]
    A = tail[a] @ invert_transforms(world_T_tip[a]) @ world_T_tip[b] @ invert_transforms(tail[b])
    RA, tA = A[:, :3, :3], A[:, :3, 3]
    t = np.zeros(3)
    if prismatic:
        u, s = prismatic_axis(tA, dq)
        rotation = revolute_rotation(u)
        residual = float(np.sqrt(np.mean(np.sum(rotvecs_from_rotations(RA) ** 2, axis=1))))
    else:
        u = revolute_axis(RA)
        rotation = revolute_rotation(u)
        try:
            s = revolute_sign(rotation, RA, dq)
        except IdentificationError as exc:
            raise IdentificationError(f"joint '{names[i]}': {exc}") from None
        t[:2] = revolute_translation(rotation, tA, dq, s)
        residual = float(np.sqrt(np.mean(np.sum(((RA - np.eye(3)) @ u) ** 2, axis=1))))
    fit = JointFit(names[i], len(a), float(np.max(np.abs(dq))), residual)
    return transforms_from(rotation, t), s, fit


def _no_pair_message(names, i: int, prismatic: bool, n_pairs: int, dq: np.ndarray) -> str:
    held = ", ".join(names[:i])
    unit, need = ("mm", "50 mm") if prismatic else ("degrees", "30 degrees")
    scale = 1000.0 if prismatic else np.degrees(1.0)
    if n_pairs == 0:
        return (
            f"no per-joint groups for joint '{names[i]}': no two rows hold {held} at the same "
            f"values; measure several poses with {held} fixed and '{names[i]}' moved by at least "
            f"{need} (see `urdfcal plan`), or use --method refine"
        )
    biggest = float(np.max(np.abs(dq))) * scale if len(dq) else 0.0
    where = f" with {held} held" if held else ""
    what = "never moves" if biggest < 1e-6 else f"moves at most {biggest:.3g} {unit}"
    return (
        f"joint '{names[i]}' {what}{where}; measure poses where it moves by at least {need}"
        f"{' while ' + held + ' stay fixed' if held else ''}"
    )
