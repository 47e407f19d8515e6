"""The report's note on the frames of an ``--observer`` fit (issue 20), in the observer's
and the common ancestor's words rather than a single chain's base and joint 1.

The composite chain (:class:`urdfcal.robot.path.PathChain`) starts at ``chain.base``: the
observer link (a head camera), or with ``camera`` the target's link (the chain read from
the target to the camera for a std per camera axis). ``world_T_base`` is then the frame
the rows are in (the sensor's, or the measured target frame) against that link, and
``tip_T_measured`` the measured frame on the far link. Angles deg, lengths mm.
"""

from __future__ import annotations

from urdfcal.robot.path import Element, PathChain

__all__ = ["observer_frames_note"]


def _roles(chain: PathChain, camera: bool) -> tuple[str, str, str, str]:
    """(observer link, target link, what world_T_base is, what tip_T_measured is)."""
    if camera:
        return chain.tip, chain.base, "the measured target frame", "the sensor frame"
    return chain.base, chain.tip, "the sensor frame", "the target's measured frame"


def _fixed_names(elements: tuple[Element, ...]) -> str:
    """The fixed joints of a group of path elements, by name (or 'none')."""
    return ", ".join(e.joint for e in elements) or "none"


def observer_frames_note(chain: PathChain, frames: dict, *, camera: bool = False) -> str:
    """Plain words on what the written URDF holds of the frame the rows are in and of the
    measured frame (``frames``: the report's ``frames`` entry)."""
    observer, target, near_frame, far_frame = _roles(chain, camera)
    near, first = chain.base, chain.joints[0].name
    if frames["world_T_base"] == "given":
        entries = chain.origin_entries()
        ends = dict.fromkeys(name for name, *_ in (entries[0], entries[-1]))
        text = (
            f"the rows are in {observer}'s own frame and of {target}'s: the origins at both "
            f"ends ({', '.join(ends)}) are calibrated and written, so the URDF alone places "
            f"{target} relative to the physical {observer}"
        )
    else:
        text = (
            f"{near_frame} is fitted as world_T_base ({near} in it): the fixed joints from "
            f"{near} to {first} ({_fixed_names(chain.groups[0])}) keep their origins; a turn "
            f"about and a slide along the axis of {first}, the first joint from {near} "
            f"towards the common ancestor {chain.ancestor}, cannot be told from {near_frame}, "
            f"so world_T_base holds them: it turns {frames['joint1_turn_deg']:.4f} deg about "
            f"{first}'s axis and slides {frames['joint1_slide_mm']:.3f} mm along it; use the "
            f"URDF with world_T_base, or leave --measured-frame estimate out if the rows are "
            f"in {observer}'s own frame (its fixed joints are then calibrated and written)"
        )
    if frames["measured_frame"] == "estimate":
        last = chain.joints[-1].name
        text += (
            f"; {far_frame} is estimated as tip_T_measured (fixed to {chain.tip}): the fixed "
            f"joints from {last} to {chain.tip} ({_fixed_names(chain.groups[-1])}) keep their "
            f"origins, so {chain.tip} in the URDF is not {far_frame}; its turn about and slide "
            f"along {last}'s axis are not measured but chosen to keep {last}'s child frame "
            "nominal (the uncertainty of its tilt and offset across that axis: "
            f"{last}.rot_x, rot_y, x, y in refinement.parameter_std)"
        )
    return text
