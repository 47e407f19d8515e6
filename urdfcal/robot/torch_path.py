"""pytorch-kinematics' forward kinematics of an observer-to-tip chain
(:mod:`urdfcal.robot.path`), for ``urdfcal check --observer``: an FK independent of
urdfcal's own reader, through both paths from their common ancestor."""

from __future__ import annotations

import numpy as np

from urdfcal.model.spatial import invert_transforms
from urdfcal.robot.chain import Chain
from urdfcal.robot.path import PathChain
from urdfcal.robot.torch_fk import torch_chain, torch_fk


def torch_chain_fk(chain: Chain, q: np.ndarray) -> np.ndarray:
    """base_T_tip (N, 4, 4), m, of ``chain`` (an observer's: observer_T_tip, see
    :func:`torch_path_fk`) by pytorch-kinematics at joint values q (N, n), rad or m."""
    if isinstance(chain, PathChain):
        return torch_path_fk(chain, q)
    assert chain.document is not None
    return torch_fk(chain.document, chain.base, chain.tip, q)


def torch_path_fk(chain: PathChain, q: np.ndarray) -> np.ndarray:
    """observer_T_tip (N, 4, 4), m, for joint values q (N, n) in ``chain.names`` order
    (rad or m): ``inv(ancestor_T_observer) · ancestor_T_tip``, each by pytorch-kinematics."""
    assert chain.document is not None
    q = np.atleast_2d(np.asarray(q, dtype=float))
    ends = []
    for link in (chain.observer, chain.tip):
        if link == chain.ancestor:
            ends.append(np.broadcast_to(np.eye(4), (len(q), 4, 4)))
            continue
        side = torch_chain(chain.document, chain.ancestor, link)
        columns = [chain.names.index(name) for name in side.joint_names]
        ends.append(side.fk(q[:, columns]))
    return invert_transforms(ends[0]) @ ends[1]
