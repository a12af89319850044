"""liesub_addon.api: refining objects and pose bones from a script, without bpy.ops, the UI
context or the preferences; options checked against the table; the report and its schema."""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import bpy
import helpers as h
import numpy as np
import pytest
import schema_check

from liesub_addon import api
from liesub_addon import options as table

pytestmark = pytest.mark.bpy

FRAMES = [1, 9, 17, 25]
LOCATIONS = [(0, 0, 0), (1, 2, 0), (3, 0, 1), (4, 4, 2)]
ROTATIONS = [(0, 0, 0), (0.3, 0.1, 0), (0.5, 0.4, 0.2), (0.9, 0.5, 0.3)]


def mover(name):
    obj = h.new_object(name, "XYZ")
    h.insert_keys(obj, FRAMES, location=LOCATIONS, rotation=ROTATIONS)
    return obj


def keyed_rig(name="Rig", bones=("A", "B", "C")):
    arm = h.new_armature(name, list(bones))
    for pb in arm.pose.bones[:2]:
        pb.rotation_mode = "QUATERNION"
        h.insert_keys(pb, [1, 11, 21], location=[(0, 0, 0), (1, 0, 0), (1, 1, 0)],
                      rotation=[(1, 0, 0, 0), (0.9, 0.3, 0, 0), (0.8, 0.3, 0.3, 0.1)])
    bpy.ops.object.mode_set(mode="OBJECT")
    return arm


def all_coords(item):
    return {(fc.data_path, fc.array_index): h.key_coords(fc) for fc in h.curves(item)}


@pytest.fixture
def scene():
    return h.reset_scene()


def test_objects_and_bones_refined_as_the_operator_does(scene):
    a, b = mover("A"), mover("B")
    arm = keyed_rig()
    assert bpy.context.mode == "OBJECT"
    h.select_objects([b], b)  # the API ignores the selection: only items given are refined
    report = api.refine([a, (arm, "A"), arm.pose.bones["B"]], scheme="four_point", rounds=2)
    assert report.status == "refined" and report.ok, report.message
    assert [(i.label, i.kind, i.object, i.bone) for i in report.items] == [
        ("A", "object", "A", None), ("Rig: A", "bone", "Rig", "A"),
        ("Rig: B", "bone", "Rig", "B")]
    assert [i.keys_read for i in report.items] == [4, 3, 3]
    assert [i.rotation_mode for i in report.items] == ["XYZ", "QUATERNION", "QUATERNION"]
    assert [i.group for i in report.items] == ["SE3", "SE3", "SE3"]
    assert all(i.status == "refined" and i.cyclic is False for i in report.items)
    for item, n in ((a, 13), (arm.pose.bones["A"], 9)):
        coords = all_coords(item)
        assert {len(c) for c in coords.values()} == {n}  # 2^2 (keys - 1) + 1
    # keys written: every F-curve of each item, as counted on the F-curves themselves
    written = [sum(len(c) for c in all_coords(x).values())
               for x in (a, arm.pose.bones["A"], arm.pose.bones["B"])]
    assert [i.keys_written for i in report.items] == written
    assert report.keys_written == sum(written) == 13 * 6 + 2 * 9 * 7
    # untouched: the selected object not given, the bone not given
    assert len(h.key_coords(h.item_fcurve(b, "location", 0))) == 4
    assert not h.curves(arm.pose.bones["C"])
    # the operator on B gives the same keys as the API on A
    bpy.ops.anim.liesub_subdivide(scheme="FOUR_POINT", rounds=2)
    for (path, index), co in all_coords(a).items():
        np.testing.assert_array_equal(co, h.key_coords(h.item_fcurve(b, path, index)))
    assert "four_point (w = 1/16)" in report.message
    assert report.scheme == "four_point" and report.scheme_label == "four_point (w = 1/16)"
    assert report.verdict == "C1 for dense keys (Theorem 5, k = 2); C2 not shown"
    assert (report.rounds, report.group, report.options["tension"]) == (2, "SE3", "1/16")
    assert report.seconds > 0
    schema_check.assert_valid(report.to_dict(), api.REPORT_SCHEMA)


def test_options_not_given_are_the_table_defaults_not_the_preferences(scene):
    obj = mover("A")
    settings = bpy.context.window_manager.liesub
    settings.rounds, settings.scheme, settings.keep_original = 1, "CHAIKIN", False
    try:
        report = api.refine([obj])
    finally:
        h.reset_scene()
    assert report.scheme == "cubic_bspline" and report.rounds == 3
    assert report.options == {o.name: (None if o.name == "tension" else o.default)
                              for o in table.OPTIONS}
    assert report.items[0].keys_written == 6 * (3 * 2**3 + 1)


def test_given_options_are_used(scene):
    obj = mover("A")
    n_actions = len(bpy.data.actions)
    report = api.refine([obj], scheme="dfh", tension="1/64", rounds=1, group="so3_r3",
                        key_placement="FRAMES", keep_original=False)
    assert report.status == "refined", report.message
    assert report.scheme_label == "dfh (w = 1/64)" and report.options["tension"] == "1/64"
    assert report.options["group"] == "SO3_R3" and report.items[0].group == "SO3xR3"
    np.testing.assert_array_equal(h.key_coords(h.item_fcurve(obj, "location", 0))[:, 0],
                                  np.arange(1.0, 26.0))  # whole frames
    assert len(bpy.data.actions) == n_actions  # no copy of the original action


BAD_OPTIONS = [
    ({"rounds": 0}, "rounds"),
    ({"rounds": 9}, "rounds"),
    ({"rounds": 2.5}, "rounds"),
    ({"rounds": True}, "rounds"),
    ({"scheme": "no_such_scheme"}, "scheme"),
    ({"group": "SE2"}, "group"),
    ({"cyclic": 1}, "cyclic"),
    ({"degree": 4}, "degree"),  # the default scheme has no degree
    ({"scheme": "bspline", "degree": 16}, "degree"),
    ({"scheme": "bspline", "tension": 0.1}, "tension"),
    ({"scheme": "four_point", "tension": 0.3}, "tension"),
    ({"scheme": "four_point", "tension": -0.01}, "tension"),
    ({"scheme": "four_point", "tension": float("nan")}, "tension"),
    ({"scheme": "four_point", "tension": "one"}, "tension"),
    ({"keep_original": "yes"}, "keep_original"),
    ({"ends": "extrapolate"}, "ends"),  # the default scheme is not interpolatory
    ({"scheme": "dfh", "ends": "extrapolate"}, "ends"),
    ({"scheme": "four_point", "ends": "linear"}, "ends"),
    ({"shortest_rotation": 1}, "shortest_rotation"),
    ({"smoothness": 2}, "smoothness"),  # unknown
]


@pytest.mark.parametrize("options, name", BAD_OPTIONS, ids=[n for _, n in BAD_OPTIONS])
def test_bad_options_raise_value_error_naming_the_option(scene, options, name):
    obj = mover("A")
    before = h.flat_snapshot(obj)
    with pytest.raises(ValueError, match=f"'{name}'") as exc:
        api.refine([obj], **options)
    assert exc.value.name == name
    assert h.flat_snapshot(obj) == before


def test_option_limits_are_the_table():
    for option in table.OPTIONS:
        if option.kind not in ("int", "float"):
            continue
        scheme = sorted(option.schemes)[0] if option.schemes else "CUBIC_BSPLINE"
        for value in (option.min, option.max):
            typed = int(value) if option.kind == "int" else value
            assert api.make_options(scheme=scheme, **{option.name: typed})
        for value in (option.min - 1, option.max + 1):
            typed = int(value) if option.kind == "int" else value
            with pytest.raises(ValueError, match="must be between"):
                api.make_options(scheme=scheme, **{option.name: typed})
    # enum values in any case; a float tension read by its shortest decimal form
    opts = api.make_options(scheme="Four_Point", tension=0.05, cyclic="on")
    assert (opts.scheme, opts.tension, opts.cyclic) == ("FOUR_POINT", Fraction(1, 20), "ON")


def test_bad_items(scene):
    arm = keyed_rig()
    obj = mover("A")
    with pytest.raises(ValueError, match="'Nope'.*'Rig'"):
        api.refine([obj, (arm, "Nope")])
    with pytest.raises(ValueError, match="not an armature"):
        api.refine([(obj, "A")])
    with pytest.raises(TypeError, match="give objects"):
        api.refine(["A"])
    assert len(h.key_coords(h.item_fcurve(obj, "location", 0))) == 4
    # the same item twice is refined once
    report = api.refine([obj, obj, (arm, "A"), arm.pose.bones["A"]], rounds=1)
    assert [i.label for i in report.items] == ["A", "Rig: A"]


def test_skipped_and_failed_items(scene):
    good, single = mover("Good"), h.new_object("Single")
    h.insert_keys(single, [5], location=[(1, 2, 3)])
    broken = mover("Broken")
    h.item_fcurve(broken, "location", 1).keyframe_points[2].co.y = float("nan")

    report = api.refine([single, good], rounds=1)
    assert report.status == "skipped" and report.ok
    skipped, refined = report.items
    assert (skipped.status, skipped.keys_written, refined.status) == ("skipped", 0, "refined")
    assert skipped.warnings and "Single" in skipped.warnings[0] and not skipped.errors
    assert len(h.key_coords(h.item_fcurve(good, "location", 0))) == 7
    schema_check.assert_valid(report.to_dict(), api.REPORT_SCHEMA)

    before = {o.name: h.flat_snapshot(o) for o in (good, broken)}
    report = api.refine([good, broken])
    assert report.status == "failed" and not report.ok
    assert [i.status for i in report.items] == ["not_written", "failed"]
    assert "Broken" in report.items[1].errors[0] and "not finite" in report.items[1].errors[0]
    assert report.message.startswith("Nothing changed") and report.keys_written == 0
    assert {o.name: h.flat_snapshot(o) for o in (good, broken)} == before
    schema_check.assert_valid(report.to_dict(), api.REPORT_SCHEMA)

    report = api.refine([])
    assert report.status == "nothing" and report.items == []
    report = api.refine([single])
    assert report.status == "nothing" and report.skipped


def test_report_fields_for_cycles_and_notes(scene):
    loop = h.new_object("Loop", "QUATERNION")
    h.insert_keys(loop, [1, 11, 21, 31],
                  location={0: [0, 1, 2, 0]},  # location partly keyed: SO(3) x R3
                  rotation=[(1, 0, 0, 0), (0.9, 0.4, 0, 0), (0.7, 0.5, 0.5, 0), (1, 0, 0, 0)])
    h.add_cycles(loop)
    report = api.refine([loop], rounds=1)
    item = report.items[0]
    assert item.cyclic is True and item.keys_read == 3  # the closing key repeats the first
    assert item.group == "SO3xR3" and "partly keyed" in item.notes[0]
    assert report.notes == item.notes
    # x and the quaternion's w, x, y curves, 2n + closing each; z is 0 at every key, a
    # static channel that keeps its keys (none written)
    assert item.keys_written == 4 * (2 * 3 + 1)


def test_report_is_a_slots_dataclass_with_the_documented_dict():
    report = api.Report(status="nothing", message="", scheme="chaikin", scheme_label="chaikin",
                        options={}, rounds=1, group="SE3", verdict="")
    assert dataclasses.is_dataclass(report) and not hasattr(report, "__dict__")
    assert not hasattr(api.ItemReport("x", "object", "x", None), "__dict__")
    d = report.to_dict()
    assert (d["schema"], d["version"]) == ("liesub.report", api.SCHEMA_VERSION)
    assert set(d) == set(api.REPORT_SCHEMA["required"])
    item = api.ItemReport("Rig: A", "bone", "Rig", "A").to_dict()
    assert set(item) == set(api.ITEM_SCHEMA["required"])


def test_the_validator_rejects_what_the_schema_forbids():
    good = api.Report(status="refined", message="m", scheme="chaikin", scheme_label="chaikin",
                      options={o.name: o.default for o in table.OPTIONS}, rounds=1,
                      group="SE3", verdict="v", items=[api.ItemReport("A", "object", "A", None)])
    d = good.to_dict()
    d["options"]["tension"] = None
    schema_check.assert_valid(d, api.REPORT_SCHEMA)
    for change in (lambda x: x.update(version=2), lambda x: x.pop("items"),
                   lambda x: x.update(extra=1), lambda x: x.update(rounds=True),
                   lambda x: x["items"][0].update(kind="camera"),
                   lambda x: x["items"][0].update(keys_written=-1),
                   lambda x: x["items"][0].update(notes=[1]),
                   lambda x: x["options"].update(rounds="3")):
        bad = good.to_dict()
        bad["options"]["tension"] = None
        change(bad)
        assert schema_check.errors(bad, api.REPORT_SCHEMA), change


def test_animated_items(scene):
    a, _ = mover("A"), h.new_object("Static")
    one = h.new_object("OneKey")
    h.insert_keys(one, [3], location=[(1, 0, 0)])
    muted = mover("Muted")
    for fc in h.curves(muted):
        fc.mute = True
    other = h.new_object("OnlyData")  # keys on a non-transform channel
    other.empty_display_size = 1.0
    other.keyframe_insert("empty_display_size", frame=1)
    other.empty_display_size = 2.0
    other.keyframe_insert("empty_display_size", frame=5)
    arm = keyed_rig()
    spin = h.new_object("Spin", "QUATERNION")  # keyed in another rotation mode's channel
    h.insert_keys(spin, [1, 5], rotation=[(1, 0, 0, 0), (0, 1, 0, 0)])
    spin.rotation_mode = "XYZ"
    assert api.animated_items() == [a, arm.pose.bones["A"], arm.pose.bones["B"]]
    assert api.animated_items([arm, one]) == [arm.pose.bones["A"], arm.pose.bones["B"]]
    report = api.refine(api.animated_items(), rounds=1)
    assert report.status == "refined" and len(report.items) == 3
    assert math.isclose(h.key_coords(h.item_fcurve(a, "location", 0))[1, 0], 5.0)


def test_the_message_names_the_first_notes_and_counts_the_rest(scene):
    # every item's location is partly keyed: one note each; the report keeps all five
    objs = []
    for i in range(5):
        ob = h.new_object(f"Part{i}", "XYZ")
        h.insert_keys(ob, [1, 11, 21], location={0: [0, 1, 2 + i]})
        objs.append(ob)
    report = api.refine(objs, rounds=1)
    assert len(report.notes) == 5 and all("partly keyed" in n for n in report.notes)
    assert report.message.count("partly keyed") == 3
    assert report.message.endswith("and 2 more notes")
