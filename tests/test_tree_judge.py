"""The judge on fits of several tips (`fit --tip A --tip B`): a tip's fit that cannot be
this robot's is refused, naming the tip, unless --accept-poor-fit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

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
    with pytest.raises(IdentificationError, match="right_j1 never move"):
        fit_tree(tree, frozen)
    cal = fit_tree(tree, frozen, allow_unidentifiable=True)
    assert cal.fit.rank == len(cal.fit.names) - 4
    (text,) = cal.report["parameters"]["unidentifiable"]
    assert "right_j1.rot_x" in text and "right_j1 never move(s)" in text
    assert cal.warnings == (f"not identifiable, kept nominal: {text}",)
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
