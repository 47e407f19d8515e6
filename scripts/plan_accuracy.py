"""Predicted against achieved accuracy of `urdfcal plan` on the PUMA 560 (or, with
`--avoid-collisions`, on `arm6_collision.urdf` standing on the floor, z = 0).

For a D-optimal plan (`--random 60`) and the paper's protocol (`--per-joint 7`): the
predicted mean 3-D tip error after calibration (σ = 0.1 mm per coordinate, 0.05° per
orientation component), then, over seeds, a perturbed true robot measured at the planned
poses with Gaussian noise of those stds, calibrated by `fit`'s pipeline, and its mean error
against the truth on 1000 random poses (collision-free ones with `--avoid-collisions`,
where both plans draw only collision-free poses, as `plan --avoid-collisions --floor 0`).

    python scripts/plan_accuracy.py [--seeds 20] [--avoid-collisions]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from urdfcal.data.measurements import Measurements
from urdfcal.design.plan import plan_d_optimal, plan_per_joint
from urdfcal.identify.calibrate import calibrate
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import add_gaussian_pose_noise, perturb_robot, random_configs

ROOT = Path(__file__).resolve().parents[1]
SIGMA_MM, SIGMA_DEG = 0.1, 0.05


def achieved(chain, q: np.ndarray, seed: int, free=None) -> float:
    rng = np.random.default_rng(1000 + seed)
    truth = perturb_robot(chain, rng)
    tip = truth.world_T_base @ truth.chain.fk(q)
    noisy = add_gaussian_pose_noise(tip, rng, sigma_mm=SIGMA_MM, sigma_deg=SIGMA_DEG)
    data = Measurements.of_rows(chain.joints, q, poses=noisy, path="<plan>")
    model = calibrate(chain, data).model
    q_test = random_configs(chain, 1000 if free is None else 3000, rng)
    q_test = q_test if free is None else q_test[free(q_test)][:1000]
    expected = (truth.world_T_base @ truth.chain.fk(q_test))[:, :3, 3]
    return float(np.mean(np.linalg.norm(model.fk(q_test)[:, :3, 3] - expected, axis=1)) * 1000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--avoid-collisions", action="store_true")
    args = parser.parse_args()
    name = "arm6_collision" if args.avoid_collisions else "puma560"
    chain = load_chain(ROOT / "sample_robots" / f"{name}.urdf", tip="tool0")
    free = None
    if args.avoid_collisions:
        from urdfcal.design.collision import Cell, load_collision_model

        free = load_collision_model(chain, cell=Cell(floor=0.0)).free
    plans = {
        "--random 60 (D-optimal)": plan_d_optimal(chain, 60, np.random.default_rng(0), free=free),
        "--per-joint 7 (protocol)": plan_per_joint(chain, 7, np.random.default_rng(0), free=free),
    }
    print(f"{name}, σ = {SIGMA_MM} mm / {SIGMA_DEG}°, {args.seeds} seeds: mean 3-D error (mm)")
    print(f"{'plan':<26} {'poses':>5} {'predicted':>10} {'achieved':>16}")
    for label, plan in plans.items():
        errors = [achieved(chain, plan.q, seed, free) for seed in range(args.seeds)]
        print(
            f"{label:<26} {len(plan.q):>5} {plan.accuracy.mean_mm:>10.3f} "
            f"{np.mean(errors):>9.3f} ± {np.std(errors):.3f}"
        )


if __name__ == "__main__":
    main()
