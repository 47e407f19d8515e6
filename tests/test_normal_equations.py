"""The large-problem path (row blocks, normal equations) against the whole-Jacobian path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from urdfcal.data.measurements import Measurements
from urdfcal.identify import least_squares as ls
from urdfcal.identify import normal_equations as ne
from urdfcal.identify.jacobian import Observations
from urdfcal.identify.register import nominal_with_base as _nominal_with_base
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import add_point_noise, add_pose_noise, perturb_robot, random_configs

SAMPLES = Path(__file__).resolve().parents[1] / "sample_robots"


def _relative(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(a)))


def _data(kind: str, rows: int):
    chain = load_chain(SAMPLES / "puma560.urdf", tip="tool0")
    rng = np.random.default_rng(3)
    truth = perturb_robot(chain, rng)
    q = random_configs(chain, rows, rng)
    tip = truth.world_T_base @ truth.chain.fk(q)
    if kind == "pose":
        data = Measurements.of_rows(chain.joints, q, poses=add_pose_noise(tip, rng, 0.05, 0.1))
    else:
        offsets = rng.uniform(-0.1, 0.1, (3, 3))
        points = np.einsum("nij,kj->nki", tip[:, :3, :3], offsets) + tip[:, None, :3, 3]
        points = add_point_noise(points, rng, 0.1)
        points[::4, 1] = np.nan  # target b unseen in every fourth row
        data = Measurements.of_rows(chain.joints, q, points=points, target_ids=("a", "b", "c"))
    nominal, targets = _nominal_with_base(CpcModel.from_chain(chain), data)
    return nominal, targets, data


@pytest.mark.parametrize(
    ("kind", "loss", "rows"),
    [
        ("pose", "linear", 280),
        ("targets", "huber", 210),
        pytest.param("pose", "linear", 1200, marks=pytest.mark.slow),
        pytest.param("targets", "huber", 600, marks=pytest.mark.slow),
    ],
)
def test_blocked_path_matches_the_whole_jacobian(kind, loss, rows, monkeypatch):
    """Same optimum, noise stds, covariance and rank from both paths (7 row blocks)."""
    nominal, targets, data = _data(kind, rows)
    monkeypatch.setattr(ls, "LARGE_PROBLEM", 10**15)
    whole = ls.refine(nominal, data, targets=targets, loss=loss)
    monkeypatch.setattr(ls, "LARGE_PROBLEM", 0)
    monkeypatch.setattr(ne, "BLOCK_ROWS", rows // 7 + 1)
    blocked = ls.refine(nominal, data, targets=targets, loss=loss)
    assert whole.converged and blocked.converged, (whole.message, blocked.message)
    assert blocked.rank == whole.rank == blocked.n_parameters
    links = np.stack([np.stack(m.links) for m in (whole.model, blocked.model)])
    assert _relative(links[0], links[1]) < 1e-9
    assert _relative(whole.model.world_T_joint1, blocked.model.world_T_joint1) < 1e-9
    assert _relative(whole.covariance, blocked.covariance) < 1e-9
    sigmas = [(r.sigma_mm, r.sigma_deg or 0.0) for r in (whole, blocked)]
    assert _relative(*sigmas) < 1e-9
    assert abs(whole.condition / blocked.condition - 1.0) < 1e-9
    assert abs(whole.cost / blocked.cost - 1.0) < 1e-9
    if kind == "targets":
        assert _relative(whole.targets, blocked.targets) < 1e-9


def test_row_blocks_cover_every_observation_once():
    _, _, data = _data("targets", 50)
    obs = Observations.from_data(data)
    parts = list(ne.row_blocks(obs, rows=16))
    assert [len(p.q) for _, p in parts] == [16, 16, 16, 2]
    assert np.array_equal(np.concatenate([obs.points[w] for w, _ in parts]), obs.points)
    rows = np.concatenate([p.row + 16 * k for k, (_, p) in enumerate(parts)])
    assert np.array_equal(rows, obs.row)
