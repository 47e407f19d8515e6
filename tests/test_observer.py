"""Issue 20: an observer link (a head camera) watching a tip link on another chain."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yourdfpy

import urdfcal
from urdfcal.cli import main
from urdfcal.errors import IdentificationError, UrdfError
from urdfcal.observing import fit_observer, load_observer_robot
from urdfcal.robot.path import load_path
from urdfcal.simulating import SimulateOptions, simulate_measurements

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "sample_robots" / "mobile_manipulator.urdf"
CAMERA, TARGET = "head_camera_optical_frame", "target_link"


def _yourdfpy_path(text: bytes, names, q: np.ndarray, frm: str, to: str) -> np.ndarray:
    """frm_T_to (N, 4, 4) by yourdfpy's own scene graph, row by row."""
    import io

    urdf = yourdfpy.URDF.load(io.BytesIO(text), load_meshes=False)
    out = np.empty((len(q), 4, 4))
    for k, row in enumerate(q):
        urdf.update_cfg(dict(zip(names, row, strict=True)))
        out[k] = urdf.get_transform(to, frm)
    return out


@pytest.mark.parametrize(("observer", "tip"), [(CAMERA, TARGET), (TARGET, CAMERA)])
def test_path_fk_is_yourdfpys(observer: str, tip: str) -> None:
    chain = load_path(URDF, observer, tip)
    assert chain.ancestor == "torso_lift_link" and chain.above == ("torso_lift_joint",)
    q = np.random.default_rng(0).uniform(-1, 1, (6, chain.n))
    expected = _yourdfpy_path(URDF.read_bytes(), chain.names, q, observer, tip)
    assert np.max(np.abs(chain.fk(q) - expected)) < 1e-14
    assert len(chain.reversed) == (2 if observer == CAMERA else 7)


def test_path_errors() -> None:
    with pytest.raises(UrdfError, match="no link named 'nope' for --observer"):
        load_path(URDF, "nope", TARGET)
    with pytest.raises(UrdfError, match="same link"):
        load_path(URDF, TARGET, TARGET)
    with pytest.raises(UrdfError, match="needs --tip"):
        load_observer_robot(URDF, CAMERA, None)


@pytest.fixture(scope="module")
def robot() -> urdfcal.Robot:
    return load_observer_robot(URDF, CAMERA, TARGET)


@pytest.mark.parametrize("measured_frame", ["tip", "estimate"])
def test_noise_free_recovery_through_both_chains(robot, measured_frame: str) -> None:
    """Head chain, camera mount and target all free: the written URDF's FK (yourdfpy, from
    the camera frame through the head and the arm to the target) is the truth's."""
    sim = simulate_measurements(robot, SimulateOptions(random=30, test=0, seed=3))
    cal = fit_observer(robot, sim.data, urdfcal.FitOptions(measured_frame=measured_frame))
    q = np.random.default_rng(1).uniform(-1, 1, (8, robot.chain.n))
    truth = _yourdfpy_path(sim.true_urdf(), robot.joint_names, q, CAMERA, TARGET)
    written = _yourdfpy_path(cal.urdf_text, robot.joint_names, q, CAMERA, TARGET)
    if measured_frame == "estimate":  # the sensor frame's pose, and the measured frame's
        written = cal.world_T_base @ written @ np.array(cal.report["tip_T_measured"])
    assert np.max(np.abs(written[:, :3, 3] - truth[:, :3, 3])) < 1e-9
    assert np.max(np.abs(written[:, :3, :3] - truth[:, :3, :3])) < 1e-9
    assert cal.report["observer"]["left_alone"] == ["torso_lift_joint"]
    note = cal.report["notes"][0]  # in the observer's words, not a single chain's
    assert "--world-T-base" not in note and "base link" not in note and "joint 1" not in note
    if measured_frame == "estimate":
        assert "sensor frame is fitted as world_T_base (head_camera_optical_frame in it)" in note
        towards = "the first joint from head_camera_optical_frame towards the common ancestor"
        assert f"head_tilt_joint, {towards} torso_lift_link" in note
        assert "leave --measured-frame estimate out" in note
        assert "fixed joints from wrist_roll_joint to target_link (gripper_joint, " in note
    else:
        assert "ends (head_camera_optical_joint, target_joint) are calibrated" in note
    assert any("torso_lift_joint" in w and "left alone" in w for w in cal.warnings)
    before, after = URDF.read_bytes().splitlines(), cal.urdf_text.splitlines()
    changed = [b for a, b in zip(before, after, strict=True) if a != b]
    assert changed and all(line.strip().startswith(b"<origin") for line in changed)
    torso = before.index(b'  <joint name="torso_lift_joint" type="prismatic">')
    assert after[torso : torso + 8] == before[torso : torso + 8]  # above the ancestor


def test_head_never_moving_names_the_combinations(robot) -> None:
    sim = simulate_measurements(robot, SimulateOptions(random=30, test=0, seed=4))
    q = sim.data.q.copy()
    q[:, :2] = [0.3, -0.2]  # head_tilt_joint, head_pan_joint held
    data = replace(sim.data, q=q, poses=sim.truth.chain.fk(q))
    with pytest.raises(IdentificationError, match="head_tilt_joint, head_pan_joint never move"):
        fit_observer(robot, data)


def test_cli_simulate_fit_and_bad_input(tmp_path: Path, capsys) -> None:
    csv, out = tmp_path / "mm.csv", tmp_path / "mm_cal.urdf"
    chain = ["--observer", CAMERA, "--tip", TARGET]
    simulate = ["simulate", str(URDF), *chain, "-o", str(csv), "--random", "30", "--test", "5"]
    assert main(simulate) == 0
    overlay = tmp_path / "overlay.yaml"
    fit = ["fit", str(URDF), str(csv), *chain, "-o", str(out), "--overlay", str(overlay)]
    assert main([*fit, "--quiet"]) == 0
    import yaml

    joints = set(yaml.safe_load(overlay.read_text())["joints"])
    assert "head_camera_optical_joint" in joints and "head_pan_joint" in joints
    written = yourdfpy.URDF.load(str(out), load_meshes=False).robot.joints
    nominal = {j.name: j.origin for j in yourdfpy.URDF.load(str(URDF)).robot.joints}
    assert joints == {j.name for j in written if not np.array_equal(j.origin, nominal[j.name])}
    capsys.readouterr()
    for bad, message in (
        (["--observer", CAMERA, "--tip", TARGET, "--base", "base_link"], "--base is for"),
        (["--observer", "nope", "--tip", TARGET], "no link named 'nope'"),
        (["--observer", CAMERA], "--observer needs --tip"),
        ([*chain, "--world-T-base", "identity"], "--world-T-base is for a world observer"),
    ):
        assert main(["fit", str(URDF), str(csv), *bad, "-o", str(tmp_path / "x.urdf")]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err
        assert not (tmp_path / "x.urdf").exists()
    view = ["--fov-deg", "60,45", "--range-m", "0.3,1.2", "--random", "10"]
    for bad, message in (
        (view, "are for --observer"),
        ([*chain, "--fov-deg", "200,45", "--range-m", "0.3,1.2", "--random", "10"], "between 0"),
        ([*chain, "--fov-deg", "60", "--range-m", "0.3,1.2"], "not two numbers"),
    ):
        assert main(["plan", str(URDF), "-o", str(tmp_path / "p.csv"), *bad]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err
        assert not (tmp_path / "p.csv").exists()


def test_check_scores_through_both_chains(robot) -> None:
    """check --observer: pytorch-kinematics' FK through both paths, in the observer frame."""
    from urdfcal.checking import check
    from urdfcal.robot.document import parse_document

    sim = simulate_measurements(robot, SimulateOptions(random=12, test=0, seed=5))
    true_robot = replace(robot, chain=robot.chain.reread(parse_document(sim.true_urdf(), URDF)))
    exact = check(true_robot, sim.data).summary()["position_mm"]
    nominal = check(robot, sim.data).summary()["position_mm"]
    assert exact["max"] < 1e-9 and nominal["rms"] > 1.0


def test_camera_axes_noise_free(tmp_path: Path, capsys) -> None:
    """simulate --kind camera --observer: rows in view of the head camera; a fit with a std
    per camera axis (the chain read from the target to the camera) is exact in the URDF."""
    csv, out, true = tmp_path / "cam.csv", tmp_path / "cam.urdf", tmp_path / "true.urdf"
    chain = ["--observer", CAMERA, "--tip", TARGET]
    simulate = ["simulate", str(URDF), *chain, "-o", str(csv), "--kind", "camera"]
    simulate += ["--random", "30", "--test", "0", "--far-m", "1.5", "--true-urdf", str(true)]
    assert main(simulate) == 0
    fit = ["fit", str(URDF), str(csv), *chain, "-o", str(out), "--report", str(tmp_path / "r")]
    assert main([*fit, "--sigma-mm", "0.1,0.1,0.5", "--quiet"]) == 0
    names = load_path(URDF, CAMERA, TARGET).names
    q = np.random.default_rng(2).uniform(-1, 1, (6, len(names)))
    truth = _yourdfpy_path(true.read_bytes(), names, q, CAMERA, TARGET)
    written = _yourdfpy_path(out.read_bytes(), names, q, CAMERA, TARGET)
    assert np.max(np.abs(written - truth)) < 1e-9
    report = json.loads((tmp_path / "r").read_text())
    assert report["observer"]["observer"] == CAMERA and report["observer"]["tip"] == TARGET
    assert report["chain"]["base"] == TARGET  # read from the target to the camera
    assert report["notes"][0].startswith(
        "the rows are in head_camera_optical_frame's own frame and of target_link's: the "
        "origins at both ends (target_joint, head_camera_optical_joint) are calibrated"
    )
    assert main([*fit, "--pose-of", "world-in-tip", "--force"]) == 2
    assert "leave --pose-of out" in capsys.readouterr().err


def _assert_in_view(robot, q: np.ndarray, half_deg, range_m, facing_deg: float) -> None:
    """Every target pose at q (yourdfpy's FK, camera frame) inside the half angles (x, y),
    the distance range and the facing angle, by plain trigonometry."""
    T = _yourdfpy_path(URDF.read_bytes(), robot.joint_names, q, CAMERA, TARGET)
    x, y, z = T[:, :3, 3].T
    assert np.all(z > 0)
    assert np.all(np.degrees(np.abs(np.arctan2(x, z))) <= half_deg[0] + 1e-9)
    assert np.all(np.degrees(np.abs(np.arctan2(y, z))) <= half_deg[1] + 1e-9)
    distance = np.linalg.norm(T[:, :3, 3], axis=1)
    assert np.all((distance >= range_m[0]) & (distance <= range_m[1]))
    to_camera = -T[:, :3, 3] / distance[:, None]
    facing = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", T[:, :3, 2], to_camera), -1, 1)))
    assert np.all(facing <= facing_deg + 1e-9)


def test_plan_keeps_the_target_in_view(robot) -> None:
    """plan --observer --fov-deg --range-m (--avoid-collisions): every planned pose has the
    target in the stated view, checked here with yourdfpy's FK and plain trigonometry."""
    from urdfcal.planning import PlanOptions, plan_poses

    options = PlanOptions(
        random=10,
        candidates=150,
        fov_deg=(70.0, 50.0),
        range_m=(0.3, 1.5),
        facing_deg=60.0,
        avoid_collisions=True,
    )
    planned = plan_poses(robot, options)
    q = planned.plan.q
    _assert_in_view(robot, q, (35.0, 25.0), (0.3, 1.5), 60.0)
    assert "in view of head_camera_optical_frame" in planned.csv_text()
    free = planned.collision
    assert free is not None and all(not hits for hits in free.collisions(q))
    with pytest.raises(urdfcal.UrdfcalError, match="go together"):
        plan_poses(robot, PlanOptions(random=10, fov_deg=(50.0, 40.0)))


def test_an_observer_on_a_joint_axis_needs_an_estimated_frame() -> None:
    """The head's tilt link is the tilt joint's own child: its frame cannot hold a camera."""
    on_axis = load_observer_robot(URDF, "head_tilt_link", TARGET)
    sim = simulate_measurements(on_axis, SimulateOptions(random=30, test=0, seed=6))
    with pytest.raises(UrdfError, match="child of joint 'head_tilt_joint'"):
        fit_observer(on_axis, sim.data)


def test_plan_aims_the_head_at_the_target(robot) -> None:
    """A narrow view (20 x 15 deg) that fewer than 1 % of random configurations meet: the
    candidates aim the head's pan and tilt at the target, so the plan has its poses in
    view (checked with yourdfpy), and too far a range says so, not 'free of collisions'."""
    from urdfcal.design.aim import aimed_configs
    from urdfcal.design.view import FieldOfView
    from urdfcal.planning import PlanOptions, plan_poses
    from urdfcal.simulate.truth import random_configs

    view = FieldOfView((20.0, 15.0), (0.3, 1.5))
    chain, rng = robot.chain, np.random.default_rng(7)
    random_yield = view.sees(chain.fk(random_configs(chain, 3000, rng))).mean()
    aimed_yield = view.sees(chain.fk(aimed_configs(chain, view, 3000, rng, 0.05))).mean()
    assert random_yield < 0.01 < 0.05 < aimed_yield
    options = PlanOptions(random=10, candidates=120, fov_deg=view.fov_deg, range_m=view.range_m)
    planned = plan_poses(robot, options)
    _assert_in_view(robot, planned.plan.q, (10.0, 7.5), (0.3, 1.5), 60.0)
    assert "with head_tilt_joint, head_pan_joint aimed at target_link" in planned.csv_text()
    with pytest.raises(IdentificationError, match="in view of head_camera_optical_frame") as err:
        plan_poses(robot, replace(options, range_m=(3.0, 4.0)))
    assert "free of collisions" not in str(err.value)


def test_a_target_never_seen_is_named(tmp_path: Path, capsys) -> None:
    """Of several x_<id> targets, one the head camera never sees in a train row: one line
    naming it, exit 2 and no output; --allow-unidentifiable leaves it out, as one chain does."""
    import csv

    data, out = tmp_path / "targets.csv", tmp_path / "out.urdf"
    chain = ["--observer", CAMERA, "--tip", TARGET]
    simulate = ["simulate", str(URDF), *chain, "-o", str(data), "--random", "30", "--test", "4"]
    assert main([*simulate, "--targets", "3", "--seed", "8"]) == 0
    lines = data.read_text().splitlines()
    comments = [line for line in lines if line.startswith("#")]
    rows = list(csv.DictReader(line for line in lines if not line.startswith("#")))
    for row in rows:
        if row["split"] == "train":
            row.update(x_2="", y_2="", z_2="")
    with data.open("w", newline="") as f:
        f.write("".join(line + "\n" for line in comments))
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    capsys.readouterr()
    assert main(["fit", str(URDF), str(data), *chain, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "target(s) 2 never seen by 'head_camera_optical_frame'" in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    fit = ["fit", str(URDF), str(data), *chain, "-o", str(out), "--allow-unidentifiable"]
    assert main(fit) == 0
    assert "target(s) 2 never seen in a train row: left out" in capsys.readouterr().err


def test_rows_in_another_frame_are_warned_of_in_the_observers_words(robot) -> None:
    """Rows measured 0.3 m off the camera's frame: the camera's mount joint takes it, and
    the warning says to check the observer's frame (not --world-T-base, refused here)."""
    sim = simulate_measurements(robot, SimulateOptions(random=30, test=0, seed=9))
    shifted = np.eye(4)
    shifted[:3, 3] = [0.3, 0.0, 0.0]
    data = replace(sim.data, poses=shifted @ sim.data.poses)
    cal = fit_observer(robot, data)
    said = [w for w in cal.warnings if "head_camera_optical_joint's origin moves" in w]
    assert len(said) == 1 and "in head_camera_optical_frame's own frame" in said[0]
    assert not any("--world-T-base" in w for w in (*cal.warnings, *cal.report["data"]["warnings"]))
    assert said[0] in cal.report["data"]["warnings"]
