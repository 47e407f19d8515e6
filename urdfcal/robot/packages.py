"""ROS package locations given on the command line (``--package-dir NAME=DIR``), for
``package://NAME/…`` mesh URIs and xacro's ``$(find NAME)``."""

from __future__ import annotations

import argparse
from pathlib import Path
from urllib.parse import unquote, urlparse

from urdfcal.errors import UrdfError


def package_dir(text: str) -> tuple[str, Path]:
    """argparse type of ``--package-dir NAME=DIR``: (NAME, DIR); DIR must be a folder."""
    name, sep, folder = text.partition("=")
    if not sep or not name or not folder:
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=DIR (e.g. ur_description=./ur)")
    path = Path(folder).expanduser()
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{folder!r} is not a folder")
    return name, path


def package_map(pairs: list[tuple[str, Path]] | None) -> dict[str, Path]:
    """The ``--package-dir`` pairs as {NAME: DIR}; a later pair for a name wins."""
    return dict(pairs or ())


def resolve_uri(uri: str, urdf_path: Path, packages: dict[str, Path]) -> Path:
    """The file a URDF ``filename`` URI names: ``package://NAME/rest`` under the
    ``--package-dir`` for NAME, else ``rest`` next to the URDF (or NAME/rest there, or in the
    URDF's parent folders, as for a package checked out beside it); a relative path next to
    the URDF; ``file://`` and absolute paths as written. A package or relative path must stay
    inside its folder once resolved (no ``..``, no symbolic link out). Raises UrdfError when
    a package is unknown and no such file is near the URDF, or when a path leaves its
    folder."""
    parsed = urlparse(uri)
    here = urdf_path.resolve().parent
    if parsed.scheme == "package":
        name, rest = parsed.netloc, unquote(parsed.path).lstrip("/")
        if name in packages:
            return _inside(packages[name], rest, uri, urdf_path)
        candidates = [here] + [folder / name for folder in (here, *here.parents)]
        for folder in candidates:
            if (folder / rest).exists():
                return _inside(folder, rest, uri, urdf_path)
        raise UrdfError(
            f"{urdf_path}: cannot resolve {uri}: package '{name}' is unknown; pass "
            f"--package-dir {name}=DIR"
        )
    if parsed.scheme == "file":
        return Path(unquote(parsed.path))
    if Path(unquote(uri)).is_absolute():
        return Path(unquote(uri))
    return _inside(here, unquote(uri), uri, urdf_path)


def _inside(folder: Path, rest: str, uri: str, urdf_path: Path) -> Path:
    """``folder / rest``, if it resolves (symbolic links followed) inside ``folder``."""
    path = folder / rest
    real, root = path.resolve(), folder.resolve()
    if not real.is_relative_to(root):
        raise UrdfError(
            f"{urdf_path.name}: {uri} resolves to {real}, outside {root}: urdfcal reads a "
            "package:// or relative mesh only inside its package folder (or the URDF's folder)"
        )
    return path
