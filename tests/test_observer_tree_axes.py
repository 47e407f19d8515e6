"""A std per camera axis on an observer tree (``--observer LINK --tip A --tip B --sigma-mm
X,Y,Z``): the position residuals, in the observer's frame, in three noise groups (x, y, z)
with an exact Jacobian; noise-free rows still recovered through the written URDF; a depth
std five times the image's weighted as such beats one std on every axis; the report, the
CLI and the refusals."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import urdfcal
from tests.conftest import central_differences
from tests.test_observer_trees import OBSERVER, TIPS, URDF, _both_paths
from urdfcal.cli import main
from urdfcal.data.tree_data import TreeData
from urdfcal.identify.jacobian import evaluate
from urdfcal.identify.observations import Observations
from urdfcal.identify.tree_fit import start_models
from urdfcal.identify.tree_layout import TreeLayout
from urdfcal.simulate.tree_truth import tree_configs

DATA = "tests/fixtures/dual_arm_head.csv"  # the ready file (noisy rows of both tips)
WORLD_URDF, WORLD_CSV = "tests/fixtures/dual_arm.urdf", "tests/fixtures/dual_arm.csv"
#: x, y, z noise stds (mm) of the observer frame: depth five times worse than the image.
DEPTH = (0.1, 0.1, 0.5)


@pytest.fixture(scope="module")
def tree():
    return urdfcal.load_tree_robot(URDF, None, TIPS, observer=OBSERVER)


@pytest.mark.parametrize("position_only", [False, True])
def test_per_axis_residuals_and_their_jacobian_are_exact(tree, position_only):
    """Central differences of the tree's stacked residuals (poses; plain tip points with
    their free points), and each axis group is the plain residual of that coordinate of
    the observer frame over its own std."""
    sim = urdfcal.simulate_tree(tree, rows=10, test=0, seed=1, position_only=position_only)
    train = [sim.measured.of_tip(tree, k) for k in range(2)]
    _, models, targets = start_models(tree, train, np.eye(4))
    layout = TreeLayout.of(tree, models, not position_only, targets=targets)
    axes = [replace(Observations.from_data(d), axes=True) for d in train]
    sigma = np.array([1e-4, 2e-4, 5e-4, 1e-3][: 3 if position_only else 4])
    rng = np.random.default_rng(2)
    theta = rng.normal(size=layout.size) * 1e-2
    z, J = layout.evaluate(axes, theta, sigma)
    numeric = central_differences(lambda t: layout.evaluate(axes, t, sigma, jacobian=False), theta)
    assert np.max(np.abs(J - numeric)) < 1e-7 * np.max(np.abs(J))
    groups = layout.groups(axes)
    assert len(groups) == len(sigma)
    unit = np.array([1.0, *sigma[3:]])
    plain = []
    for part, cols, d in zip(layout.layouts, layout.columns, train, strict=True):
        obs = Observations.from_data(d)
        plain.append((evaluate(part, obs, theta[cols], unit, jacobian=False), obs.n_residuals))
    per = 3 if position_only else 6  # residuals per row (or seen point)
    for a in range(3):  # the residuals of coordinate a, chain by chain, over its std
        expected = np.concatenate([r[a * (n // per) : (a + 1) * (n // per)] for r, n in plain])
        np.testing.assert_allclose(z[groups[a]], expected / sigma[a], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("position_only", [False, True])
def test_noise_free_rows_recovered_with_three_stds(tree, position_only):
    sim = urdfcal.simulate_tree(
        tree, rows=48, test=0, seed=3, noise_mm=0.0, noise_deg=0.0, position_only=position_only
    )
    sigma_deg = None if position_only else 0.05
    cal = urdfcal.fit_tree(tree, sim.measured, sigma_mm=DEPTH, sigma_deg=sigma_deg, model="full")
    assert cal.report["sigma"]["sigma_mm_camera"] == dict(zip("xyz", DEPTH))
    q, _ = tree_configs(tree, 8, np.random.default_rng(9))
    for _, got, true in _both_paths(tree, cal.export.text, sim.truth.text, q):
        assert np.max(np.abs(got[:, :3, 3] - true[:, :3, 3])) < 1e-9
        if not position_only:
            assert np.max(np.abs(got[:, :3, :3] - true[:, :3, :3])) < 1e-9


def _depth_noisy(tree, seed: int) -> tuple[object, TreeData]:
    """48 pose rows of a true tree (seed ``seed``), orientation noise 0.05 deg, position
    noise N(0, DEPTH mm) along x, y, z of the observer frame (added here)."""
    sim = urdfcal.simulate_tree(tree, rows=48, test=0, seed=seed, noise_mm=0.0, noise_deg=0.05)
    data = sim.measured.data
    poses = data.poses.copy()
    rng = np.random.default_rng(100 + seed)
    poses[:, :3, 3] += rng.normal(size=(len(poses), 3)) * np.array(DEPTH) / 1000.0
    return sim.truth.tree, TreeData(replace(data, poses=poses), sim.measured.tip)


def _true_error(tree, cal, truth, q: np.ndarray) -> float:
    """RMS (m) over configurations ``q`` and both tips of the fitted tip positions'
    distance to the true ones, in the observer frame."""
    errors = []
    for k in range(2):
        qk = q[:, tree.columns(k)]
        fitted, true = cal.fit.models[k].fk(qk), truth.chains[k].fk(qk)
        errors.append(np.linalg.norm(fitted[:, :3, 3] - true[:, :3, 3], axis=1))
    return float(np.sqrt(np.mean(np.concatenate(errors) ** 2)))


@pytest.mark.slow  # a statistical check over seeded truths (make test-slow)
def test_per_axis_weighting_beats_one_std_on_every_axis(tree):
    """Depth noise five times the image's: weighting each axis by its own std gives a
    lower error against the true tree than one std (the three's RMS) on all axes, on
    average over three seeds (about 0.6 of it)."""
    q, _ = tree_configs(tree, 200, np.random.default_rng(7))
    flat = float(np.sqrt(np.mean(np.square(DEPTH))))
    axes_error, flat_error = [], []
    for seed in range(3):
        truth, rows = _depth_noisy(tree, seed)
        for sigma_mm, out in ((DEPTH, axes_error), (flat, flat_error)):
            cal = urdfcal.fit_tree(tree, rows, sigma_mm=sigma_mm, sigma_deg=0.05, model="full")
            out.append(_true_error(tree, cal, truth, q))
    assert np.mean(axes_error) < 0.8 * np.mean(flat_error)


def test_an_outlier_is_listed_and_orientation_estimated(tree):
    truth, rows = _depth_noisy(tree, 5)
    rows.data.poses[7, 2, 3] += 0.01  # 10 mm in depth: 20 of its stds
    cal = urdfcal.fit_tree(tree, rows, sigma_mm=DEPTH, model="full", accept_poor_fit=True)
    tip = TIPS[rows.tip[7]]
    lines = [o["line"] for o in cal.report["tips"][tip]["outliers"]]
    assert int(rows.data.lines[7]) in lines
    sigma = cal.report["sigma"]
    assert sigma["estimated"] and sigma["orientation_deg"] == pytest.approx(0.05 / 3**0.5, 0.3)
    assert sigma["position_mm"] == pytest.approx(float(np.sqrt(np.mean(np.square(DEPTH)))))


def test_library_fit_takes_three_stds_and_a_world_tree_refuses_them(tree):
    rows = urdfcal.read_tree_measurements(DATA, tree)
    options = urdfcal.FitOptions(sigma_mm=(0.05, 0.05, 0.2), model="full")
    cal = urdfcal.fit(tree, rows, options)
    assert cal.report["sigma"]["sigma_mm_camera"] == {"x": 0.05, "y": 0.05, "z": 0.2}
    for bad in ((0.1, 0.2), (0.1, -0.1, 0.2)):
        with pytest.raises(urdfcal.MeasurementError, match="three"):
            urdfcal.fit(tree, rows, replace(options, sigma_mm=bad))
    world = urdfcal.load_tree_robot(WORLD_URDF, None, ["left_tool", "right_tool"])
    measured = urdfcal.read_tree_measurements(WORLD_CSV, world)
    with pytest.raises(urdfcal.MeasurementError, match="need an observer"):
        urdfcal.fit(world, measured, options)


def test_cli_three_stds_report_and_bad_values(tmp_path, capsys):
    argv = ["--observer", OBSERVER, "--tip", TIPS[0], "--tip", TIPS[1]]
    out, report = tmp_path / "cal.urdf", tmp_path / "r.json"
    fit = ["fit", URDF, DATA, *argv, "-o", str(out), "--report", str(report), "--model", "full"]
    assert main([*fit, "--sigma-mm", "0.05,0.05,0.2"]) == 0
    assert "noise std x, y, z 0.05, 0.05, 0.2 mm" in capsys.readouterr().out
    sigma = json.loads(report.read_text())["sigma"]
    assert sigma["sigma_mm_camera"] == {"x": 0.05, "y": 0.05, "z": 0.2}
    assert sigma["position_mm"] == pytest.approx(float(np.sqrt((0.05**2 * 2 + 0.2**2) / 3)))
    for bad, said in (("-0.1,0.1,0.3", "not (-0.1, 0.1, 0.3)"), ("0.1,0.3", "not (0.1, 0.3)")):
        bad_out = tmp_path / "bad.urdf"
        assert main(["fit", URDF, DATA, *argv, "-o", str(bad_out), f"--sigma-mm={bad}"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and said in err and not bad_out.exists()
    world = [WORLD_URDF, WORLD_CSV, "--tip", "left_tool", "--tip", "right_tool"]
    bad_out = tmp_path / "world.urdf"
    assert main(["fit", *world, "--sigma-mm", "0.1,0.1,0.3", "-o", str(bad_out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("--sigma-mm takes one value (the tracker's) with several --tip")
    assert len(err.splitlines()) == 1 and not bad_out.exists()
