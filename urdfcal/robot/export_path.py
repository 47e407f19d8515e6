"""Write a calibrated observer-to-tip chain (:mod:`urdfcal.robot.path`) into the URDF.

:func:`urdfcal.model.cpc.urdf_from_cpc` gives, per actuated joint of the composite chain,
its new ``Oi`` (and the tool's new ``O_tool``). Each is a product of joint ``<origin>``
elements (used as they are, or inverted on the observer's side); one element of each
product absorbs the change and the others keep their nominal values:

- after a joint crossed child to parent, that joint's own ``<origin>`` (the first
  inverted element: the origin on the other side of its motion);
- before the first joint from the observer (the camera mount), the fixed joint whose
  child is the observer link;
- on the tip's side, the actuated joint's own ``<origin>`` (as for a single chain), and
  in the tool the last fixed joint (whose child is the tip link).

The gauge at the common ancestor: the product ``inv(o_u)·(fixed joints)·o_d`` of the
observer side's first joint ``u`` below the ancestor and the tip side's ``d`` fixes only
their relative pose; the tip side keeps its nominal origin and ``u`` takes the change
(if the observer's side has no actuated joint, the observer's fixed mount does).
Joints above the ancestor are left alone. Frames: each origin is parent link to child
link at q = 0 (m, rad).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from urdfcal.errors import UrdfError
from urdfcal.model.cpc import UrdfOrigins
from urdfcal.model.spatial import invert_transforms
from urdfcal.robot.path import Element, PathChain

#: A composite origin this close to its nominal one (m, or rad as a matrix entry) needs no
#: element to hold it (the observer is the last joint's child and the frame is unchanged).
_HELD = 1e-12


def path_origins(
    chain: PathChain, exported: UrdfOrigins, fixed: Mapping[str, np.ndarray] | None = None
) -> UrdfOrigins:
    """``exported`` (the composite chain's new ``Oi`` by joint name, the tool's under its
    last element's name) as new own ``<origin>``s and ``<axis>``es of the URDF joints.
    ``fixed``: joints whose own ``<origin>`` (4, 4) is already decided (written by another
    chain of an observer tree): they keep it, and another element of their group takes
    the change."""
    fixed = fixed or {}
    origins: dict[str, np.ndarray] = {}
    for joint, group in zip(chain.joints, chain.groups, strict=False):
        if joint.name in exported.origins:
            new = exported.origins[joint.name]
            origins.update(_absorb(group, new, chain, joint.name, fixed))
    tool_group = chain.groups[-1]
    if tool_group and chain.tool_joints[-1] in exported.origins:
        product = np.eye(4)
        for element in tool_group[:-1]:
            product = product @ element.transform
        new = product @ exported.origins[chain.tool_joints[-1]]
        origins.update(_absorb(tool_group, new, chain, chain.tip, fixed))
    axes = {name: -axis if name in chain.reversed else axis for name, axis in exported.axes.items()}
    return replace(exported, origins=origins, axes=axes)


def _absorb(
    group: tuple[Element, ...],
    new: np.ndarray,
    chain: PathChain,
    where: str,
    fixed: Mapping[str, np.ndarray],
) -> dict[str, np.ndarray]:
    """The one element of ``group`` (not in ``fixed``) that takes the group's new product
    ``new`` (4, 4): {its joint: its new own origin}."""
    if not group:  # the chain's base is a joint's child (fit_observer refuses a known one)
        if np.max(np.abs(new - np.eye(4))) <= _HELD:
            return {}
        raise UrdfError(
            f"'{chain.base}' is the child of joint '{where}': its calibrated frame cannot be "
            "written; pass --measured-frame estimate"
        )
    free = [k for k, e in enumerate(group) if e.joint not in fixed]
    if not free:
        raise UrdfError(
            f"every origin before '{where}' on the path from '{chain.base}' is shared with "
            "another tip's path: its calibrated frame cannot be written"
        )
    inverted = [k for k in free if group[k].inverse]
    k = inverted[0] if inverted else free[-1]
    left, right = np.eye(4), np.eye(4)
    for element in group[:k]:
        left = left @ _transform(element, fixed)
    for element in group[k + 1 :]:
        right = right @ _transform(element, fixed)
    own = invert_transforms(left) @ new @ invert_transforms(right)
    return {group[k].joint: invert_transforms(own) if group[k].inverse else own}


def _transform(element: Element, fixed: Mapping[str, np.ndarray]) -> np.ndarray:
    """What ``element`` contributes to its group's product, at its ``fixed`` origin."""
    if element.joint not in fixed:
        return element.transform
    own = fixed[element.joint]
    return invert_transforms(own) if element.inverse else own
