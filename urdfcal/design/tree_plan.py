"""``plan`` for several tips: D-optimal rows over a tree of chains
(:mod:`urdfcal.identify.tree_layout`), each row measuring one tip.

The candidates are random configurations of every tip's chain (``candidates`` per tip,
inside the joint limits less ``margin``); each candidate's block is its weighted
Jacobian rows (full poses or the plain tip position) in the tree's parameters at the
nominal tree (on an observer tree with three position stds, each row of x, y and z of
the observer frame over its own, as the fit weights them).
:func:`urdfcal.design.d_optimal.select_d_optimal` picks ``count`` of them
over all tips at once, so the D-optimal choice splits the rows between the tips. The
predicted accuracy per tip is :func:`urdfcal.design.prediction.accuracy_from` of the
parameter covariance (JᵀJ)⁻¹ of the chosen rows, at ACCURACY_POSES random configurations
of that tip's chain. For an observer tree with a field of view (``plan --observer
--fov-deg --range-m``), the candidates and those configurations are aimed and in view
(:mod:`urdfcal.design.aim`). With a collision model (``plan --avoid-collisions``) every
candidate is a configuration of the whole tree, free of collisions
(:mod:`urdfcal.design.tree_collision`), and the rows carry every joint. Lengths in m
(reported in mm), angles in rad.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from urdfcal.data.measurements import Measurements
from urdfcal.data.tree_data import TIP_COLUMN
from urdfcal.design.aim import observer_sampler
from urdfcal.design.d_optimal import information_log_det, select_d_optimal
from urdfcal.design.free_poses import Sampler, free_configs
from urdfcal.design.prediction import ACCURACY_POSES, Accuracy, accuracy_from
from urdfcal.design.sizes import check_plan_size
from urdfcal.design.view import FieldOfView, observer_view
from urdfcal.errors import IdentificationError
from urdfcal.identify.identifiability import analyse_jacobian
from urdfcal.identify.jacobian import evaluate
from urdfcal.identify.noise import checked_sigma_mm
from urdfcal.identify.observations import Observations
from urdfcal.identify.tree_layout import TreeLayout, tree_models
from urdfcal.robot.observer_tree import ObserverTree
from urdfcal.robot.path import PathChain
from urdfcal.robot.tree import Tree

if TYPE_CHECKING:
    from urdfcal.design.collision import CollisionModel


@dataclass(frozen=True)
class TreePlan:
    """The planned rows: ``q`` (count, joints) over :attr:`Tree.joints` (NaN for the other
    branches' own joints, unless checked for collisions: then every joint is given),
    ``tip`` (count,) the tip each row measures, the predicted ``accuracy`` per tip link, the
    chosen rows' ``log_det`` of JᵀJ (weighted), the ``collision`` model the rows were
    checked with (None: not checked) and per tip a note on its candidates (``notes``)."""

    tree: Tree
    q: np.ndarray
    tip: np.ndarray
    accuracy: dict[str, Accuracy]
    log_det: float
    collision: CollisionModel | None = None
    notes: tuple[str, ...] = ()

    def csv_text(self, comments: tuple[str, ...] = ()) -> str:
        """The configurations CSV (rad, m): ``#`` comments, a header of every joint of the
        tree and ``tip``, one row per planned row, the other branches' joints empty (as
        :func:`urdfcal.data.tree_data.read_tree_measurements` reads them once measured)."""
        out = io.StringIO()
        out.writelines(f"# {line}\n" for line in comments)
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow([*self.tree.joint_names, TIP_COLUMN])
        for row, k in zip(self.q.tolist(), self.tip, strict=True):
            cells = ["" if math.isnan(v) else repr(v) for v in row]
            writer.writerow([*cells, self.tree.tips[k]])
        return out.getvalue()


def _blocks(
    tree: Tree, layout: TreeLayout, models, k: int, q: np.ndarray, pose: bool, sigma
) -> np.ndarray:
    """(N, r, P): the weighted Jacobian rows of tip k at configurations ``q`` (N, n_k) in
    the tree's parameters, row by row (r = 6 for poses, 3 for tip positions): x, y, z
    (then the orientation), each over its std of ``sigma`` (:func:`_sigma`)."""
    T, joints = models[k].fk(q), tree.chains[k].joints
    if pose:
        data = Measurements.of_rows(joints, q, poses=T)
    else:
        data = Measurements.of_rows(joints, q, points=T[:, None, :3, 3])
    obs = replace(Observations.from_data(data), axes=len(sigma) > 2)  # a std per axis
    cols = layout.columns[k]
    _, Jk = evaluate(layout.layouts[k], obs, np.zeros(len(cols)), sigma)
    J = np.zeros((len(Jk), layout.size))
    J[:, cols] = Jk
    order = np.argsort(obs.residual_rows(), kind="stable")
    return J[order].reshape(len(q), -1, layout.size)


def _sigma(
    tree: Tree, sigma_mm: float | tuple[float, float, float], sigma_deg: float, pose: bool
) -> tuple[np.ndarray, np.ndarray]:
    """The stds :func:`_blocks` weights by (m, rad): one position std, or on an observer
    tree three (x, y, z of the observer frame), then the orientation's (full poses); and
    the position std of each axis (3,), m. NoiseStdError (a MeasurementError) for stds
    that are not positive (:func:`~urdfcal.identify.noise.checked_stds`), or three on a
    world tree."""
    checked = checked_sigma_mm(
        sigma_mm, isinstance(tree, ObserverTree), sigma_deg if pose else None
    )
    position = np.atleast_1d(np.asarray(checked, dtype=float)) / 1000.0
    sigma = np.concatenate([position, [np.deg2rad(sigma_deg)] if pose else []])
    return sigma, np.broadcast_to(position, 3)


def _sampler(
    tree: Tree, k: int, view: FieldOfView | None, collision: CollisionModel | None
) -> Sampler | None:
    """How tip k's candidates are drawn: whole-tree configurations free of ``collision``
    (and in ``view``), else chain k's aimed and in ``view``, or uniformly (None)."""
    if collision is not None:
        from urdfcal.design.tree_collision import tree_sampler

        return tree_sampler(tree, k, collision, view)
    if view is None:
        return None
    chain = tree.chains[k]
    assert isinstance(chain, PathChain)  # observer_view refuses any other
    return observer_sampler(chain, view)


def _configs(
    tree: Tree,
    k: int,
    count: int,
    rng: np.random.Generator,
    margin: float,
    sampler: Sampler | None,
    whole: bool,
) -> tuple[np.ndarray, int]:
    """``count`` configurations (count, joints) over :attr:`Tree.joints` for tip k, and how
    many were drawn: drawn whole (``whole``, a collision check) or chain k's with the other
    branches' joints NaN."""
    q, drawn = free_configs(tree.chains[k], count, rng, margin, sampler)
    if whole:
        return q, drawn
    out = np.full((count, len(tree.joints)), np.nan)
    out[:, tree.columns(k)] = q
    return out, drawn


def plan_tree(
    tree: Tree,
    count: int,
    rng: np.random.Generator,
    *,
    candidates: int = 1000,
    margin: float = 0.05,
    pose: bool = True,
    sigma_mm: float | tuple[float, float, float] = 0.1,
    sigma_deg: float = 0.05,
    fov_deg: tuple[float, float] | None = None,
    range_m: tuple[float, float] | None = None,
    facing_deg: float = 60.0,
    collision: CollisionModel | None = None,
) -> TreePlan:
    """``count`` rows chosen D-optimally from ``candidates`` random configurations per tip
    (see the module docstring), with each tip's predicted accuracy after a fit from them
    (noise stds ``sigma_mm`` per position coordinate, ``sigma_deg`` per orientation
    component for full poses; on an observer tree ``sigma_mm`` may be three stds, of x, y
    and z of the observer frame, which weight the rows and the prediction axis by axis as
    the fit's noise groups do). Raises NoiseStdError (a MeasurementError) for stds that are
    not positive, or three on a world tree; raises IdentificationError when ``count`` rows cannot
    determine the tree's parameters. ``fov_deg`` (H, V), ``range_m`` (min, max) and
    ``facing_deg`` (an observer tree, ``plan --observer --fov-deg --range-m``): every
    candidate, and every configuration the accuracy is predicted at, has its observer
    aimed at its tip and the tip in that view about the observer's +z
    (:func:`urdfcal.design.aim.observer_sampler`); IdentificationError when under 1 % of
    them are. ``collision`` (a model moved by every joint of the tree,
    :func:`urdfcal.design.tree_collision.load_tree_collision_model`): the candidates and
    those configurations are whole-tree configurations it finds free, and every row gives
    every joint."""
    tips = len(tree.chains)
    check_plan_size(count, candidates * tips)
    if count > candidates * tips:
        raise IdentificationError(
            f"{count} rows cannot be chosen from {candidates} candidates per tip ({tips} "
            f"tips): give at least {-(-count // tips)} candidates"
        )
    models = tree_models(tree)
    layout = TreeLayout.of(tree, models, pose)
    sigma, position = _sigma(tree, sigma_mm, sigma_deg, pose)
    view = observer_view(tree.chains[0], fov_deg, range_m, facing_deg)
    whole = collision is not None
    samplers = [_sampler(tree, k, view, collision) for k in range(len(tree.chains))]
    drawn = [_configs(tree, k, candidates, rng, margin, s, whole) for k, s in enumerate(samplers)]
    pools = [q[:, tree.columns(k)] for k, (q, _) in enumerate(drawn)]
    blocks = np.concatenate(
        [_blocks(tree, layout, models, k, pool, pose, sigma) for k, pool in enumerate(pools)]
    )
    chosen = np.array(select_d_optimal(blocks, count).indices)
    J = blocks[chosen].reshape(-1, layout.size)
    ident = analyse_jacobian(J)
    if ident.rank < layout.size:
        raise IdentificationError(
            f"{count} rows leave {layout.size - ident.rank} of the tree's {layout.size} "
            "parameters' combinations undetermined: plan more rows"
        )
    covariance = ident.whitened @ ident.whitened.T
    tip = chosen // candidates
    q = np.empty((count, len(tree.joints)))
    for k, (pool, _) in enumerate(drawn):
        q[tip == k] = pool[chosen[tip == k] % candidates]
    accuracy = {}
    for k, name in enumerate(tree.tips):
        q_test = _configs(tree, k, ACCURACY_POSES, rng, margin, samplers[k], whole)[0]
        G = _blocks(tree, layout, models, k, q_test[:, tree.columns(k)], pose, sigma)
        accuracy[name] = accuracy_from(
            G[:, :3] * position[:, None], covariance, sigma_mm, sigma_deg if pose else None
        )
    notes = tuple(
        f"{name}: {s.note(candidates, n)}"
        for name, s, (_, n) in zip(tree.tips, samplers, drawn, strict=True)
        if whole and s is not None
    )
    return TreePlan(tree, q, tip, accuracy, information_log_det(J), collision, notes)
