"""A std per camera axis with ONE observer tip and point rows (``fit --observer LINK --tip
T --sigma-mm X,Y,Z`` on target or tip-position columns): the points are read as they are
(the targets in the observer frame, the chain from the observer to the tip) and fitted in
three noise groups, x, y, z of the observer frame, as an observer tree's; noise-free rows
recovered, depth noise five times the image's weighted as such beats one std, the report
and summary show the per-axis stds, the library gives the CLI's bytes, a world tracker
still refuses three values, and ``plan --position-only`` with three stds predicts what
such fits achieve."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import assert_refused, central_differences

import urdfcal
from tests.test_observer import CAMERA, TARGET, URDF
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.design.prediction import predict_accuracy
from urdfcal.identify.jacobian import evaluate
from urdfcal.identify.observations import Observations
from urdfcal.identify.parameters import Layout, blocks_for, target_basis
from urdfcal.model.cpc import CpcModel
from urdfcal.observing import fit_observer, load_observer_robot
from urdfcal.planning import PlanOptions, plan_poses
from urdfcal.robot.document import parse_document
from urdfcal.simulate.path_truth import perturb_path
from urdfcal.simulate.truth import random_configs

#: x, y, z noise stds (mm) of the observer frame: depth five times worse than the image.
DEPTH = (0.1, 0.1, 0.5)
#: Three targets on the tip link (m, its frame).
TARGETS = np.array([[0.03, 0.06, -0.04], [0.02, -0.07, -0.05], [0.04, 0.05, 0.03]])
ARGV = ["--observer", CAMERA, "--tip", TARGET]


@pytest.fixture(scope="module")
def robot() -> urdfcal.Robot:
    return load_observer_robot(URDF, CAMERA, TARGET)


def _seen(chain, q: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(N, K, 3) m: the ``targets`` (K, 3, tip frame) in the observer frame at ``q``."""
    T = chain.fk(q)
    return np.einsum("nij,kj->nki", T[:, :3, :3], targets) + T[:, None, :3, 3]


def _rows(robot, seed: int, count: int, noise: bool = True):
    """A true robot drawn with ``seed``, ``count`` random configurations and the three
    targets seen there, with Gaussian noise of DEPTH along x, y, z of the observer frame."""
    rng = np.random.default_rng(200 + seed)
    truth = perturb_path(robot.chain, rng)
    q = random_configs(robot.chain, count, rng, 0.05)
    points = _seen(truth.chain, q, TARGETS)
    if noise:
        points = points + rng.normal(size=points.shape) * np.array(DEPTH) / 1000.0
    ids = ("1", "2", "3")
    return truth, Measurements.of_rows(robot.chain.joints, q, points=points, target_ids=ids)


def test_the_per_axis_jacobian_of_targets_is_exact(robot):
    """Central differences of target residuals read per axis (``data.axes``): three noise
    groups, each coordinate's residuals the plain ones over its own std."""
    _, data = _rows(robot, 0, 8, noise=False)
    obs = Observations.from_data(replace(data, axes=True))
    assert obs.axes and len(obs.groups()) == 3
    model = CpcModel.from_chain(robot.chain)
    basis = target_basis(model, TARGETS, True)
    layout = Layout(model, blocks_for(model, False, "all"), TARGETS, basis)
    sigma = np.array([1e-4, 2e-4, 5e-4])
    theta = np.random.default_rng(2).normal(size=layout.size) * 1e-2
    z, J = evaluate(layout, obs, theta, sigma)
    numeric = central_differences(lambda t: evaluate(layout, obs, t, sigma, jacobian=False), theta)
    assert np.max(np.abs(J - numeric)) < 1e-7 * np.max(np.abs(J))
    plain = evaluate(layout, replace(obs, axes=False), theta, np.ones(1), jacobian=False)
    for a, group in enumerate(obs.groups()):
        np.testing.assert_allclose(z[group], plain[group] / sigma[a], rtol=1e-12, atol=0)


@pytest.mark.parametrize("measured_frame", ["tip", "estimate"])
def test_noise_free_points_recovered_with_three_stds(robot, measured_frame):
    """The written URDF (with the sensor frame, estimated) and the reported targets place
    every target where the truth does, to 1e-9 m; the stds are reported per axis."""
    truth, data = _rows(robot, 1, 40, noise=False)
    options = urdfcal.FitOptions(sigma_mm=DEPTH, measured_frame=measured_frame)
    cal = fit_observer(robot, data, options)
    assert cal.report["refinement"]["sigma_mm_camera"] == dict(zip("xyz", DEPTH))
    assert cal.report["chain"]["base"] == CAMERA  # read as they are, observer to tip
    q = random_configs(robot.chain, 20, np.random.default_rng(9), 0.05)
    written = robot.chain.reread(parse_document(cal.urdf_text, URDF))
    targets = np.array([cal.report["targets"][t]["tip_xyz_m"] for t in ("1", "2", "3")])
    got = _seen(written, q, targets)
    if measured_frame == "estimate":  # the observer link in the sensor frame
        got = got @ cal.world_T_base[:3, :3].T + cal.world_T_base[:3, 3]
    assert np.max(np.abs(got - _seen(truth.chain, q, TARGETS))) < 1e-9


def _mean_error(cal, truth, q: np.ndarray) -> float:
    """Mean 3-D error (mm) of the fitted model's targets against the truth's at ``q``."""
    fitted = _seen(cal.calibration.model, q, cal.calibration.targets)
    return 1000.0 * float(np.mean(np.linalg.norm(fitted - _seen(truth.chain, q, TARGETS), axis=2)))


@pytest.mark.slow  # a statistical check over seeded truths (make test-slow)
def test_depth_noise_weighted_per_axis_beats_one_std(robot):
    """Depth noise 5x the image noise, 30 rows of three targets, 4 seeded truths: the fit
    with the three stds places the targets better than with one (their RMS, 0.3 mm) on
    every truth; mean 3-D error over 300 random configurations 0.135 against 0.243 mm
    (ratio 0.55; 8 truths: 0.131 against 0.256)."""
    q = random_configs(robot.chain, 300, np.random.default_rng(5), 0.05)
    rms = float(np.sqrt(np.mean(np.square(DEPTH))))
    errors = []
    for seed in range(4):
        truth, data = _rows(robot, seed, 30)
        errors.append(
            [
                _mean_error(fit_observer(robot, data, urdfcal.FitOptions(sigma_mm=s)), truth, q)
                for s in (DEPTH, rms)
            ]
        )
    per_axis, one = np.array(errors).T
    assert np.all(per_axis < one), errors
    assert np.mean(per_axis) < 0.7 * np.mean(one), errors


def test_cli_fit_reads_points_per_axis_as_the_library(robot, tmp_path, capsys):
    csv, out, report = tmp_path / "p.csv", tmp_path / "o.urdf", tmp_path / "r.json"
    simulate = ["simulate", str(URDF), *ARGV, "-o", str(csv), "--targets", "3"]
    assert main([*simulate, "--random", "40", "--seed", "1", "--noise-mm", "0.05"]) == 0
    capsys.readouterr()
    fit = ["fit", str(URDF), str(csv), *ARGV, "-o", str(out), "--report", str(report)]
    assert main([*fit, "--sigma-mm", "0.1,0.1,0.5"]) == 0
    printed = capsys.readouterr().out
    assert "σ camera x, y, z = 0.1, 0.1, 0.5 mm (given)" in printed
    assert "in the camera frame, rms x, y, z" in printed
    written = json.loads(report.read_text())
    assert written["refinement"]["sigma_mm_camera"] == {"x": 0.1, "y": 0.1, "z": 0.5}
    assert written["refinement"]["sigma_mm"] == pytest.approx(0.3)
    calibrated = written["residuals"]["train"]["calibrated"]
    axes = calibrated["camera_mm"]
    assert axes["total"] == calibrated["position_mm"]  # the same points, per axis
    assert all(axes[a]["count"] == calibrated["position_mm"]["count"] for a in "xyz")
    assert "camera_mm" in written["residuals"]["test"]["calibrated"]
    assert written["observer"]["observer"] == CAMERA and written["chain"]["base"] == CAMERA
    data = urdfcal.read_measurements(csv, robot)
    cal = urdfcal.fit(robot, data, urdfcal.FitOptions(sigma_mm=DEPTH))
    assert cal.urdf_text == out.read_bytes()


def test_pose_rows_with_three_stds_are_read_as_a_camera_s(robot, tmp_path, capsys):
    """The plain robot's pose rows with three stds: fit_observer reads them as a camera's
    (camera_rows), the bytes of the chain read from the target to the camera with the
    rows read world-in-tip, and of the CLI."""
    csv, out = tmp_path / "cam.csv", tmp_path / "cam.urdf"
    simulate = ["simulate", str(URDF), *ARGV, "-o", str(csv), "--kind", "camera"]
    assert main([*simulate, "--random", "30", "--test", "0", "--far-m", "1.5"]) == 0
    fit = ["fit", str(URDF), str(csv), *ARGV, "-o", str(out), "--quiet"]
    assert main([*fit, "--sigma-mm", "0.1,0.1,0.5"]) == 0
    options = urdfcal.FitOptions(sigma_mm=DEPTH)
    plain = fit_observer(robot, urdfcal.read_measurements(csv, robot), options)
    camera = load_observer_robot(URDF, CAMERA, TARGET, camera=True)
    rows = urdfcal.read_measurements(csv, camera, pose_of="world-in-tip")
    assert plain.urdf_text == fit_observer(camera, rows, options).urdf_text == out.read_bytes()
    assert plain.report["chain"]["base"] == TARGET and plain.data.pose_of == "world-in-tip"


def test_a_world_tracker_still_refuses_three_stds(tmp_path, capsys):
    """Point rows without --observer: three values stay an error (exit 2, nothing
    written), in the library too; so are they for an observer's contact rows."""
    puma = "sample_robots/puma560.urdf"
    csv, out = tmp_path / "points.csv", tmp_path / "o.urdf"
    assert main(["simulate", puma, "-o", str(csv), "--targets", "2", "--random", "20"]) == 0
    plane = tmp_path / "plane.csv"
    assert main(["simulate", str(URDF), *ARGV, "-o", str(plane), "--kind", "plane"]) == 0
    fit = ["fit", puma, str(csv), "-o", str(out), "--sigma-mm", "0.1,0.1,0.5"]
    contact = ["fit", str(URDF), str(plane), *ARGV, "-o", str(out), "--sigma-mm=.1,.1,.5"]
    refusals = [
        (fit, "needs --pose-of world-in-tip"),
        (contact, "needs pose or point rows; these are plane contact data: give one value"),
    ]
    assert_refused(capsys, refusals, out)
    world = urdfcal.load_robot(puma)
    data = urdfcal.read_measurements(csv, world)
    with pytest.raises(urdfcal.MeasurementError, match="needs --pose-of world-in-tip"):
        urdfcal.fit(world, data, urdfcal.FitOptions(sigma_mm=DEPTH))


def _achieved(robot, q: np.ndarray, seed: int, q_test: np.ndarray) -> float:
    """The mean 3-D error (mm) of the tip origin in the observer frame at ``q_test`` after
    a per-axis fit (``--model full``) of tip positions at ``q`` on a true robot drawn
    with ``seed``, with Gaussian noise of DEPTH along x, y, z of the observer frame."""
    rng = np.random.default_rng(100 + seed)
    truth = perturb_path(robot.chain, rng)
    points = truth.chain.fk(q)[:, None, :3, 3]
    points = points + rng.normal(size=points.shape) * np.array(DEPTH) / 1000.0
    data = Measurements.of_rows(robot.chain.joints, q, points=points)
    fitted = fit_observer(robot, data, urdfcal.FitOptions(sigma_mm=DEPTH, model="full"))
    written = robot.chain.reread(parse_document(fitted.urdf_text, URDF))
    error = written.fk(q_test)[:, :3, 3] - truth.chain.fk(q_test)[:, :3, 3]
    return 1000.0 * float(np.mean(np.linalg.norm(error, axis=1)))


@pytest.mark.slow  # a statistical check over seeded truths (make test-slow)
def test_position_plan_with_three_stds_reaches_its_prediction(robot):
    """30 positions from 200 candidates planned with DEPTH, 12 seeded truths (one truth's
    error is 0.80 to 1.68 times the prediction): the mean error of the per-axis fits is
    within 25 % of the predicted (0.169 against 0.172 mm);
    one std on every axis (the three's RMS) predicts 0.35 mm for the same rows."""
    options = PlanOptions(random=30, candidates=200, sigma_mm=DEPTH, position_only=True)
    planned = plan_poses(robot, options)
    accuracy = planned.plan.accuracy
    assert accuracy.sigma_mm == DEPTH
    assert "σ x, y, z = 0.1, 0.1, 0.5 mm)" in accuracy.describe()
    q_test = random_configs(robot.chain, 300, np.random.default_rng(5), 0.05)
    achieved = float(np.mean([_achieved(robot, planned.plan.q, s, q_test) for s in range(12)]))
    assert abs(achieved / accuracy.mean_mm - 1.0) < 0.25, (achieved, accuracy.mean_mm)
    rms = float(np.sqrt(np.mean(np.square(DEPTH))))
    model = CpcModel.from_chain(robot.chain)
    one = predict_accuracy(model, planned.plan.q, q_test, sigma_mm=rms, pose=False)
    assert achieved / one.mean_mm < 0.75, (achieved, one.mean_mm)


def test_cli_plan_takes_three_stds_for_positions(tmp_path, capsys):
    rows = tmp_path / "rows.csv"
    plan = ["plan", str(URDF), *ARGV, "--random", "16", "--candidates", "60", "-o", str(rows)]
    assert main([*plan, "--position-only", "--sigma-mm", "0.1,0.1,0.5"]) == 0
    printed = capsys.readouterr().out
    assert "D-optimal for positions" in printed
    assert "(σ x, y, z = 0.1, 0.1, 0.5 mm)" in printed
    assert "(sigma x, y, z = 0.1, 0.1, 0.5 mm)" in rows.read_text().splitlines()[4]
