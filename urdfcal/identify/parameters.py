"""The complete minimal CPC parameter set that least squares fits (METHOD.md §1), as small
rigid perturbations ``E(ω, v) = [Rot(ω), v]`` (ω a rotation vector, rad; v in m):

- the base, ``B ← B·E(ξ0)``: 6 parameters ``base.rot_x … base.z``, a twist in joint frame 1
  (so that nothing depends on the measurement frame);
- every link, ``Vi ← E(ξi)·Vi`` with ξi in joint frame i after its motion, restricted to
  the directions that do not commute with Qi: ``<joint>.rot_x, .rot_y, .x, .y`` for a
  revolute joint, ``<joint>.rot_x, .rot_y`` for a prismatic one;
- the tip: with full poses Vn is a link like the others, except that a tip link that is
  the last revolute joint's child keeps its origin on that axis (only ``rot_x, rot_y``,
  tilting the tip frame about its own origin, which the export writes into the joint's
  ``<axis>``). With positions, Vn stays fixed and the
  measured points ``t_k`` (tip frame, m) are free, less the motions of joint n that
  commute with Qn (they move all points together and are absorbed by the frames to the
  left).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import rotvecs_from_rotations, transforms_from

#: Twist components, in the order of a twist vector (ω, v).
DIRECTIONS = ("rot_x", "rot_y", "rot_z", "x", "y", "z")
REVOLUTE_DIRECTIONS = (0, 1, 3, 4)
PRISMATIC_DIRECTIONS = (0, 1)


# --- SO(3) helpers ----------------------------------------------------------------------


def skew(v: np.ndarray) -> np.ndarray:
    """[v]× (..., 3, 3) for vectors (..., 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def left_jacobians(w: np.ndarray) -> np.ndarray:
    """J_l(ω) (B, 3, 3) of SO(3) for rotation vectors ω (B, 3), rad:
    d Rot(ω) · Rot(ω)ᵀ = (J_l(ω) dω)^."""
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t**2)
    b = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (t - np.sin(t)) / t**3)
    K = skew(w)
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def inverse_left_jacobians(e: np.ndarray) -> np.ndarray:
    """J_l(e)⁻¹ (N, 3, 3) for rotation vectors e (N, 3): log(exp(δ) exp(e)) ≈ e + J_l⁻¹ δ.
    I − K/2 + c K² with K = [e]×, K² = e eᵀ − θ² I; a view of an array holding the rows
    last (as :func:`urdfcal.identify.jacobian.moved_frames` returns)."""
    v = np.ascontiguousarray(e.T)  # (3, N)
    squared = np.einsum("an,an->n", v, v)
    theta = np.sqrt(squared)
    small = theta < 1e-3
    t = np.where(small, 1.0, theta)
    exact = 1.0 / t**2 - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t))
    c = np.where(small, 1.0 / 12.0 + squared / 720.0 + squared**2 / 30240.0, exact)
    cv = c * v
    out = np.einsum("an,bn->abn", cv, v)
    out[[0, 1, 2], [0, 1, 2]] += 1.0 - c * squared
    half = 0.5 * v
    out[0, 1] += half[2]
    out[1, 0] -= half[2]
    out[0, 2] -= half[1]
    out[2, 0] += half[1]
    out[1, 2] += half[0]
    out[2, 1] -= half[0]
    return out.transpose(2, 0, 1)


def rotvecs(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3), rad, of rotations R (N, 3, 3): from the skew part for angles
    below 90° (fast and exact for the small errors of a fit), scipy beyond."""
    v = 0.5 * np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1
    )
    s = np.linalg.norm(v, axis=1)  # sin θ
    c = 0.5 * (np.einsum("nii->n", R) - 1.0)  # cos θ
    small = s < 1e-8
    out = v * np.where(small, 1.0 + s**2 / 6.0, np.arctan2(s, c) / np.where(small, 1.0, s))[:, None]
    wide = c < 0.0
    if wide.any():
        out[wide] = rotvecs_from_rotations(R[wide])
    return out


# --- the parameter layout ---------------------------------------------------------------


@dataclass(frozen=True)
class Block:
    """The parameters of one transform: the base (``link = -1``) or Vi (``link = i``).

    ``directions`` index the twist components (ω, v) that are free."""

    name: str
    link: int
    directions: tuple[int, ...]

    @property
    def names(self) -> list[str]:
        return [f"{self.name}.{DIRECTIONS[d]}" for d in self.directions]


def blocks_for(
    model: CpcModel, pose: bool, free: str | Collection[str] = "all"
) -> tuple[Block, ...]:
    """The parameter blocks that a fit frees.

    ``free="all"``: the complete minimal set for full poses or for positions (no Vn block:
    the points are free instead). A tip link that is the last joint's child is that link's
    frame, whose origin lies on the joint's axis: its Vn block only tilts it (``rot_x,
    rot_y``). ``free="base"``: the base only. A collection of parameter names (see
    :func:`candidate_names`): the base and those, in candidate order.
    """
    blocks = [Block("base", -1, tuple(range(6)))]
    if free == "base":
        return tuple(blocks)
    n = model.n
    chosen = None if isinstance(free, str) else set(free)
    for i, name in enumerate(model.joint_names):
        if chosen is None:
            if i == n - 1 and not pose:
                continue
            dirs = PRISMATIC_DIRECTIONS if model.prismatic[i] else REVOLUTE_DIRECTIONS
            if i == n - 1 and model.tip_on_last_joint:
                dirs = PRISMATIC_DIRECTIONS
        else:
            dirs = tuple(d for d in range(6) if f"{name}.{DIRECTIONS[d]}" in chosen)
        if dirs:
            blocks.append(Block(name, i, dirs))
    return tuple(blocks)


def zero_offset_name(model: CpcModel, i: int) -> str:
    """The parameter that turns (revolute) or slides (prismatic) joint i's zero: the twist of
    Vi about or along its own axis, in joint frame i after the motion. Joint 1's zero is
    part of the base (``base.rot_z`` / ``base.z``)."""
    owner = "base" if i == 0 else model.joint_names[i]
    return f"{owner}.{'z' if model.prismatic[i] else 'rot_z'}"


def candidate_names(model: CpcModel, pose: bool) -> tuple[str, ...]:
    """Every link parameter a subset fit may free (the base and the targets are always free),
    in chain order: the six twist directions of each Vi in joint frame i after its motion.
    For a revolute joint i, ``rot_z`` is its encoder zero offset and ``z`` slides what
    follows along the axis; ``rot_x, rot_y`` tilt the following axes and ``x, y`` offset
    them (for a prismatic joint, ``z`` is the zero offset). Joint 1's motions about or along
    its axis are the base's; position data have no Vn (the targets hold the tool); a tip on
    the last joint keeps its origin on the axis (tilts and that joint's zero offset only)."""
    names = []
    n = model.n
    for i, name in enumerate(model.joint_names):
        if i == n - 1 and not pose:
            continue
        if i == n - 1 and model.tip_on_last_joint:  # tilts and the zero of the last joint
            dirs: tuple[int, ...] = (0, 1, 5) if model.prismatic[i] else (0, 1, 2)
        elif i == 0:  # what commutes with Q1 is the base's own twist
            dirs = (0, 1) if model.prismatic[0] else (0, 1, 3, 4)
        else:
            dirs = tuple(range(6))
        names += [f"{name}.{DIRECTIONS[d]}" for d in dirs]
    return tuple(names)


def fixed_tip_origin(model: CpcModel) -> bool:
    """A plain tip position that must stay the origin of a link on the last revolute axis."""
    return bool(model.tip_on_last_joint and not model.prismatic[-1])


def target_basis(model: CpcModel, targets: np.ndarray, remove_gauge: bool) -> np.ndarray:
    """(3K, nz): the free target moves (tip frame), orthogonal to the gauge motions of
    joint n (about and along its axis; any slide for a prismatic joint)."""
    K = len(targets)
    if not remove_gauge:
        return np.eye(3 * K)
    Vn = model.links[-1]
    c = targets @ Vn[:3, :3].T + Vn[:3, 3]  # (K, 3) joint frame n
    slides = np.eye(3) if model.prismatic[-1] else np.eye(3)[2:]
    moves = [np.cross([0.0, 0.0, 1.0], c)] + [np.tile(a, (K, 1)) for a in slides]
    G = np.stack([(m @ Vn[:3, :3]).reshape(-1) for m in moves], axis=1)  # in the tip frame
    U, s, _ = np.linalg.svd(G, full_matrices=True)
    rank = int(np.sum(s > 1e-8 * s[0]))
    return U[:, rank:]


@dataclass(frozen=True)
class Layout:
    """The parameter vector θ = (ξ of every block, z, c) around ``model`` and ``targets``
    (K, 3) (None for pose data): targets = start + basis · z, basis (3K, nz); the compliance
    coefficients of joints ``compliant`` (indices) are ``compliance`` + c (rad/(N·m))."""

    model: CpcModel
    blocks: tuple[Block, ...]
    targets: np.ndarray | None
    basis: np.ndarray | None
    compliant: tuple[int, ...] = ()
    compliance: np.ndarray | None = None

    @property
    def n_xi(self) -> int:
        return sum(len(b.directions) for b in self.blocks)

    @property
    def n_target_moves(self) -> int:
        return 0 if self.basis is None else self.basis.shape[1]

    @property
    def size(self) -> int:
        return self.n_xi + self.n_target_moves + len(self.compliant)

    def compliance_at(self, theta: np.ndarray) -> np.ndarray:
        """(k,) the compliance coefficients at θ."""
        k = len(self.compliant)
        return self.compliance + theta[self.size - k :] if k else np.zeros(0)

    def split(self, theta: np.ndarray) -> list[np.ndarray]:
        bounds = np.cumsum([len(b.directions) for b in self.blocks])
        return np.split(theta[: self.n_xi], bounds[:-1])

    def twists(self, theta: np.ndarray) -> np.ndarray:
        """(blocks, 6): each block's twist (ω, v) at θ, zero in the directions it keeps."""
        twists = np.zeros((len(self.blocks), 6))
        for k, (block, xi) in enumerate(zip(self.blocks, self.split(theta), strict=True)):
            twists[k, list(block.directions)] = xi
        return twists

    def apply(self, theta: np.ndarray) -> tuple[CpcModel, np.ndarray | None]:
        """The model and targets at θ."""
        twists = self.twists(theta)
        moves = transforms_from(Rotation.from_rotvec(twists[:, :3]).as_matrix(), twists[:, 3:])
        base = self.model.world_T_joint1
        links = self.model.links.copy()
        for block, E in zip(self.blocks, moves, strict=True):
            if block.link < 0:
                base = base @ E
            else:
                links[block.link] = E @ links[block.link]
        model = replace(self.model, world_T_joint1=base, links=links)
        if self.targets is None:
            return model, None
        moves = theta[self.n_xi : self.n_xi + self.n_target_moves]
        return model, self.targets + (self.basis @ moves).reshape(-1, 3)

    def twist_maps(self, theta: np.ndarray) -> list[np.ndarray]:
        """Per block, the twists dE·E⁻¹ (ω, v) (6, p), in the block's frame, of its unit
        parameter steps at θ: (J_l(ω), v × J_l(ω)) for the ω directions, unit v for the
        others."""
        twists = self.twists(theta)
        Jl = left_jacobians(twists[:, :3])
        M = np.zeros((len(twists), 6, 6))
        M[:, :3, :3] = Jl
        M[:, 3:, :3] = skew(twists[:, 3:]) @ Jl
        M[:, 3:, 3:] = np.eye(3)
        return [M[k][:, list(block.directions)] for k, block in enumerate(self.blocks)]
