"""Viewport preview: the refined poses of the selected items drawn as small axis tripods.

Like Figure 2 of the paper (a rigid-body motion shown as a sequence of frames), each refined
pose is drawn as three short axes (x red, y green, z blue), the original keys as larger
tripods and the path of the origin as a thin line. Nothing is written to the animation.

The preview is computed when it is switched on and whenever a setting changes while it is
shown; it is drawn by a ``SpaceView3D`` draw handler (``POST_VIEW``) with the ``gpu`` module.
It is never active in background mode (no viewport, and ``gpu`` cannot draw there).
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from . import compat, refine
from .items import ChannelError, selected_items

#: The preview's state; the draw handler is the one resource to release.
_state = {"handle": None, "geometry": None, "batch": None}

AXIS_COLORS = np.array(
    [[0.95, 0.25, 0.25, 1.0], [0.35, 0.85, 0.25, 1.0], [0.25, 0.45, 1.0, 1.0]]
)
PATH_COLOR = (0.85, 0.85, 0.85, 0.5)
GHOST_ALPHA = 0.55


@dataclass(slots=True)
class ItemPreview:
    label: str
    refined: np.ndarray  # (m, 4, 4) world matrices of the refined poses
    keys: np.ndarray  # (n, 4, 4) world matrices of the original key poses


def _np(matrix) -> np.ndarray:
    return np.array(matrix, dtype=np.float64)


def parent_matrix(item) -> np.ndarray:
    """The world transform that the item's own channels (matrix_basis) are applied in.

    Object: ``matrix_world @ matrix_basis^-1`` (parent, parent inverse, constraints of the
    current frame). Pose bone: ``armature.matrix_world @ bone.matrix @ matrix_basis^-1``
    (rest pose and parent chain of the current frame).
    """
    if isinstance(item, bpy.types.PoseBone):
        outer = _np(item.id_data.matrix_world) @ _np(item.matrix)
    else:
        outer = _np(item.matrix_world)
    return outer @ np.linalg.pinv(_np(item.matrix_basis))


def local_matrices(poses: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """``[[R, t], [0, 1]] @ diag(s, 1)`` for each pose: the channels' matrix_basis."""
    out = np.array(poses, dtype=np.float64, copy=True)
    out[:, :3, :3] *= np.asarray(scales, dtype=np.float64)[:, None, :]
    return out


def item_preview(item) -> ItemPreview:
    """World matrices of a refined item's refined poses and of its original keys."""
    parent = parent_matrix(item.keys.item)
    sign = item.keys.scale_sign          # mirrored axes keep their sign
    refined = parent @ local_matrices(item.refined.poses, item.refined.scales * sign)
    keys = parent @ local_matrices(item.keys.poses, item.keys.scales * sign)
    return ItemPreview(item.keys.label, refined, keys)


def compute(context, options) -> list[ItemPreview]:
    """Preview data for the selected items, refined with ``options`` (a refine.Options)."""
    items = selected_items(context)
    refined, _skipped = refine.plan_items(items, options)
    context.view_layer.update()  # world matrices of the current frame
    return [item_preview(item) for item in refined]


def tripod_lines(matrices: np.ndarray, size: float, alpha: float = 1.0):
    """Line segments of one tripod per matrix: ``(coords (6m, 3), colors (6m, 4))``.

    Each tripod has three segments from the origin along the normalized x, y and z axes of
    the matrix (scale does not change the tripod's size), ``size`` long.
    """
    m = np.asarray(matrices, dtype=np.float64).reshape(-1, 4, 4)
    origin = m[:, :3, 3]
    axes = np.swapaxes(m[:, :3, :3], 1, 2)  # (m, axis, xyz): the columns
    norms = np.linalg.norm(axes, axis=2, keepdims=True)
    axes = axes / np.where(norms > 0.0, norms, 1.0)
    ends = origin[:, None, :] + size * axes
    coords = np.stack([np.broadcast_to(origin[:, None, :], ends.shape), ends], axis=2)
    colors = np.broadcast_to(AXIS_COLORS[None, :, None, :], (len(m), 3, 2, 4)).copy()
    colors[..., 3] *= alpha
    return coords.reshape(-1, 3), colors.reshape(-1, 4)


def path_lines(matrices: np.ndarray):
    """Segments joining consecutive origins: ``(coords (2(m-1), 3), colors)``."""
    origin = np.asarray(matrices, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
    if len(origin) < 2:
        return np.zeros((0, 3)), np.zeros((0, 4))
    coords = np.stack([origin[:-1], origin[1:]], axis=1).reshape(-1, 3)
    colors = np.broadcast_to(np.array(PATH_COLOR), (len(coords), 4))
    return coords, colors


def geometry(previews, size: float, show_keys: bool = True):
    """All line segments of a preview: ``(coords (k, 3) float32, colors (k, 4) float32)``."""
    parts = []
    for p in previews:
        parts.append(path_lines(p.refined))
        parts.append(tripod_lines(p.refined, size, GHOST_ALPHA))
        if show_keys:
            parts.append(tripod_lines(p.keys, 2.0 * size, 1.0))
    if not parts:
        return np.zeros((0, 3), np.float32), np.zeros((0, 4), np.float32)
    coords = np.concatenate([c for c, _ in parts]).astype(np.float32)
    colors = np.concatenate([c for _, c in parts]).astype(np.float32)
    return coords, colors


# --------------------------------------------------------------------------- state
def is_active() -> bool:
    return _state["handle"] is not None


def _tag_redraw(context):
    screen = getattr(context, "screen", None)
    if screen is None:
        return
    for area in screen.areas:
        if area.type == "VIEW_3D":
            area.tag_redraw()


def _update_geometry(context, settings) -> int:
    previews = compute(context, refine.Options.from_settings(settings))
    _state["geometry"] = geometry(previews, settings.preview_size, settings.preview_keys)
    _state["batch"] = None  # rebuilt in the draw callback, where a GPU context exists
    return len(previews)


def enable(context, settings) -> int:
    """Compute the preview and start drawing it; returns the number of items shown.

    ``settings``: the settings block (add-on preferences or ``WindowManager.liesub``) with
    the refine options and the preview's size and key tripods.
    """
    if bpy.app.background:
        raise ValueError("the preview needs a viewport (not available in background mode)")
    count = _update_geometry(context, settings)
    _add_handler()
    _tag_redraw(context)
    return count


def _add_handler():
    if _state["handle"] is None:
        _state["handle"] = bpy.types.SpaceView3D.draw_handler_add(
            _draw, (), "WINDOW", "POST_VIEW"
        )


def disable(context=None):
    """Stop drawing the preview and drop its data (safe to call when it is off)."""
    handle = _state["handle"]
    _state.update(handle=None, geometry=None, batch=None)
    if handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(handle, "WINDOW")
    if context is not None:
        _tag_redraw(context)


def refresh(context, settings):
    """Recompute the preview after a settings change (no-op when it is off)."""
    if not is_active():
        return
    try:
        _update_geometry(context, settings)
    except (ChannelError, ValueError):
        _state.update(geometry=None, batch=None)
    _tag_redraw(context)


def _draw():
    geom = _state["geometry"]
    if geom is None or len(geom[0]) == 0:
        return
    import gpu
    from gpu_extras.batch import batch_for_shader

    if _state["batch"] is None:
        name, shader = compat.line_shader()
        coords, colors = geom
        batch = batch_for_shader(shader, "LINES", {"pos": coords, "color": colors})
        _state["batch"] = (name, shader, batch)
    name, shader, batch = _state["batch"]
    gpu.state.blend_set("ALPHA")
    gpu.state.depth_test_set("LESS_EQUAL")
    shader.bind()
    if name.startswith("POLYLINE"):
        shader.uniform_float("viewportSize", gpu.state.viewport_get()[2:])
        shader.uniform_float("lineWidth", 2.0)
    batch.draw(shader)
    gpu.state.depth_test_set("NONE")
    gpu.state.blend_set("NONE")


@bpy.app.handlers.persistent
def _on_load_pre(*_args):
    # The previewed items belong to the file being closed.
    disable()


def register():
    if _on_load_pre not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_on_load_pre)


def unregister():
    disable()
    if _on_load_pre in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_on_load_pre)
