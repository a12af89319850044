"""Cancelling a fit from the Blender side: ``fit_with(cancel=...)`` stops the core fit
(:class:`~liesub_addon.core.FitCancelled`) with nothing written: no fit action, no
generated action, the dense keys and the action the object plays as they were."""

from __future__ import annotations

import bpy
import helpers as h
import numpy as np
import pytest

from liesub_addon import api
from liesub_addon.blender.fit import run as fitrun
from liesub_addon.core import FitCancelled

pytestmark = pytest.mark.bpy


def _dense_object(name, n=200):
    ob = h.new_object(name, "XYZ")
    f = np.arange(1, n + 1, dtype=np.float64)
    u = f / n
    loc = np.stack([np.sin(6 * u), np.cos(4 * u), u], axis=1)
    rot = np.stack([0.3 * np.sin(5 * u), 0.2 * u, np.cos(3 * u)], axis=1)
    h.insert_keys(ob, list(f), location=loc, rotation=rot)
    return ob


@pytest.mark.parametrize("after", [0, 5])
def test_a_cancelled_fit_writes_nothing(after):
    h.reset_scene()
    ob = _dense_object("Dense")
    other = _dense_object("Other")
    played = ob.animation_data.action
    before = h.snapshot(ob)
    actions = {a.name for a in bpy.data.actions}
    asked = []

    def cancel():
        asked.append(1)
        return len(asked) > after

    options = api.make_options(operation="fit")
    with pytest.raises(FitCancelled):
        fitrun.fit_with([other, ob], options, cancel=cancel)
    assert len(asked) == after + 1
    assert {a.name for a in bpy.data.actions} == actions
    assert ob.animation_data.action == played
    assert h.snapshot(ob) == before
    # the same fit, never cancelled, is written (the cancel was what stopped it)
    report = fitrun.fit_with([other, ob], options, cancel=lambda: False)
    assert report.ok
    assert {a.name for a in bpy.data.actions} != actions
