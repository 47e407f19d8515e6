"""The pixel fit (issue 21): exact recovery from noise-free corners and the analytic
Jacobian (held-out reprojection at the noise level: tests/test_pixels_api.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import urdfcal
from urdfcal.identify.parameters import Layout, blocks_for
from urdfcal.identify.pixel_residuals import Corners, PixelLayout, evaluate
from urdfcal.identify.pixels import fit_pixels, image_rms
from urdfcal.model.board import parse_board
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import invert_transforms
from urdfcal.simulate.pixels import DEFAULT_INTRINSICS, corner_measurements, simulate_corners
from urdfcal.simulate.truth import perturb_robot, random_configs

pytest.importorskip("cv2")

ROBOTS = Path(__file__).resolve().parent.parent / "sample_robots"
BOARD = parse_board("charuco:7x5:0.04:0.03:DICT_5X5_100")


def _simulation(camera_on: str, noise_px: float, images: int = 24, test: int = 8, seed: int = 1):
    robot = urdfcal.load_robot(ROBOTS / "puma560.urdf")
    chain = robot.chain
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng, offset_mm=1.0, angle_deg=0.1)
    q, image, corner, uv, frames = simulate_corners(
        truth.chain.fk,
        lambda k: random_configs(chain, k, rng),
        rng,
        board=BOARD,
        camera_on=camera_on,
        images=images + test,
        noise_px=noise_px,
    )
    data = corner_measurements(chain.joints, q, image, corner, uv, BOARD, (640, 480), test)
    return chain, truth, frames, data


def _true_measured(truth, frames, q: np.ndarray) -> np.ndarray:
    """world_T_measured of the truth: board_T_camera or camera_T_board (N, 4, 4)."""
    return invert_transforms(frames.fixed) @ truth.chain.fk(q) @ frames.mount


@pytest.mark.parametrize("camera_on", ["tip", "world"])
def test_noise_free_corners_recover_the_truth(camera_on):
    """With the intrinsics fitted from calibrateCamera's start (given intrinsics: the API
    tests)."""
    fit_intrinsics = True
    chain, truth, frames, data = _simulation(camera_on, 0.0, images=16, test=4)
    fit = fit_pixels(
        CpcModel.from_chain(chain),
        data.train,
        camera_on=camera_on,
        intrinsics=None if fit_intrinsics else DEFAULT_INTRINSICS,
        fit_intrinsics=fit_intrinsics,
    )
    assert fit.calibrated.rank == fit.calibrated.size == 30 + 9 * fit_intrinsics
    q = random_configs(chain, 50, np.random.default_rng(5))  # anywhere, not only in view
    got, want = fit.calibrated.model.fk(q), _true_measured(truth, frames, q)
    assert np.max(np.abs(got[:, :3, 3] - want[:, :3, 3])) < 1e-9  # m
    assert np.max(np.abs(got[:, :3, :3] - want[:, :3, :3])) < 1e-9  # rad
    scale = np.maximum(np.abs(DEFAULT_INTRINSICS.values), 1.0)
    error = np.abs(fit.calibrated.intrinsics.values - DEFAULT_INTRINSICS.values) / scale
    assert np.max(error) < 1e-9
    assert (
        image_rms(fit.calibrated.model, fit.calibrated.intrinsics, data.test, camera_on)[1] < 1e-9
    )
    # the nominal kinematics cannot reach the corners: the kinematic errors show
    assert fit.nominal.sigma_px > 0.3


@pytest.mark.parametrize("camera_on", ["tip", "world"])
def test_jacobian_matches_central_differences(camera_on):
    from urdfcal.identify.pixel_start import board_poses, start_model

    chain, _, _, data = _simulation(camera_on, 0.3, images=6, test=0)
    corners = Corners.of(data)
    images, poses = board_poses(corners, DEFAULT_INTRINSICS)
    start = start_model(CpcModel.from_chain(chain), corners.q[images], poses, camera_on)
    layout = PixelLayout(
        Layout(start, blocks_for(start, True), None, None),
        DEFAULT_INTRINSICS.values,
        tuple(range(9)),
    )
    theta = np.random.default_rng(2).normal(size=layout.size) * 1e-3
    z, J = evaluate(layout, corners, theta, camera_on)
    assert np.all(np.abs(z) < 1e3)  # every corner in front of the camera
    numeric = np.empty_like(J)
    for k in range(layout.size):
        h = np.zeros(layout.size)
        h[k] = 1e-6
        plus = evaluate(layout, corners, theta + h, camera_on, jacobian=False)
        minus = evaluate(layout, corners, theta - h, camera_on, jacobian=False)
        numeric[:, k] = (plus - minus) / 2e-6
    assert np.max(np.abs(J)) > 1.0
    assert np.max(np.abs(numeric - J)) < 1e-5 * np.max(np.abs(J))
