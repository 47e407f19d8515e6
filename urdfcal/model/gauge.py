"""The gauge of a CPC model written as URDF origins: each joint's turn about and slide along
its own axis (any slide for a prismatic joint) leaves the kinematics unchanged, and is
spent to keep the joint origins closest to the nominal ones (least squares, then a
minimax refinement of the largest change). Frames: link frames (4, 4), m."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.optimize

from urdfcal.model.spatial import invert_transforms, rotvecs_from_rotations, transforms_from

if TYPE_CHECKING:
    from urdfcal.model.cpc import CpcModel

#: Length (m) that weighs frame orientation against position when aligning link frames of
#: a robot whose links all have zero length (see :func:`alignment_length`).
ALIGN_LENGTH = 0.1


def alignment_length(nominal: CpcModel) -> float:
    """The robot's scale (m): the root of the summed squared lengths of its nominal links
    (ALIGN_LENGTH if all are zero), about how far a turn near the base moves the rest of
    the chain. A link frame's turn by θ counts like a shift by this length times θ."""
    length = float(np.sqrt(np.sum(nominal.links[:, :3, 3] ** 2)))
    return length if length > 1e-6 else ALIGN_LENGTH


def frame_points(frames: np.ndarray, length: float) -> np.ndarray:
    """The origin and the points ``length`` (m) along ±x, ±y, ±z of frames (m, 4, 4), as
    (m, 7, 3): their RMS distance to another frame's weighs its offset and its turn
    alike, whichever way the frame's axes point."""
    R, t = frames[:, :3, :3], frames[:, :3, 3]
    tips = length * np.concatenate([np.eye(3), -np.eye(3)])  # (6, 3) in the frame
    return np.concatenate([t[:, None], t[:, None] + np.einsum("mij,kj->mki", R, tips)], 1)


def origin_changes(nominal: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How far origins (m, 4, 4) moved from nominal ones (m, 4, 4): (shift ‖Δt‖ (m,) m, turn
    (m,) rad, the rotation angle of R_nomᵀ R), the two measures :func:`align_gauges` bounds."""
    nominal, other = np.reshape(nominal, (-1, 4, 4)), np.reshape(other, (-1, 4, 4))
    shift = np.linalg.norm(other[:, :3, 3] - nominal[:, :3, 3], axis=1)
    turn = rotvecs_from_rotations(np.swapaxes(nominal[:, :3, :3], 1, 2) @ other[:, :3, :3])
    return shift, np.linalg.norm(turn, axis=1)


def closest_gauge(prismatic: bool, target: np.ndarray, length: float) -> np.ndarray:
    """The transform commuting with the joint motion (Rot_z(β)·Trans_z(d) for a revolute
    joint, Rot_z(β)·Trans(t) for a prismatic one) closest to ``target`` (4, 4): the least
    squared distance of their :func:`frame_points`, as in :func:`align_gauges`' start."""
    points = frame_points(np.eye(4)[None], length)[0]
    moved = frame_points(target[None], length)[0]
    return procrustes_about_z(points, moved, prismatic)


def _gauge_transforms(x: np.ndarray, prismatic: np.ndarray, free: list[int]) -> np.ndarray:
    """X1 … Xn (n, 4, 4) from the gauge parameters x: per free joint β (rad) and d (m) for
    a revolute joint, β and t (3,) for a prismatic one; identity elsewhere."""
    X = np.broadcast_to(np.eye(4), (len(prismatic), 4, 4)).copy()
    k = 0
    for i in free:
        c, s = np.cos(x[k]), np.sin(x[k])
        X[i, :2, :2] = [[c, -s], [s, c]]
        if prismatic[i]:
            X[i, :3, 3] = x[k + 1 : k + 4]
            k += 4
        else:
            X[i, 2, 3] = x[k + 1]
            k += 2
    return X


def _gauge_parameters(X: np.ndarray, prismatic: np.ndarray, free: list[int]) -> np.ndarray:
    """The inverse of :func:`_gauge_transforms`."""
    x = []
    for i in free:
        x.append(np.arctan2(X[i, 1, 0], X[i, 0, 0]))
        x.extend(X[i, :3, 3] if prismatic[i] else X[i, 2:3, 3])
    return np.array(x)


class _GaugedLinks:
    """The link frames a choice of gauges gives (see :func:`align_gauges`), and their
    derivatives. ``free`` lists the joints whose gauge is free, ``kept`` how many links count
    (the tool's is dropped when an estimated measured frame absorbs it), and ``base`` (4, 4),
    the calibrated base_T_joint1 of a known world_T_base, adds the frame ``base · X1``."""

    def __init__(
        self, links: np.ndarray, prismatic: np.ndarray, free: list[int], kept: int, base
    ) -> None:
        self.links, self.prismatic, self.free, self.kept, self.base = (
            links,
            prismatic,
            free,
            kept,
            base,
        )
        #: per gauge parameter: the joint it belongs to, and whether it is that joint's β;
        #: a slide's direction is row ``axis`` of the gauge's rotation (Rᵀ e_axis)
        sizes = [4 if prismatic[i] else 2 for i in free]
        self.owner = np.repeat(free, sizes).astype(int)
        position = np.concatenate([np.arange(m) for m in sizes]).astype(int)
        self.turn = position == 0
        self.axis = np.where(prismatic[self.owner], position - 1, 2)[~self.turn]

    def frames(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(X (n, 4, 4), the counted frames (K, 4, 4)): links ``Xi⁻¹ Vi X(i+1)`` (the tool's
        ``Xn⁻¹ Vn``) and ``base · X1`` when the base is known."""
        X = _gauge_transforms(x, self.prismatic, self.free)
        right = np.concatenate([X[1:], np.eye(4)[None]])
        T = (invert_transforms(X) @ self.links @ right)[: self.kept]
        return X, T if self.base is None else np.concatenate([T, (self.base @ X[0])[None]])

    def derivatives(self, x: np.ndarray) -> np.ndarray:
        """d(frames)/dx, (p, K, 4, 4).

        Xi⁻¹ dXi = G (β: a turn about z; t: a slide Rᵀ e): link i-1 moves by T·G, link i by
        -G·T, and the base term base·X1 by base·X1·G."""
        X = _gauge_transforms(x, self.prismatic, self.free)
        n, p = len(self.links), len(x)
        right = np.concatenate([X[1:], np.eye(4)[None]])
        T = invert_transforms(X) @ self.links @ right
        G = np.zeros((p, 4, 4))
        G[self.turn, 0, 1], G[self.turn, 1, 0] = -1.0, 1.0
        slide = ~self.turn
        G[slide, :3, 3] = X[self.owner[slide], self.axis, :3]
        rows = np.arange(p)
        dT = np.zeros((p, n + 1, 4, 4))
        dT[rows, self.owner] = -G @ T[self.owner]
        inner = self.owner > 0
        dT[rows[inner], self.owner[inner] - 1] = T[self.owner[inner] - 1] @ G[inner]
        if self.base is not None:
            dT[rows[~inner], n] = self.base @ X[0] @ G[~inner]
        return dT[:, list(range(self.kept)) + ([n] if self.base is not None else [])]


def align_gauges(
    model: CpcModel,
    nominal: CpcModel,
    *,
    hold_last: bool,
    base: np.ndarray | None = None,
    free_tool: bool = False,
) -> list[np.ndarray]:
    """Gauge transforms X1 … Xn (4, 4) that keep the written origins closest to nominal.

    Link i's transform becomes ``Xi⁻¹ Vi X(i+1)`` (the tool's ``Xn⁻¹ Vn``): each is a joint
    origin (a link frame seen from its parent) up to fixed rotations that change neither
    its shift ‖Δt‖ (m) nor its turn (the rotation angle of R_nomᵀ R, rad) from nominal.
    X1 is free (world_T_base absorbs it) unless ``base`` (4, 4), the calibrated
    base_T_joint1 of a known world_T_base, adds joint 1's origin ``base X1`` (nominal
    B_nom); ``hold_last`` keeps Xn = I (the last link is the model's own); ``free_tool``
    drops the tool (an estimated measured frame absorbs it).

    What is minimised, in this order (:func:`_minimax_gauges`): (1) the largest turn of
    any origin; (2) among those gauges, the largest shift; what neither fixes stays where
    a least-squares fit of all frames (the summed squared distance of their
    :func:`frame_points` at the robot's :func:`alignment_length`) put it. The true robot's
    origins are one choice of gauges (they reproduce the same kinematics), so on
    noise-free data no origin turns further from nominal than the truth's furthest-turned
    one (the least largest turn is at most the truth's). Shifts stay within the truth's
    largest when the truth turns as little as (1) allows, or shifts at least as much as
    (2)'s result. No rule can bound
    both for every truth: the result of (1)-(2) is an equally exact truth, for which only
    (1)'s least turns qualify, and then a truth that turns more but shifts less than (2)'s
    result (the iiwa of tests/test_frames_export.py) gets larger shifts than its own.
    The start puts every joint frame, seen from joint frame 1 (or from the base link),
    closest to its nominal pose (one closed-form fit per joint).
    """
    n = model.n
    V, V_nom = model.links, nominal.links
    length = alignment_length(nominal)
    free = list(range(n - 1) if hold_last else range(n))
    start = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    reach = np.eye(4) if base is None else base  # joint frame i seen from joint 1 / the base
    reach_nom = np.eye(4) if base is None else nominal.world_T_joint1
    if base is not None and 0 in free:
        start[0] = closest_gauge(model.prismatic[0], invert_transforms(reach) @ reach_nom, length)
    for i in range(1, n):
        reach, reach_nom = reach @ V[i - 1], reach_nom @ V_nom[i - 1]
        if i in free:
            start[i] = closest_gauge(
                model.prismatic[i], invert_transforms(reach) @ reach_nom, length
            )
    kept = n - 1 if free_tool else n  # the links whose distance counts
    goal = V_nom[:kept]
    if base is not None:
        goal = np.concatenate([goal, nominal.world_T_joint1[None]])
    if not free or len(goal) == 0:  # nothing to choose (a lone joint, no term to keep)
        return list(start)
    gauged = _GaugedLinks(V, model.prismatic, free, kept, base)
    solution = scipy.optimize.least_squares(
        lambda x: (
            frame_points(gauged.frames(x)[1], length).ravel() - frame_points(goal, length).ravel()
        ),
        _gauge_parameters(start, model.prismatic, free),
        jac=lambda x: _point_derivatives(gauged.derivatives(x), length).T,
        method="lm",
        xtol=1e-10,
        ftol=1e-10,
    )
    x = _minimax_gauges(gauged, goal, solution.x, length)
    return list(_gauge_transforms(x, model.prismatic, free))


def _point_derivatives(dT: np.ndarray, length: float) -> np.ndarray:
    """d(:func:`frame_points`)/dx (p, K·7·3) from frame derivatives dT (p, K, 4, 4)."""
    tips = frame_points(np.eye(4)[None], length)[0]  # (7, 3) in each frame
    dP = np.einsum("pnij,kj->pnki", dT[..., :3, :3], tips) + dT[:, :, None, :3, 3]
    return dP.reshape(len(dT), -1)


def _changes(gauged: _GaugedLinks, goal: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, ...]:
    """The change of every counted frame from ``goal`` (K, 4, 4) at gauges x, linearised:
    (shift (K, 3) m, d shift/dx (K, 3, p), turn vector log(R_nomᵀ R) (K, 3) rad, d turn/dx
    (K, 3, p)); the shift is in the parent's frame (its norm is the origin's ‖Δt‖)."""
    T = gauged.frames(x)[1]
    dT = gauged.derivatives(x)
    shift = T[:, :3, 3] - goal[:, :3, 3]
    d_shift = np.moveaxis(dT[:, :, :3, 3], 0, -1)
    turn = rotvecs_from_rotations(np.swapaxes(goal[:, :3, :3], 1, 2) @ T[:, :3, :3])
    # d log(D) = Jr⁻¹(log D) · vee(Rᵀ dR)
    M = np.einsum("kji,pkjl->pkil", T[:, :3, :3], dT[:, :, :3, :3])
    xi = np.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0]], -1)
    xi = np.concatenate([xi, (M[..., 1, 0] - M[..., 0, 1])[..., None]], -1) / 2  # (p, K, 3)
    angle = np.linalg.norm(turn, axis=1)
    W = _skew(turn)
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    coef = np.where(
        small,
        1 / 12 + angle**2 / 720,
        1 / safe**2 - (1 + np.cos(safe)) / (2 * safe * np.sin(safe)),
    )
    jr_inv = np.eye(3) + W / 2 + coef[:, None, None] * (W @ W)
    return shift, d_shift, turn, np.einsum("kij,pkj->kip", jr_inv, xi)


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]× (..., 3, 3) of vectors v (..., 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


#: Relative slacks, tried in turn, of the largest turn that the shift stage of
#: :func:`_minimax_gauges` keeps (its optimum is the edge of the feasible set; 1e-7 is about
#: 1e-9 rad), also the relative tolerance of its stop; the weight of the proximal term (per
#: mm² of step, against mm of shift), the step (scaled, mm) that ends the passes, and the
#: passes allowed.
MINIMAX_SLACK = (1e-7, 1e-6, 1e-5)
MINIMAX_PROXIMAL = 1e-5
MINIMAX_STEP = 1e-2
MINIMAX_PASSES = 8


def _minimax_gauges(
    gauged: _GaugedLinks, goal: np.ndarray, x: np.ndarray, length: float
) -> np.ndarray:
    """From gauges x, the lexicographic minimax of :func:`align_gauges`: (1) the least
    largest turn ρ; (2) the least largest shift with every turn within ρ.

    Each pass linearises the shifts and turn vectors at x and solves (1) and (2) as
    second-order cone programs (Clarabel); x moves to (2)'s solution until x itself is as
    good as that linearised optimum (the changes are nearly linear in the gauges: two or
    three passes). (2) adds a small proximal term, so that gauges that change no largest
    turn or shift stay where the start (the frame points least squares) put them. Gauges
    are scaled to mm (β times the alignment length), turns to mm at that length. If a cone
    program fails, x stays where the last pass left it (any gauges are exact).
    """
    import clarabel
    import scipy.sparse

    scale = np.where(gauged.turn, 1e-3 / length, 1e-3)  # x = x0 + scale · y, y in mm
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solved = (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved)
    p = len(x)
    objective = np.r_[np.zeros(p), 1.0]  # z = (y, u): minimise u

    def diagonal(value: float) -> scipy.sparse.csc_matrix:
        """value · I on y, 0 on u, (p + 1, p + 1)."""
        columns = np.r_[np.arange(p + 1), p]
        return scipy.sparse.csc_matrix((np.full(p, value), np.arange(p), columns), (p + 1,) * 2)

    plain, proximal = diagonal(0.0), diagonal(MINIMAX_PROXIMAL)

    def solve(P: scipy.sparse.csc_matrix, blocks: list[tuple]) -> np.ndarray | None:
        """min ½ zᵀPz + u s.t. ‖G z + g‖ ≤ c·z + c0 per frame, the blocks giving
        the rows (K, 4, p + 1) and constants (K, 4) of (c·z + c0, G z + g)."""
        A = -np.concatenate([rows for rows, _ in blocks]).reshape(-1, p + 1)
        b = np.concatenate([constants for _, constants in blocks]).ravel()
        m = len(b)  # A is dense: its CSC form directly (cheaper than a conversion)
        A = scipy.sparse.csc_matrix(
            (A.T.ravel(), np.tile(np.arange(m), p + 1), np.arange(0, m * (p + 1) + 1, m)),
            shape=A.shape,
        )
        cones = [clarabel.SecondOrderConeT(4)] * (m // 4)
        solution = clarabel.DefaultSolver(P, objective, A, b, cones, settings).solve()
        return np.array(solution.x) if solution.status in solved else None

    def cones(change: np.ndarray, d_change: np.ndarray, bound: float | None) -> tuple:
        """‖change + d_change·y‖ ≤ u (bound None) or ≤ bound, per frame."""
        rows = np.zeros((len(change), 4, p + 1))
        rows[:, 0, p] = 1.0 if bound is None else 0.0
        rows[:, 1:, :p] = d_change
        constants = np.zeros((len(change), 4))
        constants[:, 0], constants[:, 1:] = bound or 0.0, change
        return rows, constants

    for _ in range(MINIMAX_PASSES):
        shift, d_shift, turn, d_turn = _changes(gauged, goal, x)
        shift, d_shift = shift / 1e-3, d_shift * scale / 1e-3  # mm, per mm of gauge
        turn, d_turn = turn * length / 1e-3, d_turn * scale * length / 1e-3
        z = solve(plain, [cones(turn, d_turn, None)])
        if z is None:
            break
        # the largest turn at (1)'s solution: reached, so (2) has room
        reached = np.max(np.linalg.norm(turn + np.einsum("kip,p->ki", d_turn, z[:p]), axis=1))
        for slack in MINIMAX_SLACK:  # a thinner room can stall the interior point method
            bound = reached * (1 + slack) + 1e-12
            z = solve(proximal, [cones(shift, d_shift, None), cones(turn, d_turn, bound)])
            if z is not None:
                break
        if z is None:
            break
        largest = np.max(np.linalg.norm(turn, axis=1)), np.max(np.linalg.norm(shift, axis=1))
        if largest[0] <= 2 * bound - reached and largest[1] <= z[-1] * (1 + slack) + 1e-12:
            break  # x is as good as the linearised optimum about it: converged
        x = x + scale * z[:p]
        if np.max(np.abs(z[:p])) < MINIMAX_STEP:
            break  # a step this small leaves a second-order error below 1e-12 m or rad
    return x


def procrustes_about_z(p: np.ndarray, h: np.ndarray, free_translation: bool) -> np.ndarray:
    """X = Rot_z(β)·Trans_z(d) (or Rot_z(β)·Trans(t)) minimising Σ‖X p − h‖², p, h (m, 3)."""
    if free_translation:
        pc, hc = p - p.mean(0), h - h.mean(0)
    else:
        pc, hc = p, h
    beta = np.arctan2(
        np.sum(pc[:, 0] * hc[:, 1] - pc[:, 1] * hc[:, 0]),
        np.sum(pc[:, 0] * hc[:, 0] + pc[:, 1] * hc[:, 1]),
    )
    c, s = np.cos(beta), np.sin(beta)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    if free_translation:
        t = h.mean(0) - rot @ p.mean(0)
    else:
        t = np.array([0.0, 0.0, np.mean(h[:, 2] - p[:, 2])])
    return transforms_from(rot, t)
