"""Board specs, rendered board images and their detection (issue 21 items 1 and 4):
corners of every board kind found within a fraction of a pixel of the projected truth,
blurred and partial views rejected with their reason, one-line errors for bad specs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cv2")  # the camera extra: pip install urdfcal[camera]
from scipy.spatial.transform import Rotation

from urdfcal.data.boards import cv_board, parse_board
from urdfcal.data.detect import BLURRED, NOT_FOUND, PARTIAL, Detector, Limits, sharpness
from urdfcal.errors import ImageError, UrdfcalError
from urdfcal.model.spatial import transforms_from
from urdfcal.simulate.render import Camera, Look, project_corners, render

CAMERA = Camera(
    np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]]),
    np.array([-0.2, 0.05, 0.001, -0.001, 0.0]),  # strong barrel distortion
    (640, 480),
)
SPECS = {
    "charuco": "charuco:7x5:0.04:0.03:DICT_5X5_100",
    "checkerboard": "checkerboard:9x6:0.03",
    "arucogrid": "arucogrid:4x3:0.05:0.01:DICT_4X4_50",
    "aruco": "aruco:7:0.12:DICT_APRILTAG_36h11",
}
#: Largest and RMS corner error (px) allowed at low noise, every kind (ChArUco and
#: checkerboard corners by cornerSubPix at the saddle points, ArUco corners from the
#: marker's fitted edges).
TOLERANCE = {"charuco": 0.2, "checkerboard": 0.2, "arucogrid": 0.2, "aruco": 0.2}
RMS = {"charuco": 0.1, "checkerboard": 0.1, "arucogrid": 0.1, "aruco": 0.1}


def pose(board, euler_deg, centre_at, shift=(0.0, 0.0)) -> np.ndarray:
    """camera_T_board: the board's centre at ``centre_at`` (camera frame, m), turned by
    xyz Euler angles (its face towards the camera), shifted in its own plane by ``shift``."""
    x0, y0, x1, y1 = board.extent()
    R = Rotation.from_euler("xyz", euler_deg, degrees=True).as_matrix()
    centre = np.array([(x0 + x1) / 2 + shift[0], (y0 + y1) / 2 + shift[1], 0.0])
    return transforms_from(R, np.asarray(centre_at) - R @ centre)


@pytest.mark.parametrize("kind", list(SPECS))
def test_every_board_kind_is_found_within_a_fraction_of_a_pixel(kind):
    board = parse_board(SPECS[kind])
    detector = Detector(board)
    views = [([20, -15, 5], [0.02, -0.01, 0.55]), ([-10, 25, 170], [-0.03, 0.02, 0.6])]
    for k, (euler, at) in enumerate(views):  # the second is turned by 170° in its plane
        T = pose(board, euler, at)
        image = render(board, T, CAMERA, Look(noise=0.5), rng=np.random.default_rng(k))
        found = detector.detect(image)
        truth = project_corners(board, T, CAMERA)
        assert found.reason == ""
        assert found.ids.tolist() == list(range(len(truth)))  # all corners, in id order
        error = np.linalg.norm(found.uv - truth, axis=1)
        assert error.max() < TOLERANCE[kind], (kind, k, error.max())
        assert np.sqrt(np.mean(error**2)) < RMS[kind]


def test_object_points_are_opencvs():
    for kind, spec in SPECS.items():
        board = parse_board(spec)
        ours = board.points
        if kind == "checkerboard":
            assert ours[[0, 1, 9]].tolist() == [[0, 0, 0], [0.03, 0, 0], [0, 0.03, 0]]
            continue
        theirs_board = cv_board(board)
        theirs = (
            theirs_board.getChessboardCorners()
            if kind == "charuco"
            else theirs_board.getObjPoints()
        )
        assert np.allclose(ours, np.asarray(theirs).reshape(-1, 3), atol=1e-7)  # theirs: float32


def test_a_checkerboard_seen_turned_half_way_keeps_its_ids():
    board = parse_board(SPECS["checkerboard"])
    for spin in (90.0, 180.0):  # 180°: the detector starts at the far corner
        T = pose(board, [15, 10, spin], [0.0, 0.0, 0.6])
        found = Detector(board).detect(render(board, T, CAMERA, Look(noise=0.5)))
        assert found.reason == ""
        assert np.abs(found.uv - project_corners(board, T, CAMERA)).max() < 0.2, spin


def test_blurred_frames_are_rejected_as_blurred():
    board = parse_board(SPECS["arucogrid"])  # still found at this blur: the reason is the blur
    T = pose(board, [20, -15, 5], [0.02, -0.01, 0.6])
    sharp, blurred = (render(board, T, CAMERA, Look(blur_px=b, noise=1.0)) for b in (0.0, 2.0))
    detector = Detector(board)
    assert detector.detect(sharp).reason == ""
    found = detector.detect(blurred)
    assert found.reason == BLURRED and len(found.ids) == 48
    assert Detector(board, Limits(min_sharpness=0)).detect(blurred).reason == ""


def test_sharpness_ignores_lighting_and_noise():
    board = parse_board(SPECS["charuco"])
    T = pose(board, [20, -15, 5], [0.02, -0.01, 0.6])
    uv = project_corners(board, T, CAMERA)
    values = [
        sharpness(render(board, T, CAMERA, look), uv)
        for look in (Look(noise=0.5), Look(gain=0.4, offset=30, noise=0.5), Look(noise=3.0))
    ]
    assert max(values) / min(values) < 1.15, values
    assert min(values) > 0.2
    blurred = sharpness(render(board, T, CAMERA, Look(blur_px=2.0, noise=3.0)), uv)
    assert blurred < Limits.min_sharpness < min(values)


@pytest.mark.parametrize("kind", ["charuco", "arucogrid", "checkerboard"])
def test_partial_views_are_rejected_with_their_reason(kind):
    board = parse_board(SPECS[kind])
    x0, _, x1, _ = board.extent()
    half_view = 319.5 / 600.0 * 0.5  # m, at the board
    T = pose(board, [5, 5, 0], [0.0, 0.0, 0.5], shift=(half_view + 0.2 * (x1 - x0), 0.0))
    found = Detector(board).detect(render(board, T, CAMERA, Look(noise=0.5)))
    # a checkerboard is found whole or not at all
    assert found.reason == (NOT_FOUND if kind == "checkerboard" else PARTIAL)
    if kind != "checkerboard":
        assert 0 < len(found.ids) < 0.5 * len(board.points)
        truth = project_corners(board, T, CAMERA)[found.ids]
        assert np.abs(found.uv - truth).max() < 0.3  # at the image's edge, where k1 bends most


def test_an_image_without_the_board_finds_nothing():
    board = parse_board(SPECS["charuco"])
    other = parse_board("charuco:7x5:0.04:0.03:DICT_6X6_250")  # other markers
    T = pose(other, [10, 0, 0], [0.0, 0.0, 0.5])
    found = Detector(board).detect(render(other, T, CAMERA, Look(noise=0.5)))
    assert found.reason == NOT_FOUND and len(found.ids) == 0


def test_rendering_applies_gain_offset_and_noise():
    board = parse_board(SPECS["aruco"])
    T = pose(board, [0, 0, 0], [0.0, 0.0, 3.0])  # a small board: mostly background
    plain = render(board, T, CAMERA)
    assert plain[0, 0] == 255 and plain[240, 320] == 0  # white background, the marker's border
    dim = render(board, T, CAMERA, Look(gain=0.5, offset=20.0))
    assert dim[0, 0] == 148 and dim[240, 320] == 20
    noisy = render(board, T, CAMERA, Look(gain=0.5, offset=20.0, noise=4.0))
    assert abs(noisy[:100, :100].astype(float).std() - 4.0) < 0.2


@pytest.mark.parametrize(
    "spec, words",
    [
        ("chessboard:9x6:0.03", "unknown kind 'chessboard'"),
        ("charuco:7x5:0.04:DICT_5X5_100", "expected charuco:<squaresX>x<squaresY>"),
        ("charuco:7by5:0.04:0.03:DICT_5X5_100", "'7by5' is not <X>x<Y>"),
        ("charuco:1x5:0.04:0.03:DICT_5X5_100", "a count 1 is outside 2..64"),
        ("checkerboard:9x6:-0.03", "square_m -0.03 must be in (0, 10] m"),
        ("checkerboard:9x6:nan", "square_m nan must be in"),
        ("charuco:3x2:1e-300:1e-301:DICT_4X4_50", "square_m 1e-300 m is below 0.0001 m"),
        ("arucogrid:4x3:0.05:1e-5:DICT_4X4_50", "sep_m 1e-5 m is below 0.0001 m"),
        ("checkerboard:8x6:0.03", "one even and one odd inner-corner count"),
        ("charuco:7x5:0.04:0.04:DICT_5X5_100", "must be smaller than the square"),
        ("charuco:7x5:0.04:0.03:DICT_5x5_100", "not an OpenCV ArUco dictionary"),
        ("charuco:12x12:0.04:0.03:DICT_4X4_50", "needs 72 markers, the dictionary has 50"),
        ("arucogrid:4x3:0.05:x:DICT_4X4_50", "sep_m 'x' is not a number of metres"),
        ("aruco:50:0.1:DICT_4X4_50", "marker id 50 needs 51 markers"),
        ("aruco:-1:0.1:DICT_4X4_50", "the marker id -1 is outside"),
    ],
)
def test_bad_board_specs_are_one_line_errors(spec, words):
    with pytest.raises(ImageError) as err:
        parse_board(spec)
    message = str(err.value)
    assert words in message and "\n" not in message and message.startswith(f"board spec {spec!r}")


def test_without_opencv_the_error_says_what_to_install(monkeypatch, tmp_path, capsys):
    from urdfcal.cli import main

    monkeypatch.setitem(__import__("sys").modules, "cv2", None)  # `import cv2` fails
    with pytest.raises(UrdfcalError, match=r"install urdfcal\[camera\]"):
        parse_board(SPECS["charuco"])
    folder = tmp_path / "images"
    folder.mkdir()
    puma = Path(__file__).resolve().parents[1] / "sample_robots" / "puma560.urdf"
    argv = ["extract", str(puma), str(folder), "--joints", "j.csv", "--board", SPECS["charuco"]]
    assert main([*argv, "-o", str(tmp_path / "c.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "install urdfcal[camera]" in err[0]


def test_a_yaml_board_file_is_its_spec_string(tmp_path):
    path = tmp_path / "board.yaml"
    path.write_text(
        "kind: charuco\nsquares: [7, 5]\nsquare_m: 0.04\nmarker_m: 0.03\ndictionary: DICT_5X5_100\n"
    )
    board = parse_board(str(path))
    assert board == parse_board(SPECS["charuco"])
    path.write_text("kind: aruco\nid: 7\nmarker_m: 0.12\ndictionary: DICT_APRILTAG_36h11\n")
    assert parse_board(str(path)).spec == SPECS["aruco"]
    for text, words in [
        (
            "kind: charuco\nsquares: [7, 5]\n",
            "a charuco board needs square_m, marker_m, dictionary",
        ),
        ("kind: hexboard\n", "'kind' must be one of charuco"),
        ("[unclosed", "not YAML"),
        ("kind: checkerboard\ncorners: [8, 6]\nsquare_m: 0.03\n", "one even and one odd"),
        ("kind: aruco\nid: 7\nid: 8\nmarker_m: 0.12\n", "duplicate key 'id'"),
        ("kind: aruco\nid: 1" + "0" * 5000 + "\n", "5001 digits"),
        ("[" * 20000 + "]" * 20000, "nesting depth"),
    ]:
        path.write_text(text)
        with pytest.raises(ImageError, match="board") as err:
            parse_board(str(path))
        assert words in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ImageError, match="cannot read it"):
        parse_board(str(tmp_path / "missing.yaml"))
