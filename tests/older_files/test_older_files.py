"""Files saved by older Blender versions: a 4.2 file (legacy actions, converted to slotted
actions as it opens) and a 4.4 file (slotted), with dense quaternion keys whose signs
flip, Euler keys under a Noise modifier and a bone of an armature at scale 0.01. Opened in
bpy 5.0, the keys are fitted and refined, the file saved and opened again, and the dense
keys restored exactly.

What the keys play is compared with what the older Blender played. The Noise modifier's
own playback is compared within one Blender only: Blender 5.2 opens the Noise modifiers of
a 4.3 file with its newer noise (``use_legacy_noise`` off), so the shake itself changes as
the file opens (bpy 5.0 keeps the legacy noise of 4.2 and 4.3 files)."""

from __future__ import annotations

import bpy
import helpers as h
import numpy as np
import pytest

from liesub_addon import api

pytestmark = pytest.mark.bpy

SLACK_MM = 0.05   # world matrices are single precision


def opened(path):
    """The file opened with the add-on enabled (as Blender opens it for a user)."""
    h.ensure_registered()
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.context.scene


def distances(a, b):
    """Largest translation (mm) and rotation (degrees) between two arrays of world
    matrices (scale taken out)."""
    dt = np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1).max() * 1e3
    ra = a[:, :3, :3] / np.linalg.norm(a[:, :3, :3], axis=1, keepdims=True)
    rb = b[:, :3, :3] / np.linalg.norm(b[:, :3, :3], axis=1, keepdims=True)
    rel = np.einsum("nji,njk->nik", ra, rb)
    cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
    skew = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                     rel[:, 1, 0] - rel[:, 0, 1]], axis=1)   # arccos loses small angles
    return float(dt), float(np.degrees(np.arctan2(0.5 * np.linalg.norm(skew, axis=1), cos)).max())


def noise_of(shaker):
    (fc,) = [fc for fc in h.id_fcurves(shaker)
             if fc.data_path == "location" and fc.array_index == 2]
    (noise,) = fc.modifiers
    return noise


def playing(scene, frames):
    """What plays now at ``frames``: the world matrices of the three items, and of the
    Shaker with its Noise modifier muted (``Shaker keys``)."""
    out = {"Tumbler": [], "Shaker": [], "Imported: Hips": [], "Shaker keys": []}
    objs = bpy.data.objects
    noise = noise_of(objs["Shaker"])
    for muted in (False, True):
        noise.mute = muted
        for f in frames:
            scene.frame_set(int(f))
            if muted:
                out["Shaker keys"].append(np.array(objs["Shaker"].matrix_world))
                continue
            out["Tumbler"].append(np.array(objs["Tumbler"].matrix_world))
            out["Shaker"].append(np.array(objs["Shaker"].matrix_world))
            arm = objs["Imported"]
            out["Imported: Hips"].append(np.array(arm.matrix_world)
                                         @ np.array(arm.pose.bones["Hips"].matrix))
    noise.mute = False
    return {k: np.array(v) for k, v in out.items()}


def playing_items(scene, frames, *items):
    """``{name: world matrices at frames}`` of ``items``."""
    out = {ob.name: [] for ob in items}
    for f in frames:
        scene.frame_set(int(f))
        for ob in items:
            out[ob.name].append(np.array(ob.matrix_world))
    return {k: np.array(v) for k, v in out.items()}


def dense_keys(ob):
    return {(fc.data_path, fc.array_index): h.key_coords(fc) for fc in h.id_fcurves(ob)}


def test_an_older_file_plays_as_it_did(saved):
    version, blend, npz = saved
    then = np.load(npz)
    scene = opened(blend)
    assert tuple(bpy.data.version[:2]) == tuple(int(x) for x in version.split("."))
    assert tuple(then["version"][:2]) == tuple(bpy.data.version[:2])
    now = playing(scene, then["frames"])
    for name in ("Tumbler", "Imported: Hips", "Shaker keys"):
        dt, dr = distances(now[name], then[name])
        assert dt < 1e-3 and dr < 1e-4, name


def test_an_older_file_is_fitted_refined_saved_and_restored(saved, tmp_path):
    version, blend, npz = saved
    then = np.load(npz)
    frames = then["frames"]
    scene = opened(blend)
    objs = bpy.data.objects
    tumbler, shaker, arm = objs["Tumbler"], objs["Shaker"], objs["Imported"]
    before = dense_keys(tumbler)
    opened_noise = playing(scene, frames)["Shaker"]   # the shake as this Blender plays it

    report = api.fit([tumbler, arm.pose.bones["Hips"]])
    assert report.ok, report.message
    tum, hips = report.items
    assert tum.status == hips.status == "refined" and tum.fit_met and hips.fit_met
    assert tum.sign_flips > 0
    assert any("scaled by 0.01" in n for n in hips.notes)
    assert tum.fit_controls < len(frames) / 4 and hips.fit_controls < len(frames) / 4
    # the refined motion plays within the tolerance in the scene (1 mm, 0.5 degrees)
    now = playing(scene, frames)
    for name in ("Tumbler", "Imported: Hips"):
        dt, dr = distances(now[name], then[name])
        assert dt <= 1.0 + SLACK_MM and dr <= 0.5 + 1e-3, name

    refined = api.refine([shaker], scheme="four_point", rounds=3)
    assert refined.ok, refined.message
    assert noise_of(shaker).type == "NOISE" and not noise_of(shaker).mute
    keyed = (np.array([1, 31, 61, 91, 120]) - frames[0]).astype(int)
    now = playing(scene, frames)
    # interpolatory: the keyed poses, and the noise on top as this Blender plays it
    for name, was in (("Shaker keys", then["Shaker keys"]), ("Shaker", opened_noise)):
        dt, dr = distances(now[name][keyed], was[keyed])
        assert dt < 1e-3 and dr < 1e-4, name

    path = tmp_path / "saved_again.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    scene = opened(path)
    tumbler = bpy.data.objects["Tumbler"]
    assert api.control_step("restore", [tumbler]).changed == ["Tumbler"]
    after = dense_keys(tumbler)
    assert after.keys() == before.keys()
    for k in before:
        assert np.array_equal(after[k], before[k]), k
    dt, dr = distances(playing(scene, frames)["Tumbler"], then["Tumbler"])
    assert dt < 1e-3 and dr < 1e-4


def test_liesub_data_of_an_older_file_stays_editable(saved, tmp_path):
    """The fit and the refinement that the older version made: they play as they did, a
    control edited and applied changes the motion at its key, Restore brings the keys
    back exactly, and a fit again works from the dense keys."""
    version, blend, npz = saved
    then = np.load(npz)
    frames = then["frames"]
    scene = opened(blend)
    fitted, refined = bpy.data.objects["Fitted"], bpy.data.objects["Refined"]
    now = playing_items(scene, frames, fitted, refined)
    for name in ("Fitted", "Refined"):
        dt, dr = distances(now[name], then[name])
        assert dt < 1e-3 and dr < 1e-4, name
    fit_action = fitted.animation_data.action["liesub_source"]
    assert fit_action["liesub_dense"] is not None

    # Edit Controls on the refinement: a control key moved up by 0.5, applied
    h.select_objects([refined])
    assert bpy.ops.anim.liesub_edit_controls() == {"FINISHED"}
    control = refined.animation_data.action
    (fc,) = [fc for fc in h.action_fcurves(control)
             if fc.data_path == "location" and fc.array_index == 2]
    key = fc.keyframe_points[2]
    assert key.co.x == 61.0
    key.co.y += 0.5
    key.handle_left.y += 0.5
    key.handle_right.y += 0.5
    fc.update()
    assert bpy.ops.anim.liesub_apply() == {"FINISHED"}
    assert refined.animation_data.action["liesub_source"] == control
    moved = playing_items(scene, frames, fitted, refined)["Refined"]
    j = int(np.flatnonzero(frames == 61.0)[0])
    assert moved[j, 2, 3] == pytest.approx(then["Refined"][j, 2, 3] + 0.5, abs=1e-5)
    assert distances(moved[:1], then["Refined"][:1])[0] < 1e-3     # the first key stays

    # Restore: the fitted item plays its dense keys, the refined one its control keys
    # (with the edit)
    assert api.control_step("restore", [fitted, refined]).changed == ["Fitted", "Refined"]
    back = playing_items(scene, frames, fitted, refined)
    dt, dr = distances(back["Fitted"], then["Fitted dense"])
    assert dt < 1e-6 and dr < 1e-5
    assert refined.animation_data.action == control
    at_keys = np.searchsorted(frames, [1.0, 31.0, 61.0, 91.0, 120.0])
    edited = then["Refined keys"][at_keys].copy()
    edited[2, 2, 3] += 0.5
    dt, dr = distances(back["Refined"][at_keys], edited)
    assert dt < 1e-6 and dr < 1e-5
    keys = {f"keys:{c.data_path}:{c.array_index}": h.key_coords(c)
            for c in h.id_fcurves(fitted)}
    assert keys.keys() == {k for k in then.files if k.startswith("keys:")}
    for k, v in keys.items():
        assert np.array_equal(v, then[k]), k

    # and the dense keys fit again in this version, as many controls as the older one found
    report = api.fit([fitted])
    assert report.ok and report.items[0].fit_met
    assert report.items[0].fit_controls == int(then["fitted_controls"])


@pytest.mark.bpy_module
def test_the_batch_command_restores_an_older_files_refinement(saved, tmp_path):
    """``batch --restore`` on the older file (a fresh process, the add-on not registered):
    the records of the version without slots are found all the same."""
    version, blend, npz = saved
    then = np.load(npz)
    out = tmp_path / "restored.blend"
    proc = h.run_python(["-m", "liesub_addon.batch", str(blend), "--objects", "Fitted",
                         "--restore", "--output", str(out)], module=True)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    scene = opened(out)
    fitted = bpy.data.objects["Fitted"]
    dt, dr = distances(playing_items(scene, then["frames"], fitted)["Fitted"],
                       then["Fitted dense"])
    assert dt < 1e-6 and dr < 1e-5
