"""xacro is code (issue 18): expanded only as ``*.xacro`` or with ``--xacro``, in a sandbox
that runs no Python beyond checked expressions, reads only the xacro's folder and the
``--package-dir`` folders, and is bounded in time and memory. Every payload here tries to
create a marker file; none may exist afterwards, and each refusal is one line. Collision
checks read the expanded document; meshes stay in their folders, within size limits, in
metres."""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import pytest
from conftest import ROOT, SAMPLES

from urdfcal.cli import main
from urdfcal.errors import UrdfError
from urdfcal.robot import xacro_sandbox
from urdfcal.robot.document import read_document

XACRO_NS = "http://www.ros.org/wiki/xacro"


def arm(x: str = "0.3", extra: str = "") -> str:
    """A 2R xacro arm whose j2 origin x is ``x`` (an expression or text), ``extra``
    elements before its links."""
    return (
        f'<robot name="arm" xmlns:xacro="{XACRO_NS}">{extra}'
        '<link name="base_link"/><link name="l1"/><link name="l2"/>'
        '<joint name="j1" type="revolute"><origin xyz="0 0 0.1"/><parent link="base_link"/>'
        '<child link="l1"/><axis xyz="0 0 1"/>'
        '<limit lower="-2" upper="2" effort="1" velocity="1"/></joint>'
        f'<joint name="j2" type="revolute"><origin xyz="{x} 0 0.2"/><parent link="l1"/>'
        '<child link="l2"/><axis xyz="0 1 0"/>'
        '<limit lower="-2" upper="2" effort="1" velocity="1"/></joint></robot>'
    )


def load(x: str = "0.3", extra: str = "") -> str:
    """``extra`` plus a property p holding ``xacro.load_yaml(x)``, j2's x taken from it."""
    return arm("${p}", extra + f'<xacro:property name="p" value="${{xacro.load_yaml(\'{x}\')}}"/>')


def expand(folder: Path, text: str, name: str = "arm.urdf.xacro", **kwargs) -> bytes:
    path = folder / name
    path.write_text(text)
    return read_document(path, **kwargs).data


def refused(folder: Path, text: str, pattern: str, **kwargs) -> str:
    with pytest.raises(UrdfError) as info:
        expand(folder, text, **kwargs)
    message = str(info.value)
    assert "\n" not in message and re.search(pattern, message), message
    return message


@pytest.fixture
def marker(tmp_path):
    """The marker file every payload tries to create; checked absent after the test."""
    path = tmp_path / "MARKER"
    yield path
    assert not path.exists(), "a payload ran code"


CODE_PAYLOADS = {
    "python.vars/type": (
        "${python.vars(python.type('x', (), dict()))}",
        r"python\.\* is not allowed",
    ),
    "builtins via python.*": ("${python.getattr(1, 'real')}", r"python\.\* is not allowed"),
    "dunder class walk": (
        "${[c for c in (1).__class__.__base__.__subclasses__() if c.__name__ == 'Popen']}",
        r"the name '__\w+__' is not allowed",
    ),
    "generator frame": (
        "${[g for g in (y for y in [1]).gi_frame.f_back.f_globals['os'].system('touch M')]}",
        r"the name '(gi_frame|f_back|f_globals)' is not allowed",
    ),
    "format string attribute": ("${'{0.real.__class__}'.format(1)}", "is not allowed|invalid"),
    "str.format": ("${str.format('%s', 1)}", r"'format' is not allowed"),
    "lambda": ("${(lambda: 1)()}", "Lambda is not allowed"),
    "type via mro": ("${str.mro()}", r"'mro' is not allowed"),
    "$(eval) builtins": ("$(eval open)", "'open' is not defined|not allowed"),
}


@pytest.mark.parametrize("name", CODE_PAYLOADS)
def test_expressions_run_no_python(tmp_path, marker, name) -> None:
    expression, pattern = CODE_PAYLOADS[name]
    expression = expression.replace("touch M", f"touch {marker}")
    refused(tmp_path, arm(expression), r"arm\.urdf\.xacro: xacro cannot expand it \(.*" + pattern)


def test_documented_xacro_still_works(tmp_path) -> None:
    """Arithmetic, math, properties, macros, comprehensions, load_yaml with unit tags and
    $(arg): the expansion holds the values xacro's documentation gives."""
    (tmp_path / "cal.yaml").write_text("a: !degrees 90\nb: !millimeters 250\nc: [1, 2, 3]\n")
    extra = (
        "<xacro:arg name='s' default='2'/>"
        "<xacro:property name='cal' value=\"${xacro.load_yaml('cal.yaml')}\"/>"
        "<xacro:property name='k' value='${len([v for v in cal.c]) * max(cal.c) * int($(arg s))}'/>"
    )
    data = expand(tmp_path, arm("${cal.b + cal['a'] / pi + k + 2**3 - radians(180) / pi}", extra))
    x = 0.25 + 0.5 + 18 + 8 - 1
    assert f'xyz="{x} 0 0.2"'.encode() in data, data


YAML_PAYLOADS = {
    "!!python/object/apply": "x: !!python/object/apply:os.system ['touch M']\n",
    "!!python/name": "x: !!python/name:os.system\n",
    "!degrees code": "x: !degrees __import__('os').system('touch M')\n",
    "!degrees python.*": "x: !degrees python.eval(\"__import__('os').system('touch M')\")\n",
    "!meters walk": "x: !meters (1).__class__.__mro__\n",
}


@pytest.mark.parametrize("name", YAML_PAYLOADS)
def test_yaml_runs_no_code(tmp_path, marker, name) -> None:
    (tmp_path / "p.yaml").write_text(YAML_PAYLOADS[name].replace("touch M", f"touch {marker}"))
    refused(
        tmp_path, load("p.yaml"), r"xacro cannot expand it \(.*(not allowed|could not determine)"
    )


def test_reads_stay_in_the_xacro_folder_and_the_packages(tmp_path) -> None:
    """load_yaml, includes and $(find) read only the xacro's folder and the --package-dir
    folders: an absolute path, a `..`, a symbolic link out and a package path that climbs
    out are refused; $(env) needs --xacro-env; entities are refused in included files."""
    robot, outside, package = tmp_path / "robot", tmp_path / "outside", tmp_path / "pkg"
    for folder in (robot, outside, package / "urdf"):
        folder.mkdir(parents=True)
    (outside / "secret.yaml").write_text("x: 0.7\n")
    (outside / "part.xacro").write_text(f'<robot xmlns:xacro="{XACRO_NS}"/>')
    (robot / "link.yaml").symlink_to(outside / "secret.yaml")
    (package / "urdf" / "ok.yaml").write_text("x: 0.4\n")
    where = r"is outside the xacro file's folder and the --package-dir folders"
    packages = {"pkg": package}
    for path in (
        str(outside / "secret.yaml"),
        "../outside/secret.yaml",
        "link.yaml",
        "/etc/passwd",
    ):
        refused(robot, load(path).replace("${p}", "${p.x}"), where, packages=packages)
    escape = "$(find pkg)/../outside/secret.yaml"
    refused(robot, load(escape).replace("${p}", "${p.x}"), where, packages=packages)
    data = expand(
        robot, load("$(find pkg)/urdf/ok.yaml").replace("${p}", "${p.x}"), packages=packages
    )
    assert b'xyz="0.4 0 0.2"' in data
    include = f"<xacro:include filename='{outside / 'part.xacro'}'/>"
    refused(robot, arm(extra=include), "xacro:include: .*" + where)
    refused(robot, arm("$(find nothere)"), r"package 'nothere' is unknown; pass --package-dir")
    # entities in an included file
    (robot / "ent.xacro").write_text(
        '<!DOCTYPE r [<!ENTITY e "0.5">]><robot xmlns:xacro="' + XACRO_NS + '">&e;</robot>'
    )
    refused(
        robot, arm(extra="<xacro:include filename='ent.xacro'/>"), "declares the XML entities e"
    )
    # environment variables
    os.environ["URDFCAL_TEST_X"] = "0.6"
    try:
        refused(
            robot, arm("$(env URDFCAL_TEST_X)"), r"\$\(env \.\.\.\).* are off; pass --xacro-env"
        )
        refused(robot, arm("$(optenv URDFCAL_TEST_X 1)"), "pass --xacro-env")
        assert b'xyz="0.6 0 0.2"' in expand(robot, arm("$(env URDFCAL_TEST_X)"), xacro_env=True)
    finally:
        del os.environ["URDFCAL_TEST_X"]


BOMBS = {
    "YAML alias bomb": (
        "a: &a [x, x, x, x, x, x, x, x, x, x]\n"
        + "".join(
            f"{c}: &{c} [{', '.join([f'*{p}'] * 10)}]\n" for p, c in zip("abcdefgh", "bcdefghi")
        )
        + "x: 0.1\n",
        None,
        r"more than 1,000,000 values with its aliases expanded",
    ),
    "2^40 macros": (
        None,
        "".join(
            f"<xacro:macro name='m{i}'><xacro:m{i + 1}/><xacro:m{i + 1}/></xacro:macro>"
            for i in range(40)
        )
        + "<xacro:macro name='m40'><link name='x${1}'/></xacro:macro><xacro:m0/>",
        r"needed more than \d+ s of CPU|took more than|needed more than \d+ MB",
    ),
    "10**(10**8)": (None, None, r"10 \*\* 100000000 has more than 100,000 bits"),
    "huge string": (None, None, r"needed more than \d+ MB of memory"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", BOMBS)
def test_bombs_are_bounded(tmp_path, name, monkeypatch) -> None:
    """Each bomb stops with one line within the limits (the macro bomb with a CPU limit of
    1 s instead of 3 s, to keep the test quick)."""
    yaml_text, extra, pattern = BOMBS[name]
    monkeypatch.setattr(xacro_sandbox, "CPU_S", 1)
    if yaml_text is not None:
        (tmp_path / "bomb.yaml").write_text(yaml_text)
        text = load("bomb.yaml").replace("${p}", "${p.x}")
    elif extra is not None:
        text = arm(extra=extra)
    else:
        text = arm("${10**(10**8)}" if name == "10**(10**8)" else "${len('ab' * 2**31)}")
    start = time.monotonic()
    refused(tmp_path, text, pattern)
    assert time.monotonic() - start < xacro_sandbox.WALL_S


@pytest.mark.slow
def test_output_and_wall_clock_are_bounded(tmp_path, monkeypatch) -> None:
    """An expansion larger than the URDF size limit (here lowered to 4 kB) is refused; an
    expansion still running at the wall-clock limit (here 0.5 s) is stopped."""
    from urdfcal.robot import document

    many = (
        "".join(
            f"<xacro:macro name='m{i}'><xacro:m{i + 1}/><xacro:m{i + 1}/></xacro:macro>"
            for i in range(8)
        )
        + "<xacro:macro name='m8'><link name='x'/></xacro:macro><xacro:m0/>"
    )
    monkeypatch.setattr(document, "MAX_BYTES", 4000)
    refused(tmp_path, arm(extra=many), r"xacro expansion is larger than 0\.0038\d* MB")
    monkeypatch.undo()
    monkeypatch.setattr(xacro_sandbox, "WALL_S", 0.5)
    refused(tmp_path, arm(extra=BOMBS["2^40 macros"][1]), r"took more than 0\.5 s, the most")


def test_cli_refusals_are_one_line_and_write_nothing(tmp_path, marker, capsys) -> None:
    """A payload in an included file, through every command that reads a URDF."""
    (tmp_path / "part.xacro").write_text(
        f'<robot xmlns:xacro="{XACRO_NS}"><xacro:property name="x" '
        'value="${python.vars(1)}"/></robot>'
    )
    source = tmp_path / "arm.xacro"
    source.write_text(arm("${x}", "<xacro:include filename='part.xacro'/>"))
    data = tmp_path / "data.csv"
    data.write_text("j1,j2,x,y,z\n0,0,0,0,0\n")
    out, urdf = tmp_path / "out.csv", tmp_path / "out.urdf"
    for args in (
        ["show", str(source)],
        ["simulate", str(source), "-o", str(out), "--true-urdf", str(urdf)],
        ["plan", str(source), "-o", str(out), "--random", "5"],
        ["fit", str(source), str(data), "-o", str(urdf)],
        ["check", str(source), str(data)],
        ["diff", str(source), str(source)],
    ):
        capsys.readouterr()
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "python.* is not allowed" in err, err
    assert not out.exists() and not urdf.exists()


# --- one document everywhere: collision geometry and meshes ------------------------------


def test_plan_avoids_macro_made_collision_geometry(tmp_path, capsys) -> None:
    """arm6_collision as a xacro whose <collision> elements are all made by a macro: the
    planned poses are free under fcl run directly on the expanded URDF (the collision model
    reads the expansion, not the file)."""
    from lxml import etree
    from test_collision import Independent

    from urdfcal.data.joint_table import read_configurations
    from urdfcal.robot.chain import load_chain

    root = etree.parse(str(SAMPLES / "arm6_collision.urdf")).getroot()
    robot = etree.Element("robot", root.attrib, nsmap={"xacro": XACRO_NS})
    macro = etree.fromstring(
        f'<xacro:macro xmlns:xacro="{XACRO_NS}" name="shape" params="xyz rpy *geometry">'
        '<collision><origin xyz="${xyz}" rpy="${rpy}"/><xacro:insert_block name="geometry"/>'
        "</collision></xacro:macro>"
    )
    robot.append(macro)
    robot.extend(root)
    made = 0
    for collision in list(robot.iter("collision")):
        if collision.getparent().tag != "link":
            continue
        origin = collision.find("origin")
        call = etree.Element(f"{{{XACRO_NS}}}shape", xyz=origin.get("xyz"), rpy=origin.get("rpy"))
        call.append(collision.find("geometry"))
        collision.getparent().replace(collision, call)
        made += 1
    assert made >= 8
    source = tmp_path / "arm6.urdf.xacro"
    source.write_bytes(etree.tostring(robot))
    expanded = tmp_path / "expanded.urdf"
    expanded.write_bytes(read_document(source).data)
    chain = load_chain(expanded)
    check = Independent(expanded, "base_link", chain.names)
    out = tmp_path / "poses.csv"
    args = ["plan", str(source), "-o", str(out), "--avoid-collisions", "--floor", "0"]
    capsys.readouterr()
    status = main([*args, "--random", "12", "--candidates", "60", "--seed", "3"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert "collision check: 8 links with geometry" in captured.out
    q = read_configurations(out, chain.joints)
    assert len(q) == 12
    for row in q:
        assert not check.hits(row, floor=0.0, on_floor={"base_link"})


MESH_ARM = (
    '<robot name="m"><link name="base_link"><collision><geometry><box size="0.2 0.2 0.1"/>'
    '</geometry></collision></link><link name="l1"><collision><origin xyz="0 0 0.3"/>'
    "<geometry>{geometry}</geometry></collision></link>"
    '<joint name="j1" type="revolute"><origin xyz="0 0 0.1"/><parent link="base_link"/>'
    '<child link="l1"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" '
    'velocity="1"/></joint><link name="l2"/><joint name="j2" type="revolute">'
    '<origin xyz="0 0 0.5"/><parent link="l1"/><child link="l2"/><axis xyz="0 1 0"/>'
    '<limit lower="-2" upper="2" effort="1" velocity="1"/></joint></robot>'
)


def _check(tmp_path: Path, capsys, geometry: str, *flags: str) -> tuple[int, str]:
    """``plan --check`` of MESH_ARM with link l1's ``geometry``: (status, stderr)."""
    urdf = tmp_path / "robot" / "m.urdf"
    urdf.write_text(MESH_ARM.format(geometry=geometry))
    poses = tmp_path / "q.csv"
    poses.write_text("j1,j2\n0,0\n")
    capsys.readouterr()
    status = main(["plan", str(urdf), "--check", str(poses), *flags])
    return status, capsys.readouterr().err


@pytest.fixture
def robot_folder(tmp_path) -> Path:
    import trimesh

    folder = tmp_path / "robot"
    (folder / "meshes").mkdir(parents=True)
    trimesh.creation.box(extents=(0.1, 0.1, 0.4)).export(folder / "meshes" / "link.stl")
    trimesh.creation.box(extents=(100, 100, 400)).export(folder / "meshes" / "link_mm.stl")
    flat = trimesh.Trimesh(
        [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]]
    )
    flat.export(folder / "meshes" / "flat.stl")
    (tmp_path / "outside.stl").write_bytes((folder / "meshes" / "link.stl").read_bytes())
    (folder / "meshes" / "out.stl").symlink_to(tmp_path / "outside.stl")
    return folder


MESH_CASES = {
    "package path climbing out": (
        '<mesh filename="package://m/../../outside.stl"/>',
        r"package://m/\.\./\.\./outside\.stl resolves to .*outside\.stl, outside .*robot",
    ),
    "relative path climbing out": ('<mesh filename="../outside.stl"/>', r"resolves to .*, outside"),
    "symbolic link out": (
        '<mesh filename="meshes/out.stl"/>',
        r"resolves to .*outside\.stl, outside",
    ),
    "mesh in mm": (
        '<mesh filename="package://m/meshes/link_mm.stl"/>',
        r"link 'l1': its collision geometry spans 42\d\.?\d* m, \d+ times the sum of all joint "
        r"offsets \(0\.6 m\): is the mesh in mm\?",
    ),
    "degenerate mesh": (
        '<mesh filename="meshes/flat.stl"/>',
        r"link 'l1': a collision shape is degenerate",
    ),
    "NaN scale": (
        '<mesh filename="meshes/link.stl" scale="nan nan nan"/>',
        r"has scale nan nan nan",
    ),
    "box with two numbers": (
        '<box size="0.1 0.2"/>',
        r"collision box size is 0\.1 0\.2; expected 3 finite",
    ),
    "zero cylinder": (
        '<cylinder radius="0" length="0.2"/>',
        r"collision cylinder radius is 0; expected 1",
    ),
    "not a mesh format": (
        '<mesh filename="m.urdf"/>',
        r"\.urdf is not a mesh format urdfcal reads",
    ),
}


@pytest.mark.parametrize("name", MESH_CASES)
def test_mesh_refusals_are_one_line(tmp_path, capsys, robot_folder, name) -> None:
    geometry, pattern = MESH_CASES[name]
    status, err = _check(tmp_path, capsys, geometry, "--package-dir", f"m={robot_folder}")
    assert status == 2 and err.count("\n") == 1 and re.search(pattern, err), err


def test_mesh_limits_are_checked_before_reading(tmp_path, capsys, robot_folder) -> None:
    """A zip mesh that inflates beyond the limit and a 5M-triangle STL (sparse: 250 MB) are
    refused from their headers, fast; the proper mesh is read."""
    import zipfile

    from urdfcal.design.meshes import MAX_MESH_BYTES

    with zipfile.ZipFile(robot_folder / "bomb.zip", "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("link.stl", b"\0" * (MAX_MESH_BYTES + 2**20))
    assert (robot_folder / "bomb.zip").stat().st_size < 2**20
    big = robot_folder / "big.stl"
    with open(big, "wb") as file:
        file.write(b"\0" * 80 + (5_000_000).to_bytes(4, "little"))
        file.truncate(84 + 50 * 5_000_000)
    start = time.monotonic()
    status, err = _check(tmp_path, capsys, '<mesh filename="bomb.zip"/>')
    assert status == 2 and re.search(r"bomb\.zip: inflates to 53,477,376 bytes in 1 files", err), (
        err
    )
    status, err = _check(tmp_path, capsys, '<mesh filename="big.stl"/>')
    assert status == 2 and err.count("\n") == 1 and "big.stl: is larger than 50 MB" in err, err
    assert time.monotonic() - start < 10.0
    status, err = _check(tmp_path, capsys, '<mesh filename="meshes/link.stl"/>')
    assert status == 0, err


# --- README's whole loop, step 5, as printed ---------------------------------------------


def _readme_steps() -> dict[int, list[list[str]]]:
    """The commands of README's "whole loop" block by step number, each split as the shell
    would (continuation lines joined)."""
    import shlex

    section = (ROOT / "README.md").read_text().split("## The whole loop")[1].split("\n## ")[0]
    block = section.split("```sh\n")[1].split("```")[0].replace("\\\n", " ")
    steps: dict[int, list[list[str]]] = {}
    step = 0
    for line in block.splitlines():
        mark = re.match(r"\s*# (\d)\. ", line)
        if mark:
            step = int(mark.group(1))
        elif line.strip() and not line.lstrip().startswith("#"):
            steps.setdefault(step, []).append(shlex.split(line))
    return steps


def test_readme_whole_loop_step_5_runs_as_printed(tmp_path, monkeypatch, capsys) -> None:
    """Steps 4 and 5 of README's whole loop, exactly as printed (relative paths, from a copy
    of the repository root), on simulated stops: the xacro package's own command expands the
    xacro that loads the overlay into the calibrated kinematics. The commands are the ones
    scripts/calibration_loop.py runs."""
    import importlib.util
    import shutil
    import subprocess
    import sys

    import numpy as np

    from urdfcal.robot.chain import load_chain

    spec = importlib.util.spec_from_file_location("loop", ROOT / "scripts" / "calibration_loop.py")
    loop = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(loop)
    steps = _readme_steps()
    out = "build/loop"
    assert [" ".join(c) for c in steps[4]] == [loop.COMMANDS["fit"].format(out=out)]
    printed = [" ".join(c) for c in steps[5]]
    assert printed == [
        loop.COMMANDS["check"].format(out=out),
        loop.COMMANDS["xacro"].format(out=out) + f" > {out}/puma560_from_xacro.urdf",
        loop.COMMANDS["diff"].format(out=out),
    ]
    (tmp_path / "sample_robots").mkdir()
    shutil.copy(ROOT / loop.URDF, tmp_path / loop.URDF)
    (tmp_path / out).mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    simulate = f"simulate {loop.URDF} -o {out}/data.csv --random 30 --test 8 --noise-mm 0.01"
    assert main(simulate.split()) == 0
    for command in steps[4]:
        assert main(command[1:]) == 0, capsys.readouterr().err
    loop.write_xacro(Path(out))
    for command in steps[5]:
        if command[0] == "urdfcal":
            assert main(command[1:]) == 0, capsys.readouterr().err
            continue
        assert command[0] == "xacro" and command[-2] == ">"
        with open(command[-1], "wb") as urdf:
            xacro = Path(sys.executable).with_name("xacro")
            run = subprocess.run([str(xacro), *command[1:-2]], stdout=urdf, stderr=subprocess.PIPE)
        assert run.returncode == 0, run.stderr.decode()
    calibrated = load_chain(f"{out}/puma560_calibrated.urdf")
    deployed = load_chain(f"{out}/puma560_from_xacro.urdf")
    q = np.random.default_rng(0).uniform(-1.0, 1.0, (20, calibrated.n))
    assert np.allclose(deployed.fk(q), calibrated.fk(q), rtol=0.0, atol=1e-12)
    nominal = load_chain(loop.URDF)
    assert not np.allclose(nominal.fk(q), calibrated.fk(q), rtol=0.0, atol=1e-6)
