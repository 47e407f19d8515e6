"""Collisions of a URDF robot moving with its chain (or a tree's joints), and of the cell
around it.

The robot is every link of the URDF, posed by the chain's joint values (or a
:class:`JointSet`'s: every actuated joint of a tree of tips; the other joints at 0, or at
the limit nearest to it) and expressed in the chain's base frame
(``base_T_link`` maps link coordinates to base coordinates, metres). Each link's
``<collision>`` elements (of the chain's own document: for a xacro file, its expansion)
become trimesh meshes (:mod:`urdfcal.design.meshes`). A shape that spans no volume, or
spans more than :data:`UNITS_FACTOR` times the robot's joint offsets (a mesh in mm), is an
error. Pairs are checked by python-fcl through trimesh's
``CollisionManager`` (convex shapes by GJK, so one inside another counts; non-convex
meshes as triangle BVHs, as MoveIt does).

Allowed pairs are decided as MoveIt's setup assistant decides them, by sampling
(:mod:`urdfcal.design.allowed_pairs`): links joined by a joint (through links without
geometry), pairs in contact at the default pose, and pairs in contact in every one of
SAMPLES random configurations. Pairs that never collide are checked like any other. The
cell: ``clearance`` (m) is the smallest distance allowed between any other pair (and to
keep-out boxes and the floor); ``floor`` a ground plane z = floor in base coordinates
that every link except those touching it at the default pose stays above; ``keep_out``
axis-aligned boxes in base coordinates that no link may touch.

trimesh and python-fcl are imported only when a model is built.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from urdfcal.design.allowed_pairs import allowed_pairs, sorted_pair
from urdfcal.design.meshes import geometry_mesh
from urdfcal.errors import UrdfError
from urdfcal.model.spatial import axis_motions, invert_transforms
from urdfcal.robot.chain import Chain, ChainJoint
from urdfcal.robot.document import UrdfDocument
from urdfcal.robot.joints import JointNames

#: Random configurations that decide the allowed pairs (seeded: the same every run).
SAMPLES = 1000
#: A link "touches" the floor at the default pose when it reaches this close to it (m).
TOUCH = 1e-9
#: A link's collision geometry spanning more than this many times the sum of all joint
#: offsets is in the wrong units (a mesh in mm is 1000 times too large).
UNITS_FACTOR = 10.0
#: The farthest keep-out box corner from the base (m): python-fcl's box tests fail silently
#: (free everywhere) on boxes of about 1e300 m.
MAX_BOX_M = 1e6


@dataclass(frozen=True)
class JointSet(JointNames):
    """The joints that move the robot when they are not one chain's (a tree of tips):
    ``joints`` in the configurations' column order, the cell in the frame of link ``base``;
    ``path``, ``document`` and ``urdf`` (its yourdfpy URDF), ``names`` and ``n`` as a
    :class:`Chain`'s."""

    path: Path
    base: str
    joints: tuple[ChainJoint, ...]
    document: UrdfDocument | None = field(default=None, repr=False)
    urdf: Any = field(default=None, repr=False)


@dataclass(frozen=True)
class Cell:
    """What surrounds the robot, in base coordinates (m): the smallest ``clearance``
    between bodies, a ``floor`` plane z = floor (None: no floor), and ``keep_out`` boxes,
    each (6,) x0, y0, z0, x1, y1, z1 (any two opposite corners)."""

    clearance: float = 0.0
    floor: float | None = None
    keep_out: tuple[tuple[float, ...], ...] = ()


@dataclass(frozen=True)
class _Shape:
    """One ``<collision>`` element: its ``link``, the trimesh ``mesh`` in link coordinates,
    the convex-hull vertices (k, 3) of it (for the floor), and a bounding sphere
    (``centre`` (3,), ``radius``, m; for the clearance)."""

    link: str
    mesh: object
    hull: np.ndarray
    centre: np.ndarray
    radius: float


@dataclass
class CollisionModel:
    """The robot's collision shapes, its allowed pairs and the cell; see the module
    docstring. ``allowed`` maps sorted link pairs to why they are not checked
    (``adjacent``, ``default``, ``always``); ``on_floor`` the links exempt from the floor;
    ``warnings`` one-line remarks (meshes left out)."""

    chain: Chain | JointSet
    cell: Cell
    shapes: list[_Shape]
    allowed: dict[tuple[str, str], str] = field(default_factory=dict)
    on_floor: frozenset[str] = frozenset()
    warnings: list[str] = field(default_factory=list)
    _tree: list = field(default_factory=list, repr=False)  # (link, parent, joint) root first
    _root_T_base: np.ndarray = field(default_factory=lambda: np.eye(4), repr=False)
    _manager: object = field(default=None, repr=False)
    _objects: list = field(default_factory=list, repr=False)  # fcl objects of the shapes
    _boxes: list = field(default_factory=list, repr=False)  # fcl objects of keep-out boxes

    @property
    def default(self) -> np.ndarray:
        """The default configuration (n,): every chain joint at 0, or at the limit nearest."""
        return np.array([_default_value(j.lower, j.upper) for j in self.chain.joints])

    def link_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """base_T_link (N, 4, 4) of every link for chain joint values q (N, n), rad or m."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        column = {name: k for k, name in enumerate(self.chain.names)}
        poses: dict[str, np.ndarray] = {}
        for link, parent, joint in self._tree:
            if joint is None:  # the root
                poses[link] = np.broadcast_to(invert_transforms(self._root_T_base), (len(q), 4, 4))
                continue
            k = column.get(joint.name)
            poses[link] = poses[parent] @ _joint_steps(
                joint, None if k is None else q[:, k], len(q)
            )
        return poses

    def collisions(self, q: np.ndarray) -> list[list[str]]:
        """For every configuration q (N, n), rad or m, what collides or comes closer than
        the clearance: ``"link_a / link_b"``, ``"link / floor"``, ``"link / keep-out box
        K"`` (K from 1, in the order given); an empty list for a free configuration."""
        import fcl

        q = np.atleast_2d(np.asarray(q, dtype=float))
        poses = self.link_poses(q)
        shape_poses = [poses[s.link] for s in self.shapes]
        below = self._below_floor(poses)
        names = [s.link for s in self.shapes]
        clearance = self.cell.clearance
        near_pairs = [
            (a, b)
            for a, b in itertools.combinations(range(len(self.shapes)), 2)
            if names[a] != names[b] and tuple(sorted((names[a], names[b]))) not in self.allowed
        ]
        request = fcl.DistanceRequest()
        near = self._near(shape_poses, near_pairs) if clearance > 0.0 else None
        out = []
        for row in range(len(q)):
            for k, pose in enumerate(shape_poses):
                self._manager.set_transform(f"shape {k}", pose[row])
            _, touching = self._manager.in_collision_internal(return_names=True)
            found = {what for a, b in touching if (what := self._pair_name(a, b)) is not None}
            for k in np.flatnonzero(near[row]) if near is not None else ():
                a, b = near_pairs[k] if k < len(near_pairs) else (k - len(near_pairs), None)
                if b is None:  # shape a and a keep-out box
                    a, box = divmod(a, len(self._boxes))
                    what = f"{names[a]} / keep-out box {box + 1}"
                    other = self._boxes[box]
                else:
                    pair = sorted_pair(names[a], names[b])
                    what = f"{pair[0]} / {pair[1]}"
                    other = self._objects[b]
                if what not in found:
                    d = fcl.distance(self._objects[a], other, request, fcl.DistanceResult())
                    if d < clearance:
                        found.add(what)
            found.update(f"{link} / floor" for link in below[row])
            out.append(sorted(found))
        return out

    def _near(self, shape_poses: list[np.ndarray], pairs: list) -> np.ndarray:
        """(N, len(pairs) + shapes·boxes) bool: where a checked pair, then each shape and
        keep-out box, may be closer than the clearance (their bounding spheres are)."""
        centres = np.stack(
            [
                pose[:, :3, :3] @ s.centre + pose[:, :3, 3]
                for s, pose in zip(self.shapes, shape_poses, strict=True)
            ],
            axis=1,
        )  # (N, S, 3)
        radii = np.array([s.radius for s in self.shapes])
        reach = self.cell.clearance
        a = np.array([p[0] for p in pairs], dtype=int)
        b = np.array([p[1] for p in pairs], dtype=int)
        gap = np.linalg.norm(centres[:, a] - centres[:, b], axis=2) - radii[a] - radii[b]
        columns = [gap < reach]
        for box in self.cell.keep_out:
            lo, hi = np.minimum(box[:3], box[3:]), np.maximum(box[:3], box[3:])
            outside = np.linalg.norm(centres - np.clip(centres, lo, hi), axis=2) - radii
            columns.append(outside < reach)
        if self.cell.keep_out:  # shape-major: column len(pairs) + shape·boxes + box
            boxes = np.stack(columns[1:], axis=2).reshape(len(centres), -1)
            return np.concatenate([columns[0], boxes], axis=1)
        return columns[0]

    def free(self, q: np.ndarray) -> np.ndarray:
        """(N,) bool: which configurations q (N, n) are free (see :meth:`collisions`)."""
        return np.array([not hits for hits in self.collisions(q)], dtype=bool)

    def _pair_name(self, a, b) -> str | None:
        """The description of a touching pair of manager objects, None if allowed."""
        la, lb = (self._object_link(x) for x in (a, b))
        if la is None and lb is None:  # two keep-out boxes
            return None
        if la is None or lb is None:
            link, box = (lb, a) if la is None else (la, b)
            return f"{link} / keep-out box {int(box.split()[-1])}"
        if la == lb or sorted_pair(la, lb) in self.allowed:
            return None
        pair = sorted_pair(la, lb)
        return f"{pair[0]} / {pair[1]}"

    def _object_link(self, name: str) -> str | None:
        """The link of a manager object ("shape K"), None for a keep-out box."""
        return self.shapes[int(name.split()[-1])].link if name.startswith("shape ") else None

    def _below_floor(self, poses: dict[str, np.ndarray]) -> list[list[str]]:
        """Per configuration, the links (not exempt) that reach below floor + clearance."""
        N = len(next(iter(poses.values())))
        out: list[list[str]] = [[] for _ in range(N)]
        if self.cell.floor is None:
            return out
        level = self.cell.floor + self.cell.clearance
        low: dict[str, np.ndarray] = {}
        for shape in self.shapes:
            if shape.link in self.on_floor:
                continue
            pose = poses[shape.link]
            z = pose[:, 2, :3] @ shape.hull.T + pose[:, 2, 3:4]  # (N, k)
            hit = z.min(axis=1) < level
            low[shape.link] = low.get(shape.link, np.zeros(N, bool)) | hit
        for link, hit in low.items():
            for row in np.flatnonzero(hit):
                out[row].append(link)
        return out


def load_collision_model(
    chain: Chain | JointSet,
    *,
    cell: Cell = Cell(),
    packages: dict[str, Path] | None = None,
    ignore_missing_meshes: bool = False,
    samples: int = SAMPLES,
) -> CollisionModel:
    """The collision model of the chain's URDF document (the one the chain was read from:
    for a xacro file its expansion) moving with ``chain``: shapes loaded, allowed pairs
    sampled (``samples`` seeded random configurations), the cell added. Raises UrdfError
    when a mesh file is missing or unreadable (unless ``ignore_missing_meshes``: then it is
    left out with a warning), too large, degenerate or in the wrong units, when a shape's
    size is malformed, when the robot has no collision geometry, or when a keep-out box is
    empty."""
    import trimesh

    boxes = _keep_out_boxes(cell)
    path = chain.path
    robot = _robot(chain)
    warnings: list[str] = []
    shapes: list[_Shape] = []
    for link in robot.links:
        for element in link.collisions:
            mesh = geometry_mesh(
                element.geometry, link.name, path, packages or {}, warnings, ignore_missing_meshes
            )
            if mesh is None:
                continue
            origin = np.eye(4) if element.origin is None else np.asarray(element.origin, float)
            mesh.apply_transform(origin)
            shapes.append(_shape(link.name, mesh, path))
    if not shapes:
        raise UrdfError(
            f"{path.name}: no link has <collision> geometry: nothing to check collisions with"
        )
    _check_units(robot, shapes, path)
    tree, root_T_base = _tree(robot, chain.base)
    model = CollisionModel(
        chain, cell, shapes, warnings=warnings, _tree=tree, _root_T_base=root_T_base
    )
    if cell.floor is not None:
        model.on_floor = _on_floor(model, cell.floor + cell.clearance + TOUCH)
    manager = trimesh.collision.CollisionManager()
    model._objects = [manager.add_object(f"shape {k}", s.mesh) for k, s in enumerate(shapes)]
    model._manager = manager
    model.allowed = allowed_pairs(model, robot, samples)
    model._boxes = [manager.add_object(f"keep-out box {k + 1}", b) for k, b in enumerate(boxes)]
    return model


def _keep_out_boxes(cell: Cell) -> list:
    """The trimesh boxes of the cell's keep-out boxes (base coordinates, m); UrdfError for a
    flat one or a corner farther than :data:`MAX_BOX_M` (python-fcl fails silently there)."""
    import trimesh

    meshes = []
    for k, box in enumerate(cell.keep_out):
        if not np.all(np.abs(box) <= MAX_BOX_M):
            raise UrdfError(
                f"--keep-out box {k + 1} ({','.join(f'{v:g}' for v in box)}) has a corner "
                f"beyond {MAX_BOX_M:g} m: give its corners in metres, base coordinates"
            )
        lo, hi = np.minimum(box[:3], box[3:]), np.maximum(box[:3], box[3:])
        if np.any(hi - lo <= 0.0):
            raise UrdfError(
                f"--keep-out box {k + 1} ({','.join(f'{v:g}' for v in box)}) is flat: give two "
                "opposite corners X0,Y0,Z0,X1,Y1,Z1 in metres"
            )
        mesh = trimesh.creation.box(extents=hi - lo)
        mesh.apply_translation((lo + hi) / 2.0)
        meshes.append(mesh)
    return meshes


def _on_floor(model: CollisionModel, level: float) -> frozenset[str]:
    """The links that reach below z = ``level`` (base coordinates, m) at the default pose
    (a pedestal standing on the floor); UrdfError when every link does."""
    poses = model.link_poses(model.default[None])
    low = frozenset(
        s.link
        for s in model.shapes
        if np.min(poses[s.link][0, 2, :3] @ s.hull.T + poses[s.link][0, 2, 3]) < level
    )
    if low == {s.link for s in model.shapes}:
        raise UrdfError(
            f"every link reaches below the floor z = {model.cell.floor:g} m at the default pose: "
            "give --floor in metres, in base coordinates"
        )
    return low


def _default_value(lower: float | None, upper: float | None) -> float:
    """0, or the limit nearest to it."""
    value = 0.0 if lower is None else max(0.0, lower)
    return value if upper is None else min(value, upper)


def _robot(chain: Chain | JointSet):
    """The yourdfpy robot of the chain's own document (read again only for a chain built
    without one)."""
    from urdfcal.robot.chain import load_yourdfpy
    from urdfcal.robot.document import read_document

    if chain.urdf is not None:
        return chain.urdf.robot
    document = chain.document if chain.document is not None else read_document(chain.path)
    return load_yourdfpy(document).robot


def _shape(link: str, mesh, path: Path) -> _Shape:
    """The _Shape of a mesh in link coordinates; a mesh spanning no volume is an error."""
    points = np.asarray(mesh.vertices, dtype=float)
    spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False) if len(points) else []
    try:
        flat = len(spread) < 3 or spread[2] <= 1e-9 * spread[0]
        hull = None if flat else mesh.convex_hull.vertices.copy()
    except Exception:  # scipy's QhullError: the points are flat, on a line or one point
        hull = None
    if hull is None or len(hull) < 4:
        raise UrdfError(
            f"{path.name}: link '{link}': a collision shape is degenerate (its points are flat, "
            "on a line or one point): give it a volume"
        )
    centre = (hull.min(axis=0) + hull.max(axis=0)) / 2.0
    radius = float(np.max(np.linalg.norm(hull - centre, axis=1)))
    return _Shape(link, mesh, hull, centre, radius)


def _check_units(robot, shapes: list[_Shape], path: Path) -> None:
    """A link whose collision geometry spans more than :data:`UNITS_FACTOR` times the sum
    of all joint offsets (m) is an error: its mesh is almost surely in mm (or scaled
    wrong). Robots whose joints all sit at one point are not checked."""
    reach = sum(
        float(np.linalg.norm(np.asarray(j.origin, float)[:3, 3]))
        for j in robot.joints
        if j.origin is not None
    )
    if reach <= 0.0:
        return
    for shape in shapes:
        span = float(np.linalg.norm(shape.hull.max(axis=0) - shape.hull.min(axis=0)))
        if span > UNITS_FACTOR * reach:
            raise UrdfError(
                f"{path.name}: link '{shape.link}': its collision geometry spans {span:.4g} m, "
                f"{span / reach:.0f} times the sum of all joint offsets ({reach:.4g} m): is "
                'the mesh in mm? give <mesh ... scale="0.001 0.001 0.001"/>'
            )


def _tree(robot, base: str) -> tuple[list, np.ndarray]:
    """The links in parent-first order as (link, parent, joint) (the root with None, None)
    and root_T_base (4, 4) with every joint at its default value."""
    children: dict[str, list] = {}
    parents = set()
    for joint in robot.joints:
        children.setdefault(joint.parent, []).append(joint)
        parents.add(joint.child)
    root = next(link.name for link in robot.links if link.name not in parents)
    order = [(root, None, None)]
    stack = [root]
    while stack:
        link = stack.pop()
        for joint in children.get(link, []):
            order.append((joint.child, link, joint))
            stack.append(joint.child)
    # root_T_base: the joints above the base are not on the chain (at their defaults)
    by_child = {joint.child: joint for joint in robot.joints}
    root_T_base = np.eye(4)
    link = base
    while link in by_child:
        joint = by_child[link]
        root_T_base = _joint_steps(joint, None, 1)[0] @ root_T_base
        link = joint.parent
    return order, root_T_base


def _joint_steps(joint, values: np.ndarray | None, count: int) -> np.ndarray:
    """parent_T_child (count, 4, 4) of a yourdfpy joint at ``values`` (count,), rad or m,
    or at its default (0, or the limit nearest to it) when None."""
    origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)
    if joint.type not in ("revolute", "continuous", "prismatic"):
        return np.broadcast_to(origin, (count, 4, 4))
    if values is None:
        limit = None if joint.type == "continuous" else joint.limit
        lower, upper = (None, None) if limit is None else (limit.lower, limit.upper)
        values = np.full(count, _default_value(lower, upper))
    axis = np.array([1.0, 0.0, 0.0]) if joint.axis is None else np.asarray(joint.axis, float)
    return origin @ axis_motions(axis / np.linalg.norm(axis), joint.type == "prismatic", values)
