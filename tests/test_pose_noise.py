"""Gaussian pose noise in the measurement frame (simulate.truth.add_gaussian_pose_noise)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from urdfcal.model.spatial import rotvecs_from_rotations, transforms_from
from urdfcal.simulate.camera import add_camera_noise
from urdfcal.simulate.truth import add_gaussian_pose_noise


def _poses(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rotations = Rotation.random(count, random_state=rng).as_matrix()
    return transforms_from(rotations, rng.uniform(-1.0, 1.0, (count, 3)))


def test_stds_are_those_asked_per_axis_of_the_frame():
    poses = _poses(20_000, 0)
    noisy = add_gaussian_pose_noise(
        poses, np.random.default_rng(1), sigma_mm=(0.1, 0.2, 0.5), sigma_deg=0.05
    )
    moved_mm = (noisy[:, :3, 3] - poses[:, :3, 3]) * 1000.0
    np.testing.assert_allclose(moved_mm.std(axis=0), [0.1, 0.2, 0.5], rtol=0.03)
    turn = noisy[:, :3, :3] @ np.swapaxes(poses[:, :3, :3], 1, 2)
    turn_deg = np.degrees(rotvecs_from_rotations(turn))
    np.testing.assert_allclose(turn_deg.std(axis=0), [0.05] * 3, rtol=0.03)
    assert np.abs(turn_deg.mean(axis=0)).max() < 0.003 and np.abs(moved_mm.mean()) < 0.01
    np.testing.assert_array_equal(noisy[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (len(poses), 1)))


def test_the_turn_is_on_the_left_whatever_the_pose():
    """The same draws move two sets of poses by the same frame turn and the same shift."""
    a, b = _poses(50, 2), _poses(50, 3)
    noisy_a = add_gaussian_pose_noise(a, np.random.default_rng(4), sigma_mm=0.3, sigma_deg=1.0)
    noisy_b = add_gaussian_pose_noise(b, np.random.default_rng(4), sigma_mm=0.3, sigma_deg=1.0)
    left_a = noisy_a[:, :3, :3] @ np.swapaxes(a[:, :3, :3], 1, 2)
    left_b = noisy_b[:, :3, :3] @ np.swapaxes(b[:, :3, :3], 1, 2)
    np.testing.assert_allclose(left_a, left_b, atol=1e-14)
    shift_a, shift_b = noisy_a[:, :3, 3] - a[:, :3, 3], noisy_b[:, :3, 3] - b[:, :3, 3]
    np.testing.assert_allclose(shift_a, shift_b, atol=1e-15)
    assert np.all(np.linalg.norm(shift_a, axis=1) > 0)


def test_zero_stds_leave_the_poses_and_one_std_is_three_equal_ones():
    poses = _poses(30, 5)
    same = add_gaussian_pose_noise(poses, np.random.default_rng(6), sigma_mm=0.0, sigma_deg=0.0)
    np.testing.assert_array_equal(same, poses)
    one = add_gaussian_pose_noise(poses, np.random.default_rng(7), sigma_mm=0.2, sigma_deg=0.1)
    three = add_gaussian_pose_noise(
        poses, np.random.default_rng(7), sigma_mm=(0.2, 0.2, 0.2), sigma_deg=0.1
    )
    np.testing.assert_array_equal(one, three)


def test_camera_noise_is_the_gaussian_noise_in_the_camera_frame():
    poses = _poses(30, 8)
    camera = add_camera_noise(poses, np.random.default_rng(9), (0.05, 0.05, 0.5), 0.02)
    frame = add_gaussian_pose_noise(
        poses, np.random.default_rng(9), sigma_mm=(0.05, 0.05, 0.5), sigma_deg=0.02
    )
    np.testing.assert_array_equal(camera, frame)


def test_the_stds_are_keyword_only():
    with pytest.raises(TypeError):
        add_gaussian_pose_noise(_poses(2, 0), np.random.default_rng(0), 0.1, 0.05)
