"""The whole loop of README's worked example, on a recording this script writes:
plan -> record -> extract -> fit -> overlay -> check.

The robot is the bundled PUMA 560; the "real" robot is a seeded perturbation of it. The
recording is what `ros2 bag record -s mcap /joint_states /tracker/tool` would hold while the
robot stops at each planned pose: joint states at 100 Hz (with a gripper joint), a tracker
pose at 60 Hz whose clock runs 0.35 s ahead, the paper's level-2 noise (0.05 deg, 0.1 mm)
on every tracker sample, and 5 % of all messages lost. Every urdfcal step runs the command
line exactly as README prints it; the xacro step writes a xacro version of the URDF whose
joint origins come from the overlay and expands it with the xacro package's command.

    python scripts/calibration_loop.py [--out build/loop]
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml
from lxml import etree

from urdfcal.cli import main
from urdfcal.data.joint_table import read_configurations
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.recording import Recording, Topic, session, write_bag
from urdfcal.simulate.truth import TrueRobot, add_pose_noise, perturb_robot, random_configs

ROOT = Path(__file__).resolve().parents[1]
URDF = "sample_robots/puma560.urdf"
LAG_S = 0.35
COMMANDS = {
    "plan": "urdfcal plan sample_robots/puma560.urdf -o {out}/poses.csv --random 40 --force",
    "extract": "urdfcal extract sample_robots/puma560.urdf {out}/session -o {out}/data.csv "
    "--pose-topic /tracker/tool --lag 0.35 --split-every 4 --force",
    "fit": "urdfcal fit sample_robots/puma560.urdf {out}/data.csv "
    "-o {out}/puma560_calibrated.urdf --report {out}/report.json "
    "--overlay {out}/calibration.yaml --force",
    "check": "urdfcal check {out}/puma560_calibrated.urdf {out}/data.csv "
    "--world-T-base {out}/report.json --split test",
    # load_yaml reads a relative path from the xacro file's folder ({out}), not from here
    "xacro": "xacro {out}/puma560.urdf.xacro calibration:=calibration.yaml",
    "diff": "urdfcal diff {out}/puma560_calibrated.urdf {out}/puma560_from_xacro.urdf",
}
XACRO_NS = "http://www.ros.org/wiki/xacro"


def run(name: str, out: Path) -> None:
    command = COMMANDS[name].format(out=out)
    print(f"\n$ {command}", flush=True)
    status = main(shlex.split(command)[1:])
    if status:
        raise SystemExit(f"{name} failed with exit status {status}")


def record(out: Path, seed: int = 7) -> TrueRobot:
    """Write the session through the planned poses as a ROS 2 MCAP bag ``out/session``;
    return the true robot."""
    chain = load_chain(ROOT / URDF)
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    poses = read_configurations(out / "poses.csv", chain.joints)
    hold, move = 2.0, 1.5
    t, q, _ = session(poses, hold_s=hold, move_s=move, rate_hz=100.0)
    joints = np.c_[q + rng.normal(0.0, 2e-6, q.shape), np.full(len(t), 0.04)]
    tm, qm, _ = session(poses, hold_s=hold, move_s=move, rate_hz=60.0)
    tracker = add_pose_noise(truth.world_T_base @ truth.chain.fk(qm), rng, 0.05, 0.1)
    keep, kept = rng.random(len(t)) > 0.05, rng.random(len(tm)) > 0.05
    recording = Recording(
        t=t[keep],
        names=[*chain.names, "gripper_finger_joint"],
        positions=joints[keep],
        topics=[
            Topic("/tracker/tool", "geometry_msgs/msg/PoseStamped", tm[kept] + LAG_S, tracker[kept])
        ],
    )
    if (out / "session").exists():
        shutil.rmtree(out / "session")
    write_bag(out / "session", recording, "mcap")
    print(f"\nwrote {out}/session: a {t[-1]:.0f} s session through {len(poses)} poses")
    return truth


def xacro_from_overlay(out: Path) -> None:
    """Write a xacro version of the URDF whose changed joints take their origins from the
    overlay, and expand it with the xacro package's command (into puma560_from_xacro.urdf)."""
    write_xacro(out)
    command = COMMANDS["xacro"].format(out=out)
    print(f"\n$ {command} > {out}/puma560_from_xacro.urdf", flush=True)
    xacro = Path(sys.executable).with_name("xacro")  # the xacro package's console script
    with open(out / "puma560_from_xacro.urdf", "wb") as urdf:
        subprocess.run([str(xacro), *shlex.split(command)[1:]], stdout=urdf, check=True)


def write_xacro(out: Path) -> None:
    """``out``/puma560.urdf.xacro: the URDF whose joints changed in ``out``/calibration.yaml
    take their origins from it (``xacro.load_yaml('$(arg calibration)')``)."""
    changed = yaml.safe_load((out / "calibration.yaml").read_text())["joints"]
    root = etree.fromstring((ROOT / URDF).read_bytes())
    robot = etree.Element("robot", root.attrib, nsmap={"xacro": XACRO_NS})
    robot.append(etree.Element(f"{{{XACRO_NS}}}arg", name="calibration", default=""))
    load = "${xacro.load_yaml('$(arg calibration)')}"
    robot.append(etree.Element(f"{{{XACRO_NS}}}property", name="cal", value=load))
    robot.extend(root)
    for joint in robot.iter("joint"):
        name = joint.get("name")
        if name in changed:
            for key in ("xyz", "rpy"):
                joint.find("origin").set(key, f"${{cal['joints']['{name}']['{key}']}}")
    (out / "puma560.urdf.xacro").write_bytes(
        etree.tostring(robot, xml_declaration=True, encoding="utf-8")
    )


def true_error_mm(out: Path, truth) -> float:
    """Mean 3-D tip error (mm) of the calibrated URDF with its world_T_base against the true
    robot on 1000 random poses."""
    chain = load_chain(out / "puma560_calibrated.urdf")
    q = random_configs(chain, 1000, np.random.default_rng(0))
    world_T_base = np.array(yaml.safe_load((out / "report.json").read_text())["world_T_base"])
    predicted = world_T_base @ chain.fk(q)
    actual = truth.world_T_base @ truth.chain.fk(q)
    return float(np.mean(np.linalg.norm(predicted[:, :3, 3] - actual[:, :3, 3], axis=1))) * 1e3


def loop(out: Path) -> float:
    """Run every step in ``out`` (a folder relative to the repository root, or absolute);
    return the calibrated robot's mean true error, mm."""
    os.chdir(ROOT)
    out.mkdir(parents=True, exist_ok=True)
    run("plan", out)
    truth = record(out)
    for step in ("extract", "fit", "check"):
        run(step, out)
    xacro_from_overlay(out)
    run("diff", out)
    error = true_error_mm(out, truth)
    print(f"\ncalibrated robot against the truth: mean tip error {error:.4f} mm")
    return error


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("build/loop"))
    loop(parser.parse_args().out)
