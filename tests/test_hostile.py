"""Hostile and degenerate input files (issue 12) and xacro input: every command gives
exit 0 or one line and exit 2, never exit 1; no temporary file survives a signal; a
symlinked output's target is never written. Every file is generated here."""

from __future__ import annotations

import contextlib
import json
import os
import re
import resource
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from urdfcal.cli import main
from urdfcal.data import cells
from urdfcal.data import csv_text as measurements
from urdfcal.errors import OutputError, UrdfError
from urdfcal.output import atomic_output, atomic_write_text
from urdfcal.report import compare
from urdfcal.robot import document as urdf_document
from urdfcal.robot.chain import load_chain
from urdfcal.robot.torch_fk import MAX_TORCH_LINKS, torch_chain

ROOT = Path(__file__).resolve().parents[1]
AXES = ("0 0 1", "0 1 0", "0 1 0", "0 0 1")


def arm(
    *,
    names: tuple[str, ...] = ("j1", "j2", "j3", "j4"),
    j2: str = '<origin xyz="0 0.1 0.3" rpy="0 0 0"/>',
    limits: str = 'lower="-2" upper="2"',
    head: str = "",
    extra: str = "",
) -> str:
    """A 4R arm base_link -> tool0; ``j2``: the body of joint j2 before its <parent>,
    ``limits``: j2's limit attributes, ``head``: text before <robot>, ``extra``: elements
    appended inside <robot>."""
    parts = [f'{head}<robot name="arm">', '<link name="base_link"/>']
    for i, (name, axis) in enumerate(zip(names, AXES, strict=True), start=1):
        parent = "base_link" if i == 1 else f"l{i - 1}"
        origin = j2 if i == 2 else f'<origin xyz="0.05 0 {0.1 * i:g}" rpy="0 0.1 0"/>'
        limit = limits if i == 2 else 'lower="-2.5" upper="2.5"'
        parts += [
            f'<link name="l{i}"/>',
            f'<joint name="{name}" type="revolute">{origin}<parent link="{parent}"/>'
            f'<child link="l{i}"/><axis xyz="{axis}"/>'
            f'<limit {limit} effort="1" velocity="1"/></joint>',
        ]
    parts += [
        '<link name="tool0"/>',
        '<joint name="tool_joint" type="fixed"><origin xyz="0 0 0.1"/><parent link="l4"/>'
        '<child link="tool0"/></joint>',
        extra,
        "</robot>",
    ]
    return "\n".join(parts) + "\n"


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> dict[str, Path]:
    """A clean arm and noise-free data measured on it (with random poses)."""
    folder = tmp_path_factory.mktemp("clean")
    urdf, data = folder / "arm.urdf", folder / "data.csv"
    urdf.write_text(arm())
    args = ["simulate", str(urdf), "-o", str(data), "--random", "40", "--test", "8"]
    assert main([*args, "--noise-mm", "0", "--noise-deg", "0"]) == 0
    return {"urdf": urdf, "data": data, "folder": folder}


def commands(urdf: Path, clean: dict[str, Path], out: Path) -> dict[str, list[str]]:
    """Every command on ``urdf`` (fit and check with the clean data)."""
    u, d = str(urdf), str(clean["data"])
    return {
        "show": ["show", u],
        "plan": ["plan", u, "-o", str(out / "poses.csv"), "--per-joint", "3"],
        "simulate": ["simulate", u, "-o", str(out / "sim.csv"), "--random", "30"],
        "fit": ["fit", u, d, "-o", str(out / "cal.urdf"), "--quiet"],
        "check": ["check", u, d],
        "diff": ["diff", u, str(clean["urdf"]), "--samples", "5"],
    }


def run_cli(args: list[str], capsys) -> tuple[int, str]:
    capsys.readouterr()
    status = main(args)
    return status, capsys.readouterr().err


def assert_refused(args: list[str], capsys, pattern: str) -> None:
    status, err = run_cli(args, capsys)
    assert status == 2, err
    assert err.count("\n") == 1 and err.startswith("urdfcal: error: "), err
    assert re.search(pattern, err), err


# --- 1. one document: entities refused, numbers checked on what every reader sees -------

ENTITY_ORIGIN = "<!DOCTYPE robot [<!ENTITY o \"<origin xyz='0.43 0 0'/>\">]>\n"
HOSTILE = {
    "entity origin": (
        arm(head=ENTITY_ORIGIN, j2="&o;"),
        r"arm\.urdf: its DOCTYPE declares the XML entities o; .*write their text out",
    ),
    "entity inf": (
        arm(head='<!DOCTYPE robot [<!ENTITY v "inf">]>\n', j2='<origin xyz="&v; 0 0"/>'),
        "declares the XML entities v",
    ),
    "entity duplicate joint": (
        arm(
            head="<!DOCTYPE robot [<!ENTITY d \"<joint name='j1' type='fixed'/>\">]>\n",
            extra="&d;",
        ),
        "declares the XML entities d",
    ),
    "external entity": (
        arm(head='<!DOCTYPE robot [<!ENTITY e SYSTEM "file:///etc/hostname">]>\n', extra="&e;"),
        "declares the XML entities e",
    ),
    "entity of an external DTD": (
        arm(head='<!DOCTYPE robot SYSTEM "robot.dtd">\n', extra="&part;"),
        r"line \d+: the entity &part; is not defined in the file \(external DTDs are never read",
    ),
    "inf origin": (arm(j2='<origin xyz="inf 0 0"/>'), "joint 'j2' has <origin xyz=.*non-finite"),
    "huge origin": (arm(j2='<origin xyz="1e308 0 0"/>'), "joint 'j2' has <origin xyz=.*more than"),
    "huge rpy": (arm(j2='<origin rpy="0 1e308 0"/>'), "joint 'j2' has <origin rpy=.*more than"),
    "nan limit": (arm(limits='lower="nan" upper="2"'), "joint 'j2' has <limit lower=\"nan\">"),
    "huge limit": (arm(limits='lower="-1e308" upper="2"'), "joint 'j2' has <limit lower=.*more"),
    "duplicate joint": (arm(names=("j1", "j1", "j3", "j4")), "two joints are named 'j1'"),
    "duplicate link": (arm(extra='<link name="l2"/>'), "two links are named 'l2'"),
    "lower above upper": (arm(limits='lower="1" upper="-1"'), "joint 'j2' has <limit .*swap"),
}


@pytest.mark.parametrize("case", HOSTILE)
def test_hostile_urdf_refused_by_every_command(case, clean, tmp_path, capsys) -> None:
    text, pattern = HOSTILE[case]
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(text)
    for args in commands(urdf, clean, tmp_path).values():
        assert_refused(args, capsys, pattern)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm.urdf"]  # no output, no temp


def test_plain_doctype_and_character_references_are_fine(clean, tmp_path, capsys) -> None:
    """A DOCTYPE without entity declarations, predefined entities and character references
    are plain XML: accepted, and the written URDF keeps them byte for byte."""
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(arm(head="<!DOCTYPE robot>\n").replace('name="arm"', 'name="a&amp;&#66;"'))
    out = tmp_path / "cal.urdf"
    status, err = run_cli(["fit", str(urdf), str(clean["data"]), "-o", str(out)], capsys)
    assert status == 0, err
    written = out.read_text()
    assert written.startswith("<!DOCTYPE robot>") and 'name="a&amp;&#66;"' in written


# --- 0. xacro input ----------------------------------------------------------------------

MACRO = """<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="revolute" params="name parent child z axis">
    <link name="${child}"/>
    <joint name="${name}" type="revolute">
      <origin xyz="0.05 0 ${z}" rpy="0 0.1 0"/>
      <parent link="${parent}"/><child link="${child}"/><axis xyz="${axis}"/>
      <limit lower="-2.5" upper="2.5" effort="1" velocity="1"/>
    </joint>
  </xacro:macro>
</robot>
"""
XACRO = """<?xml version="1.0"?>
<robot name="arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="l2" default="0.3"/>
  <xacro:property name="l2" value="$(arg l2)"/>
  <xacro:include filename="$(find arm_description)/urdf/macro.xacro"/>
  <link name="base_link"/>
  <xacro:revolute name="j1" parent="base_link" child="l1" z="0.1" axis="0 0 1"/>
  <xacro:revolute name="j2" parent="l1" child="l2" z="${l2}" axis="0 1 0"/>
  <xacro:revolute name="j3" parent="l2" child="l3" z="${2 * 0.15}" axis="0 1 0"/>
  <xacro:revolute name="j4" parent="l3" child="l4" z="0.4" axis="0 0 1"/>
  <link name="tool0"/>
  <joint name="tool_joint" type="fixed">
    <origin xyz="0 0 0.1"/><parent link="l4"/><child link="tool0"/>
  </joint>
</robot>
"""


@pytest.fixture
def xacro_robot(tmp_path) -> dict:
    package = tmp_path / "pkgs" / "arm_description"
    (package / "urdf").mkdir(parents=True)
    (package / "urdf" / "macro.xacro").write_text(MACRO)
    main_file = tmp_path / "arm.urdf.xacro"
    main_file.write_text(XACRO)
    flags = ["--package-dir", f"arm_description={package}", "--xacro-arg", "l2:=0.45"]
    return {"path": main_file, "package": package, "flags": flags, "folder": tmp_path}


def test_xacro_expands_like_the_xacro_package(xacro_robot, tmp_path) -> None:
    """The expansion (macro, arg, $(find), include) is the chain that xacro's own
    process_file gives with the same mapping, and its j2 takes the --xacro-arg."""
    import xacro
    from xacro import substitution_args

    document = urdf_document.read_document(
        xacro_robot["path"],
        packages={"arm_description": xacro_robot["package"]},
        xacro_args={"l2": "0.45"},
    )
    assert document.xacro and b"xacro:" not in document.data
    chain = load_chain(document)
    assert chain.names == ["j1", "j2", "j3", "j4"]
    np.testing.assert_allclose(chain.joints[1].parent_T_joint[:3, 3], [0.05, 0, 0.45])
    saved = substitution_args._eval_find
    substitution_args._eval_find = lambda package: str(xacro_robot["package"])
    try:  # the reference: the xacro package's own pipeline, written to a file
        reference = xacro.process_file(str(xacro_robot["path"]), mappings={"l2": "0.45"})
    finally:
        substitution_args._eval_find = saved
    expanded = tmp_path / "reference.urdf"
    expanded.write_text(reference.toprettyxml(indent="  "))
    other = load_chain(expanded)
    q = np.random.default_rng(1).uniform(-2, 2, (20, 4))
    assert np.array_equal(chain.fk(q), other.fk(q))


def test_xacro_fit_writes_the_calibrated_expansion(xacro_robot, capsys, monkeypatch) -> None:
    """simulate, fit, check and diff all read the xacro file; fit writes the expanded URDF
    with calibrated origins, which reproduces noise-free data to machine precision."""
    folder, flags = xacro_robot["folder"], xacro_robot["flags"]
    monkeypatch.chdir(folder)
    src, data = str(xacro_robot["path"]), str(folder / "data.csv")
    simulate = ["simulate", src, "-o", data, "--random", "40", "--noise-mm", "0"]
    assert run_cli([*simulate, "--noise-deg", "0", *flags], capsys)[0] == 0
    report = folder / "report.json"
    status, err = run_cli(["fit", src, data, "--report", str(report), "--quiet", *flags], capsys)
    assert status == 0, err
    written = folder / "arm_calibrated.urdf"  # default name: .urdf.xacro stripped
    text = written.read_text()
    assert "xacro" not in text.replace('xmlns:xacro="http://www.ros.org/wiki/xacro"', "")
    residuals = json.loads(report.read_text())["residuals"]
    assert residuals["test"]["calibrated"]["position_mm"]["max"] < 1e-6
    status, err = run_cli(["check", str(written), data, "--world-T-base", str(report)], capsys)
    assert status == 0, err
    status, err = run_cli(["diff", src, str(written), *flags], capsys)
    assert status == 0, err


def test_xacro_errors_are_one_line(xacro_robot, clean, tmp_path, capsys) -> None:
    src, package = str(xacro_robot["path"]), xacro_robot["package"]
    assert_refused(
        ["show", src],
        capsys,
        r"\$\(find arm_description\): package 'arm_desc.*"
        r"unknown; pass --package-dir arm_description=DIR",
    )
    broken = tmp_path / "broken.xacro"
    broken.write_text(XACRO.replace('<xacro:revolute name="j4"', '<xacro:revolve name="j4"'))
    assert_refused(
        ["show", str(broken), "--package-dir", f"arm_description={package}"],
        capsys,
        r"broken\.xacro: xacro cannot expand it \(.*revolve",
    )
    assert_refused(
        ["show", str(clean["urdf"]), "--xacro-arg", "a:=1"],
        capsys,
        r"arm\.urdf: is not a xacro file, so --xacro-arg does not apply",
    )
    assert_refused(["show", src, "--xacro-arg", "nothing"], capsys, "is not NAME:=VALUE")


def test_xacro_is_expanded_only_as_xacro_or_with_the_flag(xacro_robot, capsys) -> None:
    """xacro is a program: a .urdf that uses it is refused, naming the line and --xacro;
    with --xacro it expands as the .xacro does."""
    renamed = xacro_robot["folder"] / "arm.urdf"
    renamed.write_text(xacro_robot["path"].read_text())
    flags, folder = xacro_robot["flags"], xacro_robot["folder"]
    data = folder / "data.csv"
    data.write_text("j1,j2,j3,j4,x,y,z\n0,0,0,0,0,0,0\n")
    commands = {
        "show": [],
        "simulate": ["-o", str(folder / "sim.csv")],
        "plan": ["-o", str(folder / "poses.csv"), "--random", "5"],
        "check": [str(data)],
        "diff": [str(renamed)],
        "fit": [str(data)],
    }
    for command, rest in commands.items():
        status, err = run_cli([command, str(renamed), *rest, *flags], capsys)
        assert status == 2 and err.count("\n") == 1, (command, err)
        assert "arm.urdf: line 3 uses xacro" in err and "pass --xacro" in err, err
    status, err = run_cli(["show", str(renamed), *flags, "--xacro"], capsys)
    assert status == 0, err
    assert not any((folder / name).exists() for name in ("sim.csv", "poses.csv"))


# --- 2. long chains ----------------------------------------------------------------------


def long_chain(n: int) -> str:
    parts = ['<robot name="snake">', '<link name="l0"/>']
    for i in range(1, n + 1):
        parts.append(
            f'<link name="l{i}"/><joint name="j{i}" type="revolute"><origin xyz="0.01 0.002 '
            f'0.003" rpy="0.01 0.02 0.03"/><parent link="l{i - 1}"/><child link="l{i}"/>'
            f'<axis xyz="{AXES[i % 3]}"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
            "</joint>"
        )
    return "\n".join([*parts, "</robot>"])


@pytest.mark.slow
def test_check_on_a_300_joint_chain(tmp_path, capsys) -> None:
    """pytorch-kinematics evaluates a 300-joint chain (its SerialChain would recurse too
    deep); noise-free data of the nominal robot are reproduced to rounding."""
    urdf, data = tmp_path / "snake.urdf", tmp_path / "d.csv"
    urdf.write_text(long_chain(300))
    simulate = ["simulate", str(urdf), "-o", str(data), "--random", "20", "--test", "0"]
    flags = ["--noise-mm", "0", "--noise-deg", "0", "--offset-mm", "0", "--tilt-deg", "0"]
    assert run_cli([*simulate, *flags], capsys)[0] == 0
    rows = tmp_path / "rows.csv"
    limit = sys.getrecursionlimit()
    capsys.readouterr()
    assert main(["check", str(urdf), str(data), "--rows", str(rows)]) == 0
    out = capsys.readouterr().out
    agreement = float(re.search(r"max difference to urdfcal's own FK (\S+) m", out)[1])
    assert agreement < 1e-12
    position = np.loadtxt(rows, delimiter=",", skiprows=1, usecols=2)
    assert position.max() < 1e-9  # mm
    assert sys.getrecursionlimit() == limit  # restored


def test_chain_beyond_pytorch_kinematics_is_a_clear_error(tmp_path) -> None:
    urdf = tmp_path / "snake.urdf"
    urdf.write_text(long_chain(MAX_TORCH_LINKS + 1))
    with pytest.raises(UrdfError, match=f"has {MAX_TORCH_LINKS + 1} joints; pytorch-kin"):
        torch_chain(urdf, "l0", f"l{MAX_TORCH_LINKS + 1}")


# --- 3. joint names that the CSV reserves ------------------------------------------------


@pytest.mark.parametrize("name", ["x", "qw", "split", "x_1", "z_tip"])
def test_joint_named_like_a_csv_column(name, clean, tmp_path, capsys) -> None:
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(arm(names=("j1", name, "j3", "j4")))
    every = commands(urdf, clean, tmp_path)
    pattern = f"joint '{name}' has the name of a measurements CSV column"
    for command in ("fit", "simulate", "plan", "check"):
        assert_refused(every[command], capsys, pattern)
    assert run_cli(every["show"], capsys)[0] == 0  # no CSV: nothing clashes


# --- 4. joint limits ---------------------------------------------------------------------


def test_joint_without_range(clean, tmp_path, capsys) -> None:
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(arm(limits='lower="0.5" upper="0.5"'))
    every = commands(urdf, clean, tmp_path)
    for command in ("plan", "simulate"):
        assert_refused(every[command], capsys, "joint 'j2' has no range .* cannot be calibrated")
    for command in ("fit", "check"):  # the clean data move j2
        assert_refused(
            every[command], capsys, r"line \d+: joint 'j2' has no range .* cannot be calibrated"
        )
    assert run_cli(every["show"], capsys)[0] == 0


# --- 5-7. outputs: no clobbering race, signals, symlinks ---------------------------------


def test_two_writers_without_force_one_wins(tmp_path) -> None:
    """Both writers have checked the path and are writing; the second to finish is
    refused, and the first one's file stays (os.link creates without clobbering)."""
    target = tmp_path / "out.csv"
    with pytest.raises(OutputError, match="exists: pass --force"):
        with atomic_output(target) as first:
            with atomic_output(target) as second:
                first.write_text("first")
                second.write_text("second")
            assert target.read_text() == "second"  # the inner writer finished first
    assert target.read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_many_concurrent_writers_exactly_one_wins(tmp_path) -> None:
    for round_ in range(10):
        target = tmp_path / f"out{round_}.txt"
        results: list[str] = []
        barrier = threading.Barrier(4)

        def write(k: int, target: Path = target, results: list = results, b=barrier) -> None:
            b.wait()
            try:
                atomic_write_text(target, f"writer {k}")
                results.append(f"writer {k}")
            except OutputError:
                pass

        threads = [threading.Thread(target=write, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert len(results) == 1 and target.read_text() == results[0]
    assert not list(tmp_path.glob(".*.tmp"))


def test_no_hard_links_falls_back_to_check_and_rename(tmp_path, monkeypatch) -> None:
    def no_links(*args, **kwargs):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_links)
    atomic_write_text(tmp_path / "a.txt", "one")
    with pytest.raises(OutputError, match="exists"):
        atomic_write_text(tmp_path / "a.txt", "two")
    assert (tmp_path / "a.txt").read_text() == "one"


SLOW_DISK = """
import os, sys, time
fsync = os.fsync
def slow_fsync(fd):
    time.sleep(60)  # a slow disk: the signal arrives while the output is being written
    fsync(fd)
os.fsync = slow_fsync
from urdfcal.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_signal_while_writing_leaves_no_temporary(signum, clean, tmp_path) -> None:
    out = tmp_path / "big.csv"
    args = ["simulate", str(clean["urdf"]), "-o", str(out), "--random", "3000"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(
        [sys.executable, "-c", SLOW_DISK, *args], env=env, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob(".big.csv.*.tmp")) and time.monotonic() < deadline:
            assert process.poll() is None, process.stderr.read()
            time.sleep(0.02)
        assert list(tmp_path.glob(".big.csv.*.tmp")), "the temporary file never appeared"
        while os.path.getsize(next(tmp_path.glob(".big.csv.*.tmp"))) < 10**5:
            time.sleep(0.02)  # it is big: the whole CSV was written before fsync
        process.send_signal(signum)
        status = process.wait(timeout=30)
    finally:
        process.kill()
        process.wait()
    err = process.stderr.read()
    assert status == 128 + signum, err
    assert "no partial output was left" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_force_onto_a_symlink_replaces_the_link(clean, tmp_path, capsys) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    link = tmp_path / "data.csv"
    link.symlink_to(victim)
    args = ["simulate", str(clean["urdf"]), "-o", str(link), "--random", "20", "--force"]
    assert run_cli(args, capsys)[0] == 0
    assert victim.read_text() == "precious"
    assert not link.is_symlink() and link.read_text().startswith("#")


# --- 8. scale ----------------------------------------------------------------------------


@pytest.mark.slow
def test_show_on_100000_links(tmp_path, capsys) -> None:
    """The structure checks are linear (the duplicate-name and loop checks were quadratic):
    a 4R arm, a 20 000-link branch of fixed joints on its base (a deep tree for the loop
    check) and 80 000 loose links (hence --base)."""
    branch = "\n".join(
        f'<link name="x{k}"/><joint name="xj{k}" type="fixed">'
        f'<parent link="{"base_link" if k == 0 else f"x{k - 1}"}"/><child link="x{k}"/></joint>'
        for k in range(20_000)
    )
    loose = "".join(f'<link name="y{k}"/>' for k in range(100_000 - 6 - 20_000))
    urdf = tmp_path / "big.urdf"
    urdf.write_text(arm(extra=branch + loose))
    start = time.monotonic()
    capsys.readouterr()
    assert main(["show", str(urdf), "--base", "base_link"]) == 0
    out = capsys.readouterr().out
    assert time.monotonic() - start < 120  # the quadratic checks took hours on this file
    assert "base_link -> tool0" in out and all(f"j{i}" in out for i in range(1, 5))
    roots = r"79995 root links \(base_link, y0, y1, y2, y3, \.\.\. \(79990 more\)\); pass --base"
    with pytest.raises(UrdfError, match=roots):  # the loose links are roots
        load_chain(urdf)


def test_size_and_element_limits(tmp_path, monkeypatch, capsys) -> None:
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(arm())
    monkeypatch.setattr(urdf_document, "MAX_ELEMENTS", 10)
    assert_refused(["show", str(urdf)], capsys, "has more than 10 XML elements, the most")
    monkeypatch.setattr(urdf_document, "MAX_BYTES", 1000)
    assert_refused(["show", str(urdf)], capsys, "is larger than 0 MB, the most urdfcal reads")


# --- 9. messages that say what happened --------------------------------------------------


def test_urdf_from_a_fifo(clean, tmp_path, capsys) -> None:
    fifo = tmp_path / "robot.urdf"
    os.mkfifo(fifo)
    text = clean["urdf"].read_bytes()
    writer = threading.Thread(target=lambda: fifo.write_bytes(text))
    writer.start()
    try:
        status, err = run_cli(["show", str(fifo)], capsys)
    finally:
        writer.join(timeout=10)
    assert status == 0, err


@pytest.mark.slow
def test_urdf_from_piped_stdin(clean) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "urdfcal", "show", "/dev/stdin"],
        input=clean["urdf"].read_bytes(),
        capture_output=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert b"base_link -> tool0" in result.stdout


OUT_OF_MEMORY = """
import resource, sys
from urdfcal.robot.document import read_document
from urdfcal.errors import UrdfError
vm = int(open("/proc/self/statm").read().split()[0]) * resource.getpagesize()
resource.setrlimit(resource.RLIMIT_AS, (vm + 60 * 2**20, resource.RLIM_INFINITY))
try:
    read_document(sys.argv[1])
except UrdfError as exc:
    print(exc)
"""


def test_out_of_memory_while_parsing_says_so(tmp_path) -> None:
    urdf = tmp_path / "big.urdf"
    urdf.write_bytes(b'<robot name="r">' + b'<link name="a"/>' * 900_000 + b"</robot>")
    assert resource.getrlimit(resource.RLIMIT_AS)[0] == resource.RLIM_INFINITY
    result = subprocess.run(
        [sys.executable, "-c", OUT_OF_MEMORY, str(urdf)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=120,
    )
    assert "big.urdf: not enough memory to parse it" in result.stdout, result


# --- 10. reading never runs away: devices, FIFOs, caps, hostile CSV / JSON / YAML --------

IDENTITY_JSON = "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]"
PLATE = "{id: p, centre: [0.5, 0, 0.2], normal: [0, 0, 1], size: 0.2}"
TARGET_1E300 = '{"1": {"tip_xyz_m": [1e300, 0, 0]}}'


def input_commands(clean: dict[str, Path], out: Path) -> dict[str, Callable[[Path], list[str]]]:
    """Every command and option that reads an input file, given that file."""
    u, d = str(clean["urdf"]), str(clean["data"])
    fit = ["fit", u, "-o", str(out / "cal.urdf"), "--quiet"]
    return {
        "fit data": lambda f: [*fit[:2], str(f), *fit[2:]],
        "check data": lambda f: ["check", u, str(f)],
        "simulate --poses": lambda f: ["simulate", u, "--poses", str(f), "-o", str(out / "s.csv")],
        "fit --world-T-base": lambda f: [*fit[:2], d, *fit[2:], "--world-T-base", str(f)],
        "check --world-T-base": lambda f: ["check", u, d, "--world-T-base", str(f)],
        "plan --cells": lambda f: [
            *["plan", u, "--kind", "plane", "--cells", str(f), "-o", str(out / "p.csv")]
        ],
        "show urdf": lambda f: ["show", str(f)],
    }


def test_devices_and_fifos_are_refused_before_reading(clean, tmp_path, capsys) -> None:
    """/dev/zero would be read until memory runs out, and a FIFO without a writer would
    block forever: both are refused by every reader (a FIFO URDF is read, as documented)."""
    fifo = tmp_path / "stream"
    os.mkfifo(fifo)

    def unblock() -> None:  # only if a reader wrongly opened the FIFO: fail, do not hang
        with contextlib.suppress(OSError):
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))

    timer = threading.Timer(30, unblock)
    timer.start()
    try:
        for name, command in input_commands(clean, tmp_path).items():
            assert_refused(command(Path("/dev/zero")), capsys, r"/dev/zero: is a device, not a")
            if name != "show urdf":
                assert_refused(command(fifo), capsys, r"stream: is a pipe \(FIFO\), not a file")
    finally:
        timer.cancel()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stream"]


@pytest.mark.parametrize(
    ("name", "cap"),
    [
        ("fit data", measurements.MAX_CSV_BYTES),
        ("simulate --poses", measurements.MAX_CSV_BYTES),
        ("check --world-T-base", compare.MAX_JSON_BYTES),
        ("fit --world-T-base", compare.MAX_JSON_BYTES),
        ("plan --cells", cells.MAX_YAML_BYTES),
    ],
)
def test_a_file_over_its_cap_is_refused_unread(name, cap, clean, tmp_path, capsys) -> None:
    big = tmp_path / "big.input"
    with big.open("wb") as handle:  # sparse: the size is all that is looked at
        handle.truncate(cap + 1)
    command = input_commands(clean, tmp_path)[name]
    assert_refused(command(big), capsys, rf"big\.input: is larger than {cap // 2**20} MB, the")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.input"]


def test_caps_apply_to_what_is_read_not_only_to_the_size(clean, tmp_path, monkeypatch) -> None:
    """A file that grows while it is read (or a FIFO) is cut at its cap plus one byte."""
    from urdfcal.errors import MeasurementError
    from urdfcal.inputs import read_input

    path = tmp_path / "a.csv"
    path.write_bytes(b"x" * 100)
    real_fstat = os.fstat

    def smaller(fd: int) -> os.stat_result:  # as if the file grew after fstat
        info = real_fstat(fd)
        return os.stat_result((info.st_mode, *info[1:6], 10, *info[7:]))

    monkeypatch.setattr(os, "fstat", smaller)
    assert read_input(path, limit=100, what="a CSV file", error=MeasurementError) == b"x" * 100
    with pytest.raises(MeasurementError, match="is larger than 0 MB, the most urdfcal reads for"):
        read_input(path, limit=99, what="a CSV file", error=MeasurementError)


#: nine lists of nine references to the one before: 9**9 ones when walked (or printed)
BOMB = (
    "[&a [1, 1, 1, 1, 1, 1, 1, 1, 1], "
    + ", ".join(
        f"&{b} [{', '.join([f'*{a}'] * 9)}]" for a, b in zip("abcdefgh", "bcdefghi", strict=True)
    )
    + "]"
)
HOSTILE_INPUTS = {  # what, file content, commands, the one-line error (None: exit 0)
    "deep JSON": (b"[" * 100_000 + b"]" * 100_000, "world", "nested too deeply to read"),
    "deep JSON object": (
        b'{"a":' * 100_000 + b"1" + b"}" * 100_000,
        "world",
        "nested too deeply to read",
    ),
    "5000-digit JSON integer": (
        f"[[{'9' * 5000},0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]".encode(),
        "world",
        r"not usable JSON: an integer of 5000 digits \(at most 300 are read\)",
    ),
    "400-digit JSON integer": (
        f"[[{'9' * 400},0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]".encode(),
        "world",
        "an integer of 400 digits",
    ),
    "400-digit report offset": (
        f'{{"world_T_base": {IDENTITY_JSON}, "targets": {{"tip": [{"9" * 400}, 0, 0]}}}}'.encode(),
        "check world",
        "an integer of 400 digits",
    ),
    "world_T_base 1e300 m away": (
        b'{"world_T_base": [[1,0,0,0],[0,1,0,-1e300],[0,0,1,0],[0,0,0,1]]}',
        "world",
        r"'world_T_base' has a translation of 1e\+300 m, more than 10000 m",
    ),
    "report target 1e300 m away": (
        f'{{"world_T_base": {IDENTITY_JSON}, "targets": {TARGET_1E300}}}'.encode(),
        "check world",
        r"target '1' needs 'tip_xyz_m': three finite numbers \(m, at most 10000\)",
    ),
    "ragged JSON matrix": (
        b'{"world_T_base": [[1,0,0,0],[0,1,0],[0,0,1,0],[0,0,0,1]]}',
        "world",
        "must be a 4x4 nested list of numbers .*got a ragged list of 4 rows",
    ),
    "JSON of binary junk": (bytes(range(256)) * 4, "world", "cannot be read|not JSON"),
    "JSON with a BOM": (f"\ufeff{IDENTITY_JSON}".encode(), "world", "not JSON"),
    "empty JSON": (b"", "world", "not JSON"),
    "CSV header field of 140 000 characters": (
        lambda head, rows: [head + "," + "a" * 140_000, *(r + ",0" for r in rows)],
        "csv",
        r"line \d+: field larger than field limit \(131072\)",
    ),
    "CSV cell of 140 000 characters": (
        lambda head, rows: [head, rows[0].replace(",", "," + "1" * 140_000, 1), *rows[1:]],
        "csv",
        r"line \d+: field larger than field limit \(131072\)",
    ),
    "CSV cell of 5000 digits": (
        lambda head, rows: [head, "9" * 5000 + rows[0][rows[0].index(",") :], *rows[1:]],
        "csv",
        r"line \d+, column 'j1': '9{27}\.\.\.9{28}' is not a finite number$",
    ),
    "CSV cell 1e999": (
        lambda head, rows: [head, *rows[:3], "1e999" + rows[3][rows[3].index(",") :], *rows[4:]],
        "csv",
        r"line \d+, column 'j1': '1e999' is not a finite number",
    ),
    "CSV NaN cell": (
        lambda head, rows: [head, "nan" + rows[0][rows[0].index(",") :], *rows[1:]],
        "csv",
        r"line \d+, column 'j1': 'nan' is not a finite number",
    ),
    "CSV -inf cell": (
        lambda head, rows: [head, "-inf" + rows[0][rows[0].index(",") :], *rows[1:]],
        "csv",
        r"line \d+, column 'j1': '-inf' is not a finite number",
    ),
    "CSV duplicated header": (
        lambda head, rows: [head + ",j2", *(r + ",0" for r in rows)],
        "csv",
        r"line \d+: duplicate column\(s\) 'j2' in the header",
    ),
    "CSV of 100 000 columns, one duplicated": (
        lambda head, rows: [
            head + "".join(f",c{k}" for k in range(100_000)) + ",c7",
            *(r + ",0" * 100_001 for r in rows[:3]),
        ],
        "csv",
        r"line \d+: duplicate column\(s\) 'c7' in the header",
    ),
    "CSV row with invalid UTF-8": (
        lambda head, rows: [head, *rows[:5], rows[5] + "\udcff", *rows[6:]],
        "csv",
        r"line \d+: not UTF-8 text \(byte 0xff\); save the file as UTF-8 CSV",
    ),
    "CSV row with a NUL byte": (
        lambda head, rows: [head, *rows[:5], rows[5].replace(",", ",\0", 1), *rows[6:]],
        "csv",
        r"line \d+: NUL byte, this is not a text file",
    ),
    "CSV of binary junk": (bytes(range(1, 256)) * 40, "csv", r"line \d+: not UTF-8 text"),
    "CSV of NUL bytes": (b"\0" * 1000, "csv", r"line 1: NUL byte, this is not a text file"),
    "empty CSV": (b"", "csv", "the file is empty"),
    "UTF-16 CSV": ("j1,j2\n1,2\n".encode("utf-16"), "csv", "is UTF-16 text; save it as UTF-8"),
    "YAML of deep lists": (
        b"[" * 100_000 + b"]" * 100_000,
        "cells",
        r"is not a YAML file: exceeded maximum nesting depth \(line 1\)|nested too deeply",
    ),
    "YAML alias bomb": (
        f"plates:\n- {{id: p, centre: {BOMB}}}\n".encode(),
        "cells",
        r"plates\[0\] \(p\) centre must be three finite numbers \[x, y, z\], not \[\[",
    ),
    "YAML alias bomb as an id": (
        f"plates:\n- {{id: {BOMB}}}\n".encode(),
        "cells",
        r"plates\[0\] id must be a name or number, not \[\[",
    ),
    "5000-digit YAML integer": (
        f"plates:\n- {{id: p, centre: [{'9' * 5000}, 0, 0]}}\n".encode(),
        "cells",
        "an integer of 5000 digits",
    ),
    "400-digit YAML probe": (
        f"probe: [{'9' * 400}, 0, 0]\nplates:\n- {PLATE}\n".encode(),
        "cells",
        "an integer of 400 digits",
    ),
    "YAML key given twice": (
        b"plates:\n- {id: p, centre: [0.5, 0, 0.2], centre: [9, 9, 9], size: 0.2}\n",
        "cells",
        r"is not a YAML file: duplicate key 'centre' \(line 2\)",
    ),
    "YAML python tag": (
        b"plates: !!python/object/apply:os.system ['touch marker']\n",
        "cells",
        "is not a YAML file: could not determine a constructor for the tag .*python/object",
    ),
    "YAML of binary junk": (bytes(range(1, 256)) * 4, "cells", "is not a YAML file"),
}
GROUPS = {
    "world": ("fit --world-T-base", "check --world-T-base"),
    "check world": ("check --world-T-base",),
    "csv": ("fit data", "check data", "simulate --poses"),
    "cells": ("plan --cells",),
}


@pytest.mark.parametrize("case", HOSTILE_INPUTS)
def test_hostile_input_files_are_one_line_errors(case, clean, tmp_path, capsys) -> None:
    content, group, pattern = HOSTILE_INPUTS[case]
    if callable(content):  # an edit of the clean data: (header, rows) -> lines
        lines = clean["data"].read_text().splitlines()
        k = next(i for i, line in enumerate(lines) if not line.startswith("#"))
        edited = content(lines[k], lines[k + 1 :])
        content = "\n".join([*lines[:k], *edited, ""]).encode("utf-8", "surrogateescape")
    hostile = tmp_path / "hostile.input"
    hostile.write_bytes(content)
    commands_ = input_commands(clean, tmp_path)
    for name in GROUPS[group]:
        started = time.monotonic()
        assert_refused(commands_[name](hostile), capsys, pattern)
        assert time.monotonic() - started < 20, f"{name} took long"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hostile.input"]


@pytest.mark.parametrize("variant", ["BOM", "CRLF", "BOM and CRLF", "CR"])
def test_csv_encodings_read_like_the_clean_file(variant, clean, tmp_path, capsys) -> None:
    """A UTF-8 BOM and Windows (or old Mac) line ends change nothing: `check` prints the
    same residuals as on the clean file."""
    text = clean["data"].read_text()
    ends = {"BOM": "\n", "CRLF": "\r\n", "BOM and CRLF": "\r\n", "CR": "\r"}[variant]
    edited = ("\ufeff" if "BOM" in variant else "") + text.replace("\n", ends)
    path = tmp_path / "edited.csv"
    path.write_bytes(edited.encode("utf-8"))
    outputs = []
    for data in (clean["data"], path):
        capsys.readouterr()
        assert main(["check", str(clean["urdf"]), str(data)]) == 0
        outputs.append(capsys.readouterr().out.replace(str(data), "DATA"))
    assert outputs[0] == outputs[1] and "train" in outputs[0]
