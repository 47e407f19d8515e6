"""The pixel kind end to end through the library API: simulate a corners CSV, read it,
fit, write the URDF, report and CameraInfo (issue 21)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import urdfcal
from urdfcal.data.intrinsics import read_intrinsics
from urdfcal.errors import MeasurementError, OutputError
from urdfcal.model.cpc import CpcModel, urdf_from_cpc
from urdfcal.model.pinhole import CameraIntrinsics
from urdfcal.model.spatial import invert_transforms
from urdfcal.pixel_calibration import PixelOptions, fit_pixel_data
from urdfcal.pixel_simulation import PixelSimulationOptions, simulate_pixel_data
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import random_configs

pytest.importorskip("cv2")

ROBOTS = Path(__file__).resolve().parent.parent / "sample_robots"


@pytest.fixture(scope="module")
def robot():
    return urdfcal.load_robot(ROBOTS / "puma560.urdf")


def _written(robot, tmp_path, camera_on: str, noise_px: float = 0.0, images: int = 16):
    options = PixelSimulationOptions(
        seed=4, images=images, test=5, noise_px=noise_px, camera_on=camera_on, offset_mm=1.0
    )
    sim = simulate_pixel_data(robot, options)
    csv, info = tmp_path / "corners.csv", tmp_path / "true_camera.yaml"
    sim.write(csv, true_urdf=tmp_path / "true.urdf", camera_info=info)
    return sim, urdfcal.read_measurements(csv, robot), info


def _true_model(sim) -> CpcModel:
    """The true world_T_measured model (board or camera frame world, measured frame)."""
    model = CpcModel.from_chain(sim.truth.chain, world_T_base=invert_transforms(sim.frames.fixed))
    links = model.links.copy()
    links[-1] = links[-1] @ sim.frames.mount
    return replace(model, links=links, tip_on_last_joint=False)


@pytest.mark.parametrize("camera_on", ["tip", "world"])
def test_noise_free_fit_writes_the_true_robot(robot, tmp_path, camera_on):
    sim, data, info = _written(robot, tmp_path, camera_on)
    assert data.kind == "pixels" and len(data.train.images) == 16
    cal = fit_pixel_data(robot, data, PixelOptions(camera_on=camera_on, intrinsics=str(info)))
    out = tmp_path / "out"
    out.mkdir()
    paths = cal.write(out / "cal.urdf", report=out / "r.json", camera_info=out / "cam.yaml")
    assert len(paths) == 3
    # the written URDF, with the report's frames, predicts the true camera-board poses
    report = json.loads((out / "r.json").read_text())
    written = load_chain(out / "cal.urdf")
    world_T_base = np.array(report["frames"]["world_T_base"])
    tip_T_measured = np.array(report["frames"]["tip_T_measured"])
    q = random_configs(robot.chain, 40, np.random.default_rng(0))
    got = world_T_base @ written.fk(q) @ tip_T_measured
    want = _true_model(sim).fk(q)
    assert np.max(np.abs(got - want)) < 1e-9
    # the mount and the fixed frame are the truth's as the URDF closest to nominal holds it
    # (that choice of the gauges is an optimisation of its own, to about 1e-9)
    truth = urdf_from_cpc(_true_model(sim), robot.chain, measured_frame=True)
    assert np.max(np.abs(tip_T_measured - truth.tip_T_measured)) < 1e-8
    assert np.max(np.abs(world_T_base - truth.world_T_base)) < 1e-8
    assert report["reprojection"]["calibrated"]["test"]["rms_px"] < 1e-9
    assert report["reprojection"]["nominal"]["test"]["rms_px"] > 0.1
    assert np.array_equal(read_intrinsics(out / "cam.yaml").values, cal.intrinsics.values)
    assert report["export_check"]["max_position_mm"] < 1e-6


def test_fitted_intrinsics_with_stds(robot, tmp_path):
    sim, data, _ = _written(robot, tmp_path, "tip", noise_px=0.3, images=30)
    cal = fit_pixel_data(robot, data, PixelOptions())  # intrinsics from calibrateCamera
    intrinsics = cal.report["intrinsics"]
    assert intrinsics["fitted"]
    true = sim.frames.intrinsics.values
    for k, name in enumerate(("fx", "fy", "cx", "cy")):
        entry = intrinsics[name]
        assert 0.0 < entry["std"] < 5.0
        assert abs(entry["value"] - true[k]) < 5.0 * entry["std"]
    test = cal.report["reprojection"]["calibrated"]["test"]
    assert test["rms_px"] < 1.2 * 0.3
    assert len(test["per_image"]) == 5
    assert "intrinsics (fitted)" in urdfcal.pixel_calibration.format_pixel_summary(cal.report)


def test_bad_options_and_inputs(robot, tmp_path):
    _, data, info = _written(robot, tmp_path, "tip")
    other = tmp_path / "other.yaml"
    other.write_text(
        info.read_text().replace("image_width: 640", "image_width: 1280"), encoding="utf-8"
    )
    with pytest.raises(MeasurementError, match="for 1280x480 images"):
        fit_pixel_data(robot, data, PixelOptions(intrinsics=str(other)))
    with pytest.raises(MeasurementError, match="--camera-on 'hand'"):
        fit_pixel_data(robot, data, PixelOptions(camera_on="hand"))
    few = data.select(np.arange(len(data.images)) < 2)
    with pytest.raises(MeasurementError, match="2 train images"):
        fit_pixel_data(robot, few, PixelOptions(intrinsics=str(info)))
    given = CameraIntrinsics(640, 480, read_intrinsics(info).values)
    cal = fit_pixel_data(robot, data, PixelOptions(intrinsics=given))
    (tmp_path / "exists.urdf").write_text("x")
    with pytest.raises(OutputError, match="exists"):
        cal.write(tmp_path / "new.urdf", report=tmp_path / "exists.urdf")
    assert not (tmp_path / "new.urdf").exists()  # nothing written


def test_scara_with_its_parallel_axes_and_prismatic_joint(tmp_path):
    """All axes parallel: the nominal pass's base and mount share a slide (kept at its
    start); the complete set is determined and recovers the truth."""
    robot = urdfcal.load_robot(ROBOTS / "scara.urdf")
    options = PixelSimulationOptions(images=12, test=4, noise_px=0.0, offset_mm=1.0)
    sim = simulate_pixel_data(robot, options)
    cal = fit_pixel_data(robot, sim.data, PixelOptions(intrinsics=sim.frames.intrinsics))
    assert cal.fit.calibrated.rank == cal.fit.calibrated.size == 20
    assert cal.report["reprojection"]["calibrated"]["test"]["rms_px"] < 1e-9


def test_urdfcal_fit_fits_pixels_and_fit_chain_points_to_it(robot, tmp_path):
    _, data, info = _written(robot, tmp_path, "tip", images=8)
    options = PixelOptions(camera_on="tip", intrinsics=str(info))
    cal = urdfcal.fit(robot, data, options)
    assert cal.urdf_text == fit_pixel_data(robot, data, options).urdf_text
    with pytest.raises(MeasurementError, match="fitted with urdfcal.PixelOptions"):
        urdfcal.fit(robot, data, urdfcal.FitOptions())
    with pytest.raises(MeasurementError, match="fitted by urdfcal.fit_pixel_data"):
        urdfcal.api.fit_chain(robot, data)
