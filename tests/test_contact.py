"""Plane contact and fixed-point data: the CSV contract, the fit, the report and check."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import SAMPLES
from tests.test_measurements import JOINTS, random_q, write
from urdfcal.data.measurements import Measurements
from urdfcal.data.reader import read_measurements
from urdfcal.data.writer import write_measurements
from urdfcal.errors import MeasurementError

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
    from urdfcal.data.columns import check_column_names
    from urdfcal.errors import UrdfError

    with pytest.raises(UrdfError, match="joint 'plane' has the name of a measurements CSV"):
        check_column_names(("j1", "plane"), "robot.urdf")


# --- simulated contact data (noise-free, by construction) -------------------------------


def probe_points(model, q: np.ndarray, probe: np.ndarray) -> np.ndarray:
    T = model.fk(np.atleast_2d(q))
    return T[:, :3, :3] @ probe + T[:, :3, 3]


def plane_rows(model, chain, probe, normals, per_plane, rng, solve=(1, 2), noise_m=0.0, hold=None):
    """Rows on planes of the given unit ``normals`` (K, 3): each plane passes through the
    probe at a random configuration; every other row is a random configuration with one
    joint of ``solve`` solved onto the plane by brentq (``noise_m``: the std of a Gaussian
    distance from the plane instead; ``hold``: a joint kept at 0.3 in every row). Returns q
    (N, n), contact (N,), planes (K, 4)."""
    from scipy.optimize import brentq

    from urdfcal.simulate.truth import joint_ranges, random_configs

    lo, hi = joint_ranges(chain, 0.05)
    qs, contact, planes = [], [], []
    for k, n in enumerate(normals):
        d = float(n @ probe_points(model, random_configs(chain, 1, rng), probe)[0])
        planes.append([*n, d])
        rows = 0
        while rows < per_plane:
            q = random_configs(chain, 1, rng)[0]
            if hold is not None:
                q[hold] = 0.3
            j = int(rng.choice(solve))
            grid = np.linspace(lo[j], hi[j], 41)
            trial = np.tile(q, (len(grid), 1))
            trial[:, j] = grid
            e = rng.normal(0.0, noise_m) if noise_m else 0.0
            f = probe_points(model, trial, probe) @ n - d - e
            change = np.flatnonzero(np.sign(f[:-1]) != np.sign(f[1:]))
            if not len(change):
                continue
            i = int(rng.choice(change))

            def g(x, q=q, j=j, n=n, d=d + e):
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
    (Newton's method, kept when within the limits and exact to 1e-13 m). Returns q,
    contact, points (K, 3)."""
    from urdfcal.simulate.truth import joint_ranges, random_configs

    lo, hi = joint_ranges(chain, 0.02)
    solve = list(solve)
    qs, contact, points = [], [], []
    for k in range(count):
        q0 = random_configs(chain, 1, rng, margin=0.2)[0]
        c = probe_points(model, q0, probe)[0]
        points.append(c)
        rows = 0
        others = [i for i in range(chain.n) if i not in solve]
        while rows < per_point:
            q = q0.copy()
            q[others] += rng.uniform(-0.6, 0.6, len(others))
            for _ in range(12):  # Newton, central differences in one batch of 7 configurations
                trial = np.tile(q, (7, 1))
                for a, j in enumerate(solve):
                    trial[1 + 2 * a, j] += 1e-6
                    trial[2 + 2 * a, j] -= 1e-6
                p = probe_points(model, trial, probe)
                J = np.stack([(p[1 + 2 * a] - p[2 + 2 * a]) / 2e-6 for a in range(3)], axis=1)
                if abs(np.linalg.det(J)) < 1e-9:
                    break
                q[solve] -= np.linalg.solve(J, p[0] - c)
            error = np.max(np.abs(probe_points(model, q, probe)[0] - c))
            if error < 1e-13 and np.all((q >= lo) & (q <= hi)):
                qs.append(q)
                contact.append(k)
                rows += 1
    return np.array(qs), np.array(contact), np.array(points)


# --- noise-free data recover the robot ----------------------------------------------------

PROBE = np.array([0.01, -0.02, 0.06])  # the true probe point in the tip link frame, m
NORMALS = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0], [0.6, 0.6, 0.52915], [-0.7, 0.2, 0.685]])


def case(name: str, kind: str, seed: int = 1, rows: int = 12, parallel: bool = False):
    """(chain, true CpcModel, Measurements) of noise-free contact rows on a perturbed robot
    (5 planes, the last one parallel to the first when ``parallel``, or 4 points)."""
    from urdfcal.model.cpc import CpcModel
    from urdfcal.robot.chain import load_chain
    from urdfcal.simulate.truth import perturb_robot

    chain = load_chain(SAMPLES / f"{name}.urdf", tip="tool0")
    rng = np.random.default_rng(seed)
    true = CpcModel.from_chain(perturb_robot(chain, rng).chain)
    if kind == "plane":
        normals = np.vstack([NORMALS, [[0, 0, -1]]] if parallel else NORMALS).astype(float)
        normals /= np.linalg.norm(normals, axis=1)[:, None]
        q, contact, geometry = plane_rows(true, chain, PROBE, normals, rows, rng)
    else:
        q, contact, geometry = point_rows(true, chain, PROBE, 4, rows // 2 + 2, rng)
    ids = tuple(f"{kind[:2]}{k}" for k in range(len(geometry)))
    data = Measurements.of_rows(
        chain.joints, q, contact=contact, contact_ids=ids, contact_kind=kind
    )
    return chain, true, data, geometry


def held_out_distances(model, probe, chain) -> np.ndarray:
    """Pairwise distances (m) of the probe point over 60 held-out configurations: free of
    the base pose, which contact data cannot see."""
    from scipy.spatial.distance import pdist

    from urdfcal.simulate.truth import random_configs

    q = random_configs(chain, 60, np.random.default_rng(99))
    return pdist(probe_points(model, q, probe))


def last_axis_radius(model, probe) -> float:
    """The probe point's distance from the last (revolute) joint's axis, m."""
    return float(np.linalg.norm((model.links[-1][:3, :3] @ probe + model.links[-1][:3, 3])[:2]))


@pytest.mark.parametrize(("name", "kind"), [("puma560", "plane"), ("puma560", "point")])
def test_noise_free_contact_recovers_the_arm_up_to_scale(name: str, kind: str) -> None:
    from urdfcal.identify.contact_solver import refine_contact
    from urdfcal.model.cpc import CpcModel

    chain, true, data, _ = case(name, kind)
    result = refine_contact(CpcModel.from_chain(chain), data)
    assert result.converged and result.rank == result.n_parameters
    assert "kept at nominal" in result.contact.scale
    fitted = held_out_distances(result.model, result.contact.geometry.probe, chain)
    truth = held_out_distances(true, PROBE, chain)
    scale = float(fitted @ truth / (truth @ truth))  # the best similarity: a scale
    assert abs(scale - 1.0) < 5e-3  # held at nominal: near the truth's, never exactly
    assert np.max(np.abs(fitted - scale * truth)) < 1e-9
    probe = result.contact.geometry.probe
    assert abs(last_axis_radius(result.model, probe) - scale * last_axis_radius(true, PROBE)) < 1e-9


@pytest.mark.parametrize(
    ("name", "kind", "known"),
    [
        ("puma560", "plane", True),
        ("stanford_arm", "plane", False),
        ("stanford_arm", "point", False),
    ],
)
def test_known_length_or_a_prismatic_joint_fix_the_scale(name: str, kind: str, known: bool) -> None:
    from urdfcal.identify.contact_solver import refine_contact
    from urdfcal.model.cpc import CpcModel

    chain, true, data, geometry = case(name, kind, parallel=known)
    length = None
    if known:  # the two parallel faces (normals z and -z): a gauge block's length
        length = ("pl0", "pl5", float(abs(geometry[0, 3] + geometry[5, 3])))
    result = refine_contact(CpcModel.from_chain(chain), data, known_length=length)
    assert result.converged and result.rank == result.n_parameters
    fitted = held_out_distances(result.model, result.contact.geometry.probe, chain)
    assert np.max(np.abs(fitted - held_out_distances(true, PROBE, chain))) < 1e-9
    if not chain.joints[-1].prismatic:
        probe = result.contact.geometry.probe
        assert abs(last_axis_radius(result.model, probe) - last_axis_radius(true, PROBE)) < 1e-9


def test_the_contact_jacobian_is_exact_away_from_zero() -> None:
    from urdfcal.identify.contact import ContactGeometry, evaluate_contact, fit_geometry, layout_for
    from urdfcal.identify.jacobian import Observations
    from urdfcal.model.cpc import CpcModel

    for kind in ("plane", "point"):
        chain, _, data, _ = case("puma560", kind, rows=6)
        model = CpcModel.from_chain(chain)
        points = probe_points(model, data.q, np.zeros(3))
        start: ContactGeometry = fit_geometry(kind, data.contact_ids, PROBE, points, data.contact)
        layout = layout_for(model, start, fixed_probe=False)
        obs = Observations.from_data(data)
        theta = np.random.default_rng(2).normal(0, 0.02, layout.size)
        z, J = evaluate_contact(layout, obs, theta, 1e-3)
        numeric = np.empty_like(J)
        for k in range(layout.size):
            e = np.zeros(layout.size)
            e[k] = 1e-6
            plus = evaluate_contact(layout, obs, theta + e, 1e-3, jacobian=False)
            minus = evaluate_contact(layout, obs, theta - e, 1e-3, jacobian=False)
            numeric[:, k] = (plus - minus) / 2e-6
        assert np.max(np.abs(J - numeric)) < 1e-5 * np.max(np.abs(J))


def test_design_jacobian_of_contacts_and_its_scale_direction() -> None:
    import scipy.linalg

    from urdfcal.identify.contact import (
        ContactGeometry,
        design_scale_constraint,
        layout_for,
        scale_constraint,
    )
    from urdfcal.identify.identifiability import analyse_jacobian
    from urdfcal.identify.jacobian import design_jacobian

    chain, true, data, geometry = case("puma560", "plane", rows=10)
    J, names = design_jacobian(
        true,
        data.q,
        pose=False,
        contact_kind="plane",
        contact=data.contact,
        planes=geometry,
        probe=PROBE,
    )
    assert J.shape == (len(data.q), len(names)) and names[-3:] == (
        "plane_5.rot_1",
        "plane_5.rot_2",
        "plane_5.offset",
    )
    assert not any(n.startswith("base.") for n in names)
    assert analyse_jacobian(J).rank == len(names) - 1  # the scale
    g = ContactGeometry("plane", tuple("12345"), PROBE, planes=geometry)
    c = scale_constraint(layout_for(true, g, fixed_probe=False))
    same = design_scale_constraint(true, contact_kind="plane", planes=geometry, probe=PROBE)
    np.testing.assert_array_equal(c, same)
    assert analyse_jacobian(J @ scipy.linalg.null_space(c[None])).rank == len(names) - 1
    Jp, names_p = design_jacobian(
        true,
        data.q[:4],
        pose=True,
        contact_kind="point",
        contact=np.arange(4) % 2,
        points=probe_points(true, data.q[:2], PROBE),
        probe=PROBE,
    )
    assert Jp.shape == (12, len(names_p)) and names_p[-1] == "point_2.z"


def test_noise_std_is_estimated_from_plane_rows() -> None:
    from urdfcal.identify.contact_solver import refine_contact
    from urdfcal.model.cpc import CpcModel
    from urdfcal.robot.chain import load_chain
    from urdfcal.simulate.truth import perturb_robot

    chain = load_chain(SAMPLES / "puma560.urdf", tip="tool0")
    rng = np.random.default_rng(5)
    true = CpcModel.from_chain(perturb_robot(chain, rng).chain)
    normals = NORMALS / np.linalg.norm(NORMALS, axis=1)[:, None]
    q, contact, _ = plane_rows(true, chain, PROBE, normals, 30, rng, noise_m=5e-5)
    data = Measurements.of_rows(
        chain.joints, q, contact=contact, contact_ids=tuple("abcde"), contact_kind="plane"
    )
    result = refine_contact(CpcModel.from_chain(chain), data)
    assert 0.04 < result.sigma_mm < 0.06
    assert np.all(np.isfinite(result.parameter_std)) and np.all(result.contact.probe_std > 0)


# --- the command line: fit -> report -> check, and the errors ---------------------------


def write_case(tmp_path: Path, kind: str, parallel: bool = False):
    """A contact CSV of noise-free rows (every 4th row test) and the truth."""
    chain, true, data, geometry = case("puma560", kind, parallel=parallel)
    split = np.where(np.arange(len(data.q)) % 4 == 0, "test", "train")
    data = Measurements.of_rows(
        chain.joints,
        data.q,
        contact=data.contact,
        contact_ids=data.contact_ids,
        contact_kind=kind,
        split=split,
    )
    path = tmp_path / f"{kind}.csv"
    path.write_text(write_measurements(path, data))
    return path, geometry


def run_cli(*argv: str) -> tuple[int, str, str]:
    import contextlib
    import io

    from urdfcal.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:
            code = int(exc.code)
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("kind", ["plane", "point"])
def test_fit_report_and_check_round_trip(tmp_path: Path, kind: str) -> None:
    import json

    urdf = str(SAMPLES / "puma560.urdf")
    data, _ = write_case(tmp_path, kind)
    out, report = tmp_path / "cal.urdf", tmp_path / "report.json"
    code, text, err = run_cli("fit", urdf, str(data), "-o", str(out), "--report", str(report))
    assert code == 0, err
    assert (
        f"{kind} contact data" in text and "kept at nominal" in text and "probe (in tool0)" in text
    )
    # contact data have no measurement frame: joint 1 is not said to be in world_T_base
    assert "world_T_base" not in text
    assert re.search(
        rf"joint_1 +revolute +kept nominal: not separable from where the {kind}s", text
    )
    r = json.loads(report.read_text())
    assert not r["joints"][0]["change"]["in_world_T_base"]
    assert r["data"]["kind"] == kind and len(r["probe_xyz_m"]) == 3 and len(r["probe_std_m"]) == 3
    entries = r[f"{kind}s"]
    assert sorted(entries) == sorted({f"{kind[:2]}{k}" for k in range(len(entries))})
    first = next(iter(entries.values()))
    assert set(first) == ({"normal", "offset_m", "std"} if kind == "plane" else {"xyz_m", "std_m"})
    assert any("overall scale is not observable" in n for n in r["notes"])
    assert r["residuals"]["test"]["calibrated"]["position_mm"]["max"] < 1e-6
    assert r["residuals"]["test"]["nominal"]["position_mm"]["mean"] > 1.0
    assert set(r["residuals"]["test_by"][kind]) == set(entries)
    code, text, err = run_cli("check", str(out), str(data), "--world-T-base", str(report))
    assert code == 0, err
    assert f"and the {kind}s from {report}" in text
    every = next(line for line in text.splitlines() if line.startswith("all "))
    assert float(every.split()[4]) < 1e-6  # max mm: the fit's calibrated residuals
    assert f"per {kind} (mm, distance)" in text
    code, text, _ = run_cli("check", urdf, str(data))  # nominal, no report: refitted
    assert code == 0 and f"no report: the {kind}s are refitted" in text


def test_known_length_on_the_command_line(tmp_path: Path) -> None:
    import json

    data, geometry = write_case(tmp_path, "plane", parallel=True)
    urdf = str(SAMPLES / "puma560.urdf")
    length = abs(geometry[0, 3] + geometry[5, 3])
    report = tmp_path / "r.json"
    code, _, err = run_cli(
        "fit",
        urdf,
        str(data),
        "-o",
        str(tmp_path / "c.urdf"),
        "--report",
        str(report),
        "--known-length",
        f"pl0,pl5,{float(length)!r}",
        "--quiet",
    )
    assert code == 0, err
    r = json.loads(report.read_text())
    assert any("fixed by --known-length pl0,pl5" in n for n in r["notes"])
    p0, p5 = r["planes"]["pl0"], r["planes"]["pl5"]
    sign = np.sign(np.dot(p0["normal"], p5["normal"]))  # parallel planes
    assert abs(abs(p0["offset_m"] - sign * p5["offset_m"]) - length) < 1e-9


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--known-length", "pl0,pl1,0.3"], "more than 30 deg from parallel"),
        (["--known-length", "pl0,zz,0.3"], "no plane 'zz' in the train rows"),
        (["--known-length", "pl0,pl0,0.3"], "two different planes"),
        (["--known-length", "pl0,0.3"], "expected A,B,L"),
        (["--probe", "1,2"], "expected X,Y,Z"),
        (["--model", "offsets"], "--model offsets is not available for plane contact data"),
        (["--free", "joint_2.z"], "--free / --fix is not available"),
        (["--compliance", "on"], "--compliance on is not available"),
        (["--method", "closed-form"], "--method closed-form"),
        (["--world-T-base", "identity"], "--world-T-base"),
        (["--measured-frame", "estimate"], "--measured-frame estimate needs full poses"),
    ],
)
def test_contact_flag_errors(tmp_path: Path, extra: list[str], message: str) -> None:
    data, _ = write_case(tmp_path, "plane")
    code, _, err = run_cli(
        "fit", str(SAMPLES / "puma560.urdf"), str(data), "-o", str(tmp_path / "c.urdf"), *extra
    )
    assert code == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "c.urdf").exists()


def test_contact_flags_on_other_data_and_prismatic_arms(tmp_path: Path) -> None:
    urdf = str(SAMPLES / "puma560.urdf")
    code, _, err = run_cli(
        "fit",
        urdf,
        str(SAMPLES / "puma560.csv"),
        "-o",
        str(tmp_path / "c.urdf"),
        "--probe",
        "0,0,0.1",
    )
    assert code == 2 and "--probe is for plane or point contact data; these are pose data" in err
    from urdfcal.errors import IdentificationError
    from urdfcal.identify.contact_solver import refine_contact
    from urdfcal.model.cpc import CpcModel

    chain, _, data, _ = case("stanford_arm", "plane", rows=8)
    with pytest.raises(IdentificationError, match="prismatic joint, whose readings"):
        refine_contact(CpcModel.from_chain(chain), data, known_length=("pl0", "pl1", 0.2))
    with pytest.raises(IdentificationError, match="residuals for .* parameters: measure at least"):
        refine_contact(CpcModel.from_chain(chain), data.select(np.arange(12)))


def test_a_joint_that_never_moves_is_reported() -> None:
    from urdfcal.identify.contact_solver import refine_contact
    from urdfcal.model.cpc import CpcModel
    from urdfcal.robot.chain import load_chain

    chain = load_chain(SAMPLES / "puma560.urdf", tip="tool0")
    normals = NORMALS / np.linalg.norm(NORMALS, axis=1)[:, None]
    rng = np.random.default_rng(4)
    q, contact, _ = plane_rows(CpcModel.from_chain(chain), chain, PROBE, normals, 10, rng, hold=3)
    data = Measurements.of_rows(
        chain.joints, q, contact=contact, contact_ids=tuple("abcde"), contact_kind="plane"
    )
    result = refine_contact(CpcModel.from_chain(chain), data)
    assert result.rank < result.n_parameters
    assert any("joint_4 never moves in these data" in text for text in result.unidentifiable)


def test_a_given_probe_is_held(tmp_path: Path) -> None:
    import json

    data, _ = write_case(tmp_path, "plane")
    report = tmp_path / "r.json"
    code, _, err = run_cli(
        "fit",
        str(SAMPLES / "puma560.urdf"),
        str(data),
        "-o",
        str(tmp_path / "c.urdf"),
        "--report",
        str(report),
        "--probe",
        "0.01,-0.02,0.06",
        "--quiet",
        "--allow-unidentifiable",
    )
    assert code == 0, err
    r = json.loads(report.read_text())
    assert r["probe_std_m"] == [0.0, 0.0, 0.0]
    assert r["probe_xyz_m"] == [0.01, -0.02, 0.06]
    assert any("determined by the given probe point" in n for n in r["notes"])
