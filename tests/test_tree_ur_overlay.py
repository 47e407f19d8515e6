"""``fit --tip A --tip B --overlay cell.yaml --overlay-format ur``: one Universal Robots
calibration file per arm of a two-UR cell, checked by deploying both into a xacro cell.

The cell is generated here: two copies (``left_``, ``right_``) of ur_description's
kinematic chain as tests/test_overlay.py writes it (the joints, frames and property names
of ur_description 2.4.5's ur_macro.xacro, BSD-3-Clause, Universal Robots; the UR5 default
kinematics of its config/ur5/default_kinematics.yaml), each loading its own kinematics
file, on fixed mounts below a ``world`` link.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.conftest import FIXTURES
from tests.test_overlay import (
    KEYS,
    UR5_DEFAULT,
    XACRO_NS,
    _expand,
    _perturbed_ur,
    ur_header,
    utc_second,
)
from urdfcal import FitOptions, load_tree_robot, read_tree_measurements
from urdfcal.cli import main
from urdfcal.fitting import fit_tree_options
from urdfcal.robot.chain import load_chain
from urdfcal.robot.overlay import UR_ENTRIES, joint_attributes
from urdfcal.simulate.truth import random_configs

PREFIXES = ("left_", "right_")
TIPS = [f"{p}tool0" for p in PREFIXES]
MOUNTS = {"left_": ("0 0.5 0", "0 0 0"), "right_": ("0.1 -0.5 0.02", "0 0 1.5707963")}


def _arm(prefix: str) -> list[str]:
    """One arm's links and joints, its origins from the kinematics file ``{prefix}kin``."""
    lines = [
        f'  <xacro:property name="{prefix}k" '
        f"value=\"${{xacro.load_yaml('$(arg {prefix}kin)')['kinematics']}}\"/>",
        f'  <joint name="{prefix}mount" type="fixed"><parent link="world"/>'
        f'<child link="{prefix}base_link"/><origin xyz="{MOUNTS[prefix][0]}" '
        f'rpy="{MOUNTS[prefix][1]}"/></joint>',
        f'  <joint name="{prefix}base_link-base_link_inertia" type="fixed">'
        f'<parent link="{prefix}base_link"/><child link="{prefix}base_link_inertia"/>'
        '<origin xyz="0 0 0" rpy="0 0 ${pi}"/></joint>',
    ]
    parent = "base_link_inertia"
    links = ["base_link", "base_link_inertia", "flange", "tool0"]
    for entry, joint in UR_ENTRIES:
        child = f"{entry}_link" if entry != "upper_arm" else "upper_arm_link"
        value = [f"${{{prefix}k['{entry}']['{k}']}}" for k in KEYS]
        lines.append(
            f'  <joint name="{prefix}{joint}" type="revolute"><parent link="{prefix}{parent}"/>'
            f'<child link="{prefix}{child}"/><origin xyz="{" ".join(value[:3])}" '
            f'rpy="{" ".join(value[3:])}"/><axis xyz="0 0 1"/>'
            '<limit lower="-3.14" upper="3.14" effort="150" velocity="3.14"/></joint>'
        )
        links.append(child)
        parent = child
    lines += [
        f'  <joint name="{prefix}wrist_3-flange" type="fixed"><parent link="{prefix}{parent}"/>'
        f'<child link="{prefix}flange"/><origin xyz="0 0 0" rpy="0 ${{-pi/2.0}} ${{-pi/2.0}}"/>'
        "</joint>",
        f'  <joint name="{prefix}flange-tool0" type="fixed"><parent link="{prefix}flange"/>'
        f'<child link="{prefix}tool0"/><origin xyz="0 0 0" rpy="${{pi/2.0}} 0 ${{pi/2.0}}"/>'
        "</joint>",
    ]
    return [f'  <link name="{prefix}{link}"/>' for link in links] + lines


def _cell(folder: Path, kinematics: dict[str, dict] | None = None) -> tuple[Path, Path]:
    """(the cell xacro, its expansion with each arm's ``kinematics``, default UR5's)."""
    folder.mkdir(exist_ok=True)
    lines = ['<?xml version="1.0"?>', f'<robot xmlns:xacro="{XACRO_NS}" name="cell">']
    lines += [f'  <xacro:arg name="{p}kin" default=""/>' for p in PREFIXES]
    lines.append('  <link name="world"/>')
    for prefix in PREFIXES:
        lines += _arm(prefix)
    source = folder / "cell.urdf.xacro"
    source.write_text("\n".join([*lines, "</robot>"]) + "\n")
    files = {}
    for prefix in PREFIXES:
        values = (kinematics or {}).get(prefix)
        if values is None:
            values = {e: dict(zip(KEYS, map(float, v))) for e, v in UR5_DEFAULT.items()}
        path = folder / f"{prefix}kinematics.yaml"
        path.write_text(yaml.safe_dump({"kinematics": {**values, "hash": "calib_0"}}))
        files[f"{prefix}kin"] = str(path.resolve())
    return source, _expand(source, **files)


def _fk(urdf: Path, tip: str, q: np.ndarray) -> np.ndarray:
    return load_chain(urdf, tip=tip).fk(q)


@pytest.fixture(scope="module")
def cell(tmp_path_factory) -> dict[str, Path]:
    """The nominal cell, noise-free rows of a truth whose arms are both off UR5's default
    (tools as nominal), and the UR fit's outputs."""
    tmp = tmp_path_factory.mktemp("cell")
    source, nominal = _cell(tmp / "nominal")
    rng = np.random.default_rng(3)
    _, truth = _cell(tmp / "truth", {p: _perturbed_ur(rng) for p in PREFIXES})
    data = tmp / "data.csv"
    tips = [a for tip in TIPS for a in ("--tip", tip)]
    flags = ["--noise-mm", "0", "--noise-deg", "0", "--offset-mm", "0", "--tilt-deg", "0"]
    assert main(["simulate", str(truth), "-o", str(data), *tips, *flags, "--random", "40"]) == 0
    out, report = tmp / "cal.urdf", tmp / "report.json"
    args = ["-o", str(out), "--report", str(report), "--overlay", str(tmp / "cell.yaml")]
    args += ["--overlay-format", "ur", "--quiet"]
    started = utc_second()
    assert main(["fit", str(nominal), str(data), *tips, *args]) == 0
    return {
        "tmp": tmp,
        "source": source,
        "nominal": nominal,
        "data": data,
        "out": out,
        "started": started,
    }


def test_each_arm_gets_its_own_ur_file_of_the_written_origins(cell):
    tmp, out, nominal = cell["tmp"], cell["out"], cell["nominal"]
    assert not (tmp / "cell.yaml").exists()
    written = {p: yaml.safe_load((tmp / f"cell.{p}tool0.yaml").read_text()) for p in PREFIXES}
    for prefix, cal in written.items():
        assert list(cal["kinematics"]) == [e for e, _ in UR_ENTRIES] + ["hash"]
        names = [prefix + joint for _, joint in UR_ENTRIES]
        origins = joint_attributes(out.read_bytes(), names)
        for (entry, _), name in zip(UR_ENTRIES, names, strict=True):
            text = f"{origins[name]['xyz']} {origins[name]['rpy']}".split()
            assert [cal["kinematics"][entry][k] for k in KEYS] == [float(v) for v in text]
        kept = [f"{prefix}mount", f"{prefix}wrist_3-flange", f"{prefix}flange-tool0"]
        assert joint_attributes(out.read_bytes(), kept) == joint_attributes(
            nominal.read_bytes(), kept
        )
    # the measurement frame took the first arm's place: its shoulder stays nominal
    left, right = (
        joint_attributes(f.read_bytes(), ["left_shoulder_pan_joint"]) for f in (out, nominal)
    )
    assert left == right
    # ur_description's way: the cell with each arm's file is the calibrated cell
    files = {f"{p}kin": str((tmp / f"cell.{p}tool0.yaml").resolve()) for p in PREFIXES}
    deployed_source = tmp / "deployed" / "cell.urdf.xacro"
    deployed_source.parent.mkdir()
    deployed_source.write_text(cell["source"].read_text())
    deployed = _expand(deployed_source, **files)
    for tip in TIPS:
        q = random_configs(load_chain(nominal, tip=tip), 100, np.random.default_rng(0))
        calibrated = _fk(out, tip, q)
        assert np.abs(_fk(deployed, tip, q) - calibrated).max() < 1e-9
        assert np.abs(_fk(nominal, tip, q) - calibrated).max() > 1e-3


def test_each_file_is_headed_as_one_chains_ur_file(cell):
    """The provenance lines of one chain's UR file (tests/test_overlay.py), then the tip's."""
    created = set()
    for tip in TIPS:
        text = (cell["tmp"] / f"cell.{tip}.yaml").read_text()
        head = ur_header(text, cell["started"])
        assert (head["urdf"], head["data"]) == (str(cell["nominal"]), str(cell["data"]))
        third = text.splitlines()[2]
        prefix = tip.removesuffix("tool0")
        arm = f"{prefix}shoulder_pan_joint ... {prefix}wrist_3_joint"
        assert third == f"# the arm of tip {tip} (joints {arm})"
        created.add(head["created"])
    assert len(created) == 1  # both arms' files come from one fit


def test_the_library_returns_the_same_files(cell):
    tree = load_tree_robot(cell["nominal"], None, TIPS)
    rows = read_tree_measurements(str(cell["data"]), tree)
    started = utc_second()
    cal = fit_tree_options(tree, rows, FitOptions(overlay_format="ur"), source=str(cell["nominal"]))
    texts = cal.ur_overlays()
    assert list(texts) == TIPS
    for tip, text in texts.items():
        written = (cell["tmp"] / f"cell.{tip}.yaml").read_text()
        mine, theirs = (ur_header(t, cell["started"])["created"] for t in (text, written))
        assert ur_header(text, started)  # made by this fit, not read from the CLI's files
        assert text == written.replace(f"({theirs})", f"({mine})", 1)  # but for the time
    assert not [w for w in cal.warnings if "UR calibration layout" in w]


def test_existing_files_are_kept_without_force(cell, capsys):
    tmp = cell["tmp"] / "again"
    tmp.mkdir()
    taken = tmp / "cell.right_tool0.yaml"
    taken.write_text("mine\n")
    out = tmp / "cal.urdf"
    args = ["fit", str(cell["nominal"]), str(cell["data"]), "-o", str(out), "--quiet"]
    args += [a for tip in TIPS for a in ("--tip", tip)]
    args += ["--overlay", str(tmp / "cell.yaml"), "--overlay-format", "ur"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "cell.right_tool0.yaml exists" in err and err.count("\n") == 1, err
    assert taken.read_text() == "mine\n"
    assert sorted(p.name for p in tmp.iterdir()) == ["cell.right_tool0.yaml"]
    assert main([*args, "--force"]) == 0
    assert "kinematics:" in taken.read_text() and (tmp / "cell.left_tool0.yaml").exists()


@pytest.mark.parametrize(
    ("urdf", "tips", "message"),
    [
        (
            FIXTURES / "dual_arm.urdf",
            ["left_tool", "right_tool"],
            "hangs below the moving joint(s) torso_lift, torso_yaw",
        ),
        (None, ["left_tool0", "right_wrist_2_link"], "tip 'right_wrist_2_link': --overlay-format"),
        (
            FIXTURES / "dual_arm_head.urdf",
            ["left_target", "right_target"],
            "are seen from observer link 'head_camera_optical_frame'",
        ),
    ],
)
def test_a_tip_that_is_not_a_ur_arm_is_one_line_and_nothing_is_written(
    cell, tmp_path, capsys, urdf, tips, message
):
    urdf = urdf or cell["nominal"]
    data = tmp_path / "data.csv"
    flags = [a for tip in tips for a in ("--tip", tip)]
    if urdf.name == "dual_arm_head.urdf":
        flags += ["--observer", "head_camera_optical_frame"]
    assert main(["simulate", str(urdf), "-o", str(data), *flags, "--random", "20"]) == 0
    capsys.readouterr()
    out = tmp_path / "cal.urdf"
    args = ["-o", str(out), "--overlay", str(tmp_path / "cell.yaml"), "--overlay-format", "ur"]
    assert main(["fit", str(urdf), str(data), *flags, *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.csv"]


def test_a_tool_off_the_layout_is_a_warning_per_tip(cell, tmp_path, capsys):
    # simulate's own truth also moves each flange-tool0: the layout has no entry for it
    data, report = tmp_path / "data.csv", tmp_path / "report.json"
    tips = [a for tip in TIPS for a in ("--tip", tip)]
    nominal = str(cell["nominal"])
    flags = ["--noise-mm", "0", "--noise-deg", "0", "--random", "30"]
    assert main(["simulate", nominal, "-o", str(data), *tips, *flags]) == 0
    args = ["-o", str(tmp_path / "cal.urdf"), "--report", str(report), *tips]
    args += ["--overlay", str(tmp_path / "cell.yaml"), "--overlay-format", "ur"]
    assert main(["fit", nominal, str(data), *args]) == 0
    err = capsys.readouterr().err
    warnings = yaml.safe_load(report.read_text())["data"]["warnings"]
    for prefix in PREFIXES:
        (found,) = [w for w in warnings if "UR calibration layout" in w and prefix in w]
        assert found.startswith(f"tip '{prefix}tool0': ") and f"'{prefix}flange-tool0'" in found
        assert f"--fix {prefix}wrist_3_joint.rot_x" in found and found in err
