"""Collision-aware ``plan``: the collision model, checked against python-fcl used directly on
the URDF's exact primitives (and meshes), posed by yourdfpy's own forward kinematics."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import fcl
import numpy as np
import pytest
import trimesh
import yourdfpy
from conftest import FIXTURES, ROOT, SAMPLES

from urdfcal.cli import main
from urdfcal.data.joint_table import read_configurations
from urdfcal.design.collision import Cell, load_collision_model
from urdfcal.design.configurations import format_configurations
from urdfcal.design.plan import plan_d_optimal, plan_per_joint
from urdfcal.errors import UrdfError
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import random_configs

ARM = SAMPLES / "arm6_collision.urdf"
IIWA = FIXTURES / "kuka_iiwa_model.urdf"
IIWA_CHAIN = dict(base="lbr_iiwa_link_0", tip="lbr_iiwa_link_7")
BOX = (0.45, -2.0, 0.0, 2.0, 2.0, 0.5)  # a table in front of the arm, base coordinates (m)


class Independent:
    """python-fcl on the URDF's own <collision> elements (exact boxes, cylinders, spheres;
    meshes as BVHs), posed by yourdfpy's scene graph; only joint-adjacent pairs allowed."""

    def __init__(self, path: Path, base: str, names: list[str]) -> None:
        self.urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True)
        self.base, self.names = base, names
        self.adjacent = {frozenset((j.parent, j.child)) for j in self.urdf.robot.joints}
        self.shapes = []  # (link, fcl geometry, link_T_shape)
        for link in self.urdf.robot.links:
            for c in link.collisions:
                g = c.geometry
                if g.box is not None:
                    geometry = fcl.Box(*g.box.size)
                elif g.cylinder is not None:
                    geometry = fcl.Cylinder(g.cylinder.radius, g.cylinder.length)
                elif g.sphere is not None:
                    geometry = fcl.Sphere(g.sphere.radius)
                else:
                    mesh = trimesh.load(str(path.parent / g.mesh.filename), force="mesh")
                    geometry = fcl.BVHModel()
                    geometry.beginModel(len(mesh.vertices), len(mesh.faces))
                    geometry.addSubModel(mesh.vertices, mesh.faces)
                    geometry.endModel()
                origin = np.eye(4) if c.origin is None else c.origin
                self.shapes.append((link.name, geometry, origin))

    def objects(self, q: np.ndarray) -> list:
        self.urdf.update_cfg(dict(zip(self.names, q, strict=True)))
        out = []
        for link, geometry, origin in self.shapes:
            T = self.urdf.get_transform(link, self.base) @ origin
            out.append((link, fcl.CollisionObject(geometry, fcl.Transform(T[:3, :3], T[:3, 3]))))
        return out

    def hits(self, q: np.ndarray, *, floor=None, boxes=(), clearance=0.0, on_floor=()) -> set:
        objects = self.objects(q)
        found = set()
        for i, (la, a) in enumerate(objects):
            for lb, b in objects[i + 1 :]:
                if la == lb or frozenset((la, lb)) in self.adjacent:
                    continue
                if fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult()) < clearance:
                    found.add(tuple(sorted((la, lb))))
                elif fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()):
                    found.add(tuple(sorted((la, lb))))
            for k, box in enumerate(boxes):
                lo, hi = np.array(box[:3]), np.array(box[3:])
                other = fcl.CollisionObject(fcl.Box(*(hi - lo)), fcl.Transform((hi + lo) / 2.0))
                if fcl.collide(a, other, fcl.CollisionRequest(), fcl.CollisionResult()) or (
                    fcl.distance(a, other, fcl.DistanceRequest(), fcl.DistanceResult()) < clearance
                ):
                    found.add((la, f"keep-out box {k + 1}"))
            if floor is not None and la not in on_floor:  # the region z <= floor + clearance
                below = fcl.Halfspace(np.array([0.0, 0.0, 1.0]), floor + clearance)
                if fcl.collide(
                    a, fcl.CollisionObject(below), fcl.CollisionRequest(), fcl.CollisionResult()
                ):
                    found.add((la, "floor"))
        return found


def _pair(text: str) -> tuple[str, str]:
    """("link_a", "link_b") sorted, or ("link", "floor" | "keep-out box K"), of a reported hit."""
    a, b = text.split(" / ")
    return (a, b) if b == "floor" or b.startswith("keep-out") else tuple(sorted((a, b)))


@pytest.fixture(scope="module")
def arm():
    chain = load_chain(ARM)
    return chain, Independent(ARM, "base_link", chain.names)


@pytest.fixture(scope="module")
def cell_model(arm):
    cell = Cell(clearance=0.01, floor=0.0, keep_out=(BOX,))
    return load_collision_model(arm[0], cell=cell, samples=300)


def test_allowed_pairs_are_the_neighbours_and_random_poses_collide_often(arm, cell_model):
    chain, check = arm
    adjacent = {tuple(sorted(p)) for p in check.adjacent}
    assert cell_model.allowed == dict.fromkeys(adjacent, "adjacent")
    assert cell_model.on_floor == {"base_link"}  # the pedestal stands on the floor
    assert cell_model.free(cell_model.default[None]).all()  # upright: nothing touches
    q = random_configs(chain, 60, np.random.default_rng(5))
    exact = [check.hits(row, floor=0.0, on_floor={"base_link"}) for row in q]
    plain = load_collision_model(chain, cell=Cell(floor=0.0), samples=300)
    ours = plain.collisions(q)
    assert np.mean([bool(h) for h in exact]) > 0.25  # a robot whose random poses collide often
    for row_exact, row_ours in zip(exact, ours, strict=True):  # same pairs, named alike
        named = {_pair(text) for text in row_ours}
        assert named >= row_exact  # the circumscribed shapes never miss a collision
    # ...and flag hardly more than the exact shapes (only within their 0.5 % margin)
    assert sum(bool(h) for h in ours) - sum(bool(h) for h in exact) <= 2


def test_d_optimal_and_protocol_poses_are_free_by_an_independent_check(arm, cell_model):
    chain, check = arm
    rng = np.random.default_rng(0)
    plans = [
        plan_d_optimal(chain, 36, rng, candidates=300, free=cell_model.free),
        plan_per_joint(chain, 7, rng, free=cell_model.free),
    ]
    assert "free ones of" in plans[0].collisions
    assert plans[0].collisions.startswith("collision-free") and plans[1].collisions
    for plan in plans:
        for row in plan.q:
            assert not check.hits(
                row, floor=0.0, boxes=(BOX,), clearance=0.01, on_floor={"base_link"}
            )
    # the protocol keeps its structure: block i holds the joints before i at one home
    q = plans[1].q
    home = q[-1]
    held = np.argmin(np.hstack([q[:, :-1] == home[:-1], np.zeros((len(q), 1), bool)]), axis=1)
    assert np.all(np.diff(held) >= 0)  # joint 1's block first
    assert np.all(np.bincount(held, minlength=6) >= 2)  # every joint keeps a pair or more
    assert np.all(np.bincount(held, minlength=6) <= 7)


def test_without_a_check_the_plans_are_unchanged(arm):
    chain, _ = arm
    a = plan_per_joint(chain, 7, np.random.default_rng(4))
    b = plan_per_joint(chain, 7, np.random.default_rng(4), free=lambda q: np.ones(len(q), bool))
    assert a.collisions == "" and "0 pose(s)" in b.collisions
    assert len(a.q) == 42


def test_default_pairs_are_allowed(tmp_path, arm):
    text = ARM.read_text()
    guard = """  <link name="guard">
    <collision><origin xyz="0 0 0.5"/><geometry><box size="0.3 0.3 0.1"/></geometry></collision>
  </link>
  <joint name="guard_joint" type="fixed">
    <parent link="base_link"/><child link="guard"/>
  </joint>
</robot>"""
    urdf = tmp_path / "guarded.urdf"
    urdf.write_text(text.replace("</robot>", guard))
    model = load_collision_model(load_chain(urdf, tip="tool0"), samples=100)
    assert model.allowed[("guard", "link_2")] == "default"  # overlaps the upper arm at q = 0
    assert model.allowed[("base_link", "guard")] == "adjacent"
    assert ("guard", "link_1") not in model.allowed
    assert model.free(model.default[None]).all()


def _run(capsys, *args) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_check_names_the_rows_and_what_collides(tmp_path, capsys, arm):
    chain, _ = arm
    q = np.zeros((3, 6))
    q[1, 1] = 2.4  # the upper arm swung down through the pedestal into the floor
    q[2, [0, 1]] = [0.3, -2.0]  # swung down backwards into the keep-out box
    poses = tmp_path / "poses.csv"
    poses.write_text(format_configurations(np.degrees(q), chain, comments=["mine"]))
    rc, out, err = _run(
        capsys,
        "plan",
        ARM,
        "--check",
        poses,
        "--angle-unit",
        "deg",
        "--floor",
        "0",
        "--keep-out=-2,-2,0,-0.45,2,0.5",
    )
    assert rc == 0 and err == "", err
    lines = out.splitlines()
    assert lines[0] == f"{poses}: 2 of 3 rows collide"
    floor = "; ".join(f"{link} / floor" for link in ("link_3", "link_4", "link_5", "link_6"))
    assert lines[2] == f"line 4: base_link / link_2; link_2 / floor; {floor}; tool0 / floor"
    assert lines[3].startswith("line 5: ") and "link_2 / keep-out box 1" in lines[3]
    assert len(lines) == 4


def test_cli_plan_avoids_collisions_and_says_so(tmp_path, capsys, arm):
    chain, check = arm
    out = tmp_path / "poses.csv"
    rc, printed, err = _run(
        capsys,
        "plan",
        ARM,
        "-o",
        out,
        "--avoid-collisions",
        "--floor",
        "0",
        "--random",
        "36",
        "--candidates",
        "300",
        "--clearance",
        "5",
        "--seed",
        "2",
    )
    assert rc == 0, err
    assert "collision check: 8 links with geometry; allowed pairs: 7 adjacent, 0 default" in printed
    assert "clearance 5 mm" in printed and "the 300 candidates are the free ones of" in printed
    text = out.read_text()
    assert "# collision check: 8 links" in text
    q = read_configurations(out, chain.joints)
    assert len(q) == 36
    for row in q:
        assert not check.hits(row, floor=0.0, clearance=0.005, on_floor={"base_link"})


def test_option_errors(tmp_path, capsys):
    out = tmp_path / "p.csv"
    for args, message in (
        (["--floor", "0"], "--floor is for --avoid-collisions or --check"),
        (
            ["--avoid-collisions", "--keep-out", "0,0,0,1,1,0"],
            "--keep-out box 1 (0,0,0,1,1,0) is flat",
        ),
        (["--avoid-collisions", "--floor", "5"], "every link reaches below the floor z = 5 m"),
        (
            ["--avoid-collisions", "--keep-out=-5,-5,0.3,5,5,5"],
            "random configurations within the joint limits are free",
        ),
    ):
        rc, _, err = _run(
            capsys, "plan", ARM, "-o", out, "--candidates", "100", "--random", "36", *args
        )
        assert rc == 2 and message in err and err.count("\n") == 1, err
        assert not out.exists()
    rc, _, err = _run(capsys, "plan", ARM, "--keep-out", "1,2,3")
    assert rc == 2 and "is not X0,Y0,Z0,X1,Y1,Z1" in err
    rc, _, err = _run(capsys, "plan", ARM)
    assert rc == 2 and "give -o POSES.csv" in err


def test_real_meshes_missing_and_package_uris(tmp_path, capsys):
    """The KUKA iiwa of pybullet_data with its own collision STLs; package:// resolution;
    a missing mesh is an error naming it, or left out with a warning."""
    chain = load_chain(IIWA, **IIWA_CHAIN)
    model = load_collision_model(chain, cell=Cell(floor=0.0), samples=100)
    assert len(model.shapes) == 8 and all(len(s.mesh.faces) > 1000 for s in model.shapes)
    assert set(model.allowed.values()) == {"adjacent"} and len(model.allowed) == 7
    check = Independent(IIWA, "lbr_iiwa_link_0", chain.names)
    q = random_configs(chain, 16, np.random.default_rng(3))
    q[:8, [1, 3]] = [[1.9, 1.9], [-1.9, 1.9]] * 4  # folded: the wrist into the floor
    q[-2:] = [  # folded back onto the pedestal
        [0.35, 1.96, 0.55, -1.99, -0.92, 1.97, -0.46],
        [0.24, -1.97, 0.13, 1.87, -0.08, -1.64, -2.6],
    ]
    ours = [{_pair(text) for text in hits} for hits in model.collisions(q)]
    exact = [check.hits(row, floor=0.0, on_floor={"lbr_iiwa_link_0"}) for row in q]
    assert ours == exact  # the same meshes: the same verdicts, link by link
    assert sum(bool(h) for h in exact) >= 3 and not all(exact)
    assert all(("lbr_iiwa_link_0", "lbr_iiwa_link_7") in h for h in exact[-2:])
    # package:// URIs through --package-dir, with one mesh missing
    folder = tmp_path / "robot"
    (folder / "meshes").mkdir(parents=True)
    for stl in sorted((FIXTURES / "meshes").glob("*.stl"))[:-1]:
        shutil.copy(stl, folder / "meshes")
    urdf = tmp_path / "iiwa.urdf"
    urdf.write_text(IIWA.read_text().replace('"meshes/', '"package://iiwa_description/meshes/'))
    poses = tmp_path / "q.csv"
    poses.write_text(format_configurations(np.zeros((1, 7)), chain))
    base = [
        "plan",
        urdf,
        "--check",
        poses,
        "--base",
        IIWA_CHAIN["base"],
        "--tip",
        IIWA_CHAIN["tip"],
    ]
    rc, _, err = _run(capsys, *base)
    assert rc == 2 and "package 'iiwa_description' is unknown" in err
    rc, _, err = _run(capsys, *base, "--package-dir", f"iiwa_description={folder}")
    assert rc == 2 and err.count("\n") == 1
    missing = "package://iiwa_description/meshes/link_7.stl not found"
    assert f"link 'lbr_iiwa_link_7': collision mesh {missing}" in err
    assert "--ignore-missing-meshes" in err
    rc, out, err = _run(
        capsys, *base, "--package-dir", f"iiwa_description={folder}", "--ignore-missing-meshes"
    )
    assert rc == 0 and out.startswith(f"{poses}: 0 of 1 rows collide")
    assert "warning" in err and "link_7.stl" in err and "left out" in err
    broken = tmp_path / "broken.urdf"
    text = IIWA.read_text().replace('"meshes/link_3.stl', '"nowhere.stl')
    broken.write_text(text.replace('"meshes/', f'"{FIXTURES}/meshes/'))
    with pytest.raises(UrdfError, match=r"lbr_iiwa_link_3.*nowhere\.stl not found"):
        load_collision_model(load_chain(broken, **IIWA_CHAIN))


@pytest.mark.slow
def test_plan_without_collisions_loads_no_collision_model(tmp_path):
    """(yourdfpy, which reads the chain, imports trimesh itself.)"""
    code = (
        "import sys\nfrom urdfcal.cli import main\n"
        f"args = ['plan', {str(ARM)!r}, '-o', {str(tmp_path / 'p.csv')!r}, '--per-joint', '2']\n"
        "assert main([*args, '--quiet']) == 0\n"
        "assert 'urdfcal.design.collision' not in sys.modules, 'imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


ALWAYS_TOUCHING = """<robot name="always">
  <link name="base"><collision><geometry><box size="0.4 0.4 0.2"/></geometry></collision></link>
  <link name="upper"><collision><origin xyz="0 0 0.8"/>
    <geometry><box size="0.05 0.05 0.2"/></geometry></collision></link>
  <link name="hub"><collision><origin xyz="0 0 0.200001"/>
    <geometry><box size="0.3 0.3 0.2"/></geometry></collision></link>
  <link name="arm"><collision><origin xyz="0.5 0 0"/>
    <geometry><box size="0.4 0.05 0.05"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="upper"/><child link="hub"/>
    <axis xyz="0 0 -1"/><limit lower="0" upper="0.2" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="hub"/><child link="arm"/><origin xyz="0 0 0.4"/>
    <axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/></joint>
</robot>
"""


def test_pairs_in_contact_in_every_sampled_configuration_are_allowed(tmp_path):
    """The hub's box clears the base by 1 µm at the default pose (the slide at 0) and
    overlaps it at every other slide value: allowed as "always" (as MoveIt's setup assistant
    would); the arm, which reaches the base only in some configurations, stays checked."""
    path = tmp_path / "always.urdf"
    path.write_text(ALWAYS_TOUCHING)
    chain = load_chain(path, base="base", tip="arm")
    model = load_collision_model(chain, samples=200)
    assert model.allowed[("base", "hub")] == "always"
    assert ("arm", "base") not in model.allowed
    exact = Independent(path, "base", chain.names)
    assert ("base", "hub") not in exact.hits(model.default)
    hits = [exact.hits(row) for row in random_configs(chain, 100, np.random.default_rng(1))]
    assert all(("base", "hub") in h for h in hits) and any(("arm", "base") in h for h in hits)
