"""plan --kind plane|point: the cell file, the candidates on the plates or at the points, the
D-optimal choice among them, and the errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import SAMPLES
from urdfcal.cli import main
from urdfcal.data.cells import format_cells, read_cells
from urdfcal.data.reader import read_measurements
from urdfcal.design.contact_plan import plan_contact
from urdfcal.design.contact_poses import (
    DEFAULT_PROBE,
    Plate,
    probe_positions,
    random_plates,
    random_points,
)
from urdfcal.errors import CellError, IdentificationError
from urdfcal.robot.chain import load_chain


@pytest.fixture(scope="module")
def puma():
    return load_chain(SAMPLES / "puma560.urdf")


@pytest.fixture(scope="module")
def plates(puma):
    return random_plates(puma, DEFAULT_PROBE, 4, np.random.default_rng(5))


def test_cell_file_round_trip(tmp_path: Path, plates) -> None:
    points = np.array([[0.1, 0.2, 0.3], [-0.4, 0.5, 0.6]])
    path = tmp_path / "cells.yaml"
    path.write_text(
        format_cells(plates, points, ("P1", "tip 2"), DEFAULT_PROBE, comment="a\nb"), "utf-8"
    )
    plane, point = read_cells(path, "plane"), read_cells(path, "point")
    assert [p.id for p in plane.plates] == ["A", "B", "C", "D"]
    for a, b in zip(plane.plates, plates, strict=True):
        np.testing.assert_array_equal(a.centre, b.centre)
        np.testing.assert_array_equal(a.normal, b.normal)
        assert a.size == b.size
    np.testing.assert_array_equal(point.points, points)
    assert point.point_ids == ("P1", "tip 2")
    np.testing.assert_array_equal(plane.probe, DEFAULT_PROBE)


def test_cell_file_normalises_normals_and_may_omit_the_probe(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("plates:\n  - {id: 7, centre: [0, 0, 1], normal: [0, 0, 2], size: 0.2}\n")
    cells = read_cells(path, "plane")
    assert cells.probe is None and cells.plates[0].id == "7"
    np.testing.assert_array_equal(cells.plates[0].normal, [0, 0, 1])
    assert cells.plates[0].offset == 1.0


@pytest.mark.parametrize(
    ("text", "kind", "message"),
    [
        ("points:\n  - {id: P, xyz: [0, 0, 1]}\n", "plane", "lists no plates"),
        ("plates: []\n", "plane", "lists no plates"),
        ("- 1\n- 2\n", "point", "expected a mapping"),
        ("plates: [\n", "plane", "is not a YAML file"),
        ("plate:\n  - {id: A}\n", "plane", "unknown key(s) plate"),
        (
            "plates:\n  - {id: A, centre: [0, 0], normal: [0, 0, 1], size: 1}\n",
            "plane",
            "plates[0] (A) centre must be three finite numbers",
        ),
        (
            "plates:\n  - {id: A, centre: [0, 0, 1], normal: [0, 0, 0], size: 1}\n",
            "plane",
            "normal is zero",
        ),
        (
            "plates:\n  - {id: A, centre: [0, 0, 1], normal: [0, 0, 1], size: -1}\n",
            "plane",
            "size must be a positive number",
        ),
        ("points:\n  - {id: P, xyz: [0, 0, .nan]}\n", "point", "three finite numbers"),
        (
            "points:\n  - {id: P, xyz: [0, 0, 1]}\n  - {id: P, xyz: [0, 1, 1]}\n",
            "point",
            "repeats the id 'P'",
        ),
        ("points:\n  - {xyz: [0, 0, 1]}\n", "point", "points[0] has no id"),
    ],
)
def test_cell_file_errors(tmp_path: Path, text: str, kind: str, message: str) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(CellError, match=None) as caught:
        read_cells(path, kind)
    assert message in str(caught.value) and str(path) in str(caught.value)


def test_plan_contact_chooses_rows_on_the_plates(puma, plates) -> None:
    plan = plan_contact(
        puma,
        "plane",
        40,
        np.random.default_rng(0),
        probe=DEFAULT_PROBE,
        plates=plates,
        candidates=400,
        passes=1,
    )
    assert plan.kind == "plane" and plan.contact_ids == ("A", "B", "C", "D")
    p = probe_positions(puma, plan.q, DEFAULT_PROBE)
    plane = np.array([[*pl.normal, pl.offset] for pl in plates])[plan.contact]
    assert np.max(np.abs(np.einsum("ka,ka->k", p, plane[:, :3]) - plane[:, 3])) < 1e-12
    assert np.all(np.bincount(plan.contact, minlength=4) >= 3)
    assert plan.log_det > plan.random_log_det
    assert plan.rank == plan.n_parameters - 1 and "overall scale" in plan.notes[0]
    assert plan.warnings == () or "residuals beyond" in plan.warnings[0]
    assert 0.0 < plan.accuracy.mean_mm < plan.accuracy.max_mm


def test_plan_contact_points(puma) -> None:
    points = random_points(puma, DEFAULT_PROBE, 3, np.random.default_rng(1))
    plan = plan_contact(
        puma,
        "point",
        12,
        np.random.default_rng(1),
        probe=DEFAULT_PROBE,
        points=points,
        point_ids=("a", "b", "c"),
        candidates=36,
        passes=1,
    )
    assert plan.kind == "point" and plan.contact_ids == ("a", "b", "c")
    p = probe_positions(puma, plan.q, DEFAULT_PROBE)
    assert np.max(np.linalg.norm(p - points[plan.contact], axis=1)) < 1e-12
    assert plan.log_det > plan.random_log_det


def test_plan_contact_too_few_rows(puma, plates) -> None:
    with pytest.raises(IdentificationError, match=r"10 poses cannot determine .* plan at least"):
        plan_contact(
            puma,
            "plane",
            10,
            np.random.default_rng(0),
            probe=DEFAULT_PROBE,
            plates=plates,
            candidates=200,
            passes=1,
        )


def test_plan_cli_writes_contact_rows(tmp_path: Path, plates) -> None:
    cells, out = tmp_path / "cells.yaml", tmp_path / "rows.csv"
    cells.write_text(format_cells(plates, probe=DEFAULT_PROBE))
    urdf = SAMPLES / "puma560.urdf"
    args = [
        "plan",
        str(urdf),
        "-o",
        str(out),
        "--kind",
        "plane",
        "--cells",
        str(cells),
        "--rows",
        "40",
        "--candidates",
        "400",
        "--quiet",
    ]
    assert main(args) == 0
    m, _ = read_measurements(out, load_chain(urdf).joints)  # a contact file: joints + plane
    assert m.kind == "plane" and len(m.q) == 40 and set(m.contact_ids) <= {"A", "B", "C", "D"}
    assert "overall scale" in out.read_text()


@pytest.mark.parametrize(
    ("extra", "cells", "message"),
    [
        (["--kind", "plane"], None, "--kind plane needs --cells"),
        (["--kind", "point", "--random", "5"], "ok", "--random is for --kind tracker"),
        (["--cells", "x.yaml"], None, "--cells is for --kind plane or point"),
        (
            ["--kind", "plane"],
            "plates:\n  - {id: far, centre: [9, 0, 0], normal: [1, 0, 0], size: 0.1}\n",
            "plate 'far' is out of reach",
        ),
        (["--kind", "plane"], "points: [{id: P, xyz: [0, 0, 1]}]\n", "lists no plates"),
    ],
)
def test_plan_cli_contact_errors(tmp_path: Path, capsys, extra, cells, message) -> None:
    out = tmp_path / "rows.csv"
    args = ["plan", str(SAMPLES / "puma560.urdf"), "-o", str(out), *extra, "--quiet"]
    if cells is not None:
        path = tmp_path / "cells.yaml"
        path.write_text("points: [{id: P, xyz: [0, 0, 1]}]\n" if cells == "ok" else cells)
        args += ["--cells", str(path)]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_plate_dataclass_offset() -> None:
    plate = Plate("A", np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.6, 0.8]), 0.1)
    assert plate.offset == pytest.approx(3.6)
