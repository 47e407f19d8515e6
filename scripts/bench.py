"""Benchmark `fit` (the library call behind it): time and peak memory against the number of
poses and of joints, for full-pose and position-only data.

Each case simulates a perturbed "true" robot (2 mm / 0.5° per joint), random poses with
the paper's level-2 noise (0.05°, 0.1 mm; positions 0.1 mm), and times
`urdfcal.calibrate.calibrate(..., method="refine")` from the nominal URDF (random poses
have no per-joint groups), plus the closed form on the paper's protocol. Peak memory is
the tracemalloc peak of the fit (numpy allocations included). Numbers are for the machine
it runs on; the README quotes a 2-core run.

    python scripts/bench.py [--quick] [--markdown]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from urdfcal.calibrate import calibrate
from urdfcal.chain import load_chain
from urdfcal.cpc import CpcModel
from urdfcal.identify.closed_form import identify_closed_form
from urdfcal.measurements import Measurements
from urdfcal.simulate import (
    add_point_noise,
    add_pose_noise,
    perturb_robot,
    protocol_configs,
    random_configs,
)

ROOT = Path(__file__).resolve().parents[1]


def random_chain_urdf(n: int, seed: int) -> str:
    """A serial chain of n joints (every fifth prismatic) with random axes and 0.1-0.2 m links."""
    rng = np.random.default_rng(seed)
    parts = [f'<robot name="chain{n}">', '<link name="base_link"/>']
    parent = "base_link"
    for i in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        xyz = rng.uniform(-0.1, 0.1, 3) + [0, 0, 0.1]
        rpy = rng.uniform(-0.5, 0.5, 3)
        kind, limits = (
            ("prismatic", 'lower="0" upper="0.3"')
            if i % 5 == 4
            else ("revolute", 'lower="-2.9" upper="2.9"')
        )
        parts.append(f'<link name="l{i}"/>')
        parts.append(
            f'<joint name="j{i}" type="{kind}"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>'
            f'<axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>'
            f'<limit {limits} effort="1" velocity="1"/></joint>'
        )
        parent = f"l{i}"
    parts.append('<link name="tool0"/>')
    parts.append(
        f'<joint name="tool" type="fixed"><parent link="{parent}"/><child link="tool0"/>'
        '<origin xyz="0 0 0.1" rpy="0.1 0 0"/></joint></robot>'
    )
    return "\n".join(parts)


def measurements(chain, truth, q, kind: str, rng) -> Measurements:
    tip = truth.world_T_base @ truth.chain.fk(q)
    poses = points = None
    if kind == "pose":
        poses = add_pose_noise(tip, rng, 0.05, 0.1)
    else:
        points = add_point_noise(tip[:, None, :3, 3], rng, 0.1)
    return Measurements.of_rows(chain.joints, q, poses=poses, points=points, path="<bench>")


def measure(func):
    tracemalloc.start()
    start = time.perf_counter()
    result = func()
    elapsed = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return result, elapsed, peak / 2**20


def run_case(chain, kind: str, n_rows: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    data = measurements(chain, truth, random_configs(chain, n_rows, rng), kind, rng)
    result, elapsed, peak = measure(lambda: calibrate(chain, data, method="refine"))
    q_test = random_configs(chain, 200, rng)
    err = np.linalg.norm(
        result.model.fk(q_test)[:, :3, 3] - (truth.world_T_base @ truth.chain.fk(q_test))[:, :3, 3],
        axis=1,
    )
    return {
        "joints": chain.n,
        "kind": kind,
        "rows": n_rows,
        "seconds": elapsed,
        "peak_mib": peak,
        "held_out_mm": float(np.mean(err) * 1000),
        "converged": result.refinement.converged,
    }


def run_closed_form(chain, per_joint: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    q = protocol_configs(chain, per_joint, rng)
    poses = add_pose_noise(truth.world_T_base @ truth.chain.fk(q), rng, 0.05, 0.1)
    template = CpcModel.from_chain(chain)
    _, elapsed, peak = measure(lambda: identify_closed_form(template, q, poses))
    return {
        "joints": chain.n,
        "kind": "pose (closed form only)",
        "rows": len(q),
        "seconds": elapsed,
        "peak_mib": peak,
        "held_out_mm": float("nan"),
        "converged": True,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the 100 000-row cases")
    args = parser.parse_args()
    puma = load_chain(ROOT / "sample_robots" / "puma560.urdf", tip="tool0")
    arm7 = load_chain(ROOT / "sample_robots" / "arm7.urdf", tip="tool0")
    tmp = Path(tempfile.mkdtemp())
    chains = {6: puma, 7: arm7}
    for n in (12, 24):
        path = tmp / f"chain{n}.urdf"
        path.write_text(random_chain_urdf(n, seed=n))
        chains[n] = load_chain(path, tip="tool0")
    rows_sweep = (42, 1000, 10000) if args.quick else (42, 1000, 10000, 100000)
    results = []
    for kind in ("pose", "position"):
        for n_rows in rows_sweep:
            results.append(run_case(puma, kind, n_rows))
            _print(results[-1])
    for n in (7, 12, 24):
        for kind in ("pose", "position"):
            results.append(run_case(chains[n], kind, 1000))
            _print(results[-1])
    for per_joint in (7, 1000):
        results.append(run_closed_form(puma, per_joint))
        _print(results[-1])
    print()
    print("| joints | data | rows | fit time (s) | peak memory (MiB) | held-out mean error (mm) |")
    print("|---:|---|---:|---:|---:|---:|")
    for r in results:
        err = "" if np.isnan(r["held_out_mm"]) else f"{r['held_out_mm']:.3f}"
        print(
            f"| {r['joints']} | {r['kind']} | {r['rows']} | {r['seconds']:.3f} | "
            f"{r['peak_mib']:.0f} | {err}{'' if r['converged'] else ' (not converged)'} |"
        )


def _print(r: dict) -> None:
    print(
        f"{r['joints']:>3} joints {r['kind']:<24} {r['rows']:>7} rows: {r['seconds']:8.3f} s, "
        f"peak {r['peak_mib']:7.1f} MiB, held-out {r['held_out_mm']:.4f} mm",
        flush=True,
    )


if __name__ == "__main__":
    main()
