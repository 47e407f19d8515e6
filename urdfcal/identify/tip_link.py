"""A measured frame on a tip link that is the last revolute joint's own child.

In a URDF such a link's origin lies on the joint's axis, and its frame turns about that
axis (the ``<axis>`` may be tilted in it). With full poses the data say where the
measured frame sits relative to the axis: a tilt (written into the joint's ``<axis>``) and
a perpendicular offset, which no joint origin or axis can hold without moving the link
(and its meshes) off the axis. The offset is fitted once to test it against its own
covariance (a chi-square test); if the data show it, the fit stops with an error that says
what to do, otherwise the model is refitted with the tip origin on the axis.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.least_squares import RefineResult, refine
from urdfcal.model.cpc import CpcModel

#: Probability below which an offset off the last axis is not noise (chi-square, 2 dof).
SIGNIFICANCE = 1e-3
#: Offsets below this (m) are rounding, whatever their std: what the export check resolves.
ROUNDING = 1e-9


def offset_test(result: RefineResult) -> tuple[np.ndarray, float, float]:
    """The measured frame's origin off the last axis (2,) in joint frame n (m), its
    chi-square statistic (2 dof) and the std of its length (m), from a fit whose last
    block has ``x, y`` free; NaNs when the data do not determine it."""
    name = result.model.joint_names[-1]
    names = list(result.parameter_names)
    idx = [names.index(f"{name}.x"), names.index(f"{name}.y")]
    offset = result.model.links[-1][:2, 3]
    cov = result.covariance[np.ix_(idx, idx)]
    if not np.all(np.isfinite(result.parameter_std[idx])):
        return offset, float("nan"), float("nan")
    statistic = float(offset @ np.linalg.pinv(cov) @ offset)
    return offset, statistic, float(np.sqrt(np.trace(cov)))


def refine_tip_on_axis(start: CpcModel, data, *, tip: str, **options) -> RefineResult:
    """Least squares (``refine(start, data, **options)``) for full poses of a tip link that
    is the last revolute joint's child (``start.tip_on_last_joint``): the tip origin stays
    on the last axis, the frame may tilt. Raises IdentificationError when the data put the
    measured frame off that axis by more than the noise explains."""
    free = refine(replace(start, tip_on_last_joint=False), data, **options)
    offset, statistic, std = offset_test(free)
    distance = float(np.linalg.norm(offset))
    p = math.exp(-0.5 * statistic) if np.isfinite(statistic) else 1.0  # χ²(2) tail
    if p < SIGNIFICANCE and distance > ROUNDING:
        joint = start.joint_names[-1]
        raise IdentificationError(
            f"the measured frame is {distance * 1000:.4g} mm (std {std * 1000:.2g} mm) off the "
            f"axis of {joint}, on which the URDF puts {tip}'s origin: no joint origin or axis "
            f"can hold it without moving {tip} and its meshes; add a fixed tool link for the "
            "measured frame to the URDF and pass --tip, or use --measured-frame estimate"
        )
    links = free.model.links.copy()
    links[-1, :3, 3] = 0.0  # back onto the axis (the fit has no slide along it)
    return refine(replace(free.model, links=links, tip_on_last_joint=True), data, **options)
