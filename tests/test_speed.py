"""The fast paths of issue 22 item 2 against their references on moderate problems: the
judge's figures from one blockwise FK pass per model against their plain definitions, the
bounded frame-step scan against the scan of every split, check's sampled second opinion
against pytorch-kinematics on every row, and noise-free data through the blocked least
squares and the judge, recovered to machine precision."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import urdfcal
from urdfcal import api
from urdfcal.data.measurements import Measurements
from urdfcal.identify import frame_step as frame_step_module
from urdfcal.identify import least_squares as ls
from urdfcal.identify import row_errors as row_errors_module
from urdfcal.identify.calibrate import calibrate
from urdfcal.identify.frame_step import frame_step
from urdfcal.identify.judge import judge_fit
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import rotvecs_from_rotations
from urdfcal.robot import torch_fk
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import add_point_noise, add_pose_noise, perturb_robot, random_configs

SAMPLES = Path(__file__).resolve().parents[1] / "sample_robots"


@pytest.fixture(scope="module")
def puma():
    return load_chain(SAMPLES / "puma560.urdf", tip="tool0")


def _simulated(chain, kind: str, rows: int, seed: int, noise: float = 1.0) -> Measurements:
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    q = random_configs(chain, rows, rng)
    tip = truth.world_T_base @ truth.chain.fk(q)
    if kind == "pose":
        poses = add_pose_noise(tip, rng, 0.05 * noise, 0.1 * noise)
        poses[rng.choice(rows, 8, replace=False), :3, 3] += 0.003  # a few outliers
        return Measurements.of_rows(chain.joints, q, poses=poses)
    offsets = np.array([[0.05, 0.0, 0.02], [0.0, 0.06, 0.03]])
    points = np.einsum("nij,kj->nki", tip[:, :3, :3], offsets) + tip[:, None, :3, 3]
    points = add_point_noise(points, rng, 0.1 * noise)
    points[rng.random(points.shape[:2]) < 0.2] = np.nan  # unseen targets
    return Measurements.of_rows(chain.joints, q, points=points, target_ids=("a", "b"))


def _plain_figures(calibration, train) -> dict:
    """The judge's residual figures by their definitions: the FK of all judged rows at once
    and the orientation error as the norm of the rotation vector."""
    refinement = calibration.refinement
    flagged = np.zeros(len(train.q), bool)
    if refinement.outliers and 2 * len(refinement.outliers) < len(train.q):
        flagged[[o["row"] for o in refinement.outliers]] = True
    rows = train.select(np.flatnonzero(~flagged))
    out = {}
    for name, model, targets in (
        ("train", calibration.model, calibration.targets),
        ("nominal", calibration.nominal, calibration.nominal_targets),
    ):
        tip = model.fk(rows.q)
        if rows.poses is not None:
            predicted, measured = tip[:, :3, 3], rows.poses[:, :3, 3]
            R = np.einsum("nji,njk->nik", tip[:, :3, :3], rows.poses[:, :3, :3])
            angle = np.linalg.norm(rotvecs_from_rotations(R), axis=1)
            out[f"{name}_rms_deg"] = float(np.degrees(np.sqrt(np.mean(angle**2))))
        else:
            world = np.einsum("nij,kj->nki", tip[:, :3, :3], targets) + tip[:, None, :3, 3]
            seen = np.all(np.isfinite(rows.points), axis=2)
            predicted, measured = world[seen], rows.points[seen]
        error = np.linalg.norm(predicted - measured, axis=1)
        out[f"{name}_rms_mm"] = 1000.0 * float(np.sqrt(np.mean(error**2)))
        if name == "nominal":
            origin = model.world_T_joint1[:3, 3]
            out["reach_m"] = float(np.max(np.linalg.norm(predicted - origin, axis=1)))
    return out


@pytest.mark.parametrize(("kind", "seed"), [("pose", 0), ("targets", 1)])
def test_judge_figures_match_their_plain_definitions(puma, kind, seed, monkeypatch):
    train = _simulated(puma, kind, 500, seed)
    calibration = calibrate(puma, train, method="refine", model="full", compliance="off")
    assert calibration.verdict is not None and not calibration.verdict.poor
    if kind == "pose":
        assert calibration.refinement.outliers  # the judged rows are a subset
    expected = _plain_figures(calibration, train)
    monkeypatch.setattr(row_errors_module, "FK_ROWS", 97)  # many blocks, a partial last one
    figures = judge_fit(calibration, train, puma).figures
    for key, value in expected.items():
        assert figures[key] == pytest.approx(value, rel=1e-12, abs=0), key


def _step_case(rng, rows: int, at: int | None, per_row: int = 1):
    a = rng.uniform(-1.0, 1.0, (rows * per_row, 3)) + [0.5, -0.3, 1.0]
    b = a + rng.normal(0.0, 1e-4, a.shape)
    row = np.repeat(np.arange(rows), per_row)
    if per_row > 1:
        keep = rng.random(len(row)) > 0.3
        a, b, row = a[keep], b[keep], row[keep]
    if at is not None:
        b[row >= at] += [0.01, 0.0, 0.003]
    return a, b, row


@pytest.mark.parametrize(
    ("rows", "at", "per_row", "grid"),
    [
        (3000, None, 1, 16),
        (3000, 1234, 1, 16),
        (3000, 2600, 3, 7),
        (5000, 4300, 1, 64),
        (80, 40, 1, 4),
    ],
)
def test_bounded_frame_step_scan_is_the_scan_of_every_split(rows, at, per_row, grid, monkeypatch):
    """Same row, fraction, turn and shift, to the bit, with or without a step."""
    monkeypatch.setattr(frame_step_module, "GRID_ROWS", grid)
    monkeypatch.setattr(frame_step_module, "SPLIT_BLOCK", 3 * grid + 1)  # runs in pieces
    a, b, row = _step_case(np.random.default_rng(rows + (at or 0)), rows, at, per_row)
    for sigma in (1e-4, 0.0):
        full = frame_step(a, b, row, sigma, prune=False)
        assert frame_step(a, b, row, sigma) == full
        assert (full is None) == (at is None)
        if at is not None:
            assert full[0] == at


def test_second_opinion_checks_a_sample_beyond_its_rows(puma, monkeypatch):
    q = random_configs(puma, 300, np.random.default_rng(2))
    whole = torch_fk.second_opinion(puma, q)
    assert whole.by_torch and whole.rows == 300 and whole.difference < 1e-12
    monkeypatch.setattr(torch_fk, "SECOND_OPINION_ROWS", 40)
    sampled = torch_fk.second_opinion(puma, q)
    assert not sampled.by_torch and sampled.rows == 40 and sampled.difference < 1e-12
    assert np.max(np.abs(sampled.base_T_tip - whole.base_T_tip)) < 1e-14

    class Off:  # a reader that sees another robot: 1 µm along x at every row
        document, base, tip = puma.document, puma.base, puma.tip

        @staticmethod
        def fk(rows):
            out = puma.fk(rows)
            out[:, 0, 3] += 1e-6
            return out

    disagreeing = torch_fk.second_opinion(Off, q)
    assert disagreeing.by_torch and disagreeing.difference == pytest.approx(1e-6)
    assert np.max(np.abs(disagreeing.base_T_tip - whole.base_T_tip)) < 1e-14


def test_check_beyond_the_second_opinions_rows_matches_every_row(puma, tmp_path, monkeypatch):
    robot = api.load_robot(SAMPLES / "puma560.urdf", tip="tool0")
    data = replace(_simulated(puma, "pose", 200, 4), path=str(tmp_path / "d.csv"))
    whole = urdfcal.check(robot, data)
    monkeypatch.setattr(torch_fk, "SECOND_OPINION_ROWS", 50)
    sampled = urdfcal.check(robot, data)
    assert whole.sampled_rows is None and sampled.sampled_rows == 50
    for a, b in (
        (whole.residuals.position, sampled.residuals.position),
        (whole.residuals.orientation, sampled.residuals.orientation),
    ):
        assert np.max(np.abs(a - b) / np.abs(a)) < 1e-9  # FK round-off of either reader
    assert sampled.summary()["position_mm"]["rms"] == pytest.approx(
        whole.summary()["position_mm"]["rms"], rel=1e-12
    )


def test_noise_free_data_through_the_blocked_path_and_the_judge(puma, monkeypatch):
    """Noise-free poses: the blocked least squares recovers the true robot to machine
    precision, and the judge (a bounded frame-step scan) finds nothing."""
    monkeypatch.setattr(ls, "LARGE_PROBLEM", 0)
    monkeypatch.setattr(frame_step_module, "GRID_ROWS", 8)
    rng = np.random.default_rng(7)
    truth = perturb_robot(puma, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q = random_configs(puma, 400, rng)
    train = Measurements.of_rows(puma.joints, q, poses=true.fk(q))
    calibration = calibrate(puma, train, method="refine")
    assert not calibration.verdict.poor and "frame_step" not in calibration.verdict.figures
    q_test = random_configs(puma, 200, rng)
    error = calibration.model.fk(q_test) - true.fk(q_test)
    assert np.max(np.abs(error[:, :3, 3])) < 1e-12  # m
    assert np.max(np.abs(error[:, :3, :3])) < 1e-12
    assert calibration.verdict.figures["train_rms_mm"] < 1e-9


_CELLS = ["0_1", " 0.5", "+1e-3", ".5", "1.", "-0.0", "\t0.2", "1E-1", "0.1", "0"]


@pytest.mark.parametrize("bad", [None, "", "abc", "nan", "inf", "1e400", "1__0"])
def test_reader_fast_cells_match_the_cell_by_cell_reading(puma, tmp_path, monkeypatch, bad):
    """Plain pieces are split at once and converted by fastnumbers: the same numbers as
    float() of each cell, the same error for an empty, non-numeric or non-finite cell."""
    from urdfcal.data import csv_text
    from urdfcal.data.reader import read_measurements

    rng = np.random.default_rng(3)
    lines = [",".join(puma.names + ["x", "y", "z", "split"])]
    for k in range(300):
        cells = [repr(float(v)) for v in rng.uniform(-1.0, 1.0, puma.n + 3)]
        cells[k % (puma.n + 3)] = _CELLS[k % len(_CELLS)]
        lines.append(",".join(cells + ["train" if k % 7 else "test"]))
    if bad is not None:
        lines[200] = lines[200].replace(lines[200].split(",")[2], bad, 1)
    path = tmp_path / "d.csv"
    path.write_text("\n".join(lines) + "\n")
    monkeypatch.setattr(csv_text, "CHUNK_ROWS", 64)

    def read():
        try:
            return read_measurements(path, puma.joints)[0]
        except Exception as error:  # noqa: BLE001 (the message is compared)
            return f"{type(error).__name__}: {error}"

    calls = []
    extend = csv_text._extend_plain
    monkeypatch.setattr(csv_text, "_extend_plain", lambda *a: calls.append(1) or extend(*a))
    fast = read()
    assert len(calls) >= (4 if bad is None else 1)  # the fast path read the chunks
    monkeypatch.setattr(csv_text, "_plain_cells", lambda *args: None)
    slow = read()
    if isinstance(slow, str):
        assert fast == slow and bad is not None
        return
    assert bad is None
    for field in ("q", "points", "lines", "split"):
        assert np.array_equal(getattr(fast, field), getattr(slow, field)), field
    assert np.signbit(fast.q).tolist() == np.signbit(slow.q).tolist()
