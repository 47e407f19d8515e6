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


# --- simulated contact data (noise-free, by construction) -------------------------------


def probe_points(model, q: np.ndarray, probe: np.ndarray) -> np.ndarray:
    T = model.fk(np.atleast_2d(q))
    return T[:, :3, :3] @ probe + T[:, :3, 3]


def plane_rows(model, chain, probe, normals, per_plane, rng, solve=(1, 2)):
    """Rows on planes of the given unit ``normals`` (K, 3): each plane passes through the
    probe at a random configuration; every other row is a random configuration with one
    joint of ``solve`` solved onto the plane by brentq. Returns q (N, n), contact (N,),
    planes (K, 4)."""
    from scipy.optimize import brentq

    from urdfcal.simulate import joint_ranges, random_configs

    lo, hi = joint_ranges(chain, 0.05)
    qs, contact, planes = [], [], []
    for k, n in enumerate(normals):
        d = float(n @ probe_points(model, random_configs(chain, 1, rng), probe)[0])
        planes.append([*n, d])
        rows = 0
        while rows < per_plane:
            q = random_configs(chain, 1, rng)[0]
            j = int(rng.choice(solve))
            grid = np.linspace(lo[j], hi[j], 41)
            trial = np.tile(q, (len(grid), 1))
            trial[:, j] = grid
            f = probe_points(model, trial, probe) @ n - d
            change = np.flatnonzero(np.sign(f[:-1]) != np.sign(f[1:]))
            if not len(change):
                continue
            i = int(rng.choice(change))

            def g(x, q=q, j=j, n=n, d=d):
                r = q.copy()
                r[j] = x
                return float(probe_points(model, r, probe)[0] @ n - d)

            q[j] = brentq(g, grid[i], grid[i + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps)
            qs.append(q)
            contact.append(k)
            rows += 1
    return np.array(qs), np.array(contact), np.array(planes)


def point_rows(model, chain, probe, count, per_point, rng, solve=(0, 1, 2)):
    """Rows at ``count`` fixed points: each point is the probe at a random configuration;
    every other row draws the other joints and solves the joints ``solve`` onto the point
    (scipy least squares, kept when within the limits and exact to 1e-13 m). Returns q,
    contact, points (K, 3)."""
    from scipy.optimize import least_squares

    from urdfcal.simulate import joint_ranges, random_configs

    lo, hi = joint_ranges(chain, 0.02)
    solve = list(solve)
    qs, contact, points = [], [], []
    for k in range(count):
        q0 = random_configs(chain, 1, rng, margin=0.2)[0]
        c = probe_points(model, q0, probe)[0]
        points.append(c)
        rows = 0
        while rows < per_point:
            q = random_configs(chain, 1, rng)[0]
            q[solve] = q0[solve]
            q[[i for i in range(chain.n) if i not in solve]] = q0[
                [i for i in range(chain.n) if i not in solve]
            ] + rng.uniform(-0.6, 0.6, chain.n - len(solve))

            def f(x, q=q, c=c):
                r = q.copy()
                r[solve] = x
                return probe_points(model, r, probe)[0] - c

            sol = least_squares(f, q[solve], xtol=1e-15, ftol=1e-15, gtol=1e-15)
            q[solve] = sol.x
            if np.max(np.abs(f(sol.x))) < 1e-13 and np.all((q >= lo) & (q <= hi)):
                qs.append(q)
                contact.append(k)
                rows += 1
    return np.array(qs), np.array(contact), np.array(points)
