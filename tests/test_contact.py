"""Plane contact and fixed-point data: the CSV contract, the fit, the report and check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.test_measurements import JOINTS, random_q, write
from urdfcal.errors import MeasurementError
from urdfcal.measurements import Measurements, read_measurements, write_measurements

# --- the CSV contract -------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["plane", "point"])
def test_contact_round_trip(tmp_path: Path, kind: str) -> None:
    rng = np.random.default_rng(3)
    q = random_q(rng, 12)
    ids = ("top", "side 2", "7")
    contact = np.arange(12) % 3
    m = Measurements.of_rows(
        JOINTS, q, contact=contact, contact_ids=ids, contact_kind=kind, split=np.full(12, "test")
    )
    assert m.kind == kind and m.poses is None and m.points is None
    text = write_measurements("memory", m)
    assert text.splitlines()[0] == f"j1,j2,j3,{kind},split"
    back, warnings = read_measurements(write(tmp_path, text), JOINTS)
    assert warnings == [] and back.kind == kind and back.contact_ids == ids
    np.testing.assert_array_equal(back.q, q)
    np.testing.assert_array_equal(back.contact, contact)
    assert back.poses is None and back.points is None
    picked = back.select(np.array([1, 4, 5]))
    np.testing.assert_array_equal(picked.contact, [1, 1, 2])


def test_trained_contacts_drop_planes_without_enough_train_rows(tmp_path: Path) -> None:
    rows = [
        f"0.{k},0.1,0.2,{p},{s}"
        for k, (p, s) in enumerate(
            [("a", "train")] * 3
            + [("b", "train"), ("b", "test"), ("b", "test")]
            + [("c", "train")] * 3
        )
    ]
    m, _ = read_measurements(write(tmp_path, "j1,j2,j3,plane,split\n" + "\n".join(rows)), JOINTS)
    kept, dropped = m.trained_targets()
    assert dropped == ("b",) and kept.contact_ids == ("a", "c")
    np.testing.assert_array_equal(kept.contact, [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(kept.lines, [2, 3, 4, 8, 9, 10])


@pytest.mark.parametrize(
    ("header", "rows", "message"),
    [
        ("j1,j2,j3,plane,point", ["0,0,0,a,b"] * 3, "both 'plane' and 'point' columns"),
        (
            "j1,j2,j3,plane,x,y,z",
            ["0,0,0,a,1,2,3"] * 3,
            r"mixes 'plane' \(contact data\) with "
            r"measured positions \(x, y, z\)",
        ),
        ("j1,j2,j3,point,x_1,y_1,z_1", ["0,0,0,a,1,2,3"] * 3, "mixes 'point'"),
        ("j1,j2,j3,point,qw", ["0,0,0,a,1"] * 3, r"positions \(qw\)"),
        ("j1,j2,j3,plane", ["0,0,0,a", "0,0,0, ", "0,0,0,a"], "line 3, column 'plane' is empty"),
        (
            "j1,j2,j3,plane",
            ["0,0,0,a"] * 3 + ["0,0,0,b"] * 2,
            r"plane\(s\) 'b' \(2\) have fewer than 3 rows",
        ),
        (
            "j1,j2,j3,point",
            ["0,0,0,a"] * 2 + ["0,0,0,b"],
            r"point\(s\) 'b' \(1\) have fewer than 2",
        ),
    ],
)
def test_contact_csv_errors(tmp_path: Path, header: str, rows: list[str], message: str) -> None:
    with pytest.raises(MeasurementError, match=message):
        read_measurements(write(tmp_path, "\n".join([header, *rows]) + "\n"), JOINTS)


def test_joint_named_plane_is_refused() -> None:
    from urdfcal.errors import UrdfError
    from urdfcal.measurements import check_column_names

    with pytest.raises(UrdfError, match="joint 'plane' has the name of a measurements CSV"):
        check_column_names(("j1", "plane"), "robot.urdf")
