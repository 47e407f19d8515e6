"""Predicted against achieved accuracy of `urdfcal plan --observer` with several `--tip`:
the head camera of `tests/fixtures/dual_arm_head.urdf` watching the target on each tool.

A D-optimal plan (`--random 40`) over both tips of configurations whose target is in the
camera's view (`--fov-deg 60,45 --range-m 0.3,1.5 --facing-deg 80`; each candidate's head
aimed at its target, :mod:`urdfcal.design.aim`): the predicted mean 3-D target error per
tip in the camera frame after calibration (σ = 0.1 mm per coordinate, 0.05° per
orientation component); then, over seeds, a perturbed true tree
(:func:`urdfcal.simulate.tree_truth.perturb_tree`: every origin on both paths) measured at
the planned rows with Gaussian noise of those stds, calibrated by `urdfcal.fit_tree`, and
its mean error against the truth on 1000 in-view configurations per tip drawn as the
prediction draws them. With ``--avoid-collisions``: the same on
`tests/fixtures/dual_arm_head_collision.urdf` standing on the floor z = 0, every row and
test configuration a whole-robot configuration free of collisions (both arms, the head;
:mod:`urdfcal.design.tree_collision`), the rows fitted with every joint filled in. With
``--sigma-mm X,Y,Z``: the noise std per axis of the camera frame (mm), planned with and
fitted with (the fit's stds given, not estimated); ``--plan-one-std`` plans with one std,
the three's RMS, instead (the fit still per axis).

    python scripts/observer_tree_plan_accuracy.py [--seeds 10] [--avoid-collisions]
        [--sigma-mm X,Y,Z [--plan-one-std]]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from urdfcal import fit_tree, load_tree_robot, plan_tree  # noqa: E402
from urdfcal.data.measurements import Measurements  # noqa: E402
from urdfcal.data.tree_data import TreeData  # noqa: E402
from urdfcal.design.aim import observer_sampler  # noqa: E402
from urdfcal.design.collision import Cell  # noqa: E402
from urdfcal.design.free_poses import free_configs  # noqa: E402
from urdfcal.design.tree_collision import load_tree_collision_model, tree_sampler  # noqa: E402
from urdfcal.design.view import FieldOfView  # noqa: E402
from urdfcal.simulate.camera import add_camera_noise  # noqa: E402
from urdfcal.simulate.tree_truth import perturb_tree  # noqa: E402

URDF = ROOT / "tests" / "fixtures" / "dual_arm_head.urdf"
COLLISION_URDF = ROOT / "tests" / "fixtures" / "dual_arm_head_collision.urdf"
OBSERVER, TIPS = "head_camera_optical_frame", ("left_target", "right_target")
SIGMA_MM, SIGMA_DEG = 0.1, 0.05
FOV, RANGE, FACING = (60.0, 45.0), (0.3, 1.5), 80.0


def achieved(tree, plan, seed: int, tests: list[np.ndarray], axes=None) -> list[float]:
    """Per tip, the mean 3-D target error (mm) in the camera frame of a fit from the
    planned rows measured on a true tree drawn with ``seed`` (``axes``: the noise std of
    x, y, z of the camera frame, mm, given to the fit; else SIGMA_MM, estimated)."""
    rng = np.random.default_rng(1000 + seed)
    truth = perturb_tree(tree, rng)
    poses = truth.rows_T_tip(plan.q, plan.tip)
    noisy = add_camera_noise(poses, rng, axes or (SIGMA_MM,) * 3, SIGMA_DEG)
    data = Measurements.of_rows(tree.joints, plan.q, poses=noisy, path="<plan>")
    given = {} if axes is None else {"sigma_mm": axes, "sigma_deg": SIGMA_DEG}
    models = fit_tree(tree, TreeData(data, plan.tip), **given).fit.models
    out = []
    for k, q in enumerate(tests):
        expected = truth.world_T_tip(k, q)[:, :3, 3]
        out.append(float(np.mean(np.linalg.norm(models[k].fk(q)[:, :3, 3] - expected, axis=1))))
    return [1000.0 * e for e in out]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--avoid-collisions", action="store_true")
    parser.add_argument("--sigma-mm", type=lambda t: tuple(float(v) for v in t.split(",")))
    parser.add_argument("--plan-one-std", action="store_true")
    args = parser.parse_args()
    axes = args.sigma_mm
    planned = SIGMA_MM if axes is None else axes
    if axes is not None and args.plan_one_std:
        planned = float(np.sqrt(np.mean(np.square(axes))))
    urdf = COLLISION_URDF if args.avoid_collisions else URDF
    tree = load_tree_robot(urdf, None, TIPS, observer=OBSERVER)
    collision = None
    if args.avoid_collisions:
        collision = load_tree_collision_model(tree, cell=Cell(floor=0.0))
    rng = np.random.default_rng(0)
    plan = plan_tree(
        tree,
        40,
        rng,
        sigma_mm=planned,
        sigma_deg=SIGMA_DEG,
        fov_deg=FOV,
        range_m=RANGE,
        facing_deg=FACING,
        collision=collision,
    )
    view = FieldOfView(FOV, RANGE, FACING)
    if collision is None:
        tests = [free_configs(c, 1000, rng, 0.05, observer_sampler(c, view))[0] for c in tree.paths]
    else:
        tests = [
            free_configs(c, 1000, rng, 0.05, tree_sampler(tree, k, collision, view))[0][
                :, tree.columns(k)
            ]
            for k, c in enumerate(tree.paths)
        ]
    errors = np.array([achieved(tree, plan, seed, tests, axes) for seed in range(args.seeds)])
    if axes is None:
        print(f"σ = {SIGMA_MM} mm / {SIGMA_DEG}°, {args.seeds} seeds: mean 3-D target error (mm)")
    else:
        stds = ", ".join(f"{v:g}" for v in np.ravel(planned))
        print(
            f"σ x, y, z = {', '.join(f'{v:g}' for v in axes)} mm / {SIGMA_DEG}°, planned with "
            f"{stds} mm, {args.seeds} seeds: mean 3-D target error (mm)"
        )
    print(f"{'tip':<14} {'rows':>5} {'predicted':>10} {'achieved':>16} {'ratio':>6}")
    for k, tip in enumerate(TIPS):
        predicted = plan.accuracy[tip].mean_mm
        mean = errors[:, k].mean()
        print(
            f"{tip:<14} {int(np.sum(plan.tip == k)):>5} {predicted:>10.3f} "
            f"{mean:>9.3f} ± {errors[:, k].std():.3f} {mean / predicted:>6.2f}"
        )


if __name__ == "__main__":
    main()
