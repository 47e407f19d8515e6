"""``urdfcal.simulate_measurements``: synthetic measurements of a seeded random true robot.

A true robot (perturbed joint origins, axis tilts and zero offsets; :mod:`urdfcal.simulate.truth`)
is measured in a random measurement frame: by a tracker (tip poses, tip positions or K
targets on the tip), by a camera on the tip that sees a fixed marker, or by a touch probe on
plates or fixed points. Units: m, rad (options in mm and deg where their names say so).
Nothing is written unless :meth:`Simulation.write` is called.

>>> import urdfcal
>>> robot = urdfcal.load_robot("sample_robots/puma560.urdf")
>>> sim = simulate_measurements(robot, SimulateOptions(noise_mm=0.0))
>>> sim.data.kind
'pose'
"""

from __future__ import annotations

import os
from contextlib import ExitStack
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from urdfcal import __version__
from urdfcal.api import Robot
from urdfcal.data.joint_table import read_configurations
from urdfcal.data.measurements import Measurements
from urdfcal.data.writer import write_measurements
from urdfcal.errors import MeasurementError, OutputError, UrdfcalError
from urdfcal.model.spatial import invert_transforms
from urdfcal.output import StrPath, atomic_output, check_output_path
from urdfcal.robot.export import edit_urdf, write_urdf
from urdfcal.simulate.camera import (
    View,
    add_camera_noise,
    configurations_in_view,
    place_marker,
    random_mount,
)
from urdfcal.simulate.path_truth import PathChain, observer_camera, perturb_chain
from urdfcal.simulate.truth import (
    TrueRobot,
    add_joint_noise,
    add_point_noise,
    add_pose_noise,
    check_count,
    perturb_robot,
    protocol_configs,
    random_rows,
)

KINDS = ("tracker", "plane", "point", "camera")
#: Options of the tracker and camera kinds only (None: not given).
_TRACKER_ONLY = ("per_joint", "random", "poses", "noise_deg", "noise_mm", "targets")
#: Options of the plane and point kinds only (None: not given).
_CONTACT_ONLY = (
    "planes",
    "points",
    "rows",
    "probe",
    "plate_size",
    "sigma_mm",
    "joint_noise_deg",
    "joint_noise_mm",
)


@dataclass(frozen=True)
class SimulateOptions:
    """The options of ``urdfcal simulate``, by the names and defaults of its flags
    (``--per-joint`` is ``per_joint``; see ``urdfcal simulate --help`` and the README).

    None means "not given": the kind's own default applies, and an option of another kind
    is an error. ``poses``: a CSV of joint configurations (in ``angle_unit`` /
    ``length_unit``, which also are the written CSV's units); ``probe``: (x, y, z) m in the
    tip link frame.

    >>> SimulateOptions(kind="plane").checked().rows is None
    True
    """

    kind: str = "tracker"
    seed: int = 0
    test: int = 32
    offset_mm: float = 2.0
    tilt_deg: float = 0.5
    margin: float = 0.05
    angle_unit: str = "rad"
    length_unit: str = "m"
    per_joint: int | None = None
    random: int | None = None
    poses: str | None = None
    noise_deg: float | None = None
    noise_mm: float | tuple[float, float, float] | None = None
    targets: int | None = None
    position_only: bool = False
    mount_mm: float = 80.0
    mount_deg: float = 20.0
    fov_deg: float = 30.0
    near_m: float = 0.2
    far_m: float = 1.0
    planes: int | None = None
    points: int | None = None
    rows: int | None = None
    probe: tuple[float, float, float] | None = None
    plate_size: float | None = None
    sigma_mm: float | None = None
    joint_noise_deg: float | None = None
    joint_noise_mm: float | None = None

    def checked(self, *, true_cells: bool = False) -> SimulateOptions:
        """These options with the tracker and camera defaults filled in (call it on options
        as given, not on its result); an error (one line) for an option of another kind
        (``true_cells``: ``--true-cells`` is asked)."""
        if self.kind not in KINDS:
            raise UrdfcalError(f"kind must be one of {', '.join(KINDS)}, not {self.kind!r}")
        if self.kind in ("tracker", "camera"):
            given = [d for d in _CONTACT_ONLY if getattr(self, d) is not None]
            given += ["true_cells"] if true_cells else []
            if given:
                raise UrdfcalError(f"{_flag(given[0])} is for --kind plane or point")
            if self.kind == "tracker" and isinstance(self.noise_mm, tuple):
                raise MeasurementError(
                    "--noise-mm with three values (x, y, z in the camera frame) needs --kind camera"
                )
            if self.kind == "camera":
                self._check_camera()
            return replace(
                self,
                per_joint=7 if self.per_joint is None else self.per_joint,
                noise_deg=0.0 if self.noise_deg is None else self.noise_deg,
                noise_mm=0.0 if self.noise_mm is None else self.noise_mm,
            )
        given = [d for d in _TRACKER_ONLY if getattr(self, d) is not None]
        if self.position_only:
            given.insert(0, "position_only")
        if given:
            hint = {"noise_mm": " (give --sigma-mm)", "noise_deg": " (give --joint-noise-deg)"}
            raise UrdfcalError(
                f"{_flag(given[0])} is for --kind tracker{hint.get(given[0], '')}: --kind "
                f"{self.kind} draws its own configurations"
            )
        other = "points" if self.kind == "plane" else "planes"
        if getattr(self, other) is not None:
            raise UrdfcalError(f"--{other} is for --kind {other[:-1]}")
        return self

    def _check_camera(self) -> None:
        """Options that the camera kind cannot take: an error naming them."""
        for flag, given in (
            ("--position-only", self.position_only),
            ("--targets", self.targets),
            ("--poses", self.poses),
            ("--per-joint", self.per_joint),
        ):
            if given:
                raise MeasurementError(
                    f"--kind camera draws random configurations that see the marker: drop "
                    f"{flag} (use --random N)"
                )
        if not self.near_m < self.far_m:
            raise MeasurementError(f"--near-m {self.near_m:g} must be below --far-m {self.far_m:g}")

    def input_files(self) -> list[str]:
        """The files these options read (the poses CSV)."""
        return [self.poses] if self.poses else []


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


@dataclass(frozen=True, eq=False)
class Simulation:
    """Simulated measurements (:func:`simulate_measurements`): ``data`` (SI units), the
    ``truth`` (the true chain, world_T_base and URDF origins), the CSV's ``comments`` (the
    true values, the noise), and for contact kinds the true ``cells`` YAML (plates or
    points and the probe, base link frame, m)."""

    robot: Robot
    options: SimulateOptions
    truth: TrueRobot
    data: Measurements
    comments: tuple[str, ...]
    cells: str | None = None

    def csv_text(self, name: StrPath = "<simulated>") -> str:
        """The measurements CSV (in the options' units, with the comments); ``name`` names
        the file in messages."""
        o, comments = self.options, list(self.comments)
        if (o.angle_unit, o.length_unit) != ("rad", "m"):
            lengths = "prismatic joints" + (
                " and positions" if self.data.contact_kind is None else ""
            )
            comments.append(
                f"units: revolute joints in {o.angle_unit}, {lengths} in {o.length_unit} "
                f"(fit --angle-unit {o.angle_unit} --length-unit {o.length_unit})"
            )
        return write_measurements(
            name, self.data, comments=comments, angle_unit=o.angle_unit, length_unit=o.length_unit
        )

    def _true_comment(self) -> str:
        return (
            f"true robot simulated by urdfcal {__version__} from "
            f"{Path(self.robot.source).name}, seed {self.options.seed}"
        )

    def true_urdf(self) -> bytes:
        """The true robot's URDF: the input's bytes with the true joint origins."""
        return edit_urdf(
            self.robot.urdf_bytes, origins=self.truth.origins, comment=self._true_comment()
        )

    def input_files(self) -> list[str]:
        """The files the simulation read (URDF, poses CSV): never overwritten."""
        return [self.robot.source, *self.options.input_files()]

    def write(
        self,
        output: StrPath,
        *,
        true_urdf: StrPath | None = None,
        true_cells: StrPath | None = None,
        force: bool = False,
    ) -> list[tuple[str, str]]:
        """Write the CSV to ``output`` and, when given, the true robot's URDF and (contact
        kinds) the true cell YAML: every path checked first, each file complete before any
        is renamed into place. Returns (path, what) of each file written.

        >>> import shutil, tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> sim = simulate_measurements(robot, SimulateOptions(random=10, test=0))
        >>> [what for _, what in sim.write(folder / "s.csv", true_urdf=folder / "t.urdf")]
        ['10 train + 0 test rows, pose data', 'the true robot']
        >>> shutil.rmtree(folder)
        """
        inputs = self.input_files()
        out = check_output(
            output,
            true_urdf=true_urdf,
            true_cells=true_cells,
            contact=self.cells is not None,
            inputs=inputs,
            force=force,
        )
        extra = [(true_cells, self.cells or "", "the true cell")] if self.cells is not None else []
        files = [(out, self.csv_text(out))] + [(p, text) for p, text, _ in extra if p]
        with ExitStack() as stack:
            for path, content in files:
                tmp = stack.enter_context(atomic_output(path, inputs=inputs, force=force))
                try:
                    tmp.write_text(content, encoding="utf-8", newline="")
                except OSError as err:
                    raise OutputError(f"cannot write {path}: {err.strerror}") from err
            if true_urdf:
                assert self.robot.chain.document is not None
                write_urdf(
                    self.robot.chain.document,
                    true_urdf,
                    origins=self.truth.origins,
                    force=force,
                    comment=self._true_comment(),
                )
        kind = "camera (world-in-tip pose)" if self.data.pose_of == "world-in-tip" else None
        train, test = len(self.data.train.q), len(self.data.test.q)
        written = [(str(out), f"{train} train + {test} test rows, {kind or self.data.kind} data")]
        for given, what in [(true_urdf, "the true robot")] + [(p, w) for p, _, w in extra]:
            if given:
                written.append((os.fspath(given), what))
        return written


def check_output(
    output: StrPath,
    *,
    true_urdf: StrPath | None = None,
    true_cells: StrPath | None = None,
    contact: bool = False,
    inputs: list[str],
    force: bool = False,
) -> Path:
    """Check the CSV path and the true URDF's and (``contact`` kinds) true cell's (None: not
    asked) before anything is simulated; returns the CSV's real path. Raises OutputError."""
    out = check_output_path(output, inputs=inputs, force=force)
    if not contact:
        if true_urdf and check_output_path(true_urdf, inputs=inputs, force=force) == out:
            raise OutputError(f"--true-urdf {true_urdf} is the -o output: give another path")
        return out
    seen = {out}
    for path in (true_urdf, true_cells):
        if path:
            target = check_output_path(path, inputs=inputs, force=force)
            if target in seen:
                raise OutputError(f"{os.fspath(path)} is given as two outputs: give another path")
            seen.add(target)
    return out


def simulate_measurements(robot: Robot, options: SimulateOptions | None = None) -> Simulation:
    """Measure a true robot drawn from ``robot`` (seeded by ``options.seed``) as
    ``options.kind`` says, with its noise. Raises :class:`UrdfcalError` (one line).

    >>> sim = simulate_measurements(robot, SimulateOptions(random=20, test=0))
    >>> sim.data.q.shape
    (20, 6)
    """
    o = (SimulateOptions() if options is None else options).checked()
    if o.kind in ("plane", "point"):
        return _contact(robot, o)
    chain = robot.chain
    rng = np.random.default_rng(o.seed)
    truth = perturb_chain(chain, rng, offset_mm=o.offset_mm, angle_deg=o.tilt_deg)
    if o.kind == "camera" and isinstance(chain, PathChain):  # the observer is the camera
        return Simulation(robot, o, truth, *observer_camera(truth, rng, o, robot.source))
    if o.kind == "camera":
        return _camera(robot, o, truth, rng)
    if o.poses:
        q_train = read_configurations(
            o.poses, chain.joints, angle_unit=o.angle_unit, length_unit=o.length_unit
        )
        protocol = f"poses from {Path(o.poses).name}"
    elif o.random:
        q_train = random_rows(chain, o.random, rng, o.margin)
        protocol = f"{o.random} random poses"
    else:
        per_joint = o.per_joint or 7
        q_train = protocol_configs(chain, per_joint, rng, o.margin)
        protocol = f"{per_joint} poses per joint (Shih, Hung & Lin protocol)"
    q = np.concatenate([q_train, random_rows(chain, max(o.test, 0), rng, o.margin)])
    split = np.array(["train"] * len(q_train) + ["test"] * max(o.test, 0))
    world_T_tip = truth.world_T_base @ truth.chain.fk(q)
    comments = [
        f"urdfcal {__version__} simulate {Path(robot.source).name} "
        f"(chain {chain.base} -> {chain.tip}), seed {o.seed}: {protocol}, "
        f"{o.test} test poses",
        f"noise: U[±{o.noise_deg}] deg on Z-Y-Z Euler angles, U[±{o.noise_mm}] mm per axis",
        "true world_T_base (row-major): "
        + " ".join(repr(float(v)) for v in truth.world_T_base.reshape(-1)),
    ]
    assert isinstance(o.noise_mm, float | int) and o.noise_deg is not None
    poses = points = None
    target_ids: tuple[str, ...] = ("tip",)
    if o.targets:
        check_count(len(q) * o.targets, "target positions (rows x --targets)")
        offsets = rng.uniform(-0.1, 0.1, size=(o.targets, 3))
        target_ids = tuple(str(k + 1) for k in range(o.targets))
        points = (
            np.einsum("nij,kj->nki", world_T_tip[:, :3, :3], offsets) + world_T_tip[:, None, :3, 3]
        )
        points = add_point_noise(points, rng, o.noise_mm)
        comments.append(
            "true target offsets in the tip frame (m): "
            + "; ".join(
                f"{i}: " + " ".join(repr(float(v)) for v in offset)
                for i, offset in zip(target_ids, offsets, strict=True)
            )
        )
    elif o.position_only:
        points = add_point_noise(world_T_tip[:, None, :3, 3], rng, o.noise_mm)
    else:
        poses = add_pose_noise(world_T_tip, rng, o.noise_deg, o.noise_mm)
    data = Measurements.of_rows(
        chain.joints, q, poses=poses, points=points, target_ids=target_ids, split=split
    )
    return Simulation(robot, o, truth, data, tuple(comments))


def _camera(
    robot: Robot, o: SimulateOptions, truth: TrueRobot, rng: np.random.Generator
) -> Simulation:
    """The camera kind: a camera on the tip sees a marker fixed in the cell (the world)."""
    chain = robot.chain
    view = View(fov_deg=o.fov_deg, near_m=o.near_m, far_m=o.far_m)
    tip_T_camera = random_mount(rng, o.mount_mm / 1000.0, o.mount_deg)

    def base_T_camera(q: np.ndarray) -> np.ndarray:
        return truth.chain.fk(q) @ tip_T_camera

    base_T_marker = place_marker(base_T_camera(random_rows(chain, 1, rng, o.margin))[0], rng, view)
    n_train = o.random or 42
    marker_T_base = invert_transforms(base_T_marker)
    q = configurations_in_view(
        lambda k: random_rows(chain, k, rng, o.margin),
        lambda q: invert_transforms(marker_T_base @ base_T_camera(q)),
        n_train + o.test,
        view,
    )
    split = np.array(["train"] * n_train + ["test"] * o.test)
    assert o.noise_mm is not None and o.noise_deg is not None
    sigma_mm = o.noise_mm if isinstance(o.noise_mm, tuple) else (o.noise_mm,) * 3
    camera_T_marker = invert_transforms(marker_T_base @ base_T_camera(q))
    noisy = add_camera_noise(camera_T_marker, rng, sigma_mm, o.noise_deg)
    data = Measurements.of_rows(
        chain.joints, q, poses=invert_transforms(noisy), split=split, pose_of="world-in-tip"
    )

    def row_major(T: np.ndarray) -> str:
        return " ".join(repr(float(v)) for v in T.reshape(-1))

    comments = [
        f"urdfcal {__version__} simulate {Path(robot.source).name} "
        f"(chain {chain.base} -> {chain.tip}), seed {o.seed}: a camera on the tip sees a "
        f"marker (the world frame); {n_train} random poses in view, {o.test} test poses",
        "rows: measured_T_world, the marker in the camera frame (fit --pose-of world-in-tip "
        "--measured-frame estimate)",
        f"view: within {o.fov_deg:g} deg of the optical axis, {o.near_m:g} to "
        f"{o.far_m:g} m, the marker facing the camera within {view.facing_deg:g} deg",
        "noise: Gaussian in the camera frame, std x, y, z "
        + ", ".join(f"{v:g}" for v in sigma_mm)
        + f" mm, {o.noise_deg:g} deg per rotation component",
        "true world_T_base (row-major): " + row_major(marker_T_base),
        "true tip_T_measured (row-major): " + row_major(tip_T_camera),
    ]
    return Simulation(robot, o, truth, data, tuple(comments))


def _contact(robot: Robot, o: SimulateOptions) -> Simulation:
    """The plane and point kinds: a touch probe on plates, or on fixed points."""
    from urdfcal.design.contact_poses import DEFAULT_PROBE
    from urdfcal.simulate.contact import simulate_contacts

    chain = robot.chain
    plane = o.kind == "plane"
    count = (o.planes or 4) if plane else (o.points or 3)
    rows = o.rows or 100
    least = 3 if plane else 2  # fit drops the planes (points) with fewer train rows
    what = "plate" if plane else "point"
    if rows < least * count:
        raise UrdfcalError(
            f"--rows {rows} gives {count} {what}s fewer than {least} rows each: give at least "
            f"{least * count} rows (or fewer {what}s)"
        )
    rng = np.random.default_rng(o.seed)
    truth = perturb_robot(chain, rng, offset_mm=o.offset_mm, angle_deg=o.tilt_deg)
    probe = np.array(o.probe if o.probe is not None else DEFAULT_PROBE, dtype=float)
    session = simulate_contacts(
        truth.chain,
        o.kind,
        probe,
        count,
        (rows, o.test),
        rng,
        plate_size=o.plate_size,
        margin=o.margin,
        sigma_m=(o.sigma_mm or 0.0) / 1000.0,
        comment=_truth_comment(o, robot),
    )
    q = add_joint_noise(chain, session.q, rng, o.joint_noise_deg or 0.0, o.joint_noise_mm or 0.0)
    data = Measurements.of_rows(
        chain.joints,
        q,
        split=session.split,
        contact=session.contact,
        contact_ids=session.ids,
        contact_kind=o.kind,
    )
    noise = (
        f"noise: N(0, {o.sigma_mm or 0:g} mm) "
        + (
            "along each plate's normal (touch probe trigger)"
            if plane
            else "per axis of the probe centre"
        )
        + f"; joint readings N(0, {o.joint_noise_deg or 0:g} deg) revolute, "
        f"N(0, {o.joint_noise_mm or 0:g} mm) prismatic"
    )
    comments = [
        f"urdfcal {__version__} simulate {Path(robot.source).name} (chain {chain.base} -> "
        f"{chain.tip}), seed {o.seed}: {o.kind} contact, {count} {what}s, {rows} train "
        f"+ {o.test} test rows",
        noise,
        "true probe on the tip link (m): " + " ".join(repr(float(v)) for v in probe),
        *_cell_comments(session.cells),
    ]
    return Simulation(robot, o, truth, data, tuple(comments), session.cells)


def _truth_comment(o: SimulateOptions, robot: Robot) -> str:
    return (
        f"true {'plates' if o.kind == 'plane' else 'fixed points'} and probe of urdfcal "
        f"{__version__} simulate {Path(robot.source).name}, seed {o.seed}; in the base link "
        f"frame ({robot.base}) of the true robot, m"
    )


def _cell_comments(cells: str) -> list[str]:
    """The true cell YAML as CSV comment lines (its own comments left out)."""
    return ["true cell (YAML, base link frame, m):"] + [
        "  " + line for line in cells.splitlines() if not line.startswith("#")
    ]


def option_names() -> tuple[str, ...]:
    """The fields of :class:`SimulateOptions` (the CLI copies its flags by these names)."""
    return tuple(f.name for f in fields(SimulateOptions))
