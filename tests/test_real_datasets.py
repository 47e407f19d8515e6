"""Real measured data from ../shared/datasets (present in CI, absent from a user's clone)."""

from __future__ import annotations

import json

import pytest

from tests.conftest import SHARED
from urdfcal.cli import main

DATASETS = SHARED / "datasets"
pytestmark = pytest.mark.skipif(not DATASETS.is_dir(), reason="../shared/datasets not present")


def _fit(tmp_path, folder: str, urdf: str, base: str, tip: str) -> dict:
    report = tmp_path / "r.json"
    data = DATASETS / folder
    argv = [
        "fit",
        str(data / urdf),
        str(data / "measurements.csv"),
        "--base",
        base,
        "--tip",
        tip,
        "-o",
        str(tmp_path / "cal.urdf"),
        "--report",
        str(report),
        "--quiet",
    ]
    assert main(argv) == 0
    return json.loads(report.read_text())


def test_irb120_position_targets(tmp_path):
    """Wu et al. 2015: the README's zero-convention check (train RMS 5.2 mm with only the
    base and the targets fitted) and a calibrated held-out error well below a millimetre."""
    r = _fit(tmp_path, "irb120_wu2015", "irb120.urdf", "base_link", "tool0")
    assert r["data"]["kind"] == "targets" and r["data"]["rows"] == {"train": 39, "test": 40}
    assert r["residuals"]["train"]["nominal"]["position_mm"]["rms"] == pytest.approx(5.2, abs=0.1)
    test = r["residuals"]["test"]
    assert test["calibrated"]["position_mm"]["mean"] < 0.4
    assert test["nominal"]["position_mm"]["mean"] > 10 * test["calibrated"]["position_mm"]["mean"]
    assert r["refinement"]["converged"] and r["refinement"]["rank"] == r["refinement"]["parameters"]


def test_tiago_mocap(tmp_path):
    """FIGAROH held-out protocol v1: fit on the training session only; the three held-out
    sessions improve on registration alone (4.4 mm mean)."""
    r = _fit(
        tmp_path,
        "tiago_mocap_figaroh",
        "tiago_no_hand.urdf",
        "base_footprint",
        "wrist_ft_tool_link",
    )
    assert r["data"]["rows"] == {"train": 37, "test": 184}
    test = r["residuals"]["test"]
    assert test["calibrated"]["position_mm"]["rms"] < 0.75 * test["nominal"]["position_mm"]["rms"]
    assert r["refinement"]["converged"]


def test_tiago_default_fit_beats_figaroh_full_params():
    """Issue 8's bar: the default fit of the whole file (four points, train rows only)
    predicts point BL on each held-out session with a lower RMS than FIGAROH's published
    `full_params` (3.07 / 2.83 / 2.44 mm), and a pooled held-out maximum below 11.3 mm."""
    import numpy as np

    from urdfcal.calibrate import calibrate
    from urdfcal.chain import load_chain
    from urdfcal.measurements import read_measurements
    from urdfcal.residuals import predicted_points

    folder = DATASETS / "tiago_mocap_figaroh"
    chain = load_chain(
        folder / "tiago_no_hand.urdf", base="base_footprint", tip="wrist_ft_tool_link"
    )
    data, _ = read_measurements(folder / "measurements.csv", chain.joints, group_column="session")
    cal = calibrate(chain, data.train)
    comp = cal.compensation  # the compliance term and the geometry fitted with it
    assert comp is not None  # what gets it there (README: choosing the model)
    q = comp.deflect(data.q)
    error = np.linalg.norm(
        predicted_points(comp.model, q, comp.targets)[:, 0] - data.points[:, 0], axis=1
    )
    for session, figaroh in (
        ("2021-11-26-1105", 3.07),
        ("2021-11-30-1403", 2.83),
        ("2021-11-30-1504", 2.44),
    ):
        rows = data.groups == session
        assert np.sqrt(np.mean(error[rows] ** 2)) * 1000.0 < figaroh, session
    assert np.max(error[data.split == "test"]) * 1000.0 < 11.3


def test_irb120_default_fit_not_worse(tmp_path):
    """The default fit on the well-posed IRB 120 data: held-out mean at most 0.30 mm."""
    r = _fit(tmp_path, "irb120_wu2015", "irb120.urdf", "base_link", "tool0")
    assert r["residuals"]["test"]["calibrated"]["position_mm"]["mean"] <= 0.30
