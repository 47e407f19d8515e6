"""What a :class:`~urdfcal.robot.chain.Chain` and the joints of a tree of tips
(:class:`~urdfcal.design.collision.JointSet`) both offer on their actuated ``joints``."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from urdfcal.robot.chain import ChainJoint


class JointNames:
    """``names`` and ``n`` of the actuated ``joints`` a dataclass holds, in the
    configurations' column order."""

    joints: tuple[ChainJoint, ...]

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def n(self) -> int:
        return len(self.joints)
