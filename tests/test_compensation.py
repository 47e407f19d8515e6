"""Compliance as a compensation: the -o URDF is the fit without the term; `fit
--compensation` writes the term and its URDF; `urdfcal compensate` applies it to CSVs;
`check --compensation` scores with it. Simulated PUMA 560 that sags under the URDF's
gravity load (joints 2 and 3), as in tests/test_model_selection.py."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import yaml

from tests.conftest import SAMPLES
from urdfcal.cli import main
from urdfcal.data.joint_table import read_configurations
from urdfcal.data.measurements import Measurements
from urdfcal.data.writer import write_measurements
from urdfcal.errors import CompensationError
from urdfcal.identify.calibrate import calibrate
from urdfcal.identify.compliance import gravity_model
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.apply_compensation import compensate
from urdfcal.robot.chain import load_chain
from urdfcal.robot.compensation import read_compensation
from urdfcal.simulate.truth import perturb_robot, random_configs

C = np.deg2rad([0.0, 0.01, 0.02, 0.0, 0.0, 0.0])  # rad per N·m: joints 2 and 3 give


@pytest.fixture(scope="module")
def puma():
    return load_chain(SAMPLES / "puma560.urdf", tip="tool0")


@pytest.fixture(scope="module")
def sagging(puma):
    """(truth model, sag function, train rows q, measurements with 40 train / 10 test rows)."""
    rng = np.random.default_rng(7)
    truth = perturb_robot(puma, rng)
    true = CpcModel.from_chain(truth.chain, truth.world_T_base)
    gravity = gravity_model(puma)

    def sag(q):
        return q + C * gravity.torques(q)

    q = random_configs(puma, 50, rng)
    split = np.where(np.arange(50) < 40, "train", "test")
    data = Measurements.of_rows(puma.joints, q, poses=true.fk(sag(q)), split=split)
    return true, sag, data


@pytest.fixture(scope="module")
def compensation(puma, sagging):
    """The Compensation of the default calibration of the sagging train rows."""
    return calibrate(puma, sagging[2].train).compensation


@pytest.fixture(scope="module")
def fitted(tmp_path_factory, puma, sagging):
    """A `fit --compensation` run on the sagging data: its folder."""
    folder = tmp_path_factory.mktemp("fitted")
    _, _, data = sagging
    csv = folder / "d.csv"
    csv.write_text(write_measurements(csv, data, comments=["sagging PUMA"]))
    argv = ["fit", str(puma.path), str(csv), "-o", str(folder / "cal.urdf"), "--quiet"]
    argv += ["--report", str(folder / "r.json"), "--compensation", str(folder / "comp.yaml")]
    assert main(argv) == 0
    return folder


def test_compliance_recovered_and_o_is_the_geometric_fit(puma, sagging):
    """Noise-free: the compensation recovers c to 1e-8 and predicts the truth to 1e-12 m;
    the calibrated model (the -o URDF) is the --compliance off fit, bit for bit, also with
    --drop-outliers."""
    true, sag, data = sagging
    train = data.train
    for drop in (False, True):
        cal = calibrate(puma, train, drop_outliers=drop)
        off = calibrate(puma, train, compliance="off", drop_outliers=drop)
        comp = cal.compensation
        assert comp is not None and comp.compliance.joints == (1, 2)
        np.testing.assert_allclose(comp.compliance.coefficients, C[1:3], rtol=1e-8)
        assert np.array_equal(cal.model.links, off.model.links)
        assert np.array_equal(cal.model.world_T_joint1, off.model.world_T_joint1)
        assert cal.selection["decision"] == off.selection["decision"]
        assert cal.dropped == off.dropped
    q = data.test.q
    got = comp.model.fk(comp.deflect(q))[:, :3, 3]
    assert np.max(np.linalg.norm(got - true.fk(sag(q))[:, :3, 3], axis=1)) < 1e-12
    # the geometric fit cannot explain the sag: the term is what matters
    alone = cal.model.fk(q)[:, :3, 3]
    assert np.max(np.linalg.norm(alone - true.fk(sag(q))[:, :3, 3], axis=1)) > 1e-4


def test_plan_to_command_round_trips(puma, compensation):
    """plan-to-command then reading-to-true gives the plan back to 1e-12 rad, on postures
    over the whole joint range; the commands differ from the plan by the sag."""
    comp = compensation
    plan = random_configs(puma, 500, np.random.default_rng(3))
    command = compensate(comp.compliance, plan, "plan-to-command")
    back = compensate(comp.compliance, command, "reading-to-true")
    assert np.max(np.abs(back - plan)) < 1e-12
    assert np.max(np.abs(command - plan)) > 1e-3
    assert np.array_equal(command[:, [0, 3, 4, 5]], plan[:, [0, 3, 4, 5]])
    with pytest.raises(CompensationError, match="unknown direction"):
        compensate(comp.compliance, plan, "sideways")


def test_too_soft_a_term_does_not_converge(puma, compensation):
    """A term soft enough to fold the arm is an error, not a wrong command."""
    from dataclasses import replace

    comp = compensation
    soft = replace(comp.compliance, coefficients=comp.compliance.coefficients * 1e4)
    with pytest.raises(CompensationError, match="does not converge"):
        soft.command(random_configs(puma, 20, np.random.default_rng(4)))


def test_fit_writes_the_compensation(fitted, puma, sagging, compensation):
    """The YAML names its URDF (beside it), holds the fitted term exactly (the gravity model
    read back gives fit's torques), the chain and provenance; the report gives the URDF
    alone first (calibrated) and the compensation second."""
    true, sag, data = sagging
    document = yaml.safe_load((fitted / "comp.yaml").read_text())
    assert document["urdf"] == "comp.urdf" and (fitted / "comp.urdf").is_file()
    assert document["robot"] == "puma560" and document["chain"] == {
        "base": "base_link",
        "tip": "tool0",
    }
    provenance = document["provenance"]
    assert provenance["input_urdf"] == "puma560.urdf" and provenance["data"] == "d.csv"
    assert len(provenance["input_urdf_sha256"]) == 64 and provenance["urdfcal_version"]
    comp = read_compensation(fitted / "comp.yaml")
    assert comp.urdf == fitted / "comp.urdf" and comp.names == tuple(puma.names)
    cal = compensation
    # (fit runs BLAS on more threads: the same fit to rounding)
    np.testing.assert_allclose(comp.compliance.coefficients, cal.compliance.coefficients, 1e-10)
    np.testing.assert_allclose(comp.compliance.reference, cal.compliance.reference, 1e-12)
    q = data.q
    assert np.array_equal(comp.compliance.gravity.torques(q), gravity_model(puma).torques(q))
    r = json.loads((fitted / "r.json").read_text())
    assert list(r["residuals"]["test"]) == ["nominal", "calibrated", "compensated"]
    assert r["residuals"]["test"]["compensated"]["position_mm"]["max"] < 1e-6
    assert r["residuals"]["test"]["calibrated"]["position_mm"]["max"] > 0.1
    assert r["compensation"]["files"] == {
        "yaml": str(fitted / "comp.yaml"),
        "urdf": str(fitted / "comp.urdf"),
    }
    # the compensated URDF with its world_T_base and the term reproduces the truth
    chain = load_chain(fitted / "comp.urdf", tip="tool0")
    got = comp.world_T_base @ chain.fk(comp.compliance.deflect(q))
    assert np.max(np.abs(got[:, :3, 3] - true.fk(sag(q))[:, :3, 3])) < 1e-9


def test_fit_compensation_errors_and_no_clobber(tmp_path, fitted, puma, sagging, capsys):
    """--compensation when no term is found, with --compliance off, or as a .urdf path: one
    line, exit 2, nothing written; an existing file is kept without --force."""
    true = sagging[0]
    q = random_configs(puma, 40, np.random.default_rng(5))
    csv = tmp_path / "rigid.csv"
    csv.write_text(write_measurements(csv, Measurements.of_rows(puma.joints, q, poses=true.fk(q))))
    out = tmp_path / "o.urdf"
    base = ["fit", str(puma.path), str(csv), "-o", str(out), "--quiet"]
    for extra, message in (
        (["--compensation", str(tmp_path / "c.yaml")], "no compliance term was found"),
        (["--compensation", str(tmp_path / "c.yaml"), "--compliance", "off"], "drop --compl"),
        (["--compensation", str(tmp_path / "c.urdf")], "give the YAML's path"),
        (["--compensation", str(tmp_path / "o.yaml")], "'s URDF"),  # o.urdf is -o
    ):
        capsys.readouterr()
        assert main(base + extra) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
        assert sorted(p.name for p in tmp_path.iterdir()) == ["rigid.csv"]
    before = (fitted / "comp.yaml").read_bytes()
    argv = ["fit", str(puma.path), str(fitted / "d.csv"), "-o", str(tmp_path / "x.urdf")]
    assert main(argv + ["--quiet", "--compensation", str(fitted / "comp.yaml")]) == 2
    assert "exists" in capsys.readouterr().err
    assert (fitted / "comp.yaml").read_bytes() == before and not (tmp_path / "x.urdf").exists()


def test_compensate_csv_end_to_end(tmp_path, fitted, puma, sagging, capsys):
    """reading-to-true rewrites the compliant joints' cells (deg here) and copies every other
    byte; plan-to-command on a plain joint CSV, then reading-to-true, gives it back."""
    _, sag, data = sagging
    comp = read_compensation(fitted / "comp.yaml")
    source = fitted / "d.csv"
    text = source.read_text().replace("split\n", "split,note\n", 1)
    lines = text.splitlines(keepends=True)
    k = next(i for i, line in enumerate(lines) if line.startswith("joint_1"))
    lines = [
        *lines[: k + 1],
        "# a comment\n",
        *(ln.rstrip("\n") + ',"a, b"\n' for ln in lines[k + 1 :]),
    ]
    lines.insert(k + 3, "\n")  # a blank line
    csv = tmp_path / "in.csv"
    csv.write_bytes("".join(lines).replace("\n", "\r\n").encode())  # CRLF line ends
    out = tmp_path / "true.csv"
    argv = ["compensate", str(fitted / "comp.yaml"), str(csv), "-o", str(out)]
    assert main(argv + ["--direction", "reading-to-true"]) == 0
    assert "reading-to-true: 50 row(s), joints joint_2, joint_3" in capsys.readouterr().out
    got = read_configurations(out, puma.joints)
    assert np.max(np.abs(got - comp.compliance.deflect(data.q))) == 0.0
    # the true sag less its mean, c·τ̄, which the compensated URDF's zero offsets hold
    assert np.max(np.ptp(got - sag(data.q), axis=0)) < 1e-12
    header = puma.names
    before_lines = csv.read_bytes().split(b"\r\n")
    assert (
        len(out.read_bytes().split(b"\r\n")) == len(before_lines)
        and b"\r\n\r\n" in out.read_bytes()
    )
    for before, after in zip(csv.read_text().splitlines(), out.read_text().splitlines()):
        if not before or before.startswith("#") or before.startswith("joint_1"):
            assert after == before
            continue
        a, b = before.split(","), after.split(",")
        same = [
            i for i in range(len(a)) if i not in (header.index("joint_2"), header.index("joint_3"))
        ]
        assert [a[i] for i in same] == [b[i] for i in same] and a != b
    # a plain joint CSV in degrees: plan -> command -> reading gives the plan back
    plan = random_configs(puma, 30, np.random.default_rng(6))
    plain = tmp_path / "plan.csv"
    rows = "".join(",".join(repr(float(v)) for v in np.degrees(r)) + "\n" for r in plan)
    plain.write_text(",".join(header) + "\n" + rows)
    command, back = tmp_path / "command.csv", tmp_path / "back.csv"
    yaml_path = fitted / "comp.yaml"
    deg = ("--angle-unit", "deg", "--quiet")
    assert _compensate(yaml_path, plain, command, "plan-to-command", *deg) == 0
    assert _compensate(yaml_path, command, back, "reading-to-true", *deg) == 0
    q_plan = read_configurations(plain, puma.joints, angle_unit="deg")
    q_back = read_configurations(back, puma.joints, angle_unit="deg")
    q_command = read_configurations(command, puma.joints, angle_unit="deg")
    assert np.max(np.abs(q_back - q_plan)) < 1e-12
    assert np.max(np.abs(q_command - q_plan)) > 1e-3
    # no clobber, and the input is never the output
    assert _compensate(yaml_path, plain, back, "reading-to-true") == 2
    assert _compensate(yaml_path, plain, plain, "reading-to-true", "--force") == 2


def _compensate(yaml_path, source, out, direction: str, *extra: str) -> int:
    argv = ["compensate", str(yaml_path), str(source), "-o", str(out), "--direction", direction]
    return main([*argv, *extra])


def _bad(tmp_path, fitted, edit) -> str:
    """A copy of the fitted compensation with ``edit`` applied to its parsed YAML."""
    document = yaml.safe_load((fitted / "comp.yaml").read_text())
    edit(document)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(document))
    return str(path)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(format="something/2"), "is not a compensation file"),
        (lambda d: d.update(urdf="../other/comp.urdf"), "'urdf' must be the file name"),
        (lambda d: d.update(extra=1), "unknown key(s) extra"),
        (
            lambda d: d["compliance"].update(
                joint_9={"rad_per_nm": 1e-4, "reference_torque_nm": 0}
            ),
            "not among the file's joints",
        ),
        (lambda d: d["compliance"]["joint_2"].update(rad_per_nm=-1e-4), "must not be negative"),
        (lambda d: d["compliance"]["joint_2"].update(rad_per_nm="1e-4"), "must be a number"),
        (lambda d: d["compliance"]["joint_2"].update(rad_per_nm=10**400), "must be a number"),
        (
            lambda d: d["gravity"]["joints"][0].update(origin=[[1, 0], [0, 1]]),
            "4 × 4 finite numbers",
        ),
        (lambda d: d["gravity"]["joints"][1].update(axis=[0, 0, 2]), "unit vector"),
        (
            lambda d: d["frames"].update(world_T_base=np.diag([2.0, 1, 1, 1]).tolist()),
            "not a rigid",
        ),
        (
            lambda d: d["frames"]["world_T_base"][0].__setitem__(3, 1e300),
            "'frames.world_T_base' has a translation of more than 10000 m",
        ),
        (
            lambda d: d["gravity"]["joints"][1].update(lower=1.0, upper=-1.0),
            "has lower > upper: swap them",
        ),
        (lambda d: d.update(urdf="comp\0.urdf"), "'urdf' must be the file name"),
        (
            lambda d: d["frames"].update(targets={"a": [1e300, 0.0, 0.0]}),
            "'frames.targets.a' is more than 10000 m away",
        ),
    ],
)
def test_bad_compensation_files(tmp_path, fitted, edit, message, capsys):
    """A broken compensation file: one line naming the problem, exit 2, nothing written."""
    path = _bad(tmp_path, fitted, edit)
    with pytest.raises(CompensationError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_compensation(path)
    out = tmp_path / "o.csv"
    argv = [
        "compensate",
        path,
        str(fitted / "d.csv"),
        "-o",
        str(out),
        "--direction",
        "reading-to-true",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda text: text.replace("format:", "robot: other\nformat:", 1),
            r"is not YAML \(duplicate key 'robot'\)",
        ),
        (
            lambda text: re.sub(
                r"rad_per_nm: [-+.\de]+", f"rad_per_nm: {'9' * 5000}", text, count=1
            ),
            "'compliance.joint_2.rad_per_nm' must be a number",
        ),
        (lambda text: text + "x: " + "[" * 5000 + "]" * 5000 + "\n", "is not YAML|too deeply"),
    ],
    ids=["duplicate key", "5000-digit integer", "deep nesting"],
)
def test_hostile_compensation_yaml(tmp_path, fitted, edit, message, capsys):
    """Raw YAML that no dump makes: a key given twice (readers disagree on which wins), an
    integer beyond Python's int-from-text limit, nesting beyond the recursion limit."""
    path = tmp_path / "bad.yaml"
    path.write_text(edit((fitted / "comp.yaml").read_text()))
    with pytest.raises(CompensationError, match=message):
        read_compensation(path)
    out = tmp_path / "o.csv"
    argv = ["compensate", str(path), str(fitted / "d.csv"), "-o", str(out)]
    assert main([*argv, "--direction", "reading-to-true"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("urdfcal: error: ") and not out.exists(), err


@pytest.mark.parametrize(
    "edit",
    [
        lambda d: d["gravity"].update(vector_m_s2=[0.0, 0.0, -1e300]),
        lambda d: d["gravity"]["joints"][2].update(mass_kg=1e300),
        lambda d: d["compliance"]["joint_2"].update(rad_per_nm=1.0),
    ],
    ids=["gravity 1e300", "mass 1e300", "1 rad per N·m"],
)
def test_implausible_deflection_is_refused(tmp_path, fitted, edit, capsys):
    """A file whose term turns a joint by more than 0.1 rad (up to 1e301 rad before) is
    refused by compensate (both directions) and check, nothing written."""
    path = _bad(tmp_path, fitted, edit)
    out = tmp_path / "o.csv"
    data = str(fitted / "d.csv")
    for argv in (
        ["compensate", path, data, "-o", str(out), "--direction", "reading-to-true"],
        ["compensate", path, data, "-o", str(out), "--direction", "plan-to-command"],
        ["check", str(fitted / "comp.urdf"), data, "--compensation", path],
    ):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert re.search(r"turns joint 'joint_\d' by .* rad at line \d+|does not converge", err[0])
    assert not out.exists()


def test_missing_unreadable_and_foreign_files(tmp_path, fitted, capsys):
    """A missing, non-YAML or oversized file, a CSV of another robot, and check of another
    URDF with it: one line each, exit 2."""
    big = tmp_path / "big.yaml"
    big.write_text("# " + "x" * (1 << 20) + "\n")
    notyaml = tmp_path / "bad.yaml"
    notyaml.write_text("format: [unclosed\n")
    arm7 = SAMPLES / "arm7.urdf"
    other = load_chain(arm7)
    q = random_configs(other, 5, np.random.default_rng(1))
    foreign = tmp_path / "arm7.csv"
    foreign.write_text(
        ",".join(other.names) + "\n" + "".join(",".join(map(repr, r)) + "\n" for r in q)
    )
    comp = str(fitted / "comp.yaml")
    out = str(tmp_path / "o.csv")
    for argv, message in (
        (["compensate", str(tmp_path / "none.yaml"), str(foreign), "-o", out], "no such file"),
        (["compensate", str(big), str(foreign), "-o", out], "is larger than"),
        (["compensate", str(notyaml), str(foreign), "-o", out], "is not YAML"),
        (["compensate", comp, str(foreign), "-o", out], "compensation of robot 'puma560'"),
        (
            ["check", str(arm7), str(foreign), "--compensation", comp, "--tip", other.tip],
            "not of 'arm7",
        ),
        (
            [
                "check",
                str(fitted / "comp.urdf"),
                str(fitted / "d.csv"),
                "--compensation",
                comp,
                "--world-T-base",
                str(fitted / "r.json"),
            ],
            "leave --world-T-base out",
        ),
    ):
        if argv[0] == "compensate":
            argv += ["--direction", "reading-to-true"]
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o.csv").exists()


def test_check_with_the_compensation(fitted, capsys):
    """check of the compensated URDF with --compensation reproduces fit's compensated
    residuals; with the -o URDF instead it warns that the geometry is not the term's."""
    r = json.loads((fitted / "r.json").read_text())
    comp = str(fitted / "comp.yaml")
    capsys.readouterr()
    assert (
        main(["check", str(fitted / "comp.urdf"), str(fitted / "d.csv"), "--compensation", comp])
        == 0
    )
    out = capsys.readouterr()
    line = next(s for s in out.out.splitlines() if s.startswith("train "))
    want = r["residuals"]["train"]["compensated"]["position_mm"]
    assert float(line.split()[4]) == pytest.approx(want["max"], abs=1e-9)
    assert "warning" not in out.err and f"world_T_base from {comp}:" in out.out
    assert (
        main(["check", str(fitted / "cal.urdf"), str(fitted / "d.csv"), "--compensation", comp])
        == 0
    )
    assert "is not the URDF of" in capsys.readouterr().err
