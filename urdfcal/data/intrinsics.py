"""Camera intrinsics files: ROS ``CameraInfo`` YAML and OpenCV ``FileStorage`` YAML.

Read (:func:`read_intrinsics`): a ROS CameraInfo YAML as ``camera_calibration_parsers``
writes it (``image_width``, ``image_height``, ``camera_matrix.data`` (9, row-major),
``distortion_model: plumb_bob`` and ``distortion_coefficients.data`` k1 k2 p1 p2 k3), or
OpenCV's FileStorage YAML (a ``%YAML:1.0`` header, ``camera_matrix`` and
``distortion_coefficients`` as ``!!opencv-matrix`` maps with ``rows``, ``cols``, ``dt``,
``data``, and ``image_width`` / ``image_height``). Both are parsed by PyYAML's safe loader
(the OpenCV tag becomes a plain mapping: nothing is ever run). Pixels and unitless
distortion, as :class:`urdfcal.model.pinhole.CameraIntrinsics` holds them.

Write (:func:`camera_info_yaml`): the CameraInfo YAML text of intrinsics, with the identity
rectification and the projection matrix ``[K | 0]`` of a monocular camera.
"""

from __future__ import annotations

import os
import re
from functools import cache

import numpy as np

from urdfcal.errors import MeasurementError
from urdfcal.inputs import MAX_YAML_BYTES, read_input, safe_yaml_loader
from urdfcal.model.pinhole import CameraIntrinsics

__all__ = ["camera_info_yaml", "check_resolution", "read_intrinsics"]

_HEADER = re.compile(r"\A(\ufeff)?%YAML[: ]1\.[0-9]+[^\n]*\n")
_OPENCV_TAG = "tag:yaml.org,2002:opencv-matrix"
_FLOAT_1_2 = r"^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?$"
_MODELS = ("plumb_bob", "rational_polynomial")
_MATRIX_KEYS = ("camera_matrix", "cameraMatrix", "K")
_DISTORTION_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D")


@cache
def _loader():
    """urdfcal's safe YAML loader (:func:`~urdfcal.inputs.safe_yaml_loader`), reading
    OpenCV's ``!!opencv-matrix`` as a plain mapping (yaml is imported only when a file is
    read: ``fit`` on other data never pays for it)."""

    class Loader(safe_yaml_loader()):  # type: ignore[misc]
        pass

    Loader.add_constructor(_OPENCV_TAG, lambda loader, node: loader.construct_mapping(node, True))
    # YAML 1.2 numbers such as 1e-05 (as yaml-cpp writes them), which YAML 1.1 reads as text
    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float", re.compile(_FLOAT_1_2), list("-+0123456789.")
    )
    return Loader


def read_intrinsics(path: str | os.PathLike[str]) -> CameraIntrinsics:
    """The intrinsics in a CameraInfo or OpenCV YAML file. Raises :class:`MeasurementError`
    (one line naming the file and key) for a file that is not one of them."""
    name = os.fspath(path)
    try:
        raw = read_input(name, limit=MAX_YAML_BYTES, what="a YAML file", error=MeasurementError)
    except FileNotFoundError:
        raise MeasurementError(f"{name}: no such file") from None
    except IsADirectoryError:
        raise MeasurementError(f"{name}: is a directory, expected an intrinsics YAML") from None
    except OSError as error:
        raise MeasurementError(f"{name}: cannot read the file ({error.strerror})") from None
    import yaml

    try:
        text = raw.decode("utf-8-sig")
        document = yaml.load(_HEADER.sub("", text, count=1), Loader=_loader())  # noqa: S506
    except (UnicodeDecodeError, yaml.YAMLError) as error:
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise MeasurementError(f"{name}: not a YAML intrinsics file ({first})") from None
    except RecursionError:
        raise MeasurementError(f"{name}: its YAML is nested too deeply to read") from None
    if not isinstance(document, dict):
        raise MeasurementError(
            f"{name}: expected a CameraInfo or OpenCV YAML mapping (image_width, image_height, "
            "camera_matrix, distortion_coefficients)"
        )
    return _intrinsics(name, document)


def _intrinsics(name: str, document: dict) -> CameraIntrinsics:
    width, height = (_size(name, document, key) for key in ("image_width", "image_height"))
    K = _matrix(name, document, _MATRIX_KEYS, 9).reshape(3, 3)
    model = document.get("distortion_model", "plumb_bob")
    if model not in _MODELS:
        raise MeasurementError(
            f"{name}: distortion_model {model!r} is not supported; urdfcal's camera model is "
            "plumb_bob (k1, k2, p1, p2, k3)"
        )
    distortion = _matrix(name, document, _DISTORTION_KEYS, None)
    if len(distortion) not in (4, 5, 8) or np.any(distortion[5:] != 0.0):
        raise MeasurementError(
            f"{name}: {len(distortion)} distortion coefficients; expected k1, k2, p1, p2 "
            "[, k3] (plumb_bob; rational terms k4-k6 must be 0)"
        )
    if K[0, 1] != 0.0 or np.any(K[2] != (0.0, 0.0, 1.0)) or K[1, 0] != 0.0:
        raise MeasurementError(
            f"{name}: camera_matrix must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew)"
        )
    if not (K[0, 0] > 0.0 and K[1, 1] > 0.0):
        raise MeasurementError(f"{name}: camera_matrix focal lengths must be positive")
    return CameraIntrinsics.from_matrix(width, height, K, distortion)


def _size(name: str, document: dict, key: str) -> int:
    value = document.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise MeasurementError(f"{name}: {key} must be a positive integer (pixels), got {value!r}")
    return value


def _matrix(name: str, document: dict, keys: tuple[str, ...], size: int | None) -> np.ndarray:
    key = next((k for k in keys if k in document), None)
    if key is None:
        raise MeasurementError(f"{name}: no {keys[0]} key")
    value = document[key]
    data = value.get("data") if isinstance(value, dict) else value
    if not isinstance(data, list) or not all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in data
    ):
        raise MeasurementError(f"{name}: {key}.data must be a list of numbers")
    array = np.asarray(data, dtype=float)
    if not np.all(np.isfinite(array)) or (size is not None and len(array) != size):
        raise MeasurementError(
            f"{name}: {key}.data must hold {size or 'only'} finite numbers, got {len(array)}"
        )
    return array


def check_resolution(intrinsics: CameraIntrinsics, size: tuple[int, int], what: str) -> None:
    """Error unless the intrinsics are for images of ``size`` (width, height) pixels."""
    if (intrinsics.width, intrinsics.height) != tuple(size):
        raise MeasurementError(
            f"the intrinsics are for {intrinsics.width}x{intrinsics.height} images, {what} "
            f"has {size[0]}x{size[1]}: give the intrinsics of this camera at this resolution"
        )


def camera_info_yaml(intrinsics: CameraIntrinsics, camera_name: str = "camera") -> str:
    """The ROS CameraInfo YAML text (``camera_calibration_parsers``' layout) of intrinsics;
    numbers written with 17 significant digits (read back exactly)."""
    K = intrinsics.matrix
    P = np.hstack([K, np.zeros((3, 1))])

    def block(rows: int, cols: int, values: np.ndarray) -> str:
        data = ", ".join(repr(float(x)) for x in np.ravel(values))
        return f"\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]"

    return (
        f"image_width: {intrinsics.width}\n"
        f"image_height: {intrinsics.height}\n"
        f"camera_name: {camera_name}\n"
        f"camera_matrix:{block(3, 3, K)}\n"
        "distortion_model: plumb_bob\n"
        f"distortion_coefficients:{block(1, 5, intrinsics.distortion)}\n"
        f"rectification_matrix:{block(3, 3, np.eye(3))}\n"
        f"projection_matrix:{block(3, 4, P)}\n"
    )
