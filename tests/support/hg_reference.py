"""50-digit mpmath references for the Henyey-Greenstein cdf and ppf (tests and bench).

Needs mpmath (installed with the ``test`` extra); used by the tests, ``phasedb bench`` and the
report's HG accuracy section (which says so and is left out when mpmath is missing).

The references use the *textbook* formulas (independent of phasedb's factored forms),
evaluated with enough working digits (:func:`_dps`) that their cancellations are harmless:
50 digits of result plus generous room for every digit a cancellation can eat.
"""

import math

import mpmath as mp

#: Digits of the result the references guarantee.
DIGITS = 50


def _dps(*small) -> int:
    """Working digits: 50 plus what cancellation on each small magnitude can eat.

    ``cos(theta)`` of a tiny angle needs ``2 |log10 theta|`` digits before ``1 - cos`` shows;
    the textbook forms divide by ``g`` (``|log10 g|`` digits) and square a near-1 ratio whose
    distance from 1 scales like ``q`` or ``1 - q``.
    """
    extra = 0
    for x in small:
        x = abs(float(x))
        if 0 < x < 1:
            extra += 2 * math.ceil(-math.log10(x)) + 2
    return DIGITS + 20 + extra


def cdf_ref(theta: float, g: float) -> float:
    """Fraction within ``theta`` of forward, exact to 50 digits, rounded to a double."""
    with mp.workdps(_dps(theta, g, 1 - abs(g))):
        th, gg = mp.mpf(theta), mp.mpf(g)
        if gg == 1:
            return 1.0 if th >= 0 else 0.0  # the forward delta, right-continuous
        if th <= 0:
            return 0.0
        mu = mp.cos(th)
        if gg == 0:
            return float((1 - mu) / 2)
        if gg == -1:
            return 1.0 if th >= mp.mpf(float(mp.pi)) else 0.0  # the double nearest pi is pi
        d = mp.sqrt(1 + gg * gg - 2 * gg * mu)
        return float((1 - gg * gg) / (2 * gg) * (1 / (1 - gg) - 1 / d))


def ppf_ref(q: float, g: float) -> float:
    """Angle (radians) with forward cumulative ``q``, exact to 50 digits, as a double."""
    with mp.workdps(_dps(q, 1 - q, g, 1 - abs(g))):
        qq, gg = mp.mpf(q), mp.mpf(g)
        xi = 1 - qq  # the textbook variate counts from the backward direction
        if gg == 0:
            mu = 1 - 2 * qq
        elif gg == 1:
            return 0.0
        elif gg == -1:
            return float(mp.pi) if qq > 0 else 0.0
        else:
            s = (1 - gg * gg) / (1 - gg + 2 * gg * xi)
            mu = (1 + gg * gg - s * s) / (2 * gg)
        mu = max(min(mu, mp.mpf(1)), mp.mpf(-1))
        return float(mp.acos(mu))


def cos_ref(q: float, g: float) -> float:
    """cos(ppf(q)) exact to 50 digits, as a double."""
    with mp.workdps(_dps(q, 1 - q, g, 1 - abs(g))):
        qq, gg = mp.mpf(q), mp.mpf(g)
        if gg == 0:
            return float(1 - 2 * qq)
        if gg == 1:
            return 1.0
        if gg == -1:
            return -1.0 if qq > 0 else 1.0
        s = (1 - gg * gg) / (1 - gg + 2 * gg * (1 - qq))
        return float((1 + gg * gg - s * s) / (2 * gg))
