"""The judge (urdfcal.identify.judge): never a silent bad calibration.

Data that cannot be this robot's (the usual mix-ups, a moved tracker), joints whose
motion the rows cannot see, and heavy contamination (robust start, --drop-outliers,
robust losses). Small simulated sets, the held-out rows simulated separately."""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.conftest import SAMPLES
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.data.writer import write_measurements
from urdfcal.errors import IdentificationError, PoorFitError
from urdfcal.identify.calibrate import calibrate
from urdfcal.identify.consensus import consensus_rows
from urdfcal.identify.judge import frame_step
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import invert_transforms, transforms_from
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import add_pose_noise, perturb_robot, random_configs


@pytest.fixture(scope="module")
def puma():
    return load_chain(SAMPLES / "puma560.urdf")


@pytest.fixture(scope="module")
def mixed():
    return load_chain(SAMPLES / "mixed_chain.urdf", tip="tool0")


def _simulate(chain, seed: int, rows: int = 36, q=None, noise_mm=0.05, noise_deg=0.01):
    """(train Measurements, true CpcModel, held-out q, held-out poses): noisy poses of a
    seeded perturbed robot; the held-out rows are drawn and measured separately."""
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q = random_configs(chain, rows, rng) if q is None else q
    poses = add_pose_noise(true.fk(q), rng, noise_deg, noise_mm)
    q_test = random_configs(chain, 30, rng)
    measured = add_pose_noise(true.fk(q_test), rng, noise_deg, noise_mm)
    return Measurements.of_rows(chain.joints, q, poses=poses), true, q_test, measured


def _held_out_mm(cal, q_test, poses_test) -> float:
    d = cal.model.fk(q_test)[:, :3, 3] - poses_test[:, :3, 3]
    return 1000.0 * float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _quat_wxyz(poses: np.ndarray) -> np.ndarray:
    """The poses as read from a file whose qx, qy, qz, qw columns hold w, x, y, z."""
    xyzw = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    out = poses.copy()
    out[:, :3, :3] = Rotation.from_quat(xyzw[:, [3, 0, 1, 2]]).as_matrix()
    return out


def _swap(q, i, j):
    q = q.copy()
    q[:, [i, j]] = q[:, [j, i]]
    return q


def _scaled(a, index, factor):
    a = a.copy()
    a[index] *= factor
    return a


def _rows(chain, q, poses):
    return Measurements.of_rows(chain.joints, q, poses=poses)


def _with_rotation(poses, R):
    out = poses.copy()
    out[:, :3, :3] = R
    return out


#: (what is mixed up: (chain, rows) -> the rows as read, the cause the error must name)
MIX_UPS = {
    "two joint columns swapped": (
        lambda c, d: _rows(c, _swap(d.q, 0, 2), d.poses),
        r"joint columns joint_1 and joint_3 are swapped",
    ),
    "quaternion written w, x, y, z": (
        lambda c, d: _rows(c, d.q, _quat_wxyz(d.poses)),
        r"quaternion is written w, x, y, z",
    ),
    "conjugated quaternion": (
        lambda c, d: _rows(
            c, d.q, _with_rotation(d.poses, np.transpose(d.poses[:, :3, :3], (0, 2, 1)))
        ),
        r"quaternions are conjugated",
    ),
    "rows shifted by one": (
        lambda c, d: _rows(c, d.q[:-1], d.poses[1:]),
        r"rows are shifted by one",
    ),
    "one axis in m under --length-unit mm": (
        lambda c, d: _rows(c, d.q, _scaled(d.poses, (slice(None), 1, 3), 1e-3)),
        r"the y column is in m, unlike the other axes",
    ),
    "one joint column in rad under --angle-unit deg": (
        lambda c, d: _rows(c, _scaled(d.q, (slice(None), 3), np.pi / 180), d.poses),
        r"joint column joint_4 is in rad",
    ),
    "camera rows without --pose-of world-in-tip": (
        lambda c, d: _rows(c, d.q, invert_transforms(d.poses)),
        r"--pose-of world-in-tip",
    ),
}


@pytest.mark.parametrize("name", list(MIX_UPS))
def test_a_mix_up_is_refused_and_named(puma, name):
    train, *_ = _simulate(puma, 1)
    corrupt, cause = MIX_UPS[name]
    with pytest.raises(PoorFitError) as error:
        calibrate(puma, corrupt(puma, train))
    text = str(error.value)
    assert "cannot be this robot's" in text and "nothing written" in text
    assert "likely cause: " in text and len(text.splitlines()) == 1
    assert re.search(cause, text), text


def test_the_same_rows_unmixed_pass(puma):
    train, _, q_test, poses_test = _simulate(puma, 1)
    cal = calibrate(puma, train)
    assert not cal.verdict.poor and cal.verdict.findings == ()
    assert _held_out_mm(cal, q_test, poses_test) < 0.2


@pytest.mark.parametrize("at", [20, 33])
def test_a_moved_tracker_is_reported_at_its_row(puma, at):
    """A tracker bumped by 2 deg / 20 mm after row 20 of 40, or after row 33 (the moved
    rows are then outliers of the others' fit)."""
    train, *_ = _simulate(puma, 2, rows=40)
    bump = transforms_from(
        Rotation.from_rotvec(np.radians(2.0) * np.array([0, 0.6, 0.8])).as_matrix(), [0.02, 0, 0]
    )
    poses = train.poses.copy()
    poses[at:] = bump @ poses[at:]
    with pytest.raises(PoorFitError) as error:
        calibrate(puma, Measurements.of_rows(puma.joints, train.q, poses=poses))
    assert f"the measurement frame moved at row {at + 1} (line {at + 1})" in str(error.value)
    assert "outliers" not in str(error.value)


def test_frame_step_finds_nothing_in_clean_residuals():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (60, 3))
    b = a + rng.normal(0, 1e-4, a.shape)
    assert frame_step(a, b, np.arange(60), 1e-4) is None
    moved = b.copy()
    moved[30:] += [0.01, 0, 0]
    at, fraction, _, shift = frame_step(a, moved, np.arange(60), 1e-4)
    assert at == 30 and fraction > 0.9 and shift == pytest.approx(0.01, rel=0.05)
    assert frame_step(a, a + 1e-15 * moved, np.arange(60), 1e-7) is None  # round-off


def test_another_robots_data_are_refused(puma):
    """PUMA rows fitted to another six-joint arm of the same joint names (within limits)."""
    other = load_chain(SAMPLES / "arm6_collision.urdf")
    train, *_ = _simulate(puma, 3)
    lo = np.array([j.lower for j in other.joints])
    hi = np.array([j.upper for j in other.joints])
    inside = np.all((train.q > lo) & (train.q < hi), axis=1)
    rows = Measurements.of_rows(other.joints, train.q[inside], poses=train.poses[inside])
    with pytest.raises(PoorFitError, match=r"train RMS .* mm .*above the .* mm that an instrument"):
        calibrate(other, rows)


def test_real_shaped_misspecification_is_not_refused(puma):
    """Unmodelled errors of a few mm (a joint-dependent sag the model cannot hold, far
    beyond the noise): the fit is poor against the noise, not against an instrument."""
    train, *_ = _simulate(puma, 4)
    poses = train.poses.copy()
    poses[:, 2, 3] -= 0.002 * np.sin(2.0 * train.q[:, 1]) * np.cos(train.q[:, 2])
    cal = calibrate(puma, Measurements.of_rows(puma.joints, train.q, poses=poses))
    assert not cal.verdict.poor


# --- excitation ------------------------------------------------------------------------


def _held(chain, seed, joint, value, jitter, rows=36):
    rng = np.random.default_rng(seed + 100)
    q = random_configs(chain, rows, rng)
    q[:, chain.names.index(joint)] = value + jitter * rng.standard_normal(rows)
    return _simulate(chain, seed, q=q)


@pytest.mark.parametrize("model", ["auto", "full"])
def test_a_joint_held_with_encoder_jitter_is_an_error(puma, model):
    train, *_ = _held(puma, 5, "joint_4", 0.3, 1e-6)
    with pytest.raises(
        IdentificationError,
        match=r"joint 'joint_4' moves only .* rad \(from 0.29.* to 0.30.* rad\).*"
        "--allow-unidentifiable",
    ):
        calibrate(puma, train, model=model)


def test_allow_unidentifiable_keeps_the_unseen_joint_nominal(puma):
    train, true, q_test, poses_test = _held(puma, 5, "joint_4", 0.3, 1e-6)
    cal = calibrate(puma, train, allow_unidentifiable=True)
    (entry,) = cal.selection["unseen_joints"]
    assert entry["joint"] == "joint_4" and entry["motion_in_noise_stds"] < 10
    assert cal.refinement.rank < cal.refinement.n_parameters
    assert not cal.verdict.poor
    q_test[:, 3] = 0.3  # where the data were taken, the model predicts the truth
    assert _held_out_mm(cal, q_test, true.fk(q_test)) < 0.3


@pytest.mark.parametrize(("joint", "jitter", "unit"), [("j3", 1e-5, "m"), ("j4", 1e-6, "rad")])
def test_mixed_chain_barely_moving_joints_are_errors(mixed, joint, jitter, unit):
    value = 0.1 if joint == "j3" else 0.3
    train, *_ = _held(mixed, 6, joint, value, jitter)
    with pytest.raises(IdentificationError, match=rf"joint '{joint}' moves only .* {unit} \(from"):
        calibrate(mixed, train)


# --- contamination ---------------------------------------------------------------------


def _contaminate(chain, train, share: float, seed: int):
    rng = np.random.default_rng(seed)
    rows = rng.choice(len(train.q), int(round(share * len(train.q))), replace=False)
    poses = train.poses.copy()
    poses[rows, :3, 3] += rng.normal(0.0, 0.1, (len(rows), 3))
    poses[rows, :3, :3] = (
        Rotation.random(len(rows), random_state=seed).as_matrix() @ poses[rows, :3, :3]
    )
    return _rows(chain, train.q, poses), rows


def test_forty_percent_gross_outliers_are_dropped(puma):
    """40 % gross rows: flagged and dropped from a consensus start; the held-out error within
    1.2 times the clean fit's."""
    train, _, q_test, poses_test = _simulate(puma, 7, rows=50)
    clean = _held_out_mm(calibrate(puma, train), q_test, poses_test)
    dirty, rows = _contaminate(puma, train, 0.4, 7)
    assert not consensus_rows(CpcModel.from_chain(puma), dirty)[rows].any()
    cal = calibrate(puma, dirty, drop_outliers=True)
    assert sorted(o["row"] for o in cal.dropped) == sorted(rows.tolist())
    assert _held_out_mm(cal, q_test, poses_test) < 1.2 * clean
    with pytest.raises(PoorFitError, match=r"outliers .*pass --drop-outliers"):
        calibrate(puma, dirty)


@pytest.fixture(scope="module")
def cauchy_full(puma):
    """(rows with 20 % gross outliers, held-out q, held-out poses, their --loss cauchy
    --model full fit): fitted once for the tests below."""
    train, _, q_test, poses_test = _simulate(puma, 8, rows=50)
    dirty, _ = _contaminate(puma, train, 0.2, 8)
    return dirty, q_test, poses_test, calibrate(puma, dirty, loss="cauchy", model="full")


def test_robust_loss_converges_with_a_robust_noise_estimate(cauchy_full):
    _, q_test, poses_test, cal = cauchy_full
    assert cal.refinement.converged, cal.refinement.message
    # U[±0.05 mm] per axis: std 0.029 mm; the outliers do not inflate it
    assert 0.015 < cal.refinement.sigma_mm < 0.06
    assert _held_out_mm(cal, q_test, poses_test) < 0.2


def test_robust_loss_chooses_the_model_on_the_consensus_rows(puma, cauchy_full):
    """--loss cauchy with --model auto: the evidence and the BIC would see the outliers (a
    strong prior, 8 mm held out); chosen on the rows that agree with a consensus
    registration, the default fit is as good as the complete set under the same loss."""
    dirty, q_test, poses_test, full = cauchy_full
    cal = calibrate(puma, dirty, loss="cauchy")
    assert "consensus" in cal.selection["robust_choice"]
    assert _held_out_mm(cal, q_test, poses_test) < 1.2 * _held_out_mm(full, q_test, poses_test)


# --- through the CLI -------------------------------------------------------------------


def _csv(tmp_path, chain, data) -> str:
    path = tmp_path / "d.csv"
    path.write_text(write_measurements(path, data))
    return str(path)


@pytest.mark.parametrize("case", ["swapped", "moved", "held"])
def test_cli_refuses_with_one_line_and_writes_nothing(tmp_path, capsys, puma, case):
    if case == "held":
        train, *_ = _held(puma, 5, "joint_4", 0.3, 1e-6)
    else:  # joint_1 within joint_5's limits, so that the swapped file is read
        q = random_configs(puma, 40, np.random.default_rng(9)) * [0.6, 1, 1, 1, 1, 0.37]
        train, *_ = _simulate(puma, 9, q=q)
    if case == "swapped":
        train = Measurements.of_rows(puma.joints, _swap(train.q, 0, 5), poses=train.poses)
    if case == "moved":
        poses = train.poses.copy()
        poses[25:, :3, 3] += [0.0, 0.02, 0.0]
        train = Measurements.of_rows(puma.joints, train.q, poses=poses)
    data = _csv(tmp_path, puma, train)
    out = tmp_path / "out"
    out.mkdir()
    argv = ["fit", str(puma.path), data, "-o", str(out / "c.urdf"), "--report", str(out / "r.json")]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("urdfcal: error: "), err
    expected = {
        "swapped": "joint columns joint_1 and joint_6 are swapped",
        "moved": "the measurement frame moved at row 26",
        "held": "joint 'joint_4' moves only",
    }[case]
    assert expected in err[0]
    assert os.listdir(out) == []
    if case != "held":
        assert main([*argv, "--accept-poor-fit"]) == 0
        judgement = json.loads((out / "r.json").read_text())["judgement"]
        assert judgement["poor_fit"] and judgement["accepted_poor_fit"]
        assert "written with --accept-poor-fit" in capsys.readouterr().err


def test_cli_wrong_tip_names_the_columns_beyond_it(tmp_path, capsys, puma):
    train, *_ = _simulate(puma, 10)
    data = _csv(tmp_path, puma, train)
    argv = ["fit", str(puma.path), data, "-o", str(tmp_path / "c.urdf"), "--tip", "link_4"]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "columns for joint(s) joint_5, joint_6 beyond the tip link 'link_4'" in err
    assert not (tmp_path / "c.urdf").exists()


@pytest.mark.parametrize("name", ["arm6_collision", "arm7", "mixed_chain", "stanford_arm"])
def test_bundled_sample_data_are_not_refused(name):
    """(puma560, scara and gantry: tests/test_cli.py.) A false refusal of good data is as
    bad as a silent bad fit."""
    from urdfcal.data.reader import read_measurements

    chain = load_chain(SAMPLES / f"{name}.urdf")
    data, _ = read_measurements(SAMPLES / f"{name}.csv", chain.joints)
    verdict = calibrate(chain, data.train).verdict
    assert not verdict.poor and verdict.findings == ()
    assert verdict.figures["train_rms_mm"] < 0.05 * verdict.figures["plausible_rms_mm"]


@pytest.mark.parametrize(
    "seed", [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)]
)
def test_an_exact_nominal_urdf_is_not_refused(puma, seed):
    """The nominal URDF is the truth: the calibrated and nominal errors are both noise, and
    either may be the larger."""
    rng = np.random.default_rng(seed)
    truth = perturb_robot(puma, rng, offset_mm=0.0, angle_deg=0.0)
    q = random_configs(puma, 30, rng)
    poses = add_pose_noise(
        CpcModel.from_chain(truth.chain, truth.world_T_base).fk(q), rng, 0.01, 0.05
    )
    verdict = calibrate(puma, Measurements.of_rows(puma.joints, q, poses=poses)).verdict
    assert not verdict.poor, verdict.findings


def test_an_origin_moved_far_from_nominal_is_a_warning(puma, tmp_path):
    """Rows of a PUMA 560 whose upper arm and forearm are 170 mm longer (another robot's):
    the fit is exact and written, with a warning per joint origin moved over 50 mm; the
    PUMA's own rows (a few mm off) give none."""
    import urdfcal

    text = (SAMPLES / "puma560.urdf").read_text()
    for old in ('xyz="0.4318 0 0" rpy="0 0 0"', 'xyz="0 0 0.4318" rpy="1.5707963267949 0 0"'):
        assert text.count(old) == 1
        text = text.replace(old, old.replace("0.4318", "0.6018"))
    (tmp_path / "longer.urdf").write_text(text)
    longer = load_chain(tmp_path / "longer.urdf")
    q = random_configs(puma, 40, np.random.default_rng(5))
    rows = Measurements.of_rows(puma.joints, q, poses=CpcModel.from_chain(longer).fk(q))
    robot = urdfcal.load_robot(SAMPLES / "puma560.urdf")
    said = [w for w in urdfcal.fit(robot, rows).warnings if "far more than a robot" in w]
    assert len(said) >= 1 and "joint 'joint_3' 170.0 mm" in said[0]
    own, *_ = _simulate(puma, 6)
    assert not [w for w in urdfcal.fit(robot, own).warnings if "far more than a robot" in w]
