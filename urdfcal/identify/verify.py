"""The export check: a written URDF, reloaded, must reproduce the identified model."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from urdfcal.model.cpc import FK_ROWS, CpcModel
from urdfcal.model.spatial import rotation_angles
from urdfcal.robot.chain import Chain, load_chain
from urdfcal.robot.document import UrdfDocument

#: Largest difference allowed between a written URDF (with world_T_base) and the model.
EXPORT_TOLERANCE = 1e-9


def verify_urdf(
    path: Path | UrdfDocument,
    chain: Chain,
    world_T_base: np.ndarray,
    model: CpcModel,
    q: np.ndarray,
    tip_T_measured: np.ndarray | None = None,
) -> tuple[float, float]:
    """Reload a written URDF (a file, or its bytes parsed; yourdfpy) and compare
    world_T_base · base_T_tip (· tip_T_measured, when given) with the model on rows q
    (N, n). Returns (max position error m, max rotation error rad); raises RuntimeError
    (an internal error) when either exceeds EXPORT_TOLERANCE."""
    written = load_chain(path, base=chain.base, tip=chain.tip)
    tool = np.eye(4) if tip_T_measured is None else tip_T_measured
    position = rotation = np.float64(0.0)  # np.maximum: a NaN stays
    for k in range(0, len(q), FK_ROWS):  # FK_ROWS rows at a time: no (N, 4, 4) arrays
        expected = model.fk(q[k : k + FK_ROWS])
        moved = np.einsum("njk,kl->njl", written.fk(q[k : k + FK_ROWS]), tool)
        got = np.einsum("ij,njk->nik", world_T_base, moved)
        if k == 0:  # and yourdfpy's own FK on the first rows
            rows = min(len(q), 8)
            mine = world_T_base @ _yourdfpy_fk(written, q[:rows]) @ tool
            position = np.max(np.abs(mine[:, :3, 3] - expected[:rows, :3, 3]))
        position = np.maximum(position, np.max(np.abs(got[:, :3, 3] - expected[:, :3, 3])))
        relative = np.einsum("nji,njk->nik", got[:, :3, :3], expected[:, :3, :3])
        rotation = np.maximum(rotation, np.max(rotation_angles(relative)))
    position, rotation = float(position), float(rotation)
    if not (position <= EXPORT_TOLERANCE and rotation <= EXPORT_TOLERANCE):  # NaN fails too
        raise RuntimeError(  # a bug, not bad input: exit status 1
            f"internal check failed: the written URDF differs from the identified model by "
            f"{position * 1000:.3g} mm / {np.degrees(rotation):.3g} deg (nothing was written)"
        )
    return position, rotation


def _yourdfpy_fk(chain: Chain, q: np.ndarray) -> np.ndarray:
    """base_T_tip (N, 4, 4) from yourdfpy's own forward kinematics (its scene graph, built
    on the robot that :func:`load_chain` read), row by row."""
    import yourdfpy

    urdf = yourdfpy.URDF(robot=chain.urdf.robot, build_scene_graph=True, load_meshes=False)
    out = np.empty((len(q), 4, 4))
    for k, row in enumerate(q):
        urdf.update_cfg(dict(zip(chain.names, row, strict=True)))
        out[k] = urdf.get_transform(chain.tip, chain.base)
    return out
