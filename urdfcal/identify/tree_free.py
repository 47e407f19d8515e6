"""``--free`` and ``--fix`` for a tree of tips: link parameters freed beyond or taken from
the complete minimal set (:func:`urdfcal.identify.tree_layout.tree_blocks`), by their tree
names (the report's: ``<joint>.<direction>``, ``<trunk joint m>@<tip>.<direction>`` for a
branch's mount). The candidates are each chain's single-chain candidates
(:func:`urdfcal.identify.parameters.candidate_names`) under their tree names; the bases
are always free, as for one chain.
"""

from __future__ import annotations

import difflib

from urdfcal.errors import IdentificationError
from urdfcal.identify.parameters import DIRECTIONS, Block, candidate_names
from urdfcal.model.cpc import CpcModel


def block_name(joint: str, link: int, trunk: int, tip: str) -> str:
    """The tree name of chain link ``link``'s block (joint ``joint``): a branch's mount
    (the trunk's last link) is ``<joint>@<tip>``."""
    return f"{joint}@{tip}" if trunk and link == trunk - 1 else joint


def candidates(model: CpcModel, pose: bool, trunk: int, tip: str) -> dict[int, set[int]]:
    """The directions (twist indices) a chain's link i may free, by link: the single
    chain's candidates, and every direction of a mount (a branch after the first frees all
    six)."""
    index = {name: i for i, name in enumerate(model.joint_names)}
    out: dict[int, set[int]] = {}
    for name in candidate_names(model, pose):
        joint, direction = name.rsplit(".", 1)
        out.setdefault(index[joint], set()).add(DIRECTIONS.index(direction))
    if trunk:
        out.setdefault(trunk - 1, set()).update(range(6))
    return out


def edit_blocks(
    blocks: tuple[Block, ...],
    model: CpcModel,
    pose: bool,
    trunk: int,
    tip: str,
    free: frozenset[str],
    fix: frozenset[str],
) -> tuple[Block, ...]:
    """``blocks`` (tree-named; the base first) with the ``free`` names added (when chain
    candidates) and the ``fix`` names taken away, in chain order."""
    minimal = {b.link: set(b.directions) for b in blocks if b.link >= 0}
    out = [b for b in blocks if b.link < 0]
    allowed = candidates(model, pose, trunk, tip)
    for i, joint in enumerate(model.joint_names):
        name = block_name(joint, i, trunk, tip)
        dirs = set(minimal.get(i, set()))
        dirs |= {d for d in allowed.get(i, ()) if f"{name}.{DIRECTIONS[d]}" in free}
        dirs -= {d for d in range(6) if f"{name}.{DIRECTIONS[d]}" in fix}
        if dirs:
            out.append(Block(name, i, tuple(sorted(dirs))))
    return tuple(out)


def check_names(known: set[str], free: frozenset[str], fix: frozenset[str]) -> None:
    """Raise IdentificationError on a ``--free``/``--fix`` name that no chain of the tree
    has (``known``: the candidates and the minimal set's names, the bases left out)."""
    for name in sorted(free | fix):
        if name not in known:
            close = difflib.get_close_matches(name, sorted(known), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise IdentificationError(
                f"unknown parameter '{name}' for --free/--fix with several --tip{hint}; names "
                "are those of the report's tips.<tip>.parameters, without the unit"
            )


def known_names(blocks: tuple[Block, ...], model: CpcModel, pose: bool, trunk: int, tip: str):
    """The names a chain lets --free/--fix take: its candidates' and its minimal blocks'
    (the base's left out), under their tree names."""
    out = {n for b in blocks if b.link >= 0 for n in b.names}
    for i, dirs in candidates(model, pose, trunk, tip).items():
        name = block_name(model.joint_names[i], i, trunk, tip)
        out |= {f"{name}.{DIRECTIONS[d]}" for d in dirs}
    return out
