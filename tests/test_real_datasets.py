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


TIAGO_SESSIONS = {  # FIGAROH full_params, held-out RMS of point BL (mm)
    "2021-11-26-1105": 3.07,
    "2021-11-30-1403": 2.83,
    "2021-11-30-1504": 2.44,
}


def _bl_errors_mm(urdf, csv, world_T_base, bl_offset):
    """(rows of ``csv``, error (N,) mm of point BL): the URDF file's forward kinematics
    from base_footprint to wrist_ft_tool_link, mapped by world_T_base, at BL's offset."""
    import numpy as np

    from urdfcal.data.reader import read_measurements
    from urdfcal.model.cpc import CpcModel
    from urdfcal.report.residuals import predicted_points
    from urdfcal.robot.chain import load_chain

    chain = load_chain(urdf, base="base_footprint", tip="wrist_ft_tool_link")
    data, _ = read_measurements(csv, chain.joints, group_column="session")
    model = CpcModel.from_chain(chain, np.asarray(world_T_base, float))
    predicted = predicted_points(model, data.q, np.asarray(bl_offset, float)[None, :])[:, 0]
    return data, np.linalg.norm(predicted - data.points[:, 0], axis=1) * 1000.0


def test_tiago_compensation_beats_figaroh_full_params(tmp_path):
    """Issue 17: the default fit of the whole file (four points, train rows only) with
    ``--compensation``; the compensated URDF it writes, at the joint values that
    ``urdfcal compensate --direction reading-to-true`` writes, predicts point BL on each
    held-out session with a lower RMS than FIGAROH's published ``full_params`` (3.07 /
    2.83 / 2.44 mm) and a pooled held-out maximum below 11.3 mm. The ``-o`` URDF alone
    (what a planner loads) is the fit without the term, scored the same way from the
    files."""
    import numpy as np

    from urdfcal.robot.compensation import read_compensation

    folder = DATASETS / "tiago_mocap_figaroh"
    csv = folder / "measurements.csv"
    out, report, yaml_path = tmp_path / "cal.urdf", tmp_path / "r.json", tmp_path / "comp.yaml"
    argv = ["fit", str(folder / "tiago_no_hand.urdf"), str(csv), "--base", "base_footprint"]
    argv += ["--tip", "wrist_ft_tool_link", "-o", str(out), "--report", str(report)]
    assert main([*argv, "--compensation", str(yaml_path), "--quiet"]) == 0
    true_csv = tmp_path / "true.csv"
    argv = ["compensate", str(yaml_path), str(csv), "-o", str(true_csv)]
    assert main([*argv, "--direction", "reading-to-true"]) == 0
    comp = read_compensation(yaml_path)
    data, error = _bl_errors_mm(comp.urdf, true_csv, comp.world_T_base, comp.targets["1"])
    for session, figaroh in TIAGO_SESSIONS.items():
        rms = float(np.sqrt(np.mean(error[data.groups == session] ** 2)))
        assert rms < figaroh, session
    assert np.max(error[data.split == "test"]) < 11.3
    # the -o URDF alone (what a planner loads) is the fit without the term: better than
    # the geometry fitted jointly with the term, which it was before issue 17 (3.79 /
    # 3.44 / 3.16 mm); FIGAROH's figures it does not reach (README, Real measured data)
    r = json.loads(report.read_text())
    data, alone = _bl_errors_mm(out, csv, r["world_T_base"], r["targets"]["1"]["tip_xyz_m"])
    for session, before in zip(TIAGO_SESSIONS, (3.79, 3.44, 3.16), strict=True):
        assert np.sqrt(np.mean(alone[data.groups == session] ** 2)) < before, session


def test_irb120_default_fit_not_worse(tmp_path):
    """The default fit on the well-posed IRB 120 data: held-out mean at most 0.30 mm."""
    r = _fit(tmp_path, "irb120_wu2015", "irb120.urdf", "base_link", "tool0")
    assert r["residuals"]["test"]["calibrated"]["position_mm"]["mean"] <= 0.30
