"""One parameter vector for a tree of chains (:mod:`urdfcal.robot.tree`), and the stacked
residuals of all tips' rows.

Chain k is the CPC chain ``B · Q1 V1 ··· Qm Vm⁽ᵏ⁾ ··· Qn Vn⁽ᵏ⁾`` (:mod:`urdfcal.model.cpc`):
the base B and the trunk links V1 … V(m−1) are the same transforms in every chain (one set
of signs), Vm⁽ᵏ⁾ (trunk joint frame m after its motion → branch k's first joint frame) and
what follows are branch k's own. Parameters (:mod:`urdfcal.identify.parameters`): the
base's six and each trunk link's once; per branch, its links as in a single chain, except
that Vm⁽ᵏ⁾ of every branch after the first is free in all six directions. The motions of
trunk joint frame m that commute with Qm move all branches together (a gauge that the
first branch's Vm and the trunk take); their difference between branches (how one arm is
mounted relative to the other) is measured. Without a trunk, every branch has its own
base (six parameters). Residuals and Jacobians are :func:`urdfcal.identify.jacobian
.evaluate`'s, per chain, stacked noise group by noise group (one instrument: the same
stds for every tip).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from urdfcal.identify.jacobian import evaluate
from urdfcal.identify.observations import Observations
from urdfcal.identify.parameters import (
    Block,
    Layout,
    blocks_for,
    fixed_tip_origin,
    target_basis,
)
from urdfcal.identify.prior import Prior
from urdfcal.identify.tree_free import check_names, edit_blocks, known_names
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.tree import Tree

#: Shared transforms of the chains' nominal models may differ by this much (round-off of
#: the sign flips) before they are made the same.
SHARED_TOLERANCE = 1e-12


def tree_models(tree: Tree, world_T_base: np.ndarray | None = None) -> list[CpcModel]:
    """The nominal CPC model of every chain (world = ``world_T_base`` · base link), with
    the trunk joints' signs of the first chain, so that B and the trunk links are the same
    arrays in every model."""
    models = [CpcModel.from_chain(chain, world_T_base) for chain in tree.chains]
    m, first = tree.trunk, models[0]
    out = [first]
    for model in models[1:]:
        signs = model.signs.copy()
        signs[:m] = first.signs[:m]
        model = model.with_signs(signs)
        if not m:
            out.append(model)
            continue
        shared = np.concatenate([model.world_T_joint1[None], model.links[: m - 1]])
        expected = np.concatenate([first.world_T_joint1[None], first.links[: m - 1]])
        if np.max(np.abs(shared - expected)) > SHARED_TOLERANCE:
            raise RuntimeError("internal error: the chains disagree on their shared joints")
        links = model.links.copy()
        links[: m - 1] = first.links[: m - 1]
        out.append(replace(model, world_T_joint1=first.world_T_joint1, links=links))
    return out


def tree_blocks(
    tree: Tree,
    model: CpcModel,
    k: int,
    pose: bool,
    free: frozenset[str] = frozenset(),
    fix: frozenset[str] = frozenset(),
) -> tuple[Block, ...]:
    """Chain k's parameter blocks, named once over the tree: the base and trunk links
    keep their single-chain names; branch k's mount Vm (named ``<trunk joint m>@<tip>``)
    is free in all six directions after the first branch; without a trunk the base is
    ``base@<tip>``. ``free``/``fix``: tree names freed or held (:mod:`~urdfcal.identify
    .tree_free`)."""
    m, tip = tree.trunk, tree.tips[k]
    out = []
    for block in blocks_for(model, pose, "all"):
        if m == 0 and block.link < 0:
            block = replace(block, name=f"base@{tip}")
        elif m and block.link == m - 1:
            directions = block.directions if k == 0 else tuple(range(6))
            block = replace(block, name=f"{block.name}@{tip}", directions=directions)
        out.append(block)
    if free or fix:
        return edit_blocks(tuple(out), model, pose, m, tip, free, fix)
    return tuple(out)


def _chain_layout(
    model: CpcModel, blocks: tuple[Block, ...], pose: bool, targets: np.ndarray | None
) -> Layout:
    """A single chain's Layout: full poses, the plain tip position (free, less the last
    joint's gauge moves, unless it must stay on the last revolute axis), or the targets
    ``targets`` (K, 3; tip frame, m) free less those gauge moves."""
    if pose:
        return Layout(model, blocks, None, None)
    if targets is not None:
        return Layout(model, blocks, targets, target_basis(model, targets, True))
    local = np.zeros((1, 3))
    basis = np.zeros((3, 0)) if fixed_tip_origin(model) else target_basis(model, local, True)
    return Layout(model, blocks, local, basis)


@dataclass(frozen=True)
class TreeLayout:
    """The tree's parameter vector θ: chain k's own parameter vector is ``θ[columns[k]]``
    (its :class:`Layout`'s order); ``names`` (P,) name θ's entries, ``tips`` the chains;
    ``plain``: the points are the plain tip positions (moved into Vn by :meth:`models`)."""

    tips: tuple[str, ...]
    layouts: tuple[Layout, ...]
    columns: tuple[np.ndarray, ...]
    names: tuple[str, ...]
    plain: bool = False

    @property
    def size(self) -> int:
        return len(self.names)

    @classmethod
    def of(
        cls,
        tree: Tree,
        models: list[CpcModel],
        pose: bool,
        free: frozenset[str] = frozenset(),
        fix: frozenset[str] = frozenset(),
        targets: list[np.ndarray | None] | None = None,
    ) -> TreeLayout:
        """The layout around ``models`` (:func:`tree_models`, possibly registered) for
        full poses (``pose``), plain tip positions or each tip's ``targets`` (K_k, 3), with
        the ``free`` names freed and the ``fix`` names held nominal (an unknown name:
        IdentificationError)."""
        targets = targets or [None] * len(models)
        if free or fix:
            known = set()
            for k, model in enumerate(models):
                blocks = tree_blocks(tree, model, k, pose)
                known |= known_names(blocks, model, pose, tree.trunk, tree.tips[k])
            check_names(known, free, fix)
        names: list[str] = []
        layouts, columns = [], []
        for k, model in enumerate(models):
            blocks = tree_blocks(tree, model, k, pose, free, fix)
            layout = _chain_layout(model, blocks, pose, targets[k])
            own = [name for block in blocks for name in block.names]
            own += [f"{tree.tips[k]}.free_{i + 1}" for i in range(layout.n_target_moves)]
            for name in own:
                if name not in names:
                    names.append(name)
            layouts.append(layout)
            columns.append(np.array([names.index(name) for name in own], dtype=int))
        plain = not pose and targets[0] is None
        return cls(tree.tips, tuple(layouts), tuple(columns), tuple(names), plain)

    def prior_root(self, prior: Prior) -> np.ndarray:
        """(P,) 1/std of the prior on each parameter (0: none; the bases, the tip points)."""
        root = np.zeros(self.size)
        for layout, cols in zip(self.layouts, self.columns, strict=True):
            precision = prior.precisions(layout.blocks, layout.model)
            root[cols[: layout.n_xi]] = np.sqrt(precision)
        return root

    def targets(self, theta: np.ndarray) -> list[np.ndarray | None]:
        """Every tip's targets (K_k, 3; tip frame, m) at θ, None without targets."""
        out = []
        for layout, cols in zip(self.layouts, self.columns, strict=True):
            plain = layout.targets is None or self.plain
            out.append(None if plain else layout.apply(theta[cols])[1])
        return out

    def models(self, theta: np.ndarray) -> list[CpcModel]:
        """Every chain's model at θ, a plain tip point moved into its tool link Vn."""
        out = []
        for layout, cols in zip(self.layouts, self.columns, strict=True):
            model, targets = layout.apply(theta[cols])
            if targets is not None and layout.n_target_moves and self.plain:
                links = model.links.copy()
                links[-1][:3, 3] += links[-1][:3, :3] @ targets[0]
                model = replace(model, links=links)
            out.append(model)
        return out

    def evaluate(
        self,
        observations: list[Observations],
        theta: np.ndarray,
        sigma: np.ndarray,
        jacobian: bool = True,
    ):
        """Normalised residuals z (m,) of all chains' rows at θ, noise group by noise group
        (each group: chain by chain, as :func:`evaluate` orders it), and their Jacobian
        (m, P) if asked."""
        parts = [
            evaluate(layout, obs, theta[cols], sigma, jacobian=jacobian)
            for layout, obs, cols in zip(self.layouts, observations, self.columns, strict=True)
        ]
        order = self.residual_order(observations)
        z = np.concatenate([p[0] if jacobian else p for p in parts])[order]
        if not jacobian:
            return z
        J = np.zeros((len(z), self.size))
        start = 0
        for (_, Jk), cols in zip(parts, self.columns, strict=True):
            J[start : start + len(Jk), cols] = Jk
            start += len(Jk)
        return z, J[order]

    def residual_order(self, observations: list[Observations]) -> np.ndarray:
        """The permutation from chain-by-chain residuals to group-by-group."""
        offsets = np.cumsum([0] + [obs.n_residuals for obs in observations])
        order = []
        for g in range(len(observations[0].groups())):
            for obs, offset in zip(observations, offsets, strict=False):
                part = obs.groups()[g]
                order.append(np.arange(part.start, part.stop) + offset)
        return np.concatenate(order)

    def groups(self, observations: list[Observations]) -> list[slice]:
        """The residual slices of the noise groups in :meth:`evaluate`'s order."""
        out, start = [], 0
        for g in range(len(observations[0].groups())):
            size = sum(obs.groups()[g].stop - obs.groups()[g].start for obs in observations)
            out.append(slice(start, start + size))
            start += size
        return out
