"""The checked start of a least-squares refinement (:func:`~urdfcal.identify.least_squares.
refine`): its options in range, the rows as Observations, the starting noise stds (m, rad)
and target points (tip frame, m), and enough residuals for the parameters."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.noise import LOSSES, checked_stds
from urdfcal.identify.observations import Observations
from urdfcal.model.cpc import CpcModel

#: Starting stds (m, rad) before estimation.
SIGMA_START = 1e-3


def check_options(loss: str, free, sigma_mm, sigma_deg, outlier_threshold) -> None:
    """A ValueError for an option of :func:`~urdfcal.identify.least_squares.refine` out of range
    (NoiseStdError for the noise stds: :func:`~urdfcal.identify.noise.checked_stds`)."""
    if loss not in LOSSES:
        raise ValueError(f"loss {loss!r} is not one of: {', '.join(LOSSES)}")
    if isinstance(free, str) and free not in ("all", "base"):
        raise ValueError(f"free {free!r} is not 'all', 'base' or a collection of names")
    checked_stds(sigma_mm, sigma_deg)  # NoiseStdError, a ValueError
    if not outlier_threshold > 0:
        raise ValueError("outlier_threshold must be positive")


def start_sigma(
    obs: Observations, group_names: list[str], sigma_mm, sigma_deg
) -> tuple[np.ndarray, list[bool]]:
    """The starting noise std of each noise group (m, rad: the given ``sigma_mm`` (mm, or
    three for x, y, z of camera or ``axes`` rows) and ``sigma_deg`` (deg), else
    SIGMA_START) and which of them are estimated."""
    pose = obs.pose
    axes = sigma_mm is not None and np.ndim(sigma_mm) == 1
    if axes and not (obs.camera or obs.axes):
        raise ValueError(
            "three sigma_mm values (x, y, z) need camera (world-in-tip) rows or rows with a "
            "std per axis (data.axes)"
        )
    if obs.camera or obs.axes:
        given = [*(sigma_mm if axes else [sigma_mm] * 3), *([sigma_deg] if pose else [])]
    else:
        given = [sigma_mm, sigma_deg] if pose else [sigma_mm]
    sigma = np.array(
        [
            SIGMA_START
            if g is None
            else (g / 1000.0 if "position" in name else float(np.deg2rad(g)))
            for name, g in zip(group_names, given, strict=True)
        ]
    )
    return sigma, [g is None for g in given]


def observations_of(
    data, model: CpcModel, compliance: tuple[tuple[int, ...], np.ndarray] | None
) -> tuple[Observations, tuple[int, ...]]:
    """The rows as Observations (with a compliance term's regressors, N·m) and the
    compliant joints; a ValueError when q does not fit the model."""
    obs = Observations.from_data(data)
    compliant: tuple[int, ...] = ()
    if compliance is not None:
        compliant = tuple(int(j) for j in compliance[0])
        obs = replace(obs, torques=np.asarray(compliance[1], dtype=float).reshape(len(obs.q), -1))
    if obs.q.shape[1] != model.n:
        raise ValueError(f"q has {obs.q.shape[1]} columns for {model.n} joints")
    return obs, compliant


def first_targets(
    obs: Observations, targets: np.ndarray | None, fixed_tip: bool
) -> np.ndarray | None:
    """The starting target points (K, 3) tip frame, m (None for poses; 0 unless given)."""
    if obs.pose:
        return None
    if targets is not None and not fixed_tip:
        return np.array(targets, dtype=float).reshape(obs.n_targets, 3)
    return np.zeros((obs.n_targets, 3))


def check_count(obs: Observations, size: int) -> None:
    """An IdentificationError when the rows give fewer residuals than ``size`` parameters."""
    if obs.n_residuals < size:
        per_row = 6 if obs.pose else 3
        more = math.ceil((size - obs.n_residuals) / per_row)
        raise IdentificationError(
            f"{obs.n_residuals} residuals for {size} parameters: measure at least {more} more "
            f"{'pose' if obs.pose else 'point'}{'s' if more > 1 else ''}"
        )
