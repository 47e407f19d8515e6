"""How close a fit of several tips comes to the best achievable accuracy, as
``scripts/efficiency.py`` measures it for one chain.

For each noise level (θ on the Z-Y-Z Euler angles, τ on each position coordinate,
uniform U[±θ], U[±τ]) and seed: a perturbed "true" two-arm robot on a shared torso
(``tests/fixtures/dual_arm.urdf``), ROWS random poses split between the two tips, HELD_OUT
random held-out configurations of each chain. Printed: the mean held-out 3-D tip position
error over both tips of

  (b) the tree fit (``urdfcal fit --tip left_tool --tip right_tool``: registration, least
      squares with estimated noise stds),
  (d) the reference: a generic least-squares fit with 6 redundant parameters per transform
      (the base, each shared trunk link once, each branch's links; finite differences),
      started from the TRUE parameters and weighted with the TRUE noise stds (U[±a] has
      std a/√3),

and the ratio (b)/(d). Run: ``python scripts/tree_efficiency.py [--seeds 10]``.

``--layout observer``: the same robot with a pan/tilt head on the lift
(``tests/fixtures/dual_arm_head.urdf``) whose camera (``head_camera_optical_frame``, the
measurement frame) sees a target on each tool (``urdfcal fit --observer
head_camera_optical_frame --tip left_target --tip right_target``): every origin on both
observer → tip paths perturbed, the head's reversed joints and the torso yaw shared; the
rows in view of the camera (``simulate``'s default view), the held-out configurations
random (not only in view); the errors are the targets' in the camera frame.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import scipy.optimize

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from scripts.efficiency import LEVELS, with_twists  # noqa: E402
from urdfcal import fit_tree, simulate_tree  # noqa: E402
from urdfcal.identify.tree_layout import tree_models  # noqa: E402
from urdfcal.model.spatial import rotvecs_from_rotations  # noqa: E402
from urdfcal.robot.observer_tree import load_observer_tree  # noqa: E402
from urdfcal.robot.tree import load_tree  # noqa: E402
from urdfcal.simulate.truth import random_configs  # noqa: E402

URDF = ROOT / "tests" / "fixtures" / "dual_arm.urdf"
TIPS = ("left_tool", "right_tool")
#: --layout observer: the head camera watching a target on each tool.
OBSERVER_URDF = ROOT / "tests" / "fixtures" / "dual_arm_head.urdf"
OBSERVER = "head_camera_optical_frame"
OBSERVER_TIPS = ("left_target", "right_target")
ROWS = 80
HELD_OUT = 32


def tree_twists(tree, models, x: np.ndarray) -> list:
    """Every chain's model with each transform right-multiplied by E(rotvec, t): x holds
    6 numbers for B and each shared trunk link once, then 6 per branch transform."""
    m = tree.trunk
    shared = 6 * m  # B and V1 … V(m−1)
    out, start = [], shared
    for model in models:
        own = 6 * (model.n - m + 1)
        both = np.concatenate([x[:shared], x[start : start + own]])
        out.append(with_twists(model, both))
        start += own
    return out


def reference_fit(tree, true_models, data, sigma_m: float, sigma_rad: float) -> list:
    """(d): weighted least squares over 6 redundant parameters per transform, from the truth."""
    size = 6 * tree.trunk + sum(6 * (mod.n - tree.trunk + 1) for mod in true_models)

    def residuals(x):
        parts = []
        for model, d in zip(tree_twists(tree, true_models, x), data, strict=True):
            T = model.fk(d.q)
            parts.append(((T[:, :3, 3] - d.poses[:, :3, 3]) / sigma_m).ravel())
            turn = rotvecs_from_rotations(T[:, :3, :3] @ np.swapaxes(d.poses[:, :3, :3], 1, 2))
            parts.append((turn / sigma_rad).ravel())
        return np.concatenate(parts)

    x = scipy.optimize.least_squares(residuals, np.zeros(size), method="trf").x
    return tree_twists(tree, true_models, x)


def held_out_error(models, true_models, tests) -> float:
    """Mean 3-D tip position error (m) over both tips' held-out configurations."""
    errors = [
        np.linalg.norm(model.fk(q)[:, :3, 3] - true.fk(q)[:, :3, 3], axis=1)
        for model, true, q in zip(models, true_models, tests, strict=True)
    ]
    return float(np.mean(np.concatenate(errors)))


def load(layout: str):
    """The tree of ``--layout``: two arms below the root, or seen by the head camera."""
    if layout == "observer":
        return load_observer_tree(str(OBSERVER_URDF), OBSERVER, OBSERVER_TIPS)
    return load_tree(str(URDF), None, TIPS)


def run(seeds: int, layout: str = "dual_arm") -> list[tuple]:
    tree = load(layout)
    rows = []
    for theta, tau in LEVELS:
        errors = []
        for seed in range(seeds):
            sim = simulate_tree(tree, rows=ROWS, test=0, seed=seed, noise_mm=tau, noise_deg=theta)
            truth = sim.truth
            true_models = tree_models(truth.tree, truth.world_T_base)
            train = [sim.measured.of_tip(tree, k) for k in range(len(tree.tips))]
            rng = np.random.default_rng(1000 + seed)
            tests = [random_configs(chain, HELD_OUT, rng) for chain in tree.chains]
            fitted = fit_tree(tree, sim.measured).fit.models
            reference = reference_fit(
                tree, true_models, train, tau / 1000.0 / np.sqrt(3), np.deg2rad(theta) / np.sqrt(3)
            )
            errors.append([held_out_error(m, true_models, tests) for m in (fitted, reference)])
        mean = np.mean(errors, axis=0) * 1000.0
        rows.append((theta, tau, *mean, mean[0] / mean[1]))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="seeds per level (default 10)")
    parser.add_argument("--layout", choices=("dual_arm", "observer"), default="dual_arm")
    args = parser.parse_args(argv)
    start = time.time()
    tree = load(args.layout)
    where = f" seen by {tree.base}" if args.layout == "observer" else ""
    print(
        f"{tree.document.path.stem} ({', '.join(tree.tips)}{where}): mean held-out 3-D "
        f"position error (mm), {ROWS} poses "
        f"split between the tips, {HELD_OUT} held-out poses per tip, {args.seeds} seeds"
    )
    print("{:>6} {:>5} {:>11} {:>9} {:>6}".format("θ deg", "τ mm", "(b) tree", "(d) ref", "b/d"))
    for row in run(args.seeds, args.layout):
        print("{:>6.2f} {:>5.1f} {:>11.4f} {:>9.4f} {:>6.3f}".format(*row))
    print(f"({time.time() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
