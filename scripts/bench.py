"""Benchmark `fit`: the library call against the number of poses and of joints (time and
peak memory), the whole command as a user runs it, BLAS threads, and 10^6 rows.

Each library case simulates a perturbed "true" robot (2 mm / 0.5° per joint), random poses
with the paper's level-2 noise (0.05°, 0.1 mm; positions 0.1 mm), and times
`urdfcal.identify.calibrate.calibrate(..., method="refine")` from the nominal URDF (random poses
have no per-joint groups) with the BLAS threads the CLI would choose
(:mod:`urdfcal.threads`), plus the closed form on the paper's protocol. Peak memory is the
tracemalloc peak of the fit (numpy allocations included).

The command cases run `urdfcal fit` in a subprocess, as a user does (no environment
variable set; bytecode cached in a temporary folder): the PUMA 560 sample (42 poses) and
the real datasets in ../shared/datasets (when present), each against
`python -c "import yourdfpy, scipy.optimize"` in the same rounds (medians of --repeats,
their ratio and the difference: urdfcal's own share), and a CSV of 10^6 full poses (its
peak resident memory). `--threads` times fits with 1 and 2
BLAS threads instead, with the load average beside them. `--extract` times `urdfcal
extract` instead (:func:`extract_cases`; also run at the end of a full run): on a recording
it writes, beside rosbags' own loop that deserialises every message, in the same rounds.
Numbers are for the machine it runs on; the README quotes a 2-core run.

    python scripts/bench.py [--quick] [--repeats R] [--threads] [--extract] [--large]

``--large`` runs only whole `fit` and `check` of 10^6 full poses simulated by
`urdfcal simulate` (wall and CPU time, peak resident memory).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from urdfcal.data.measurements import Measurements
from urdfcal.data.writer import write_measurements
from urdfcal.identify.calibrate import calibrate
from urdfcal.identify.closed_form import identify_closed_form
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import (
    add_point_noise,
    add_pose_noise,
    perturb_robot,
    protocol_configs,
    random_configs,
)
from urdfcal.threads import blas_threads, fit_work

ROOT = Path(__file__).resolve().parents[1]
#: ../shared/datasets beside the clone (or beside the folder of git worktrees).
DATASETS = next(
    (p / "shared" / "datasets" for p in ROOT.parents[:2] if (p / "shared" / "datasets").is_dir()),
    ROOT.parent / "shared" / "datasets",
)
#: (name, folder, URDF, --base, --tip) of the real datasets whose whole `fit` is timed.
REAL = (
    (
        "TIAGo (FIGAROH mocap)",
        "tiago_mocap_figaroh",
        "tiago_no_hand.urdf",
        "base_footprint",
        "wrist_ft_tool_link",
    ),
    ("ABB IRB 120 (Wu 2015)", "irb120_wu2015", "irb120.urdf", "base_link", "tool0"),
)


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
    """(result, wall time s, CPU time s of the process, tracemalloc peak MiB) of func():
    timed on a first run, the peak taken on a second one (tracing every allocation slows
    Python code several times, so it must not be timed)."""
    start, cpu = time.perf_counter(), time.process_time()
    result = func()
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    tracemalloc.start()
    func()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return result, elapsed, cpu, peak / 2**20


def run_case(chain, kind: str, n_rows: int, seed: int = 0, threads: int | None = None) -> dict:
    """One library fit; ``threads``: BLAS threads (default: as the CLI chooses)."""
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    data = measurements(chain, truth, random_configs(chain, n_rows, rng), kind, rng)
    if threads is None:
        limit = blas_threads(fit_work(data, chain.n))
    else:
        limit = threadpool_limits(threads, user_api="blas")
    with limit:
        used = threads or threadpool_info()[0]["num_threads"]
        result, elapsed, cpu, peak = measure(lambda: calibrate(chain, data, method="refine"))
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
        "cpu_seconds": cpu,
        "peak_mib": peak,
        "held_out_mm": float(np.mean(err) * 1000),
        "converged": result.refinement.converged,
        "threads": used,
    }


def run_closed_form(chain, per_joint: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    q = protocol_configs(chain, per_joint, rng)
    poses = add_pose_noise(truth.world_T_base @ truth.chain.fk(q), rng, 0.05, 0.1)
    template = CpcModel.from_chain(chain)
    _, elapsed, cpu, peak = measure(lambda: identify_closed_form(template, q, poses))
    return {
        "joints": chain.n,
        "kind": "pose (closed form only)",
        "rows": len(q),
        "seconds": elapsed,
        "cpu_seconds": cpu,
        "peak_mib": peak,
        "held_out_mm": float("nan"),
        "converged": True,
    }


def _environment(cache: Path) -> dict:
    """The user's environment, with bytecode cached (as an installed package has it) and no
    BLAS thread variable."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.pop(name, None)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PYTHONPYCACHEPREFIX"] = str(cache)
    return env


def _run(command: list[str], env: dict) -> tuple[float, float, float]:
    """(wall time s, CPU time s, peak resident memory GiB) of a child process."""
    start = time.perf_counter()
    child = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    if status:
        raise SystemExit(f"{' '.join(command)} failed (status {status})")
    return time.perf_counter() - start, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 2**20


def _fit_command(urdf, data, out: Path, *options: str) -> list[str]:
    return [sys.executable, "-m", "urdfcal", "fit", str(urdf), str(data), "-o", str(out)] + [
        "--force",
        "--quiet",
        *options,
    ]


def command_cases(tmp: Path, repeats: int, million: bool) -> list[str]:
    """Whole `fit` runs in subprocesses, each beside `import yourdfpy, scipy.optimize` (what
    any yourdfpy tool pays at start-up) in the same rounds; returns the lines to print."""
    env = _environment(tmp / "pycache")
    commands = {
        "baseline": [sys.executable, "-c", "import yourdfpy, scipy.optimize"],
        "PUMA 560, 42 poses": _fit_command(
            ROOT / "sample_robots" / "puma560.urdf",
            ROOT / "sample_robots" / "puma560.csv",
            tmp / "puma.urdf",
        ),
    }
    out = []
    for name, folder, urdf, base_link, tip in REAL:
        where = DATASETS / folder
        if not (where / urdf).exists():
            out.append(f"{name}: skipped ({where} absent)")
            continue
        commands[name] = _fit_command(
            where / urdf,
            where / "measurements.csv",
            tmp / f"{folder}.urdf",
            "--base",
            base_link,
            "--tip",
            tip,
        )
    for command in commands.values():  # warm the bytecode and file caches
        _run(command, env)
    runs: dict[str, list] = {name: [] for name in commands}
    for _ in range(repeats):  # interleaved, so that a load change hits every command
        for name, command in commands.items():
            runs[name].append(_run(command, env))
    median = {k: [statistics.median(r[i] for r in v) for i in (0, 1)] for k, v in runs.items()}
    base, base_cpu = median.pop("baseline")
    load = os.getloadavg()[0]
    out.insert(
        0,
        f"`import yourdfpy, scipy.optimize`: {base:.3f} s ({base_cpu:.3f} s CPU; medians of "
        f"{repeats}; load average {load:.1f})",
    )
    for name, (seconds, cpu) in median.items():
        out.append(
            f"{name}: whole `fit` {seconds:.3f} s ({cpu:.3f} s CPU); ratio to the import "
            f"{seconds / base:.2f} ({cpu / base_cpu:.2f} in CPU time); urdfcal's own share "
            f"{seconds - base:.3f} s ({cpu - base_cpu:.3f} s CPU)"
        )
    if million:
        out.append(million_rows(tmp, env))
    return out


def million_rows(tmp: Path, env: dict, rows: int = 1_000_000) -> str:
    """Peak resident memory and time of `urdfcal fit` on a CSV of ``rows`` full poses of the
    PUMA 560 (6 joints), measured by the kernel for the child process."""
    chain = load_chain(ROOT / "sample_robots" / "puma560.urdf", tip="tool0")
    rng = np.random.default_rng(0)
    truth = perturb_robot(chain, rng)
    data = measurements(chain, truth, random_configs(chain, rows, rng), "pose", rng)
    csv = tmp / "million.csv"
    csv.write_text(write_measurements(csv, data))
    del data
    command = _fit_command(
        ROOT / "sample_robots" / "puma560.urdf", csv, tmp / "million.urdf", "--tip", "tool0"
    )
    elapsed, cpu, peak = _run(command, env)
    return (
        f"`urdfcal fit` of {rows} full poses (6 joints, {csv.stat().st_size / 1e6:.0f} MB CSV): "
        f"{elapsed:.1f} s ({cpu:.1f} s CPU), peak resident memory {peak:.2f} GiB"
    )


def large_data(tmp: Path, rows: int = 1_000_000) -> list[str]:
    """Whole `urdfcal fit` and `urdfcal check` of a CSV of ``rows`` full poses of the PUMA
    560 written by `urdfcal simulate` (the paper's noise, 32 test poses), in subprocesses:
    wall and CPU time and peak resident memory (issue 22: fit under 30 s and 1 GiB, check
    under 20 s), with the load average beside them."""
    env = _environment(tmp / "pycache")
    urdf = ROOT / "sample_robots" / "puma560.urdf"
    csv = tmp / "large.csv"
    simulate = [sys.executable, "-m", "urdfcal", "simulate", str(urdf), "-o", str(csv)]
    simulate += ["--random", str(rows), "--noise-deg", "0.05", "--noise-mm", "0.1", "--force"]
    _run(simulate, env)
    commands = {
        "fit": _fit_command(urdf, csv, tmp / "large.urdf", "--report", str(tmp / "large.json")),
        "check": [sys.executable, "-m", "urdfcal", "check", str(urdf), str(csv)],
    }
    out = []
    for name, command in commands.items():
        load = os.getloadavg()[0]
        elapsed, cpu, peak = _run(command, env)
        out.append(
            f"`urdfcal {name}` of {rows} full poses ({csv.stat().st_size / 1e6:.0f} MB CSV): "
            f"{elapsed:.1f} s ({cpu:.1f} s CPU), peak resident memory {peak:.2f} GiB "
            f"(load average {load:.1f} before, {os.getloadavg()[0]:.1f} after; on a shared "
            "machine the CPU time says more than the wall time)"
        )
    return out


def write_extract_recordings(tmp: Path) -> dict[str, Path]:
    """A 1000 s session of the PUMA 560: 200 stops of 3 s with 2 s moves, joint states at
    250 Hz and a tracker's PoseStamped at 100 Hz (349 300 messages), as a ROS 2 bag with
    MCAP storage (rosbags' writer) and the same raw messages copied into sqlite3 storage."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from urdfcal.simulate.recording import Recording, Topic, session, write_bag

    chain = load_chain(ROOT / "sample_robots" / "puma560.urdf", tip="tool0")
    rng = np.random.default_rng(0)
    configs = random_configs(chain, 200, rng)
    t, q, _ = session(configs, hold_s=3.0, move_s=2.0, rate_hz=250.0)
    tm, qm, _ = session(configs, hold_s=3.0, move_s=2.0, rate_hz=100.0)
    truth = perturb_robot(chain, rng)
    poses = add_pose_noise(truth.world_T_base @ truth.chain.fk(qm), rng, 0.05, 0.1)
    tracker = Topic("/tracker/tool", "geometry_msgs/msg/PoseStamped", tm, poses)
    recording = Recording(t=t, names=chain.names, positions=q, topics=[tracker])
    bags = {"mcap": write_bag(tmp / "session_mcap", recording, "mcap")}
    store = get_typestore(Stores.ROS2_HUMBLE)
    with (
        AnyReader([bags["mcap"]], default_typestore=store) as reader,
        Writer(tmp / "session_sqlite3", version=9, storage_plugin=StoragePlugin.SQLITE3) as out,
    ):
        links = {
            c.id: out.add_connection(c.topic, c.msgtype, typestore=store)
            for c in reader.connections
        }
        for connection, stamp, raw in reader.messages():
            out.write(links[connection.id], stamp, raw)
    bags["sqlite3"] = tmp / "session_sqlite3"
    return bags


#: `urdfcal ARGS`, then the process's own peak resident memory (kB, VmHWM) on stdout: the
#: kernel's ru_maxrss of a child also counts the forking parent's memory.
_PEAK = (
    "import sys\nfrom urdfcal.cli import main\nstatus = main(sys.argv[1:])\n"
    "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0]\n"
    "print(hwm.split()[1])\nsys.exit(status)"
)


def naive_loop(bag: Path) -> int:
    """rosbags' own loop: open the bag, deserialise every message; returns the count."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    count = 0
    with AnyReader([bag], default_typestore=get_typestore(Stores.LATEST)) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    return count


def extract_cases(tmp: Path, repeats: int) -> list[str]:
    """`urdfcal extract` on :func:`write_extract_recordings`' bags: the library call
    (`urdfcal.data.extract.extract`, the bag opened, read, decoded and its plateaus averaged)
    against :func:`naive_loop` in alternating rounds (medians of ``repeats``), then the whole
    command in a subprocess (its wall time and peak resident memory, measured by the
    kernel)."""
    from urdfcal.data.extract import extract
    from urdfcal.data.topics import Source

    start = time.perf_counter()
    bags = write_extract_recordings(tmp)
    out = [f"recordings written in {time.perf_counter() - start:.0f} s"]
    chain = load_chain(ROOT / "sample_robots" / "puma560.urdf", tip="tool0")
    source = Source(pose_topic="/tracker/tool")
    env = _environment(tmp / "pycache")
    for storage, bag in bags.items():
        size = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
        naive, ours = [], []
        for _ in range(repeats):
            begin = time.perf_counter()
            count = naive_loop(bag)
            naive.append(time.perf_counter() - begin)
            begin = time.perf_counter()
            result = extract(chain, bag, source)
            ours.append(time.perf_counter() - begin)
        assert result.counts["rows"] == 200, result.counts
        command = [sys.executable, "-c", _PEAK, "extract"]
        command += [str(ROOT / "sample_robots" / "puma560.urdf"), str(bag), "--tip", "tool0"]
        command += ["--pose-topic", "/tracker/tool", "-o", str(tmp / f"{storage}.csv")]
        start = time.perf_counter()
        child = subprocess.run([*command, "--force", "--quiet"], env=env, capture_output=True)
        elapsed = time.perf_counter() - start
        if child.returncode:
            raise SystemExit(child.stderr.decode())
        peak = int(child.stdout.split()[-1]) / 1024
        a, b = statistics.median(naive), statistics.median(ours)
        out.append(
            f"{storage} ({count} messages, {size:.0f} MB): rosbags' deserialise-every-message "
            f"loop {a:.2f} s, extract {b:.2f} s: {b / a:.2f}x (medians of {repeats}; load "
            f"average {os.getloadavg()[0]:.1f}); whole `urdfcal extract` {elapsed:.2f} s, "
            f"peak resident memory {peak:.0f} MiB"
        )
    return out


def thread_cases(puma, rows_sweep: tuple[int, ...]) -> None:
    """Library fits with 1 and 2 BLAS threads, alternately, with the load average."""
    for n_rows in rows_sweep:
        times = {1: [], 2: []}
        for threads in (1, 2, 1, 2):
            case = run_case(puma, "pose", n_rows, threads=threads)
            times[threads].append((case["seconds"], case["cpu_seconds"]))
        load = os.getloadavg()[0]
        print(
            f"{n_rows:>7} poses ({6 * n_rows * 30:>11,} residuals x parameters): "
            f"1 thread {min(times[1])[0]:7.3f} s, 2 threads {min(times[2])[0]:7.3f} s "
            f"(best of 2; load average {load:.1f})",
            flush=True,
        )


def collision_cases(repeats: int = 5) -> list[str]:
    """The collision model's load (meshes, allowed pairs) and its check per configuration,
    best of ``repeats``, on the bundled 6-axis arm and on the KUKA iiwa's STL meshes."""
    from urdfcal.design.collision import load_collision_model
    from urdfcal.simulate.truth import random_configs

    lines = []
    for path, options in (
        (ROOT / "sample_robots" / "arm6_collision.urdf", {}),
        (
            ROOT / "tests" / "fixtures" / "kuka_iiwa_model.urdf",
            {"base": "lbr_iiwa_link_0", "tip": "lbr_iiwa_link_7"},
        ),
    ):
        chain = load_chain(path, **options)
        load = check = math.inf
        q = random_configs(chain, 200, np.random.default_rng(0))
        for _ in range(repeats):
            start = time.perf_counter()
            model = load_collision_model(chain)
            load = min(load, time.perf_counter() - start)
            start = time.perf_counter()
            model.free(q)
            check = min(check, (time.perf_counter() - start) / len(q))
        lines.append(
            f"{path.name}: collision model loaded in {load:.3f} s, "
            f"{check * 1000:.2f} ms per configuration checked"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="skip the 100 000-row and 10^6-row cases"
    )
    parser.add_argument("--repeats", type=int, default=7, help="runs per command case")
    parser.add_argument("--threads", action="store_true", help="time 1 against 2 BLAS threads")
    parser.add_argument("--library-only", action="store_true", help="skip the whole-command cases")
    parser.add_argument(
        "--extract", action="store_true", help="time only `extract` against rosbags' loop"
    )
    parser.add_argument(
        "--large", action="store_true", help="only `fit` and `check` of 10^6 simulated poses"
    )
    parser.add_argument(
        "--collision", action="store_true", help="only the collision model's load and check"
    )
    args = parser.parse_args()
    if args.collision:
        for line in collision_cases():
            print(line, flush=True)
        return
    if args.large:
        with tempfile.TemporaryDirectory() as folder:  # a 261 MB CSV
            for line in large_data(Path(folder)):
                print(line, flush=True)
        return
    if args.extract:
        with tempfile.TemporaryDirectory() as folder:  # 130 MB of recordings
            for line in extract_cases(Path(folder), repeats=3):
                print(line, flush=True)
        return
    puma = load_chain(ROOT / "sample_robots" / "puma560.urdf", tip="tool0")
    if args.threads:
        thread_cases(
            puma, (42, 1000, 5000, 20000) if args.quick else (42, 1000, 5000, 20000, 100000)
        )
        return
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
    print(
        "| joints | data | rows | fit time (s) | CPU time (s) | peak memory (MiB) "
        "| held-out mean error (mm) |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|")
    for r in results:
        err = "" if np.isnan(r["held_out_mm"]) else f"{r['held_out_mm']:.3f}"
        print(
            f"| {r['joints']} | {r['kind']} | {r['rows']} | {r['seconds']:.3f} | "
            f"{r['cpu_seconds']:.3f} | {r['peak_mib']:.0f} | {err}"
            f"{'' if r['converged'] else ' (not converged)'} |"
        )
    if args.library_only:
        return
    print()
    for line in command_cases(tmp, args.repeats, million=not args.quick):
        print(line, flush=True)
    if not args.quick:
        print()
        for line in extract_cases(tmp, repeats=3):
            print(line, flush=True)


def _print(r: dict) -> None:
    print(
        f"{r['joints']:>3} joints {r['kind']:<24} {r['rows']:>7} rows: {r['seconds']:8.3f} s "
        f"({r['cpu_seconds']:.3f} s CPU), "
        f"peak {r['peak_mib']:7.1f} MiB, held-out {r['held_out_mm']:.4f} mm",
        flush=True,
    )


if __name__ == "__main__":
    main()
