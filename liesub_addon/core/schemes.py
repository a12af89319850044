"""Linear subdivision schemes with exact rational masks.

A scheme of dilation 2 maps a sequence ``p`` to ``Sp`` by the rule (3.1)

    Sp_j = sum_i a_{j - 2i} p_i,

with a finite mask ``a`` held as :class:`fractions.Fraction` values and the index ``start``
of its first coefficient. Affine invariance (the even and the odd coefficients each sum to
one) is required: it is what makes the difference form (3.3)-(3.4) exist, and with it the
log-exponential analogue (3.6)-(3.7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from numbers import Rational, Real

__all__ = ["Scheme", "get_scheme", "scheme_names", "as_fraction"]


def as_fraction(x, what: str = "value") -> Fraction:
    """Convert ``x`` to an exact :class:`Fraction`.

    Integers, fractions and strings (``"1/16"``, ``"0.05"``) are exact; a float is read by its
    shortest decimal form, so ``0.05`` means ``1/20``. NaN and infinities are refused.
    """
    if isinstance(x, bool):
        raise TypeError(f"{what} must be a number, got a bool")
    if isinstance(x, Rational):
        return Fraction(x)
    if isinstance(x, str):
        try:
            return Fraction(x.strip())
        except (ValueError, ZeroDivisionError) as exc:
            raise ValueError(f"{what} {x!r} is not a rational number") from exc
    if isinstance(x, Real) or hasattr(x, "__float__"):
        f = float(x)
        if not math.isfinite(f):
            raise ValueError(f"{what} must be finite, got {f!r}")
        return Fraction(repr(f))
    raise TypeError(f"{what} must be a number, got {type(x).__name__}")


class MaskMixin:
    """Accessors of a finite Laurent mask ``mask[k] = a_{start + k}``."""

    __slots__ = ()
    mask: tuple[Fraction, ...]
    start: int

    @property
    def stop(self) -> int:
        """Index of the last mask coefficient."""
        return self.start + len(self.mask) - 1

    def coefficient(self, j: int) -> Fraction:
        """The mask coefficient ``a_j`` (zero outside the support)."""
        k = j - self.start
        return self.mask[k] if 0 <= k < len(self.mask) else Fraction(0)

    def symbol(self) -> tuple[list[Fraction], int]:
        """Coefficients of the Laurent polynomial a(z) and the power of its first term."""
        return list(self.mask), self.start


@dataclass(frozen=True, slots=True)
class Scheme(MaskMixin):
    """A linear, affinely invariant subdivision scheme of dilation 2.

    ``mask[k]`` is the coefficient ``a_{start + k}``. Build one with the constructors
    (:meth:`bspline`, :meth:`four_point`, :meth:`dfh`, :meth:`from_mask`) or look one up by
    name with :func:`get_scheme`.
    """

    name: str
    mask: tuple[Fraction, ...]
    start: int

    def __post_init__(self):
        mask = tuple(as_fraction(c, "mask coefficient") for c in self.mask)
        if not mask:
            raise ValueError("a subdivision mask needs at least one coefficient")
        start = int(self.start)
        # Strip zero coefficients at either end; they carry no information.
        lo, hi = 0, len(mask)
        while lo < hi and mask[lo] == 0:
            lo += 1
        while hi > lo and mask[hi - 1] == 0:
            hi -= 1
        if lo == hi:
            raise ValueError("a subdivision mask must have a nonzero coefficient")
        mask, start = mask[lo:hi], start + lo
        even = sum(c for j, c in enumerate(mask) if (start + j) % 2 == 0)
        odd = sum(c for j, c in enumerate(mask) if (start + j) % 2 != 0)
        if even != 1 or odd != 1:
            raise ValueError(
                f"mask of scheme {self.name!r} is not affinely invariant: the even "
                f"coefficients sum to {even} and the odd ones to {odd}; both must be 1"
            )
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "start", start)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_mask(cls, coeffs, start: int, name: str = "custom") -> Scheme:
        """A scheme from its mask ``a_start, a_{start+1}, ...``."""
        if isinstance(start, bool) or not isinstance(start, int):
            raise TypeError(f"start must be an int, got {type(start).__name__}")
        return cls(name, tuple(coeffs), start)

    @classmethod
    def bspline(cls, degree: int = 3) -> Scheme:
        """Lane-Riesenfeld B-spline of ``degree``: symbol (1+z)^(n+1) / (2^n z^m)."""
        if isinstance(degree, bool) or not isinstance(degree, int):
            raise TypeError(f"B-spline degree must be an int, got {type(degree).__name__}")
        if not 1 <= degree <= 15:
            raise ValueError(f"B-spline degree must be between 1 and 15, got {degree}")
        m = -(-(degree + 1) // 2)
        mask = tuple(Fraction(math.comb(degree + 1, k), 2**degree) for k in range(degree + 2))
        name = {3: "cubic_bspline", 2: "chaikin"}.get(degree, f"bspline{degree}")
        return cls(name, mask, -m)

    @classmethod
    def four_point(cls, w=Fraction(1, 16)) -> Scheme:
        """Interpolatory four-point scheme with tension ``w`` (Dubuc-Deslauriers at 1/16)."""
        w = as_fraction(w, "tension")
        mask = (-w, 0, Fraction(1, 2) + w, 1, Fraction(1, 2) + w, 0, -w)
        return cls("four_point", mask, -3)

    @classmethod
    def six_point(cls) -> Scheme:
        """Interpolatory six-point Deslauriers-Dubuc scheme."""
        mask = tuple(Fraction(c, 256) for c in (3, 0, -25, 0, 150, 256, 150, 0, -25, 0, 3))
        return cls("six_point", mask, -5)

    @classmethod
    def dfh(cls, w=Fraction(1, 128)) -> Scheme:
        """Dual C^2 four-point scheme of Dyn, Floater and Hormann with tension ``w``."""
        w = as_fraction(w, "tension")
        q, t = Fraction(1, 4), Fraction(3, 4)
        mask = (-5 * w, -7 * w, q + 3 * w, t + 9 * w, t + 9 * w, q + 3 * w, -7 * w, -5 * w)
        return cls("dfh", mask, -4)

    # ------------------------------------------------------------------ properties
    def offset(self, eps: int) -> Fraction:
        """Parameter of ``Sp_{2i+eps}`` minus ``i``, when ``p_k = k``: sum_k k a_{eps-2k}."""
        return sum(
            (Fraction(k) * self.coefficient(eps - 2 * k) for k in self._coarse_range(eps)),
            Fraction(0),
        )

    def _coarse_range(self, eps: int) -> range:
        # k with eps - 2k in [start, stop]
        return range(-((self.stop - eps) // 2), (eps - self.start) // 2 + 1)

    @property
    def is_interpolatory(self) -> bool:
        """True when ``Sp_{2i} = p_i`` (a_0 = 1 and every other even coefficient is 0)."""
        return all(
            self.coefficient(j) == (1 if j == 0 else 0)
            for j in range(self.start, self.stop + 1)
            if j % 2 == 0
        )

    @property
    def is_primal(self) -> bool:
        """True when the even points sit at the old parameters (offset(0) is an integer)."""
        return self.offset(0).denominator == 1

    @property
    def is_dual(self) -> bool:
        return not self.is_primal

    def rows(self) -> tuple[dict[int, Fraction], dict[int, Fraction]]:
        """Difference-form rows (3.3)-(3.4).

        Returns ``(even, odd)``, each a dict ``{k: c_k}`` such that
        ``Sp_{2i+eps} = p_i + sum_k c_k w_{i+k}`` with ``w_i = p_{i+1} - p_i``. The log-exp
        analogue (3.6)-(3.7) uses the same coefficients on ``v_i = log(p_i^-1 p_{i+1})``.
        """
        out = []
        jmax = max(abs(self.start), abs(self.stop)) // 2 + 2
        for eps in (0, 1):
            row: dict[int, Fraction] = {}
            for j in range(1, jmax + 1):
                fwd = sum((self.coefficient(eps - 2 * q) for q in range(j, jmax + 1)), Fraction(0))
                bwd = sum((self.coefficient(eps + 2 * q) for q in range(j, jmax + 1)), Fraction(0))
                if fwd:
                    row[j - 1] = row.get(j - 1, Fraction(0)) + fwd
                if bwd:
                    row[-j] = row.get(-j, Fraction(0)) - bwd
            out.append({k: c for k, c in sorted(row.items()) if c != 0})
        return out[0], out[1]

    def __str__(self) -> str:
        coeffs = ", ".join(str(c) for c in self.mask)
        return f"{self.name}: mask ({coeffs}) from index {self.start}"


_REGISTRY = {
    "cubic_bspline": lambda **kw: Scheme.bspline(3, **kw),
    "bspline": lambda degree=3: Scheme.bspline(degree),
    "chaikin": lambda **kw: Scheme.bspline(2, **kw),
    "four_point": lambda w=Fraction(1, 16): Scheme.four_point(w),
    "six_point": lambda **kw: Scheme.six_point(**kw),
    "dfh": lambda w=Fraction(1, 128): Scheme.dfh(w),
}


def scheme_names() -> tuple[str, ...]:
    """The registry names accepted by :func:`get_scheme`."""
    return tuple(_REGISTRY)


def get_scheme(scheme, **params) -> Scheme:
    """Look up a scheme by registry name (case-insensitive), or pass a :class:`Scheme` through.

    Parameters: ``degree`` for ``bspline``, ``w`` (tension) for ``four_point`` and ``dfh``.
    """
    if isinstance(scheme, Scheme):
        if params:
            raise TypeError("parameters apply to registry names, not to a Scheme instance")
        return scheme
    if not isinstance(scheme, str):
        raise TypeError(f"scheme must be a name or a Scheme, got {type(scheme).__name__}")
    key = scheme.strip().lower()
    if key not in _REGISTRY:
        raise ValueError(
            f"unknown scheme {scheme!r}; known schemes: {', '.join(_REGISTRY)}"
        )
    try:
        return _REGISTRY[key](**params)
    except TypeError as exc:
        raise TypeError(f"scheme {key!r} does not take parameters {sorted(params)}") from exc
