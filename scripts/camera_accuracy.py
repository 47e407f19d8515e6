"""Accuracy of eye-in-hand camera calibration beside tracker data with as many rows.

For each seed: a perturbed "true" robot (as ``urdfcal simulate``), and

  (a) camera: a camera fixed to the tip at an unknown mount sees a marker fixed in the
      cell, in N random configurations where the marker is in view (``simulate --kind
      camera``'s view); Gaussian noise in the camera frame, σ x, y, z (mm) and a rotation
      noise σ_r per component; fitted as ``fit --pose-of world-in-tip --measured-frame
      estimate`` does (``calibrate``, default model selection, per-axis stds estimated);
  (b) the same camera rows with isotropic weighting: one fixed std for x, y and z (their
      RMS), the orientation std estimated;
  (c) a tracker measuring the tip pose in N random configurations with the paper's level-2
      noise (U[±0.05°] on each Z-Y-Z Euler angle, U[±0.1 mm] per coordinate), fitted by
      the default ``fit``.

Printed: the mean (± std over seeds) 3-D position error of the measured frame (the camera,
or the tracked tip) in its measurement frame (the marker, or the tracker's) against the
truth, over 1000 random configurations anywhere in the joint limits, in mm; and the
camera's estimated per-axis stds. Run:
``python scripts/camera_accuracy.py [--seeds 10] [--rows 42 100] [--robot puma560]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from urdfcal.data.measurements import Measurements  # noqa: E402
from urdfcal.identify.calibrate import calibrate  # noqa: E402
from urdfcal.model.spatial import invert_transforms  # noqa: E402
from urdfcal.robot.chain import load_chain  # noqa: E402
from urdfcal.simulate.camera import (  # noqa: E402
    View,
    add_camera_noise,
    configurations_in_view,
    place_marker,
    random_mount,
)
from urdfcal.simulate.truth import add_pose_noise, perturb_robot, random_configs  # noqa: E402

#: Camera noise: σ x, y, z (mm) in the camera frame, σ per rotation component (deg).
CAMERA_MM = (0.1, 0.1, 1.0)
CAMERA_DEG = 0.05
#: The tracker: the paper's level 2 (U[±θ] deg, U[±τ] mm).
TRACKER = (0.05, 0.1)
HELD_OUT = 1000


def one_seed(chain, seed: int, rows: int) -> dict[str, float]:
    """Held-out mean position errors (mm) of (a), (b), (c) and the estimated stds."""
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    view = View()
    mount = random_mount(rng, 0.08, 20.0)

    def base_T_camera(q: np.ndarray) -> np.ndarray:
        return truth.chain.fk(q) @ mount

    marker = place_marker(base_T_camera(random_configs(chain, 1, rng))[0], rng, view)
    draw = lambda k: random_configs(chain, k, rng)  # noqa: E731
    marker_T_base = invert_transforms(marker)
    seen_at = lambda q: invert_transforms(marker_T_base @ base_T_camera(q))  # noqa: E731
    q = configurations_in_view(draw, seen_at, rows, view)
    seen = seen_at(q)
    noisy = invert_transforms(add_camera_noise(seen, rng, CAMERA_MM, CAMERA_DEG))
    camera = Measurements.of_rows(chain.joints, q, poses=noisy, pose_of="world-in-tip")
    q_test = random_configs(chain, HELD_OUT, rng)
    camera_truth = marker_T_base @ base_T_camera(q_test)

    def error(model, expected) -> float:
        return 1000.0 * float(
            np.mean(np.linalg.norm(model.fk(q_test)[:, :3, 3] - expected[:, :3, 3], axis=1))
        )

    out = {}
    fitted = calibrate(chain, camera, measured_frame="estimate")
    out["camera"] = error(fitted.model, camera_truth)
    out["sigma"] = fitted.refinement.sigma_mm_camera
    rms = float(np.sqrt(np.mean(np.square(CAMERA_MM))))
    flat = calibrate(chain, camera, measured_frame="estimate", sigma_mm=(rms, rms, rms))
    out["isotropic"] = error(flat.model, camera_truth)
    q_tracker = random_configs(chain, rows, rng)
    tip = truth.world_T_base @ truth.chain.fk(q_tracker)
    tracker = Measurements.of_rows(
        chain.joints, q_tracker, poses=add_pose_noise(tip, rng, *TRACKER)
    )
    out["tracker"] = error(
        calibrate(chain, tracker).model, truth.world_T_base @ truth.chain.fk(q_test)
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--rows", type=int, nargs="+", default=[42, 100])
    parser.add_argument("--robot", default="puma560")
    args = parser.parse_args()
    chain = load_chain(ROOT / "sample_robots" / f"{args.robot}.urdf", tip="tool0")
    print(
        f"{args.robot}: camera σ x, y, z = {', '.join(map(str, CAMERA_MM))} mm, "
        f"{CAMERA_DEG} deg; tracker U[±{TRACKER[0]} deg], U[±{TRACKER[1]} mm]; "
        f"{args.seeds} seeds; held-out mean 3-D position error, mm"
    )
    print(
        "| rows | (a) camera, per-axis σ | (b) camera, isotropic σ | (c) tracker | σ x, y, z (a) |"
    )
    print("|---:|---:|---:|---:|---|")
    for rows in args.rows:
        runs = [one_seed(chain, seed, rows) for seed in range(args.seeds)]

        def cell(key: str, runs: list[dict] = runs) -> str:
            v = np.array([r[key] for r in runs])
            return f"{v.mean():.3f} ± {v.std():.3f}"

        sigma = np.mean([r["sigma"] for r in runs], axis=0)
        print(
            f"| {rows} | {cell('camera')} | {cell('isotropic')} | {cell('tracker')} | "
            + ", ".join(f"{s:.3f}" for s in sigma)
            + " |"
        )


if __name__ == "__main__":
    main()
