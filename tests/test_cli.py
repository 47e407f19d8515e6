"""The command line end to end, in a temporary folder: simulate → fit → compare with the truth."""

from __future__ import annotations

import difflib
import json
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROBOTS, SAMPLES
from urdfcal.cli import main
from urdfcal.data.reader import read_measurements
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import joint_ranges


def _true_world_T_base(csv: Path) -> np.ndarray:
    for line in csv.read_text().splitlines():
        if line.startswith("# true world_T_base"):
            return np.array([float(v) for v in line.split(":", 1)[1].split()]).reshape(4, 4)
    raise AssertionError("no true world_T_base comment")


def _fit_noise_free(tmp_path: Path, name: str, *simulate_args: str, method: str = "auto") -> dict:
    urdf, base, tip = ROBOTS[name]
    chain_args = (["--base", base] if base else []) + ["--tip", tip]
    data, truth = tmp_path / "d.csv", tmp_path / "true.urdf"
    assert (
        main(
            [
                "simulate",
                str(urdf),
                "-o",
                str(data),
                "--true-urdf",
                str(truth),
                *chain_args,
                *simulate_args,
            ]
        )
        == 0
    )
    out, report = tmp_path / "cal.urdf", tmp_path / "r.json"
    assert (
        main(
            [
                "fit",
                str(urdf),
                str(data),
                "-o",
                str(out),
                "--report",
                str(report),
                "--method",
                method,
                "--quiet",
                *chain_args,
            ]
        )
        == 0
    )
    return {
        "urdf": urdf,
        "data": data,
        "truth": truth,
        "out": out,
        "report": json.loads(report.read_text()),
        "base": base,
        "tip": tip,
    }


def _world_fk(path: Path, base, tip, world_T_base: np.ndarray, q: np.ndarray) -> np.ndarray:
    return world_T_base @ load_chain(path, base=base, tip=tip).fk(q)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_noise_free_fit_recovers_the_true_robot_to_machine_precision(tmp_path, name):
    """Held-out poses within 1e-9 m (the issue's bar is 1e-6 mm) on every robot, through the
    written URDF reloaded from disk and the reported world_T_base."""
    run = _fit_noise_free(tmp_path, name)
    report = run["report"]
    assert report["method"]["path"] == "closed-form+refine"
    assert report["residuals"]["test"]["calibrated"]["position_mm"]["max"] < 1e-6
    # every <axis> is kept, also where the tip link is the last joint's child (iiwa)
    assert all(j["calibrated"]["axis"] == j["nominal"]["axis"] for j in report["joints"])
    chain = load_chain(run["urdf"], base=run["base"], tip=run["tip"])
    q = np.random.default_rng(7).uniform(-1, 1, (50, chain.n)) * 0.5
    got = _world_fk(run["out"], run["base"], run["tip"], np.array(report["world_T_base"]), q)
    expected = _world_fk(run["truth"], run["base"], run["tip"], _true_world_T_base(run["data"]), q)
    assert np.max(np.abs(got[:, :3, 3] - expected[:, :3, 3])) < 1e-9
    assert np.max(np.abs(got[:, :3, :3] - expected[:, :3, :3])) < 1e-9


@pytest.mark.parametrize("method", ["closed-form", "refine"])
def test_each_method_alone_is_exact_on_noise_free_data(tmp_path, method):
    run = _fit_noise_free(tmp_path, "mixed_chain", method=method)
    assert run["report"]["method"]["path"] == method
    assert run["report"]["residuals"]["test"]["calibrated"]["position_mm"]["max"] < 1e-6


@pytest.mark.parametrize("kind", [["--position-only"], ["--targets", "3"]])
def test_position_data_are_recovered_exactly(tmp_path, kind):
    run = _fit_noise_free(tmp_path, "puma560", "--random", "80", *kind)
    report = run["report"]
    assert report["method"]["path"] == "refine"
    assert report["residuals"]["test"]["calibrated"]["position_mm"]["max"] < 1e-6
    assert report["residuals"]["test"]["nominal"]["position_mm"]["mean"] > 0.5
    if kind == ["--position-only"]:  # the measured point is the tip origin of the written URDF
        q = np.random.default_rng(8).uniform(-1, 1, (30, 6))
        W = np.array(report["world_T_base"])
        got = _world_fk(run["out"], None, "tool0", W, q)[:, :3, 3]
        true_W = _true_world_T_base(run["data"])
        expected = _world_fk(run["truth"], None, "tool0", true_W, q)[:, :3, 3]
        assert np.max(np.abs(got - expected)) < 1e-9


def test_export_changes_only_chain_origins(tmp_path):
    """Every line of the written URDF off the chain's edited origins is the input's line."""
    run = _fit_noise_free(tmp_path, "mixed_chain")
    before = run["urdf"].read_text().splitlines()
    after = run["out"].read_text().splitlines()
    changed = [line for line in difflib.ndiff(before, after) if line[:2] in ("- ", "+ ")]
    removed = [line[2:] for line in changed if line.startswith("- ")]
    added = [line[2:] for line in changed if line.startswith("+ ")]
    assert all("<origin" in line for line in removed)
    assert all("<origin" in line for line in added)
    # one <origin> created for j6, which has none in the input
    assert len(added) == len(removed) + 1
    edited = {j["name"] for j in run["report"]["joints"] if j["change"]["translation_mm"] > 0}
    assert edited and "j1" not in edited  # joint 1's origin is kept: world_T_base absorbs it


def test_report_has_the_documented_keys(tmp_path):
    report = _fit_noise_free(tmp_path, "scara")["report"]
    for key in (
        "urdfcal_version",
        "inputs",
        "chain",
        "data",
        "method",
        "world_T_base",
        "joints",
        "residuals",
        "closed_form",
        "refinement",
        "export_check",
    ):
        assert key in report
    assert np.array(report["world_T_base"]).shape == (4, 4)
    joint = report["joints"][1]
    assert set(joint) == {"name", "type", "nominal", "calibrated", "change"}
    assert set(joint["nominal"]) == {"xyz", "rpy", "axis"}
    for split in ("train", "test"):
        for which in ("nominal", "calibrated"):
            assert set(report["residuals"][split][which]["position_mm"]) >= {"mean", "rms", "max"}


def test_default_output_goes_to_the_current_folder_and_is_not_overwritten(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    urdf, csv = SAMPLES / "scara.urdf", SAMPLES / "scara.csv"
    assert main(["fit", str(urdf), str(csv), "--quiet"]) == 0
    written = tmp_path / "scara_calibrated.urdf"
    assert written.is_file()
    before = written.read_bytes()
    assert main(["fit", str(urdf), str(csv), "--quiet"]) == 2
    assert written.read_bytes() == before
    assert main(["fit", str(urdf), str(csv), "--quiet", "--force"]) == 0


def test_bundled_samples_calibrate_to_the_noise_level(tmp_path):
    """The ready measurement files (paper's level-2 noise) give sub-0.2 mm held-out means."""
    for name in ("puma560", "scara", "gantry"):
        report_path = tmp_path / f"{name}.json"
        assert (
            main(
                [
                    "fit",
                    str(SAMPLES / f"{name}.urdf"),
                    str(SAMPLES / f"{name}.csv"),
                    "-o",
                    str(tmp_path / f"{name}.urdf"),
                    "--report",
                    str(report_path),
                    "--quiet",
                ]
            )
            == 0
        )
        test = json.loads(report_path.read_text())["residuals"]["test"]
        assert test["calibrated"]["position_mm"]["mean"] < 0.2
        assert (
            test["nominal"]["position_mm"]["mean"] > 10 * test["calibrated"]["position_mm"]["mean"]
        )


def test_show_prints_the_chain(capsys):
    assert main(["show", str(SAMPLES / "mixed_chain.urdf"), "--tip", "tool0"]) == 0
    out = capsys.readouterr().out
    assert "RRPRRR" in out
    for name in ("j1", "j2", "j3", "j4", "j5", "j6", "bracket_joint", "tool0_joint"):
        assert name in out
    line_j2 = next(line for line in out.splitlines() if line.startswith("j2 "))
    assert " -1 " in line_j2  # anti-parallel to j1: its sign flips


def test_simulate_protocol_has_the_papers_shape(tmp_path):
    data = tmp_path / "d.csv"
    assert (
        main(
            [
                "simulate",
                str(SAMPLES / "puma560.urdf"),
                "-o",
                str(data),
                "--per-joint",
                "7",
                "--test",
                "32",
                "--noise-deg",
                "0.05",
                "--noise-mm",
                "0.1",
            ]
        )
        == 0
    )
    chain = load_chain(SAMPLES / "puma560.urdf")
    m, _ = read_measurements(data, chain.joints)
    assert len(m.train.q) == 42 and len(m.test.q) == 32
    lo = np.array([j.lower for j in chain.joints])
    hi = np.array([j.upper for j in chain.joints])
    assert np.all((m.q >= lo) & (m.q <= hi))
    lo, hi = joint_ranges(chain)  # a revolute range wider than a turn is cut to one turn
    for i in range(1, 6):  # joint i's block holds the joints before it
        block = m.train.q[7 * i : 7 * i + 7]
        assert np.all(block[:, :i] == block[0, :i])
        assert np.ptp(block[:, i]) > 0.8 * (hi[i] - lo[i])


def test_simulate_keeps_huge_revolute_limits_to_one_turn(tmp_path):
    """Some URDFs write 'continuous' as revolute with limits of ±1e16 rad."""
    huge = (SAMPLES / "scara.urdf").read_text()
    start = huge.index('name="joint_4"')
    lower = huge.index('lower="', start)
    end = huge.index('"', huge.index('upper="', start) + 7)
    huge = huge[:lower] + 'lower="-1e+16" upper="1e+16' + huge[end:]
    urdf, data = tmp_path / "r.urdf", tmp_path / "d.csv"
    urdf.write_text(huge)
    assert main(["simulate", str(urdf), "-o", str(data)]) == 0
    assert main(["fit", str(urdf), str(data), "-o", str(tmp_path / "c.urdf"), "--quiet"]) == 0


@pytest.mark.parametrize("kind", [["--position-only"], ["--targets", "3"]])
def test_planar_arm_position_data_keep_the_unobservable_shift_nominal(tmp_path, kind):
    """On a SCARA every axis is vertical: a shift of the base along them looks exactly like
    a shift of the measured points. It must stay out of the tool (and the targets)."""
    run = _fit_noise_free(tmp_path, "scara", "--random", "80", *kind)
    report = run["report"]
    tool = next(j for j in report["joints"] if j["name"] == "tool0_joint")
    assert tool["change"]["translation_mm"] < 10.0
    if "targets" in report:
        for target in report["targets"].values():
            assert np.linalg.norm(target["tip_xyz_m"]) < 0.2  # simulated within ±0.1 m


def test_nominal_residuals_show_a_wrong_tool_with_position_data(tmp_path):
    """Plain x, y, z measure the tip origin: the nominal fit frees only the base."""
    urdf = SAMPLES / "puma560.urdf"
    data = tmp_path / "d.csv"
    assert (
        main(
            [
                "simulate",
                str(urdf),
                "-o",
                str(data),
                "--position-only",
                "--random",
                "60",
                "--offset-mm",
                "0",
                "--tilt-deg",
                "0",
            ]
        )
        == 0
    )
    text = urdf.read_text()
    start = text.index('name="tool0_joint"')
    xyz = text.index('xyz="', start) + 5
    wrong = tmp_path / "wrong_tool.urdf"
    wrong.write_text(text[:xyz] + "0.02" + text[text.index(" ", xyz) :])
    report = tmp_path / "r.json"
    assert (
        main(
            [
                "fit",
                str(wrong),
                str(data),
                "-o",
                str(tmp_path / "c.urdf"),
                "--report",
                str(report),
                "--quiet",
            ]
        )
        == 0
    )
    nominal = json.loads(report.read_text())["residuals"]["train"]["nominal"]["position_mm"]
    assert nominal["mean"] > 5.0


def test_exact_orientations_with_noisy_positions_still_fit(tmp_path):
    """The orientation noise estimate must not collapse so far below the position noise
    that parameters drop out of the rank."""
    data = tmp_path / "d.csv"
    assert (
        main(
            [
                "simulate",
                str(SAMPLES / "scara.urdf"),
                "-o",
                str(data),
                "--noise-deg",
                "0",
                "--noise-mm",
                "0.5",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "fit",
                str(SAMPLES / "scara.urdf"),
                str(data),
                "-o",
                str(tmp_path / "c.urdf"),
                "--quiet",
            ]
        )
        == 0
    )


def _fit_file(tmp_path: Path, urdf: Path, data: Path, *flags: str) -> dict:
    """Run `fit` on a file into tmp_path and return its report."""
    report = tmp_path / "r.json"
    argv = ["fit", str(urdf), str(data), "-o", str(tmp_path / "c.urdf"), "--report", str(report)]
    assert main([*argv, "--quiet", *flags]) == 0
    return json.loads(report.read_text())


def _edit_csv(source: Path, target: Path, edit) -> None:
    """Copy a measurements CSV, letting ``edit(line_number, cells, header)`` change rows."""
    lines = source.read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    header = lines[first].split(",")
    out = lines[: first + 1]
    for number, line in enumerate(lines[first + 1 :], start=first + 2):
        cells = line.split(",")
        edit(number, cells, header)
        out.append(",".join(cells))
    target.write_text("\n".join(out) + "\n")


def test_gross_outliers_are_listed_with_their_lines_under_the_default_loss(tmp_path):
    clean, dirty = tmp_path / "d.csv", tmp_path / "dirty.csv"
    assert (
        main(
            [
                "simulate",
                str(SAMPLES / "puma560.urdf"),
                "-o",
                str(clean),
                "--random",
                "60",
                "--noise-deg",
                "0.05",
                "--noise-mm",
                "0.1",
                "--seed",
                "3",
            ]
        )
        == 0
    )
    bad = {9, 21, 37}

    def shift(number, cells, header):
        if number in bad:
            cells[header.index("x")] = repr(float(cells[header.index("x")]) + 0.02)

    _edit_csv(clean, dirty, shift)
    report = _fit_file(tmp_path, SAMPLES / "puma560.urdf", dirty)
    listed = {o["line"] for o in report["refinement"]["outliers"]}
    assert listed == bad


def test_a_target_seen_only_in_test_rows_is_left_out(tmp_path, capsys):
    dirty = tmp_path / "t.csv"

    def hide(number, cells, header):
        if cells[header.index("split")] == "train":
            for c in ("x_3", "y_3", "z_3"):
                cells[header.index(c)] = ""

    _edit_csv(SAMPLES / "arm7_targets.csv", dirty, hide)
    capsys.readouterr()
    report = _fit_file(tmp_path, SAMPLES / "arm7.urdf", dirty)  # --quiet: warnings in the report
    assert capsys.readouterr() == ("", "")
    assert any("target(s) 3 never seen in a train row" in w for w in report["data"]["warnings"])
    assert (
        main(
            [
                "fit",
                str(SAMPLES / "arm7.urdf"),
                str(dirty),
                "-o",
                str(tmp_path / "c.urdf"),
                "--force",
            ]
        )
        == 0
    )
    assert "warning: target(s) 3 never seen in a train row" in capsys.readouterr().err
    r = report
    assert set(r["targets"]) == {"1", "2"}
    assert r["residuals"]["test"]["calibrated"]["position_mm"]["mean"] < 0.2


def test_simulate_writes_the_units_it_is_given(tmp_path):
    data = tmp_path / "d.csv"
    urdf = SAMPLES / "stanford_arm.urdf"
    assert (
        main(["simulate", str(urdf), "-o", str(data), "--angle-unit", "deg", "--length-unit", "mm"])
        == 0
    )
    assert "# units: revolute joints in deg" in data.read_text()
    report = tmp_path / "r.json"
    assert (
        main(
            [
                "fit",
                str(urdf),
                str(data),
                "--angle-unit",
                "deg",
                "--length-unit",
                "mm",
                "-o",
                str(tmp_path / "c.urdf"),
                "--report",
                str(report),
                "--quiet",
            ]
        )
        == 0
    )
    test = json.loads(report.read_text())["residuals"]["test"]["calibrated"]["position_mm"]
    assert test["max"] < 1e-6


def test_quiet_plan_prints_nothing_not_even_its_warnings(tmp_path, capsys):
    """--quiet means nothing but errors (plan; fit above): its warnings are left out too."""
    poses = tmp_path / "p.csv"
    argv = ["plan", str(SAMPLES / "puma560.urdf"), "-o", str(poses), "--per-joint", "3"]
    capsys.readouterr()
    assert main([*argv, "--position-only"]) == 0
    assert "urdfcal: warning: position data: fit uses least squares" in capsys.readouterr().err
    assert main([*argv, "--position-only", "--force", "--quiet"]) == 0
    assert capsys.readouterr() == ("", "")
    assert poses.exists()


@pytest.mark.parametrize(("flag", "status"), [("--help", 0), ("--bogus", 2)])
def test_make_samples_help_writes_nothing(flag, status):
    """scripts/make_samples.py --help (or a bad option) prints and exits: no sample file
    is regenerated."""
    import os
    import subprocess
    import sys

    before = {p: p.stat().st_mtime_ns for p in SAMPLES.glob("*.csv")}
    script = SAMPLES.parent / "scripts" / "make_samples.py"
    env = {**os.environ, "PYTHONPATH": str(SAMPLES.parent)}
    done = subprocess.run(
        [sys.executable, str(script), flag], capture_output=True, text=True, env=env, timeout=60
    )
    assert done.returncode == status, done.stderr
    assert "usage: make_samples.py" in done.stdout + done.stderr
    assert {p: p.stat().st_mtime_ns for p in SAMPLES.glob("*.csv")} == before
