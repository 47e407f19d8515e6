"""The pixel kind of ``fit``: the kinematics, the camera mount, the board pose and (with
``fit_intrinsics``) the intrinsics, by least squares on reprojected board corners (pixels).

The model is a CPC model whose tip is the measured frame (``--measured-frame estimate``):
eye-in-hand (``camera_on="tip"``) its world is the board frame and its tip the camera;
with the camera fixed (``camera_on="world"``) its world is the camera frame and its tip the
board (see :mod:`urdfcal.identify.pixel_residuals`). Its base B is then the board's (or
the camera's) pose of joint frame 1 and its last link Vn the mount, so that the parameters
are the complete minimal set of tracker pose fits, with the same gauges. Two passes: the
nominal kinematics with only B and Vn (and the intrinsics) free, started from OpenCV's
PnP board poses; then the complete set from there. Each pass solves in the directions the
corners determine (the column-scaled SVD of the Jacobian at its start): directions below
its rank tolerance are an IdentificationError unless ``allow_unidentifiable`` (they keep
their start values).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from urdfcal.errors import IdentificationError
from urdfcal.identify.identifiability import analyse_jacobian
from urdfcal.identify.parameters import DIRECTIONS, Layout, blocks_for
from urdfcal.identify.pixel_residuals import CAMERA_ON, Corners, PixelLayout, evaluate
from urdfcal.identify.pixel_start import (
    board_poses,
    calibrate_camera,
    start_misfit,
    start_model,
)
from urdfcal.model.cpc import CpcModel
from urdfcal.model.pinhole import INTRINSIC_NAMES, CameraIntrinsics
from urdfcal.threads import one_thread

__all__ = ["PixelFit", "PixelPass", "fit_pixels", "image_rms"]

#: Tolerances of scipy's least squares (relative): noise-free corners converge to round-off.
TOLERANCE = 1e-15
MAX_EVALUATIONS = 200
#: Train corners a fit takes at most (the Jacobian, 2 rows of ~40 floats each, in memory).
MAX_CORNERS = 200_000
#: A start whose board poses misfit this many times those of the other camera placement,
#: and by more than WRONG_PLACEMENT_M (m RMS), means a wrong --camera-on.
WRONG_PLACEMENT = 10.0
WRONG_PLACEMENT_M = 0.01


@dataclass(frozen=True)
class PixelPass:
    """One least-squares pass: ``model`` (world_T_measured), ``intrinsics``, the parameter
    ``names`` and their ``std`` (NaN: not determined), ``sigma_px`` the residual std per
    pixel coordinate, ``rank`` / ``size`` of the Jacobian, ``evaluations``."""

    model: CpcModel
    intrinsics: CameraIntrinsics
    names: tuple[str, ...]
    std: np.ndarray
    sigma_px: float
    rank: int
    size: int
    evaluations: int

    @property
    def intrinsics_std(self) -> np.ndarray:
        """(9,) stds of the intrinsics vector (0 for entries held fixed)."""
        out = np.zeros(len(INTRINSIC_NAMES))
        for k, name in enumerate(INTRINSIC_NAMES):
            if f"camera.{name}" in self.names:
                out[k] = self.std[self.names.index(f"camera.{name}")]
        return out


@dataclass(frozen=True)
class PixelFit:
    """The result: ``calibrated`` and ``nominal`` passes, ``camera_on``, ``start`` the
    intrinsics the fit started from (given or calibrateCamera's), ``fit_intrinsics``."""

    calibrated: PixelPass
    nominal: PixelPass
    camera_on: str
    start: CameraIntrinsics
    fit_intrinsics: bool


def fit_pixels(
    template: CpcModel,
    data,
    *,
    camera_on: str = "tip",
    intrinsics: CameraIntrinsics | None = None,
    fit_intrinsics: bool = False,
    allow_unidentifiable: bool = False,
) -> PixelFit:
    """Fit ``template`` (the URDF's CPC model, base-link world) to the train corners
    ``data`` (:class:`urdfcal.data.corners.PixelMeasurements`). ``intrinsics``: given (and
    fitted further with ``fit_intrinsics``); without them they are fitted, starting from
    cv2.calibrateCamera on the same corners."""
    if camera_on not in CAMERA_ON:
        raise IdentificationError(f"unknown --camera-on {camera_on!r}; choose tip or world")
    if len(data.image) > MAX_CORNERS:
        raise IdentificationError(
            f"{len(data.image)} train corners: a pixel fit takes at most {MAX_CORNERS} (its "
            "Jacobian is held in memory); a few dozen images determine the parameters"
        )
    if intrinsics is None:
        intrinsics, fit_intrinsics = calibrate_camera(Corners.of(data), data.image_size), True
    corners = Corners.of(data)
    images, camera_T_board = board_poses(corners, intrinsics)
    start = _checked_start(template, corners.q[images], camera_T_board, camera_on)
    free = tuple(range(len(INTRINSIC_NAMES))) if fit_intrinsics else ()
    last = start.joint_names[-1]
    mount = tuple(f"{last}.{d}" for d in DIRECTIONS)
    layout = PixelLayout(
        Layout(start, blocks_for(start, True, mount), None, None), intrinsics.values, free
    )
    # the base and the whole mount may share a direction (a slide along parallel first and
    # last axes, as on a SCARA): the nominal pass keeps such a direction at its start
    nominal = _solve(layout, corners, camera_on, data.image_size, True)
    layout = PixelLayout(
        Layout(nominal.model, blocks_for(nominal.model, True), None, None),
        nominal.intrinsics.values,
        free,
    )
    calibrated = _solve(layout, corners, camera_on, data.image_size, allow_unidentifiable)
    return PixelFit(calibrated, nominal, camera_on, intrinsics, fit_intrinsics)


def _checked_start(
    template: CpcModel, q: np.ndarray, camera_T_board: np.ndarray, camera_on: str
) -> CpcModel:
    """:func:`start_model`, or an IdentificationError when the board poses fit the other
    camera placement far better (a wrong ``--camera-on``)."""
    start = start_model(template, q, camera_T_board, camera_on)
    other = "world" if camera_on == "tip" else "tip"
    misfit = start_misfit(start, q, camera_T_board, camera_on)
    other_misfit = start_misfit(
        start_model(template, q, camera_T_board, other), q, camera_T_board, other
    )
    if misfit > WRONG_PLACEMENT * other_misfit and misfit > WRONG_PLACEMENT_M:
        raise IdentificationError(
            f"the board poses fit --camera-on {other} far better than --camera-on {camera_on} "
            f"({other_misfit * 1000:.3g} against {misfit * 1000:.3g} mm RMS): check --camera-on "
            "(tip: the camera on the tip link; world: the camera fixed, the board on the tip)"
        )
    return start


def _names(layout: PixelLayout) -> tuple[str, ...]:
    kinematic = [name for block in layout.kinematics.blocks for name in block.names]
    return tuple(kinematic + [f"camera.{INTRINSIC_NAMES[k]}" for k in layout.free])


def _solve(
    layout: PixelLayout, corners: Corners, camera_on: str, size, allow_unidentifiable: bool
) -> PixelPass:
    """One pass from θ = 0, in the identifiable directions of the Jacobian there."""
    z0, J0 = evaluate(layout, corners, np.zeros(layout.size), camera_on)
    if np.any(np.abs(z0) >= 1e6):
        raise IdentificationError(
            "board corners fall behind the camera at the start of the fit: check --camera-on "
            "(tip: the camera on the tip link; world: the camera fixed, the board on the tip)"
        )
    analysis = analyse_jacobian(J0)
    names = _names(layout)
    if analysis.rank < layout.size and not allow_unidentifiable:
        null = analysis.null[:, 0]
        top = [names[i] for i in np.argsort(-np.abs(null))[:3]]
        raise IdentificationError(
            f"the corners do not determine {layout.size - analysis.rank} parameter "
            f"combination(s) (chiefly {', '.join(top)}): add images in other configurations "
            "or pass --allow-unidentifiable"
        )
    basis = analysis.whitened  # (size, rank): a unit step is one std at unit pixel noise

    def fun(y):
        return evaluate(layout, corners, basis @ y, camera_on, jacobian=False)

    def jac(y):
        return evaluate(layout, corners, basis @ y, camera_on)[1] @ basis

    with one_thread():  # small products: a second BLAS thread only waits on busy cores
        solution = scipy.optimize.least_squares(
            fun,
            np.zeros(basis.shape[1]),
            jac=jac,
            method="lm",
            xtol=TOLERANCE,
            ftol=TOLERANCE,
            gtol=TOLERANCE,
            max_nfev=MAX_EVALUATIONS,
        )
    moved = layout.moved(basis @ solution.x)
    z, J = evaluate(moved, corners, np.zeros(layout.size), camera_on)
    dof = max(len(z) - analysis.rank, 1)
    sigma = float(np.sqrt(z @ z / dof))
    final = analyse_jacobian(J)
    std = sigma * np.linalg.norm(final.whitened, axis=1)
    participation = np.linalg.norm((final.null * final.scale[:, None]), axis=1)
    std[participation > 1e-4] = np.nan
    model, values = moved.apply(np.zeros(layout.size))
    return PixelPass(
        model,
        CameraIntrinsics(size[0], size[1], values),
        names,
        std,
        sigma,
        final.rank,
        layout.size,
        int(solution.nfev),
    )


def image_rms(
    model: CpcModel, intrinsics: CameraIntrinsics, data, camera_on: str
) -> tuple[np.ndarray, float]:
    """(per image (M,), overall) RMS reprojection error per pixel coordinate, px, of the
    corners ``data`` under ``model`` and ``intrinsics`` (NaN for an image with a corner
    behind the camera)."""
    return frames_rms(model.fk(np.asarray(data.q, float)), intrinsics, data, camera_on)


def frames_rms(
    world_T_measured: np.ndarray, intrinsics: CameraIntrinsics, data, camera_on: str
) -> tuple[np.ndarray, float]:
    """:func:`image_rms` for the measured frames (M, 4, 4) of the images, m, in the world
    (the board frame for ``camera_on="tip"``, the camera frame for ``"world"``)."""
    from urdfcal.identify.pixel_residuals import camera_points
    from urdfcal.model.pinhole import project

    corners = Corners.of(data)
    P = camera_points(world_T_measured, corners, camera_on)
    e = project(P, intrinsics.values).uv - corners.uv
    squares = np.bincount(corners.image, (e * e).sum(axis=1), minlength=len(corners.q))
    counts = np.bincount(corners.image, minlength=len(corners.q))
    per_image = np.sqrt(squares / np.maximum(2 * counts, 1))
    return per_image, float(np.sqrt(np.sum(squares) / max(2 * len(e), 1)))
