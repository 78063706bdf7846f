r"""The analytic families' polar steps in the compiled core (numba).

Each function maps the packed parameters (``real`` of the family's :class:`PackedPhase`) and
the uniform ``q`` to ``(1 - cos theta, sin theta)``, both to full relative precision, with
the arithmetic of the family's numpy ``_scatter_step`` (:mod:`phasedb.phase.hg_mixtures`,
:mod:`phasedb.phase.gegenbauer`, :mod:`phasedb.phase.fournier_forand`);
:func:`family_scatter` and :func:`family_theta` dispatch to them by kind, one line per
family: the core's polar step (:func:`phasedb.phase.kernels.sample_scatter`) hands them every
kind from :data:`~phasedb.phase.packing.FIRST_FAMILY_KIND` on (the HG mixtures pick their lobe
there: HG's step is the core's, the second shape's is here). Fournier-Forand's
step is :mod:`phasedb.phase.inverse`'s algorithm per sample (Newton in ``ln theta`` from the
packed guide quantiles, then the smallest double whose cdf reaches ``q``, found by walking
from Newton's angle by ``nextafter``, as a rule two evaluations, or else by bisection),
followed by the half angle's sine and cosine (libm's, as numpy's). This module imports
nothing from the core, which imports it; the kinds' codes are
:data:`phasedb.phase.packing.COMPILED_KINDS`'.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .packing import KIND_FF, KIND_GK, KIND_IHG, KIND_MHG

__all__ = ["cos2_scatter", "gk_scatter", "ff_cdf", "ff_theta", "ff_scatter",
           "family_scatter", "family_theta"]

_PI = math.pi


@njit(cache=True, error_model="numpy", nogil=True)
def cos2_scatter(q):  # pragma: no cover - compiled
    """The ``(3 / 4 pi) cos^2`` shape: ``1 - mu = 2 q / (1 + m + m^2)``, ``1 + mu = 2 (1 - q)
    / (1 - m + m^2)``, ``m = cbrt(1 - 2 q)``."""
    m = np.cbrt(1.0 - 2.0 * q)
    v = (2.0 * q) / (1.0 + m + m * m)
    w = (2.0 * (1.0 - q)) / (1.0 - m + m * m)
    return min(v, 2.0), min(math.sqrt(v * w), 1.0)


@njit(cache=True, error_model="numpy", nogil=True)
def _expm1_power(z, e_big, e_exp, other, power):  # pragma: no cover - compiled
    """``(1 + z E)^power - 1`` (``phasedb.phase.gegenbauer``'s steps, scalar)."""
    ze = z * e_big
    if ze >= -0.5:
        s = 1.0 + ze
        log_s = math.log1p(ze)
    else:
        s = e_exp + other * (-e_big)
        log_s = math.log(s)
    expo = z * (e_big * power) if abs(ze) < 1e-200 else power * log_s
    if abs(log_s) > 1.0 and abs(expo) > 1.0:
        return s ** power - 1.0
    return math.expm1(expo)


@njit(cache=True, error_model="numpy", nogil=True)
def gk_scatter(real, q):  # pragma: no cover - compiled
    """Gegenbauer, ``real = [alpha, g, L_1, E_1, E_2, e^(-alpha L_1), e^(alpha L_1)]``."""
    alpha, g, l1, e1, e2, x1, x2 = real[0], real[1], real[2], real[3], real[4], real[5], real[6]
    r = 1.0 - q
    if g == 0.0:
        return 2.0 * q, 2.0 * math.sqrt(q * r)
    if alpha == 0.0:
        em_l = math.expm1(q * l1)
        em_m = math.expm1(-(r * l1))
    else:
        em_l = _expm1_power(q, e1, x1, r, -1.0 / alpha)
        em_m = _expm1_power(r, e2, x2, q, -1.0 / alpha)
    t = (1.0 - g) * math.sqrt(max(em_l / (4.0 * g), 0.0))
    c = (1.0 + g) * math.sqrt(max(-em_m / (4.0 * g), 0.0))
    h2 = t * t + c * c
    return min(2.0 * (t * t) / h2, 2.0), min(2.0 * (t * c) / h2, 1.0)


@njit(cache=True, error_model="numpy", nogil=True)
def _phi(k, s):  # pragma: no cover - compiled
    """``expm1(k s) - k expm1(s)``, a series for ``|s| < 0.1``."""
    if abs(s) >= 0.1:
        return math.expm1(k * s) - k * math.expm1(s)
    acc = 0.0
    term = 1.0
    kj = 1.0
    for j in range(1, 20):
        term = term * s / j
        kj *= k
        if j >= 2:
            acc = acc + (kj - k) * term
    return acc


@njit(cache=True, error_model="numpy", nogil=True)
def ff_cdf(real, theta):  # pragma: no cover - compiled
    """Fournier-Forand's cumulative, ``real = [w, ln a, a, K_180, sqrt a, guide...]``."""
    w, ln_a, a, k180 = real[0], real[1], real[2], real[3]
    if theta >= _PI:
        return 1.0
    h = 0.5 * max(theta, 0.0)
    t, c = math.sin(h), math.cos(h)
    x = t * t
    if t <= 0.0:
        return 0.0
    rho = t / real[4]  # delta = rho^2: no square of t underflows before the powers
    u = rho * rho
    s = 2.0 * math.log(rho)
    if s == 0.0:
        main = (1.0 - w) + a * w
    else:
        uw = rho ** (2.0 * w)
        em_w = math.expm1(w * s) if abs(w * s) < 1.0 else uw - 1.0
        em_1w = (math.expm1((1.0 - w) * s) if abs((1.0 - w) * s) < 1.0
                 else rho ** (2.0 * (1.0 - w)) - 1.0)
        em_1 = math.expm1(s) if abs(s) < 1.0 else u - 1.0
        main = (uw * -em_1w + x * -em_w) / -em_1
    out = main + k180 * (1.0 - 2.0 * x) * (4.0 * x * (c * c))
    return min(max(out, 0.0), 1.0)


@njit(cache=True, error_model="numpy", nogil=True)
def _ff_pdf_theta(real, theta):  # pragma: no cover - compiled
    """Density per radian, ``2 pi sin(theta) p(theta)``."""
    w, ln_a, a, k180 = real[0], real[1], real[2], real[3]
    h = 0.5 * theta
    t, c = math.sin(h), math.cos(h)
    x = t * t
    s = math.log(x) - ln_a
    if s == 0.0:
        main = 0.5 * (w * (w + 1.0) + w * (1.0 - w) / a)
    else:
        em = math.expm1(s)
        main = (_phi(-w, s) - _phi(1.0 - w, s) / x) / (em * em * math.exp(-w * s))
    mu = 1.0 - 2.0 * x
    p = (main + 2.0 * k180 * (3.0 * mu * mu - 1.0)) / (4.0 * _PI)
    return 2.0 * _PI * (2.0 * t * c) * p


@njit(cache=True, error_model="numpy", nogil=True)
def ff_theta(real, q):  # pragma: no cover - compiled
    """The smallest double theta whose Fournier-Forand cdf reaches ``q``."""
    guide = real[5:]
    G = guide.size - 1
    k = min(int(q * G), G - 1)
    if q * G == k:  # a guide level itself: its node is the answer
        return guide[k]
    # guide node k is the smallest double whose cdf reaches k / G < q, so the double below
    # it lies below q and node k + 1 reaches q: a bracket with no evaluation
    lo = np.nextafter(guide[k], -1.0) if guide[k] > 0.0 else 0.0
    hi = guide[k + 1]
    x = guide[k] + (q * G - k) * (hi - guide[k])
    if not (lo < x < hi):
        x = 0.5 * (lo + hi)
    for _ in range(60):
        cx = ff_cdf(real, x)
        if cx >= q:
            hi = x
        else:
            lo = x
        if np.nextafter(lo, 4.0) >= hi:
            break
        d = _ff_pdf_theta(real, x)
        if cx > 0.0 and x > 0.0:
            xn = x * math.exp(-math.log(cx / q) * cx / (x * d))
        else:
            xn = x - (cx - q) / d
        if not (lo < xn < hi):
            # bracket midpoint: geometric across binades (power-law cdfs), else arithmetic
            xn = math.sqrt(lo * hi) if lo > 0.0 and hi > 4.0 * lo else 0.5 * (lo + hi)
            if not (lo < xn < hi):
                xn = 0.5 * (lo + hi)
        if abs(xn - x) <= 16.0 * (np.nextafter(x, 4.0) - x):
            x = xn
            break
        x = xn
    # Newton lands within a double or two of the crossing: walk to it by nextafter (two
    # evaluations as a rule), else bisect the Newton bracket, where cdf(lo) < q <= cdf(hi)
    x = min(max(x, lo), hi)
    if x > lo and ff_cdf(real, x) >= q:
        for _ in range(8):
            p = np.nextafter(x, -1.0)
            if p <= lo or ff_cdf(real, p) < q:
                return x
            x = p
        hi = x
    else:
        for _ in range(8):
            x = np.nextafter(x, 4.0)
            if x >= hi:
                return hi
            if ff_cdf(real, x) >= q:
                return x
        lo = x
    a, b = lo, hi
    while np.nextafter(a, 4.0) < b:
        mid = a + 0.5 * (b - a)
        if mid <= a or mid >= b:
            mid = np.nextafter(a, 4.0)
        if ff_cdf(real, mid) >= q:
            b = mid
        else:
            a = mid
    return b


@njit(cache=True, error_model="numpy", nogil=True)
def ff_scatter(real, q):  # pragma: no cover - compiled
    """``(1 - cos theta, sin theta)`` of Fournier-Forand at ``q``."""
    h = 0.5 * ff_theta(real, q)
    t, c = math.sin(h), math.cos(h)
    return 2.0 * t * t, 2.0 * t * c


@njit(cache=True, error_model="numpy", nogil=True)
def isotropic_scatter(q):  # pragma: no cover - compiled
    """The isotropic shape: ``1 - cos = 2 q``, ``sin = 2 sqrt(q (1 - q))``."""
    return 2.0 * q, 2.0 * math.sqrt(q * (1.0 - q))


# -- the dispatch: one line per family ---------------------------------------------------------


@njit(cache=True, error_model="numpy", nogil=True)
def family_scatter(kind, real, q):  # pragma: no cover - compiled
    """``(1 - cos theta, sin theta)`` at ``q`` of the family ``kind`` (a mixture's second
    shape, once the core has picked it), or ``(-1, -1)`` for a kind that is no family."""
    if kind == KIND_MHG:
        return cos2_scatter(q)
    if kind == KIND_IHG:
        return isotropic_scatter(q)
    if kind == KIND_GK:
        return gk_scatter(real, q)
    if kind == KIND_FF:
        return ff_scatter(real, q)
    return -1.0, -1.0


@njit(cache=True, error_model="numpy", nogil=True)
def family_theta(kind, real, q):  # pragma: no cover - compiled
    """theta at ``q`` for a family that computes the angle itself, else ``-1`` (the core then
    takes ``atan2(sin, 1 - cos)`` of :func:`family_scatter`)."""
    if kind == KIND_FF:
        return ff_theta(real, q)
    return -1.0


def drop_stale_cache(folder=None) -> bool:
    """Drop this module's numba cache when a file it compiles in (the kinds' codes of
    :mod:`phasedb.phase.packing`) has changed; runs at import. ``folder`` is for tests."""
    import sys

    from .numba_cache import drop_stale_module_cache

    return drop_stale_module_cache(sys.modules[__name__], folder)


drop_stale_cache()
