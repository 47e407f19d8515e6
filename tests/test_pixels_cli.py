"""The pixel kind on the command line: simulate --kind pixels, fit on a corners CSV, plan
--kind pixels, and their one-line errors (issue 21)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from urdfcal.cli import main
from urdfcal.data.intrinsics import read_intrinsics

pytest.importorskip("cv2")

URDF = str(Path(__file__).resolve().parents[1] / "sample_robots" / "puma560.urdf")


@pytest.fixture(scope="module")
def corners(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pixels")
    args = ["simulate", URDF, "-o", str(folder / "corners.csv"), "--kind", "pixels"]
    args += ["--random", "16", "--test", "4", "--noise-px", "0", "--offset-mm", "1"]
    args += ["--true-camera-info", str(folder / "true.yaml"), "--true-urdf", str(folder / "t.urdf")]
    assert main(args) == 0
    return folder


def test_fit_writes_urdf_report_and_camera_info(corners, tmp_path, capsys):
    out = tmp_path / "cal.urdf"
    args = ["fit", URDF, str(corners / "corners.csv"), "-o", str(out), "--report"]
    args += [str(tmp_path / "r.json"), "--camera-info-out", str(tmp_path / "cam.yaml")]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "intrinsics (fitted)" in printed and "wrote" in printed
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["kind"] == "pixels" and report["camera_on"] == "tip"
    assert report["reprojection"]["calibrated"]["test"]["rms_px"] < 1e-8
    fitted = read_intrinsics(tmp_path / "cam.yaml").values
    true = read_intrinsics(corners / "true.yaml").values
    assert np.max(np.abs(fitted - true) / np.maximum(np.abs(true), 1.0)) < 1e-9
    assert out.read_bytes() != Path(URDF).read_bytes()


def test_plan_from_a_fit_report(corners, tmp_path):
    report = tmp_path / "r.json"
    fit = ["fit", URDF, str(corners / "corners.csv"), "-o", str(tmp_path / "c.urdf")]
    fit += ["--report", str(report), "--quiet", "--intrinsics", str(corners / "true.yaml")]
    assert main(fit) == 0
    views = tmp_path / "views.csv"
    args = ["plan", URDF, "-o", str(views), "--kind", "pixels", "--frames", str(report)]
    assert main(args + ["--random", "10", "--candidates", "100", "--quiet"]) == 0
    lines = [line for line in views.read_text().splitlines() if not line.startswith("#")]
    assert len(lines) == 11


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--plot", "x.png"], "--plot is not for a corners CSV"),
        (["--world-T-base", "identity"], "--world-T-base is not for a corners CSV"),
        (["--intrinsics", "OTHER"], "for 1280x480 images"),
        (["--camera-on", "world"], "fit --camera-on tip far better than --camera-on world"),
    ],
)
def test_fit_errors_are_one_line(corners, tmp_path, capsys, extra, message):
    other = tmp_path / "other.yaml"
    other.write_text((corners / "true.yaml").read_text().replace("640", "1280", 1))
    extra = [str(other) if e == "OTHER" else e for e in extra]
    out = tmp_path / "cal.urdf"
    assert main(["fit", URDF, str(corners / "corners.csv"), "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_other_kinds_refuse_pixel_flags(tmp_path, capsys):
    data = tmp_path / "poses.csv"
    assert main(["simulate", URDF, "-o", str(data), "--random", "8", "--test", "0"]) == 0
    assert main(["fit", URDF, str(data), "-o", str(tmp_path / "c.urdf"), "--fit-intrinsics"]) == 2
    assert "--fit-intrinsics: for a corners CSV" in capsys.readouterr().err
    assert main(["simulate", URDF, "-o", str(tmp_path / "x.csv"), "--board", "aruco:1:0.1:X"]) == 2
    assert "--board is for --kind pixels" in capsys.readouterr().err
    bad = ["simulate", URDF, "-o", str(tmp_path / "y.csv"), "--kind", "pixels", "--board", "hex:3"]
    assert main(bad) == 2
    assert "board spec 'hex:3': unknown kind 'hex'; expected one of" in capsys.readouterr().err
    assert not (tmp_path / "y.csv").exists()


def test_check_scores_corners(corners, tmp_path, capsys):
    out, report = tmp_path / "c.urdf", tmp_path / "r.json"
    fit = ["fit", URDF, str(corners / "corners.csv"), "-o", str(out), "--report", str(report)]
    assert main([*fit, "--quiet", "--intrinsics", str(corners / "true.yaml")]) == 0
    capsys.readouterr()
    args = ["check", str(out), str(corners / "corners.csv"), "--world-T-base", str(report)]
    assert main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    (held_out,) = [line.split() for line in lines if line.startswith("  test ")]
    assert float(held_out[1]) < 1e-8 and held_out[3:5] == ["4", "images,"]  # noise-free
    assert main([*args[:3], "--world-T-base", str(corners / "true.yaml")]) == 2
    assert "true.yaml: not JSON" in capsys.readouterr().err
