"""The items LieSub works on: objects and pose bones, their labels, paths and editability.

An *item* is a ``bpy.types.Object`` (Object Mode) or a ``bpy.types.PoseBone`` (Pose Mode).
Its transform channels are ``location``, the rotation property of its rotation mode and
``scale``, on its owner ID (the object, or the armature object for a pose bone) under a
data-path prefix (``pose.bones["Name"].`` for a bone). Every problem with an item is a
:class:`ChannelError` that names it.

Nothing here reads or writes keys (see :mod:`.read` and :mod:`.write`).
"""

from __future__ import annotations

import bpy
import numpy as np

from ..core import conversions as conv
from . import compat

__all__ = [
    "OBJECT_GROUP",
    "ChannelError",
    "channel_table",
    "check_editable",
    "editability_error",
    "first_problem",
    "item_label",
    "parent_matrix",
    "parent_static",
    "paths",
    "rotation_path",
    "selected_items",
]

#: F-curve group of an object's transform channels (a pose bone's group is its name).
OBJECT_GROUP = "Object Transforms"

#: Reasons of a ChannelError for which the item is skipped instead of failing the run.
SKIP_REASONS = frozenset({"too_few_keys", "nla_strips", "simulated", "constrained",
                          "driven"})


class ItemError(ValueError):
    """An error that belongs to one item: ``item`` is its label (None: the whole run) and
    ``message`` what is wrong; ``str(err)`` is ``"item: message"`` (or the message alone).
    A run finds the item an error is about from ``item``, never from the text."""

    def __init__(self, item: str | None, message: str):
        super().__init__(message if item is None else f"{item}: {message}")
        self.item = item
        self.message = message


class ChannelError(ItemError):
    """A problem with the keyed channels of one item.

    ``label`` names the item, ``message`` says what is wrong, ``reason`` is a code for it
    (``"linked"``, ``"not_editable"``, ``"not_finite"``, ``"too_few_keys"``,
    ``"nla_strips"``, ``"simulated"``, ``"constrained"``, ``"driven"``, ``"bad_scale"``,
    ``"scale_sign"``, ``"zero_quaternion"``, ``"reversed_strip"``, ``"bad_shape"``,
    ``"no_keys"``, ``"not_increasing"``).
    ``str(err)`` is ``"label: message"``.
    """

    def __init__(self, label: str, message: str, reason: str):
        super().__init__(label, message)
        self.label = label
        self.reason = reason

    @property
    def too_few_keys(self) -> bool:
        """Fewer than two key times in the active action (``"too_few_keys"``, or
        ``"nla_strips"``: the keys are in NLA strips; ``"simulated"``: a rigid-body
        simulation moves it, unbaked; ``"constrained"`` / ``"driven"``: constraints or
        drivers move it, unbaked): the item is skipped rather than failing a run."""
        return self.reason in SKIP_REASONS


def item_label(item) -> str:
    """``"Cube"`` for an object, ``"Armature: Bone"`` for a pose bone."""
    if isinstance(item, bpy.types.PoseBone):
        return f"{item.id_data.name}: {item.name}"
    return item.name


def mode_poll(cls, context) -> bool:
    """The operators' poll: the items are objects (Object Mode) or pose bones (Pose Mode);
    in another mode the operator says so."""
    if context.mode not in {"OBJECT", "POSE"}:
        cls.poll_message_set("Works in Object Mode (objects) or Pose Mode (pose bones)")
        return False
    return True


def selected_items(context) -> list:
    """Selected objects (Object Mode) or selected pose bones (Pose Mode), in a stable order.

    Objects are sorted by name; pose bones by armature name, then by their order in
    ``pose.bones``. Other modes give an empty list.
    """
    mode = context.mode
    if mode == "POSE":
        # Context members that a restricted context (a script's override) may lack.
        bones = getattr(context, "selected_pose_bones", None)
        if bones is None:
            objs = getattr(context, "objects_in_mode", None) or [context.object]
            bones = [
                pb for ob in objs if ob is not None and ob.pose is not None
                for pb in ob.pose.bones if compat.bone_selected(pb)
            ]
        order = {}
        for pb in bones:
            arm = pb.id_data
            if arm.name not in order:
                order[arm.name] = {b.name: i for i, b in enumerate(arm.pose.bones)}
        return sorted(bones, key=lambda pb: (pb.id_data.name, order[pb.id_data.name][pb.name]))
    if mode == "OBJECT":
        return sorted(context.selected_objects, key=lambda ob: ob.name)
    return []


def paths(item):
    """(owner ID, data-path prefix, F-curve group name) of an object or pose bone."""
    if isinstance(item, bpy.types.PoseBone):
        prefix = f'pose.bones["{bpy.utils.escape_identifier(item.name)}"].'
        return item.id_data, prefix, item.name
    return item, "", OBJECT_GROUP


def rotation_path(mode: str) -> str:
    """The rotation property of a rotation mode."""
    if mode == "QUATERNION":
        return "rotation_quaternion"
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle"
    return "rotation_euler"


def channel_table(item, mode=None) -> list:
    """[(kind, component, data_path, index)] of the transform channels in the item's mode:
    location 0-2, the rotation components, scale 0-2 (the columns of the read values)."""
    _, prefix, _ = paths(item)
    if mode is None:
        mode = item.rotation_mode
    rot = rotation_path(mode)
    table = [("location", i, prefix + "location", i) for i in range(3)]
    table += [("rotation", i, prefix + rot, i) for i in range(conv.rotation_size(mode))]
    table += [("scale", i, prefix + "scale", i) for i in range(3)]
    return table


def editability_error(item, label, action=None) -> ChannelError | None:
    """Why the item's keys cannot be changed (linked data, a non-editable override or
    action), or None when they can."""
    id_data = item.id_data
    if id_data.library is not None:
        return ChannelError(
            label, f"is linked from the library '{id_data.library.filepath}' and cannot be "
            "changed (make it local first)", "linked")
    if id_data.override_library is not None and not id_data.is_editable:
        return ChannelError(label, "is a non-editable library override", "not_editable")
    if action is not None:
        if action.library is not None:
            return ChannelError(
                label, f"its action '{action.name}' is linked from the library "
                f"'{action.library.filepath}' and cannot be changed", "linked")
        if not action.is_editable:
            return ChannelError(label, f"its action '{action.name}' is not editable",
                                "not_editable")
    return None


def check_editable(item, label, action=None) -> None:
    """Raise the :func:`editability_error` of the item, if any."""
    err = editability_error(item, label, action)
    if err is not None:
        raise err


def first_problem(mask, lens) -> np.ndarray:
    """Per item, the offset of the first True of its run in ``mask``, or -1.

    ``mask`` (sum of lens,) holds one flag per row of the items' rows one after the other
    (item b owns ``lens[b]`` consecutive rows); the result (len(lens),) is what a check of
    each item alone would find first, computed for the whole batch at once.
    """
    mask = np.asarray(mask, dtype=bool)
    lens = np.asarray(lens, dtype=np.intp)
    out = np.full(len(lens), -1, dtype=np.intp)
    if mask.size == 0 or not mask.any():
        return out
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.intp)
    nonempty = np.flatnonzero(lens > 0)
    pos = np.where(mask, np.arange(mask.size), mask.size)
    first = np.minimum.reduceat(pos, starts[nonempty])
    hit = first < starts[nonempty] + lens[nonempty]
    out[nonempty[hit]] = first[hit] - starts[nonempty][hit]
    return out


def parent_matrix(item) -> np.ndarray:
    """The world transform that the item's own channels (matrix_basis) are applied in.

    Object: ``matrix_world @ matrix_basis^-1`` (parent, parent inverse, constraints of the
    current frame). Pose bone: ``armature.matrix_world @ bone.matrix @ matrix_basis^-1``
    (rest pose and parent chain of the current frame).
    """
    if isinstance(item, bpy.types.PoseBone):
        outer = np.array(item.id_data.matrix_world, dtype=np.float64) @ \
            np.array(item.matrix, dtype=np.float64)
    else:
        outer = np.array(item.matrix_world, dtype=np.float64)
    return outer @ np.linalg.pinv(np.array(item.matrix_basis, dtype=np.float64))


def parent_static(item) -> bool:
    """The parent transform cannot change over time: an object without parent and
    constraints, whose channels are in the world. (A pose bone's rest chain and armature
    may move.)"""
    return (not isinstance(item, bpy.types.PoseBone) and item.parent is None
            and len(item.constraints) == 0)
