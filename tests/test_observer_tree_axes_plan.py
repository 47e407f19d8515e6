"""A std per camera axis in ``plan`` and in the residuals of an observer tree (``--observer
LINK --tip A --tip B``): rows planned with ``--sigma-mm X,Y,Z`` and fitted with it reach
the predicted accuracy (seeded simulation); three equal stds plan as one; the per-axis
residuals of the report and of ``check`` equal an independent computation through
yourdfpy's FK of the written URDF; bad values are one-line errors with nothing written."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import assert_refused

import urdfcal
from tests.test_observer_trees import OBSERVER, TIPS, URDF, _observer_T_tip
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.data.tree_data import TreeData
from urdfcal.design.aim import observer_sampler
from urdfcal.design.free_poses import free_configs
from urdfcal.design.view import FieldOfView
from urdfcal.simulate.camera import add_camera_noise
from urdfcal.simulate.tree_truth import perturb_tree

DATA = "tests/fixtures/dual_arm_head.csv"  # the ready file (noisy rows of both tips)
WORLD = ["tests/fixtures/dual_arm.urdf", "--tip", "left_tool", "--tip", "right_tool"]
#: x, y, z noise stds (mm) of the observer frame: depth five times worse than the image.
DEPTH = (0.1, 0.1, 0.5)
SIGMA_DEG = 0.05
ARGV = ["--observer", OBSERVER, "--tip", TIPS[0], "--tip", TIPS[1]]


@pytest.fixture(scope="module")
def tree():
    return urdfcal.load_tree_robot(URDF, None, TIPS, observer=OBSERVER)


def _achieved(tree, plan, seed: int, tests: list[np.ndarray]) -> list[float]:
    """Per tip, the mean 3-D target error (mm) in the observer frame, over ``tests``, of a
    fit with the stds DEPTH from the planned rows measured on a true tree drawn with
    ``seed``, with Gaussian noise of DEPTH along x, y, z of the observer frame."""
    rng = np.random.default_rng(1000 + seed)
    truth = perturb_tree(tree, rng)
    poses = truth.rows_T_tip(plan.q, plan.tip)
    noisy = add_camera_noise(poses, rng, DEPTH, SIGMA_DEG)
    data = Measurements.of_rows(tree.joints, plan.q, poses=noisy, path="<plan>")
    rows = TreeData(data, plan.tip)
    models = urdfcal.fit_tree(tree, rows, sigma_mm=DEPTH, sigma_deg=SIGMA_DEG, model="full")
    out = []
    for k, q in enumerate(tests):
        error = models.fit.models[k].fk(q)[:, :3, 3] - truth.world_T_tip(k, q)[:, :3, 3]
        out.append(1000.0 * float(np.mean(np.linalg.norm(error, axis=1))))
    return out


def _ratio(tree, plan, seeds: int, view: FieldOfView | None) -> np.ndarray:
    """Per tip, achieved over predicted mean error (``seeds`` truths), on configurations
    drawn as the prediction draws them (in ``view``, or within the limits less 0.05)."""
    rng = np.random.default_rng(5)
    tests = [
        free_configs(c, 300, rng, 0.05, None if view is None else observer_sampler(c, view))[0]
        for c in tree.paths
    ]
    achieved = np.mean([_achieved(tree, plan, seed, tests) for seed in range(seeds)], axis=0)
    return achieved / np.array([plan.accuracy[tip].mean_mm for tip in TIPS])


@pytest.mark.slow  # a statistical check over seeded truths (make test-slow)
def test_rows_planned_and_fitted_per_axis_reach_the_prediction(tree):
    """30 rows from 200 candidates per tip, 6 seeded truths: the mean error over both
    tips is within 25 % of the predicted one (ratios 1.13 and 1.04; a plan with one std,
    the three's RMS, predicts about 1.7 times what its rows reach: ``python
    scripts/observer_tree_plan_accuracy.py --sigma-mm 0.1,0.1,0.5 --plan-one-std``)."""
    plan = urdfcal.plan_tree(
        tree, 30, np.random.default_rng(0), candidates=200, sigma_mm=DEPTH, sigma_deg=SIGMA_DEG
    )
    assert all(plan.accuracy[tip].sigma_mm == DEPTH for tip in TIPS)
    assert "σ x, y, z = 0.1, 0.1, 0.5 mm, 0.05°" in plan.accuracy[TIPS[0]].describe()
    ratio = _ratio(tree, plan, 6, None)
    assert abs(float(np.mean(ratio)) - 1.0) < 0.25, ratio


@pytest.mark.slow
def test_rows_planned_in_view_per_axis_reach_the_prediction_per_tip(tree):
    """As above with the README's view (60 x 45 deg, 0.3 to 1.5 m, facing within 80 deg),
    40 rows and 12 truths: each tip within 20 %."""
    fov, near_far, facing = (60.0, 45.0), (0.3, 1.5), 80.0
    plan = urdfcal.plan_tree(
        tree,
        40,
        np.random.default_rng(0),
        candidates=400,
        sigma_mm=DEPTH,
        sigma_deg=SIGMA_DEG,
        fov_deg=fov,
        range_m=near_far,
        facing_deg=facing,
    )
    ratio = _ratio(tree, plan, 12, FieldOfView(fov, near_far, facing))
    assert np.all(np.abs(ratio - 1.0) < 0.2), ratio


def test_three_equal_stds_plan_as_one(tree):
    """The per-axis weighting with x = y = z picks the same rows and predicts the same
    accuracy as one std."""
    plans = [
        urdfcal.plan_tree(tree, 24, np.random.default_rng(3), candidates=80, sigma_mm=s)
        for s in (0.2, (0.2, 0.2, 0.2))
    ]
    np.testing.assert_array_equal(plans[0].tip, plans[1].tip)
    np.testing.assert_array_equal(plans[0].q, plans[1].q)
    for tip in TIPS:
        a, b = plans[0].accuracy[tip], plans[1].accuracy[tip]
        assert b.mean_mm == pytest.approx(a.mean_mm, rel=1e-9)
        assert b.max_mm == pytest.approx(a.max_mm, rel=1e-9)
    assert plans[1].log_det == pytest.approx(plans[0].log_det, rel=1e-12)


def _independent_axes(urdf_text: bytes, tree) -> dict[str, dict[str, float]]:
    """Per tip, the RMS (mm) of x, y, z of its train rows' position error in the observer
    frame: the CSV read with ``csv``, each row's tip pose by yourdfpy's FK of the URDF."""
    with open(DATA, encoding="utf-8") as handle:
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    out = {}
    for k, tip in enumerate(TIPS):
        mine = [r for r in rows if r["tip"] == tip and r["split"] == "train"]
        q = np.array([[float(r[n]) if r[n] else np.nan for n in tree.joint_names] for r in mine])
        measured = np.array([[float(r[a]) for a in "xyz"] for r in mine])
        error = _observer_T_tip(urdf_text, tree, q, k)[:, :3, 3] - measured
        rms = np.sqrt(np.mean(error**2, axis=0)) * 1000.0
        out[tip] = dict(zip("xyz", rms.tolist(), strict=True))
    return out


def test_per_axis_residuals_of_the_report_and_check_are_independent(tree, tmp_path, capsys):
    out, report = tmp_path / "cal.urdf", tmp_path / "r.json"
    fit = ["fit", URDF, DATA, *ARGV, "-o", str(out), "--report", str(report), "--model", "full"]
    assert main([*fit, "--sigma-mm", ",".join(map(str, DEPTH)), "--sigma-deg", "0.05"]) == 0
    printed = capsys.readouterr().out
    expected = _independent_axes(out.read_bytes(), tree)
    tips = json.loads(report.read_text())["tips"]
    for tip in TIPS:
        axes = tips[tip]["train"]["camera_mm"]
        for a in "xyz":
            assert axes[a]["rms"] == pytest.approx(expected[tip][a], rel=1e-6, abs=1e-9)
        assert axes["total"]["rms"] == pytest.approx(tips[tip]["train"]["position_rms_mm"])
        assert axes["x"]["count"] == tips[tip]["train"]["rows"] == 30
        assert "camera_mm" in tips[tip]["test"]
    assert main(["check", str(out), DATA, *ARGV, "--split", "train"]) == 0
    checked = capsys.readouterr().out
    for tip in TIPS:
        rms = ", ".join(f"{expected[tip][a]:.4g}" for a in "xyz")
        line = f"    {tip} train per axis of {OBSERVER}: RMS x, y, z {rms} mm"
        assert line in checked.splitlines() and line in printed.splitlines()
        assert f"{tip} test per axis" in printed and f"{tip} test" not in checked
    world_out = tmp_path / "world.urdf"
    assert (
        main(["fit", *WORLD[:1], "tests/fixtures/dual_arm.csv", *WORLD[1:], "-o", str(world_out)])
        == 0
    )
    assert "per axis" not in capsys.readouterr().out  # a world tree: 3-D norms only
    world = urdfcal.load_tree_robot(WORLD[0], None, ["left_tool", "right_tool"])
    result = urdfcal.check_tree(
        world, urdfcal.read_tree_measurements("tests/fixtures/dual_arm.csv", world)
    )
    assert all("camera_mm" not in entry["train"] for entry in result["tips"].values())


def test_cli_plan_takes_three_stds_and_refuses_bad_ones(tmp_path, capsys):
    rows = tmp_path / "rows.csv"
    plan = ["plan", URDF, *ARGV, "--random", "24", "--candidates", "80", "-o", str(rows)]
    assert main([*plan, "--sigma-mm", "0.1,0.1,0.5"]) == 0
    said = "sigma x, y, z = 0.1, 0.1, 0.5 mm, 0.05 deg"
    assert said in capsys.readouterr().out and said in rows.read_text().splitlines()[1]
    refusals = [
        ([*plan, "--sigma-mm=0.1,0.5"], "sigma_mm takes one positive std (mm) or three"),
        ([*plan, "--sigma-mm=-0.1,0.1,0.5"], "observer frame), not (-0.1, 0.1, 0.5)"),
        (
            ["plan", *WORLD, "-o", str(rows), "--sigma-mm", "0.1,0.1,0.3"],
            "--sigma-mm takes one value (the tracker's) with several --tip",
        ),
        (
            ["plan", "sample_robots/puma560.urdf", "-o", str(rows), "--sigma-mm", "0.1,0.1,0.3"],
            "only with --observer, for --kind tracker",
        ),
    ]
    assert_refused(capsys, refusals, rows)


def test_library_refuses_bad_stds(tree):
    rng = np.random.default_rng(0)
    for bad in ((0.1, 0.2), (0.1, -0.1, 0.2), -0.1):
        with pytest.raises(urdfcal.MeasurementError, match="sigma_mm"):
            urdfcal.plan_tree(tree, 24, rng, candidates=20, sigma_mm=bad)
    world = urdfcal.load_tree_robot(WORLD[0], None, ["left_tool", "right_tool"])
    with pytest.raises(urdfcal.MeasurementError, match="need an observer"):
        urdfcal.plan_tree(world, 24, rng, candidates=20, sigma_mm=DEPTH)
    with pytest.raises(urdfcal.UrdfcalError, match="only with --observer"):
        urdfcal.PlanOptions(sigma_mm=DEPTH).checked()  # type: ignore[arg-type]
