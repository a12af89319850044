"""Every difference between the Blender versions LieSub runs on, and nothing else.

The rest of the add-on (and the benchmarks and demo scenes) calls the functions here
instead of looking at ``bpy.app.version`` or probing the API with ``hasattr``; a test
(``tests/blender/test_compat.py``) checks that no other module does.

==============  ==============================  =========================  ==============
Blender         F-curves of an ID               ``fcurves.new``            bone selection
==============  ==============================  =========================  ==============
4.2, 4.3        ``action.fcurves`` (legacy      ``action_group=``          ``Bone.select``
                actions, no slots)
4.4, 4.5        slotted actions: the channel-   no group argument (the     ``Bone.select``
                bag of ``anim_data.action_      group is set on the new
                slot`` in ``action.layers[..]   F-curve afterwards)
                .strips[..]``; ``Action.
                fcurves`` is a proxy for the
                first slot only, so not used
5.0, 5.2        slotted actions;                ``group_name=``            ``PoseBone.
                ``Action.fcurves`` is gone                                 select``
==============  ==============================  =========================  ==============

NLA strips: from 4.4 a strip plays one slot of its action (``NlaStrip.action_slot``), before
it plays the whole (legacy) action (:func:`strip_fcurves`). In tweak mode both kinds put the
tweaked strip's action (and from 4.4 its slot) in ``anim_data.action`` (``action_slot``), so
:func:`item_fcurves` finds the F-curves being tweaked in every version.

Other differences: the line shader of the viewport preview (``POLYLINE_SMOOTH_COLOR``,
with ``SMOOTH_COLOR`` as the fallback), and, for the demo scenes, the node toggle of
materials and worlds (``use_nodes`` must be set before 5.0; from 5.0 nodes are always on
and the property is deprecated) and the EEVEE engine's name (``BLENDER_EEVEE_NEXT`` on
4.2 to 4.5, ``BLENDER_EEVEE`` from 5.0).

Cost: every function here is a few RNA calls (the channelbag lookup walks the action's
layers and strips); none is called per key.
"""

from __future__ import annotations

import bpy

__all__ = [
    "EEVEE_ENGINE",
    "SLOTTED_ACTIONS",
    "action_fcurves",
    "action_players",
    "assign_action",
    "assigned_slot",
    "channels_key",
    "only_slot",
    "bone_selected",
    "enable_nodes",
    "ensure_fcurves",
    "item_fcurves",
    "line_shader",
    "new_fcurve",
    "set_bone_selected",
    "strip_fcurves",
]

# Slotted actions (layers / strips / channelbags) are the animation model from 4.4 on.
SLOTTED_ACTIONS = bpy.app.version >= (4, 4, 0)

# Blender 5.0 keeps the selection of a pose bone on the pose bone, 4.x on its bone.
_POSE_BONE_SELECT = "select" in bpy.types.PoseBone.bl_rna.properties

# Before 5.0 a material's or world's node tree is used only with ``use_nodes`` on.
_NODE_TOGGLE = bpy.app.version < (5, 0, 0)

#: The render engine identifier of EEVEE.
EEVEE_ENGINE = ("BLENDER_EEVEE_NEXT" if (4, 2, 0) <= bpy.app.version < (5, 0, 0)
                else "BLENDER_EEVEE")

# Built-in line shaders of the preview, preferred first (names of Blender 4.0+).
_LINE_SHADERS = ("POLYLINE_SMOOTH_COLOR", "SMOOTH_COLOR")


# ------------------------------------------------------------------------------ F-curves


def _channelbag(action, slot, *, ensure=False):
    """The channelbag of ``slot`` in a slotted action (first layer/strip that has one)."""
    for layer in action.layers:
        for strip in layer.strips:
            bag = strip.channelbag(slot)
            if bag is not None:
                return bag
    if not ensure:
        return None
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def item_fcurves(id_data):
    """The F-curve collection that animates ``id_data`` through its active action, or None.

    Blender 4.2/4.3: ``action.fcurves``. 4.4+: the F-curves of the channelbag of
    ``anim_data.action_slot`` (None when no slot is assigned).
    """
    ad = id_data.animation_data
    if ad is None or ad.action is None:
        return None
    return _played_fcurves(ad.action, ad.action_slot if SLOTTED_ACTIONS else None)


def strip_fcurves(strip):
    """The F-curve collection an NLA strip plays, or None (no action, or 4.4+ no slot)."""
    if strip.action is None:
        return None
    return _played_fcurves(strip.action, strip.action_slot if SLOTTED_ACTIONS else None)


def _played_fcurves(action, slot):
    """The F-curves of ``action`` played through ``slot`` (4.4+; None: no slot assigned);
    4.2/4.3: ``action.fcurves``."""
    if not SLOTTED_ACTIONS:
        return action.fcurves
    if slot is None:
        return None
    bag = _channelbag(action, slot)
    return None if bag is None else bag.fcurves


def assigned_slot(id_data) -> str:
    """The identifier of the action slot ``id_data`` plays (``"OBCube"``); ``""`` on 4.2/4.3
    (no slots) or when none is assigned."""
    ad = id_data.animation_data
    if not SLOTTED_ACTIONS or ad is None or ad.action_slot is None:
        return ""
    return ad.action_slot.identifier


def only_slot(action) -> str | None:
    """The identifier of the one slot of ``action`` (4.4+), or None: no slots (4.2/4.3),
    none, or several. An action of a 4.2/4.3 file gets one slot as a later Blender opens
    it."""
    if not SLOTTED_ACTIONS or len(action.slots) != 1:
        return None
    return action.slots[0].identifier


def action_fcurves(action, slot: str = "", *, ensure=False):
    """``(fcurves, channelbag_or_None)`` of ``action`` for the slot identified by ``slot``.

    4.2/4.3: ``action.fcurves`` whatever ``slot`` says. 4.4+: the F-curves of that slot's
    channelbag; ``(None, None)`` when the action has no such slot (or, without ``ensure``,
    no channelbag for it). ``ensure`` creates the channelbag of an existing slot.
    """
    if not SLOTTED_ACTIONS:
        return action.fcurves, None
    found = action.slots.get(slot) if slot else None
    if found is None:
        return None, None
    bag = _channelbag(action, found, ensure=ensure)
    return (None, None) if bag is None else (bag.fcurves, bag)


def assign_action(id_data, action, slot: str = "") -> None:
    """Make ``id_data`` play ``action`` (4.4+: through its slot ``slot`` when it has one)."""
    ad = id_data.animation_data or id_data.animation_data_create()
    ad.action = action
    if SLOTTED_ACTIONS and action is not None and slot:
        found = action.slots.get(slot)
        if found is not None and ad.action_slot != found:
            ad.action_slot = found


def ensure_fcurves(id_data):
    """Like :func:`item_fcurves`, creating animation data, action and slot if needed.

    Returns ``(fcurves, channelbag_or_None)``; pass both to :func:`new_fcurve`.
    """
    ad = id_data.animation_data or id_data.animation_data_create()
    if ad.action is None:
        ad.action = bpy.data.actions.new(f"{id_data.name}Action")
    action = ad.action
    if not SLOTTED_ACTIONS:
        return action.fcurves, None
    slot = ad.action_slot
    if slot is None:
        mine = [s for s in ad.action_suitable_slots if s.identifier[2:] == id_data.name]
        if mine:
            slot = mine[0]
        else:
            slot = action.slots.new(id_type=id_data.id_type, name=id_data.name)
        ad.action_slot = slot
    bag = _channelbag(action, slot, ensure=True)
    return bag.fcurves, bag


def new_fcurve(fcurves, bag, data_path: str, index: int, group: str):
    """A new F-curve ``data_path[index]`` in the F-curve group ``group``."""
    if not SLOTTED_ACTIONS:
        return fcurves.new(data_path, index=index, action_group=group)
    try:
        return fcurves.new(data_path, index=index, group_name=group)    # 5.0+
    except TypeError:
        fc = fcurves.new(data_path, index=index)                        # 4.4 / 4.5
        try:
            grp = bag.groups.get(group) or bag.groups.new(group)
            fc.group = grp
        except (AttributeError, TypeError, RuntimeError):
            pass
        return fc


# ------------------------------------------------------------------------ action users


def channels_key(id_data):
    """What decides which F-curves animate ``id_data``: ``(action, slot handle)``; the slot
    is None before 4.4 (an action is one set of F-curves). None without an action."""
    ad = id_data.animation_data
    if ad is None or ad.action is None:
        return None
    if not SLOTTED_ACTIONS:
        return (ad.action.as_pointer(), None)
    slot = ad.action_slot
    return (ad.action.as_pointer(), None if slot is None else slot.handle)


def action_players(actions) -> dict:
    """``{channels_key: [ID, ...]}``: every ID that plays each of ``actions`` through its
    ``animation_data.action`` (and, on 4.4+, on which slot). One ``bpy.data.user_map``
    call; NLA strips and the fake user of a copy do not play an action as its active one
    and are not counted."""
    out: dict = {}
    actions = list({a.as_pointer(): a for a in actions}.values())
    if not actions:
        return out
    users = bpy.data.user_map(subset=actions)
    for action in actions:
        for user in users.get(action, ()):
            ad = getattr(user, "animation_data", None)
            if ad is None or ad.action is None or ad.action.as_pointer() != action.as_pointer():
                continue
            key = channels_key(user)
            if key is not None and (not SLOTTED_ACTIONS or key[1] is not None):
                out.setdefault(key, []).append(user)
    return out


# ---------------------------------------------------------------------------- selection


def bone_selected(pose_bone) -> bool:
    """Whether a pose bone is selected."""
    if _POSE_BONE_SELECT:
        return bool(pose_bone.select)
    return bool(pose_bone.bone.select)


def set_bone_selected(pose_bone, state: bool) -> None:
    """Select or deselect a pose bone."""
    if _POSE_BONE_SELECT:
        pose_bone.select = state
    else:
        pose_bone.bone.select = state


# ------------------------------------------------------------------------------ drawing


def line_shader():
    """``(name, shader)``: the built-in smooth-color line shader of this Blender.

    Needs a GPU context (the draw callback of the preview).
    """
    import gpu

    for name in _LINE_SHADERS:
        try:
            return name, gpu.shader.from_builtin(name)
        except (ValueError, SystemError):
            continue
    raise RuntimeError("no built-in line shader")


def enable_nodes(datablock) -> None:
    """Make a material's or world's node tree the one used (a no-op from 5.0 on)."""
    if _NODE_TOGGLE:
        datablock.use_nodes = True
