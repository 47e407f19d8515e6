"""``fit --observer LINK --tip A --tip B --measured-frame estimate``: one head camera sees a
marker on each gripper, bolted at an unknown frame on its tip link. Noise-free rows are
recovered to 1e-9 m / rad through the written URDF (yourdfpy's FK) and each reported
``tip_T_measured``; without the flag the target joints absorb markers near their tip link
and the judge refuses far ones; position rows are an error."""

from __future__ import annotations

import io
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yourdfpy
from scipy.spatial.transform import Rotation

import urdfcal
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.data.tree_data import TIP_COLUMN, TreeData
from urdfcal.data.writer import write_measurements
from urdfcal.simulate.tree_truth import perturb_tree, tree_configs

URDF = "tests/fixtures/dual_arm_head.urdf"
OBSERVER = "head_camera_optical_frame"
TIPS = ("left_target", "right_target")
TOOLS = ("left_target_joint", "right_target_joint")
ESTIMATE = urdfcal.FitOptions(measured_frame="estimate", sigma_mm=0.1, sigma_deg=0.05, model="full")


def _markers(seed: int, offset_m: tuple[float, float] = (0.03, 0.06)) -> list[np.ndarray]:
    """Per tip, tip_T_marker (4, 4), m: 20-40 deg about a random axis, ``offset_m`` off."""
    rng, out = np.random.default_rng(seed), []
    for _ in TIPS:
        axis, offset = rng.normal(size=3), rng.normal(size=3)
        angle = np.radians(rng.uniform(20.0, 40.0))
        X = np.eye(4)
        X[:3, :3] = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
        X[:3, 3] = rng.uniform(*offset_m) * offset / np.linalg.norm(offset)
        out.append(X)
    return out


def _seen(measured: TreeData, markers: list[np.ndarray]) -> TreeData:
    """The same rows measuring each tip's marker frame instead of its tip link."""
    poses = measured.data.poses.copy()
    for k, X in enumerate(markers):
        poses[measured.tip == k] = poses[measured.tip == k] @ X
    return TreeData(replace(measured.data, poses=poses), measured.tip)


@pytest.fixture(scope="module")
def tree():
    return urdfcal.load_tree_robot(URDF, None, TIPS, observer=OBSERVER)


@pytest.fixture(scope="module")
def case(tree):
    """The simulated true tree, its rows at the markers, the markers and the estimate fit."""
    sim = urdfcal.simulate_tree(tree, rows=40, test=10, seed=4, noise_mm=0.0, noise_deg=0.0)
    markers = _markers(7)
    measured = _seen(sim.measured, markers)
    return sim, measured, markers, urdfcal.fit(tree, measured, ESTIMATE)


@pytest.fixture(scope="module")
def far(case):
    """The same configurations measuring markers 12-15 cm off their tip links."""
    return _seen(case[0].measured, _markers(8, (0.12, 0.15)))


def _observer_T(text: bytes, tree, q: np.ndarray, k: int) -> np.ndarray:
    """(N, 4, 4) tip link k in the observer frame by yourdfpy's FK of URDF ``text``."""
    tips = tree.tips
    urdf = yourdfpy.URDF.load(io.BytesIO(text), build_scene_graph=True, load_meshes=False)
    out = []
    for row in q:
        urdf.update_cfg({tree.joint_names[j]: row[i] for i, j in enumerate(tree.columns(k))})
        out.append(urdf.get_transform(tips[k], OBSERVER))
    return np.array(out)


def test_written_urdf_and_frames_reproduce_every_row(tree, case):
    sim, measured, _, cal = case
    assert cal.settings.estimate and cal.report["observer"]["observer"] == OBSERVER
    data = measured.data
    for k, tip in enumerate(TIPS):
        X = np.array(cal.report["tips"][tip]["tip_T_measured"])
        rows = measured.tip == k
        got = _observer_T(cal.export.text, tree, data.q[rows][:, tree.columns(k)], k) @ X
        assert np.max(np.abs(got[:, :3, 3] - data.poses[rows, :3, 3])) < 1e-9  # train and test
        assert np.max(np.abs(got[:, :3, :3] - data.poses[rows, :3, :3])) < 1e-9
        assert cal.report["tips"][tip]["export_check"]["max_position_mm"] < 1e-6
        assert cal.report["tips"][tip]["test"]["position_rms_mm"] < 1e-6
    # the head, the camera mount and the arms are calibrated; the tool joints keep their XML
    source = open(URDF, "rb").read()
    assert (
        "head_camera_optical_joint" in cal.export.origins and "head_pan_joint" in cal.export.origins
    )
    for joint in TOOLS:
        start = source.index(f'<joint name="{joint}"'.encode())
        assert source[start : source.index(b"</joint>", start)] in cal.export.text
        assert joint not in cal.export.origins


def test_fitted_frames_are_the_true_ones(tree, case):
    """Up to the last joint's gauge (a turn about and slide along its axis, which trades with
    its zero): tool_nominal · X_fit · X_true⁻¹ · tool_true⁻¹ is such a screw. On a robot that
    is its nominal URDF, the gauge is nominal and X_fit is X_true itself."""
    sim, _, markers, cal = case
    for k, tip in enumerate(TIPS):
        nominal, true = tree.paths[k].tool, sim.truth.tree.paths[k].tool
        X = np.array(cal.report["tips"][tip]["tip_T_measured"])
        screw = nominal @ X @ np.linalg.inv(markers[k]) @ np.linalg.inv(true)
        axis = tree.paths[k].joints[-1].axis
        assert np.max(np.abs(screw[:3, :3] @ axis - axis)) < 1e-9
        assert np.max(np.abs(np.cross(screw[:3, 3], axis))) < 1e-9
    q = sim.measured.data.q
    poses = np.zeros((len(q), 4, 4))
    for k in range(2):  # the nominal robot's rows, by yourdfpy's FK of the input URDF
        rows = sim.measured.tip == k
        poses[rows] = _observer_T(open(URDF, "rb").read(), tree, q[rows][:, tree.columns(k)], k)
    nominal = TreeData(replace(sim.measured.data, poses=poses), sim.measured.tip)
    exact = urdfcal.fit(tree, _seen(nominal, markers), ESTIMATE)
    for k, tip in enumerate(TIPS):
        got = np.array(exact.report["tips"][tip]["tip_T_measured"])
        assert np.max(np.abs(got - markers[k])) < 1e-9


def test_without_the_flag_the_tool_joints_absorb_near_markers_and_far_ones_are_refused(
    tree, case, far
):
    """Each tip's last link is free either way, so the fit is exact without the flag too:
    markers centimetres and tens of degrees off go into the target joints' origins (the judge
    accepts a change under 10 % of the reach). Markers further off are refused as a branch
    placed elsewhere, with the way out (--measured-frame estimate)."""
    _, measured, _, _ = case
    options = replace(ESTIMATE, measured_frame="tip")
    taken = urdfcal.fit(tree, measured, options)
    for k, (tip, joint) in enumerate(zip(TIPS, TOOLS, strict=True)):
        moved = taken.report["tips"][tip]["corrections"][joint]
        assert moved["shift_mm"] > 20.0 and moved["turn_deg"] > 10.0
        assert not taken.report["tips"][tip]["judgement"]["poor_fit"]
        rows = measured.tip == k
        got = _observer_T(taken.export.text, tree, measured.data.q[rows][:, tree.columns(k)], k)
        assert np.max(np.abs(got[:, :3, 3] - measured.data.poses[rows, :3, 3])) < 1e-9
        assert np.max(np.abs(got[:, :3, :3] - measured.data.poses[rows, :3, :3])) < 1e-9
    with pytest.raises(urdfcal.PoorFitError, match="off the tip link: --measured-frame estimate"):
        urdfcal.fit(tree, far, options)


def _csv(tmp_path: Path, tree, measured: TreeData) -> Path:
    path = tmp_path / "rows.csv"
    tips = np.asarray(tree.tips, dtype=object)[measured.tip].astype(str)
    path.write_text(write_measurements(path, measured.data, extra_columns={TIP_COLUMN: tips}))
    return path


def test_cli_fit_and_check(tree, far, tmp_path, capsys):
    data, out, report = _csv(tmp_path, tree, far), tmp_path / "cal.urdf", tmp_path / "r.json"
    cal = urdfcal.fit(tree, urdfcal.read_tree_measurements(data, tree), ESTIMATE)
    argv = ["--observer", OBSERVER, "--tip", TIPS[0], "--tip", TIPS[1]]
    fit = ["fit", URDF, str(data), *argv, "-o", str(out), "--model", "full", "--quiet"]
    fit += ["--sigma-mm", "0.1", "--sigma-deg", "0.05"]
    assert main([*fit, "--report", str(report)]) == 2  # the markers: refused, nothing written
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--measured-frame estimate" in err
    assert not out.exists() and not report.exists()
    assert main([*fit, "--measured-frame", "estimate", "--report", str(report)]) == 0
    written = json.loads(report.read_text())
    assert out.read_bytes() == cal.export.text
    assert (
        written["observer"]["observer"] == OBSERVER
        and written["world_T_base"] == np.eye(4).tolist()
    )
    for tip in TIPS:
        assert np.shape(written["tips"][tip]["tip_T_measured"]) == (4, 4)
        assert written["tips"][tip]["train"]["position_rms_mm"] < 1e-6
    capsys.readouterr()
    assert main(["check", str(out), str(data), *argv, "--world-T-base", str(report)]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if " train: " in line]
    assert len(lines) == 2  # through the written URDF and each tip's tip_T_measured
    assert all(float(line.split("position RMS ")[1].split()[0]) < 1e-6 for line in lines)


def test_camera_axis_stds_work_and_position_rows_are_an_error(tree, case, tmp_path, capsys):
    _, measured, _, _ = case
    axes = urdfcal.fit(tree, measured, replace(ESTIMATE, sigma_mm=(0.1, 0.1, 0.5)))
    assert "sigma_mm_camera" in axes.report["sigma"]
    for tip in TIPS:
        assert axes.report["tips"][tip]["train"]["position_rms_mm"] < 1e-6
    sim = urdfcal.simulate_tree(tree, rows=30, test=0, seed=1, position_only=True)
    with pytest.raises(urdfcal.IdentificationError, match="estimate needs full poses"):
        urdfcal.fit(tree, sim.measured, ESTIMATE)
    data, out = _csv(tmp_path, tree, sim.measured), tmp_path / "cal.urdf"
    argv = ["fit", URDF, str(data), "--observer", OBSERVER, "--tip", TIPS[0], "--tip", TIPS[1]]
    assert main([*argv, "-o", str(out), "--measured-frame", "estimate"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "position data" in err and not out.exists()


def test_on_noisy_rows_estimate_fits_the_same_kinematics_as_tip(tree):
    """The ready file (0.1 mm, 0.05 deg noise): each tip's measured frame or its target joint
    is free either way, so both fits reach the same residuals and noise stds."""
    rows = urdfcal.read_tree_measurements("tests/fixtures/dual_arm_head.csv", tree)
    tip = urdfcal.fit(tree, rows, urdfcal.FitOptions(model="full"))
    estimate = urdfcal.fit(tree, rows, urdfcal.FitOptions(model="full", measured_frame="estimate"))
    for name in TIPS:
        for split in ("train", "test"):
            a, b = (fit.report["tips"][name][split] for fit in (tip, estimate))
            assert b["position_rms_mm"] == pytest.approx(a["position_rms_mm"], rel=1e-6)
            assert b["rotation_rms_deg"] == pytest.approx(a["rotation_rms_deg"], rel=1e-6)
        assert "tip_T_measured" in estimate.report["tips"][name]
        assert "tip_T_measured" not in tip.report["tips"][name]
    assert estimate.report["sigma"]["position_mm"] == pytest.approx(
        tip.report["sigma"]["position_mm"], rel=1e-6
    )


def test_tips_that_are_the_last_joints_own_children():
    """No fixed joint between the last arm joint and the tip link: the measured frame is
    still recovered, the written URDF reproducing every row through it."""
    tree = urdfcal.load_tree_robot(URDF, None, ("left_link5", "right_link5"), observer=OBSERVER)
    truth, markers = perturb_tree(tree, np.random.default_rng(1)).tree, _markers(3)
    q, tip = tree_configs(tree, 40, np.random.default_rng(0))
    poses = np.zeros((len(q), 4, 4))
    for k in range(2):
        poses[tip == k] = truth.chains[k].fk(q[tip == k][:, tree.columns(k)]) @ markers[k]
    rows = TreeData(Measurements.of_rows(tree.joints, q, poses=poses), tip)
    cal = urdfcal.fit(tree, rows, ESTIMATE)
    for k, name in enumerate(tree.tips):
        X = np.array(cal.report["tips"][name]["tip_T_measured"])
        got = _observer_T(cal.export.text, tree, q[tip == k][:, tree.columns(k)], k) @ X
        assert np.max(np.abs(got - poses[tip == k])) < 1e-9
