"""Calibrate the real measured datasets in ../shared/datasets (when present) and print the
held-out figures beside the published ones.

- ABB IRB 120 (Wu et al. 2015): 4 laser-tracker style points on the tool, 39 train rows,
  40 test rows (the paper's two test sets). No published numbers are stored.
- TIAGo (FIGAROH held-out protocol v1): motion capture, 4 virtual points of the hand
  body; train on 2021-11-30 15:44, test on three other sessions. Upstream reports the
  RMS 3-D error of point BL (target 1), so this prints that per session, for urdfcal
  fitted on all four points and on point BL alone (as upstream).

    python scripts/real_datasets.py
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from urdfcal.data.reader import read_measurements
from urdfcal.identify.calibrate import calibrate
from urdfcal.report.ranges import predict_over_limits, train_ranges
from urdfcal.report.residuals import predicted_points
from urdfcal.robot.chain import load_chain

DATASETS = Path(__file__).resolve().parents[2] / "shared" / "datasets"
TIAGO_PUBLISHED = {  # norm RMSE of BL (mm), figaroh-plus 825b454, tiago_48_schunk.urdf
    "registration only (9)": (3.37, 4.87, 4.58, 4.22),
    "joint_offset (14)": (2.88, 4.23, 4.09, 3.83),
    "full_params (31)": (1.64, 3.07, 2.83, 2.44),
}
TIAGO_SESSIONS = ("2021-11-30-1544", "2021-11-26-1105", "2021-11-30-1403", "2021-11-30-1504")


def sessions(path: Path) -> np.ndarray:
    rows = [r for r in csv.reader(line for line in path.open() if not line.startswith("#"))]
    return np.array([r[rows[0].index("session")] for r in rows[1:]])


def rms_of_target(model, targets, data, k: int, mask: np.ndarray, deflect=None) -> float:
    q = data.q[mask] if deflect is None else deflect(data.q[mask])
    pred = predicted_points(model, q, targets)[:, k]
    err = np.linalg.norm(pred - data.points[mask, k], axis=1)
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err**2)) * 1000.0)


def mean_of_all(model, targets, data, mask, deflect=None) -> tuple[float, float]:
    q = data.q[mask] if deflect is None else deflect(data.q[mask])
    pred = predicted_points(model, q, targets)
    err = np.linalg.norm(pred - data.points[mask], axis=2)
    err = err[np.isfinite(err)] * 1000.0
    return float(np.mean(err)), float(np.sqrt(np.mean(err**2)))


def irb120() -> None:
    folder = DATASETS / "irb120_wu2015"
    chain = load_chain(folder / "irb120.urdf", base="base_link", tip="tool0")
    data, _ = read_measurements(folder / "measurements.csv", chain.joints)
    test = data.split == "test"
    print("ABB IRB 120 (Wu et al. 2015), 39 train rows, 40 test points; 3-D error, mm")
    print(f"{'model':<52} {'train mean':>10} {'train RMS':>10} {'test mean':>10} {'test RMS':>10}")
    default = calibrate(chain, data.train)
    full = calibrate(chain, data.train, model="full", compliance="off")
    rows = [
        ("nominal URDF + fitted base and targets", default.nominal, default.nominal_targets, None)
    ]
    rows.append(
        (f"urdfcal --model full ({full.refinement.n_parameters})", full.model, full.targets, None)
    )
    rows.append((f"urdfcal default: {_choice(default)}", default.model, default.targets, None))
    comp = default.compensation
    if comp is not None:
        rows.append(("  its compensation (URDF + term)", comp.model, comp.targets, comp.deflect))
    for label, model, targets, deflect in rows:
        tr = mean_of_all(model, targets, data, ~test, deflect)
        te = mean_of_all(model, targets, data, test, deflect)
        print(f"{label:<52} {tr[0]:>10.3f} {tr[1]:>10.3f} {te[0]:>10.3f} {te[1]:>10.3f}")


def _choice(cal) -> str:
    """A short label of what the default fit chose."""
    sel = cal.selection
    words = "offsets" if "offsets" in sel.get("decision", "") else "complete"
    if "prior" in sel:
        words += " + prior"
    if cal.compensation is not None:
        words += "; compensation " + ",".join(
            cal.nominal.joint_names[j] for j in cal.compensation.compliance.joints
        )
    return f"{words} ({cal.refinement.n_parameters})"


def tiago() -> None:
    folder = DATASETS / "tiago_mocap_figaroh"
    chain = load_chain(
        folder / "tiago_no_hand.urdf", base="base_footprint", tip="wrist_ft_tool_link"
    )
    data, _ = read_measurements(folder / "measurements.csv", chain.joints)
    session = sessions(folder / "measurements.csv")
    print(
        "\nTIAGo (FIGAROH held-out protocol v1): RMS 3-D error of point BL, mm; pooled held-out max"
    )
    print(f"{'model':<72} " + " ".join(f"{s:>16}" for s in TIAGO_SESSIONS) + f" {'max':>6}")
    for label, values in TIAGO_PUBLISHED.items():
        print(f"{'FIGAROH ' + label:<72} " + " ".join(f"{v:>16.2f}" for v in values))
    bl_only = type(data)(
        **{**data.__dict__, "points": data.points[:, :1], "target_ids": data.target_ids[:1]}
    )
    held_out = data.split == "test"
    for label, d in (("all four points", data), ("point BL only", bl_only)):
        default = calibrate(chain, d.train)
        full = calibrate(chain, d.train, model="full", compliance="off")
        geometric = calibrate(chain, d.train, compliance="off")
        rows = [
            (f"registration only, {label}", default.nominal, default.nominal_targets, None),
            (
                f"--model full ({full.refinement.n_parameters}), {label}",
                full.model,
                full.targets,
                None,
            ),
            (
                f"--compliance off: {_choice(geometric)}, {label}",
                geometric.model,
                geometric.targets,
                None,
            ),
            (
                f"default (-o URDF alone): {_choice(default)}, {label}",
                default.model,
                default.targets,
                None,
            ),
        ]
        comp = default.compensation
        if comp is not None:
            rows.append(
                (
                    f"  its compensation (URDF + term), {label}",
                    comp.model,
                    comp.targets,
                    comp.deflect,
                )
            )
        _print_extrapolation(chain, d.train, default, label)
        for name, model, targets, deflect in rows:
            cells = [
                rms_of_target(model, targets, d, 0, session == s, deflect) for s in TIAGO_SESSIONS
            ]
            q = d.q[held_out] if deflect is None else deflect(d.q[held_out])
            err = np.linalg.norm(
                predicted_points(model, q, targets)[:, 0] - d.points[held_out, 0], axis=1
            )
            print(
                f"{'urdfcal ' + name:<72} "
                + " ".join(f"{v:>16.2f}" for v in cells)
                + f" {np.nanmax(err) * 1000.0:>6.1f}"
            )


def _print_extrapolation(chain, train, cal, label: str) -> None:
    """What ``fit`` reports of where the train rows end (train rows only)."""
    ranges = train_ranges(chain, train.q)
    covered = ", ".join(f"{r.name} {100 * r.coverage:.0f} %" for r in ranges if r.coverage < 0.5)
    p = predict_over_limits(cal.refinement.predicted_position_std, chain, train.q)
    print(
        f"  ({label}: joints with under half their range in the train rows: {covered}; the -o "
        f"URDF's predicted RMS {p.train_rms_mm:.2f} mm at the train postures, "
        f"{p.limits_rms_mm:.2f} mm over the joint limits, {p.ratio:.1f} times)"
    )


if __name__ == "__main__":
    if not DATASETS.is_dir():
        raise SystemExit(f"{DATASETS} not found: the real datasets are not part of a clone")
    irb120()
    tiago()
