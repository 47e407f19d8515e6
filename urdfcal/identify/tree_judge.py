"""The judge of a fit of several tips (:mod:`urdfcal.identify.tree_fit`), tip by tip, with
the single chain's functions (:mod:`urdfcal.identify.judge`).

Each tip is judged as one chain is: its train rows under its fitted chain
(``fit.models[k]``) against its nominal chain registered on its own rows (the single
chain's :func:`~urdfcal.identify.register.nominal_with_base`, a known ``world_T_base`` as
given), with the tree's noise stds, its rows over the outlier threshold
(:func:`~urdfcal.identify.consensus.row_outliers`) and the tree fit's convergence: the
residuals, the reach, the change within its train ranges, the step over its rows' order
and the mix-ups of its rows (:func:`~urdfcal.identify.judge.judge_fit`). A joint is unseen
(:func:`~urdfcal.identify.excitation.unseen_joints`) when the rows of every tip that moves
it see it below MIN_MOTION_SNR noise stds in all (the root of the sum of squares over the
tips).

A tree adds one finding: each branch's mount is free in all six directions, so a fit can
place an arm anywhere and leave small residuals on rows that are another arm's. A tip whose
nominal chain misses its rows by more than CHANGE_FRACTION of the reach with its base
fitted to them alone, and whose fit moves the tip by as much, was placed elsewhere rather
than calibrated (one chain would write such a change into its tip: a measured frame that
far off the tip link is ``--measured-frame estimate``'s); the likely cause, when the
nominal chain of another tip (same joint count) fits the rows MIX_UP_GAIN times better, is
that the rows measure that tip. Frames: the
measurement (world) frame, m; angles rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from urdfcal.identify import tree_fit
from urdfcal.identify.consensus import row_outliers
from urdfcal.identify.excitation import CONSTANT, MIN_MOTION_SNR, UnseenJoint, unseen_joints
from urdfcal.identify.judge import CHANGE_FRACTION, Verdict, judge_fit
from urdfcal.identify.mix_ups import MIX_UP_GAIN, nominal_fit
from urdfcal.identify.register import nominal_with_base
from urdfcal.identify.tree_fit import TreeFit
from urdfcal.identify.tree_layout import tree_models
from urdfcal.model.cpc import CpcModel
from urdfcal.robot.tree import Tree


@dataclass(frozen=True)
class TipRefinement:
    """What the judge reads of a tip's least squares (the fields of
    :class:`~urdfcal.identify.refine_result.RefineResult` it uses): ``sigma`` the tree's
    noise stds (m, then rad), ``sigma_mm`` / ``sigma_deg`` the same in mm / deg (the RMS
    of the three axes' when the position has one per axis; None for positions),
    ``outliers`` the tip's train rows over the threshold (``row``, ``line``,
    ``normalised_residual``)."""

    sigma: tuple[float, ...]
    sigma_mm: float
    sigma_deg: float | None
    converged: bool
    message: str
    outliers: tuple[dict, ...] = ()


@dataclass(frozen=True)
class TipCalibration:
    """One tip of a tree fit as the judge reads a single chain's
    :class:`~urdfcal.identify.result.Calibration`: ``nominal`` its chain with the base
    registered on its rows, ``model`` its fitted chain (world = the measurement frame),
    the target offsets of each ((K, 3) tip frame, m; None unless target data)."""

    nominal: CpcModel
    nominal_targets: np.ndarray | None
    model: CpcModel
    targets: np.ndarray | None
    refinement: TipRefinement
    dropped: tuple[dict, ...] = ()


@dataclass(frozen=True)
class TreeVerdict:
    """The judge's verdict on every tip (``verdicts[k]`` of ``tips[k]``), the joints no
    tip's rows see (``unseen``) and each tip's train rows over the outlier threshold
    (``outliers[k]``: ``row``, ``line``, ``normalised_residual``)."""

    tips: tuple[str, ...]
    verdicts: tuple[Verdict, ...]
    unseen: tuple[UnseenJoint, ...] = ()
    outliers: tuple[tuple[dict, ...], ...] = ()

    @property
    def poor(self) -> bool:
        return any(v.poor for v in self.verdicts)

    @property
    def mixed_up(self) -> bool:
        return any(v.mixed_up for v in self.verdicts)

    def summary(self) -> str:
        """One line: each poor tip's findings and likely cause, naming the tip."""
        return " | ".join(
            f"tip '{tip}': {v.summary()}" for tip, v in zip(self.tips, self.verdicts) if v.poor
        )

    def message(self) -> str:
        """The error line: :meth:`summary` and the way out."""
        return f"{self.summary()} (nothing written; --accept-poor-fit writes it anyway)"

    def accepted(self) -> TreeVerdict:
        """The verdict written anyway (``--accept-poor-fit``): each poor tip's is accepted."""
        verdicts = tuple(replace(v, accepted=v.poor) for v in self.verdicts)
        return replace(self, verdicts=verdicts)


def tip_calibration(
    tree: Tree,
    fit: TreeFit,
    k: int,
    train,
    world_T_base: np.ndarray | None = None,
    threshold: float = 3.0,
    dropped: tuple[dict, ...] = (),
    estimate: bool = False,
) -> TipCalibration:
    """Tip k of ``fit`` on its train rows ``train`` (q in chain k's order) as a single
    chain's calibration (see the module docstring); rows whose normalised residual exceeds
    ``threshold`` noise stds are its outliers; ``dropped``: its rows the fit left out;
    ``estimate``: its nominal chain's measured frame is fitted too, as the fit's is."""
    template = CpcModel.from_chain(tree.chains[k])
    if estimate:  # the measured frame is free: a link Vn like the others
        template = replace(template, tip_on_last_joint=False)
    try:
        nominal, nominal_targets = nominal_with_base(template, train, world_T_base, estimate)
    except (ValueError, np.linalg.LinAlgError):  # too few rows of its own: the tree's base
        nominal = tree_models(tree, fit.world_T_base)[k]
        nominal_targets = fit.targets[k] if fit.targets else None
    sigma = tuple(fit.sigma)
    pose = train.poses is not None
    position = np.array(sigma[:-1] if pose else sigma)  # one std, or one per axis
    refinement = TipRefinement(
        sigma=sigma,
        sigma_mm=1000.0 * float(np.sqrt(np.mean(position**2))),
        sigma_deg=float(np.degrees(sigma[-1])) if pose else None,
        converged=fit.converged,
        message=(
            f"Levenberg-Marquardt did not settle in {tree_fit.MAX_STEPS} steps"
            if fit.stalled
            else f"the noise stds did not settle in {fit.rounds} fits"
        ),
    )
    targets = fit.targets[k] if fit.targets else None
    calibration = TipCalibration(
        nominal, nominal_targets, fit.models[k], targets, refinement, tuple(dropped)
    )
    value = row_outliers(calibration, train)
    outliers = tuple(
        {"row": int(r), "line": int(train.lines[r]), "normalised_residual": float(value[r])}
        for r in np.flatnonzero(value > threshold)
    )
    return replace(calibration, refinement=replace(refinement, outliers=outliers))


def judge_tree(
    tree: Tree,
    fit: TreeFit,
    train: list,
    world_T_base: np.ndarray | None = None,
    threshold: float = 3.0,
    dropped: list | None = None,
    estimate: bool = False,
    *,
    kept: list | None = None,
) -> TreeVerdict:
    """Judge every tip of ``fit`` on its train rows ``train[k]`` less its ``dropped[k]``
    rows (see the module docstring). The joints are judged for excitation, on the ``kept``
    rows fitted (default ``train``), only when no mix-up explains a tip's residuals (as for
    one chain)."""
    dropped = dropped or [()] * len(train)
    calibrations = [
        tip_calibration(tree, fit, k, rows, world_T_base, threshold, dropped[k], estimate)
        for k, rows in enumerate(train)
    ]
    verdicts = tuple(
        _placed_elsewhere(tree, k, rows, judge_fit(cal, rows, tree.chains[k]))
        for k, (cal, rows) in enumerate(zip(calibrations, train, strict=True))
    )
    outliers = tuple(cal.refinement.outliers for cal in calibrations)
    verdict = TreeVerdict(tree.tips, verdicts, outliers=outliers)
    if verdict.mixed_up:
        return verdict
    unseen = _unseen(tree, calibrations, kept or train, verdicts)
    return replace(verdict, unseen=tuple(unseen))


def _placed_elsewhere(tree: Tree, k: int, rows, verdict: Verdict) -> Verdict:
    """``verdict`` of tip k with the tree's finding (see the module docstring) when its
    nominal error and its change are both over CHANGE_FRACTION of the reach."""
    figures = verdict.figures
    bound = CHANGE_FRACTION * figures["reach_m"] * 1000.0  # mm
    nominal, change = figures["nominal_rms_mm"], figures["change_rms_mm"]
    if nominal <= bound or change <= bound:
        return verdict
    finding = (
        f"the nominal URDF misses the rows by {nominal:.4g} mm RMS with its base fitted to "
        f"them alone, over {CHANGE_FRACTION:.0%} of the reach ({bound:.4g} mm), and the fit "
        f"moves the tip by {change:.4g} mm RMS: it placed the branch elsewhere rather than "
        "calibrating it (rows of another tip or robot, or a measured frame off the tip link: "
        "--measured-frame estimate)"
    )
    other = _other_tip(tree, k, rows)
    return replace(
        verdict,
        poor=True,
        findings=(*verdict.findings, finding),
        cause=other or verdict.cause,
        mixed_up=verdict.mixed_up or other is not None,
    )


def _other_tip(tree: Tree, k: int, rows) -> str | None:
    """The rows of tip k measuring another tip: that tip's nominal chain (same joint count,
    base fitted) fits them MIX_UP_GAIN times better than tip k's; else None."""
    given = nominal_fit(CpcModel.from_chain(tree.chains[k]), rows)
    best = None
    for j, chain in enumerate(tree.chains):
        if j == k or chain.n != tree.chains[k].n:
            continue
        errors = nominal_fit(CpcModel.from_chain(chain), rows)
        gains = [g / max(e, 1e-12) for g, e in zip(given, errors) if g is not None]
        if max(gains) >= MIX_UP_GAIN and min(gains) >= 1.0:
            if best is None or errors[0] < best[1]:
                best = (j, errors[0])
    if best is None:
        return None
    return (
        f"the rows of tip '{tree.tips[k]}' measure '{tree.tips[best[0]]}' (check the tip "
        f"column; then its nominal chain fits them to {1000 * best[1]:.3g} mm RMS)"
    )


def _unseen(tree: Tree, calibrations: list, train: list, verdicts) -> list[UnseenJoint]:
    """The joints whose motion no tip's rows see: unseen (or constant) in the rows of every
    tip whose chain holds them, below MIN_MOTION_SNR noise stds over all those rows."""
    motion: dict[str, list] = {}  # joint: [sum of squared snr, low, high, unit, seen]
    for cal, rows, verdict in zip(calibrations, train, verdicts, strict=True):
        plausible = verdict.figures["plausible_rms_mm"] / 1000.0
        weak = {
            u.name: u for u in unseen_joints(cal.nominal, rows, cal.refinement.sigma, plausible)
        }
        for i, name in enumerate(cal.nominal.joint_names):
            entry = motion.setdefault(name, [0.0, np.inf, -np.inf, "", False])
            values = rows.q[:, i]
            entry[1] = min(entry[1], float(values.min()))
            entry[2] = max(entry[2], float(values.max()))
            entry[3] = "m" if cal.nominal.prismatic[i] else "rad"
            if name in weak:
                entry[0] += weak[name].snr ** 2
            elif np.ptp(values) >= CONSTANT:
                entry[4] = True  # these rows see it
    out = []
    for name in tree.joint_names:
        total, low, high, unit, seen = motion[name]
        if not seen and total > 0.0 and math.sqrt(total) < MIN_MOTION_SNR:
            out.append(UnseenJoint(name, low, high, unit, math.sqrt(total)))
    return out
