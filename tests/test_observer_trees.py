"""One head camera watching both grippers (issue 20: ``--observer LINK`` with several
``--tip``): noise-free rows recovered through both observer → tip paths of the written
URDF (yourdfpy), the shared head fitted once, the errors, and ``plan`` in view."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yourdfpy

import urdfcal
from urdfcal.cli import main
from urdfcal.data.measurements import Measurements
from urdfcal.data.tree_data import TIP_COLUMN, TreeData
from urdfcal.data.writer import write_measurements
from urdfcal.simulate.tree_truth import tree_configs

URDF = "tests/fixtures/dual_arm_head.urdf"
OBSERVER = "head_camera_optical_frame"
TIPS = ("left_target", "right_target")
HEAD = ("head_tilt_joint", "head_pan_joint")


@pytest.fixture(scope="module")
def tree():
    return urdfcal.load_tree_robot(URDF, None, TIPS, observer=OBSERVER)


@pytest.fixture(scope="module")
def noise_free(tree):
    sim = urdfcal.simulate_tree(tree, rows=48, test=0, seed=3, noise_mm=0.0, noise_deg=0.0)
    cal = urdfcal.fit_tree(tree, sim.measured, sigma_mm=0.1, sigma_deg=0.05, model="full")
    return sim, cal


def _observer_T_tip(text: bytes, tree, q: np.ndarray, k: int) -> np.ndarray:
    """(N, 4, 4) tip k in the observer frame by yourdfpy's own FK of URDF ``text``."""
    urdf = yourdfpy.URDF.load(
        __import__("io").BytesIO(text), build_scene_graph=True, load_meshes=False
    )
    out = []
    for row in q:
        cfg = {name: v for name, v in zip(tree.joint_names, row, strict=True) if np.isfinite(v)}
        urdf.update_cfg(cfg)
        out.append(urdf.get_transform(TIPS[k], OBSERVER))
    return np.array(out)


def _both_paths(tree, written: bytes, truth: bytes, q: np.ndarray):
    """(k, observer_T_tip (N, 4, 4) by URDF ``written``, the same by ``truth``) of each tip k
    at configurations q, by yourdfpy's FK, the other tips' joints left out."""
    for k in range(len(TIPS)):
        mine = np.where(np.isin(np.arange(len(tree.joint_names)), tree.columns(k)), q, np.nan)
        yield k, _observer_T_tip(written, tree, mine, k), _observer_T_tip(truth, tree, mine, k)


def test_load_names_the_shared_joints(tree):
    assert tree.joint_names[:3] == (*HEAD, "torso_yaw")
    assert tree.trunk == 3 and tree.above == ("torso_lift",)
    assert [c.ancestor for c in tree.paths] == ["torso_lift_link"] * 2


def test_noise_free_poses_recovered_through_both_paths(tree, noise_free):
    sim, cal = noise_free
    q, _ = tree_configs(tree, 12, np.random.default_rng(9))
    for _, got, true in _both_paths(tree, cal.export.text, sim.truth.text, q):
        assert np.max(np.abs(got[:, :3, 3] - true[:, :3, 3])) < 1e-9
        assert np.max(np.abs(got[:, :3, :3] - true[:, :3, :3])) < 1e-9
    # head, camera mount and targets free; the head and torso yaw fitted once
    origins = cal.export.origins
    assert {"head_camera_optical_joint", *HEAD, "left_target_joint", "right_target_joint"} <= set(
        origins
    )
    head = [n for n in cal.fit.names if n.split(".")[0] in HEAD]
    assert head and not any("@" in n for n in head)
    left, right = (set(cal.report["tips"][t]["parameters"]) for t in TIPS)
    assert set(head) <= left & right
    assert cal.report["observer"]["shared_joints"] == [*HEAD, "torso_yaw"]
    assert cal.report["observer"]["left_alone"] == ["torso_lift"]
    assert any("torso_lift" in w for w in cal.warnings)
    assert "torso_lift" not in origins


def test_untouched_joints_keep_their_bytes(noise_free):
    _, cal = noise_free
    source = open(URDF, "rb").read()
    start = source.index(b'<joint name="torso_lift"')
    block = source[start : source.index(b"</joint>", start)]
    assert block in cal.export.text
    assert cal.report["tips"]["left_target"]["export_check"]["max_position_mm"] < 1e-6


def test_noise_free_positions_recovered(tree):
    sim = urdfcal.simulate_tree(
        tree, rows=48, test=0, seed=2, noise_mm=0.0, noise_deg=0.0, position_only=True
    )
    cal = urdfcal.fit_tree(tree, sim.measured, sigma_mm=0.1, model="full")
    q, _ = tree_configs(tree, 6, np.random.default_rng(1))
    for _, got, true in _both_paths(tree, cal.export.text, sim.truth.text, q):
        assert np.max(np.abs(got[:, :3, 3] - true[:, :3, 3])) < 1e-9


def _target_rows(tree, sim, targets):
    """Target rows of the true tree: each tip's targets (tip frame, m) in the observer frame,
    the other tip's cells empty."""
    truth = sim.truth.tree
    q, tip = sim.measured.data.q, sim.measured.tip
    ids = [t for k in range(2) for t in targets[k]]
    points = np.full((len(q), len(ids), 3), np.nan)
    start = 0
    for k in range(2):
        rows = tip == k
        T = truth.chains[k].fk(q[rows][:, tree.columns(k)])
        local = np.array(list(targets[k].values()))
        at = np.einsum("nij,kj->nki", T[:, :3, :3], local) + T[:, None, :3, 3]
        points[np.ix_(rows, range(start, start + len(local)))] = at
        start += len(local)
    data = Measurements.of_rows(tree.joints, q, points=points, target_ids=tuple(ids))
    return TreeData(data, tip)


def test_noise_free_targets_recovered(tree, noise_free):
    sim, _ = noise_free
    targets = [
        {"l1": [0.02, 0.01, 0.0], "l2": [-0.03, 0.02, 0.01]},
        {"r1": [0.0, 0.03, 0.0], "r2": [0.02, -0.02, 0.0], "r3": [0.0, 0.0, 0.02]},
    ]
    measured = _target_rows(tree, sim, targets)
    cal = urdfcal.fit_tree(tree, measured, sigma_mm=0.1, model="full")
    q, _ = tree_configs(tree, 6, np.random.default_rng(4))
    for k, got, true in _both_paths(tree, cal.export.text, sim.truth.text, q):
        assert list(cal.report["tips"][TIPS[k]]["targets"]) == list(targets[k])
        fitted = cal.fit.targets[k] * 1000.0
        local = np.array(list(targets[k].values()))
        a = np.einsum("nij,kj->nki", got[:, :3, :3], fitted / 1000.0) + got[:, None, :3, 3]
        b = np.einsum("nij,kj->nki", true[:, :3, :3], local) + true[:, None, :3, 3]
        assert np.max(np.abs(a - b)) < 1e-9


def _csv(tmp_path, tree, measured: TreeData, name="rows.csv"):
    path = tmp_path / name
    tips = np.asarray(tree.tips, dtype=object)[measured.tip].astype(str)
    text = write_measurements(path, measured.data, extra_columns={TIP_COLUMN: tips})
    path.write_text(text)
    return path


def test_head_that_never_moves_is_named(tree, noise_free):
    sim, _ = noise_free
    q = sim.measured.data.q.copy()
    q[:, :2] = 0.2  # the head's tilt and pan held
    poses = np.zeros((len(q), 4, 4))
    for k in range(2):
        rows = sim.measured.tip == k
        poses[rows] = tree.chains[k].fk(q[rows][:, tree.columns(k)])
    data = Measurements.of_rows(tree.joints, q, poses=poses)
    with pytest.raises(urdfcal.IdentificationError, match="head_(tilt|pan)_joint.*never move"):
        urdfcal.fit_tree(tree, TreeData(data, sim.measured.tip), sigma_mm=0.1, sigma_deg=0.05)


def test_tip_without_rows_and_unseen_target_are_errors(tree, noise_free, tmp_path):
    sim, _ = noise_free
    left = sim.measured.tip == 0
    only_left = TreeData(sim.measured.data.select(left), sim.measured.tip[left])
    path = _csv(tmp_path, tree, only_left)
    with pytest.raises(urdfcal.MeasurementError, match="no train row measures tip 'right_target'"):
        urdfcal.read_tree_measurements(path, tree)
    targets = [{"l1": [0.02, 0.01, 0.0]}, {"r1": [0.0, 0.03, 0.0], "r9": [0.0, 0.0, 0.02]}]
    measured = _target_rows(tree, sim, targets)
    measured.data.points[:, 2] = np.nan  # r9 never seen
    path = _csv(tmp_path, tree, measured, "targets.csv")
    with pytest.raises(urdfcal.MeasurementError, match=f"r9 never seen by '{OBSERVER}'"):
        urdfcal.read_tree_measurements(path, tree)


def test_cli_fit_check_and_refusals(tmp_path, capsys):
    data = "tests/fixtures/dual_arm_head.csv"  # the ready file (60 + 20 rows, noisy)
    argv = ["--observer", OBSERVER, "--tip", TIPS[0], "--tip", TIPS[1]]
    out = tmp_path / "cal.urdf"
    report = tmp_path / "r.json"
    fit = ["fit", URDF, data, *argv, "-o", str(out), "--report", str(report), "--model", "full"]
    assert main(fit) == 0
    printed = capsys.readouterr().out
    assert "seen by head_camera_optical_frame" in printed and "test: 10 rows" in printed
    written = __import__("json").loads(report.read_text())
    for tip in TIPS:  # 0.1 mm uniform noise: the held-out targets within a few tenths
        assert written["tips"][tip]["test"]["position_rms_mm"] < 0.3
    assert main(["check", str(out), data, *argv]) == 0
    checked = capsys.readouterr().out
    assert "frame of head_camera_optical_frame" in checked
    for tip in TIPS:  # the written URDF in the camera frame, nothing registered: the fit's
        rms = written["tips"][tip]["train"]["position_rms_mm"]
        assert f"{tip} train: 30 rows, position RMS {rms:.4g} mm" in checked
    bad = tmp_path / "bad.urdf"  # (--sigma-mm X,Y,Z: test_observer_tree_axes.py)
    assert main(["fit", URDF, data, *argv, "-o", str(bad), "--base", "base_link"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and not bad.exists()


def test_plan_rows_in_view(tree):
    fov, distance, facing = (60.0, 45.0), (0.3, 1.5), 80.0
    plan = urdfcal.plan_tree(
        tree,
        30,
        np.random.default_rng(2),
        candidates=120,
        fov_deg=fov,
        range_m=distance,
        facing_deg=facing,
    )
    text = open(URDF, "rb").read()
    assert set(plan.tip) == {0, 1}
    for k in range(2):
        T = _observer_T_tip(text, tree, plan.q[plan.tip == k], k)
        p = T[:, :3, 3]
        assert np.all(p[:, 2] > 0)
        assert np.all(np.degrees(np.arctan2(np.abs(p[:, 0]), p[:, 2])) <= fov[0] / 2)
        assert np.all(np.degrees(np.arctan2(np.abs(p[:, 1]), p[:, 2])) <= fov[1] / 2)
        d = np.linalg.norm(p, axis=1)
        assert np.all((d >= distance[0]) & (d <= distance[1]))
        cos = -np.einsum("ni,ni->n", T[:, :3, 2], p) / d
        assert np.all(np.degrees(np.arccos(np.clip(cos, -1, 1))) <= facing)


def test_overlay_carries_every_changed_joint_and_docstring_runs(noise_free, monkeypatch):
    import doctest

    import yaml

    from urdfcal.identify import tree_calibrated

    _, cal = noise_free
    joints = yaml.safe_load(cal.overlay())["joints"]
    assert set(joints) == set(cal.export.origins)
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    result = doctest.testmod(tree_calibrated, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted >= 3


def test_observer_without_shared_joints_and_observer_on_a_joint():
    """An observer on the chest (no joint shared by the paths: each arm's base is its own)
    is recovered; an observer that is a moving joint's child cannot hold a sensor frame."""
    tree = urdfcal.load_tree_robot(URDF, None, TIPS, observer="chest_link")
    assert tree.trunk == 0
    sim = urdfcal.simulate_tree(tree, rows=40, test=0, seed=2, noise_mm=0.0, noise_deg=0.0)
    cal = urdfcal.fit_tree(tree, sim.measured, sigma_mm=0.1, sigma_deg=0.05, model="full")
    written, truth = tree.reread(urdfcal_document(cal.export.text)), sim.truth.tree
    q, _ = tree_configs(tree, 20, np.random.default_rng(1))
    for k in range(2):
        qk = q[:, tree.columns(k)]
        assert np.max(np.abs(written.chains[k].fk(qk) - truth.chains[k].fk(qk))) < 1e-9
    head = urdfcal.load_tree_robot(URDF, None, TIPS, observer="head_tilt_link")
    sim = urdfcal.simulate_tree(head, rows=8, test=0, seed=2)
    with pytest.raises(urdfcal.UrdfError, match="child of joint 'head_tilt_joint'"):
        urdfcal.fit_tree(head, sim.measured, sigma_mm=0.1, sigma_deg=0.05)


def urdfcal_document(text: bytes):
    from urdfcal.robot.document import parse_document

    return parse_document(text, Path(URDF))


@pytest.mark.parametrize(
    ("tips", "message"),
    [
        (  # on the way from the camera up to the arms' common ancestor
            ("left_target", "head_pan_link"),
            "tip 'head_pan_link' lies on the chain from 'head_camera_optical_frame' to tip "
            "'left_target'; give tips on separate branches (or fit that chain alone)",
        ),
        (  # the ancestor itself
            ("torso_lift_link", "left_target"),
            "tip 'torso_lift_link' lies on the chain from 'head_camera_optical_frame' to tip "
            "'left_target'; give tips on separate branches (or fit that chain alone)",
        ),
        (  # off the right arm's path, no joint below the shared ones
            ("left_mount_link", "right_target"),
            "tip 'left_mount_link' adds no actuated joint below the joints the chains from "
            "'head_camera_optical_frame' share (head_tilt_joint, head_pan_joint, torso_yaw); "
            "give tips on separate branches",
        ),
    ],
)
def test_tips_that_are_no_branches_are_one_line(tips, message):
    from urdfcal.robot.observer_tree import load_observer_tree

    with pytest.raises(urdfcal.UrdfError) as err:
        load_observer_tree(URDF, OBSERVER, tips)
    assert str(err.value) == f"dual_arm_head.urdf: {message}"
