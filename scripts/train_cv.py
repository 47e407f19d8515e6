"""Leave-one-posture-out on TIAGo's train rows (../shared/datasets, when present): why no
train-only cross-validation chooses TIAGo's model. Train rows only; nothing held out is
read.

For four fits (all four points or point BL alone; the complete set, or the last joint's
axis tilt held nominal), each of the 37 train postures is left out in turn, the default
fit (``--compliance off``) runs on the other 36, and point BL is predicted at the one
left out (its offset fitted on the 36). Also the default fit's train residuals split into
the four points' common shift (their mean) and the rest (the hand's turn), each as the std
of one coordinate that it implies for independent noise.

    python scripts/train_cv.py
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from urdfcal.data.reader import read_measurements
from urdfcal.identify.calibrate import calibrate
from urdfcal.report.residuals import predicted_points
from urdfcal.robot.chain import load_chain

FOLDER = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "tiago_mocap_figaroh"
TILT = {"fix": ("arm_6_joint.rot_x", "arm_6_joint.rot_y"), "allow_unidentifiable": True}


def _rows(data, rows: np.ndarray):
    """The measurements of the given rows."""
    return replace(
        data, q=data.q[rows], points=data.points[rows], split=data.split[rows],
        lines=data.lines[rows],
    )  # fmt: skip


def leave_one_out_mm(chain, data, bl, **options) -> float:
    """RMS over the postures of point BL's 3-D error (mm) at the left-out posture."""
    errors = []
    for i in range(len(data.q)):
        cal = calibrate(chain, _rows(data, np.delete(np.arange(len(data.q)), i)), **options)
        predicted = predicted_points(cal.model, data.q[i : i + 1], cal.targets)[0, 0]
        errors.append(np.linalg.norm(predicted - bl[i]))
    return float(np.sqrt(np.mean(np.square(errors))) * 1000.0)


def residual_split_mm(chain, data) -> tuple[float, float]:
    """The default fit's residuals as the per-coordinate stds (mm) implied by the points'
    mean (times sqrt K) and by their deviations from it (3(K − 1) per row)."""
    cal = calibrate(chain, data, compliance="off")
    r = predicted_points(cal.model, data.q, cal.targets) - data.points  # (N, K, 3)
    N, K, _ = r.shape
    mean = r.mean(axis=1)
    shift = np.sqrt(np.mean(mean**2) * K)
    turn = np.sqrt(np.sum((r - mean[:, None]) ** 2) / (N * 3 * (K - 1)))
    return float(shift * 1000.0), float(turn * 1000.0)


def main() -> None:
    chain = load_chain(
        FOLDER / "tiago_no_hand.urdf", base="base_footprint", tip="wrist_ft_tool_link"
    )
    data = read_measurements(FOLDER / "measurements.csv", chain.joints)[0].train
    bl_only = replace(data, points=data.points[:, :1], target_ids=data.target_ids[:1])
    shift, turn = residual_split_mm(chain, data)
    print(f"train residual std per coordinate: common shift {shift:.2f} mm, turn {turn:.2f} mm")
    print("leave-one-posture-out on the 37 train postures, RMS of point BL, mm:")
    for label, d, options in (
        ("all four points, complete set", data, {}),
        ("all four points, last axis tilt held", data, TILT),
        ("point BL alone, complete set", bl_only, {}),
        ("point BL alone, last axis tilt held", bl_only, TILT),
    ):
        score = leave_one_out_mm(chain, d, data.points[:, 0], compliance="off", **options)
        print(f"  {label:<40} {score:.2f}")


if __name__ == "__main__":
    if not FOLDER.is_dir():
        raise SystemExit(f"{FOLDER} not found: the real datasets are not part of a clone")
    main()
