"""How close the refinement comes to the best achievable accuracy, on the paper's protocol.

For each robot and noise level (θ on the Z-Y-Z Euler angles, τ on each position coordinate,
uniform U[±θ], U[±τ]) and seed: a perturbed "true" robot, 7 poses per joint (the closed
form's protocol), 32 random held-out poses. Printed: the mean held-out 3-D tip position
error of

  (a) the closed form of Shih, Hung & Lin,
  (b) the default ``fit`` (``urdfcal.identify.calibrate.calibrate``: model selection, the
      closed form refined by least squares with estimated noise stds),
  (c) the same refinement with fixed weights 0.1 mm / 0.01°,
  (d) the reference: a generic least-squares fit with 6 redundant parameters per transform
      (finite differences), started from the TRUE parameters and weighted with the TRUE
      noise stds (U[±a] has std a/√3),

and the ratio (b)/(d). Run: ``python scripts/efficiency.py [--seeds 20] [--robots ...]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.optimize
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from urdfcal.data.measurements import Measurements  # noqa: E402
from urdfcal.identify.calibrate import calibrate  # noqa: E402
from urdfcal.identify.closed_form import identify_closed_form  # noqa: E402
from urdfcal.identify.least_squares import refine  # noqa: E402
from urdfcal.model.cpc import CpcModel  # noqa: E402
from urdfcal.model.spatial import rotvecs_from_rotations, transforms_from  # noqa: E402
from urdfcal.robot.chain import load_chain  # noqa: E402
from urdfcal.simulate.truth import (  # noqa: E402
    add_pose_noise,
    perturb_robot,
    protocol_configs,
    random_configs,
)

#: (θ deg, τ mm): the paper's three noise levels.
LEVELS = ((0.01, 0.1), (0.05, 0.1), (0.05, 0.5))
ROBOTS = ("puma560", "scara", "mixed_chain")
POSES_PER_JOINT = 7
HELD_OUT = 32


@dataclass(frozen=True)
class Poses:
    """Measured rows as refine() reads them."""

    q: np.ndarray
    poses: np.ndarray
    points: None = None
    tip_point: bool = False
    lines: np.ndarray | None = None


def with_twists(model: CpcModel, x: np.ndarray) -> CpcModel:
    """The model with every transform (B and each Vi) right-multiplied by E(rotvec, t),
    x (6(n+1),): the redundant parameterisation of the reference fit."""
    E = transforms_from(
        Rotation.from_rotvec(x.reshape(-1, 6)[:, :3]).as_matrix(), x.reshape(-1, 6)[:, 3:]
    )
    return replace(model, world_T_joint1=model.world_T_joint1 @ E[0], links=model.links @ E[1:])


def reference_fit(true: CpcModel, q, measured, sigma_m: float, sigma_rad: float) -> CpcModel:
    """(d): weighted least squares over 6 redundant parameters per transform, from the truth."""

    def residuals(x):
        T = with_twists(true, x).fk(q)
        position = (T[:, :3, 3] - measured[:, :3, 3]) / sigma_m
        rotation = rotvecs_from_rotations(T[:, :3, :3] @ np.swapaxes(measured[:, :3, :3], 1, 2))
        return np.concatenate([position.ravel(), (rotation / sigma_rad).ravel()])

    x = scipy.optimize.least_squares(residuals, np.zeros(6 * (true.n + 1)), method="trf").x
    return with_twists(true, x)


def held_out_error(model: CpcModel, true: CpcModel, q: np.ndarray) -> float:
    """Mean 3-D tip position error (m) at configurations q."""
    return float(np.mean(np.linalg.norm(model.fk(q)[:, :3, 3] - true.fk(q)[:, :3, 3], axis=1)))


def run(robot: str, seeds: int) -> list[tuple]:
    chain = load_chain(ROOT / "sample_robots" / f"{robot}.urdf", tip="tool0")
    nominal = CpcModel.from_chain(chain)
    rows = []
    for theta, tau in LEVELS:
        errors = []
        for seed in range(seeds):
            rng = np.random.default_rng(seed)
            true_robot = perturb_robot(chain, rng)
            true = CpcModel.from_chain(true_robot.chain, true_robot.world_T_base)
            q = protocol_configs(chain, POSES_PER_JOINT, rng)
            q_test = random_configs(chain, HELD_OUT, rng)
            measured = add_pose_noise(true.fk(q), rng, theta, tau)
            data = Poses(q, measured, lines=np.arange(len(q)) + 2)
            closed = identify_closed_form(nominal, q, measured).model
            # (b): the default `fit` (model selection, closed form, least squares)
            estimated = calibrate(chain, Measurements.of_rows(chain.joints, q, poses=measured))
            fixed = refine(closed, data, sigma_mm=0.1, sigma_deg=0.01)
            reference = reference_fit(
                true, q, measured, tau / 1000.0 / np.sqrt(3), np.deg2rad(theta) / np.sqrt(3)
            )
            if not (estimated.refinement.converged and fixed.converged):
                print(f"  {robot} seed {seed}: {estimated.refinement.message} / {fixed.message}")
            if estimated.refinement.n_parameters != fixed.n_parameters or estimated.compensation:
                print(f"  {robot} seed {seed}: auto chose {estimated.selection['decision']}")
            errors.append(
                [
                    held_out_error(m, true, q_test)
                    for m in (closed, estimated.model, fixed.model, reference)
                ]
            )
        mean = np.mean(errors, axis=0) * 1000.0
        rows.append((robot, theta, tau, *mean, mean[1] / mean[3]))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds per level (default 20)")
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS), help="sample robots")
    args = parser.parse_args(argv)
    start = time.time()
    print(
        f"mean held-out 3-D position error (mm), {POSES_PER_JOINT} poses per joint, "
        f"{HELD_OUT} held-out poses, {args.seeds} seeds"
    )
    header = ("robot", "θ deg", "τ mm", "(a) closed", "(b) urdfcal", "(c) fixed w", "(d) ref")
    header += ("b/d",)
    print("{:<12} {:>6} {:>5} {:>11} {:>11} {:>11} {:>9} {:>6}".format(*header))
    for robot in args.robots:
        for row in run(robot, args.seeds):
            print(
                "{:<12} {:>6.2f} {:>5.1f} {:>11.4f} {:>11.4f} {:>11.4f} {:>9.4f} {:>6.3f}".format(
                    *row
                )
            )
    print(f"({time.time() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
