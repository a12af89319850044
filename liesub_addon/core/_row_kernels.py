"""Row kernels of the fused Lie rounds (:mod:`._lie_rounds`): products, inverse products
and the logarithm nearest a prediction, on lists of rows, written into given rows.

They build on the block kernels of :mod:`._kernels` (the core's internal kernel interface)
and are the fused rounds' alone.
"""

from __future__ import annotations

import numpy as np

from ._kernels import (
    _coeff_d,
    _dot3,
    _jinv_rows,
    _log_rows,
    _se3_log_near,
    _so3_log_near,
)

__all__ = ["dp_invmul_into", "dp_log_near_into", "dp_mul_into", "rot_mul_into", "rot_tmul_into",
           "rot_vec_into", "se3_invmul_into", "se3_log_near_into", "se3_mul_into",
           "so3_invmul_into", "so3_log_near_into", "so3_mul_into"]


# The ``*_into`` kernels below take lists of rows (1-D arrays of one length) and write into
# given rows, using caller-given scratch rows (``tmp``; ``d``: 3 more): no temporaries of
# their own. The output rows must not overlap the inputs.
def rot_mul_into(A, B, out, tmp, acc=None):
    """``A B`` for rotations (9 rows each) into the 9 rows ``out``; with a second scratch
    row ``acc``, each output row is written once (for strided outputs)."""
    for i in range(3):
        a0, a1, a2 = A[3 * i], A[3 * i + 1], A[3 * i + 2]
        for j in range(3):
            o = out[3 * i + j]
            s = o if acc is None else acc
            np.multiply(a0, B[j], out=s)
            np.multiply(a1, B[3 + j], out=tmp)
            s += tmp
            np.multiply(a2, B[6 + j], out=tmp)
            np.add(s, tmp, out=o)


def rot_tmul_into(A, B, out, tmp):
    """``A^T B`` for rotations (9 rows each) into the 9 rows ``out``."""
    for i in range(3):
        a0, a1, a2 = A[i], A[3 + i], A[6 + i]
        for j in range(3):
            o = out[3 * i + j]
            np.multiply(a0, B[j], out=o)
            np.multiply(a1, B[3 + j], out=tmp)
            o += tmp
            np.multiply(a2, B[6 + j], out=tmp)
            o += tmp


def rot_vec_into(A, v, out, tmp, transpose=False, acc=None, add=None):
    """``A v`` (or ``A^T v``), plus the rows ``add`` if given, for 9 rotation rows and 3
    vector rows into the 3 rows ``out`` (each written once when ``acc`` is given)."""
    for i in range(3):
        r = (A[i], A[3 + i], A[6 + i]) if transpose else (A[3 * i], A[3 * i + 1], A[3 * i + 2])
        o = out[i]
        s = o if acc is None else acc
        np.multiply(r[0], v[0], out=s)
        np.multiply(r[1], v[1], out=tmp)
        s += tmp
        np.multiply(r[2], v[2], out=tmp)
        if add is None:
            np.add(s, tmp, out=o)
        else:
            s += tmp
            np.add(s, add[i], out=o)


def so3_mul_into(A, B, out, tmp, acc=None):
    rot_mul_into(A, B, out, tmp, acc)


def so3_invmul_into(A, B, out, tmp, d=None):
    """``A^-1 B`` for rotations."""
    rot_tmul_into(A, B, out, tmp)


def se3_mul_into(A, B, out, tmp, acc=None):
    """``A B`` for rigid motions (12 rows): ``(Ra Rb, Ra tb + ta)``."""
    rot_mul_into(A, B, out, tmp, acc)
    rot_vec_into(A, B[9:], out[9:], tmp, acc=acc, add=A[9:])


def se3_invmul_into(A, B, out, tmp, d):
    """``A^-1 B`` for rigid motions: ``(Ra^T Rb, Ra^T (tb - ta))``; ``d``: 3 scratch rows."""
    rot_tmul_into(A, B, out, tmp)
    for i in range(3):
        np.subtract(B[9 + i], A[9 + i], out=d[i])
    rot_vec_into(A, d, out[9:], tmp, transpose=True)


def dp_mul_into(A, B, out, tmp, acc=None):
    """``A B`` in SO(3) x R3: ``(Ra Rb, ta + tb)``."""
    rot_mul_into(A, B, out, tmp, acc)
    for i in range(3):
        np.add(A[9 + i], B[9 + i], out=out[9 + i])


def dp_invmul_into(A, B, out, tmp, d=None):
    """``A^-1 B`` in SO(3) x R3: ``(Ra^T Rb, tb - ta)``."""
    rot_tmul_into(A, B, out, tmp)
    for i in range(3):
        np.subtract(B[9 + i], A[9 + i], out=out[9 + i])


def _candidates(theta, pred):
    """Columns where a branch other than the principal one can be nearest ``pred``.

    The branch ``axis (theta + 2 pi k)`` with ``k != 0`` (or a whole turn at the identity)
    is nearer only where ``|pred| + theta >= pi`` (the component of ``pred`` along the axis
    must differ from ``theta`` by pi or more); 3 leaves a margin for rounding.
    """
    p2, _ = _dot3(pred, pred)
    np.sqrt(p2, out=p2)
    p2 += theta
    return np.flatnonzero(p2 >= 3.0)


# The SE(3) and SO(3) forms of one step: the same candidate search on blocks of 12 and of
# 9 rows, kept apart so that each writes straight into its own output rows.
def se3_log_near_into(S, pred, out):
    """:func:`_se3_log_near` into the 6 rows ``out``: the principal logarithm for every
    column, the other branches only where :func:`_candidates` allows them."""
    w = out[:3]
    e, theta = _log_rows(S[:9], w)
    _jinv_rows(w, S[9:], e, _coeff_d(theta, e), out[3:])
    idx = _candidates(theta, pred[:3])
    if idx.size:
        sub = _se3_log_near(np.stack([r[idx] for r in S]), np.stack([r[idx] for r in pred]))
        for r in range(6):
            out[r][idx] = sub[r]
    return out


def so3_log_near_into(R, pred, out):
    _, theta = _log_rows(R, out)
    idx = _candidates(theta, pred)
    if idx.size:
        sub = _so3_log_near(np.stack([r[idx] for r in R]), np.stack([r[idx] for r in pred]))
        for r in range(3):
            out[r][idx] = sub[r]
    return out


def dp_log_near_into(S, pred, out):
    so3_log_near_into(S[:9], pred[:3], out[:3])
    for i in range(3):
        out[3 + i][...] = S[9 + i]
    return out
