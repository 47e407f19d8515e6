"""``urdfcal.check``: how well a URDF predicts measurements, as a library call.

The forward kinematics come from pytorch-kinematics (:mod:`urdfcal.robot.torch_fk`), a reader
independent of the one ``fit`` uses, so a check can vouch for any URDF: a calibrated
one, a hand-edited one, a vendor's (beyond 65 536 rows, pytorch-kinematics checks a seeded
sample of them and urdfcal's own FK gives every row: :func:`~urdfcal.robot.torch_fk.
second_opinion`). The base frame is fitted to the train rows, freeing
what ``fit``'s nominal fit frees (the SVD fit for poses; for positions Kabsch then least
squares with the target offsets, or the measured point of plain x, y, z data, in the tip
frame), or taken from a fit report (which also gives the target offsets). So a check of
the nominal URDF reproduces the report's ``nominal`` residuals, and of the calibrated URDF
with its report the ``calibrated`` ones. Plane and point contact rows are scored by the
probe point's distance to its plane or point, with the report's probe and planes / points
(refitted to the train rows, the probe at the tip link origin, without a report).
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.api import Robot
from urdfcal.data.measurements import Measurements
from urdfcal.errors import MeasurementError
from urdfcal.identify.contact import ContactGeometry, fit_geometry
from urdfcal.identify.registration import (
    base_and_targets_from_points,
    base_from_tip_points,
    base_from_tip_poses,
)
from urdfcal.output import StrPath, atomic_write_text
from urdfcal.report.base_report import BaseReport, read_base_report
from urdfcal.report.compare import ReportError, RowResiduals, residual_summaries, row_residuals
from urdfcal.report.ranges import format_excess, outside_train_ranges
from urdfcal.robot.apply_compensation import checked_deflection
from urdfcal.robot.path import PathChain

if TYPE_CHECKING:
    from urdfcal.robot.chain import Chain
    from urdfcal.robot.compensation import CompensationFile
    from urdfcal.robot.torch_fk import SecondOpinion

SPLITS = ("all", "train", "test")


@dataclass(frozen=True, eq=False)
class Reference:
    """What a check takes from a fit instead of fitting it: the ``report`` (world_T_base,
    target offsets, tip_T_measured, contact geometry, train ranges) of a fit report at
    ``report_path`` or of a ``compensation`` YAML at ``compensation_path``."""

    report: BaseReport | None = None
    report_path: str | None = None
    compensation: CompensationFile | None = None
    compensation_path: str | None = None

    @property
    def source(self) -> str | None:
        """The file the reference came from."""
        return self.report_path or self.compensation_path

    def input_files(self) -> list[str]:
        """The files read, which no output may be."""
        return [p for p in (self.report_path, self.compensation_path) if p]

    def chain_ends(self, base: str | None, tip: str | None) -> tuple[str | None, str | None]:
        """``base``/``tip``, defaulting to the report's chain; a ReportError if they
        contradict it."""
        report = self.report
        if report is None:
            return base, tip
        for given, fitted, role in ((base, report.base, "base"), (tip, report.tip, "tip")):
            if given is not None and fitted is not None and given != fitted:
                raise ReportError(
                    f"{report.path}: was fitted on the chain {report.base} -> {report.tip}, "
                    f"but --{role} is {given}; leave --{role} out to use the report's"
                )
        return base or report.base, tip or report.tip

    def check_robot(self, robot: Robot) -> None:
        """A ReportError if the robot's joints are not the reference's."""
        if self.compensation is not None:
            self.compensation.check_chain(robot.chain)
        if self.report is not None:
            self.report.check_joints(robot.chain.names)


def read_reference(report: StrPath | None = None, compensation: StrPath | None = None) -> Reference:
    """The fit ``report`` JSON or the ``compensation`` YAML (not both) a check takes its
    frames from; an empty reference (fit the base) without either. Raises ReportError.

    >>> read_reference().report is None
    True
    """
    if compensation is not None:
        from urdfcal.robot.compensation import read_compensation

        if report is not None:
            raise ReportError(
                "--compensation carries the world_T_base of its own fit: leave --world-T-base out"
            )
        file = read_compensation(compensation)
        return Reference(file.base_report(), None, file, os.fspath(compensation))
    if report is not None:
        return Reference(read_base_report(report), os.fspath(report))
    return Reference()


@dataclass(frozen=True, eq=False)
class CheckResult:
    """The residuals of a URDF against measurements (:func:`check`).

    ``residuals``: per row of the checked split (m, rad; in the measurement frame, or the
    camera frame for world-in-tip data); ``world_T_base`` (4, 4) m and ``targets`` (K, 3)
    m in the tip frame, as fitted or read; ``source``: where they came from (for contact
    data: the probe and planes / points); ``fk_difference``: max |pytorch-kinematics −
    urdfcal FK| (m), over every row or, when ``sampled_rows`` is set (data beyond
    :data:`~urdfcal.robot.torch_fk.SECOND_OPINION_ROWS` rows), over a seeded sample of that
    many, the residuals then coming from urdfcal's FK; ``groups``: the rows' group-column
    values; ``checked_q``: the joint values of the checked rows; ``warnings``: one line
    each.
    """

    robot: Robot
    data: Measurements
    residuals: RowResiduals
    world_T_base: np.ndarray
    targets: np.ndarray | None
    source: str
    fk_difference: float
    groups: np.ndarray | None
    warnings: tuple[str, ...]
    reference: Reference
    tip_T_measured: np.ndarray | None = None
    sampled_rows: int | None = None  # FK by urdfcal's reader, pytorch-kinematics' on so many

    def summary(self) -> dict[str, Any]:
        """Count, mean, RMS and max of the position (mm) and orientation (deg) errors (per
        target, per camera axis where they apply)."""
        return residual_summaries(self.residuals)

    def group_summaries(self) -> dict[str, dict[str, Any]]:
        """:meth:`summary` per group-column value, in order of first appearance.

        >>> check(robot, data).group_summaries()  # no group column read
        {}
        """
        if self.groups is None:
            return {}
        values = list(dict.fromkeys(self.groups.tolist()))
        return {v: residual_summaries(self.residuals.select(self.groups == v)) for v in values}

    def rows_csv(self) -> str:
        """The per-row residuals as CSV text (``check --rows``).

        >>> check(robot, data).rows_csv().splitlines()[0]
        'line,split,position_mm,orientation_deg'
        """
        return rows_csv(self.residuals)

    def write_rows(self, path: StrPath, force: bool = False) -> None:
        """Write :meth:`rows_csv` to ``path`` atomically (never over an input; an existing
        file only with ``force``)."""
        inputs = [self.robot.source, self.data.path, *self.reference.input_files()]
        atomic_write_text(path, self.rows_csv(), inputs=inputs, force=force)


def check(
    robot: Robot,
    data: Measurements,
    reference: Reference | None = None,
    *,
    split: str = "all",
    angle_unit: str = "rad",
    length_unit: str = "m",
) -> CheckResult:
    """Residuals of ``robot``'s URDF (pytorch-kinematics FK) against ``data``: the base
    fitted to the train rows, or taken from ``reference`` (:func:`read_reference`); only
    the ``split`` rows ("all", "train", "test") scored. ``angle_unit`` / ``length_unit``
    shape the warning text on rows outside the train ranges. Raises MeasurementError or
    ReportError with one line.

    >>> result = check(robot, data)
    >>> result.residuals.kind, result.summary()["position_mm"]["count"] == len(data.q)
    ('pose', True)
    """
    reference = Reference() if reference is None else reference
    chain, report, compensation = robot.chain, reference.report, reference.compensation
    warnings = list(data.warnings)
    q = data.q if compensation is None else _deflected(robot, data, reference, warnings)
    opinion = _second_opinion(chain, q, warnings)
    base_T_tip, cross_check = opinion.base_T_tip, opinion.difference
    tip_T_measured = None
    targets: np.ndarray | None = None
    if data.contact_kind is not None:
        data, geometry, source, more = _contact_geometry(data, reference, base_T_tip, robot)
        warnings += more
        residuals = contact_residuals(data, geometry, base_T_tip)
        world_T_base = np.eye(4)
    elif report is not None:
        world_T_base = report.world_T_base
        targets = report.target_offsets(data.target_ids, data.kind)
        source = f"from {reference.source}"
        if report.tip_T_measured is not None:  # the measured frame of an `estimate` fit
            tip_T_measured = report.tip_T_measured
            base_T_tip = base_T_tip @ report.tip_T_measured
            source += f" (with its tip_T_measured: {pose_text(report.tip_T_measured)})"
    elif isinstance(chain, PathChain) and data.poses is not None:
        world_T_base, source = np.eye(4), "the observer link's frame (--observer)"
    else:
        data, dropped = data.trained_targets()
        if dropped:
            warnings.append(
                f"target(s) {', '.join(dropped)} never seen in a train row: their offsets "
                "cannot be fitted, so they are left out"
            )
        world_T_base, targets, source = _fit_base(data, base_T_tip)
    if data.contact_kind is None:
        residuals = row_residuals(data, world_T_base, base_T_tip, targets)
    groups, checked = data.groups, data.q
    if split != "all":
        chosen = residuals.split == split
        if not chosen.any():
            raise MeasurementError(f"{data.path}: no {split} rows (see its split column)")
        residuals, checked = residuals.select(chosen), checked[chosen]
        groups = None if groups is None else groups[chosen]
    warnings += _range_warnings(reference, chain.names, checked, angle_unit, length_unit)
    return CheckResult(
        robot,
        data,
        residuals,
        world_T_base,
        targets,
        source,
        cross_check,
        groups,
        tuple(warnings),
        reference,
        tip_T_measured,
        opinion.rows if not opinion.by_torch else None,
    )


def _second_opinion(chain: Chain, q: np.ndarray, warnings: list[str]) -> SecondOpinion:
    """base_T_tip (N, 4, 4) of ``chain`` at q (N, n) with pytorch-kinematics' opinion
    (:func:`urdfcal.robot.torch_fk.second_opinion`; an observer's chain through both paths);
    a warning when it and urdfcal's FK disagree."""
    from urdfcal.robot.torch_fk import FK_AGREEMENT, second_opinion  # imports torch (~2 s)
    from urdfcal.robot.torch_path import torch_chain_fk

    assert chain.document is not None
    opinion = second_opinion(chain, q, fk=lambda rows: torch_chain_fk(chain, rows))
    if opinion.difference > FK_AGREEMENT:
        warnings.append(
            f"pytorch-kinematics and urdfcal's URDF reader disagree by {opinion.difference:.3g} "
            "m on this chain (please report it); the residuals use pytorch-kinematics"
        )
    return opinion


def _range_warnings(
    reference: Reference, names: list[str], q: np.ndarray, angle_unit: str, length_unit: str
) -> list[str]:
    """Where the calibrated URDF extrapolates: a warning (a list of 0 or 1) on the scored
    joint values ``q`` (N, n), rad or m, outside the report's train ranges."""
    report = reference.report
    if report is None or not report.ranges:
        return []
    outside, excess = outside_train_ranges(report.ranges, names, q)
    if not excess:
        return []
    units = {"angle_unit": angle_unit, "length_unit": length_unit}
    text = format_excess(excess, int(outside.sum()), len(q), **units)
    return [f"{text} (train ranges from {reference.report_path})"]


def _deflected(
    robot: Robot, data: Measurements, reference: Reference, warnings: list[str]
) -> np.ndarray:
    """The joint values (N, n) of tracker ``data`` deflected by the reference's compliance
    term (rad or m); a warning when ``robot`` is not the compensation's URDF. Contact data
    are refused (ReportError): a compensation comes from a tracker fit."""
    compensation = reference.compensation
    assert compensation is not None
    if data.contact_kind is not None:
        raise ReportError(
            f"{reference.compensation_path}: a compensation comes from a tracker fit; "
            f"these are {data.kind} contact data"
        )
    if not _same_file(robot.source, compensation.urdf):
        warnings.append(
            f"{robot.source} is not the URDF of {reference.compensation_path} "
            f"({compensation.urdf.name}), whose geometry was fitted with the term"
        )
    compliance = compensation.compliance
    return checked_deflection(compliance, data.q, compliance.deflect(data.q), data.lines)


def _contact_geometry(
    data: Measurements, reference: Reference, base_T_tip: np.ndarray, robot: Robot
) -> tuple[Measurements, ContactGeometry, str, list[str]]:
    """(data, ContactGeometry, what it is, warnings) for contact rows: the report's probe and
    planes / points, or, without a report, planes / points refitted to the train rows with
    the probe at the tip link origin."""
    kind = data.contact_kind
    assert kind is not None
    if reference.report is not None:
        geometry = reference.report.contact_geometry(kind, data.contact_ids)
        xyz = ", ".join(f"{v * 1000:+.4f}" for v in geometry.probe)
        return data, geometry, f"probe ({xyz}) mm and the {kind}s from {reference.source}", []
    data, dropped = data.trained_targets()
    warnings = []
    if dropped:
        warnings.append(
            f"{kind}(s) {', '.join(dropped)} touched by too few train rows to be refitted: left out"
        )
    rows = data.split == "train"
    label = f"the {np.count_nonzero(rows)} train rows"
    if not rows.any():
        rows, label = np.ones(len(data.q), dtype=bool), f"all {len(data.q)} rows (none is train)"
    sub = data.select(rows)
    assert sub.contact is not None
    geometry = fit_geometry(
        kind, data.contact_ids, np.zeros(3), base_T_tip[rows, :3, 3], sub.contact
    )
    tip = "tip" if robot.default_tip else robot.tip
    text = (
        f"no report: the {kind}s are refitted to {label} with the probe at the {tip}"
        " link origin (give the fit's report with --world-T-base REPORT to use its probe and "
        f"{kind}s)"
    )
    return data, geometry, text, warnings


def contact_residuals(
    data: Measurements, geometry: ContactGeometry, base_T_tip: np.ndarray
) -> RowResiduals:
    """Per contact row, the distance (m) of the probe point (base_T_tip (N, 4, 4) · probe)
    to its plane or point."""
    p = base_T_tip[:, :3, :3] @ geometry.probe + base_T_tip[:, :3, 3]
    assert data.contact is not None
    if geometry.kind == "plane":
        assert geometry.planes is not None
        plane = geometry.planes[data.contact]
        distance = np.abs(np.einsum("ni,ni->n", plane[:, :3], p) - plane[:, 3])
    else:
        assert geometry.points is not None
        distance = np.linalg.norm(p - geometry.points[data.contact], axis=1)
    return RowResiduals(
        data.kind,
        tuple(data.contact_ids),
        np.asarray(data.lines),
        np.asarray(data.split),
        distance,
        None,
        np.asarray(data.contact),
    )


def _same_file(a: StrPath, b: StrPath) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _fit_base(
    data: Measurements, base_T_tip: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None, str]:
    """(world_T_base, targets or None, description) fitted to the train rows (all rows when
    none is train), freeing what ``fit``'s nominal fit frees: the base, and the target
    offsets of target data (plain position data measure the tip link origin itself)."""
    rows = data.split == "train"
    label = f"fitted to the {np.count_nonzero(rows)} train rows"
    if not rows.any():
        rows = np.ones(len(data.q), dtype=bool)
        label = f"fitted to all {len(data.q)} rows (none is train)"
    if data.kind == "pose":
        assert data.poses is not None
        return base_from_tip_poses(data.poses[rows], base_T_tip[rows]), None, label + " (SVD)"
    assert data.points is not None
    if data.kind == "position":
        seen = rows & np.all(np.isfinite(data.points[:, 0]), axis=1)
        world_T_base = base_from_tip_points(data.points[seen, 0], base_T_tip[seen, :3, 3])
        return world_T_base, None, label + " (Kabsch; the tip link origin is measured)"
    world_T_base, targets = base_and_targets_from_points(data.points[rows], base_T_tip[rows])
    return world_T_base, targets, f"{label} with the target offsets (least squares)"


def pose_text(T: np.ndarray) -> str:
    """A pose (4, 4) as ``xyz (...) m, rpy (...) rad`` (fixed-axis x-y-z angles)."""
    xyz = ", ".join(f"{v:+.6f}" for v in T[:3, 3])
    rpy = ", ".join(f"{v:+.6f}" for v in Rotation.from_matrix(T[:3, :3]).as_euler("xyz"))
    return f"xyz ({xyz}) m, rpy ({rpy}) rad"


def rows_csv(residuals: RowResiduals) -> str:
    """Per-row residuals as CSV text: ``line, split`` and ``position_mm`` (pose and position
    data) and ``orientation_deg`` (pose data), or ``position_mm_<id>`` per target (empty
    where the target was not seen); camera rows add ``camera_x_mm`` ... (signed, the
    camera frame; ``position_mm`` is then their norm). Full float precision."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    if residuals.contact is not None:
        writer.writerow(["line", "split", residuals.kind, "distance_mm"])
        for k in range(len(residuals.lines)):
            writer.writerow(
                [
                    int(residuals.lines[k]),
                    str(residuals.split[k]),
                    residuals.target_ids[residuals.contact[k]],
                    repr(float(residuals.position[k] * 1000.0)),
                ]
            )
        return out.getvalue()
    camera = residuals.camera
    if residuals.kind == "targets":
        writer.writerow(["line", "split", *(f"position_mm_{t}" for t in residuals.target_ids)])
    else:
        writer.writerow(
            ["line", "split", "position_mm"]
            + (["orientation_deg"] if residuals.kind == "pose" else [])
            + ([f"camera_{a}_mm" for a in "xyz"] if camera is not None else [])
        )
    for k in range(len(residuals.lines)):
        position = np.atleast_1d(residuals.position[k]) * 1000.0
        cells = ["" if not np.isfinite(v) else repr(float(v)) for v in position]
        if residuals.orientation is not None:
            cells.append(repr(float(np.degrees(residuals.orientation[k]))))
        if camera is not None:
            cells += [repr(float(v * 1000.0)) for v in camera[k]]
        writer.writerow([int(residuals.lines[k]), str(residuals.split[k]), *cells])
    return out.getvalue()
