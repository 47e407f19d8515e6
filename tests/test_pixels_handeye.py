"""The done-when of issue 21 beside OpenCV, as the README's table states it
(``scripts/handeye_compare.py --seeds 5``): on corners of a robot off by about 1 mm and
0.1° with 0.3 px noise, urdfcal's mean camera mount error (in the frames that data can
determine) and held-out camera pose error are within 1/3 of the best OpenCV hand-eye
method's, and its held-out reprojection within 1.2 times the noise."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cv2")

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "handeye_compare.py"


@pytest.mark.slow
def test_urdfcal_beats_opencv_hand_eye():
    spec = importlib.util.spec_from_file_location("handeye_compare", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    chain = module.load_chain(SCRIPT.parents[1] / "sample_robots" / "puma560.urdf")
    runs = [module.one_seed(chain, seed, 30, 20, 0.3) for seed in range(5)]
    mean = {name: np.mean([run[name] for run in runs], axis=0) for name in runs[0]}
    opencv = np.array([mean[name] for name in (*module.HAND_EYE, *module.ROBOT_WORLD)])
    ours = mean["urdfcal"]
    # columns: mount mm, deg (true tip link), mount mm, deg (URDF frames), pose mm, deg, px
    for column in (2, 3, 4, 5):
        assert ours[column] < opencv[:, column].min() / 3
    assert ours[6] < 1.2 * 0.3
