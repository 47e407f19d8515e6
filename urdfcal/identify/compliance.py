"""Joint compliance: the deflection of each joint under the gravity load of the links it
carries, ``Δq_i = c_i · (τ_i(q) − τ̄_i)`` (c_i ≥ 0, rad per N·m), for fits of arms whose
gearboxes give under their own weight.

``τ_i(q)`` is the gravity torque about joint i of every link distal to it, from the URDF
``<inertial>`` masses and centres of mass, with gravity along −z of the base link (the base
link level, z up, as URDF convention has it). The torques are taken relative to their mean
``τ̄`` over the train rows, so that the geometric model (the URDF) holds the robot as loaded
on average and the compliance term only the change of load from posture to posture. A URDF
cannot hold the term: the term and the geometry fitted with it are a compensation
(:mod:`urdfcal.robot.compensation`), and ``fit``'s ``-o`` URDF is the fit without it. Prismatic
joints carry no compliance term.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from urdfcal.errors import CompensationError, UrdfError
from urdfcal.model.spatial import axis_motions
from urdfcal.robot.chain import Chain

__all__ = [
    "COMMAND_TOLERANCE",
    "GRAVITY",
    "MIN_TORQUE_NM",
    "Compliance",
    "GravityModel",
    "gravity_model",
]

#: Standard gravity (m/s²), along −z of the base link.
GRAVITY = 9.80665
#: A joint whose gravity torque varies by less than this RMS (N·m) over the train rows
#: carries no real load, and gets no compliance term.
MIN_TORQUE_NM = 0.5
#: :meth:`Compliance.command` solves deflect(q) = q_plan to this (rad), well inside 1e-12.
COMMAND_TOLERANCE = 1e-13
#: Fixed-point iterations :meth:`Compliance.command` allows (each gains a factor of about
#: c·dτ/dq, 1e-2 or less for real gearboxes).
COMMAND_ITERATIONS = 200


@dataclass(frozen=True)
class GravityModel:
    """What gravity torques about a chain's actuated joints need: per joint i (base to tip)
    its ``name``, ``origins`` O_i (4, 4) (the previous actuated child link, or the base link,
    to joint i's frame at q = 0, m), unit ``axes`` (3,) in its child-link frame, whether it
    is ``prismatic``, and the mass (kg) and centre of mass (m, in joint i's child-link frame)
    of the links that move rigidly with it (its child link and everything fixed to it, side
    branches at their zero); ``gravity`` (3,) m/s² in the base link frame."""

    names: tuple[str, ...]
    origins: np.ndarray  # (n, 4, 4)
    axes: np.ndarray  # (n, 3)
    prismatic: np.ndarray  # (n,) bool
    masses: np.ndarray  # (n,)
    centres: np.ndarray  # (n, 3)
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -GRAVITY]))

    def torques(self, q: np.ndarray) -> np.ndarray:
        """τ (N, n) N·m: the gravity torque about each joint's axis (positive along the URDF
        ``<axis>``) at configurations q (N, n), rad or m; 0 for prismatic joints."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        N, n = q.shape
        frames = np.empty((n, N, 4, 4))
        T = np.broadcast_to(np.eye(4), (N, 4, 4))
        for i in range(n):
            T = T @ self.origins[i] @ axis_motions(self.axes[i], self.prismatic[i], q[:, i])
            frames[i] = T
        coms = np.einsum("inab,ib->nia", frames[:, :, :3, :3], self.centres) + np.moveaxis(
            frames[:, :, :3, 3], 0, 1
        )  # (N, n, 3) base frame
        weight = self.gravity[None, None, :] * self.masses[None, :, None]  # (1, n, 3)
        tau = np.zeros((N, n))
        for i in range(n):
            if self.prismatic[i]:
                continue
            axis = frames[i, :, :3, :3] @ self.axes[i]  # (N, 3) world axis
            lever = coms[:, i:] - frames[i, :, None, :3, 3]  # (N, n - i, 3)
            moment = np.cross(lever, weight[:, i:]).sum(axis=1)  # (N, 3)
            tau[:, i] = np.einsum("nj,nj->n", moment, axis)
        return tau


def gravity_model(chain: Chain, urdf=None) -> GravityModel:
    """The :class:`GravityModel` of ``chain`` from a yourdfpy ``URDF`` of the same file
    (default: the chain's own, as read by :func:`~urdfcal.robot.chain.load_chain`). Raises
    UrdfError when no link distal to the first joint has a mass."""
    urdf = chain.urdf if urdf is None else urdf
    if urdf is None:
        from urdfcal.robot.chain import load_yourdfpy
        from urdfcal.robot.document import read_document

        document = chain.document if chain.document is not None else read_document(chain.path)
        urdf = load_yourdfpy(document)
    children: dict[str, list] = {}
    for joint in urdf.robot.joints:
        children.setdefault(joint.parent, []).append(joint)
    chain_children = {j.child for j in chain.joints}
    link_map = {link.name: link for link in urdf.robot.links}
    masses, centres = [], []
    for joint in chain.joints:
        mass, moment = 0.0, np.zeros(3)
        stack = [(joint.child, np.eye(4))]  # links rigid with this joint's child, child_T_link
        while stack:
            name, child_T_link = stack.pop()
            inertial = link_map[name].inertial
            if inertial is not None and inertial.mass and inertial.mass > 0:
                origin = np.eye(4) if inertial.origin is None else np.asarray(inertial.origin)
                mass += float(inertial.mass)
                moment += float(inertial.mass) * (child_T_link @ origin)[:3, 3]
            for sub in children.get(name, ()):
                if sub.child in chain_children:
                    continue
                origin = np.eye(4) if sub.origin is None else np.asarray(sub.origin)
                stack.append((sub.child, child_T_link @ origin))
        masses.append(mass)
        centres.append(moment / mass if mass > 0 else np.zeros(3))
    masses = np.array(masses)
    if not np.any(masses[1:] > 0) and not masses[-1] > 0:
        raise UrdfError(
            f"{chain.path}: no link after {chain.joints[0].name} has an <inertial> mass, so "
            "gravity torques (--compliance) cannot be computed"
        )
    return GravityModel(
        tuple(chain.names),
        np.array([j.origin for j in chain.joints]),
        np.array([j.axis for j in chain.joints]),
        np.array([j.prismatic for j in chain.joints]),
        masses,
        np.array(centres),
    )


@dataclass(frozen=True)
class Compliance:
    """A fitted compliance term: ``joints`` (indices into the chain), their coefficients
    ``coefficients`` (rad/(N·m)) with stds, and the mean torques ``reference`` (N·m) they
    are taken from."""

    gravity: GravityModel
    joints: tuple[int, ...]
    coefficients: np.ndarray
    std: np.ndarray
    reference: np.ndarray

    def regressors(self, q: np.ndarray) -> np.ndarray:
        """(N, k): τ_j(q) − τ̄_j of the compliant joints, N·m."""
        return self.gravity.torques(q)[:, list(self.joints)] - self.reference

    def deflect(self, q: np.ndarray) -> np.ndarray:
        """The joint values (N, n) the geometric model sees: q + c·(τ(q) − τ̄)."""
        q = np.array(np.atleast_2d(q), dtype=float)
        q[:, list(self.joints)] += self.regressors(q) * self.coefficients
        return q

    def command(self, q_plan: np.ndarray, tol: float = COMMAND_TOLERANCE) -> np.ndarray:
        """The commands q (N, n), rad or m, that the arm deflects onto ``q_plan`` (N, n):
        ``deflect(q) = q_plan`` to ``tol`` rad, by the fixed-point iteration
        q ← q_plan − c·(τ(q) − τ̄), all rows at once. Raises CompensationError when a row
        does not converge (a term so soft that gravity could fold the arm)."""
        target = np.array(np.atleast_2d(q_plan), dtype=float)
        q = target.copy()
        joints = list(self.joints)
        for _ in range(COMMAND_ITERATIONS):
            error = self.deflect(q)[:, joints] - target[:, joints]
            worst = float(np.max(np.abs(error), initial=0.0))
            if worst <= tol:
                return q
            if not np.isfinite(worst):
                break
            q[:, joints] -= error
        bad = np.flatnonzero(~(np.max(np.abs(error), axis=1) <= tol))
        raise CompensationError(
            f"plan-to-command does not converge on {len(bad)} row(s) (first: row {bad[0] + 1}, "
            f"off by {np.max(np.abs(error[bad[0]])):.3g} rad after {COMMAND_ITERATIONS} "
            "iterations): the compliance term is too soft for these postures"
        )
