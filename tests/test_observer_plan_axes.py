"""A std per camera axis in ``plan --observer LINK --tip A`` (one tip): rows planned with
``--sigma-mm X,Y,Z`` and fitted as ``fit --observer --sigma-mm X,Y,Z`` fits them (the
chain read from the target to the camera, the rows as a camera's) reach the predicted
accuracy (seeded simulation); three equal stds plan as one; three values without an
observer or for other kinds, and bad values are one-line errors with nothing written
(positions with three stds: tests/test_observer_point_axes.py)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_refused

import urdfcal
from tests.test_observer import CAMERA, TARGET, URDF
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.design.prediction import predict_accuracy
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import invert_transforms
from urdfcal.observing import load_observer_robot
from urdfcal.planning import THREE_SIGMAS, PlanOptions, plan_poses
from urdfcal.robot.document import parse_document
from urdfcal.simulate.camera import add_camera_noise
from urdfcal.simulate.path_truth import perturb_path
from urdfcal.simulate.truth import random_configs

#: x, y, z noise stds (mm) of the observer frame: depth five times worse than the image.
DEPTH = (0.1, 0.1, 0.5)
SIGMA_DEG = 0.05
ARGV = ["--observer", CAMERA, "--tip", TARGET]


@pytest.fixture(scope="module")
def robot() -> urdfcal.Robot:
    return load_observer_robot(URDF, CAMERA, TARGET)


@pytest.fixture(scope="module")
def camera() -> urdfcal.Robot:
    """The chain as ``fit --observer --sigma-mm X,Y,Z`` reads it: target to camera."""
    return load_observer_robot(URDF, CAMERA, TARGET, camera=True)


def _achieved(robot, camera, q: np.ndarray, seed: int, q_test: np.ndarray) -> float:
    """The mean 3-D error (mm) of the target in the camera frame at ``q_test`` after a fit
    with the stds DEPTH, SIGMA_DEG (the complete minimal set) from rows at ``q`` on a true
    robot drawn with ``seed``, with Gaussian noise of DEPTH along x, y, z of the camera."""
    rng = np.random.default_rng(100 + seed)
    truth = perturb_path(robot.chain, rng)
    poses = truth.chain.fk(q)  # camera_T_target
    noisy = add_camera_noise(poses, rng, DEPTH, SIGMA_DEG)
    columns = [robot.joint_names.index(name) for name in camera.joint_names]
    data = Measurements.of_rows(  # world-in-tip rows hold world_T_measured: target_T_camera
        camera.chain.joints, q[:, columns], poses=invert_transforms(noisy), pose_of="world-in-tip"
    )
    options = urdfcal.FitOptions(sigma_mm=DEPTH, sigma_deg=SIGMA_DEG, model="full")
    fitted = urdfcal.fit(camera, data, options)
    written = robot.chain.reread(parse_document(fitted.urdf_text, URDF))
    error = written.fk(q_test)[:, :3, 3] - truth.chain.fk(q_test)[:, :3, 3]
    return 1000.0 * float(np.mean(np.linalg.norm(error, axis=1)))


@pytest.mark.slow  # a statistical check over seeded truths (make test-slow)
def test_rows_planned_and_fitted_per_axis_reach_the_prediction(robot, camera):
    """30 poses from 200 candidates, 12 seeded truths (one truth's error is 0.65 to 1.8
    times the prediction): the mean error of the fits over random configurations (as the
    prediction draws them) is within 25 % of the predicted (0.169 against 0.164 mm); the
    same rows predicted with one std on every axis (the three's RMS) overstate it
    (0.30 mm)."""
    planned = plan_poses(
        robot, PlanOptions(random=30, candidates=200, sigma_mm=DEPTH, sigma_deg=SIGMA_DEG)
    )
    accuracy = planned.plan.accuracy
    assert accuracy.sigma_mm == DEPTH
    assert "σ x, y, z = 0.1, 0.1, 0.5 mm, 0.05°" in accuracy.describe()
    q_test = random_configs(robot.chain, 300, np.random.default_rng(5), 0.05)
    achieved = float(
        np.mean([_achieved(robot, camera, planned.plan.q, s, q_test) for s in range(12)])
    )
    assert abs(achieved / accuracy.mean_mm - 1.0) < 0.25, (achieved, accuracy.mean_mm)
    rms = float(np.sqrt(np.mean(np.square(DEPTH))))  # one std on every axis misstates it
    one = predict_accuracy(
        CpcModel.from_chain(robot.chain), planned.plan.q, q_test, sigma_mm=rms, sigma_deg=SIGMA_DEG
    )
    assert achieved / one.mean_mm < 0.75, (achieved, one.mean_mm)


def test_three_equal_stds_plan_as_one(robot):
    """x = y = z picks the same poses and predicts the same accuracy as one std, for the
    D-optimal plan and the per-joint protocol."""
    for size in ({"random": 16, "candidates": 80}, {"per_joint": 2}):
        plans = [
            plan_poses(robot, PlanOptions(sigma_mm=s, **size)).plan  # type: ignore[arg-type]
            for s in (0.2, (0.2, 0.2, 0.2))
        ]
        np.testing.assert_array_equal(plans[0].q, plans[1].q)
        assert plans[1].log_det == pytest.approx(plans[0].log_det, rel=1e-12)
        a, b = plans[0].accuracy, plans[1].accuracy
        assert (b.mean_mm, b.rms_mm, b.max_mm) == pytest.approx(
            (a.mean_mm, a.rms_mm, a.max_mm), rel=1e-9
        )


def test_per_axis_weighting_is_the_rows_over_their_stds(robot):
    """design_jacobian with three stds: each configuration's x, y, z rows are the 1 mm
    rows over their own std, the orientation rows unchanged (the fit's noise groups)."""
    from urdfcal.identify.jacobian import design_jacobian

    model = CpcModel.from_chain(robot.chain)
    q = random_configs(robot.chain, 5, np.random.default_rng(1), 0.05)
    unit, _ = design_jacobian(model, q, pose=True, sigma_mm=1.0)
    axes, _ = design_jacobian(model, q, pose=True, sigma_mm=DEPTH)
    scale = np.array([*(1.0 / np.array(DEPTH)), 1.0, 1.0, 1.0])
    np.testing.assert_allclose(axes, unit * np.tile(scale, 5)[:, None], rtol=1e-14, atol=0)
    with pytest.raises(ValueError, match=r"sigma_mm takes one positive std .*, not \(0.1, -0.1"):
        design_jacobian(model, q, pose=True, sigma_mm=(0.1, -0.1, 0.5))  # type: ignore


def test_cli_plan_takes_three_stds_and_refuses_bad_ones(tmp_path, capsys):
    rows = tmp_path / "rows.csv"
    plan = ["plan", str(URDF), *ARGV, "--random", "16", "--candidates", "60", "-o", str(rows)]
    assert main([*plan, "--sigma-mm", "0.1,0.1,0.5"]) == 0
    printed = capsys.readouterr().out
    assert "(σ x, y, z = 0.1, 0.1, 0.5 mm, 0.05°)" in printed
    assert "(sigma x, y, z = 0.1, 0.1, 0.5 mm, 0.05 deg)" in rows.read_text().splitlines()[4]
    puma = ["plan", "sample_robots/puma560.urdf", "-o", str(rows), "--sigma-mm", "0.1,0.1,0.3"]
    refusals = [
        ([*plan, "--sigma-mm=0.1,0.5"], "sigma_mm takes one positive std (mm) or three"),
        ([*plan, "--sigma-mm=-0.1,0.1,0.5"], "observer frame), not (-0.1, 0.1, 0.5)"),
        (puma, THREE_SIGMAS),
        ([*puma, "--kind", "plane", "--cells", "x.yaml"], THREE_SIGMAS),
        ([*puma, "--kind", "pixels"], THREE_SIGMAS),
    ]
    assert_refused(capsys, refusals, rows)


def test_library_takes_three_stds_with_an_observer_only(robot):
    options = PlanOptions(random=12, candidates=40, sigma_mm=DEPTH)
    assert options.checked(observer=True).sigma_mm == DEPTH
    puma = urdfcal.load_robot("sample_robots/puma560.urdf")
    with pytest.raises(urdfcal.UrdfcalError, match="only with --observer"):
        plan_poses(puma, options)
    for bad in ((0.1, 0.2), (0.1, 0.0, 0.2), (0.1, float("nan"), 0.2)):
        with pytest.raises(urdfcal.UrdfcalError, match="sigma_mm takes one positive std"):
            plan_poses(robot, PlanOptions(random=12, sigma_mm=bad))  # type: ignore[arg-type]
