"""The closed form of Shih, Hung & Lin: each equation on its own, then the whole procedure."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from urdfcal.errors import IdentificationError
from urdfcal.identify.closed_form import (
    base_by_svd,
    find_pairs,
    identify_closed_form,
    prismatic_axis,
    revolute_axis,
    revolute_rotation,
    revolute_sign,
    revolute_translation,
)
from urdfcal.model.cpc import CpcModel, joint_motions
from urdfcal.model.spatial import invert_transforms, transforms_from
from urdfcal.simulate.truth import add_pose_noise, perturb_robot, protocol_configs, random_configs


def rot_z(angles: np.ndarray) -> np.ndarray:
    """Rot_z(x) (M, 4, 4): the revolute Qi of the CPC model."""
    return joint_motions(np.asarray(angles, float)[:, None], np.ones(1), np.zeros(1, bool))[:, 0]


def trans_z(distances: np.ndarray) -> np.ndarray:
    """Trans_z(x) (M, 4, 4): the prismatic Qi of the CPC model."""
    return joint_motions(np.asarray(distances, float)[:, None], np.ones(1), np.ones(1, bool))[:, 0]


def _random_V(rng, uz_positive=True):
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    u[2] = abs(u[2]) if uz_positive else u[2]
    R = Rotation.from_euler("z", rng.uniform(-3, 3)).as_matrix() @ revolute_rotation(u)
    return transforms_from(R, rng.uniform(-0.5, 0.5, 3)), u


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_revolute_pair_equations(sign):
    """Eqs. (21)-(25) on exact data: A = Vi⁻¹ Rot_z(si Δq) Vi."""
    rng = np.random.default_rng(0)
    V, u = _random_V(rng)
    dq = np.array([0.7, -2.0, 2.9, 4.0])  # includes a move larger than π
    A = invert_transforms(V) @ rot_z(sign * dq) @ V
    u_hat = revolute_axis(A[:, :3, :3])
    np.testing.assert_allclose(u_hat, u, atol=1e-12)
    R = revolute_rotation(u_hat)
    np.testing.assert_allclose(R @ u, [0, 0, 1], atol=1e-12)
    assert revolute_sign(R, A[:, :3, :3], dq) == sign
    t = revolute_translation(R, A[:, :3, 3], dq, sign)
    # the recovered [R, (t, 0)] differs from V only by the redundant Rot_z·Trans_z on the left
    W = transforms_from(R, np.array([t[0], t[1], 0.0]))
    np.testing.assert_allclose(invert_transforms(W) @ rot_z(sign * dq) @ W, A, atol=1e-12)


def test_revolute_sign_is_not_fooled_by_moves_beyond_pi():
    rng = np.random.default_rng(1)
    V, u = _random_V(rng)
    dq = np.array([3.5, 4.5, 5.5])  # every wrapped angle has the opposite sign
    A = invert_transforms(V) @ rot_z(dq) @ V
    R = revolute_rotation(revolute_axis(A[:, :3, :3]))
    assert revolute_sign(R, A[:, :3, :3], dq) == 1.0


def test_revolute_sign_refuses_half_turns_only():
    A = rot_z(np.array([np.pi, -np.pi]))
    with pytest.raises(IdentificationError, match="180 degrees"):
        revolute_sign(np.eye(3), A[:, :3, :3], np.array([np.pi, -np.pi]))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_prismatic_pair_equations(sign):
    """Eqs. (16)-(18): t_A = si Δq u, u_z >= 0 fixes si."""
    rng = np.random.default_rng(2)
    V, u = _random_V(rng)
    dq = np.array([0.1, -0.25, 0.4])
    A = invert_transforms(V) @ trans_z(sign * dq) @ V
    np.testing.assert_allclose(A[:, :3, :3], np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)
    u_hat, s = prismatic_axis(A[:, :3, 3], dq)
    np.testing.assert_allclose(u_hat, u, atol=1e-12)
    assert s == sign


def test_base_by_svd_recovers_the_base():
    rng = np.random.default_rng(3)
    B = transforms_from(Rotation.random(random_state=rng).as_matrix(), rng.normal(size=3))
    K0 = transforms_from(
        Rotation.random(10, random_state=rng).as_matrix(), rng.normal(size=(10, 3))
    )
    np.testing.assert_allclose(base_by_svd(B @ K0, K0), B, atol=1e-12)


def test_find_pairs_groups_rows_with_equal_held_joints():
    q = np.array([[0.0, 1.0, 2.0], [0.0, 1.5, 2.0], [0.0, 1.0, 3.0], [0.5, 1.0, 3.0]])
    a, b = find_pairs(q, 0, 1e-6)
    assert len(a) == 6  # joint 1: all pairs
    a, b = find_pairs(q, 1, 1e-6)
    assert sorted(zip(a, b)) == [(0, 1), (0, 2), (1, 2)]
    a, b = find_pairs(q, 2, 1e-6)
    assert sorted(zip(a, b)) == [(0, 2)]


def _protocol(chain, seed=0, per_joint=7, noise=(0.0, 0.0)):
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    q = protocol_configs(chain, per_joint, rng)
    poses = truth.world_T_base @ truth.chain.fk(q)
    if noise != (0.0, 0.0):
        poses = add_pose_noise(poses, rng, *noise)
    q_test = random_configs(chain, 32, rng)
    return truth, q, poses, q_test, truth.world_T_base @ truth.chain.fk(q_test)


def test_noise_free_data_are_recovered_to_machine_precision(robot):
    """Held-out poses within 1e-9 m / 1e-9 rad on every sample robot, with no nominal value used."""
    _, chain = robot
    truth, q, poses, q_test, expected = _protocol(chain)
    model = identify_closed_form(CpcModel.from_chain(chain), q, poses).model
    got = model.fk(q_test)
    assert np.max(np.abs(got[:, :3, 3] - expected[:, :3, 3])) < 1e-9
    assert np.max(np.abs(got[:, :3, :3] - expected[:, :3, :3])) < 1e-9


def test_closed_form_uses_no_nominal_values(robot):
    _, chain = robot
    truth, q, poses, q_test, expected = _protocol(chain, seed=4)
    template = CpcModel.from_chain(chain)
    links, signs = np.zeros_like(template.links), -template.signs
    if template.tip_on_last_joint:  # the tip link's frame about the last axis is the URDF's
        links[-1], signs[-1] = template.links[-1], template.signs[-1]
    scrambled = CpcModel(
        template.joint_names,
        template.prismatic,
        signs,
        np.eye(4),
        links,
        template.tip_on_last_joint,
    )
    model = identify_closed_form(scrambled, q, poses).model
    assert np.max(np.abs(model.fk(q_test) - expected)) < 1e-9


def test_noise_level_errors_are_in_the_papers_range():
    """The paper's level 2 (0.05°, 0.1 mm) on a 6R arm gives a few tenths of a mm."""
    from tests.conftest import SAMPLES
    from urdfcal.robot.chain import load_chain

    chain = load_chain(SAMPLES / "puma560.urdf", tip="tool0")
    errors = []
    for seed in range(5):
        truth, q, poses, q_test, expected = _protocol(chain, seed=seed, noise=(0.05, 0.1))
        model = identify_closed_form(CpcModel.from_chain(chain), q, poses).model
        errors.append(
            np.linalg.norm(model.fk(q_test)[:, :3, 3] - expected[:, :3, 3], axis=1).mean()
        )
    assert 0.02e-3 < np.mean(errors) < 1.0e-3


def test_a_joint_that_never_moves_is_named(robot):
    _, chain = robot
    truth, q, poses, _, _ = _protocol(chain)
    q = q.copy()
    k = chain.n - 2
    q[:, k] = q[0, k]
    poses = truth.world_T_base @ truth.chain.fk(q)
    with pytest.raises(IdentificationError, match=f"'{chain.names[k]}' never moves"):
        identify_closed_form(CpcModel.from_chain(chain), q, poses)


def test_a_joint_that_moves_only_a_little_is_named(robot):
    _, chain = robot
    truth, q, poses, _, _ = _protocol(chain)
    q = q.copy()
    k = chain.n - 1 - (not chain.tool_joints)  # a tip link on the last joint needs no moves of it
    q[:, k] = q[0, k] + np.linspace(0, 1e-4, len(q))
    poses = truth.world_T_base @ truth.chain.fk(q)
    with pytest.raises(IdentificationError, match=f"'{chain.names[k]}' moves at most"):
        identify_closed_form(CpcModel.from_chain(chain), q, poses)


def test_random_poses_have_no_per_joint_groups(robot):
    _, chain = robot
    rng = np.random.default_rng(5)
    truth = perturb_robot(chain, rng)
    q = random_configs(chain, 40, rng)
    poses = truth.world_T_base @ truth.chain.fk(q)
    with pytest.raises(IdentificationError, match="no per-joint groups.*--method refine"):
        identify_closed_form(CpcModel.from_chain(chain), q, poses)


def test_a_protocol_value_near_the_home_value_is_held_exactly():
    """Seed 24454 draws joint 3's home value 6e-7 rad from one of its spread values: the
    closed form would pair that row with the rows held at home (within ``group_tol``) and
    miss by 2e-8 m. The protocol sets such a value to the home value exactly, and the
    noise-free closed form stays exact."""
    from tests.conftest import SAMPLES
    from urdfcal.robot.chain import load_chain

    chain = load_chain(SAMPLES / "puma560.urdf", tip="tool0")
    truth = perturb_robot(chain, np.random.default_rng(1), offset_mm=5.0, angle_deg=2.0)
    q = protocol_configs(chain, 7, np.random.default_rng(24454))
    home = q[-1]  # the last joint's rows hold every other joint at home
    assert np.count_nonzero(q[14:21, 2] == home[2]) == 1
    result = identify_closed_form(
        CpcModel.from_chain(chain), q, truth.world_T_base @ truth.chain.fk(q)
    )
    held_out = random_configs(chain, 50, np.random.default_rng(2))
    error = result.model.fk(held_out) - truth.world_T_base @ truth.chain.fk(held_out)
    assert np.max(np.abs(error[:, :3])) < 1e-12
