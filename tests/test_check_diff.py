"""Tests of urdfcal check and urdfcal diff (urdfcal.report.compare and the two CLI modules)."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURES, SAMPLES

from urdfcal.cli import check, diff
from urdfcal.data.measurements import Measurements
from urdfcal.data.reader import read_measurements
from urdfcal.data.writer import write_measurements
from urdfcal.errors import MeasurementError, OutputError, UrdfError
from urdfcal.identify.closed_form import base_by_svd
from urdfcal.identify.registration import base_and_targets_from_points, base_from_tip_points
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import rotations_from_rotvecs
from urdfcal.report.base_report import read_base_report
from urdfcal.report.compare import (
    ReportError,
    angle_between,
    origin_differences,
    rotation_angles,
    tip_difference,
)
from urdfcal.report.residuals import orientation_errors, position_errors, predicted_points, summary
from urdfcal.robot.chain import load_chain
from urdfcal.robot.export import edit_urdf
from urdfcal.simulate.truth import add_point_noise, add_pose_noise, perturb_robot, random_configs

PUMA = SAMPLES / "puma560.urdf"
TARGETS = np.array([[0.05, -0.02, 0.03], [-0.04, 0.06, 0.01], [0.01, 0.02, 0.09]])


def run_cli(argv: list[str]) -> int:
    """Parse argv with a parser holding only check and diff, and run the subcommand."""
    parser = argparse.ArgumentParser(prog="urdfcal")
    sub = parser.add_subparsers(dest="command", required=True)
    check.add_parser(sub)
    diff.add_parser(sub)
    args = parser.parse_args([str(a) for a in argv])
    return args.func(args)


class Scene:
    """A perturbed puma560 written as true.urdf, and its measurements with noise."""

    def __init__(
        self, tmp_path: Path, kind: str, seed: int = 0, noise: bool = True, urdf=PUMA, tip="tool0"
    ):
        rng = np.random.default_rng(seed)
        self.nominal = load_chain(urdf, tip=tip)
        self.truth = perturb_robot(self.nominal, rng)
        self.true_urdf = tmp_path / "true.urdf"
        self.true_urdf.write_bytes(edit_urdf(urdf.read_bytes(), origins=self.truth.origins))
        q = random_configs(self.nominal, 60, rng)
        split = np.array(["train"] * 45 + ["test"] * 15)
        world_T_tip = self.truth.world_T_base @ self.truth.chain.fk(q)
        noise_mm, noise_deg = (0.2, 0.05) if noise else (0.0, 0.0)
        poses = points = None
        target_ids: tuple[str, ...] = ("tip",)
        if kind == "pose":
            poses = add_pose_noise(world_T_tip, rng, noise_deg, noise_mm)
        elif kind == "position":
            points = add_point_noise(world_T_tip[:, None, :3, 3], rng, noise_mm)
        else:
            target_ids = ("a", "b", "c")
            points = np.einsum("nij,kj->nki", world_T_tip[:, :3, :3], TARGETS)
            points = add_point_noise(points + world_T_tip[:, None, :3, 3], rng, noise_mm)
            hidden = rng.random(points.shape[:2]) < 0.25
            hidden[hidden.all(axis=1), 0] = False
            points[hidden] = np.nan
        self.csv = tmp_path / f"{kind}.csv"
        m = Measurements(
            joint_names=tuple(self.nominal.names),
            q=q,
            poses=poses,
            points=points,
            target_ids=target_ids,
            tip_point=kind != "targets",
            split=split,
            lines=np.arange(len(q)) + 2,
            ignored_columns=(),
            path=str(self.csv),
        )
        self.csv.write_text(write_measurements(self.csv, m))
        self.data, _ = read_measurements(self.csv, self.nominal.joints)

    def report(self, path: Path, **extra) -> Path:
        """A minimal fit report with the true world_T_base (and target offsets)."""
        content = {
            "chain": {"base": self.nominal.base, "tip": self.nominal.tip},
            "world_T_base": self.truth.world_T_base.tolist(),
            **extra,
        }
        if self.data.kind == "targets" and "targets" not in extra:
            content["targets"] = {
                t: {"tip_xyz_m": o.tolist()} for t, o in zip("abc", TARGETS, strict=True)
            }
        path.write_text(json.dumps(content))
        return path


def read_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# --- check --------------------------------------------------------------------------


def test_check_fitted_base_reproduces_residual_functions(tmp_path, capsys):
    scene = Scene(tmp_path, "pose")
    rows = tmp_path / "rows.csv"
    assert run_cli(["check", PUMA, scene.csv, "--tip", "tool0", "--rows", rows]) == 0
    out = capsys.readouterr().out
    assert "fitted to the 45 train rows (SVD)" in out
    data, chain = scene.data, scene.nominal
    train = data.train
    base = base_by_svd(train.poses, chain.fk(train.q))  # world_T_base: the URDF's base link
    model = CpcModel.from_chain(chain, base)
    table = read_rows(rows)
    assert [int(r["line"]) for r in table] == list(data.lines)
    assert [r["split"] for r in table] == list(data.split)
    got_mm = np.array([float(r["position_mm"]) for r in table])
    got_deg = np.array([float(r["orientation_deg"]) for r in table])
    np.testing.assert_allclose(got_mm, position_errors(model, data) * 1000, atol=1e-9)
    np.testing.assert_allclose(got_deg, np.degrees(orientation_errors(model, data)), atol=1e-9)
    expected = summary(position_errors(model, data.test), 1000.0)
    line = next(x for x in out.splitlines() if x.startswith("test "))
    assert line.split()[1:5] == [
        str(expected["count"]),
        *(f"{expected[k]:.4f}" for k in ("mean", "rms", "max")),
    ]


def test_check_true_urdf_with_report(tmp_path, capsys):
    scene = Scene(tmp_path, "pose")
    report = scene.report(tmp_path / "report.json")
    rows = tmp_path / "rows.csv"
    run_cli(["check", scene.true_urdf, scene.csv, "--world-T-base", report, "--rows", rows])
    assert f"world_T_base from {report}" in capsys.readouterr().out
    model = CpcModel.from_chain(scene.truth.chain, scene.truth.world_T_base)
    got = np.array([float(r["position_mm"]) for r in read_rows(rows)])
    np.testing.assert_allclose(got, position_errors(model, scene.data) * 1000, atol=1e-9)
    got = np.array([float(r["orientation_deg"]) for r in read_rows(rows)])
    np.testing.assert_allclose(got, np.degrees(orientation_errors(model, scene.data)), atol=1e-9)


def test_check_targets_with_report_and_split(tmp_path, capsys):
    scene = Scene(tmp_path, "targets")
    report = scene.report(tmp_path / "report.json")
    rows = tmp_path / "rows.csv"
    argv = ["check", scene.true_urdf, scene.csv, "--world-T-base", report, "--rows", rows]
    run_cli([*argv, "--split", "test"])
    out = capsys.readouterr().out
    assert "per target (mm)" in out and "train" not in out.split("rows ")[-1]
    table = read_rows(rows)
    test = scene.data.test
    assert list(table[0]) == ["line", "split", "position_mm_a", "position_mm_b", "position_mm_c"]
    assert [int(r["line"]) for r in table] == list(test.lines)
    model = CpcModel.from_chain(scene.truth.chain, scene.truth.world_T_base)
    for k, tid in enumerate("abc"):
        cells = [r[f"position_mm_{tid}"] for r in table]
        seen = np.isfinite(test.points[:, k, 0])
        assert [c != "" for c in cells] == list(seen)
        got = np.array([float(c) for c in cells if c])
        predicted = predicted_points(model, test.q[seen], TARGETS)[:, k]
        expected = np.linalg.norm(predicted - test.points[seen, k], axis=1) * 1000
        np.testing.assert_allclose(got, expected, atol=1e-9)


def test_check_targets_fitted_base_recovers_offsets(tmp_path, capsys):
    scene = Scene(tmp_path, "targets", noise=False)
    run_cli(["check", scene.true_urdf, scene.csv])
    out = capsys.readouterr().out
    assert "with the target offsets (least squares)" in out
    for tid, offset in zip("abc", TARGETS, strict=True):
        xyz = ", ".join(f"{v * 1000:+.4f}" for v in offset)
        assert f"target {tid}: ({xyz}) mm in the tool0 frame" in out
    line = next(x for x in out.splitlines() if x.startswith("all "))
    assert float(line.split()[4]) < 1e-9  # max mm


def test_base_and_targets_fit_is_a_least_squares_minimum():
    scene_chain = load_chain(PUMA, tip="tool0")
    rng = np.random.default_rng(4)
    q = random_configs(scene_chain, 40, rng)
    base_T_tip = scene_chain.fk(q)
    W = perturb_robot(scene_chain, rng).world_T_base
    world_T_tip = W @ base_T_tip
    points = np.einsum("nij,kj->nki", world_T_tip[:, :3, :3], TARGETS)
    points = add_point_noise(points + world_T_tip[:, None, :3, 3], rng, 1.0)
    points[rng.random(points.shape[:2]) < 0.2] = np.nan
    fitted, targets = base_and_targets_from_points(points, base_T_tip)
    assert np.abs(fitted - W).max() < 2e-3 and np.abs(targets - TARGETS).max() < 2e-3

    def cost(W_, t_):
        pred = np.einsum("nij,kj->nki", (W_ @ base_T_tip)[:, :3, :3], t_)
        r = pred + (W_ @ base_T_tip)[:, None, :3, 3] - points
        return np.nansum(r**2)

    best = cost(fitted, targets)
    for _ in range(20):  # no small move of the base or the targets does better
        rotvec = rng.normal(size=3) * 1e-6
        moved = fitted.copy()
        moved[:3, :3] = rotations_from_rotvecs(rotvec) @ fitted[:3, :3]
        moved[:3, 3] += rng.normal(size=3) * 1e-6
        assert cost(moved, targets + rng.normal(size=(3, 3)) * 1e-6) >= best


def test_check_position_data_measure_the_tip_origin(tmp_path, capsys):
    """Plain x, y, z data measure the tip link origin: only the base is fitted, so a URDF
    whose tool is wrong shows it."""
    scene = Scene(tmp_path, "position", noise=False)
    rows = tmp_path / "rows.csv"
    run_cli(["check", scene.true_urdf, scene.csv, "--rows", rows])
    assert "(Kabsch; the tip link origin is measured)" in capsys.readouterr().out
    assert list(read_rows(rows)[0]) == ["line", "split", "position_mm"]
    assert max(float(r["position_mm"]) for r in read_rows(rows)) < 1e-9


def test_check_position_data_tip_on_the_last_axis(tmp_path, capsys):
    ur5 = FIXTURES / "ur5_robot.urdf"
    scene = Scene(tmp_path, "position", urdf=ur5, tip="wrist_3_link")
    rows = tmp_path / "rows.csv"
    run_cli(["check", ur5, scene.csv, "--tip", "wrist_3_link", "--rows", rows])
    assert "(Kabsch; the tip link origin is measured)" in capsys.readouterr().out
    data, chain = scene.data, scene.nominal
    train = data.train
    base = base_from_tip_points(train.points[:, 0], chain.fk(train.q)[:, :3, 3])
    got = np.array([float(r["position_mm"]) for r in read_rows(rows)])
    model = CpcModel.from_chain(chain, base)
    np.testing.assert_allclose(got, position_errors(model, data) * 1000, atol=1e-9)


def test_kabsch_recovers_a_transform():
    rng = np.random.default_rng(5)
    W = perturb_robot(load_chain(PUMA, tip="tool0"), rng).world_T_base
    p = rng.normal(size=(30, 3))
    np.testing.assert_allclose(base_from_tip_points(p @ W[:3, :3].T + W[:3, 3], p), W, atol=1e-12)


def _row_stats(table: list[dict], split: str) -> dict:
    """{"position_mm": (mean, rms, max, count), "orientation_deg": ... or None} of rows CSV."""
    rows = [r for r in table if r["split"] == split]
    mm = np.array([float(c) for r in rows for k, c in r.items() if k.startswith("position") and c])
    out = {"position_mm": mm, "orientation_deg": None}
    if "orientation_deg" in rows[0]:
        out["orientation_deg"] = np.array([float(r["orientation_deg"]) for r in rows])
    return out


def _assert_matches(table: list[dict], residuals: dict, which: str, label: str) -> None:
    for split in ("train", "test"):
        mine = _row_stats(table, split)
        for key in ("position_mm", "orientation_deg"):
            expected = residuals[split][which][key]
            if expected is None:
                assert mine[key] is None
                continue
            values = mine[key]
            assert len(values) == expected["count"]
            got = {"mean": np.mean(values), "rms": np.sqrt(np.mean(values**2)), "max": values.max()}
            for stat, value in got.items():
                assert abs(value - expected[stat]) < 1e-6, (label, split, which, key, stat)


@pytest.mark.parametrize("kind", ["pose", "position", "targets"])
def test_check_reproduces_fit_report(tmp_path, capsys, kind):
    pytest.importorskip("urdfcal.identify.least_squares")
    from urdfcal.cli import fit

    scene = Scene(tmp_path, kind, seed=7)
    calibrated, report = tmp_path / "calibrated.urdf", tmp_path / "report.json"
    parser = argparse.ArgumentParser()
    fit.add_parser(parser.add_subparsers())
    argv = ["fit", PUMA, scene.csv, "-o", calibrated, "--report", report, "--tip", "tool0"]
    args = parser.parse_args([str(x) for x in argv] + ["--quiet"])
    assert args.func(args) == 0
    residuals = json.loads(report.read_text())["residuals"]
    rows = tmp_path / "calibrated_rows.csv"
    run_cli(["check", calibrated, scene.csv, "--world-T-base", report, "--rows", rows])
    _assert_matches(read_rows(rows), residuals, "calibrated", kind)
    # the nominal URDF with a fitted base: what fit reports as "nominal"
    rows = tmp_path / "nominal_rows.csv"
    run_cli(["check", PUMA, scene.csv, "--tip", "tool0", "--rows", rows])
    _assert_matches(read_rows(rows), residuals, "nominal", kind)
    capsys.readouterr()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such file"),
        ("{not json", "not JSON"),
        ("[1, 2]", "expected a JSON object"),
        ('{"residuals": {}}', "no 'world_T_base'"),
        ('{"world_T_base": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}', "4x4 nested list"),
        ('{"world_T_base": "eye"}', "4x4 nested list"),
        (
            '{"world_T_base": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, "1"]]}',
            "4x4 nested list",
        ),
        (
            '{"world_T_base": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}',
            "not a rigid transform",
        ),
        (
            '{"world_T_base": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], '
            '"targets": {"a": {"tip_xyz_m": [0, 0]}}}',
            "target 'a' needs 'tip_xyz_m'",
        ),
    ],
)
def test_bad_report(tmp_path, content, message):
    path = tmp_path / "report.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ReportError, match=message) as info:
        read_base_report(path)
    assert "\n" not in str(info.value)


def test_check_report_errors(tmp_path):
    scene = Scene(tmp_path, "targets")
    no_targets = scene.report(tmp_path / "plain.json", targets=None)
    with pytest.raises(ReportError, match="has no 'targets'"):
        run_cli(["check", PUMA, scene.csv, "--world-T-base", no_targets])
    partial = scene.report(tmp_path / "partial.json", targets={"a": {"tip_xyz_m": [0, 0, 0]}})
    with pytest.raises(ReportError, match=r"no offset for target\(s\) b, c"):
        run_cli(["check", PUMA, scene.csv, "--world-T-base", partial])
    full = scene.report(tmp_path / "full.json")
    with pytest.raises(ReportError, match="fitted on the chain base_link -> tool0, but --tip"):
        run_cli(["check", PUMA, scene.csv, "--world-T-base", full, "--tip", "link_6"])
    with pytest.raises(ReportError, match="no such file"):
        run_cli(["check", PUMA, scene.csv, "--world-T-base", tmp_path / "missing.json"])
    other = scene.report(tmp_path / "other.json", chain={"base": "base_link", "joints": ["j1"]})
    with pytest.raises(ReportError, match="fitted on the joints j1, not joint_1, joint_2"):
        run_cli(["check", PUMA, scene.csv, "--world-T-base", other])


def test_check_outputs_and_split_errors(tmp_path, capsys):
    scene = Scene(tmp_path, "pose")
    rows = tmp_path / "rows.csv"
    rows.write_text("old")
    with pytest.raises(OutputError, match="exists: pass --force"):
        run_cli(["check", PUMA, scene.csv, "--rows", rows])
    assert rows.read_text() == "old"
    with pytest.raises(OutputError, match="is the input file"):
        run_cli(["check", PUMA, scene.csv, "--rows", scene.csv, "--force"])
    run_cli(["check", PUMA, scene.csv, "--rows", rows, "--force"])
    assert len(read_rows(rows)) == 60
    train_only = tmp_path / "train.csv"
    train_only.write_text(scene.csv.read_text().replace(",test", ",train"))
    with pytest.raises(MeasurementError, match="no test rows"):
        run_cli(["check", PUMA, train_only, "--split", "test"])
    capsys.readouterr()


def test_rotation_angles_exact():
    R = perturb_robot(load_chain(PUMA, tip="tool0"), np.random.default_rng(6)).world_T_base[:3, :3]
    assert rotation_angles(R, R) == 0.0
    tiny = np.array([[1, -1e-9, 0], [1e-9, 1, 0], [0, 0, 1]])
    assert abs(rotation_angles(np.eye(3), tiny) - 1e-9) < 1e-18
    assert abs(angle_between(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])) - np.pi / 2) < 1e-15


# --- diff ---------------------------------------------------------------------------


def test_diff_with_itself_is_zero(tmp_path, capsys):
    out = tmp_path / "diff.json"
    assert run_cli(["diff", PUMA, PUMA, "--samples", "200", "--json", out]) == 0
    assert "no joint origin or axis differs" in capsys.readouterr().out
    result = json.loads(out.read_text())
    assert result["joints"] == [] and result["samples"] == 200
    for key in ("position_mm", "rotation_deg"):
        assert result["tip_difference"][key] == {"mean": 0.0, "rms": 0.0, "max": 0.0}


def _edited(tmp_path: Path, source: Path, name: str, dxyz_mm, axis=None) -> Path:
    """A copy of source with joint ``name``'s origin moved by dxyz_mm (and a new axis)."""
    import yourdfpy

    urdf = yourdfpy.URDF.load(str(source), load_meshes=False, build_scene_graph=False)
    joint = next(j for j in urdf.robot.joints if j.name == name)
    origin = np.eye(4) if joint.origin is None else np.array(joint.origin, dtype=float)
    origin[:3, 3] += np.asarray(dxyz_mm) / 1000.0
    axes = {} if axis is None else {name: np.asarray(axis, float) / np.linalg.norm(axis)}
    path = tmp_path / f"edited_{name}.urdf"
    path.write_bytes(edit_urdf(source.read_bytes(), origins={name: origin}, axes=axes))
    return path


def test_diff_names_the_edited_joint(tmp_path, capsys):
    edited = _edited(tmp_path, PUMA, "joint_3", [0.0, 1.0, 0.0])
    out = tmp_path / "diff.json"
    run_cli(["diff", PUMA, edited, "--json", out, "--samples", "300", "--seed", "3"])
    text = capsys.readouterr().out
    assert "joint_3" in text and "joint_2 " not in text
    result = json.loads(out.read_text())
    assert [j["name"] for j in result["joints"]] == ["joint_3"]
    change = result["joints"][0]["change"]
    np.testing.assert_allclose(change["translation_mm"], [0.0, 1.0, 0.0], atol=1e-9)
    assert abs(change["distance_mm"] - 1.0) < 1e-9
    assert change["rotation_deg"] == 0.0 and change["axis_deg"] == 0.0
    tip = result["tip_difference"]["position_mm"]
    assert 0.0 < tip["mean"] <= tip["max"] <= 1.0 + 1e-9  # a 1 mm shift moves the tip ≤ 1 mm
    assert result["tip_difference"]["rotation_deg"]["max"] < 1e-9


def test_diff_fixed_joint_inside_the_chain_and_axis(tmp_path):
    source = SAMPLES / "mixed_chain.urdf"
    edited = _edited(tmp_path, source, "bracket_joint", [2.0, 0.0, -1.0])
    a, b = load_chain(source, tip="tool0"), load_chain(edited, tip="tool0")
    (d,) = origin_differences(a, b)
    assert d.name == "bracket_joint" and d.a.type == "fixed" and d.status == "changed"
    np.testing.assert_allclose(d.translation * 1000, [2.0, 0.0, -1.0], atol=1e-9)
    tilted = _edited(tmp_path, source, "j5", [0.0, 0.0, 0.0], axis=[1.0, 0.01, 0.0])
    (d,) = origin_differences(a, load_chain(tilted, tip="tool0"))
    assert d.name == "j5" and abs(np.degrees(d.axis_angle) - np.degrees(np.arctan(0.01))) < 1e-9
    q = random_configs(a, 50, np.random.default_rng(0))
    position, rotation = tip_difference(a, load_chain(tilted, tip="tool0"), q)
    assert position.max() > 0 and rotation.max() > 0


def test_diff_mismatched_joints(tmp_path):
    renamed = tmp_path / "renamed.urdf"
    renamed.write_text(PUMA.read_text().replace('"joint_4"', '"wrist_roll"'))
    with pytest.raises(UrdfError, match=r"only in .*puma560.urdf: joint_4; only in .*: wrist_roll"):
        run_cli(["diff", PUMA, renamed])
    fixed = tmp_path / "fixed.urdf"
    text = PUMA.read_text()
    start = text.index('<joint name="joint_6"')
    fixed.write_text(text[:start] + text[start:].replace('type="revolute"', 'type="fixed"', 1))
    with pytest.raises(UrdfError, match=r"differ: only in .*puma560.urdf: joint_6$"):
        run_cli(["diff", PUMA, fixed])


def test_diff_other_urdf_lacks_the_tip(tmp_path):
    with pytest.raises(UrdfError, match="no link named"):
        run_cli(["diff", PUMA, SAMPLES.parent / "tests" / "fixtures" / "panda.urdf"])


def test_diff_in_the_measurement_frame_puts_a_calibration_on_its_truth(tmp_path, capsys):
    """A true URDF against its (noise-free) calibration: in the base link frames they differ
    by what world_T_base holds (joint 1's zero and height); with --world-T-base TRUE REPORT
    the tips agree to rounding, and the JSON records both frames."""
    from urdfcal.cli import main

    scene = Scene(tmp_path, "pose", noise=False)
    cal, report = tmp_path / "cal.urdf", tmp_path / "report.json"
    argv = ["fit", PUMA, scene.csv, "-o", cal, "--report", report, "--quiet"]
    assert main([str(a) for a in argv]) == 0
    truth = scene.report(tmp_path / "truth.json")  # {"world_T_base": the true frame}
    assert run_cli(["diff", scene.true_urdf, cal, "--samples", "200"]) == 0
    base_frame = capsys.readouterr().out
    assert "in the base_link frame" in base_frame
    out = tmp_path / "diff.json"
    argv = ["diff", scene.true_urdf, cal, "--samples", "200", "--json", out]
    assert run_cli([*argv, "--world-T-base", truth, report]) == 0
    assert "in the measurement frame (--world-T-base)" in capsys.readouterr().out
    result = json.loads(out.read_text())
    assert result["tip_difference"]["position_mm"]["max"] < 1e-6
    assert result["tip_difference"]["rotation_deg"]["max"] < 1e-7
    assert np.allclose(result["world_T_base"]["a"], scene.truth.world_T_base, atol=1e-12)
    assert result["world_T_base"]["b"] == json.loads(report.read_text())["world_T_base"]
    run_cli(["diff", scene.true_urdf, cal, "--samples", "200", "--json", tmp_path / "plain.json"])
    plain = json.loads((tmp_path / "plain.json").read_text())
    assert plain["world_T_base"] is None
    assert plain["tip_difference"]["position_mm"]["mean"] > 1.0  # the frames differ


def test_diff_world_T_base_errors_are_one_line_and_write_nothing(tmp_path, capsys):
    from urdfcal.cli import main

    bad, out = tmp_path / "bad.json", tmp_path / "diff.json"
    bad.write_text('{"chain": {}}')
    argv = ["diff", str(PUMA), str(PUMA), "--json", str(out), "--world-T-base"]
    assert main([*argv, "identity", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no 'world_T_base' key" in err and not out.exists()
    assert main([*argv, "identity"]) == 2  # two values: A and B
    assert "expected 2 arguments" in capsys.readouterr().err
    assert main([*argv, "identity", "identity"]) == 0
    assert json.loads(out.read_text())["tip_difference"]["position_mm"]["max"] == 0.0
