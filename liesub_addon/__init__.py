"""LieSub: log-exponential subdivision of rigid-body animation in SE(3).

The mathematics lives in :mod:`liesub_addon.core` (pure numpy, usable without Blender).
The Blender layer is imported only by :func:`register`, so ``import liesub_addon.core``
works in any Python.
"""


def register():
    from .blender import register as _register

    _register()


def unregister():
    from .blender import unregister as _unregister

    _unregister()
