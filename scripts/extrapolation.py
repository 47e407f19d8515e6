"""Model selection and extrapolation: train postures in part of each joint's range, error
over the whole range.

For each robot, data kind and seed: a seeded perturbed "true" robot
(:func:`urdfcal.simulate.truth.perturb_robot`: 2 mm / 0.5° on every joint origin), train
postures drawn uniformly in the middle half of each joint's range (``--part middle``), in
its lower half (``--part low``), in all of it (``full``), or in all of it but the last two
joints in the middle fifth of theirs (``wrist``), measured with uniform noise (``pose``: U[±τ] per
coordinate and U[±θ] per Z-Y-Z angle of the tool; ``points``: three targets on the tool,
U[±τ] per coordinate; τ = 0.1 mm, θ = 0.01° for poses, τ = 0.5 mm for points, times
``--noise-scale``), then fitted by each candidate model:

  full       the complete minimal set (``--model full``),
  shrinkage  the rule before this one: the evidence prior only when its mean shrinkage of
             the link parameters is 10 % or more (``LIMITS_GAIN`` patched to 1), then the
             BIC's check,
  auto       the default ``fit`` (``--model auto --compliance auto``): also the prior when
             it lowers the predicted error over the joint limits by more than 10 %,
  evidence   the evidence-optimal prior always kept (MAP), whatever its shrinkage.

Scored on 2000 seeded configurations drawn uniformly within the URDF limits (and, for
comparison, at the train postures): the RMS of the 3-D position error of the tip (pose
data) or of every target (point data) against the true robot, mm. Nothing is tuned on the
held-out configurations.

    python scripts/extrapolation.py [--seeds 5] [--robots puma560 arm7 ur5]
        [--kinds pose points] [--rows 30] [--noise-scale 1] [--part middle|low|full|wrist]
        [--candidates full shrinkage auto evidence]
    python scripts/extrapolation.py --real [../shared/datasets]   # train rows only
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from urdfcal.data.measurements import Measurements  # noqa: E402
from urdfcal.errors import UrdfcalError  # noqa: E402
from urdfcal.identify import selection  # noqa: E402
from urdfcal.identify.calibrate import calibrate  # noqa: E402
from urdfcal.identify.prior import Prior  # noqa: E402
from urdfcal.identify.register import register_nominal  # noqa: E402
from urdfcal.identify.selection import evidence_prior  # noqa: E402
from urdfcal.identify.settings import FitSettings  # noqa: E402
from urdfcal.model.cpc import CpcModel  # noqa: E402
from urdfcal.report.residuals import predicted_points  # noqa: E402
from urdfcal.robot.chain import Chain, load_chain  # noqa: E402
from urdfcal.simulate.truth import (  # noqa: E402
    add_point_noise,
    add_pose_noise,
    joint_ranges,
    perturb_robot,
    random_configs,
)

#: robot name -> (URDF, tip link).
ROBOTS = {
    "puma560": ("sample_robots/puma560.urdf", "tool0"),
    "arm7": ("sample_robots/arm7.urdf", "tool0"),
    "arm6_collision": ("sample_robots/arm6_collision.urdf", "tool0"),
    "ur5": ("tests/fixtures/ur5_robot.urdf", "tool0"),
    "panda": ("tests/fixtures/panda.urdf", "panda_hand_tcp"),
}
#: kind -> (τ mm, θ deg): noise half-widths.
NOISE = {"pose": (0.1, 0.01), "points": (0.5, 0.0)}
#: Three targets on the tool (tip frame, m), as a tracked marker body carries them.
TARGETS = np.array([[0.05, 0.0, 0.02], [-0.03, 0.04, 0.02], [0.0, -0.05, 0.06]])
HELD_OUT = 2000
CANDIDATES = ("full", "shrinkage", "auto", "evidence")


@dataclass(frozen=True)
class Problem:
    """One simulated calibration: the chain, the true model and targets, the train rows."""

    chain: Chain
    true: CpcModel
    targets: np.ndarray | None
    q_train: np.ndarray
    train: Measurements


def train_configs(chain: Chain, count: int, rng: np.random.Generator, part: str) -> np.ndarray:
    """``count`` configurations (count, n) uniform in part of each joint's range: the middle
    half (``middle``), the lower half (``low``) or all of it (``full``)."""
    lo, hi = joint_ranges(chain)
    width = hi - lo
    if part == "middle":
        lo, hi = lo + 0.25 * width, hi - 0.25 * width
    elif part == "low":
        hi = lo + 0.5 * width
    elif part == "wrist":  # the whole range, but the last two joints in a fifth of theirs
        lo[-2:], hi[-2:] = lo[-2:] + 0.4 * width[-2:], hi[-2:] - 0.4 * width[-2:]
    return rng.uniform(lo, hi, size=(count, chain.n))


def simulate(
    robot: str, kind: str, rows: int, part: str, seed: int, noise_scale: float = 1.0
) -> Problem:
    """The seeded problem: true robot, train postures in ``part`` of the ranges, noise."""
    path, tip = ROBOTS[robot]
    chain = load_chain(ROOT / path, tip=tip)
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q = train_configs(chain, rows, rng, part)
    tau, theta = NOISE[kind]
    tau *= noise_scale
    theta *= noise_scale
    if kind == "pose":
        poses = add_pose_noise(true.fk(q), rng, theta, tau)
        data = Measurements.of_rows(chain.joints, q, poses=poses)
        return Problem(chain, true, None, q, data)
    points = add_point_noise(predicted_points(true, q, TARGETS), rng, tau)
    ids = tuple(str(k + 1) for k in range(len(TARGETS)))
    data = Measurements.of_rows(chain.joints, q, points=points, target_ids=ids)
    return Problem(chain, true, TARGETS, q, data)


def fit(problem: Problem, candidate: str):
    """The Calibration of ``candidate`` on the problem's train rows."""
    chain, train = problem.chain, problem.train
    if candidate == "full":
        return calibrate(chain, train, model="full")
    if candidate == "auto":
        return calibrate(chain, train)
    if candidate == "shrinkage":  # main's rule before this one: the mean shrinkage alone
        saved, selection.LIMITS_GAIN = selection.LIMITS_GAIN, 1.0
        try:
            return calibrate(chain, train)
        finally:
            selection.LIMITS_GAIN = saved
    registered = register_nominal(chain, train, FitSettings())
    chosen = evidence_prior(registered.guess, train, registered.guess_targets)
    prior = Prior(length_m=chosen.stds.get("length"), angle_rad=chosen.stds.get("angle"))
    return calibrate(chain, train, prior=prior)


def _choice(entry: dict) -> str:
    """auto's choice in a few words: prior or not, shrinkage, predicted limits RMS."""
    limits = entry.get("predicted_limits_mm", {})
    kept = "prior" if "prior" in entry else "complete"
    return (
        f"{kept:<8} shrinkage {entry.get('mean_shrinkage', float('nan')):.3f}, predicted "
        f"{limits.get('prior', float('nan')):.3f} / {limits.get('complete', float('nan')):.3f}"
        f", unbiased {limits.get('prior_unbiased', float('nan')):.3f}"
    )


def rms_error(problem: Problem, calibration, q: np.ndarray) -> float:
    """RMS 3-D error (mm) at ``q`` of the tip (pose data) or of every target."""
    if problem.targets is None:
        e = calibration.model.fk(q)[:, :3, 3] - problem.true.fk(q)[:, :3, 3]
    else:
        e = predicted_points(calibration.model, q, calibration.targets) - predicted_points(
            problem.true, q, problem.targets
        )
    return 1000.0 * float(np.sqrt(np.mean(np.sum(e**2, axis=-1))))


def seed_row(args, robot: str, kind: str, seed: int) -> tuple[list[float], str]:
    """Each candidate's RMS error over the limits and at the train postures (mm), and
    auto's choice, for one seed."""
    problem = simulate(robot, kind, args.rows, args.part, seed, args.noise_scale)
    rng = np.random.default_rng(10_000 + seed)
    limits = random_configs(problem.chain, HELD_OUT, rng, margin=0.0)
    row, choice = [], ""
    for candidate in args.candidates:
        try:
            cal = fit(problem, candidate)
        except UrdfcalError as exc:
            row += [np.nan, np.nan]
            choice = f"{candidate}: {exc}"[:60]
            continue
        row += [rms_error(problem, cal, limits), rms_error(problem, cal, problem.q_train)]
        if candidate == "auto":
            choice = _choice(cal.selection)
    return row, choice


def run(args) -> None:
    """Print one line per robot, kind and seed, then the means per robot and kind."""
    header = f"{'robot':<15}{'kind':<7}{'seed':>4}  " + "  ".join(
        f"{c + ' lim':>13}{'train':>7}" for c in args.candidates
    )
    print(header + "  auto's choice")
    for robot in args.robots:
        for kind in args.kinds:
            table = []
            for seed in range(args.seeds):
                row, choice = seed_row(args, robot, kind, seed)
                table.append(row)
                cells = "  ".join(f"{a:>13.3f}{b:>7.3f}" for a, b in zip(row[::2], row[1::2]))
                print(f"{robot:<15}{kind:<7}{seed:>4}  {cells}  {choice}", flush=True)
            mean = np.nanmean(table, axis=0)
            cells = "  ".join(f"{a:>13.3f}{b:>7.3f}" for a, b in zip(mean[::2], mean[1::2]))
            print(f"{robot:<15}{kind:<7}{'mean':>4}  {cells}", flush=True)


#: The real datasets' URDF, base and tip (``--real``): their train rows only.
REAL = {
    "irb120_wu2015": ("irb120.urdf", "base_link", "tool0"),
    "tiago_mocap_figaroh": ("tiago_no_hand.urdf", "base_footprint", "wrist_ft_tool_link"),
}


def real_choices(folder: Path) -> None:
    """The default fit's model choice on each real dataset's train rows (no held-out row is
    read into the fit or printed): the decision, the mean shrinkage, the predicted RMS
    error over the joint limits with and without the evidence prior."""
    from urdfcal.data.reader import read_measurements

    for name, (urdf, base, tip) in REAL.items():
        if not (folder / name).is_dir():
            print(f"{name}: not found under {folder}")
            continue
        chain = load_chain(folder / name / urdf, base=base, tip=tip)
        data, _ = read_measurements(folder / name / "measurements.csv", chain.joints)
        entry = calibrate(chain, data.train, compliance="off").selection
        print(f"{name} ({len(data.train.q)} train rows): {_choice(entry)}")
        print(f"  {entry['decision']}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument(
        "--robots", nargs="+", default=["puma560", "arm7", "ur5"], choices=list(ROBOTS)
    )
    parser.add_argument("--kinds", nargs="+", default=["pose", "points"], choices=NOISE)
    parser.add_argument("--rows", type=int, default=30)
    parser.add_argument("--noise-scale", type=float, default=1.0, help="noise factor")
    parser.add_argument("--part", default="middle", choices=("middle", "low", "full", "wrist"))
    parser.add_argument("--candidates", nargs="+", default=list(CANDIDATES), choices=CANDIDATES)
    parser.add_argument(
        "--real",
        type=Path,
        nargs="?",
        const=ROOT.parent / "shared" / "datasets",
        help="instead: the default fit's choice on the real datasets' train rows (folder, "
        "default ../shared/datasets)",
    )
    args = parser.parse_args(argv)
    start = time.time()
    if args.real is not None:
        real_choices(args.real)
        return 0
    print(
        f"train: {args.rows} postures in the {args.part} of each range; held out: {HELD_OUT} "
        "configurations within the limits; RMS 3-D error, mm"
    )
    run(args)
    print(f"({time.time() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
