"""The judge on fits of several tips (`fit --tip A --tip B`): a tip's fit that cannot be
this robot's is refused, naming the tip, unless --accept-poor-fit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.conftest import FIXTURES
from tests.test_trees import TIPS, URDF, _tree
from urdfcal import TreeData, fit_tree, read_tree_measurements, simulate_tree
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.data.writer import write_measurements
from urdfcal.errors import IdentificationError, PoorFitError


@pytest.fixture(scope="module")
def sim():
    """60 poses of both tips, 0.1 mm / 0.05 deg noise, read once."""
    return simulate_tree(_tree(), rows=60, test=0, seed=5)


@pytest.fixture(scope="module")
def exact():
    """60 noise-free poses of both tips."""
    return simulate_tree(_tree(), rows=60, test=0, seed=5, noise_mm=0.0, noise_deg=0.0)


def _rows(sim, q: np.ndarray, poses: np.ndarray) -> TreeData:
    data = sim.measured.data
    rows = Measurements.of_rows(_tree().joints, q, poses=poses, split=data.split)
    return TreeData(rows, sim.measured.tip)


def _relabelled(sim) -> TreeData:
    """The right tip's rows measure the left arm (at the same joint values)."""
    tree, data, right = _tree(), sim.measured.data, sim.measured.tip == 1
    poses = data.poses.copy()
    poses[right] = sim.truth.world_T_tip(0, data.q[right][:, tree.columns(1)])
    return _rows(sim, data.q, poses)


def _swapped(sim) -> TreeData:
    """The left tip's rows with their left_j2 and left_j3 columns swapped."""
    tree, data = _tree(), sim.measured.data
    q, left = data.q.copy(), sim.measured.tip == 0
    i, j = tree.joint_names.index("left_j2"), tree.joint_names.index("left_j3")
    q[np.ix_(left, [i, j])] = q[np.ix_(left, [j, i])]
    return _rows(sim, q, data.poses)


def _csv(tmp_path: Path, rows: TreeData) -> Path:
    path = tmp_path / "rows.csv"
    tips = np.asarray(TIPS)[rows.tip]
    path.write_text(write_measurements(path, rows.data, extra_columns={"tip": tips}))
    return path


def _fit_argv(data: Path, out: Path, *extra: str) -> list[str]:
    return ["fit", str(URDF), str(data), "--tip", TIPS[0], "--tip", TIPS[1], "-o", str(out), *extra]


def test_the_rows_of_another_arm_are_refused_naming_the_tip(sim, tmp_path, capsys):
    with pytest.raises(PoorFitError, match="tip 'right_tool': the fit cannot be this robot's"):
        fit_tree(_tree(), _relabelled(sim))
    out = tmp_path / "c.urdf"
    assert (
        main(_fit_argv(_csv(tmp_path, _relabelled(sim)), out, "--report", str(tmp_path / "r"))) == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "placed the branch elsewhere rather than calibrating it" in err
    assert "likely cause: the rows of tip 'right_tool' measure 'left_tool'" in err
    assert "left_tool':" not in err  # the left tip's fit is fine
    assert not out.exists() and not (tmp_path / "r").exists()


def test_swapped_columns_are_named_and_accept_poor_fit_writes(sim, tmp_path, capsys):
    data, out, report = _csv(tmp_path, _swapped(sim)), tmp_path / "c.urdf", tmp_path / "r.json"
    assert main(_fit_argv(data, out)) == 2
    err = capsys.readouterr().err
    assert "tip 'left_tool': the fit cannot be this robot's: train RMS" in err
    assert "likely cause: joint columns left_j2 and left_j3 are swapped" in err
    assert not out.exists()
    assert main(_fit_argv(data, out, "--report", str(report), "--accept-poor-fit")) == 0
    err = capsys.readouterr().err
    assert "warning: written with --accept-poor-fit: tip 'left_tool': the fit cannot" in err
    judgement = json.loads(report.read_text())["tips"]["left_tool"]["judgement"]
    assert judgement["poor_fit"] and judgement["accepted_poor_fit"]
    assert "joint columns left_j2 and left_j3 are swapped" in judgement["likely_cause"]
    assert out.exists()


def test_clean_and_ready_rows_pass_the_judge(sim):
    tree = _tree()
    for rows in (sim.measured, read_tree_measurements(FIXTURES / "dual_arm.csv", tree)):
        cal = fit_tree(tree, rows)
        for tip in TIPS:
            judgement = cal.report["tips"][tip]["judgement"]
            assert not judgement["poor_fit"] and judgement["findings"] == []
            assert judgement["train_rms_mm"] < 0.2
        assert not any("accept-poor-fit" in w for w in cal.warnings)


def _still(sim, value: float | np.ndarray) -> TreeData:
    """Noise-free-shaped rows of ``sim`` with right_j1 at ``value`` (the poses follow)."""
    tree, data, right = _tree(), sim.measured.data, sim.measured.tip == 1
    q, poses = data.q.copy(), data.poses.copy()
    q[:, tree.joint_names.index("right_j1")] = value
    poses[right] = sim.truth.world_T_tip(1, q[right][:, tree.columns(1)])
    return _rows(sim, q, poses)


def test_allow_unidentifiable_keeps_a_still_joint_nominal(exact, tmp_path, capsys):
    tree = _tree()
    frozen = _still(exact, 0.3)
    with pytest.raises(IdentificationError, match="right_j1 never move.*--allow-unidentifiable"):
        fit_tree(tree, frozen)
    cal = fit_tree(tree, frozen, allow_unidentifiable=True)
    assert cal.fit.rank == len(cal.fit.names) - 4
    (text,) = cal.report["parameters"]["unidentifiable"]
    assert "right_j1.rot_x" in text and "right_j1 never move(s)" in text
    assert cal.warnings == (f"not identifiable, kept nominal: {text}",)
    assert cal.report["selection"]["decision"].endswith(
        "; 4 combination(s) kept nominal (--allow-unidentifiable)"
    )
    for tip in TIPS:  # noise-free rows: the kept combinations cost nothing on them
        assert cal.report["tips"][tip]["train"]["position_rms_mm"] < 1e-9
        assert not cal.report["tips"][tip]["judgement"]["poor_fit"]
    data, out = _csv(tmp_path, frozen), tmp_path / "c.urdf"
    assert main(_fit_argv(data, out, "--allow-unidentifiable", "--sigma-mm", "0.01")) == 0
    assert "warning: not identifiable, kept nominal: " in capsys.readouterr().err
    assert out.exists()


def test_an_unseen_joint_is_named_or_held_at_its_median(sim):
    tree = _tree()
    wiggle = _still(sim, 0.3 + 1e-4 * np.sin(np.arange(len(sim.measured.data.q))))
    with pytest.raises(IdentificationError, match=r"joint 'right_j1' moves only 0.0002 rad"):
        fit_tree(tree, wiggle)
    cal = fit_tree(tree, wiggle, allow_unidentifiable=True)
    (held,) = cal.report["selection"]["unseen_joints"]
    assert held["joint"] == "right_j1" and held["motion_in_noise_stds"] < 10
    assert any(w.startswith("joint 'right_j1' moves only") for w in cal.warnings)
    assert cal.fit.rank == len(cal.fit.names) - 4  # held constant: as a still joint
    assert cal.report["tips"]["right_tool"]["train"]["position_rms_mm"] < 0.2


@pytest.fixture(scope="module")
def gross(sim):
    """``sim``'s rows with 8 of them 3 cm off (seeded), and those 8 rows."""
    data, rng = sim.measured.data, np.random.default_rng(0)
    rows = rng.choice(len(data.q), 8, replace=False)
    poses = data.poses.copy()
    poses[rows, :3, 3] += rng.normal(0.0, 0.03, (8, 3))
    return _rows(sim, data.q, poses), rows


def _model_error_mm(sim, cal) -> float:
    """Largest distance (mm) between the fitted and the true tips at the train rows."""
    tree, worst = _tree(), 0.0
    for k in range(2):
        q = sim.measured.of_tip(tree, k).q
        d = cal.fit.models[k].fk(q)[:, :3, 3] - sim.truth.world_T_tip(k, q)[:, :3, 3]
        worst = max(worst, float(np.max(np.linalg.norm(d, axis=1))))
    return 1000.0 * worst


def test_a_robust_loss_resists_gross_outliers(sim, gross):
    tree, (rows, _) = _tree(), gross
    with pytest.raises(
        PoorFitError,
        match=r"tip 'left_tool'.*cause: 1 train row\(s\) are outliers .* --drop-outliers",
    ):
        fit_tree(tree, rows)
    linear = fit_tree(tree, rows, outlier_threshold=1e6, accept_poor_fit=True)
    assert all(entry["outliers"] == [] for entry in linear.report["tips"].values())
    assert _model_error_mm(sim, linear) > 5.0
    robust = fit_tree(tree, rows, loss="soft_l1")
    assert _model_error_mm(sim, robust) < 0.5
    assert robust.report["loss"] == "soft_l1"
    assert robust.report["selection"]["robust_choice"].startswith("--loss soft_l1: the model")
    assert robust.report["sigma"]["position_mm"] < 0.1  # 0.1 mm per axis uniform: 0.058


def test_drop_outliers_drops_each_tips_bad_rows(sim, gross, tmp_path):
    (rows, bad), report = gross, tmp_path / "r.json"
    data = _csv(tmp_path, rows)
    read = read_tree_measurements(data, _tree())
    lines = [sorted(int(read.data.lines[r]) for r in bad if read.tip[r] == k) for k in (0, 1)]
    argv = _fit_argv(data, tmp_path / "c.urdf", "--report", str(report))
    assert main([*argv, "--drop-outliers", "--quiet"]) == 0
    tips = json.loads(report.read_text())["tips"]
    assert [[o["line"] for o in tips[tip]["dropped_rows"]] for tip in TIPS] == lines
    assert all(tips[tip]["train"]["rows"] == 30 - len(lines[k]) for k, tip in enumerate(TIPS))
    assert all(tips[tip]["train"]["position_rms_mm"] < 0.2 for tip in TIPS)


def test_measured_frame_estimate_fits_a_frame_per_tip(exact, tmp_path, capsys):
    tree, data, rng = _tree(), exact.measured.data, np.random.default_rng(2)
    poses = data.poses.copy()
    for k in range(2):  # each tip measures its own frame, up to 0.3 rad and 50 mm off
        tool = np.eye(4)
        tool[:3, :3] = Rotation.from_rotvec(rng.normal(0.0, 0.3, 3)).as_matrix()
        tool[:3, 3] = rng.normal(0.0, 0.05, 3)
        poses[exact.measured.tip == k] = poses[exact.measured.tip == k] @ tool
    data_csv, out = _csv(tmp_path, _rows(exact, data.q, poses)), tmp_path / "c.urdf"
    report = tmp_path / "r.json"
    assert main(_fit_argv(data_csv, out, "--quiet")) == 2  # the tip frames: refused
    assert "off the tip link: --measured-frame estimate)" in capsys.readouterr().err
    argv = _fit_argv(data_csv, out, "--measured-frame", "estimate", "--report", str(report))
    assert main([*argv, "--sigma-mm", "0.01", "--sigma-deg", "0.001", "--quiet"]) == 0
    tips = json.loads(report.read_text())["tips"]
    assert all(np.shape(tips[tip]["tip_T_measured"]) == (4, 4) for tip in TIPS)
    capsys.readouterr()
    check = ["check", str(out), str(data_csv), "--tip", TIPS[0], "--tip", TIPS[1]]
    assert main([*check, "--world-T-base", str(report)]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if " train: " in line]
    assert len(lines) == 2  # through the written URDF and each tip's tip_T_measured
    assert all(float(line.split("position RMS ")[1].split()[0]) < 1e-9 for line in lines)
    position = simulate_tree(tree, rows=20, test=0, seed=1, position_only=True)
    with pytest.raises(IdentificationError, match="--measured-frame estimate needs full poses"):
        fit_tree(tree, position.measured, measured_frame="estimate")


def test_plot_draws_every_tips_errors(sim, tmp_path):
    data, out, page = _csv(tmp_path, sim.measured), tmp_path / "c.urdf", tmp_path / "p.html"
    page.write_text("kept")
    assert main(_fit_argv(data, out, "--plot", str(page), "--quiet")) == 2  # exists: refused
    assert page.read_text() == "kept" and not out.exists()
    assert main(_fit_argv(data, out, "--plot", str(page), "--quiet", "--force")) == 0
    text = page.read_text()
    assert '<img alt="residuals per tip" src="data:image/png;base64,iVBORw0KGgo' in text
    for tip in TIPS:
        assert f"<h2>{tip}</h2><ul><li>train: 30 rows, position RMS " in text
    assert out.exists()


def test_a_fit_that_does_not_settle_is_refused(sim, monkeypatch):
    """Levenberg-Marquardt stopped by its step limit is not converged: the judge says so."""
    from urdfcal.identify import tree_fit

    monkeypatch.setattr(tree_fit, "MAX_STEPS", 1)
    with pytest.raises(PoorFitError, match="Levenberg-Marquardt did not settle in 1 steps"):
        fit_tree(_tree(), sim.measured, model="full")
    cal = fit_tree(_tree(), sim.measured, model="full", accept_poor_fit=True)
    assert cal.fit.stalled and not cal.fit.converged
    assert not cal.report["converged"]
