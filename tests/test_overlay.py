"""``fit --overlay``: the calibration as YAML for xacro's load_yaml, checked by expanding real
xacro files (the ``xacro`` package, in-process) that load it."""

from __future__ import annotations

import datetime
import json
import re
from pathlib import Path

import numpy as np
import pytest
import xacro
import yaml
from lxml import etree

from tests.conftest import FIXTURES, SAMPLES
from urdfcal import __version__
from urdfcal.cli import main
from urdfcal.errors import OverlayError
from urdfcal.model.spatial import rotvecs_from_rotations
from urdfcal.robot.chain import load_chain
from urdfcal.robot.export import edit_urdf, format_vector, transform_from_origin
from urdfcal.robot.overlay import (
    UR_ENTRIES,
    UR_HEADER,
    changed_joints,
    joint_attributes,
    ur_overlay,
)
from urdfcal.simulate.truth import random_configs

XACRO_NS = "http://www.ros.org/wiki/xacro"
#: config/ur5/default_kinematics.yaml of ur_description 2.4.5 (Universal_Robots_ROS2_Description)
UR5_DEFAULT = {
    "shoulder": (0, 0, 0.089159, 0, 0, 0),
    "upper_arm": (0, 0, 0, 1.570796327, 0, 0),
    "forearm": (-0.425, 0, 0, 0, 0, 0),
    "wrist_1": (-0.39225, 0, 0.10915, 0, 0, 0),
    "wrist_2": (0, -0.09465, -1.941303950897609e-11, 1.570796327, 0, 0),
    "wrist_3": (0, 0.0823, -1.688001216681175e-11, 1.570796326589793, np.pi, np.pi),
}
KEYS = ("x", "y", "z", "roll", "pitch", "yaw")
#: The ``#`` lines heading a UR calibration file (of one chain, or of each arm of a tree).
UR_HEAD = re.compile(
    r"# Universal Robots calibration written by urdfcal (?P<urdfcal_version>\S+) from "
    r"(?P<urdf>\S+) and (?P<data>\S+) \((?P<created>[^)]+)\)\n"
    r"# hash: of these values, not the robot controller's own calibration checksum\n"
)


def utc_second() -> datetime.datetime:
    """Now, UTC, to the second (what a file's ``created`` holds)."""
    return datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0)


def ur_header(text: str, started: datetime.datetime) -> dict[str, str]:
    """The provenance named by the first lines of UR calibration file ``text``, in the
    order of :data:`UR_HEADER`; its urdfcal version this one's, its ``created`` a UTC ISO
    8601 time to the second between ``started`` and now."""
    found = UR_HEAD.match(text)
    assert found, text[:300]
    assert tuple(found.groupdict()) == UR_HEADER
    assert found["urdfcal_version"] == __version__
    created = datetime.datetime.fromisoformat(found["created"])
    assert created.isoformat(timespec="seconds") == found["created"]
    assert created.utcoffset() == datetime.timedelta(0)
    assert started <= created <= utc_second()
    return found.groupdict()


def _simulate_and_fit(tmp: Path, urdf: Path, tip: str, *fit_flags: str) -> tuple[int, Path]:
    data = tmp / "data.csv"
    args = ["--tip", tip]
    assert main(["simulate", str(urdf), "-o", str(data), *args, "--noise-mm", "0.02"]) == 0
    out = tmp / "cal.urdf"
    status = main(["fit", str(urdf), str(data), "-o", str(out), "--quiet", *args, *fit_flags])
    return status, out


def _expand(path: Path, **mappings: str) -> Path:
    """Expand a xacro file with the xacro package; returns the URDF written next to it."""
    doc = xacro.process_file(str(path), mappings=mappings)
    out = path.with_name(path.name.removesuffix(".xacro").removesuffix(".urdf") + ".urdf")
    out.write_text(doc.toprettyxml(indent="  "))
    return out


def _fk(urdf: Path, tip: str, q: np.ndarray) -> np.ndarray:
    return load_chain(urdf, tip=tip).fk(q)


def test_overlay_reproduces_the_written_origins_exactly(tmp_path):
    urdf = SAMPLES / "puma560.urdf"
    overlay, report = tmp_path / "cal.yaml", tmp_path / "report.json"
    status, out = _simulate_and_fit(
        tmp_path, urdf, "tool0", "--overlay", str(overlay), "--report", str(report)
    )
    assert status == 0
    cal = yaml.safe_load(overlay.read_text())
    chain = load_chain(urdf, tip="tool0")
    names = [*chain.names, *chain.tool_joints]
    written = joint_attributes(out.read_bytes(), names)
    nominal = joint_attributes(urdf.read_bytes(), names)
    assert cal["joints"], "the fit changed no joint"
    for name in names:
        if name in cal["joints"]:
            entry = cal["joints"][name]
            assert (entry["xyz"], entry["rpy"]) == (written[name]["xyz"], written[name]["rpy"])
            assert "axis" not in entry  # fit keeps every <axis>
        else:
            assert written[name] == nominal[name]
    assert list(cal["joints"]) == [n for n in names if n in cal["joints"]]  # chain order
    world_T_base = np.array(yaml.safe_load(report.read_text())["world_T_base"])
    overlay_T = transform_from_origin(
        *(np.array(cal["world_T_base"][k].split(), float) for k in ("xyz", "rpy"))
    )
    assert np.abs(overlay_T - world_T_base).max() < 1e-14  # rpy text round trip: a few ulp
    assert cal["provenance"]["chain"]["tip"] == "tool0"
    assert cal["provenance"]["calibrated_urdf"] == str(out)


def test_a_xacro_that_loads_the_overlay_expands_to_the_calibrated_kinematics(tmp_path):
    urdf = SAMPLES / "puma560.urdf"
    overlay = tmp_path / "cal.yaml"
    status, out = _simulate_and_fit(tmp_path, urdf, "tool0", "--overlay", str(overlay))
    assert status == 0
    changed = yaml.safe_load(overlay.read_text())["joints"]
    # the description as a xacro: its chain joints take their origins from the overlay
    root = etree.fromstring(urdf.read_bytes())
    robot = etree.Element("robot", root.attrib, nsmap={"xacro": XACRO_NS})
    robot.extend(root)
    robot.insert(0, etree.Element(f"{{{XACRO_NS}}}arg", name="calibration", default=""))
    robot.insert(
        1,
        etree.Element(
            f"{{{XACRO_NS}}}property",
            name="cal",
            value="${xacro.load_yaml('$(arg calibration)')}",
        ),
    )
    for joint in robot.iter("joint"):
        name = joint.get("name")
        if name in changed:
            origin = joint.find("origin")
            for key in ("xyz", "rpy"):
                origin.set(key, f"${{cal['joints']['{name}']['{key}']}}")
    source = tmp_path / "robot.urdf.xacro"
    source.write_bytes(etree.tostring(robot, xml_declaration=True, encoding="utf-8"))
    expanded = _expand(source, calibration=str(overlay))
    q = random_configs(load_chain(urdf, tip="tool0"), 200, np.random.default_rng(0))
    calibrated = _fk(out, "tool0", q)
    assert np.abs(_fk(expanded, "tool0", q) - calibrated).max() < 1e-12
    assert np.abs(_fk(urdf, "tool0", q) - calibrated).max() > 1e-3  # the calibration matters


def _ur_xacro(path: Path) -> Path:
    """ur_description's kinematic chain (ur_macro.xacro, ur_common.xacro of version 2.4.5:
    the same joints, frames and property names, without meshes and inertias), loading the
    kinematics file given as the argument ``kinematics_params`` (ur.urdf.xacro's name; its
    macro's ``kinematics_parameters_file``)."""
    joints = [
        ("shoulder_pan_joint", "base_link_inertia", "shoulder_link", "shoulder", "2*pi"),
        ("shoulder_lift_joint", "shoulder_link", "upper_arm_link", "upper_arm", "2*pi"),
        ("elbow_joint", "upper_arm_link", "forearm_link", "forearm", "pi"),
        ("wrist_1_joint", "forearm_link", "wrist_1_link", "wrist_1", "2*pi"),
        ("wrist_2_joint", "wrist_1_link", "wrist_2_link", "wrist_2", "2*pi"),
        ("wrist_3_joint", "wrist_2_link", "wrist_3_link", "wrist_3", "2*pi"),
    ]
    lines = [
        '<?xml version="1.0"?>',
        f'<robot xmlns:xacro="{XACRO_NS}" name="ur5">',
        '  <xacro:arg name="kinematics_params" default=""/>',
        '  <xacro:property name="sec_kinematics" '
        "value=\"${xacro.load_yaml('$(arg kinematics_params)')['kinematics']}\"/>",
    ]
    for entry, _ in UR_ENTRIES:
        value = "${{sec_kinematics['{}']['{}']}}"
        lines += [
            f'  <xacro:property name="{entry}_{k}" value="{value.format(entry, k)}"/>' for k in KEYS
        ]
    links = ["base_link", "base_link_inertia"] + [j[2] for j in joints] + ["flange", "tool0"]
    lines += [f'  <link name="{link}"/>' for link in links]
    lines += [
        '  <joint name="base_link-base_link_inertia" type="fixed">',
        '    <parent link="base_link"/><child link="base_link_inertia"/>',
        '    <origin xyz="0 0 0" rpy="0 0 ${pi}"/>',
        "  </joint>",
    ]
    for name, parent, child, e, limit in joints:
        lines += [
            f'  <joint name="{name}" type="revolute">',
            f'    <parent link="{parent}"/><child link="{child}"/>',
            f'    <origin xyz="${{{e}_x}} ${{{e}_y}} ${{{e}_z}}" '
            f'rpy="${{{e}_roll}} ${{{e}_pitch}} ${{{e}_yaw}}"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="${{-{limit}}}" upper="${{{limit}}}" effort="150" velocity="3.14"/>',
            "  </joint>",
        ]
    lines += [
        '  <joint name="wrist_3-flange" type="fixed">',
        '    <parent link="wrist_3_link"/><child link="flange"/>',
        '    <origin xyz="0 0 0" rpy="0 ${-pi/2.0} ${-pi/2.0}"/>',
        "  </joint>",
        '  <joint name="flange-tool0" type="fixed">',
        '    <parent link="flange"/><child link="tool0"/>',
        '    <origin xyz="0 0 0" rpy="${pi/2.0} 0 ${pi/2.0}"/>',
        "  </joint>",
        "</robot>",
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def _ur_nominal(tmp: Path, kinematics: dict | None = None) -> tuple[Path, Path]:
    """(the UR-like xacro, its expansion with ``kinematics`` (default: UR5_DEFAULT) written
    as a UR kinematics file), in folder ``tmp``."""
    tmp.mkdir(exist_ok=True)
    if kinematics is None:
        kinematics = {e: dict(zip(KEYS, map(float, v))) for e, v in UR5_DEFAULT.items()}
    default = tmp / "kinematics.yaml"
    default.write_text(yaml.safe_dump({"kinematics": {**kinematics, "hash": "calib_0"}}))
    source = _ur_xacro(tmp / "ur5.urdf.xacro")
    return source, _expand(source, kinematics_params=str(default.resolve()))


def _deployed(source: Path, overlay: Path) -> Path:
    """ur_description's way to deploy: the same xacro with ``kinematics_params:=`` the
    overlay (an absolute path)."""
    deployed = source.with_name("deployed.urdf.xacro")
    deployed.write_text(source.read_text())
    return _expand(deployed, kinematics_params=str(overlay.resolve()))


def _pose_gap(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(largest position gap m, largest turn rad) between poses a, b (N, 4, 4)."""
    turn = np.linalg.norm(
        rotvecs_from_rotations(np.swapaxes(a[:, :3, :3], 1, 2) @ b[:, :3, :3]), axis=1
    )
    return float(np.max(np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1))), float(turn.max())


def test_ur_overlay_loads_into_ur_descriptions_xacro_as_the_calibrated_arm(tmp_path):
    # simulate's truth also moves flange-tool0 off wrist_3's axis: the layout cannot hold
    # that, and the warning says by how much ur_description misplaces tool0
    source, nominal = _ur_nominal(tmp_path)
    overlay, report = tmp_path / "cal.yaml", tmp_path / "report.json"
    started = utc_second()
    status, out = _simulate_and_fit(
        tmp_path,
        nominal,
        "tool0",
        "--overlay",
        str(overlay),
        "--overlay-format",
        "ur",
        "--report",
        str(report),
    )
    assert status == 0
    (warning,) = [
        w
        for w in json.loads(report.read_text())["data"]["warnings"]
        if "UR calibration layout" in w
    ]
    found = re.search(r"'flange-tool0', which the fit changed by (\S+) mm / (\S+) deg", warning)
    assert found and "--fix wrist_3_joint.rot_x wrist_3_joint.rot_y wrist_3_joint.x" in warning
    head = ur_header(overlay.read_text(), started)
    assert (head["urdf"], head["data"]) == (str(nominal), str(tmp_path / "data.csv"))
    cal = yaml.safe_load(overlay.read_text())
    assert list(cal) == ["kinematics"]
    assert list(cal["kinematics"]) == [e for e, _ in UR_ENTRIES] + ["hash"]
    assert all(list(cal["kinematics"][e]) == list(KEYS) for e, _ in UR_ENTRIES)
    assert cal["kinematics"]["hash"].startswith("calib_")
    expanded = _deployed(source, overlay)
    q = random_configs(load_chain(nominal, tip="tool0"), 200, np.random.default_rng(0))
    calibrated = _fk(out, "wrist_3_link", q)  # up to wrist_3, the layout holds the fit
    assert np.abs(_fk(expanded, "wrist_3_link", q) - calibrated).max() < 1e-12
    assert np.abs(_fk(nominal, "wrist_3_link", q) - calibrated).max() > 1e-3
    shift, turn = _pose_gap(_fk(expanded, "tool0", q), _fk(out, "tool0", q))
    assert shift * 1000 == pytest.approx(float(found[1]), rel=1e-2)  # the stated gap
    assert np.degrees(turn) == pytest.approx(float(found[2]), rel=1e-2)


def _perturbed_ur(rng: np.random.Generator) -> dict:
    """UR5_DEFAULT with every entry moved by up to 2 mm and 0.5 deg: a true UR arm whose
    tool sits on wrist_3 as nominal (what UR's kinematics file describes)."""
    return {
        e: {
            k: float(v)
            + rng.uniform(-2e-3, 2e-3) * (k in "xyz")
            + rng.uniform(-0.01, 0.01) * (k not in "xyz")
            for k, v in zip(KEYS, values)
        }
        for e, values in UR5_DEFAULT.items()
    }


@pytest.mark.parametrize(("kind", "noise"), [("pose", False), ("pose", True), ("position", False)])
def test_ur_overlay_alone_deploys_the_fit_at_tool0(tmp_path, kind, noise):
    """--overlay-format ur spends wrist_3's zero and slide (position data: the slide) on the
    tool: ur_description with the YAML is the calibrated URDF at tool0 (1e-9) when the
    truth's tool is UR's (noise free), or with --fix of the tool's place off the axis on
    noisy data."""
    source, nominal = _ur_nominal(tmp_path / "nominal")
    _, truth = _ur_nominal(tmp_path / "truth", _perturbed_ur(np.random.default_rng(1)))
    data, out = tmp_path / "data.csv", tmp_path / "cal.urdf"
    overlay, report = tmp_path / "cal.yaml", tmp_path / "report.json"
    noise_flags = ["--noise-mm", "0.02", "--noise-deg", "0.01"] if noise else []
    truth_flags = ["--offset-mm", "0", "--tilt-deg", "0", *noise_flags]  # the truth as given
    if kind == "position":
        truth_flags.append("--position-only")
    assert main(["simulate", str(truth), "-o", str(data), "--tip", "tool0", *truth_flags]) == 0
    args = ["--overlay", str(overlay), "--overlay-format", "ur", "--report", str(report)]
    if noise:
        args += ["--fix", *(f"wrist_3_joint.{d}" for d in ("rot_x", "rot_y", "x", "y"))]
    if kind == "position":  # tool0 on wrist_3's axis: its turn is not seen
        args.append("--allow-unidentifiable")
    status = main(
        ["fit", str(nominal), str(data), "-o", str(out), "--tip", "tool0", "--quiet", *args]
    )
    assert status == 0
    assert not [w for w in json.loads(report.read_text())["data"]["warnings"] if "UR calib" in w]
    tools = ["wrist_3-flange", "flange-tool0"]
    assert joint_attributes(out.read_bytes(), tools) == joint_attributes(
        nominal.read_bytes(), tools
    )
    q = random_configs(load_chain(nominal, tip="tool0"), 200, np.random.default_rng(0))
    calibrated = _fk(out, "tool0", q)
    assert max(_pose_gap(_fk(_deployed(source, overlay), "tool0", q), calibrated)) < 1e-9
    assert _pose_gap(_fk(nominal, "tool0", q), calibrated)[0] > 1e-3  # the calibration matters


def test_the_default_gauge_moves_the_tool_joint_the_ur_layout_lacks(tmp_path):
    """Without the UR gauge (the default layout), the same noise-free fit spreads wrist_3's
    zero into flange-tool0: the reason --overlay-format ur chooses its own gauge."""
    _, nominal = _ur_nominal(tmp_path / "nominal")
    _, truth = _ur_nominal(tmp_path / "truth", _perturbed_ur(np.random.default_rng(1)))
    data, out = tmp_path / "data.csv", tmp_path / "cal.urdf"
    flags = ["--offset-mm", "0", "--tilt-deg", "0"]
    assert main(["simulate", str(truth), "-o", str(data), "--tip", "tool0", *flags]) == 0
    assert main(["fit", str(nominal), str(data), "-o", str(out), "--tip", "tool0", "--quiet"]) == 0
    changed = changed_joints(
        nominal.read_bytes(), out.read_bytes(), load_chain(nominal, tip="tool0")
    )
    assert "flange-tool0" in changed


@pytest.mark.parametrize(
    "urdf, message",
    [
        (SAMPLES / "puma560.urdf", "needs the six UR joints"),
        (FIXTURES / "ur5_robot.urdf", "turns about 0 1 0, but ur_description"),
    ],
)
def test_ur_format_of_another_chain_is_an_error_and_writes_nothing(tmp_path, capsys, urdf, message):
    overlay = tmp_path / "cal.yaml"
    status, out = _simulate_and_fit(
        tmp_path, urdf, "tool0", "--overlay", str(overlay), "--overlay-format", "ur"
    )
    err = capsys.readouterr().err
    assert status == 2 and message in err and err.count("\n") == 1, err
    assert not out.exists() and not overlay.exists()


def test_a_changed_axis_is_in_the_overlay_and_refused_by_the_ur_layout(tmp_path):
    default = tmp_path / "k.yaml"
    kinematics = {e: dict(zip(KEYS, map(float, v))) for e, v in UR5_DEFAULT.items()}
    default.write_text(yaml.safe_dump({"kinematics": {**kinematics, "hash": "calib_0"}}))
    nominal = _expand(_ur_xacro(tmp_path / "ur5.urdf.xacro"), kinematics_params=str(default))
    chain = load_chain(nominal, tip="wrist_3_link")
    tilted = np.array([0.0, np.sin(1e-3), np.cos(1e-3)])
    source = nominal.read_bytes()
    edited = edit_urdf(source, origins={}, axes={"wrist_3_joint": tilted})
    changed = changed_joints(source, edited, chain)
    assert list(changed) == ["wrist_3_joint"]
    assert changed["wrist_3_joint"]["axis"] == format_vector(tilted)
    assert (
        changed["wrist_3_joint"]["xyz"]
        == joint_attributes(source, ["wrist_3_joint"])["wrist_3_joint"]["xyz"]
    )
    with pytest.raises(OverlayError, match="cannot hold a changed joint axis"):
        ur_overlay(source, edited, chain)
    overlay, warnings = ur_overlay(source, source, chain)  # unchanged: the defaults back
    assert warnings == []
    for entry, values in UR5_DEFAULT.items():
        assert [overlay["kinematics"][entry][k] for k in KEYS] == list(map(float, values))
