"""Where the data end (urdfcal.report.ranges): train ranges against the URDF limits, the predicted
accuracy over the joint limits, and `check`'s warning on rows outside the train ranges."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from conftest import SAMPLES

from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.data.reader import read_measurements
from urdfcal.design.prediction import predict_accuracy
from urdfcal.errors import ReportError
from urdfcal.identify.calibrate import calibrate
from urdfcal.model.cpc import CpcModel
from urdfcal.report.ranges import (
    EXTRAPOLATION_FACTOR,
    Prediction,
    format_prediction,
    outside_train_ranges,
    predict_over_limits,
    ranges_from_report,
    train_ranges,
)
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import perturb_robot, random_configs

MIXED = SAMPLES / "mixed_chain.urdf"  # j1 j2 revolute, j3 prismatic, j4 j5 revolute, j6 continuous


@pytest.fixture(scope="module")
def mixed():
    return load_chain(MIXED)


def test_ranges_limits_and_coverage(mixed):
    """Train min / max, the URDF limits and the covered fraction, per joint type: a
    continuous joint whose values cross ±π gets the shortest arc holding them."""
    rng = np.random.default_rng(0)
    q = random_configs(mixed, 50, rng, margin=0.0)
    q[:, 0] = np.linspace(-1.0, 0.5, 50)  # j1, limits ±2.9671
    q[:, 2] = rng.permutation(np.linspace(0.0, 0.05, 50))  # j3 prismatic, [-0.1, 0.2] m
    q[:, 5] = np.concatenate([np.linspace(2.5, 3.1, 25), np.linspace(-3.1, -2.9, 25)])  # j6
    r = {j.name: j for j in train_ranges(mixed, q)}
    assert (r["j1"].train_min, r["j1"].train_max) == (-1.0, 0.5)
    assert (r["j1"].lower, r["j1"].upper) == (-2.9671, 2.9671)
    assert r["j1"].coverage == pytest.approx(1.5 / 5.9342, rel=1e-12)
    assert (r["j3"].type, r["j3"].unit, r["j3"].train_min, r["j3"].train_max) == (
        "prismatic",
        "m",
        0.0,
        0.05,
    )
    assert r["j3"].coverage == pytest.approx(0.05 / 0.3, rel=1e-12)
    j6 = r["j6"]
    assert (j6.type, j6.lower, j6.upper, j6.circular) == ("continuous", None, None, True)
    assert j6.train_min == pytest.approx(2.5, abs=1e-12)  # the arc 2.5 -> 3.1 -> -2.9 (+2π)
    assert j6.train_max == pytest.approx(2 * math.pi - 2.9, abs=1e-12)
    assert j6.coverage == pytest.approx((2 * math.pi - 5.4) / (2 * math.pi), rel=1e-9)
    # values that do not wrap keep their min and max exactly
    q[:, 5] = np.linspace(-0.7, 1.3, 50)
    j6 = train_ranges(mixed, q)[5]
    assert (j6.train_min, j6.train_max) == (-0.7, 1.3)
    # a train range wider than the limits covers all of them
    q[:, 0] = np.linspace(-3.0, 3.0, 50)
    assert train_ranges(mixed, q)[0].coverage == 1.0
    # the report's entries read back as they were
    entries = json.loads(json.dumps([j.as_dict() for j in train_ranges(mixed, q)]))
    assert ranges_from_report(entries, "r.json") == train_ranges(mixed, q)


def test_a_revolute_range_of_more_than_a_turn_is_circular():
    """gantry's wrist_1 has limits ±6.2832 rad: its train range is an arc of the turn, its
    limits are kept as the URDF gives them; the prismatic joints are linear, in m."""
    gantry = load_chain(SAMPLES / "gantry.urdf")
    q = random_configs(gantry, 30, np.random.default_rng(1), margin=0.0)
    q[:, 0] = np.linspace(0.2, 0.7, 30)
    q[:, 3] = np.linspace(3.0, 4.0, 30)  # past π: one arc of 1 rad, not cut at π
    r = train_ranges(gantry, q)
    assert (r[0].type, r[0].circular, r[0].coverage) == ("prismatic", False, pytest.approx(0.5))
    wrist = r[3]
    assert (wrist.type, wrist.lower, wrist.upper, wrist.circular) == (
        "revolute",
        -6.2832,
        6.2832,
        True,
    )
    assert (wrist.train_min, wrist.train_max) == (3.0, 4.0)
    assert wrist.coverage == pytest.approx(1.0 / (2 * math.pi), rel=1e-12)
    assert wrist.excess(np.array([4.0 - 2 * math.pi, 2.5, 3.5]))[0] == pytest.approx(0, abs=1e-12)
    assert wrist.excess(np.array([2.5]))[0] == pytest.approx(0.5, abs=1e-12)
    assert r[5].type == "continuous"


def test_prediction_with_nothing_to_extrapolate_from():
    """A zero predicted error at the train postures and not over the limits is flagged,
    with no ratio in the report."""
    got = Prediction(0.0, 0.0, 0.1, 0.2, 10, 2000, 0)
    assert got.extrapolates and got.as_dict()["ratio"] is None
    assert "many times" in format_prediction(got.as_dict())[1]
    assert not Prediction(0.0, 0.0, 0.0, 0.0, 10, 2000, 0).extrapolates


def test_excess_outside_the_train_ranges(mixed):
    """How far values lie outside the train ranges: linear for limited joints (prismatic
    in m), along the circle for a continuous joint; counted per joint."""
    q = np.zeros((2, mixed.n))
    q[:, 0], q[:, 2], q[:, 5] = [-1.0, 0.5], [0.0, 0.05], [2.5, -2.9]  # j6 wraps over π
    ranges = train_ranges(mixed, q)
    held = np.zeros((5, mixed.n))
    held[:, 0] = [-1.0, 0.5, 0.7, -1.25, 0.0]  # 2 rows out, by up to 0.25 rad
    held[:, 2] = [0.0, 0.06, 0.05, -0.03, 0.02]  # 2 rows out, by up to 0.03 m
    held[:, 5] = [3.0, -3.0, -2.7, 2.0, math.pi]  # 2 rows out: by 0.2 rad and 0.5 rad
    outside, excess = outside_train_ranges(ranges, mixed.names, held)
    assert outside.tolist() == [False, True, True, True, False]
    by = {e.joint.name: (e.rows, e.largest) for e in excess}
    assert set(by) == {"j1", "j3", "j6"}
    assert by["j1"][0] == 2 and by["j1"][1] == pytest.approx(0.25, abs=1e-12)
    assert by["j3"][0] == 2 and by["j3"][1] == pytest.approx(0.03, abs=1e-12)
    assert by["j6"][0] == 2 and by["j6"][1] == pytest.approx(0.5, abs=1e-12)
    assert ranges[5].excess(np.array([-2.7]))[0] == pytest.approx(0.2, abs=1e-12)
    # names the ranges do not cover are not judged
    assert outside_train_ranges(ranges[:1], mixed.names, held)[0].tolist() == [
        False,
        False,
        True,
        True,
        False,
    ]


def test_report_ranges_malformed():
    with pytest.raises(ReportError, match="joint_ranges"):
        ranges_from_report({"j1": 1}, "r.json")
    entry = {"name": "j1", "type": "revolute", "train_min": 1.0, "train_max": 0.0}
    with pytest.raises(ReportError, match="train_min"):
        ranges_from_report([{**entry, "coverage": 0.5, "lower": -1, "upper": 1}], "r.json")


@pytest.mark.parametrize("margin, low, high", [(0.0, 1.0, 1.2), (0.25, EXTRAPOLATION_FACTOR, 3.0)])
def test_prediction_over_the_joint_limits(margin, low, high):
    """The fit's predicted error over the joint limits is close to that at the train
    postures when these cover the limits, and well above it (flagged) when they cover the
    middle half of each range; both agree with plan's prediction for the same postures."""
    chain = load_chain(SAMPLES / "puma560.urdf", tip="tool0")
    rng = np.random.default_rng(0)
    truth = perturb_robot(chain, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    q = random_configs(chain, 40, rng, margin)
    data = Measurements.of_rows(chain.joints, q, poses=true.fk(q))
    cal = calibrate(chain, data, sigma_mm=0.05, sigma_deg=0.01, compliance="off", model="full")
    got = predict_over_limits(cal.refinement.predicted_position_std, chain, q)
    assert low < got.ratio < high
    assert got.extrapolates == (margin > 0)
    coverage = [r.coverage for r in train_ranges(chain, q)]
    assert (min(coverage) > 0.8) if margin == 0 else (0.4 < min(coverage) <= max(coverage) <= 0.5)
    nominal = CpcModel.from_chain(chain, truth.world_T_base)
    q_limits = random_configs(chain, 2000, np.random.default_rng(0), margin=0.0)
    for rms, at in ((got.train_rms_mm, q), (got.limits_rms_mm, q_limits)):
        plan = predict_accuracy(nominal, q, at, sigma_mm=0.05, sigma_deg=0.01)
        assert rms == pytest.approx(plan.rms_mm, rel=1e-3)  # linearised at nominal, not truth


def _warning(err: str) -> str:
    lines = [line for line in err.splitlines() if "outside the fit's train ranges" in line]
    assert len(lines) <= 1
    return lines[0] if lines else ""


def test_fit_reports_ranges_and_check_warns(tmp_path, mixed, capsys):
    """`fit` on rows in the middle half of each range (deg and mm) reports and prints the
    train ranges and a flagged prediction; `check` on rows over the whole range warns with
    the right counts and largest excess per joint, in the user's units."""
    train, wide = tmp_path / "train.csv", tmp_path / "wide.csv"
    units = ["--angle-unit", "deg", "--length-unit", "mm"]
    common = ["--seed", "4", "--noise-mm", "0.02", "--noise-deg", "0.005", "--test", "0"]
    simulate = ["simulate", str(MIXED), *units, *common]
    assert main([*simulate, "-o", str(train), "--random", "40", "--margin", "0.25"]) == 0
    assert main([*simulate, "-o", str(wide), "--random", "30", "--margin", "0.01"]) == 0
    report, out = tmp_path / "report.json", tmp_path / "cal.urdf"
    capsys.readouterr()
    fit = ["fit", str(MIXED), str(train), "-o", str(out), "--report", str(report), *units]
    assert main(fit) == 0
    text = capsys.readouterr().out
    data = json.loads(report.read_text())
    q = read_measurements(str(train), mixed.joints, angle_unit="deg", length_unit="mm")[0].q
    entries = {e["name"]: e for e in data["joint_ranges"]}
    assert list(entries) == mixed.names
    for k, name in enumerate(mixed.names):
        e = entries[name]
        assert (e["train_min"], e["train_max"]) == (q[:, k].min(), q[:, k].max())
        assert 0.4 < e["coverage"] < 0.55
    assert entries["j6"]["lower"] is None and entries["j6"]["type"] == "continuous"
    assert (entries["j3"]["unit"], entries["j3"]["lower"], entries["j3"]["upper"]) == (
        "m",
        -0.1,
        0.2,
    )
    row = re.search(r"^j3 +mm +(\S+) +(\S+) +-100\.00 +200\.00 +(\d+)%$", text, re.M)
    assert row and float(row[1]) == pytest.approx(q[:, 2].min() * 1000, abs=0.006)
    assert float(row[2]) == pytest.approx(q[:, 2].max() * 1000, abs=0.006)
    row = re.search(r"^j1 +deg +(\S+) +(\S+) +-170\.00 +170\.00 +\d+%$", text, re.M)
    assert row and float(row[1]) == pytest.approx(np.degrees(q[:, 0].min()), abs=0.006)
    assert re.search(r"^j6 +deg +\S+ +\S+ +continuous +±180\.00 +\d+%$", text, re.M)
    prediction = data["prediction"]
    assert prediction["extrapolates"] and prediction["ratio"] > EXTRAPOLATION_FACTOR
    assert prediction["joint_limits_mm"]["configurations"] == 2000
    assert prediction["joint_limits_mm"]["rms"] > prediction["train_postures_mm"]["rms"]
    assert "the fit extrapolates beyond the train postures" in text

    check = ["check", str(out), str(wide), "--world-T-base", str(report), *units]
    assert main(check) == 0
    warning = _warning(capsys.readouterr().err)
    held = read_measurements(str(wide), mixed.joints, angle_unit="deg", length_unit="mm")[0].q
    lo, hi = q.min(axis=0), q.max(axis=0)
    excess = np.maximum(np.maximum(lo - held, held - hi), 0.0)  # j6 does not wrap here
    assert np.all(np.abs(held[:, 5]) < math.pi)
    count = int(np.count_nonzero(np.any(excess > 0, axis=1)))
    assert warning.startswith(f"urdfcal: warning: {count} of the 30 checked rows")
    scale = {"j3": 1000.0}
    for k, name in enumerate(mixed.names):
        found = re.search(rf"\b{name} (\d+) row\(s\), by up to (\S+) (deg|mm)", warning)
        rows = int(np.count_nonzero(excess[:, k] > 0))
        if rows == 0:
            assert found is None
            continue
        assert int(found[1]) == rows
        largest = excess[:, k].max() * scale.get(name, math.degrees(1.0))
        assert float(found[2]) == pytest.approx(largest, abs=0.0051)
        assert found[3] == ("mm" if name == "j3" else "deg")

    # the train rows themselves lie inside; a report without ranges gives no warning
    assert main(["check", str(out), str(train), "--world-T-base", str(report), *units]) == 0
    assert _warning(capsys.readouterr().err) == ""
    del data["joint_ranges"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(data))
    assert main(["check", str(out), str(wide), "--world-T-base", str(old), *units]) == 0
    assert _warning(capsys.readouterr().err) == ""
    data["joint_ranges"] = [{"name": "j1"}]
    old.write_text(json.dumps(data))
    assert main(["check", str(out), str(wide), "--world-T-base", str(old), *units]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "joint_ranges" in err
