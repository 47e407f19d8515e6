"""One check of the noise stds (:func:`urdfcal.identify.noise.checked_stds`): every public
entry point that takes ``sigma_mm`` / ``sigma_deg`` refuses 0, -1, NaN, inf and a wrong
count with the same one-line NoiseStdError (a MeasurementError and a ValueError), and the
CLI's ``--sigma-mm`` / ``--sigma-deg`` exit 2 with that line and write nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest

import urdfcal
from tests.test_observer_trees import OBSERVER, TIPS, URDF
from urdfcal.cli import main
from urdfcal.errors import MeasurementError, NoiseStdError, UrdfcalError
from urdfcal.identify.jacobian import design_jacobian
from urdfcal.identify.least_squares import refine
from urdfcal.identify.noise import checked_stds
from urdfcal.model.cpc import CpcModel

PUMA = "sample_robots/puma560.urdf"
PUMA_CSV = "sample_robots/puma560.csv"
TREE_CSV = "tests/fixtures/dual_arm_head.csv"
TREE_ARGV = ["--observer", OBSERVER, "--tip", TIPS[0], "--tip", TIPS[1]]
MM = "sigma_mm takes one positive std (mm) or three (x, y, z of the camera or observer frame)"
DEG = "sigma_deg takes one positive std (deg)"
#: Bad values and how the message shows them.
BAD = [(0.0, "0"), (-1.0, "-1"), (math.nan, "nan"), (math.inf, "inf"), ((0.1, 0.2), "(0.1, 0.2)")]


@pytest.fixture(scope="module")
def puma():
    return urdfcal.load_robot(PUMA)


@pytest.fixture(scope="module")
def tree():
    return urdfcal.load_tree_robot(URDF, None, TIPS, observer=OBSERVER)


def _entry_points(puma, tree):
    """(name, call(**stds)) of every public call that takes the noise stds."""
    rng = np.random.default_rng(0)
    chain, model = puma.chain, CpcModel.from_chain(puma.chain)
    q = np.zeros((4, chain.n))
    data = urdfcal.read_measurements(PUMA_CSV, puma)
    rows = urdfcal.read_tree_measurements(TREE_CSV, tree)
    return [
        ("plan_d_optimal", lambda **s: urdfcal.plan_d_optimal(chain, 12, rng, **s)),
        ("plan_per_joint", lambda **s: urdfcal.plan_per_joint(chain, 3, rng, **s)),
        ("plan_tree", lambda **s: urdfcal.plan_tree(tree, 24, rng, candidates=20, **s)),
        ("PlanOptions", lambda **s: urdfcal.PlanOptions(random=12, **s).checked()),
        ("plan_poses", lambda **s: urdfcal.plan_poses(puma, urdfcal.PlanOptions(random=12, **s))),
        ("design_jacobian", lambda **s: design_jacobian(model, q, pose=True, **s)),
        ("fit", lambda **s: urdfcal.fit(puma, data, urdfcal.FitOptions(**s))),
        ("fit tree", lambda **s: urdfcal.fit(tree, rows, urdfcal.FitOptions(**s))),
        ("fit_tree", lambda **s: urdfcal.fit_tree(tree, rows, **s)),
        ("refine", lambda **s: refine(model, data, **s)),
    ]


def test_every_entry_point_refuses_bad_stds_in_one_wording(puma, tree):
    for name, call in _entry_points(puma, tree):
        for option, words in (("sigma_mm", MM), ("sigma_deg", DEG)):
            for value, shown in BAD:
                with pytest.raises(NoiseStdError) as caught:
                    call(**{option: value})
                assert str(caught.value) == f"{words}, not {shown}", (name, option, value)
                assert isinstance(caught.value, (MeasurementError, ValueError, UrdfcalError))


def test_the_check_passes_good_stds_as_floats():
    assert checked_stds(0.1, 0.05) == (0.1, 0.05)
    assert checked_stds((0.1, 0.1, 0.5)) == ((0.1, 0.1, 0.5), None)
    assert checked_stds(np.array([0.2]), None) == (0.2, None)  # one value in an array
    assert checked_stds(None, None) == (None, None)  # not given: estimated
    with pytest.raises(NoiseStdError, match=r"^sigma_mm takes one positive std \(mm\), not \("):
        checked_stds((0.1, 0.1, 0.5), three=False)  # where the caller takes one only
    with pytest.raises(NoiseStdError, match=r"not '0\.1'$"):
        checked_stds("0.1")  # type: ignore[arg-type]
    with pytest.raises(NoiseStdError) as caught:
        checked_stds(None, (0.1, 0.2))  # type: ignore[arg-type]
    assert str(caught.value) == f"{DEG}, not (0.1, 0.2)"


def test_contact_design_takes_one_position_std(puma):
    model = CpcModel.from_chain(puma.chain)
    q, planes = np.zeros((3, puma.chain.n)), np.array([[0.0, 0.0, 1.0, 0.2]])
    contact = {"contact_kind": "plane", "contact": np.zeros(3, int), "planes": planes}
    for bad, shown in ((0.0, "0"), ((0.1, 0.1, 0.3), "(0.1, 0.1, 0.3)")):
        with pytest.raises(NoiseStdError) as caught:
            design_jacobian(model, q, pose=False, sigma_mm=bad, **contact)
        assert str(caught.value) == f"sigma_mm takes one positive std (mm), not {shown}"


@pytest.mark.parametrize(
    ("argv", "flag", "words", "shown"),
    [
        (["plan", PUMA, "-o", "{out}"], "--sigma-mm", MM, "0"),
        (["plan", PUMA, "-o", "{out}"], "--sigma-deg", DEG, "0"),
        (["plan", URDF, *TREE_ARGV, "-o", "{out}"], "--sigma-mm", MM, "0"),
        (["fit", PUMA, PUMA_CSV, "-o", "{out}"], "--sigma-mm", MM, "0"),
        (["fit", PUMA, PUMA_CSV, "-o", "{out}"], "--sigma-deg", DEG, "0"),
    ],
    ids=["plan-mm", "plan-deg", "tree-plan-mm", "fit-mm", "fit-deg"],
)
def test_cli_refuses_a_zero_std_in_the_same_words(tmp_path, capsys, argv, flag, words, shown):
    out = tmp_path / "out.csv"
    argv = [a.replace("{out}", str(out)) for a in argv]
    assert main([*argv, flag, "0"]) == 2
    err = capsys.readouterr().err
    command = argv[0]
    said = f"urdfcal: error: argument {flag}: {words}, not {shown} (see `urdfcal {command} --help`)"
    assert err == said + "\n" and "Traceback" not in err
    assert not out.exists()
