"""The Blender layer of LieSub: operators, panel, menus, preferences and the preview.

Modules, in the direction the data flows (F-curves -> read -> core -> write -> F-curves):
:mod:`.compat` (every Blender-version difference), :mod:`.items` (selection, labels,
errors, editability), :mod:`.scope` (shared actions, frame ranges), :mod:`.curves`
(F-curves as read), :mod:`.read` (keys -> arrays, with :mod:`.spins` for the played
motion), :mod:`.write` (arrays -> keys, with :mod:`.keyframes` for one F-curve's keys);
then the thin layers :mod:`.operators`, :mod:`.preview`, :mod:`.preferences`, :mod:`.ui`.
"""

import bpy

from . import operators, preferences, preview, ui

#: Every class of the add-on, registered in this order and unregistered in reverse.
classes = (
    *preferences.classes,
    *operators.classes,
    *ui.classes,
)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    preferences.register_properties()
    for menu, func in ui.MENUS:
        getattr(bpy.types, menu).append(func)
    preview.register()


def unregister():
    preview.unregister()
    for menu, func in reversed(ui.MENUS):
        getattr(bpy.types, menu).remove(func)
    preferences.unregister_properties()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
