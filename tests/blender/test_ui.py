"""Registration, the sidebar panel, menu entries, preferences and the viewport preview."""

from __future__ import annotations

import inspect
import math
import sys
import types

import addon_utils
import bpy
import helpers as h
import numpy as np
import pytest
from mathutils import Matrix

import liesub_addon
from liesub_addon import core
from liesub_addon.core.analysis import verdict
from liesub_addon.options import OPTIONS

pytestmark = pytest.mark.bpy

MENUS = ("GRAPH_MT_key", "DOPESHEET_MT_key", "VIEW3D_MT_object_animation")
CLASSES = ("VIEW3D_PT_liesub", "VIEW3D_PT_liesub_fit", "ANIM_OT_liesub_subdivide",
           "ANIM_OT_liesub_fit",
           "ANIM_OT_liesub_preview",
           "LIESUB_PG_settings", "LIESUB_AP_preferences", "ANIM_OT_liesub_edit_controls",
           "ANIM_OT_liesub_apply", "ANIM_OT_liesub_restore", "ANIM_OT_liesub_freeze")


def blender_module(name):
    return sys.modules[f"liesub_addon.blender.{name}"]


def draw_funcs(menu):
    return list(getattr(getattr(bpy.types, menu).draw, "_draw_funcs", []))


@pytest.fixture
def scene():
    return h.reset_scene()


# --------------------------------------------------------------------------- registration
def test_register_unregister_round_trip():
    h.ensure_registered()
    ui = blender_module("ui.panels")
    preview = blender_module("ui.preview")
    classes = sys.modules["liesub_addon.blender"].classes
    assert all(cls.is_registered for cls in classes)
    for menu in MENUS:
        assert ui.menu_func in draw_funcs(menu), menu
    assert "liesub" in bpy.types.WindowManager.bl_rna.properties
    assert preview._on_load_pre in bpy.app.handlers.load_pre

    liesub_addon.unregister()
    try:
        assert not any(cls.is_registered for cls in classes)
        assert getattr(bpy.types, "VIEW3D_PT_liesub", None) is None
        assert getattr(bpy.types, "ANIM_OT_liesub_subdivide", None) is None
        for menu in MENUS:
            assert ui.menu_func not in draw_funcs(menu), menu
        assert "liesub" not in bpy.types.WindowManager.bl_rna.properties
        assert preview._on_load_pre not in bpy.app.handlers.load_pre
        assert not preview.is_active()
    finally:
        liesub_addon.register()
    assert all(cls.is_registered for cls in classes)
    assert bpy.types.VIEW3D_PT_liesub.is_registered
    for menu in MENUS:
        assert draw_funcs(menu).count(ui.menu_func) == 1, menu
    assert bpy.ops.anim.liesub_subdivide.poll()


def test_classes_tuple_registers_in_order():
    blender = sys.modules["liesub_addon.blender"]
    names = [c.__name__ for c in blender.classes]
    assert set(names) == set(CLASSES)
    # the property group comes before the preferences that mirror it, the panels last,
    # the sub-panel after its parent
    assert names.index("LIESUB_PG_settings") < names.index("LIESUB_AP_preferences")
    assert names[-2:] == ["VIEW3D_PT_liesub", "VIEW3D_PT_liesub_fit"]


# --------------------------------------------------------------------------- panel, menus
def test_panel_is_in_the_sidebar_animation_tab():
    h.ensure_registered()
    for panel in (bpy.types.VIEW3D_PT_liesub, bpy.types.VIEW3D_PT_liesub_fit):
        assert panel.bl_space_type == "VIEW_3D"
        assert panel.bl_region_type == "UI"
        assert panel.bl_category == "Animation"
        assert panel.is_registered


def test_fit_is_a_sub_panel_below_the_refine_part(scene):
    fit = bpy.types.VIEW3D_PT_liesub_fit
    assert fit.bl_parent_id == "VIEW3D_PT_liesub" and fit.bl_label == "Fit Dense Keys"
    assert "DEFAULT_CLOSED" not in getattr(fit, "bl_options", set())
    # the parent draws no fit option or button: the status box follows Refine Keys
    layout = h.FakeLayout()
    bpy.types.VIEW3D_PT_liesub.draw(types.SimpleNamespace(layout=layout), bpy.context)
    assert not any(e[0] == "operator" and e[1] == "anim.liesub_fit" for e in layout.log)
    assert not any(e[0] == "prop" and e[1].startswith("fit_") for e in layout.log)
    layout = h.FakeLayout()
    fit.draw(types.SimpleNamespace(layout=layout), bpy.context)
    assert layout.log[-1] == ("operator", "anim.liesub_fit", "Fit Control Poses")
    assert ("prop", "fit_scheme", None) in layout.log
    # and both poll as the panel does (Object and Pose Mode)
    assert fit.poll(bpy.context) == bpy.types.VIEW3D_PT_liesub.poll(bpy.context)


def test_pose_animation_menu_is_the_object_animation_menu():
    # Pose > Animation is VIEW3D_MT_object_animation in this Blender version, so the one
    # entry appears in Object > Animation and Pose > Animation.
    source = inspect.getsource(bpy.types.VIEW3D_MT_pose.draw)
    assert '"VIEW3D_MT_object_animation"' in source


def test_menu_entry_draws_the_operator():
    h.ensure_registered()
    layout = h.FakeLayout()
    blender_module("ui.panels").menu_func(types.SimpleNamespace(layout=layout), bpy.context)
    assert ("operator", "anim.liesub_subdivide", "Refine Keys (LieSub)") in layout.log
    assert ("operator", "anim.liesub_fit", "Fit Control Poses (LieSub)") in layout.log


def test_panel_has_the_fit_button(scene):
    layout = h.draw_panels()
    assert ("operator", "anim.liesub_fit", "Fit Control Poses") in layout.log


@pytest.mark.parametrize("scheme", ["CUBIC_BSPLINE", "FOUR_POINT", "DFH", "BSPLINE",
                                    "SIX_POINT", "CHAIKIN"])
def test_panel_shows_the_theorem5_verdict_of_the_chosen_scheme(scene, scheme):
    settings = bpy.context.window_manager.liesub
    settings.scheme = scheme
    settings.degree = 4
    settings.four_point_tension = 0.05
    settings.dfh_tension = 0.01
    refine = blender_module("refine.plan")
    w = {"FOUR_POINT": "1/20", "DFH": "1/100"}.get(scheme)
    expected = verdict(refine.make_scheme(scheme, 4, w))
    layout = h.draw_panels()
    labels = [e[1] for e in layout.log if e[0] == "label"]
    assert expected in labels
    # the Refine part (the Fit sub-panel, after the Refine Keys button, follows its own
    # scheme)
    at = layout.log.index(("operator", "anim.liesub_subdivide", "Refine Keys"))
    props = [e[1] for e in layout.log[:at] if e[0] == "prop"]
    assert ("degree" in props) == (scheme == "BSPLINE")
    assert ("four_point_tension" in props) == (scheme == "FOUR_POINT")
    assert ("dfh_tension" in props) == (scheme == "DFH")
    assert ("operator", "anim.liesub_subdivide", "Refine Keys") in layout.log
    assert "0 objects selected" in labels


def test_verdicts_differ_between_schemes(scene):
    settings = bpy.context.window_manager.liesub
    ui = blender_module("ui.panels")
    settings.scheme = "CUBIC_BSPLINE"
    assert ui.settings_verdict(settings) == "C2 for dense keys (Theorem 5, k = 1)"
    settings.scheme = "FOUR_POINT"
    settings.four_point_tension = 0.0625
    assert ui.settings_verdict(settings).startswith("C1 for dense keys")


def test_the_fit_box_shows_the_verdict_of_its_own_scheme(scene):
    settings = bpy.context.window_manager.liesub
    ui = blender_module("ui.panels")
    settings.scheme, settings.fit_scheme = "CUBIC_BSPLINE", "FOUR_POINT"
    settings.four_point_tension = 0.0625
    refine_verdict = ui.settings_verdict(settings)
    fit_verdict = ui.settings_verdict(settings, "fit")
    assert refine_verdict.startswith("C2") and fit_verdict.startswith("C1 for dense keys")
    layout = h.draw_panels()
    labels = [e[1] for e in layout.log if e[0] == "label"]
    at = layout.log.index(("operator", "anim.liesub_subdivide", "Refine Keys"))
    fit_at = layout.log.index(("operator", "anim.liesub_fit", "Fit Control Poses"))
    before = [e[1] for e in layout.log[:at] if e[0] == "label"]
    fit_part = [e[1] for e in layout.log[at:fit_at] if e[0] == "label"]
    short = fit_verdict.replace(" for dense keys", "")  # one short line in the narrow box
    assert short.startswith("C1 (Theorem 5") and refine_verdict in before
    assert short in fit_part and all(v not in fit_part for v in (refine_verdict, fit_verdict))
    assert labels.count(short) == 1
    settings.fit_scheme = "CUBIC_BSPLINE"
    layout = h.draw_panels()
    fit_at = layout.log.index(("operator", "anim.liesub_fit", "Fit Control Poses"))
    fit_part = [e[1] for e in layout.log[:fit_at] if e[0] == "label"]
    assert refine_verdict.replace(" for dense keys", "") in fit_part


class FakeOperator(types.SimpleNamespace):
    """Stands in for an operator instance: assigning a property marks it as set, as in
    Blender (invoke and execute cannot be driven through bpy.ops in background mode, where
    there is no window event and Blender calls execute directly)."""

    PROPS = (*(o.name for o in OPTIONS), "tension_scheme")   # the operator's properties

    def __setattr__(self, name, value):
        if name in self.PROPS and "is_set" in self.__dict__:
            self.__dict__["is_set"].add(name)
        super().__setattr__(name, value)


def _fake_operator(scheme="CUBIC_BSPLINE", set_names=(), **values):
    op_cls = bpy.types.ANIM_OT_liesub_subdivide
    defaults = {o.name: o.default for o in OPTIONS}      # every option (the table's)
    defaults.update(scheme=scheme, degree=3, tension=0.0625, tension_scheme="", rounds=3,
                    group="SE3", cyclic="AUTO", key_placement="SUBDIVISION",
                    keep_original=True, keep_holds=True,
                    single_user=False, frame_range="ALL", frame_start=1, frame_end=250,
                    rotation_path="AUTO")
    defaults.update(values)
    fake = FakeOperator(**defaults)
    fake.is_set = set(set_names)
    fake.properties = types.SimpleNamespace(is_property_set=lambda name: name in fake.is_set)
    fake.layout = h.FakeLayout()
    fake.gather_options = lambda update=True: op_cls.gather_options(fake, update)
    fake.operation = op_cls.operation
    fake.executed = []
    fake.execute = lambda context: fake.executed.append(fake.gather_options()) or {"FINISHED"}
    return fake


@pytest.mark.parametrize(
    "scheme, shown, hidden",
    [
        ("CUBIC_BSPLINE", [], ["degree", "tension"]),
        ("BSPLINE", ["degree"], ["tension"]),
        ("FOUR_POINT", ["tension"], ["degree"]),
        ("DFH", ["tension"], ["degree"]),
        ("SIX_POINT", [], ["degree", "tension"]),
    ],
)
def test_redo_panel_shows_degree_and_tension_only_when_relevant(scheme, shown, hidden):
    h.ensure_registered()
    fake = _fake_operator(scheme)
    bpy.types.ANIM_OT_liesub_subdivide.draw(fake, bpy.context)
    props = [e[1] for e in fake.layout.log if e[0] == "prop"]
    for name in ("scheme", "rounds", "group", "cyclic", "key_placement", "keep_original",
                 "rotation_path", *shown):
        assert name in props
    for name in hidden:
        assert name not in props
    refine = blender_module("refine.plan")
    assert ("label", verdict(refine.make_scheme(scheme)), "INFO") in fake.layout.log


# --------------------------------------------------------------------------- preferences
def test_invoke_copies_the_defaults_the_caller_did_not_set(scene):
    settings = bpy.context.window_manager.liesub
    settings.scheme = "DFH"
    settings.dfh_tension = 0.01
    settings.rounds = 5
    settings.group = "SO3_R3"
    settings.keep_original = False
    fake = _fake_operator(set_names={"rounds"}, rounds=2)
    bpy.types.ANIM_OT_liesub_subdivide.invoke(fake, bpy.context, None)
    (opts,) = fake.executed
    assert opts.scheme == "DFH" and str(opts.tension) == "1/100"
    assert opts.rounds == 2  # set by the caller: kept
    assert opts.group == "SO3_R3" and opts.keep_original is False


def test_tension_follows_a_scheme_change_in_the_redo_panel(scene):
    op_cls = bpy.types.ANIM_OT_liesub_subdivide
    # first run: four-point with the caller's tension
    fake = _fake_operator("FOUR_POINT", set_names={"tension"}, tension=0.05)
    assert str(op_cls.gather_options(fake).tension) == "1/20"
    assert fake.tension_scheme == "FOUR_POINT"
    # redo with DFH: the four-point tension does not carry over; the preferences' DFH
    # tension is used
    bpy.context.window_manager.liesub.dfh_tension = 0.004
    fake.scheme = "DFH"
    assert str(op_cls.gather_options(fake).tension) == "1/250"
    assert fake.tension == pytest.approx(0.004)
    # then the tension edited for DFH is used
    fake.tension = 0.01
    assert str(op_cls.gather_options(fake).tension) == "1/100"
    # a script call without a tension gets the standard one, whatever the preferences say
    script = _fake_operator("DFH")
    assert str(op_cls.gather_options(script).tension) == "1/128"


def test_addon_preferences_are_the_settings_when_enabled(scene):
    prefs_mod = blender_module("ui.preferences")
    assert prefs_mod.settings(bpy.context) == bpy.context.window_manager.liesub
    liesub_addon.unregister()
    try:
        assert addon_utils.enable("liesub_addon", default_set=True) is not None
        addon = bpy.context.preferences.addons.get("liesub_addon")
        assert addon is not None
        prefs = addon.preferences
        assert prefs.bl_rna.identifier == "LIESUB_AP_preferences"
        assert prefs_mod.settings(bpy.context) == prefs
        # defaults equal the operator's defaults
        op_props = bpy.ops.anim.liesub_subdivide.get_rna_type().properties
        for name in ("scheme", "degree", "rounds", "group", "cyclic", "key_placement",
                     "keep_original", "rotation_path", "ends"):
            assert getattr(prefs, name) == op_props[name].default, name
        # the fit's own values, apart: the fit operator's defaults
        fit_props = bpy.ops.anim.liesub_fit.get_rna_type().properties
        for name in ("scheme", "group", "ends"):
            assert getattr(prefs, f"fit_{name}") == fit_props[name].default, name
            assert fit_props[name].default != op_props[name].default, name
        assert prefs.four_point_tension == pytest.approx(1 / 16)
        assert prefs.dfh_tension == pytest.approx(1 / 128)
        layout = h.FakeLayout()
        values = {n: getattr(prefs, n) for n in ("scheme", "frame_range", "fit_impacts",
                                                 "fit_scheme", "ends", "fit_ends")}
        prefs_mod.LIESUB_AP_preferences.draw(types.SimpleNamespace(layout=layout, **values),
                                             bpy.context)
        assert any(e[0] == "prop" and e[1] == "rounds" for e in layout.log)
    finally:
        addon_utils.disable("liesub_addon", default_set=True)
        if getattr(bpy.types, "ANIM_OT_liesub_subdivide", None) is None:
            liesub_addon.register()
    assert getattr(bpy.types, "ANIM_OT_liesub_subdivide", None) is not None


# --------------------------------------------------------------------------- preview
def test_preview_cannot_start_in_background_mode(scene):
    preview = blender_module("ui.preview")
    assert bpy.app.background
    assert not bpy.ops.anim.liesub_preview.poll()
    with pytest.raises(ValueError, match="background"):
        preview.enable(bpy.context, bpy.context.window_manager.liesub)
    assert not preview.is_active()


def test_tripod_lines_geometry():
    preview = blender_module("ui.preview")
    M = np.array(Matrix.Translation((1.0, 2.0, 3.0)) @ Matrix.Rotation(math.pi / 2, 4, "Z")
                 @ Matrix.Diagonal((2.0, 2.0, 2.0, 1.0)))
    coords, colors = preview.tripod_lines(M[None], 0.5, alpha=0.25)
    assert coords.shape == (6, 3) and colors.shape == (6, 4)
    origin = np.array([1.0, 2.0, 3.0])
    for k in range(3):
        np.testing.assert_allclose(coords[2 * k], origin)
    # scale does not change the tripod: x axis -> +y, y axis -> -x, z stays
    # (mathutils works in single precision)
    np.testing.assert_allclose(coords[1], origin + [0.0, 0.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(coords[3], origin + [-0.5, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(coords[5], origin + [0.0, 0.0, 0.5], atol=1e-6)
    assert np.argmax(colors[0, :3]) == 0 and np.argmax(colors[2, :3]) == 1
    assert np.argmax(colors[4, :3]) == 2
    np.testing.assert_allclose(colors[:, 3], 0.25)
    path, _ = preview.path_lines(np.stack([M, M @ np.array(Matrix.Translation((1, 0, 0)))]))
    np.testing.assert_allclose(path, [origin, origin + [0.0, 2.0, 0.0]], atol=1e-6)


def test_preview_poses_are_the_refined_poses_in_world_space(scene):
    preview = blender_module("ui.preview")
    refine = blender_module("refine.plan")
    parent = h.new_object("Parent", "XYZ", location=(5.0, 0.0, 0.0))
    parent.rotation_euler = (0.0, 0.0, 0.7)
    parent.scale = (2.0, 2.0, 2.0)
    child = h.new_object("Child", "QUATERNION")
    child.parent = parent
    frames = [1.0, 11.0, 21.0, 31.0]
    rots = [(1, 0, 0, 0), (0.95, 0.3, 0, 0), (0.9, 0.3, 0.3, 0), (0.8, 0.3, 0.4, 0.3)]
    h.insert_keys(child, frames, location=[(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 1)],
                  rotation=rots, scale=[(1, 1, 1), (1.5, 1.5, 1.5), (1, 2, 1), (1, 1, 1)])
    h.select_objects([child])
    before = h.snapshot(child)
    options = refine.Options(scheme="FOUR_POINT", rounds=2)
    (item,) = preview.compute(bpy.context, options)
    assert h.snapshot(child) == before  # the preview writes nothing
    # key tripods sit where Blender puts the child at its key frames
    for frame, M in zip(frames, item.keys, strict=True):
        bpy.context.scene.frame_set(int(frame))
        bpy.context.view_layer.update()
        np.testing.assert_allclose(M, np.array(child.matrix_world), atol=1e-5)
    # refined ghosts: the core's refined keys in the parent's space
    P0, S0 = h.evaluated_poses(child, frames)
    ref = core.refine_keys(frames, P0, S0, "four_point", 2)
    local = ref.poses.copy()
    local[:, :3, :3] *= ref.scales[:, None, :]
    parent_space = np.array(parent.matrix_world) @ np.array(child.matrix_parent_inverse)
    np.testing.assert_allclose(item.refined, parent_space @ local, atol=1e-5)
    coords, colors = preview.geometry([item], 0.1, show_keys=True)
    n_ref, n_key = len(ref.times), len(frames)
    assert len(coords) == 2 * (n_ref - 1) + 6 * n_ref + 6 * n_key
    assert coords.dtype == np.float32 and colors.shape == (len(coords), 4)


class _Recorder:
    def __init__(self, log, name):
        self._log, self._name = log, name

    def __getattr__(self, attr):
        def call(*args, **kw):
            self._log.append((f"{self._name}.{attr}", args, kw))
            return _Recorder(self._log, f"{self._name}.{attr}()")

        return call


def test_draw_callback_draws_lines_with_a_builtin_shader(monkeypatch):
    # The gpu module cannot draw in background mode; a recording stand-in checks what the
    # draw callback asks of it.
    preview = blender_module("ui.preview")
    log = []
    fake_gpu = types.ModuleType("gpu")
    fake_gpu.shader = _Recorder(log, "gpu.shader")
    fake_gpu.state = types.SimpleNamespace(
        blend_set=lambda m: log.append(("blend", m)),
        depth_test_set=lambda m: log.append(("depth", m)),
        viewport_get=lambda: (0, 0, 800, 600),
    )
    fake_batch = types.ModuleType("gpu_extras.batch")

    def batch_for_shader(shader, kind, content):
        log.append(("batch_for_shader", kind, {k: np.asarray(v).shape for k, v in
                                               content.items()}))
        return _Recorder(log, "batch")

    fake_batch.batch_for_shader = batch_for_shader
    monkeypatch.setitem(sys.modules, "gpu", fake_gpu)
    monkeypatch.setitem(sys.modules, "gpu_extras.batch", fake_batch)
    M = np.eye(4)[None].repeat(3, axis=0)
    M[:, 0, 3] = [0.0, 1.0, 2.0]
    item = preview.ItemPreview("X", M, M[[0, 2]])
    monkeypatch.setitem(preview._state, "geometry", preview.geometry([item], 0.2))
    monkeypatch.setitem(preview._state, "batch", None)
    preview._draw()
    names = [e[0] for e in log]
    assert names[0] == "gpu.shader.from_builtin"
    assert log[0][1] == ("POLYLINE_SMOOTH_COLOR",)
    kind, shapes = log[1][1], log[1][2]
    assert kind == "LINES"
    assert shapes == {"pos": (2 * 2 + 6 * 3 + 6 * 2, 3), "color": (2 * 2 + 6 * 3 + 6 * 2, 4)}
    uniforms = {e[1][0]: e[1][1] for e in log if e[0].endswith("uniform_float")}
    assert uniforms["viewportSize"] == (800, 600) and uniforms["lineWidth"] > 0
    assert ("blend", "ALPHA") in log and log[-1] == ("blend", "NONE")
    assert any(e[0] == "batch.draw" for e in log)


def test_preview_handler_is_removed_on_unregister_and_file_load(scene):
    preview = blender_module("ui.preview")
    preview._add_handler()
    assert preview.is_active()
    preview._on_load_pre()
    assert not preview.is_active()
    preview._add_handler()
    liesub_addon.unregister()
    try:
        assert not preview.is_active()
    finally:
        liesub_addon.register()
    assert not preview.is_active()
