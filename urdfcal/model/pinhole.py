"""A pinhole camera with OpenCV's radial-tangential ("plumb_bob") distortion.

Frames and units: points are in the camera frame (m; x right, y down, z along the optical
axis, OpenCV's convention); pixels (u, v) have x right, y down and the centre of the
top-left pixel at (0, 0). With x' = X/Z, y' = Y/Z, r² = x'² + y'²::

    radial = 1 + k1 r² + k2 r⁴ + k3 r⁶
    x'' = x' radial + 2 p1 x'y' + p2 (r² + 2x'²)
    y'' = y' radial + p1 (r² + 2y'²) + 2 p2 x'y'
    u = fx x'' + cx,  v = fy y'' + cy

which is what ``cv2.projectPoints`` computes for five distortion coefficients (k1, k2, p1,
p2, k3). The intrinsics vector is (fx, fy, cx, cy, k1, k2, p1, p2, k3) (pixels; the
distortion coefficients are unitless).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The names of the intrinsics vector's entries, in order.
INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True)
class CameraIntrinsics:
    """A camera's image size (pixels) and intrinsics vector (see :data:`INTRINSIC_NAMES`)."""

    width: int
    height: int
    values: np.ndarray  # (9,) fx, fy, cx, cy (pixels), k1, k2, p1, p2, k3

    @property
    def matrix(self) -> np.ndarray:
        """The camera matrix K (3, 3), pixels."""
        fx, fy, cx, cy = self.values[:4]
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        """(5,) k1, k2, p1, p2, k3 (OpenCV's order)."""
        return np.asarray(self.values[4:], dtype=float)

    @classmethod
    def from_matrix(
        cls, width: int, height: int, K: np.ndarray, distortion: np.ndarray
    ) -> CameraIntrinsics:
        """From a camera matrix K (3, 3) and up to 5 distortion coefficients (missing: 0)."""
        K = np.asarray(K, dtype=float)
        d = np.zeros(5)
        given = np.asarray(distortion, dtype=float).ravel()[:5]
        d[: len(given)] = given
        return cls(int(width), int(height), np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d]))

    def with_values(self, values: np.ndarray) -> CameraIntrinsics:
        """The same image size with another intrinsics vector."""
        return CameraIntrinsics(self.width, self.height, np.asarray(values, dtype=float))


@dataclass(frozen=True)
class Projection:
    """Pixels of points and, when asked, their derivatives: ``uv`` (S, 2);
    ``d_point`` (S, 2, 3) with respect to the camera-frame point (pixels/m);
    ``d_intrinsics`` (S, 2, 9) with respect to the intrinsics vector."""

    uv: np.ndarray
    d_point: np.ndarray | None = None
    d_intrinsics: np.ndarray | None = None


def project(points: np.ndarray, values: np.ndarray, jacobians: bool = False) -> Projection:
    """Project camera-frame points (S, 3), m, with the intrinsics vector ``values`` (9,).

    Points at or behind the camera (Z ≤ 0) give NaN pixels (the caller decides what that
    means: ``cv2.projectPoints`` would project them through the mirror)."""
    P = np.asarray(points, dtype=float)
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = np.asarray(values, dtype=float)
    Z = np.where(P[:, 2] > 0.0, P[:, 2], np.nan)
    x, y = P[:, 0] / Z, P[:, 1] / Z
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xy = x * y
    xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
    uv = np.stack([fx * xd + cx, fy * yd + cy], axis=1)
    if not jacobians:
        return Projection(uv)
    dradial = 2.0 * (k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2))  # d radial / d r², times 2
    # d(x'', y'') / d(x', y')
    a = radial + x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
    b = x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
    d = radial + y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
    D = np.empty((len(P), 2, 2))
    D[:, 0, 0], D[:, 0, 1] = fx * a, fx * b
    D[:, 1, 0], D[:, 1, 1] = fy * b, fy * d
    # d(x', y') / d(X, Y, Z)
    N = np.zeros((len(P), 2, 3))
    N[:, 0, 0] = N[:, 1, 1] = 1.0 / Z
    N[:, 0, 2], N[:, 1, 2] = -x / Z, -y / Z
    d_point = D @ N
    r4 = r2 * r2
    d_intr = np.zeros((len(P), 2, 9))
    d_intr[:, 0, 0], d_intr[:, 1, 1] = xd, yd
    d_intr[:, 0, 2] = d_intr[:, 1, 3] = 1.0
    for k, power in ((4, r2), (5, r4), (8, r4 * r2)):
        d_intr[:, 0, k], d_intr[:, 1, k] = fx * x * power, fy * y * power
    d_intr[:, 0, 6], d_intr[:, 1, 6] = fx * 2.0 * xy, fy * (r2 + 2.0 * y * y)
    d_intr[:, 0, 7], d_intr[:, 1, 7] = fx * (r2 + 2.0 * x * x), fy * 2.0 * xy
    return Projection(uv, d_point, d_intr)


def in_image(uv: np.ndarray, width: int, height: int, margin: float = 0.0) -> np.ndarray:
    """(S,) bool: pixels inside the image (finite, at least ``margin`` pixels from its edges;
    the image spans -0.5 … width-0.5 and -0.5 … height-0.5)."""
    u, v = uv[:, 0], uv[:, 1]
    with np.errstate(invalid="ignore"):
        return (
            (u >= margin - 0.5)
            & (u <= width - 0.5 - margin)
            & (v >= margin - 0.5)
            & (v <= height - 0.5 - margin)
        )
