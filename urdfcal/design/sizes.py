"""How large one plan may be: the poses it chooses and the candidate configurations it
draws. Time and memory grow with both (on the PUMA 560, about 1.4 ms and 7 kB per
candidate), so a size beyond these bounds is a one-line error before any work."""

from __future__ import annotations

from urdfcal.errors import UrdfcalError

#: The most poses (rows, views) one plan chooses: a robot visits each.
MAX_POSES = 10_000
#: The most candidate configurations one plan draws (about 5 minutes and 1.3 GB).
MAX_CANDIDATES = 200_000


def check_plan_size(poses: int, candidates: int = 0) -> None:
    """An error unless ``poses`` and ``candidates`` are within :data:`MAX_POSES` and
    :data:`MAX_CANDIDATES`."""
    if poses > MAX_POSES:
        raise UrdfcalError(
            f"{poses:,} poses asked for: a plan chooses at most {MAX_POSES:,} (the robot "
            "visits each); plan fewer"
        )
    if candidates > MAX_CANDIDATES:
        raise UrdfcalError(
            f"{candidates:,} candidate configurations: a plan draws at most "
            f"{MAX_CANDIDATES:,} (each costs time and memory); give fewer --candidates or poses"
        )
