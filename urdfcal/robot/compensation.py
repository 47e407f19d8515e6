"""The compensation file (``fit --compensation comp.yaml``) and applying it to joint values.

A URDF holds geometry only. When the arm gives under its own weight, ``fit`` finds a
compliance term Δq = c·(τ(q) − τ̄) (:mod:`urdfcal.identify.compliance`) and keeps it, with
the geometry fitted jointly with it, apart from the ``-o`` URDF (which planners load, the
fit without the term). The compensation is that pair: a URDF beside the YAML (named
under its key ``urdf``) and, in the YAML, the coefficients, τ̄ and everything the gravity
torques need (per actuated joint its origin, axis, mass and centre of mass; the gravity
vector), so that applying it needs no URDF.

Directions (:func:`compensate`): ``reading-to-true`` turns encoder readings q into the
joint values the compensated URDF sees, q + c·(τ(q) − τ̄); ``plan-to-command`` turns
planned joint values into the commands that land there once the arm deflects (the
inverse, solved to :data:`~urdfcal.identify.compliance.COMMAND_TOLERANCE`).
"""

from __future__ import annotations

import datetime
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from urdfcal import __version__
from urdfcal.data.units import MAX_READING_LENGTH
from urdfcal.errors import CompensationError
from urdfcal.identify.compliance import Compliance, GravityModel
from urdfcal.inputs import read_input, require_file, safe_yaml_loader
from urdfcal.report.base_report import BaseReport
from urdfcal.robot.chain import Chain

__all__ = [
    "DIRECTIONS",
    "FORMAT",
    "CompensationFile",
    "compensation_yaml",
    "read_compensation",
]

#: The value of the YAML's ``format`` key (its schema and version).
FORMAT = "urdfcal-compensation/1"
DIRECTIONS = ("reading-to-true", "plan-to-command")
#: A compensation file larger than this (bytes) is not read: one joint takes about 1 kB.
MAX_BYTES = 1 << 20
_TOP = {"format", "urdf", "robot", "chain", "compliance", "gravity", "frames", "provenance"}


@dataclass(frozen=True)
class JointEntry:
    """An actuated joint as the CSV reader needs it: name, type ("revolute" or
    "prismatic") and limits (rad or m, None for none)."""

    name: str
    type: str
    lower: float | None
    upper: float | None


@dataclass(frozen=True)
class CompensationFile:
    """A compensation file as read: ``compliance`` (its gravity model from the file),
    ``urdf`` (the path of the compensated URDF, beside the file), the ``robot`` name and
    chain ``base`` / ``tip`` it was fitted on, its actuated ``joints``, the measurement
    frames of the fit (``world_T_base`` (4, 4), ``tip_T_measured`` (4, 4) or None, target
    offsets by id (3,) in the tip frame, m, or None) and the ``provenance`` mapping."""

    path: str
    urdf: Path
    robot: str
    base: str
    tip: str
    joints: tuple[JointEntry, ...]
    compliance: Compliance
    world_T_base: np.ndarray
    tip_T_measured: np.ndarray | None
    targets: dict[str, np.ndarray] | None
    provenance: dict

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def check_chain(self, chain: Chain) -> None:
        """CompensationError when ``chain`` is not the robot and chain this was fitted on."""
        robot = chain.urdf.robot.name if chain.urdf is not None else None
        if robot is not None and robot != self.robot:
            raise CompensationError(
                f"{self.path}: is the compensation of robot '{self.robot}', not of "
                f"'{robot}' ({chain.path.name}): give the compensation fitted on this robot"
            )
        if tuple(chain.names) != self.names:
            raise CompensationError(
                f"{self.path}: was fitted on the joints {', '.join(self.names)}, not "
                f"{', '.join(chain.names)} ({chain.base} -> {chain.tip}): give the "
                "compensation of this chain"
            )

    def base_report(self) -> BaseReport:
        """The measurement frames of the compensated fit, as ``check`` takes them from a
        report."""
        return BaseReport(
            self.path,
            self.world_T_base,
            self.targets,
            self.base,
            self.tip,
            self.names,
            self.tip_T_measured,
        )


def sha256_of(path: str | os.PathLike[str]) -> str:
    """The SHA-256 (hex) of a file's bytes (an input read before: a regular file, so a FIFO
    or device given as the input is an error here, not a read without end)."""
    require_file(
        path, what="a file (its SHA-256 goes into the compensation file)", error=CompensationError
    )
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def compensation_yaml(
    compliance: Compliance,
    chain: Chain,
    *,
    urdf: str,
    world_T_base: np.ndarray,
    tip_T_measured: np.ndarray | None,
    targets: dict[str, np.ndarray] | None,
    inputs: dict[str, str],
) -> str:
    """The compensation file's text: ``urdf`` (the compensated URDF's file name, in the
    YAML's folder), the term of ``compliance`` and its gravity model, the chain, the fit's
    measurement frames (the compensated URDF's ``world_T_base`` (4, 4), ``tip_T_measured``,
    target offsets by id, m) and provenance (``inputs``: ``urdf`` and ``data`` paths)."""
    g = compliance.gravity
    limits = {j.name: (j.lower, j.upper) for j in chain.joints}
    document = {
        "format": FORMAT,
        "urdf": urdf,
        "robot": chain.urdf.robot.name,
        "chain": {"base": chain.base, "tip": chain.tip},
        "compliance": {
            g.names[j]: {
                "rad_per_nm": float(c),
                "std_rad_per_nm": float(s),
                "reference_torque_nm": float(r),
            }
            for j, c, s, r in zip(
                compliance.joints,
                compliance.coefficients,
                compliance.std,
                compliance.reference,
                strict=True,
            )
        },
        "gravity": {
            "vector_m_s2": g.gravity.tolist(),
            "joints": [
                {
                    "name": name,
                    "type": "prismatic" if prismatic else "revolute",
                    "origin": origin.tolist(),
                    "axis": axis.tolist(),
                    "mass_kg": float(mass),
                    "centre_m": centre.tolist(),
                    "lower": limits[name][0],
                    "upper": limits[name][1],
                }
                for name, origin, axis, prismatic, mass, centre in zip(
                    g.names, g.origins, g.axes, g.prismatic, g.masses, g.centres, strict=True
                )
            ],
        },
        "frames": {
            "world_T_base": world_T_base.tolist(),
            "tip_T_measured": None if tip_T_measured is None else tip_T_measured.tolist(),
            "targets": None
            if targets is None
            else {tid: np.asarray(t, float).tolist() for tid, t in targets.items()},
        },
        "provenance": {
            "urdfcal_version": __version__,
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "input_urdf": Path(inputs["urdf"]).name,
            "input_urdf_sha256": sha256_of(inputs["urdf"]),
            "data": Path(inputs["data"]).name,
            "data_sha256": sha256_of(inputs["data"]),
        },
    }
    head = (
        "# urdfcal compensation: joint i is seen at q_i + c_i (tau_i(q) - tau_ref_i), tau the\n"
        "# gravity torque of the links below (SI units: rad, m, kg, N·m). Apply it with\n"
        "# `urdfcal compensate`; the URDF named under 'urdf' is the geometry that goes with it.\n"
    )
    return head + yaml.safe_dump(document, sort_keys=False, default_flow_style=None, width=100)


def read_compensation(path: str | os.PathLike[str]) -> CompensationFile:
    """Read and check a compensation file (PyYAML's safe loader, at most MAX_BYTES, no
    duplicate keys: :func:`~urdfcal.inputs.safe_yaml_loader`). Raises
    CompensationError with one line naming the file and the entry.

    >>> read_compensation("missing.yaml")
    Traceback (most recent call last):
    urdfcal.errors.CompensationError: missing.yaml: no such file (write one with ...)
    """
    name = os.fspath(path)
    try:
        raw = read_input(name, limit=MAX_BYTES, what="a compensation YAML", error=CompensationError)
        document = yaml.load(raw.decode("utf-8"), Loader=safe_yaml_loader(True))  # noqa: S506
    except FileNotFoundError:
        raise CompensationError(
            f"{name}: no such file (write one with `urdfcal fit --compensation`)"
        ) from None
    except IsADirectoryError:
        raise CompensationError(f"{name}: is a directory, expected a compensation YAML") from None
    except OSError as err:
        raise CompensationError(f"{name}: cannot be read ({err.strerror})") from None
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise CompensationError(f"{name}: is not YAML ({str(err).splitlines()[0]})") from None
    except RecursionError:
        raise CompensationError(f"{name}: its YAML is nested too deeply to read") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise CompensationError(
            f"{name}: is not a compensation file (no 'format: {FORMAT}'; write one with "
            "`urdfcal fit --compensation`)"
        )
    unknown = sorted(str(k) for k in document if k not in _TOP)
    if unknown:
        raise CompensationError(f"{name}: unknown key(s) {', '.join(unknown)}")
    urdf = document.get("urdf")
    if (
        not isinstance(urdf, str)
        or not urdf
        or urdf != os.path.basename(urdf)
        or urdf in (".", "..")
        or "\0" in urdf
    ):
        raise CompensationError(
            f"{name}: 'urdf' must be the file name of the compensated URDF, in the YAML's folder"
        )
    robot = _text(name, "robot", document.get("robot"))
    chain = _mapping(name, "chain", document.get("chain"))
    base, tip = (
        _text(name, "chain.base", chain.get("base")),
        _text(name, "chain.tip", chain.get("tip")),
    )
    gravity, joints = _gravity(name, _mapping(name, "gravity", document.get("gravity")))
    compliance = _compliance(
        name, _mapping(name, "compliance", document.get("compliance")), gravity
    )
    frames = _mapping(name, "frames", document.get("frames"))
    world_T_base = _rigid(name, "frames.world_T_base", frames.get("world_T_base"))
    tip_T_measured = None
    if frames.get("tip_T_measured") is not None:
        tip_T_measured = _rigid(name, "frames.tip_T_measured", frames["tip_T_measured"])
    targets = None
    if frames.get("targets") is not None:
        entries = _mapping(name, "frames.targets", frames["targets"])
        targets = {str(t): _offset(name, f"frames.targets.{t}", v) for t, v in entries.items()}
    provenance = document.get("provenance")
    return CompensationFile(
        name,
        Path(os.path.dirname(os.path.abspath(name))) / urdf,
        robot,
        base,
        tip,
        joints,
        compliance,
        world_T_base,
        tip_T_measured,
        targets,
        dict(provenance) if isinstance(provenance, dict) else {},
    )


def _text(name: str, key: str, value) -> str:
    if not isinstance(value, str) or not value:
        raise CompensationError(f"{name}: '{key}' must be a non-empty text")
    return value


def _mapping(name: str, key: str, value) -> dict:
    if not isinstance(value, dict):
        raise CompensationError(f"{name}: '{key}' must be a mapping")
    return value


def _numbers(name: str, key: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` (a number or nested lists of numbers) as finite floats of ``shape``;
    CompensationError otherwise. Checked element by element before any conversion, so an
    aliased YAML node costs no more than the shape."""
    try:
        array = np.array(value, float) if _fits(value, shape) else None
    except OverflowError:  # an integer beyond the float range
        array = None
    if array is None or not np.all(np.isfinite(array)):
        what = "a number" if shape == () else f"{' × '.join(map(str, shape))} finite numbers"
        raise CompensationError(f"{name}: '{key}' must be {what}")
    return array


def _fits(value, shape: tuple[int, ...]) -> bool:
    """Whether ``value`` is a number (not a bool) or nested lists of them of ``shape``."""
    if not shape:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return (
        isinstance(value, list)
        and len(value) == shape[0]
        and all(_fits(v, shape[1:]) for v in value)
    )


def _rigid(name: str, key: str, value) -> np.ndarray:
    T = _numbers(name, key, value, (4, 4))
    R = T[:3, :3]
    if (
        np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6
        or np.linalg.det(R) < 0
        or np.any(T[3] != (0, 0, 0, 1))
    ):
        raise CompensationError(f"{name}: '{key}' is not a rigid transform")
    if np.max(np.abs(T[:3, 3])) > MAX_READING_LENGTH:
        raise CompensationError(
            f"{name}: '{key}' has a translation of more than {MAX_READING_LENGTH:g} m"
        )
    return T


def _offset(name: str, key: str, value) -> np.ndarray:
    """A target offset (3,), m, within MAX_READING_LENGTH."""
    xyz = _numbers(name, key, value, (3,))
    if np.max(np.abs(xyz)) > MAX_READING_LENGTH:
        raise CompensationError(f"{name}: '{key}' is more than {MAX_READING_LENGTH:g} m away")
    return xyz


def _limit(name: str, key: str, value) -> float | None:
    return None if value is None else float(_numbers(name, key, value, ()))


def _gravity(name: str, entry: dict) -> tuple[GravityModel, tuple[JointEntry, ...]]:
    """The gravity model and the joints of the ``gravity`` mapping."""
    vector = _numbers(name, "gravity.vector_m_s2", entry.get("vector_m_s2"), (3,))
    listed = entry.get("joints")
    if not isinstance(listed, list) or not listed:
        raise CompensationError(f"{name}: 'gravity.joints' must list the chain's joints")
    joints, origins, axes, masses, centres = [], [], [], [], []
    for k, joint in enumerate(listed):
        where = f"gravity.joints[{k}]"
        joint = _mapping(name, where, joint)
        kind = joint.get("type")
        if kind not in ("revolute", "prismatic"):
            raise CompensationError(f"{name}: '{where}.type' must be revolute or prismatic")
        lower = _limit(name, f"{where}.lower", joint.get("lower"))
        upper = _limit(name, f"{where}.upper", joint.get("upper"))
        if lower is not None and upper is not None and lower > upper:
            raise CompensationError(f"{name}: '{where}' has lower > upper: swap them")
        joints.append(
            JointEntry(_text(name, f"{where}.name", joint.get("name")), kind, lower, upper)
        )
        origins.append(_rigid(name, f"{where}.origin", joint.get("origin")))
        axis = _numbers(name, f"{where}.axis", joint.get("axis"), (3,))
        if abs(np.linalg.norm(axis) - 1.0) > 1e-9:
            raise CompensationError(f"{name}: '{where}.axis' must be a unit vector")
        axes.append(axis)
        mass = float(_numbers(name, f"{where}.mass_kg", joint.get("mass_kg"), ()))
        if mass < 0:
            raise CompensationError(f"{name}: '{where}.mass_kg' must not be negative")
        masses.append(mass)
        centres.append(_numbers(name, f"{where}.centre_m", joint.get("centre_m"), (3,)))
    names = tuple(j.name for j in joints)
    if len(set(names)) != len(names):
        raise CompensationError(f"{name}: 'gravity.joints' names a joint twice")
    model = GravityModel(
        names,
        np.array(origins),
        np.array(axes),
        np.array([j.type == "prismatic" for j in joints]),
        np.array(masses),
        np.array(centres),
        vector,
    )
    return model, tuple(joints)


def _compliance(name: str, entry: dict, gravity: GravityModel) -> Compliance:
    """The term of the ``compliance`` mapping (joint name -> coefficient, std, reference)."""
    if not entry:
        raise CompensationError(f"{name}: 'compliance' lists no joint")
    joints, values = [], []
    for joint, term in entry.items():
        if joint not in gravity.names:
            raise CompensationError(
                f"{name}: compliance term for '{joint}', which is not among the file's joints "
                f"({', '.join(gravity.names)})"
            )
        index = gravity.names.index(joint)
        if gravity.prismatic[index]:
            raise CompensationError(f"{name}: '{joint}' is prismatic and has no compliance term")
        term = _mapping(name, f"compliance.{joint}", term)
        numbers = [
            float(_numbers(name, f"compliance.{joint}.{key}", term.get(key), ()))
            for key in ("rad_per_nm", "reference_torque_nm")
        ]
        std = term.get("std_rad_per_nm")
        numbers.append(float("nan") if std is None else float(_numbers(name, "std", std, ())))
        if numbers[0] < 0:
            raise CompensationError(f"{name}: 'compliance.{joint}.rad_per_nm' must not be negative")
        joints.append(index)
        values.append(numbers)
    if joints != sorted(joints):
        raise CompensationError(f"{name}: 'compliance' must list its joints base to tip")
    c, reference, std = np.array(values).T
    return Compliance(gravity, tuple(joints), c, std, reference)
