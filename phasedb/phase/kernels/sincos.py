"""Sine and cosine without libm: fdlibm's polynomials after an exact reduction.

The azimuth ``2 pi xi`` and half a polar angle are the only angles the compiled core takes
the sine and cosine of; both reduce exactly to ``|r| <= pi/4``, where fdlibm's minimax
polynomials are within 1 ulp. Part of the compiled core (:mod:`phasedb.phase.kernels`).
"""

from __future__ import annotations

import math

from numba import njit

# -- sine and cosine without libm ---------------------------------------------------------
#
# libm's sin and cos cost about as much as the rest of a sample together. The angles here
# need no general argument reduction: the azimuth is 2 pi xi with xi in [0, 1) and half a
# polar angle lies in [0, pi/2], so both reduce exactly to |r| <= pi/4, where the minimax
# polynomials of fdlibm's __kernel_sin and __kernel_cos (FreeBSD msun k_sin.c, k_cos.c)
# are within 1 ulp.

_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11
_PIO2 = math.pi / 2.0
# pi/2 = PIO2_1 + PIO2_2 + PIO2_2T, the first two with 33 bits (fdlibm's pio2_1, pio2_2,
# pio2_2t): pi/2 - h comes out to about 2^-118 absolute, so cos(theta/2) keeps its relative
# precision even at theta = pi (where it is 6e-17).
PIO2_1 = 1.57079632673412561417e+00
PIO2_2 = 6.07710050630396597660e-11
PIO2_2T = 2.02226624879595063154e-21


# Fused multiply-adds are allowed in the polynomials (fastmath "contract", nothing else: no
# reassociation, NaN and infinity kept): a third faster on CPUs with FMA and still within an
# ulp (tests/test_kernels.py checks 3000 random azimuths against mpmath). Not inlined by
# numba, which would lower the body with its caller's flags; LLVM inlines it with its own.
@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _sincos_small(x):  # pragma: no cover - compiled
    """``(sin x, cos x)`` for ``|x| <= pi/4``, each within 1 ulp (fdlibm kernels)."""
    z = x * x
    w = z * z
    r = _S2 + z * (_S3 + z * _S4) + z * w * (_S5 + z * _S6)
    sn = x + z * x * (_S1 + z * r)
    rc = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w1 = 1.0 - hz
    cs = w1 + (((1.0 - w1) - hz) + z * rc)
    return sn, cs


@njit(cache=True, error_model="numpy", nogil=True)
def azimuth_cos_sin(xi):  # pragma: no cover - compiled
    """``(cos phi, sin phi)`` of the azimuth ``phi = 2 pi xi``, ``xi`` in [0, 1).

    ``4 xi = k + f`` with ``k`` the nearest integer and ``|f| <= 1/2`` (both exact), so
    ``phi = k pi/2 + r``, ``r = f pi/2``: a quarter turn ``k`` and a small angle.
    """
    u = 4.0 * xi
    k = math.floor(u + 0.5)
    sn, cs = _sincos_small((u - k) * _PIO2)
    # Quarter turn k: (cos, sin) = (c, s), (-s, c), (-c, -s), (s, -c); without branches,
    # which random quadrants would mispredict half the time.
    quadrant = int(k) & 3
    odd = quadrant & 1
    a = sn if odd else cs
    b = cs if odd else sn
    sign_c = 1.0 - 2.0 * ((quadrant ^ (quadrant >> 1)) & 1)
    sign_s = 1.0 - 2.0 * (quadrant >> 1)
    return sign_c * a, sign_s * b


@njit(cache=True, error_model="numpy", nogil=True)
def half_angle_sin_cos(theta):  # pragma: no cover - compiled
    """``(sin(theta/2), cos(theta/2))`` for ``theta`` in [0, pi], each within 1-2 ulps."""
    h = 0.5 * theta
    # Beyond pi/4 reduce to pi/2 - h: PIO2_1 - h is exact (Sterbenz, h in [pi/4, pi/2]),
    # adding the 33-bit PIO2_2 is exact too, and PIO2_2T rounds once. Selects, not
    # branches (vector loops).
    big = h > 0.7853981633974483
    r = ((PIO2_1 - h) + PIO2_2) + PIO2_2T if big else h
    sn, cs = _sincos_small(r)
    return (cs if big else sn), (sn if big else cs)


#: ``2 pi``: the azimuth is ``phi = 2 pi xi``.
TWO_PI = 2.0 * math.pi


@njit(cache=True, error_model="numpy", nogil=True)
def azimuth(xi):  # pragma: no cover - compiled
    """Uniform azimuth ``2 pi xi`` (radians) for ``xi`` in [0, 1)."""
    return TWO_PI * xi

