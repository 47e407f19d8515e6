""":func:`urdfcal.fit`, the one entry of every fit: what was loaded and read decides which.

- one chain (:func:`~urdfcal.api.load_robot`, :class:`Measurements`):
  :func:`~urdfcal.api.fit_chain`;
- an observer watching a tip (:func:`~urdfcal.observing.load_observer_robot`,
  :class:`Measurements`): :func:`~urdfcal.observing.fit_observer`;
- a tree of tips, with or without an observer (:func:`urdfcal.load_tree_robot`,
  :class:`TreeData`): :func:`fit_tree_options`;
- camera corners (:func:`~urdfcal.api.load_robot`, :class:`PixelMeasurements`, with
  :class:`PixelOptions`): :func:`~urdfcal.pixel_calibration.fit_pixel_data`.

Frames and units as :func:`~urdfcal.api.fit_chain`'s: the rows in the measurement frame
(the observer link's own for an observer), m and rad.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, overload

from urdfcal.api import Calibrated, FitOptions, ProgressFn, Robot, fit_chain
from urdfcal.data.measurements import Measurements
from urdfcal.data.tree_data import TreeData
from urdfcal.errors import MeasurementError
from urdfcal.robot.path import PathChain
from urdfcal.robot.tree import Tree

if TYPE_CHECKING:  # imported by the branch that fits them: a chain's fit starts lighter
    from urdfcal.data.corners import PixelMeasurements
    from urdfcal.identify.tree_calibrated import TreeCalibrated
    from urdfcal.pixel_calibration import PixelCalibrated, PixelOptions

#: FitOptions fields (with their defaults) that a tree fit does not take.
UNSUPPORTED = (
    ("method", "auto"),
    ("compliance", "auto"),
    ("probe", None),
    ("known_length", None),
    ("group_tol", 1e-5),
)


def fit_tree_options(
    tree: Tree, data: object, options: FitOptions, source: str = ""
) -> TreeCalibrated:
    """Fit ``tree`` to the rows ``data`` (:func:`urdfcal.read_tree_measurements`) with the
    fields of ``options`` that a tree fit takes; ``source`` names the URDF in the report
    and overlay (default: the tree's own file). Raises :class:`MeasurementError` with one
    line for a field set that it does not take, and as :func:`fit_tree` does."""
    if not isinstance(data, TreeData):
        raise MeasurementError(
            "a tree of several tips is fitted to urdfcal.read_tree_measurements(path, tree) "
            "rows (each row names its tip)"
        )
    from urdfcal.identify.tree_calibrated import fit_tree

    for name, default in UNSUPPORTED:
        if getattr(options, name) != default:
            raise MeasurementError(f"FitOptions.{name} is not available with several tips")
    return fit_tree(
        tree,
        data,
        world_T_base=options.known_base(),
        sigma_mm=options.sigma_mm,
        sigma_deg=options.sigma_deg,
        prior=options.prior(),
        model=options.model,
        free=tuple(options.free),
        fix=tuple(options.fix),
        holdout=options.holdout,
        seed=options.seed,
        source=source or str(tree.document.path),
        accept_poor_fit=options.accept_poor_fit,
        allow_unidentifiable=options.allow_unidentifiable,
        outlier_threshold=options.outlier_threshold,
        loss=options.loss,
        drop_outliers=options.drop_outliers,
        measured_frame=options.measured_frame,
        overlay_format=options.overlay_format,
    )


@overload
def fit(
    robot: Tree,
    data: TreeData,
    options: FitOptions | None = None,
    *,
    progress: ProgressFn | None = None,
) -> TreeCalibrated: ...
@overload
def fit(
    robot: Robot,
    data: PixelMeasurements,
    options: PixelOptions | None = None,
    *,
    progress: ProgressFn | None = None,
) -> PixelCalibrated: ...
@overload
def fit(
    robot: Robot,
    data: Measurements,
    options: FitOptions | None = None,
    *,
    progress: ProgressFn | None = None,
) -> Calibrated: ...
def fit(
    robot: Robot | Tree,
    data: Measurements | TreeData | PixelMeasurements,
    options: FitOptions | PixelOptions | None = None,
    *,
    progress: ProgressFn | None = None,
) -> Calibrated | TreeCalibrated | PixelCalibrated:
    """Identify ``robot`` from the train rows of ``data`` and build the corrected URDF
    (checked by forward kinematics) and its report; nothing is written. One chain, an
    observer watching a tip, a tree of tips (with or without an observer) or camera
    corners: the fit the robot and the data ask for (the module's list). Raises
    :class:`MeasurementError`, :class:`IdentificationError` or :class:`UrdfError` with one
    line; ``progress`` (steps, note) hears of the stages (not of a tree's or a pixel fit).

    >>> cal = fit(robot, data, FitOptions(model="full"))
    >>> cal.report["method"]["path"]
    'closed-form+refine'
    >>> tree = load_tree_robot("tests/fixtures/dual_arm.urdf", None, ["left_tool", "right_tool"])
    >>> rows = read_tree_measurements("tests/fixtures/dual_arm.csv", tree)
    >>> fit(tree, rows).report["tree"]["shared_joints"]
    ['torso_lift', 'torso_yaw']
    """
    if getattr(data, "kind", None) == "pixels" and isinstance(robot, Robot):
        from urdfcal.data.corners import PixelMeasurements
        from urdfcal.pixel_calibration import PixelOptions, fit_pixel_data

        if options is not None and not isinstance(options, PixelOptions):
            raise MeasurementError("a corners CSV (pixels) is fitted with urdfcal.PixelOptions")
        assert isinstance(data, PixelMeasurements)
        return fit_pixel_data(robot, data, options)
    if options is not None and not isinstance(options, FitOptions):
        raise MeasurementError("urdfcal.PixelOptions are for a corners CSV (pixels)")
    if isinstance(robot, Tree):
        return fit_tree_options(robot, data, FitOptions() if options is None else options)
    if not isinstance(data, Measurements):
        raise MeasurementError(
            "rows of several tips are fitted on urdfcal.load_tree_robot(path, base, tips)"
        )
    if isinstance(robot.chain, PathChain):
        from urdfcal.observing import fit_observer  # it calls fit_chain

        return fit_observer(robot, data, options, progress=progress)
    return fit_chain(robot, data, options, progress=progress)
