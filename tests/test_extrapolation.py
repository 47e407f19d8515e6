"""Model selection that is honest about extrapolation (issue 17 item 2): with a known true
robot and train postures in part of each joint's range, the default fit's model has a lower
error over the whole joint range than the complete set; where the data cover the ranges it
is the complete set. Problems from ``scripts/extrapolation.py`` (seeded)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from urdfcal.identify.calibrate import calibrate
from urdfcal.identify.selection import LIMITS_GAIN, NEGLIGIBLE_SHRINKAGE
from urdfcal.simulate.truth import random_configs

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "extrapolation.py"


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("extrapolation_study", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


def _limits(problem, seed: int) -> np.ndarray:
    return random_configs(problem.chain, 2000, np.random.default_rng(10_000 + seed), margin=0.0)


def test_half_the_range_few_rows_the_prior_beats_the_complete_set(study):
    """15 postures in the middle half of every range, 1 mm: the evidence prior is kept and
    its error over the joint limits is clearly below the complete set's."""
    problem = study.simulate("puma560", "points", 15, "middle", 2, noise_scale=2.0)
    limits = _limits(problem, 2)
    auto = calibrate(problem.chain, problem.train, compliance="off")  # the same -o model
    full = calibrate(problem.chain, problem.train, model="full", compliance="off")
    assert "prior" in auto.selection
    auto_rms, full_rms = (study.rms_error(problem, c, limits) for c in (auto, full))
    assert auto_rms < 0.85 * full_rms, (auto_rms, full_rms)


def test_a_narrow_wrist_keeps_the_prior_for_the_joint_limits(study):
    """30 postures, the last two joints in a fifth of their ranges: the mean shrinkage is
    negligible (the old rule fitted the complete set), but the prior lowers the predicted
    error over the limits by more than LIMITS_GAIN, and so the true one."""
    problem = study.simulate("arm7", "points", 30, "wrist", 1)
    limits = _limits(problem, 1)
    auto = calibrate(problem.chain, problem.train, compliance="off")  # the same -o model
    full = calibrate(problem.chain, problem.train, model="full", compliance="off")
    selection = auto.selection
    assert selection["mean_shrinkage"] < NEGLIGIBLE_SHRINKAGE and "prior" in selection
    predicted = selection["predicted_limits_mm"]
    assert predicted["prior"] < (1.0 - LIMITS_GAIN) * predicted["complete"]
    assert "joint limits" in selection["decision"]
    auto_rms, full_rms = (study.rms_error(problem, c, limits) for c in (auto, full))
    assert auto_rms < 0.95 * full_rms, (auto_rms, full_rms)
    # the prediction of the complete set's error over the limits is of the right size
    assert 0.5 < predicted["complete"] / full_rms < 2.0


def test_data_over_the_whole_ranges_free_everything(study):
    """30 pose rows over the whole ranges: no gain over the limits, the complete set."""
    problem = study.simulate("puma560", "pose", 30, "full", 0)
    auto = calibrate(problem.chain, problem.train, compliance="off")  # the same -o model
    selection = auto.selection
    assert "prior" not in selection
    predicted = selection["predicted_limits_mm"]
    assert math.isclose(predicted["prior"], predicted["complete"], rel_tol=LIMITS_GAIN)
    assert auto.refinement.effective_parameters == auto.refinement.n_parameters
