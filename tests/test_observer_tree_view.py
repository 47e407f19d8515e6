"""``simulate --observer LINK --tip A --tip B``: every row of tip k (train and test) is a
configuration in which the observer sees tip k, checked independently by yourdfpy's FK of
the true URDF; a view nothing fills is one line, exit 2, nothing written."""

from __future__ import annotations

import io

import numpy as np
import pytest
import yourdfpy

import urdfcal
from urdfcal.cli import main
from urdfcal.errors import MeasurementError

URDF = "tests/fixtures/dual_arm_head.urdf"
OBSERVER = "head_camera_optical_frame"
TIPS = ("left_target", "right_target")
ARGV = ["--observer", OBSERVER, "--tip", TIPS[0], "--tip", TIPS[1]]


def _observer_T_tips(text: bytes, names, q: np.ndarray, tips: np.ndarray) -> np.ndarray:
    """(N, 4, 4) each row's tip (index into TIPS) in the observer frame, by yourdfpy's FK."""
    urdf = yourdfpy.URDF.load(io.BytesIO(text), build_scene_graph=True, load_meshes=False)
    out = []
    for row, k in zip(q, tips, strict=True):
        urdf.update_cfg(dict(zip(names, row, strict=True)))
        out.append(urdf.get_transform(TIPS[k], OBSERVER))
    return np.array(out)


def _assert_in_view(T: np.ndarray, fov_deg: float, near_m: float, far_m: float) -> None:
    """The documented view: the tip origin within fov_deg of the observer's +z, near_m to
    far_m away, the tip's +z within 60 deg of the direction to the observer."""
    p = T[:, :3, 3]
    d = np.linalg.norm(p, axis=1)
    off_axis = np.degrees(np.arccos(np.clip(p[:, 2] / d, -1.0, 1.0)))
    facing = np.degrees(np.arccos(np.clip(-np.einsum("ni,ni->n", T[:, :3, 2], p) / d, -1, 1)))
    assert np.all(off_axis <= fov_deg + 1e-9), off_axis.max()
    assert np.all((d >= near_m - 1e-12) & (d <= far_m + 1e-12)), (d.min(), d.max())
    assert np.all(facing <= 60.0 + 1e-9), facing.max()


def test_library_rows_are_in_the_default_view():
    tree = urdfcal.load_tree_robot(URDF, None, TIPS, observer=OBSERVER)
    sim = urdfcal.simulate_tree(tree, rows=16, test=6, seed=4, position_only=True)
    data = sim.measured.data
    assert not np.isnan(data.q).any() and set(sim.measured.tip) == {0, 1}
    T = _observer_T_tips(sim.truth.text, tree.joint_names, data.q, sim.measured.tip)
    _assert_in_view(T, 30.0, 0.2, 1.0)  # simulate --observer's defaults
    assert sim.summary().endswith(f"in view of {OBSERVER}")
    world = urdfcal.load_tree_robot(
        "tests/fixtures/dual_arm.urdf", None, ("left_tool", "right_tool")
    )
    with pytest.raises(MeasurementError, match="fov_deg is for an observer tree"):
        urdfcal.simulate_tree(world, rows=4, test=0, fov_deg=20.0)


def test_cli_rows_train_and_test_are_in_the_given_view(tmp_path, capsys):
    out, true = tmp_path / "rows.csv", tmp_path / "true.urdf"
    view = ["--fov-deg", "40", "--near-m", "0.3", "--far-m", "0.9"]
    noise_free = ["--noise-mm", "0", "--noise-deg", "0"]
    simulate = ["simulate", URDF, "-o", str(out), *ARGV, "--random", "20", "--test", "10"]
    assert main([*simulate, *view, *noise_free, "--true-urdf", str(true), "--seed", "1"]) == 0
    printed = capsys.readouterr().out
    assert f"(20 train + 10 test rows, split between {', '.join(TIPS)}, in view of" in printed
    head = [line for line in out.read_text().splitlines() if line.startswith("#")]
    assert "20 random poses in view split between the tips" in head[0]
    assert head[1] == (
        "# view: within 40 deg of the optical axis (+z), 0.3 to 0.9 m, each target's +z "
        "facing the camera within 60 deg"
    )
    tree = urdfcal.load_tree_robot(URDF, None, TIPS, observer=OBSERVER)
    measured = urdfcal.read_tree_measurements(out, tree)
    data = measured.data
    assert sorted(data.split) == ["test"] * 10 + ["train"] * 20
    T = _observer_T_tips(true.read_bytes(), tree.joint_names, data.q, measured.tip)
    _assert_in_view(T, 40.0, 0.3, 0.9)
    assert np.max(np.abs(T - data.poses)) < 1e-9  # noise free: the rows are these poses


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--fov-deg", "1e-6", *ARGV], "random configurations see tip 'left_target'"),
        (["--near-m", "2", *ARGV], "--near-m 2 must be below --far-m 1"),
        (["--fov-deg", "20", "--tip", TIPS[0], "--tip", TIPS[1]], "--fov-deg is for --observer"),
    ],
)
def test_a_view_nothing_fills_is_one_line(tmp_path, capsys, monkeypatch, extra, message):
    monkeypatch.setattr("urdfcal.simulate.camera.MAX_DRAWS", 40_000)  # fail fast
    out, true = tmp_path / "rows.csv", tmp_path / "true.urdf"
    assert main(["simulate", URDF, "-o", str(out), "--true-urdf", str(true), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not out.exists() and not true.exists()
