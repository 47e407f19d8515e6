"""Predicted against achieved accuracy of `urdfcal plan --observer` on the mobile
manipulator sample: the head camera watching the target on the gripper.

A D-optimal plan (`--random 40`) of configurations whose target is in the camera's view
(`--fov-deg 60,45 --range-m 0.3,1.2`, facing it within 60°): the predicted mean 3-D target
error in the camera frame after calibration (σ = 0.1 mm per coordinate, 0.05° per
orientation component), then, over seeds, a perturbed true robot
(:func:`urdfcal.simulate.path_truth.perturb_path`) measured at the planned poses with
Gaussian noise of those stds, calibrated by `urdfcal.fit_observer`, and its mean error
against the truth on 1000 configurations with the target in view, drawn as the plan's
prediction draws them (the head aimed at the target, :mod:`urdfcal.design.aim`). Also the
share of configurations in view: uniformly random ones against aimed ones.

    python scripts/observer_plan_accuracy.py [--seeds 10]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from urdfcal.data.measurements import Measurements
from urdfcal.design.aim import aimed_configs, observer_sampler
from urdfcal.design.free_poses import free_configs
from urdfcal.design.view import FieldOfView
from urdfcal.observing import fit_observer, load_observer_robot
from urdfcal.planning import PlanOptions, plan_poses
from urdfcal.simulate.path_truth import perturb_path
from urdfcal.simulate.truth import add_gaussian_pose_noise, random_configs

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "sample_robots" / "mobile_manipulator.urdf"
SIGMA_MM, SIGMA_DEG = 0.1, 0.05
FOV, RANGE = (60.0, 45.0), (0.3, 1.2)


def achieved(robot, q: np.ndarray, seed: int, sampler) -> float:
    """Mean 3-D target error (mm) in the camera frame of a fit from rows at q."""
    rng = np.random.default_rng(1000 + seed)
    truth = perturb_path(robot.chain, rng)
    tip = truth.chain.fk(q)
    noisy = add_gaussian_pose_noise(tip, rng, sigma_mm=SIGMA_MM, sigma_deg=SIGMA_DEG)
    data = Measurements.of_rows(robot.chain.joints, q, poses=noisy, path="<plan>")
    model = fit_observer(robot, data).calibration.model
    q_test = free_configs(robot.chain, 1000, rng, 0.05, sampler)[0]
    expected = truth.chain.fk(q_test)[:, :3, 3]
    return float(np.mean(np.linalg.norm(model.fk(q_test)[:, :3, 3] - expected, axis=1)) * 1000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    robot = load_observer_robot(URDF, "head_camera_optical_frame", "target_link")
    options = PlanOptions(random=40, fov_deg=FOV, range_m=RANGE, sigma_mm=SIGMA_MM)
    plan = plan_poses(robot, options).plan
    view = FieldOfView(FOV, RANGE)
    sampler = observer_sampler(robot.chain, view)
    errors = [achieved(robot, plan.q, seed, sampler) for seed in range(args.seeds)]
    rng = np.random.default_rng(0)
    uniform = view.sees(robot.chain.fk(random_configs(robot.chain, 20_000, rng))).mean()
    aimed = view.sees(robot.chain.fk(aimed_configs(robot.chain, view, 20_000, rng, 0.05))).mean()
    print(f"in view: {100 * uniform:.1f} % of random configurations, {100 * aimed:.1f} % aimed")
    print(f"σ = {SIGMA_MM} mm / {SIGMA_DEG}°, {args.seeds} seeds: mean 3-D error (mm)")
    print(f"{'plan':<26} {'poses':>5} {'predicted':>10} {'achieved':>16}")
    print(
        f"{'--random 40 (D-optimal)':<26} {len(plan.q):>5} {plan.accuracy.mean_mm:>10.3f} "
        f"{np.mean(errors):>9.3f} ± {np.std(errors):.3f}"
    )


if __name__ == "__main__":
    main()
