"""The chain as ``urdfcal show`` prints it: per joint its URDF axis and its CPC link (the
next joint frame's axis and origin, mm)."""

from __future__ import annotations

import numpy as np

from urdfcal.model.cpc import CpcModel
from urdfcal.robot.chain import Chain


def chain_table(chain: Chain, model: CpcModel) -> str:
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
    """``v`` as "(+x, +y, +z)" with ``digits`` decimals."""
    return "(" + ", ".join(f"{x:+.{digits}f}" for x in v) + ")"
