"""Operators on control poses: Edit Controls, Apply, Restore Original, Freeze.

``anim.liesub_edit_controls`` (a toggle), ``anim.liesub_apply``, ``anim.liesub_restore`` and
``anim.liesub_freeze`` work on the selected objects (Object Mode; an armature object stands
for all of its refined bones) or pose bones (Pose Mode), through the steps of
:mod:`.derive`. Each is one undo step; all run from scripts and in background mode
(Edit Controls then keeps the preview data without drawing it).
"""

from __future__ import annotations

import bpy

from ..controls import derive
from ..controls import links as controls
from ..items import ChannelError, mode_poll, selected_items
from . import live, preferences


def _items(op, context):
    items = selected_items(context)
    if not items:
        op.report({"ERROR"}, "Nothing selected: select refined objects or pose bones")
    return items


def _owner_items(items) -> list:
    """The items, and for an object standing for its bones, its recorded bones."""
    out = []
    for item in items:
        out.append(item)
        link = controls.link_of(item)
        if (link is not None and link.generated is not None and link.record is None
                and isinstance(item, bpy.types.Object) and item.pose is not None):
            for key in controls.slot_records(link.generated, link.slot):
                bone = item.pose.bones.get(key.partition("|")[2])
                if bone is not None:
                    out.append(bone)
    return out


def _look(context):
    settings = preferences.settings(context)
    return settings.preview_size, settings.preview_keys


class _ControlsOperator(bpy.types.Operator):
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return mode_poll(cls, context)

    def execute(self, context):
        items = _items(self, context)
        if not items:
            return {"CANCELLED"}
        try:
            return self.run(context, _owner_items(items))
        except ChannelError as err:
            self.report({"ERROR"}, f"Nothing changed: {err}")
            return {"CANCELLED"}

    def finish(self, outcome, done: str, nothing: str):
        for message in outcome.warnings:
            self.report({"WARNING"}, message)
        if not outcome.changed:
            self.report({"WARNING"}, nothing)
            return {"CANCELLED"}
        self.report({"INFO"}, f"{done}: " + ", ".join(outcome.changed))
        return {"FINISHED"}


class ANIM_OT_liesub_edit_controls(_ControlsOperator):
    """Edit the control keys of the selected refined items with Blender's own tools (the
    refined motion follows in the preview); run again to write the refined keys"""

    bl_idname = "anim.liesub_edit_controls"
    bl_label = "Edit Controls (LieSub)"

    def run(self, context, items):
        if derive.editing_items(items):
            outcome = derive.apply(items)
            if not live.edited_items():
                live.stop(context)
            else:
                live.refresh(context)
            return self.finish(outcome, "Refined keys written for", "Nothing to apply")
        switched = derive.edit_controls(items)
        if not switched:
            self.report({"WARNING"}, "No selected item is refined by LieSub: refine it first")
            return {"CANCELLED"}
        live.start(context, _look(context))
        self.report({"INFO"}, "Editing the control keys of "
                    + ", ".join(ob.name for ob in switched))
        return {"FINISHED"}


class ANIM_OT_liesub_apply(_ControlsOperator):
    """Write the refined keys of the edited control keys and play the refined motion again"""

    bl_idname = "anim.liesub_apply"
    bl_label = "Apply Controls (LieSub)"

    def run(self, context, items):
        outcome = derive.apply(items)
        if live.edited_items():
            live.refresh(context)
        else:
            live.stop(context)
        return self.finish(outcome, "Refined keys written for",
                           "No selected item has its controls edited")


class ANIM_OT_liesub_restore(_ControlsOperator):
    """Give the selected refined items their original (control) keys back and remove the
    generated keys"""

    bl_idname = "anim.liesub_restore"
    bl_label = "Restore Original (LieSub)"

    def run(self, context, items):
        outcome = derive.restore(items)
        if live.is_watching():
            live.on_load_or_undo()
        return self.finish(outcome, "Original keys restored for",
                           "No selected item is refined by LieSub")


class ANIM_OT_liesub_freeze(_ControlsOperator):
    """Make the refined keys of the selected items plain keys with no link to their control
    keys (kept as an action named after the item, with a fake user)"""

    bl_idname = "anim.liesub_freeze"
    bl_label = "Freeze Refined Keys (LieSub)"

    def run(self, context, items):
        outcome = derive.freeze(items)
        if live.is_watching() and not live.edited_items():
            live.stop(context)
        return self.finish(outcome, "Refined keys frozen for",
                           "No selected item is refined by LieSub")


classes = (ANIM_OT_liesub_edit_controls, ANIM_OT_liesub_apply, ANIM_OT_liesub_restore,
           ANIM_OT_liesub_freeze)
