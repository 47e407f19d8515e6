"""One exception family for everything a user can get wrong.

The CLI catches :class:`UrdfcalError`, prints its one-line message and exits with
status 2; any other exception is a bug (exit status 1).
"""

from __future__ import annotations


class UrdfcalError(Exception):
    """Base class: a problem with the user's input, data or options (exit status 2)."""


class UrdfError(UrdfcalError):
    """The URDF cannot be read, or its chain cannot be calibrated."""


class MeasurementError(UrdfcalError):
    """The measurements file is malformed (names the row and column where possible)."""


class NoiseStdError(MeasurementError, ValueError):
    """A noise std (``sigma_mm``, ``sigma_deg``) that is not a positive number, or a wrong
    count of them; a ValueError too, as a bad argument of a library call."""


class IdentificationError(UrdfcalError):
    """The data cannot determine the model (a joint that never moves, rank deficiency...)."""


class PoorFitError(IdentificationError):
    """The fitted residuals cannot come from this robot (mixed-up data, a moved tracker)."""


class OutputError(UrdfcalError):
    """An output cannot be written (folder missing, would overwrite an input or a file)."""


class ReportError(UrdfcalError):
    """A fit report given as input cannot be used (missing, not JSON, bad world_T_base)."""


class RecordingError(UrdfcalError):
    """A ROS recording cannot be read or gives no measurement rows (names topic or frame)."""


class OverlayError(UrdfcalError):
    """The chain cannot be written in the requested calibration overlay layout."""


class CellError(UrdfcalError):
    """A cell geometry file (plates, fixed points: ``plan --cells``) cannot be used."""


class CompensationError(UrdfcalError):
    """A compensation file (``fit --compensation``) cannot be used, or cannot be applied."""


class ImageError(UrdfcalError):
    """A board spec, a folder of camera images or its joints CSV cannot be used."""
