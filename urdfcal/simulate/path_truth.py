"""A seeded true robot for an observer-to-tip chain (:mod:`urdfcal.robot.path`).

Every joint on both paths (actuated and fixed, the observer's camera mount and the tip's
target mount included) gets a translation U[±offset_mm] per axis and a rotation of up
to ``angle_deg`` about a random axis in its own ``<origin>``; joints above the common
ancestor keep theirs. The measurement frame is the observer link's (world_T_base = I).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from urdfcal import __version__
from urdfcal.data.measurements import Measurements
from urdfcal.model.spatial import transforms_from
from urdfcal.robot.chain import Chain
from urdfcal.robot.document import parse_document
from urdfcal.robot.export import edit_urdf
from urdfcal.robot.path import PathChain, load_path
from urdfcal.simulate.camera import View, add_camera_noise, configurations_in_view
from urdfcal.simulate.truth import TrueRobot, perturb_robot, random_configs


def perturb_chain(
    chain: Chain, rng: np.random.Generator, *, offset_mm: float = 2.0, angle_deg: float = 0.5
) -> TrueRobot:
    """:func:`perturb_path` for an observer's chain, else
    :func:`~urdfcal.simulate.truth.perturb_robot`."""
    if isinstance(chain, PathChain):
        return perturb_path(chain, rng, offset_mm=offset_mm, angle_deg=angle_deg)
    return perturb_robot(chain, rng, offset_mm=offset_mm, angle_deg=angle_deg)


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


def observer_camera(
    truth: TrueRobot, rng: np.random.Generator, options: Any, source: str
) -> tuple[Measurements, tuple[str, ...]]:
    """:func:`observer_camera_rows` of ``urdfcal simulate --kind camera --observer``:
    ``options`` a checked :class:`urdfcal.SimulateOptions` (its view, counts, margin and
    noise), ``source`` the URDF's path (the CSV's first comment)."""
    o = options
    sigma_mm = o.noise_mm if isinstance(o.noise_mm, tuple) else (o.noise_mm,) * 3
    data, comments = observer_camera_rows(
        truth,
        rng,
        view=View(fov_deg=o.fov_deg, near_m=o.near_m, far_m=o.far_m),
        counts=(o.random or 42, o.test),
        margin=o.margin,
        sigma_mm=sigma_mm,
        sigma_deg=o.noise_deg,
    )
    head = f"urdfcal {__version__} simulate {Path(source).name}, seed {o.seed}"
    return data, (head, *comments)


def observer_camera_rows(
    truth: TrueRobot,
    rng: np.random.Generator,
    *,
    view: View,
    counts: tuple[int, int],
    margin: float,
    sigma_mm: tuple[float, float, float],
    sigma_deg: float,
) -> tuple[Measurements, list[str]]:
    """Rows of a camera that is the observer link (its optical axis +z) seeing the tip
    link's frame (a target facing it): random configurations within the joint limits where
    the target is in ``view``, ``counts`` (train, test) of them; ``observer_T_tip`` (m)
    with Gaussian noise in the camera frame (``sigma_mm`` per axis x, y, z, ``sigma_deg``).
    Returns the data and the CSV's comment lines."""
    chain = truth.chain
    assert isinstance(chain, PathChain)
    q = configurations_in_view(
        lambda k: random_configs(chain, k, rng, margin), chain.fk, sum(counts), view
    )
    noisy = add_camera_noise(chain.fk(q), rng, sigma_mm, sigma_deg)
    split = np.array(["train"] * counts[0] + ["test"] * counts[1])
    data = Measurements.of_rows(chain.joints, q, poses=noisy, split=split)
    comments = [
        f"the observer {chain.observer} is a camera seeing {chain.tip} (rows observer_T_tip); "
        f"{counts[0]} random poses in view, {counts[1]} test poses",
        view.comment(),
        "noise: Gaussian in the camera frame, std x, y, z "
        + ", ".join(f"{v:g}" for v in sigma_mm)
        + f" mm, {sigma_deg:g} deg per rotation component (fit --sigma-mm "
        + ",".join(f"{v:g}" for v in sigma_mm)
        + ")",
    ]
    return data, comments
