"""OpenCV, imported on first use: the camera extra (``pip install urdfcal[camera]``)."""

from __future__ import annotations

from types import ModuleType

from urdfcal.errors import UrdfcalError


def cv2() -> ModuleType:
    """The ``cv2`` module; a one-line :class:`UrdfcalError` when OpenCV is not installed."""
    try:
        import cv2 as module
    except ImportError:
        raise UrdfcalError(
            "camera images need OpenCV: install urdfcal[camera] (pip install "
            "'urdfcal[camera]', i.e. opencv-python-headless>=4.8)"
        ) from None
    if not hasattr(module, "aruco"):
        raise UrdfcalError(
            f"OpenCV {module.__version__} lacks cv2.aruco: install urdfcal[camera] "
            "(opencv-python-headless>=4.8)"
        )
    return module
