"""Held-out accuracy of plane contact and fixed-point data beside tracker positions of the
same configurations (PUMA 560, perturbed, Gaussian noise), through ``calibrate``.

Each kind measures the same true probe point on the tip link: planes by its distance to
the plate (noise along the normal), points by its offset from the fixed point (noise per
coordinate), the tracker by its position (noise per coordinate). The held-out error is
the mean 3-D distance between the calibrated and the true probe point over 500 random
configurations after the best similarity alignment (contact data see neither the base
nor, without --known-length, the scale; the tracker's base is fitted, so the alignment
only removes that). Usage: ``python scripts/contact_accuracy.py [--seeds 5] [--noise-mm
0.05]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.test_contact import NORMALS, PROBE, plane_rows, point_rows, probe_points  # noqa: E402
from urdfcal.calibrate import calibrate  # noqa: E402
from urdfcal.chain import load_chain  # noqa: E402
from urdfcal.cpc import CpcModel  # noqa: E402
from urdfcal.measurements import Measurements  # noqa: E402
from urdfcal.simulate import perturb_robot, random_configs  # noqa: E402


def similarity_error(fitted: np.ndarray, true: np.ndarray) -> float:
    """Mean distance (m) after the best similarity (Umeyama) mapping fitted onto true."""
    a, b = fitted - fitted.mean(axis=0), true - true.mean(axis=0)
    U, S, Vt = np.linalg.svd(b.T @ a)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / np.sum(a**2)
    return float(np.mean(np.linalg.norm(s * a @ R.T - b, axis=1)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--noise-mm", type=float, default=0.05)
    parser.add_argument("--rows", type=int, default=16, help="rows per plane (points: 4/5)")
    args = parser.parse_args()
    chain = load_chain(ROOT / "sample_robots" / "puma560.urdf", tip="tool0")
    sigma = args.noise_mm / 1000.0
    normals = NORMALS / np.linalg.norm(NORMALS, axis=1)[:, None]
    errors: dict[str, list[float]] = {"plane": [], "point": [], "tracker (plane rows)": []}
    for seed in range(args.seeds):
        rng = np.random.default_rng(seed)
        true = CpcModel.from_chain(perturb_robot(chain, rng).chain)
        held = random_configs(chain, 500, np.random.default_rng(1000 + seed))
        truth = probe_points(true, held, PROBE)
        q, contact, _ = plane_rows(true, chain, PROBE, normals, args.rows, rng, noise_m=sigma)
        planes = Measurements.of_rows(
            chain.joints, q, contact=contact, contact_ids=tuple("abcde"), contact_kind="plane"
        )
        tracked = probe_points(true, q, PROBE) + rng.normal(0.0, sigma, (len(q), 3))
        tracker = Measurements.of_rows(chain.joints, q, points=tracked[:, None], target_ids=("1",))
        qp, cp, _ = point_rows(true, chain, PROBE, 4, args.rows * 5 // 4, rng)
        points = Measurements.of_rows(
            chain.joints, qp, contact=cp, contact_ids=tuple("abcd"), contact_kind="point"
        )
        offsets = rng.normal(0.0, sigma, (len(qp), 3))  # the probe's positioning error
        for label, data in (("plane", planes), ("tracker (plane rows)", tracker)):
            cal = calibrate(chain, data, model="full", compliance="off")
            probe = cal.targets.probe if label == "plane" else cal.targets[0]
            errors[label].append(similarity_error(probe_points(cal.model, held, probe), truth))
        noisy = _with_point_noise(chain, points, true, offsets)
        cal = calibrate(chain, noisy, model="full", compliance="off")
        errors["point"].append(
            similarity_error(probe_points(cal.model, held, cal.targets.probe), truth)
        )
    rows = len(planes.q)
    print(
        f"PUMA 560, {args.seeds} seeds, {args.noise_mm} mm noise, {rows} plane rows, "
        f"{len(points.q)} point rows; held-out mean error after the best similarity (mm):"
    )
    for label, values in errors.items():
        print(f"  {label:<22} {1000 * np.mean(values):.4f} ± {1000 * np.std(values):.4f}")


def _with_point_noise(chain, points: Measurements, true: CpcModel, offsets: np.ndarray):
    """The point rows with the noise in the joints: each row's configuration re-solved so
    that the probe sits ``offsets`` (N, 3) m away from its point (Newton on joints 1-3)."""
    q = points.q.copy()
    target = probe_points(true, q, PROBE) + offsets
    for _ in range(8):
        for r in range(len(q)):
            trial = np.tile(q[r], (7, 1))
            for a in range(3):
                trial[1 + 2 * a, a] += 1e-6
                trial[2 + 2 * a, a] -= 1e-6
            p = probe_points(true, trial, PROBE)
            J = np.stack([(p[1 + 2 * a] - p[2 + 2 * a]) / 2e-6 for a in range(3)], axis=1)
            q[r, :3] -= np.linalg.solve(J, p[0] - target[r])
    return Measurements.of_rows(
        chain.joints,
        q,
        contact=points.contact,
        contact_ids=points.contact_ids,
        contact_kind="point",
    )


if __name__ == "__main__":
    main()
