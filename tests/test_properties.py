"""Property-based tests: random serial chains and randomly corrupted measurement files.

Random chains are written as URDF text (revolute, continuous and prismatic joints; random
unit axes, parallel and anti-parallel consecutive axes; fixed joints in between; a missing
``<axis>`` now and then; an optional side branch), then read back; the CPC round trip, the
noise-free closed form and the XML edit must be exact. Corrupted CSVs must never make the
CLI fail with a traceback or leave an output behind.
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from dataclasses import dataclass, replace
from functools import reduce
from pathlib import Path

import numpy as np
import pytest
import yourdfpy
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from lxml import etree

from urdfcal.cli import main
from urdfcal.identify.closed_form import identify_closed_form
from urdfcal.model.cpc import CpcModel, urdf_from_cpc
from urdfcal.robot.chain import load_chain
from urdfcal.robot.export import edit_urdf
from urdfcal.simulate.truth import perturb_robot, protocol_configs, random_configs

CHAIN_SETTINGS = settings(
    max_examples=int(os.environ.get("URDFCAL_CHAIN_EXAMPLES", 150)),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
CSV_SETTINGS = settings(
    max_examples=int(os.environ.get("URDFCAL_CSV_EXAMPLES", 300)),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


# --- random chains as URDF text -----------------------------------------------------------


@dataclass(frozen=True)
class RandomRobot:
    text: str
    n: int  # actuated joints on the chain base_link -> tool0


def _vector(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values)


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _origin(rng: np.random.Generator, rotate: bool = True) -> str:
    style = rng.integers(4) if rotate else 3
    xyz = _vector(rng.uniform(-0.4, 0.4, 3))
    rpy = _vector(rng.uniform(-np.pi, np.pi, 3))
    return [
        "",  # no <origin>: identity
        f'<origin xyz="{xyz}" rpy="{rpy}"/>',
        f'<origin rpy="{rpy}"/>',
        f'<origin xyz="{xyz}"/>',  # no rotation: keeps the axes of the two links parallel
    ][style]


@st.composite
def robots(draw) -> RandomRobot:
    n = draw(st.integers(1, 5))
    kinds = draw(
        st.lists(st.sampled_from(["revolute", "continuous", "prismatic"]), min_size=n, max_size=n)
    )
    # how each joint's axis relates to the previous one's
    relations = draw(
        st.lists(
            st.sampled_from(["random", "parallel", "antiparallel", "missing"]),
            min_size=n,
            max_size=n,
        )
    )
    fixed_between = draw(st.lists(st.integers(0, 2), min_size=n + 1, max_size=n + 1))
    branch = draw(st.sampled_from([None, "fixed", "revolute", "mimic", "floating"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))

    links = ["base_link"]
    joints: list[str] = []
    counter = iter(range(1000))

    def new_link() -> str:
        name = f"link_{next(counter)}"
        links.append(name)
        return name

    def fixed(parent: str, child: str) -> str:
        return (
            f'<joint name="fixed_{child}" type="fixed"><parent link="{parent}"/>'
            f'<child link="{child}"/>{_origin(rng)}</joint>'
        )

    parent = "base_link"
    previous_axis = np.array([1.0, 0.0, 0.0])
    for i in range(n):
        for _ in range(fixed_between[i]):
            child = new_link()
            joints.append(fixed(parent, child))
            parent = child
        relation = relations[i] if i else "random"
        if relation == "parallel":
            axis = previous_axis
        elif relation == "antiparallel":
            axis = -previous_axis
        elif relation == "missing":
            axis = np.array([1.0, 0.0, 0.0])
        else:
            axis = _unit(rng)
        # a parallel relation holds in space only through origins without rotation
        keep = relation in ("parallel", "antiparallel") and fixed_between[i] == 0
        origin = _origin(rng, rotate=not keep)
        axis_xml = "" if relation == "missing" else f'<axis xyz="{_vector(axis)}"/>'
        if kinds[i] == "revolute":
            lo, hi = rng.uniform(-3.0, -0.5), rng.uniform(0.5, 3.0)
            limit = f'<limit lower="{lo!r}" upper="{hi!r}" effort="1" velocity="1"/>'
        elif kinds[i] == "prismatic":
            lo, hi = rng.uniform(-0.2, 0.0), rng.uniform(0.1, 0.3)
            limit = f'<limit lower="{lo!r}" upper="{hi!r}" effort="1" velocity="1"/>'
        else:
            limit = '<limit effort="1" velocity="1"/>' if rng.integers(2) else ""
        child = new_link()
        joints.append(
            f'<joint name="j{i + 1}" type="{kinds[i]}">\n    <parent link="{parent}"/>'
            f'<child link="{child}"/>\n    {origin}{axis_xml}{limit}\n'
            '    <dynamics damping="0.1"/></joint>'
        )
        if branch is not None and i == 0:
            side = new_link()
            moving = '<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
            extra = {
                "fixed": "",
                "revolute": moving,
                "mimic": moving + '<mimic joint="j1" multiplier="2"/>',
                "floating": "",
            }[branch]
            kind = "revolute" if branch == "mimic" else branch
            joints.append(
                f'<joint name="side" type="{kind}"><parent link="{child}"/><child link="{side}"/>'
                f"{_origin(rng)}{extra}</joint>"
            )
        previous_axis = axis
        parent = child
    for k in range(fixed_between[n]):
        child = "tool0" if k == fixed_between[n] - 1 else new_link()
        if child == "tool0":
            links.append(child)
        joints.append(fixed(parent, child))
        parent = child
    if fixed_between[n] == 0:  # the tip link is the last joint's child: rename it
        links[links.index(parent)] = "tool0"
        joints = [j.replace(f'"{parent}"', '"tool0"') for j in joints]
    body = "\n  ".join(
        f'<link name="{name}"><visual><origin xyz="0.01 0.02 0.03" rpy="0.1 0 0"/>'
        '<geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>'
        for name in links
    )
    text = (
        '<?xml version="1.0"?>\n<!-- a random robot -->\n<robot name="random">\n  '
        + body
        + "\n  "
        + "\n  ".join(joints)
        + "\n  <gazebo><plugin name='p'/></gazebo>\n</robot>\n"
    )
    return RandomRobot(text, n)


def _load(text: str, folder: str):
    path = Path(folder) / "robot.urdf"
    path.write_text(text)
    return path, load_chain(path, base="base_link", tip="tool0")


def _yourdfpy_fk(path: Path, chain, q: np.ndarray) -> np.ndarray:
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False)
    out = []
    for row in q:
        urdf.update_cfg(dict(zip(chain.names, row, strict=True)))
        out.append(urdf.get_transform("tool0", "base_link"))
    return np.array(out)


def _rebuilt(chain, exported):
    """The chain with the exported origins and axes put in."""
    joints = tuple(
        replace(
            j,
            parent_T_joint=exported.origins.get(j.name, j.parent_T_joint),
            axis=exported.axes.get(j.name, j.axis),
        )
        for j in chain.joints
    )
    tool_origins = tuple(
        exported.origins.get(n, o)
        for n, o in zip(chain.tool_joints, chain.tool_origins, strict=True)
    )
    tool = reduce(np.matmul, tool_origins, np.eye(4))
    return replace(chain, joints=joints, tool=tool, tool_origins=tool_origins)


@pytest.mark.slow
@CHAIN_SETTINGS
@given(robot=robots(), seed=st.integers(0, 2**32 - 1))
def test_random_chain_cpc_round_trip_is_exact(robot: RandomRobot, seed: int) -> None:
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as folder:
        path, chain = _load(robot.text, folder)
        assert chain.n == robot.n
        q = random_configs(chain, 12, rng, margin=0.0)
        expected = _yourdfpy_fk(path, chain, q)
    model = CpcModel.from_chain(chain)
    np.testing.assert_allclose(chain.fk(q), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.fk(q), expected, rtol=0, atol=1e-12)

    truth = perturb_robot(chain, rng, offset_mm=5.0, angle_deg=2.0)
    perturbed = CpcModel.from_chain(truth.chain, truth.world_T_base)
    exported = urdf_from_cpc(perturbed, chain)
    rebuilt = _rebuilt(chain, exported)
    np.testing.assert_allclose(
        exported.world_T_base @ rebuilt.fk(q), perturbed.fk(q), rtol=0, atol=1e-12
    )


@CHAIN_SETTINGS
@given(robot=robots(), seed=st.integers(0, 2**32 - 1))
def test_random_chain_noise_free_closed_form_is_exact(robot: RandomRobot, seed: int) -> None:
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as folder:
        _, chain = _load(robot.text, folder)
    truth = perturb_robot(chain, rng, offset_mm=5.0, angle_deg=2.0)
    q = protocol_configs(chain, 7, rng)
    poses = truth.world_T_base @ truth.chain.fk(q)
    result = identify_closed_form(CpcModel.from_chain(chain), q, poses)
    held_out = random_configs(chain, 50, rng)
    expected = truth.world_T_base @ truth.chain.fk(held_out)
    got = result.model.fk(held_out)
    np.testing.assert_allclose(got[:, :3, 3], expected[:, :3, 3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got[:, :3, :3], expected[:, :3, :3], rtol=0, atol=1e-9)


def _strip_edited(root: etree._Element, names: set[str], axes: set[str]) -> None:
    """Remove the attributes an edit may change (and elements it may have created)."""
    for joint in root.iter("joint"):
        if joint.getparent() is not root:
            continue
        name = joint.get("name")
        for tag, attributes, edited in (
            ("origin", ("xyz", "rpy"), names),
            ("axis", ("xyz",), axes),
        ):
            element = joint.find(tag)
            if element is None or name not in edited:
                continue
            for attribute in attributes:
                element.attrib.pop(attribute, None)
            if not element.attrib and len(element) == 0:
                joint.remove(element)


@pytest.mark.slow
@CHAIN_SETTINGS
@given(robot=robots(), seed=st.integers(0, 2**32 - 1))
def test_random_chain_export_changes_only_origins_and_axes(robot: RandomRobot, seed: int) -> None:
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as folder:
        path, chain = _load(robot.text, folder)
        truth = perturb_robot(chain, rng, offset_mm=5.0, angle_deg=2.0)
        exported = urdf_from_cpc(CpcModel.from_chain(truth.chain, truth.world_T_base), chain)
        source = robot.text.encode()
        edited = edit_urdf(source, origins=exported.origins, axes=exported.axes)
        out = Path(folder) / "edited.urdf"
        out.write_bytes(edited)
        # the written file is the model
        reread = load_chain(out, base="base_link", tip="tool0")
        q = random_configs(chain, 8, rng)
        np.testing.assert_allclose(
            exported.world_T_base @ reread.fk(q),
            CpcModel.from_chain(truth.chain, truth.world_T_base).fk(q),
            rtol=0,
            atol=1e-12,
        )
    parser = etree.XMLParser(remove_blank_text=True)
    before, after = etree.fromstring(source, parser), etree.fromstring(edited, parser)
    for tree in (before, after):
        _strip_edited(tree, set(exported.origins), set(exported.axes))
    assert etree.tostring(before, method="c14n") == etree.tostring(after, method="c14n")


# --- randomly corrupted measurement files ---------------------------------------------------

ARM = """<?xml version="1.0"?>
<robot name="r3">
  <link name="base_link"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tool0"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="l1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0.1 0" rpy="1.5707963 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j3" type="prismatic"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.3" effort="1" velocity="1"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l3"/><child link="tool0"/>
    <origin xyz="0.2 0.01 0.02" rpy="0.1 0.2 0.3"/></joint>
</robot>
"""


def _run(args: list[str]) -> tuple[int, list[str]]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main(args)
    return rc, err.getvalue().splitlines()


_VALID: dict[str, bytes] = {}


def _valid_csv() -> bytes:
    """A simulated CSV of ARM (the paper's protocol, 4 poses per joint, 3 test rows)."""
    if not _VALID:
        with tempfile.TemporaryDirectory() as folder:
            urdf, csv = Path(folder) / "r.urdf", Path(folder) / "d.csv"
            urdf.write_text(ARM)
            args = ["simulate", str(urdf), "-o", str(csv), "--per-joint", "4", "--test", "3"]
            assert _run([*args, "--noise-mm", "0.01", "--noise-deg", "0.01"]) == (0, [])
            _VALID["csv"] = csv.read_bytes()
    return _VALID["csv"]


GARBAGE = st.sampled_from(
    [
        b"",
        b",",
        b";",
        b"\t",
        b'"',
        b"#",
        b"\n",
        b"\r\n",
        b"\x00",
        b"\xff\xfe",
        b"\xef\xbb\xbf",
        b"nan",
        b"inf",
        b"-",
        b"1e999",
        b"abc",
        b"0,5",
        b"\xe9",
        b" ",
        b"1.5",
        b"j1",
        b"qw",
        b"x",
        b"split",
        b"test",
        b"train",
        b",,,",
        b"1;2;3",
    ]
)


@st.composite
def corruptions(draw, data: bytes) -> bytes:
    """`data` with 1-4 random edits of bytes, cells or lines."""
    for _ in range(draw(st.integers(1, 4))):
        lines = data.split(b"\n")
        kind = draw(
            st.sampled_from(
                [
                    "delete bytes",
                    "insert",
                    "truncate",
                    "delete line",
                    "duplicate line",
                    "swap lines",
                    "swap delimiters",
                    "replace cell",
                    "delete cell",
                    "blank line",
                ]
            )
        )
        if kind in ("delete bytes", "insert", "truncate"):
            at = draw(st.integers(0, len(data)))
            if kind == "delete bytes":
                data = data[:at] + data[at + draw(st.integers(1, 40)) :]
            elif kind == "insert":
                data = data[:at] + draw(GARBAGE | st.binary(max_size=6)) + data[at:]
            else:
                data = data[:at]
            continue
        k = draw(st.integers(0, max(len(lines) - 1, 0)))
        if kind == "delete line":
            del lines[k]
        elif kind == "duplicate line":
            lines.insert(k, lines[k])
        elif kind == "swap lines":
            j = draw(st.integers(0, max(len(lines) - 1, 0)))
            lines[k], lines[j] = lines[j], lines[k]
        elif kind == "swap delimiters":
            new = draw(st.sampled_from([b";", b"\t", b" ", b"|"]))
            if draw(st.booleans()):
                lines = [line.replace(b",", new) for line in lines]
            else:
                lines[k] = lines[k].replace(b",", new)
        elif kind == "blank line":
            lines.insert(k, draw(st.sampled_from([b"", b"  ", b",,,,", b"# note"])))
        else:
            cells = lines[k].split(b",")
            c = draw(st.integers(0, len(cells) - 1))
            if kind == "delete cell":
                del cells[c]
            else:
                cells[c] = draw(
                    GARBAGE | st.binary(max_size=4) | st.floats().map(lambda v: repr(v).encode())
                )
            lines[k] = b",".join(cells)
        data = b"\n".join(lines)
    return data


@pytest.mark.slow
@CSV_SETTINGS
@given(st.data())
def test_corrupted_csv_never_gives_a_traceback_or_a_partial_output(data) -> None:
    corrupted = data.draw(corruptions(_valid_csv()))
    command = data.draw(
        st.sampled_from(["fit auto", "fit closed-form", "fit refine", "check", "simulate"])
    )
    with tempfile.TemporaryDirectory() as folder:
        inputs, out = Path(folder) / "in", Path(folder) / "out"
        inputs.mkdir()
        out.mkdir()
        urdf, csv = inputs / "r.urdf", inputs / "d.csv"
        urdf.write_text(ARM)
        csv.write_bytes(corrupted)
        args, outputs = {
            "fit": (
                ["fit", urdf, csv, "-o", out / "o.urdf", "--report", out / "r.json"],
                ["o.urdf", "r.json"],
            ),
            "check": (["check", urdf, csv, "--rows", out / "rows.csv"], ["rows.csv"]),
            "simulate": (
                ["simulate", urdf, "--poses", csv, "-o", out / "s.csv", "--test", "2"],
                ["s.csv"],
            ),
        }[command.split()[0]]
        method = ["--method", command.split()[1]] if command.startswith("fit") else []
        rc, err = _run([str(a) for a in args] + method)
        assert rc in (0, 2), err
        assert csv.read_bytes() == corrupted
        assert urdf.read_text() == ARM
        assert sorted(os.listdir(inputs)) == ["d.csv", "r.urdf"]
        if rc == 2:
            assert len(err) == 1 and err[0].startswith("urdfcal: error: "), err
            assert os.listdir(out) == []
        else:
            assert sorted(os.listdir(out)) == outputs
        event(f"{command.split()[0]}: exit status {rc}")
