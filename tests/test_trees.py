"""Several tips in one fit (issue 20, item 2): two arms on a shared torso, one tracker."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.conftest import FIXTURES
from urdfcal import (
    TreeData,
    check_tree,
    fit_tree,
    read_tree_measurements,
    simulate_tree,
)
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.data.writer import write_measurements
from urdfcal.errors import IdentificationError, MeasurementError, UrdfError
from urdfcal.identify.prior import Prior
from urdfcal.robot.tree import load_tree
from urdfcal.simulate.tree_simulation import reload_tree
from urdfcal.simulate.truth import random_configs

URDF = FIXTURES / "dual_arm.urdf"
TIPS = ("left_tool", "right_tool")


@functools.cache
def _tree(base: str | None = None):
    """The two-arm tree below ``base``, read once (a Tree is immutable)."""
    return load_tree(str(URDF), base, TIPS)


def _largest_error(tree, cal, truth, rng) -> tuple[float, float]:
    """Largest position (m) and rotation-matrix entry error of the written URDF's FK,
    placed by its world_T_base, against the truth, over random configurations of both
    chains."""
    written = reload_tree(cal.export.text, tree)
    position = rotation = 0.0
    for k, chain in enumerate(tree.chains):
        q = rng.uniform(-1.0, 1.0, size=(50, chain.n)) * 0.9
        q[:, 0] = rng.uniform(0.0, 0.4, 50)  # the lift's stroke
        got = cal.export.world_T_base @ written.chains[k].fk(q)
        want = truth.world_T_tip(k, q)
        position = max(position, float(np.max(np.abs(got[:, :3, 3] - want[:, :3, 3]))))
        rotation = max(rotation, float(np.max(np.abs(got[:, :3, :3] - want[:, :3, :3]))))
    return position, rotation


@pytest.mark.parametrize("position_only", [False, True])
def test_noise_free_tree_is_recovered_through_both_chains(position_only):
    tree = _tree()
    sim = simulate_tree(
        tree, rows=70, test=10, seed=3, noise_mm=0.0, noise_deg=0.0, position_only=position_only
    )
    cal = fit_tree(tree, sim.measured)
    position, rotation = _largest_error(tree, cal, sim.truth, np.random.default_rng(0))
    assert position < 1e-9
    if not position_only:
        assert rotation < 1e-9
    # the torso is fitted once: its parameters appear once, shared by both tips
    names = cal.fit.names
    assert sum(n.startswith("torso_lift.") for n in names) == 2  # prismatic: two tilts
    assert [n for n in names if n.startswith("torso_yaw@")] and len(set(names)) == len(names)
    pose_count = 6 + 2 + (4 + 5 * 4) + (6 + 5 * 4)
    assert cal.fit.rank == len(names) == (pose_count if not position_only else len(names))
    report = cal.report
    assert report["tree"]["shared_joints"] == ["torso_lift", "torso_yaw"]
    for tip in TIPS:
        entry = report["tips"][tip]
        assert entry["train"]["position_rms_mm"] < 1e-6
        assert "torso_yaw" in entry["corrections"] and entry["parameters"]
        assert entry["export_check"]["max_position_mm"] < 1e-6


@pytest.mark.parametrize(("base", "shared"), [("chest_link", 0), ("torso_lift_link", 1)])
def test_a_revolute_trunk_or_none(base, shared):
    tree = _tree(base)
    assert tree.trunk == shared
    sim = simulate_tree(tree, rows=60, test=0, seed=1, noise_mm=0.0, noise_deg=0.0)
    cal = fit_tree(tree, sim.measured)
    if not shared:  # each arm has its own base
        assert {"base@left_tool.x", "base@right_tool.x"} <= set(cal.fit.names)
    else:  # the second arm's mount on the yaw is free in all six directions
        assert "torso_yaw@right_tool.rot_z" in cal.fit.names
        assert "torso_yaw@left_tool.rot_z" not in cal.fit.names
    written = reload_tree(cal.export.text, tree)
    rng = np.random.default_rng(2)
    for k, chain in enumerate(tree.chains):
        q = rng.uniform(-1.0, 1.0, size=(30, chain.n))
        got = cal.export.world_T_base @ written.chains[k].fk(q)
        assert np.max(np.abs(got - sim.truth.world_T_tip(k, q))) < 1e-9


def test_known_base_calibrates_the_first_joint():
    tree = _tree()
    sim = simulate_tree(tree, rows=60, test=0, seed=2, noise_mm=0.0, noise_deg=0.0)
    base = sim.truth.world_T_base
    cal = fit_tree(tree, sim.measured, world_T_base=base)
    assert np.array_equal(cal.export.world_T_base, base)
    assert "torso_lift" in cal.export.origins
    written = reload_tree(cal.export.text, tree)
    q = sim.measured.of_tip(tree, 0).q
    got = base @ written.chains[0].fk(q)
    assert np.max(np.abs(got - sim.truth.world_T_tip(0, q))) < 1e-9


def test_check_scores_each_tip_and_the_truth_fits_to_the_noise():
    tree = _tree()
    sim = simulate_tree(tree, rows=40, test=8, seed=4, noise_mm=0.0, noise_deg=0.0)
    truth = reload_tree(sim.true_urdf(), tree)
    result = check_tree(truth, sim.measured)
    for tip in TIPS:
        assert result["tips"][tip]["train"]["rows"] == 20
        assert result["tips"][tip]["test"]["rows"] == 4
        assert result["tips"][tip]["test"]["position_max_mm"] < 1e-6
    nominal = check_tree(tree, sim.measured)
    assert all(nominal["tips"][t]["train"]["position_rms_mm"] > 0.1 for t in TIPS)


def _write(tmp_path: Path, *args: str) -> Path:
    data = tmp_path / "d.csv"
    argv = ["simulate", str(URDF), "-o", str(data), "--tip", TIPS[0], "--tip", TIPS[1]]
    assert main([*argv, *args]) == 0
    return data


def test_cli_simulate_fit_check(tmp_path, capsys):
    data = _write(
        tmp_path, "--random", "60", "--test", "8", "--true-urdf", str(tmp_path / "t.urdf")
    )
    text = data.read_text()
    assert text.splitlines()[3].endswith(",split,tip")
    before = URDF.read_bytes()
    out, report, overlay = tmp_path / "c.urdf", tmp_path / "r.json", tmp_path / "o.yaml"
    argv = ["fit", str(URDF), str(data), "--tip", TIPS[0], "--tip", TIPS[1], "-o", str(out)]
    assert main([*argv, "--report", str(report), "--overlay", str(overlay)]) == 0
    assert URDF.read_bytes() == before
    printed = capsys.readouterr().out
    assert "shared joints (fitted once): torso_lift, torso_yaw" in printed
    assert "model: the data determine every link parameter" in printed
    # byte-preserving: only <origin> lines change
    changed = [
        line for a, line in zip(before.splitlines(), out.read_bytes().splitlines()) if a != line
    ]
    assert changed and all(b"<origin" in line for line in changed)
    assert len(before.splitlines()) == len(out.read_bytes().splitlines())
    document = json.loads(report.read_text())
    assert set(document["tips"]) == set(TIPS)
    yaml_text = overlay.read_text()
    for joint in ("torso_yaw", "left_j3", "right_j3", "left_tool_joint", "right_tool_joint"):
        assert f"  {joint}:" in yaml_text
    capsys.readouterr()
    assert main(["check", str(out), str(data), "--tip", TIPS[0], "--tip", TIPS[1]]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith("  right_tool test: 4 rows") for line in lines)
    argv = ["check", str(out), str(data), "--tip", TIPS[0], "--tip", TIPS[1]]
    assert main([*argv, "--world-T-base", str(report), "--split", "test"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "world_T_base from the report" in lines[0] and len(lines) == 3


def test_a_tip_never_measured_is_named(tmp_path, capsys):
    data = _write(tmp_path, "--random", "40", "--test", "0")
    lines = data.read_text().splitlines()
    kept = [line for line in lines if not line.endswith(",right_tool")]
    data.write_text("\n".join(kept) + "\n")
    argv = ["fit", str(URDF), str(data), "--tip", TIPS[0], "--tip", TIPS[1], "-o"]
    assert main([*argv, str(tmp_path / "c.urdf")]) == 2
    err = capsys.readouterr().err
    assert "no train row measures tip 'right_tool'" in err and "right_j1" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c.urdf").exists()


def test_a_joint_that_never_moves_is_named_and_a_prior_holds_it():
    tree = _tree()
    sim = simulate_tree(tree, rows=60, test=0, seed=5, noise_mm=0.0, noise_deg=0.0)
    data, right = sim.measured.data, sim.measured.tip == 1
    q, poses = data.q.copy(), data.poses.copy()
    q[:, tree.joint_names.index("right_j1")] = 0.3
    poses[right] = sim.truth.world_T_tip(1, q[right][:, tree.columns(1)])
    frozen = TreeData(
        Measurements.of_rows(tree.joints, q, poses=poses, split=data.split), sim.measured.tip
    )
    with pytest.raises(IdentificationError, match="right_j1 never move"):
        fit_tree(tree, frozen)
    angle = np.deg2rad(0.5)
    prior = Prior(length_m=0.002, angle_rad=angle, zero_rad=angle)
    cal = fit_tree(tree, frozen, sigma_mm=0.01, sigma_deg=0.001, prior=prior)
    assert cal.fit.rank == len(cal.fit.names)
    assert cal.report["prior"] == {"length_mm": 2.0, "angle_deg": 0.5}
    assert cal.report["tips"]["right_tool"]["train"]["position_rms_mm"] < 1e-3
    std = dict(zip(cal.fit.names, cal.fit.std, strict=True))
    assert 0.2 * angle < std["right_j1.rot_x"] <= angle  # held by the prior, not the rows
    assert std["left_j1.rot_x"] < 0.01 * angle  # the left arm's rows determine it


def test_a_tip_point_on_the_last_axis_is_named():
    tree = load_tree(str(URDF), None, ("left_link5", "right_link5"))
    sim = simulate_tree(tree, rows=60, test=0, seed=5, noise_mm=0.0, position_only=True)
    with pytest.raises(IdentificationError, match="lies on its last joint's axis"):
        fit_tree(tree, sim.measured)


def test_cli_known_base_identity(tmp_path):
    tree = _tree()
    sim = simulate_tree(tree, rows=50, test=0, seed=6, noise_mm=0.0, noise_deg=0.0)
    data = sim.measured.data
    base_frame = np.linalg.inv(sim.truth.world_T_base) @ data.poses  # rows in base coordinates
    moved = TreeData(
        Measurements.of_rows(tree.joints, data.q, poses=base_frame, split=data.split),
        sim.measured.tip,
    )
    csv = tmp_path / "d.csv"
    tips = np.asarray(TIPS)[moved.tip]
    csv.write_text(write_measurements(csv, moved.data, extra_columns={"tip": tips}))
    out = tmp_path / "c.urdf"
    argv = ["fit", str(URDF), str(csv), "--tip", TIPS[0], "--tip", TIPS[1], "-o", str(out)]
    assert main([*argv, "--world-T-base", "identity", "--quiet"]) == 0
    written = reload_tree(out.read_bytes(), tree)
    q = sim.measured.of_tip(tree, 1).q
    got = written.chains[1].fk(q)  # no world_T_base: joint 1's origin holds it
    want = np.linalg.inv(sim.truth.world_T_base) @ sim.truth.world_T_tip(1, q)
    assert np.max(np.abs(got - want)) < 1e-9


def test_rows_of_another_tip_and_bad_trees_are_refused(tmp_path):
    data = _write(tmp_path, "--random", "20", "--test", "0")
    data.write_text(data.read_text().replace(",right_tool\n", ",right_toool\n", 1))
    tree = _tree()
    with pytest.raises(MeasurementError, match="tip 'right_toool' is not one of"):
        read_tree_measurements(data, tree)
    data.write_text(data.read_text().replace(",tip\n", ",tool\n", 1))
    with pytest.raises(MeasurementError, match="no 'tip' column; with several --tip"):
        read_tree_measurements(data, tree)
    for tips in [("left_tool", "left_link3"), ("left_link3", "left_tool")]:
        with pytest.raises(UrdfError) as err:
            load_tree(str(URDF), None, tips)
        assert str(err.value) == (
            "dual_arm.urdf: tip 'left_link3' lies on the chain from 'base_link' to tip "
            "'left_tool'; give tips on separate branches (or fit that chain alone)"
        )
    with pytest.raises(UrdfError) as err:  # on the chest, off the right arm's chain
        load_tree(str(URDF), None, ("left_mount_link", "right_tool"))
    assert str(err.value) == (
        "dual_arm.urdf: tip 'left_mount_link' adds no actuated joint below the joints the "
        "chains from 'base_link' share (torso_lift, torso_yaw); give tips on separate branches"
    )
    with pytest.raises(UrdfError, match="given twice"):
        load_tree(str(URDF), None, ("left_tool", "left_tool"))


def test_several_tips_are_refused_where_not_supported(tmp_path, capsys):
    data = _write(tmp_path, "--random", "20", "--test", "0")
    tips = ["--tip", TIPS[0], "--tip", TIPS[1]]
    assert main(["fit", str(URDF), str(data), *tips, "--compliance", "on"]) == 2
    assert "--compliance is not available with several --tip" in capsys.readouterr().err
    assert main(["fit", str(URDF), str(data), *tips, "--fix", "left_j1.q"]) == 2
    assert "unknown parameter 'left_j1.q' for --free/--fix" in capsys.readouterr().err
    assert main(["fit", str(URDF), str(data), *tips, "--model", "offsets"]) == 2
    assert "--model offsets is not available with several --tip" in capsys.readouterr().err
    assert main(["plan", str(URDF), *tips, "-o", str(tmp_path / "p.csv"), "--per-joint", "3"]) == 2
    assert "--per-joint is not available with several --tip" in capsys.readouterr().err
    assert not (tmp_path / "p.csv").exists()


def test_cli_plan_writes_rows_of_each_tip(tmp_path, capsys):
    tips, out = ["--tip", TIPS[0], "--tip", TIPS[1]], tmp_path / "p.csv"
    argv = ["plan", str(URDF), *tips, "-o", str(out), "--random", "30", "--candidates", "150"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"  {TIPS[0]}: " in printed and "predicted after calibration" in printed
    lines = [line for line in out.read_text().splitlines() if not line.startswith("#")]
    assert lines[0].endswith(",tip") and len(lines) == 31
    assert {line.rsplit(",", 1)[1] for line in lines[1:]} == set(TIPS)
    # measured (the joints as planned, the other branch blank), the file reads as tree rows
    tree = _tree()
    sim = simulate_tree(tree, rows=2, test=0, seed=1)  # only its truth is used
    header, rows = lines[0].split(","), [line.split(",") for line in lines[1:]]
    measured = []
    for cells in rows:
        k = TIPS.index(cells[-1])
        q = np.array([float(cells[header.index(n)]) for n in tree.chains[k].names])
        pose = sim.truth.world_T_tip(k, q[None])[0]
        xyzw = Rotation.from_matrix(pose[:3, :3]).as_quat()
        measured.append(
            ",".join([*cells[:-1], *(repr(float(v)) for v in [*pose[:3, 3], *xyzw]), cells[-1]])
        )
    data = tmp_path / "m.csv"
    data.write_text(",".join([*header[:-1], "x", "y", "z", "qx", "qy", "qz", "qw", "tip"]) + "\n")
    data.write_text(data.read_text() + "\n".join(measured) + "\n")
    cal = fit_tree(tree, read_tree_measurements(data, tree))
    assert all(cal.report["tips"][t]["train"]["position_max_mm"] < 1e-6 for t in TIPS)


def test_the_ready_measurement_file_fits():
    tree = _tree()
    measured = read_tree_measurements(FIXTURES / "dual_arm.csv", tree)
    cal = fit_tree(tree, measured)
    for tip in TIPS:
        assert cal.report["tips"][tip]["test"]["position_rms_mm"] < 0.2
    assert 0.03 < cal.report["sigma"]["position_mm"] < 0.09  # U[±0.1 mm]: std 0.058


def test_an_outlier_row_is_listed_under_its_tip():
    tree = _tree()
    sim = simulate_tree(tree, rows=60, test=0, seed=8)
    data = sim.measured.data
    poses = data.poses.copy()
    row = int(np.flatnonzero(sim.measured.tip == 1)[3])
    poses[row, :3, 3] += 0.005  # 5 mm off, against 0.1 mm noise
    bad = TreeData(
        Measurements.of_rows(tree.joints, data.q, poses=poses, split=data.split), sim.measured.tip
    )
    report = fit_tree(tree, bad).report
    assert [o["line"] for o in report["tips"]["right_tool"]["outliers"]] == [data.lines[row]]
    assert report["tips"]["left_tool"]["outliers"] == []


@pytest.mark.slow
def test_with_noise_the_tree_fit_is_within_5_percent_of_the_reference():
    """scripts/tree_efficiency.py on three seeds of its middle noise level."""
    import importlib.util

    path = URDF.parents[2] / "scripts" / "tree_efficiency.py"
    spec = importlib.util.spec_from_file_location("tree_efficiency", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    script.LEVELS = ((0.05, 0.1),)
    (row,) = script.run(3)
    assert row[-1] < 1.05, row


def test_outputs_are_checked_before_anything_is_written(tmp_path, capsys):
    data = _write(tmp_path, "--random", "40", "--test", "0")
    out = tmp_path / "c.urdf"
    argv = ["fit", str(URDF), str(data), "--tip", TIPS[0], "--tip", TIPS[1], "-o", str(out)]
    assert main([*argv, "--report", str(out)]) == 2
    assert "same path" in capsys.readouterr().err and not out.exists()
    (tmp_path / "r.json").write_text("keep")
    assert main([*argv, "--report", str(tmp_path / "r.json")]) == 2
    assert "exists" in capsys.readouterr().err and not out.exists()
    assert (tmp_path / "r.json").read_text() == "keep"


def test_units_of_the_written_csv_round_trip(tmp_path):
    units = ["--angle-unit", "deg", "--length-unit", "mm"]
    data = _write(tmp_path, "--random", "50", "--test", "0", "--noise-mm", "0", "--noise-deg", "0")
    deg = tmp_path / "deg.csv"
    argv = ["simulate", str(URDF), "-o", str(deg), "--tip", TIPS[0], "--tip", TIPS[1]]
    noise = ["--noise-mm", "0", "--noise-deg", "0"]
    assert main([*argv, "--random", "50", "--test", "0", *noise, *units]) == 0
    assert "# units: revolute joints in deg" in deg.read_text()
    tree = _tree()
    plain = read_tree_measurements(data, tree)
    read = read_tree_measurements(deg, tree, angle_unit="deg", length_unit="mm")
    assert np.max(np.abs(read.data.q - plain.data.q)) < 1e-12
    assert np.max(np.abs(read.data.poses - plain.data.poses)) < 1e-12
    assert main([*argv, "--force", "--mount-mm", "50"]) == 2


def _held_out_mm(cal, sim, seed: int = 9) -> float:
    """Mean held-out 3-D tip position error (mm) over both tips, in the measurement frame,
    at 100 random configurations of each chain."""
    rng, errors = np.random.default_rng(seed), []
    for k, (model, chain) in enumerate(zip(cal.fit.models, _tree().chains, strict=True)):
        q = random_configs(chain, 100, rng)
        errors.append(
            np.linalg.norm(model.fk(q)[:, :3, 3] - sim.truth.world_T_tip(k, q)[:, :3, 3], axis=1)
        )
    return float(np.mean(np.concatenate(errors)) * 1000.0)


def test_model_auto_chooses_the_evidence_prior_on_few_noisy_points():
    """40 positions with 1.5 mm noise, split between the tips: the evidence of the stacked
    problem asks for a prior (as a single chain's would), which generalises better than the
    complete set; plentiful noise-free rows drop it (the noise-free tests above)."""
    tree = _tree()
    sim = simulate_tree(
        tree, rows=40, test=0, seed=1, noise_mm=1.5, position_only=True, offset_mm=0.5, tilt_deg=0.1
    )
    auto, full = fit_tree(tree, sim.measured), fit_tree(tree, sim.measured, model="full")
    selection = auto.report["selection"]
    assert selection["model"] == "auto" and selection["mean_shrinkage"] >= 0.1
    assert selection["decision"].startswith("few data for the complete set")
    assert auto.report["prior"] == selection["prior"] and selection["prior"]["length_mm"] > 0
    assert auto.fit.prior is not None and full.fit.prior is None
    assert full.report["selection"] == {"model": "full", "decision": "the complete minimal set"}
    assert _held_out_mm(auto, sim) < 0.8 * _held_out_mm(full, sim)
    with pytest.raises(IdentificationError, match="--model offsets is not available"):
        fit_tree(tree, sim.measured, model="offsets")


def test_model_auto_drops_the_prior_with_plentiful_rows():
    tree = _tree()
    sim = simulate_tree(tree, rows=70, test=0, seed=3)
    selection = fit_tree(tree, sim.measured).report["selection"]
    assert selection["decision"].startswith("the data determine every link parameter")
    assert selection["mean_shrinkage"] < 0.1 and "prior" not in selection


def _blank_other_branches(text: str, tree) -> str:
    """The CSV ``text`` with every row's cells of the other branches' own joints emptied."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    header = lines[start].split(",")
    out = lines[: start + 1]
    for line in lines[start + 1 :]:
        cells = line.split(",")
        k = TIPS.index(cells[header.index("tip")])
        for j, chain in enumerate(tree.chains):
            for name in chain.names[tree.trunk :] if j != k else ():
                cells[header.index(name)] = ""
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def test_rows_may_leave_the_other_branches_joints_blank(tmp_path):
    tree = _tree()
    sim = simulate_tree(tree, rows=60, test=4, seed=3, noise_mm=0.0, noise_deg=0.0)
    full, blank = tmp_path / "full.csv", tmp_path / "blank.csv"
    full.write_text(sim.csv_text(full))
    blank.write_text(_blank_other_branches(full.read_text(), tree))
    assert ",,,,," in blank.read_text()
    read = read_tree_measurements(blank, tree)
    assert np.isnan(read.data.q).sum() == 64 * 5
    for k in range(2):
        assert np.array_equal(read.of_tip(tree, k, None).q, sim.measured.of_tip(tree, k, None).q)
    cal = fit_tree(tree, read)
    assert cal.export.text == fit_tree(tree, read_tree_measurements(full, tree)).export.text
    position, rotation = _largest_error(tree, cal, sim.truth, np.random.default_rng(0))
    assert position < 1e-9 and rotation < 1e-9
    lines = blank.read_text().splitlines()
    row = next(i for i, line in enumerate(lines) if line.endswith(",left_tool"))
    for joint in ("left_j2", "torso_yaw"):  # its own branch's, the shared trunk's
        cells = lines[row].split(",")
        cells[lines[3].split(",").index(joint)] = ""
        broken = tmp_path / f"{joint}.csv"
        broken.write_text("\n".join([*lines[:row], ",".join(cells), *lines[row + 1 :]]) + "\n")
        message = f"line {row + 1}, column '{joint}' is empty"  # (the trunk's: never optional)
        with pytest.raises(MeasurementError, match=message):
            read_tree_measurements(broken, tree)


def test_free_and_fix_by_tree_name():
    """--fix holds a parameter nominal (the truth moved it: residuals remain); freeing one
    of a pair the rows confuse and fixing the other recovers the same FK exactly."""
    tree = _tree()
    sim = simulate_tree(tree, rows=60, test=0, seed=3, noise_mm=0.0, noise_deg=0.0)
    fixed = fit_tree(tree, sim.measured, fix=("left_j3.x", "torso_yaw@right_tool.rot_z"))
    assert len(fixed.fit.names) == 56 and "left_j3.x" not in fixed.fit.names
    assert fixed.report["selection"]["fix"] == ["left_j3.x", "torso_yaw@right_tool.rot_z"]
    assert "mean_shrinkage" not in fixed.report["selection"]  # no evidence: set by hand
    assert fixed.report["tips"]["left_tool"]["train"]["position_rms_mm"] > 0.1
    with pytest.raises(IdentificationError, match=r"left_j1\.y, left_j3\.z: only one"):
        fit_tree(tree, sim.measured, free=("left_j3.z",))
    swapped = fit_tree(tree, sim.measured, free=("left_j3.z",), fix=("left_j1.y",))
    assert "left_j3.z" in swapped.fit.names and "left_j1.y" not in swapped.fit.names
    position, rotation = _largest_error(tree, swapped, sim.truth, np.random.default_rng(0))
    assert position < 1e-9 and rotation < 1e-9
    with pytest.raises(IdentificationError, match="did you mean left_j3.z"):
        fit_tree(tree, sim.measured, fix=("left_j3.zz",))


def test_holdout_moves_a_fraction_of_each_tips_train_rows(tmp_path):
    tree = _tree()
    sim = simulate_tree(tree, rows=60, test=4, seed=3, noise_mm=0.0, noise_deg=0.0)
    cal = fit_tree(tree, sim.measured, holdout=0.2, seed=1)
    for tip in TIPS:  # 30 train rows per tip: 6 held out, with the 2 test rows
        assert cal.report["tips"][tip]["train"]["rows"] == 24
        assert cal.report["tips"][tip]["test"]["rows"] == 8
        assert cal.report["tips"][tip]["test"]["position_max_mm"] < 1e-6
    lines = cal.report["data"]["holdout_lines"]
    assert len(lines) == 16 and lines == sorted(lines)
    again = fit_tree(tree, sim.measured, holdout=0.2, seed=1).report["data"]["holdout_lines"]
    assert (
        again
        == lines
        != fit_tree(tree, sim.measured, holdout=0.2, seed=2).report["data"]["holdout_lines"]
    )
    with pytest.raises(MeasurementError, match="leaves tip 'left_tool' no train row"):
        fit_tree(tree, sim.measured, holdout=0.99)
    data = _write(tmp_path, "--random", "40", "--test", "0")
    argv = ["fit", str(URDF), str(data), "--tip", TIPS[0], "--tip", TIPS[1], "--quiet"]
    report = tmp_path / "r.json"
    out = ["-o", str(tmp_path / "c.urdf"), "--report", str(report)]
    assert main([*argv, *out, "--holdout", "0.25", "--seed", "3"]) == 0
    assert len(json.loads(report.read_text())["data"]["holdout_lines"]) == 10


def _target_rows(tree, sim, local: dict[str, np.ndarray]) -> TreeData:
    """The poses of ``sim`` turned into target rows: tip k's targets ``local[tip]`` (K, 3;
    tip frame, m) in columns of their own, the other tips' cells empty, one target of the
    first row of each tip unseen."""
    data, tip = sim.measured.data, sim.measured.tip
    ids = [f"{t}{i}" for t in TIPS for i in range(len(local[t]))]
    points = np.full((len(tip), len(ids), 3), np.nan)
    start = 0
    for k, name in enumerate(TIPS):
        rows = tip == k
        world = data.poses[rows][:, None, :3, :3] @ local[name][None, :, :, None]
        block = world[..., 0] + data.poses[rows][:, None, :3, 3]
        block[0, 0] = np.nan
        points[rows, start : start + len(local[name])] = block
        start += len(local[name])
    rows = Measurements.of_rows(
        tree.joints, data.q, points=points, target_ids=tuple(ids), split=data.split
    )
    return TreeData(rows, tip)


def test_targets_on_each_tip_are_identified(tmp_path):
    tree = _tree()
    sim = simulate_tree(tree, rows=60, test=4, seed=3, noise_mm=0.0, noise_deg=0.0)
    local = {
        "left_tool": np.array([[0.05, 0.0, 0.02], [-0.03, 0.04, 0.01]]),
        "right_tool": np.array([[0.0, 0.06, 0.03], [0.04, -0.02, 0.0], [0.0, 0.0, 0.08]]),
    }
    measured = _target_rows(tree, sim, local)
    csv = tmp_path / "targets.csv"
    tips = np.asarray(TIPS)[measured.tip]
    csv.write_text(write_measurements(csv, measured.data, extra_columns={"tip": tips}))
    read = read_tree_measurements(csv, tree)
    assert read.of_tip(tree, 1).target_ids == ("right_tool0", "right_tool1", "right_tool2")
    cal = fit_tree(tree, read)
    written = reload_tree(cal.export.text, tree)
    rng = np.random.default_rng(4)
    for k, (tip, chain) in enumerate(zip(TIPS, tree.chains, strict=True)):
        q = random_configs(chain, 30, rng)
        got = cal.export.world_T_base @ written.chains[k].fk(q)
        want = sim.truth.world_T_tip(k, q)
        for fitted, true in zip(cal.fit.targets[k], local[tip], strict=True):
            error = (
                got[:, :3, :3] @ fitted + got[:, :3, 3] - (want[:, :3, :3] @ true + want[:, :3, 3])
            )
            assert np.max(np.abs(error)) < 1e-9
        entry = cal.report["tips"][tip]
        assert entry["test"]["rows"] == 2 and entry["test"]["position_max_mm"] < 1e-6
        assert len(entry["targets"]) == len(local[tip])
    result = check_tree(reload_tree(sim.true_urdf(), tree), read)
    assert all(result["tips"][t]["train"]["position_max_mm"] < 1e-6 for t in TIPS)
    text = csv.read_text().splitlines()
    start = next(i for i, line in enumerate(text) if not line.startswith("#"))
    header = text[start].split(",")
    row = next(i for i, line in enumerate(text) if line.endswith(",right_tool") and i > start + 2)
    cells = text[row].split(",")
    for axis in "xyz":
        cells[header.index(f"{axis}_left_tool0")] = "0.1"
    csv.write_text("\n".join([*text[:row], ",".join(cells), *text[row + 1 :]]) + "\n")
    with pytest.raises(MeasurementError, match="target 'left_tool0' is seen in rows of tips"):
        read_tree_measurements(csv, tree)


NOISE_MM, NOISE_DEG = 0.1, 0.05


@functools.cache
def _planned():
    """40 D-optimal rows over the tree (200 candidates per tip) for U[±0.1 mm], U[±0.05°]."""
    from urdfcal.design.tree_plan import plan_tree

    return plan_tree(
        _tree(),
        40,
        np.random.default_rng(0),
        candidates=200,
        sigma_mm=NOISE_MM / np.sqrt(3),  # U[±a] has std a/√3
        sigma_deg=NOISE_DEG / np.sqrt(3),
    )


def test_plan_splits_d_optimal_rows_between_the_tips():
    tree, plan = _tree(), _planned()
    assert np.all(np.bincount(plan.tip) >= 10)  # both tips measured
    for k in range(2):  # each row gives its own chain's joints, the other branch's blank
        own = plan.q[plan.tip == k][:, tree.columns(k)]
        assert np.all(np.isfinite(own)) and np.isnan(plan.q[plan.tip == k]).sum() == 5 * len(own)
    assert all(0.0 < plan.accuracy[tip].rms_mm < 1.0 for tip in TIPS)


@pytest.mark.slow
def test_a_fit_from_the_planned_rows_reaches_the_predicted_accuracy():
    """A fit from the planned rows, with the planned noise, reaches each tip's predicted
    RMS error within 20 % (4 seeded truths, 300 held-out configurations per tip)."""
    from urdfcal.simulate.tree_truth import perturb_tree
    from urdfcal.simulate.truth import add_pose_noise

    tree, plan, noise_mm, noise_deg = _tree(), _planned(), NOISE_MM, NOISE_DEG
    squares: dict[str, list[float]] = {tip: [] for tip in TIPS}
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        truth = perturb_tree(tree, rng)
        poses = truth.rows_T_tip(plan.q, plan.tip)
        noisy = add_pose_noise(poses, rng, noise_deg, noise_mm)
        rows = TreeData(Measurements.of_rows(tree.joints, plan.q, poses=noisy), plan.tip)
        cal = fit_tree(tree, rows)
        for k, (tip, chain) in enumerate(zip(TIPS, tree.chains, strict=True)):
            q = random_configs(chain, 300, rng)
            got, want = cal.fit.models[k].fk(q), truth.world_T_tip(k, q)
            squares[tip] += list(np.sum((got[:, :3, 3] - want[:, :3, 3]) ** 2, axis=1))
    for tip in TIPS:
        reached = np.sqrt(np.mean(squares[tip])) * 1000.0
        assert abs(reached / plan.accuracy[tip].rms_mm - 1.0) < 0.2, (tip, reached)
