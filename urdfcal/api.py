"""The public library API: what ``urdfcal fit`` does, as functions returning objects and bytes.

Frames and units everywhere: joint values in rad (revolute) or m (prismatic); poses are
4×4 homogeneous transforms in m; ``world`` is the measurement frame (a tracker's, or the
base link's with ``world_T_base="identity"``), ``tip`` the chain's tip link. Nothing is
written unless :meth:`Calibrated.write` is called, with the CLI's atomic, no-clobber writes.

>>> import urdfcal
>>> robot = urdfcal.load_robot("sample_robots/puma560.urdf")
>>> data = urdfcal.read_measurements("sample_robots/puma560.csv", robot)
>>> data.q.shape[1] == len(robot.joint_names)
True

Then ``cal = urdfcal.fit(robot, data, urdfcal.FitOptions())`` (see :func:`fit`).
"""

from __future__ import annotations

import contextlib
import copy
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from urdfcal import threads
from urdfcal.calibrate import Calibration, calibrate, verify_urdf
from urdfcal.chain import Chain, load_chain
from urdfcal.cpc import CpcModel, UrdfOrigins, urdf_from_cpc
from urdfcal.document import UrdfDocument, parse_document, read_document
from urdfcal.errors import IdentificationError, MeasurementError, OutputError, UrdfError
from urdfcal.export import edit_urdf
from urdfcal.frames import IDENTITY, base_warnings, read_world_T_base
from urdfcal.identify.prior import Prior
from urdfcal.measurements import Measurements, check_column_names
from urdfcal.measurements import read_measurements as _read_csv
from urdfcal.output import (
    StrPath,
    TemporaryOutput,
    atomic_output,
    check_output_path,
    strict_json,
)
from urdfcal.report import build_report
from urdfcal.residuals import camera_errors, orientation_errors, position_errors

#: A progress callback: (steps done since the last call, note).
ProgressFn = Callable[[int, str], None]


@dataclass(frozen=True, eq=False)
class Robot:
    """A URDF's kinematic chain from ``base`` to ``tip``, read by :func:`load_robot`.

    ``chain``: the actuated joints and fixed transforms (m, rad); ``source``: the URDF path
    as given (reports, messages); ``default_tip``: whether the tip was chosen by urdfcal;
    ``packages``: {NAME: DIR} of its ``package://`` URIs (meshes).
    """

    chain: Chain
    source: str
    default_tip: bool = False
    packages: Mapping[str, Path] = field(default_factory=dict)

    @property
    def base(self) -> str:
        """The base link's name."""
        return self.chain.base

    @property
    def tip(self) -> str:
        """The tip link's name."""
        return self.chain.tip

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The actuated joints, base to tip: the column order of ``q``."""
        return tuple(self.chain.names)

    @property
    def urdf_bytes(self) -> bytes:
        """The URDF text (for xacro, its expansion)."""
        assert self.chain.document is not None
        return self.chain.document.data

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Nominal base_T_tip (N, 4, 4), m, at joint values q (N, n), rad or m.

        >>> robot.fk(np.zeros((1, 6))).shape
        (1, 4, 4)
        """
        return self.chain.fk(q)

    def describe(self) -> str:
        """The chain as ``urdfcal show`` prints it: per joint its type, sign, URDF axis and
        the next frame's axis and offset (mm) in its CPC frame.

        >>> robot.describe().splitlines()[0]
        'chain base_link -> tool0: 6 actuated joints (RRRRRR)'
        """
        return _chain_table(self.chain, CpcModel.from_chain(self.chain))


def _chain_table(chain: Chain, model: CpcModel) -> str:
    """A readable table: per joint its type, sign, URDF axis, the next axis direction b seen
    from its joint frame, and the offset t of the next frame (mm)."""
    rows = [
        f"chain {chain.base} -> {chain.tip}: {chain.n} actuated joints "
        f"({''.join('P' if j.prismatic else 'R' for j in chain.joints)})",
        "",
        f"{'joint':<24} {'type':<10} {'sign':>4}  {'URDF axis':<27} {'b (next axis)':<27} "
        f"{'t (mm)':<30} fixed joints folded in",
    ]
    next_names = list(model.joint_names[1:]) + [chain.tip]
    for i, joint in enumerate(chain.joints):
        V = model.links[i]
        b = V[:3, 2]
        t = V[:3, 3] * 1000.0
        kind = "continuous" if joint.continuous else joint.type
        rows.append(
            f"{joint.name:<24} {kind:<10} {int(model.signs[i]):>+4d}  {_vector(joint.axis):<27} "
            f"{_vector(b):<27} {_vector(t, 2):<30} {', '.join(joint.fixed_before) or '-'}"
        )
    rows.append(
        f"{'(tool)':<24} {'fixed':<10} {'':>4}  {'':<27} {'':<27} {'':<30} "
        f"{', '.join(chain.tool_joints) or '- (tip is the last joint child)'}"
    )
    rows += [
        "",
        "b: the z axis of the next joint frame (last row: the tip frame) in this joint's "
        f"frame; t: the origin of that frame (mm). next frames: {', '.join(next_names)}",
    ]
    return "\n".join(rows)


def _vector(v: np.ndarray, digits: int = 4) -> str:
    return "(" + ", ".join(f"{x:+.{digits}f}" for x in v) + ")"


def load_robot(
    path: StrPath,
    base: str | None = None,
    tip: str | None = None,
    *,
    xacro: bool = False,
    package_dirs: Mapping[str, StrPath] | Iterable[tuple[str, StrPath]] = (),
    xacro_args: Mapping[str, str] | Iterable[tuple[str, str]] = (),
    xacro_env: bool = False,
    csv: bool = True,
) -> Robot:
    """Read the chain of a URDF (or, named ``*.xacro`` or with ``xacro=True``, of its xacro
    expansion in a sandbox that reads only its folder and ``package_dirs`` {NAME: DIR}).

    ``base`` defaults to the root link, ``tip`` to the end of the longest chain; ``csv``
    refuses joint names that a measurements CSV reserves. Raises :class:`UrdfError`.

    >>> load_robot("sample_robots/puma560.urdf").joint_names[:2]
    ('joint_1', 'joint_2')
    """
    pairs = dict(package_dirs.items() if isinstance(package_dirs, Mapping) else package_dirs)
    packages = {name: Path(folder) for name, folder in pairs.items()}
    arguments = dict(xacro_args.items() if isinstance(xacro_args, Mapping) else xacro_args)
    document = read_document(
        Path(path),
        packages=packages,
        xacro_args=arguments,
        xacro=xacro,
        xacro_env=xacro_env,
    )
    chain = load_chain(document, base=base, tip=tip)
    if csv:
        check_column_names(chain.names, chain.path.name)
    return Robot(chain, os.fspath(path), default_tip=tip is None, packages=packages)


def read_measurements(
    path: StrPath,
    robot: Robot,
    *,
    angle_unit: str = "rad",
    length_unit: str = "m",
    group_column: str | None = None,
    pose_of: str = "tip-in-world",
) -> Measurements:
    """Read and check a measurements CSV (README: the CSV format) for ``robot``'s joints,
    converted to SI units (rad, m); its warnings are in ``.warnings``. ``pose_of``:
    ``"tip-in-world"`` (world_T_tip, a tracker) or ``"world-in-tip"`` (a camera on the
    tip seeing a fixed marker; inverted on reading). Raises :class:`MeasurementError`.

    >>> robot = load_robot("sample_robots/puma560.urdf")
    >>> read_measurements("sample_robots/puma560.csv", robot).kind
    'pose'
    """
    try:
        data, warnings = _read_csv(
            path,
            robot.chain.joints,
            angle_unit=angle_unit,
            length_unit=length_unit,
            group_column=group_column,
            pose_of=pose_of,
        )
    except MeasurementError as exc:
        if robot.default_tip and "missing joint column" in str(exc):
            raise MeasurementError(
                f"{exc} (the chain runs {robot.base} -> {robot.tip}: pass --tip if the data "
                "measure another link)"
            ) from None
        raise
    return replace(data, warnings=tuple(warnings))


@dataclass(frozen=True)
class FitOptions:
    """The options of ``urdfcal fit``, by the names and defaults of its flags (``--sigma-mm``
    is ``sigma_mm``; see ``urdfcal fit --help`` and the README for their meanings).

    ``world_T_base``: ``"identity"``, a JSON file's path, or a (4, 4) array (m), the
    measurement frame in base-link coordinates' place; ``probe``: (x, y, z) m in the tip
    link frame; ``known_length``: (id A, id B, L m). ``overlay_format`` also shapes the
    URDF (``"ur"`` keeps the tool joints nominal). Options of reading (units, pose_of,
    group_column) go to :func:`read_measurements`; outputs to :meth:`Calibrated.write`.

    >>> FitOptions(model="offsets").method
    'auto'
    """

    method: str = "auto"
    world_T_base: str | np.ndarray | None = None
    measured_frame: str = "tip"
    group_tol: float = 1e-5
    sigma_mm: float | tuple[float, float, float] | None = None
    sigma_deg: float | None = None
    loss: str = "linear"
    outlier_threshold: float = 3.0
    model: str = "auto"
    prior_mm: float | None = None
    prior_deg: float | None = None
    free: tuple[str, ...] = ()
    fix: tuple[str, ...] = ()
    compliance: str = "auto"
    drop_outliers: bool = False
    allow_unidentifiable: bool = False
    accept_poor_fit: bool = False
    holdout: float | None = None
    seed: int = 0
    overlay_format: str = "urdfcal"
    probe: tuple[float, float, float] | None = None
    known_length: tuple[str, str, float] | None = None

    def check(self, pose_of: str | None = None) -> None:
        """Raise :class:`MeasurementError` for a combination of options that cannot work
        (``pose_of``: the data's, when known)."""
        if isinstance(self.sigma_mm, tuple) and pose_of is not None and pose_of != "world-in-tip":
            raise MeasurementError(
                "--sigma-mm with three values (x, y, z in the camera frame) needs --pose-of "
                "world-in-tip (a camera on the tip seeing a marker); give one value for "
                "tracker data"
            )

    def known_base(self) -> np.ndarray | None:
        """``world_T_base`` as a (4, 4) array (m), read from its file if a path; or None.

        >>> FitOptions(world_T_base="identity").known_base().shape
        (4, 4)
        """
        if self.world_T_base is None:
            return None
        if isinstance(self.world_T_base, str):
            return read_world_T_base(self.world_T_base)
        return np.asarray(self.world_T_base, dtype=float)

    def input_files(self) -> list[str]:
        """The files these options read (the world_T_base JSON), which no output may be."""
        given = self.world_T_base
        return [given] if isinstance(given, str) and given != IDENTITY else []

    def prior(self) -> Prior | None:
        """The prior set by hand with ``prior_mm`` / ``prior_deg``, or None.

        >>> FitOptions(prior_mm=2.0).prior().length_m
        0.002
        """
        if self.prior_mm is None and self.prior_deg is None:
            return None
        return Prior(
            length_m=None if self.prior_mm is None else self.prior_mm / 1000.0,
            angle_rad=None if self.prior_deg is None else float(np.deg2rad(self.prior_deg)),
            zero_rad=None if self.prior_deg is None else float(np.deg2rad(self.prior_deg)),
        )


@dataclass(frozen=True, eq=False)
class _Export:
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
    _export: _Export = field(repr=False)
    _compensation: _Export | None = field(repr=False)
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
        from urdfcal.overlay import overlay_yaml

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
        from urdfcal.compensation import compensation_yaml  # imports yaml: only when asked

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
        complete (and the URDF re-read and checked) before any is renamed into place; an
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
        if compensation is not None:
            self.compensation_files(compensation)  # no term: the error, before any write
        full = self.report_for(path, compensation)
        overlay_warnings: list[str] = []
        if overlay is not None:  # before anything is written: a layout that cannot hold it
            overlay_text, overlay_warnings = self._overlay(None, full)
            full["data"]["warnings"].extend(overlay_warnings)
        if progress is not None:
            progress(1, "checking the written URDF")
        model, exported = self.calibration.model, self._export.origins
        # both files are complete before either is renamed into place: no run leaves one alone
        with atomic_output(path, inputs=inputs, force=force, suffix=".urdf") as tmp:
            _write(tmp, self.urdf_text, path)
            verify_urdf(
                tmp.path,
                self.robot.chain,
                exported.world_T_base,
                model,
                self.data.q,
                exported.tip_T_measured,
            )
            with contextlib.ExitStack() as stack:  # the report and plot are renamed first
                if report is not None:
                    report_tmp = stack.enter_context(
                        atomic_output(report, inputs=inputs, force=force)
                    )
                    _write(report_tmp, strict_json(full).encode("utf-8"), report)
                if compensation is not None:
                    self._write_compensation(stack, compensation, inputs, force)
                if overlay is not None:
                    overlay_tmp = stack.enter_context(
                        atomic_output(overlay, inputs=inputs, force=force)
                    )
                    _write(overlay_tmp, overlay_text.encode("utf-8"), overlay)
                if plot is not None:
                    self._plot(plot, full, inputs, force, tmp.path)
        return Written(tuple(outputs.written()), tuple(overlay_warnings))

    def _write_compensation(
        self, stack: contextlib.ExitStack, yaml_path: StrPath, inputs: list[str], force: bool
    ) -> None:
        """Write the compensated URDF (checked against its model like the main URDF) and the
        compensation YAML, each complete before the main URDF is renamed into place."""
        compensation, exported = self.calibration.compensation, self._compensation
        assert compensation is not None and exported is not None
        yaml_text, urdf_text = self.compensation_files(yaml_path)
        urdf_path = compensation_urdf_path(yaml_path)
        urdf_tmp = stack.enter_context(
            atomic_output(urdf_path, inputs=inputs, force=force, suffix=".urdf")
        )
        _write(urdf_tmp, urdf_text, urdf_path)
        origins = exported.origins
        verify_urdf(
            urdf_tmp.path,
            self.robot.chain,
            origins.world_T_base,
            compensation.model,
            self.data.q,
            origins.tip_T_measured,
        )
        yaml_tmp = stack.enter_context(atomic_output(yaml_path, inputs=inputs, force=force))
        _write(yaml_tmp, yaml_text.encode("utf-8"), yaml_path)

    def _plot(
        self, plot: StrPath, report: dict, inputs: list[str], force: bool, written: Path
    ) -> None:
        """The figure of residuals and corrections (with a 3-D view of the chain of the
        URDF ``written``, for .html and non-contact data)."""
        from urdfcal.plots import plot_fit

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
        from urdfcal.view3d import build_scene

        chain, calibration = self.robot.chain, self.calibration
        return build_scene(
            chain=chain,
            calibrated_chain=load_chain(written, base=chain.base, tip=chain.tip),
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


def fit(
    robot: Robot,
    data: Measurements,
    options: FitOptions | None = None,
    *,
    progress: ProgressFn | None = None,
) -> Calibrated:
    """Identify ``robot`` from the train rows of ``data`` and build the corrected URDF
    (checked by forward kinematics) and its report; nothing is written.

    Raises :class:`MeasurementError`, :class:`IdentificationError` or :class:`UrdfError`
    with one line; ``progress`` (steps, note) hears of the stages.

    >>> cal = fit(robot, data, FitOptions(model="full"))
    >>> cal.report["method"]["path"]
    'closed-form+refine'
    """
    options = FitOptions() if options is None else options
    options.check(data.pose_of)
    step: ProgressFn = progress if progress is not None else (lambda n, note: None)
    chain = robot.chain
    data = _in_chain_order(data, robot)
    known_base = options.known_base()
    warnings = list(data.warnings)
    if options.holdout:
        data = _hold_out(data, options.holdout, options.seed)
    if options.sigma_deg is not None and data.poses is None:
        kind = "contact" if data.contact_kind is not None else "position"
        warnings.append(f"--sigma-deg is not used: {kind} data have no orientation")
    data, dropped = data.trained_targets()
    if dropped and data.contact_kind is not None:
        warnings.append(
            f"{data.contact_kind}(s) {', '.join(dropped)} touched by too few train rows to be "
            "fitted: left out of the fit and of the residuals"
        )
    elif dropped:
        warnings.append(
            f"target(s) {', '.join(dropped)} never seen in a train row: left out of the fit "
            "and of the residuals"
        )
    train, test = data.train, data.test
    step(1, "identifying")
    threads.allow(threads.fit_work(train, chain.n))
    calibration = calibrate(
        chain,
        train,
        method=options.method,
        group_tol=options.group_tol,
        sigma_mm=options.sigma_mm,
        sigma_deg=options.sigma_deg,
        loss=options.loss,
        outlier_threshold=options.outlier_threshold,
        allow_unidentifiable=options.allow_unidentifiable,
        accept_poor_fit=options.accept_poor_fit,
        model=options.model,
        prior=options.prior(),
        free=tuple(options.free),
        fix=tuple(options.fix),
        compliance=options.compliance,
        drop_outliers=options.drop_outliers,
        progress=lambda note: step(0, note),
        world_T_base=known_base,
        measured_frame=options.measured_frame,
        probe=None if options.probe is None else np.asarray(options.probe, dtype=float),
        known_length=options.known_length,
    )
    step(1, "exporting")
    main = _export(calibration.model, robot, train, known_base, options)
    compensation = calibration.compensation
    comp = None
    if compensation is not None:
        comp = _export(compensation.model, robot, train, known_base, options)
    report = build_report(
        chain=chain,
        calibration=calibration,
        exported=main.origins,
        train=train,
        test=test if len(test.q) else None,
        inputs={"urdf": robot.source, "data": data.path, "output": None},
        method=options.method,
        warnings=warnings,
        compensation_base=None if comp is None else comp.origins.world_T_base,
    )
    if compensation is not None:
        report["compensation"]["files"] = None
    if known_base is not None:
        given = options.world_T_base if isinstance(options.world_T_base, str) else "(an array)"
        warnings += base_warnings(report["joints"][0], given)
    if "refinement" in report:
        report["refinement"].update(loss=options.loss, outlier_threshold=options.outlier_threshold)
    if options.holdout:
        report["data"]["holdout_lines"] = data.lines[data.split == "test"].tolist()
    position, rotation = _verify(main, robot, data.q)
    if comp is not None:
        _verify(comp, robot, data.q)
    report["export_check"] = {
        "max_position_mm": position * 1000.0,
        "max_rotation_deg": float(np.degrees(rotation)),
    }
    said = tuple(warnings)  # the report's; a poor fit's warning is not in it
    verdict = calibration.verdict
    if verdict is not None and verdict.poor:
        said += (f"written with --accept-poor-fit: {verdict.summary()}",)
    return Calibrated(robot, data, options, calibration, said, main, comp, report)


def _in_chain_order(data: Measurements, robot: Robot) -> Measurements:
    """``data`` with its q columns in the robot's joint order; an error if the joints differ."""
    names = robot.joint_names
    if data.joint_names == names:
        return data
    if sorted(data.joint_names) != sorted(names):
        raise MeasurementError(
            f"{data.path}: the data's joints ({', '.join(data.joint_names)}) are not the "
            f"chain's ({', '.join(names)})"
        )
    order = [data.joint_names.index(name) for name in names]
    types = tuple(j.type for j in robot.chain.joints)
    return replace(data, q=data.q[:, order], joint_names=names, joint_types=types)


def _export(
    model: CpcModel,
    robot: Robot,
    train: Measurements,
    known_base: np.ndarray | None,
    options: FitOptions,
) -> _Export:
    """``model`` written into the input URDF: the new origins and axes (no comment is added:
    every byte off the edited origins stays the input's)."""
    chain = robot.chain
    origins = urdf_from_cpc(
        model,
        chain,
        hold_last_link=train.poses is None,
        world_T_base=known_base,
        measured_frame=options.measured_frame == "estimate",
        hold_tool=options.overlay_format == "ur",  # the UR layout has no tool entries
    )
    try:
        text = edit_urdf(robot.urdf_bytes, origins=origins.origins, axes=origins.axes)
    except UrdfError as err:
        raise UrdfError(f"{robot.source}: {err}") from None
    return _Export(model, origins, text)


def _verify(exported: _Export, robot: Robot, q: np.ndarray) -> tuple[float, float]:
    """:func:`verify_urdf` on the URDF bytes, parsed as a reader of the file would."""
    document: UrdfDocument = parse_document(exported.text, robot.chain.path)
    origins = exported.origins
    return verify_urdf(
        document, robot.chain, origins.world_T_base, exported.model, q, origins.tip_T_measured
    )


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
        camera = camera_errors(model, data)  # camera rows: the marker in the camera frame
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


def _hold_out(data: Measurements, fraction: float, seed: int) -> Measurements:
    """Move a seeded random fraction of the train rows to the test split."""
    train_rows = np.flatnonzero(data.split == "train")
    count = int(round(fraction * len(train_rows)))
    chosen = np.random.default_rng(seed).choice(train_rows, size=count, replace=False)
    split = data.split.copy()
    split[chosen] = "test"
    return replace(data, split=split)


def _write(tmp: TemporaryOutput, data: bytes, target: StrPath) -> None:
    try:
        tmp.write_bytes(data)
    except OSError as err:
        raise OutputError(f"cannot write {os.fspath(target)}: {err.strerror}") from err
