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

import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from urdfcal import threads
from urdfcal.calibrated import (  # the result of fit, re-exported
    Calibrated,
    Export,
    Outputs,
    ProgressFn,
    Written,
    compensation_urdf_path,
    default_output,
)
from urdfcal.data.columns import check_column_names
from urdfcal.data.holdout import hold_out
from urdfcal.data.measurements import Measurements
from urdfcal.data.reader import read_measurements as _read_csv
from urdfcal.errors import MeasurementError, UrdfError
from urdfcal.identify.calibrate import Calibration, calibrate
from urdfcal.identify.noise import checked_stds
from urdfcal.identify.prior import Prior
from urdfcal.identify.settings import (  # the choices of --method, --model, --compliance
    COMPLIANCE,
    METHODS,
    MODELS,
    FitSettings,
)
from urdfcal.identify.verify import verify_urdf
from urdfcal.model.cpc import CpcModel, urdf_from_cpc
from urdfcal.model.describe import chain_table
from urdfcal.model.frames import IDENTITY, change_warnings, read_world_T_base
from urdfcal.output import StrPath
from urdfcal.report.report import build_report
from urdfcal.robot.chain import Chain, load_chain
from urdfcal.robot.document import UrdfDocument, parse_document, read_document
from urdfcal.robot.export import edit_urdf
from urdfcal.robot.export_path import path_origins
from urdfcal.robot.path import PathChain

__all__ = [
    "COMPLIANCE",
    "METHODS",
    "MODELS",
    "Calibrated",
    "FitOptions",
    "Outputs",
    "Robot",
    "Written",
    "checked_stds",
    "compensation_urdf_path",
    "default_output",
    "fit_chain",
    "load_robot",
    "read_measurements",
]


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
        return chain_table(self.chain, CpcModel.from_chain(self.chain))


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

    def check(self, pose_of: str | None = None, axes: bool = False) -> None:
        """Raise :class:`MeasurementError` for a combination of options that cannot work
        (``pose_of``: the data's, when known; ``axes``: rows with a std per axis, an
        observer's, :attr:`Measurements.axes`), NoiseStdError for noise stds that are not
        positive (:func:`checked_stds`, which the CLI's ``--sigma-mm`` also calls)."""
        checked_stds(self.sigma_mm, self.sigma_deg)
        three = isinstance(self.sigma_mm, tuple) and not axes
        if three and pose_of is not None and pose_of != "world-in-tip":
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

    def validate(
        self,
        train: Measurements,
        known_base: np.ndarray | None = None,
        progress: Callable[[str], None] | None = None,
    ) -> FitSettings:
        """The identification settings of these options (``known_base``: :meth:`known_base`,
        (4, 4) m; ``progress`` hears one-line notes), validated once against the train rows
        ``train``: an :class:`IdentificationError` names the first bad combination.

        >>> FitOptions(method="bogus").validate(data.train)
        Traceback (most recent call last):
        ...
        urdfcal.errors.IdentificationError: unknown method 'bogus'; choose one of ...
        """
        settings = FitSettings(
            method=self.method,
            group_tol=self.group_tol,
            sigma_mm=self.sigma_mm,
            sigma_deg=self.sigma_deg,
            loss=self.loss,
            outlier_threshold=self.outlier_threshold,
            allow_unidentifiable=self.allow_unidentifiable,
            accept_poor_fit=self.accept_poor_fit,
            model=self.model,
            prior=self.prior(),
            free=tuple(self.free),
            fix=tuple(self.fix),
            compliance=self.compliance,
            drop_outliers=self.drop_outliers,
            progress=progress,
            world_T_base=known_base,
            measured_frame=self.measured_frame,
            probe=None if self.probe is None else np.asarray(self.probe, dtype=float),
            known_length=self.known_length,
        )
        settings.validate(train)
        return settings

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


def fit_chain(
    robot: Robot,
    data: Measurements,
    options: FitOptions | None = None,
    *,
    progress: ProgressFn | None = None,
) -> Calibrated:
    """:func:`urdfcal.fit` of one chain (:func:`load_robot`, or the composite chain of
    :func:`urdfcal.load_observer_robot`): identify ``robot`` from the train rows of
    ``data`` and build the corrected URDF (checked by forward kinematics) and its report;
    nothing is written.

    Raises :class:`MeasurementError`, :class:`IdentificationError` or :class:`UrdfError`
    with one line; ``progress`` (steps, note) hears of the stages.

    >>> cal = fit_chain(robot, data, FitOptions(model="full"))
    >>> cal.report["method"]["path"]
    'closed-form+refine'
    """
    options = FitOptions() if options is None else options
    if getattr(data, "kind", None) == "pixels":
        raise MeasurementError(
            f"{data.path}: a corners CSV (pixels) is fitted by urdfcal.fit_pixel_data(robot, "
            "data, urdfcal.PixelOptions(...))"
        )
    options.check(data.pose_of, data.axes)
    step: ProgressFn = progress if progress is not None else (lambda n, note: None)
    data = _in_chain_order(data, robot)
    known_base = options.known_base()
    data, warnings = _prepared(data, options)
    train, test = data.train, data.test
    step(1, "identifying")
    threads.allow(threads.fit_work(train, robot.chain.n))
    settings = options.validate(train, known_base, lambda note: step(0, note))
    calibration = calibrate(robot.chain, train, settings)
    step(1, "exporting")
    main = _export(calibration.model, robot, train, known_base, options)
    compensation = calibration.compensation
    comp = None
    if compensation is not None:
        comp = _export(compensation.model, robot, train, known_base, options)
    report = _report(robot, data, train, test, options, calibration, main, comp, warnings)
    given = options.world_T_base if isinstance(options.world_T_base, str) else "(an array)"
    warnings += change_warnings(report["joints"], given if known_base is not None else None)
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


def _prepared(data: Measurements, options: FitOptions) -> tuple[Measurements, list[str]]:
    """``data`` with the held-out rows moved to the test split and the targets (or planes,
    points) too few train rows see left out; and the warnings so far."""
    warnings = list(data.warnings)
    if options.holdout:
        data = hold_out(data, options.holdout, options.seed)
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
    return data, warnings


def _report(
    robot: Robot,
    data: Measurements,
    train: Measurements,
    test: Measurements,
    options: FitOptions,
    calibration: Calibration,
    main: Export,
    comp: Export | None,
    warnings: list[str],
) -> dict:
    """The report (the dict ``--report`` writes) before the export check; ``warnings`` is
    the report's own list, which later warnings still join."""
    report = build_report(
        chain=robot.chain,
        calibration=calibration,
        exported=main.origins,
        train=train,
        test=test if len(test.q) else None,
        inputs={"urdf": robot.source, "data": data.path, "output": None},
        method=options.method,
        warnings=warnings,
        compensation_base=None if comp is None else comp.origins.world_T_base,
    )
    if comp is not None:
        report["compensation"]["files"] = None
    if "refinement" in report:
        report["refinement"].update(loss=options.loss, outlier_threshold=options.outlier_threshold)
    if options.holdout:
        report["data"]["holdout_lines"] = data.lines[data.split == "test"].tolist()
    return report


def _in_chain_order(data: Measurements, robot: Robot) -> Measurements:
    """``data`` with its q columns in the robot's joint order; an error if the joints differ."""
    order = chain_order(data.joint_names, robot, data.path)
    if order is None:
        return data
    types = tuple(j.type for j in robot.chain.joints)
    return replace(data, q=data.q[:, order], joint_names=robot.joint_names, joint_types=types)


def chain_order(joint_names: tuple[str, ...], robot: Robot, path: str) -> list[int] | None:
    """The columns of data with ``joint_names`` (read from ``path``) in the robot's joint
    order (None: already in it). Raises MeasurementError when the joints differ."""
    names = robot.joint_names
    if tuple(joint_names) == tuple(names):
        return None
    if sorted(joint_names) != sorted(names):
        raise MeasurementError(
            f"{path}: the data's joints ({', '.join(joint_names)}) are not the "
            f"chain's ({', '.join(names)})"
        )
    return [joint_names.index(name) for name in names]


def _export(
    model: CpcModel,
    robot: Robot,
    train: Measurements,
    known_base: np.ndarray | None,
    options: FitOptions,
) -> Export:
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
    if isinstance(chain, PathChain):  # the composite Oi back onto both paths' joints
        origins = path_origins(chain, origins)
    try:
        text = edit_urdf(robot.urdf_bytes, origins=origins.origins, axes=origins.axes)
    except UrdfError as err:
        raise UrdfError(f"{robot.source}: {err}") from None
    return Export(model, origins, text)


def _verify(exported: Export, robot: Robot, q: np.ndarray) -> tuple[float, float]:
    """:func:`verify_urdf` on the URDF bytes, parsed as a reader of the file would."""
    document: UrdfDocument = parse_document(exported.text, robot.chain.path)
    origins = exported.origins
    return verify_urdf(
        document, robot.chain, origins.world_T_base, exported.model, q, origins.tip_T_measured
    )
