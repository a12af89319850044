"""Viewport preview: the refined poses of the selected items drawn as small axis tripods.

Like Figure 2 of the paper (a rigid-body motion shown as a sequence of frames), each refined
pose is drawn as three short axes (x red, y green, z blue), the original keys as larger
tripods and the path of the origin as a thin line. Nothing is written to the animation.

The preview is computed when it is switched on and whenever a setting changes while it is
shown; it is drawn by a ``SpaceView3D`` draw handler (``POST_VIEW``) with the ``gpu`` module.
In background mode there is no viewport: :func:`enable` refuses, but :func:`show` (used by
the live refresh of Edit Controls) keeps the preview data (:func:`current`) without
drawing it, so scripts and tests can check it.

Right after a run of the refine operator the preview shows that run's options
(:func:`after_run`); a settings change makes it follow the panel's options again. Linked
items (see :mod:`.controls`) are previewed from their control keys. While controls are
edited, :mod:`.live` recomputes the preview on every key edit (:func:`show`).

Parent motion: each refined pose is drawn with the parent's (object parent, or armature
and parent bone) world transform at that pose's time. The parent transform is evaluated
with ``scene.frame_set`` at no more than :data:`PARENT_SAMPLES` frames spread evenly over
the item's key range (one frame when the parent cannot move: an object without parent and
constraints), then interpolated linearly between those samples with the rotation part made
orthonormal again (polar decomposition); the samples are cached per item and key range, so
a live refresh after a key edit evaluates no frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from .. import compat
from ..controls import derive
from ..items import ChannelError, parent_matrix, parent_static, selected_items
from ..refine import plan as refine

#: The preview's state; the draw handler is the one resource to release. ``options``: the
#: last run's options while they are shown; ``look``: (tripod size, show keys);
#: ``parents``: cached parent samples {(item pointer, t0, t1): (frames, matrices)}.
_state = {"handle": None, "geometry": None, "batch": None, "options": None,
          "look": (0.25, True), "shown": False, "parents": {}, "settings": None}

#: Most frames at which a moving parent's transform is evaluated for one preview.
PARENT_SAMPLES = 48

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


def local_matrices(poses: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """``[[R, t], [0, 1]] @ diag(s, 1)`` for each pose: the channels' matrix_basis."""
    out = np.array(poses, dtype=np.float64, copy=True)
    out[:, :3, :3] *= np.asarray(scales, dtype=np.float64)[:, None, :]
    return out


def _sample_frames(t0: float, t1: float) -> np.ndarray:
    n = int(min(PARENT_SAMPLES, max(2, np.floor(t1 - t0) + 1)))
    return np.linspace(t0, t1, n)


def _with_stretch(frames, mats):
    """Samples with the stretch part of each sample's polar decomposition ``M = R P``."""
    u, _, vt = np.linalg.svd(mats[:, :3, :3])
    return frames, mats, np.swapaxes(u @ vt, 1, 2) @ mats[:, :3, :3]


def sample_parents(scene, items, ranges) -> list:
    """``(frames, matrices (k, 4, 4), stretch (k, 3, 3))`` of the parent transform of
    every item over its
    ``(t0, t1)`` range: :func:`parent_matrix` after ``scene.frame_set`` at each sample
    frame (every item at once per frame), cached; the scene's frame is put back."""
    cache = _state["parents"]
    out = [None] * len(items)
    todo = {}
    for i, (item, (t0, t1)) in enumerate(zip(items, ranges, strict=True)):
        if parent_static(item):
            out[i] = (np.array([t0]), parent_matrix(item)[None], None)
            continue
        key = (item.as_pointer(), float(t0), float(t1))
        if key in cache:
            out[i] = cache[key]
        else:
            todo[i] = (key, _sample_frames(t0, t1))
    if todo:
        frame, sub = scene.frame_current, scene.frame_subframe
        frames = np.unique(np.concatenate([f for _, f in todo.values()]))
        at = {}
        for f in frames.tolist():
            whole = int(np.floor(f))
            scene.frame_set(whole, subframe=float(f - whole))
            at[f] = [parent_matrix(items[i]) for i in todo]
        scene.frame_set(frame, subframe=sub)
        for j, (i, (key, fs)) in enumerate(todo.items()):
            cache[key] = out[i] = _with_stretch(fs, np.stack([at[f][j] for f in fs.tolist()]))
    return out


def parents_at(samples, times) -> np.ndarray:
    """The parent transform at ``times`` (m, 4, 4) from :func:`sample_parents` samples:
    linear between samples, rotation made orthonormal again by a polar decomposition (the
    stretch part interpolated linearly), constant beyond the ends."""
    frames, mats, stretch = samples if len(samples) == 3 else _with_stretch(*samples)
    times = np.asarray(times, dtype=np.float64)
    if len(frames) == 1:
        return np.broadcast_to(mats[0], (len(times), 4, 4)).copy()
    i = np.clip(np.searchsorted(frames, times) - 1, 0, len(frames) - 2)
    a = np.clip((times - frames[i]) / (frames[i + 1] - frames[i]), 0.0, 1.0)[:, None, None]
    out = (1.0 - a) * mats[i] + a * mats[i + 1]
    u, _, vt = np.linalg.svd(out[:, :3, :3])
    out[:, :3, :3] = (u @ vt) @ ((1.0 - a) * stretch[i] + a * stretch[i + 1])
    return out


def item_preview(item, parent_samples=None) -> ItemPreview:
    """World matrices of a refined item's refined poses and of its original keys.

    ``parent_samples``: see :func:`sample_parents`; None draws everything with the parent
    transform of the current frame.
    """
    if parent_samples is None:
        parent = parent_matrix(item.keys.item)
        at_refined = at_keys = parent
    else:
        at_refined = parents_at(parent_samples, item.refined.times)
        at_keys = parents_at(parent_samples, item.keys.times)
    sign = item.keys.scale_sign          # mirrored axes keep their sign
    refined = at_refined @ local_matrices(item.refined.poses, item.refined.scales * sign)
    keys = at_keys @ local_matrices(item.keys.poses, item.keys.scales * sign)
    return ItemPreview(item.keys.label, refined, keys)


def previews(scene, refined) -> list[ItemPreview]:
    """:class:`ItemPreview` of refined items (``refine.RefinedItem``), following the
    parents' motion."""
    items = [r.keys.item for r in refined]
    ranges = [(float(min(r.keys.times[0], r.refined.times[0])),
               float(max(r.keys.times[-1], r.refined.times[-1]))) for r in refined]
    samples = sample_parents(scene, items, ranges)
    return [item_preview(r, s) for r, s in zip(refined, samples, strict=True)]


def compute(context, options, items=None) -> list[ItemPreview]:
    """Preview data for ``items`` (default: the selected items), refined with ``options``
    (a refine.Options); linked items from their control keys."""
    items = selected_items(context) if items is None else items
    refined, _skipped = refine.plan_items(items, options,
                                          actions=derive.control_actions(items))
    context.view_layer.update()  # world matrices of the current frame
    return previews(context.scene, refined)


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
    """The preview is shown (in background mode, where :func:`show` keeps its data and
    nothing is drawn, too)."""
    return _state["shown"] or _state["handle"] is not None


def current():
    """The preview's line segments ``(coords, colors)``, or None when it is off."""
    return _state["geometry"]


def _tag_redraw(context):
    """Redraw the 3D viewports of the context's screen (every window's, from a timer)."""
    screen = getattr(context, "screen", None)
    if screen is not None:
        screens = [screen]
    else:
        wm = getattr(context, "window_manager", None)
        screens = [w.screen for w in wm.windows] if wm is not None else []
    for screen in screens:
        for area in screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def _options(settings):
    return _state["options"] or refine.Options.from_settings(settings)


def show(context, shown: list) -> None:
    """Show ``shown`` (:class:`ItemPreview` list) with the preview's tripod size and keys."""
    size, keys = _state["look"]
    _state["geometry"] = geometry(shown, size, keys)
    _state["batch"] = None  # rebuilt in the draw callback, where a GPU context exists
    _state["shown"] = True
    if not bpy.app.background:
        _add_handler()
    _tag_redraw(context)


def settings():
    """The settings block the shown preview of the selection uses (None when off)."""
    return _state["settings"]


def _update_geometry(context, settings) -> int:
    _state["look"] = (settings.preview_size, settings.preview_keys)
    _state["settings"] = settings
    shown = compute(context, _options(settings))
    show(context, shown)
    return len(shown)


def enable(context, settings) -> int:
    """Compute the preview and start drawing it; returns the number of items shown.

    ``settings``: the settings block (add-on preferences or ``WindowManager.liesub``) with
    the refine options and the preview's size and key tripods.
    """
    if bpy.app.background:
        raise ValueError("the preview needs a viewport (not available in background mode)")
    _state["parents"] = {}
    return _update_geometry(context, settings)


def _add_handler():
    if _state["handle"] is None:
        _state["handle"] = bpy.types.SpaceView3D.draw_handler_add(
            _draw, (), "WINDOW", "POST_VIEW"
        )


def disable(context=None):
    """Stop drawing the preview and drop its data (safe to call when it is off)."""
    handle = _state["handle"]
    _state.update(handle=None, geometry=None, batch=None, shown=False, options=None,
                  parents={}, settings=None)
    if handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(handle, "WINDOW")
    if context is not None:
        _tag_redraw(context)


def refresh(context, settings):
    """Recompute the preview after a settings change (no-op when it is off); from now on
    it shows the panel's options, not the last run's."""
    _state["options"] = None
    if not is_active():
        return
    try:
        _update_geometry(context, settings)
    except (ChannelError, refine.PlanError, ValueError):
        _state.update(geometry=None, batch=None)
    _tag_redraw(context)


def forget_parents() -> None:
    """Drop the cached parent samples (after undo or loading a file, the items' pointers
    may name other data)."""
    _state["parents"] = {}


def after_run(context, options) -> None:
    """After a run of the refine operator: a shown preview shows that run's options (the
    refined motion that now plays), until a setting changes."""
    if not is_active():
        return
    _state["options"] = options
    _state["parents"] = {}
    try:
        show(context, compute(context, options))
    except (ChannelError, refine.PlanError, ValueError):
        _state.update(geometry=None, batch=None)


def shown_options():
    """The options the preview shows when they are a run's (else None: the panel's)."""
    return _state["options"]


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
