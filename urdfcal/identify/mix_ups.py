"""The usual mix-ups of data and URDF (joint columns swapped, quaternion order, units,
rows shifted, the pose mode, another tip link), undone on the rows: the one under which the
nominal URDF (its base fitted) fits the rows MIX_UP_GAIN times better names the likely
cause of a poor fit (:func:`likely_cause`).

Frames: positions are in the measurement (world) frame, m; angles rad.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from urdfcal.identify.closed_form import base_by_svd
from urdfcal.identify.registration import base_and_targets_from_points, base_from_tip_points
from urdfcal.identify.row_errors import row_errors
from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import invert_transforms, rotvecs_from_rotations

#: A mix-up is named when the nominal URDF fits the rows with it at least this many times
#: better (RMS position error, or orientation error) than as given.
MIX_UP_GAIN = 3.0


def likely_cause(calibration, train, chain, figures: dict) -> str | None:
    """The mix-up under which the nominal URDF (base fitted) fits the rows MIX_UP_GAIN times
    better than as given, or the joint columns the file has beyond the tip; else None."""
    template = calibration.nominal
    given = nominal_fit(template, train)
    best = None
    for text, candidate, model in mix_ups(train, template, chain):
        try:
            errors = nominal_fit(model, candidate)
        except (ValueError, np.linalg.LinAlgError):
            continue
        gains = [g / max(e, 1e-12) for g, e in zip(given, errors) if g is not None]
        if max(gains) >= MIX_UP_GAIN and min(gains) >= 1.0:
            if best is None or errors[0] < best[1][0]:
                best = (text, errors)
    if best is not None:
        figures["mix_up"] = {"cause": best[0], "nominal_rms_mm": 1000.0 * best[1][0]}
        return f"{best[0]} (then the nominal URDF fits the rows to {1000 * best[1][0]:.3g} mm RMS)"
    beyond = _columns_beyond_tip(train, chain)
    if beyond:
        return (
            f"the file has columns for joint(s) {', '.join(beyond)} beyond the tip link "
            f"'{chain.tip}': the data measure a link further out (check --tip)"
        )
    return None


def nominal_fit(model: CpcModel, data) -> tuple[float, float | None]:
    """RMS position error (m) and orientation error (rad, None for positions) of ``model``
    with only its base (and targets) fitted to ``data``."""
    base_T_tip = invert_transforms(model.world_T_joint1) @ model.fk(data.q)
    if data.poses is not None:
        fitted = replace(model, world_T_joint1=base_by_svd(data.poses, base_T_tip))
        tip = fitted.fk(data.q)
        position = np.linalg.norm(tip[:, :3, 3] - data.poses[:, :3, 3], axis=1)
        R = np.einsum("nji,njk->nik", tip[:, :3, :3], data.poses[:, :3, :3])
        angle = np.linalg.norm(rotvecs_from_rotations(R), axis=1)
        return float(np.sqrt(np.mean(position**2))), float(np.sqrt(np.mean(angle**2)))
    if data.tip_point:
        seen = np.all(np.isfinite(data.points[:, 0]), axis=1)
        base = base_from_tip_points(data.points[seen, 0], base_T_tip[seen, :3, 3])
        d = base_T_tip[seen, :3, 3] @ base[:3, :3].T + base[:3, 3] - data.points[seen, 0]
    else:
        base, targets = base_and_targets_from_points(data.points, base_T_tip)
        fitted = replace(model, world_T_joint1=base)
        errors = row_errors(fitted, data, targets)
        d = errors.predicted - errors.measured
    return float(np.sqrt(np.mean(np.sum(d**2, axis=-1)))), None


def mix_ups(train, model: CpcModel, chain=None) -> Iterator[tuple[str, object, CpcModel]]:
    """The usual mix-ups, undone on the rows: (what was mixed up, the rows as they would
    be, the nominal model to judge them with). Joint columns swapped; the quaternion order
    (w, x, y, z read as x, y, z, w, and the reverse); conjugated quaternions; rows shifted
    by one against the joints; one position axis or one joint column in another unit (mm
    against m, deg against rad); the other pose mode (--pose-of); another tip link reached
    through fixed joints."""
    q, n = np.asarray(train.q, float), train.q.shape[1]
    names = train.joint_names
    for i in range(n):
        for j in range(i + 1, n):
            swapped = q.copy()
            swapped[:, [i, j]] = q[:, [j, i]]
            yield (
                f"joint columns {names[i]} and {names[j]} are swapped",
                replace(train, q=swapped),
                model,
            )
    for i in range(n):
        factors = (1000.0, 0.001) if model.prismatic[i] else (180.0 / np.pi, np.pi / 180.0)
        wrong = ("mm", "m") if model.prismatic[i] else ("rad", "deg")
        for factor, unit in zip(factors, wrong):
            scaled = q.copy()
            scaled[:, i] *= factor
            yield (
                f"joint column {names[i]} is in {unit}, unlike the others (check --angle-unit / "
                "--length-unit)",
                replace(train, q=scaled),
                model,
            )
    for step, text in (
        (1, "the measurements lag the joints by one row"),
        (-1, "the joints lag the measurements by one row"),
    ):
        rows = np.arange(len(q) - 1)
        joints, measured = (rows, rows + 1) if step == 1 else (rows + 1, rows)
        shifted = train.select(measured)
        yield f"rows are shifted by one: {text}", replace(shifted, q=q[joints]), model
    if train.poses is not None:
        yield from _pose_mix_ups(train, model)
    else:
        for axis in range(3):
            for factor, unit in ((1000.0, "m"), (0.001, "mm")):
                points = train.points.copy()
                points[..., axis] *= factor
                yield (
                    f"the {'xyz'[axis]} column is in {unit}, unlike the other axes (check "
                    "--length-unit)",
                    replace(train, points=points),
                    model,
                )
    if chain is not None:
        yield from _tip_mix_ups(train, model, chain)


def _pose_mix_ups(train, model: CpcModel) -> Iterator[tuple[str, object, CpcModel]]:
    """Quaternion order and sign, position units per axis and the pose mode of pose rows."""
    from scipy.spatial.transform import Rotation

    camera = getattr(train, "pose_of", "tip-in-world") == "world-in-tip"
    raw = invert_transforms(train.poses) if camera else train.poses  # as the file held them

    def rows(poses: np.ndarray, flip: bool = False):
        inverted = camera != flip
        return replace(train, poses=invert_transforms(poses) if inverted else poses)

    read = Rotation.from_matrix(raw[:, :3, :3]).as_quat()  # x, y, z, w as read
    for order, text in (
        ([1, 2, 3, 0], "the quaternion is written w, x, y, z (the columns need qx, qy, qz, qw)"),
        ([3, 0, 1, 2], "the quaternion columns hold x, y, z, w in another order"),
    ):
        fixed = raw.copy()
        fixed[:, :3, :3] = Rotation.from_quat(read[:, order]).as_matrix()
        yield text, rows(fixed), model
    conjugate = raw.copy()
    conjugate[:, :3, :3] = np.transpose(raw[:, :3, :3], (0, 2, 1))
    yield "the quaternions are conjugated (inverse rotations)", rows(conjugate), model
    for axis in range(3):
        for factor, unit in ((1000.0, "m"), (0.001, "mm")):
            scaled = raw.copy()
            scaled[:, axis, 3] *= factor
            yield (
                f"the {'xyz'[axis]} column is in {unit}, unlike the other axes (check "
                "--length-unit)",
                rows(scaled),
                model,
            )
    other = "tip-in-world" if camera else "world-in-tip"
    flipped = replace(rows(raw, flip=True), pose_of=other)
    yield f"the rows are {other} poses: pass --pose-of {other}", flipped, model


def _tip_mix_ups(train, model: CpcModel, chain) -> Iterator[tuple[str, object, CpcModel]]:
    """Other tip links of the URDF with the same actuated joints (fixed joints apart)."""
    from urdfcal.errors import UrdfcalError
    from urdfcal.robot.chain import load_chain

    if chain.document is None:
        return
    for link in chain.urdf.robot.links:
        if link.name == chain.tip:
            continue
        try:
            other = load_chain(chain.document, base=chain.base, tip=link.name)
        except UrdfcalError:
            continue
        if other.names != chain.names:
            continue
        candidate = CpcModel.from_chain(other)
        yield (
            f"the data measure link '{link.name}', not '{chain.tip}' (pass --tip {link.name})",
            train,
            candidate,
        )


def _columns_beyond_tip(train, chain) -> list[str]:
    """The ignored columns that name movable joints of the URDF."""
    if chain is None or chain.urdf is None:
        return []
    movable = {j.name for j in chain.urdf.robot.joints if j.type != "fixed"}
    return [c for c in getattr(train, "ignored_columns", ()) if c in movable]
