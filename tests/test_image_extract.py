"""``urdfcal extract`` from camera images (issue 21): a folder of rendered images with a
joints CSV, and the same images in an MCAP bag beside /joint_states plateaus, give the
same corners CSV rows; rejected images are counted; bad inputs are one-line errors."""

from __future__ import annotations

import contextlib
import csv
import io
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("cv2")  # the camera extra: pip install urdfcal[camera]

from urdfcal.cli import main
from urdfcal.data.boards import parse_board
from urdfcal.data.images import extract_corners, image_files
from urdfcal.errors import ImageError
from urdfcal.model.spatial import transforms_from
from urdfcal.robot.chain import load_chain
from urdfcal.simulate import board_views
from urdfcal.simulate.recording import Images, Recording, session, write_bag
from urdfcal.simulate.render import Camera, Look, project_corners, render

PUMA = Path(__file__).resolve().parents[1] / "sample_robots" / "puma560.urdf"
SPEC = "charuco:7x5:0.04:0.03:DICT_5X5_100"
CAMERA = Camera(
    np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]]),
    np.array([-0.1, 0.02, 0.0005, -0.0005, 0.0]),
    (640, 480),
)
VIEWS = 5


class Scene:
    """An eye-in-hand PUMA 560: VIEWS configurations that see the whole board, their images
    (names img_0.png ...), then one blurred image and one that misses the board."""

    def __init__(self) -> None:
        rng = np.random.default_rng(3)
        self.chain = load_chain(PUMA, tip="tool0")
        self.board = parse_board(SPEC)
        self.tip_T_camera = transforms_from(np.eye(3), [0.0, 0.05, 0.03]) @ board_views.random_turn(
            rng, 5.0
        )
        q0 = np.array([0.3, 1.2, -1.6, 0.4, 0.8, 0.2])
        world_T_camera = self.chain.fk(q0[None])[0] @ self.tip_T_camera
        self.world_T_board = board_views.board_ahead(world_T_camera, self.board, 0.5)
        draws = q0 + rng.uniform(-0.15, 0.15, (60, 6))
        T = board_views.camera_T_board_eye_in_hand(
            self.chain, draws, self.tip_T_camera, self.world_T_board
        )
        seen = board_views.whole_board_in_view(self.board, T, CAMERA)
        self.q = np.concatenate([draws[seen][: VIEWS + 1], q0[None] + 1.0])
        self.camera_T_board = np.concatenate([T[seen][: VIEWS + 1], T[:1] @ _far_away()])
        looks = [Look(noise=1.0)] * VIEWS + [Look(blur_px=2.0, noise=0.5), Look(noise=1.0)]
        self.images = [
            render(self.board, T, CAMERA, look, rng=np.random.default_rng(k))
            for k, (T, look) in enumerate(zip(self.camera_T_board, looks, strict=True))
        ]
        self.names = [f"img_{k}.png" for k in range(len(self.images))]

    def write_folder(self, folder: Path, joints: Path, count: int | None = None) -> None:
        folder.mkdir()
        count = len(self.images) if count is None else count
        for name, image in zip(self.names[:count], self.images[:count], strict=True):
            cv2.imwrite(str(folder / name), image)
        with joints.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["image", *self.chain.names])
            for name, q in zip(self.names[:count], self.q[:count], strict=True):
                writer.writerow([name, *q.tolist()])


def _far_away() -> np.ndarray:
    return transforms_from(np.eye(3), [5.0, 0.0, 0.0])  # the board beside the view


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene()


def run(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def read_corners(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    lines = path.read_text().splitlines()
    comments = [line for line in lines if line.startswith("#")]
    rows = list(csv.DictReader(line for line in lines if not line.startswith("#")))
    return comments, rows


def test_a_folder_of_images_gives_the_corners_csv(scene, tmp_path):
    folder, joints, out = tmp_path / "images", tmp_path / "joints.csv", tmp_path / "corners.csv"
    scene.write_folder(folder, joints)
    code, stdout, stderr = run(
        "extract", PUMA, folder, "--joints", joints, "--board", SPEC, "-o", out, "--tip", "tool0"
    )
    assert code == 0, stderr
    assert f"from {VIEWS} of {VIEWS + 2} images" in stdout
    assert "2 image(s) rejected: 1 no board found, 0 partial, 1 blurred, 0 unreadable" in stderr
    comments, rows = read_corners(out)
    assert comments[:2] == [f"# board: {SPEC}", "# image_size: 640,480"]
    assert any(
        "rejected images: img_5.png (blurred), img_6.png (no board found)" in c for c in comments
    )
    header = out.read_text().splitlines()[len(comments)].split(",")
    assert header == [
        "image",
        *scene.chain.names,
        "corner",
        "u",
        "v",
        "board_x",
        "board_y",
        "board_z",
        "split",
    ]
    points = scene.board.points
    for k in range(VIEWS):
        mine = [r for r in rows if r["image"] == scene.names[k]]
        assert len(mine) >= 20  # of 24 corners
        ids = np.array([int(r["corner"]) for r in mine])
        uv = np.array([[float(r["u"]), float(r["v"])] for r in mine])
        truth = project_corners(scene.board, scene.camera_T_board[k], CAMERA)[ids]
        assert np.abs(uv - truth).max() < 0.3
        board_xyz = np.array(
            [[float(r[c]) for c in ("board_x", "board_y", "board_z")] for r in mine]
        )
        assert np.array_equal(board_xyz, points[ids])
        for r in mine:  # the joints as given, to the last digit
            assert [float(r[j]) for j in scene.chain.names] == scene.q[k].tolist()
            assert r["split"] == "train"
    assert {r["image"] for r in rows} == set(scene.names[:VIEWS])


def test_the_library_twin_splits_by_image(scene, tmp_path):
    folder, joints = tmp_path / "images", tmp_path / "joints.csv"
    scene.write_folder(folder, joints)
    result = extract_corners(scene.chain, folder, SPEC, joints_csv=joints, split_every=2)
    corners = result.corners
    assert corners.images == tuple(scene.names[:VIEWS])
    assert corners.split == ("train", "test", "train", "test", "train")
    assert result.counts == {
        "images": 7,
        "accepted": 5,
        "no board found": 1,
        "partial": 0,
        "blurred": 1,
        "unreadable": 0,
    }
    assert result.rejected == {"img_5.png": "blurred", "img_6.png": "no board found"}


def one_line_error(argv, capsys) -> str:
    code, _, stderr = run(*argv)
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    return lines[0]


def test_one_line_errors(scene, tmp_path, capsys):
    folder, joints, out = tmp_path / "images", tmp_path / "joints.csv", tmp_path / "corners.csv"
    scene.write_folder(folder, joints, count=3)
    base = ["extract", PUMA, folder, "--joints", joints, "-o", out]

    def error(*extra, board=SPEC) -> str:
        return one_line_error([*base, *(["--board", board] if board else []), *extra], capsys)

    assert "unknown kind 'chess'" in error(board="chess:9x6:0.03")
    assert "--joints and --image-topic need --board SPEC" in error(board="")
    nothing = one_line_error(["extract", PUMA, folder, "-o", out], capsys)
    assert "give what measures the robot: --pose-topic, --point-topic or --tf, or" in nothing
    cv2.imwrite(str(folder / "extra.png"), scene.images[0])
    assert "no joint row for 1 image(s)" in error() and "extra.png" in error()
    (folder / "extra.png").unlink()
    (folder / "img_2.png").unlink()
    assert "1 image(s) of" in error() and "not in the folder: img_2.png" in error()
    cv2.imwrite(str(folder / "img_2.png"), scene.images[2][:240])
    assert "image img_2.png is 640x240 pixels, the images before it 640x480" in error()
    cv2.imwrite(str(folder / "img_2.png"), scene.images[2])
    text = joints.read_text()
    joints.write_text(text.replace("joint_3", "joint_three"))
    assert "no column(s) joint_3" in error()
    lines = text.splitlines()
    joints.write_text("\n".join([lines[0], lines[1].replace(lines[1].split(",")[2], "abc")]))
    assert "line 2, column joint_2: 'abc' is not a finite number" in error()
    split = [lines[0] + ",split", *(line + ",test" for line in lines[1:])]
    joints.write_text("\n".join(split) + "\n")
    assert "has a split column: leave out --split-every" in error("--split-every", "2")
    split[2] = split[2].replace(",test", ",held")
    joints.write_text("\n".join(split) + "\n")
    assert "line 3, column split: 'held' is not train or test" in error()
    assert not out.exists()


def test_no_detection_at_all_is_an_error(scene, tmp_path, capsys):
    folder, joints, out = tmp_path / "images", tmp_path / "joints.csv", tmp_path / "corners.csv"
    folder.mkdir()
    cv2.imwrite(str(folder / "empty.png"), scene.images[-1])
    joints.write_text("image," + ",".join(scene.chain.names) + "\nempty.png" + ",0" * 6 + "\n")
    line = one_line_error(
        ["extract", PUMA, folder, "--joints", joints, "--board", SPEC, "-o", out], capsys
    )
    assert "no image of 1 gave an accepted detection of board" in line
    assert "1 no board found" in line and not out.exists()


def bag_of(
    scene: Scene, path: Path, encoding: str, lag_s: float = 0.0, storage: str = "mcap"
) -> Path:
    """An MCAP bag: the robot holds each of the scene's configurations for 1.5 s (joint
    states at 50 Hz), the camera takes an image 0.5 s into each hold and one while moving;
    its clock runs ``lag_s`` ahead."""
    t, q, holds = session(scene.q, hold_s=1.5, move_s=0.6, rate_hz=50.0)
    stamps = list(holds[:, 0] + 0.5 + lag_s) + [holds[1, 1] + 0.3 + lag_s]  # last: moving
    images = [*scene.images, scene.images[0]]
    if encoding in ("bgr8", "rgb8"):
        images = [cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) for image in images]
    order = np.argsort(stamps)
    topic = Images(
        "/camera/image_raw", np.array(stamps)[order], [images[i] for i in order], encoding=encoding
    )
    recording = Recording(t=t, names=scene.chain.names, positions=q, images=[topic])
    return write_bag(path, recording, storage)


@pytest.mark.parametrize(
    "storage, encoding", [("mcap", "mono8"), ("mcap", "rgb8"), ("mcap", "png"), ("ros1", "bgr8")]
)
def test_a_bag_gives_the_rows_of_the_folder(scene, tmp_path, storage, encoding):
    folder, joints = tmp_path / "images", tmp_path / "joints.csv"
    scene.write_folder(folder, joints)
    bag = bag_of(
        scene,
        tmp_path / ("session.bag" if storage == "ros1" else "session"),
        encoding,
        storage=storage,
    )
    out_bag, out_folder = tmp_path / "bag.csv", tmp_path / "folder.csv"
    code, _, stderr = run(
        "extract", PUMA, bag, "--image-topic", "/camera/image_raw", "--board", SPEC, "-o", out_bag
    )
    assert code == 0, stderr
    assert (
        run("extract", PUMA, folder, "--joints", joints, "--board", SPEC, "-o", out_folder)[0] == 0
    )
    comments, from_bag = read_corners(out_bag)
    _, from_folder = read_corners(out_folder)
    assert any(
        "plateaus: 7 found, 0 with drifting joints, 0 without an image" in c for c in comments
    )
    assert len(from_bag) == len(from_folder) > 0
    names = {}
    for a, b in zip(from_bag, from_folder, strict=True):
        names.setdefault(a["image"], b["image"])
        assert names[a["image"]] == b["image"]
        for column in ("corner", "u", "v", "board_x", "board_y", "board_z", "split"):
            assert a[column] == b[column]
        assert np.allclose(
            [float(a[j]) for j in scene.chain.names],
            [float(b[j]) for j in scene.chain.names],
            rtol=0,
            atol=1e-12,
        )
    assert all(name.startswith("/camera/image_raw@") for name in names)


def test_bag_errors(scene, tmp_path, capsys):
    bag = bag_of(scene, tmp_path / "session", "mono8")
    out = tmp_path / "c.csv"
    line = one_line_error(
        ["extract", PUMA, bag, "--image-topic", "/camera/nothing", "--board", SPEC, "-o", out],
        capsys,
    )
    assert "no topic /camera/nothing; the recording has:" in line
    line = one_line_error(
        ["extract", PUMA, bag, "--image-topic", "/joint_states", "--board", SPEC, "-o", out], capsys
    )
    assert "given for the joints and the images" in line
    with pytest.raises(ImageError, match="exactly one"):
        extract_corners(scene.chain, bag, SPEC)


def test_the_camera_clock_lag(scene, tmp_path):
    bag = bag_of(scene, tmp_path / "session", "mono8", lag_s=1.2)  # stamps past the holds
    out = tmp_path / "c.csv"
    argv = ["extract", PUMA, bag, "--image-topic", "/camera/image_raw", "--board", SPEC]
    assert run(*argv, "-o", out)[0] == 0  # only the image taken while moving lands in a hold
    assert any("6 without an image" in c for c in read_corners(out)[0])
    code, _, stderr = run(*argv, "--lag", "1.2", "-o", out, "--force")
    assert code == 0, stderr
    comments, rows = read_corners(out)
    assert any("0 without an image" in c for c in comments)
    assert len({r["image"] for r in rows}) == VIEWS


def _png_declaring(width: int, height: int) -> bytes:
    """A PNG whose header declares width x height grey pixels, with almost no data."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    header = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    data = zlib.compress(b"\x00" * (width + 1) * 4)
    return (
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", data) + chunk(b"IEND", b"")
    )


def test_unreadable_images_are_counted_and_a_missing_folder_is_an_error(scene, tmp_path):
    folder, joints = tmp_path / "images", tmp_path / "joints.csv"
    scene.write_folder(folder, joints, count=3)
    (folder / "img_1.png").write_bytes(b"\x89PNG not an image")
    (folder / "img_2.png").write_bytes(_png_declaring(30000, 30000))  # 900 Mpx in 100 bytes
    result = extract_corners(scene.chain, folder, SPEC, joints_csv=joints)
    assert result.rejected == {"img_1.png": "unreadable", "img_2.png": "unreadable"}
    assert result.counts["unreadable"] == 2
    with pytest.raises(ImageError, match="not a folder of images"):
        extract_corners(scene.chain, tmp_path / "nothing", SPEC, joints_csv=joints)


@pytest.mark.parametrize("target", ["../outside.png", "/etc/passwd"])
def test_an_image_linked_from_outside_the_folder_is_refused(tmp_path, target):
    chain = load_chain(PUMA, tip="tool0")
    folder = tmp_path / "images"
    folder.mkdir()
    (tmp_path / "outside.png").write_bytes(b"\x89PNG")
    (folder / "inside.png").write_bytes(b"\x89PNG")
    (folder / "also_inside.png").symlink_to("inside.png")  # a link within the folder is fine
    (folder / "img_0.png").symlink_to(target)
    joints = tmp_path / "joints.csv"
    joints.write_text("image," + ",".join(chain.names) + "\n")
    with pytest.raises(ImageError, match="image img_0.png is a symbolic link to .*outside the"):
        extract_corners(chain, folder, SPEC, joints_csv=joints)
    (folder / "img_0.png").unlink()
    assert sorted(image_files(folder)) == ["also_inside.png", "inside.png"]


@pytest.mark.parametrize("encoding", ["mono8", "mono16", "bgr8", "rgb8", "bgra8", "rgba8"])
def test_raw_image_encodings_become_the_same_grey(scene, encoding):
    from types import SimpleNamespace

    from urdfcal.data.image_bag import grey_image

    grey = scene.images[0]
    h, w = grey.shape
    if encoding == "mono16":
        pixels = (grey.astype(">u2") * 257).view(np.uint8).reshape(h, 2 * w)
    elif encoding == "mono8":
        pixels = grey
    else:
        pixels = np.repeat(grey[:, :, None], len(encoding) - 1, axis=2)  # bgr8: 3, bgra8: 4
    rows = np.pad(pixels.reshape(h, -1), ((0, 0), (0, 6)))  # a step with padding
    message = SimpleNamespace(
        encoding=encoding,
        height=h,
        width=w,
        step=rows.shape[1],
        is_bigendian=1,
        data=rows.ravel(),
    )
    assert np.array_equal(grey_image(message), grey)
    message.data = rows.ravel()[:-1]  # shorter than height x step
    assert grey_image(message) is None
    message.data, message.step = rows.ravel(), w - 1  # a step shorter than a row
    assert grey_image(message) is None
    message.encoding = "yuv422"
    assert grey_image(message) is None


def test_pnp_on_the_detected_corners_gives_the_true_board_pose(scene):
    """The board frame and corner ids are OpenCV's: solvePnP on the CSV's corners recovers
    the camera_T_board the images were rendered from."""
    from urdfcal.data.detect import Detector

    detector = Detector(scene.board)
    points = scene.board.points
    for k in range(VIEWS):
        found = detector.detect(scene.images[k])
        ok, rvec, tvec = cv2.solvePnP(points[found.ids], found.uv, CAMERA.matrix, CAMERA.distortion)
        truth = scene.camera_T_board[k]
        assert ok and np.linalg.norm(tvec.ravel() - truth[:3, 3]) < 1e-3  # m
        turn = cv2.Rodrigues(rvec)[0].T @ truth[:3, :3]
        assert np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1))) < 0.1


def test_eye_to_hand_views(scene):
    rng = np.random.default_rng(5)
    tip_T_board = transforms_from(np.eye(3), [0.0, 0.0, 0.05])
    q0 = np.array([0.3, 1.2, -1.6, 0.4, 0.8, 0.2])
    world_T_board = scene.chain.fk(q0[None])[0] @ tip_T_board
    camera_T_board0 = board_views.board_ahead(np.eye(4), scene.board, 0.6)
    world_T_camera = world_T_board @ np.linalg.inv(camera_T_board0)
    q = np.concatenate([q0[None], q0 + rng.uniform(-0.1, 0.1, (30, 6))])
    T = board_views.camera_T_board_eye_to_hand(scene.chain, q, world_T_camera, tip_T_board)
    assert np.allclose(T[0], camera_T_board0, atol=1e-12)
    seen = board_views.whole_board_in_view(scene.board, T, CAMERA)
    assert seen[0] and 0 < seen.sum() < len(q)
    from urdfcal.data.detect import Detector

    k = int(np.flatnonzero(seen)[1])
    found = Detector(scene.board).detect(render(scene.board, T[k], CAMERA, Look(noise=1.0)))
    assert found.reason == ""
    assert np.abs(found.uv - project_corners(scene.board, T[k], CAMERA)[found.ids]).max() < 0.3


def test_the_camera_images_script(tmp_path):
    """scripts/camera_images.py writes a session that extract reads, folder and bag alike."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / "camera_images.py"
    spec = importlib.util.spec_from_file_location("camera_images", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    out = tmp_path / "session"
    with contextlib.redirect_stdout(io.StringIO()):
        assert script.main(["--out", str(out), "--views", "3", "--bag"]) == 0
    argv = ["extract", PUMA, "--board", SPEC]
    assert run(*argv, out / "images", "--joints", out / "joints.csv", "-o", out / "a.csv")[0] == 0
    assert (
        run(*argv, out / "session", "--image-topic", "/camera/image_raw", "-o", out / "b.csv")[0]
        == 0
    )
    (_, a), (_, b) = read_corners(out / "a.csv"), read_corners(out / "b.csv")
    assert len(a) == len(b) == 3 * 24
    assert [r["u"] for r in a] == [r["u"] for r in b]


def test_exact_corners_agree_with_the_detected_ones(scene, tmp_path):
    """board_views.exact_corners (no image, for noise-free fits) writes the same table the
    detector finds in the rendered images, up to the detection error."""
    exact = board_views.exact_corners(
        scene.board,
        CAMERA,
        scene.camera_T_board[:VIEWS],
        scene.q[:VIEWS],
        scene.chain.names,
        names=scene.names[:VIEWS],
    )
    folder, joints = tmp_path / "images", tmp_path / "joints.csv"
    scene.write_folder(folder, joints)
    found = extract_corners(scene.chain, folder, SPEC, joints_csv=joints).corners
    assert exact.images == found.images and np.array_equal(exact.q, found.q)
    assert len(exact.corner) == VIEWS * 24  # the whole board is in view
    key = {(i, c): k for k, (i, c) in enumerate(zip(exact.image, exact.corner, strict=True))}
    match = [key[(i, c)] for i, c in zip(found.image, found.corner, strict=True)]
    assert np.abs(found.uv - exact.uv[match]).max() < 0.3
    assert exact.csv_text().splitlines()[:2] == [f"# board: {SPEC}", "# image_size: 640,480"]
