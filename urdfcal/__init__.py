"""urdfcal: kinematic calibration of serial robot arms from a URDF.

Layers, in one direction: :mod:`urdfcal.chain` (read the URDF) →
:mod:`urdfcal.cpc` (the CPC model) → :mod:`urdfcal.identify` (closed form, least
squares) → :mod:`urdfcal.export` (edit the URDF XML) → :mod:`urdfcal.api` (the public
functions below, which return objects and bytes) → :mod:`urdfcal.cli` (parse, call,
print). Only :meth:`Calibrated.write` and the ``write_*`` methods write files.

>>> import urdfcal
>>> robot = urdfcal.load_robot("sample_robots/puma560.urdf")  # doctest: +SKIP
>>> data = urdfcal.read_measurements("sample_robots/puma560.csv", robot)  # doctest: +SKIP
>>> cal = urdfcal.fit(robot, data, urdfcal.FitOptions(model="auto"))  # doctest: +SKIP

The public names are imported on first use, so ``import urdfcal`` stays quick.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from urdfcal.errors import (
    IdentificationError,
    MeasurementError,
    OutputError,
    UrdfcalError,
    UrdfError,
)

__version__ = "0.1.0"

#: Public name -> the module that defines it (imported on first access).
_LAZY = {
    "Calibrated": "urdfcal.api",
    "FitOptions": "urdfcal.api",
    "Outputs": "urdfcal.api",
    "Robot": "urdfcal.api",
    "Written": "urdfcal.api",
    "fit": "urdfcal.api",
    "load_robot": "urdfcal.api",
    "read_measurements": "urdfcal.api",
    "Measurements": "urdfcal.measurements",
    "CheckResult": "urdfcal.checking",
    "Reference": "urdfcal.checking",
    "check": "urdfcal.checking",
    "read_reference": "urdfcal.checking",
}

__all__ = [
    "Calibrated",
    "CheckResult",
    "FitOptions",
    "IdentificationError",
    "MeasurementError",
    "Measurements",
    "OutputError",
    "Outputs",
    "Reference",
    "Robot",
    "UrdfError",
    "UrdfcalError",
    "Written",
    "__version__",
    "check",
    "fit",
    "load_robot",
    "read_measurements",
    "read_reference",
]

if TYPE_CHECKING:
    from urdfcal.api import (
        Calibrated,
        FitOptions,
        Outputs,
        Robot,
        Written,
        fit,
        load_robot,
        read_measurements,
    )
    from urdfcal.checking import CheckResult, Reference, check, read_reference
    from urdfcal.measurements import Measurements


def __getattr__(name: str) -> Any:
    """The public API's names, each imported from its module on first use."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'urdfcal' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
