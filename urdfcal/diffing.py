"""``urdfcal.diff_urdfs``: how far apart two URDFs of the same arm put the tip, and which
joint origins or axes differ (lengths in mm, angles in deg, JSON-ready)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from urdfcal.errors import UrdfcalError
from urdfcal.output import StrPath
from urdfcal.report.compare import (
    ORIGIN_TOLERANCE,
    JointDifference,
    JointOrigin,
    check_same_joints,
    origin_differences,
    tip_difference,
)
from urdfcal.robot.chain import load_chain
from urdfcal.robot.document import UrdfDocument
from urdfcal.robot.export import origin_from_transform
from urdfcal.simulate.truth import random_configs

#: Most random configurations a comparison draws (bounded time and memory: about 1 GB).
MAX_SAMPLES = 1_000_000


def diff_urdfs(
    a: StrPath | UrdfDocument,
    b: StrPath | UrdfDocument,
    *,
    base: str | None = None,
    tip: str | None = None,
    samples: int = 1000,
    seed: int = 0,
    world_T_bases: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """The comparison as a JSON-ready dict (lengths in mm, angles in deg): ``chain``,
    ``samples``, ``seed``, ``world_T_base`` ({a, b}: the 4x4 lists of ``world_T_bases``, the
    base links' poses (m) in the frame of the tip difference, or null: the base link's
    frame), ``tip_difference`` ({position_mm, rotation_deg}: {mean, rms, max}) and
    ``joints`` (one entry per differing joint; see :func:`joint_entry`). ``a`` and ``b``:
    URDF files or read documents (:func:`urdfcal.robot.document.read_document`, e.g. xacro); the
    samples are ``samples`` random configurations within a's limits (seeded by ``seed``),
    1 to MAX_SAMPLES (UrdfcalError otherwise).

    >>> diff_urdfs("sample_robots/puma560.urdf", "sample_robots/puma560.urdf")["joints"]
    []
    """
    if not 1 <= samples <= MAX_SAMPLES:
        raise UrdfcalError(f"samples must be 1 to {MAX_SAMPLES:,}, not {samples:,}")
    chain_a = load_chain(_source(a), base=base, tip=tip)
    chain_b = load_chain(_source(b), base=chain_a.base, tip=chain_a.tip)
    check_same_joints(chain_a, chain_b, str(chain_a.path), str(chain_b.path))
    q = random_configs(chain_a, samples, np.random.default_rng(seed), margin=0.0)
    position, rotation = tip_difference(chain_a, chain_b, q, world_T_bases)
    return {
        "a": str(chain_a.path),
        "b": str(chain_b.path),
        "chain": {"base": chain_a.base, "tip": chain_a.tip, "joints": chain_a.names},
        "samples": samples,
        "seed": seed,
        "world_T_base": None
        if world_T_bases is None
        else {"a": world_T_bases[0].tolist(), "b": world_T_bases[1].tolist()},
        "tip_difference": {
            "position_mm": _stats(position * 1000.0),
            "rotation_deg": _stats(np.degrees(rotation)),
        },
        "tolerance": ORIGIN_TOLERANCE,
        "joints": [joint_entry(d) for d in origin_differences(chain_a, chain_b)],
    }


def _source(urdf: StrPath | UrdfDocument) -> Path | UrdfDocument:
    return urdf if isinstance(urdf, UrdfDocument) else Path(urdf)


def _stats(values: np.ndarray) -> dict[str, float]:
    return {
        "mean": float(np.mean(values)),
        "rms": float(np.sqrt(np.mean(values**2))),
        "max": float(np.max(values)),
    }


def joint_entry(d: JointDifference) -> dict[str, Any]:
    """One differing joint: name, status, types, a's and b's origin and axis, and the change
    (translation_mm (3,) in the parent frame and its norm, rotation_deg, axis_deg)."""
    entry: dict[str, Any] = {
        "name": d.name,
        "status": d.status,
        "a": _origin(d.a),
        "b": _origin(d.b),
    }
    if d.status == "changed":
        assert d.translation is not None and d.rotation is not None
        assert d.axis_angle is not None
        entry["change"] = {
            "translation_mm": (d.translation * 1000.0).tolist(),
            "distance_mm": float(np.linalg.norm(d.translation) * 1000.0),
            "rotation_deg": float(np.degrees(d.rotation)),
            "axis_deg": float(np.degrees(d.axis_angle)),
        }
    return entry


def _origin(j: JointOrigin | None) -> dict[str, Any] | None:
    if j is None:
        return None
    xyz, rpy = origin_from_transform(j.origin)
    return {
        "type": j.type,
        "xyz": (xyz + 0.0).tolist(),  # + 0.0: no -0.0 in the JSON
        "rpy": (rpy + 0.0).tolist(),
        "axis": None if j.axis is None else j.axis.tolist(),
    }
