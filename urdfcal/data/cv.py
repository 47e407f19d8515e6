"""OpenCV, imported on first use: the camera extra (``pip install urdfcal[camera]``)."""

from __future__ import annotations

import os
from types import ModuleType

from urdfcal.errors import UrdfcalError

#: The largest image OpenCV decodes (pixels; its own default is 2**30): a small file that
#: declares a huge image is refused before any allocation.
MAX_IMAGE_PIXELS = 2**26


def cv2() -> ModuleType:
    """The ``cv2`` module; a one-line :class:`UrdfcalError` when OpenCV is not installed."""
    # read by OpenCV on its first decode (a user's own setting is kept)
    os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_IMAGE_PIXELS))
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
