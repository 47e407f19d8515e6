"""A seeded true robot for an observer-to-tip chain (:mod:`urdfcal.robot.path`).

Every joint on both paths (actuated and fixed, the observer's camera mount and the tip's
target mount included) gets a translation U[±offset_mm] per axis and a rotation of up
to ``angle_deg`` about a random axis in its own ``<origin>``; joints above the common
ancestor keep theirs. The measurement frame is the observer link's (world_T_base = I).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal.model.spatial import transforms_from
from urdfcal.robot.document import parse_document
from urdfcal.robot.export import edit_urdf
from urdfcal.robot.path import PathChain, load_path
from urdfcal.simulate.truth import TrueRobot


def perturb_path(
    chain: PathChain, rng: np.random.Generator, *, offset_mm: float = 2.0, angle_deg: float = 0.5
) -> TrueRobot:
    """The true robot of ``chain``: its composite chain read from the perturbed URDF, the
    new own origins by URDF joint name, and world_T_base = I (m, rad)."""
    assert chain.document is not None
    offset, angle = offset_mm / 1000.0, np.deg2rad(angle_deg)
    origins: dict[str, np.ndarray] = {}
    for element in (e for group in chain.groups for e in group):
        rotvec = rng.normal(size=3)
        rotvec *= rng.uniform(0.2, 1.0) * angle / np.linalg.norm(rotvec)
        delta = transforms_from(
            Rotation.from_rotvec(rotvec).as_matrix(), rng.uniform(-offset, offset, 3)
        )
        origins[element.joint] = element.origin @ delta
    text = edit_urdf(chain.document.data, origins=origins)
    truth = load_path(parse_document(text, chain.path), chain.observer, chain.tip)
    return TrueRobot(truth, origins, np.eye(4))
