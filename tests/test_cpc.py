"""The CPC model: eq. (5), the URDF -> CPC conversion and its way back."""

from __future__ import annotations

from dataclasses import replace
from functools import reduce

import numpy as np
import pytest
import yourdfpy

from urdfcal.model.cpc import CpcModel, cpc_rotation, rotation_from_z_to, urdf_from_cpc
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import perturb_robot, random_configs


def test_cpc_rotation_takes_z_to_b_and_is_a_rotation():
    rng = np.random.default_rng(0)
    for _ in range(200):
        b = rng.normal(size=3)
        b /= np.linalg.norm(b)
        if b[2] < -0.99:
            continue
        R = cpc_rotation(b)
        np.testing.assert_allclose(R @ [0, 0, 1], b, atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_cpc_rotation_is_continuous_at_parallel_axes():
    # Denavit-Hartenberg breaks down for parallel consecutive axes; CPC does not.
    np.testing.assert_allclose(cpc_rotation([0, 0, 1]), np.eye(3))
    np.testing.assert_allclose(cpc_rotation([1e-9, 0, np.sqrt(1 - 1e-18)]), np.eye(3), atol=1e-8)


def test_rotation_from_z_to_handles_minus_z():
    for v in ([0, 0, -1.0], [0.1, 0, -np.sqrt(0.99)], [0, 1.0, 0]):
        R = rotation_from_z_to(np.array(v))
        np.testing.assert_allclose(R @ [0, 0, 1], v, atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def _yourdfpy_fk(path, chain, q):
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False)
    out = []
    for row in q:
        urdf.update_cfg(dict(zip(chain.names, row)))
        out.append(urdf.get_transform(chain.tip, chain.base))
    return np.array(out)


def test_cpc_fk_matches_yourdfpy(robot):
    name, chain = robot
    rng = np.random.default_rng(1)
    q = random_configs(chain, 25, rng, margin=0.0)
    expected = _yourdfpy_fk(chain.path, chain, q)
    model = CpcModel.from_chain(chain)
    np.testing.assert_allclose(model.fk(q), expected, atol=1e-12)
    np.testing.assert_allclose(chain.fk(q), expected, atol=1e-12)


def test_signs_keep_every_cpc_rotation_regular(robot):
    _, chain = robot
    model = CpcModel.from_chain(chain)
    # bz >= 0: joint i's axis seen from the next frame has a non-negative z
    for V in model.links:
        assert V[:3, :3].T[2, 2] >= -1e-12


def test_antiparallel_axes_get_opposite_signs(tmp_path):
    path = tmp_path / "robot.urdf"
    path.write_text(ANTIPARALLEL)
    chain = load_chain(path, tip="tool0")
    model = CpcModel.from_chain(chain)
    assert model.signs[0] == -model.signs[1]


def test_sign_flip_keeps_kinematics(robot):
    _, chain = robot
    model = CpcModel.from_chain(chain)
    q = random_configs(chain, 10, np.random.default_rng(2))
    flipped = model.with_signs(-model.signs)
    np.testing.assert_allclose(flipped.fk(q), model.fk(q), atol=1e-12)


def test_round_trip_of_the_nominal_model_gives_the_nominal_origins(robot):
    _, chain = robot
    out = urdf_from_cpc(CpcModel.from_chain(chain), chain)
    np.testing.assert_allclose(out.world_T_base, np.eye(4), atol=1e-12)
    for joint in chain.joints:
        if joint.name in out.origins:
            np.testing.assert_allclose(out.origins[joint.name], joint.parent_T_joint, atol=1e-12)
    for name, origin in zip(chain.tool_joints, chain.tool_origins):
        if name in out.origins:
            np.testing.assert_allclose(out.origins[name], origin, atol=1e-12)
    assert not out.axes or all(
        np.allclose(out.axes[j.name], j.axis, atol=1e-12)
        for j in chain.joints
        if j.name in out.axes
    )


def test_round_trip_of_a_perturbed_model_reproduces_it(robot):
    _, chain = robot
    rng = np.random.default_rng(3)
    truth = perturb_robot(chain, rng, offset_mm=5, angle_deg=2)
    model = CpcModel.from_chain(truth.chain, truth.world_T_base)
    out = urdf_from_cpc(model, chain)
    joints = tuple(
        replace(
            j,
            parent_T_joint=out.origins.get(j.name, j.parent_T_joint),
            axis=out.axes.get(j.name, j.axis),
        )
        for j in chain.joints
    )
    tool_origins = tuple(
        out.origins.get(n, o) for n, o in zip(chain.tool_joints, chain.tool_origins)
    )
    tool = reduce(np.matmul, tool_origins, np.eye(4))
    rebuilt = replace(chain, joints=joints, tool=tool, tool_origins=tool_origins)
    q = random_configs(chain, 20, rng)
    np.testing.assert_allclose(out.world_T_base @ rebuilt.fk(q), model.fk(q), atol=1e-12)
    # the link frames stay near their nominal poses: at most the perturbation, not a gauge jump
    for joint in chain.joints:
        if joint.name in out.origins:
            delta = np.linalg.inv(joint.parent_T_joint) @ out.origins[joint.name]
            assert np.linalg.norm(delta[:3, 3]) < 0.03
            assert np.arccos(np.clip((np.trace(delta[:3, :3]) - 1) / 2, -1, 1)) < np.deg2rad(8)


ANTIPARALLEL = """<robot name="ap">
  <link name="base_link"/><link name="a"/><link name="b"/><link name="tool0"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="a"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="t" type="fixed"><parent link="b"/><child link="tool0"/>
    <origin xyz="0.1 0 0"/></joint>
</robot>"""


@pytest.mark.parametrize("known_base", [False, True])
def test_no_written_origin_turns_further_than_the_truths(robot, known_base):
    """The gauges minimise the largest turn first: the true robot's origins reproduce the
    same kinematics, so no written origin turns further from nominal than the truth's
    furthest-turned one (joint 1's counts when world_T_base is given, as it is written)."""
    from urdfcal.model.gauge import origin_changes

    _, chain = robot
    joints = chain.joints if known_base else chain.joints[1:]
    own = {j.name: j.parent_T_joint for j in joints}
    own.update(zip(chain.tool_joints[-1:], chain.tool_origins[-1:]))
    nominal = np.array(list(own.values()))
    for seed in range(3):
        truth = perturb_robot(chain, np.random.default_rng(seed))
        W = truth.world_T_base
        out = urdf_from_cpc(
            CpcModel.from_chain(truth.chain, W), chain, world_T_base=W if known_base else None
        )
        written = np.array([out.origins.get(k, T) for k, T in own.items()])
        true = np.array([truth.origins.get(k, T) for k, T in own.items()])
        assert (
            np.max(origin_changes(nominal, written)[1])
            <= np.max(origin_changes(nominal, true)[1]) + 1e-9
        )


def test_fk_in_batches_gives_the_one_batch_result(robot, monkeypatch):
    import urdfcal.model.cpc as module

    _, chain = robot
    model = CpcModel.from_chain(chain)
    q = random_configs(chain, 11, np.random.default_rng(2))
    whole = model.fk(q)
    monkeypatch.setattr(module, "FK_ROWS", 4)
    assert np.array_equal(model.fk(q), whole)
