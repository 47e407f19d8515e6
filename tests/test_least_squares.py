"""Least-squares refinement: exactness, identifiability, weights, outliers, invariance."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from urdfcal.errors import IdentificationError
from urdfcal.identify import jacobian, parameters
from urdfcal.identify import least_squares as ls
from urdfcal.identify.closed_form import identify_closed_form
from urdfcal.identify.least_squares import refine
from urdfcal.identify.registration import base_from_points
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import rotvecs_from_rotations, transforms_from
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import (
    add_gaussian_pose_noise,
    add_pose_noise,
    perturb_robot,
    protocol_configs,
    random_configs,
)

SAMPLES = Path(__file__).resolve().parents[1] / "sample_robots"

#: RRPR with a fixed joint inside the chain, a side branch and a turned tool.
RRPR = """<robot name="rrpr">
<link name="base_link"/><link name="l1"/><link name="l2"/><link name="l2b"/><link name="l3"/>
<link name="l4"/><link name="tool0"/><link name="cam"/>
<joint name="j1" type="revolute"><parent link="base_link"/><child link="l1"/>
 <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>
 <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
 <origin xyz="0.1 0 0.2" rpy="0.3 0 0"/><axis xyz="0 0 -1"/>
 <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="f1" type="fixed"><parent link="l2"/><child link="l2b"/>
 <origin xyz="0.2 0.05 0" rpy="0 1.0 0.2"/></joint>
<joint name="j3" type="prismatic"><parent link="l2b"/><child link="l3"/>
 <origin xyz="0.1 0 0"/><axis xyz="0 0.6 0.8"/>
 <limit lower="0" upper="0.5" effort="1" velocity="1"/></joint>
<joint name="j4" type="continuous"><parent link="l3"/><child link="l4"/>
 <origin xyz="0 0.1 0" rpy="0 0 0.5"/></joint>
<joint name="cj" type="fixed"><parent link="l2"/><child link="cam"/></joint>
<joint name="ft" type="fixed"><parent link="l4"/><child link="tool0"/>
 <origin xyz="0 0 0.1" rpy="0.1 0.2 0.3"/></joint>
</robot>"""

#: RRR whose tip is the last joint's child link: the tip origin must stay on that axis.
TIP_ON_AXIS = """<robot name="rrr">
<link name="base_link"/><link name="l1"/><link name="l2"/><link name="l3"/>
<joint name="a" type="revolute"><parent link="base_link"/><child link="l1"/>
 <origin xyz="0 0 0.4"/><axis xyz="0 0 1"/>
 <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="b" type="revolute"><parent link="l1"/><child link="l2"/>
 <origin xyz="0.05 0 0.1" rpy="1.5708 0 0"/><axis xyz="0 0 1"/>
 <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="c" type="revolute"><parent link="l2"/><child link="l3"/>
 <origin xyz="0.4 0.02 0" rpy="0 1.2 0"/><axis xyz="0 0 1"/>
 <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>"""


@dataclass(frozen=True)
class Data:
    """The duck-typed measurements refine() reads."""

    q: np.ndarray
    poses: np.ndarray | None = None
    points: np.ndarray | None = None
    tip_point: bool = False
    lines: np.ndarray | None = None
    target_ids: tuple[str, ...] = ()


@pytest.fixture(scope="module")
def rrpr(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "rrpr.urdf"
    path.write_text(RRPR)
    return load_chain(path, tip="tool0")


@pytest.fixture(scope="module")
def tip_on_axis(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "rrr.urdf"
    path.write_text(TIP_ON_AXIS)
    return load_chain(path, tip="l3")


def sample(name: str):
    return load_chain(SAMPLES / f"{name}.urdf", tip="tool0")


def true_and_start(chain, rng, q, points, **perturbation):
    """(true model, nominal model with its base fitted to ``points(true)``)."""
    true_robot = perturb_robot(chain, rng, **perturbation)
    true = CpcModel.from_chain(true_robot.chain, true_robot.world_T_base)
    nominal = CpcModel.from_chain(chain)
    start = replace(nominal, world_T_joint1=base_from_points(nominal, q, points(true)))
    return true, start


def tip_points(model, q, targets):
    T = model.fk(q)
    return np.einsum("nij,kj->nki", T[:, :3, :3], targets) + T[:, None, :3, 3]


def held_out(model, true, q):
    """Mean 3-D tip position error (m) at configurations q."""
    return np.mean(np.linalg.norm(model.fk(q)[:, :3, 3] - true.fk(q)[:, :3, 3], axis=1))


def pose_case(chain, seed=0, rows=200, **perturbation):
    rng = np.random.default_rng(seed)
    q = random_configs(chain, rows, rng)
    true, start = true_and_start(chain, rng, q, lambda m: m.fk(q)[:, :3, 3], **perturbation)
    return true, start, q, random_configs(chain, 50, rng), rng


# --- exactness ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["rrpr", "puma560", "stanford_arm", "gantry"])
def test_noise_free_poses_reach_the_truth(name, rrpr):
    chain = rrpr if name == "rrpr" else sample(name)
    true, start, q, q_test, _ = pose_case(chain)
    result = refine(start, Data(q, poses=true.fk(q), lines=np.arange(len(q)) + 2))
    assert result.converged, result.message
    assert result.rank == result.n_parameters
    assert result.unidentifiable == () and result.outliers == ()
    assert result.targets is None
    T, T_true = result.model.fk(q_test), true.fk(q_test)
    assert np.max(np.linalg.norm(T[:, :3, 3] - T_true[:, :3, 3], axis=1)) < 1e-9
    angle = np.linalg.norm(rotvecs_from_rotations(T[:, :3, :3] @ T_true[:, :3, :3].mT), axis=1)
    assert np.max(angle) < 1e-9


@pytest.mark.parametrize("name", ["rrpr", "puma560"])
def test_noise_free_tip_positions_reach_the_truth(name, rrpr):
    chain = rrpr if name == "rrpr" else sample(name)
    true, start, q, q_test, _ = pose_case(chain)
    data = Data(q, points=true.fk(q)[:, None, :3, 3], tip_point=True)
    result = refine(start, data)
    assert result.converged, result.message
    assert result.rank == result.n_parameters
    assert result.parameter_names[-3:] == ("tip.x", "tip.y", "tip.z")
    np.testing.assert_array_equal(result.targets, np.zeros((1, 3)))
    error = result.model.fk(q_test)[:, :3, 3] - true.fk(q_test)[:, :3, 3]
    assert np.max(np.linalg.norm(error, axis=1)) < 1e-9


def test_noise_free_targets_reach_the_truth(rrpr):
    rng = np.random.default_rng(1)
    q = random_configs(rrpr, 200, rng)
    targets = rng.uniform(-0.1, 0.1, (3, 3))
    true, start = true_and_start(rrpr, rng, q, lambda m: tip_points(m, q, targets))
    points = tip_points(true, q, targets)
    unseen = rng.random((200, 3)) < 0.2
    unseen[:, 0] &= ~np.all(unseen, axis=1)  # every row sees a target
    points[unseen] = np.nan
    data = Data(q, points=points, target_ids=("a", "b", "c"))
    result = refine(start, data)
    assert result.converged, result.message
    assert result.rank == result.n_parameters
    assert result.parameter_names[-3:] == ("target_c.x", "target_c.y", "target_c.z")
    q_test = random_configs(rrpr, 50, rng)
    error = tip_points(result.model, q_test, result.targets) - tip_points(true, q_test, targets)
    assert np.max(np.linalg.norm(error, axis=2)) < 1e-9


def test_tip_on_the_last_axis_stays_there(tip_on_axis):
    true, start, q, q_test, _ = pose_case(tip_on_axis)
    assert start.tip_on_last_joint
    result = refine(start, Data(q, poses=true.fk(q)))
    assert result.converged, result.message
    # the tip link's origin stays on the last axis: the fit may only tilt it (rot_x, rot_y)
    np.testing.assert_array_equal(result.model.links[-1][:3, 3], start.links[-1][:3, 3])
    assert [n for n in result.parameter_names if n.startswith("c.")] == ["c.rot_x", "c.rot_y"]
    T, T_true = result.model.fk(q_test), true.fk(q_test)
    assert np.max(np.abs(T - T_true)) < 1e-9


@pytest.mark.parametrize("name", ["puma560", "stanford_arm", "scara", "gantry", "arm7"])
def test_converges_from_the_nominal_urdf(name):
    chain = sample(name)
    true, start, q, q_test, _ = pose_case(chain, seed=7, offset_mm=5, angle_deg=1)
    result = refine(start, Data(q, poses=true.fk(q)))
    assert result.converged, result.message
    error = result.model.fk(q_test)[:, :3, 3] - true.fk(q_test)[:, :3, 3]
    assert np.max(np.linalg.norm(error, axis=1)) < 1e-9


@pytest.mark.slow
def test_many_rows_take_the_warm_start_and_reach_the_truth():
    chain = sample("puma560")
    true, start, q, q_test, rng = pose_case(chain, rows=2 * ls.WARM_START_ROWS + 1000)
    measured = add_pose_noise(true.fk(q), rng, 0.01, 0.1)
    result = refine(start, Data(q, poses=measured))
    small = refine(start, Data(q[:300], poses=measured[:300]))
    assert result.converged, result.message
    assert held_out(result.model, true, q_test) < 0.5 * held_out(small.model, true, q_test)


@pytest.mark.parametrize("kind", ["pose", "targets"])
def test_the_large_problem_path_reaches_the_truth(kind, rrpr, monkeypatch):
    """LSMR steps (LinearOperator Jacobians) and the warm start on a subset, made to run on
    a small problem."""
    monkeypatch.setattr(ls, "LARGE_PROBLEM", 0)
    monkeypatch.setattr(ls, "WARM_START_ROWS", 60)
    rng = np.random.default_rng(8)
    q = random_configs(rrpr, 200, rng)
    targets = rng.uniform(-0.1, 0.1, (2, 3))
    true, start = true_and_start(
        rrpr, rng, q, lambda m: tip_points(m, q, targets), offset_mm=5, angle_deg=1
    )
    if kind == "pose":
        data = Data(q, poses=true.fk(q))
    else:
        points = tip_points(true, q, targets)
        points[::3, 1] = np.nan
        data = Data(q, points=points)
    result = refine(start, data)
    assert result.converged, result.message
    q_test = random_configs(rrpr, 50, rng)
    found = np.zeros((1, 3)) if kind == "pose" else result.targets
    expected = np.zeros((1, 3)) if kind == "pose" else targets
    error = tip_points(result.model, q_test, found) - tip_points(true, q_test, expected)
    assert np.max(np.linalg.norm(error, axis=2)) < 1e-9


def test_predicted_std_of_the_mean_target(rrpr):
    """predicted_position_std propagates the covariance through the mean target's
    derivatives (checked against central differences of the named parameters)."""
    rng = np.random.default_rng(9)
    q = random_configs(rrpr, 80, rng)
    targets = rng.uniform(-0.1, 0.1, (3, 3))
    true, start = true_and_start(rrpr, rng, q, lambda m: tip_points(m, q, targets))
    points = tip_points(true, q, targets) + rng.normal(0.0, 1e-4, (80, 3, 3))
    result = refine(start, Data(q, points=points))
    q_test = random_configs(rrpr, 5, rng)
    layout = parameters.Layout(result.model, result._blocks, None, None)

    def mean_point(named):
        model, _ = layout.apply(named[: layout.n_xi])
        local = result.targets + named[layout.n_xi :].reshape(-1, 3)
        return tip_points(model, q_test, local).mean(axis=1)

    h = 1e-7
    G = np.stack(
        [
            (mean_point(h * e) - mean_point(-h * e)) / (2 * h)
            for e in np.eye(len(result.covariance))
        ],
        axis=2,
    )
    expected = np.sqrt(np.einsum("nip,pq,niq->n", G, result.covariance, G))
    np.testing.assert_allclose(result.predicted_position_std(q_test), expected, rtol=1e-5)
    assert np.all(expected > 1e-6)


@pytest.mark.parametrize("kind", ["pose", "targets", "tip on the last axis"])
def test_the_jacobian_is_exact_away_from_zero(kind, rrpr, tip_on_axis):
    """Analytic derivatives against central differences at a random θ ≠ 0."""
    rng = np.random.default_rng(4)
    chain = tip_on_axis if kind == "tip on the last axis" else rrpr
    model = CpcModel.from_chain(chain)
    q = random_configs(chain, 20, rng)
    T = add_pose_noise(model.fk(q), rng, 1.0, 10.0)
    if kind == "targets":
        data = Data(q, points=tip_points(model, q, rng.uniform(-0.1, 0.1, (2, 3))))
        targets = rng.uniform(-0.1, 0.1, (2, 3))
    else:
        data, targets = Data(q, poses=T), None
    obs = jacobian.Observations.from_data(data)
    blocks = parameters.blocks_for(model, obs.pose, "all")
    basis = None if targets is None else parameters.target_basis(model, targets, True)
    layout = parameters.Layout(model, blocks, targets, basis)
    # a tip link that is the last joint's child only tilts (its origin stays on the axis)
    last = [b.directions for b in blocks if b.link == model.n - 1]
    assert last == {"pose": [(0, 1, 3, 4)], "targets": [], "tip on the last axis": [(0, 1)]}[kind]
    theta = rng.uniform(-0.2, 0.2, layout.size)
    sigma = np.array([1e-3, 1e-2])
    _, J = jacobian.evaluate(layout, obs, theta, sigma)
    h = 1e-6
    numeric = np.stack(
        [
            (
                jacobian.evaluate(layout, obs, theta + h * e, sigma, jacobian=False)
                - jacobian.evaluate(layout, obs, theta - h * e, sigma, jacobian=False)
            )
            / (2 * h)
            for e in np.eye(layout.size)
        ],
        axis=1,
    )
    assert np.max(np.abs(J - numeric)) < 1e-6 * np.max(np.abs(J))
    W = rng.normal(size=(layout.size, 3))
    _, JW = jacobian.evaluate(layout, obs, theta, sigma, W)
    np.testing.assert_allclose(JW, J @ W, rtol=1e-12, atol=1e-9 * np.max(np.abs(J)))


@pytest.mark.parametrize("kind", ["pose", "targets"])
def test_the_compliance_columns_are_exact(kind, rrpr):
    """The compliance coefficients' derivatives against central differences, on every joint
    of a chain with a prismatic one (a slide moves the tip but turns nothing)."""
    rng = np.random.default_rng(11)
    model = CpcModel.from_chain(rrpr)
    q = random_configs(rrpr, 15, rng)
    if kind == "pose":
        data, targets = Data(q, poses=add_pose_noise(model.fk(q), rng, 1.0, 10.0)), None
    else:
        targets = rng.uniform(-0.1, 0.1, (2, 3))
        data = Data(q, points=tip_points(model, q, targets))
    obs = replace(jacobian.Observations.from_data(data), torques=rng.normal(0, 5, (15, rrpr.n)))
    blocks = parameters.blocks_for(model, obs.pose, "all")
    basis = None if targets is None else parameters.target_basis(model, targets, True)
    joints = tuple(range(rrpr.n))
    layout = parameters.Layout(model, blocks, targets, basis, joints, np.full(rrpr.n, 1e-3))
    theta = rng.uniform(-0.1, 0.1, layout.size)
    sigma = np.array([1e-3, 1e-2])
    _, J = jacobian.evaluate(layout, obs, theta, sigma)
    h = 1e-7
    columns = range(layout.size - rrpr.n, layout.size)
    numeric = np.stack(
        [
            (
                jacobian.evaluate(layout, obs, theta + h * e, sigma, jacobian=False)
                - jacobian.evaluate(layout, obs, theta - h * e, sigma, jacobian=False)
            )
            / (2 * h)
            for e in np.eye(layout.size)[list(columns)]
        ],
        axis=1,
    )
    assert np.max(np.abs(J[:, list(columns)] - numeric)) < 1e-6 * np.max(np.abs(numeric))


# --- noisy data ---------------------------------------------------------------------------


def test_refining_the_closed_form_lowers_the_held_out_error(rrpr):
    nominal = CpcModel.from_chain(rrpr)
    before, after = [], []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        true_robot = perturb_robot(rrpr, rng)
        true = CpcModel.from_chain(true_robot.chain, true_robot.world_T_base)
        q = protocol_configs(rrpr, 7, rng)
        q_test = random_configs(rrpr, 32, rng)
        measured = add_pose_noise(true.fk(q), rng, 0.05, 0.1)
        closed = identify_closed_form(nominal, q, measured).model
        result = refine(closed, Data(q, poses=measured))
        assert result.converged, result.message
        for out, model in ((before, closed), (after, result.model)):
            out.append(
                np.mean(
                    np.linalg.norm(model.fk(q_test)[:, :3, 3] - true.fk(q_test)[:, :3, 3], axis=1)
                )
            )
    assert np.mean(after) < 0.8 * np.mean(before)


def test_noise_stds_are_estimated(rrpr):
    true, start, q, _, rng = pose_case(rrpr, rows=400)
    measured = add_gaussian_pose_noise(true.fk(q), rng, sigma_mm=0.2, sigma_deg=0.02)
    result = refine(start, Data(q, poses=measured))
    assert result.converged and result.sigma_estimated
    assert result.sigma_mm == pytest.approx(0.2, rel=0.1)
    assert result.sigma_deg == pytest.approx(0.02, rel=0.1)
    fixed = refine(start, Data(q, poses=measured), sigma_mm=0.5, sigma_deg=0.01)
    assert not fixed.sigma_estimated
    assert (fixed.sigma_mm, fixed.sigma_deg) == pytest.approx((0.5, 0.01))
    half = refine(start, Data(q, poses=measured), sigma_mm=0.2)
    assert half.sigma_estimated and half.sigma_mm == pytest.approx(0.2)
    assert half.sigma_deg == pytest.approx(0.02, rel=0.1)


def test_parameter_stds_are_the_covariance_diagonal(rrpr):
    true, start, q, _, rng = pose_case(rrpr, rows=40)
    result = refine(start, Data(q, poses=add_pose_noise(true.fk(q), rng, 0.01, 0.1)))
    std = result.parameter_std
    assert std.shape == (result.n_parameters,) and np.all(np.isfinite(std)) and np.all(std > 0)
    np.testing.assert_allclose(np.sqrt(np.diag(result.covariance)), std)
    assert np.all(result.predicted_position_std(q) > 0)


@pytest.mark.slow
def test_covariance_predicts_the_held_out_error(rrpr):
    """Monte Carlo: the mean squared held-out error matches the predicted variance."""
    rng = np.random.default_rng(11)
    true_robot = perturb_robot(rrpr, rng)
    true = CpcModel.from_chain(true_robot.chain, true_robot.world_T_base)
    q = random_configs(rrpr, 40, rng)
    q_test = random_configs(rrpr, 20, rng)
    squared, predicted = [], []
    for _ in range(40):
        measured = add_gaussian_pose_noise(true.fk(q), rng, sigma_mm=0.1, sigma_deg=0.01)
        result = refine(true, Data(q, poses=measured), sigma_mm=0.1, sigma_deg=0.01)
        error = result.model.fk(q_test)[:, :3, 3] - true.fk(q_test)[:, :3, 3]
        squared.append(np.sum(error**2, axis=1))
        predicted.append(result.predicted_position_std(q_test) ** 2)
    ratio = np.mean(squared) / np.mean(predicted)
    assert 0.75 < ratio < 1.33
    std = result.parameter_std
    assert std.shape == (result.n_parameters,) and np.all(np.isfinite(std)) and np.all(std > 0)
    np.testing.assert_allclose(np.sqrt(np.diag(result.covariance)), std)


def test_an_outlier_is_listed_not_dropped(rrpr):
    true, start, q, _, rng = pose_case(rrpr, rows=120)
    measured = add_pose_noise(true.fk(q), rng, 0.01, 0.1)
    measured[17, :3, 3] += 0.02
    lines = np.arange(len(q)) * 2 + 5
    result = refine(start, Data(q, poses=measured, lines=lines))
    assert [o["row"] for o in result.outliers] == [17]
    assert result.outliers[0]["line"] == lines[17]
    assert result.outliers[0]["normalised_residual"] > 3.0
    robust = refine(start, Data(q, poses=measured, lines=lines), loss="huber")
    assert [o["row"] for o in robust.outliers] == [17]
    # the robust noise estimate ignores the outlier: near U[±0.1 mm]'s std, 0.058 mm
    assert robust.sigma_mm == pytest.approx(0.1 / np.sqrt(3), rel=0.2)
    q_test = random_configs(rrpr, 50, rng)

    def error(model):
        return np.mean(
            np.linalg.norm(model.fk(q_test)[:, :3, 3] - true.fk(q_test)[:, :3, 3], axis=1)
        )

    assert error(robust.model) < error(result.model)


def test_invariant_to_the_measurement_frame_and_units(rrpr, tmp_path):
    from urdfcal.data.measurements import Measurements
    from urdfcal.data.reader import read_measurements
    from urdfcal.data.writer import write_measurements

    true, start, q, _, rng = pose_case(rrpr, rows=60)
    measured = add_pose_noise(true.fk(q), rng, 0.05, 0.2)
    reference = refine(start, Data(q, poses=measured))

    F = transforms_from(Rotation.from_euler("xyz", [0.4, -1.0, 2.5]).as_matrix(), [3.0, -2.0, 5.0])
    moved = F @ measured
    start_moved = replace(start, world_T_joint1=base_from_points(start, q, moved[:, :3, 3]))
    in_frame = refine(start_moved, Data(q, poses=moved))
    np.testing.assert_allclose(in_frame.model.links, reference.model.links, atol=1e-9)
    np.testing.assert_allclose(
        in_frame.model.world_T_joint1, F @ reference.model.world_T_joint1, atol=1e-9
    )
    assert in_frame.sigma_mm == pytest.approx(reference.sigma_mm, rel=1e-6)
    np.testing.assert_allclose(in_frame.parameter_std, reference.parameter_std, rtol=1e-6)

    m = Measurements(
        joint_names=tuple(rrpr.names),
        q=q,
        poses=measured,
        points=None,
        target_ids=(),
        tip_point=False,
        split=np.full(len(q), "train"),
        lines=np.arange(len(q)) + 2,
        ignored_columns=(),
        path="data.csv",
        joint_types=tuple(j.type for j in rrpr.joints),
    )
    path = tmp_path / "mm.csv"
    path.write_text(write_measurements(path, m, angle_unit="deg", length_unit="mm"))
    read, _ = read_measurements(path, rrpr.joints, angle_unit="deg", length_unit="mm")
    in_mm = refine(start, read)
    np.testing.assert_allclose(in_mm.model.links, reference.model.links, atol=1e-9)
    assert in_mm.sigma_mm == pytest.approx(reference.sigma_mm, rel=1e-6)


# --- identifiability ----------------------------------------------------------------------


def test_a_joint_that_never_moves_is_reported(rrpr):
    true, start, q, _, _ = pose_case(rrpr)
    q[:, 1] = 0.7
    result = refine(start, Data(q, poses=true.fk(q)))
    assert result.converged, result.message
    assert result.rank < result.n_parameters
    assert result.unidentifiable
    assert any("j2 never moves" in text for text in result.unidentifiable)
    std = dict(zip(result.parameter_names, result.parameter_std, strict=True))
    assert np.isnan(std["j2.rot_x"]) and np.isfinite(std["j4.rot_x"])
    # the determined part still fits: poses with j2 = 0.7 are reproduced
    q_test = random_configs(rrpr, 20, np.random.default_rng(5))
    q_test[:, 1] = 0.7
    assert np.max(np.abs(result.model.fk(q_test) - true.fk(q_test))) < 1e-9


def test_a_point_on_the_last_axis_is_reported(tip_on_axis):
    true, start, q, _, _ = pose_case(tip_on_axis)
    result = refine(start, Data(q, points=true.fk(q)[:, None, :3, 3], tip_point=True))
    assert result.converged, result.message
    assert result.rank < result.n_parameters
    assert "tip.x" not in result.parameter_names
    assert any("lies on the axis of c" in text for text in result.unidentifiable)


def test_free_base_fits_only_the_base(rrpr):
    nominal = CpcModel.from_chain(rrpr)
    rng = np.random.default_rng(2)
    q = random_configs(rrpr, 30, rng)
    B = transforms_from(Rotation.random(random_state=rng).as_matrix(), [1.0, 2.0, 0.5])
    true = replace(nominal, world_T_joint1=B @ nominal.world_T_joint1)
    result = refine(nominal, Data(q, poses=true.fk(q)), free="base")
    assert result.converged, result.message
    assert result.parameter_names == tuple(f"base.{d}" for d in parameters.DIRECTIONS)
    np.testing.assert_allclose(result.model.world_T_joint1, true.world_T_joint1, atol=1e-12)
    np.testing.assert_array_equal(result.model.links, nominal.links)


def test_base_from_points_recovers_a_rigid_offset(rrpr):
    nominal = CpcModel.from_chain(rrpr)
    rng = np.random.default_rng(3)
    q = random_configs(rrpr, 10, rng)
    B = transforms_from(Rotation.random(random_state=rng).as_matrix(), [0.3, -2.0, 1.0])
    targets = rng.uniform(-0.1, 0.1, (2, 3))
    moved = replace(nominal, world_T_joint1=B @ nominal.world_T_joint1)
    points = tip_points(moved, q, targets)
    points[0, 1] = np.nan
    found = base_from_points(nominal, q, points, targets)
    np.testing.assert_allclose(found, moved.world_T_joint1, atol=1e-12)
    with pytest.raises(IdentificationError, match="at least 3"):
        base_from_points(nominal, q[:2], points[:2, :1])


# --- limits and messages -------------------------------------------------------------------


def test_too_few_rows_raise(rrpr):
    true, start, q, _, _ = pose_case(rrpr, rows=3)
    with pytest.raises(IdentificationError, match="18 residuals for 20 parameters"):
        refine(start, Data(q, poses=true.fk(q)))


def test_stopping_early_is_not_converged(rrpr):
    true, start, q, _, _ = pose_case(rrpr, offset_mm=5, angle_deg=1)
    result = refine(start, Data(q, poses=true.fk(q)), max_iterations=2)
    assert not result.converged
    assert "max_iterations=2" in result.message


def test_options_are_checked(rrpr):
    true, start, q, _, _ = pose_case(rrpr, rows=10)
    data = Data(q, poses=true.fk(q))
    with pytest.raises(ValueError, match="loss"):
        refine(start, data, loss="l2")
    with pytest.raises(ValueError, match="free"):
        refine(start, data, free="joints")
    with pytest.raises(ValueError, match="sigma_mm"):
        refine(start, data, sigma_mm=0.0)
