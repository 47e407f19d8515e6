"""Collision geometry of one URDF ``<geometry>``, as a trimesh mesh in its ``<collision>``
frame (metres): boxes exactly, cylinders and spheres as polyhedra that circumscribe them
(so a pose found free is free for the exact shape too), mesh files (``package://``
resolved by :mod:`urdfcal.robot.packages` inside the package folder, else next to the URDF)
read within :data:`MAX_MESH_BYTES` and :data:`MAX_TRIANGLES` and scaled as the URDF says.

trimesh is imported only when a mesh is made.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from urdfcal.errors import UrdfError
from urdfcal.robot.packages import resolve_uri

__all__ = ["MAX_MESH_BYTES", "MAX_TRIANGLES", "MESH_FORMATS", "geometry_mesh", "read_mesh"]

#: Sides of the polygon that circumscribes a cylinder; subdivisions of a sphere's icosphere.
CYLINDER_SECTIONS = 32
SPHERE_SUBDIVISIONS = 2
#: Mesh files read for collision geometry: formats, bytes (also once inflated, for a zip
#: archive), triangles.
MESH_FORMATS = ("stl", "obj", "dae", "ply", "off", "glb", "3mf", "zip")
MAX_MESH_BYTES = 50 * 2**20
MAX_TRIANGLES = 1_000_000


def _sizes(values, count: int, what: str, link: str, path: Path) -> np.ndarray:
    """``values`` as ``count`` finite numbers > 0 (m), or an error naming the shape."""
    sizes = np.atleast_1d(np.asarray(values if values is not None else [], dtype=float))
    if sizes.shape != (count,) or not np.all(np.isfinite(sizes)) or np.any(sizes <= 0.0):
        shown = " ".join(f"{v:g}" for v in sizes) or "nothing"
        raise UrdfError(
            f"{path.name}: link '{link}': collision {what} is {shown}; expected {count} finite "
            f"number{'s' if count > 1 else ''} > 0 (m)"
        )
    return sizes


def geometry_mesh(geometry, link: str, path: Path, packages, warnings: list[str], ignore: bool):
    """The trimesh of one <geometry>, in its <collision> frame; None when left out."""
    import trimesh

    if geometry.box is not None:
        return trimesh.creation.box(extents=_sizes(geometry.box.size, 3, "box size", link, path))
    if geometry.cylinder is not None:
        cylinder = geometry.cylinder
        radius = _sizes(cylinder.radius, 1, "cylinder radius", link, path)[0]
        length = _sizes(cylinder.length, 1, "cylinder length", link, path)[0]
        radius = radius / math.cos(math.pi / CYLINDER_SECTIONS)
        return trimesh.creation.cylinder(radius=radius, height=length, sections=CYLINDER_SECTIONS)
    if geometry.sphere is not None:
        radius = _sizes(geometry.sphere.radius, 1, "sphere radius", link, path)[0]
        mesh = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=1.0)
        inner = np.min(np.abs(np.einsum("fi,fi->f", mesh.face_normals, mesh.triangles[:, 0])))
        mesh.apply_scale(radius / inner)
        return mesh
    if geometry.mesh is None:
        return None
    uri = geometry.mesh.filename
    try:
        file = resolve_uri(uri, path, packages)
    except UrdfError as err:  # an unknown package
        if not ignore:
            raise
        warnings.append(f"{str(err).split('; pass')[0]}: link '{link}' checked without it")
        return None
    if not file.is_file():
        what = f"{path.name}: link '{link}': collision mesh {uri} not found ({file})"
        if ignore:
            warnings.append(f"{what}: left out of the collision check")
            return None
        hint = "pass --package-dir NAME=DIR, or " if uri.startswith("package://") else "pass "
        raise UrdfError(f"{what}; {hint}--ignore-missing-meshes to check without it")
    scale = geometry.mesh.scale
    factors = np.ones(3)
    if scale is not None:
        factors = np.atleast_1d(np.asarray(scale, dtype=float))
        if (
            factors.shape not in ((1,), (3,))
            or not np.all(np.isfinite(factors))
            or np.any(factors == 0.0)
        ):
            shown = " ".join(f"{v:g}" for v in factors) or "nothing"
            raise UrdfError(
                f"{path.name}: link '{link}': collision mesh {uri} has scale {shown}; expected "
                "3 finite non-zero numbers"
            )
    mesh = read_mesh(file, f"{path.name}: link '{link}': collision mesh {file}")
    mesh.apply_scale(np.broadcast_to(factors, (3,)))
    return mesh


def read_mesh(file: Path, where: str):
    """The trimesh of a mesh file (one mesh, in the file's units), read once within the
    limits: a regular file of a format in :data:`MESH_FORMATS`, at most
    :data:`MAX_MESH_BYTES` (a zip archive, e.g. 3MF, at most that much once inflated), at
    most :data:`MAX_TRIANGLES` triangles (a binary STL is counted from its header before it
    is read), no XML entities (COLLADA). ``where`` starts each error message."""
    import io
    import stat
    import zipfile

    import trimesh

    kind = file.suffix.lower().lstrip(".")
    if kind not in MESH_FORMATS:
        raise UrdfError(
            f"{where}: .{kind} is not a mesh format urdfcal reads ({', '.join(MESH_FORMATS)})"
        )
    try:
        with open(file, "rb") as stream:
            status = os.fstat(stream.fileno())
            if not stat.S_ISREG(status.st_mode):
                raise UrdfError(f"{where}: is not a regular file")
            data = b"" if status.st_size > MAX_MESH_BYTES else stream.read(MAX_MESH_BYTES + 1)
    except OSError as exc:
        raise UrdfError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    limit = f"{MAX_MESH_BYTES // 2**20} MB, the most urdfcal reads for a collision mesh"
    if len(data) > MAX_MESH_BYTES or status.st_size > MAX_MESH_BYTES:
        raise UrdfError(f"{where}: is larger than {limit}: simplify it")
    if data.startswith(b"PK\x03\x04"):
        try:
            members = zipfile.ZipFile(io.BytesIO(data)).infolist()
        except (zipfile.BadZipFile, ValueError) as exc:
            raise UrdfError(f"{where}: is a broken zip archive ({exc})") from None
        inflated = sum(member.file_size for member in members)
        if inflated > MAX_MESH_BYTES or len(members) > 1000:
            raise UrdfError(
                f"{where}: inflates to {inflated:,} bytes in {len(members)} files, more than "
                f"{limit}"
            )
    if kind == "stl" and len(data) >= 84 and not data[:5].lower() == b"solid":
        triangles = int.from_bytes(data[80:84], "little")
        if triangles > MAX_TRIANGLES:
            raise UrdfError(
                f"{where}: has {triangles:,} triangles, more than {MAX_TRIANGLES:,}, the most "
                "urdfcal checks: simplify it (a collision mesh rarely needs 10 000)"
            )
    if kind == "dae" and (b"<!ENTITY" in data or b"<!DOCTYPE" in data):
        raise UrdfError(f"{where}: declares a DOCTYPE or XML entities, which urdfcal refuses")
    try:
        mesh = trimesh.load(io.BytesIO(data), file_type=kind, force="mesh")
    except MemoryError:
        raise UrdfError(f"{where}: not enough memory to read it") from None
    except Exception as exc:  # trimesh raises assorted types on unreadable files
        message = " ".join(str(exc).split()) or type(exc).__name__
        raise UrdfError(f"{where}: cannot be read ({message})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise UrdfError(f"{where}: has no triangles")
    if len(mesh.faces) > MAX_TRIANGLES:
        raise UrdfError(
            f"{where}: has {len(mesh.faces):,} triangles, more than {MAX_TRIANGLES:,}, the most "
            "urdfcal checks: simplify it (a collision mesh rarely needs 10 000)"
        )
    if not np.all(np.isfinite(mesh.vertices)):
        raise UrdfError(f"{where}: has vertices that are not finite numbers")
    return mesh
