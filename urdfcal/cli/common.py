"""Options and helpers shared by several subcommands."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from urdfcal.data.columns import POSE_OF, check_column_names
from urdfcal.errors import UrdfError
from urdfcal.robot.chain import Chain, load_chain
from urdfcal.robot.document import UrdfDocument, read_document, xacro_arg
from urdfcal.robot.packages import package_dir, package_map

if TYPE_CHECKING:
    from urdfcal.api import Robot


def add_chain_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--base", metavar="LINK", help="base link (default: the URDF's root link)")
    parser.add_argument(
        "--tip",
        metavar="LINK",
        action=_TipAction,
        help="tip link (default: the end of the longest chain); fit, simulate and check take "
        "it more than once (several tips in one fit, README: Several tips)",
    )
    parser.set_defaults(tips=[])
    parser.add_argument(
        "--package-dir",
        dest="package_dirs",
        action="append",
        type=package_dir,
        default=[],
        metavar="NAME=DIR",
        help="where ROS package NAME lives, for package:// URIs and $(find NAME) (repeatable)",
    )
    parser.add_argument(
        "--xacro-arg",
        dest="xacro_args",
        action="append",
        type=xacro_arg,
        default=[],
        metavar="NAME:=VALUE",
        help="argument of a xacro URDF (repeatable)",
    )
    parser.add_argument(
        "--xacro",
        action="store_true",
        help="expand the URDF as xacro although it is not named *.xacro (xacro is a "
        "program: in a sandbox, reading only its folder and the --package-dir folders)",
    )
    parser.add_argument(
        "--xacro-env",
        action="store_true",
        help="let the xacro read environment variables ($(env NAME), $(optenv NAME))",
    )


class _TipAction(argparse.Action):
    """``--tip LINK``, repeatable: ``tip`` is the first link given, ``tips`` every one."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        tips = [*getattr(namespace, "tips", []), values]
        namespace.tips = tips
        if len(tips) == 1:
            setattr(namespace, self.dest, values)


def several_tips(args: argparse.Namespace) -> bool:
    """Whether ``--tip`` was given more than once."""
    return len(getattr(args, "tips", [])) > 1


def _one_tip(args: argparse.Namespace) -> None:
    if several_tips(args):
        raise UrdfError(
            f"--tip is given {len(args.tips)} times; only fit, simulate and check take several"
        )


def add_observer_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--observer",
        metavar="LINK",
        help="the link whose frame the measurements are in (a head camera), on another chain "
        "of the tree than --tip (default: the world, a fixed instrument)",
    )


def add_quiet_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--quiet", action="store_true", help="print nothing but errors (no summary, no warnings)"
    )


def print_warnings(warnings: Iterable[str], quiet: bool) -> None:
    """Each warning as one ``urdfcal: warning:`` line on stderr, none when ``quiet``."""
    if quiet:
        return
    for warning in warnings:
        print(f"urdfcal: warning: {warning}", file=sys.stderr)


def add_unit_options(parser: argparse.ArgumentParser, where: str = "") -> None:
    parser.add_argument(
        "--angle-unit",
        choices=("rad", "deg"),
        default="rad",
        help=f"unit of revolute joint columns{where} (default rad)",
    )
    parser.add_argument(
        "--length-unit",
        choices=("m", "mm"),
        default="m",
        help=f"unit of prismatic joint and position columns{where} (default m)",
    )


def document_from_args(
    args: argparse.Namespace, path: str | None = None, *, strict: bool = True
) -> UrdfDocument:
    """The URDF ``path`` (default ``args.urdf``) read once, xacro expanded (a ``*.xacro``
    file, or any with ``--xacro``) with ``--xacro-arg``, ``--package-dir`` and
    ``--xacro-env`` (``strict``: --xacro-arg on a plain URDF is an error)."""
    return read_document(
        Path(args.urdf if path is None else path),
        packages=package_map(args.package_dirs),
        xacro_args=dict(args.xacro_args),
        strict=strict,
        xacro=args.xacro,
        xacro_env=args.xacro_env,
    )


def chain_from_args(args: argparse.Namespace, *, csv: bool = False) -> Chain:
    """The chain of ``args.urdf`` (``--base``, ``--tip``); ``csv``: also refuse joint names
    that a measurements CSV reserves for its own columns."""
    _one_tip(args)
    chain = load_chain(document_from_args(args), base=args.base, tip=args.tip)
    if csv:
        check_column_names(chain.names, chain.path.name)
    return chain


def robot_from_args(
    args: argparse.Namespace,
    *,
    base: str | None = None,
    tip: str | None = None,
    csv: bool = True,
) -> Robot:
    """:func:`urdfcal.load_robot` of ``args.urdf`` with the chain options (``base`` and
    ``tip``: instead of ``--base`` / ``--tip``, when given; ``csv``: refuse joint names
    that a measurements CSV reserves)."""
    from urdfcal.api import load_robot

    _one_tip(args)
    if getattr(args, "observer", None) is not None:
        from urdfcal.observing import load_observer_robot

        if args.base is not None:
            raise UrdfError("--base is for a world observer; with --observer pass --tip only")
        return load_observer_robot(
            args.urdf,
            args.observer,
            args.tip if tip is None else tip,
            xacro=args.xacro,
            package_dirs=package_map(args.package_dirs),
            xacro_args=dict(args.xacro_args),
            xacro_env=args.xacro_env,
            csv=csv,
            camera=getattr(args, "pose_of", None) == "world-in-tip",
        )
    return load_robot(
        args.urdf,
        base=args.base if base is None else base,
        tip=args.tip if tip is None else tip,
        xacro=args.xacro,
        package_dirs=package_map(args.package_dirs),
        xacro_args=dict(args.xacro_args),
        xacro_env=args.xacro_env,
        csv=csv,
    )


def measurements_from_args(args: argparse.Namespace, robot: Robot):
    """:func:`urdfcal.read_measurements` of ``args.data`` with the unit, group and pose
    options that ``fit`` and ``check`` share."""
    from urdfcal.api import read_measurements

    return read_measurements(
        args.data,
        robot,
        angle_unit=args.angle_unit,
        length_unit=args.length_unit,
        group_column=args.group_column,
        pose_of=args.pose_of,
    )


def file_name(text: str) -> str:
    """An output or input file option: a non-empty path."""
    if not text:
        raise argparse.ArgumentTypeError("is empty: give a file name")
    return text


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def positive(text: str) -> float:
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def non_negative(text: str) -> float:
    value = _number(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def positive_int(text: str) -> int:
    value = _integer(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def non_negative_int(text: str) -> int:
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text}")
    return value


def fraction(text: str) -> float:
    value = _number(text)
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"must be between 0 and 1, got {text}")
    return value


def _one_or_three(text: str, each) -> float | tuple[float, float, float]:
    """``each`` (an argparse type) of one value, or of three separated by commas."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) not in (1, 3):
        raise argparse.ArgumentTypeError(
            f"expected one value or three (X,Y,Z in the camera frame), got {text!r}"
        )
    values = tuple(each(p) for p in parts)
    return values[0] if len(values) == 1 else values


def sigma_mm_arg(text: str) -> float | tuple[float, float, float]:
    """``--sigma-mm`` (argparse type): one noise std (mm), or three separated by commas (x,
    y, z of the camera or observer frame), refused in the library's one wording
    (:func:`urdfcal.api.checked_stds`)."""
    checked, _ = _stds(text, "sigma_mm")
    assert checked is not None
    return checked


def sigma_deg_arg(text: str) -> float:
    """``--sigma-deg`` (argparse type): one noise std (deg), refused as :func:`sigma_mm_arg`."""
    _, checked = _stds(text, "sigma_deg")
    assert checked is not None
    return checked


def _stds(text: str, name: str) -> tuple[float | tuple[float, float, float] | None, float | None]:
    """:func:`urdfcal.api.checked_stds` of the numbers in ``text`` as ``name``."""
    from urdfcal.api import checked_stds
    from urdfcal.errors import NoiseStdError

    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    given: Any = values[0] if len(values) == 1 else values  # checked there
    try:
        return checked_stds(given, None) if name == "sigma_mm" else checked_stds(None, given)
    except NoiseStdError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def non_negative_one_or_three(text: str) -> float | tuple[float, float, float]:
    """A number >= 0, or three separated by commas (x, y, z in the camera frame)."""
    return _one_or_three(text, non_negative)


def add_pose_of_option(parser: argparse.ArgumentParser) -> None:
    """``--pose-of``: what the CSV's pose columns hold (fit, check)."""
    parser.add_argument(
        "--pose-of",
        choices=POSE_OF,
        default="tip-in-world",
        help="tip-in-world (default): the pose columns are world_T_measured (a tracker); "
        "world-in-tip: measured_T_world, the fixed marker seen from a camera on the tip "
        "(use with --measured-frame estimate for the camera's mount)",
    )


def xyz_m(text: str) -> tuple[float, float, float]:
    """``X,Y,Z`` (argparse type): three finite numbers, m."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,Z (three numbers, m, with commas)")
    x, y, z = (_number(part.strip()) for part in parts)
    return x, y, z
