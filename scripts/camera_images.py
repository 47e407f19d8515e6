"""A rendered camera session to try `urdfcal extract --board` on: a PUMA 560 whose true
kinematics differ from its URDF (about 1 mm and 0.1° per joint origin) carries a camera on
its tip; a ChArUco board is fixed in front of it. The script writes

    OUT/images/img_000.png ...   640 x 480 grey images (distortion, blur, noise, lighting)
    OUT/joints.csv               the joint readings per image (image, joint_1 ... joint_6)
    OUT/truth.yaml               the truth: tip_T_camera, base_T_board, the intrinsics
    OUT/camera.yaml              the true intrinsics as a ROS CameraInfo YAML (--intrinsics)
    OUT/session/                 with --bag: the same images in an MCAP bag beside
                                 /joint_states plateaus (1.5 s holds at 100 Hz)

and prints the extract, fit and check commands. Nothing is shipped: the images are rendered here.

    python scripts/camera_images.py [--out build/camera_images] [--views 20] [--bag]
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import cv2
import numpy as np
import yaml

from urdfcal.data.boards import parse_board
from urdfcal.data.intrinsics import camera_info_yaml
from urdfcal.model.pinhole import CameraIntrinsics
from urdfcal.model.spatial import transforms_from
from urdfcal.robot.chain import load_chain
from urdfcal.simulate import board_views
from urdfcal.simulate.recording import Images, Recording, session, write_bag
from urdfcal.simulate.render import Camera, Look, render
from urdfcal.simulate.truth import perturb_robot

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "sample_robots" / "puma560.urdf"
CAMERA = Camera(
    np.array([[600.0, 0.0, 321.3], [0.0, 598.0, 238.1], [0.0, 0.0, 1.0]]),
    np.array([-0.12, 0.03, 0.0008, -0.0005, 0.0]),
    (640, 480),
)
HOME = np.array([0.3, 1.2, -1.6, 0.4, 0.8, 0.2])  # rad: the tool looks at the board


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "camera_images")
    parser.add_argument("--views", type=int, default=20)
    parser.add_argument("--board", default="charuco:7x5:0.04:0.03:DICT_5X5_100")
    parser.add_argument("--noise", type=float, default=1.0, help="grey levels (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bag", action="store_true", help="also write an MCAP bag")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    nominal = load_chain(URDF, tip="tool0")
    true = perturb_robot(nominal, rng, offset_mm=1.0, angle_deg=0.1).chain
    board = parse_board(args.board)
    tip_T_camera = transforms_from(np.eye(3), [0.0, 0.05, 0.03]) @ board_views.random_turn(rng, 5)
    base_T_board = board_views.board_ahead(true.fk(HOME[None])[0] @ tip_T_camera, board, 0.5)
    q, camera_T_board = _views(true, tip_T_camera, base_T_board, board, args.views, rng)
    if args.out.exists():
        shutil.rmtree(args.out)
    (args.out / "images").mkdir(parents=True)
    images = []
    for k, T in enumerate(camera_T_board):
        look = Look(
            blur_px=rng.uniform(0.0, 0.6),
            gain=rng.uniform(0.7, 1.0),
            offset=rng.uniform(0.0, 20.0),
            noise=args.noise,
        )
        images.append(render(board, T, CAMERA, look, rng=rng))
        cv2.imwrite(str(args.out / "images" / f"img_{k:03d}.png"), images[-1])
    rows = [["image", *nominal.names]] + [
        [f"img_{k:03d}.png", *map(repr, row.tolist())] for k, row in enumerate(q)
    ]
    (args.out / "joints.csv").write_text("".join(",".join(r) + "\n" for r in rows))
    truth = {
        "board": args.board,
        "tip_T_camera": tip_T_camera.tolist(),
        "base_T_board": base_T_board.tolist(),
        "image_size": list(CAMERA.size),
        "camera_matrix": CAMERA.matrix.tolist(),
        "distortion": CAMERA.distortion.tolist(),
    }
    (args.out / "truth.yaml").write_text(yaml.safe_dump(truth, sort_keys=False))
    K, d = CAMERA.matrix, CAMERA.distortion
    values = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d])
    (args.out / "camera.yaml").write_text(camera_info_yaml(CameraIntrinsics(*CAMERA.size, values)))
    print(f"wrote {len(images)} images to {args.out / 'images'}; try")
    urdf, out = URDF.relative_to(ROOT), args.out
    print(
        f"  urdfcal extract {urdf} {out / 'images'} --joints {out / 'joints.csv'} --board "
        f"{args.board} --split-every 5 -o {out / 'corners.csv'}\n"
        f"  urdfcal fit {urdf} {out / 'corners.csv'} --camera-on tip --intrinsics "
        f"{out / 'camera.yaml'} -o {out / 'cal.urdf'} --report {out / 'report.json'}\n"
        f"  urdfcal check {out / 'cal.urdf'} {out / 'corners.csv'} --world-T-base "
        f"{out / 'report.json'}"
    )
    if args.bag:
        t, positions, holds = session(q, hold_s=1.5, move_s=1.0, rate_hz=100.0)
        topic = Images("/camera/image_raw", holds[:, 0] + 0.75, images)
        write_bag(
            args.out / "session", Recording(t, nominal.names, positions, images=[topic]), "mcap"
        )
        print(
            f"  urdfcal extract {URDF.relative_to(ROOT)} {args.out / 'session'} --image-topic "
            f"/camera/image_raw --board {args.board} -o {args.out / 'corners_bag.csv'}"
        )
    return 0


def _views(chain, tip_T_camera, base_T_board, board, count: int, rng: np.random.Generator):
    """``count`` configurations near HOME whose camera sees the whole board, and the board
    in the camera frame at each."""
    draws = HOME + rng.uniform(-0.25, 0.25, (40 * count, 6))
    T = board_views.camera_T_board_eye_in_hand(chain, draws, tip_T_camera, base_T_board)
    seen = board_views.whole_board_in_view(board, T, CAMERA)
    if seen.sum() < count:
        raise SystemExit(f"only {seen.sum()} of {len(draws)} draws see the board")
    return draws[seen][:count], T[seen][:count]


if __name__ == "__main__":
    raise SystemExit(main())
