"""The paths that keep large data fast and bounded in memory (issue 22) against their
plain definitions: blocked forward kinematics, one-pass pose residuals, the export check by
blocks, row grouping of the closed form, rotation angles, and the CSV reader's plain
pieces."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from urdfcal.data import csv_text as measurements_module
from urdfcal.data.measurements import Measurements
from urdfcal.data.reader import read_measurements
from urdfcal.data.writer import write_measurements
from urdfcal.identify import verify as calibrate_module
from urdfcal.identify.calibrate import calibrate
from urdfcal.identify.closed_form import find_pairs
from urdfcal.identify.verify import verify_urdf
from urdfcal.model.cpc import urdf_from_cpc
from urdfcal.model.spatial import axis_motions, rotation_angles, rotvecs_from_rotations
from urdfcal.report import residuals
from urdfcal.report.report import residual_summary
from urdfcal.robot import chain as chain_module
from urdfcal.robot.chain import load_chain
from urdfcal.robot.export import edit_urdf
from urdfcal.simulate.truth import add_pose_noise, perturb_robot, random_configs

pytestmark = pytest.mark.slow  # the large-data paths on forced small blocks

SAMPLES = Path(__file__).resolve().parents[1] / "sample_robots"


def _relative(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(a)))


@pytest.fixture(scope="module")
def puma():
    chain = load_chain(SAMPLES / "puma560.urdf", tip="tool0")
    rng = np.random.default_rng(5)
    truth = perturb_robot(chain, rng)
    q = random_configs(chain, 5000, rng)
    poses = add_pose_noise(truth.world_T_base @ truth.chain.fk(q), rng, 0.05, 0.1)
    data = Measurements.of_rows(chain.joints, q, poses=poses)
    return chain, data, calibrate(chain, data, method="refine")


@pytest.mark.parametrize("robot", ["puma560.urdf", "mixed_chain.urdf", "gantry.urdf"])
def test_chain_fk_by_blocks_is_the_product_of_the_urdf_transforms(robot, monkeypatch):
    chain = load_chain(SAMPLES / robot)
    q = np.random.default_rng(1).uniform(-3.0, 3.0, (1001, chain.n))
    expected = np.broadcast_to(np.eye(4), (len(q), 4, 4))
    for i, joint in enumerate(chain.joints):
        expected = expected @ joint.origin @ axis_motions(joint.axis, joint.prismatic, q[:, i])
    expected = expected @ chain.tool
    monkeypatch.setattr(chain_module, "FK_ROWS", 64)  # many blocks, a partial last one
    assert np.max(np.abs(chain.fk(q) - expected)) < 1e-14


def test_pose_residuals_by_blocks_match_one_block(puma, monkeypatch):
    chain, data, result = puma
    whole = residual_summary(result.model, None, data)
    monkeypatch.setattr(residuals, "FK_ROWS", 333)
    blocks = residual_summary(result.model, None, data)
    for key in ("position_mm", "orientation_deg"):
        for stat in ("mean", "rms", "max"):
            assert blocks[key][stat] == pytest.approx(whole[key][stat], rel=1e-12)
    position, orientation = residuals.pose_errors(result.model, data)
    tip = result.model.fk(data.q)
    assert _relative(np.linalg.norm(tip[:, :3, 3] - data.poses[:, :3, 3], axis=1), position) < 1e-12
    relative = np.swapaxes(tip[:, :3, :3], 1, 2) @ data.poses[:, :3, :3]
    angles = np.linalg.norm(rotvecs_from_rotations(relative), axis=1)
    assert _relative(angles, orientation) < 1e-12


def test_export_check_by_blocks_matches_one_block(puma, tmp_path, monkeypatch):
    chain, data, result = puma
    exported = urdf_from_cpc(result.model, chain)
    path = tmp_path / "calibrated.urdf"
    path.write_bytes(edit_urdf(chain.document.data, origins=exported.origins, axes=exported.axes))
    whole = verify_urdf(path, chain, exported.world_T_base, result.model, data.q)
    monkeypatch.setattr(calibrate_module, "FK_ROWS", 257)
    blocks = verify_urdf(path, chain, exported.world_T_base, result.model, data.q)
    assert blocks == whole  # the same maxima, whatever the blocks
    assert max(whole) < 1e-12


def test_find_pairs_are_the_pairs_of_equal_rounded_held_joints():
    rng = np.random.default_rng(2)
    q = rng.integers(-2, 3, (60, 3)) * 0.01 + rng.normal(0.0, 1e-8, (60, 3))
    for i in range(3):
        a, b = find_pairs(q, i, 1e-5)
        held = np.round(q[:, :i] / 1e-5).astype(np.int64)
        expected = {
            (r, s)
            for r in range(len(q))
            for s in range(r + 1, len(q))
            if np.array_equal(held[r], held[s])
        }
        assert set(zip(a.tolist(), b.tolist(), strict=True)) == expected
        assert len(a) == len(expected)  # each once


def test_rotation_angles_match_the_rotation_vectors():
    rng = np.random.default_rng(4)
    axes = rng.normal(size=(4000, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    angles = np.concatenate(
        [rng.uniform(0, 1e-6, 1000), rng.uniform(0, 1e-2, 1000), rng.uniform(0, np.pi, 1000)]
        + [np.pi - rng.uniform(0, 1e-6, 1000)]
    )
    R = Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    assert np.max(np.abs(rotation_angles(R) - angles)) < 4e-15
    reference = np.linalg.norm(rotvecs_from_rotations(R), axis=1)
    assert np.max(np.abs(rotation_angles(R) - reference) / np.maximum(reference, 1e-300)) < 1e-14


def test_reader_plain_pieces_match_line_by_line_reading(puma, tmp_path, monkeypatch):
    chain, data, _ = puma
    rows = data.select(np.arange(len(data.q)) < 600)
    text = write_measurements("x.csv", rows)
    plain, mixed = tmp_path / "plain.csv", tmp_path / "mixed.csv"
    plain.write_text(text)
    lines = text.splitlines(keepends=True)
    # a comment, a blank line and one of delimiters only in the middle: those pieces are
    # read line by line, the others as plain pieces
    lines[301:301] = ["# a note\n", "\n", ",,,,\n"]  # after the header and 300 rows
    mixed.write_text("".join(lines))
    monkeypatch.setattr(measurements_module, "TEXT_PIECE", 2000)  # many pieces
    monkeypatch.setattr(measurements_module, "CHUNK_ROWS", 7)
    a, _ = read_measurements(plain, chain.joints)
    b, _ = read_measurements(mixed, chain.joints)
    for got in (a, b):
        assert np.array_equal(got.q, rows.q) and np.array_equal(
            got.poses[:, :3, 3], rows.poses[:, :3, 3]
        )
    first = int(a.lines[0])
    assert a.lines.tolist() == list(range(first, first + 600))
    assert b.lines.tolist() == a.lines[:300].tolist() + (a.lines[300:] + 3).tolist()
    assert np.array_equal(a.poses, b.poses) and a.split.tolist() == b.split.tolist()
