"""HG's angle and cosine at a probability, exact to 50 digits, with the standard library only.

The reference of the HG accuracy study (:mod:`phasedb.validation.hg_accuracy`). It uses the
*textbook* inversion, independent of phasedb's factored forms, in arithmetic where its
cancellations are harmless: the cosine is a rational function of ``q`` and ``g`` (both exact
doubles), so :func:`hg_cos_exact` evaluates it in exact fractions; the angle is
``2 atan(sqrt(v / (1 - v)))`` with ``v = (1 - cos theta) / 2`` exact, evaluated in decimal
floating point at :data:`WORKING_DIGITS` digits, whose exponent range keeps the relative
precision of angles down to the smallest double. Each result is rounded once to a double.
The tests check both against 50-digit mpmath references.
"""

from __future__ import annotations

from decimal import Decimal, localcontext
from fractions import Fraction

__all__ = ["DIGITS", "WORKING_DIGITS", "hg_cos_exact", "hg_theta_exact"]

#: Digits of the result the references guarantee.
DIGITS = 50
#: Digits the decimal arithmetic carries (the series, the halvings and pi lose a few).
WORKING_DIGITS = DIGITS + 20


def _cos_fraction(q: float, g: float) -> Fraction:
    """cos theta at forward cumulative ``q``: ``(1 + g^2 - s^2) / (2 g)``,
    ``s = (1 - g^2) / (1 - g + 2 g (1 - q))``, in exact fractions."""
    qq, gg = Fraction(q), Fraction(g)
    if gg == 0:
        return 1 - 2 * qq
    if gg == 1:
        return Fraction(1)
    if gg == -1:
        return Fraction(-1) if qq > 0 else Fraction(1)
    s = (1 - gg * gg) / (1 - gg + 2 * gg * (1 - qq))
    return min(max((1 + gg * gg - s * s) / (2 * gg), Fraction(-1)), Fraction(1))


def hg_cos_exact(q: float, g: float) -> float:
    """cos theta of HG at the forward cumulative ``q`` in [0, 1], correctly rounded."""
    return float(_cos_fraction(float(q), float(g)))


def _atan_small(x: Decimal) -> Decimal:
    """atan(x) for ``0 <= x <= 1``: halve the angle until ``x < 1e-3``
    (``atan x = 2 atan(x / (1 + sqrt(1 + x^2)))``), then the Taylor series."""
    halvings = 0
    while x > Decimal("1e-3"):
        x = x / (1 + (1 + x * x).sqrt())
        halvings += 1
    x2, term, total, k = x * x, x, x, 1
    eps = Decimal(10) ** (-(WORKING_DIGITS + 5)) * x
    while abs(term) > eps:
        term = -term * x2
        k += 2
        total += term / k
    return total * (1 << halvings)


def _pi() -> Decimal:
    """pi by Machin's formula, ``16 atan(1/5) - 4 atan(1/239)``."""
    return 16 * _atan_small(Decimal(1) / 5) - 4 * _atan_small(Decimal(1) / 239)


def hg_theta_exact(q: float, g: float) -> float:
    """The HG angle (radians) at the forward cumulative ``q`` in [0, 1], correctly rounded.

    ``theta = acos(mu) = 2 atan(sqrt(v / (1 - v)))`` with ``v = (1 - mu) / 2`` exact;
    beyond ``theta = pi/2`` through ``atan t = pi/2 - atan(1/t)``.
    """
    v = (1 - _cos_fraction(float(q), float(g))) / 2
    with localcontext() as ctx:
        ctx.prec = WORKING_DIGITS
        ctx.Emin, ctx.Emax = -999999, 999999
        if v == 0:
            return 0.0
        if v == 1:
            return float(_pi())
        w = v / (1 - v)
        t = (Decimal(w.numerator) / Decimal(w.denominator)).sqrt()
        half = _atan_small(t) if t <= 1 else _pi() / 2 - _atan_small(1 / t)
        return float(2 * half)
