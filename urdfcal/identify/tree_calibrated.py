"""Several tips in one fit (``urdfcal fit --tip A --tip B``): the fit, its URDF, report
and overlay, as :func:`urdfcal.api.fit_chain` makes them for one chain.

The rows are read by :func:`urdfcal.data.tree_data.read_tree_measurements`.
:func:`fit_tree` fits every tip's train rows at once (:mod:`urdfcal.identify.tree_fit`):
the joints the tips share once, each branch's own. Frames and units as in
:mod:`urdfcal.api`: rad or m for joints, m for poses; world is the measurement frame.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from urdfcal.data.columns import check_column_names
from urdfcal.data.tree_data import TIP_COLUMN, TreeData
from urdfcal.errors import UrdfError
from urdfcal.identify.noise import checked_sigma_mm
from urdfcal.identify.prior import Prior
from urdfcal.identify.tree_export import TreeExport, export_tree
from urdfcal.identify.tree_fit import TreeFit, start_models
from urdfcal.identify.tree_stages import TreeSettings, TreeStages, run_tree_stages
from urdfcal.output import (
    StrPath,
    atomic_write_bytes,
    atomic_write_text,
    check_output_path,
    per_tip_paths,
)
from urdfcal.report.observer_tree_report import (
    observer_frame,
    observer_tree_entry,
    observer_tree_notes,
)
from urdfcal.report.tree_report import tree_overlay, tree_report
from urdfcal.robot.document import read_document
from urdfcal.robot.observer_tree import ObserverTree, load_observer_tree
from urdfcal.robot.overlay import ur_comments, utc_now
from urdfcal.robot.tree import Tree, load_tree
from urdfcal.robot.ur_tree_overlay import check_ur_tree, ur_tree_overlays

__all__ = ["TreeCalibrated", "fit_tree", "load_tree_robot"]


def load_tree_robot(
    path: StrPath,
    base: str | None,
    tips: Iterable[str],
    *,
    xacro: bool = False,
    package_dirs: Mapping[str, StrPath] | None = None,
    xacro_args: Mapping[str, str] | None = None,
    xacro_env: bool = False,
    observer: str | None = None,
) -> Tree:
    """The tree of ``tips`` below ``base`` (default: the root link) of a URDF (or xacro,
    as :func:`urdfcal.load_robot` reads it); with ``observer`` (a link, ``--observer``),
    the paths from the observer to each tip instead, the rows in its frame
    (:class:`~urdfcal.robot.observer_tree.ObserverTree`). Raises :class:`UrdfError`.

    >>> import urdfcal
    >>> tree = urdfcal.load_tree_robot("tests/fixtures/dual_arm_head.urdf", None,
    ...     ["left_target", "right_target"], observer="head_camera_optical_frame")
    >>> tree.joint_names[:3]  # shared by both paths, fitted once
    ('head_tilt_joint', 'head_pan_joint', 'torso_yaw')
    """
    packages = {name: Path(folder) for name, folder in (package_dirs or {}).items()}
    document = read_document(
        Path(path),
        packages=packages,
        xacro_args=dict(xacro_args or {}),
        xacro=xacro,
        xacro_env=xacro_env,
    )
    if observer is not None and base is not None:
        raise UrdfError("--base is not used with --observer: the paths start at the observer")
    if observer is None:
        tree = load_tree(document, base, tuple(tips))
    else:
        tree = load_observer_tree(document, observer, tuple(tips))
    check_column_names(tree.joint_names, document.path.name)
    if TIP_COLUMN in tree.joint_names:
        raise UrdfError(
            f"{document.path.name}: joint '{TIP_COLUMN}' has the name of the measurements "
            "CSV's tip column; rename it to fit several tips"
        )
    return tree


@dataclass(frozen=True)
class TreeCalibrated:
    """The result of :func:`fit_tree`: the fit, the calibrated URDF (``export.text``,
    checked by FK on every chain), the report (a JSON-ready dict) and the overlay; fitted
    with ``overlay_format="ur"``, also UR's calibration YAML of each tip's arm."""

    tree: Tree
    source: str
    fit: TreeFit
    export: TreeExport
    report: dict
    warnings: tuple[str, ...]
    #: per tip, its rows fitted ("train") and held out ("test"); the start's options
    rows: tuple[dict, ...] = field(default=(), repr=False)
    settings: TreeSettings = field(default_factory=TreeSettings, repr=False)
    overlay_format: str = "urdfcal"
    #: {tip: UR calibration YAML text} (``overlay_format="ur"``)
    ur_texts: dict[str, str] = field(default_factory=dict, repr=False)

    def plot(self, path: StrPath, *, inputs: Iterable[StrPath] = (), force: bool = False) -> Path:
        """Write the figure of every tip's errors before (the registered nominal tree, the
        fit's start) and after calibration, per row (PNG, or HTML for ``.html``;
        :mod:`urdfcal.report.tree_plots`); returns the real path written."""
        from urdfcal.report.tree_plots import plot_tree_fit, tip_errors

        train = [rows["train"] for rows in self.rows]
        known, estimate = self.settings.world_T_base, self.settings.estimate
        _, nominal, nominal_targets = start_models(self.tree, train, known, estimate)
        errors, summary = {}, {}
        for k, tip in enumerate(self.tree.tips):
            targets = {
                "nominal": nominal_targets[k],
                "calibrated": self.fit.targets[k] if self.fit.targets else None,
            }
            errors[tip] = tip_errors(nominal[k], self.fit.models[k], self.rows[k], targets)
            summary[tip] = [
                _summary_line(s, self.report["tips"][tip][s]) for s in ("train", "test")
            ]
        names = ", ".join(Path(str(self.report["inputs"][key])).name for key in ("urdf", "data"))
        title = f"urdfcal fit: {names} (tips {', '.join(self.tree.tips)})"
        sources = [self.source, *inputs]
        return plot_tree_fit(
            path, errors=errors, title=title, summary=summary, inputs=sources, force=force
        )

    def overlay(self) -> str:
        """The ``urdfcal`` overlay YAML of every joint the fit changed, on every chain."""
        return tree_overlay(self.tree, self.export, self.source)

    def ur_overlays(self) -> dict[str, str]:
        """``{tip: YAML text}``: Universal Robots' calibration file of each tip's arm
        (:mod:`urdfcal.robot.ur_tree_overlay`), for a fit run with ``overlay_format="ur"``
        (which keeps the tool joints nominal where it can); else :class:`UrdfError`."""
        if self.overlay_format != "ur":
            raise UrdfError("the ur overlays need the fit run with overlay_format='ur'")
        return dict(self.ur_texts)

    def overlay_paths(self, overlay: StrPath) -> dict[str, str]:
        """``{what: path}`` the overlay ``overlay`` is written to: itself (``"overlay"``), or
        with ``overlay_format="ur"`` one file per tip, ``cell.yaml`` -> ``cell.<tip>.yaml``."""
        if self.overlay_format != "ur":
            return {"overlay": os.fspath(overlay)}
        return per_tip_paths(overlay, self.tree.tips)

    def write(
        self,
        output: StrPath,
        *,
        report: StrPath | None = None,
        overlay: StrPath | None = None,
        plot: StrPath | None = None,
        force: bool = False,
        inputs: Iterable[StrPath] = (),
    ) -> list[str]:
        """Write the calibrated URDF (and the JSON report, the overlay YAML, with
        ``overlay_format="ur"`` one per tip (:meth:`overlay_paths`), the figure)
        atomically, after every output path is checked (the figure first: a figure that
        cannot be drawn leaves nothing written); returns the paths written."""
        from urdfcal.output import strict_json

        sources = [self.source, *inputs]
        overlays = self.overlay_paths(overlay) if overlay is not None else {}
        targets = [p for p in (output, report, *overlays.values(), plot) if p is not None]
        for target in targets:
            check_output_path(target, inputs=sources, force=force)
        if len({os.path.realpath(os.fspath(t)) for t in targets}) < len(targets):
            raise UrdfError("two outputs have the same path: give each its own")
        texts = {}
        if report is not None:
            document = dict(self.report, inputs={**self.report["inputs"], "output": str(output)})
            texts[report] = strict_json(document) + "\n"
        if overlay is not None and self.overlay_format == "ur":
            texts.update({overlays[tip]: text for tip, text in self.ur_texts.items()})
        elif overlay is not None:
            texts[overlay] = self.overlay()
        if plot is not None:
            self.plot(plot, inputs=inputs, force=force)
        atomic_write_bytes(output, self.export.text, inputs=sources, force=force)
        for target, text in texts.items():
            atomic_write_text(target, text, inputs=sources, force=force)
        return [os.fspath(t) for t in targets]


def fit_tree(
    tree: Tree,
    measured: TreeData,
    *,
    world_T_base: np.ndarray | None = None,
    sigma_mm: float | tuple[float, float, float] | None = None,
    sigma_deg: float | None = None,
    prior: Prior | None = None,
    model: str = "auto",
    free: tuple[str, ...] = (),
    fix: tuple[str, ...] = (),
    holdout: float | None = None,
    seed: int = 0,
    source: str = "",
    accept_poor_fit: bool = False,
    allow_unidentifiable: bool = False,
    outlier_threshold: float = 3.0,
    loss: str = "linear",
    drop_outliers: bool = False,
    measured_frame: str = "tip",
    overlay_format: str = "urdfcal",
) -> TreeCalibrated:
    """Fit every tip's train rows in one least squares, write the corrected URDF bytes
    (checked by FK on every chain at all rows) and the report; nothing is written to disk.
    A known ``world_T_base`` (4, 4; "identity" data) is kept and joint 1's origin is then
    calibrated; ``prior``: a Gaussian prior on the link parameters (``--prior-mm``,
    ``--prior-deg``); ``model``: "auto" (the evidence's prior when the rows ask for one)
    or "full" (``--model``); ``free``/``fix``: parameter names (the report's) freed or held
    nominal (``--free``/``--fix``); ``holdout``: a fraction of each tip's train rows moved to
    the test split with ``seed`` (``--holdout``, ``--seed``). Each tip is then judged as
    one chain is (:mod:`urdfcal.identify.tree_stages`): a joint no tip's rows see is an
    :class:`IdentificationError`, a tip whose fit cannot be this robot's a
    :class:`PoorFitError` naming it unless ``accept_poor_fit`` (then a warning, and its
    report's ``judgement`` says so). Raises :class:`IdentificationError` naming what the
    rows cannot tell apart, unless ``allow_unidentifiable`` (those stay nominal, a joint no
    tip's rows see is held at its median; warnings name them). ``loss``,
    ``outlier_threshold``, ``drop_outliers`` (the report's ``tips.<tip>.dropped_rows``) as
    for one chain; ``measured_frame="estimate"``: each tip's measured frame is fitted on its
    tip link (full poses; the report's ``tip_T_measured``; tool joints keep their XML), on an
    observer tree too; ``overlay_format="ur"``: each tip's arm also in UR's layout
    (:meth:`TreeCalibrated.ur_overlays`; OverlayError before the fit for a tip that is not a
    UR arm). An observer tree (:func:`load_tree_robot` with ``observer``) is
    fitted in the observer link's frame (no ``world_T_base``) and its report gains an
    ``observer`` entry; there ``sigma_mm`` may be three stds (mm), of x, y and z of the
    observer frame (a camera sees depth worse), each its own noise group (the report's
    ``sigma.sigma_mm_camera``).
    """
    if measured_frame not in ("tip", "estimate"):
        raise UrdfError(f"--measured-frame {measured_frame} is not 'tip' or 'estimate'")
    if overlay_format not in ("urdfcal", "ur"):
        raise UrdfError(f"--overlay-format {overlay_format} is not 'urdfcal' or 'ur'")
    if overlay_format == "ur":
        check_ur_tree(tree)
    world_T_base = observer_frame(tree, world_T_base)
    sigma_mm = checked_sigma_mm(sigma_mm, isinstance(tree, ObserverTree), sigma_deg)
    if holdout:
        measured = measured.held_out(tree, holdout, seed)
    train = [measured.of_tip(tree, k) for k in range(len(tree.tips))]
    warnings = list(measured.data.warnings)
    pose = measured.data.poses is not None
    if sigma_deg is not None and not pose:
        warnings.append("--sigma-deg is not used: position data have no orientation")
        sigma_deg = None
    settings = TreeSettings(
        world_T_base=world_T_base,
        sigma_mm=sigma_mm,
        sigma_deg=sigma_deg,
        prior=prior,
        model=model,
        free=tuple(free),
        fix=tuple(fix),
        accept_poor_fit=accept_poor_fit,
        allow_unidentifiable=allow_unidentifiable,
        outlier_threshold=outlier_threshold,
        loss=loss,
        drop_outliers=drop_outliers,
        estimate=measured_frame == "estimate",
    )
    stages = run_tree_stages(tree, train, settings)
    return _calibrated(tree, measured, stages, settings, source, holdout, warnings, overlay_format)


def _calibrated(
    tree: Tree,
    measured: TreeData,
    stages: TreeStages,
    settings: TreeSettings,
    source: str,
    holdout: float | None,
    warnings: list[str],
    overlay_format: str = "urdfcal",
) -> TreeCalibrated:
    """The URDF bytes, the report and the UR overlays of the fit ``stages`` found (see
    :func:`fit_tree`)."""
    fit, pose = stages.fit, measured.data.poses is not None
    every = [measured.of_tip(tree, k, None) for k in range(len(tree.tips))]
    export = export_tree(
        tree,
        fit.models,
        [d.q for d in every],
        pose=pose,
        world_T_base=settings.world_T_base,
        estimate=settings.estimate,
        hold_tool=overlay_format == "ur",  # the UR layout has no tool entries
    )
    test = [measured.of_tip(tree, k, "test") for k in range(len(tree.tips))]
    source = source or str(tree.document.path)
    report = tree_report(tree, fit, export, stages.kept, test, source)
    report["inputs"]["data"] = measured.data.path
    ur_texts: dict[str, str] = {}
    if overlay_format == "ur":
        ur_texts, found = _ur_texts(tree, export, source, measured)
        warnings = [*warnings, *found]
    report["data"] = {"warnings": list(warnings)}
    if holdout:
        data = measured.data
        report["data"]["holdout_lines"] = data.lines[data.split == "test"].tolist()
    report["selection"] = fit.selection
    report["prior"] = fit.selection.get("prior")
    if isinstance(tree, ObserverTree):
        report["observer"] = observer_tree_entry(tree)
        warnings = [*observer_tree_notes(tree), *warnings]
    warnings = warnings + _judged(tree, stages, report)
    rows = tuple(
        {"train": kept, "test": held} for kept, held in zip(stages.kept, test, strict=True)
    )
    return TreeCalibrated(
        tree, source, fit, export, report, tuple(warnings), rows, settings, overlay_format, ur_texts
    )


def _ur_texts(
    tree: Tree, export: TreeExport, source: str, measured: TreeData
) -> tuple[dict[str, str], list[str]]:
    """Each tip's UR calibration YAML of the written URDF (headed as one chain's file),
    and the layout's warnings."""
    from urdfcal import __version__

    comments = ur_comments(__version__, source, str(measured.data.path), utc_now())
    pose = measured.data.poses is not None
    return ur_tree_overlays(tree, tree.document.data, export.text, pose=pose, comments=comments)


def _judged(tree: Tree, stages: TreeStages, report: dict) -> list[str]:
    """The report's entries of the judge and of the rows (``report``, in place): what the
    rows cannot determine, the loss, each tip's outliers (the judge's, less the rows
    dropped), judgement and dropped rows; returns the
    warnings (the combinations kept nominal, the joints held, a poor fit accepted)."""
    fit, verdict = stages.fit, stages.verdict
    report["parameters"]["unidentifiable"] = list(fit.unidentifiable)
    report["loss"] = fit.loss
    for k, tip in enumerate(tree.tips):
        left_out = {o["row"] for o in stages.dropped[k]}
        report["tips"][tip]["outliers"] = [
            {"line": o["line"], "normalised": o["normalised_residual"]}
            for o in verdict.outliers[k]
            if o["row"] not in left_out
        ]
        report["tips"][tip]["judgement"] = verdict.verdicts[k].report()
        report["tips"][tip]["dropped_rows"] = [dict(o) for o in stages.dropped[k]]
    warnings = [f"not identifiable, kept nominal: {text}" for text in fit.unidentifiable]
    warnings += [
        f"{u.text()}: held at its median, its parameters kept nominal" for u in verdict.unseen
    ]
    if verdict.poor:  # (the report's judgement says so; not among its warnings)
        warnings.append(f"written with --accept-poor-fit: {verdict.summary()}")
    return warnings


def _summary_line(split: str, summary: dict) -> str:
    """One split's residuals of one tip (the report's entry), in a line."""
    if not summary["rows"]:
        return f"{split}: no rows"
    text = f"{split}: {summary['rows']} rows, position RMS {summary['position_rms_mm']:.4g} mm"
    if "rotation_rms_deg" in summary:
        text += f", rotation RMS {summary['rotation_rms_deg']:.4g} deg"
    return text
