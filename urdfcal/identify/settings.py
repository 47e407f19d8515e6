"""The options of a fit (``urdfcal fit``'s flags, as :func:`~urdfcal.identify.calibrate.
calibrate` takes them) and their one validation against the kind of the train rows.

Every bad combination is one :class:`~urdfcal.errors.IdentificationError` with one line,
raised by :meth:`FitSettings.validate` before any stage runs."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from urdfcal.errors import IdentificationError
from urdfcal.identify.noise import checked_stds
from urdfcal.identify.prior import Prior
from urdfcal.model.frames import MEASURED_FRAMES

METHODS = ("auto", "closed-form", "refine")
MODELS = ("auto", "full", "offsets")
COMPLIANCE = ("auto", "on", "off")


@dataclass(frozen=True)
class FitSettings:
    """What a fit frees and how it weighs the rows (see :func:`~urdfcal.identify.calibrate.
    calibrate` for each option). ``sigma_mm`` in mm (three: x, y, z of a camera), ``sigma_deg``
    in degrees; ``world_T_base`` (4, 4), m, the base link in the measurement frame;
    ``probe`` (3,) m in the tip link frame; ``known_length`` (id, id, m)."""

    method: str = "auto"
    group_tol: float = 1e-5
    sigma_mm: float | tuple[float, float, float] | None = None
    sigma_deg: float | None = None
    loss: str = "linear"
    outlier_threshold: float = 3.0
    allow_unidentifiable: bool = False
    model: str = "auto"
    prior: Prior | None = None
    free: tuple[str, ...] = ()
    fix: tuple[str, ...] = ()
    compliance: str = "auto"
    drop_outliers: bool = False
    progress: Callable[[str], None] | None = None
    world_T_base: np.ndarray | None = None
    measured_frame: str = "tip"
    probe: np.ndarray | None = None
    known_length: tuple[str, str, float] | None = None
    accept_poor_fit: bool = False

    @property
    def estimate(self) -> bool:
        """Whether the measured frame is fitted as a frame fixed to the tip link."""
        return self.measured_frame == "estimate"

    @property
    def default_model(self) -> bool:
        """``model="auto"`` with nothing set by hand: the model is chosen from the data."""
        return self.model == "auto" and self.prior is None and not self.free and not self.fix

    def note(self, text: str) -> None:
        """Pass a one-line note on a long step to ``progress``, if any."""
        if self.progress is not None:
            self.progress(text)

    def validate(self, train) -> None:
        """Raise IdentificationError (one line) for an unknown choice or a combination that
        cannot work with the train rows ``train`` (Measurements: their kind and count);
        NoiseStdError for noise stds that are not positive."""
        checked_stds(self.sigma_mm, self.sigma_deg)
        self._check_choices()
        kind = getattr(train, "contact_kind", None)
        if kind is None and (self.probe is not None or self.known_length is not None):
            flag = "--probe" if self.probe is not None else "--known-length"
            raise IdentificationError(
                f"{flag} is for plane or point contact data; these are {train.kind} data"
            )
        if kind is not None:
            self._check_contact(train)
        else:
            self._check_tracker(train)

    def _check_choices(self) -> None:
        for value, allowed, what in (
            (self.method, METHODS, "method"),
            (self.model, MODELS, "model"),
            (self.compliance, COMPLIANCE, "compliance"),
            (self.measured_frame, MEASURED_FRAMES, "measured frame"),
        ):
            if value not in allowed:
                raise IdentificationError(
                    f"unknown {what} '{value}'; choose one of {', '.join(allowed)}"
                )

    def _check_contact(self, train) -> None:
        """Plane / point contact rows fit the complete set in the base link frame."""
        kind = train.contact_kind
        if self.estimate:
            raise IdentificationError(
                f"--measured-frame estimate needs full poses; these are {train.kind} contact "
                "data, whose probe point is already free on the tip link (reported as "
                "probe_xyz_m): leave the flag out"
            )
        for given, flag in (
            (self.method == "closed-form", "--method closed-form (it needs full poses)"),
            (self.model == "offsets", "--model offsets"),
            (self.prior is not None, "--prior-mm / --prior-deg"),
            (bool(self.free) or bool(self.fix), "--free / --fix"),
            (self.compliance == "on", "--compliance on"),
            (self.world_T_base is not None, "--world-T-base (the planes' frame is the base link)"),
        ):
            if given:
                raise IdentificationError(
                    f"{flag} is not available for {kind} contact data, which fit the complete "
                    "minimal set in the base link frame: leave it out"
                )

    def _check_tracker(self, train) -> None:
        """Tracker rows (poses, tip points, targets)."""
        if self.estimate and train.poses is None:
            raise IdentificationError(
                f"--measured-frame estimate needs full poses; these are {train.kind} data, "
                "whose measured points are already free on the tip link (plain x, y, z: the "
                "tip origin is moved onto the point; target columns x_<id>, y_<id>, z_<id> "
                "keep the tool joints and report each offset): leave the flag out"
            )
        if len(train.q) < 2:
            raise IdentificationError(
                f"{train.path}: {'only 1 train row' if len(train.q) else 'no train rows'}; "
                "calibration needs at least 2 (check the split column and --holdout)"
            )
        custom = not self.default_model or self.compliance == "on"
        if self.method == "closed-form" and (custom or self.drop_outliers):
            raise IdentificationError(
                "--method closed-form identifies the complete model only: drop --model, "
                "--prior-*, --free, --fix, --compliance on and --drop-outliers, or use "
                "--method auto"
            )
        if self.method == "closed-form" and train.poses is None:
            raise IdentificationError(
                "the closed form needs full poses (x, y, z, qx, qy, qz, qw); these data are "
                "positions only: use --method refine (or auto)"
            )
