"""Universal Robots' calibration YAML for a tree of several tips (``fit --tip A --tip B
--overlay-format ur``): one file per tip, since UR's driver takes one kinematics file per
arm (``ur.urdf.xacro``'s ``kinematics_params``).

Each tip's chain must be one UR arm as :func:`urdfcal.robot.overlay.check_ur_chain`
requires: the six UR joints (with the arm's own prefix, e.g. ``left_``), nothing
actuated below them. A moving trunk shared by the tips (a torso under two arms) has no
place in UR's layout, so it is an error naming those joints; fixed joints before each
arm's first joint (its mount on a fixed world frame) are allowed and keep their XML. An
observer tree (``--observer``) is refused: UR's file places an arm on its own base link,
not in a camera's frame. Units as in the layout: m and rad.
"""

from __future__ import annotations

from collections.abc import Sequence

from urdfcal.errors import OverlayError
from urdfcal.robot.observer_tree import ObserverTree
from urdfcal.robot.overlay import check_ur_chain, overlay_text, ur_overlay
from urdfcal.robot.tree import Tree

_USE_URDFCAL = "use --overlay-format urdfcal"


def check_ur_tree(tree: Tree) -> None:
    """Raise :class:`OverlayError` (one line naming the tip and why) unless every tip's
    chain is a UR arm that UR's layout can hold on its own."""
    if isinstance(tree, ObserverTree):
        raise OverlayError(
            f"--overlay-format ur: tips {', '.join(tree.tips)} are seen from observer link "
            f"'{tree.observer}', but UR's kinematics file places an arm on its own base "
            f"link; {_USE_URDFCAL}"
        )
    if tree.trunk:
        shared = ", ".join(tree.joint_names[: tree.trunk])
        raise OverlayError(
            f"--overlay-format ur: tip '{tree.tips[0]}' (as every tip) hangs below the moving "
            f"joint(s) {shared} shared by the tips, which UR's kinematics file (the six arm "
            f"joints of one arm) cannot hold; {_USE_URDFCAL}"
        )
    for tip, chain in zip(tree.tips, tree.chains, strict=True):
        try:
            check_ur_chain(chain)
        except OverlayError as err:
            raise OverlayError(f"tip '{tip}': {err}") from None


def ur_tree_overlays(
    tree: Tree, source: bytes, calibrated: bytes, *, pose: bool, comments: Sequence[str] = ()
) -> tuple[dict[str, str], list[str]]:
    """``{tip: YAML text}`` of UR's layout for every tip's arm in the calibrated URDF text
    (the nominal one: ``source``), each after the ``#`` lines ``comments`` and one naming the
    tip, and the warnings of :func:`~urdfcal.robot.overlay.ur_overlay` (tool joints the
    layout has no entry for), each naming its tip. Raises :class:`OverlayError` as
    :func:`check_ur_tree` does, or naming the tip whose arm the layout cannot hold."""
    check_ur_tree(tree)
    texts: dict[str, str] = {}
    warnings: list[str] = []
    for tip, chain in zip(tree.tips, tree.chains, strict=True):
        try:
            overlay, found = ur_overlay(source, calibrated, chain, pose=pose)
        except OverlayError as err:
            raise OverlayError(f"tip '{tip}': {err}") from None
        head = f"the arm of tip {tip} (joints {chain.names[0]} ... {chain.names[-1]})"
        texts[tip] = overlay_text(overlay, [*comments, head])
        warnings += [f"tip '{tip}': {warning}" for warning in found]
    return texts, warnings
