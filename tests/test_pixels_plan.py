"""``plan --kind pixels`` as a library call: D-optimal views where the whole board is in
view (issue 21)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import urdfcal
from urdfcal.data.joint_table import read_configurations
from urdfcal.errors import ReportError
from urdfcal.model.board import parse_board
from urdfcal.pixel_planning import PixelPlanOptions, plan_pixel_views
from urdfcal.simulate.pixels import DEFAULT_INTRINSICS, BoardView, camera_T_board_of

ROBOTS = Path(__file__).resolve().parent.parent / "sample_robots"
FRAMES = {  # a camera 100 mm off the flange, looking along it; a board 0.6 m ahead at home
    "tip_T_camera": [[1, 0, 0, 0], [0, 1, 0, 0.05], [0, 0, 1, 0.1], [0, 0, 0, 1]],
}


@pytest.fixture(scope="module")
def robot():
    return urdfcal.load_robot(ROBOTS / "puma560.urdf")


def _frames(robot, tmp_path) -> Path:
    home = np.zeros((1, robot.chain.n))
    mount = np.array(FRAMES["tip_T_camera"], dtype=float)
    board = parse_board(PixelPlanOptions(frames="").board)
    ahead = np.eye(4)
    ahead[:3, 3] = np.array([0.0, 0.0, 0.6]) - board.centre
    base_T_board = robot.fk(home)[0] @ mount @ ahead
    path = tmp_path / "frames.json"
    path.write_text(json.dumps({"frames": {**FRAMES, "base_T_board": base_T_board.tolist()}}))
    return path


def test_planned_views_see_the_board_and_beat_random_ones(robot, tmp_path):
    frames = _frames(robot, tmp_path)
    options = PixelPlanOptions(frames=str(frames), views=12, candidates=200)
    planned = plan_pixel_views(robot, options)
    assert planned.plan.q.shape == (12, 6)
    assert planned.plan.parameters == 39
    assert planned.plan.log_det > planned.plan.random_log_det
    value = json.loads(frames.read_text())["frames"]
    poses = camera_T_board_of(
        robot.fk(planned.plan.q),
        np.array(value["tip_T_camera"]),
        np.array(value["base_T_board"]),
        "tip",
    )
    assert BoardView().sees(poses, parse_board(options.board), DEFAULT_INTRINSICS).all()
    out = tmp_path / "views.csv"
    planned.write(out)
    assert np.array_equal(read_configurations(out, robot.chain.joints), planned.plan.q)
    assert "--kind pixels" in out.read_text().splitlines()[0]


def test_frames_file_errors(robot, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"tip_T_camera": FRAMES["tip_T_camera"]}))
    with pytest.raises(ReportError, match="needs tip_T_camera and base_T_board"):
        plan_pixel_views(robot, PixelPlanOptions(frames=str(bad)))
    with pytest.raises(ReportError, match="needs tip_T_board and base_T_camera"):
        plan_pixel_views(robot, PixelPlanOptions(frames=str(bad), camera_on="world"))
