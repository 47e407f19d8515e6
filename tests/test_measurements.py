"""Tests for urdfcal.data.measurements: the CSV contract, round trips and every validation."""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from urdfcal.data.measurements import Measurements
from urdfcal.data.reader import read_measurements
from urdfcal.data.writer import write_measurements
from urdfcal.errors import MeasurementError, OutputError


@dataclass
class Joint:
    """A stand-in for the chain's joints (the JointSpec protocol)."""

    name: str
    type: str
    lower: float | None
    upper: float | None


JOINTS = [
    Joint("j1", "revolute", -3.0, 3.0),
    Joint("j2", "prismatic", 0.0, 0.5),
    Joint("j3", "revolute", None, None),
]
NAMES = ("j1", "j2", "j3")
ROWS = "0.1,0.2,0.3,1,2,3\n0.4,0.3,0.6,4,5,6\n"  # j1, j2, j3, x, y, z


def write(tmp_path: Path, text: str | bytes, name: str = "data.csv") -> Path:
    path = tmp_path / name
    if isinstance(text, str):
        path.write_text(text, encoding="utf-8", newline="")
    else:
        path.write_bytes(text)
    return path


def read(tmp_path: Path, text: str | bytes, joints=JOINTS, **units) -> tuple[Measurements, list]:
    return read_measurements(write(tmp_path, text), joints, **units)


def random_q(rng: np.random.Generator, n_rows: int) -> np.ndarray:
    return np.column_stack(
        [rng.uniform(-3, 3, n_rows), rng.uniform(0, 0.5, n_rows), rng.uniform(-9, 9, n_rows)]
    )


def make(rng: np.random.Generator, kind: str, n_rows: int = 20) -> Measurements:
    """Random measurements of ``kind`` ("pose", "position" or "targets") with both splits."""
    q = random_q(rng, n_rows)
    poses = points = None
    target_ids: tuple[str, ...] = ("tip",)
    if kind == "pose":
        poses = np.tile(np.eye(4), (n_rows, 1, 1))
        poses[:, :3, :3] = Rotation.random(n_rows, rng=rng).as_matrix()
        poses[:, :3, 3] = rng.uniform(-1, 1, (n_rows, 3))
    elif kind == "position":
        points = rng.uniform(-1, 1, (n_rows, 1, 3))
    else:
        target_ids = ("1", "b", "tip")
        points = rng.uniform(-1, 1, (n_rows, 3, 3))
        unseen = rng.random((n_rows, 3)) < 0.3
        unseen[:, 0] &= ~unseen[:, 1:].all(axis=1)  # every row sees a target
        points[unseen] = np.nan
    return Measurements(
        joint_names=NAMES,
        q=q,
        poses=poses,
        points=points,
        target_ids=target_ids,
        tip_point=kind != "targets",
        split=rng.choice(["train", "test"], n_rows),
        lines=np.arange(n_rows) + 2,
        ignored_columns=(),
        path="memory",
        joint_types=("revolute", "prismatic", "revolute"),
    )


# --- round trips ------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["pose", "position", "targets"])
def test_round_trip_is_exact(tmp_path: Path, kind: str) -> None:
    m = make(np.random.default_rng(0), kind)
    back, warnings = read(tmp_path, write_measurements("out.csv", m))
    assert warnings == []
    assert back.kind == kind
    assert back.joint_names == NAMES
    assert back.target_ids == m.target_ids
    assert back.tip_point == m.tip_point
    np.testing.assert_array_equal(back.q, m.q)
    np.testing.assert_array_equal(back.split, m.split)
    np.testing.assert_array_equal(back.lines, np.arange(len(m.q)) + 2)
    if kind == "pose":
        assert back.points is None
        np.testing.assert_array_equal(back.poses[:, :3, 3], m.poses[:, :3, 3])
        np.testing.assert_allclose(back.poses, m.poses, rtol=0, atol=1e-15)
    else:
        assert back.poses is None
        np.testing.assert_array_equal(back.points, m.points)  # NaN where not seen


def test_round_trip_in_degrees_and_millimetres_is_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    q_file = random_q(rng, 50) * [180 / np.pi, 1000, 180 / np.pi]
    p_file = rng.uniform(-1000, 1000, (50, 3))
    text = "j1,j2,j3,x,y,z\n" + "".join(
        ",".join(repr(v) for v in row.tolist()) + "\n" for row in np.hstack([q_file, p_file])
    )
    m, _ = read(tmp_path, text, angle_unit="deg", length_unit="mm")
    np.testing.assert_array_equal(m.q, q_file * [np.pi / 180, 1, np.pi / 180] / [1, 1000, 1])
    np.testing.assert_array_equal(m.points[:, 0], p_file / 1000)
    out = write_measurements("out.csv", m, angle_unit="deg", length_unit="mm")
    back, _ = read(tmp_path, out, angle_unit="deg", length_unit="mm")
    np.testing.assert_array_equal(back.q, m.q)
    np.testing.assert_array_equal(back.points, m.points)
    written = np.loadtxt(io.StringIO(out), delimiter=",", skiprows=1, usecols=range(6))
    np.testing.assert_allclose(written, np.hstack([q_file, p_file]), rtol=1e-15)


def test_write_comments_split_and_extra_columns(tmp_path: Path) -> None:
    m = make(np.random.default_rng(2), "position", 3)
    text = write_measurements(
        "out.csv", m, comments=["made by a test", "two\nlines"], extra_columns={"err": np.ones(3)}
    )
    assert text.splitlines()[:4] == [
        "# made by a test",
        "# two",
        "# lines",
        "j1,j2,j3,x,y,z,split,err",
    ]
    assert text.splitlines()[4].endswith(f",{m.split[0]},1.0")
    back, warnings = read(tmp_path, text)
    assert back.ignored_columns == ("err",)
    assert warnings == [f"{tmp_path / 'data.csv'}: ignoring columns: err"]
    np.testing.assert_array_equal(back.lines, [5, 6, 7])
    with pytest.raises(OutputError, match="extra column 'x' clashes"):
        write_measurements("out.csv", m, extra_columns={"x": np.ones(3)})


def test_write_in_degrees_needs_joint_types() -> None:
    m = make(np.random.default_rng(3), "position", 3)
    untyped = replace(m, joint_types=())
    assert write_measurements("out.csv", untyped) == write_measurements("out.csv", m)
    with pytest.raises(ValueError, match="joint_types"):
        write_measurements("out.csv", untyped, angle_unit="deg")


def test_select_train_and_test(tmp_path: Path) -> None:
    text = "j1,j2,j3,x,y,z,split\n0.1,0,0,1,2,3,TEST\n0,0,0,1,1,1,train\n0,0,0,1,1,1,Train\n"
    m, _ = read(tmp_path, text)
    np.testing.assert_array_equal(m.split, ["test", "train", "train"])
    np.testing.assert_array_equal(m.train.lines, [3, 4])
    np.testing.assert_array_equal(m.test.points, [[[1.0, 2.0, 3.0]]])
    assert m.test.kind == "position"
    np.testing.assert_array_equal(m.select(np.array([2, 0])).lines, [4, 2])


def test_no_split_column_means_all_train(tmp_path: Path) -> None:
    m, _ = read(tmp_path, "j1,j2,j3,x,y,z\n" + ROWS)
    np.testing.assert_array_equal(m.split, ["train", "train"])
    assert len(m.test.q) == 0


@pytest.mark.parametrize("rows", [2_000, pytest.param(100_000, marks=pytest.mark.slow)])
def test_reading_many_rows(tmp_path: Path, rows: int) -> None:
    # speed is measured by scripts/bench.py, not here; 100 000 rows under -m slow
    row = "0.1,0.2,-0.3,0.5,-0.25,0.75,0.0,0.6,0.0,0.8,test\n"
    path = write(tmp_path, "j1,j2,j3,x,y,z,qx,qy,qz,qw,split\n" + row * rows)
    m, _ = read_measurements(path, JOINTS)
    assert m.poses.shape == (rows, 4, 4)
    np.testing.assert_array_equal(m.q[-1], [0.1, 0.2, -0.3])


# --- the file and its lines -------------------------------------------------------------


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="nope.csv: no such file"):
        read_measurements(tmp_path / "nope.csv", JOINTS)
    with pytest.raises(MeasurementError, match="is a directory, expected a CSV file"):
        read_measurements(tmp_path, JOINTS)


def test_unreadable_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write(tmp_path, "j1,j2,j3,x,y,z\n" + ROWS)

    def refuse(*args, **kwargs) -> int:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "open", refuse)  # how urdfcal.inputs opens every input
    with pytest.raises(MeasurementError, match=r"cannot read the file \(Permission denied\)"):
        read_measurements(path, JOINTS)


def test_not_utf8(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match=r"line 2: not UTF-8 text \(byte 0xe9\)"):
        read(tmp_path, b"j1,j2,j3,x,y,z\n# caf\xe9\n")
    with pytest.raises(MeasurementError, match="UTF-16 text; save it as UTF-8"):
        read(tmp_path, ("j1,j2,j3,x,y,z\n" + ROWS).encode("utf-16"))
    with pytest.raises(MeasurementError, match="line 1: NUL byte, this is not a text file"):
        read(tmp_path, b"\x00\x01\x02")


@pytest.mark.parametrize("text", ["", "\n  \n", "# only a comment\n"])
def test_empty_file(tmp_path: Path, text: str) -> None:
    with pytest.raises(MeasurementError, match="the file is empty; expected a header row"):
        read(tmp_path, text)


def test_header_only_and_single_row(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="no data rows after the header"):
        read(tmp_path, "j1,j2,j3,x,y,z\n,,,,,\n")
    with pytest.raises(MeasurementError, match="only 1 data row after the header; at least 2"):
        read(tmp_path, "j1,j2,j3,x,y,z\n0,0,0,1,1,1\n")


def test_bom_crlf_comments_and_blank_lines(tmp_path: Path) -> None:
    text = (
        "\ufeff# c\r\nj1,j2,j3,x,y,z\r\n\r\n# note\r\n0.1,0.2,0.3,1,2,3\r\n"
        "  # indented\r\n2,0,0,1,1,1"
    )
    m, warnings = read(tmp_path, text)
    assert warnings == []
    assert m.joint_names == NAMES
    np.testing.assert_array_equal(m.lines, [5, 7])
    np.testing.assert_array_equal(m.q[:, 0], [0.1, 2.0])


@pytest.mark.parametrize("delimiter", [";", "\t"])
def test_semicolon_and_tab_delimiters(tmp_path: Path, delimiter: str) -> None:
    m, warnings = read(tmp_path, ("j1,j2,j3,x,y,z\n" + ROWS).replace(",", delimiter))
    assert warnings == [f"{tmp_path / 'data.csv'}: delimiter {delimiter!r} detected"]
    np.testing.assert_array_equal(m.points[:, 0], [[1, 2, 3], [4, 5, 6]])


def test_mixed_delimiters(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="line 1: the header mixes ',' and ';' delimiters"):
        read(tmp_path, "j1,j2;j3,x,y,z\n" + ROWS)
    with pytest.raises(MeasurementError, match="line 3: mixed delimiters: this line uses ';'"):
        read(tmp_path, "j1,j2,j3,x,y,z\n0,0,0,1,1,1\n0;0;0;1;1;1\n")


def test_wrong_cell_count_and_unclosed_quote(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="line 3 has 5 cells but the header has 6 columns"):
        read(tmp_path, "j1,j2,j3,x,y,z\n0,0,0,1,1,1\n0,0,0,1,1\n")
    with pytest.raises(MeasurementError, match="line 2: unclosed quote"):
        read(tmp_path, 'j1,j2,j3,x,y,z\n"0,0,0,1,1,1\n0,0,0,1,1,1\n0,0,0,1,1,1\n')


def test_header_with_one_column_or_an_empty_name(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="single column 'j1 j2 j3 x y z'; separate"):
        read(tmp_path, "j1 j2 j3 x y z\n0 0 0 1 1 1\n0 0 0 1 1 1\n")
    with pytest.raises(MeasurementError, match="line 1: header column 7 has no name"):
        read(tmp_path, "j1,j2,j3,x,y,z,\n0,0,0,1,1,1,\n0,0,0,1,1,1,\n")


def test_duplicate_columns(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match=r"duplicate column\(s\) 'j1', 'x' in the header"):
        read(tmp_path, "j1,x,j2,j3,x,y,z,j1\n" + "0,0,0,0,0,0,0,0\n" * 2)


def test_whitespace_is_stripped(tmp_path: Path) -> None:
    m, _ = read(
        tmp_path, " j1 , j2,j3 ,x, y ,z , split\n 0.1 ,0.2,0.3, 1 ,2,3, test \n0,0,0,1,1,1,train\n"
    )
    np.testing.assert_array_equal(m.q[0], [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(m.split, ["test", "train"])


# --- columns ----------------------------------------------------------------------------


def test_missing_joint_columns_suggest_close_names(tmp_path: Path) -> None:
    joints = [
        Joint("shoulder_pan_joint", "revolute", -3, 3),
        Joint("elbow_joint", "revolute", -3, 3),
    ]
    with pytest.raises(
        MeasurementError,
        match=r"missing joint column\(s\) shoulder_pan_joint \(did you mean 'shoulder_pan'\?\), "
        r"elbow_joint; name one column",
    ):
        read(tmp_path, "shoulder_pan,ELBOW,x,y,z\n0,0,1,1,1\n0,0,1,1,1\n", joints)


def test_commented_out_header(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="line 2: the header row is commented out"):
        read(tmp_path, "# data\n# j1,j2,j3,x,y,z\n0,0,0,1,1,1\n0,0,0,1,1,1\n0,0,0,1,1,1\n")


def test_no_measurement_columns(tmp_path: Path) -> None:
    with pytest.raises(
        MeasurementError, match=r"no measurement columns; expected x, y, z \(position\)"
    ):
        read(tmp_path, "j1,j2,j3,px,py,pz\n" + ROWS)


def test_partial_quaternion_and_position(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match=r"partial quaternion: no column\(s\) qz, qw"):
        read(tmp_path, "j1,j2,j3,x,y,z,qx,qy\n" + "0,0,0,1,1,1,0,0\n" * 2)
    with pytest.raises(MeasurementError, match="quaternion columns need the position columns"):
        read(tmp_path, "j1,j2,j3,qx,qy,qz,qw\n" + "0,0,0,0,0,0,1\n" * 2)
    with pytest.raises(MeasurementError, match=r"partial position: no column\(s\) z"):
        read(tmp_path, "j1,j2,j3,x,y\n" + "0,0,0,1,1\n" * 2)


def test_targets_need_three_columns_and_do_not_mix_with_plain(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match=r"target '2' has no column\(s\) z_2"):
        read(tmp_path, "j1,j2,j3,x_1,y_1,z_1,x_2,y_2\n" + "0,0,0,1,1,1,1,1\n" * 2)
    with pytest.raises(MeasurementError, match="mixes x, y, z with target columns"):
        read(tmp_path, "j1,j2,j3,x,y,z,x_1,y_1,z_1\n" + "0,0,0,1,1,1,1,1,1\n" * 2)


def test_ignored_columns_are_listed(tmp_path: Path) -> None:
    m, warnings = read(tmp_path, "session,j1,j2,j3,x,y,z,x_\n" + "a,0,0,0,1,1,1,q\n" * 2)
    assert m.ignored_columns == ("session", "x_")
    assert warnings == [f"{tmp_path / 'data.csv'}: ignoring columns: session, x_"]


# --- cells ------------------------------------------------------------------------------


def test_non_numeric_cell_names_line_and_column(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="line 3, column 'j3': 'abc' is not a number$"):
        read(tmp_path, "j1,j2,j3,x,y,z\n0,0,0,1,1,1\n0,0,abc,1,1,1\n")
    with pytest.raises(MeasurementError, match="'0,5' is not a number \\(use '.' as the decimal"):
        read(tmp_path, "j1;j2;j3;x;y;z\n0;0;0;1;1;1\n0;0;0,5;1;1;1\n")


@pytest.mark.parametrize("cell", ["nan", "inf", "-Infinity"])
def test_non_finite_joint_cell(tmp_path: Path, cell: str) -> None:
    with pytest.raises(MeasurementError, match=f"line 2, column 'j1': '{cell}' is not a finite"):
        read(tmp_path, f"j1,j2,j3,x,y,z\n{cell},0,0,1,1,1\n0,0,0,1,1,1\n")


def test_empty_joint_or_position_cell(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="line 3, column 'j2' is empty"):
        read(tmp_path, "j1,j2,j3,x,y,z\n0,0,0,1,1,1\n0,,0,1,1,1\n")
    with pytest.raises(MeasurementError, match="line 2, column 'y' is empty"):
        read(tmp_path, "j1,j2,j3,x,y,z\n0,0,0,1,,1\n0,0,0,1,1,1\n")


def test_bad_split_value(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="line 3, column 'split': 'val' is not 'train' or"):
        read(tmp_path, "j1,j2,j3,x,y,z,split\n0,0,0,1,1,1,train\n0,0,0,1,1,1,val\n")


def test_targets_with_unseen_cells(tmp_path: Path) -> None:
    text = "j1,j2,j3,x_a,y_a,z_a,x_b,y_b,z_b\n0,0,0,1,2,3,,,\n0,0,0,,,,4,5,6\n"
    m, warnings = read(tmp_path, text)
    assert (m.kind, m.target_ids, m.tip_point, warnings) == ("targets", ("a", "b"), False, [])
    np.testing.assert_array_equal(m.points, [[[1, 2, 3], [np.nan] * 3], [[np.nan] * 3, [4, 5, 6]]])


def test_targets_partly_empty_or_none_seen(tmp_path: Path) -> None:
    header = "j1,j2,j3,x_a,y_a,z_a,x_b,y_b,z_b\n0,0,0,1,2,3,,,\n"
    with pytest.raises(
        MeasurementError,
        match="line 3: target 'b' has z_b empty but x_b, y_b set; leave all three empty",
    ):
        read(tmp_path, header + "0,0,0,1,2,3,4,5,\n")
    with pytest.raises(MeasurementError, match="line 3: no target seen"):
        read(tmp_path, header + "0,0,0,,,,,,\n")
    with pytest.raises(MeasurementError, match="line 3, column 'x_b': 'nan' is not a finite"):
        read(tmp_path, header + "0,0,0,1,2,3,nan,5,6\n")
    _, warnings = read(tmp_path, header + "0,0,0,1,2,3,,,\n")
    assert warnings == [f"{tmp_path / 'data.csv'}: target(s) b never seen"]


# --- units and limits -------------------------------------------------------------------


def test_units_convert_revolute_prismatic_and_positions(tmp_path: Path) -> None:
    m, _ = read(
        tmp_path,
        "j1,j2,j3,x,y,z\n90,100,-180,1000,0,0\n0,0,0,0,2000,0\n",
        angle_unit="deg",
        length_unit="mm",
    )
    np.testing.assert_allclose(m.q[0], [np.pi / 2, 0.1, -np.pi], rtol=1e-15)
    np.testing.assert_array_equal(m.points[:, 0], [[1, 0, 0], [0, 2, 0]])


def test_unknown_unit(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="angle unit 'grad' is not one of: rad, deg"):
        read(tmp_path, "j1,j2,j3,x,y,z\n" + ROWS, angle_unit="grad")


def test_joint_far_outside_limits(tmp_path: Path) -> None:
    with pytest.raises(
        MeasurementError,
        match=r"line 3, joint 'j1': -3.7 rad is outside the joint limits \[-3, 3\] rad",
    ):
        read(tmp_path, "j1,j2,j3,x,y,z\n0,0,0,1,1,1\n-3.7,0,0,1,1,1\n")


def test_joint_values_look_like_degrees(tmp_path: Path) -> None:
    with pytest.raises(MeasurementError, match="looks like degrees: pass --angle-unit deg$"):
        read(tmp_path, "j1,j2,j3,x,y,z\n90,0,0,1,1,1\n-45,0,0,1,1,1\n")


def test_prismatic_values_look_like_millimetres(tmp_path: Path) -> None:
    with pytest.raises(
        MeasurementError,
        match=r"joint 'j2': 250 m .*looks like millimetres: pass --length-unit mm$",
    ):
        read(tmp_path, "j1,j2,j3,x,y,z\n0,250,0,1,1,1\n0,100,0,1,1,1\n")


def test_limits_in_degrees_are_shown_in_degrees(tmp_path: Path) -> None:
    with pytest.raises(
        MeasurementError, match=r"250 deg is outside the joint limits \[-171.887, 171.887\] deg"
    ):
        read(tmp_path, "j1,j2,j3,x,y,z\n0,0,0,1,1,1\n250,0,0,1,1,1\n", angle_unit="deg")


def test_joint_slightly_outside_limits_warns_once(tmp_path: Path) -> None:
    m, warnings = read(tmp_path, "j1,j2,j3,x,y,z\n3.2,0.52,0,1,1,1\n3.1,-0.001,0,1,1,1\n")
    np.testing.assert_array_equal(m.q[:, :2], [[3.2, 0.52], [3.1, -0.001]])
    assert len(warnings) == 2
    assert (
        "joint 'j1' is slightly outside its limits [-3, 3] rad on 2 row(s) (by up to 0.2 rad"
        in warnings[0]
    )
    assert "joint 'j2' is slightly outside its limits [0, 0.5] m on 2 row(s)" in warnings[1]


def test_positions_look_like_millimetres(tmp_path: Path) -> None:
    with pytest.raises(
        MeasurementError, match="positions look like millimetres .*: pass --length-unit mm$"
    ):
        read(tmp_path, "j1,j2,j3,x,y,z\n0,0,0,500,200,300\n0,0,0,400,100,900\n")


# --- quaternions ------------------------------------------------------------------------


def pose_text(quaternions: list[list[float]]) -> str:
    rows = "".join(f"0,0,0,1,2,3,{','.join(map(str, quat))}\n" for quat in quaternions)
    return "j1,j2,j3,x,y,z,qx,qy,qz,qw\n" + rows


def test_quaternions_of_either_sign_are_normalised(tmp_path: Path) -> None:
    rotation = Rotation.from_euler("xyz", [0.1, 0.2, 0.3])
    quat = rotation.as_quat()
    m, warnings = read(tmp_path, pose_text([list(quat * 1.0005), list(-quat)]))
    assert warnings == []
    np.testing.assert_allclose(m.poses[:, :3, :3], [rotation.as_matrix()] * 2, atol=1e-15)
    np.testing.assert_array_equal(m.poses[:, :3, 3], [[1, 2, 3]] * 2)
    np.testing.assert_array_equal(m.poses[:, 3], [[0, 0, 0, 1]] * 2)


def test_quaternion_norm_off_warns(tmp_path: Path) -> None:
    _, warnings = read(tmp_path, pose_text([[0, 0, 0, 1], [0, 0, 0, 1.05]]))
    assert warnings == [
        f"{tmp_path / 'data.csv'}: normalised 1 quaternion(s) with norm off by up to 0.05 "
        "(first at line 3)"
    ]


@pytest.mark.parametrize(("quat", "norm"), [([0, 0, 0, 1.2], "1.2"), ([0, 0, 0, 0], "0")])
def test_quaternion_far_from_unit(tmp_path: Path, quat: list[float], norm: str) -> None:
    with pytest.raises(
        MeasurementError, match=f"line 3: quaternion .* has norm {norm}; expected a unit"
    ):
        read(tmp_path, pose_text([[0, 0, 0, 1], quat]))


@pytest.mark.parametrize("kind", ["pose", "targets"])
def test_chunked_reading_matches_one_chunk(tmp_path: Path, kind: str, monkeypatch) -> None:
    import urdfcal.data.csv_text as module

    text = write_measurements("d.csv", make(np.random.default_rng(4), kind, n_rows=23))
    text = "# a comment\r\n\r\n" + text.replace("\n", "\r\n").replace("\r\n", "\n# c\n", 5)
    whole, _ = read(tmp_path, text)
    monkeypatch.setattr(module, "CHUNK_ROWS", 4)
    monkeypatch.setattr(module, "TEXT_PIECE", 5)  # pieces of about one line
    chunked, _ = read(tmp_path, text)
    assert whole.lines[-1] == len(text.splitlines())
    for name in ("q", "poses", "points", "split", "lines"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name))


def test_chunks_report_the_first_bad_cell_of_a_column(tmp_path: Path, monkeypatch) -> None:
    """Row order within a column, columns in reading order, as without chunks."""
    import urdfcal.data.csv_text as module

    monkeypatch.setattr(module, "CHUNK_ROWS", 2)
    rows = ["0.1,0.2,0.3,1,2,3"] * 7
    rows[5] = "0.1,0.2,0.3,1,,3"  # line 7: y empty, in the third chunk
    rows[1] = "0.1,0.2,0.3,1,2,abc"  # line 3: z not a number, in the first chunk
    rows[3] = "0.1,,0.3,1,2,3"  # line 5: j2 empty
    text = "j1,j2,j3,x,y,z\n" + "\n".join(rows) + "\n"
    with pytest.raises(MeasurementError, match=r"line 5, column 'j2' is empty"):
        read(tmp_path, text)
    rows[3] = "0.1,0.2,0.3,1,2,3"
    text = "j1,j2,j3,x,y,z\n" + "\n".join(rows) + "\n"
    with pytest.raises(MeasurementError, match=r"line 7, column 'y' is empty"):
        read(tmp_path, text)
