"""Accuracy of each data kind on simulated data: the same number of rows at realistic noise,
fitted with `fit`'s default settings, scored against the true robot.

For every sample robot, seed and kind: `urdfcal simulate` (a seeded perturbed true robot),
`urdfcal fit` with no options, then the measured point of the calibrated URDF (the tip link
origin for tracker data; the fitted probe `probe_xyz_m` for contact data; the camera,
the tip link's frame with the fitted `tip_T_measured`) against the true
robot's at 500 random held-out configurations, after the best rigid transform (the world, or
for contact data the cell, is not observed), or the best similarity transform where the data
cannot see the scale (contact data of an arm without prismatic joints). Prints the mean
held-out error (mm) over the seeds, with its spread and the worst configuration's error.

Noise (standard deviations): laser tracker 0.05 mm per coordinate (and 0.01° per axis of
orientation for full poses: uniform U[±√3 σ], as `simulate --noise-mm`); touch probe on
plates 0.02 mm along the normal; probe centred on fixed points 0.05 mm per coordinate; an
eye-in-hand camera seeing a marker 0.1, 0.1, 1.0 mm (x, y, z of the camera: depth is
worse) and 0.05° (Gaussian), fitted with `--pose-of world-in-tip --measured-frame estimate`
and scored at the tip link origin; no joint-reading noise (the same for every kind).

    python scripts/data_kinds.py [--robots puma560 stanford_arm] [--seeds 3] [--rows 60]
        [--kinds pose position plane point camera]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import tempfile
from pathlib import Path

import numpy as np

from urdfcal.cli import build_parser, main
from urdfcal.data.cells import read_cells
from urdfcal.design.contact_poses import probe_positions
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import random_configs

ROOT = Path(__file__).resolve().parents[1]
TRACKER_MM, TRACKER_DEG = 0.05, 0.01
PLANE_MM, POINT_MM = 0.02, 0.05
KINDS = {
    "pose": [
        "--noise-mm",
        f"{TRACKER_MM * math.sqrt(3):.4g}",
        "--noise-deg",
        f"{TRACKER_DEG * math.sqrt(3):.4g}",
    ],
    "position": ["--position-only", "--noise-mm", f"{TRACKER_MM * math.sqrt(3):.4g}"],
    "plane": ["--kind", "plane", "--sigma-mm", f"{PLANE_MM:g}"],
    "point": ["--kind", "point", "--sigma-mm", f"{POINT_MM:g}"],
    "camera": ["--kind", "camera", "--noise-mm", "0.1,0.1,1.0", "--noise-deg", "0.05"],
}
#: `fit` options a kind needs (all else default).
FIT = {"camera": ["--pose-of", "world-in-tip", "--measured-frame", "estimate"]}
NOISE = {
    "pose": f"tracker {TRACKER_MM:g} mm, {TRACKER_DEG:g}°",
    "position": f"tracker {TRACKER_MM:g} mm",
    "plane": f"probe {PLANE_MM:g} mm ⊥ plate",
    "point": f"probe {POINT_MM:g} mm",
    "camera": "camera 0.1/0.1/1.0 mm, 0.05°",
}


def available_kinds() -> set[str]:
    """The --kind choices of this branch's `simulate`, and the tracker kinds."""
    simulate = build_parser("simulate")._subparsers._group_actions[0].choices["simulate"]
    kind = next(a for a in simulate._actions if a.dest == "kind")
    return {"pose", "position", *kind.choices}


def aligned_error(a: np.ndarray, b: np.ndarray, scale: bool) -> np.ndarray:
    """(M,) distances (m) between points b and points a after the best similarity
    (``scale``) or rigid transform of a onto b (Umeyama)."""
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    U, S, Vt = np.linalg.svd((b - mb).T @ (a - ma))
    D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / np.sum((a - ma) ** 2) if scale else 1.0
    return np.linalg.norm(s * (a - ma) @ R.T + mb - b, axis=1)


def true_mount(csv: Path) -> np.ndarray:
    """The true tip_T_measured (4, 4) that `simulate --kind camera` writes in its comments."""
    key = "true tip_T_measured (row-major):"
    line = next(x for x in csv.read_text().splitlines() if key in x)
    return np.array([float(v) for v in line.split(key)[1].split()]).reshape(4, 4)


def run(robot: str, kind: str, seed: int, rows: int, folder: Path) -> tuple[float, float, float]:
    """Mean and largest held-out error (mm) of one simulated data set of ``kind``, and the
    mean after a rigid transform only (the scale error included)."""
    urdf = ROOT / "sample_robots" / f"{robot}.urdf"
    data, truth, cells = folder / "d.csv", folder / "t.urdf", folder / "c.yaml"
    calibrated, report = folder / "cal.urdf", folder / "r.json"
    count = ["--rows", str(rows)] if kind in ("plane", "point") else ["--random", str(rows)]
    extra = ["--true-cells", str(cells)] if kind in ("plane", "point") else []
    quiet = io.StringIO()
    with contextlib.redirect_stdout(quiet), contextlib.redirect_stderr(quiet):
        code = main(
            [
                "simulate",
                str(urdf),
                "-o",
                str(data),
                "--seed",
                str(seed),
                "--test",
                "0",
                "--true-urdf",
                str(truth),
                *count,
                *extra,
                *KINDS[kind],
                "--force",
            ]
        )
        if code == 0:
            code = main(
                [
                    "fit",
                    str(urdf),
                    str(data),
                    "-o",
                    str(calibrated),
                    "--report",
                    str(report),
                    "--force",
                    "--quiet",
                    *FIT.get(kind, []),
                ]
            )
    if code != 0:
        raise RuntimeError(f"{robot} {kind} seed {seed}: {quiet.getvalue().strip()}")
    true_chain, fitted = load_chain(truth), load_chain(calibrated)
    q = random_configs(true_chain, 500, np.random.default_rng(10_000 + seed))
    if kind in ("plane", "point"):
        a = probe_positions(fitted, q, np.array(json.loads(report.read_text())["probe_xyz_m"]))
        b = probe_positions(true_chain, q, read_cells(cells, kind).probe)
        scale = not any(j.prismatic for j in true_chain.joints)
    elif kind == "camera":  # the camera's own frame: the tip link's is not all observed
        fitted_mount = np.array(json.loads(report.read_text())["tip_T_measured"])
        a = (fitted.fk(q) @ fitted_mount)[:, :3, 3]
        b = (true_chain.fk(q) @ true_mount(data))[:, :3, 3]
        scale = False
    else:
        a, b, scale = fitted.fk(q)[:, :3, 3], true_chain.fk(q)[:, :3, 3], False
    error = aligned_error(a, b, scale) * 1000.0
    rigid = aligned_error(a, b, False) * 1000.0
    return float(error.mean()), float(error.max()), float(rigid.mean())


def main_script() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=["puma560", "stanford_arm"])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--rows", type=int, default=60)
    parser.add_argument("--kinds", nargs="+", choices=list(KINDS), default=list(KINDS))
    args = parser.parse_args()
    kinds = [k for k in args.kinds if k in available_kinds()]
    for k in args.kinds:
        if k not in kinds:
            print(f"note: `simulate --kind {k}` is not on this branch: {k} skipped")
    print(
        f"{args.rows} train rows per data set, {args.seeds} seeds; held-out error (mm) of the "
        "measured point at 500 random configurations after alignment"
    )
    print(
        "| robot | kind | noise (σ) | alignment | mean error mm (± over seeds) | max mm "
        "| rigid mean mm |"
    )
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for robot in args.robots:
            prismatic = any(
                j.prismatic for j in load_chain(ROOT / "sample_robots" / f"{robot}.urdf").joints
            )
            for kind in kinds:
                results = np.array(
                    [run(robot, kind, seed, args.rows, Path(tmp)) for seed in range(args.seeds)]
                )
                similarity = kind in ("plane", "point") and not prismatic
                print(
                    f"| {robot} | {kind} | {NOISE[kind]} | "
                    f"{'similarity' if similarity else 'rigid'} | "
                    f"{results[:, 0].mean():.4f} ± {results[:, 0].std():.4f} | "
                    f"{results[:, 1].max():.4f} | {results[:, 2].mean():.4f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main_script()
