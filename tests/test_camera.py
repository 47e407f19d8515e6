"""An eye-in-hand camera seeing a fixed marker (``--pose-of world-in-tip``): the inverted
CSV, the camera-frame residual kind with per-axis noise, ``simulate --kind camera``,
``check``'s camera scores and the error messages."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROBOTS, central_differences
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.data.reader import read_measurements
from urdfcal.data.writer import write_measurements
from urdfcal.identify.jacobian import Observations, evaluate
from urdfcal.identify.parameters import Layout, blocks_for
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import invert_transforms
from urdfcal.report.residuals import camera_error_of
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import perturb_robot, random_configs

CAMERA = ["--pose-of", "world-in-tip", "--measured-frame", "estimate"]


def _simulate(tmp_path: Path, name: str, *args: str) -> Path:
    """Camera data of a perturbed robot (its URDF as tmp_path/true.urdf)."""
    path, base, tip = ROBOTS[name]
    data = tmp_path / "cam.csv"
    argv = ["simulate", str(path), "-o", str(data), "--kind", "camera", "--force"]
    argv += ["--true-urdf", str(tmp_path / "true.urdf"), "--tip", tip, *args]
    assert main(argv) == 0
    return data


def _truth(data: Path) -> tuple[np.ndarray, np.ndarray]:
    """The true world_T_base (marker_T_base) and tip_T_camera from the CSV's comments."""
    found = {}
    for line in data.read_text().splitlines():
        if line.startswith("# true "):
            key, values = line[len("# true ") :].split(":", 1)
            found[key.split()[0]] = np.array([float(v) for v in values.split()]).reshape(4, 4)
    return found["world_T_base"], found["tip_T_measured"]


def _fit(tmp_path: Path, name: str, data: Path, *args: str, tag: str = "") -> tuple[dict, Path]:
    path, _, tip = ROBOTS[name]
    out, report = tmp_path / f"cal{tag}.urdf", tmp_path / f"r{tag}.json"
    argv = ["fit", str(path), str(data), "-o", str(out), "--report", str(report), "--tip", tip]
    assert main([*argv, "--quiet", "--force", *CAMERA, *args]) == 0
    return json.loads(report.read_text()), out


def _held_out_error(
    tmp_path: Path, name: str, data: Path, report: dict, urdf: Path
) -> tuple[float, float]:
    """Largest position (m) and rotation (rad) error of the calibrated camera pose (URDF +
    world_T_base + tip_T_measured) against the true one, on the test rows."""
    tip = ROBOTS[name][2]
    chain = load_chain(urdf, tip=tip)
    rows, _ = read_measurements(data, chain.joints, pose_of="world-in-tip")
    q = rows.test.q
    world_T_base, tip_T_camera = _truth(data)
    truth = world_T_base @ load_chain(tmp_path / "true.urdf", tip=tip).fk(q) @ tip_T_camera
    fitted = np.array(report["world_T_base"]) @ chain.fk(q) @ np.array(report["tip_T_measured"])
    position = np.max(np.linalg.norm(fitted[:, :3, 3] - truth[:, :3, 3], axis=1))
    relative = np.einsum("nji,njk->nik", fitted[:, :3, :3], truth[:, :3, :3])
    rotation = np.max(np.abs(relative - np.eye(3)))
    return float(position), float(rotation)


@pytest.mark.parametrize("name", ["puma560", "mixed_chain"])
def test_noise_free_camera_data_recover_the_true_robot(tmp_path: Path, name: str) -> None:
    data = _simulate(tmp_path, name, "--random", "50", "--test", "20")
    report, urdf = _fit(tmp_path, name, data)
    assert report["data"]["pose_of"] == "world-in-tip"
    assert report["method"]["reason"].startswith("camera rows (world-in-tip")
    position, rotation = _held_out_error(tmp_path, name, data, report, urdf)
    assert position < 1e-9 and rotation < 1e-9
    assert report["residuals"]["test"]["calibrated"]["camera_mm"]["total"]["max"] < 1e-6


def test_world_in_tip_csv_is_inverted_when_read_and_back_when_written(tmp_path: Path) -> None:
    chain = load_chain(ROBOTS["puma560"][0])
    data = _simulate(tmp_path, "puma560", "--random", "5", "--test", "0")
    camera, _ = read_measurements(data, chain.joints, pose_of="world-in-tip")
    plain, _ = read_measurements(data, chain.joints)  # the file's own measured_T_world
    np.testing.assert_allclose(camera.poses, invert_transforms(plain.poses), atol=1e-15)
    again = tmp_path / "again.csv"
    again.write_text(write_measurements(again, camera))
    back, _ = read_measurements(again, chain.joints)
    np.testing.assert_allclose(back.poses, plain.poses, atol=1e-15)
    # a tracker file written as world-in-tip holds the inverse poses
    tracker = replace(camera, pose_of="tip-in-world")
    flipped = tmp_path / "flipped.csv"
    flipped.write_text(write_measurements(flipped, tracker))
    np.testing.assert_allclose(read_measurements(flipped, chain.joints)[0].poses, camera.poses)


def test_camera_jacobian_is_exact() -> None:
    """The analytic derivatives of the camera residuals (with a compliance term) match
    central differences."""
    rng = np.random.default_rng(1)
    chain = load_chain(ROBOTS["mixed_chain"][0])
    truth = perturb_robot(chain, rng)
    q = random_configs(chain, 12, rng)
    poses = truth.world_T_base @ truth.chain.fk(q)
    data = Measurements.of_rows(chain.joints, q, poses=poses, pose_of="world-in-tip")
    obs = replace(Observations.from_data(data), torques=rng.normal(size=(12, 2)))
    assert obs.camera and len(obs.groups()) == 4
    model = CpcModel.from_chain(chain)
    blocks = blocks_for(model, True, "all")
    layout = Layout(model, blocks, None, None, compliant=(1, 3), compliance=np.zeros(2))
    sigma = np.array([1e-3, 2e-3, 5e-3, 1e-3])
    theta = rng.normal(size=layout.size) * 1e-2
    z, J = evaluate(layout, obs, theta, sigma)
    numeric = central_differences(lambda t: evaluate(layout, obs, t, sigma, jacobian=False), theta)
    assert np.max(np.abs(J - numeric)) < 1e-7 * np.max(np.abs(J))
    basis = rng.normal(size=(layout.size, 4))
    np.testing.assert_allclose(evaluate(layout, obs, theta, sigma, basis)[1], J @ basis)
    # the position residual is the marker in the camera frame, model minus measurement
    geometric = theta.copy()
    geometric[layout.n_xi :] = 0.0  # no compliance: the model's own poses
    z = evaluate(layout, obs, geometric, sigma, jacobian=False)
    expected = camera_error_of(layout.apply(geometric)[0].fk(q), poses) / sigma[:3]
    np.testing.assert_allclose(z[: 3 * len(q)], expected.T.ravel(), rtol=1e-12, atol=1e-9)


def test_per_axis_noise_is_estimated_and_beats_isotropic_weighting(tmp_path: Path) -> None:
    sigma = np.array([0.05, 0.05, 1.0])  # mm: depth ten to twenty times worse
    noise = ["--noise-mm", ",".join(map(str, sigma)), "--noise-deg", "0.02"]
    data = _simulate(tmp_path, "puma560", "--random", "400", "--test", "40", "--seed", "3", *noise)
    report, urdf = _fit(tmp_path, "puma560", data, "--model", "full", "--compliance", "off")
    refinement = report["refinement"]
    estimated = np.array([refinement["sigma_mm_camera"][a] for a in "xyz"])
    np.testing.assert_allclose(estimated, sigma, rtol=0.06)
    assert refinement["sigma_deg"] == pytest.approx(0.02, rel=0.06)
    rms = float(np.sqrt(np.mean(sigma**2)))
    flat = ["--sigma-mm", f"{rms},{rms},{rms}", "--model", "full", "--compliance", "off"]
    isotropic, flat_urdf = _fit(tmp_path, "puma560", data, *flat, tag="_flat")
    assert isotropic["refinement"]["sigma_mm_camera"]["z"] == pytest.approx(rms)
    weighted = _held_out_error(tmp_path, "puma560", data, report, urdf)[0]
    plain = _held_out_error(tmp_path, "puma560", data, isotropic, flat_urdf)[0]
    assert weighted < 0.5 * plain, (weighted, plain)


def test_check_scores_camera_rows_in_the_camera_frame(tmp_path: Path, capsys) -> None:
    data = _simulate(tmp_path, "puma560", "--random", "40", "--test", "10", "--noise-mm", "0.1")
    report, urdf = _fit(tmp_path, "puma560", data)
    rows = tmp_path / "rows.csv"
    argv = ["check", str(urdf), str(data), "--world-T-base", str(tmp_path / "r.json")]
    capsys.readouterr()
    assert main([*argv, "--pose-of", "world-in-tip", "--rows", str(rows), "--force"]) == 0
    out = capsys.readouterr().out
    assert "marker position error per camera axis" in out
    table = list(csv.DictReader(rows.open()))
    errors = np.array([[float(r[f"camera_{a}_mm"]) for a in "xyz"] for r in table])
    np.testing.assert_allclose(
        np.linalg.norm(errors, axis=1), [float(r["position_mm"]) for r in table], rtol=1e-12
    )
    test = np.array([r["split"] == "test" for r in table])
    fitted = report["residuals"]["test"]["calibrated"]["camera_mm"]
    for k, a in enumerate("xyz"):  # check reproduces fit's camera-frame residuals
        rms = float(np.sqrt(np.mean(errors[test, k] ** 2)))
        assert rms == pytest.approx(fitted[a]["rms"], rel=1e-6)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["fit", "{urdf}", "{tracker}", "--sigma-mm", "0.1,0.1,1"], "needs --pose-of world-in-tip"),
        (["fit", "{urdf}", "{camera}", "--sigma-mm", "0.1,1"], "or three (x, y, z of the camera"),
        (["fit", "{urdf}", "{camera}", "--sigma-mm", "0.1,0,1"], "positive std (mm) or three"),
        (["fit", "{urdf}", "{camera}", "--sigma-mm", "a,b,c"], "is not a number"),
        (["fit", "{urdf}", "{points}", "--pose-of", "world-in-tip"], "needs full poses"),
        (["check", "{urdf}", "{points}", "--pose-of", "world-in-tip"], "needs full poses"),
        (["fit", "{urdf}", "{camera}", "--pose-of", "marker"], "invalid choice"),
        (["simulate", "{urdf}", "-o", "{out}", "--noise-mm", "1,1,2"], "needs --kind camera"),
        (
            ["simulate", "{urdf}", "-o", "{out}", "--kind", "camera", "--targets", "2"],
            "drop --targets",
        ),
        (
            ["simulate", "{urdf}", "-o", "{out}", "--kind", "camera", "--per-joint", "3"],
            "--per-joint",
        ),
        (["simulate", "{urdf}", "-o", "{out}", "--kind", "camera", "--poses", "{urdf}"], "--poses"),
        (
            ["simulate", "{urdf}", "-o", "{out}", "--kind", "camera", "--position-only"],
            "drop --position-only",
        ),
        (
            ["fit", "{urdf}", "{camera}", "--pose-of", "world-in-tip", "--model", "full"],
            "to estimate the camera x position noise",
        ),
        (
            ["simulate", "{urdf}", "-o", "{out}", "--kind", "camera", "--near-m", "2"],
            "below --far-m",
        ),
        (
            ["simulate", "{urdf}", "-o", "{out}", "--kind", "camera", "--fov-deg", "1e-6"],
            "see the marker",
        ),
    ],
)
def test_camera_errors_are_one_line_exit_2(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch, argv, message
) -> None:
    monkeypatch.chdir(tmp_path)  # fit's default output folder
    monkeypatch.setattr(
        "urdfcal.simulate.camera.MAX_DRAWS", 40_000
    )  # a view nothing fills: fail fast
    urdf = str(ROBOTS["puma560"][0])
    files = {"urdf": urdf, "out": str(tmp_path / "o.csv")}
    if any("{camera}" in a or "{tracker}" in a for a in argv):
        files["camera"] = str(_simulate(tmp_path, "puma560", "--random", "7", "--test", "0"))
        files["tracker"] = files["camera"]
    if any("{points}" in a for a in argv):
        files["points"] = str(tmp_path / "p.csv")
        assert main(["simulate", urdf, "-o", files["points"], "--position-only"]) == 0
    capsys.readouterr()
    status = main([a.format(**files) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / "puma560_calibrated.urdf").exists()


def test_closed_form_runs_on_inverted_world_in_tip_poses(tmp_path: Path) -> None:
    """Tracker protocol rows (per-joint groups) written as world-in-tip: the closed form
    starts the fit on the inverted poses, and the noise-free robot is recovered."""
    path = ROBOTS["puma560"][0]
    tracker, truth = tmp_path / "tracker.csv", tmp_path / "true.urdf"
    argv = ["simulate", str(path), "-o", str(tracker), "--true-urdf", str(truth), "--test", "10"]
    assert main(argv) == 0
    chain = load_chain(path)
    rows, _ = read_measurements(tracker, chain.joints)
    camera = tmp_path / "cam.csv"
    camera.write_text(write_measurements(camera, replace(rows, pose_of="world-in-tip")))
    report, urdf = _fit(tmp_path, "puma560", camera, "--method", "auto")
    assert report["method"]["path"] == "closed-form+refine"
    assert "closed form (Shih, Hung & Lin 1995)" in report["method"]["reason"]
    test = rows.test
    fitted = np.array(report["world_T_base"]) @ load_chain(urdf).fk(test.q)
    fitted = fitted @ np.array(report["tip_T_measured"])
    assert np.max(np.abs(fitted - test.poses)) < 1e-9


def test_camera_rows_take_the_blocked_path_alike(monkeypatch) -> None:
    """Large problems (blocks of rows, normal equations) give the whole-Jacobian result
    with the four camera noise groups (robust weights: each group's residuals kept)."""
    from urdfcal.identify import least_squares as ls
    from urdfcal.identify import normal_equations as ne
    from urdfcal.identify.register import nominal_with_base as _nominal_with_base
    from urdfcal.simulate.camera import add_camera_noise

    rng = np.random.default_rng(5)
    chain = load_chain(ROBOTS["puma560"][0])
    truth = perturb_robot(chain, rng)
    q = random_configs(chain, 200, rng)
    seen = invert_transforms(truth.world_T_base @ truth.chain.fk(q))
    noisy = invert_transforms(add_camera_noise(seen, rng, (0.05, 0.05, 0.5), 0.02))
    data = Measurements.of_rows(chain.joints, q, poses=noisy, pose_of="world-in-tip")
    start, _ = _nominal_with_base(CpcModel.from_chain(chain), data)
    monkeypatch.setattr(ls, "LARGE_PROBLEM", 10**15)
    whole = ls.refine(start, data, loss="huber")
    monkeypatch.setattr(ls, "LARGE_PROBLEM", 0)
    monkeypatch.setattr(ne, "BLOCK_ROWS", 48)
    blocked = ls.refine(start, data, loss="huber")
    assert whole.converged and blocked.converged
    assert blocked.iterations <= 40  # no line search stalled at the cost's round-off
    np.testing.assert_allclose(blocked.sigma, whole.sigma, rtol=1e-9)
    np.testing.assert_allclose(blocked.covariance, whole.covariance, rtol=1e-7, atol=1e-20)
    links = [np.stack(m.links) for m in (whole.model, blocked.model)]
    np.testing.assert_allclose(links[0], links[1], rtol=0, atol=1e-10)
    assert whole.sigma_mm_camera[2] > 5 * whole.sigma_mm_camera[0]


def test_exact_orientations_do_not_outweigh_the_camera_positions() -> None:
    """As for tracker poses, an estimated std is at least SIGMA_RATIO_FLOOR of the other
    kind's: exact orientations get 1e-3 (rad per m) of the largest camera axis std."""
    from urdfcal.identify.least_squares import refine
    from urdfcal.identify.noise import SIGMA_RATIO_FLOOR
    from urdfcal.identify.register import nominal_with_base as _nominal_with_base
    from urdfcal.simulate.camera import add_camera_noise

    rng = np.random.default_rng(2)
    chain = load_chain(ROBOTS["puma560"][0])
    truth = perturb_robot(chain, rng)
    q = random_configs(chain, 60, rng)
    seen = invert_transforms(truth.world_T_base @ truth.chain.fk(q))
    noisy = invert_transforms(add_camera_noise(seen, rng, (0.1, 0.1, 1.0), 0.0))
    data = Measurements.of_rows(chain.joints, q, poses=noisy, pose_of="world-in-tip")
    start, _ = _nominal_with_base(CpcModel.from_chain(chain), data)
    result = refine(start, data)
    assert result.sigma[3] == pytest.approx(SIGMA_RATIO_FLOOR * max(result.sigma[:3]))
    assert result.rank == result.n_parameters and result.sigma_mm_camera[2] > 0.5
