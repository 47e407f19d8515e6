"""How close an observer fit (issue 20: the head camera of the mobile manipulator sample
watching the target on its gripper) comes to the least-squares efficiency limit.

As ``scripts/efficiency.py`` computes it: per noise level (θ on the Z-Y-Z Euler angles, τ
on each position coordinate, uniform U[±θ], U[±τ]) and seed, a perturbed true robot
(:func:`urdfcal.simulate.path_truth.perturb_path`: every joint origin on both paths), ROWS
random train configurations and HELD_OUT held-out ones, rows observer_T_tip in the camera
frame. Printed: the mean held-out 3-D error (mm) of the target position in the camera frame
of

  (b) ``urdfcal.fit_observer`` (the default fit, through the composite chain),
  (d) the reference of scripts/efficiency.py: a generic least-squares fit with 6 redundant
      parameters per transform, started from the TRUE composite chain and weighted with the
      TRUE noise stds,

and the ratio (b)/(d) (≤ 1.05 is "within 5 % of the efficiency limit").
Run: ``python scripts/observer_efficiency.py [--seeds 10]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from efficiency import held_out_error, reference_fit  # noqa: E402

from urdfcal import FitOptions  # noqa: E402
from urdfcal.data.measurements import Measurements  # noqa: E402
from urdfcal.model.cpc import CpcModel  # noqa: E402
from urdfcal.observing import fit_observer, load_observer_robot  # noqa: E402
from urdfcal.simulate.path_truth import perturb_path  # noqa: E402
from urdfcal.simulate.truth import add_pose_noise, random_configs  # noqa: E402

URDF = ROOT / "sample_robots" / "mobile_manipulator.urdf"
OBSERVER, TIP = "head_camera_optical_frame", "target_link"
#: (θ deg, τ mm): two of the paper's noise levels.
LEVELS = ((0.05, 0.1), (0.05, 0.5))
ROWS, HELD_OUT = 80, 32


def run(seeds: int) -> list[tuple]:
    robot = load_observer_robot(URDF, OBSERVER, TIP)
    chain = robot.chain
    rows = []
    for theta, tau in LEVELS:
        errors = []
        for seed in range(seeds):
            rng = np.random.default_rng(seed)
            truth = perturb_path(chain, rng)
            true = CpcModel.from_chain(truth.chain)
            q = random_configs(chain, ROWS, rng)
            q_test = random_configs(chain, HELD_OUT, rng)
            measured = add_pose_noise(true.fk(q), rng, theta, tau)
            data = Measurements.of_rows(chain.joints, q, poses=measured)
            fitted = fit_observer(robot, data, FitOptions()).calibration.model
            reference = reference_fit(
                true, q, measured, tau / 1000.0 / np.sqrt(3), np.deg2rad(theta) / np.sqrt(3)
            )
            errors.append([held_out_error(m, true, q_test) for m in (fitted, reference)])
        mean = np.mean(errors, axis=0) * 1000.0
        rows.append((theta, tau, *mean, mean[0] / mean[1]))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="seeds per level (default 10)")
    args = parser.parse_args(argv)
    start = time.time()
    print(
        f"mean held-out 3-D target position error in the camera frame (mm), {ROWS} random "
        f"train poses, {HELD_OUT} held-out poses, {args.seeds} seeds"
    )
    print("{:>6} {:>5} {:>12} {:>9} {:>6}".format("θ deg", "τ mm", "(b) urdfcal", "(d) ref", "b/d"))
    for row in run(args.seeds):
        print("{:>6.2f} {:>5.1f} {:>12.4f} {:>9.4f} {:>6.3f}".format(*row))
    print(f"({time.time() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
