"""Model selection and extrapolation: train postures in part of each joint's range, error
over the whole range.

For each robot, data kind and seed: a seeded perturbed "true" robot
(:func:`urdfcal.simulate.truth.perturb_robot`: 2 mm / 0.5° on every joint origin), train
postures drawn uniformly in the middle half of each joint's range (``--part middle``), in
its lower half (``--part low``), in all of it (``full``), or in all of it but the last two
joints in the middle fifth of theirs (``wrist``), measured with uniform noise (``pose``: U[±τ] per
coordinate and U[±θ] per Z-Y-Z angle of the tool; ``points``: three targets on the tool,
U[±τ] per coordinate; τ = 0.1 mm, θ = 0.01° for poses, τ = 0.5 mm for points, times
``--noise-scale``). ``--model-error gravity`` adds what the CPC model lacks: each joint
deflects by c_j·τ_j(q) (τ the URDF's gravity torque, c_j set so that the deflection's std
over the limits is U[0.5, 1]·``--error-mrad``); ``sine`` a joint error a_j·sin(q_j + φ_j)
of the same size; ``--perturb`` scales the 2 mm / 0.5° of the true robot. The fits use
``--compliance off`` (the deflection is model error here) and accept poor fits. Then
fitted by each candidate model:

  full       the complete minimal set (``--model full``),
  shrinkage  the rule before this one: the evidence prior only when its mean shrinkage of
             the link parameters is 10 % or more (``LIMITS_GAIN`` patched to 1), then the
             BIC's check,
  limits     the rule before the edge cross-validation: also the prior when it lowers the
             predicted error over the joint limits by more than 10 % (``EDGE_GAIN`` patched
             to 1),
  auto       the default ``fit`` (``--model auto``): also a prior when it extrapolates to
             the edges of the train ranges better by over 20 %
             (:mod:`urdfcal.identify.edge_cv`),
  evidence   the evidence-optimal prior always kept (MAP), whatever its shrinkage.

Scored on 2000 seeded configurations drawn uniformly within the URDF limits (and, for
comparison, at the train postures): the RMS of the 3-D position error of the tip (pose
data) or of every target (point data) against the true robot (with its model error),
mm. Nothing is tuned on the held-out configurations.

    python scripts/extrapolation.py [--seeds 5] [--robots puma560 arm7 ur5]
        [--kinds pose points] [--rows 30] [--noise-scale 1] [--part middle|low|full|wrist]
        [--candidates full shrinkage limits auto evidence] [--targets 3|4]
        [--model-error none|gravity|sine] [--error-mrad 3] [--perturb 1]
        [--edge-fraction 0.2]
    python scripts/extrapolation.py --real [../shared/datasets]   # train rows only
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from urdfcal.data.measurements import Measurements  # noqa: E402
from urdfcal.errors import UrdfcalError  # noqa: E402
from urdfcal.identify import edge_cv, selection  # noqa: E402
from urdfcal.identify.calibrate import calibrate  # noqa: E402
from urdfcal.identify.compliance import gravity_model  # noqa: E402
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
TARGETS = np.array([[0.05, 0.0, 0.02], [-0.03, 0.04, 0.02], [0.0, -0.05, 0.06], [0.04, 0.05, 0.05]])
HELD_OUT = 2000
CANDIDATES = ("full", "shrinkage", "limits", "auto", "evidence")
#: The fits' options: the model error is not a compliance term here, and fits carrying it
#: are not refused.
OPTIONS = dict(compliance="off", accept_poor_fit=True)


@dataclass(frozen=True)
class Problem:
    """One simulated calibration: the chain, the true model and targets, the train rows."""

    chain: Chain
    true: CpcModel
    targets: np.ndarray | None
    q_train: np.ndarray
    train: Measurements
    deflection: Callable[[np.ndarray], np.ndarray] | None = None

    def actual(self, q: np.ndarray) -> np.ndarray:
        """The joint values (N, n) the true robot takes at readings ``q`` (N, n)."""
        return q if self.deflection is None else q + self.deflection(q)


def model_error(
    chain: Chain, kind: str, mrad: float, rng: np.random.Generator
) -> Callable[[np.ndarray], np.ndarray] | None:
    """The seeded joint deflection (N, n) rad of readings q (N, n) that the CPC model lacks:
    ``gravity`` c_j·τ_j(q), ``sine`` a_j·sin(q_j + φ_j), std over the limits U[0.5, 1]·mrad
    per revolute joint; None for ``none``."""
    size = rng.uniform(0.5, 1.0, chain.n) * mrad * 1e-3
    size[np.array([j.prismatic for j in chain.joints])] = 0.0
    if kind == "none":
        return None
    if kind == "sine":
        a, phi = (
            size * np.sqrt(2.0) * rng.choice([-1.0, 1.0], chain.n),
            rng.uniform(0, 6.3, chain.n),
        )
        return lambda q: a * np.sin(q + phi)
    gravity = gravity_model(chain)
    spread = gravity.torques(random_configs(chain, 500, np.random.default_rng(1), margin=0.0))
    c = size / np.maximum(spread.std(axis=0), 1e-9)
    return lambda q: c * gravity.torques(q)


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
    robot: str,
    kind: str,
    rows: int,
    part: str,
    seed: int,
    noise_scale: float = 1.0,
    *,
    error: tuple[str, float] = ("none", 0.0),
    perturb: float = 1.0,
    targets: int = 3,
) -> Problem:
    """The seeded problem: true robot (``perturb`` × 2 mm / 0.5°, with the model ``error``:
    kind, mrad), train postures in ``part`` of the ranges, noise; ``targets`` (3 or 4) on
    the tool for point data."""
    path, tip = ROBOTS[robot]
    chain = load_chain(ROOT / path, tip=tip)
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng, offset_mm=2.0 * perturb, angle_deg=0.5 * perturb)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q = train_configs(chain, rows, rng, part)
    deflection = model_error(chain, *error, rng) if error[0] != "none" else None
    q_true = q if deflection is None else q + deflection(q)
    tau, theta = NOISE[kind]
    tau *= noise_scale
    theta *= noise_scale
    if kind == "pose":
        poses = add_pose_noise(true.fk(q_true), rng, theta, tau)
        data = Measurements.of_rows(chain.joints, q, poses=poses)
        return Problem(chain, true, None, q, data, deflection)
    on_tool = TARGETS[:targets]
    points = add_point_noise(predicted_points(true, q_true, on_tool), rng, tau)
    ids = tuple(str(k + 1) for k in range(len(on_tool)))
    data = Measurements.of_rows(chain.joints, q, points=points, target_ids=ids)
    return Problem(chain, true, on_tool, q, data, deflection)


def fit(problem: Problem, candidate: str):
    """The Calibration of ``candidate`` on the problem's train rows."""
    chain, train = problem.chain, problem.train
    if candidate == "full":
        return calibrate(chain, train, model="full", **OPTIONS)
    if candidate == "auto":
        return calibrate(chain, train, **OPTIONS)
    if candidate in ("shrinkage", "limits"):  # the rules before: without the edge CV, ...
        saved = selection.LIMITS_GAIN, edge_cv.EDGE_GAIN
        edge_cv.EDGE_GAIN = 1.0
        if candidate == "shrinkage":  # ... and the mean shrinkage alone
            selection.LIMITS_GAIN = 1.0
        try:
            return calibrate(chain, train, **OPTIONS)
        finally:
            selection.LIMITS_GAIN, edge_cv.EDGE_GAIN = saved
    registered = register_nominal(chain, train, FitSettings())
    chosen = evidence_prior(registered.guess, train, registered.guess_targets)
    prior = Prior(length_m=chosen.stds.get("length"), angle_rad=chosen.stds.get("angle"))
    return calibrate(chain, train, prior=prior, **OPTIONS)


def _choice(entry: dict) -> str:
    """auto's choice in a few words: prior or not, shrinkage, predicted limits RMS."""
    limits = entry.get("predicted_limits_mm", {})
    kept = "prior" if "prior" in entry else "complete"
    edge = entry.get("edge_cv")
    if edge is not None:
        scores = edge["rms_mm"]
        kept += f" (edge {edge['chosen']}: {scores[edge['chosen']]:.2f} / {scores['complete']:.2f})"
    return (
        f"{kept:<8} shrinkage {entry.get('mean_shrinkage', float('nan')):.3f}, predicted "
        f"{limits.get('prior', float('nan')):.3f} / {limits.get('complete', float('nan')):.3f}"
        f", unbiased {limits.get('prior_unbiased', float('nan')):.3f}"
    )


def rms_error(problem: Problem, calibration, q: np.ndarray) -> float:
    """RMS 3-D error (mm) at ``q`` of the tip (pose data) or of every target."""
    actual = problem.actual(q)
    if problem.targets is None:
        e = calibration.model.fk(q)[:, :3, 3] - problem.true.fk(actual)[:, :3, 3]
    else:
        e = predicted_points(calibration.model, q, calibration.targets) - predicted_points(
            problem.true, actual, problem.targets
        )
    return 1000.0 * float(np.sqrt(np.mean(np.sum(e**2, axis=-1))))


def seed_row(args, robot: str, kind: str, seed: int) -> tuple[list[float], str]:
    """Each candidate's RMS error over the limits and at the train postures (mm), and
    auto's choice, for one seed."""
    problem = simulate(
        robot,
        kind,
        args.rows,
        args.part,
        seed,
        args.noise_scale,
        error=(args.model_error, args.error_mrad),
        perturb=args.perturb,
        targets=args.targets,
    )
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
    error over the joint limits with and without the evidence prior, and the range-edge
    cross-validation's scores (mm, train rows) at the default edge fraction and others."""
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
        registered = register_nominal(chain, data.train, FitSettings())
        saved = edge_cv.EDGE_FRACTION
        for fraction in (0.1, 0.15, 0.2, 0.3):
            edge_cv.EDGE_FRACTION = fraction
            try:
                edge = edge_cv.edge_choice(registered.guess, data.train, registered.guess_targets)
            finally:
                edge_cv.EDGE_FRACTION = saved
            if edge is None:
                print(f"  edge fraction {fraction:g}: fewer than two folds")
                continue
            scores = ", ".join(f"{k} {v:.2f}" for k, v in edge.scores_mm.items())
            print(f"  edge fraction {fraction:g}, {edge.folds} folds: {scores} -> {edge.chosen}")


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
    parser.add_argument("--targets", type=int, default=3, choices=(3, 4))
    parser.add_argument("--model-error", default="none", choices=("none", "gravity", "sine"))
    parser.add_argument("--error-mrad", type=float, default=3.0)
    parser.add_argument("--perturb", type=float, default=1.0, help="true robot's error factor")
    parser.add_argument(
        "--edge-fraction",
        type=float,
        default=edge_cv.EDGE_FRACTION,
        help="the outer fraction of each train range an edge fold holds out",
    )
    parser.add_argument(
        "--real",
        type=Path,
        nargs="?",
        const=ROOT.parent / "shared" / "datasets",
        help="instead: the default fit's choice on the real datasets' train rows (folder, "
        "default ../shared/datasets)",
    )
    args = parser.parse_args(argv)
    edge_cv.EDGE_FRACTION = args.edge_fraction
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
