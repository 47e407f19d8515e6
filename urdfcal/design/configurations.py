"""The configurations CSV that ``urdfcal plan`` writes: joint names, then one row per
configuration, in the units asked for, at full precision."""

from __future__ import annotations

import csv
import io

import numpy as np

from urdfcal.robot.chain import Chain

__all__ = ["format_configurations"]


def format_configurations(
    q: np.ndarray,
    chain: Chain,
    *,
    comments: list[str] | tuple[str, ...] = (),
    angle_unit: str = "rad",
    length_unit: str = "m",
    labels: tuple[str, list[str]] | None = None,
) -> str:
    """CSV text of configurations q (N, n), rad or m: ``#`` comment lines, a header of the
    chain's joint names and one row per configuration, revolute (and continuous) joints in
    ``angle_unit`` (rad or deg), prismatic ones in ``length_unit`` (m or mm), floats at
    ``repr`` precision; as :func:`urdfcal.data.joint_table.read_configurations` reads it.
    ``labels``: (column name, N strings), a last column (the plate or point of contact
    rows)."""
    if angle_unit not in ("rad", "deg") or length_unit not in ("m", "mm"):
        raise ValueError(f"units {angle_unit!r}, {length_unit!r}: expected rad|deg and m|mm")
    q = np.atleast_2d(np.asarray(q, dtype=float))
    values = q.copy()
    for k, joint in enumerate(chain.joints):
        if joint.prismatic and length_unit == "mm":
            values[:, k] = _converted(q[:, k], "mm")
        elif not joint.prismatic and angle_unit == "deg":
            values[:, k] = _converted(q[:, k], "deg")
    out = io.StringIO()
    for comment in comments:
        out.writelines(f"# {line}\n" for line in comment.splitlines() or [""])
    writer = csv.writer(out, lineterminator="\n")
    if labels is None:
        writer.writerow(chain.names)
        writer.writerows(values.tolist())
    else:
        writer.writerow([*chain.names, labels[0]])
        writer.writerows(
            [*row, label] for row, label in zip(values.tolist(), labels[1], strict=True)
        )
    return out.getvalue()


def _converted(values: np.ndarray, unit: str) -> np.ndarray:
    """rad or m values (N,) in ``unit`` ("deg" or "mm"), choosing among neighbouring floats
    one that reads back exactly (``np.radians``, ``/ 1000``) when there is one."""
    to, back = (
        (np.degrees, np.radians) if unit == "deg" else (lambda v: v * 1000.0, lambda v: v / 1000.0)
    )
    best = to(values)
    exact = back(best) == values
    for step in (np.inf, -np.inf):
        candidate = np.nextafter(best, step)
        hit = ~exact & (back(candidate) == values)
        best = np.where(hit, candidate, best)
        exact |= hit
    return best
