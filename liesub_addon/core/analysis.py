"""Exact smoothness analysis of linear subdivision schemes (paper sections 3.2, 3.3, 4, 5.2).

Everything here is exact rational arithmetic on the mask of a :class:`~.schemes.Scheme`:

- :func:`derived` -- the derived scheme S_k, symbol ``a^[k](z) = (2z/(1+z))^k a(z)``
  (section 3.2, ``S_k(Delta p) = 2 Delta S_{k-1} p``); it exists exactly when ``(1+z)^k``
  divides ``a(z)`` (:func:`factor_count`).
- :func:`iterate_norm` -- the norm of an iterate (section 3.3),
  ``||S^k|| = max_j sum_i |coeff(z^(j - 2^k i), a(z) a(z^2) ... a(z^(2^(k-1))))|``.
- :func:`condition_4_12` -- condition (4.12) of Lemma 2, ``a'(-1)(1 - a'(1)) = a''(-1)``.
- :func:`theorem5` and :func:`verdict` -- the smallest iterate ``k`` for which the norm bounds
  of Theorem 5 hold, i.e. for which the log-exponential analogue T of the scheme is shown to
  give continuous, C^1 or C^2 limit curves (for input points close enough together).

Derived schemes are not affinely invariant in the sense of :class:`~.schemes.Scheme` (their
symbol has ``a^[k](1) = 2``, but ``a^[k](-1) = 0`` only when S_{k+1} exists too), so
:func:`derived` returns a :class:`DerivedScheme` for ``order >= 1``: a frozen record with the
same ``name``, ``mask``, ``start``, ``coefficient`` and ``symbol`` as a Scheme, plus ``order``.

Results are cached on the mask and its start index, so calling :func:`verdict` from a user
interface on every redraw costs a dictionary look-up.

Command line::

    python -m liesub_addon.core.analysis four_point --kmax 8
    python -m liesub_addon.core.analysis --mask "1/8, 1/2, 3/4, 1/2, 1/8" --start -2
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import numpy as np

from .schemes import MaskMixin, Scheme, as_fraction, get_scheme, scheme_names

__all__ = [
    "DerivedScheme",
    "condition_4_12",
    "derived",
    "factor_count",
    "iterate_norm",
    "iterate_norms",
    "main",
    "theorem5",
    "verdict",
]

#: Largest iterate the functions accept: the product a(z) a(z^2) ... grows like 2^k.
KMAX_LIMIT = 16


@dataclass(frozen=True, slots=True)
class DerivedScheme(MaskMixin):
    """The derived scheme S_order of a scheme (section 3.2); exact mask like a Scheme.

    ``mask[i]`` is the coefficient ``a^[order]_{start + i}`` of the symbol
    ``(2z/(1+z))^order a(z)``; ``name`` is the name of the scheme it was derived from.
    """

    name: str
    mask: tuple[Fraction, ...]
    start: int
    order: int

    def __str__(self) -> str:
        coeffs = ", ".join(str(c) for c in self.mask)
        return f"S_{self.order} of {self.name}: mask ({coeffs}) from index {self.start}"


# ---------------------------------------------------------------------- argument handling
def _check_int(value, what: str, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise TypeError(f"{what} must be an int, got {type(value).__name__}")
    value = int(value)
    if value < lo or (hi is not None and value > hi):
        bound = f"between {lo} and {hi}" if hi is not None else f"at least {lo}"
        raise ValueError(f"{what} must be {bound}, got {value}")
    return value


@lru_cache(maxsize=64)
def _lookup(name: str) -> Scheme:
    """Registry look-up by name, cached (schemes are immutable)."""
    return get_scheme(name)


def _as_any(scheme) -> tuple[str, tuple[Fraction, ...], int, int]:
    """(name, mask, start, order) of a Scheme, a DerivedScheme or a registry name."""
    if isinstance(scheme, str):
        scheme = _lookup(scheme)
    if isinstance(scheme, Scheme):
        return scheme.name, scheme.mask, scheme.start, 0
    if isinstance(scheme, DerivedScheme):
        return scheme.name, scheme.mask, scheme.start, scheme.order
    raise TypeError(
        f"expected a Scheme, a DerivedScheme or a scheme name, got {type(scheme).__name__}"
    )


def _as_scheme(scheme, what: str) -> Scheme:
    """An affinely invariant Scheme (or registry name); derived schemes are refused."""
    if isinstance(scheme, DerivedScheme):
        raise TypeError(
            f"{what} concerns an affinely invariant scheme S, not the derived scheme "
            f"S_{scheme.order} of {scheme.name!r}"
        )
    if isinstance(scheme, str):
        return _lookup(scheme)
    if isinstance(scheme, Scheme):
        return scheme
    raise TypeError(f"expected a Scheme or a scheme name, got {type(scheme).__name__}")


# ---------------------------------------------------------------------- derived schemes
def _divide_by_one_plus_z(coeffs: tuple[Fraction, ...]) -> tuple[Fraction, ...] | None:
    """Quotient of sum_i coeffs[i] z^i by (1+z), or None if the remainder is not zero."""
    if len(coeffs) < 2:
        return None
    quotient = [coeffs[0]]
    for c in coeffs[1:-1]:
        quotient.append(c - quotient[-1])
    if coeffs[-1] != quotient[-1]:
        return None
    return tuple(quotient)


@lru_cache(maxsize=1024)
def _derive(mask: tuple[Fraction, ...], start: int, steps: int):
    """Mask and start of the symbol (2z/(1+z))^steps a(z), or None (section 3.2)."""
    for _ in range(steps):
        quotient = _divide_by_one_plus_z(mask)
        if quotient is None:
            return None
        mask, start = tuple(2 * c for c in quotient), start + 1
    return mask, start


@lru_cache(maxsize=1024)
def _factor_count(mask: tuple[Fraction, ...]) -> int:
    count = 0
    while (mask := _divide_by_one_plus_z(mask)) is not None:
        count += 1
    return count


def factor_count(scheme) -> int:
    """The largest k such that ``(1+z)^k`` divides the symbol: S_1 .. S_k exist (section 3.2)."""
    _, mask, _, _ = _as_any(scheme)
    return _factor_count(mask)


def derived(scheme, order: int):
    """The derived scheme S_order (section 3.2), or None where it does not exist.

    The symbol of S_k is ``(2z/(1+z))^k a(z)``; S_k exists exactly when ``(1+z)^k`` divides
    ``a(z)``. ``order = 0`` returns the scheme itself; for ``order >= 1`` the result is a
    :class:`DerivedScheme`. A DerivedScheme S_m may be passed in: the result is S_{m+order}.
    """
    order = _check_int(order, "order of the derived scheme", 0)
    if isinstance(scheme, str):
        scheme = _lookup(scheme)
    name, mask, start, base_order = _as_any(scheme)
    if order == 0:
        return scheme
    result = _derive(mask, start, order)
    if result is None:
        return None
    return DerivedScheme(name, result[0], result[1], base_order + order)


# ---------------------------------------------------------------------- norms of iterates
@lru_cache(maxsize=1024)
def _iterate_norms(mask: tuple[Fraction, ...], kmax: int) -> tuple[Fraction, ...]:
    """(||S^1||, ..., ||S^kmax||) of the scheme with this mask (section 3.3).

    The product ``a(z) a(z^2) ... a(z^(2^(k-1)))`` is built incrementally on integer
    numerators over the common denominator ``den^k`` (Python integers in numpy object arrays:
    exact, and one vectorized pass per mask coefficient and factor). The norm is the largest
    sum of absolute values over a residue class of powers modulo ``2^k``; the start index of
    the mask only permutes the residue classes, so it does not enter.
    """
    den = math.lcm(*(c.denominator for c in mask))
    nums = [(i, int(c * den)) for i, c in enumerate(mask) if c != 0]
    span = len(mask) - 1
    product = np.zeros(len(mask), dtype=object)
    for i, n in nums:
        product[i] = n
    norms = []
    for k in range(1, kmax + 1):
        if k > 1:
            step = 2 ** (k - 1)
            grown = np.zeros(len(product) + span * step, dtype=object)
            for i, n in nums:
                grown[i * step : i * step + len(product)] += n * product
            product = grown
        period = 2**k
        classes = np.zeros(-(-len(product) // period) * period, dtype=object)
        classes[: len(product)] = np.abs(product)
        best = max(classes.reshape(-1, period).sum(axis=0))
        norms.append(Fraction(int(best), den**k))
    return tuple(norms)


def _require_derived(scheme, order: int):
    """derived(scheme, order), or a ValueError saying why it does not exist."""
    target = derived(scheme, order)
    if target is None:
        name, mask, _, base_order = _as_any(scheme)
        total = base_order + order
        raise ValueError(
            f"the derived scheme S_{total} of {name!r} does not exist: (1+z)^{total} does not "
            f"divide its symbol (it has the factor (1+z)^{_factor_count(mask) + base_order})"
        )
    return target


def iterate_norms(scheme, order: int, kmax: int) -> tuple[Fraction, ...]:
    """``(||S_order^1||, ..., ||S_order^kmax||)`` exactly (section 3.3).

    Raises ValueError when the derived scheme S_order does not exist.
    """
    kmax = _check_int(kmax, "kmax", 1, KMAX_LIMIT)
    _, mask, _, _ = _as_any(_require_derived(scheme, order))
    return _iterate_norms(mask, kmax)


def iterate_norm(scheme, order: int, k: int) -> Fraction:
    """``||S_order^k||``, the norm of the k-th iterate of the derived scheme (section 3.3).

    ``||S^k|| = max_j sum_i |coeff(z^(j - 2^k i), a(z) a(z^2) ... a(z^(2^(k-1))))|`` with ``a``
    the symbol of S_order; ``k = 0`` gives 1. ``scheme`` may be a Scheme, a registry name or a
    DerivedScheme (then ``order`` counts further derivations). Raises ValueError when the
    derived scheme does not exist.
    """
    k = _check_int(k, "iterate k", 0, KMAX_LIMIT)
    _, mask, _, _ = _as_any(_require_derived(scheme, order))
    return _iterate_norms(mask, k)[-1] if k else Fraction(1)


# ---------------------------------------------------------------------- condition (4.12)
@lru_cache(maxsize=1024)
def _condition_4_12(mask: tuple[Fraction, ...], start: int) -> bool:
    def sign(j: int) -> int:  # (-1)^j for any integer j
        return -1 if j % 2 else 1

    d1_minus = sum((j * c * sign(j - 1) for j, c in enumerate(mask, start)), Fraction(0))
    d1_plus = sum((j * c for j, c in enumerate(mask, start)), Fraction(0))
    d2_minus = sum((j * (j - 1) * c * sign(j) for j, c in enumerate(mask, start)), Fraction(0))
    return d1_minus * (1 - d1_plus) == d2_minus


def condition_4_12(scheme) -> bool:
    """Condition (4.12) of Lemma 2: ``a'(-1) (1 - a'(1)) = a''(-1)``.

    It holds whenever ``(1+z)^3`` divides ``a(z)`` (then ``a'(-1) = a''(-1) = 0``), and it does
    not change when the symbol is multiplied by a power of z (a re-indexing of the mask).
    """
    s = _as_scheme(scheme, "condition (4.12)")
    return _condition_4_12(s.mask, s.start)


# ---------------------------------------------------------------------- Theorem 5
def _first(kmax: int, test) -> int | None:
    return next((k for k in range(1, kmax + 1) if test(k)), None)


@lru_cache(maxsize=1024)
def _theorem5(mask: tuple[Fraction, ...], start: int, kmax: int) -> tuple:
    count = _factor_count(mask)

    def norms(order: int):
        result = _derive(mask, start, order)
        return _iterate_norms(result[0], kmax) if result is not None else None

    n1, n2, n3 = (norms(j) if count >= j else None for j in (1, 2, 3))
    two = [Fraction(2) ** k for k in range(kmax + 1)]
    # All comparisons exact: x < 2^(k/m) is x^m < 2^k for x >= 0.
    continuous = _first(kmax, lambda k: n1[k - 1] < two[k]) if n1 else None
    c1 = None
    if n2 is not None:
        c1 = _first(kmax, lambda k: n1[k - 1] ** 2 < two[k] and n2[k - 1] < two[k])
    c2 = None
    if n3 is not None:
        c2 = _first(
            kmax,
            lambda k: (
                n1[k - 1] ** 3 < two[k] and n1[k - 1] * n2[k - 1] < two[k] and n3[k - 1] < two[k]
            ),
        )
    return (
        ("continuous", continuous),
        ("C1", c1),
        ("C2", c2),
        ("condition_4_12", _condition_4_12(mask, start)),
    )


def theorem5(scheme, kmax: int = 8) -> dict:
    """The smallest ``k`` in ``1..kmax`` proving each part of Theorem 5, or None.

    - ``"continuous"``: ``||S_1^k|| < 2^k``, so the linear scheme converges to continuous
      limits, and by part 1 so does its log-exponential analogue T for close enough points.
    - ``"C1"`` (part 2): S_2 exists, ``||S_1^k|| < 2^(k/2)`` and ``||S_2^k|| < 2^k``.
    - ``"C2"`` (part 3): S_3 exists, ``||S_1^k|| < 2^(k/3)``, ``||S_1^k|| ||S_2^k|| < 2^k``
      and ``||S_3^k|| < 2^k``.
    - ``"condition_4_12"``: whether (4.12) holds (:func:`condition_4_12`).

    Every derived scheme has ``||S_j^k|| >= 1``, so a k that proves C2 also proves C1 and
    continuity. Comparisons are exact (powers instead of roots). A new dict is returned on
    each call; the computation behind it is cached on the mask.
    """
    s = _as_scheme(scheme, "Theorem 5")
    kmax = _check_int(kmax, "kmax", 1, KMAX_LIMIT)
    return dict(_theorem5(s.mask, s.start, kmax))


@lru_cache(maxsize=1024)
def _verdict(mask: tuple[Fraction, ...], start: int, kmax: int) -> str:
    result = dict(_theorem5(mask, start, kmax))
    if result["C2"] is not None:
        return f"C2 for dense keys (Theorem 5, k = {result['C2']})"
    if result["C1"] is not None:
        return f"C1 for dense keys (Theorem 5, k = {result['C1']}); C2 not shown"
    if result["continuous"] is not None:
        k = result["continuous"]
        return f"continuous for dense keys (Theorem 5, k = {k}); C1 not shown"
    return "continuity not shown"


def verdict(scheme, kmax: int = 8) -> str:
    """A one-line summary of :func:`theorem5`, e.g. ``"C2 for dense keys (Theorem 5, k = 1)"``.

    Theorem 5 proves smoothness of the log-exponential analogue for poses close enough
    together ("dense keys"), not for every input: the words say so.
    """
    s = _as_scheme(scheme, "Theorem 5")
    kmax = _check_int(kmax, "kmax", 1, KMAX_LIMIT)
    return _verdict(s.mask, s.start, kmax)


# ---------------------------------------------------------------------- command line
def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m liesub_addon.core.analysis",
        description=(
            "Norms of the iterates of the derived schemes S_0..S_3 and the Theorem 5 "
            "smoothness verdict of a subdivision scheme, in exact rational arithmetic."
        ),
    )
    parser.add_argument(
        "scheme",
        nargs="?",
        help=f"registry name ({', '.join(scheme_names())}); with --mask, an optional label",
    )
    parser.add_argument("--kmax", type=int, default=8, help="largest iterate k (default 8)")
    parser.add_argument("--mask", help='mask coefficients, e.g. "1/8, 1/2, 3/4, 1/2, 1/8"')
    parser.add_argument("--start", type=int, help="index of the first mask coefficient")
    parser.add_argument("--degree", type=int, help="degree of the scheme 'bspline'")
    parser.add_argument("--tension", help="tension w of 'four_point' or 'dfh', e.g. 1/16")
    return parser


def _scheme_from_args(parser: argparse.ArgumentParser, args) -> Scheme:
    try:
        if args.mask is not None:
            if args.degree is not None or args.tension is not None:
                parser.error("--degree and --tension apply to registry schemes, not to --mask")
            if args.scheme is not None and args.scheme.strip().lower() in scheme_names():
                parser.error(f"give either the registry scheme {args.scheme!r} or --mask")
            parts = [p for p in args.mask.replace(";", ",").split(",") if p.strip()]
            if not parts:
                parser.error("--mask needs at least one coefficient")
            coeffs = [as_fraction(p, "mask coefficient") for p in parts]
            start = args.start if args.start is not None else 0
            return Scheme.from_mask(coeffs, start, name=args.scheme or "custom")
        if args.scheme is None:
            parser.error("give a scheme name or --mask")
        if args.start is not None:
            parser.error("--start applies to --mask")
        key = args.scheme.strip().lower()
        params = {}
        if args.degree is not None:
            if key != "bspline":
                parser.error("--degree applies to the scheme 'bspline'")
            params["degree"] = args.degree
        if args.tension is not None:
            if key not in ("four_point", "dfh"):
                parser.error("--tension applies to the schemes 'four_point' and 'dfh'")
            params["w"] = as_fraction(args.tension, "tension")
        return get_scheme(key if key in scheme_names() else args.scheme, **params)
    except (TypeError, ValueError) as exc:
        parser.error(str(exc))
    raise AssertionError("unreachable")  # parser.error exits


def _report(scheme: Scheme, kmax: int) -> str:
    lines = [str(scheme)]
    count = _factor_count(scheme.mask)
    lines.append(
        f"the symbol has the factor (1+z)^{count}: derived schemes S_1..S_{count} exist"
        if count
        else "the symbol has no factor (1+z): no derived scheme exists"
    )
    rows = []
    missing = []
    for order in range(4):
        if order > count:
            missing.append(order)
            continue
        for k, norm in enumerate(iterate_norms(scheme, order, kmax), 1):
            rate = float(norm) ** (1.0 / k)
            rows.append((str(order), str(k), str(norm), f"{float(norm):.10g}", f"{rate:.6f}"))
    header = ("j", "k", "||S_j^k||", "decimal", "rate")
    widths = [max(len(r[i]) for r in [*rows, header]) for i in range(len(header))]
    lines.append("")
    lines.append("norms of the iterates of S_j (rate = ||S_j^k||^(1/k)):")
    lines.append("  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True)))
    for row in rows:
        lines.append("  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)))
    for order in missing:
        lines.append(f"S_{order} does not exist: (1+z)^{order} does not divide a(z)")
    result = theorem5(scheme, kmax)
    lines.append("")
    lines.append(f"condition (4.12): {'holds' if result['condition_4_12'] else 'fails'}")
    parts = ", ".join(
        f"{key} k = {result[key]}" if result[key] is not None else f"{key} not shown"
        for key in ("continuous", "C1", "C2")
    )
    lines.append(f"Theorem 5 (k <= {kmax}): {parts}")
    lines.append(f"verdict: {verdict(scheme, kmax)}")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Entry point of ``python -m liesub_addon.core.analysis``; bad input exits with code 2."""
    parser = _parser()
    args = parser.parse_args(argv)
    if not 1 <= args.kmax <= KMAX_LIMIT:
        parser.error(f"--kmax must be between 1 and {KMAX_LIMIT}, got {args.kmax}")
    scheme = _scheme_from_args(parser, args)
    print(_report(scheme, args.kmax))
    return 0


if __name__ == "__main__":
    sys.exit(main())
