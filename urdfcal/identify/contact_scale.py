"""The scale gauge of contact fits (see :mod:`urdfcal.identify.contact`): without prismatic
joints every length, the probe and the plane / point distances scaled about joint frame 1's
origin fit equally well, so the fit holds a scale functional F (m²: the spread of joint
frame origins over seeded configurations; or m: a known length) and steps along ∇F·Δθ = 0."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from urdfcal.identify.jacobian import moved_frames, point_derivatives
from urdfcal.model.cpc import CpcModel

if TYPE_CHECKING:
    from urdfcal.identify.contact import ContactGeometry, ContactLayout, KnownLength

#: Random configurations (seed 0, every joint over a turn) over which the scale is held.
GAUGE_CONFIGURATIONS = 256


def gauge_configurations(n: int) -> np.ndarray:
    """(GAUGE_CONFIGURATIONS, n) the seeded configurations, rad, of the scale functional."""
    return np.random.default_rng(0).uniform(-np.pi, np.pi, (GAUGE_CONFIGURATIONS, n))


def _spread_frames(n: int) -> range:
    """The joint frames (0-based) whose origins measure the scale: 2 … n−1 (1-based), or
    the last one on arms of fewer than 3 joints."""
    return range(1, n - 1) if n >= 3 else range(n - 1, n)


def spread(model: CpcModel, q: np.ndarray) -> float:
    """Σ over :func:`_spread_frames` of the mean squared distance (m²) of the frame's
    origin over the rows q (N, n) from its centroid."""
    t = moved_frames(model, q)[1]
    return float(
        sum(
            np.mean(np.sum((t[i] - t[i].mean(axis=0)) ** 2, axis=1))
            for i in _spread_frames(model.n)
        )
    )


def known_length_of(geometry: ContactGeometry, known: KnownLength) -> float:
    """The distance the known length measures, at ``geometry`` (m)."""
    if geometry.kind == "point":
        return float(np.linalg.norm(geometry.points[known.a] - geometry.points[known.b]))
    na, da = geometry.planes[known.a, :3], geometry.planes[known.a, 3]
    nb, db = geometry.planes[known.b, :3], geometry.planes[known.b, 3]
    if na @ nb < 0:
        nb, db = -nb, -db
    m = (na + nb) / np.linalg.norm(na + nb)
    ta = (da - na @ known.centre) / (na @ m)
    tb = (db - nb @ known.centre) / (nb @ m)
    return float(abs(tb - ta))


def scale_model(
    model: CpcModel, geometry: ContactGeometry, k: float
) -> tuple[CpcModel, ContactGeometry]:
    """The arm, probe and contacts scaled by k about joint frame 1's origin o (the base
    stays): every link translation but the last (V_n is held, the probe takes its share),
    the probe point's position relative to joint frame n, and every contact's offset from o.
    Probe points scale about o, so every residual scales by k."""
    o = model.world_T_joint1[:3, 3]
    links = model.links.copy()
    links[:-1, :3, 3] *= k
    Vn = model.links[-1]
    at = Vn[:3, :3] @ geometry.probe + Vn[:3, 3]  # the probe in joint frame n
    probe = Vn[:3, :3].T @ (k * at - Vn[:3, 3])
    g = replace(geometry, probe=probe)
    if geometry.kind == "point":
        g = replace(g, points=o + k * (geometry.points - o))
    else:
        n = geometry.planes[:, :3]
        offsets = n @ o + k * (geometry.planes[:, 3] - n @ o)
        g = replace(g, planes=np.column_stack([n, offsets]))
    return replace(model, links=links), g


def scale_constraint(layout: ContactLayout, known: KnownLength | None = None) -> np.ndarray:
    """(size,) ∇F at θ = 0: F the spread of joint frame origins over
    :func:`gauge_configurations` (:func:`spread`) or the known length, the scale
    functional that the fit holds (a step Δθ with ∇F·Δθ = 0 keeps the scale to first
    order). Without prismatic joints the Jacobian's scale direction has ∇F·s ≠ 0, so
    ``J · null_space(∇Fᵀ)`` has that direction removed."""
    size = layout.size
    if known is None:
        robot = layout.robot
        R, t, _, _ = moved_frames(robot.model, gauge_configurations(robot.model.n))
        maps = robot.twist_maps(np.zeros(robot.size))
        ends = np.cumsum([len(b.directions) for b in robot.blocks])
        out = np.zeros(size)
        for i in _spread_frames(robot.model.n):  # the links before frame i move its origin
            before = [k for k, b in enumerate(robot.blocks) if b.link < i]
            if not before:
                continue
            p = t[i]
            blocks = [robot.blocks[k] for k in before]
            dp, _ = point_derivatives(
                blocks, [maps[k] for k in before], robot.model.world_T_joint1, R, t, None, p
            )
            out[: ends[before[-1]]] += 2.0 * np.einsum("ni,pin->p", p - p.mean(axis=0), dp) / len(p)
        return out
    step = 1e-7  # the length depends on the 6 contact parameters only: central differences
    out = np.zeros(size)
    for k in (known.a, known.b):
        for j in range(3):
            col = layout.n_robot + 3 * k + j
            e = np.zeros(size)
            e[col] = step
            plus = known_length_of(layout.apply(e)[1], known)
            minus = known_length_of(layout.apply(-e)[1], known)
            out[col] = (plus - minus) / (2 * step)
    return out
