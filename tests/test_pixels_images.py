"""From camera images to a calibrated camera mount, through the commands the README shows
(issue 21): rendered images of an eye-in-hand PUMA 560 -> ``urdfcal extract IMAGES_DIR
--joints joints.csv --board SPEC`` -> ``urdfcal fit corners.csv --camera-on tip
--intrinsics camera.yaml``; the report's mount matches the rendered one, and ``urdfcal
check`` with the report reproduces the fit's reprojection."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")  # the camera extra: pip install urdfcal[camera]

from scipy.spatial.transform import Rotation  # noqa: E402

from urdfcal import load_robot, read_measurements  # noqa: E402
from urdfcal.cli import main  # noqa: E402
from urdfcal.data.boards import parse_board  # noqa: E402
from urdfcal.data.intrinsics import camera_info_yaml  # noqa: E402
from urdfcal.model.pinhole import CameraIntrinsics  # noqa: E402
from urdfcal.model.spatial import transforms_from  # noqa: E402
from urdfcal.pixel_calibration import check_pixel_data  # noqa: E402
from urdfcal.robot.chain import load_chain  # noqa: E402
from urdfcal.simulate import board_views  # noqa: E402
from urdfcal.simulate.render import Camera, Look, render  # noqa: E402

PUMA = Path(__file__).resolve().parents[1] / "sample_robots" / "puma560.urdf"
SPEC = "charuco:7x5:0.04:0.03:DICT_5X5_100"
VALUES = np.array([600.0, 598.0, 321.3, 238.1, -0.12, 0.03, 0.0008, -0.0005, 0.0])
CAMERA = Camera(
    np.array([[VALUES[0], 0, VALUES[2]], [0, VALUES[1], VALUES[3]], [0, 0, 1.0]]),
    VALUES[4:],
    (640, 480),
)
HOME = np.array([0.3, 1.2, -1.6, 0.4, 0.8, 0.2])  # rad: the tool looks at the board
VIEWS, TEST = 16, 4
#: The mount recovered within (mm, deg), the held-out reprojection RMS below (px): the true
#: robot is its URDF, so the mount is determined in the URDF's own frames, up to the
#: detection noise (about 0.05 px RMS at 2 grey levels of noise).
MOUNT_MM, MOUNT_DEG, HELD_OUT_PX = 0.3, 0.05, 0.1


def run(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def write_session(folder: Path, rng: np.random.Generator) -> np.ndarray:
    """Images of a board seen from the tip (VIEWS, the last TEST held out) and their joints
    CSV in ``folder``; the true tip_T_camera (4, 4)."""
    chain, board = load_chain(PUMA, tip="tool0"), parse_board(SPEC)
    mount = transforms_from(np.eye(3), [0.0, 0.05, 0.03]) @ board_views.random_turn(rng, 5.0)
    base_T_board = board_views.board_ahead(chain.fk(HOME[None])[0] @ mount, board, 0.5)
    draws = HOME + rng.uniform(-0.5, 0.5, (40 * VIEWS, 6))
    T = board_views.camera_T_board_eye_in_hand(chain, draws, mount, base_T_board)
    seen = board_views.whole_board_in_view(board, T, CAMERA)
    q, T = draws[seen][:VIEWS], T[seen][:VIEWS]
    (folder / "images").mkdir()
    lines = ["image," + ",".join(chain.names) + ",split"]
    for k in range(VIEWS):
        look = Look(rng.uniform(0.2, 0.6), rng.uniform(0.7, 1.0), rng.uniform(0, 20), 2.0)
        cv2.imwrite(
            str(folder / "images" / f"img_{k:02d}.png"), render(board, T[k], CAMERA, look, rng=rng)
        )
        split = "test" if k >= VIEWS - TEST else "train"
        lines.append(f"img_{k:02d}.png," + ",".join(map(repr, q[k].tolist())) + f",{split}")
    (folder / "joints.csv").write_text("\n".join(lines) + "\n")
    (folder / "camera.yaml").write_text(camera_info_yaml(CameraIntrinsics(640, 480, VALUES)))
    return mount


def test_rendered_images_extract_and_fit_recover_the_camera_mount(tmp_path):
    mount = write_session(tmp_path, np.random.default_rng(5))
    corners, report = tmp_path / "corners.csv", tmp_path / "report.json"
    code, out, err = run(
        "extract", PUMA, tmp_path / "images", "--joints", tmp_path / "joints.csv",
        "--board", SPEC, "-o", corners, "--tip", "tool0",
    )  # fmt: skip
    assert code == 0, err
    assert f"from {VIEWS} of {VIEWS} images" in out
    code, out, err = run(
        "fit", PUMA, corners, "-o", tmp_path / "cal.urdf", "--report", report, "--tip", "tool0",
        "--camera-on", "tip", "--intrinsics", tmp_path / "camera.yaml",
    )  # fmt: skip
    assert code == 0, err
    fitted = json.loads(report.read_text())
    estimate = np.array(fitted["frames"]["tip_T_camera"])
    error_mm = 1000 * np.linalg.norm(estimate[:3, 3] - mount[:3, 3])
    turn = Rotation.from_matrix(estimate[:3, :3].T @ mount[:3, :3]).magnitude()
    assert error_mm < MOUNT_MM and np.degrees(turn) < MOUNT_DEG, (error_mm, np.degrees(turn))
    held_out = fitted["reprojection"]["calibrated"]["test"]
    assert len(held_out["per_image"]) == TEST and held_out["rms_px"] < HELD_OUT_PX
    check_scores_the_fit(tmp_path, corners, report, fitted)


def check_scores_the_fit(folder: Path, corners: Path, report: Path, fitted: dict) -> None:
    """``check`` of the calibrated URDF with the fit's report gives the fit's reprojection
    (per split and per image); bad uses are one-line errors."""
    robot = load_robot(folder / "cal.urdf", tip="tool0")
    result = check_pixel_data(robot, read_measurements(corners, robot), report)
    summary = result.summary()
    for split in ("train", "test"):
        theirs = fitted["reprojection"]["calibrated"][split]
        assert summary[split]["rms_px"] == pytest.approx(theirs["rms_px"], rel=1e-9, abs=1e-12)
        mine = result.per_image[np.asarray(result.data.split) == split]
        assert mine == pytest.approx([i["rms_px"] for i in theirs["per_image"]], rel=1e-9)
    assert summary["all"]["images"] == VIEWS and summary["test"]["images"] == TEST
    argv = ["check", folder / "cal.urdf", corners, "--tip", "tool0"]
    code, out, err = run(*argv, "--world-T-base", report, "--split", "test")
    assert code == 0, err
    assert f"test  {summary['test']['rms_px']:.4g} over {TEST} images" in out
    assert out.count("(test, ") == TEST and "(train, " not in out
    code, _, err = run(*argv)
    assert code == 2 and "needs --world-T-base REPORT" in err and len(err.splitlines()) == 1
    other = folder / "other.json"
    other.write_text(json.dumps({**fitted, "kind": "pose"}))
    code, _, err = run(*argv, "--world-T-base", other)
    assert code == 2 and "not the report of `urdfcal fit` on a corners CSV" in err
