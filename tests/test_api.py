"""The public library API: the README's example run verbatim, its URDF byte-identical to
`urdfcal fit`'s; arrays in; quick `import urdfcal` (the CLI's import rule: test_layout.py)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import urdfcal
from urdfcal.cli import main

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_robots"
FIXTURES = ROOT / "tests" / "fixtures"


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, "the Python API section has one example"
    return blocks[0]


def test_readme_example_runs_and_matches_the_cli(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)  # the example's paths are the repository's
    namespace: dict = {}
    exec(compile(_readme_example(), "README.md", "exec"), namespace)
    printed = capsys.readouterr().out
    folder = namespace["folder"]
    try:
        urdf = (folder / "puma560_calibrated.urdf").read_bytes()
        report = json.loads((folder / "report.json").read_text())
    finally:
        for file in folder.iterdir():
            file.unlink()
        folder.rmdir()
    out, cli_report = tmp_path / "cli.urdf", tmp_path / "cli.json"
    args = ["fit", "sample_robots/puma560.urdf", "sample_robots/puma560.csv", "--model", "auto"]
    assert main([*args, "-o", str(out), "--report", str(cli_report), "--quiet"]) == 0
    assert urdf == out.read_bytes()
    expected = json.loads(cli_report.read_text())
    for which in (report, expected):
        which["inputs"].pop("output")
    assert report == expected
    rms = expected["residuals"]["train"]["calibrated"]["position_mm"]["rms"]
    assert printed.splitlines()[0] == f"{rms} mm rms"
    assert namespace["world_T_tip"].shape == (5, 4, 4)
    assert namespace["written"].paths == (
        str(folder / "puma560_calibrated.urdf"),
        str(folder / "report.json"),
    )


def test_fit_from_arrays_is_the_fit_from_the_csv(tmp_path):
    robot = urdfcal.load_robot(SAMPLES / "puma560.urdf")
    read = urdfcal.read_measurements(SAMPLES / "puma560.csv", robot)
    arrays = urdfcal.Measurements.from_arrays(
        read.q[:, ::-1], joint_names=robot.joint_names[::-1], poses=read.poses, split=read.split
    )
    options = urdfcal.FitOptions(model="full")
    a, b = urdfcal.fit(robot, read, options), urdfcal.fit(robot, arrays, options)
    assert a.urdf_text == b.urdf_text
    np.testing.assert_array_equal(a.predict(read.q), b.predict(read.q))
    measured = read.train.poses[:, :3, 3]
    predicted = a.predict(read.train.q)[:, :3, 3]
    rms = a.report["residuals"]["train"]["calibrated"]["position_mm"]["rms"]
    assert np.sqrt(np.mean(np.sum((predicted - measured) ** 2, axis=1))) * 1000 == pytest.approx(
        rms, rel=1e-9
    )
    a.write(tmp_path / "a.urdf")
    with pytest.raises(urdfcal.OutputError, match="exists: pass --force"):
        a.write(tmp_path / "a.urdf")
    assert (tmp_path / "a.urdf").read_bytes() == a.urdf_text
    with pytest.raises(urdfcal.IdentificationError, match="no compliance term"):
        a.compensation_files(tmp_path / "c.yaml")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"poses": np.zeros((3, 4, 4))}, "rigid transforms"),
        ({"points": np.ones((3, 2))}, r"points must be \(3, 3\)"),
        ({}, "exactly one of"),
        ({"points": np.ones((3, 3)), "split": ["train"] * 2 + ["x"]}, "split must be"),
        ({"planes": ["a", "a", "a"], "points": np.ones((3, 3))}, "exactly one of"),
    ],
)
def test_from_arrays_refuses_bad_arrays(kwargs, message):
    with pytest.raises(urdfcal.MeasurementError, match=message):
        urdfcal.Measurements.from_arrays(np.zeros((3, 2)), joint_names=["a", "b"], **kwargs)


def test_from_arrays_takes_a_dataframe():
    pd = pytest.importorskip("pandas")
    frame = pd.DataFrame({"b": [0.1, 0.2], "a": [0.3, 0.4], "note": ["x", "y"]})
    data = urdfcal.Measurements.from_arrays(frame, joint_names=["a", "b"], points=np.ones((2, 3)))
    np.testing.assert_array_equal(data.q, [[0.3, 0.1], [0.4, 0.2]])


def test_import_urdfcal_is_quick():
    code = (
        "import sys, urdfcal\n"
        "assert set(urdfcal.__all__) <= set(dir(urdfcal))\n"
        "print(sorted(m for m in ('numpy', 'torch', 'pytorch_kinematics', 'matplotlib', "
        "'trimesh', 'yourdfpy', 'scipy') if m in sys.modules))"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "[]"
    assert urdfcal.fit.__module__ == "urdfcal.fitting"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        urdfcal.nope  # noqa: B018


def test_simulate_twin_writes_what_the_cli_writes_and_fits_exactly(tmp_path, capsys):
    robot = urdfcal.load_robot(SAMPLES / "puma560.urdf")
    options = urdfcal.SimulateOptions(random=30, test=4, noise_mm=0.0, noise_deg=0.0, seed=3)
    sim = urdfcal.simulate_measurements(robot, options)
    written = sim.write(tmp_path / "a.csv", true_urdf=tmp_path / "a.urdf")
    assert [what for _, what in written] == ["30 train + 4 test rows, pose data", "the true robot"]
    args = ["simulate", str(SAMPLES / "puma560.urdf"), "-o", str(tmp_path / "b.csv")]
    args += ["--true-urdf", str(tmp_path / "b.urdf"), "--random", "30", "--test", "4"]
    assert main([*args, "--noise-mm", "0", "--noise-deg", "0", "--seed", "3"]) == 0
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert (tmp_path / "a.urdf").read_bytes() == (tmp_path / "b.urdf").read_bytes()
    assert sim.true_urdf() == (tmp_path / "a.urdf").read_bytes()
    # noise-free: the fit reproduces the true robot on unseen configurations
    cal = urdfcal.fit(robot, sim.data, urdfcal.FitOptions(model="full"))
    truth = sim.truth.world_T_base @ sim.truth.chain.fk(sim.data.test.q)
    assert np.max(np.abs(cal.predict(sim.data.test.q) - truth)) < 1e-9
    diff = urdfcal.diff_urdfs(tmp_path / "a.urdf", SAMPLES / "puma560.urdf", samples=20)
    assert diff["tip_difference"]["position_mm"]["max"] > 0.1
    assert {j["status"] for j in diff["joints"]} == {"changed"}
    assert urdfcal.diff_urdfs(tmp_path / "a.urdf", tmp_path / "b.urdf", samples=5)["joints"] == []
    capsys.readouterr()
    assert main(["show", str(SAMPLES / "puma560.urdf")]) == 0
    assert capsys.readouterr().out == robot.describe() + "\n"


def test_simulate_options_of_another_kind_are_errors():
    robot = urdfcal.load_robot(SAMPLES / "puma560.urdf")
    with pytest.raises(urdfcal.UrdfcalError, match="--planes is for --kind plane or point"):
        urdfcal.simulate_measurements(robot, urdfcal.SimulateOptions(planes=3))
    with pytest.raises(urdfcal.UrdfcalError, match="--noise-mm is for --kind tracker"):
        urdfcal.simulate_measurements(robot, urdfcal.SimulateOptions(kind="plane", noise_mm=1.0))


def test_docstring_examples(monkeypatch):
    """The examples in the public modules' docstrings run (``robot``, ``data`` and a fitted
    ``cal`` of the PUMA 560 sample are given to them)."""
    import doctest

    from urdfcal import api, calibrated, checking, diffing, fitting, planning, simulating
    from urdfcal.data import extract, measurements
    from urdfcal.design import contact_plan, plan
    from urdfcal.robot import apply_compensation, compensation

    monkeypatch.chdir(ROOT)
    robot = urdfcal.load_robot("sample_robots/puma560.urdf")
    data = urdfcal.read_measurements("sample_robots/puma560.csv", robot)
    cal = urdfcal.fit(robot, data, urdfcal.FitOptions(model="full"))
    given = {name: getattr(urdfcal, name) for name in urdfcal.__all__}
    given |= {"robot": robot, "data": data, "cal": cal}
    attempted = 0
    modules = (urdfcal, api, fitting, calibrated, checking, diffing, measurements, planning)
    modules += (simulating,)
    modules += (extract, plan, contact_plan, compensation, apply_compensation)
    for module in modules:
        result = doctest.testmod(module, extraglobs=given, optionflags=doctest.ELLIPSIS)
        assert result.failed == 0, module.__name__
        attempted += result.attempted
    assert attempted >= 48


def test_plan_twin_writes_what_the_cli_writes(tmp_path):
    robot = urdfcal.load_robot(SAMPLES / "puma560.urdf")
    options = urdfcal.PlanOptions(random=12, candidates=200, seed=5, angle_unit="deg")
    planned = urdfcal.plan_poses(robot, options)
    planned.write(tmp_path / "a.csv")
    args = ["plan", str(SAMPLES / "puma560.urdf"), "-o", str(tmp_path / "b.csv"), "--quiet"]
    assert (
        main(
            [*args, "--random", "12", "--candidates", "200", "--seed", "5"]
            + ["--angle-unit", "deg"]
        )
        == 0
    )
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert planned.plan.q.shape == (12, 6)
    assert planned.summary("a.csv")[0].startswith("wrote a.csv: 12 poses, D-optimal")
    with pytest.raises(urdfcal.UrdfcalError, match="--floor is for --avoid-collisions"):
        urdfcal.plan_poses(robot, urdfcal.PlanOptions(floor=0.0))


#: The pixel kind's flags: urdfcal.PixelOptions (and PixelCalibrated.write),
#: PixelSimulationOptions, PixelPlanOptions (tests/test_pixels_cli.py runs them).
PIXEL_FIT = {"camera_on", "intrinsics", "fit_intrinsics", "camera_info_out"}
PIXEL_SIMULATE = {"board", "noise_px", "camera_on", "oblique_deg", "true_camera_info"}
PIXEL_PLAN = {"frames", "board", "intrinsics", "camera_on", "near_m", "far_m", "oblique_deg"}


@pytest.mark.parametrize(
    ("command", "options", "elsewhere"),
    [
        # fit: reading options go to read_measurements, outputs to Calibrated.write
        (
            "fit",
            urdfcal.FitOptions,
            {"urdf", "data", "output", "report", "force", "plot", "overlay", "compensation"}
            | {"angle_unit", "length_unit", "pose_of", "group_column", "quiet"}
            | PIXEL_FIT,
        ),
        (
            "simulate",
            urdfcal.SimulateOptions,
            {"urdf", "output", "true_urdf", "true_cells"} | PIXEL_SIMULATE,
        ),
        ("plan", urdfcal.PlanOptions, {"urdf", "output", "check", "quiet", "force"} | PIXEL_PLAN),
    ],
)
def test_options_are_the_flags_twins(command, options, elsewhere):
    """Every flag of the command is an options field of the same name and default, or
    goes elsewhere in the API (the chain flags to load_robot or, --observer,
    load_observer_robot; outputs to write)."""
    import argparse
    import dataclasses

    from urdfcal.cli import build_parser

    parser = build_parser(command)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    actions = {a.dest: a for a in sub.choices[command]._actions if a.dest not in ("help", "func")}
    chain = {"base", "tip", "package_dirs", "xacro_args", "xacro", "xacro_env", "force"}
    chain |= {"observer"}
    fields = {f.name: f for f in dataclasses.fields(options)}
    assert set(actions) - chain - elsewhere == set(fields)
    for name, field in fields.items():
        default = actions[name].default
        default = tuple(default) if isinstance(default, list) else default
        assert field.default == default, name


def test_one_fit_for_every_layout(tmp_path):
    """urdfcal.fit takes what load_tree_robot / load_observer_robot / load_robot and the
    readers give: the same bytes as the CLI for a tree and an observer; one line for a
    mismatch (issue 20)."""
    tips = ["--tip", "left_tool", "--tip", "right_tool"]
    tree = urdfcal.load_tree_robot(FIXTURES / "dual_arm.urdf", None, ["left_tool", "right_tool"])
    rows = urdfcal.read_tree_measurements(FIXTURES / "dual_arm.csv", tree)
    cal = urdfcal.fit(tree, rows, urdfcal.FitOptions(model="full"))
    assert isinstance(cal, urdfcal.TreeCalibrated)
    out = tmp_path / "tree.urdf"
    argv = ["fit", str(FIXTURES / "dual_arm.urdf"), str(FIXTURES / "dual_arm.csv"), *tips]
    assert main([*argv, "-o", str(out), "--model", "full", "--quiet"]) == 0
    assert cal.export.text == out.read_bytes()
    with pytest.raises(urdfcal.MeasurementError, match="FitOptions.compliance is not available"):
        urdfcal.fit(tree, rows, urdfcal.FitOptions(compliance="on"))
    robot = urdfcal.load_robot(SAMPLES / "puma560.urdf")
    with pytest.raises(urdfcal.MeasurementError, match="fitted on urdfcal.load_tree_robot"):
        urdfcal.fit(robot, rows)
    data = urdfcal.read_measurements(SAMPLES / "puma560.csv", robot)
    with pytest.raises(urdfcal.MeasurementError, match="PixelOptions are for a corners CSV"):
        urdfcal.fit(robot, data, urdfcal.PixelOptions())
    sample = SAMPLES / "mobile_manipulator"
    link = ("head_camera_optical_frame", "target_link")
    observer = urdfcal.load_observer_robot(sample.with_suffix(".urdf"), *link)
    seen = urdfcal.read_measurements(sample.with_suffix(".csv"), observer)
    fitted = urdfcal.fit(observer, seen)
    assert fitted.urdf_text == urdfcal.fit_observer(observer, seen).urdf_text
    assert "observer" in fitted.report
