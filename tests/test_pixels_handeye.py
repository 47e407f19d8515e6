"""The done-when of issue 21 beside OpenCV, as the README's tables state it
(``scripts/handeye_compare.py --seeds 5``, with and without ``--images-rendered``): on a
robot off by about 1 mm and 0.1°, urdfcal's mean camera mount error (in the frames that
data can determine) and held-out camera pose error are within 1/3 of the best OpenCV
hand-eye method's, and its held-out reprojection within 1.2 times the noise: 0.3 px on
projected corners, or the rendering noise of corners detected in rendered images."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cv2")

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "handeye_compare.py"


def _means(grey_noise: float | None) -> tuple[dict, np.ndarray]:
    """{method: mean scores over 5 seeds}, and OpenCV's seven methods' means (7, columns)."""
    spec = importlib.util.spec_from_file_location("handeye_compare", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    chain = module.load_chain(SCRIPT.parents[1] / "sample_robots" / "puma560.urdf")
    runs = [module.one_seed(chain, seed, 30, 20, 0.3, grey_noise)[0] for seed in range(5)]
    mean = {name: np.mean([run[name] for run in runs], axis=0) for name in runs[0]}
    return mean, np.array([mean[name] for name in (*module.HAND_EYE, *module.ROBOT_WORLD)])


@pytest.mark.slow
def test_urdfcal_beats_opencv_hand_eye():
    mean, opencv = _means(None)
    ours = mean["urdfcal"]
    # columns: mount mm, deg (true tip link), mount mm, deg (URDF frames), pose mm, deg, px
    for column in (2, 3, 4, 5):
        assert ours[column] < opencv[:, column].min() / 3
    assert ours[6] < 1.2 * 0.3


@pytest.mark.slow
def test_urdfcal_beats_opencv_hand_eye_on_detected_corners():
    mean, opencv = _means(5.0)
    ours = mean["urdfcal"]
    for column in (2, 3, 4, 5):
        assert ours[column] < opencv[:, column].min() / 3
    assert ours[7] < 1.2  # held-out reprojection over the rendering noise
