"""The pairs of links a collision model does not check, decided as MoveIt's setup
assistant decides them: links joined by a joint (looking through links without collision
geometry), pairs in contact at the default pose, and pairs in contact in every one of a
number of seeded random configurations within the joint limits. Frames: the chain's base
(m)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from urdfcal.design.collision import CollisionModel


def sorted_pair(a: str, b: str) -> tuple[str, str]:
    """The pair (a, b) in name order."""
    return (a, b) if a <= b else (b, a)


def _adjacent(robot, with_geometry: set[str]) -> set[tuple[str, str]]:
    """Link pairs joined by a joint, looking through links without collision geometry."""
    neighbours: dict[str, set[str]] = {}
    for joint in robot.joints:
        neighbours.setdefault(joint.parent, set()).add(joint.child)
        neighbours.setdefault(joint.child, set()).add(joint.parent)
    out = set()
    for start in with_geometry:
        seen, stack = {start}, [start]
        while stack:
            for other in neighbours.get(stack.pop(), ()):
                if other in seen:
                    continue
                seen.add(other)
                if other in with_geometry:
                    out.add(sorted_pair(start, other))
                else:
                    stack.append(other)
    return out


def _still_touching(
    model: CollisionModel, pairs: set[tuple[str, str]], poses: dict[str, np.ndarray], row: int
) -> set[tuple[str, str]]:
    """The link pairs of ``pairs`` with a shape of one touching a shape of the other in
    configuration ``row`` of base_T_link ``poses`` (FCL's narrow phase, as the collision
    manager runs it)."""
    import fcl

    links = {link for pair in pairs for link in pair}
    objects: dict[str, list] = {}
    for k, shape in enumerate(model.shapes):
        if shape.link in links:
            pose = poses[shape.link][row]
            model._objects[k].setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))
            objects.setdefault(shape.link, []).append(model._objects[k])
    request = fcl.CollisionRequest()
    return {
        pair
        for pair in pairs
        if any(
            fcl.collide(a, b, request, fcl.CollisionResult()) > 0
            for a in objects.get(pair[0], ())
            for b in objects.get(pair[1], ())
        )
    }


def allowed_pairs(model: CollisionModel, robot, samples: int) -> dict[tuple[str, str], str]:
    """MoveIt's default allowed pairs: adjacent, in contact at the default pose, in contact
    in every one of ``samples`` seeded random configurations within the limits (the
    sampling stops at the first configuration that leaves no pair in contact in all)."""
    from urdfcal.simulate.truth import random_configs

    allowed = {pair: "adjacent" for pair in _adjacent(robot, {s.link for s in model.shapes})}

    def touching(pose: np.ndarray) -> set[tuple[str, str]]:
        """The link pairs in contact in configuration ``pose`` (n,)."""
        poses = model.link_poses(pose)
        for k, shape in enumerate(model.shapes):
            model._manager.set_transform(f"shape {k}", poses[shape.link][0])
        _, names = model._manager.in_collision_internal(return_names=True)
        links = {sorted_pair(model._object_link(a), model._object_link(b)) for a, b in names}
        return {pair for pair in links if pair[0] != pair[1]}

    for pair in touching(model.default):
        allowed.setdefault(pair, "default")
    q = random_configs(model.chain, samples, np.random.default_rng(0), margin=0.0)
    always = (touching(q[0]) if len(q) else set()) - allowed.keys()
    poses = model.link_poses(q[1:])
    for row in range(len(q) - 1):  # only the pairs still touching in every configuration
        always = _still_touching(model, always, poses, row)
        if not always:
            break
    for pair in sorted(always):
        allowed.setdefault(pair, "always")
    return allowed
