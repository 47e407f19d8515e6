"""Reproduce the simulation of Shih, Hung & Lin (1995), section VI and Fig. 1.

A six-revolute arm (the bundled PUMA 560 stands in for their Kawasaki JS-10), 7 poses per
joint (42 in all) following the per-joint protocol, 32 random test poses, and noise
U[−θ, θ] on the tool's Z-Y-Z Euler angles and U[−τ, τ] on its position at the paper's three
levels. Prints the mean 3-D position error on the test poses per level (closed form, and
closed form followed by least squares), averaged over seeds, and writes a plot.

    python scripts/reproduce_paper.py [--seeds 50] [--plot build/reproduce_paper.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from urdfcal.identify.closed_form import identify_closed_form
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import add_pose_noise, perturb_robot, protocol_configs, random_configs

ROOT = Path(__file__).resolve().parents[1]
LEVELS = ((0.01, 0.1), (0.05, 0.1), (0.05, 0.5))  # (θ deg, τ mm)


class _Rows:
    """The few attributes the least-squares fit reads from a measurements table."""

    def __init__(self, q, poses):
        self.q, self.poses, self.points, self.tip_point = q, poses, None, False
        self.lines = np.arange(len(q)) + 1


def run(robot: Path, seeds: int, refine: bool) -> dict[tuple[float, float], dict[str, list[float]]]:
    chain = load_chain(robot, tip="tool0")
    template = CpcModel.from_chain(chain)
    if refine:
        from urdfcal.identify.least_squares import refine as least_squares
    results: dict = {}
    for level in LEVELS:
        errors: dict[str, list[float]] = {"closed form": [], "closed form + least squares": []}
        for seed in range(seeds):
            rng = np.random.default_rng(seed)
            truth = perturb_robot(chain, rng)
            q = protocol_configs(chain, 7, rng)
            poses = add_pose_noise(truth.world_T_base @ truth.chain.fk(q), rng, *level)
            q_test = random_configs(chain, 32, rng)
            expected = (truth.world_T_base @ truth.chain.fk(q_test))[:, :3, 3]
            model = identify_closed_form(template, q, poses).model
            errors["closed form"].append(_mean_error(model, q_test, expected))
            if refine:
                refined = least_squares(model, _Rows(q, poses)).model
                errors["closed form + least squares"].append(_mean_error(refined, q_test, expected))
        results[level] = {k: v for k, v in errors.items() if v}
    return results


def _mean_error(model: CpcModel, q: np.ndarray, expected: np.ndarray) -> float:
    """Mean 3-D position error (mm) of the model's tip on the test poses."""
    return float(np.mean(np.linalg.norm(model.fk(q)[:, :3, 3] - expected, axis=1)) * 1000.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", type=Path, default=ROOT / "sample_robots" / "puma560.urdf")
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--no-refine", action="store_true", help="closed form only")
    parser.add_argument("--plot", type=Path, default=ROOT / "build" / "reproduce_paper.png")
    args = parser.parse_args()
    results = run(args.robot, args.seeds, refine=not args.no_refine)
    methods = list(next(iter(results.values())))
    print(
        f"{args.robot.name}: 7 poses per joint, 32 test poses, {args.seeds} seeds; "
        "mean 3-D test position error (mm), mean ± std over seeds"
    )
    print(f"{'level':<6} {'θ deg':>6} {'τ mm':>6}  " + "  ".join(f"{m:>28}" for m in methods))
    for k, (level, errors) in enumerate(results.items(), start=1):
        cells = "  ".join(f"{np.mean(errors[m]):>19.3f} ± {np.std(errors[m]):.3f}" for m in methods)
        print(f"{k:<6} {level[0]:>6} {level[1]:>6}  {cells}")
    _plot(results, args.plot)
    print(f"wrote {args.plot}")


def _plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    x = np.arange(1, len(results) + 1)
    for method in next(iter(results.values())):
        means = [np.mean(e[method]) for e in results.values()]
        ax.plot(x, means, "o-", label=method)
    ax.set_xticks(x)
    ax.set_xlabel("noise level")
    ax.set_ylabel("mean 3-D position error on test poses (mm)")
    top = max(max(np.mean(e[m]) for m in e) for e in results.values())
    ax.set_ylim(0, max(0.45, 1.15 * top))
    ax.set_title("Shih, Hung & Lin (1995), Fig. 1, reproduced")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
