"""Several tips in one fit (``urdfcal fit --tip A --tip B``): the library side.

The measurements CSV of a tree has one column per actuated joint of every chain (every row
gives all of them), the measurement columns of a single chain (full poses or the plain
``x, y, z`` of the tip), and a ``tip`` column naming the tip link that row measures.
:func:`fit_tree` fits every tip's train rows at once (:mod:`urdfcal.identify.tree_fit`):
the joints the tips share once, each branch's own. Frames and units as in
:mod:`urdfcal.api`: rad or m for joints, m for poses; world is the measurement frame.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from urdfcal.data.measurements import Measurements, check_column_names
from urdfcal.data.measurements import read_measurements as _read_csv
from urdfcal.errors import MeasurementError, UrdfError
from urdfcal.identify.tree_export import TreeExport, export_tree
from urdfcal.identify.tree_fit import TreeFit
from urdfcal.identify.tree_fit import fit_tree as _fit_tree
from urdfcal.output import StrPath, atomic_write_bytes, atomic_write_text, check_output_path
from urdfcal.report.tree_report import tree_overlay, tree_report
from urdfcal.robot.document import read_document
from urdfcal.robot.tree import Tree, load_tree

__all__ = ["TIP_COLUMN", "TreeCalibrated", "TreeData", "fit_tree", "load_tree_robot"]

#: The column naming the tip link each row measures.
TIP_COLUMN = "tip"


def load_tree_robot(
    path: StrPath,
    base: str | None,
    tips: Iterable[str],
    *,
    xacro: bool = False,
    package_dirs: Mapping[str, StrPath] = (),  # type: ignore[assignment]
    xacro_args: Mapping[str, str] = (),  # type: ignore[assignment]
    xacro_env: bool = False,
) -> Tree:
    """The tree of ``tips`` below ``base`` (default: the root link) of a URDF (or xacro,
    as :func:`urdfcal.load_robot` reads it). Raises :class:`UrdfError`."""
    packages = {name: Path(folder) for name, folder in dict(package_dirs).items()}
    document = read_document(
        Path(path), packages=packages, xacro_args=dict(xacro_args), xacro=xacro, xacro_env=xacro_env
    )
    tree = load_tree(document, base, tuple(tips))
    names = tree.joint_names
    check_column_names([*names, TIP_COLUMN], document.path.name)
    return tree


@dataclass(frozen=True)
class TreeData:
    """A tree's measured rows: ``data`` over all its joints (:attr:`Tree.joints` order)
    and ``tip`` (N,) the index of the tip each row measures."""

    data: Measurements
    tip: np.ndarray

    def of_tip(self, tree: Tree, k: int, split: str | None = "train") -> Measurements:
        """Tip k's rows (of ``split``; all for None), q in chain k's joint order."""
        mask = self.tip == k
        if split is not None:
            mask &= self.data.split == split
        rows = self.data.select(mask)
        chain = tree.chains[k]
        return replace(
            rows,
            q=rows.q[:, tree.columns(k)],
            joint_names=tuple(chain.names),
            joint_types=tuple(j.type for j in chain.joints),
            groups=None,
        )


def read_tree_measurements(
    path: StrPath, tree: Tree, *, angle_unit: str = "rad", length_unit: str = "m"
) -> TreeData:
    """Read a tree's measurements CSV (see the module docstring); its warnings are in
    ``.data.warnings``. Raises :class:`MeasurementError` (a row naming another tip, a
    tip without train rows, targets or contact columns)."""
    data, warnings = _read_csv(
        path, tree.joints, angle_unit=angle_unit, length_unit=length_unit, group_column=TIP_COLUMN
    )
    if data.kind not in ("pose", "position"):
        raise MeasurementError(
            f"{os.fspath(path)}: several tips fit full poses or the x, y, z of each tip, not "
            f"{data.kind} columns"
        )
    names = np.asarray(data.groups)
    unknown = [(line, name) for line, name in zip(data.lines, names) if name not in tree.tips]
    if unknown:
        line, name = unknown[0]
        raise MeasurementError(
            f"{os.fspath(path)}: line {line}: tip '{name}' is not one of the --tip links "
            f"({', '.join(tree.tips)})"
        )
    tip = np.array([tree.tips.index(name) for name in names], dtype=int)
    for k, name in enumerate(tree.tips):
        if not np.any((tip == k) & (data.split == "train")):
            own = ", ".join(tree.chains[k].names[tree.trunk :])
            raise MeasurementError(
                f"{os.fspath(path)}: no train row measures tip '{name}': its joints ({own}) "
                f"cannot be identified; measure it, or leave --tip {name} out"
            )
    return TreeData(replace(data, warnings=tuple(warnings)), tip)


@dataclass(frozen=True)
class TreeCalibrated:
    """The result of :func:`fit_tree`: the fit, the calibrated URDF (``export.text``,
    checked by FK on every chain), the report (a JSON-ready dict) and the overlay."""

    tree: Tree
    source: str
    fit: TreeFit
    export: TreeExport
    report: dict
    warnings: tuple[str, ...]

    def overlay(self) -> str:
        """The ``urdfcal`` overlay YAML of every joint the fit changed, on every chain."""
        return tree_overlay(self.tree, self.export, self.source)

    def write(
        self,
        output: StrPath,
        *,
        report: StrPath | None = None,
        overlay: StrPath | None = None,
        force: bool = False,
        inputs: Iterable[StrPath] = (),
    ) -> list[str]:
        """Write the calibrated URDF (and the JSON report, the overlay YAML) atomically,
        after every output path is checked; returns the paths written."""
        from urdfcal.output import strict_json

        sources = [self.source, *inputs]
        targets = [p for p in (output, report, overlay) if p is not None]
        for target in targets:
            check_output_path(target, inputs=sources, force=force)
        if len({os.path.realpath(os.fspath(t)) for t in targets}) < len(targets):
            raise UrdfError("two outputs have the same path: give each its own")
        texts = {}
        if report is not None:
            document = dict(self.report, inputs={**self.report["inputs"], "output": str(output)})
            texts[report] = strict_json(document) + "\n"
        if overlay is not None:
            texts[overlay] = self.overlay()
        atomic_write_bytes(output, self.export.text, inputs=sources, force=force)
        for target, text in texts.items():
            atomic_write_text(target, text, inputs=sources, force=force)
        return [os.fspath(t) for t in targets]


def fit_tree(
    tree: Tree,
    measured: TreeData,
    *,
    world_T_base: np.ndarray | None = None,
    sigma_mm: float | None = None,
    sigma_deg: float | None = None,
    source: str = "",
) -> TreeCalibrated:
    """Fit every tip's train rows in one least squares, write the corrected URDF bytes
    (checked by FK on every chain at all rows) and the report; nothing is written to disk.
    A known ``world_T_base`` (4, 4; "identity" data) is kept and joint 1's origin is then
    calibrated. Raises :class:`IdentificationError` naming what the rows cannot tell apart.
    """
    train = [measured.of_tip(tree, k) for k in range(len(tree.tips))]
    warnings = list(measured.data.warnings)
    pose = measured.data.poses is not None
    if sigma_deg is not None and not pose:
        warnings.append("--sigma-deg is not used: position data have no orientation")
        sigma_deg = None
    fit = _fit_tree(tree, train, world_T_base=world_T_base, sigma_mm=sigma_mm, sigma_deg=sigma_deg)
    every = [measured.of_tip(tree, k, None) for k in range(len(tree.tips))]
    export = export_tree(
        tree, fit.models, [d.q for d in every], pose=pose, world_T_base=world_T_base
    )
    test = [measured.of_tip(tree, k, "test") for k in range(len(tree.tips))]
    report = tree_report(tree, fit, export, train, test, source or str(tree.document.path))
    report["inputs"]["data"] = measured.data.path
    report["data"] = {"warnings": list(warnings)}
    return TreeCalibrated(
        tree, source or str(tree.document.path), fit, export, report, tuple(warnings)
    )
