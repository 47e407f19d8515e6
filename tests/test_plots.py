"""plot_fit: one PNG (or HTML page) per fit, written atomically; std mapping per joint."""

from __future__ import annotations

import base64
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from urdfcal.errors import OutputError
from urdfcal.report.plots import _joint_stds, plot_fit

JOINTS = ("j1", "j2", "j3")


def _report(kind: str = "pose", *, test: bool = True, refine: bool = True) -> dict:
    """A build_report-shaped dict for a 3-joint arm with a fixed tool joint."""
    joints = [
        {
            "name": name,
            "type": kind_,
            "change": {"translation_mm": t, "rotation_deg": r, "axis_deg": 0.0},
        }
        for name, kind_, t, r in (
            ("j1", "revolute", 0.0, 0.0),
            ("j2", "revolute", 2.1, 0.35),
            ("j3", "continuous", 3.4, 0.29),
            ("tool_joint", "fixed", 1.8, 0.52),
        )
    ]
    pose = kind == "pose"
    stat = {"mean": 0.1, "rms": 0.11, "max": 0.2, "count": 40}
    entry = {"position_mm": stat, "orientation_deg": stat if pose else None}
    report = {
        "inputs": {"urdf": "/robots/arm.urdf", "data": "/data/arm <1>.csv"},
        "data": {"kind": kind, "rows": {"train": 40, "test": 12 if test else 0}},
        "method": {"path": "refine", "reason": "least squares <always>"},
        "joints": joints,
        "residuals": {
            "train": {"nominal": entry, "calibrated": entry},
            "test": {"nominal": entry if test else None, "calibrated": entry if test else None},
        },
    }
    if refine:
        owners = JOINTS if pose else JOINTS[:-1]  # targets data: the last link is fixed
        stds = {f"base.{k}": 0.01 for k in ("rot_x_deg", "x_mm")}
        for j in owners:
            stds |= {f"{j}.x_mm": 0.03, f"{j}.y_mm": 0.04}
            stds |= {f"{j}.rot_x_deg": 0.006, f"{j}.rot_y_deg": 0.008}
        stds["j2.y_mm"] = None  # not determined by the data
        report["refinement"] = {
            "converged": True,
            "message": "converged",
            "sigma_mm": 0.05,
            "sigma_deg": 0.02 if pose else None,
            "sigma_estimated": True,
            "parameters": 20,
            "rank": 20,
            "condition": 21.0,
            "unidentifiable": [],
            "parameter_std": stds,
            "outliers": [{"row": 3, "line": 8, "normalised_residual": 4.2}],
        }
    return report


def _split(rng, lines: np.ndarray, per_row: int, pose: bool) -> dict:
    """Nominal (mm-sized) and calibrated (0.1 mm) errors, one per point."""
    point_lines = np.repeat(lines, per_row)
    out = {}
    for which, scale in (("nominal", 5.0), ("calibrated", 0.1)):
        out[which] = {
            "position_mm": scale * rng.uniform(0.2, 2.0, len(point_lines)),
            "orientation_deg": scale / 5 * rng.uniform(0.2, 2.0, len(lines)) if pose else None,
            "lines": point_lines,
        }
    return out


def _errors(kind: str = "pose", *, test: bool = True) -> dict:
    rng = np.random.default_rng(0)
    per_row = 3 if kind == "targets" else 1
    errors = {"train": _split(rng, np.arange(5, 45), per_row, kind == "pose")}
    if test:
        errors["test"] = _split(rng, np.arange(45, 57), per_row, kind == "pose")
    return errors


def _is_png(data: bytes) -> bool:
    return data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 20_000


@pytest.mark.parametrize(
    ("kind", "test", "real"),
    [
        ("pose", True, True),
        ("targets", True, True),
        ("position", False, False),
        ("pose", False, False),
    ],
)
def test_writes_a_png(tmp_path: Path, kind: str, test: bool, real: bool, request) -> None:
    """Every kind builds its figure; two are drawn for real (the others' rasterising is
    :func:`conftest.draw_once`'s, as it is for every figure after these)."""
    if not real:
        request.getfixturevalue("draw_once")
    out = tmp_path / "fit.png"
    written = plot_fit(out, report=_report(kind, test=test), errors=_errors(kind, test=test))
    assert written == out.resolve()
    assert _is_png(out.read_bytes())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.png"]


def test_png_without_refinement(tmp_path: Path, draw_once) -> None:
    out = tmp_path / "fit.png"
    plot_fit(out, report=_report(refine=False), errors=_errors())
    assert _is_png(out.read_bytes())


def test_test_split_may_be_none_or_empty(tmp_path: Path, draw_once) -> None:
    """A test split of None is drawn; an empty one is left out as None is (plot_fit draws
    from the report and these checked splits only, so the figure is the same)."""
    from urdfcal.report.plots import _check_errors

    errors = _errors(test=False)
    empty = {"position_mm": [], "orientation_deg": [], "lines": []}
    plot_fit(tmp_path / "0.png", report=_report(test=False), errors={**errors, "test": None})
    assert _is_png((tmp_path / "0.png").read_bytes())
    checked = _check_errors({**errors, "test": {"nominal": empty, "calibrated": empty}})
    assert list(checked) == ["train"]
    expected = _check_errors(errors)["train"]
    for which, entry in checked["train"].items():
        for key, value in entry.items():
            assert np.array_equal(value, expected[which][key])


def test_html_is_self_contained(tmp_path: Path, draw_once) -> None:
    out = tmp_path / "fit.html"
    plot_fit(out, report=_report(), errors=_errors())
    page = out.read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>")
    match = re.search(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert match and base64.b64decode(match.group(1)) == draw_once
    assert _is_png(draw_once)
    assert "<h2>Residuals</h2>" in page and "<h2>Per-joint changes</h2>" in page
    assert "tool_joint" in page and "train" in page and "calibrated" in page
    assert "arm &lt;1&gt;.csv" in page and "<always>" not in page  # escaped
    assert "8 (4.20)" in page  # the outlier: file line (normalised residual)
    assert "http" not in page.replace("<!DOCTYPE html>", "")  # nothing fetched


def test_refuses_to_overwrite_without_force(tmp_path: Path, draw_once) -> None:
    out = tmp_path / "fit.png"
    out.write_bytes(b"old")
    with pytest.raises(OutputError, match=r"fit\.png exists: pass --force"):
        plot_fit(out, report=_report(), errors=_errors())
    assert out.read_bytes() == b"old"
    plot_fit(out, report=_report(), errors=_errors(), force=True)
    assert out.read_bytes() == draw_once and _is_png(draw_once)


def test_refuses_an_input(tmp_path: Path) -> None:
    data = tmp_path / "data.csv"
    data.write_text("x\n")
    with pytest.raises(OutputError, match="is the input file"):
        plot_fit(data, report=_report(), errors=_errors(), inputs=[data], force=True)
    assert data.read_text() == "x\n"


@pytest.mark.parametrize("name", ["fit.png", "fit.html"])
def test_no_temporary_file_left_on_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    from matplotlib.figure import Figure

    def fail(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(Figure, "savefig", fail)
    with pytest.raises(KeyboardInterrupt):
        plot_fit(tmp_path / name, report=_report(), errors=_errors())
    assert list(tmp_path.iterdir()) == []


def test_write_error_is_an_output_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, draw_once
) -> None:
    from urdfcal.output import TemporaryOutput

    def full(self, *args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(TemporaryOutput, "write_bytes", full)
    with pytest.raises(OutputError, match=r"cannot write .*fit\.png: No space left on device"):
        plot_fit(tmp_path / "fit.png", report=_report(), errors=_errors())
    assert list(tmp_path.iterdir()) == []


def test_inconsistent_errors_are_refused(tmp_path: Path) -> None:
    errors = _errors()
    errors["train"]["calibrated"]["lines"] = errors["train"]["calibrated"]["lines"][:-1]
    with pytest.raises(ValueError, match=r"'calibrated'\]: 40 position errors but 39 lines"):
        plot_fit(tmp_path / "fit.png", report=_report(), errors=errors)
    assert list(tmp_path.iterdir()) == []


def test_joint_stds_follow_the_links_into_the_urdf_origins() -> None:
    # link i (CPC parameters "<joint i>.*") goes into the origin of joint i+1, the last
    # link into the tool joint; joint 1 is kept (world_T_base absorbs its change)
    stds = _joint_stds(_report("pose"))
    assert all(math.isnan(v) for v in stds["j1"])
    assert stds["j2"] == pytest.approx((0.05, 0.01))  # link j1: hypot(0.03, 0.04), ...
    assert math.isnan(stds["j3"][0])  # link j2: j2.y_mm is None
    assert stds["j3"][1] == pytest.approx(0.01)
    assert stds["tool_joint"] == pytest.approx((0.05, 0.01))  # link j3
    targets = _joint_stds(_report("targets"))
    assert all(math.isnan(v) for v in targets["tool_joint"])  # targets absorb the last link
    assert all(math.isnan(v) for s in _joint_stds(_report(refine=False)).values() for v in s)


def test_joint_stds_without_tool_joints() -> None:
    report = _report()
    report["joints"] = report["joints"][:-1]
    stds = _joint_stds(report)
    # the last joint's origin takes its own link and the one before it
    assert stds["j3"][1] == pytest.approx(math.hypot(0.006, 0.008, 0.006, 0.008))


@pytest.mark.slow
def test_matplotlib_only_when_drawing(tmp_path: Path) -> None:
    code = (
        "import sys; import urdfcal.report.plots as p; assert 'matplotlib' not in sys.modules; "
        "sys.path.insert(0, 'tests'); import test_plots as t; "
        f"p.plot_fit({str(tmp_path / 'a.png')!r}, report=t._report(), errors=t._errors()); "
        "assert 'matplotlib.pyplot' not in sys.modules"
    )
    root = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, "-c", code], check=True, cwd=root)


def _scene_of(page: str) -> dict:
    match = re.search(r'<script type="application/json" id="v3d-data">(.*?)</script>', page, re.S)
    assert match
    return json.loads(match.group(1))


@pytest.mark.parametrize("kind", ["pose", "targets"])
def test_html_3d_view_is_self_contained_and_carries_the_fit(tmp_path: Path, kind, request) -> None:
    """fit --plot out.html: chains, points and residual vectors that agree with each other
    and with the written URDF; nothing to fetch. The pose fit's figure is drawn for real
    (the one real fit figure of the default suite); the targets fit's is not."""
    if kind == "targets":
        request.getfixturevalue("draw_once")
    from conftest import SAMPLES

    from urdfcal.cli import main
    from urdfcal.data.reader import read_measurements
    from urdfcal.report.view3d import joint_points
    from urdfcal.robot.chain import load_chain

    urdf = SAMPLES / "puma560.urdf"
    data = SAMPLES / "puma560.csv"
    if kind == "targets":  # laser-tracker style: 3 reflectors, 40 + 10 random poses
        data = tmp_path / "targets.csv"
        simulate = ["simulate", str(urdf), "-o", str(data), "--random", "40", "--test", "10"]
        assert main([*simulate, "--targets", "3", "--noise-mm", "0.05"]) == 0
    out, page_path, report_path = tmp_path / "c.urdf", tmp_path / "fit.html", tmp_path / "r.json"
    args = ["fit", str(urdf), str(data), "-o", str(out), "--plot", str(page_path)]
    assert main([*args, "--report", str(report_path), "--quiet"]) == 0
    page = page_path.read_text(encoding="utf-8")
    assert not re.search(r"https?://", page) and "<script src" not in page
    assert "<link " not in page and "@import" not in page and "<canvas" in page
    scene = _scene_of(page)
    report = json.loads(report_path.read_text())
    rows = report["data"]["rows"]["train"] + report["data"]["rows"]["test"]
    per_row = 1 if kind == "pose" else 3
    assert len(scene["points"]) <= rows * per_row and len(scene["points"]) >= rows * (per_row - 1)
    assert sorted(set(scene["split"])) == ["test", "train"]
    # the calibrated chain is the written URDF's, in its own base frame
    written = load_chain(out, tip="tool0")
    chain = load_chain(urdf, tip="tool0")
    measured, _ = read_measurements(data, chain.joints)
    lines = list(measured.lines)
    q = measured.q[[lines.index(line) for line in scene["chain_lines"]]]
    assert np.allclose(scene["chains"]["calibrated"], joint_points(written, q), atol=1e-6)
    # a residual vector ends where the model puts the point: for the tip origin of pose
    # data, at the end of the chain (nominal and calibrated, each with its own base)
    points = np.array(scene["points"])
    if kind == "pose":
        for model in ("nominal", "calibrated"):
            ends = points + np.array(scene["residual"][model])
            tips = np.array(scene["chains"][model])[:, -1]
            chosen = [scene["row"].index(r) for r in scene["chain_rows"]]
            assert np.allclose(ends[chosen], tips, atol=2e-6)
    calibrated = np.linalg.norm(scene["residual"]["calibrated"], axis=1) * 1000.0
    assert np.sqrt(np.mean(calibrated**2)) == pytest.approx(
        report["residuals"]["train"]["calibrated"]["position_mm"]["rms"], rel=0.3
    )
    m = scene["magnification"]
    assert m["calibrated"] > m["nominal"] >= 1
    assert f"calibrated residuals ×{m['calibrated']:g}" in page


def test_magnification_is_a_round_factor() -> None:
    from urdfcal.report.view3d import magnification

    r = np.tile([1e-4, 0.0, 0.0], (20, 1))  # 0.1 mm residuals in a 2 m scene
    assert magnification(r, 2.0) == 1000.0  # 0.06 · 2 m / 0.1 mm = 1200, rounded down
    assert magnification(r * 3, 2.0) == 200.0
    assert magnification(r * 1e-8, 2.0) == 1.0  # round-off is not magnified
    assert magnification(r * 1e4, 2.0) == 1.0  # never shrunk


@pytest.mark.parametrize(("kind", "letters"), [("pose", "abcd"), ("targets", "abc")])
def test_panels_are_lettered_once_each(kind: str, letters: str) -> None:
    from urdfcal.report.plots import _check_errors, _figure

    fig = _figure(_report(kind), _check_errors(_errors(kind)))
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert [t[1] for t in titles if t.startswith("(")] == list(letters), titles


@pytest.mark.parametrize(
    ("kind", "pose_of", "label"),
    [
        ("pose", "tip-in-world", "3-D position error"),
        ("pose", "world-in-tip", "marker position error in the camera frame"),
        ("plane", None, "distance to the plane"),
        ("point", None, "distance to the point"),
    ],
)
def test_position_panels_say_what_the_errors_are(kind: str, pose_of, label: str) -> None:
    from urdfcal.report.plots import _check_errors, _figure

    report = _report(kind if kind == "pose" else "position")
    report["data"].update(kind=kind, pose_of=pose_of)
    fig = _figure(report, _check_errors(_errors("pose" if kind == "pose" else "position")))
    labels = [ax.get_ylabel() for ax in fig.axes] + [ax.get_xlabel() for ax in fig.axes]
    assert labels.count(f"{label} (mm, log)") == 2  # panel (a) and the histogram
    assert ("3-D position error (mm, log)" in labels) == (label == "3-D position error")
    kept = [t.get_text() for ax in fig.axes for t in ax.texts]
    contact = kind in ("plane", "point")
    assert kept == 2 * [
        f"kept:\nthe {kind}s\nabsorb it" if contact else "kept:\nworld_T_base\nabsorbs it"
    ]


def test_the_camera_figure_plots_the_camera_frame_errors_the_report_quotes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import urdfcal.report.plots
    from tests.conftest import SAMPLES
    from urdfcal.cli import main

    drawn = {}
    monkeypatch.setattr(urdfcal.report.plots, "plot_fit", lambda path, **kw: drawn.update(kw))
    urdf, data, report = SAMPLES / "puma560.urdf", tmp_path / "d.csv", tmp_path / "r.json"
    sim = ["--kind", "camera", "--random", "40", "--test", "20", "--noise-mm", "0.1,0.1,1.0"]
    sim += ["--noise-deg", "0.05"]
    assert main(["simulate", str(urdf), "-o", str(data), *sim]) == 0
    fit = ["--pose-of", "world-in-tip", "--measured-frame", "estimate", "--quiet"]
    out = [
        "-o",
        str(tmp_path / "c.urdf"),
        "--report",
        str(report),
        "--plot",
        str(tmp_path / "f.png"),
    ]
    assert main(["fit", str(urdf), str(data), *out, *fit]) == 0
    residuals = json.loads(report.read_text())["residuals"]
    for split in ("train", "test"):
        for which in ("nominal", "calibrated"):
            plotted = drawn["errors"][split][which]["position_mm"]
            quoted = residuals[split][which]["camera_mm"]["total"]
            assert np.mean(plotted) == pytest.approx(quoted["mean"], rel=1e-9)
            assert np.max(plotted) == pytest.approx(quoted["max"], rel=1e-9)
    # not the world-frame errors, which turns of the camera make differ
    for which in ("nominal", "calibrated"):
        world = residuals["test"][which]["position_mm"]["mean"]
        camera = residuals["test"][which]["camera_mm"]["total"]["mean"]
        assert abs(world - camera) > 1e-3 * camera
