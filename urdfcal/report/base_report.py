"""What ``check`` takes from a ``fit`` report (:class:`BaseReport`): world_T_base, the
target offsets, the chain, tip_T_measured, a contact fit's probe and plates or points, and
the train ranges. Lengths in metres, transforms ``a_T_b`` map b coordinates to a
coordinates; every malformed field is a one-line :class:`ReportError`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from urdfcal.data.units import MAX_READING_LENGTH
from urdfcal.errors import ReportError
from urdfcal.report.compare import read_json, rigid_matrix
from urdfcal.report.ranges import JointRange, ranges_from_report

__all__ = ["BaseReport", "read_base_report"]


@dataclass(frozen=True)
class BaseReport:
    """What ``check`` takes from a ``fit`` report: world_T_base (4, 4), the target offsets
    by id ((3,) in the tip frame, m; None when the report has none), the chain it was
    fitted on (None when the report does not say) and tip_T_measured (4, 4), m, of a fit
    with ``--measured-frame estimate`` (None otherwise)."""

    path: str
    world_T_base: np.ndarray
    targets: dict[str, np.ndarray] | None
    base: str | None
    tip: str | None
    joints: tuple[str, ...] | None = None
    tip_T_measured: np.ndarray | None = None
    #: a contact fit's probe (3,) tip frame, m, and planes {id: (4,) normal, offset m} or
    #: points {id: (3,) m} in the base frame: (probe, "plane" | "point", by id), or None
    contact: tuple[np.ndarray, str, dict[str, np.ndarray]] | None = None
    #: the fit's per-joint train ranges (``joint_ranges``; None in a report without them)
    ranges: tuple[JointRange, ...] | None = None

    def contact_geometry(self, kind: str, ids: tuple[str, ...]):
        """The :class:`~urdfcal.identify.contact.ContactGeometry` of the data's ``ids``
        from this report; :class:`ReportError` when it has no such contacts."""
        from urdfcal.identify.contact import ContactGeometry

        if self.contact is None or self.contact[1] != kind:
            raise ReportError(
                f"{self.path}: has no '{kind}s' (is it the report of a fit on {kind} data?)"
            )
        probe, _, by_id = self.contact
        missing = [i for i in ids if i not in by_id]
        if missing:
            raise ReportError(
                f"{self.path}: no {kind}(s) {', '.join(missing)} (it has {', '.join(by_id)})"
            )
        values = np.stack([by_id[i] for i in ids])
        if kind == "plane":
            return ContactGeometry(kind, ids, probe, planes=values)
        return ContactGeometry(kind, ids, probe, points=values)

    def check_joints(self, names: list[str] | tuple[str, ...]) -> None:
        """Raise :class:`ReportError` if the report names the chain's actuated joints and
        they are not ``names``."""
        if self.joints is not None and tuple(self.joints) != tuple(names):
            raise ReportError(
                f"{self.path}: was fitted on the joints {', '.join(self.joints)}, not "
                f"{', '.join(names)}: give the report of a fit of this robot"
            )

    def target_offsets(self, target_ids: tuple[str, ...], kind: str) -> np.ndarray | None:
        """Offsets (K, 3) for the data's targets, in their order; for plain tip positions
        (``kind == "position"``) the report's ``tip`` offset if it has one, else None
        (the tip origin). Raises :class:`ReportError` if target data need offsets the
        report lacks."""
        if kind == "pose":
            return None
        if kind == "position":
            if self.targets is not None and "tip" in self.targets:
                return self.targets["tip"][None, :]
            return None
        if self.targets is None:
            raise ReportError(
                f"{self.path}: has no 'targets', but the data measure targets "
                f"{', '.join(target_ids)}: give the report of a fit on target data"
            )
        missing = [t for t in target_ids if t not in self.targets]
        if missing:
            raise ReportError(
                f"{self.path}: no offset for target(s) {', '.join(missing)} under 'targets' "
                f"(it has {', '.join(self.targets) or 'none'})"
            )
        return np.stack([self.targets[t] for t in target_ids])


def read_base_report(path: str | os.PathLike[str]) -> BaseReport:
    """Read world_T_base (and target offsets, chain base and tip, tip_T_measured) from a
    ``fit`` report.

    Raises :class:`ReportError` with a one-line message when the file is missing or not
    JSON, or world_T_base (or tip_T_measured) is missing, not 4×4 numbers, or not rigid.
    """
    name = os.fspath(path)
    report = read_json(name)
    if not isinstance(report, dict):
        raise ReportError(
            f"{name}: expected a JSON object (a fit report), got {type(report).__name__}"
        )
    if "world_T_base" not in report:
        raise ReportError(f"{name}: no 'world_T_base' (is it the report of `urdfcal fit`?)")
    world_T_base = rigid_matrix(report["world_T_base"], name)
    tip_T_measured = None
    if report.get("tip_T_measured") is not None:
        tip_T_measured = rigid_matrix(report["tip_T_measured"], name, "tip_T_measured")
    targets = None
    if report.get("targets") is not None:
        targets = _targets(report["targets"], name)
    chain = report.get("chain") if isinstance(report.get("chain"), dict) else {}
    base, tip, joints = chain.get("base"), chain.get("tip"), chain.get("joints")
    named = isinstance(joints, list) and all(isinstance(j, str) for j in joints)
    return BaseReport(
        name,
        world_T_base,
        targets,
        base if isinstance(base, str) else None,
        tip if isinstance(tip, str) else None,
        tuple(joints) if named else None,
        tip_T_measured,
        contact=_contact(report, name),
        ranges=ranges_from_report(report.get("joint_ranges"), name),
    )


def _finite(value, count: int) -> bool:
    """Whether ``value`` is a list of ``count`` finite numbers (lengths in m, unit vectors)
    within MAX_READING_LENGTH of 0: a target or probe 1e300 m away is no offset."""
    return (
        isinstance(value, list)
        and len(value) == count
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
        and bool(np.all(np.abs(np.array(value, dtype=float)) <= MAX_READING_LENGTH))
    )


def _contact(report: dict, name: str):
    """A contact fit's (probe, kind, {id: plane (4,) | point (3,)}), or None."""
    if report.get("probe_xyz_m") is None:
        return None
    if not _finite(report["probe_xyz_m"], 3):
        raise ReportError(
            f"{name}: 'probe_xyz_m' must be three finite numbers (m, at most "
            f"{MAX_READING_LENGTH:g})"
        )
    probe = np.array(report["probe_xyz_m"], dtype=float)
    kind = "plane" if report.get("planes") is not None else "point"
    entries = report.get(f"{kind}s")
    if not isinstance(entries, dict):
        raise ReportError(f"{name}: a report with 'probe_xyz_m' needs 'planes' or 'points'")
    out = {}
    for cid, entry in entries.items():
        entry = entry if isinstance(entry, dict) else {}
        if kind == "plane":
            normal, offset = entry.get("normal"), entry.get("offset_m")
            ok = _finite(normal, 3) and _finite([offset], 1)
            if ok and abs(np.linalg.norm(normal) - 1.0) > 1e-6:
                ok = False
            if not ok:
                raise ReportError(
                    f"{name}: plane '{cid}' needs a unit 'normal' (three numbers) and 'offset_m'"
                )
            out[str(cid)] = np.array([*normal, offset], dtype=float)
        else:
            if not _finite(entry.get("xyz_m"), 3):
                raise ReportError(
                    f"{name}: point '{cid}' needs 'xyz_m': three finite numbers (m, at most "
                    f"{MAX_READING_LENGTH:g})"
                )
            out[str(cid)] = np.array(entry["xyz_m"], dtype=float)
    return probe, kind, out


def _targets(value, name: str) -> dict[str, np.ndarray]:
    if not isinstance(value, dict):
        raise ReportError(f"{name}: 'targets' must map target ids to {{\"tip_xyz_m\": [x, y, z]}}")
    out = {}
    for tid, entry in value.items():
        xyz = entry.get("tip_xyz_m") if isinstance(entry, dict) else None
        if not _finite(xyz, 3):
            raise ReportError(
                f"{name}: target '{tid}' needs 'tip_xyz_m': three finite numbers (m, at most "
                f"{MAX_READING_LENGTH:g})"
            )
        out[str(tid)] = np.array(xyz, dtype=float)
    return out
