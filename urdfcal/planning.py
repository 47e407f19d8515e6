"""``urdfcal.plan_poses``: the joint configurations to measure, as a library call.

The per-joint protocol of Shih, Hung & Lin, or a D-optimal selection from random
candidates (:mod:`urdfcal.design.plan`), optionally free of collisions
(:mod:`urdfcal.design.collision`);
for contact kinds, D-optimal rows that put the probe on the plates or points of a cell file.
Joint values in rad or m; nothing is written unless :meth:`PlannedPoses.write` is called.

>>> import urdfcal
>>> robot = urdfcal.load_robot("sample_robots/puma560.urdf")
>>> plan_poses(robot, PlanOptions(per_joint=3)).plan.q.shape
(18, 6)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from urdfcal import __version__, threads
from urdfcal.api import Robot
from urdfcal.design.aim import observer_sampler
from urdfcal.design.configurations import format_configurations
from urdfcal.design.d_optimal import Progress as PlanProgress
from urdfcal.design.plan import Plan, plan_d_optimal, plan_per_joint
from urdfcal.design.view import observer_view
from urdfcal.errors import UrdfcalError
from urdfcal.identify.noise import checked_stds
from urdfcal.output import StrPath, atomic_write_text
from urdfcal.robot.path import PathChain, root_link

if TYPE_CHECKING:
    from urdfcal.design.collision import CollisionModel

KINDS = ("tracker", "plane", "point")
#: The refusal of a std per axis without an observer (or for another kind).
THREE_SIGMAS = (
    "--sigma-mm takes three values (x, y, z of the observer frame) only with --observer, for "
    "--kind tracker; give one value otherwise"
)


@dataclass(frozen=True)
class PlanOptions:
    """The options of ``urdfcal plan``, by the names and defaults of its flags (``--per-joint``
    is ``per_joint``; see ``urdfcal plan --help`` and the README). None means "not given"
    (the kind's default applies; an option of the other kind is an error). ``cells``: the
    cell file of a contact kind; ``clearance`` mm; ``floor`` m; ``keep_out`` boxes
    (x0, y0, z0, x1, y1, z1) m; ``probe`` (x, y, z) m in the tip link frame.

    >>> PlanOptions(random=20).checked().sigma_deg
    0.05
    """

    kind: str = "tracker"
    seed: int = 0
    per_joint: int | None = None
    random: int | None = None
    candidates: int | None = None
    margin: float = 0.05
    sigma_mm: float | tuple[float, float, float] = 0.1
    sigma_deg: float | None = None
    position_only: bool = False
    angle_unit: str = "rad"
    length_unit: str = "m"
    cells: str | None = None
    rows: int | None = None
    probe: tuple[float, float, float] | None = None
    avoid_collisions: bool = False
    clearance: float = 0.0
    floor: float | None = None
    keep_out: tuple[tuple[float, ...], ...] = ()
    ignore_missing_meshes: bool = False
    fov_deg: tuple[float, float] | None = None
    range_m: tuple[float, float] | None = None
    facing_deg: float = 60.0

    def checked(self, *, check: bool = False, observer: bool = False) -> PlanOptions:
        """These options with the tracker defaults filled in; an error (one line) for an
        option of the other kind, a collision option without a collision check (``check``:
        poses are checked, ``plan --check``), noise stds that are not positive
        (NoiseStdError: :func:`~urdfcal.identify.noise.checked_stds`), or three ``sigma_mm``
        (x, y, z of the observer frame) without an ``observer`` (the robot's chain starts at
        one)."""
        if self.kind not in KINDS:
            raise UrdfcalError(f"kind must be one of {', '.join(KINDS)}, not {self.kind!r}")
        checked_stds(self.sigma_mm, self.sigma_deg)  # positive (NoiseStdError), then where
        if np.ndim(self.sigma_mm) != 0:
            _check_three(self, observer)
        if self.kind != "tracker":
            for flag, given in (
                ("--per-joint", self.per_joint is not None),
                ("--random", self.random is not None),
                ("--position-only", self.position_only),
                ("--avoid-collisions", self.avoid_collisions),
                ("--check", check),
                ("--sigma-deg", self.sigma_deg is not None),
            ):
                if given:
                    raise UrdfcalError(
                        f"{flag} is for --kind tracker: --kind {self.kind} plans --rows M "
                        "contacts on the cells of --cells"
                    )
            if self.cells is None:
                what = "plates" if self.kind == "plane" else "fixed points"
                raise UrdfcalError(
                    f"--kind {self.kind} needs --cells CELLS.yaml, the nominal {what}"
                )
            return self
        for flag, value in (
            ("--cells", self.cells),
            ("--rows", self.rows),
            ("--probe", self.probe),
        ):
            if value is not None:
                raise UrdfcalError(f"{flag} is for --kind plane or point")
        options = replace(
            self,
            per_joint=7 if self.per_joint is None else self.per_joint,
            sigma_deg=0.05 if self.sigma_deg is None else self.sigma_deg,
        )
        if not (self.avoid_collisions or check):
            needs_check = [
                flag
                for flag, value in (
                    ("--clearance", self.clearance > 0.0),
                    ("--floor", self.floor is not None),
                    ("--keep-out", bool(self.keep_out)),
                    ("--ignore-missing-meshes", self.ignore_missing_meshes),
                )
                if value
            ]
            if needs_check:
                raise UrdfcalError(f"{needs_check[0]} is for --avoid-collisions or --check")
        return options

    def check_ranges(self) -> None:
        """An error (one line) for values that leave nothing to plan."""
        if self.kind == "tracker" and self.candidates is not None and self.random is None:
            raise UrdfcalError(
                "--candidates is for --random N: the per-joint protocol draws no candidates"
            )
        if self.margin >= 0.5:
            raise UrdfcalError(
                f"--margin {self.margin:g} leaves no room between the limits: give less than 0.5"
            )

    def input_files(self) -> list[str]:
        """The files these options read (the cell file)."""
        return [self.cells] if self.cells else []


def _check_three(o: PlanOptions, observer: bool) -> None:
    """An error (one line) unless three position stds can weight a tracker plan: poses or
    positions of an observer's chain, the rows ``fit --observer --sigma-mm X,Y,Z`` reads
    per axis."""
    if not (observer and o.kind == "tracker"):
        raise UrdfcalError(THREE_SIGMAS)


@dataclass(frozen=True, eq=False)
class PlannedPoses:
    """The result of :func:`plan_poses`: the ``plan`` (configurations ``plan.q`` (N, n), rad
    or m, and their predicted accuracy), the ``collision`` model it was checked with, and
    for contact kinds the ``probe`` (3,) m on the tip link and where it came from."""

    robot: Robot
    options: PlanOptions
    plan: Plan
    collision: CollisionModel | None = None
    probe: np.ndarray | None = None
    probe_source: str = ""

    @property
    def warnings(self) -> tuple[str, ...]:
        """One-line warnings of the collision model and the plan."""
        return tuple(self.collision.warnings if self.collision else ()) + tuple(self.plan.warnings)

    def csv_text(self) -> str:
        """The configurations file (``plan -o``): comments, then one row per pose, in the
        options' units (contact kinds: with the plate or point of each row).

        >>> plan_poses(robot, PlanOptions(per_joint=3)).csv_text().startswith("# urdfcal")
        True
        """
        o, plan, chain = self.options, self.plan, self.robot.chain
        comments = _comments(o, self.robot, plan, self.collision)
        if o.kind == "tracker":
            return format_configurations(
                plan.q, chain, comments=comments, angle_unit=o.angle_unit, length_unit=o.length_unit
            )
        assert self.probe is not None and o.cells is not None
        what = "plate" if o.kind == "plane" else "point"
        probe_text = ", ".join(f"{v:g}" for v in self.probe)
        comments[-1] = (
            f"columns: revolute joints in {o.angle_unit}, prismatic joints in "
            f"{o.length_unit}; {o.kind}: the {what} the probe touches (probe at {probe_text} "
            f"m on {chain.tip}, from {self.probe_source})"
        )
        comments[2:2] = [
            f"each row puts the nominal probe on its {what} of {Path(o.cells).name} (base link "
            "frame)",
            *plan.notes,
        ]
        ids = np.asarray(plan.contact_ids, dtype=object)[plan.contact]
        return format_configurations(
            plan.q,
            chain,
            comments=comments,
            angle_unit=o.angle_unit,
            length_unit=o.length_unit,
            labels=(o.kind, [str(i) for i in ids]),
        )

    def summary(self, output: StrPath) -> list[str]:
        """The lines ``plan`` prints after writing ``output``: what was planned, the
        information, the predicted accuracy (and the collision check)."""
        plan = self.plan
        lines = [
            f"wrote {output}: {_what(plan, ascii=False)}",
            _information(plan, ascii=False),
            plan.accuracy.describe(note=_note(plan)),
        ]
        if self.collision is not None:
            lines += [describe_cell(self.collision), plan.collisions]
        elif plan.collisions:  # in view of an observer
            lines.append(plan.collisions)
        return lines

    def write(self, path: StrPath, force: bool = False) -> None:
        """Write :meth:`csv_text` to ``path`` atomically (never over an input; an existing
        file only with ``force``)."""
        inputs = [self.robot.source, *self.options.input_files()]
        atomic_write_text(path, self.csv_text(), inputs=inputs, force=force)


def plan_poses(
    robot: Robot, options: PlanOptions | None = None, *, progress: PlanProgress | None = None
) -> PlannedPoses:
    """Plan the configurations to measure ``robot`` with (seeded by ``options.seed``).
    Raises :class:`UrdfcalError` (one line), e.g. IdentificationError when the poses asked
    for cannot determine the parameters.

    >>> planned = plan_poses(robot, PlanOptions(random=12, candidates=200))
    >>> planned.plan.q.shape
    (12, 6)
    """
    observer = isinstance(robot.chain, PathChain)
    o = (PlanOptions() if options is None else options).checked(observer=observer)
    o.check_ranges()
    chain = robot.chain
    rng = np.random.default_rng(o.seed)
    if o.kind != "tracker":
        return _plan_contact(robot, o, rng, progress)
    pose = not o.position_only
    assert o.sigma_deg is not None and o.per_joint is not None
    collision = collision_model(robot, o) if o.avoid_collisions else None
    free: Callable[[np.ndarray], np.ndarray] | None = None if collision is None else collision.free
    view = observer_view(chain, o.fov_deg, o.range_m, o.facing_deg)
    if view is not None:  # aimed at the target, kept in the observer's view (and free)
        assert isinstance(chain, PathChain)
        free = observer_sampler(chain, view, free)
    if o.random is not None:
        pool = o.candidates or max(2000, 20 * o.random)  # plan_d_optimal's default
        threads.allow(pool * (6 if pose else 3) * (4 * chain.n + 6))
        plan = plan_d_optimal(
            chain,
            o.random,
            rng,
            candidates=o.candidates,
            margin=o.margin,
            pose=pose,
            progress=progress,
            free=free,
            sigma_mm=o.sigma_mm,
            sigma_deg=o.sigma_deg,
        )
    else:
        plan = plan_per_joint(
            chain,
            o.per_joint,
            rng,
            margin=o.margin,
            pose=pose,
            free=free,
            sigma_mm=o.sigma_mm,
            sigma_deg=o.sigma_deg,
        )
    return PlannedPoses(robot, o, plan, collision)


def _plan_contact(
    robot: Robot, o: PlanOptions, rng: np.random.Generator, progress: PlanProgress | None
) -> PlannedPoses:
    """D-optimal contact rows on the plates or points of ``o.cells``."""
    from urdfcal.data.cells import read_cells
    from urdfcal.design.contact_plan import plan_contact

    assert o.cells is not None and not isinstance(o.sigma_mm, tuple)  # (checked)
    chain = robot.chain
    cells = read_cells(o.cells, o.kind)
    if o.probe is not None:
        probe, source = np.array(o.probe), "--probe"
    elif cells.probe is not None:
        probe, source = cells.probe, Path(o.cells).name
    else:
        probe, source = np.zeros(3), "the tip link origin"
    threads.allow((o.candidates or 2000) * 3 * (4 * chain.n + 6))
    plan = plan_contact(
        chain,
        o.kind,
        o.rows or 100,
        rng,
        probe=probe,
        plates=cells.plates,
        points=cells.points,
        point_ids=cells.point_ids,
        candidates=o.candidates,
        margin=o.margin,
        sigma_mm=o.sigma_mm,
        progress=progress,
    )
    return PlannedPoses(robot, o, plan, None, probe, source)


def collision_model(robot: Robot, options: PlanOptions) -> CollisionModel:
    """The collision model of the robot's URDF (meshes from its package folders) in the
    cell of ``options`` (clearance, floor, keep-out boxes)."""
    from urdfcal.design.collision import Cell, load_collision_model

    chain = robot.chain
    if isinstance(chain, PathChain):  # the cell (floor, keep-out boxes) in the root's frame
        chain = replace(chain, base=root_link(chain))
    cell = Cell(
        clearance=options.clearance / 1000.0, floor=options.floor, keep_out=tuple(options.keep_out)
    )
    return load_collision_model(
        chain,
        cell=cell,
        packages=dict(robot.packages),
        ignore_missing_meshes=options.ignore_missing_meshes,
    )


@dataclass(frozen=True, eq=False)
class PoseCheck:
    """Which rows of a configurations file collide (``plan --check``): ``lines`` (N,) file
    lines, ``hits`` per row the colliding pairs (empty: free), the ``collision`` model."""

    path: str
    lines: list[int]
    hits: list[list[str]]
    collision: CollisionModel

    @property
    def colliding(self) -> list[tuple[int, list[str]]]:
        """(line, what collides) of each colliding row."""
        return [(line, what) for line, what in zip(self.lines, self.hits, strict=True) if what]

    def summary(self) -> list[str]:
        """The lines ``plan --check`` prints."""
        bad = self.colliding
        return [
            f"{self.path}: {len(bad)} of {len(self.lines)} rows collide",
            describe_cell(self.collision),
            *(f"line {line}: {'; '.join(what)}" for line, what in bad),
        ]


def check_poses(
    robot: Robot,
    path: StrPath,
    options: PlanOptions | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> PoseCheck:
    """Check the configurations file ``path`` (in the options' units) for collisions in
    the options' cell; ``progress`` hears (rows done, rows). Raises UrdfcalError.

    >>> check_poses(robot, "poses.csv").summary()[0]  # doctest: +SKIP
    'poses.csv: 0 of 42 rows collide'
    """
    from urdfcal.data.joint_table import read_configurations_with_lines

    o = PlanOptions() if options is None else options
    q, lines = read_configurations_with_lines(
        path, robot.chain.joints, angle_unit=o.angle_unit, length_unit=o.length_unit
    )
    collision = collision_model(robot, o)
    hits: list[list[str]] = []
    for start in range(0, len(q), 100):
        hits += collision.collisions(q[start : start + 100])
        if progress is not None:
            progress(len(hits), len(q))
    return PoseCheck(str(path), list(lines), hits, collision)


def _what(plan: Plan, ascii: bool) -> str:
    """How the poses were chosen, in a few words."""
    if plan.protocol == "per-joint":
        return (
            f"{len(plan.q)} poses, the per-joint protocol of Shih, Hung & Lin (1995): "
            f"{plan.blocks} per joint, joint 1's block first"
        )
    kind = "full poses" if plan.pose else "positions"
    if plan.kind != "tracker":
        what = "plates" if plan.kind == "plane" else "fixed points"
        return (
            f"{len(plan.q)} rows, D-optimal for {plan.kind} contact from {plan.candidates} "
            f"candidates on {len(plan.contact_ids)} {what} (greedy, then {plan.passes} exchange "
            f"pass{'es' if plan.passes != 1 else ''} with {plan.exchanges} "
            f"swap{'s' if plan.exchanges != 1 else ''})"
        )
    return (
        f"{len(plan.q)} poses, D-optimal for {kind} from {plan.candidates} random candidates "
        f"(greedy, then {plan.passes} exchange pass{'es' if plan.passes != 1 else ''} with "
        f"{plan.exchanges} swap{'s' if plan.exchanges != 1 else ''})"
    )


def _information(plan: Plan, ascii: bool) -> str:
    kind = "full poses" if plan.pose else "positions"
    if plan.kind != "tracker":
        kind = f"{plan.kind} contact"
    det = "log det(J^T J)" if ascii else "log det(JᵀJ)"
    text = f"minimal set: {plan.n_parameters} parameters ({kind})"
    if plan.rank < plan.n_parameters:
        text += f", {plan.rank} combinations of them determinable"
    text += f"; {det} {plan.log_det:.1f}"
    if plan.random_log_det is not None:
        rows = "rows" if plan.kind != "tracker" else "poses"
        text += f" ({len(plan.q)} random {rows}: {plan.random_log_det:.1f})"
    return text + f"; condition {plan.condition:.3g}"


def _note(plan: Plan) -> str:
    return "for the least-squares fit" if plan.protocol == "per-joint" else ""


def describe_cell(model: CollisionModel) -> str:
    """The collision check in one line: allowed pairs and the cell."""
    counts: dict[str, int] = {}
    for reason in model.allowed.values():
        counts[reason] = counts.get(reason, 0) + 1
    allowed = ", ".join(f"{counts.get(r, 0)} {r}" for r in ("adjacent", "default", "always"))
    links = len({s.link for s in model.shapes})
    text = f"collision check: {links} links with geometry; allowed pairs: {allowed}"
    cell = model.cell
    if cell.clearance:
        text += f"; clearance {cell.clearance * 1000.0:g} mm"
    if cell.floor is not None:
        touching = ", ".join(sorted(model.on_floor)) or "none"
        text += f"; floor z = {cell.floor:g} m (touching it at the default pose: {touching})"
    if cell.keep_out:
        text += f"; {len(cell.keep_out)} keep-out box(es)"
    return text


def _comments(
    o: PlanOptions, robot: Robot, plan: Plan, collision: CollisionModel | None
) -> list[str]:
    chain = robot.chain
    units = f"revolute joints in {o.angle_unit}, prismatic joints in {o.length_unit}"
    lines = [
        f"urdfcal {__version__} plan {Path(robot.source).name} (chain {chain.base} -> "
        f"{chain.tip}), seed {o.seed}: joint configurations to measure, in this order",
        _what(plan, ascii=True),
        f"within the joint limits less {o.margin:g} of each range",
        _information(plan, ascii=True),
        plan.accuracy.describe(ascii=True, note=_note(plan)),
        f"columns: {units}",
    ]
    if collision is not None:
        lines[-1:-1] = [describe_cell(collision), plan.collisions]
    elif plan.collisions:  # in view of an observer
        lines.insert(-1, plan.collisions)
    if o.fov_deg is not None and o.range_m is not None:
        lines.insert(
            3,
            f"every pose (and every pose of the prediction) has {chain.tip} in view of "
            f"{chain.base}: field of view {o.fov_deg[0]:g} x {o.fov_deg[1]:g} deg about its +z, "
            f"{o.range_m[0]:g} to {o.range_m[1]:g} m, facing it within {o.facing_deg:g} deg",
        )
    if plan.protocol == "per-joint":
        lines.insert(
            2,
            "in block i the joints before i stay at one home configuration, joint i moves "
            "over its range, the later joints are random",
        )
    return lines
