"""What a set of measurement rows determines, and how accurate a calibration from them will be.

The prediction is that of the least-squares fit at the nominal model with the stated
noise: the parameter covariance (JᵀJ)⁻¹ mapped to the 3-D tip position error at random
configurations (linearised; the true robot is close to the nominal one). Parameter
combinations that no configuration within the limits determines (a measured point on the
last joint's axis hides that joint from position data) are left out of both, with a
warning: they do not move the measured point either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.identifiability import analyse_jacobian, null_space_groups
from urdfcal.identify.jacobian import design_jacobian
from urdfcal.model.cpc import CpcModel

__all__ = [
    "ACCURACY_POSES",
    "Accuracy",
    "accuracy_from",
    "few_residuals",
    "identifiable",
    "predict_accuracy",
    "weighted_jacobian",
]

ACCURACY_POSES = 1000
ACCURACY_SAMPLES = 4000


@dataclass(frozen=True)
class Accuracy:
    """Predicted 3-D position error (mm) of the measured point (the tip origin) after a
    least-squares calibration, over ``poses`` random configurations: ``mean`` (the expected
    error, averaged over the configurations), ``rms`` and ``max`` (the largest
    per-configuration RMS). ``sigma_mm``, ``sigma_deg`` (None for position data): the noise
    stds assumed (``sigma_mm`` three of them, x, y, z of the measurement frame, when each
    axis has its own: an observer tree's camera)."""

    mean_mm: float
    rms_mm: float
    max_mm: float
    poses: int
    sigma_mm: float | tuple[float, ...]
    sigma_deg: float | None

    def describe(self, *, ascii: bool = False, note: str = "") -> str:
        """``predicted after calibration (σ = 0.1 mm, 0.05°): mean … over 1000 random poses``;
        ``note`` goes inside the parentheses, ``ascii`` spells σ and ° out."""
        sigma, deg = ("sigma", " deg") if ascii else ("σ", "°")
        if isinstance(self.sigma_mm, tuple):
            noise = f"{sigma} x, y, z = {', '.join(f'{v:g}' for v in self.sigma_mm)} mm"
        else:
            noise = f"{sigma} = {self.sigma_mm:g} mm"
        if self.sigma_deg is not None:
            noise += f", {self.sigma_deg:g}{deg}"
        if note:
            noise += f"; {note}"
        return (
            f"predicted after calibration ({noise}): mean {self.mean_mm:.2g} mm, "
            f"RMS {self.rms_mm:.2g} mm, max {self.max_mm:.2g} mm over {self.poses} random poses"
        )


def predict_accuracy(
    model: CpcModel,
    q: np.ndarray,
    q_test: np.ndarray,
    *,
    pose: bool = True,
    sigma_mm: float | tuple[float, float, float] = 0.1,
    sigma_deg: float = 0.05,
    basis: np.ndarray | None = None,
) -> Accuracy:
    """The 3-D position error of the tip origin at ``q_test`` (K, n) expected after a
    least-squares calibration from measurements at ``q`` (N, n) (rad or m) with noise stds
    ``sigma_mm`` per position coordinate (or three, x, y, z of the measurement frame: an
    observer's) and ``sigma_deg`` per orientation component (full poses; ignored with
    ``pose=False``). Linearised at ``model``: the parameter covariance
    (JᵀJ)⁻¹ of the weighted Jacobian, mapped to each configuration's tip position (3, 3);
    the mean error ‖δp‖ by Monte Carlo over ACCURACY_SAMPLES normal samples (seeded).
    ``basis`` (P, r): only the parameter moves it spans are estimated (the others cannot be,
    and do not move the measured point). Raises IdentificationError when the poses do not
    determine them."""
    J = weighted_jacobian(model, q, pose, sigma_mm, sigma_deg, basis)
    ident = analyse_jacobian(J)
    if ident.rank < J.shape[1]:
        raise IdentificationError(
            f"{len(q)} poses leave {J.shape[1] - ident.rank} of the {J.shape[1]} parameters' "
            "combinations undetermined: plan more poses"
        )
    covariance = ident.whitened @ ident.whitened.T  # (JᵀJ)⁻¹
    Jt = weighted_jacobian(model, q_test, pose, sigma_mm, sigma_deg, basis)
    r = 6 if pose else 3
    position = np.broadcast_to(np.ravel(sigma_mm), 3)[:, None] / 1000.0  # (3, 1) m per axis
    G = Jt.reshape(len(q_test), r, -1)[:, :3] * position  # m per parameter unit
    return accuracy_from(G, covariance, sigma_mm, sigma_deg if pose else None)


def accuracy_from(
    G: np.ndarray,
    covariance: np.ndarray,
    sigma_mm: float | tuple[float, ...],
    sigma_deg: float | None,
) -> Accuracy:
    """The Accuracy of points whose moves per parameter unit are G (K, 3, P), m, for the
    parameter covariance (P, P) (``sigma_mm``, ``sigma_deg``: the stds it assumed)."""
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
        sigma_mm=float(sigma_mm) if np.ndim(sigma_mm) == 0 else tuple(map(float, sigma_mm)),
        sigma_deg=None if sigma_deg is None else float(sigma_deg),
    )


def weighted_jacobian(
    model: CpcModel,
    q: np.ndarray,
    pose: bool,
    sigma_mm: float | tuple[float, float, float],
    sigma_deg: float,
    basis: np.ndarray | None = None,
) -> np.ndarray:
    """design_jacobian (N·r, P), or its moves along ``basis`` (N·r, k)."""
    J, _ = design_jacobian(model, q, pose=pose, sigma_mm=sigma_mm, sigma_deg=sigma_deg)
    return J if basis is None else J @ basis


def identifiable(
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


def few_residuals(count: int, per_row: int, rank: int, unit: str, more: str) -> list[str]:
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
