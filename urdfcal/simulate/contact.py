"""Contact rows of a true robot: a touch probe on random plates, or on random fixed points,
as the plane and point kinds of ``urdfcal simulate`` record them (base link frame of the
true robot, m; joint values rad or m, before joint-reading noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from urdfcal.data.cells import format_cells
from urdfcal.design.contact_poses import (
    Contacts,
    plane_contacts,
    point_contacts,
    random_plates,
    random_points,
    spread_counts,
)
from urdfcal.robot.chain import Chain

__all__ = ["ContactSession", "simulate_contacts"]


@dataclass(frozen=True)
class ContactSession:
    """Contact rows: ``q`` (N, n) true configurations, ``split`` (N,) ``"train"``/``"test"``,
    ``contact`` (N,) index into ``ids`` (the plates or points), ``cells`` the true cell
    YAML."""

    ids: tuple[str, ...]
    q: np.ndarray
    split: np.ndarray
    contact: np.ndarray
    cells: str


def simulate_contacts(
    chain: Chain,
    kind: str,
    probe: np.ndarray,
    count: int,
    counts: tuple[int, int],
    rng: np.random.Generator,
    *,
    plate_size: float | None,
    margin: float,
    sigma_m: float,
    comment: str,
) -> ContactSession:
    """``counts`` (train, test) rows spread evenly over ``count`` random plates (``kind``
    "plane") or fixed points (``"point"``) that the true ``chain`` reaches with the
    ``probe`` (3,) (tip link frame, m); ``sigma_m``: the probe's noise (m, along the
    plate's normal or per axis of the point); ``comment`` heads the cell YAML."""
    split_counts = [(spread_counts(c, count), s) for c, s in zip(counts, ("train", "test"))]
    pieces: list[tuple[Contacts, str]]
    if kind == "plane":
        plates = random_plates(chain, probe, count, rng, size=plate_size, margin=margin)
        ids = tuple(plate.id for plate in plates)
        pieces = [
            (plane_contacts(chain, probe, plates, c, rng, margin=margin, sigma_m=sigma_m), s)
            for c, s in split_counts
            if c.sum()
        ]
        cells = format_cells(plates=plates, probe=probe, comment=comment)
    else:
        points = random_points(chain, probe, count, rng, margin=margin)
        ids = tuple(f"P{k + 1}" for k in range(count))
        pieces = [
            (
                point_contacts(
                    chain, probe, points, c, rng, margin=margin, sigma_m=sigma_m, ids=list(ids)
                ),
                s,
            )
            for c, s in split_counts
            if c.sum()
        ]
        cells = format_cells(points=points, point_ids=ids, probe=probe, comment=comment)
    return ContactSession(
        ids,
        np.concatenate([c.q for c, _ in pieces]),
        np.concatenate([np.full(len(c.q), s) for c, s in pieces]),
        np.concatenate([c.contact for c, _ in pieces]),
        cells,
    )
