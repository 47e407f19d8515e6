"""The pixel kind's pieces: the pinhole model against OpenCV, intrinsics files, board
specs and the corners CSV (issue 21)."""

from __future__ import annotations

import numpy as np
import pytest

from urdfcal.data.corners import corners_csv
from urdfcal.data.intrinsics import camera_info_yaml, check_resolution, read_intrinsics
from urdfcal.errors import MeasurementError
from urdfcal.model.board import parse_board
from urdfcal.model.pinhole import CameraIntrinsics, project

cv2 = pytest.importorskip("cv2")

SIZE = "image_width: 640\nimage_height: 480\n"
VALUES = np.array([612.5, 598.25, 330.1, 241.7, -0.21, 0.13, 0.0021, -0.0013, -0.04])


def _points(count: int = 200, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    P = rng.uniform([-0.4, -0.3, 0.3], [0.4, 0.3, 1.2], size=(count, 3))
    return P


def test_projection_matches_opencv():
    P = _points()
    K = CameraIntrinsics.from_matrix(640, 480, np.eye(3), np.zeros(5)).with_values(VALUES)
    ours = project(P, VALUES).uv
    theirs, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K.matrix, K.distortion)
    assert np.max(np.abs(ours - theirs.reshape(-1, 2))) < 1e-9


def test_projection_jacobians_match_central_differences():
    P = _points(50, 1)
    result = project(P, VALUES, jacobians=True)
    h = 1e-6
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        numeric = (project(P + step, VALUES).uv - project(P - step, VALUES).uv) / (2 * h)
        assert np.max(np.abs(numeric - result.d_point[:, :, k])) < 1e-4  # px/m of ~1e3
    for k in range(9):
        step = np.zeros(9)
        step[k] = h * max(1.0, abs(VALUES[k]))
        numeric = (project(P, VALUES + step).uv - project(P, VALUES - step).uv) / (2 * step[k])
        assert np.max(np.abs(numeric - result.d_intrinsics[:, :, k])) < 1e-5 * max(
            1.0, np.max(np.abs(numeric))
        )


def test_points_behind_the_camera_are_nan():
    uv = project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0]]), VALUES).uv
    assert np.all(np.isnan(uv))


def test_camera_info_round_trip(tmp_path):
    intrinsics = CameraIntrinsics(1280, 720, VALUES)
    path = tmp_path / "camera.yaml"
    path.write_text(camera_info_yaml(intrinsics))
    back = read_intrinsics(path)
    assert (back.width, back.height) == (1280, 720)
    assert np.array_equal(back.values, VALUES)


def test_opencv_filestorage_yaml_is_read(tmp_path):
    path = tmp_path / "calib.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", CameraIntrinsics(640, 480, VALUES).matrix)
    fs.write("distortion_coefficients", VALUES[4:].reshape(1, 5))
    fs.release()
    text = path.read_text()
    assert text.startswith("%YAML") and "!!opencv-matrix" in text  # OpenCV 5: %YAML 1.2
    old = tmp_path / "old.yml"  # OpenCV 3 and 4 write %YAML:1.0, which PyYAML refuses
    old.write_text("%YAML:1.0\n" + text.split("\n", 1)[1])
    for written in (path, old):
        assert np.allclose(read_intrinsics(written).values, VALUES, rtol=1e-15, atol=0)


@pytest.mark.parametrize(
    "text, message",
    [
        ("image_width: 640\n", "image_height must be a positive integer"),
        ("- 1\n- 2\n", "expected a CameraInfo or OpenCV YAML mapping"),
        ("a: [\n", "not a YAML intrinsics file"),
        ("!!python/object/apply:os.system ['true']\n", "not a YAML intrinsics file"),
        (SIZE + "image_width: 641\n", r"not a YAML intrinsics file \(duplicate key 'image_width'"),
        (f"image_width: {'9' * 5000}\n", "not a YAML intrinsics file .*integer of 5000 digits"),
        ("a: " + "[" * 5000 + "]" * 5000 + "\n", "not a YAML intrinsics file|nested too deeply"),
        (
            SIZE + "camera_matrix: {data: [1, 0, 1, 0, 1, 1, 0, 0]}\n",
            "must hold 9 finite numbers",
        ),
        (
            SIZE + "camera_matrix: {data: [1, 0, 1, 0, 1, 1, 0, 0, 1]}\n"
            "distortion_model: equidistant\ndistortion_coefficients: {data: [0, 0, 0, 0]}\n",
            "distortion_model 'equidistant' is not supported",
        ),
        (
            SIZE + "camera_matrix: {data: [1, 0, 1, 0, 1, 1, 0, 0, 1]}\n"
            "distortion_coefficients: {data: [.inf, 0, 0, 0]}\n",
            "distortion_coefficients.data must hold only finite numbers",
        ),
    ],
)
def test_bad_intrinsics_files(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(MeasurementError, match=message):
        read_intrinsics(path)


def test_yaml_1_2_numbers_are_numbers(tmp_path):
    """1e-05 without a dot (yaml-cpp, i.e. ROS 2's camera_calibration_parsers, writes so) is
    a number, not text as YAML 1.1 would have it; ints stay ints."""
    path = tmp_path / "camera.yaml"
    path.write_text(
        SIZE + "camera_matrix: {data: [6e2, 0, 3.195e+2, 0, 600, 239.5, 0, 0, 1]}\n"
        "distortion_coefficients: {data: [-1e-1, 2E-2, 1e-05, -5e-4, 0]}\n"
    )
    intrinsics = read_intrinsics(path)
    assert intrinsics.values.tolist() == [600, 600, 319.5, 239.5, -0.1, 0.02, 1e-05, -5e-4, 0]
    assert isinstance(intrinsics.width, int)


def test_intrinsics_of_another_resolution_are_an_error():
    with pytest.raises(MeasurementError, match="for 640x480 images, corners.csv has 1280x720"):
        check_resolution(CameraIntrinsics(640, 480, VALUES), (1280, 720), "corners.csv")


def test_board_corners_match_opencv():
    board = parse_board("charuco:7x5:0.04:0.03:DICT_5X5_100")
    theirs = cv2.aruco.CharucoBoard(
        (7, 5), 0.04, 0.03, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_100)
    )
    assert np.allclose(board.points, theirs.getChessboardCorners(), atol=1e-7)
    grid = parse_board("arucogrid:3x2:0.05:0.01:DICT_4X4_50")
    ours = cv2.aruco.GridBoard(
        (3, 2), 0.05, 0.01, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    )
    assert np.allclose(grid.points, np.concatenate(ours.getObjPoints()), atol=1e-7)
    assert len(parse_board("checkerboard:9x6:0.025").ids) == 54
    assert len(parse_board("aruco:7:0.1:DICT_APRILTAG_36h11").ids) == 4
    for bad in ("charuco:7x5:0.04", "hexboard:3x3:0.1", "charuco:7x5:0.03:0.04:DICT_5X5_100"):
        with pytest.raises(MeasurementError, match="board spec|smaller than its square"):
            parse_board(bad)


# --- the corners CSV -------------------------------------------------------------------

HEADER = (
    "# board: checkerboard:3x2:0.05\n# image_size: 640,480\n"
    "image,j1,j2,corner,u,v,board_x,board_y,board_z,split\n"
)


class _Joint:
    def __init__(self, name: str) -> None:
        self.name, self.type, self.lower, self.upper = name, "revolute", -3.0, 3.0


def _read(tmp_path, text: str):
    from urdfcal.data.reader import read_measurements

    path = tmp_path / "corners.csv"
    path.write_text(text)
    return read_measurements(path, [_Joint("j1"), _Joint("j2")])[0]


def test_corners_csv_round_trip(tmp_path):
    rows = "".join(
        f"img{k}.png,{0.1 * k},{-0.2 * k},{c},{100.5 + c},{200.25 + k},{0.05 * c},0,0,"
        f"{'test' if k == 2 else 'train'}\n"
        for k in range(3)
        for c in range(3)
    )
    data = _read(tmp_path, HEADER + rows)
    assert data.kind == "pixels" and data.image_size == (640, 480)
    assert data.images == ("img0.png", "img1.png", "img2.png")
    assert data.q.shape == (3, 2) and len(data.uv) == 9
    assert list(data.split) == ["train", "train", "test"]
    assert len(data.train.images) == 2 and np.array_equal(data.test.image, [0, 0, 0])
    again = _read(tmp_path, corners_csv(data))
    for name in ("q", "image", "corner", "uv", "board_points", "split"):
        assert np.array_equal(getattr(again, name), getattr(data, name))


@pytest.mark.parametrize(
    "rows, message",
    [
        ("a.png,0,0,0,1,1,0,0,0,train\na.png,0.1,0,1,1,1,0,0,0,train\n", "different joint values"),
        ("a.png,0,0,0,1,1,0,0,0,train\na.png,0,0,1,1,1,0,0,0,test\n", "different split"),
        ("a.png,0,0,0,1,1,0,0,0,train\na.png,0,0,0,2,2,0,0,0,train\n", "more than once"),
        ("a.png,0,0,0.5,1,1,0,0,0,train\na.png,0,0,1,1,1,0,0,0,train\n", "not a corner id"),
        ("a.png,0,0,0,x,1,0,0,0,train\na.png,0,0,1,1,1,0,0,0,train\n", "'u' is not a finite"),
        (",0,0,0,1,1,0,0,0,train\na.png,0,0,1,1,1,0,0,0,train\n", "'image' is empty"),
    ],
)
def test_bad_corners_csv(tmp_path, rows, message):
    with pytest.raises(MeasurementError, match=message):
        _read(tmp_path, HEADER + rows)


def test_corners_csv_needs_its_image_size(tmp_path):
    text = HEADER.replace("# image_size: 640,480\n", "") + "a.png,0,0,0,1,1,0,0,0,train\n" * 2
    with pytest.raises(MeasurementError, match="no '# image_size"):
        _read(tmp_path, text.replace("0,0,0,1,1", "0,0,1,1,1", 1))


def test_corners_csv_refuses_other_kinds_options(tmp_path):
    from urdfcal.data.reader import read_measurements

    path = tmp_path / "corners.csv"
    path.write_text(HEADER + "a.png,0,0,0,1,1,0,0,0,train\na.png,0,0,1,1,1,0,0,0,train\n")
    joints = [_Joint("j1"), _Joint("j2")]
    with pytest.raises(MeasurementError, match="--pose-of is not for a corners CSV"):
        read_measurements(path, joints, pose_of="world-in-tip")
    with pytest.raises(MeasurementError, match="--group-column is not for a corners CSV"):
        read_measurements(path, joints, group_column="image")


@pytest.mark.parametrize("name", ["u", "image", "corner", "board_z"])
def test_corner_columns_are_reserved_joint_names(name):
    from urdfcal.data.columns import check_column_names
    from urdfcal.errors import UrdfError

    with pytest.raises(UrdfError, match=f"joint '{name}' has the name of a measurements CSV"):
        check_column_names(["j1", name], "arm.urdf")
