"""Rotation matrices -> rotation channel values, for writing keys (:func:`.keys.plan_writes`).

Every item's rotations of one rotation mode are converted as one vectorized call
(:func:`continuous_rotations`): Euler and axis-angle continuous from a reference (the first
key's channel values, or those where a replaced span starts: :func:`rotation_reference`),
so spins keep growing; quaternions sign-continuous with the sign of the reference. Refined
steps that turn by more than :data:`STEP_ANGLE` (spins) are followed through sub-steps
(:func:`spin_rotations`).
"""

from __future__ import annotations

import numpy as np

from ...core import conversions as conv
from ...core.groups import SO3
from ..items import rotation_path
from ..read.keys import ItemKeys

__all__ = ["STEP_ANGLE", "continuous_rotations", "rotation_reference", "spin_rotations"]


def rotation_reference(keys: ItemKeys, span=None):
    """The rotation channel values the written rotations continue from: the first key's,
    or, for a span, those of the key where the span starts."""
    if keys.rotation_values is not None and len(keys.rotation_values):
        i = 0
        if span is not None:
            i = min(int(np.searchsorted(keys.times, span[0] - 1e-6)),
                    len(keys.rotation_values) - 1)
        return np.asarray(keys.rotation_values[i], dtype=np.float64)
    return np.array(getattr(keys.item, rotation_path(keys.rotation_mode))[:],
                    dtype=np.float64)


def _euler_axes(order: str):
    return tuple("XYZ".index(a) for a in order)


def continuous_rotations(mode, rs, lens, starts) -> np.ndarray:
    """``conv.matrix_to_rotation(R, mode, start)`` for every sequence, vectorized.

    ``rs`` (sum of lens, 3, 3): the sequences one after the other; ``starts`` one reference
    per sequence. Returns the channel values, the sequences one after the other.

    The sequences are converted as one: quaternion signs and Euler angles are then
    continuous across the joins too, and each sequence is moved back to its own start.
    Quaternions: the whole sequence's sign is chosen again (signs are exact). Euler: the
    first triple is ``matrix_to_euler(R_0, reference=start)`` (what the one-sequence
    conversion starts with); the rest follows by the sequence's own steps, with the middle
    angle's steps negated when the joined conversion took the other one of the two Euler
    solutions ``(a + pi, pi - b, c + pi)``. A sequence that starts in gimbal lock, and
    axis-angle, are converted one by one.
    """
    lens = np.asarray(lens)
    first = np.concatenate([[0], np.cumsum(lens)[:-1]])
    if len(lens) == 1 or mode == "AXIS_ANGLE":
        parts = [conv.matrix_to_rotation(rs[f:f + m], mode, start=st)
                 for f, m, st in zip(first.tolist(), lens.tolist(), starts, strict=True)]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)
    ref = np.stack(starts)
    if mode == "QUATERNION":
        q = conv.matrix_to_quaternion(rs)
        x = conv.quaternion_continuous(q)
        kept = np.all(x[first] == q[first], axis=1)          # joined sign of each first q
        flip = np.sum(q[first] * ref, axis=1) < 0            # own sign choice, as one call
        factor = np.where(kept != flip, 1.0, -1.0)
        return x * np.repeat(factor, lens)[:, None]
    i, j, _ = _euler_axes(mode)
    x = conv.euler_continuous(rs, mode)
    r0 = rs[first]
    y0 = conv.matrix_to_euler(r0, mode, reference=ref)
    x0 = x[first]
    other = np.abs((x0[:, i] - y0[:, i] + np.pi) % (2 * np.pi) - np.pi) > 0.5 * np.pi
    steer = np.ones((len(lens), 3))
    steer[other, j] = -1.0
    out = np.repeat(y0, lens, axis=0) + (x - np.repeat(x0, lens, axis=0)) * np.repeat(
        steer, lens, axis=0)
    # Gimbal lock at a sequence's first matrix: its first angles depend on the start.
    locked = np.hypot(r0[:, i, i], r0[:, j, i]) < 1e-6
    for b in np.flatnonzero(locked).tolist():
        f, m = int(first[b]), int(lens[b])
        out[f:f + m] = conv.matrix_to_rotation(rs[f:f + m], mode, start=starts[b])
    return out


#: Largest rotation between two consecutive matrices that the continuous rotation channels
#: are converted across in one step; larger refined steps (spins) are subdivided first.
STEP_ANGLE = 0.25 * np.pi


def spin_rotations(mode, seqs, starts) -> list:
    """Rotation channel values of items whose refined steps turn by more than
    :data:`STEP_ANGLE`: ``seqs`` [(rs (m, 3, 3), steps (m - 1, 3))], ``steps`` the rotation
    parts of the refined differences (``R_{k+1} = R_k exp(steps_k)``, spin-aware). Between
    two written keys the conversion follows ``R_k exp(s steps_k)`` at sub-steps small enough
    that the nearest Euler triple (or quaternion sign) is the one the spin turns to; the
    sub-steps' values are dropped again. Without this, a step of exactly half a turn is
    ambiguous and a larger one is read the short way round. All items in one conversion."""
    k = max(int(np.ceil(np.sqrt(np.einsum("ij,ij->i", st, st).max()) / STEP_ANGLE))
            for _, st in seqs)
    s = np.arange(k) / k
    rs_all = np.concatenate([rs[:-1] for rs, _ in seqs])
    st_all = np.concatenate([st for _, st in seqs])
    sub = np.einsum("mij,mkjl->mkil", rs_all, SO3.exp(s[None, :, None] * st_all[:, None, :]))
    fines, first = [], 0
    for rs, st in seqs:
        n = len(st)
        fine = np.empty((n * k + 1, 3, 3))
        fine[:-1] = sub[first:first + n].reshape(-1, 3, 3)
        fine[::k] = rs                   # the written keys exactly
        fines.append(fine)
        first += n
    lens = [len(f) for f in fines]
    rot = continuous_rotations(mode, np.concatenate(fines), lens, starts)
    offsets = np.concatenate([[0], np.cumsum(lens)[:-1]])
    return [rot[o:o + n:k] for o, n in zip(offsets.tolist(), lens, strict=True)]
