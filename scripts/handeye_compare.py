"""OpenCV's hand-eye solvers beside urdfcal's pixel fit, on the same board corners.

For each seed: a perturbed "true" robot (joint origins off by U[±1 mm] per axis and up
to 0.1° per joint, as ``urdfcal simulate --offset-mm 1 --tilt-deg 0.1``), an eye-in-hand
camera (640x480, fx = fy = 600 px, barrel distortion) at a random mount (±80 mm, 20°) on
the tip, and a ChArUco board (7x5 squares of 40 mm) fixed in the cell. The true board
corners are projected in ``--images`` train and ``--test`` held-out configurations where
the whole board is in view, 0.3 to 0.9 m deep, at most 45° oblique, with Gaussian noise
``--noise-px`` per pixel coordinate (``simulate --kind pixels``; no images rendered).
With ``--images-rendered``, the corners are instead DETECTED in rendered images
(:mod:`urdfcal.simulate.render`: the true camera pose and intrinsics with distortion, a
mild blur of U[0.2, 0.7] px, lighting gain U[0.7, 1] and offset U[0, 20] grey levels,
Gaussian noise of ``--grey-noise`` grey levels), written to a folder with a joints CSV and
read back through ``urdfcal extract IMAGES_DIR --joints joints.csv --board SPEC``'s own
code (:func:`urdfcal.extract_corners`, then the corners CSV and the measurements reader);
the rendering noise is the RMS, per pixel coordinate, of the detected minus the true
projected corners, and the held-out reprojection is also printed over it.

The intrinsics of every method are cv2.calibrateCamera's on the train corners; then

- OpenCV hand-eye (Tsai, Park, Horaud, Andreff, Daniilidis): cv2.calibrateHandEye on the
  solvePnP board pose of each train image and the nominal URDF's FK; the board's pose in
  the base is the mean of base_T_tip · X · camera_T_board over the train images;
- OpenCV robot-world hand-eye (Shah, Li): cv2.calibrateRobotWorldHandEye on the same;
- urdfcal, nominal: the pixel fit with the nominal kinematics (the mount, the board pose
  and the intrinsics fitted on the corners);
- urdfcal: the pixel fit of the complete kinematic parameter set with the intrinsics.

Printed per method, mean ± std over seeds: the camera mount error (tip_T_camera, mm and
deg; urdfcal's is the calibrated URDF's tip_T_measured) against the true mount in the
true robot's tip link, and against the true mount in the frames of the URDF closest to
the nominal one that describes the true robot (urdfcal's export of the true model: the
true tool joint's own error and the last joint's turn about and slide along its axis
cannot be told from the mount by any camera data, so the first truth is out of reach of
every method); the camera pose error in the board frame at the held-out configurations
(mm, deg: what the mount, the board pose and the kinematics together predict, free of the
choice of frames); and the held-out reprojection RMS per pixel coordinate (px). Run:
``python scripts/handeye_compare.py [--seeds 5] [--images 30] [--test 20] [--noise-px 0.3]
[--images-rendered [--grey-noise 5]]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402

from urdfcal.data.images import extract_corners  # noqa: E402
from urdfcal.data.reader import read_measurements  # noqa: E402
from urdfcal.identify.pixel_residuals import Corners, camera_points  # noqa: E402
from urdfcal.identify.pixel_start import board_poses, calibrate_camera  # noqa: E402
from urdfcal.identify.pixels import fit_pixels  # noqa: E402
from urdfcal.model.board import parse_board  # noqa: E402
from urdfcal.model.cpc import CpcModel, urdf_from_cpc  # noqa: E402
from urdfcal.model.pinhole import project  # noqa: E402
from urdfcal.model.spatial import invert_transforms, transforms_from  # noqa: E402
from urdfcal.robot.chain import load_chain  # noqa: E402
from urdfcal.simulate.pixels import (  # noqa: E402
    DEFAULT_INTRINSICS,
    camera_T_board_of,
    corner_measurements,
    simulate_corners,
)
from urdfcal.simulate.render import Camera, Look, project_corners, render  # noqa: E402
from urdfcal.simulate.truth import perturb_robot, random_configs  # noqa: E402

BOARD = "charuco:7x5:0.04:0.03:DICT_5X5_100"
HAND_EYE = {
    "Tsai": cv2.CALIB_HAND_EYE_TSAI,
    "Park": cv2.CALIB_HAND_EYE_PARK,
    "Horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "Andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "Daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD = {"Shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "Li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}


def _transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return transforms_from(np.asarray(R, float), np.asarray(t, float).ravel())


def _board_in_base(base_T_tip: np.ndarray, mount: np.ndarray, camera_T_board: np.ndarray):
    """base_T_board (4, 4): the mean of base_T_tip · mount · camera_T_board over images."""
    each = base_T_tip @ mount @ camera_T_board
    R = Rotation.from_matrix(each[:, :3, :3]).mean().as_matrix()
    return transforms_from(R, each[:, :3, 3].mean(axis=0))


def opencv_methods(base_T_tip: np.ndarray, camera_T_board: np.ndarray) -> dict:
    """{method: (tip_T_camera, base_T_board)} of OpenCV's seven solvers."""
    out = {}
    Rg, tg = base_T_tip[:, :3, :3], base_T_tip[:, :3, 3:]
    Rt, tt = camera_T_board[:, :3, :3], camera_T_board[:, :3, 3:]
    for name, method in HAND_EYE.items():
        R, t = cv2.calibrateHandEye(list(Rg), list(tg), list(Rt), list(tt), method=method)
        mount = _transform(R, t)
        out[name] = (mount, _board_in_base(base_T_tip, mount, camera_T_board))
    tip_T_base = invert_transforms(base_T_tip)
    for name, method in ROBOT_WORLD.items():
        Rw, tw, Rc, tc = cv2.calibrateRobotWorldHandEye(
            list(Rt), list(tt), list(tip_T_base[:, :3, :3]), list(tip_T_base[:, :3, 3:]),
            method=method,
        )  # fmt: skip
        board_T_base, camera_T_tip = _transform(Rw, tw), _transform(Rc, tc)
        out[name] = (invert_transforms(camera_T_tip), invert_transforms(board_T_base))
    return out


def _errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (mm) and rotation (deg) errors of transforms (..., 4, 4)."""
    position = 1000.0 * np.linalg.norm(estimate[..., :3, 3] - truth[..., :3, 3], axis=-1)
    relative = np.swapaxes(estimate[..., :3, :3], -1, -2) @ truth[..., :3, :3]
    angle = np.degrees(Rotation.from_matrix(relative.reshape(-1, 3, 3)).magnitude())
    return position, angle.reshape(position.shape)


def true_mounts(chain, truth, frames) -> tuple[np.ndarray, np.ndarray]:
    """The true tip_T_camera: in the true robot's tip link, and as the URDF closest to the
    nominal one that describes the true robot holds it (urdfcal's export of the true
    model: the only mount that data can tell, see the module docstring)."""
    model = CpcModel.from_chain(truth.chain, world_T_base=invert_transforms(frames.fixed))
    links = model.links.copy()
    links[-1] = links[-1] @ frames.mount
    model = replace(model, links=links, tip_on_last_joint=False)
    return frames.mount, urdf_from_cpc(model, chain, measured_frame=True).tip_T_measured


def _scores(mount, truths, board_T_camera, true_board_T_camera, intrinsics, test):
    """(mount mm, deg against either truth, held-out pose mm, deg, reprojection RMS px)."""
    mounts = [value for truth in truths for value in _errors(mount, truth)]
    pose_mm, pose_deg = _errors(board_T_camera, true_board_T_camera)
    corners = Corners.of(test)
    e = project(camera_points(board_T_camera, corners, "tip"), intrinsics).uv - corners.uv
    rms = float(np.sqrt(np.mean(e * e)))
    return [float(v) for v in mounts] + [pose_mm.mean(), pose_deg.mean(), rms]


def rendered_corners(chain, true_fk, q, frames, board, test: int, grey_noise: float, rng):
    """The corners detected in images rendered at configurations ``q`` (the last ``test``
    held out), through the folder path of ``urdfcal extract``, and the rendering noise
    (RMS of detected minus true projected corners, px per coordinate)."""
    v = DEFAULT_INTRINSICS.values
    camera = Camera(
        np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]]), v[4:], (640, 480)
    )
    camera_T_board = camera_T_board_of(true_fk(q), frames.mount, frames.fixed, "tip")
    split = ["train"] * (len(q) - test) + ["test"] * test
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        (root / "images").mkdir()
        lines = [",".join(["image", *(j.name for j in chain.joints), "split"])]
        for k, T in enumerate(camera_T_board):
            look = Look(
                rng.uniform(0.2, 0.7), rng.uniform(0.7, 1.0), rng.uniform(0, 20), grey_noise
            )
            cv2.imwrite(
                str(root / "images" / f"img_{k:03d}.png"), render(board, T, camera, look, rng=rng)
            )
            lines.append(",".join([f"img_{k:03d}.png", *map(repr, q[k].tolist()), split[k]]))
        (root / "joints.csv").write_text("\n".join(lines) + "\n")
        found = extract_corners(chain, root / "images", board, joints_csv=root / "joints.csv")
        (root / "corners.csv").write_text(found.csv_text())
        data, _ = read_measurements(root / "corners.csv", chain.joints)
    index = np.array([int(name[4:7]) for name in data.images])[data.image]
    truth = np.stack([project_corners(board, T, camera) for T in camera_T_board])
    error = data.uv - truth[index, data.corner]
    return data, float(np.sqrt(np.mean(error * error)))


def one_seed(chain, seed: int, images: int, test: int, noise_px: float, grey_noise: float | None):
    """({method: scores}, the rendering noise in px) of one simulated robot, camera and
    board; with ``grey_noise``, the corners are detected in rendered images and the
    scores end with the held-out reprojection over the rendering noise."""
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng, offset_mm=1.0, angle_deg=0.1)
    board = parse_board(BOARD)
    q, image, corner, uv, frames = simulate_corners(
        truth.chain.fk, lambda k: random_configs(chain, k, rng), rng, board=board,
        images=images + test, noise_px=noise_px,
    )  # fmt: skip
    noise = 0.0
    if grey_noise is None:
        data = corner_measurements(chain.joints, q, image, corner, uv, board, (640, 480), test)
    else:
        data, noise = rendered_corners(
            chain, truth.chain.fk, q, frames, board, test, grey_noise, rng
        )
    train, held_out = data.train, data.test
    true_board_T_camera = invert_transforms(frames.fixed) @ truth.chain.fk(held_out.q)
    true_board_T_camera = true_board_T_camera @ frames.mount
    intrinsics = calibrate_camera(Corners.of(train), train.image_size)
    kept, camera_T_board = board_poses(Corners.of(train), intrinsics)
    nominal_T = chain.fk(train.q[kept])
    truths = true_mounts(chain, truth, frames)
    scores = {}
    for name, (mount, base_T_board) in opencv_methods(nominal_T, camera_T_board).items():
        predicted = invert_transforms(base_T_board) @ chain.fk(held_out.q) @ mount
        scores[name] = _scores(
            mount, truths, predicted, true_board_T_camera, intrinsics.values, held_out
        )
    fit = fit_pixels(CpcModel.from_chain(chain), train, intrinsics=intrinsics, fit_intrinsics=True)
    for name, result in (("urdfcal, nominal kinematics", fit.nominal), ("urdfcal", fit.calibrated)):
        origins = urdf_from_cpc(result.model, chain, measured_frame=True)
        scores[name] = _scores(
            origins.tip_T_measured,
            truths,
            result.model.fk(held_out.q),
            true_board_T_camera,
            result.intrinsics.values,
            held_out,
        )
    if grey_noise is not None:
        scores = {name: [*values, values[-1] / noise] for name, values in scores.items()}
    return scores, noise


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--images", type=int, default=30)
    parser.add_argument("--test", type=int, default=20)
    parser.add_argument("--noise-px", type=float, default=0.3)
    parser.add_argument("--robot", default="puma560")
    parser.add_argument("--images-rendered", action="store_true", help="detect in images")
    parser.add_argument("--grey-noise", type=float, default=5.0, help="grey levels (default 5)")
    args = parser.parse_args(argv)
    chain = load_chain(ROOT / "sample_robots" / f"{args.robot}.urdf")
    grey = args.grey_noise if args.images_rendered else None
    seeds = [
        one_seed(chain, s, args.images, args.test, args.noise_px, grey) for s in range(args.seeds)
    ]
    runs, noises = [run for run, _ in seeds], np.array([noise for _, noise in seeds])
    what = f"noise {args.noise_px:g} px (projected corners)"
    if grey is not None:
        what = (
            f"corners detected in images rendered with {grey:g} grey levels of noise: rendering "
            f"noise {noises.mean():.3f} ± {noises.std():.3f} px"
        )
    print(
        f"{args.robot}, {args.images} train + {args.test} held-out images, {what}, "
        f"{args.seeds} seeds (mean ± std)\n"
    )
    extra = " held-out reprojection / noise |" if grey is not None else ""
    print(
        "| method | mount (mm) | mount (deg) | mount, URDF frames (mm) | mount, URDF frames "
        "(deg) | held-out camera pose (mm) | (deg) | held-out reprojection (px) |" + extra
    )
    print("|---|" + "---:|" * (len(runs[0]["urdfcal"])))
    for name in runs[0]:
        values = np.array([run[name] for run in runs])
        cells = [f"{m:.3f} ± {s:.3f}" for m, s in zip(values.mean(0), values.std(0), strict=True)]
        print(f"| {name} | " + " | ".join(cells) + " |")
    ratios = np.array([per_seed_ratios(run) for run in runs])
    print(
        "\nurdfcal over the best OpenCV method of the same seed, per column, min-max over "
        "seeds: " + ", ".join(f"{a:.2f}-{b:.2f}" for a, b in zip(ratios.min(0), ratios.max(0)))
    )
    return 0


def per_seed_ratios(scores: dict) -> np.ndarray:
    """urdfcal's errors over the smallest of OpenCV's seven, per column, for one seed."""
    opencv = np.array([scores[name] for name in (*HAND_EYE, *ROBOT_WORLD)])
    return np.array(scores["urdfcal"]) / opencv.min(axis=0)


if __name__ == "__main__":
    raise SystemExit(main())
