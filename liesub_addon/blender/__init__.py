"""The Blender layer of LieSub: operators, panel, menus, preferences and the preview.

Modules, in the direction the data flows (F-curves -> read -> core -> write -> F-curves):
:mod:`.compat` (every Blender-version difference), :mod:`.items` (selection, labels, errors,
editability), :mod:`.scope` (shared actions, frame ranges), :mod:`.curves` (F-curves as
read, with :mod:`.segments` for Blender's key segment evaluation in numpy), :mod:`.read`
(keys -> arrays, with :mod:`.spins` for the played motion), :mod:`.write` (arrays -> keys,
with :mod:`.keyframes` for one F-curve's keys), :mod:`.controls` (the link between control
keys and refined motion), :mod:`.refine` (read -> core -> write), :mod:`.derive` (refining
through the control keys), :mod:`.run` (one run and its report, behind the Python API),
:mod:`.fitting` and :mod:`.fitrun` (control poses fitted to dense keys, and one fit run;
:mod:`.chains`, fitted bones' errors in their armature);
then the thin layers :mod:`.preview`, :mod:`.live` (the preview while controls are edited),
:mod:`.preferences`, :mod:`.operators`, :mod:`.control_ops`, :mod:`.ui`.
"""

import bpy


def _classes() -> tuple:
    from . import control_ops, operators, preferences, ui

    return (
        *preferences.classes,
        *operators.classes,
        *control_ops.classes,
        *ui.classes,
    )


def __getattr__(name):
    # The user interface modules are imported when registering (or when ``classes`` is
    # asked for), not with the package: scripts and the batch command that only call
    # ``api`` / ``run`` do not pay for them.
    if name == "classes":
        return _classes()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: ``classes``: every class of the add-on, registered in this order and unregistered in
#: reverse (a module attribute computed on access).


def register():
    from . import controls, live, preferences, preview, ui

    for cls in _classes():
        bpy.utils.register_class(cls)
    preferences.register_properties()
    for menu, func in ui.MENUS:
        getattr(bpy.types, menu).append(func)
    preview.register()
    live.register()
    controls.register()


def unregister():
    from . import controls, live, preferences, preview, ui

    controls.unregister()
    live.unregister()
    preview.unregister()
    for menu, func in reversed(ui.MENUS):
        getattr(bpy.types, menu).remove(func)
    preferences.unregister_properties()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
