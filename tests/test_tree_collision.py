"""``plan --tip A --tip B --avoid-collisions`` (and ``--check``): the rows of a tree, a world
tree of two arms and a head camera watching both, give every joint of the tree and are free
by python-fcl run directly on the URDF's exact primitives at the full configuration
(tests/test_collision.py's Independent checker)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES
from test_collision import Independent

import urdfcal
from urdfcal.cli import main
from urdfcal.design.collision import Cell
from urdfcal.design.tree_collision import check_tree_rows, load_tree_collision_model
from urdfcal.errors import UrdfError
from urdfcal.simulate.truth import random_configs

ARMS = FIXTURES / "dual_arm_collision.urdf"
HEAD = FIXTURES / "dual_arm_head_collision.urdf"
ARM_TIPS = ("left_tool", "right_tool")
TARGETS = ("left_target", "right_target")
CAMERA = "head_camera_optical_frame"
BOX = (0.3, -1.0, 0.0, 1.0, 1.0, 0.3)  # a low table in front of the robot (base frame, m)
#: Pairs touching at the default pose (the wrist's two cylinders), allowed by the model.
DEFAULT = {("left_link3", "left_link5"), ("right_link3", "right_link5")}


@pytest.fixture(autouse=True)
def fewer_prediction_poses(monkeypatch):
    """The predicted accuracy over 200 free configurations per tip, not 1000 (quick)."""
    monkeypatch.setattr("urdfcal.design.tree_plan.ACCURACY_POSES", 200)


def _tree(path, tips, observer=None):
    return urdfcal.load_tree_robot(path, None, tips, observer=observer)


def _checker(path, tree) -> Independent:
    """The independent check on every joint of the tree, base_link's frame; the links
    joined through a link without geometry (the arms' mounts) and the default pairs
    allowed, as the model's allowed pairs say."""
    check = Independent(path, "base_link", list(tree.joint_names))
    check.adjacent |= {frozenset(("chest_link", f"{s}_link1")) for s in ("left", "right")}
    check.adjacent |= {frozenset(pair) for pair in DEFAULT}
    return check


@pytest.fixture(scope="module")
def arms():
    tree = _tree(ARMS, ARM_TIPS)
    cell = Cell(clearance=0.005, floor=0.0, keep_out=(BOX,))
    return tree, load_tree_collision_model(tree, cell=cell, samples=200), _checker(ARMS, tree)


def _free(check: Independent, q: np.ndarray, **cell) -> bool:
    return not check.hits(q, on_floor={"base_link"}, **cell)


def test_the_model_moves_every_link_of_the_tree(arms):
    tree, model, check = arms
    assert model.chain.names == list(tree.joint_names) and model.chain.base == "base_link"
    reasons = {pair: why for pair, why in model.allowed.items() if why != "adjacent"}
    assert reasons == dict.fromkeys(DEFAULT, "default")
    shaped = {s.link for s in model.shapes}
    assert {tuple(sorted(p)) for p in check.adjacent if p <= shaped} == set(model.allowed)
    assert model.on_floor == {"base_link"}
    q = random_configs(model.chain, 200, np.random.default_rng(3))
    plain = load_tree_collision_model(tree, samples=200)
    ours = plain.collisions(q)
    exact = [check.hits(row) for row in q]
    assert np.mean([bool(h) for h in exact]) > 0.25  # random whole-robot poses collide often
    for row_ours, row_exact in zip(ours, exact, strict=True):
        assert {tuple(sorted(t.split(" / "))) for t in row_ours} >= row_exact
    assert sum(bool(h) for h in ours) - sum(bool(h) for h in exact) <= 5
    # the arms collide with each other too (3 of these 200), and the model sees it
    between = [
        {(a, b) for a, b in h if a.startswith("left") and b.startswith("right")} for h in exact
    ]
    assert sum(map(bool, between)) >= 2
    for hits, row_ours in zip(between, ours, strict=True):
        assert {f"{a} / {b}" for a, b in hits} <= set(row_ours)


def test_planned_rows_give_every_joint_and_are_free(arms):
    tree, model, check = arms
    plan = urdfcal.plan_tree(tree, 30, np.random.default_rng(1), candidates=100, collision=model)
    assert plan.q.shape == (30, len(tree.joints)) and np.all(np.isfinite(plan.q))
    assert set(plan.tip) == {0, 1}
    for row in plan.q:
        assert _free(check, row, floor=0.0, boxes=(BOX,), clearance=0.005)
    lo = np.array([j.lower for j in tree.joints])
    hi = np.array([j.upper for j in tree.joints])
    assert np.all((plan.q >= lo) & (plan.q <= hi))
    assert len(plan.notes) == 2 and "candidates are the free ones of" in plan.notes[0]
    header = plan.csv_text().splitlines()[0].split(",")
    assert header == [*tree.joint_names, "tip"]
    assert all("," * 2 not in line for line in plan.csv_text().splitlines()[1:])


def test_observer_rows_are_in_view_and_free(tmp_path):
    tree = _tree(HEAD, TARGETS, CAMERA)
    model = load_tree_collision_model(tree, cell=Cell(floor=0.0), samples=200)
    assert model.chain.base == "base_link"  # the cell in the root's frame
    assert "torso_lift" not in model.chain.names  # above the common ancestors: at its default
    fov, distance = (60.0, 45.0), (0.3, 1.5)
    plan = urdfcal.plan_tree(
        tree,
        30,
        np.random.default_rng(2),
        candidates=100,
        fov_deg=fov,
        range_m=distance,
        facing_deg=80.0,
        collision=model,
    )
    check = _checker(HEAD, tree)
    check.adjacent |= {frozenset(("head_pan_link", "torso_lift_link"))}
    for row in plan.q:
        assert np.all(np.isfinite(row)) and _free(check, row, floor=0.0)
    for k, tip in enumerate(TARGETS):
        for row in plan.q[plan.tip == k]:
            check.urdf.update_cfg(dict(zip(tree.joint_names, row, strict=True)))
            p = check.urdf.get_transform(tip, CAMERA)[:3, 3]
            assert p[2] > 0 and np.degrees(np.arctan2(abs(p[0]), p[2])) <= fov[0] / 2
            assert np.degrees(np.arctan2(abs(p[1]), p[2])) <= fov[1] / 2
            assert distance[0] <= np.linalg.norm(p) <= distance[1]
    assert "in view: the 100 candidates are the accepted ones of" in plan.notes[0]
    rows = tmp_path / "rows.csv"  # plan --check reads them back: none collides
    rows.write_text(plan.csv_text(("planned",)))
    lines, hits = check_tree_rows(tree, rows, model)
    assert lines == list(range(3, 33)) and hits == [[]] * 30


def _run(capsys, *args) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_plans_free_rows_and_checks_them(tmp_path, capsys, arms):
    tree, _, check = arms
    rows = tmp_path / "rows.csv"
    tips = ["--tip", ARM_TIPS[0], "--tip", ARM_TIPS[1]]
    cell = ["--floor", "0", "--keep-out", ",".join(map(str, BOX))]
    rc, out, err = _run(
        capsys, "plan", ARMS, "-o", rows, *tips, "--avoid-collisions", *cell,
        "--random", "24", "--candidates", "80",
    )  # fmt: skip
    assert rc == 0, err
    assert "collision check: 15 links with geometry; allowed pairs: 14 adjacent, 2 default" in out
    assert "left_tool: collision-free: the 80 candidates are the free ones of" in out
    assert "# collision check: 15 links" in rows.read_text()
    data = np.genfromtxt(rows, delimiter=",", comments="#", skip_header=0, dtype=str)
    q = data[1:, :-1].astype(float)
    assert q.shape == (24, len(tree.joints))
    for row in q:
        assert _free(check, row, floor=0.0, boxes=(BOX,))
    rc, out, err = _run(capsys, "plan", ARMS, *tips, "--check", rows, *cell)
    assert rc == 0 and out.splitlines()[0] == f"{rows}: 0 of 24 rows collide", err
    bad = tmp_path / "bad.csv"
    swung = np.zeros((2, len(tree.joints)))  # the left arm swung back into the chest
    swung[1, tree.joint_names.index("left_j2")] = -1.5
    bad.write_text(
        "\n".join([",".join(tree.joint_names), *(",".join(map(repr, r)) for r in swung.tolist())])
    )
    rc, out, err = _run(capsys, "plan", ARMS, *tips, "--check", bad, *cell)
    lines = out.splitlines()
    assert rc == 0 and lines[0] == f"{bad}: 1 of 2 rows collide", err
    assert lines[2] == (
        "line 3: chest_link / left_link2; chest_link / left_link3; chest_link / left_link4; "
        "chest_link / left_link5"
    )
    assert _run(capsys, "plan", ARMS, *tips, "--check", bad, "--quiet")[1] == ""


def test_errors_are_one_line(tmp_path, capsys):
    tips = ["--tip", ARM_TIPS[0], "--tip", ARM_TIPS[1]]
    out = tmp_path / "rows.csv"
    blank = tmp_path / "blank.csv"
    tree = _tree(ARMS, ARM_TIPS)
    blank.write_text(
        ",".join([*tree.joint_names, "tip"]) + "\n" + "0," * 7 + "," + "0," * 4 + "left_tool\n"
    )
    for args, message in (
        (["-o", out, "--floor", "0"], "--floor is for --avoid-collisions or --check"),
        (["-o", out, "--avoid-collisions", "--floor", "5"], "every link reaches below the floor"),
        (
            ["-o", out, "--avoid-collisions", "--keep-out=-1,-1,0.1,1,1,0.2"],
            "of every joint of the tree within the joint limits are free of collisions",
        ),
        (["--check", blank], "line 2, column 'right_j1' is empty: the collision check needs every"),
        (["-o", out, "--check", blank], "--check writes nothing"),
    ):
        rc, printed, err = _run(capsys, "plan", ARMS, *tips, "--candidates", "50", *args)
        assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, (args, err)
        assert not out.exists()
    with pytest.raises(UrdfError, match="below the floor"):  # the library says the same
        load_tree_collision_model(tree, cell=Cell(floor=5.0), samples=10)


def test_without_collisions_the_plan_is_unchanged():
    """No collision model: the rows leave the other branches' joints empty, as before."""
    tree = _tree(ARMS, ARM_TIPS)
    plan = urdfcal.plan_tree(tree, 24, np.random.default_rng(0), candidates=60)
    assert np.isnan(plan.q).any() and plan.collision is None and plan.notes == ()
    for k in range(2):
        own = np.setdiff1d(np.arange(len(tree.joints)), tree.columns(k))
        assert np.all(np.isnan(plan.q[plan.tip == k][:, own]))


def _fit_from(tree, plan, truth, rng, noise_mm: float, noise_deg: float, **options):
    """A tree fit from the planned rows (every joint given) measured on ``truth``."""
    from urdfcal.data.measurements import Measurements
    from urdfcal.data.tree_data import TreeData
    from urdfcal.simulate.truth import add_pose_noise

    poses = truth.rows_T_tip(plan.q, plan.tip)
    if noise_mm:
        poses = add_pose_noise(poses, rng, noise_deg, noise_mm)
    data = Measurements.of_rows(tree.joints, plan.q, poses=poses)
    return urdfcal.fit_tree(tree, TreeData(data, plan.tip), **options)


def test_a_fit_from_free_rows_recovers_noise_free_data(arms):
    """The planned rows, every joint filled in, fit as the tree's rows do: noise-free
    measurements give back the true tree to 1e-9 m through both chains."""
    from urdfcal.simulate.tree_truth import perturb_tree

    tree, model, _ = arms
    plan = urdfcal.plan_tree(tree, 40, np.random.default_rng(4), candidates=100, collision=model)
    rng = np.random.default_rng(7)
    truth = perturb_tree(tree, rng)
    cal = _fit_from(tree, plan, truth, rng, 0.0, 0.0, sigma_mm=0.1, sigma_deg=0.05, model="full")
    for k, chain in enumerate(tree.chains):
        q = random_configs(chain, 50, rng)
        error = cal.fit.models[k].fk(q)[:, :3, 3] - truth.world_T_tip(k, q)[:, :3, 3]
        assert np.max(np.abs(error)) < 1e-9


@pytest.mark.slow
def test_a_fit_from_free_rows_reaches_the_predicted_accuracy(arms, monkeypatch):
    """With the planned noise (U[±a], std a/√3), a fit from 40 collision-free rows reaches
    each tip's predicted RMS error within 20 % (4 seeded truths, 300 free configurations
    per tip)."""
    from urdfcal.design.free_poses import free_configs
    from urdfcal.design.tree_collision import tree_sampler
    from urdfcal.simulate.tree_truth import perturb_tree

    monkeypatch.setattr("urdfcal.design.tree_plan.ACCURACY_POSES", 1000)
    tree, model, _ = arms
    a_mm, a_deg = 0.1, 0.05
    plan = urdfcal.plan_tree(
        tree,
        40,
        np.random.default_rng(0),
        candidates=300,
        sigma_mm=a_mm / np.sqrt(3),
        sigma_deg=a_deg / np.sqrt(3),
        collision=model,
    )
    squares: dict[str, list[float]] = {tip: [] for tip in ARM_TIPS}
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        truth = perturb_tree(tree, rng)
        cal = _fit_from(tree, plan, truth, rng, a_mm, a_deg)
        for k, tip in enumerate(ARM_TIPS):
            sampler = tree_sampler(tree, k, model, None)
            q = free_configs(tree.chains[k], 300, rng, 0.05, sampler)[0][:, tree.columns(k)]
            got, want = cal.fit.models[k].fk(q), truth.world_T_tip(k, q)
            squares[tip] += list(np.sum((got[:, :3, 3] - want[:, :3, 3]) ** 2, axis=1))
    for tip in ARM_TIPS:
        reached = np.sqrt(np.mean(squares[tip])) * 1000.0
        assert abs(reached / plan.accuracy[tip].rms_mm - 1.0) < 0.2, (tip, reached)
