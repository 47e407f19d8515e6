"""urdfcal: kinematic calibration of serial robot arms from a URDF.

Layers, in one direction: :mod:`urdfcal.chain` (read the URDF) →
:mod:`urdfcal.cpc` (the CPC model) → :mod:`urdfcal.identify` (closed form, least
squares) → :mod:`urdfcal.export` (edit the URDF XML). Only the CLI writes files.
"""

from urdfcal.errors import (
    IdentificationError,
    MeasurementError,
    OutputError,
    UrdfcalError,
    UrdfError,
)

__version__ = "0.1.0"

__all__ = [
    "IdentificationError",
    "MeasurementError",
    "OutputError",
    "UrdfError",
    "UrdfcalError",
    "__version__",
]
