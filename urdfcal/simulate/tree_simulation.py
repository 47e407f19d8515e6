"""``simulate`` for several tips (``--tip A --tip B``).

:func:`simulate_tree` measures a seeded true tree (:mod:`urdfcal.simulate.tree_truth`):
random configurations of all joints, the rows split between the tips in turn, the tracker
noise of ``simulate`` (U[±θ] on the Z-Y-Z Euler angles, U[±τ] per position coordinate).
With an observer (a camera) every row of tip k is a configuration in which the observer
sees tip k, as ``simulate --kind camera --observer`` draws them for one tip
(:class:`urdfcal.simulate.camera.View`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from urdfcal import __version__
from urdfcal.data.measurements import Measurements
from urdfcal.data.tree_data import TIP_COLUMN, TreeData
from urdfcal.data.writer import write_measurements
from urdfcal.errors import MeasurementError
from urdfcal.output import StrPath
from urdfcal.robot.document import parse_document
from urdfcal.robot.observer_tree import ObserverTree
from urdfcal.robot.tree import Tree
from urdfcal.simulate.camera import View
from urdfcal.simulate.tree_truth import TrueTree, perturb_tree, tree_configs, tree_configs_in_view
from urdfcal.simulate.truth import add_point_noise, add_pose_noise, check_count


@dataclass(frozen=True)
class TreeSimulation:
    """Simulated rows of every tip (``measured``), the truth and the CSV's comments."""

    tree: Tree
    truth: TrueTree
    measured: TreeData
    comments: tuple[str, ...]
    view: View | None = None

    def summary(self) -> str:
        """What was simulated, in a few words (``simulate`` prints it)."""
        train = int(np.count_nonzero(self.measured.data.split == "train"))
        where = f", in view of {self.tree.base}" if self.view is not None else ""
        return (
            f"{train} train + {len(self.measured.tip) - train} test rows, split between "
            f"{', '.join(self.tree.tips)}{where}"
        )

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
    fov_deg: float | None = None,
    near_m: float | None = None,
    far_m: float | None = None,
) -> TreeSimulation:
    """``rows`` train and ``test`` test rows of random configurations, split between the
    tips in turn, of a true tree drawn with ``seed`` (offsets U[±offset_mm], tilts up to
    ``tilt_deg``) inside the joint limits less ``margin`` (a fraction of each range), with
    the tracker's noise; full poses unless ``position_only``. An observer tree's rows are
    in view of the observer: tip k within ``fov_deg`` of its +z, ``near_m`` to ``far_m``
    away, facing it (None: the defaults of ``simulate --observer``, 30 deg, 0.2 to 1 m);
    a world tree takes no view. Raises UrdfcalError (one line)."""
    view = _view(tree, fov_deg, near_m, far_m)
    check_count(rows + test)
    rng = np.random.default_rng(seed)
    truth = perturb_tree(tree, rng, offset_mm=offset_mm, angle_deg=tilt_deg)
    if view is None:
        q, tip = tree_configs(tree, rows + test, rng, margin)
    else:
        q, tip = tree_configs_in_view(truth.tree, rows + test, rng, margin, view)
    poses = truth.rows_T_tip(q, tip)
    split = np.array(["train"] * rows + ["test"] * test)
    if position_only:
        points = add_point_noise(poses[:, None, :3, 3], rng, noise_mm)
        data = Measurements.of_rows(tree.joints, q, points=points, split=split)
    else:
        data = Measurements.of_rows(
            tree.joints, q, poses=add_pose_noise(poses, rng, noise_deg, noise_mm), split=split
        )
    how = "random poses" if view is None else "random poses in view"
    comments = (
        f"urdfcal {__version__} simulate {Path(tree.document.path).name} (tips "
        f"{', '.join(tree.tips)} {_where(tree)}), seed {seed}: {rows} {how} split "
        f"between the tips, {test} test poses",
        *([] if view is None else [view.comment("each target")]),
        f"noise: U[±{noise_deg}] deg on Z-Y-Z Euler angles, U[±{noise_mm}] mm per axis",
        "true world_T_base (row-major): "
        + " ".join(repr(float(v)) for v in truth.world_T_base.reshape(-1)),
    )
    return TreeSimulation(tree, truth, TreeData(data, tip), comments, view)


def _view(
    tree: Tree, fov_deg: float | None, near_m: float | None, far_m: float | None
) -> View | None:
    """The observer's view of :func:`simulate_tree` (None for a world tree)."""
    given = {"fov_deg": fov_deg, "near_m": near_m, "far_m": far_m}
    if not isinstance(tree, ObserverTree):
        for name, value in given.items():
            if value is not None:
                raise MeasurementError(f"{name} is for an observer tree (--observer)")
        return None
    view = View(**{name: value for name, value in given.items() if value is not None})
    if not view.near_m < view.far_m:
        raise MeasurementError(f"--near-m {view.near_m:g} must be below --far-m {view.far_m:g}")
    return view


def reload_tree(text: bytes, tree: Tree) -> Tree:
    """The same tips in other URDF bytes (e.g. a calibrated or true URDF)."""
    return tree.reread(parse_document(text, tree.document.path))


def _where(tree: Tree) -> str:
    """Where the tips are measured from, in the CSV's first comment."""
    if isinstance(tree, ObserverTree):
        return f"seen by {tree.observer}, rows in its frame"
    return f"below {tree.base}"
