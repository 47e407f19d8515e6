"""The result of :func:`urdfcal.fit`: the corrected URDF, its report, and the CLI's writes.

:class:`Calibrated` holds the URDF bytes (checked by forward kinematics), the report and
what ``fit``'s other outputs need (overlay, compensation, plot); :meth:`Calibrated.write`
writes them as ``urdfcal fit`` does: every path checked first, each file complete before
any is renamed into place, never over an input or (without ``force``) an existing file.
"""

from __future__ import annotations

import contextlib
import copy
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from urdfcal.data.measurements import Measurements
from urdfcal.errors import IdentificationError, OutputError, UrdfError
from urdfcal.identify.calibrate import Calibration
from urdfcal.model.cpc import CpcModel, UrdfOrigins
from urdfcal.output import (
    StrPath,
    TemporaryOutput,
    atomic_output,
    check_output_path,
    strict_json,
)
from urdfcal.report.residuals import camera_errors, orientation_errors, position_errors

if TYPE_CHECKING:
    from urdfcal.api import FitOptions, Robot

#: A progress callback: (steps done since the last call, note).
ProgressFn = Callable[[int, str], None]


@dataclass(frozen=True, eq=False)
class Export:
    """A model written into the URDF: its origins (world_T_base, tip_T_measured) and bytes."""

    model: CpcModel
    origins: UrdfOrigins
    text: bytes


@dataclass(frozen=True, eq=False)
class Calibrated:
    """The result of :func:`fit`: the corrected URDF, its report and what can be written.

    ``urdf_text``: the corrected URDF (bytes; only joint origins, and the last joint's axis
    when the tip link is its child, differ from the input), checked by forward kinematics
    against the identified model to 1e-9 m / rad; ``calibration``: the identified models;
    ``warnings``: one-line warnings of reading and fitting; a fit judged poor
    (``calibration.verdict``) raises :class:`~urdfcal.errors.PoorFitError` unless
    ``accept_poor_fit``.
    """

    robot: Robot
    data: Measurements
    options: FitOptions
    calibration: Calibration
    warnings: tuple[str, ...]
    _export: Export = field(repr=False)
    _compensation: Export | None = field(repr=False)
    _report: dict = field(repr=False)

    @property
    def urdf_text(self) -> bytes:
        """The corrected URDF."""
        return self._export.text

    @property
    def poor_fit_warning(self) -> str | None:
        """The warning of a fit that cannot be this robot's, kept with ``accept_poor_fit``
        (the last of :attr:`warnings`), or None."""
        verdict = self.calibration.verdict
        if verdict is None or not verdict.poor:
            return None
        return self.warnings[-1]

    @property
    def world_T_base(self) -> np.ndarray:
        """(4, 4) m: the base link in the measurement frame, as fitted (or as given)."""
        return self._export.origins.world_T_base

    @property
    def report(self) -> dict:
        """The report (the JSON that ``--report`` writes) of an unnamed output."""
        return self.report_for()

    def report_for(
        self, output: StrPath | None = None, compensation: StrPath | None = None
    ) -> dict:
        """The report naming ``output`` (the corrected URDF's path) and the compensation
        files (``compensation``: the YAML's path).

        >>> cal.report_for("out.urdf")["inputs"]["output"]
        'out.urdf'
        """
        report = copy.deepcopy(self._report)
        report["inputs"]["output"] = None if output is None else os.fspath(output)
        if "compensation" in report and self._compensation is not None:
            report["compensation"]["files"] = (
                None
                if compensation is None
                else {
                    "yaml": os.fspath(compensation),
                    "urdf": str(compensation_urdf_path(compensation)),
                }
            )
        return report

    def predict(self, q: np.ndarray) -> np.ndarray:
        """world_T_tip (N, 4, 4), m, of the calibrated model at joint values q (N, n).

        >>> cal.predict(data.q[:1]).shape
        (1, 4, 4)
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if q.ndim != 2 or q.shape[1] != self.robot.chain.n:
            raise ValueError(f"q must be (N, {self.robot.chain.n}), got {q.shape}")
        return self.calibration.model.fk(q)

    def overlay(self, fmt: str | None = None, output: StrPath | None = None) -> str:
        """The overlay YAML text (``"urdfcal"`` or ``"ur"``; default: the fit's
        ``overlay_format``, which ``"ur"`` needs), naming ``output`` as the calibrated URDF.
        Raises :class:`UrdfError` when the layout cannot hold the chain.

        >>> "joint_1" in cal.overlay()
        True
        """
        return self._overlay(fmt, self.report_for(output))[0]

    def _overlay(self, fmt: str | None, report: dict) -> tuple[str, list[str]]:
        from urdfcal.robot.overlay import overlay_yaml

        fmt = self.options.overlay_format if fmt is None else fmt
        if fmt == "ur" and self.options.overlay_format != "ur":
            raise UrdfError("the ur overlay needs the fit run with overlay_format='ur'")
        chain = self.robot.chain
        return overlay_yaml(
            fmt, self.robot.urdf_bytes, self.urdf_text, chain, self._export.origins, report
        )

    def compensation_files(self, yaml_path: StrPath) -> tuple[str, bytes]:
        """(YAML text, URDF bytes) of the compliance term, as ``--compensation yaml_path``
        writes them (the YAML names its URDF ``yaml_path`` with ``.urdf``). Raises
        :class:`IdentificationError` when the fit found no term.

        >>> cal.compensation_files("comp.yaml")
        Traceback (most recent call last):
        urdfcal.errors.IdentificationError: --compensation comp.yaml: no compliance term...
        """
        from urdfcal.robot.compensation import compensation_yaml  # imports yaml: only when asked

        compensation = self.calibration.compensation
        exported = self._compensation
        if compensation is None or exported is None:
            reason = self.calibration.selection.get("compliance", {}).get("reason", "")
            raise IdentificationError(
                f"--compensation {os.fspath(yaml_path)}: no compliance term was found"
                + (f" ({reason})" if reason else "")
                + "; nothing to write: leave --compensation out, or pass --compliance on"
            )
        train = self.data.train
        targets = None
        if compensation.targets is not None:
            targets = dict(zip(train.target_ids, compensation.targets, strict=True))
        yaml_text = compensation_yaml(
            compensation.compliance,
            self.robot.chain,
            urdf=compensation_urdf_path(yaml_path).name,
            world_T_base=exported.origins.world_T_base,
            tip_T_measured=exported.origins.tip_T_measured,
            targets=targets,
            inputs={"urdf": self.robot.source, "data": self.data.path},
        )
        return yaml_text, exported.text

    def input_files(self) -> list[str]:
        """The files the fit read (URDF, data, world_T_base JSON): never overwritten."""
        return [self.robot.source, self.data.path, *self.options.input_files()]

    def write(
        self,
        path: StrPath,
        report: StrPath | None = None,
        force: bool = False,
        *,
        plot: StrPath | None = None,
        overlay: StrPath | None = None,
        compensation: StrPath | None = None,
        progress: ProgressFn | None = None,
    ) -> Written:
        """Write the corrected URDF to ``path`` and, when given, the report JSON, the plot
        (.png, or .html with a 3-D view), the overlay YAML and the compensation YAML (with
        its URDF beside it), as ``urdfcal fit`` does: all paths checked first, each file
        complete before any is renamed into place (the URDF bytes were checked by fit()); an
        existing file is an :class:`OutputError` unless ``force``. Returns the paths written
        and the overlay's warnings (also in the written report).

        >>> import shutil, tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> cal.write(folder / "out.urdf", report=folder / "r.json").paths[1].endswith("r.json")
        True
        >>> shutil.rmtree(folder)
        """
        inputs = self.input_files()
        outputs = Outputs(path, report, plot, overlay, compensation)
        outputs.check(inputs, force=force, compliance=self.options.compliance)
        files = None  # without a term: the error, before any write
        if compensation is not None:
            files = self.compensation_files(compensation)
        full = self.report_for(path, compensation)
        overlay_warnings: list[str] = []
        if overlay is not None:  # before anything is written: a layout that cannot hold it
            overlay_text, overlay_warnings = self._overlay(None, full)
            full["data"]["warnings"].extend(overlay_warnings)
        if progress is not None:
            progress(1, "writing")
        # urdf_text was checked against the model by fit(), and goes to disk byte for byte
        # through the descriptor that made the temporary file: no second check of the file.
        # Every file is complete before any is renamed into place: no run leaves one alone
        with atomic_output(path, inputs=inputs, force=force, suffix=".urdf") as tmp:
            _write(tmp, self.urdf_text, path)
            with contextlib.ExitStack() as stack:  # the report and plot are renamed first
                if report is not None:
                    report_tmp = stack.enter_context(
                        atomic_output(report, inputs=inputs, force=force)
                    )
                    _write(report_tmp, strict_json(full).encode("utf-8"), report)
                if compensation is not None and files is not None:
                    self._write_compensation(stack, compensation, files, inputs, force)
                if overlay is not None:
                    overlay_tmp = stack.enter_context(
                        atomic_output(overlay, inputs=inputs, force=force)
                    )
                    _write(overlay_tmp, overlay_text.encode("utf-8"), overlay)
                if plot is not None:
                    self._plot(plot, full, inputs, force, tmp.path)
        return Written(tuple(outputs.written()), tuple(overlay_warnings))

    def _write_compensation(
        self,
        stack: contextlib.ExitStack,
        yaml_path: StrPath,
        files: tuple[str, bytes],
        inputs: list[str],
        force: bool,
    ) -> None:
        """Write ``files`` (:meth:`compensation_files`): the compensated URDF (checked
        against its model by fit(), like the main URDF) and the compensation YAML, each
        complete before the main URDF is renamed into place."""
        yaml_text, urdf_text = files
        urdf_path = compensation_urdf_path(yaml_path)
        urdf_tmp = stack.enter_context(
            atomic_output(urdf_path, inputs=inputs, force=force, suffix=".urdf")
        )
        _write(urdf_tmp, urdf_text, urdf_path)  # its bytes were checked by fit()
        yaml_tmp = stack.enter_context(atomic_output(yaml_path, inputs=inputs, force=force))
        _write(yaml_tmp, yaml_text.encode("utf-8"), yaml_path)

    def _plot(
        self, plot: StrPath, report: dict, inputs: list[str], force: bool, written: Path
    ) -> None:
        """The figure of residuals and corrections (with a 3-D view of the chain of the
        URDF ``written``, for .html and non-contact data)."""
        from urdfcal.report.plots import plot_fit

        calibration, data = self.calibration, self.data
        train, test = data.train, data.test
        errors = {"train": _plot_errors(calibration, train)}
        if len(test.q):
            errors["test"] = _plot_errors(calibration, test)
        scene = None
        if os.fspath(plot).lower().endswith(".html") and data.contact_kind is None:
            scene = self._scene(written)
        plot_fit(plot, report=report, errors=errors, inputs=inputs, force=force, scene=scene)

    def _scene(self, written: Path) -> dict:
        """The 3-D view's data: the chain of the URDF as given and as written to ``written``."""
        from urdfcal.report.view3d import build_scene

        chain, calibration = self.robot.chain, self.calibration
        return build_scene(
            chain=chain,
            calibrated_chain=chain.reread(written),
            nominal=calibration.nominal,
            calibrated=calibration.model,
            world_T_base=self._export.origins.world_T_base,
            data=self.data,
            nominal_targets=calibration.nominal_targets,
            targets=calibration.targets,
        )


@dataclass(frozen=True)
class Written:
    """What :meth:`Calibrated.write` wrote (``paths``, the URDF first) and the overlay's
    ``warnings``."""

    paths: tuple[str, ...]
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class Outputs:
    """The files of one ``fit`` run: the URDF ``urdf`` and the optional others."""

    urdf: StrPath
    report: StrPath | None = None
    plot: StrPath | None = None
    overlay: StrPath | None = None
    compensation: StrPath | None = None

    def check(self, inputs: Sequence[StrPath], *, force: bool, compliance: str = "auto") -> None:
        """Raise :class:`OutputError` (or :class:`IdentificationError` for a compensation
        that ``compliance="off"`` cannot give) before anything is computed or written:
        each path writable, none an input, none another's."""
        real_output = check_output_path(self.urdf, inputs=inputs, force=force)
        compensation_urdf = None
        if self.compensation:
            if compliance == "off":
                raise IdentificationError(
                    "--compensation writes a compliance term: drop --compliance off (or "
                    "--compensation)"
                )
            compensation_urdf = compensation_urdf_path(self.compensation)
        others: dict[str, Path] = {}
        for flag, path in (
            ("--report", self.report),
            ("--plot", self.plot),
            ("--overlay", self.overlay),
            ("--compensation", self.compensation),
            ("--compensation's URDF", compensation_urdf),
        ):
            if path:
                real = check_output_path(path, inputs=inputs, force=force)
                if real == real_output:
                    raise OutputError(
                        f"{flag} {os.fspath(path)} is the -o output: give another path"
                    )
                for other, seen in others.items():
                    if real == seen:
                        raise OutputError(
                            f"{flag} {os.fspath(path)} is the {other} output: give another path"
                        )
                others[flag] = real

    def written(self) -> list[str]:
        """The paths written, the URDF first (the CLI's ``wrote`` line).

        >>> Outputs("a.urdf", report="r.json").written()
        ['a.urdf', 'r.json']
        """
        extra = None if self.compensation is None else compensation_urdf_path(self.compensation)
        paths = (self.report, self.plot, self.overlay, self.compensation, extra)
        return [os.fspath(self.urdf)] + [os.fspath(p) for p in paths if p]


def compensation_urdf_path(yaml_path: StrPath) -> Path:
    """The compensated URDF's path: the YAML's, with ``.urdf`` for its suffix.

    >>> compensation_urdf_path("out/comp.yaml").name
    'comp.urdf'
    """
    path = Path(yaml_path)
    if path.suffix.lower() == ".urdf":
        raise OutputError(
            f"--compensation {os.fspath(yaml_path)}: give the YAML's path (e.g. comp.yaml); "
            "its URDF is written beside it"
        )
    return path.with_suffix(".urdf")


def default_output(urdf: StrPath) -> Path:
    """``<name>_calibrated.urdf`` in the current folder (robot.urdf.xacro -> robot).

    >>> default_output("robots/ur5.urdf.xacro").name
    'ur5_calibrated.urdf'
    """
    name = Path(urdf).name
    for suffix in (".xacro", ".urdf"):
        name = name[: -len(suffix)] if name.lower().endswith(suffix) and name != suffix else name
    return Path.cwd() / f"{name}_calibrated.urdf"


def _plot_errors(calibration: Calibration, data: Measurements) -> dict[str, Any]:
    """Per-observation errors of the nominal and calibrated models for the plot:
    {"nominal" | "calibrated": {position_mm (M,), orientation_deg (N,) | None, lines (M,)}};
    position_mm of camera rows (world-in-tip) is the marker's error in the camera frame."""
    if data.poses is not None or data.contact_kind is not None:
        lines = data.lines
    else:  # one entry per seen target, row-major like position_errors
        assert data.points is not None
        seen = np.all(np.isfinite(data.points), axis=2)
        lines = np.broadcast_to(data.lines[:, None], seen.shape)[seen]
    out = {}
    for which, model, targets in (
        ("nominal", calibration.nominal, calibration.nominal_targets),
        ("calibrated", calibration.model, calibration.targets),
    ):
        orientation = orientation_errors(model, data)
        camera = camera_errors(model, data, targets)  # camera rows: per camera axis
        out[which] = {
            "position_mm": 1000.0
            * (
                position_errors(model, data, targets)
                if camera is None
                else np.linalg.norm(camera, axis=1)
            ),
            "orientation_deg": None if orientation is None else np.degrees(orientation),
            "lines": lines,
        }
    return out


def _write(tmp: TemporaryOutput, data: bytes, target: StrPath) -> None:
    try:
        tmp.write_bytes(data)
    except OSError as err:
        raise OutputError(f"cannot write {os.fspath(target)}: {err.strerror}") from err
