"""What the written URDF's frames mean: the tip link on the last joint (its tilt in <axis>,
an off-axis measured frame refused), minimal link-frame changes, rpy near the nominal, and
the default tip (never a gripper finger)."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.conftest import FIXTURES, ROBOTS, SAMPLES
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.data.writer import write_measurements
from urdfcal.errors import UrdfError
from urdfcal.identify.calibrate import calibrate
from urdfcal.model.cpc import CpcModel, urdf_from_cpc
from urdfcal.model.gauge import origin_changes
from urdfcal.robot.chain import load_chain
from urdfcal.robot.export import (
    edit_urdf,
    format_vector,
    origin_from_transform,
    transform_from_origin,
)
from urdfcal.simulate.truth import perturb_robot, protocol_configs, random_configs

IIWA = FIXTURES / "kuka_iiwa_model.urdf"


def _fit_and_write(chain, truth_chain, world_T_base, tmp_path: Path, measured=None, seed=0):
    """Noise-free protocol poses of ``truth_chain`` (tip frame · ``measured``), fitted and
    written: (written chain, exported origins, the truth's world_T_tip on held-out q, q)."""
    rng = np.random.default_rng(seed)
    measured = np.eye(4) if measured is None else measured
    q = protocol_configs(chain, 7, rng)
    data = Measurements.of_rows(chain.joints, q, poses=world_T_base @ truth_chain.fk(q) @ measured)
    exported = urdf_from_cpc(calibrate(chain, data).model, chain)
    out = tmp_path / "calibrated.urdf"
    out.write_bytes(
        edit_urdf(chain.path.read_bytes(), origins=exported.origins, axes=exported.axes)
    )
    q_test = random_configs(chain, 40, rng)
    written = load_chain(out, base=chain.base, tip=chain.tip)
    return written, exported, world_T_base @ truth_chain.fk(q_test) @ measured, q_test


def _tilted_iiwa(rng):
    """The iiwa chain, a true robot with perturbed origins and the last axis tilted 0.5° in
    lbr_iiwa_link_7 (which nothing but the <axis> can hold)."""
    chain = load_chain(IIWA, base="lbr_iiwa_link_0", tip="lbr_iiwa_link_7")
    truth = perturb_robot(chain, rng)
    last = truth.chain.joints[-1]
    tilt = Rotation.from_rotvec(np.deg2rad(0.5) * np.array([0.6, 0.8, 0.0]))
    joints = (*truth.chain.joints[:-1], replace(last, axis=tilt.apply(last.axis)))
    return chain, replace(truth.chain, joints=joints), truth.world_T_base


def test_a_tilted_last_axis_of_a_tip_link_is_written_into_its_axis_exactly(tmp_path):
    chain, truth_chain, W = _tilted_iiwa(np.random.default_rng(3))
    rng = np.random.default_rng(4)
    q = protocol_configs(chain, 7, rng)
    data = Measurements.of_rows(chain.joints, q, poses=W @ truth_chain.fk(q))
    csv, out, report = tmp_path / "d.csv", tmp_path / "cal.urdf", tmp_path / "r.json"
    csv.write_text(write_measurements(csv, data))
    assert (
        main(["fit", str(IIWA), str(csv), "-o", str(out), "--report", str(report), "--quiet"]) == 0
    )
    result = json.loads(report.read_text())
    q_test = random_configs(chain, 40, rng)
    got = np.array(result["world_T_base"]) @ load_chain(out, tip=chain.tip).fk(q_test)
    expected = W @ truth_chain.fk(q_test)
    assert np.max(np.abs(got[:, :3, 3] - expected[:, :3, 3])) < 1e-9
    assert np.max(np.abs(got[:, :3, :3] - expected[:, :3, :3])) < 1e-9
    # only the last joint's <axis> changes, to the true tilted axis, written as a clean unit
    # vector with the export's number format, and the report says why
    axes = {j["name"]: j["calibrated"]["axis"] for j in result["joints"]}
    changed = [  # axis_deg is the tilt the origins express too: compare the <axis> itself
        j["name"] for j in result["joints"] if j["calibrated"]["axis"] != j["nominal"]["axis"]
    ]
    assert changed == ["lbr_iiwa_joint_7"]
    axis = np.array(axes["lbr_iiwa_joint_7"])
    np.testing.assert_allclose(axis, truth_chain.joints[-1].axis, atol=1e-9)
    assert f'<axis xyz="{format_vector(axis)}"/>' in out.read_text()
    assert abs(np.linalg.norm([float(v) for v in format_vector(axis).split()]) - 1) < 1e-15
    assert any("<axis> of lbr_iiwa_joint_7 is rewritten" in note for note in result["notes"])


def test_a_measured_frame_off_the_last_axis_is_refused_with_nothing_written(tmp_path, capsys):
    chain, truth_chain, W = _tilted_iiwa(np.random.default_rng(4))
    probe = transform_from_origin([0.03, 0.02, 0.0283], [np.deg2rad(17), 0, 0])  # 45 mm, 17°
    q = protocol_configs(chain, 7, np.random.default_rng(5))
    data = Measurements.of_rows(chain.joints, q, poses=W @ truth_chain.fk(q) @ probe)
    csv = tmp_path / "probe.csv"
    csv.write_text(write_measurements(csv, data))
    out = tmp_path / "out.urdf"
    argv = ["fit", str(IIWA), str(csv), "-o", str(out), "--report", str(tmp_path / "r.json")]
    assert main([*argv, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    # the probe origin's distance from the true last axis (a line through link_7's origin)
    a, p = truth_chain.joints[-1].axis, probe[:3, 3]
    distance_mm = 1000 * np.linalg.norm(p - (p @ a) * a)
    found = re.search(
        r"the measured frame is ([0-9.]+) mm .* off the axis of lbr_iiwa_joint_7", err
    )
    assert found and abs(float(found[1]) - distance_mm) < 0.01
    assert "add a fixed tool link" in err and "--measured-frame estimate" in err
    assert not out.exists() and not (tmp_path / "r.json").exists()


def test_noise_on_a_tip_link_frame_is_not_taken_for_an_offset():
    """With noise, an on-axis measured frame passes the chi-square test, and the fit keeps
    the tip origin exactly on the last axis."""
    from urdfcal.simulate.truth import add_pose_noise

    rng = np.random.default_rng(6)
    chain, truth_chain, W = _tilted_iiwa(rng)
    q = protocol_configs(chain, 7, rng)
    poses = add_pose_noise(W @ truth_chain.fk(q), rng, 0.05, 0.1)
    model = calibrate(chain, Measurements.of_rows(chain.joints, q, poses=poses)).model
    assert np.all(model.links[-1][:3, 3] == 0.0)


def _largest_changes(chain, origins: dict) -> np.ndarray:
    """The largest shift (m) and turn (rad) from nominal of the origins the export writes
    (every chain joint's but joint 1's, which world_T_base holds, and the last tool joint's);
    a joint missing from ``origins`` keeps its nominal origin."""
    own = {j.name: j.parent_T_joint for j in chain.joints[1:]}
    own.update(zip(chain.tool_joints[-1:], chain.tool_origins[-1:]))
    nominal = np.array(list(own.values()))
    other = np.array([origins.get(k, T) for k, T in own.items()])
    return np.max(origin_changes(nominal, other), axis=1)


PRISMATIC_ROWS = {  # chains with 2 and 3 prismatic joints in a row
    "pprr": [("prismatic", "1 0 0", "0 0 0.5"), ("prismatic", "0 1 0", "0 0.2 0"),
             ("revolute", "0 0 1", "0.3 0 0"), ("revolute", "0 1 0", "0 0 0.2")],
    "rpppr": [("revolute", "0 0 1", "0 0 0.4"), ("prismatic", "1 0 0", "0.1 0 0"),
              ("prismatic", "0 0.6 0.8", "0 0.1 0"), ("prismatic", "0 0 -1", "0 0 0.1"),
              ("revolute", "1 0 0", "0.1 0 0")],
}  # fmt: skip


def _prismatic_chain(tmp_path: Path, name: str):
    links, joints = ['<link name="l0"/>'], []
    for k, (kind, axis, xyz) in enumerate(PRISMATIC_ROWS[name], start=1):
        links.append(f'<link name="l{k}"/>')
        limit = 'lower="-0.3" upper="0.3"' if kind == "prismatic" else 'lower="-3" upper="3"'
        joints.append(
            f'<joint name="j{k}" type="{kind}"><parent link="l{k - 1}"/><child link="l{k}"/>'
            f'<origin xyz="{xyz}" rpy="0.1 0 0"/><axis xyz="{axis}"/>'
            f'<limit {limit} effort="1" velocity="1"/></joint>'
        )
    n = len(PRISMATIC_ROWS[name])
    tool = (
        f'<link name="tool0"/><joint name="tool_joint" type="fixed"><parent link="l{n}"/>'
        '<child link="tool0"/><origin xyz="0.05 0.02 0.1"/></joint>'
    )
    path = tmp_path / f"{name}.urdf"
    path.write_text(f'<robot name="{name}">{"".join(links + joints)}{tool}</robot>')
    return load_chain(path, tip="tool0")


@pytest.mark.parametrize(
    ("name", "seeds"),
    [("gantry", (0, 1, 2)), ("pprr", (0, 1, 2)), ("rpppr", (0, 1, 2)), ("puma560", (0, 1, 2)),
     ("mixed_chain", (0, 1, 2)), ("ur5", (0, 1, 2)), ("iiwa", (0, 3, 4, 5))],
)  # fmt: skip
def test_no_calibrated_origin_moves_further_from_nominal_than_the_truths(tmp_path, name, seeds):
    """The gauges (turns about and slides along each axis; any slide of a prismatic joint)
    are spent so that, on noise-free data, no written origin turns further from nominal than
    the true robot's furthest-turned one (the truth is one choice of gauges: the bound
    always holds; the gantry's 3.3° gauge jump is gone), and, for these truths, none shifts
    further than the truth's furthest-shifted one (see the next test: it need not hold).
    The first seed is fitted and written (exact through the URDF and world_T_base), the
    others convert the true model (the same kinematics, in other gauges) to keep it quick."""
    if name in PRISMATIC_ROWS:
        chain = _prismatic_chain(tmp_path, name)
    else:
        path, base, tip = ROBOTS[name]
        chain = load_chain(path, base=base, tip=tip)
    for seed in seeds:
        truth = perturb_robot(chain, np.random.default_rng(seed))
        if seed == seeds[0]:
            written, exported, expected, q = _fit_and_write(
                chain, truth.chain, truth.world_T_base, tmp_path, seed=seed
            )
            got = exported.world_T_base @ written.fk(q)
            assert np.max(np.abs(got - expected)) < 1e-9
        else:
            model = CpcModel.from_chain(truth.chain, truth.world_T_base)
            exported = urdf_from_cpc(model, chain)
        calibrated = _largest_changes(chain, exported.origins)
        assert np.all(calibrated <= _largest_changes(chain, truth.origins) + 1e-9)
        assert np.degrees(calibrated[1]) < 0.5  # the perturbation's own size


def test_a_truth_with_smaller_shifts_than_the_least_turning_gauges_keeps_them():
    """No gauge choice can stay within both of the truth's bounds for every truth: on this
    iiwa the written origins turn at most 0.33° (the least possible) and shift up to 2.23 mm,
    the truth's turn up to 0.48° and shift at most 2.15 mm. Both reproduce the same
    kinematics, so were the written origins the truth, a URDF with the truth's 2.15 mm would
    turn further than it."""
    path, base, tip = ROBOTS["iiwa"]
    chain = load_chain(path, base=base, tip=tip)
    truth = perturb_robot(chain, np.random.default_rng(1))
    model = CpcModel.from_chain(truth.chain, truth.world_T_base)
    calibrated = _largest_changes(chain, urdf_from_cpc(model, chain).origins)
    true = _largest_changes(chain, truth.origins)
    assert calibrated[1] < 0.7 * true[1] and calibrated[0] > 1.03 * true[0]


def _equivalent_rpy(rpy: np.ndarray) -> np.ndarray:
    """Both branches of an rpy, each angle shifted by -2, …, 2 turns: (2·125, 3)."""
    r, p, y = rpy
    turns = 2 * np.pi * np.stack(np.meshgrid(*[np.arange(-2, 3)] * 3), -1).reshape(-1, 3)
    return np.concatenate([[r, p, y] + turns, [r + np.pi, np.pi - p, y + np.pi] + turns])


def test_rpy_takes_the_equivalent_form_closest_to_the_nominal():
    # the examples: UR5 wrist_1 and a Kinova 0 pi 0
    T = transform_from_origin([0, 0, 0], [2.648, 1.5635, 2.647])
    _, rpy = origin_from_transform(T, [0, 1.5708, 0])
    np.testing.assert_allclose(rpy, [2.648 - np.pi, np.pi - 1.5635, 2.647 - np.pi], atol=1e-12)
    T = transform_from_origin([0, 0, 0], [3.137, 0.0026, -3.1412])
    _, rpy = origin_from_transform(T, [0, np.pi, 0])
    assert np.max(np.abs(rpy - [0, np.pi, 0])) < 0.01
    # random rotations near the singular pitch, random nominal rpy near it too
    rng = np.random.default_rng(0)
    for _ in range(300):
        pitch = rng.choice([-1, 1]) * np.pi / 2 + rng.normal() * 10.0 ** rng.uniform(-12, -1)
        truth = np.array([rng.uniform(-np.pi, np.pi), pitch, rng.uniform(-np.pi, np.pi)])
        near = truth + rng.normal(0, 0.3, 3) + 2 * np.pi * rng.integers(-1, 2, 3)
        T = transform_from_origin([0, 0, 0], truth)
        _, rpy = origin_from_transform(T, near)
        assert np.max(np.abs(transform_from_origin([0, 0, 0], rpy) - T)) < 1e-14
        forms = _equivalent_rpy(origin_from_transform(T)[1])
        assert np.sum((rpy - near) ** 2) <= np.min(np.sum((forms - near) ** 2, axis=1)) + 1e-12


@pytest.mark.parametrize("sign", [1, -1])
def test_at_gimbal_lock_roll_and_yaw_split_as_the_nominals_do(sign):
    near = np.array([0.4, sign * 1.5, -0.7])
    T = transform_from_origin([0, 0, 0], [1.0, sign * np.pi / 2, 0.3])
    _, rpy = origin_from_transform(T, near)
    assert np.max(np.abs(transform_from_origin([0, 0, 0], rpy) - T)) < 1e-15
    # only roll - yaw (pitch +pi/2) or roll + yaw (pitch -pi/2) is fixed: the rest follows near
    combined = (1.0 - sign * 0.3, near[0] - sign * near[2])
    step = (combined[0] - combined[1]) / 2
    np.testing.assert_allclose(rpy, [near[0] + step, sign * np.pi / 2, near[2] - sign * step])


def test_the_ur5_export_writes_each_rpy_near_its_nominal(tmp_path):
    path, base, tip = ROBOTS["ur5"]
    chain = load_chain(path, base=base, tip=tip)
    truth = perturb_robot(chain, np.random.default_rng(0))
    _fit_and_write(chain, truth.chain, truth.world_T_base, tmp_path)
    import lxml.etree as etree

    def rpys(p):
        root = etree.parse(str(p)).getroot()
        return {
            j.get("name"): np.array([float(v) for v in j.find("origin").get("rpy").split()])
            for j in root.iter("joint")
            if j.find("origin") is not None
        }

    before, after = rpys(path), rpys(tmp_path / "calibrated.urdf")
    for name, rpy in after.items():
        T = transform_from_origin([0, 0, 0], rpy)
        forms = _equivalent_rpy(rpy)
        assert np.max(np.abs(transform_from_origin([0, 0, 0], forms[-1]) - T)) < 1e-12
        closest = np.min(np.sum((forms - before[name]) ** 2, axis=1))
        assert np.sum((rpy - before[name]) ** 2) <= closest + 1e-12
    # wrist_1 stays on the nominal's branch: its pitch moves by the true turn (< 0.5°) only
    assert abs(after["wrist_1_joint"][1] - before["wrist_1_joint"][1]) < np.deg2rad(0.5)


def test_the_default_tip_is_the_arm_end_not_a_gripper_finger():
    panda = load_chain(FIXTURES / "panda.urdf")
    assert (panda.tip, panda.n) == ("panda_hand_tcp", 7)
    assert load_chain(SAMPLES / "mixed_chain.urdf").tip == "tool0"  # not finger_left


GRIPPER = """<robot name="g">
  <link name="base_link"/><link name="hand"/><link name="left"/><link name="right"/>
  <joint name="arm" type="revolute"><parent link="base_link"/><child link="hand"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="left_joint" type="prismatic"><parent link="hand"/><child link="left"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="1" velocity="1"/></joint>
  <joint name="right_joint" type="prismatic"><parent link="hand"/><child link="right"/>
    <axis xyz="0 -1 0"/><limit lower="0" upper="0.04" effort="1" velocity="1"/>{mimic}</joint>
</robot>"""


@pytest.mark.parametrize(
    "mimic, message",
    [
        ('<mimic joint="left_joint"/>', "runs through a joint that a <mimic> follows (a gripper: "),
        ("", "several tip links end a chain of 2 actuated joints (left, right); pass --tip"),
    ],
)
def test_a_gripper_without_an_arm_end_is_an_error_listing_the_candidates(
    tmp_path, capsys, mimic, message
):
    path = tmp_path / "g.urdf"
    path.write_text(GRIPPER.format(mimic=mimic))
    with pytest.raises(UrdfError, match="pass --tip"):
        load_chain(path)
    assert main(["show", str(path)]) == 2
    assert message in capsys.readouterr().err
    assert load_chain(path, tip="hand").n == 1
