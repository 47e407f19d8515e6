"""Every bad input gets one clear line on stderr, exit status 2, and nothing is lost.

Each failing case drives ``urdfcal.cli.main([...])`` in-process in ``tmp_path`` and checks
the whole contract: return code 2, exactly one stderr line with a distinctive phrase, no
file created in the output folder (nor next to the inputs), and the inputs byte-identical.
"""

from __future__ import annotations

import gzip
import json
import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import SAMPLES
from urdfcal.cli import main
from urdfcal.output import TemporaryOutput

ROBOT = """<?xml version="1.0"?>
<robot name="r3">
  <link name="base_link"/>
  <link name="l1"/>
  <link name="l2"/>
  <link name="l3"/>
  <link name="tool0"/>
  <joint name="j1" type="revolute">
    <parent link="base_link"/>
    <child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/>
    <child link="l2"/>
    <origin xyz="0 0.1 0" rpy="1.5707963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="j3" type="JTYPE">
    <parent link="l2"/>
    <child link="l3"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="JLOWER" upper="JUPPER" effort="1" velocity="1"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="l3"/>
    <child link="tool0"/>
    <origin xyz="0.2 0.01 0.02" rpy="0.1 0.2 0.3"/>
  </joint>
</robot>
"""
URDF = ROBOT.replace("JTYPE", "revolute").replace("JLOWER", "-2").replace("JUPPER", "2")
#: the same arm with a prismatic third joint (0 .. 0.3 m)
URDF_P = ROBOT.replace("JTYPE", "prismatic").replace("JLOWER", "0").replace("JUPPER", "0.3")


# --- helpers --------------------------------------------------------------------------


def _simulate(folder: Path, urdf: str, *extra: str) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "r.urdf").write_text(urdf)
    out = folder / "d.csv"
    args = ["simulate", str(folder / "r.urdf"), "-o", str(out), "--test", "8", *extra]
    assert main([*args, "--noise-mm", "0.01", "--noise-deg", "0.005"]) == 0
    return out.read_text()


def _held_poses(root: Path, joint: str, value: float, jitter: float = 0.0) -> Path:
    """A joint-configuration CSV (for simulate --poses): seeded random configurations of
    the test arm with ``joint`` held at ``value`` (plus N(0, ``jitter``) encoder noise)."""
    rng = np.random.default_rng(5)
    q = rng.uniform(-1.8, 1.8, (24, 3))
    index = ["j1", "j2", "j3"].index(joint)
    q[:, index] = value + jitter * rng.standard_normal(len(q))
    path = root / f"held_{joint}.csv"
    lines = "".join(",".join(repr(float(v)) for v in row) + "\n" for row in q)
    path.write_text("j1,j2,j3\n" + lines)
    return path


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """Valid simulated CSVs: the paper's protocol, random poses, the prismatic arm."""
    root = tmp_path_factory.mktemp("simulated")
    return {
        "protocol": _simulate(root / "protocol", URDF),
        "random": _simulate(root / "random", URDF, "--random", "40"),
        "prismatic": _simulate(root / "prismatic", URDF_P),
        "held": _simulate(root / "held", URDF, "--poses", str(_held_poses(root, "j3", 0.3))),
    }


def edit_csv(text: str, edit: Callable[[list[str], list[list[str]]], None]) -> str:
    """The CSV `text` with its header and data cells changed in place by `edit(header,
    rows)`; comment lines are kept."""
    lines = text.splitlines()
    comments = [line for line in lines if line.startswith("#")]
    table = [line.split(",") for line in lines if not line.startswith("#")]
    header, rows = table[0], table[1:]
    edit(header, rows)
    return "\n".join(comments + [",".join(header)] + [",".join(r) for r in rows]) + "\n"


def set_column(name: str, value: Callable[[float, int], float | str]):
    """An `edit` for :func:`edit_csv` that maps column `name`'s values (cell, row index)."""

    def edit(header: list[str], rows: list[list[str]]) -> None:
        k = header.index(name)
        for i, row in enumerate(rows):
            new = value(float(row[k]), i)
            row[k] = new if isinstance(new, str) else repr(float(new))

    return edit


class Workspace:
    """tmp_path/in holds the inputs, tmp_path/out is the output folder and the cwd."""

    def __init__(self, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
        self.inputs = tmp_path / "in"
        self.out = tmp_path / "out"
        self.inputs.mkdir()
        self.out.mkdir()
        monkeypatch.chdir(self.out)
        self.capsys = capsys

    def write(self, name: str, content: str | bytes) -> Path:
        path = self.inputs / name
        path.write_bytes(content.encode() if isinstance(content, str) else content)
        return path

    def args(self, args: list[str]) -> list[str]:
        return [a.replace("IN/", f"{self.inputs}/").replace("OUT/", f"{self.out}/") for a in args]

    def snapshot(self) -> dict[str, dict[str, bytes]]:
        return {
            folder.name: {p.name: p.read_bytes() if p.is_file() else b"" for p in folder.iterdir()}
            for folder in (self.inputs, self.out)
        }

    def run(self, args: list[str]) -> tuple[int, list[str], str]:
        self.capsys.readouterr()
        rc = main(self.args(args))
        captured = self.capsys.readouterr()
        return rc, captured.err.splitlines(), captured.out

    def fails(self, args: list[str], phrase: str, status: int = 2) -> str:
        """Run; check status, one stderr line containing `phrase` (a regex), nothing created
        or changed in either folder. Returns the line."""
        before = self.snapshot()
        rc, err, _ = self.run(args)
        assert rc == status, err
        assert len(err) == 1, err
        assert re.search(phrase, err[0]), err[0]
        assert err[0].startswith("urdfcal: "), err[0]
        assert self.snapshot() == before  # no output, no temp file, inputs byte-identical
        return err[0]

    def succeeds(self, args: list[str]) -> list[str]:
        inputs = {p.name: p.read_bytes() for p in self.inputs.iterdir()}
        rc, err, _ = self.run(args)
        assert rc == 0, err
        assert {p.name: p.read_bytes() for p in self.inputs.iterdir()} == inputs
        assert not [p for p in self.out.iterdir() if p.name.endswith(".tmp") or ".tmp." in p.name]
        return err


@pytest.fixture
def ws(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> Workspace:
    return Workspace(tmp_path, monkeypatch, capsys)


FIT = ["fit", "IN/r.urdf", "IN/d.csv", "-o", "OUT/o.urdf", "--report", "OUT/r.json"]


# --- URDF -----------------------------------------------------------------------------


def _sub(old: str, new: str, text: str = URDF) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


J2_AXIS = '<axis xyz="0 0 1"/>\n    <limit lower="-2"'
BRANCH = (
    '<link name="side"/><joint name="js" type="{}"><parent link="l1"/><child link="side"/>'
    '<axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
)

URDF_CASES = {
    "not XML": ("hello, this is not XML", [], r"r\.urdf: not well-formed XML"),
    "empty file": ("", [], r"r\.urdf: is empty; expected a URDF"),
    "truncated": (URDF[:400], [], "not well-formed XML"),
    "not a robot": ("<sdf version='1.6'><model name='m'/></sdf>", [], "root element is <sdf>"),
    "xacro in a .urdf": (
        _sub('xyz="0.4 0 0"', 'xyz="${0.4} 0 0"'),
        [],
        r"r\.urdf: line \d+ uses xacro .* not named \*\.xacro; .*pass --xacro",
    ),
    "xacro argument missing": (
        _sub('xyz="0.4 0 0"', 'xyz="$(arg length) 0 0"'),
        ["--xacro"],
        r"r\.urdf: xacro cannot expand it \(undefined argument length; pass --xacro-arg "
        "length:=VALUE",
    ),
    "xacro expression": (
        _sub('xyz="0.4 0 0"', 'xyz="${l} 0 0"'),
        ["--xacro"],
        r"r\.urdf: xacro cannot expand it \(.*name 'l' is not defined",
    ),
    "utf-16": (URDF.encode("utf-16"), [], "UTF-16 or UTF-32 text; save it as UTF-8"),
    "unknown tip": (
        URDF,
        ["--tip", "tool"],
        r"no link named 'tool' for --tip \(did you mean 'tool0'",
    ),
    "unknown base": (URDF, ["--base", "base"], r"no link named 'base' .*did you mean 'base_link'"),
    "no path": (URDF, ["--base", "l2", "--tip", "l1"], r"no chain from 'l2' down to 'l1'.*swapped"),
    "two parents": (
        _sub(
            "</robot>",
            '<joint name="jx" type="fixed"><parent link="base_link"/>'
            '<child link="l2"/></joint></robot>',
        ),
        [],
        "link 'l2' has two parent joints",
    ),
    "loop": (
        _sub(
            "</robot>",
            '<joint name="jx" type="fixed"><parent link="l3"/>'
            '<child link="base_link"/></joint></robot>',
        ),
        [],
        "the joints form a loop",
    ),
    "mimic on the chain": (
        _sub(
            '<limit lower="-2" upper="2" effort="1" velocity="1"/>\n  </joint>',
            '<limit lower="-2" upper="2" effort="1" velocity="1"/><mimic joint="j1"/></joint>',
        ),
        ["--tip", "tool0"],
        "joint 'j2' on the chain base_link -> tool0 mimics 'j1'",
    ),
    "mimic, default tip": (
        _sub(
            '<limit lower="-2" upper="2" effort="1" velocity="1"/>\n  </joint>',
            '<limit lower="-2" upper="2" effort="1" velocity="1"/><mimic joint="j1"/></joint>',
        ),
        [],
        "no calibratable chain .*joint 'j2' that mimics 'j1'",
    ),
    "floating": (
        _sub('name="j2" type="revolute"', 'name="j2" type="floating"'),
        ["--tip", "tool0"],
        "joint 'j2' on the chain base_link -> tool0 is floating",
    ),
    "planar": (
        _sub('name="j2" type="revolute"', 'name="j2" type="planar"'),
        [],
        "joint 'j2' that is planar",
    ),
    "unknown joint type": (
        _sub('name="j2" type="revolute"', 'name="j2" type="revolut"'),
        [],
        "joint 'j2' has unknown type 'revolut' \\(did you mean 'revolute'",
    ),
    "zero-length axis": (
        _sub(J2_AXIS, J2_AXIS.replace("0 0 1", "0 0 0")),
        [],
        "joint 'j2' has a zero-length <axis>",
    ),
    "axis without xyz": (
        _sub(J2_AXIS, J2_AXIS.replace(' xyz="0 0 1"', "")),
        [],
        "joint 'j2' has an <axis> without xyz",
    ),
    "no actuated joint": (
        URDF,
        ["--base", "l3", "--tip", "tool0"],
        "no actuated joint on the chain l3 -> tool0",
    ),
    "all joints fixed": (
        re.sub('type="revolute"', 'type="fixed"', URDF),
        [],
        "no actuated joint below 'base_link'",
    ),
    "duplicate joint names": (_sub('name="j3"', 'name="j2"'), [], "two joints are named 'j2'"),
    "duplicate link names": (
        _sub('<link name="l3"/>', '<link name="l3"/><link name="l3"/>'),
        [],
        "two links are named 'l3'",
    ),
    "undefined link": (_sub('<link name="l3"/>', ""), [], "child link 'l3', but no <link>"),
    "axis of 2 numbers": (
        _sub(J2_AXIS, J2_AXIS.replace("0 0 1", "0 1")),
        [],
        r'line \d+: joint .j2. has <axis xyz="0 1">, not 3 numbers',
    ),
    "axis of 4 numbers": (
        _sub(J2_AXIS, J2_AXIS.replace("0 0 1", "0 0 1 0")),
        [],
        '<axis xyz="0 0 1 0">, not 3 numbers',
    ),
    "axis with commas": (_sub(J2_AXIS, J2_AXIS.replace("0 0 1", "0,0,1")), [], "not 3 numbers"),
    "origin of 2 numbers": (
        _sub('xyz="0.4 0 0"', 'xyz="0.4 0"'),
        [],
        "joint 'j3' has <origin xyz=\"0.4 0\">, not 3 numbers",
    ),
    "origin not numbers": (_sub('xyz="0.4 0 0"', 'xyz="0.4 0 abc"'), [], "not 3 numbers"),
    "rpy of 4 numbers": (
        _sub('rpy="1.5707963 0 0"', 'rpy="1.5707963 0 0 0"'),
        [],
        "<origin rpy=.*not 3 numbers",
    ),
    "origin nan": (_sub('xyz="0.4 0 0"', 'xyz="0.4 nan 0"'), [], "non-finite number"),
    "origin inf": (_sub('xyz="0.4 0 0"', 'xyz="0.4 inf 0"'), [], "non-finite number"),
    "tool origin nan": (
        _sub('xyz="0.2 0.01 0.02"', 'xyz="0.2 NaN 0.02"'),
        [],
        "joint 'tool_joint' has <origin .*non-finite",
    ),
    "axis nan": (_sub(J2_AXIS, J2_AXIS.replace("0 0 1", "0 nan 1")), [], "non-finite number"),
    "axis overflows": (
        _sub(J2_AXIS, J2_AXIS.replace("0 0 1", "1e300 1e300 0")),
        [],
        "<axis> too long to normalise",
    ),
    "limit nan": (
        _sub('lower="-2" upper="2"', 'lower="nan" upper="2"'),
        [],
        '<limit lower="nan">, not a finite number',
    ),
    "limit without lower": (  # 0 by the URDF spec, as ROS reads it: the rows below are out
        _sub('lower="-2" upper="2"', 'upper="2"'),
        [],
        r"joint 'j2': -\d.* rad is outside the joint limits \[0, 2\] rad",
    ),
    "limit not a number": (
        _sub('lower="-2" upper="2"', 'lower="low" upper="2"'),
        [],
        "not a finite number",
    ),
    "joint without name": (_sub('name="j3" ', ""), [], "a <joint> has no name attribute"),
    "empty robot": ("<robot name='empty'/>", [], "the robot has no <link> elements"),
    "several tips": (
        _sub("</robot>", BRANCH.format("revolute").replace("l1", "l2") + "</robot>"),
        [],
        "several tip links end a chain of 3 actuated joints",
    ),
    "robot without name": (_sub('<robot name="r3">', "<robot>"), [], "<robot> element has no name"),
    "XML namespace": (
        _sub('<robot name="r3">', '<robot name="r3" xmlns="http://example.com/urdf">'),
        [],
        "in the XML namespace http://example.com/urdf; remove its xmlns",
    ),
    "gzip": (gzip.compress(URDF.encode()), [], "is gzip-compressed; decompress it first"),
    "origin far away": (
        _sub('xyz="0.4 0 0"', 'xyz="4e20 0 0"'),
        [],
        "more than 10000 m: check the value",
    ),
    "two origins": (
        _sub('<origin xyz="0.4 0 0" rpy="0 0 0"/>', '<origin xyz="0.4 0 0"/><origin xyz="0 0 1"/>'),
        [],
        "joint 'j3' has 2 <origin> elements; keep one",
    ),
}


@pytest.mark.parametrize("name", list(URDF_CASES))
def test_bad_urdf(ws: Workspace, data: dict[str, str], name: str) -> None:
    urdf, extra, phrase = URDF_CASES[name]
    ws.write("r.urdf", urdf)
    ws.write("d.csv", data["protocol"])
    ws.fails([*FIT, *extra], phrase)


def test_urdf_not_a_file(ws: Workspace, data: dict[str, str]) -> None:
    ws.write("d.csv", data["protocol"])
    ws.fails(FIT, r"r\.urdf: no such file")
    ws.fails(["fit", "IN/", "IN/d.csv", "-o", "OUT/o.urdf"], "is a folder, expected a URDF file")


def test_arguments_swapped(ws: Workspace, data: dict[str, str]) -> None:
    ws.write("r.urdf", URDF)
    ws.write("d.csv", data["protocol"])
    ws.fails(["fit", "IN/d.csv", "IN/r.urdf"], "not well-formed XML.*give the URDF first")


@pytest.mark.parametrize("command", ["show", "simulate", "check", "diff"])
def test_bad_urdf_other_commands(ws: Workspace, data: dict[str, str], command: str) -> None:
    ws.write("r.urdf", _sub('xyz="0.4 0 0"', 'xyz="0.4 0"'))
    ws.write("ok.urdf", URDF)
    ws.write("d.csv", data["protocol"])
    args = {
        "show": ["show", "IN/r.urdf"],
        "simulate": ["simulate", "IN/r.urdf", "-o", "OUT/d.csv", "--true-urdf", "OUT/t.urdf"],
        "check": ["check", "IN/r.urdf", "IN/d.csv", "--rows", "OUT/rows.csv"],
        "diff": ["diff", "IN/ok.urdf", "IN/r.urdf", "--json", "OUT/d.json"],
    }[command]
    ws.fails(args, "joint 'j3' has <origin xyz=\"0.4 0\">, not 3 numbers")


def test_side_branch_with_mimic_is_not_in_the_way(ws: Workspace, data: dict[str, str]) -> None:
    """A mimic joint off the chain does not matter."""
    side = BRANCH.format("revolute").replace("<limit", '<mimic joint="j1"/><limit')
    ws.write("r.urdf", _sub("</robot>", side + "</robot>"))
    ws.write("d.csv", data["protocol"])
    ws.succeeds([*FIT, "--tip", "tool0"])


# --- CSV ------------------------------------------------------------------------------


def _header_only(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if line.startswith(("#", "j1"))) + "\n"


def _first_rows(text: str, count: int) -> str:
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("j1"))
    return "\n".join(lines[: start + 1 + count]) + "\n"


def _rename(old: str, new: str):
    def edit(header: list[str], rows: list[list[str]]) -> None:
        header[header.index(old)] = new

    return edit


def _cell(row: int, column: str, value: str):
    def edit(header: list[str], rows: list[list[str]]) -> None:
        rows[row][header.index(column)] = value

    return edit


def _scale(columns: tuple[str, ...], factor: float):
    def edit(header: list[str], rows: list[list[str]]) -> None:
        for column in columns:
            set_column(column, lambda v, i: v * factor)(header, rows)

    return edit


CSV_CASES: dict[str, tuple[Callable[[dict[str, str]], str], list[str], str]] = {
    "empty file": (lambda d: "", [], "the file is empty"),
    "comments only": (lambda d: "# nothing measured yet\n", [], "the file is empty"),
    "header only": (lambda d: _header_only(d["protocol"]), [], "no data rows after the header"),
    "one row": (lambda d: _first_rows(d["protocol"], 1), [], "only 1 data row"),
    "missing joint column": (
        lambda d: edit_csv(d["protocol"], _rename("j2", "j_2")),
        [],
        r"missing joint column\(s\) j2 \(did you mean 'j_2'\?\)",
    ),
    "missing joint columns": (
        lambda d: edit_csv(
            d["protocol"], lambda h, r: (_rename("j1", "a")(h, r), _rename("j3", "b")(h, r))
        ),
        [],
        r"missing joint column\(s\) j1, j3",
    ),
    "duplicate columns": (
        lambda d: edit_csv(d["protocol"], _rename("split", "x")),
        [],
        r"duplicate column\(s\) 'x' in the header",
    ),
    "non-numeric cell": (
        lambda d: edit_csv(d["protocol"], _cell(4, "j2", "abc")),
        [],
        r"line \d+, column 'j2': 'abc' is not a number",
    ),
    "decimal comma": (
        lambda d: edit_csv(d["protocol"], _cell(4, "x", '"0,5"')),
        [],
        "use '.' as the decimal separator",
    ),
    "empty cell": (
        lambda d: edit_csv(d["protocol"], _cell(4, "qw", "")),
        [],
        "column 'qw' is empty",
    ),
    "nan": (lambda d: edit_csv(d["protocol"], _cell(4, "x", "nan")), [], "'nan' is not a finite"),
    "inf": (
        lambda d: edit_csv(d["protocol"], _cell(4, "j1", "-inf")),
        [],
        "is not a finite number",
    ),
    "quaternion far from unit": (
        lambda d: edit_csv(d["protocol"], _cell(3, "qw", "5")),
        [],
        "quaternion .* has norm .*expected a unit quaternion",
    ),
    "quaternion zero": (
        lambda d: edit_csv(
            d["protocol"], lambda h, r: [_cell(3, c, "0")(h, r) for c in ("qx", "qy", "qz", "qw")]
        ),
        [],
        "has norm 0",
    ),
    "degrees as radians": (
        lambda d: edit_csv(d["protocol"], _scale(("j1", "j2", "j3"), 180 / np.pi)),
        [],
        "outside the joint limits .*looks like degrees: pass --angle-unit deg",
    ),
    "millimetres as metres (prismatic)": (
        lambda d: edit_csv(d["prismatic"], _scale(("j3",), 1000.0)),
        [],
        "joint 'j3'.* outside the joint limits .*looks like millimetres: pass --length-unit mm",
    ),
    "positions in millimetres": (
        lambda d: edit_csv(d["protocol"], _scale(("x", "y", "z"), 1000.0)),
        [],
        "positions look like millimetres .*pass --length-unit mm",
    ),
    "short row": (
        lambda d: edit_csv(d["protocol"], lambda h, r: r[4].pop()),
        [],
        r"line \d+ has 10 cells but the header has 11 columns",
    ),
    "mixed delimiters": (
        lambda d: d["protocol"].replace("j1,j2", "j1;j2", 1),
        [],
        "mixes ',' and ';'",
    ),
    "bad split": (
        lambda d: edit_csv(d["protocol"], _cell(0, "split", "trian")),
        [],
        "'trian' is not 'train' or 'test'",
    ),
    "no train rows": (
        lambda d: d["protocol"].replace(",train\n", ",test\n"),
        [],
        "no train row",
    ),
    "no measurement columns": (
        lambda d: edit_csv(
            d["protocol"],
            lambda h, r: [
                _rename(c, c.upper())(h, r) for c in ("x", "y", "z", "qx", "qy", "qz", "qw")
            ],
        ),
        [],
        "no measurement columns",
    ),
    "utf-16": (lambda d: d["protocol"].encode("utf-16"), [], "UTF-16 text; save it as UTF-8"),
    "binary": (lambda d: bytes(range(256)) * 4, [], "not UTF-8 text"),
    "the URDF as data": (lambda d: URDF, [], "the header has a single column"),
    "an Excel workbook": (lambda d: b"PK\x03\x04" + bytes(range(256)), [], "Excel .xlsx workbook"),
    "trailing empty columns": (
        lambda d: edit_csv(d["protocol"], lambda h, r: [h.append("")] + [x.append("") for x in r]),
        [],
        "header column 12 has no name; remove the trailing delimiters",
    ),
    "implausible position": (
        lambda d: edit_csv(d["protocol"], _cell(2, "y", "1e300")),
        [],
        "column 'y': 1e\\+300 m is implausibly large",
    ),
    "metres read as millimetres": (
        lambda d: d["protocol"],
        ["--length-unit", "mm"],
        r"cannot be this robot's: the measured points spread 0\.\d+ mm about their centre, "
        r"the nominal URDF's tip \d+\.?\d* mm .* 0\.00\d+ times the robot's size .*--length-unit",
    ),
    "joint columns in capitals": (
        lambda d: edit_csv(d["protocol"], _rename("j2", "J2")),
        [],
        r"missing joint column\(s\) j2 \(did you mean 'J2'\?\)",
    ),
}


@pytest.mark.parametrize("name", list(CSV_CASES))
def test_bad_csv(ws: Workspace, data: dict[str, str], name: str) -> None:
    make, extra, phrase = CSV_CASES[name]
    ws.write("r.urdf", URDF_P if "prismatic" in name else URDF)
    ws.write("d.csv", make(data))
    ws.fails([*FIT, *extra], phrase)


@pytest.mark.parametrize("column", ["j1", "x", "qw", "x_a"])
def test_group_column_of_numbers(ws: Workspace, data: dict[str, str], column: str) -> None:
    """--group-column naming a joint or a numeric measurement column (read as numbers, not
    as group names) is one line for fit and check."""
    ws.write("r.urdf", URDF)
    ws.write("d.csv", data["protocol"])
    phrase = f"--group-column '{column}' is a joint or measurement column"
    ws.fails(["check", "IN/r.urdf", "IN/d.csv", "--group-column", column], phrase)
    ws.fails([*FIT, "--group-column", column], phrase)


def test_csv_not_a_file(ws: Workspace) -> None:
    ws.write("r.urdf", URDF)
    ws.fails(FIT, r"d\.csv: no such file")
    ws.fails(["fit", "IN/r.urdf", "IN/", "-o", "OUT/o.urdf"], "is a directory, expected a CSV")


@pytest.mark.parametrize(
    "name, make, warning",
    [
        ("BOM", lambda t: "\ufeff" + t, None),
        ("CRLF", lambda t: t.replace("\n", "\r\n"), None),
        ("BOM and CRLF", lambda t: "\ufeff" + t.replace("\n", "\r\n"), None),
        ("semicolons", lambda t: t.replace(",", ";"), "delimiter ';' detected"),
        ("tabs", lambda t: t.replace(",", "\t"), "delimiter '\\\\t' detected"),
        ("Excel sep= line", lambda t: "sep=;\n" + t.replace(",", ";"), "delimiter ';' detected"),
        (
            "quaternion slightly off",
            lambda t: edit_csv(t, _scale(("qx", "qy", "qz", "qw"), 1.0005)),
            None,
        ),
        (
            "quaternion off",
            lambda t: edit_csv(t, _scale(("qx", "qy", "qz", "qw"), 1.05)),
            "normalised .* quaternion",
        ),
        (
            "extra column",
            lambda t: edit_csv(t, _rename("split", "temperature")),
            "ignoring columns: temperature",
        ),
    ],
)
def test_accepted_csv_variants(
    ws: Workspace, data: dict[str, str], name: str, make, warning: str | None
) -> None:
    ws.write("r.urdf", URDF)
    ws.write("d.csv", make(data["protocol"]))
    err = ws.succeeds(FIT)
    assert len(err) == (warning is not None), err
    if warning:
        assert re.search(warning, err[0]), err[0]
    assert sorted(os.listdir(ws.out)) == ["o.urdf", "r.json"]
    report = json.loads((ws.out / "r.json").read_text())
    assert report["export_check"]["max_position_mm"] < 1e-6


# --- data that cannot determine the model ---------------------------------------------


def _hold(column: str, value: Callable[[float, int], float]):
    return lambda d: edit_csv(d["protocol"], set_column(column, value))


ID_CASES = {
    "never moves, closed form": (
        _hold("j3", lambda v, i: 0.3),
        ["--method", "closed-form"],
        "joint 'j3' never moves with j1, j2 held.*--method refine",
    ),
    "moves a little, closed form": (
        _hold("j3", lambda v, i: 0.3 + 0.003 * v),
        ["--method", "closed-form"],
        "joint 'j3' moves at most 0.6.. degrees.*--method refine",
    ),
    "no per-joint groups, closed form": (
        lambda d: d["random"],
        ["--method", "closed-form"],
        "no per-joint groups for joint 'j3'.*(urdfcal plan|--method refine)",
    ),
    "fewer rows than parameters": (
        lambda d: _first_rows(d["protocol"], 2),
        [],
        "residuals for 18 parameters",
    ),
    "never moves, refine": (
        _hold("j3", lambda v, i: 0.3),
        ["--method", "refine"],
        r"do not determine .*j3 never moves.*--allow-unidentifiable",
    ),
    "never moves, auto": (
        _hold("j1", lambda v, i: -0.7),
        [],
        r"do not determine .*j1 never moves",
    ),
    "position data, closed form": (
        lambda d: edit_csv(
            d["protocol"],
            lambda h, r: [_rename(c, f"ignored_{c}")(h, r) for c in ("qx", "qy", "qz", "qw")],
        ),
        ["--method", "closed-form"],
        "the closed form needs full poses",
    ),
}


@pytest.mark.parametrize("name", list(ID_CASES))
def test_undetermined_model(ws: Workspace, data: dict[str, str], name: str) -> None:
    make, extra, phrase = ID_CASES[name]
    ws.write("r.urdf", URDF)
    ws.write("d.csv", make(data))
    ws.fails([*FIT, *extra], phrase)


def test_allow_unidentifiable_proceeds(ws: Workspace, data: dict[str, str]) -> None:
    ws.write("r.urdf", URDF)
    ws.write("d.csv", data["held"])  # simulated with j3 held: the data are this robot's
    ws.succeeds([*FIT, "--method", "refine", "--allow-unidentifiable"])
    assert sorted(os.listdir(ws.out)) == ["o.urdf", "r.json"]


def test_held_column_of_a_moving_joint_is_refused(ws: Workspace, data: dict[str, str]) -> None:
    """A joint column overwritten with a constant while the joint moved: the rank is short,
    and with --allow-unidentifiable the fit cannot be this robot's (nothing written)."""
    ws.write("r.urdf", URDF)
    ws.write("d.csv", _hold("j3", lambda v, i: 0.3)(data))
    ws.fails(
        [*FIT, "--method", "refine", "--allow-unidentifiable"],
        r"cannot be this robot's: train RMS .* mm .*above the .* mm that an instrument can give",
    )


def test_holdout_leaving_no_train_rows(ws: Workspace, data: dict[str, str]) -> None:
    ws.write("r.urdf", URDF)
    ws.write("d.csv", data["protocol"])
    ws.fails([*FIT, "--holdout", "0.99"], "no train row.*--holdout")


# --- outputs --------------------------------------------------------------------------


@pytest.fixture
def fit_inputs(ws: Workspace, data: dict[str, str]) -> Workspace:
    ws.write("r.urdf", URDF)
    ws.write("d.csv", data["protocol"])
    return ws


def test_output_folder_missing(fit_inputs: Workspace) -> None:
    fit_inputs.fails(
        ["fit", "IN/r.urdf", "IN/d.csv", "-o", "OUT/nope/o.urdf"],
        "output folder .*nope does not exist: create it first",
    )
    fit_inputs.fails([*FIT[:5], "--report", "OUT/nope/r.json"], "nope does not exist")


def test_output_path_the_system_refuses(fit_inputs: Workspace) -> None:
    """A path longer than the system takes (ENAMETOOLONG) is one line, not an OSError."""
    deep = "OUT/" + "a/" * 2100 + "o.urdf"
    fit_inputs.fails([*FIT[:4], deep], r"cannot write .*: File name too long")
    fit_inputs.fails([*FIT[:5], "--report", deep], r"cannot write .*: File name too long")


def test_output_folder_not_writable(fit_inputs: Workspace, monkeypatch: pytest.MonkeyPatch) -> None:
    real_access = os.access
    out = os.path.realpath(fit_inputs.out)
    monkeypatch.setattr(os, "access", lambda p, mode: os.fspath(p) != out and real_access(p, mode))
    fit_inputs.fails(FIT, "output folder .* is not writable: choose another folder")
    fit_inputs.fails(["fit", "IN/r.urdf", "IN/d.csv"], "is not writable")  # default -o in cwd


@pytest.mark.parametrize(
    "args",
    [
        ["fit", "IN/r.urdf", "IN/d.csv", "-o", "IN/r.urdf", "--force"],
        ["fit", "IN/r.urdf", "IN/d.csv", "-o", "IN/d.csv", "--force"],
        [*FIT[:5], "--report", "IN/d.csv", "--force"],
        ["fit", "IN/r.urdf", "IN/d.csv", "-o", "IN/link.urdf", "--force"],
        ["simulate", "IN/r.urdf", "-o", "IN/link.urdf", "--force"],
        ["check", "IN/r.urdf", "IN/d.csv", "--rows", "IN/d.csv", "--force"],
        ["diff", "IN/r.urdf", "IN/r.urdf", "--json", "IN/link.urdf", "--force"],
    ],
    ids=["urdf", "csv", "report", "symlink", "simulate", "check", "diff"],
)
def test_output_is_an_input(fit_inputs: Workspace, args: list[str]) -> None:
    (fit_inputs.inputs / "link.urdf").symlink_to(fit_inputs.inputs / "r.urdf")
    fit_inputs.fails(args, "is the input file .*: choose another output path")


def test_report_is_the_output(fit_inputs: Workspace) -> None:
    fit_inputs.fails([*FIT[:5], "--report", "OUT/o.urdf"], "--report .* is the -o output")
    fit_inputs.fails(
        ["simulate", "IN/r.urdf", "-o", "OUT/d.csv", "--true-urdf", "OUT/d.csv"],
        "--true-urdf .* is the -o output",
    )


def test_existing_output_needs_force(fit_inputs: Workspace) -> None:
    (fit_inputs.out / "o.urdf").write_text("keep me")
    (fit_inputs.out / "r.json").write_text("keep me too")
    fit_inputs.fails(FIT, r"output .*o\.urdf exists: pass --force to overwrite")
    fit_inputs.fails([*FIT[:3], "-o", "OUT/new.urdf", "--report", "OUT/r.json"], r"r\.json exists")
    fit_inputs.fails(["simulate", "IN/r.urdf", "-o", "OUT/o.urdf"], "exists: pass --force")
    assert (fit_inputs.out / "o.urdf").read_text() == "keep me"
    fit_inputs.succeeds([*FIT, "--force"])
    assert (fit_inputs.out / "o.urdf").read_text().startswith("<?xml")


# --- usage ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, phrase",
    [
        ([], "the following arguments are required: command"),
        (["fitt"], "invalid choice: 'fitt'"),
        (["fit", "IN/r.urdf"], "the following arguments are required: data"),
        ([*FIT, "--method", "cf"], "argument --method: invalid choice: 'cf'"),
        ([*FIT, "--group-tol", "abc"], "argument --group-tol: 'abc' is not a number"),
        ([*FIT, "--group-tol", "-1"], "must be > 0, got -1"),
        ([*FIT, "--sigma-mm", "nan"], "argument --sigma-mm: sigma_mm takes one positive std"),
        ([*FIT, "--sigma-mm", "inf"], r"std \(mm\) or three \(x, y, z .*\), not inf \(see"),
        ([*FIT, "--holdout", "1"], "must be between 0 and 1"),
        ([*FIT, "--frobnicate"], "unrecognized arguments: --frobnicate"),
        ([*FIT, "--s", "1"], "ambiguous option: --s"),
        (["simulate", "IN/r.urdf", "-o", "OUT/d.csv", "--test", "-3"], "must be an integer >= 0"),
        (["simulate", "IN/r.urdf", "-o", "OUT/d.csv", "--noise-mm", "inf"], "finite number"),
        (
            ["simulate", "IN/r.urdf", "-o", "OUT/d.csv", "--random", "3", "--per-joint", "3"],
            "not allowed with argument",
        ),
        (["diff", "IN/r.urdf", "IN/r.urdf", "--samples", "0"], "must be a positive integer"),
        (["diff", "IN/r.urdf", "IN/r.urdf", "--samples", "1.5"], "'1.5' is not an integer"),
        (["fit", "IN/r.urdf", "IN/d.csv", "-o", ""], "argument -o/--output: is empty"),
        ([*FIT, "--report", ""], "argument --report: is empty: give a file name"),
        (["simulate", "IN/r.urdf", "-o", ""], "argument -o/--output: is empty"),
        ([*FIT, "--seed", "-1"], "argument --seed: must be an integer >= 0, got -1"),
        (["diff", "IN/r.urdf", "IN/r.urdf", "--seed", "-5"], "--seed: must be an integer >= 0"),
    ],
)
def test_usage_errors(fit_inputs: Workspace, args: list[str], phrase: str) -> None:
    line = fit_inputs.fails(args, phrase)
    assert "--help" in line


def test_help_and_version_exit_0(fit_inputs: Workspace) -> None:
    for args in (["--help"], ["fit", "--help"], ["--version"]):
        rc, err, out = fit_inputs.run(args)
        assert (rc, err) == (0, []) and out


def test_diff_frame_beyond_10_km(fit_inputs: Workspace) -> None:
    """A --world-T-base matrix 1e300 m away (inf mm tip differences before) is one line."""
    fit_inputs.write("w.json", "[[1,0,0,1e300],[0,1,0,0],[0,0,1,0],[0,0,0,1]]")
    fit_inputs.fails(
        ["diff", "IN/r.urdf", "IN/r.urdf", "--world-T-base", "identity", "IN/w.json"],
        r"w\.json: 'world_T_base' has a translation of 1e\+300 m, more than 10000 m",
    )


def test_out_of_memory_is_a_usage_error(
    fit_inputs: Workspace, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A size that does not fit in memory is one line (the handler in urdfcal.cli.main)."""

    def exhausted(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr("urdfcal.cli.diff.diff_urdfs", exhausted)
    fit_inputs.fails(["diff", "IN/r.urdf", "IN/r.urdf"], "not enough memory .*use fewer")


def test_too_many_diff_samples_are_refused_before_drawing(fit_inputs: Workspace) -> None:
    fit_inputs.fails(
        ["diff", "IN/r.urdf", "IN/r.urdf", "--samples", "10" * 7],
        r"samples must be 1 to 1,000,000, not 10,101,010,101,010",
    )


# --- warnings are for successful runs only --------------------------------------------


def test_no_warning_lines_on_a_failed_run(fit_inputs: Workspace, data: dict[str, str]) -> None:
    """Ignored columns and normalised quaternions, then a failure: one line only."""
    noisy = edit_csv(data["protocol"], _scale(("qx", "qy", "qz", "qw"), 1.05))
    noisy = edit_csv(noisy, _rename("split", "temperature"))
    stuck = edit_csv(noisy, set_column("j3", lambda v, i: 0.3))
    fit_inputs.write("d.csv", stuck)
    fit_inputs.fails([*FIT, "--method", "closed-form"], "never moves")
    fit_inputs.write("d.csv", noisy)
    fit_inputs.fails(["check", "IN/r.urdf", "IN/d.csv", "--split", "test"], "no test rows")
    poses = edit_csv(noisy, _cell(3, "j2", "x"))
    fit_inputs.write("poses.csv", poses)
    fit_inputs.fails(
        ["simulate", "IN/r.urdf", "-o", "OUT/s.csv", "--poses", "IN/poses.csv"],
        "'x' is not a number",
    )


def test_library_warnings_stay_off_stderr(
    fit_inputs: Workspace, monkeypatch: pytest.MonkeyPatch
) -> None:
    import logging
    import warnings

    import urdfcal.api as fit

    real = fit.read_measurements

    def noisy(*args, **kwargs):
        warnings.warn("something numerical", RuntimeWarning, stacklevel=1)
        logging.getLogger("yourdfpy").warning("a library complains")
        np.mean(np.array([]))
        return real(*args, **kwargs)

    monkeypatch.setattr(fit, "read_measurements", noisy)
    fit_inputs.write("d.csv", "")
    fit_inputs.fails(FIT, "the file is empty")


# --- internal errors, interruptions ---------------------------------------------------


def test_internal_error(fit_inputs: Workspace, monkeypatch: pytest.MonkeyPatch) -> None:
    import urdfcal.api as fit

    def boom(*args, **kwargs):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(fit, "calibrate", boom)
    line = fit_inputs.fails(FIT, "internal error: RuntimeError: boom second line", status=1)
    assert "please report it" in line and "--debug" in line
    with pytest.raises(RuntimeError, match="boom"):
        main(fit_inputs.args(["--debug", *FIT]))
    with pytest.raises(Exception, match="no such file"):
        main(fit_inputs.args(["--debug", "show", "IN/nope.urdf"]))


@pytest.mark.parametrize("error", [KeyboardInterrupt, RuntimeError, OSError])
@pytest.mark.parametrize("stage", ["urdf", "report"])
def test_interrupted_while_writing(
    fit_inputs: Workspace, monkeypatch: pytest.MonkeyPatch, error: type, stage: str
) -> None:
    """Ctrl-C or a failure with the temporary files half-written: the old outputs stay,
    no temporary file is left, and no output is replaced."""

    (fit_inputs.out / "o.urdf").write_text("old urdf")
    (fit_inputs.out / "r.json").write_text("old report")
    real_write = TemporaryOutput.write_bytes
    interrupted = []

    def write_bytes(self: TemporaryOutput, content: bytes) -> int:
        if (stage == "urdf") == self.path.name.startswith(".o.urdf"):
            real_write(self, content[: len(content) // 2])
            interrupted.append(self.path.name)
            raise error("disk full") if error is OSError else error()
        return real_write(self, content)

    monkeypatch.setattr(TemporaryOutput, "write_bytes", write_bytes)
    before = fit_inputs.snapshot()
    rc, err, _ = fit_inputs.run([*FIT, "--force"])
    assert interrupted and interrupted[0].endswith(".tmp.urdf" if stage == "urdf" else ".tmp")
    assert rc == {KeyboardInterrupt: 130, RuntimeError: 1, OSError: 2}[error]
    assert len(err) == 1, err
    assert fit_inputs.snapshot() == before


def test_simulate_interrupted_while_writing_the_true_urdf(
    fit_inputs: Workspace, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_write = TemporaryOutput.write_bytes

    def write_bytes(self: TemporaryOutput, content: bytes) -> int:
        if self.path.name.startswith(".t.urdf"):  # the CSV is written, the true URDF not
            raise KeyboardInterrupt
        return real_write(self, content)

    monkeypatch.setattr(TemporaryOutput, "write_bytes", write_bytes)
    rc, err, _ = fit_inputs.run(
        ["simulate", "IN/r.urdf", "-o", "OUT/s.csv", "--true-urdf", "OUT/t.urdf"]
    )
    assert (rc, err) == (130, ["urdfcal: interrupted; no partial output was left"])
    assert os.listdir(fit_inputs.out) == []


def test_failed_report_leaves_nothing(
    fit_inputs: Workspace, monkeypatch: pytest.MonkeyPatch
) -> None:
    import urdfcal.output as output

    def bad_report(*args, **kwargs):
        raise TypeError("Object of type float32 is not JSON serializable")

    monkeypatch.setattr(output.json, "dumps", bad_report)
    fit_inputs.fails(FIT, "internal error: TypeError", status=1)


def test_prismatic_axis_of_non_unit_length(tmp_path: Path, capsys) -> None:
    text = (SAMPLES / "scara.urdf").read_text()
    start = text.index('name="joint_3"')
    axis = text.index("<axis", start)
    end = text.index("/>", axis)
    urdf = tmp_path / "r.urdf"
    urdf.write_text(text[:axis] + '<axis xyz="0 0 -2"' + text[end:])
    assert main(["show", str(urdf)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "of length 2" in err[0] and 'xyz="0 0 -1"' in err[0]
