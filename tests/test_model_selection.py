"""Model selection (`fit --model`, priors, --free/--fix, compliance, --drop-outliers,
--group-column) on simulated data where the right answer is known."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yourdfpy
from scipy.spatial.transform import Rotation

from tests.conftest import SAMPLES
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.data.writer import write_measurements
from urdfcal.errors import IdentificationError
from urdfcal.identify.calibrate import calibrate
from urdfcal.identify.compliance import gravity_model
from urdfcal.identify.prior import Prior
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import transforms_from
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import add_pose_noise, perturb_robot, random_configs


@pytest.fixture(scope="module")
def puma():
    return load_chain(SAMPLES / "puma560.urdf", tip="tool0")


def _world(rng) -> np.ndarray:
    return transforms_from(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-1, 1, 3))


def _held_out(cal, true: CpcModel, q, q_true=None) -> float:
    """Mean 3-D tip error (mm) of the calibrated model at q against the truth (seen at q_true)."""
    got = cal.model.fk(q)[:, :3, 3]
    want = true.fk(q if q_true is None else q_true)[:, :3, 3]
    return float(np.mean(np.linalg.norm(got - want, axis=1)) * 1000.0)


def test_zero_offset_truth_few_poses_frees_few(puma):
    """A truth that differs from nominal only in encoder zero offsets, 12 noisy poses: auto
    picks the offsets model (16 parameters, not 30) by BIC and beats the complete set."""
    rng = np.random.default_rng(1)
    offsets = np.deg2rad(rng.uniform(-0.5, 0.5, puma.n))
    true = CpcModel.from_chain(puma, _world(rng))
    q, q_test = random_configs(puma, 12, rng), random_configs(puma, 100, rng)
    data = Measurements.of_rows(
        puma.joints, q, poses=add_pose_noise(true.fk(q + offsets), rng, 0.05, 0.1)
    )
    auto = calibrate(puma, data, compliance="off")
    full = calibrate(puma, data, compliance="off", model="full")
    assert auto.selection["bic"]["offsets"] < auto.selection["bic"]["complete"]
    assert auto.refinement.n_parameters == 16 and full.refinement.n_parameters == 30
    assert _held_out(auto, true, q_test, q_test + offsets) < 0.8 * _held_out(
        full, true, q_test, q_test + offsets
    )


def test_offsets_model_exact_on_noise_free_offsets(puma):
    """--model offsets recovers a zero-offset-only truth to machine precision."""
    rng = np.random.default_rng(2)
    offsets = np.deg2rad(rng.uniform(-0.5, 0.5, puma.n))
    true = CpcModel.from_chain(puma, _world(rng))
    q, q_test = random_configs(puma, 10, rng), random_configs(puma, 50, rng)
    data = Measurements.of_rows(puma.joints, q, poses=true.fk(q + offsets))
    cal = calibrate(puma, data, model="offsets", compliance="off")
    assert _held_out(cal, true, q_test, q_test + offsets) < 1e-9
    names = cal.refinement.parameter_names
    assert "joint_3.rot_z" in names and "joint_3.rot_x" not in names


def test_plentiful_data_free_the_complete_set(puma):
    """Every parameter perturbed and 100 poses: auto fits the complete minimal set, no
    prior, no compliance (the truth has none)."""
    rng = np.random.default_rng(3)
    truth = perturb_robot(puma, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q = random_configs(puma, 100, rng)
    data = Measurements.of_rows(puma.joints, q, poses=add_pose_noise(true.fk(q), rng, 0.05, 0.1))
    cal = calibrate(puma, data)
    assert cal.refinement.n_parameters == 30
    assert cal.selection["decision"].startswith("the data determine every link parameter")
    assert cal.refinement.effective_parameters == cal.refinement.n_parameters
    assert cal.compensation is None and cal.selection["compliance"]["used"] is False


def test_few_noisy_points_get_a_prior():
    """Position data of one point on a 7-joint arm from 25 postures with 1 mm noise: the
    evidence asks for a prior toward the nominal URDF; it shrinks the fit (fewer effective
    parameters than the complete set) and does not generalise worse than the complete set."""
    chain = load_chain(SAMPLES / "arm7.urdf", tip="tool0")
    rng = np.random.default_rng(4)
    truth = perturb_robot(chain, rng, offset_mm=0.5, angle_deg=0.1)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q, q_test = random_configs(chain, 25, rng), random_configs(chain, 200, rng)
    points = true.fk(q)[:, :3, 3] + rng.normal(0, 1e-3, (len(q), 3))
    data = Measurements.of_rows(chain.joints, q, points=points[:, None])
    auto = calibrate(chain, data, compliance="off")
    full = calibrate(chain, data, compliance="off", model="full")
    assert auto.selection["prior"]["length_mm"] > 0
    assert auto.refinement.effective_parameters < full.refinement.n_parameters - 2

    def err(cal):
        got = cal.model.fk(q_test)[:, :3, 3]
        return np.mean(np.linalg.norm(got - true.fk(q_test)[:, :3, 3], axis=1))

    assert err(auto) < err(full)


def test_prior_by_hand_pulls_toward_nominal(puma):
    """A tight prior keeps the link parameters near nominal; a loose one approaches the
    complete fit (noise-free data: to machine precision)."""
    rng = np.random.default_rng(5)
    truth = perturb_robot(puma, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q, q_test = random_configs(puma, 30, rng), random_configs(puma, 50, rng)
    data = Measurements.of_rows(puma.joints, q, poses=true.fk(q))
    loose = calibrate(puma, data, prior=Prior(length_m=10.0, angle_rad=10.0), compliance="off")
    tight = calibrate(puma, data, prior=Prior(length_m=1e-7, angle_rad=1e-7), compliance="off")
    assert _held_out(loose, true, q_test) < 1e-6
    assert _held_out(tight, true, q_test) > 1.0
    assert tight.selection["decision"] == "prior set by hand"


def test_fix_keeps_a_parameter_and_unknown_names_fail(puma):
    rng = np.random.default_rng(6)
    truth = perturb_robot(puma, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q = random_configs(puma, 40, rng)
    data = Measurements.of_rows(puma.joints, q, poses=true.fk(q))
    cal = calibrate(puma, data, fix=("joint_3.x",), free=("joint_4.rot_z",), compliance="off")
    names = cal.refinement.parameter_names
    assert "joint_3.x" not in names and "joint_4.rot_z" in names
    with pytest.raises(IdentificationError, match="unknown parameter 'joint_3.rot_q'"):
        calibrate(puma, data, fix=("joint_3.rot_q",))


def test_compliance_recovered_and_not_invented(puma):
    """A truth that sags under the URDF's gravity load (joints 2 and 3): auto finds the
    term, recovers the coefficients to machine precision on noise-free data, and the same
    data without sag get none."""
    rng = np.random.default_rng(7)
    truth = perturb_robot(puma, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    gravity = gravity_model(puma, yourdfpy.URDF.load(str(puma.path), load_meshes=False))
    q, q_test = random_configs(puma, 60, rng), random_configs(puma, 50, rng)
    c = np.zeros(puma.n)
    c[1], c[2] = np.deg2rad(0.01), np.deg2rad(0.02)  # rad per N·m
    sag = lambda qs: qs + c * gravity.torques(qs)  # noqa: E731
    data = Measurements.of_rows(puma.joints, q, poses=true.fk(sag(q)))
    comp = calibrate(puma, data).compensation
    assert comp is not None and comp.compliance.joints == (1, 2)
    np.testing.assert_allclose(comp.compliance.coefficients, c[1:3], rtol=1e-8)
    got = comp.model.fk(comp.deflect(q_test))[:, :3, 3]
    assert np.max(np.linalg.norm(got - true.fk(sag(q_test))[:, :3, 3], axis=1)) < 1e-12
    noisy = Measurements.of_rows(puma.joints, q, poses=add_pose_noise(true.fk(q), rng, 0.05, 0.1))
    assert calibrate(puma, noisy).compensation is None
    with pytest.raises(IdentificationError, match="identifies the complete model only"):
        calibrate(puma, data, method="closed-form", compliance="on")


def test_cli_drop_outliers_and_group_column(tmp_path, puma):
    """--drop-outliers lists and drops three gross rows, then refits; --group-column gives
    held-out residuals per group and is not an ignored column; a missing one is an error."""
    rng = np.random.default_rng(8)
    truth = perturb_robot(puma, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q = random_configs(puma, 60, rng)
    poses = add_pose_noise(true.fk(q), rng, 0.01, 0.05)
    poses[[3, 17, 40], :3, 3] += 0.01  # 10 mm blunders
    split = np.where(np.arange(60) < 45, "train", "test")
    data = Measurements.of_rows(puma.joints, q, poses=poses, split=split)
    csv = tmp_path / "d.csv"
    session = np.where(np.arange(60) % 2, "b", "a")
    csv.write_text(write_measurements(csv, data, extra_columns={"session": session}))
    report = tmp_path / "r.json"
    argv = ["fit", str(puma.path), str(csv), "-o", str(tmp_path / "c.urdf"), "--quiet"]
    argv += ["--report", str(report), "--drop-outliers", "--group-column", "session"]
    assert main(argv) == 0
    r = json.loads(report.read_text())
    assert sorted(o["row"] for o in r["dropped_rows"]) == [3, 17, 40]
    assert "session" not in r["data"]["ignored_columns"]
    groups = r["residuals"]["test_by"]["group"]
    assert set(groups) == {"a", "b"}
    assert sum(g["calibrated"]["position_mm"]["count"] for g in groups.values()) == 15
    kept = r["residuals"]["test"]["calibrated"]["position_mm"]["mean"]
    assert main([a for a in argv if a != "--drop-outliers"] + ["--force"]) == 0
    pulled = json.loads(report.read_text())["residuals"]["test"]["calibrated"]["position_mm"]
    assert kept < 0.5 * pulled["mean"]
    argv[-1] = "lot"
    assert main(argv + ["--force"]) == 2


def test_cli_compliance_report_and_check(tmp_path, puma, capsys):
    """fit writes the compliance term into the report's compensation (not the -o URDF, which
    is the fit without it); check of the -o URDF with that report sees the URDF alone and
    reproduces fit's calibrated residuals; the compensation applied by check
    (--compensation) reproduces fit's compensated ones."""
    rng = np.random.default_rng(9)
    truth = perturb_robot(puma, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    gravity = gravity_model(puma, yourdfpy.URDF.load(str(puma.path), load_meshes=False))
    q = random_configs(puma, 50, rng)
    c = np.zeros(puma.n)
    c[1] = np.deg2rad(0.01)
    poses = true.fk(q + c * gravity.torques(q))
    split = np.where(np.arange(50) < 40, "train", "test")
    csv, report, urdf = tmp_path / "d.csv", tmp_path / "r.json", tmp_path / "c.urdf"
    data = Measurements.of_rows(puma.joints, q, poses=poses, split=split)
    csv.write_text(write_measurements(csv, data))
    comp = tmp_path / "comp.yaml"
    argv = ["fit", str(puma.path), str(csv), "-o", str(urdf), "--report", str(report)]
    assert main(argv + ["--quiet", "--compensation", str(comp)]) == 0
    r = json.loads(report.read_text())
    term = r["compensation"]["compliance_terms"]["joint_2"]
    assert term["deg_per_nm"] == pytest.approx(0.01, rel=1e-7)
    assert "compliance_terms" not in r["model"]
    assert r["residuals"]["test"]["compensated"]["position_mm"]["max"] < 1e-6
    alone = r["residuals"]["test"]["calibrated"]["position_mm"]["max"]
    assert alone > 0.5
    capsys.readouterr()
    check = ["check", str(urdf), str(csv), "--world-T-base", str(report), "--split", "test"]
    assert main(check) == 0
    out = capsys.readouterr().out
    assert "compliance from" not in out
    line = next(s for s in out.splitlines() if s.startswith("test "))
    assert float(line.split()[4]) == pytest.approx(alone, rel=1e-6)  # max mm
    check = ["check", str(tmp_path / "comp.urdf"), str(csv), "--compensation", str(comp)]
    assert main(check + ["--split", "test"]) == 0
    out = capsys.readouterr().out
    assert "compensation from" in out
    line = next(s for s in out.splitlines() if s.startswith("test "))
    assert float(line.split()[4]) < 1e-6


def test_cli_prior_free_and_fix(tmp_path, puma):
    """--prior-mm/--prior-deg, --free and --fix reach the fit and the report; an unknown
    name is one exit-2 line."""
    rng = np.random.default_rng(10)
    truth = perturb_robot(puma, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q = random_configs(puma, 30, rng)
    data = Measurements.of_rows(puma.joints, q, poses=add_pose_noise(true.fk(q), rng, 0.01, 0.05))
    csv, report = tmp_path / "d.csv", tmp_path / "r.json"
    csv.write_text(write_measurements(csv, data))
    argv = ["fit", str(puma.path), str(csv), "-o", str(tmp_path / "c.urdf"), "--quiet"]
    argv += ["--report", str(report), "--prior-mm", "1", "--prior-deg", "0.1"]
    argv += ["--fix", "joint_3.x", "--free", "joint_4.rot_z"]
    assert main(argv) == 0
    r = json.loads(report.read_text())
    assert r["model"]["prior"] == {"length_mm": pytest.approx(1.0), "angle_deg": pytest.approx(0.1)}
    assert r["model"]["fix"] == ["joint_3.x"] and r["model"]["free"] == ["joint_4.rot_z"]
    assert "joint_3.x_mm" not in r["refinement"]["parameter_std"]
    assert "joint_4.rot_z_deg" in r["refinement"]["parameter_std"]
    assert main([*argv[:-1], "joint_4.rot_q", "--force"]) == 2


def test_the_evidence_gradient_is_exact():
    """The log evidence's gradient (what L-BFGS-B steps on) against central differences, on
    a random linearised problem of two noise groups and two prior kinds; it vanishes at
    the optimum found."""
    import math

    import scipy.optimize

    from urdfcal.identify import selection

    rng = np.random.default_rng(1)
    J = rng.normal(size=(120, 14))
    z = 0.3 * rng.normal(size=120) + J @ (0.01 * rng.normal(size=14))
    groups, kinds = [slice(0, 80), slice(80, 120)], ["length"] * 5 + ["angle"] * 6 + [None] * 3
    names = ["angle", "length"]
    problem = selection._Evidence(
        [(J[g].T @ J[g], -J[g].T @ z[g], float(z[g] @ z[g])) for g in groups],
        np.array([80, 40]),
        names,
        {k: np.array([c == k for c in kinds]) for k in names},
        np.array([k is not None for k in kinds]),
    )
    params = np.array([0.1, -0.3, math.log(0.5), math.log(2.0)])
    _, gradient = problem.value_and_gradient(params)
    step = 1e-6 * np.eye(4)
    central = [(problem.solve(params + h)[0] - problem.solve(params - h)[0]) / 2e-6 for h in step]
    np.testing.assert_allclose(gradient, central, rtol=1e-6, atol=1e-6)
    found = scipy.optimize.minimize(problem.value_and_gradient, params, jac=True, method="L-BFGS-B")
    gradient = problem.value_and_gradient(found.x)[1]  # against its terms, about 2n each
    assert found.success and np.max(np.abs(gradient)) < 1e-4 * 2 * problem.n.sum()
