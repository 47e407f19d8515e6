"""``simulate`` for several tips (``--tip A --tip B``).

:func:`simulate_tree` measures a seeded true tree (:mod:`urdfcal.simulate.tree_truth`):
random configurations of all joints, the rows split between the tips in turn, the tracker
noise of ``simulate`` (U[±θ] on the Z-Y-Z Euler angles, U[±τ] per position coordinate).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from urdfcal import __version__
from urdfcal.data.measurements import Measurements
from urdfcal.data.tree_data import TIP_COLUMN, TreeData
from urdfcal.data.writer import write_measurements
from urdfcal.output import StrPath
from urdfcal.robot.document import parse_document
from urdfcal.robot.observer_tree import ObserverTree
from urdfcal.robot.tree import Tree
from urdfcal.simulate.tree_truth import TrueTree, perturb_tree, tree_configs
from urdfcal.simulate.truth import add_point_noise, add_pose_noise


@dataclass(frozen=True)
class TreeSimulation:
    """Simulated rows of every tip (``measured``), the truth and the CSV's comments."""

    tree: Tree
    truth: TrueTree
    measured: TreeData
    comments: tuple[str, ...]

    def csv_text(
        self, name: StrPath = "<simulated>", *, angle_unit: str = "rad", length_unit: str = "m"
    ) -> str:
        """The measurements CSV: every joint's column, the measurement, split, tip (revolute
        joints in ``angle_unit``, prismatic joints and positions in ``length_unit``)."""
        tips = np.asarray(self.tree.tips, dtype=object)[self.measured.tip].astype(str)
        comments = list(self.comments)
        if (angle_unit, length_unit) != ("rad", "m"):
            comments.append(
                f"units: revolute joints in {angle_unit}, prismatic joints and positions in "
                f"{length_unit} (fit --angle-unit {angle_unit} --length-unit {length_unit})"
            )
        return write_measurements(
            name,
            self.measured.data,
            comments=comments,
            angle_unit=angle_unit,
            length_unit=length_unit,
            extra_columns={TIP_COLUMN: tips},
        )

    def true_urdf(self) -> bytes:
        """The true robot's URDF: the input's bytes with the true joint origins."""
        return self.truth.text


def simulate_tree(
    tree: Tree,
    *,
    rows: int = 60,
    test: int = 32,
    seed: int = 0,
    noise_mm: float = 0.1,
    noise_deg: float = 0.05,
    position_only: bool = False,
    offset_mm: float = 2.0,
    tilt_deg: float = 0.5,
    margin: float = 0.05,
) -> TreeSimulation:
    """``rows`` train and ``test`` test rows of random configurations, split between the
    tips in turn, of a true tree drawn with ``seed`` (offsets U[±offset_mm], tilts up to
    ``tilt_deg``) inside the joint limits less ``margin`` (a fraction of each range), with
    the tracker's noise; full poses unless ``position_only``."""
    rng = np.random.default_rng(seed)
    truth = perturb_tree(tree, rng, offset_mm=offset_mm, angle_deg=tilt_deg)
    q, tip = tree_configs(tree, rows + test, rng, margin)
    poses = np.zeros((len(q), 4, 4))
    for k in range(len(tree.tips)):
        poses[tip == k] = truth.world_T_tip(k, q[tip == k][:, tree.columns(k)])
    split = np.array(["train"] * rows + ["test"] * test)
    if position_only:
        points = add_point_noise(poses[:, None, :3, 3], rng, noise_mm)
        data = Measurements.of_rows(tree.joints, q, points=points, split=split)
    else:
        data = Measurements.of_rows(
            tree.joints, q, poses=add_pose_noise(poses, rng, noise_deg, noise_mm), split=split
        )
    comments = (
        f"urdfcal {__version__} simulate {Path(tree.document.path).name} (tips "
        f"{', '.join(tree.tips)} {_where(tree)}), seed {seed}: {rows} random poses split "
        f"between the tips, {test} test poses",
        f"noise: U[±{noise_deg}] deg on Z-Y-Z Euler angles, U[±{noise_mm}] mm per axis",
        "true world_T_base (row-major): "
        + " ".join(repr(float(v)) for v in truth.world_T_base.reshape(-1)),
    )
    return TreeSimulation(tree, truth, TreeData(data, tip), comments)


def reload_tree(text: bytes, tree: Tree) -> Tree:
    """The same tips in other URDF bytes (e.g. a calibrated or true URDF)."""
    return tree.reread(parse_document(text, tree.document.path))


def _where(tree: Tree) -> str:
    """Where the tips are measured from, in the CSV's first comment."""
    if isinstance(tree, ObserverTree):
        return f"seen by {tree.observer}, rows in its frame"
    return f"below {tree.base}"
