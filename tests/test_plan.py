"""``urdfcal plan``: the per-joint protocol, D-optimal pose sets and the accuracy prediction."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import FIXTURES, SAMPLES

from urdfcal.cli import main
from urdfcal.data.joint_table import read_configurations
from urdfcal.design.configurations import format_configurations
from urdfcal.design.d_optimal import select_d_optimal
from urdfcal.design.plan import plan_d_optimal, plan_per_joint
from urdfcal.errors import IdentificationError
from urdfcal.identify.closed_form import identify_closed_form
from urdfcal.identify.jacobian import design_jacobian
from urdfcal.identify.least_squares import refine
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import (
    add_gaussian_pose_noise,
    joint_ranges,
    perturb_robot,
    protocol_configs,
    random_configs,
)

PUMA = SAMPLES / "puma560.urdf"
STANFORD = SAMPLES / "stanford_arm.urdf"  # a prismatic joint, for the mm columns


@pytest.fixture(scope="module")
def puma():
    return load_chain(PUMA)


def _pose_data(q: np.ndarray, world_T_tip: np.ndarray, pose: bool = True):
    if pose:
        return SimpleNamespace(q=q, poses=world_T_tip, points=None, tip_point=False, lines=None)
    points = world_T_tip[:, None, :3, 3]
    return SimpleNamespace(q=q, poses=None, points=points, tip_point=True, lines=None)


# --- design_jacobian -----------------------------------------------------------------------


@pytest.mark.parametrize("pose", [True, False])
def test_design_jacobian_is_the_inverse_covariance_that_refine_reports(puma, pose):
    model = CpcModel.from_chain(puma)
    q = random_configs(puma, 30, np.random.default_rng(1))
    J, names = design_jacobian(model, q, pose=pose, sigma_mm=0.2, sigma_deg=0.1)
    assert J.shape == (30 * (6 if pose else 3), len(names))
    result = refine(model, _pose_data(q, model.fk(q), pose), sigma_mm=0.2, sigma_deg=0.1)
    assert result.rank == len(names) == result.n_parameters
    q_test = random_configs(puma, 20, np.random.default_rng(2))
    Jt, _ = design_jacobian(model, q_test, pose=pose, sigma_mm=0.2, sigma_deg=0.1)
    G = Jt.reshape(20, -1, len(names))[:, :3] * 0.2e-3  # m per parameter
    std = np.sqrt(np.einsum("kip,pq,kiq->k", G, np.linalg.inv(J.T @ J), G))
    np.testing.assert_allclose(std, result.predicted_position_std(q_test), rtol=1e-9)
    if pose:
        assert names == result.parameter_names
        np.testing.assert_allclose(np.linalg.inv(J.T @ J), result.covariance, rtol=1e-8, atol=0)


def test_design_jacobian_rows_are_grouped_by_configuration(puma):
    model = CpcModel.from_chain(puma)
    q = random_configs(puma, 5, np.random.default_rng(3))
    J, _ = design_jacobian(model, q, pose=True)
    for k in range(5):
        Jk, _ = design_jacobian(model, q[k : k + 1], pose=True)
        np.testing.assert_allclose(J[6 * k : 6 * k + 6], Jk, rtol=1e-12, atol=1e-9)


# --- the D-optimal selection -------------------------------------------------------------


def _log_det(blocks: np.ndarray, rows) -> float:
    flat = blocks[list(rows)].reshape(-1, blocks.shape[-1])
    sign, value = np.linalg.slogdet(flat.T @ flat)
    return value if sign > 0 else -np.inf


def test_greedy_selection_matches_a_naive_greedy_and_exchanges_leave_no_better_swap():
    rng = np.random.default_rng(0)
    blocks = rng.normal(size=(60, 2, 5)) * rng.uniform(0.1, 10.0, size=5)  # badly scaled
    greedy = select_d_optimal(blocks, 8, passes=0)
    chosen: list[int] = []
    ridge = 1e-6 * np.diag(np.einsum("krp,krp->p", blocks, blocks) / 60)
    for _ in range(8):  # the same greedy by brute force (the ridge in the same scaled units)
        scores = []
        for k in range(60):
            flat = blocks[chosen + [k]].reshape(-1, 5)
            scores.append(-np.inf if k in chosen else np.linalg.slogdet(ridge + flat.T @ flat)[1])
        chosen.append(int(np.argmax(scores)))
    assert sorted(greedy.indices.tolist()) == sorted(chosen)
    assert greedy.log_det == pytest.approx(_log_det(blocks, chosen), abs=1e-9)

    best = select_d_optimal(blocks, 8, passes=20)
    assert best.log_det >= greedy.log_det - 1e-12
    assert len(set(best.indices.tolist())) == 8
    for position in range(8):  # a local optimum: no single swap raises log det
        for j in set(range(60)) - set(best.indices.tolist()):
            swapped = best.indices.copy()
            swapped[position] = j
            assert _log_det(blocks, swapped) <= best.log_det + 1e-9


def test_d_optimal_beats_random_poses(puma):
    model = CpcModel.from_chain(puma)
    plan = plan_d_optimal(puma, 20, np.random.default_rng(4), candidates=600)
    random_log_dets = []
    for seed in range(8):
        q = random_configs(puma, 20, np.random.default_rng(100 + seed))
        J, _ = design_jacobian(model, q, pose=True)
        random_log_dets.append(np.linalg.slogdet(J.T @ J)[1])
    assert plan.log_det > np.mean(random_log_dets) + 1.0
    assert plan.log_det > plan.random_log_det
    assert plan.rank == plan.n_parameters == 30


def test_too_few_poses_say_how_many_are_needed(puma):
    with pytest.raises(IdentificationError, match=r"3 poses cannot determine the 30 .* least 5"):
        plan_d_optimal(puma, 3, np.random.default_rng(0), candidates=200)
    with pytest.raises(IdentificationError, match=r"at least 9 poses"):
        plan_d_optimal(puma, 8, np.random.default_rng(0), candidates=200, pose=False)


# --- the plans and their files -------------------------------------------------------------


def test_per_joint_plan_keeps_the_protocol_and_its_groups(puma, tmp_path):
    plan = plan_per_joint(puma, 5, np.random.default_rng(7), margin=0.1)
    np.testing.assert_array_equal(
        plan.q, protocol_configs(puma, 5, np.random.default_rng(7), margin=0.1)
    )
    path = tmp_path / "poses.csv"
    path.write_text(format_configurations(plan.q, puma, angle_unit="deg", comments=["a\nb"]))
    q = read_configurations(path, puma.joints, angle_unit="deg")
    np.testing.assert_allclose(q, plan.q, rtol=0, atol=1e-13)
    truth = perturb_robot(puma, np.random.default_rng(8))
    world_T_tip = truth.world_T_base @ truth.chain.fk(q)
    result = identify_closed_form(CpcModel.from_chain(puma), q, world_T_tip)
    np.testing.assert_allclose(result.model.fk(q), world_T_tip, atol=1e-9)
    # joint i pairs the rows of its block with each other and with the later blocks' rows
    assert [j.pairs for j in result.joints] == [10 + 25 * (5 - i) for i in range(6)]


@pytest.mark.parametrize("mode", ["per-joint", "d-optimal"])
def test_written_plans_read_back_within_the_margin(mode, tmp_path):
    chain = load_chain(STANFORD)
    margin = 0.1
    rng = np.random.default_rng(5)
    if mode == "per-joint":
        plan = plan_per_joint(chain, 3, rng, margin=margin)
    else:
        plan = plan_d_optimal(chain, 15, rng, candidates=300, margin=margin)
    lo, hi = joint_ranges(chain, margin)
    assert np.all(plan.q >= lo) and np.all(plan.q <= hi)
    for angle, length in (("rad", "m"), ("deg", "mm")):
        path = tmp_path / f"{mode}_{angle}.csv"
        path.write_text(format_configurations(plan.q, chain, angle_unit=angle, length_unit=length))
        q = read_configurations(path, chain.joints, angle_unit=angle, length_unit=length)
        np.testing.assert_allclose(q, plan.q, rtol=3e-16 if angle == "deg" else 0, atol=0)
        assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)


def test_predicted_error_matches_least_squares_on_simulated_robots(puma):
    """Gaussian noise of the stated stds; refine from the nominal model with the true base."""
    sigma_mm, sigma_deg = 0.1, 0.05
    plan = plan_d_optimal(puma, 30, np.random.default_rng(9), candidates=600)
    achieved = []
    for seed in range(4):
        rng = np.random.default_rng(50 + seed)
        truth = perturb_robot(puma, rng)
        true_model = CpcModel.from_chain(truth.chain, truth.world_T_base)
        T = true_model.fk(plan.q)
        measured = add_gaussian_pose_noise(T, rng, sigma_mm=sigma_mm, sigma_deg=sigma_deg)
        start = CpcModel.from_chain(puma, truth.world_T_base)
        fit = refine(start, _pose_data(plan.q, measured), sigma_mm=sigma_mm, sigma_deg=sigma_deg)
        q_test = random_configs(puma, 1000, rng)
        error = fit.model.fk(q_test)[:, :3, 3] - true_model.fk(q_test)[:, :3, 3]
        achieved.append(np.mean(np.linalg.norm(error, axis=1)) * 1000)
    ratio = np.mean(achieved) / plan.accuracy.mean_mm
    assert 0.5 < ratio < 2.0
    assert plan.accuracy.mean_mm < plan.accuracy.rms_mm <= plan.accuracy.max_mm


def test_a_point_on_the_last_axis_is_planned_for_what_positions_show(tmp_path):
    urdf = tmp_path / "on_axis.urdf"
    text = PUMA.read_text()
    start = text.index('<joint name="tool0_joint"')
    origin = text.index("<origin", start)
    end = text.index("/>", origin)
    urdf.write_text(text[:origin] + '<origin xyz="0 0 0.1" rpy="0 0 0"' + text[end:])
    chain = load_chain(urdf)
    plan = plan_d_optimal(chain, 30, np.random.default_rng(0), candidates=400, pose=False)
    assert plan.rank < plan.n_parameters
    assert any("lies on the axis of 'joint_6'" in w for w in plan.warnings)


# --- the command line ------------------------------------------------------------------------


def _run(capsys, *args) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize(
    "options, kind",
    [(["--per-joint", "4"], "pose"), (["--random", "30"], "pose"), (["--random", "30"], "pos")],
)
def test_plan_simulate_fit_end_to_end(tmp_path, capsys, options, kind):
    position = ["--position-only"] if kind == "pos" else []
    poses, data = tmp_path / "poses.csv", tmp_path / "d.csv"
    rc, out, err = _run(capsys, "plan", PUMA, "-o", poses, *options, *position, "--seed", "3")
    assert rc == 0, err
    assert "predicted after calibration" in out and "mean" in out
    assert err == ""
    text = poses.read_text()
    assert text.startswith("# urdfcal") and "predicted after calibration (sigma = 0.1 mm" in text
    header = [line for line in text.splitlines() if not line.startswith("#")][0]
    assert header == ",".join(f"joint_{k}" for k in range(1, 7))
    noise = ["--noise-mm", "0.05", "--noise-deg", "0.02", "--test", "8"]
    rc, _, err = _run(capsys, "simulate", PUMA, "--poses", poses, "-o", data, *noise, *position)
    assert rc == 0, err
    report = tmp_path / "report.json"
    rc, _, err = _run(capsys, "fit", PUMA, data, "-o", tmp_path / "c.urdf", "--report", report)
    assert rc == 0, err
    result = json.loads(report.read_text())
    assert result["refinement"]["rank"] == result["refinement"]["parameters"]
    if options[0] == "--per-joint":
        assert result["method"]["path"] == "closed-form+refine"


def test_plan_errors_are_one_line_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "poses.csv"
    rc, _, err = _run(capsys, "plan", PUMA, "-o", out, "--random", "3", "--candidates", "300")
    assert rc == 2 and err.count("\n") == 1 and "plan at least 5 poses" in err
    assert list(tmp_path.iterdir()) == []
    rc, _, err = _run(capsys, "plan", PUMA, "-o", out, "--candidates", "300")
    assert rc == 2 and "--candidates is for --random" in err
    rc, _, err = _run(capsys, "plan", PUMA, "-o", out, "--per-joint", "1")
    assert rc == 2 and "at least 2 per joint" in err
    out.write_text("keep")
    rc, _, err = _run(capsys, "plan", PUMA, "-o", out, "--per-joint", "2")
    assert rc == 2 and "exists: pass --force" in err
    assert out.read_text() == "keep"
    rc, _, err = _run(capsys, "plan", PUMA, "-o", out, "--per-joint", "2", "--force", "--quiet")
    assert rc == 0 and err == ""
    assert read_configurations(out, load_chain(PUMA).joints).shape == (12, 6)


ARM6 = SAMPLES / "arm6_collision.urdf"
HUGE_BOX = "--keep-out=-1e300,-1e300,-1e300,1e300,1e300,1e300"
TWO_TIPS = ["--tip", "left_tool", "--tip", "right_tool"]
DUAL = ["DUAL"]  # the command, then the dual arm and its two tips (a tree)


@pytest.mark.parametrize(
    "argv, phrase",
    [
        (["plan", PUMA, "--random", "10000000"], "10,000,000 poses asked for: a plan chooses at"),
        (["plan", PUMA, "--per-joint", "10000000"], "60,000,000 poses asked for"),
        (["plan", PUMA, "--random", "40", "--candidates", "100000000"], "draws at most 200,000"),
        (["plan", PUMA, "--seed", "-1"], "--seed: must be an integer >= 0"),
        (["plan", ARM6, "--random", "20", "--avoid-collisions", HUGE_BOX], "beyond 1e+06 m"),
        (
            ["plan", PUMA, "--kind", "pixels", "--frames", "none.json", "--near-m", "2"],
            "--near-m must be positive and below --far-m",
        ),
        (["simulate", PUMA, "--random", "10000000"], "10,000,000 configurations asked for"),
        (["simulate", PUMA, "--test", "10000000"], "at most 2,000,000 at once"),
        (["simulate", PUMA, "--per-joint", "10000000"], "60,000,000 configurations"),
        (
            ["simulate", PUMA, "--random", "10", "--test", "0", "--targets", "300000"],
            "3,000,000 target positions",
        ),
        (["simulate", PUMA, "--seed", "-1"], "--seed: must be an integer >= 0"),
        (["simulate", PUMA, "--tilt-deg", "1e300"], "--tilt-deg: must be at most 180"),
        (["simulate", PUMA, "--kind", "camera", "--mount-deg", "181"], "must be at most 180"),
        ([*DUAL, "simulate", "--random", "10000000"], "10,000,032 configurations asked for"),
        ([*DUAL, "plan", "--random", "10000000"], "10,000,000 poses asked for"),
        ([*DUAL, "plan", "--random", "3000"], "from 1000 candidates per tip (2 tips)"),
    ],
)
def test_sizes_and_ranges_beyond_reason_are_quick_one_line_errors(tmp_path, capsys, argv, phrase):
    """Sizes that would take minutes and gigabytes (or fail deep inside numpy, OpenCV or
    python-fcl) are refused before any work, in one line, writing nothing."""
    out = tmp_path / "out.csv"
    if argv[0] == "DUAL":
        argv = [
            argv[1],
            FIXTURES / "dual_arm.urdf",
            *TWO_TIPS,
            *argv[2:],
        ]
    rc, _, err = _run(capsys, *argv, "-o", out)
    assert rc == 2 and err.count("\n") == 1 and phrase in err, err
    assert err.startswith("urdfcal: error:") and not out.exists()
