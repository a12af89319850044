"""Matrix Lie groups for log-exponential subdivision: batched, closed-form, float64.

Every group is a class of static methods acting on arrays with any leading batch shape:
``exp(x)``, ``log(g)``, ``compose(a, b)`` (the product ``a b``), ``inverse(g)`` and
``log_near(g, prediction)``, the logarithm on the branch nearest a predicted tangent vector
(rotations of pi or more: spins).

=========  ======================  ==========================================================
group      element / tangent       notes
=========  ======================  ==========================================================
``SO3``    (3, 3) / (3,)           rotations; rotation vectors ``omega``
``SE3``    (4, 4) / (6,)           rigid motions ``[[R, t], [0, 1]]``; twists ``(omega, v)``
``SO3xR3`` (4, 4) / (6,)           the direct product: ``(R1, t1)(R2, t2) = (R1 R2, t1 + t2)``
``Scale``  (...) / (...)           positive scales under multiplication, componentwise
``Rn``     (...) / (...)           a vector space under addition (the linear rule)
=========  ======================  ==========================================================

The twist convention of ``SE3`` puts the rotation first, as pytransform3d and Murray, Li and
Sastry do: ``exp((omega, v)) = [[exp(omega^), J(omega) v], [0, 1]]`` with the left Jacobian
``J``. ``log`` returns the rotation angle in ``[0, pi]``; ``exp`` takes any angle.

Accuracy: the rotation log goes through an (unnormalized) quaternion built on the branch of
its largest component (Shepperd's method) and takes the half angle with ``atan2``, so it is
accurate at every angle, exactly pi included; ``1 - cos`` is written with half angles and
``theta - sin theta`` and ``1 - (theta/2) cot(theta/2)`` switch to series at small angles.

Speed: the kernels work on "structure of arrays" blocks, one contiguous row per matrix
entry (a batch of rigid motions is a (12, N) array: R row-major, then t); they live in
:mod:`._kernels`. The public functions here convert from and to the usual (..., 4, 4)
layout; subdivision keeps the blocks between rounds.
"""

from __future__ import annotations

import numpy as np

from ._kernels import (
    _CHUNK,
    _ORDER,
    _dp_exp,
    _dp_inv,
    _dp_log_near,
    _dp_log_rows,
    _dp_mul,
    _dp_rows,
    _log_rows,
    _rigid_pack,
    _rigid_store,
    _rigid_unpack,
    _rigid_views,
    _rodrigues,
    _rot_mul,
    _rot_pack,
    _rot_rows,
    _rot_transpose,
    _rot_unpack,
    _rot_views,
    _se3_exp,
    _se3_inv,
    _se3_log_near,
    _se3_log_rows,
    _se3_mul,
    _se3_rows,
    _so3_log_near,
    _tangent_block,
)

__all__ = ["SO3", "SE3", "SO3xR3", "Scale", "Rn", "get_group", "GROUPS"]



# ----------------------------------------------------------------------------- input checks
def _as_float_array(x, what):
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{what} must be an array of numbers") from exc


def _check_finite(arr, what):
    ok = np.isfinite(arr)
    if not np.all(ok):
        idx = np.unravel_index(np.argmin(ok), arr.shape)
        raise ValueError(
            f"{what} contain NaN or infinite values (first at index "
            f"{tuple(int(i) for i in idx)})"
        )


def _check_trailing(arr, shape, what):
    if arr.ndim < len(shape) or arr.shape[arr.ndim - len(shape):] != tuple(shape):
        want = "(..., " + ", ".join(str(s) for s in shape) + ")"
        raise ValueError(f"{what} must have shape {want}, got {arr.shape}")


def _check_rotation(R, what, tol):
    """``R``: (..., 3, 3). Orthonormal to ``tol`` and determinant +1.

    ``R^T R - I`` (its six distinct entries) and the determinant (a triple product) are
    computed entry by entry over the batch.
    """
    c = [[R[..., k, i] for i in range(3)] for k in range(3)]  # c[k][i] = R_ki
    err = None
    for i in range(3):
        for j in range(i, 3):
            g = c[0][i] * c[0][j] + c[1][i] * c[1][j] + c[2][i] * c[2][j]
            if i == j:
                g -= 1.0
            g = np.abs(g)
            err = g if err is None else np.maximum(err, g)
    err = np.asarray(err)
    if np.any(err > tol):
        idx = np.unravel_index(np.argmax(err), err.shape)
        raise ValueError(
            f"{what} are not rigid: the rotation part at index {tuple(int(i) for i in idx)} is "
            f"not orthonormal (|R^T R - I| = {err.max():.3g})"
        )
    det = (c[0][0] * (c[1][1] * c[2][2] - c[1][2] * c[2][1])
           - c[0][1] * (c[1][0] * c[2][2] - c[1][2] * c[2][0])
           + c[0][2] * (c[1][0] * c[2][1] - c[1][1] * c[2][0]))
    det = np.asarray(det)
    if np.any(det < 0):
        idx = np.unravel_index(np.argmin(det), det.shape)
        raise ValueError(
            f"{what} are not rigid: the rotation part at index {tuple(int(i) for i in idx)} has "
            f"determinant {det[idx]:.3g} (a reflection)"
        )


def _check_bottom_row(arr, what):
    bad = np.abs(arr[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1) > 1e-9
    if np.any(bad):
        idx = np.unravel_index(np.argmax(bad), bad.shape)
        raise ValueError(
            f"{what} are not rigid: the bottom row at index {tuple(int(i) for i in idx)} is "
            f"{arr[idx][3].tolist()}, expected [0, 0, 0, 1]"
        )


# ----------------------------------------------------------------------------- group classes
class _MatrixGroup:
    """Shared wrappers: the public functions fold the batch and call the block kernels.

    Inputs are converted to blocks and back chunk by chunk, so that the transposes and the
    kernels' temporaries stay in cache.
    """

    # Each group fills in this table: its shapes, and (``kernels=`` of the class statement)
    # the layout functions and kernels of ._kernels it runs on, set as ``_pack``, ``_views``,
    # ``_unpack``, ``_exp_rows``, ``_log_rows``, ``_exp``, ``_log_near``, ``_mul``, ``_inv``.
    _KERNELS = ("pack", "views", "unpack", "exp_rows", "log_rows", "exp", "log_near", "mul",
                "inv")
    name = ""
    dof = 0
    point_shape: tuple = ()
    tangent_shape: tuple = ()
    abelian = False
    linear = False
    point_rows = 0
    # Rigid poses (4x4 transforms with rotation-first 6-vector tangents): what the fit and
    # refine_keys take.
    rigid = False
    # The most one control step of a fit may turn (radians; None: no limit of the group).
    step_turn = None

    def __init_subclass__(cls, kernels=None, **kwargs):
        super().__init_subclass__(**kwargs)
        for key, kernel in (kernels or {}).items():
            if key not in _MatrixGroup._KERNELS:
                raise TypeError(f"{cls.__name__}: unknown kernel {key!r}")
            setattr(cls, "_" + key, staticmethod(kernel))

    @classmethod
    def _map(cls, kernel, inputs, shapes, out_shape, views=False):
        """``kernel`` on blocks of the flattened ``inputs`` (each with trailing ``shapes``).

        ``views``: the kernel reads its point input as a list of strided rows (no copy).
        """
        arrays = []
        for x, shape in zip(inputs, shapes, strict=True):
            x = _as_float_array(x, "inputs")
            _check_trailing(x, shape, "inputs")
            arrays.append(x)
        lead = np.broadcast_shapes(*(a.shape[: a.ndim - len(sh)]
                                     for a, sh in zip(arrays, shapes, strict=True)))
        flat = [np.broadcast_to(a, lead + sh).reshape((-1,) + sh)
                for a, sh in zip(arrays, shapes, strict=True)]
        n = flat[0].shape[0]
        out = np.empty((n,) + out_shape)
        pack_points = cls._views if views else cls._pack
        packers = [pack_points if sh == cls.point_shape else _tangent_block for sh in shapes]
        unpack = cls._unpack if out_shape == cls.point_shape else _tangent_block
        for s in range(0, max(n, 1), _CHUNK):
            blocks = [p(f[s: s + _CHUNK]) for p, f in zip(packers, flat, strict=True)]
            res = kernel(*blocks)
            o = out[s: s + _CHUNK]
            if unpack is _rigid_unpack:  # straight into the output, no temporary
                _rigid_store(res, o)
            else:
                o[...] = unpack(res)
        return out.reshape(lead + out_shape)

    @classmethod
    def exp(cls, x):
        return _map_rows(cls._exp_rows, x, cls.tangent_shape, cls.point_shape, pack=True,
                         block=True)

    @classmethod
    def log(cls, g):
        return _map_rows(cls._log_rows, g, cls.point_shape, cls.tangent_shape,
                         pack=cls.point_shape == (4, 4), block=False)

    @classmethod
    def log_near(cls, g, prediction):
        """The logarithm of ``g`` nearest ``prediction`` among its branches (spins)."""
        return cls._map(cls._log_near, [g, prediction], [cls.point_shape, cls.tangent_shape],
                        cls.tangent_shape, views=True)

    @classmethod
    def compose(cls, a, b):
        return cls._map(cls._mul, [a, b], [cls.point_shape, cls.point_shape], cls.point_shape)

    @classmethod
    def inverse(cls, g):
        return cls._map(cls._inv, [g], [cls.point_shape], cls.point_shape)

    @classmethod
    def validate(cls, points, what="poses", tol=1e-6):
        arr = _as_float_array(points, what)
        _check_trailing(arr, cls.point_shape, what)
        _check_finite(arr, what)
        if cls.point_shape == (4, 4):
            _check_bottom_row(arr, what)
            _check_rotation(arr[..., :3, :3], what, tol)
        else:
            _check_rotation(arr, what, tol)
        return arr


def _map_rows(write, x, in_shape, out_shape, pack, block):
    """``write(in_rows, out_rows)`` chunk by chunk on the flattened ``x``.

    ``pack``: the kernel reads a chunk of the input copied row by row into a block
    (otherwise strided rows of the input itself); ``block``: the kernel writes into a block
    that is then copied into the output with one transpose (otherwise straight into strided
    rows of the output). A block is allocated once per call and reused for every chunk.
    """
    x = _as_float_array(x, "inputs")
    _check_trailing(x, in_shape, "inputs")
    lead = x.shape[: x.ndim - len(in_shape)]
    flat = x.reshape(-1, int(np.prod(in_shape)))
    n = flat.shape[0]
    out = np.empty((n,) + out_shape)
    fout = out.reshape(n, int(np.prod(out_shape)))
    cols_in = _ORDER.get(in_shape, range(flat.shape[1]))
    cols_out = _ORDER.get(out_shape, range(fout.shape[1]))
    rigid = out_shape == (4, 4)
    c = max(1, min(n, _CHUNK))
    if pack:
        ib = np.empty((len(cols_in), c))
    if block:
        ob = np.empty((fout.shape[1], c))
        if rigid:
            ob[12:15] = 0.0
            ob[15] = 1.0
    for s in range(0, n, c):
        xs = flat[s: s + c]
        os = fout[s: s + c]
        m = xs.shape[0]
        if pack:
            for k, j in enumerate(cols_in):
                ib[k, :m] = xs[:, j]
            rows_in = [r[:m] for r in ib]
        else:
            rows_in = [xs[:, j] for j in cols_in]
        if block:
            write(rows_in, [ob[j, :m] for j in cols_out])
            os[...] = ob[:, :m].T
        else:
            if rigid:
                os[:, 12:15] = 0.0
                os[:, 15] = 1.0
            write(rows_in, [os[:, j] for j in cols_out])
    return out.reshape(lead + out_shape)


class SO3(_MatrixGroup, kernels=dict(
        pack=_rot_pack, views=_rot_views, unpack=_rot_unpack, exp_rows=_rot_rows,
        log_rows=_log_rows, exp=_rodrigues, log_near=_so3_log_near, mul=_rot_mul,
        inv=_rot_transpose)):
    """The rotation group SO(3): 3x3 rotation matrices, rotation vectors as tangents."""

    name, dof, point_shape, tangent_shape, point_rows = "SO3", 3, (3, 3), (3,), 9


class _Rigid(_MatrixGroup, kernels=dict(
        pack=_rigid_pack, views=_rigid_views, unpack=_rigid_unpack)):
    """Groups on 4x4 rigid transforms with 6-vectors (rotation first) as tangents."""

    dof, point_shape, tangent_shape, point_rows = 6, (4, 4), (6,), 12
    rigid = True


class SE3(_Rigid, kernels=dict(
        exp_rows=_se3_rows, log_rows=_se3_log_rows, exp=_se3_exp, log_near=_se3_log_near,
        mul=_se3_mul, inv=_se3_inv)):
    """Rigid motions SE(3) as 4x4 matrices; twists ``(omega, v)``, rotation first."""

    name = "SE3"
    # A screw with sideways travel degenerates at whole turns (:meth:`stretch`).
    step_turn = 0.9 * np.pi

    @staticmethod
    def stretch(xi):
        """How much a twist's translational part exceeds the translation it produces.

        ``|v| / |J(omega) v|`` for twists ``(omega, v)`` (1 for no translation). It stays
        below pi/2 for angles up to pi and grows without bound near a whole number of turns
        with sideways travel: a full turn that also moves sideways has no reasonable screw
        motion (its axis lies far away), and such keys are better refined in SO3xR3.
        """
        xi = _as_float_array(xi, "twists")
        _check_trailing(xi, (6,), "twists")
        u = np.linalg.norm(xi[..., 3:], axis=-1)
        t = np.linalg.norm(SE3.exp(xi)[..., :3, 3], axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(u > 0, u / np.maximum(t, 1e-300), 1.0)


class SO3xR3(_Rigid, kernels=dict(
        exp_rows=_dp_rows, log_rows=_dp_log_rows, exp=_dp_exp, log_near=_dp_log_near,
        mul=_dp_mul, inv=_dp_inv)):
    """The direct product SO(3) x R3 on 4x4 matrices: rotation and translation apart.

    Tangent vectors are ``(omega, dt)``; ``exp`` gives ``[[exp(omega), dt], [0, 1]]`` and the
    product is ``(R1, t1)(R2, t2) = (R1 R2, t1 + t2)``.
    """

    name = "SO3xR3"


class _VectorGroup:
    """Abelian groups on arrays of any shape; blocks are (D, N) with one row per component."""

    name = ""
    dof = None
    point_shape = None
    tangent_shape = None
    abelian = True
    rigid = False
    step_turn = None
    # The group is a vector space (Rn): the rule applies to the points themselves (3.1).
    linear = False
    # The block operations of the subdivision engine (:mod:`._blocks`), on (D, ...) arrays:
    # exp, the product and the inverse (for Rn: identity, sum and negation).
    block_exp = staticmethod(np.exp)
    block_mul = staticmethod(np.multiply)
    block_inv = staticmethod(np.reciprocal)

    @classmethod
    def validate(cls, points, what="points", tol=None):
        arr = _as_float_array(points, what)
        if arr.ndim < 1:
            raise ValueError(f"{what} must have shape (n, ...), got a scalar")
        _check_finite(arr, what)
        return arr


class Scale(_VectorGroup):
    """Positive scales (R+)^d under componentwise multiplication; tangents are log-scales."""

    name = "scale"

    @staticmethod
    def exp(x):
        return np.exp(_as_float_array(x, "log-scales"))

    @staticmethod
    def log(s):
        return np.log(_as_float_array(s, "scales"))

    @staticmethod
    def log_near(s, prediction):
        return Scale.log(s)

    @staticmethod
    def compose(a, b):
        return np.multiply(a, b, dtype=np.float64)

    @staticmethod
    def inverse(s):
        return 1.0 / _as_float_array(s, "scales")

    @classmethod
    def validate(cls, points, what="scales", tol=None):
        arr = super().validate(points, what)
        if np.any(arr <= 0):
            idx = np.unravel_index(np.argmax(arr <= 0), arr.shape)
            raise ValueError(
                f"{what} must be positive: value {arr[idx]:.6g} at index "
                f"{tuple(int(i) for i in idx)}"
            )
        return arr


class Rn(_VectorGroup):
    """A vector space under addition: log-exp subdivision here is the linear rule S (3.1)."""

    name = "Rn"
    linear = True
    block_exp = staticmethod(lambda x: x)
    block_mul = staticmethod(np.add)
    block_inv = staticmethod(np.negative)

    @staticmethod
    def exp(x):
        return _as_float_array(x, "vectors").copy()

    @staticmethod
    def log(p):
        return _as_float_array(p, "vectors").copy()

    @staticmethod
    def log_near(p, prediction):
        return _as_float_array(p, "vectors").copy()

    @staticmethod
    def compose(a, b):
        return np.add(a, b, dtype=np.float64)

    @staticmethod
    def inverse(p):
        return -_as_float_array(p, "vectors")


GROUPS = {"SE3": SE3, "SO3": SO3, "SO3xR3": SO3xR3, "scale": Scale, "Rn": Rn}
_ALIASES = {
    "se3": "SE3",
    "so3": "SO3",
    "so3xr3": "SO3xR3",
    "so3_r3": "SO3xR3",
    "scale": "scale",
    "rn": "Rn",
    "linear": "Rn",
}


def get_group(group):
    """A group class from its name (``"SE3"``, ``"SO3"``, ``"SO3xR3"``, ``"scale"``, ``"Rn"``)."""
    if isinstance(group, type) and group in GROUPS.values():
        return group
    if not isinstance(group, str):
        raise TypeError(f"group must be a name, got {type(group).__name__}")
    key = _ALIASES.get(group.strip().lower())
    if key is None:
        raise ValueError(f"unknown group {group!r}; known groups: {', '.join(GROUPS)}")
    return GROUPS[key]
