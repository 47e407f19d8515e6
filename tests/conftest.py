"""Shared fixtures: the bundled sample robots and the real-robot URDF fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_robots"
FIXTURES = ROOT / "tests" / "fixtures"
SHARED = ROOT.parent / "shared"

#: The sample robots of two chains (an observer link watching a tip link, issue 20): their
#: own tests (tests/test_observer*.py), not the single chains' base -> tool0.
OBSERVER_SAMPLES = ("mobile_manipulator",)
#: (URDF path, base, tip) of every robot the tests calibrate.
ROBOTS = {
    **{
        p.stem: (p, None, "tool0")
        for p in sorted(SAMPLES.glob("*.urdf"))
        if p.stem not in OBSERVER_SAMPLES
    },
    "ur5": (FIXTURES / "ur5_robot.urdf", "base_link", "tool0"),
    "panda": (FIXTURES / "panda.urdf", "panda_link0", "panda_hand_tcp"),
    "iiwa": (FIXTURES / "kuka_iiwa_model.urdf", "lbr_iiwa_link_0", "lbr_iiwa_link_7"),
}


def robot_ids() -> list[str]:
    return sorted(ROBOTS)


@pytest.fixture(params=robot_ids())
def robot(request):
    """(name, Chain) of each sample robot."""
    from urdfcal.robot.chain import load_chain

    path, base, tip = ROBOTS[request.param]
    return request.param, load_chain(path, base=base, tip=tip)
