"""Sub-pixel ArUco marker corners from the marker's four edges.

``cornerSubPix`` is made for saddle points (chessboard corners); at the outer corner of a
black square it is biased by a few tenths of a pixel along the diagonal. Here each side of
a detected marker is found where the grey level crosses halfway between the black border
and the white outside (the middle of a blurred step, whatever the blur), at many points
along the side's middle 70 %; a line through them is fitted (total least squares) and each
corner is the intersection of its two sides' lines. Pixels: x right, y down.
"""

from __future__ import annotations

import numpy as np

from urdfcal.data.cv import cv2

#: Step (px) of the grey-level profiles across an edge, the largest correction accepted,
#: and the side length (px) from which a side is fitted as curved (quadratic), not straight.
PROFILE_STEP_PX = 0.1
MAX_SHIFT_PX = 2.0
CURVED_SIDE_PX = 60.0


def refine_marker(image: np.ndarray, quad: np.ndarray, bits: int) -> np.ndarray:
    """The corners (4, 2) of the marker ``quad`` (4, 2; OpenCV's order, clockwise on the
    image) of a ``bits`` x ``bits`` dictionary, refined from its edges; a corner stays as
    given where its edges cannot be fitted or it would move more than MAX_SHIFT_PX."""
    grey = np.asarray(image, dtype=np.float32)
    side = np.mean(np.linalg.norm(np.roll(quad, -1, axis=0) - quad, axis=1))
    half = float(np.clip(side / (bits + 2) / 2, 1.0, 3.0))  # within the black border cell
    edges = [_edge(grey, quad[k], quad[(k + 1) % 4], half, side) for k in range(4)]
    refined = quad.astype(float).copy()
    for k in range(4):
        before, after = edges[k - 1], edges[k]
        if before is None or after is None:
            continue
        corner = _intersection(before[1], after[0])
        if corner is not None and np.linalg.norm(corner - quad[k]) <= MAX_SHIFT_PX:
            refined[k] = corner
    return refined


Line = tuple[np.ndarray, np.ndarray]  # (point, direction), px


def _edge(
    grey: np.ndarray, a: np.ndarray, b: np.ndarray, half: float, side: float
) -> tuple[Line, Line] | None:
    """The edge from corner ``a`` to ``b`` as its tangent lines (point, direction) at both
    ends: a quadratic offset from the chord (lens distortion bends the sides) fitted to the
    edge's crossings; None when too few are found."""
    cv = cv2()
    chord = b - a
    along = chord / np.linalg.norm(chord)
    outward = np.array([along[1], -along[0]])  # the marker lies to the right of a -> b
    t = np.linspace(0.15, 0.85, max(8, int(side / 2)))
    s = np.arange(-half, half + PROFILE_STEP_PX / 2, PROFILE_STEP_PX)
    points = a + t[:, None] * chord
    samples = points[:, None, :] + s[None, :, None] * outward
    profiles = cv.remap(
        grey,
        samples[..., 0].astype(np.float32),
        samples[..., 1].astype(np.float32),
        cv.INTER_LINEAR,
        borderMode=cv.BORDER_REPLICATE,
    )
    crossing = _crossings(profiles, s)
    ok = np.isfinite(crossing)
    if ok.sum() < 6:
        return None
    degree = 2 if side >= CURVED_SIDE_PX else 1  # a short side's curvature is noise
    c0, c1, c2 = [*np.polyfit(t[ok], crossing[ok], degree)[::-1], 0.0][:3]
    start = (a + c0 * outward, chord + c1 * outward)
    end = (b + (c0 + c1 + c2) * outward, chord + (c1 + 2 * c2) * outward)
    return start, end


def _crossings(profiles: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Per profile (rows: dark inside first, light outside last), the offset ``s`` where the
    grey level crosses halfway between the two; nan where the contrast is poor."""
    tail = max(2, len(s) // 5)
    dark, light = profiles[:, :tail].mean(axis=1), profiles[:, -tail:].mean(axis=1)
    contrast = light - dark
    level = profiles - ((dark + light) / 2)[:, None]
    above = level >= 0
    first = np.argmax(above, axis=1)  # the first sample past the middle
    rows = np.arange(len(profiles))
    good = (contrast > max(10.0, 0.5 * np.median(contrast))) & (first > 0) & above.any(axis=1)
    lo, hi = level[rows, first - 1], level[rows, first]
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = s[first - 1] + (s[1] - s[0]) * (-lo / (hi - lo))
    return np.where(good, crossing, np.nan)


def _intersection(first: Line, second: Line) -> np.ndarray | None:
    """The point where two (point, direction) lines meet, or None if nearly parallel."""
    (p, d), (q, e) = first, second
    d, e = d / np.linalg.norm(d), e / np.linalg.norm(e)
    matrix = np.array([d, -e]).T
    if abs(np.linalg.det(matrix)) < 1e-3:
        return None
    a, _ = np.linalg.solve(matrix, q - p)
    return p + a * d
