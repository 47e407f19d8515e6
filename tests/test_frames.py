"""Frames the written URDF holds or does not: a known measurement frame (``fit --world-T-base``)
and an estimated measured frame on the tip link (``fit --measured-frame estimate``)."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.conftest import ROBOTS, SAMPLES
from urdfcal.cli import main
from urdfcal.data.reader import read_measurements
from urdfcal.data.writer import write_measurements
from urdfcal.model.cpc import CpcModel, urdf_from_cpc
from urdfcal.model.frames import read_world_T_base, turn_and_slide
from urdfcal.model.spatial import invert_transforms, transforms_from
from urdfcal.report.report import joint_changes
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import perturb_robot

#: A probe bolted to the tip link: 17 deg and 45 mm off it (tip_T_measured).
PROBE = transforms_from(Rotation.from_rotvec([0.2, -0.15, 0.1]).as_matrix(), [0.03, -0.02, 0.03])


def _chain_args(name: str) -> list[str]:
    _, base, tip = ROBOTS[name]
    return (["--base", base] if base else []) + ["--tip", tip]


def _simulate(tmp_path: Path, name: str, *args: str) -> tuple[Path, np.ndarray]:
    """Noise-free data of a perturbed robot (its URDF as tmp_path/true.urdf) and the true
    world_T_base."""
    data = tmp_path / "d.csv"
    argv = ["simulate", str(ROBOTS[name][0]), "-o", str(data), "--force"]
    argv += ["--true-urdf", str(tmp_path / "true.urdf"), *_chain_args(name), *args]
    assert main(argv) == 0
    for line in data.read_text().splitlines():
        if line.startswith("# true world_T_base"):
            values = [float(v) for v in line.split(":", 1)[1].split()]
            return data, np.array(values).reshape(4, 4)
    raise AssertionError("no true world_T_base comment")


def _fit(tmp_path: Path, name: str, data: Path, *args: str) -> dict:
    out, report = tmp_path / "cal.urdf", tmp_path / "r.json"
    argv = ["fit", str(ROBOTS[name][0]), str(data), "-o", str(out), "--report", str(report)]
    assert main([*argv, "--quiet", "--force", *_chain_args(name), *args]) == 0
    return json.loads(report.read_text())


def _fk(path: Path, name: str, q: np.ndarray) -> np.ndarray:
    _, base, tip = ROBOTS[name]
    return load_chain(path, base=base, tip=tip).fk(q)


def _test_rows(data: Path, name: str):
    _, base, tip = ROBOTS[name]
    return read_measurements(data, load_chain(ROBOTS[name][0], base=base, tip=tip).joints)[0].test


@pytest.mark.parametrize(
    "name",
    ["puma560", "arm7", "stanford_arm", "scara", "gantry", "mixed_chain", "ur5", "panda"]
    + ["iiwa"],
)
def test_known_frame_puts_the_base_calibration_into_the_urdf(tmp_path, name):
    """With world_T_base given, the URDF alone reproduces the true base -> tip pose to 1e-9 m
    and rad, joint 1's turn, slide (and a prismatic joint 1's offset) included."""
    data, W = _simulate(tmp_path, name)
    (tmp_path / "w.json").write_text(json.dumps({"world_T_base": W.tolist()}))
    report = _fit(tmp_path, name, data, "--world-T-base", str(tmp_path / "w.json"))
    np.testing.assert_array_equal(report["world_T_base"], W)
    assert report["frames"]["world_T_base"] == "given"
    assert report["joints"][0]["change"]["translation_mm"] > 0.1  # joint 1's origin is written
    assert not report["joints"][0]["change"]["in_world_T_base"]
    q = np.random.default_rng(7).uniform(-1, 1, (40, len(report["chain"]["joints"]))) * 0.5
    got, true = _fk(tmp_path / "cal.urdf", name, q), _fk(tmp_path / "true.urdf", name, q)
    assert np.max(np.abs(got[:, :3, 3] - true[:, :3, 3])) < 1e-9
    assert np.max(np.abs(got[:, :3, :3] - true[:, :3, :3])) < 1e-9


@pytest.mark.parametrize("method", ["closed-form", "refine"])
def test_identity_frame_with_each_method(tmp_path, method):
    """Data in base-link coordinates (``identity``): both methods write the whole base."""
    data, W = _simulate(tmp_path, "gantry")
    chain = load_chain(ROBOTS["gantry"][0], tip="tool0")
    m, _ = read_measurements(data, chain.joints)
    local = tmp_path / "local.csv"
    local.write_text(write_measurements(local, replace(m, poses=invert_transforms(W) @ m.poses)))
    report = _fit(tmp_path, "gantry", local, "--world-T-base", "identity", "--method", method)
    assert report["method"]["path"] == method
    np.testing.assert_array_equal(report["world_T_base"], np.eye(4))
    test = m.test
    got = _fk(tmp_path / "cal.urdf", "gantry", test.q)
    true = invert_transforms(W) @ test.poses
    assert np.max(np.abs(got[:, :3, 3] - true[:, :3, 3])) < 1e-9
    assert np.max(np.abs(got[:, :3, :3] - true[:, :3, :3])) < 1e-9


@pytest.mark.parametrize(
    ("name", "kind"), [("puma560", ["--position-only"]), ("gantry", ["--targets", "3"])]
)
def test_known_frame_with_point_data(tmp_path, name, kind):
    """Points measured in a known frame: the URDF alone (with the reported target offsets)
    puts every held-out point where it was measured, to 1e-9 m. The parameter set and its
    rank are those of a fit with a fitted base: B has its 6 parameters either way, only
    where they are written differs."""
    data, W = _simulate(tmp_path, name, "--random", "80", *kind)
    fitted = _fit(tmp_path, name, data)["refinement"]
    (tmp_path / "w.json").write_text(json.dumps(W.tolist()))  # a bare 4x4
    report = _fit(tmp_path, name, data, "--world-T-base", str(tmp_path / "w.json"))
    assert (report["refinement"]["rank"], report["refinement"]["parameters"]) == (
        fitted["rank"],
        fitted["parameters"],
    )
    test = _test_rows(data, name)
    tip = _fk(tmp_path / "cal.urdf", name, test.q)
    offsets = np.zeros((1, 3))
    if "targets" in report:
        offsets = np.array([report["targets"][t]["tip_xyz_m"] for t in test.target_ids])
    predicted = np.einsum("nij,kj->nki", tip[:, :3, :3], offsets) + tip[:, None, :3, 3]
    measured = test.points @ W[:3, :3] - W[:3, 3] @ W[:3, :3]  # in base-link coordinates
    seen = np.isfinite(measured).all(axis=-1)
    assert np.max(np.abs(predicted[seen] - measured[seen])) < 1e-9


def test_without_the_frame_joint_1_is_reported_in_world_T_base(tmp_path, capsys):
    data, _ = _simulate(tmp_path, "puma560")
    capsys.readouterr()
    out = tmp_path / "cal.urdf"
    argv = ["fit", str(SAMPLES / "puma560.urdf"), str(data), "-o", str(out)]
    assert main([*argv, "--report", str(tmp_path / "r.json"), "--tip", "tool0"]) == 0
    printed = capsys.readouterr().out
    row = next(line for line in printed.splitlines() if line.startswith("joint_1 "))
    assert "in world_T_base" in row
    assert "Δ axis" not in printed and "axis tilt deg" in printed
    assert "the calibrated base link differs from the physical base_link" in printed
    report = json.loads((tmp_path / "r.json").read_text())
    frames = report["frames"]
    assert frames["world_T_base"] == "fitted" and frames["measured_frame"] == "tip"
    assert f"turns {frames['joint1_turn_deg']:.4f} deg" in printed
    assert report["joints"][0]["change"]["in_world_T_base"]
    assert not any(j["change"]["in_world_T_base"] for j in report["joints"][1:])


@pytest.mark.parametrize("name", ["puma560", "gantry"])
def test_turn_and_slide_of_a_screw_about_joint_1(name):
    """A world_T_base that is a pure screw about a line parallel to joint 1's axis gives
    back its turn and slide exactly."""
    chain = load_chain(ROBOTS[name][0], tip="tool0")
    a = chain.joints[0].origin[:3, :3] @ chain.joints[0].axis
    p = np.array([0.3, -0.2, 0.5])
    turn, slide = 0.7, -0.042
    R = Rotation.from_rotvec(turn * a).as_matrix()
    W = transforms_from(R, p - R @ p + slide * a)
    np.testing.assert_allclose(turn_and_slide(W, chain), (turn, slide), rtol=0, atol=1e-12)


def test_axis_tilt_of_joint_1_in_a_known_frame():
    """The axis tilt column is the angle between the nominal and calibrated axis directions
    in the parent link frame: with the base known, joint 1's is the true tilt exactly."""
    chain = load_chain(SAMPLES / "puma560.urdf", tip="tool0")
    truth = perturb_robot(chain, np.random.default_rng(3))
    model = CpcModel.from_chain(truth.chain, truth.world_T_base)
    exported = urdf_from_cpc(model, chain, world_T_base=truth.world_T_base)
    rows = joint_changes(chain, exported)
    first = chain.joints[0]
    nominal = first.parent_T_joint[:3, :3] @ first.axis
    true = truth.chain.joints[0].parent_T_joint[:3, :3] @ first.axis
    expected = np.degrees(np.arctan2(np.linalg.norm(np.cross(nominal, true)), nominal @ true))
    assert expected > 0.05
    assert rows[0]["change"]["axis_deg"] == pytest.approx(expected, abs=1e-9)


def _probe_data(tmp_path: Path, name: str) -> tuple[Path, np.ndarray]:
    """Noise-free poses of a probe (PROBE) on the tip link of a perturbed robot."""
    data, W = _simulate(tmp_path, name)
    m, _ = read_measurements(data, load_chain(ROBOTS[name][0], **_ends(name)).joints)
    probe = tmp_path / "probe.csv"
    probe.write_text(write_measurements(probe, replace(m, poses=m.poses @ PROBE)))
    return probe, W


def _ends(name: str) -> dict:
    return {"base": ROBOTS[name][1], "tip": ROBOTS[name][2]}


def _joint_xml(path: Path) -> dict[str, str]:
    text = path.read_text()
    return {m[1]: m[0] for m in re.finditer(r'<joint name="([^"]+)".*?</joint>', text, re.S)}


@pytest.mark.parametrize(("name", "check"), [("puma560", True), ("arm7", False), ("iiwa", False)])
def test_estimated_measured_frame(tmp_path, name, check):
    """A probe on the tip link: the tool joints keep their XML byte for byte, and URDF ·
    world_T_base · tip_T_measured reproduce the held-out measurements to 1e-9; ``check``
    applies both from the report (run once: it imports torch). On iiwa the tip link is
    the last joint's child: the probe is fitted all the same."""
    data, _ = _probe_data(tmp_path, name)
    report = _fit(tmp_path, name, data, "--measured-frame", "estimate")
    assert report["frames"]["measured_frame"] == "estimate"
    chain = load_chain(ROBOTS[name][0], **_ends(name))
    before, after = _joint_xml(ROBOTS[name][0]), _joint_xml(tmp_path / "cal.urdf")
    for joint in chain.tool_joints:
        assert after[joint] == before[joint]
    assert any(after[j] != before[j] for j in chain.names)
    W, X = np.array(report["world_T_base"]), np.array(report["tip_T_measured"])
    test = _test_rows(data, name)
    got = W @ _fk(tmp_path / "cal.urdf", name, test.q) @ X
    assert np.max(np.abs(got[:, :3, 3] - test.poses[:, :3, 3])) < 1e-9
    assert np.max(np.abs(got[:, :3, :3] - test.poses[:, :3, :3])) < 1e-9
    if not check:
        return
    rows = tmp_path / "rows.csv"
    argv = ["check", str(tmp_path / "cal.urdf"), str(data), "--world-T-base"]
    assert main([*argv, str(tmp_path / "r.json"), "--rows", str(rows)]) == 0
    table = np.genfromtxt(rows, delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert np.max(table["position_mm"]) < 1e-6 and np.max(table["orientation_deg"]) < 1e-6


def test_estimated_measured_frame_in_a_known_frame(tmp_path):
    """Both at once: the URDF holds the base calibration, tip_T_measured the probe."""
    data, W = _probe_data(tmp_path, "mixed_chain")
    (tmp_path / "w.json").write_text(json.dumps({"world_T_base": W.tolist()}))
    argv = ["--measured-frame", "estimate", "--world-T-base", str(tmp_path / "w.json")]
    report = _fit(tmp_path, "mixed_chain", data, *argv)
    test = _test_rows(data, "mixed_chain")
    got = _fk(tmp_path / "cal.urdf", "mixed_chain", test.q) @ np.array(report["tip_T_measured"])
    local = invert_transforms(W) @ test.poses
    assert np.max(np.abs(got[:, :3, 3] - local[:, :3, 3])) < 1e-9
    assert np.max(np.abs(got[:, :3, :3] - local[:, :3, :3])) < 1e-9


def _fails(capsys, argv: list[str]) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


@pytest.mark.parametrize(
    ("content", "phrase"),
    [
        (None, "no such file"),
        ("{nope", "not JSON"),
        ('{"residuals": {}}', "no 'world_T_base' key"),
        ("[[1, 0, 0], [0, 1, 0], [0, 0, 1]]", "4x4 nested list"),
        ("[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]", "not a rigid transform"),
        ("[[1, 0, 0, NaN], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]", "non-finite"),
        ("[[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]", "reflection"),
    ],
)
def test_bad_world_T_base(tmp_path, capsys, content, phrase):
    path = tmp_path / "w.json"
    if content is not None:
        path.write_text(content)
    out = tmp_path / "cal.urdf"
    argv = ["fit", str(SAMPLES / "scara.urdf"), str(SAMPLES / "scara.csv"), "-o", str(out)]
    assert phrase in _fails(capsys, [*argv, "--world-T-base", str(path)])
    assert not out.exists()


def test_read_world_T_base_makes_the_rotation_exact(tmp_path):
    R = Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix() + 1e-8  # rigid to 1e-6 only
    path = tmp_path / "w.json"
    path.write_text(json.dumps(transforms_from(R, [1.0, 2.0, 3.0]).tolist()))
    W = read_world_T_base(str(path))
    np.testing.assert_allclose(W[:3, :3].T @ W[:3, :3], np.eye(3), rtol=0, atol=1e-15)
    np.testing.assert_allclose(W[:3, :3], R, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(read_world_T_base("identity"), np.eye(4))


def test_estimate_rejects_point_data(tmp_path, capsys):
    data, _ = _simulate(tmp_path, "scara", "--random", "40", "--position-only")
    argv = ["fit", str(SAMPLES / "scara.urdf"), str(data), "-o", str(tmp_path / "c.urdf")]
    err = _fails(capsys, [*argv, "--measured-frame", "estimate"])
    assert "--measured-frame estimate needs full poses" in err
    assert not (tmp_path / "c.urdf").exists()


def test_a_wrong_known_frame_is_warned_about(tmp_path, capsys):
    """Tracker-frame points declared as base-link coordinates: least squares (from a fitted
    base) still fits them exactly, but joint 1's origin has to move metres, and fit says so."""
    data, _ = _simulate(tmp_path, "puma560", "--random", "60", "--position-only")
    capsys.readouterr()
    report = _fit(tmp_path, "puma560", data, "--world-T-base", "identity")
    assert capsys.readouterr().err == ""  # --quiet: the warning is in the report only
    warned = "with --world-T-base identity, joint_1's origin moves"
    assert any(warned in w for w in report["data"]["warnings"])
    assert report["residuals"]["test"]["calibrated"]["position_mm"]["max"] < 1e-6
