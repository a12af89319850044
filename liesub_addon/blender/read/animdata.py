"""What an item's animation data holds besides its active action: NLA strips and drivers.

- **Tweak mode.** While a strip is tweaked (Tab in the NLA editor), ``anim_data.action`` is
  the strip's action and Blender plays its keys through the strip: shifted to the strip's
  start, scaled, repeated. The read keys are then in scene time (what the editors show and
  the scene plays, so whole-frame placement lands on whole scene frames) and the written
  keys in action time again. The map is affine; :func:`tweak_time_map` takes it from
  Blender's own ``AnimData.nla_tweak_strip_time_to_scene`` (the function the key editors
  use), at two key times. A reversed strip (the map decreasing) is refused.
- **Strips outside tweak mode.** An item with no keys in its active action (or no active
  action) whose NLA strips animate its transform channels is skipped with a message that
  says how to refine a strip, and how to fit its action (:func:`nla_skip`).
- **Drivers** on transform channels are evaluated after the action and override the
  written keys: :func:`driven_channels` names them for the report.
- **Rigid bodies.** An object that Blender's rigid-body simulation moves (an active,
  dynamic body not marked Animated) plays the simulation, not its keys: without keys it is
  skipped with a message that says how to bake it to keys (:func:`simulation_skip`);
  with keys the report warns that the simulation overrides them (:func:`simulated`).
- **Constraints and drivers.** An item without keys that its constraints (Follow Path,
  Transform Cache for an Alembic or USD transform, Child Of, ...) or drivers on its
  transform channels move is skipped with a message that names them and says how to bake
  its motion to keys (:func:`derived_skip`).

Cost: a few RNA calls per item; the drivers of one ID are listed once per read.
"""

from __future__ import annotations

import bpy

from .. import compat
from ..items import ChannelError
from .curves import find_fcurves

__all__ = ["derived_skip", "driven_channels", "nla_skip", "simulated", "simulation_skip",
           "tweak_time_map"]


def tweak_time_map(anim_data, label, t0: float, t1: float) -> tuple[float, float]:
    """``(offset, scale)`` with scene time = offset + scale * action time, for an item whose
    animation data is in tweak mode; ``t0 < t1`` are two of its key times (action time).

    The map of the first repeat of the strip, where Blender shows the tweaked keys; later
    repeats play the same keys one strip length later. Raises a ChannelError (reason
    ``"reversed_strip"``) for a strip played backwards.
    """
    to_scene = anim_data.nla_tweak_strip_time_to_scene
    if not t1 > t0:
        t1 = t0 + 1.0
    s0, s1 = float(to_scene(t0)), float(to_scene(t1))
    scale = (s1 - s0) / (t1 - t0)
    if not scale > 0:
        raise ChannelError(label, "its tweaked NLA strip plays the action backwards "
                           "(Reversed); refine it with Reversed off", "reversed_strip")
    return s0 - scale * t0, scale


def _action_strips(strips):
    for strip in strips:
        if strip.type == "META":
            yield from _action_strips(strip.strips)
        elif strip.action is not None:
            yield strip


def nla_skip(anim_data, label, table) -> ChannelError | None:
    """The skip message of an item without keys in its active action whose NLA strips
    key its transform channels (reason ``"nla_strips"``), or None."""
    if anim_data is None or anim_data.use_tweak_mode:
        return None
    for track in anim_data.nla_tracks:
        for strip in _action_strips(track.strips):
            found = find_fcurves(compat.strip_fcurves(strip), table)
            if any(len(fc.keyframe_points) for fc in found.values()):
                return ChannelError(
                    label, "has no keys in its active action; its animation is in the NLA "
                    f"strip '{strip.name}' (track '{track.name}'). To refine it, select the "
                    "strip in the NLA editor and press Tab (Edit > Start Tweaking Strip "
                    "Actions), then refine; to fit it (a fit is not made in tweak mode), "
                    f"make '{strip.action.name}' its active action (the Action Editor's "
                    "action menu), then fit", "nla_strips")
    return None


def driven_channels(id_data, table, cols, lookups: dict) -> tuple[str, ...]:
    """``"path[index]"`` of the columns ``cols`` of ``table`` that an unmuted driver of
    ``id_data`` drives (pose bone paths without their ``pose.bones[...]`` prefix).

    ``lookups`` is shared by the items of one read: the drivers of an ID are listed once.
    """
    ad = id_data.animation_data
    if ad is None:
        return ()
    key = ("drivers", id_data.as_pointer())
    driven = lookups.get(key)
    if driven is None:
        driven = lookups[key] = {(fc.data_path, fc.array_index) for fc in ad.drivers
                                 if not fc.mute}
    if not driven:
        return ()
    out = []
    for col in cols:
        _, _, path, index = table[col]
        if (path, index) in driven:
            out.append(f"{path.rpartition('.')[2]}[{index}]")
    return tuple(out)


def simulated(item) -> bool:
    """The rigid-body simulation moves ``item`` (an object whose rigid body is active,
    dynamic and not Animated), overriding its keys."""
    if not isinstance(item, bpy.types.Object):  # a pose bone
        return False
    body = item.rigid_body
    return (body is not None and body.type == "ACTIVE" and body.enabled
            and not body.kinematic)


def simulation_skip(item, label) -> ChannelError | None:
    """The skip message of an item without keys that the rigid-body simulation moves
    (reason ``"simulated"``), or None."""
    if not simulated(item):
        return None
    return ChannelError(label, "has no keys: Blender's rigid-body simulation moves it; "
                        "bake the simulation to keys first (Object > Rigid Body > Bake To "
                        "Keyframes), then refine or fit them", "simulated")


def _bake_menu(item) -> str:
    return "Pose" if isinstance(item, bpy.types.PoseBone) else "Object"


def derived_skip(item, label, table) -> ChannelError | None:
    """The skip message of an item without keys that constraints act on (reason
    ``"constrained"``) or whose transform channels drivers set (``"driven"``), or None
    (asked after :func:`nla_skip` and :func:`simulation_skip`)."""
    menu = _bake_menu(item)
    bake = (f"to refine or fit the motion they give it, bake it to keys first ({menu} > "
            "Animation > Bake Action, with Visual Keying{})")
    ad = item.id_data.animation_data
    prefix = item.path_from_id() + "." if isinstance(item, bpy.types.PoseBone) else ""
    transform = {(path, index) for _, _, path, index in table}
    driven = [] if ad is None else [
        f"{fc.data_path[len(prefix):]}[{fc.array_index}]" for fc in ad.drivers
        if not fc.mute and (fc.data_path, fc.array_index) in transform]
    if driven:
        return ChannelError(label, "has no keys on its transform channels; drivers set "
                            f"them ({', '.join(driven)}): " + bake.format(""), "driven")
    moving = [c for c in item.constraints if c.enabled and c.influence > 0]
    if moving:
        names = ", ".join(f"'{c.name}'" for c in moving)
        return ChannelError(label, "has no keys on its transform channels; constraints act "
                            f"on it ({names}): " + bake.format(" and Clear Constraints"),
                            "constrained")
    return None
