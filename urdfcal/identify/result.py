"""What a fit returns: the :class:`Calibration` (the geometric model the URDF gets) and its
optional :class:`Compensation` (a compliance term with its own geometry), and the rank check
every identification stage ends with."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.closed_form import ClosedFormResult
from urdfcal.identify.compliance import Compliance
from urdfcal.identify.judge import Verdict
from urdfcal.identify.least_squares import RefineResult
from urdfcal.model.cpc import CpcModel

#: The advice of a rank error on tracker rows (before the --allow-unidentifiable way out).
MOVE = "measure poses that move these joints (see `urdfcal plan`), "


@dataclass(frozen=True)
class Compensation:
    """A compliance term and the geometry fitted jointly with it (models map joint values to
    world_T_tip, m, rad): ``model`` predicts the robot at the joint values
    ``compliance.deflect(q)`` of the readings q, not at q itself. ``dropped``: rows its own
    drop_outliers refit left out."""

    model: CpcModel
    targets: np.ndarray | None  # (K, 3) tip frame, m
    compliance: Compliance
    refinement: RefineResult
    dropped: tuple[dict, ...] = ()

    def deflect(self, q: np.ndarray) -> np.ndarray:
        """The joint values (N, n), rad or m, that ``model`` sees at the readings q."""
        return self.compliance.deflect(q)

    def deflected(self, data):
        """``data`` (Measurements or None) with the joint values ``model`` sees."""
        return None if data is None else replace(data, q=self.compliance.deflect(data.q))


@dataclass(frozen=True)
class Calibration:
    """Everything ``fit`` identified. Models map joint values to world_T_tip (m, rad).
    ``model`` is the purely geometric fit (the URDF ``fit`` writes); a compliance term, when
    one is found, is in ``compensation`` with its own geometry."""

    nominal: CpcModel  # the URDF's own kinematics with the fitted base
    nominal_targets: np.ndarray | None  # (K, 3) tip frame, m, fitted with the nominal model
    model: CpcModel  # the calibrated model
    targets: np.ndarray | None
    path: str  # "closed-form", "closed-form+refine" or "refine"
    reason: str
    closed_form: ClosedFormResult | None
    refinement: RefineResult | None
    world_T_base: np.ndarray | None = None  # (4, 4) the known measurement frame, if given
    measured_frame: str = "tip"  # "estimate": the model's tip is a frame fixed to the tip link
    selection: dict = field(default_factory=dict)  # what the model frees and why (report)
    compensation: Compensation | None = None  # the compliance term and its geometry
    dropped: tuple[dict, ...] = ()  # rows left out by drop_outliers (row, line, residual)
    verdict: Verdict | None = None  # the judge's, for tracker rows


def check_rank(refinement, allow_unidentifiable: bool, selection: dict, advice: str) -> None:
    """An IdentificationError naming the combinations the data leave undetermined (``advice``
    before the --allow-unidentifiable way out), unless allowed; the parameter counts go
    into ``selection``."""
    if refinement.rank < refinement.n_parameters and not allow_unidentifiable:
        missing = refinement.n_parameters - refinement.rank
        raise IdentificationError(
            f"the data do not determine {missing} parameter combination(s): "
            f"{'; '.join(refinement.unidentifiable)}; {advice}or pass --allow-unidentifiable "
            "to keep them nominal"
        )
    selection["effective_parameters"] = float(refinement.effective_parameters)
    selection["parameters"] = int(refinement.n_parameters)
