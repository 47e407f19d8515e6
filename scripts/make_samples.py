"""Write the ready measurement files in sample_robots/ with `urdfcal simulate`.

Every sample robot gets ``<name>.csv``: the paper's protocol (7 poses per joint), 32
held-out random poses, and the paper's level-2 noise (0.05° on the tool's Z-Y-Z Euler
angles, 0.1 mm on its position), seed 0. ``arm7_targets.csv`` holds laser-tracker style
data instead: 3 reflectors on the tool, 200 random poses, 0.05 mm noise.
``mobile_manipulator.csv`` holds head-camera rows (``--observer head_camera_optical_frame
--tip target_link``: the target on the gripper in the camera's optical frame), 120 random
poses, 30 held out, the same noise. ``arm6_collision.csv`` measures only poses free of
collisions: the protocol planned by ``urdfcal plan --avoid-collisions --floor 0`` (seed 0),
no held-out rows (simulate's random ones are not checked for collisions).

    python scripts/make_samples.py          # overwrites the sample CSVs
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from urdfcal.cli import main

SAMPLES = Path(__file__).resolve().parents[1] / "sample_robots"


def make() -> None:
    for urdf in sorted(SAMPLES.glob("*.urdf")):
        if urdf.stem in ("arm6_collision", "mobile_manipulator"):
            continue
        args = [
            "simulate",
            str(urdf),
            "-o",
            str(urdf.with_suffix(".csv")),
            "--tip",
            "tool0",
            "--seed",
            "0",
            "--per-joint",
            "7",
            "--test",
            "32",
            "--noise-deg",
            "0.05",
            "--noise-mm",
            "0.1",
            "--force",
        ]
        assert main(args) == 0
    arm7 = SAMPLES / "arm7.urdf"
    args = [
        "simulate",
        str(arm7),
        "-o",
        str(SAMPLES / "arm7_targets.csv"),
        "--tip",
        "tool0",
        "--seed",
        "1",
        "--random",
        "200",
        "--test",
        "50",
        "--targets",
        "3",
        "--noise-mm",
        "0.05",
        "--force",
    ]
    assert main(args) == 0
    collision = SAMPLES / "arm6_collision.urdf"
    with tempfile.TemporaryDirectory() as folder:
        poses = str(Path(folder) / "poses.csv")
        plan = ["plan", str(collision), "-o", poses, "--avoid-collisions", "--floor", "0"]
        assert main([*plan, "--per-joint", "7", "--seed", "0", "--quiet"]) == 0
        args = ["simulate", str(collision), "-o", str(collision.with_suffix(".csv")), "--poses"]
        args += [poses, "--seed", "0", "--test", "0", "--noise-deg", "0.05", "--noise-mm", "0.1"]
        assert main([*args, "--force"]) == 0
    mobile = SAMPLES / "mobile_manipulator.urdf"
    args = ["simulate", str(mobile), "-o", str(mobile.with_suffix(".csv")), "--observer"]
    args += ["head_camera_optical_frame", "--tip", "target_link", "--seed", "0", "--random"]
    args += ["120", "--test", "30", "--noise-deg", "0.05", "--noise-mm", "0.1", "--force"]
    assert main(args) == 0


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The (option-free) command line: ``--help`` prints what the script writes and exits."""
    parser = argparse.ArgumentParser(
        description="Regenerate the measurement files in sample_robots/ with `urdfcal "
        "simulate` (seeded: the same bytes each run): <name>.csv for every sample robot, "
        "arm7_targets.csv, arm6_collision.csv and mobile_manipulator.csv (observer rows). "
        "Overwrites them; takes no options.",
    )
    return parser.parse_args(argv)


if __name__ == "__main__":
    parse_args()
    make()
