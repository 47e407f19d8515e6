"""Calibration overlays: the calibrated joint origins in a YAML file that a xacro description
loads with ``xacro.load_yaml``, so that the deployed robot description takes the calibration
as an argument instead of a flattened URDF.

Two layouts:

- ``urdfcal``: every chain joint whose ``<origin>`` or ``<axis>`` the calibrated URDF changed,
  keyed by joint name, with its ``xyz`` and ``rpy`` (and ``axis`` where it changed) as the
  attribute text of the calibrated URDF (m, rad; e.g. ``<origin xyz="${cal['joints']['j2']
  ['xyz']}" .../>``), ``world_T_base`` (the base link in the measurement frame, same form)
  and the provenance of the fit.
- ``ur``: Universal Robots' calibration YAML (``kinematics:`` with ``shoulder``, ``upper_arm``,
  ``forearm``, ``wrist_1``, ``wrist_2``, ``wrist_3`` entries of ``x, y, z, roll, pitch, yaw``
  and a ``hash``), as ``ur_description`` loads it into the origins of its six joints; only
  for a chain described as ``ur_description`` describes a UR arm (the six joints in order,
  each turning about its own z axis, no fixed joint between them).
"""

from __future__ import annotations

import datetime
import hashlib
from collections.abc import Mapping, Sequence

import numpy as np
from lxml import etree

from urdfcal.errors import OverlayError
from urdfcal.model.gauge import origin_changes
from urdfcal.robot.chain import Chain
from urdfcal.robot.export import format_vector, origin_from_transform, transform_from_origin

FORMATS = ("urdfcal", "ur")
#: UR calibration entries and the ur_description joint each one places.
UR_ENTRIES = (
    ("shoulder", "shoulder_pan_joint"),
    ("upper_arm", "shoulder_lift_joint"),
    ("forearm", "elbow_joint"),
    ("wrist_1", "wrist_1_joint"),
    ("wrist_2", "wrist_2_joint"),
    ("wrist_3", "wrist_3_joint"),
)
_ZERO, _X = "0 0 0", "1 0 0"  # URDF defaults of <origin> and <axis>
#: A tool joint change (m, rad) at most this is rounding: the UR layout holds the fit.
TOOL_TOLERANCE = 1e-9


def joint_attributes(urdf: bytes, names: Sequence[str]) -> dict[str, dict[str, str]]:
    """``{joint: {"xyz", "rpy", "axis"}}``: the attribute text of the named joints'
    ``<origin>`` and ``<axis>`` in the URDF text ``urdf`` (URDF defaults where absent)."""
    parser = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=True)
    root = etree.fromstring(urdf, parser)
    found: dict[str, dict[str, str]] = {}
    for joint in root:
        if not isinstance(joint.tag, str) or etree.QName(joint).localname != "joint":
            continue
        name = joint.get("name")
        if name not in names:
            continue
        values = {"xyz": _ZERO, "rpy": _ZERO, "axis": _X}
        for child in joint:
            if not isinstance(child.tag, str):
                continue
            tag = etree.QName(child).localname
            if tag == "origin":
                values["xyz"] = child.get("xyz", _ZERO)
                values["rpy"] = child.get("rpy", _ZERO)
            elif tag == "axis":
                values["axis"] = child.get("xyz", _X)
        found[name] = values
    return found


def chain_joint_names(chain: Chain) -> list[str]:
    """The chain's joints whose origins a fit may change: actuated, then the fixed tool
    joints (an observer's chain: every joint on both paths, observer to tip)."""
    return [name for name, *_ in chain.origin_entries()]


def changed_joints(source: bytes, calibrated: bytes, chain: Chain) -> dict[str, dict[str, str]]:
    """The chain joints whose origin or axis text differs between the nominal URDF text
    ``source`` and the calibrated one: ``xyz`` and ``rpy`` of the calibrated origin, and
    ``axis`` where it changed, in chain order."""
    names = chain_joint_names(chain)
    before, after = joint_attributes(source, names), joint_attributes(calibrated, names)
    changed = {}
    for name in names:
        old, new = before[name], after[name]
        entry = {}
        if (old["xyz"], old["rpy"]) != (new["xyz"], new["rpy"]):
            entry = {"xyz": new["xyz"], "rpy": new["rpy"]}
        if old["axis"] != new["axis"]:
            entry = {"xyz": new["xyz"], "rpy": new["rpy"], "axis": new["axis"]}
        if entry:
            changed[name] = entry
    return changed


def urdfcal_overlay(
    source: bytes,
    calibrated: bytes,
    chain: Chain,
    world_T_base: np.ndarray,
    provenance: Mapping[str, object],
) -> dict:
    """The ``urdfcal`` overlay (see the module docstring) as a YAML-ready dict."""
    xyz, rpy = origin_from_transform(world_T_base)
    return {
        "urdfcal_overlay": 1,
        "provenance": dict(provenance),
        "world_T_base": {"xyz": format_vector(xyz), "rpy": format_vector(rpy)},
        "joints": changed_joints(source, calibrated, chain),
    }


def check_ur_chain(chain: Chain) -> None:
    """Raise :class:`OverlayError` unless ``chain`` is a UR arm as ur_description describes
    it: the six UR joints in order (one prefix), each turning about its own z axis, no
    fixed joint between them."""
    names = chain.names
    suffixes = [joint for _, joint in UR_ENTRIES]
    prefix = names[0].removesuffix(suffixes[0]) if names else ""
    expected = [prefix + s for s in suffixes]
    if names != expected:
        raise OverlayError(
            f"--overlay-format ur needs the six UR joints {', '.join(suffixes)} (with one "
            f"prefix) as the chain's actuated joints; this chain has {', '.join(names)}"
        )
    for joint in chain.joints:
        if joint.prismatic or not np.array_equal(joint.axis, [0.0, 0.0, 1.0]):
            raise OverlayError(
                f"--overlay-format ur: joint '{joint.name}' turns about {format_vector(joint.axis)}"
                ", but ur_description turns every UR joint about its own z axis (an older "
                "description?); use --overlay-format urdfcal"
            )
        if joint is not chain.joints[0] and joint.fixed_before:
            raise OverlayError(
                f"--overlay-format ur: fixed joint(s) {', '.join(joint.fixed_before)} before "
                f"'{joint.name}' are not part of ur_description's chain; use --overlay-format "
                "urdfcal"
            )


def ur_overlay(
    source: bytes, calibrated: bytes, chain: Chain, pose: bool = True
) -> tuple[dict, list[str]]:
    """Universal Robots' calibration layout of the calibrated URDF text, and warnings for
    the changed chain joints the layout has no entry for (the tool joints), with how far
    that puts the tip from the calibrated URDF's (mm, deg) and, for ``pose`` data, the
    ``--fix`` names that fit only what the layout holds. Raises :class:`OverlayError`
    unless the chain is a UR arm as ur_description describes it."""
    check_ur_chain(chain)
    names = chain.names
    changed = changed_joints(source, calibrated, chain)
    if any("axis" in entry for entry in changed.values()):
        raise OverlayError(
            "--overlay-format ur cannot hold a changed joint axis; use --overlay-format urdfcal"
        )
    values = joint_attributes(calibrated, names)
    kinematics: dict[str, object] = {}
    for (entry, _), name in zip(UR_ENTRIES, names, strict=True):
        xyz, rpy = (_floats(values[name][key], name, key) for key in ("xyz", "rpy"))
        kinematics[entry] = dict(zip(("x", "y", "z", "roll", "pitch", "yaw"), xyz + rpy))
    digest = hashlib.sha256(repr(sorted(kinematics.items())).encode()).hexdigest()
    kinematics["hash"] = f"calib_{int(digest[:15], 16)}"
    tools = [name for name in changed if name in chain.tool_joints]
    before = joint_attributes(source, tools)
    warnings = []
    for name in tools:
        shift, turn = _origin_change(before[name], changed[name], name)
        if max(shift, turn) <= TOOL_TOLERANCE:
            continue
        hint = (
            "; to fit only what the layout holds, pass --fix "
            + " ".join(f"{names[-1]}.{d}" for d in ("rot_x", "rot_y", "x", "y"))
            if pose
            else ""
        )
        warnings.append(
            f"the UR calibration layout has no entry for fixed joint '{name}', which the fit "
            f"changed by {shift * 1000:.3g} mm / {np.degrees(turn):.3g} deg (the tool's place "
            f"off {names[-1]}'s axis): ur_description with this file puts {chain.tip} that "
            f"far from the calibrated URDF's{hint}"
        )
    return {"kinematics": kinematics}, warnings


def _origin_change(
    old: Mapping[str, str], new: Mapping[str, str], joint: str
) -> tuple[float, float]:
    """(shift m, turn rad) of a joint's ``<origin>`` text ``new`` from ``old``."""
    before, after = (
        transform_from_origin(_floats(v["xyz"], joint, "xyz"), _floats(v["rpy"], joint, "rpy"))
        for v in (old, new)
    )
    shift, turn = origin_changes(before, after)
    return float(shift[0]), float(turn[0])


def overlay_yaml(
    layout: str, source: bytes, calibrated: bytes, chain: Chain, exported, report: Mapping
) -> tuple[str, list[str]]:
    """The overlay YAML text in ``layout`` (one of :data:`FORMATS`) of a fit: the nominal and
    calibrated URDF texts, the exported origins (its ``world_T_base``) and the fit report
    (provenance); and warnings."""
    inputs = report["inputs"]
    provenance = {
        "urdfcal_version": report["urdfcal_version"],
        "created": utc_now(),
        "urdf": inputs["urdf"],
        "data": inputs["data"],
        "calibrated_urdf": inputs["output"],
        "chain": dict(report["chain"], joints=list(report["chain"]["joints"])),
        "method": report["method"]["path"],
        "data_kind": report["data"]["kind"],
        "rows": dict(report["data"]["rows"]),
        "mean_position_error_mm": {
            split: residuals["calibrated"]["position_mm"]["mean"]
            for split, residuals in report["residuals"].items()
            if residuals["calibrated"] is not None
        },
    }
    if layout == "ur":
        overlay, warnings = ur_overlay(
            source, calibrated, chain, pose=report["data"]["kind"] == "pose"
        )
        comments = ur_comments(**{k: str(provenance[k]) for k in UR_HEADER})
        return overlay_text(overlay, comments), warnings
    overlay = urdfcal_overlay(source, calibrated, chain, exported.world_T_base, provenance)
    return overlay_text(overlay), []


#: The provenance a UR calibration file's ``#`` lines name (:func:`ur_comments`).
UR_HEADER = ("urdfcal_version", "urdf", "data", "created")


def utc_now() -> str:
    """The time now, UTC, ISO 8601 to the second (an overlay's ``created``)."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def ur_comments(urdfcal_version: str, urdf: str, data: str, created: str) -> list[str]:
    """The ``#`` lines heading a UR calibration file: the urdfcal version, the URDF and data
    files it was fitted from, when (:func:`utc_now`), and what its ``hash`` is."""
    return [
        f"Universal Robots calibration written by urdfcal {urdfcal_version} from {urdf} and "
        f"{data} ({created})",
        "hash: of these values, not the robot controller's own calibration checksum",
    ]


def overlay_text(overlay: Mapping, comments: Sequence[str] = ()) -> str:
    """YAML text of ``overlay`` (keys in order; floats written to round trip) after ``#``
    comment lines."""
    import yaml

    head = "".join(f"# {line}\n" for comment in comments for line in comment.splitlines())
    return head + yaml.safe_dump(dict(overlay), sort_keys=False, default_flow_style=False)


def _floats(text: str, joint: str, key: str) -> list[float]:
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != 3:
        raise OverlayError(f"joint '{joint}': <origin {key}=\"{text}\"> is not 3 numbers")
    return values
