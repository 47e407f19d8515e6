"""What a finished fit says about itself: the parameter covariance and the directions the
data leave undetermined, hints on what to measure, and the outlying rows.
"""

from __future__ import annotations

import numpy as np
import scipy.special

from urdfcal.identify.identifiability import PARTICIPATION_TOLERANCE, Identifiability
from urdfcal.identify.jacobian import Observations
from urdfcal.identify.parameters import Layout
from urdfcal.model.cpc import CpcModel

#: A robust loss is suggested when the worst outlier exceeds the threshold by this factor,
#: or when at least OUTLIER_SHARE of the rows (and at least OUTLIER_COUNT) are outliers:
#: not for one row just above the threshold.
CLEAR_OUTLIER_FACTOR = 1.5
OUTLIER_SHARE = 0.01
OUTLIER_COUNT = 3


def parameter_covariance(
    layout: Layout,
    ident: Identifiability,
    information: np.ndarray,
    obs: Observations,
    sigma: np.ndarray,
    fixed_tip: bool,
):
    """Covariance (P, P), stds (P,) NaN where undetermined, and the unobservable directions
    (P, d) in scaled units, over the named parameters (the ξ, then target coordinates).
    ``information`` (rank, rank): JᵀJ of the whitened Jacobian at the solution (with a
    prior's rows, if any; ``ident.whitened`` maps it back);
    ``sigma``: the noise stds (m, rad)."""
    cov_theta = ident.whitened @ np.linalg.pinv(information) @ ident.whitened.T
    n_xi, nz, nc = layout.n_xi, layout.n_target_moves, len(layout.compliant)
    tail = slice(n_xi + nz, layout.size)  # the compliance coefficients, named as they are
    if layout.basis is None or fixed_tip:
        keep = np.r_[np.arange(n_xi), np.arange(tail.start, tail.stop)]
        A, null = np.eye(layout.size)[keep], ident.null[keep]
    else:
        basis = layout.basis
        A = np.zeros((n_xi + len(basis) + nc, layout.size))
        A[:n_xi, :n_xi] = np.eye(n_xi)
        A[n_xi : n_xi + len(basis), n_xi : n_xi + nz] = basis
        A[n_xi + len(basis) :, tail] = np.eye(nc)
        # a target coordinate's column norm: sqrt(times seen) / σ_p (R_tip is orthonormal)
        seen = np.bincount(obs.target, minlength=obs.n_targets)
        norms = np.repeat(np.sqrt(seen), 3) / sigma[0]
        moves = basis @ (ident.null[n_xi : n_xi + nz] / ident.scale[n_xi : n_xi + nz, None])
        null = np.concatenate([ident.null[:n_xi], moves * norms[:, None], ident.null[tail]])
    covariance = A @ cov_theta @ A.T
    std = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    std[np.linalg.norm(null, axis=1) > PARTICIPATION_TOLERANCE] = np.nan
    return covariance, std, null


def hint_maker(model: CpcModel, obs: Observations, pose: bool, on_axis: bool):
    """hint(names) -> what data would determine that group of parameters; ``on_axis``: the
    one measured point is the tip origin on the last revolute axis."""
    still = [i for i in range(model.n) if np.ptp(obs.q[:, i]) < 1e-9]

    def hint(names: list[str]) -> str:
        owners = {n.rsplit(".", 1)[0] for n in names}
        links = {i for i, j in enumerate(model.joint_names) if j in owners}
        near = [i for i in still if i in links or i - 1 in links]
        if near:
            which = ", ".join(model.joint_names[i] for i in near)
            if len(near) == 1:
                return f"{which} never moves in these data: measure poses that move it"
            return f"{which} never move in these data: measure poses that move them"
        if on_axis:
            return (
                f"the measured point lies on the axis of {model.joint_names[-1]}, which "
                "therefore cannot be seen: measure a point off that axis, or full poses"
            )
        if not pose:
            return (
                "position data do not show the tool orientation: measure full poses, or "
                "several targets spread over the tool and away from the last axis"
            )
        joints = ", ".join(sorted(owners))
        return f"measure poses that move {joints} over wider ranges and in more combinations"

    return hint


def outlier_rows(z: np.ndarray, obs: Observations, lines, threshold: float) -> tuple[dict, ...]:
    """Rows whose normalised residual sqrt(χ²/dof) exceeds ``threshold``.

    The residuals are in units of the fitted noise stds, which gross outliers inflate
    when the loss is linear; so they are rescaled by a robust scale first (the median
    row value over its expectation for normal noise, never below 1), which clean data
    leave at 1."""
    rows = obs.residual_rows()
    n_rows = len(obs.q)
    chi2 = np.bincount(rows, weights=z**2, minlength=n_rows)
    dof = np.bincount(rows, minlength=n_rows)
    value = np.sqrt(chi2 / np.maximum(dof, 1))
    seen = dof > 0
    if seen.any():
        counts, which = np.unique(dof[seen], return_inverse=True)  # few distinct counts
        typical = float(np.median(np.sqrt(scipy.special.chdtri(counts, 0.5) / counts)[which]))
        scale = float(np.median(value[seen])) / typical
        value = value / min(max(scale, 1e-12), 1.0) if scale < 1.0 else value
    return tuple(
        {
            "row": int(r),
            "line": int(lines[r]) if lines is not None else int(r) + 1,
            "normalised_residual": float(value[r]),
        }
        for r in np.flatnonzero(value > threshold)
    )


def robust_loss_helps(values: list[float], threshold: float, rows: int) -> bool:
    """Whether outliers with normalised residuals ``values`` (above ``threshold``, among
    ``rows`` rows) are clear enough to suggest a robust loss."""
    if not values:
        return False
    many = len(values) >= max(OUTLIER_COUNT, OUTLIER_SHARE * rows)
    return many or max(values) >= CLEAR_OUTLIER_FACTOR * threshold
