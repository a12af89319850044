"""The batched key writer (keyframes.write_many) against the one-curve writer (write_keys).

Two actions get the same F-curves with the same old keys; one is written by ``write_many``
in one batch, the other curve by curve by ``write_keys``. Every key property of every
F-curve must come out identical: values, key types (kept at the old key times within
TIME_TOL, GENERATED elsewhere), static channels left alone, handles, interpolation.
"""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from liesub_addon.blender import compat
from liesub_addon.blender.write import keyframes
from liesub_addon.blender.write.keyframes import _KEPT, write_keys, write_many

pytestmark = pytest.mark.bpy

OLD_T = np.array([1.0, 9.0, 17.0, 25.0, 33.0, 41.0, 49.0, 57.0])
TYPES = ("KEYFRAME", "BREAKDOWN", "EXTREME", "JITTER", "MOVING_HOLD")


def _action_curves(name, count):
    ob = bpy.data.objects.new(name, None)
    bpy.context.scene.collection.objects.link(ob)
    ob.animation_data_create()
    fcurves, bag = compat.ensure_fcurves(ob)
    return [compat.new_fcurve(fcurves, bag, f"[\"c{k}\"]", 0, "G") for k in range(count)]


def _set_old(fc, times, values, types=None, update=True):
    kp = fc.keyframe_points
    kp.clear()
    if not len(times):
        return
    kp.add(len(times))
    co = np.empty((len(times), 2), dtype=np.float32)
    co[:, 0], co[:, 1] = times, values
    kp.foreach_set("co", co.ravel())
    if types is not None:
        enum = bpy.types.Keyframe.bl_rna.properties["type"].enum_items
        kp.foreach_set("type", np.array([enum[t].value for t in types], dtype=np.int32))
    if update:
        fc.update()


def _state(fc):
    kp = fc.keyframe_points
    n = len(kp)
    out = {}
    for name, width, dtype in _KEPT:
        a = np.empty(n * width, dtype=dtype)
        kp.foreach_get(name, a)
        out[name] = a
    return n, out


def _co(times, values):
    co = np.empty((len(times), 2), dtype=np.float32)
    co[:, 0], co[:, 1] = times, values
    return co.ravel()


def _cases(rng):
    """[(old times, old values, old types, update, new co, span, close, handles)]."""
    dense = np.arange(1.0, 58.0)
    near = dense.copy()
    near[8] += 5e-5                     # within TIME_TOL of the old key at 9
    near[16] += 2e-4                    # not within TIME_TOL of the old key at 17
    types = [TYPES[k % len(TYPES)] for k in range(len(OLD_T))]
    moving = rng.normal(size=len(OLD_T))
    cases = [
        (OLD_T, moving, types, True, _co(dense, rng.normal(size=57)), None, False, None),
        (OLD_T, moving, types, True, _co(near, rng.normal(size=57)), None, False, None),
        # static: old keys all 1, new values within STATIC_TOL: the keys are kept
        (OLD_T, np.ones(8), types, True, _co(dense, np.full(57, 1.0 + 4e-7)), None, False,
         None),
        # static keys of a large value: the tolerance is relative
        (OLD_T, np.full(8, 1e4), None, True, _co(dense, np.full(57, 1e4 + 5e-3)), None,
         False, None),
        # old keys all equal, new values not: written
        (OLD_T, np.ones(8), None, True, _co(dense, np.full(57, 1.001)), None, False, None),
        (OLD_T, np.ones(8), None, True, _co(dense, 1 + np.sin(dense)), None, False, None),
        # new values all equal to the first old key, old keys not all equal: written
        (OLD_T, np.r_[1.0, moving[1:]], None, True, _co(dense, np.ones(57)), None, False,
         None),
        # old keys on a part of the new frames only, then a curve whose keys start there
        (OLD_T[:4], moving[:4], types[:4], True, _co(dense, rng.normal(size=57)), None,
         False, None),
        (OLD_T[4:], moving[4:], types[1:5], True, _co(dense, rng.normal(size=57)), None,
         False, None),
        # no old keys
        (np.zeros(0), np.zeros(0), None, True, _co(dense, rng.normal(size=57)), None, False,
         None),
        # a span over old keys: the one-curve path inside the batch
        (OLD_T, moving, types, True, _co(np.arange(9.0, 26.0), rng.normal(size=17)),
         (9.0, 25.0), False, None),
        # Bezier keys with handles
        (OLD_T, moving, types, True, _co(dense, rng.normal(size=57)), None, False,
         (_co(dense - 0.3, rng.normal(size=57)), _co(dense + 0.3, rng.normal(size=57)))),
        # keys closer than Blender's merge threshold: no update(), handles on the keys
        (OLD_T[:3], moving[:3], types[:3], True,
         _co(1.0 + 0.005 * np.arange(20), rng.normal(size=20)), None, True, None),
        # old keys out of time order (co set without update())
        (OLD_T[[0, 2, 1, 3, 4, 5, 6, 7]], moving, types, False,
         _co(dense, rng.normal(size=57)), None, False, None),
    ]
    return cases


def _prepare(fcs, cases):
    for fc, (t, v, types, update, *_) in zip(fcs, cases, strict=True):
        _set_old(fc, t, v, types, update)


def _jobs(fcs, cases):
    return [(fc, co, span, close, hs)
            for fc, (*_, co, span, close, hs) in zip(fcs, cases, strict=True)]


def _assert_same(a, b):
    for fa, fb in zip(a, b, strict=True):
        na, sa = _state(fa)
        nb, sb = _state(fb)
        assert na == nb
        for name in sa:
            np.testing.assert_array_equal(sa[name], sb[name], err_msg=name)


def test_write_many_writes_what_write_keys_writes(clean_scene, monkeypatch):
    rng = np.random.default_rng(11)
    cases = _cases(rng)
    batch = _action_curves("Batch", len(cases))
    single = _action_curves("Single", len(cases))
    _prepare(batch, cases)
    _prepare(single, cases)
    expected = [write_keys(*job) for job in _jobs(single, cases)]
    slow = []
    monkeypatch.setattr(keyframes, "write_keys",
                        lambda fc, *a: slow.append(fc.data_path) or write_keys(fc, *a))
    counts = write_many(_jobs(batch, cases))
    assert counts == expected
    # Only the span over old keys and the unsorted keys took the one-curve path.
    assert slow == [batch[10].data_path, batch[13].data_path]
    _assert_same(batch, single)
    # What the cases are meant to show, on the written keys themselves:
    assert counts[2] == counts[3] == 0
    assert counts[4] == counts[5] == counts[6] == 57
    enum = {v.value: k for k, v in
            bpy.types.Keyframe.bl_rna.properties["type"].enum_items.items()}
    _, first = _state(batch[0])
    kinds = [enum[int(t)] for t in first["type"]]
    assert [kinds[int(t) - 1] for t in OLD_T] == [TYPES[k % 5] for k in range(8)]
    assert {kinds[k] for k in range(57) if k + 1.0 not in OLD_T} == {"GENERATED"}
    _, second = _state(batch[1])
    kinds = [enum[int(t)] for t in second["type"]]
    assert kinds[8] == TYPES[1] and kinds[16] == "GENERATED"
    _, static = _state(batch[2])
    np.testing.assert_array_equal(static["co"][0::2], OLD_T)


def test_write_many_with_one_fcurve_twice_writes_in_order(clean_scene):
    rng = np.random.default_rng(12)
    cases = _cases(rng)[:2]
    batch = _action_curves("Batch", 1)
    single = _action_curves("Single", 1)
    for fcs in (batch, single):
        _prepare(fcs, cases[:1])
    jobs = [job for case in cases for job in _jobs(batch, [case])]
    counts = write_many(jobs)
    expected = [write_keys(*job) for case in cases for job in _jobs(single, [case])]
    assert counts == expected
    _assert_same(batch, single)


# ----------------------------------------------------------- control key fingerprints
def _fingerprint(item, fcurves):
    """The documented fingerprint, one F-curve at a time: CRC-32 of the rotation mode, then
    per transform F-curve its keys (frame, value, both handles as float64, the mute flag)
    and their interpolation (int32), b"-" for a missing F-curve."""
    import zlib

    crc = zlib.crc32(item.rotation_mode.encode())
    for fc in fcurves:
        if fc is None:
            crc = zlib.crc32(b"-", crc)
            continue
        kp = fc.keyframe_points
        n = len(kp)
        parts = []
        for attr in ("co", "handle_left", "handle_right"):
            a = np.empty(2 * n)
            kp.foreach_get(attr, a)
            parts.append(a)
        ipo = np.empty(n, dtype=np.int32)
        kp.foreach_get("interpolation", ipo)
        buf = np.concatenate(parts + [np.array([float(fc.mute)])])
        crc = zlib.crc32(ipo.tobytes(), zlib.crc32(buf.tobytes(), crc))
    return f"{crc:08x}"


def test_control_fingerprint_is_the_documented_crc(clean_scene):
    from liesub_addon.blender.controls import links as controls
    from liesub_addon.blender.items import channel_table

    rng = np.random.default_rng(13)
    ob = bpy.data.objects.new("Printed", None)
    bpy.context.scene.collection.objects.link(ob)
    ob.rotation_mode = "ZXY"
    for path in ("location", "rotation_euler"):
        ob.keyframe_insert(path, frame=1)
    curves = {(fc.data_path, fc.array_index): fc for fc in compat.item_fcurves(ob)}
    for k, fc in enumerate(curves.values()):
        _set_old(fc, OLD_T[:5 + k % 3], rng.normal(size=5 + k % 3))
    curves[("location", 1)].mute = True
    curves[("rotation_euler", 2)].keyframe_points.clear()
    ordered = [curves.get((path, index)) for _, _, path, index in channel_table(ob)]
    assert ordered.count(None) == 3                      # scale is not keyed
    action = ob.animation_data.action
    slot = compat.assigned_slot(ob)
    fingerprint, count = controls.control_state(ob, action, slot)
    assert fingerprint == _fingerprint(ob, ordered)
    assert count == 7
    curves[("location", 0)].keyframe_points[2].handle_left.y += 0.25
    assert controls.control_state(ob, action, slot)[0] != fingerprint
