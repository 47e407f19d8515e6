"""Tests of urdfcal.robot.torch_fk: pytorch-kinematics FK in float64 against urdfcal.robot.chain."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES, ROBOTS, SAMPLES, robot_ids

from urdfcal.errors import UrdfError
from urdfcal.robot.chain import load_chain
from urdfcal.robot.torch_fk import torch_chain, torch_fk
from urdfcal.simulate.truth import random_configs

torch = pytest.importorskip("torch")


@pytest.mark.parametrize("name", robot_ids())
def test_agrees_with_chain_fk(name):
    path, base, tip = ROBOTS[name]
    chain = load_chain(path, base=base, tip=tip)
    q = random_configs(chain, 50, np.random.default_rng(0), margin=0.0)
    got = torch_fk(path, chain.base, chain.tip, q)
    assert got.shape == (50, 4, 4) and got.dtype == np.float64
    np.testing.assert_allclose(got, chain.fk(q), rtol=0, atol=1e-12)


def test_chain_is_float64_in_chain_order():
    chain = torch_chain(SAMPLES / "mixed_chain.urdf", "base_link", "tool0")
    assert chain.serial.dtype == torch.float64
    assert chain.joint_names == tuple(load_chain(SAMPLES / "mixed_chain.urdf", tip="tool0").names)
    assert chain.serial._static_offsets.dtype == torch.float64


def test_missing_axis_is_x():
    # mixed_chain's j4 has no <axis>: the URDF spec (and yourdfpy) say x, pytorch-kinematics z
    path = SAMPLES / "mixed_chain.urdf"
    chain = load_chain(path, tip="tool0")
    q = np.zeros((2, chain.n))
    q[1, chain.names.index("j4")] = 0.7
    np.testing.assert_allclose(torch_fk(path, "base_link", "tool0", q), chain.fk(q), atol=1e-12)


def test_single_row_and_empty():
    path = SAMPLES / "puma560.urdf"
    chain = load_chain(path, tip="tool0")
    q = random_configs(chain, 1, np.random.default_rng(1))
    np.testing.assert_allclose(torch_fk(path, "base_link", "tool0", q[0]), chain.fk(q), atol=1e-12)
    assert torch_fk(path, "base_link", "tool0", np.empty((0, chain.n))).shape == (0, 4, 4)
    with pytest.raises(ValueError, match=r"expected \(N, 6\)"):
        torch_fk(path, "base_link", "tool0", np.zeros((3, 5)))


def test_sub_chain_between_inner_links():
    path = FIXTURES / "ur5_robot.urdf"
    full = load_chain(path, base="base_link", tip="tool0")
    part = load_chain(path, base=full.joints[1].parent, tip=full.joints[3].child)
    q = random_configs(part, 10, np.random.default_rng(2))
    got = torch_fk(path, part.base, part.tip, q)
    np.testing.assert_allclose(got, part.fk(q), atol=1e-12)


def test_errors():
    panda = FIXTURES / "panda.urdf"
    with pytest.raises(UrdfError, match="no link named 'nowhere' for --tip"):
        torch_chain(panda, "panda_link0", "nowhere")
    with pytest.raises(UrdfError, match="no chain from 'panda_link7' down to 'panda_link2'"):
        torch_chain(panda, "panda_link7", "panda_link2")
    with pytest.raises(UrdfError, match="'panda_finger_joint2' .* <mimic>"):
        torch_chain(panda, "panda_hand", "panda_rightfinger")
    with pytest.raises(UrdfError, match="no such file"):
        torch_chain(FIXTURES / "missing.urdf", "a", "b")


FLOATING = """<robot name="r">
  <link name="world"/><link name="base"/><link name="arm"/><link name="tool"/>
  <link name="marker"/>
  <joint name="float" type="floating"><parent link="world"/><child link="base"/></joint>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="arm"/><child link="tool"/>
    <origin xyz="0.4 0 0" rpy="0.1 0.2 0.3"/></joint>
  <joint name="marker_joint" type="planar"><parent link="arm"/><child link="marker"/></joint>
</robot>
"""


def test_floating_and_planar_joints_off_the_chain_are_dropped(tmp_path):
    path = tmp_path / "floating.urdf"
    path.write_text(FLOATING)
    chain = load_chain(path, base="base", tip="tool")
    q = np.array([[0.0], [0.5], [-0.9]])
    np.testing.assert_allclose(torch_fk(path, "base", "tool", q), chain.fk(q), atol=1e-12)
    with pytest.raises(UrdfError, match="joint 'float' on the chain world -> tool is floating"):
        torch_chain(path, "world", "tool")


def test_batches_give_the_one_call_result(monkeypatch):
    import urdfcal.robot.torch_fk as module

    chain = torch_chain(SAMPLES / "puma560.urdf", "base_link", "tool0")
    q = random_configs(
        load_chain(SAMPLES / "puma560.urdf", tip="tool0"), 23, np.random.default_rng(1)
    )
    whole = chain.fk(q)
    monkeypatch.setattr(module, "BATCH_ROWS", 5)
    assert np.array_equal(chain.fk(q), whole)
