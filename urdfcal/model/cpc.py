"""The complete and parametrically continuous (CPC) model (Zhuang, Roth & Hamano, 1992).

Every actuated joint moves about or along the z axis of its own joint frame::

    world_T_tip(q) = B · Q1(s1 q1) · V1 · Q2(s2 q2) · V2 ··· Qn(sn qn) · Vn

``Qi(x)`` is ``Rot_z(x)`` (revolute, rad) or ``Trans_z(x)`` (prismatic, m); ``si = ±1``;
``B`` maps joint frame 1 to the measurement (world) frame, ``Vi`` joint frame i+1 to joint
frame i, and ``Vn`` the tip frame to joint frame n (paper eqs. 2-6). :func:`cpc_rotation`
is the CPC rotation R(b) of eq. (5). A URDF chain ``O1 M1 O2 M2 ··· On Mn O_tool`` is in
this form with ``B = W O1 A1``, ``Vi = Aiᵀ O(i+1) A(i+1)``, ``Vn = Anᵀ O_tool`` for any
rotations ``Ai`` taking z to ``si·ai`` (METHOD.md §3).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from urdfcal.model.gauge import (
    align_gauges,
    alignment_length,
    closest_gauge,
    frame_points,
    procrustes_about_z,
)
from urdfcal.model.spatial import (
    invert_transforms,
    rot_x_pi,
    transforms_from,
)
from urdfcal.robot.chain import Chain

#: Rows per batch of :meth:`CpcModel.fk`.
FK_ROWS = 65536


def cpc_rotation(b: np.ndarray) -> np.ndarray:
    """R(b) (3, 3), eq. (5): the CPC rotation taking z to the unit vector b, b_z > -1."""
    bx, by, bz = np.asarray(b, dtype=float)
    k = 1.0 / (1.0 + bz)
    return np.array(
        [
            [1.0 - bx * bx * k, -bx * by * k, bx],
            [-bx * by * k, 1.0 - by * by * k, by],
            [-bx, -by, bz],
        ]
    )


def rotation_from_z_to(v: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) taking z to the unit vector v: R(v), or R(-v)·Rot_x(π) near -z."""
    v = np.asarray(v, dtype=float)
    if v[2] > -0.5:
        return cpc_rotation(v)
    return cpc_rotation(-v) @ rot_x_pi()[:3, :3]


def joint_motions(q: np.ndarray, signs: np.ndarray, prismatic: np.ndarray) -> np.ndarray:
    """Qi(si qi) (N, n, 4, 4): Rot_z or Trans_z of si·qi; q (N, n) rad or m, signs and
    prismatic (n,)."""
    x = np.atleast_2d(q) * signs
    out = np.zeros(x.shape + (4, 4))
    c, s = np.cos(x), np.sin(x)
    rev = ~np.asarray(prismatic, dtype=bool)
    out[..., 0, 0] = np.where(rev, c, 1.0)
    out[..., 1, 1] = out[..., 0, 0]
    out[..., 0, 1] = np.where(rev, -s, 0.0)
    out[..., 1, 0] = np.where(rev, s, 0.0)
    out[..., 2, 2] = 1.0
    out[..., 3, 3] = 1.0
    out[..., 2, 3] = np.where(rev, 0.0, x)
    return out


@dataclass(frozen=True)
class CpcModel:
    """A serial chain in CPC form.

    ``world_T_joint1`` (4, 4) is B; ``links`` (n, 4, 4) holds V1 … Vn (Vi: joint frame
    i+1, or the tip frame for i = n, to joint frame i). ``signs`` (n,) are the si and
    ``prismatic`` (n,) the joint types. ``tip_on_last_joint`` says the tip link is the
    last joint's child, so a URDF can only hold tips whose origin lies on that axis
    (revolute): Vn's translation is then kept along z.
    """

    joint_names: tuple[str, ...]
    prismatic: np.ndarray
    signs: np.ndarray
    world_T_joint1: np.ndarray
    links: np.ndarray
    tip_on_last_joint: bool = False

    @property
    def n(self) -> int:
        return len(self.joint_names)

    @classmethod
    def from_chain(cls, chain: Chain, world_T_base: np.ndarray | None = None) -> CpcModel:
        """The CPC form of a URDF chain, signs chosen from the tip inward so that every
        joint axis seen from the next frame has a non-negative z (no singular R(b))."""
        world_T_base = np.eye(4) if world_T_base is None else world_T_base
        n = chain.n
        signs = np.ones(n)
        next_frame_z_in_link = None  # (3,) z of the next joint frame, in link i's frame
        rotations = [np.eye(3)] * n
        for i in range(n - 1, -1, -1):
            joint = chain.joints[i]
            if i == n - 1:
                direction = chain.tool[:3, :3].T @ joint.axis  # joint axis seen from the tip
                s = 1.0 if direction[2] >= -1e-12 else -1.0
            else:
                origin_rot = chain.joints[i + 1].origin[:3, :3]
                dot = next_frame_z_in_link @ (origin_rot.T @ joint.axis)
                s = 1.0 if dot >= -1e-12 else -1.0
            signs[i] = s
            rotations[i] = rotation_from_z_to(s * joint.axis)
            next_frame_z_in_link = s * joint.axis
        A = [transforms_from(r, np.zeros(3)) for r in rotations]
        links = np.empty((n, 4, 4))
        for i in range(n - 1):
            links[i] = A[i].T @ chain.joints[i + 1].origin @ A[i + 1]
        links[n - 1] = A[n - 1].T @ chain.tool
        return cls(
            joint_names=tuple(chain.names),
            prismatic=np.array([j.prismatic for j in chain.joints]),
            signs=signs,
            world_T_joint1=world_T_base @ chain.joints[0].origin @ A[0],
            links=links,
            tip_on_last_joint=not chain.tool_joints,
        )

    def fk(self, q: np.ndarray) -> np.ndarray:
        """world_T_tip (N, 4, 4) for joint values q (N, n), rad or m (FK_ROWS rows at a
        time)."""
        q = np.atleast_2d(q)
        out = np.zeros((len(q), 4, 4))
        out[:, 3, 3] = 1.0
        for k in range(0, len(q), FK_ROWS):
            _, _, R_tip, t_tip = self.rows_last_frames(q[k : k + FK_ROWS], keep=False)
            out[k : k + FK_ROWS, :3, :3] = R_tip.transpose(2, 0, 1)
            out[k : k + FK_ROWS, :3, 3] = t_tip.T
        return out

    def rows_last_frames(
        self, q: np.ndarray, keep: bool = True
    ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray, np.ndarray]:
        """The moved joint frames ``B Q1 V1 ··· Qi`` of joint values q (N, n), rad or m, with
        the rows last (every row's entry (a, b) side by side, for products over rows):
        rotations R (n, 3, 3, N) and translations t (n, 3, N) (None unless ``keep``), and
        the tip's R_tip (3, 3, N), t_tip (3, N)."""
        x = np.ascontiguousarray((np.atleast_2d(q) * self.signs).T)  # (n, N)
        n, N = x.shape
        R = np.empty((n, 3, 3, N)) if keep else None
        t = np.empty((n, 3, N)) if keep else None
        Rc = np.broadcast_to(self.world_T_joint1[:3, :3, None], (3, 3, N))
        tc = np.broadcast_to(self.world_T_joint1[:3, 3, None], (3, N))
        cos, sin = np.cos(x), np.sin(x)
        for i in range(n):
            Ri = R[i] if keep else np.empty((3, 3, N))  # Ri[a, j]: entry (a, j) of each row
            ti = t[i] if keep else np.empty((3, N))
            if self.prismatic[i]:
                Ri[...] = Rc
                np.multiply(Rc[:, 2], x[i], out=ti)
                ti += tc
            else:  # Rc · Rot_z(x): columns 0 and 1 turn
                c, s = cos[i], sin[i]
                np.multiply(c, Rc[:, 0], out=Ri[:, 0])
                Ri[:, 0] += s * Rc[:, 1]
                np.multiply(c, Rc[:, 1], out=Ri[:, 1])
                Ri[:, 1] -= s * Rc[:, 0]
                Ri[:, 2] = Rc[:, 2]
                ti[...] = tc
            # einsum, not BLAS: tall-skinny BLAS calls stall when its threads share busy cores
            Rc = np.einsum("ajs,jk->aks", Ri, self.links[i][:3, :3])
            tc = np.einsum("ajs,j->as", Ri, self.links[i][:3, 3])
            tc += ti
        return R, t, Rc, tc

    def with_signs(self, signs: np.ndarray) -> CpcModel:
        """The same kinematics with joint i's sign flipped wherever ``signs`` differs: a half
        turn about x on each side of Qi turns Qi(x) into Qi(-x)."""
        flip = rot_x_pi()
        base = self.world_T_joint1.copy()
        links = self.links.copy()
        for i in np.flatnonzero(np.asarray(signs) != self.signs):
            if i == 0:
                base = base @ flip
            else:
                links[i - 1] = links[i - 1] @ flip
            links[i] = flip @ links[i]
        return replace(self, signs=np.array(signs, dtype=float), world_T_joint1=base, links=links)


@dataclass(frozen=True)
class UrdfOrigins:
    """A CPC model written back in URDF terms.

    ``world_T_base`` (4, 4) places the base link in the measurement frame; ``origins``
    maps joint names to their new own ``<origin>`` (parent link to joint frame, (4, 4));
    ``axes`` maps joint names to a new unit ``<axis>`` where the old one cannot be kept.
    ``tip_T_measured`` (4, 4), m: the measured frame in the tip link's frame when it is
    estimated (the tool joints then keep their nominal origins); None otherwise.
    """

    world_T_base: np.ndarray
    origins: dict[str, np.ndarray]
    axes: dict[str, np.ndarray]
    tip_T_measured: np.ndarray | None = None


def urdf_from_cpc(
    model: CpcModel,
    chain: Chain,
    *,
    hold_last_link: bool = False,
    world_T_base: np.ndarray | None = None,
    measured_frame: bool = False,
    hold_tool: bool = False,
) -> UrdfOrigins:
    """New joint origins that reproduce ``model`` exactly with the chain's own axes (and,
    for a tip link that is the last joint's child, that joint's axis tilted to the model's).

    The redundancy of each joint (turning about and sliding along its own axis; any slide
    for a prismatic joint) is spent, all at once, to keep every joint origin (a link frame
    seen from its parent) as close as possible to its nominal one (:func:`align_gauges`).
    Joint 1's origin is kept (world_T_base absorbs the difference); the tip correction
    goes into the last fixed joint before the tip.
    ``hold_last_link`` keeps the model's own last link frame (for position data, whose tool
    orientation is not observable: the tool joints then keep their nominal rotation).

    A known ``world_T_base`` (4, 4; the measurement frame's pose of the base link) is kept:
    joint 1's own origin then takes the base ``world_T_base⁻¹ · B``, its turn about and
    slide along the joint axis spent like the other links'. ``measured_frame``: the model's
    tip is a measured frame fixed to the tip link, not the tip link itself: the tool joints
    keep their nominal origins and the rest is returned as ``tip_T_measured``.
    ``hold_tool`` (tool joints on the chain): the last joint's turn about and slide along
    its axis (position data: the slide) is spent first, to put the tool frame where the
    nominal tool joints put it (:func:`_tool_on_nominal`), so that a layout without tool
    entries (Universal Robots') holds the calibration whenever the fit left the tool's
    place off the last axis as nominal; what it moved there still goes into the last tool
    joint.
    """
    nominal = CpcModel.from_chain(chain)
    model = model.with_signs(nominal.signs)
    hold_last = not measured_frame and (hold_last_link or model.tip_on_last_joint)
    if hold_tool and chain.tool_joints and not measured_frame:
        model, hold_last = _tool_on_nominal(model, nominal, turn=not hold_last), True
    axes_rot = [rotation_from_z_to(s * j.axis) for s, j in zip(nominal.signs, chain.joints)]
    A = [transforms_from(r, np.zeros(3)) for r in axes_rot]
    base, links = _aligned_links(model, nominal, hold_last, world_T_base, measured_frame)
    n = model.n
    first = chain.joints[0]
    folded: dict[str, np.ndarray] = {}
    if world_T_base is None:
        world_T_base = base @ A[0].T @ invert_transforms(first.origin)
    else:
        folded[first.name] = invert_transforms(world_T_base) @ base @ A[0].T
    for i in range(1, n):
        folded[chain.joints[i].name] = A[i - 1] @ links[i - 1] @ A[i].T
    axes: dict[str, np.ndarray] = {}
    tip_T_measured = None
    if measured_frame:
        tip_T_measured = invert_transforms(chain.tool) @ A[n - 1] @ links[n - 1]
        origins = {}
    elif chain.tool_joints:
        tool = A[n - 1] @ links[n - 1]
        prefix = np.eye(4)
        for origin in chain.tool_origins[:-1]:
            prefix = prefix @ origin
        origins = {chain.tool_joints[-1]: invert_transforms(prefix) @ tool}
    else:
        origins = {}
        _fold_tip(chain, nominal, A, links, folded, axes)
    for joint in chain.joints:
        if joint.name in folded:
            origins[joint.name] = invert_transforms(joint.prefix) @ folded[joint.name]
    return UrdfOrigins(world_T_base, origins, axes, tip_T_measured)


def _aligned_links(
    model: CpcModel,
    nominal: CpcModel,
    hold_last: bool,
    world_T_base: np.ndarray | None,
    measured_frame: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """B (4, 4) and the links V1 … Vn (n, 4, 4) of ``model`` with the gauges of
    :func:`~urdfcal.model.gauge.align_gauges` applied (the same kinematics, m)."""
    base_T_joint1 = None
    if world_T_base is not None:
        base_T_joint1 = invert_transforms(world_T_base) @ model.world_T_joint1
    gauges = align_gauges(
        model, nominal, hold_last=hold_last, base=base_T_joint1, free_tool=measured_frame
    )
    n = model.n
    base = model.world_T_joint1 @ gauges[0]
    links = np.array(
        [
            invert_transforms(gauges[i])
            @ model.links[i]
            @ (gauges[i + 1] if i + 1 < n else np.eye(4))
            for i in range(n)
        ]
    )
    return base, links


def _fold_tip(
    chain: Chain,
    nominal: CpcModel,
    A: list[np.ndarray],
    links: np.ndarray,
    folded: dict[str, np.ndarray],
    axes: dict[str, np.ndarray],
) -> None:
    """A tip link that is the last joint's child: the last link goes into that joint's
    origin (``folded``), a tilt of it to the last axis into its ``<axis>`` (``axes``)."""
    n = len(links)
    first, last = chain.joints[0], chain.joints[n - 1]
    left = A[n - 2] @ links[n - 2] if n > 1 else folded.get(first.name, first.origin) @ A[0]
    folded[last.name] = left @ links[n - 1]
    # the tip link is the measured frame: a tilt of it to the last axis can only be
    # held by that joint's <axis> (its origin is on the axis: Vn has no x, y offset)
    axis = nominal.signs[n - 1] * links[n - 1][:3, :3].T[:, 2]
    if np.max(np.abs(axis - last.axis)) > 1e-12:
        axes[last.name] = axis / np.linalg.norm(axis)


def _tool_on_nominal(model: CpcModel, nominal: CpcModel, *, turn: bool) -> CpcModel:
    """The same kinematics with the last joint's gauge X = Rot_z(β)·Trans_z(d) (any slide
    for a prismatic joint) moved from the tool link Vn to the link before it (``V(n-1)·X``,
    ``X⁻¹·Vn``), X chosen so that the tool frame is closest to nominal: the least squared
    distance of its :func:`frame_points` (joint frame n, m) to the nominal Vn's. Without
    ``turn`` (position data, whose tool orientation is a convention: keep it) X is a slide
    only, putting the tip origin nominal along the axis (any slide of a prismatic joint:
    onto it). Exact when the fitted Vn is the nominal one up to such a gauge."""
    n = model.n
    prismatic = bool(model.prismatic[n - 1])
    if turn:
        length = alignment_length(nominal)
        X = procrustes_about_z(
            frame_points(nominal.links[n - 1 :], length)[0],
            frame_points(model.links[n - 1 :], length)[0],
            prismatic,
        )
    else:
        slide = model.links[n - 1][:3, 3] - nominal.links[n - 1][:3, 3]
        X = transforms_from(np.eye(3), slide if prismatic else slide * [0.0, 0.0, 1.0])
    links = model.links.copy()
    links[n - 1] = invert_transforms(X) @ links[n - 1]
    if n == 1:
        return replace(model, world_T_joint1=model.world_T_joint1 @ X, links=links)
    links[n - 2] = links[n - 2] @ X
    return replace(model, links=links)


def hold_tip_frame(
    model: CpcModel, start: CpcModel, targets: np.ndarray | None
) -> tuple[CpcModel, np.ndarray | None]:
    """For position data: give the last joint's unobservable turn about (and slide along)
    its axis to the measured points, so that the last link and the tip frame keep the pose
    they have in ``start`` (the nominal model). Forward kinematics of every point is unchanged.

    ``targets`` (K, 3) are in the tip frame (m); None for a plain x, y, z file, where the
    measured point is the tip origin and only the tip orientation is held.
    """
    n = model.n
    left = model.links[n - 2] if n > 1 else model.world_T_joint1
    left_start = start.links[n - 2] if n > 1 else start.world_T_joint1
    X = closest_gauge(
        model.prismatic[n - 1], invert_transforms(left) @ left_start, alignment_length(start)
    )
    X_inv = invert_transforms(X)
    links = model.links.copy()
    base = model.world_T_joint1
    if n > 1:
        links[n - 2] = left @ X
    else:
        base = left @ X
    tip = model.links[n - 1]
    if targets is None:  # the tip origin is the measured point; its orientation is free
        links[n - 1] = transforms_from(start.links[n - 1][:3, :3], (X_inv @ tip)[:3, 3])
        return replace(model, world_T_joint1=base, links=links), None
    in_joint = targets @ tip[:3, :3].T + tip[:3, 3]
    moved = in_joint @ X_inv[:3, :3].T + X_inv[:3, 3]
    return replace(model, world_T_joint1=base, links=links), (moved - tip[:3, 3]) @ tip[:3, :3]
