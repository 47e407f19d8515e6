"""simulate --kind plane|point: the contact geometry, the CSV and truth it writes, its errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import SAMPLES
from urdfcal.cli import main
from urdfcal.data.cells import read_cells
from urdfcal.data.reader import read_measurements
from urdfcal.design.contact_poses import (
    DEFAULT_PROBE,
    Plate,
    normals_spread,
    plane_contacts,
    point_contacts,
    probe_jacobian,
    probe_positions,
    random_plates,
    random_points,
)
from urdfcal.errors import IdentificationError
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.truth import joint_ranges, random_configs


@pytest.fixture(scope="module")
def puma():
    return load_chain(SAMPLES / "puma560.urdf")


def test_probe_jacobian_matches_finite_differences() -> None:
    chain = load_chain(SAMPLES / "stanford_arm.urdf")  # revolute and prismatic joints
    q = random_configs(chain, 5, np.random.default_rng(0))
    J = probe_jacobian(chain, q, DEFAULT_PROBE)
    h = 1e-6
    for i in range(chain.n):
        dq = np.zeros(chain.n)
        dq[i] = h
        numeric = (
            probe_positions(chain, q + dq, DEFAULT_PROBE)
            - probe_positions(chain, q - dq, DEFAULT_PROBE)
        ) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], numeric, atol=1e-8)


@pytest.mark.parametrize("robot", ["puma560", "gantry", "scara"])
def test_plane_contacts_lie_on_their_plates_within_limits(robot: str) -> None:
    chain = load_chain(SAMPLES / f"{robot}.urdf")
    rng = np.random.default_rng(1)
    plates = random_plates(chain, DEFAULT_PROBE, 4, rng)
    assert normals_spread(np.array([p.normal for p in plates])) >= 0.5
    contacts = plane_contacts(chain, DEFAULT_PROBE, plates, np.array([5, 6, 7, 8]), rng)
    np.testing.assert_array_equal(np.bincount(contacts.contact), [5, 6, 7, 8])
    p = probe_positions(chain, contacts.q, DEFAULT_PROBE)
    normals = np.array([plate.normal for plate in plates])[contacts.contact]
    centres = np.array([plate.centre for plate in plates])[contacts.contact]
    height = np.einsum("ka,ka->k", p - centres, normals)
    assert np.max(np.abs(height)) < 1e-12
    radial = np.linalg.norm(p - centres - height[:, None] * normals, axis=1)
    assert np.all(radial <= 0.5 * plates[0].size)
    lo, hi = joint_ranges(chain, 0.05)
    assert np.all((contacts.q >= lo) & (contacts.q <= hi))
    assert len(np.unique(contacts.q.round(6), axis=0)) == len(contacts.q)


def test_plane_contacts_aim_off_the_plane_by_the_probe_noise(puma) -> None:
    rng = np.random.default_rng(2)
    plates = random_plates(puma, DEFAULT_PROBE, 4, rng)
    contacts = plane_contacts(puma, DEFAULT_PROBE, plates, np.full(4, 10), rng, sigma_m=1e-3)
    p = probe_positions(puma, contacts.q, DEFAULT_PROBE)
    normals = np.array([plate.normal for plate in plates])[contacts.contact]
    offsets = np.array([plate.offset for plate in plates])[contacts.contact]
    height = np.einsum("ka,ka->k", p, normals) - offsets
    np.testing.assert_allclose(height, contacts.deviation, atol=1e-12)
    assert 0.5e-3 < np.std(contacts.deviation) < 2e-3


@pytest.mark.parametrize("robot", ["puma560", "gantry"])
def test_point_contacts_reach_the_points_in_many_orientations(robot: str) -> None:
    chain = load_chain(SAMPLES / f"{robot}.urdf")
    rng = np.random.default_rng(3)
    points = random_points(chain, DEFAULT_PROBE, 2, rng)
    contacts = point_contacts(chain, DEFAULT_PROBE, points, np.array([6, 9]), rng)
    np.testing.assert_array_equal(np.bincount(contacts.contact), [6, 9])
    p = probe_positions(chain, contacts.q, DEFAULT_PROBE)
    assert np.max(np.linalg.norm(p - points[contacts.contact], axis=1)) < 1e-12
    lo, hi = joint_ranges(chain, 0.05)
    assert np.all((contacts.q >= lo) & (contacts.q <= hi))
    tool_z = chain.fk(contacts.q)[:, :3, 2]  # the wrist turns: the tool axis differs
    assert np.min(tool_z @ tool_z.T) < 0.9


def test_a_plate_out_of_reach_is_an_error_naming_it(puma) -> None:
    far = Plate("far", np.array([10.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), 0.2)
    with pytest.raises(IdentificationError, match="plate 'far' is out of reach"):
        plane_contacts(puma, DEFAULT_PROBE, [far], np.array([3]), np.random.default_rng(0))
    with pytest.raises(IdentificationError, match="point 'P9' is out of reach"):
        point_contacts(
            puma,
            DEFAULT_PROBE,
            np.array([[0.0, 0.0, 9.0]]),
            np.array([3]),
            np.random.default_rng(0),
            ids=["P9"],
        )


@pytest.mark.parametrize("kind", ["plane", "point"])
def test_simulate_contact_writes_data_truth_and_cells(tmp_path: Path, kind: str) -> None:
    urdf = SAMPLES / "puma560.urdf"
    data, true_urdf, cells = tmp_path / "d.csv", tmp_path / "t.urdf", tmp_path / "c.yaml"
    count = "--planes" if kind == "plane" else "--points"
    args = [
        "simulate",
        str(urdf),
        "-o",
        str(data),
        "--kind",
        kind,
        count,
        "3",
        "--rows",
        "12",
        "--test",
        "6",
        "--probe",
        "0.01,0.02,0.03",
        "--seed",
        "4",
        "--true-urdf",
        str(true_urdf),
        "--true-cells",
        str(cells),
    ]
    assert main(args) == 0
    chain, truth = load_chain(urdf), load_chain(true_urdf)
    m, _ = read_measurements(data, chain.joints)
    assert m.kind == kind and len(m.train.q) == 12 and len(m.test.q) == 6
    cell = read_cells(cells, kind)
    np.testing.assert_array_equal(cell.probe, [0.01, 0.02, 0.03])
    p = probe_positions(truth, m.q, cell.probe)  # the true robot touches the true cell
    if kind == "plane":
        assert m.contact_ids == ("A", "B", "C")
        plane = np.array([[*pl.normal, pl.offset] for pl in cell.plates])[m.contact]
        error = np.einsum("ka,ka->k", p, plane[:, :3]) - plane[:, 3]
    else:
        assert m.contact_ids == ("P1", "P2", "P3")
        error = np.linalg.norm(p - cell.points[m.contact], axis=1)
    assert np.max(np.abs(error)) < 1e-12
    assert "true cell" in data.read_text()


def test_simulate_contact_noise_moves_joints_and_contacts(tmp_path: Path) -> None:
    urdf = SAMPLES / "puma560.urdf"
    base = [
        "simulate",
        str(urdf),
        "--kind",
        "plane",
        "--rows",
        "12",
        "--test",
        "0",
        "--true-urdf",
        str(tmp_path / "t.urdf"),
        "--true-cells",
        str(tmp_path / "c.yaml"),
        "--force",
    ]
    out = tmp_path / "d.csv"
    assert main(base + ["-o", str(out), "--sigma-mm", "0.5", "--joint-noise-deg", "0.01"]) == 0
    m, _ = read_measurements(out, load_chain(urdf).joints)
    cell = read_cells(tmp_path / "c.yaml", "plane")
    p = probe_positions(load_chain(tmp_path / "t.urdf"), m.q, cell.probe)
    plane = np.array([[*pl.normal, pl.offset] for pl in cell.plates])[m.contact]
    error = np.einsum("ka,ka->k", p, plane[:, :3]) - plane[:, 3]
    assert 1e-4 < np.sqrt(np.mean(error**2)) < 5e-3


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--kind", "plane", "--rows", "5"], "--rows 5 gives 4 plates fewer than 3 rows each"),
        (["--kind", "point", "--points", "4", "--rows", "7"], "at least 8 rows"),
        (["--kind", "plane", "--noise-mm", "1"], "--noise-mm is for --kind tracker"),
        (["--kind", "point", "--random", "10"], "--random is for --kind tracker"),
        (["--kind", "plane", "--points", "3"], "--points is for --kind point"),
        (["--planes", "3"], "--planes is for --kind plane or point"),
        (["--kind", "plane", "--probe", "1,2"], "is not X,Y,Z"),
    ],
)
def test_simulate_contact_errors(tmp_path: Path, capsys, extra, message) -> None:
    out = tmp_path / "d.csv"
    assert main(["simulate", str(SAMPLES / "puma560.urdf"), "-o", str(out), *extra]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def _aligned_error(a: np.ndarray, b: np.ndarray, scale: bool) -> float:
    """Largest distance (m) between points b (M, 3) and points a after the best similarity
    (``scale``) or rigid transform of a onto b (Umeyama)."""
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    U, S, Vt = np.linalg.svd((b - mb).T @ (a - ma))
    D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / np.sum((a - ma) ** 2) if scale else 1.0
    return float(np.max(np.linalg.norm(s * (a - ma) @ R.T + mb - b, axis=1)))


@pytest.mark.parametrize(
    ("robot", "kind", "rows"),
    [("puma560", "plane", 40), ("puma560", "point", 20), ("gantry", "plane", 60)],
)
def test_noise_free_contact_data_recover_the_true_robot(tmp_path: Path, robot, kind, rows):
    """simulate → fit: the calibrated URDF with the fitted probe puts the probe where the true
    robot does, to 1e-9 m at held-out configurations, after the best similarity transform
    (an arm without prismatic joints: scale unobservable) or rigid one (the gantry)."""
    import json

    urdf = SAMPLES / f"{robot}.urdf"
    paths = {k: tmp_path / k for k in ("d.csv", "t.urdf", "c.yaml", "cal.urdf", "r.json")}
    assert (
        main(
            [
                "simulate",
                str(urdf),
                "-o",
                str(paths["d.csv"]),
                "--kind",
                kind,
                "--rows",
                str(rows),
                "--test",
                "0",
                "--seed",
                "2",
                "--true-urdf",
                str(paths["t.urdf"]),
                "--true-cells",
                str(paths["c.yaml"]),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "fit",
                str(urdf),
                str(paths["d.csv"]),
                "-o",
                str(paths["cal.urdf"]),
                "--report",
                str(paths["r.json"]),
                "--quiet",
            ]
        )
        == 0
    )
    report = json.loads(paths["r.json"].read_text())
    truth, calibrated = load_chain(paths["t.urdf"]), load_chain(paths["cal.urdf"])
    q = random_configs(truth, 200, np.random.default_rng(7))
    a = probe_positions(calibrated, q, np.array(report["probe_xyz_m"]))
    b = probe_positions(truth, q, read_cells(paths["c.yaml"], kind).probe)
    prismatic = any(j.prismatic for j in truth.joints)
    assert _aligned_error(a, b, scale=not prismatic) < 1e-9
    assert _aligned_error(a, b, scale=False) > 1e-6 or prismatic  # the scale was not seen
