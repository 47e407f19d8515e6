"""Views to take for a pixel fit (``urdfcal plan --kind pixels``): configurations where the
whole board is in view, in the depth range and not too oblique
(:class:`urdfcal.simulate.pixels.BoardView`), chosen D-optimally among random candidates
for the pixel fit's parameters (the complete kinematic set with the mount and board pose,
and the intrinsics unless they are given).

The frames come from a previous pixel fit or a rough measurement: the mount (tip_T_camera
or tip_T_board) and the fixed frame (base_T_board or base_T_camera), m, in the URDF's tip
and base links.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from urdfcal.design.sizes import check_plan_size
from urdfcal.errors import IdentificationError
from urdfcal.identify.parameters import Layout, blocks_for
from urdfcal.identify.pixel_residuals import Corners, PixelLayout, evaluate
from urdfcal.model.board import Board
from urdfcal.model.cpc import CpcModel
from urdfcal.model.pinhole import CameraIntrinsics
from urdfcal.model.spatial import invert_transforms
from urdfcal.simulate.pixels import BoardView, camera_T_board_of, good_configurations

#: Regularisation of the information matrix (a fraction of its mean diagonal) while the
#: greedy selection has fewer views than parameters.
RIDGE = 1e-9


@dataclass(frozen=True)
class ViewPlan:
    """Chosen views: ``q`` (N, n) rad or m, ``log_det`` of their information (unit pixel
    noise, column-scaled), ``random_log_det`` of as many random good views, ``parameters``
    (count) and ``candidates`` (count)."""

    q: np.ndarray
    log_det: float
    random_log_det: float
    parameters: int
    candidates: int


def pixel_model(template: CpcModel, mount: np.ndarray, fixed: np.ndarray) -> CpcModel:
    """The world_T_measured model of :mod:`urdfcal.identify.pixel_residuals` from the URDF's
    model (base-link world) and the frames (see the module docstring)."""
    model = replace(
        template,
        world_T_joint1=invert_transforms(fixed) @ template.world_T_joint1,
        tip_on_last_joint=False,
    )
    links = model.links.copy()
    links[-1] = links[-1] @ mount
    return replace(model, links=links)


def _informations(layout: PixelLayout, q: np.ndarray, board: Board, camera_on: str):
    """(M, P, P): JᵀJ of each view's corners (unit pixel noise)."""
    M, K = len(q), len(board.ids)
    corners = Corners(
        q, np.repeat(np.arange(M), K), np.zeros((M * K, 2)), np.tile(board.points, (M, 1))
    )
    _, J = evaluate(layout, corners, np.zeros(layout.size), camera_on)
    per_view = J.reshape(2, M, K, -1).transpose(1, 0, 2, 3).reshape(M, 2 * K, -1)
    return np.einsum("mrp,mrq->mpq", per_view, per_view)


def _greedy(information: np.ndarray, count: int) -> list[int]:
    """Indices of ``count`` views chosen one by one, each maximising log det of the sum."""
    scale = np.sqrt(np.einsum("mpp->p", information)) + 1e-300
    information = information / scale[:, None] / scale[None, :]
    total = RIDGE * np.eye(information.shape[1]) * np.mean(np.einsum("mpp->mp", information))
    chosen: list[int] = []
    free = np.ones(len(information), dtype=bool)
    for _ in range(count):
        _, log_det = np.linalg.slogdet(total + information)
        log_det[~free] = -np.inf
        best = int(np.argmax(log_det))
        chosen.append(best)
        free[best] = False
        total = total + information[best]
    return chosen


def _log_det(information: np.ndarray, rows) -> float:
    scale = np.sqrt(np.einsum("mpp->p", information)) + 1e-300
    total = information[rows].sum(axis=0) / scale[:, None] / scale[None, :]
    sign, value = np.linalg.slogdet(total)
    return float(value) if sign > 0 else float("-inf")


def plan_views(
    template: CpcModel,
    draw,
    count: int,
    *,
    board: Board,
    intrinsics: CameraIntrinsics,
    mount: np.ndarray,
    fixed: np.ndarray,
    camera_on: str,
    view: BoardView,
    candidates: int,
    fit_intrinsics: bool,
    rng: np.random.Generator,
) -> ViewPlan:
    """``count`` D-optimal views among ``candidates`` good ones drawn by ``draw(k)``."""
    check_plan_size(count, candidates)
    model = pixel_model(template, mount, fixed)
    nominal_fk = template.fk

    def poses(q: np.ndarray) -> np.ndarray:
        return camera_T_board_of(nominal_fk(q), mount, fixed, camera_on)

    pool = good_configurations(draw, poses, candidates, board, intrinsics, view)
    free = tuple(range(9)) if fit_intrinsics else ()
    layout = PixelLayout(
        Layout(model, blocks_for(model, True), None, None), intrinsics.values, free
    )
    information = _informations(layout, pool, board, camera_on)
    if count * 2 * len(board.ids) < layout.size:
        raise IdentificationError(
            f"{count} views of {len(board.ids)} corners cannot determine {layout.size} parameters"
        )
    chosen = _greedy(information, count)
    log_det = _log_det(information, chosen)
    if not np.isfinite(log_det):
        raise IdentificationError(
            "no choice of views determines every parameter: widen the view or ask for more"
        )
    random_rows = rng.choice(len(pool), size=count, replace=False)
    return ViewPlan(
        pool[chosen], log_det, _log_det(information, random_rows), layout.size, len(pool)
    )
