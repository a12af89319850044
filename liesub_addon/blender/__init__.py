"""The Blender layer of LieSub: everything that touches bpy, in subpackages by what they hold.

In the direction the data flows (F-curves -> read -> core -> write -> F-curves), and the
direction imports run (never the other way):

- :mod:`.ui`: the panel and menus, the operators, the preferences, the viewport preview and
  its live refresh while control keys are edited (thin; imported only when registering);
- :mod:`.run` (one run and its report, behind :mod:`liesub_addon.api`) and
  :mod:`.fit.run` (one fit run);
- :mod:`.refine` (read -> core -> write, planned before anything is written),
  :mod:`.controls` (control poses: links, edit, restore, freeze), :mod:`.fit` (the Blender
  side of fitting);
- :mod:`.read` (F-curves -> arrays) and :mod:`.write` (arrays -> F-curves);
- :mod:`.items` (selection, labels, errors, editability) and :mod:`.compat` (every
  difference between Blender versions).
"""

import bpy


def _classes() -> tuple:
    from .ui import control_ops, operators, panels, preferences

    return (
        *preferences.classes,
        *operators.classes,
        *control_ops.classes,
        *panels.classes,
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
    from .controls import links
    from .ui import live, panels, preferences, preview

    for cls in _classes():
        bpy.utils.register_class(cls)
    preferences.register_properties()
    for menu, func in panels.MENUS:
        getattr(bpy.types, menu).append(func)
    preview.register()
    live.register()
    links.register()


def unregister():
    from .controls import links
    from .ui import live, panels, preferences, preview

    links.unregister()
    live.unregister()
    preview.unregister()
    for menu, func in reversed(panels.MENUS):
        getattr(bpy.types, menu).remove(func)
    preferences.unregister_properties()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
