r"""The one compiled (numba) sampling core: each step a small jitted function.

Every caller that turns uniforms into scattering directions -- the Henyey-Greenstein
classes, the look-up tables, the table sets and the slab Monte Carlo -- runs the same
steps, compiled on first use and cached on disk (``cache=True``); importing phasedb imports
no numba and compiles nothing (:mod:`phasedb.phase.compiled` loads this module lazily).

Steps (one sample)
------------------
:func:`sample_scatter` ``(kind, real, index, xi_angle, xi_lobe) -> (1 - cos theta, sin theta)``
    The polar step for any packed phase function, both outputs to full relative precision
    (no ``1 - cos`` or ``sqrt(1 - cos^2)`` is ever formed from a rounded cosine).
:func:`azimuth_cos_sin` ``(xi) -> (cos phi, sin phi)``, ``phi = 2 pi xi``
    fdlibm's sine and cosine polynomials after an exact reduction (within 1 ulp).
:func:`rotate` / :func:`rotate_cs` ``(ux, uy, uz, 1 - cos, sin, phi | cos phi, sin phi)``
    The new unit direction ``d = n + (sin theta u - (1 - cos theta) n)`` in the frame of
    Duff et al. (2017), operation for operation the arithmetic of
    :mod:`phasedb.geometry`.

Batches
-------
:func:`directions_fused` (uniforms drawn in the kernel), :func:`directions_from_uniforms`
(given uniforms), :func:`theta_inplace` (angles of given probabilities),
:func:`tableset_theta`, :func:`tableset_sample` and :func:`tableset_directions` (per-photon
material and wavelength); :func:`directions_fused32` and :func:`tableset_directions32` give
float32 directions from a single-precision pipeline (see "float32 output"). The fused kernels run in parallel over chunks of :data:`CHUNK` samples and,
within a chunk, in vectorised stages of :data:`BLOCK`; see "Streams" below for why their
results do not depend on the number of threads.

A phase function enters a jitted loop as a :class:`PackedPhase` (``kind`` plus a float64
and an int64 array) made by :func:`pack_phase`; both live in the numba-free
:mod:`phasedb.phase.packing` (so that building and packing a distribution never imports
numba) and are re-exported here.

Formulas
--------
HG: the exact half-angle forms of :mod:`phasedb.phase.hg` with one root and one division:
``1 - cos = 2 (1 - g)^2 q A / B^2``, ``sin = 2 (1 - g)(1 + g) sqrt(q A (1 - q) A') / B^2``
(``HenyeyGreenstein._scatter_step``, the same operations; within 6 and 7 ulps of mpmath).
Two-term HG: lobe 1 if ``xi_lobe < weight``, else lobe 2, inverted exactly by its own
formula (one lobe per sample). Isotropic: ``1 - cos = 2 q``, ``sin = 2 sqrt(q (1 - q))``.
Tables: interval ``j`` holding ``q`` (``floor(q T)`` on the uniform grid, else the guide
table), then ``v = n[j] + (q - q_j) s[j]`` (no precomputed intercepts, which cancel for
steep slopes); angle tables give ``theta = min(v, theta_max)``, then ``1 - cos = 2 t^2`` and
``sin = 2 t c`` from the half angle's sine ``t`` and cosine ``c`` (fdlibm polynomials,
within 2 ulps, also at theta = pi); tables linear in ``1 - cos theta`` give
``1 - cos = min(v, 1 - cos theta_max)`` and ``sin = sqrt(v (2 - v))``; the published
table's step is ``theta = entry[floor(q T)]``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .family_kernels import cos2_scatter, ff_scatter, ff_theta, gk_scatter
from .packing import (
    KIND_FF,
    KIND_GK,
    KIND_HG,
    KIND_IHG,
    KIND_ISOTROPIC,
    KIND_MHG,
    KIND_TABLE_MU,
    KIND_TABLE_STEP,
    KIND_TABLE_THETA,
    KIND_TWO_TERM_HG,
    LOBE_KINDS,
    PackedPhase,
    pack_phase,
)

__all__ = [
    "PackedPhase",
    "pack_phase",
    "sample_scatter",
    "rotate",
    "hg_half_angle",
    "table_value",
    "KIND_ISOTROPIC",
    "KIND_HG",
    "KIND_TWO_TERM_HG",
    "KIND_TABLE_STEP",
    "KIND_TABLE_THETA",
    "KIND_TABLE_MU",
]

_TINY = float(np.finfo(np.float64).tiny)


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
# pi/2 = _PIO2_1 + _PIO2_2 + _PIO2_2T, the first two with 33 bits (fdlibm's pio2_1, pio2_2,
# pio2_2t): pi/2 - h comes out to about 2^-118 absolute, so cos(theta/2) keeps its relative
# precision even at theta = pi (where it is 6e-17).
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_2T = 2.02226624879595063154e-21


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
    # Beyond pi/4 reduce to pi/2 - h: _PIO2_1 - h is exact (Sterbenz, h in [pi/4, pi/2]),
    # adding the 33-bit _PIO2_2 is exact too, and _PIO2_2T rounds once. Selects, not
    # branches (vector loops).
    big = h > 0.7853981633974483
    r = ((_PIO2_1 - h) + _PIO2_2) + _PIO2_2T if big else h
    sn, cs = _sincos_small(r)
    return (cs if big else sn), (sn if big else cs)


# -- the polar step -----------------------------------------------------------------------


@njit(cache=True, error_model="numpy", nogil=True)
def _hg_yxb(g, q):  # pragma: no cover - compiled
    """``(y, x, B)``: ``tan(theta / 2) = y / x``, ``y^2 + x^2 = B^2`` (``_half_angle``)."""
    r = 1.0 - q
    if g >= 0:
        gr = r * g
        a = gr + 1.0
        a2 = gr + (1.0 - g)
        b = gr * 2.0 + (1.0 - g)
    else:
        gq = q * -g
        a = gq + (1.0 + g)
        a2 = gq + 1.0
        b = gq * 2.0 + (1.0 + g)
    y = q * a
    if y < _TINY:  # q A subnormal: take the roots separately
        y = math.sqrt(q) * math.sqrt(a)
    else:
        y = math.sqrt(y)
    y *= 1.0 - g
    x = math.sqrt(r * a2) * (1.0 + g)
    return y, x, b


@njit(cache=True, error_model="numpy", nogil=True)
def hg_half_angle(g, q):  # pragma: no cover - compiled
    """``(t, c)``: sine and cosine of half the HG angle for probability ``q``.

    ``t = y / B``, ``c = x / B`` with the exact factors of :mod:`phasedb.hg`; ``B = 0`` only
    at the deltas' own ends (``g = 1, q = 1`` and ``g = -1, q = 0``), where theta is 0.
    """
    y, x, b = _hg_yxb(g, q)
    if b > 0:  # each ratio clipped at 1, which rounding may pass by an ulp
        return min(y / b, 1.0), min(x / b, 1.0)
    return 0.0, 1.0


@njit(cache=True, error_model="numpy", nogil=True)
def _hg_factors(g, q):  # pragma: no cover - compiled
    """``(r, A, A', B)`` of :mod:`phasedb.hg`, each a sum of non-negative terms."""
    r = 1.0 - q
    if g >= 0:
        gr = r * g
        return r, gr + 1.0, gr + (1.0 - g), gr * 2.0 + (1.0 - g)
    gq = q * -g
    return r, gq + (1.0 + g), gq + 1.0, gq * 2.0 + (1.0 + g)


@njit(cache=True, error_model="numpy", nogil=True)
def _hg_scatter(g, q):  # pragma: no cover - compiled
    """``(1 - cos theta, sin theta)`` of HG at ``q``, one root and one division.

    From the half-angle forms, ``1 - cos = 2 t^2 = 2 (1 - g)^2 q A / B^2`` and
    ``sin = 2 t c = 2 (1 - g)(1 + g) sqrt(q A (1 - q) A') / B^2``: products of accurate
    factors (the arithmetic of ``HenyeyGreenstein.sample_directions``, operation for
    operation). ``B = 0`` only at the deltas' own ends, where theta is 0.
    """
    if g == -1.0:  # the backward delta: exactly reversed for every q > 0
        return (2.0 if q > 0 else 0.0), 0.0
    r, a, a2, b = _hg_factors(g, q)
    if not b > 0:
        return 0.0, 0.0
    inv = 1.0 / (b * b)
    omc = (((2.0 * (1.0 - g) * (1.0 - g)) * inv) * q) * a
    qa = q * a
    ra = r * a2
    p = qa * ra
    if p < _TINY:  # the product would lose digits as a subnormal: take the roots apart
        root = math.sqrt(q) * math.sqrt(a * ra)
    else:
        root = math.sqrt(p)
    sn = ((2.0 * (1.0 - g) * (1.0 + g)) * inv) * root
    return min(omc, 2.0), min(sn, 1.0)


# The per-sample table helpers take their arrays with _nrt=False: a function that takes
# arrays and has loops or branches would otherwise increment and decrement their reference
# counts (atomic operations) on every call, which costs more than the look-up itself. They
# read a table at offsets (ro, io) into flat arrays, so a table set's tables can share one.


# Their indices are unsigned (np.uint64 throughout: a signed operand would turn the sum
# into a float): numba wraps negative indices around, and the checks for it cost a compare
# and a select per access, more than half of a look-up.
_U1 = np.uint64(1)
_U2 = np.uint64(2)
_U3 = np.uint64(3)
_U4 = np.uint64(4)


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def _interval_at(real, ro, index, io, q):  # pragma: no cover - compiled
    """The interval ``j`` of a continuous table holding ``q`` (``q_j <= q < q_(j+1)``)."""
    uio = np.uint64(io)
    T = index[uio]
    G = index[uio + _U1]
    if G == 0:
        return np.uint64(q * T)
    j = np.uint64(index[uio + _U2 + np.uint64(q * G)])
    nxt = np.uint64(ro) + _U4
    while q >= real[nxt + _U3 * j]:  # q_(j+1); a step or two (Chen-Asau guide)
        j += _U1
    return j


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def table_value_at(real, ro, index, io, q):  # pragma: no cover - compiled
    """The read-out ``n[j] + (q - q_j) s[j]`` (angle or ``1 - cos``) of the table at (ro, io)."""
    j = _interval_at(real, ro, index, io, q)
    k = np.uint64(ro) + _U1 + _U3 * j  # the interval's (q_j, n_j, s_j)
    return real[k + _U1] + (q - real[k]) * real[k + _U2]


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def table_theta_at(kind, real, ro, index, io, q):  # pragma: no cover - compiled
    """Polar angle (radians) at ``q`` in [0, 1] of the table at offsets (ro, io)."""
    uro = np.uint64(ro)
    if kind == KIND_TABLE_STEP:
        return real[uro + _U1 + np.uint64(q * index[np.uint64(io)])]
    v = table_value_at(real, ro, index, io, q)
    if kind == KIND_TABLE_MU:
        v = 0.5 * v
        if v > 1.0:
            v = 1.0
        v = 2.0 * math.asin(math.sqrt(v))
    return min(v, real[uro])


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def table_value(real, index, q):  # pragma: no cover - compiled
    """The table's read-out at ``q``: ``n[j] + (q - q_j) s[j]`` (angle or ``1 - cos``)."""
    return table_value_at(real, 0, index, 0, q)


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def table_theta(kind, real, index, q):  # pragma: no cover - compiled
    """Polar angle (radians) of a table kind at ``q`` in [0, 1]."""
    return table_theta_at(kind, real, 0, index, 0, q)


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def sample_scatter(kind, real, index, xi_angle, xi_lobe):  # pragma: no cover - compiled
    """The polar step: ``(1 - cos theta, sin theta)`` from the uniform ``xi_angle``.

    Parameters
    ----------
    kind : int
    real : ndarray of float64
    index : ndarray of int64
        A :class:`PackedPhase`'s fields.
    xi_angle : float
        Uniform in [0, 1]: the cumulative fraction to invert.
    xi_lobe : float
        Uniform in [0, 1): picks the lobe of a mixture (two-term HG, modified HG,
        isotropic + HG; the kinds :func:`draws_lobe` names), ignored by the other kinds.

    Returns
    -------
    one_minus_cos, sin_theta : float
        In [0, 2] and [0, 1], each to full relative precision.
    """
    q = xi_angle
    if kind == KIND_HG:
        return _hg_scatter(real[0], q)
    if kind == KIND_TWO_TERM_HG:
        if xi_lobe < real[2]:
            return _hg_scatter(real[0], q)
        return _hg_scatter(real[1], q)
    # the analytic families (phasedb.phase.family_kernels): one line each
    if kind == KIND_MHG or kind == KIND_IHG:  # real = [beta, g]: the shape if xi_lobe < beta
        if xi_lobe >= real[0]:
            return _hg_scatter(real[1], q)
        if kind == KIND_MHG:
            return cos2_scatter(q)
        return 2.0 * q, 2.0 * math.sqrt(q * (1.0 - q))
    if kind == KIND_GK:
        return gk_scatter(real, q)
    if kind == KIND_FF:
        return ff_scatter(real, q)
    if kind == KIND_ISOTROPIC:
        return 2.0 * q, 2.0 * math.sqrt(q * (1.0 - q))
    if kind == KIND_TABLE_MU:
        T = index[0]
        v = table_value(real, index, q)
        top = real[3 * T + 2]
        if v > top:
            v = top
        return v, math.sqrt(v * (2.0 - v))
    theta = table_theta(kind, real, index, q)
    t, c = half_angle_sin_cos(theta)
    return 2.0 * t * t, 2.0 * t * c


# -- the direction step -------------------------------------------------------------------


@njit(cache=True, error_model="numpy", nogil=True)
def rotate_cs(ux, uy, uz, one_minus_cos, sin_theta, cos_phi, sin_phi):  # pragma: no cover
    """:func:`rotate` given the azimuth's cosine and sine instead of the angle."""
    sgn = math.copysign(1.0, uz)
    a = -1.0 / (sgn + uz)
    b = ux * uy * a
    u0 = cos_phi * (1.0 + sgn * ux * ux * a) + sin_phi * b
    u1 = cos_phi * (sgn * b) + sin_phi * (sgn + uy * uy * a)
    u2 = cos_phi * (-sgn * ux) + sin_phi * (-uy)
    dx = ux + (sin_theta * u0 - one_minus_cos * ux)
    dy = uy + (sin_theta * u1 - one_minus_cos * uy)
    dz = uz + (sin_theta * u2 - one_minus_cos * uz)
    return dx, dy, dz


@njit(cache=True, error_model="numpy", nogil=True)
def rotate(ux, uy, uz, one_minus_cos, sin_theta, phi):  # pragma: no cover - compiled
    """The unit direction at ``(theta, phi)`` about the unit vector ``(ux, uy, uz)``.

    ``d = n + (sin theta (cos phi b1 + sin phi b2) - (1 - cos theta) n)`` with the frame
    ``(b1, b2)`` of Duff et al. (2017) about ``n``; the operations of
    :func:`phasedb.geometry.scatter_directions` in the same order.

    Parameters
    ----------
    ux, uy, uz : float
        Unit propagation direction before scattering.
    one_minus_cos, sin_theta : float
        From :func:`sample_scatter`.
    phi : float
        Azimuth, radians.

    Returns
    -------
    dx, dy, dz : float
    """
    return rotate_cs(ux, uy, uz, one_minus_cos, sin_theta, math.cos(phi), math.sin(phi))


# -- the azimuth and the theta read-out ---------------------------------------------------

#: ``2 pi``: the azimuth is ``phi = 2 pi xi``.
TWO_PI = 2.0 * math.pi


@njit(cache=True, error_model="numpy", nogil=True)
def azimuth(xi):  # pragma: no cover - compiled
    """Uniform azimuth ``2 pi xi`` (radians) for ``xi`` in [0, 1)."""
    return TWO_PI * xi


@njit(cache=True, error_model="numpy", nogil=True)
def hg_theta(g, q):  # pragma: no cover - compiled
    """HG's polar angle ``2 atan2(y, x)`` (the exact forms of :mod:`phasedb.hg`)."""
    if g == -1.0:  # the backward delta: every q > 0 maps to pi
        return math.pi if q > 0 else 0.0
    y, x, _ = _hg_yxb(g, q)
    return 2.0 * math.atan2(y, x)


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def polar_angle(kind, real, index, xi_angle, xi_lobe):  # pragma: no cover - compiled
    """The polar angle theta (radians) alone, for ``sample``/``ppf``-style calls."""
    if kind == KIND_HG:
        return hg_theta(real[0], xi_angle)
    if kind == KIND_TWO_TERM_HG:
        return hg_theta(real[0] if xi_lobe < real[2] else real[1], xi_angle)
    if kind == KIND_FF:
        return ff_theta(real, xi_angle)
    if kind == KIND_ISOTROPIC or kind >= KIND_MHG:
        v, s = sample_scatter(kind, real, index, xi_angle, xi_lobe)
        return math.atan2(s, 1.0 - v)
    return table_theta(kind, real, index, xi_angle)


# -- batches: uniforms, angle and direction in one pass ------------------------------------
#
# Streams: a counter-based generator. Uniform ``k`` of sample ``i`` of a call is
# ``(z >> 11) 2^-53`` with ``z = mix64(key + (c + 1) golden)``, ``c = i m + k`` (``m``
# uniforms per sample), i.e. output ``c`` of SplitMix64 (Steele, Lea and Flood 2014; it
# passes BigCrush) seeded with ``key``, a 64-bit word drawn from the caller's numpy
# Generator. Any sample can be computed without the others, so the results do not depend
# on how the work is cut into chunks, on which thread runs a chunk nor on how many threads
# there are, and ``rng=`` keeps them reproducible. No state is carried from one uniform to
# the next, so the generator vectorises (about 2e9 uniforms per second per core here,
# against numpy's 6e8). The uniforms lie in [0, 1) like numpy's.
#
# Within a chunk of CHUNK samples (one thread's share of work), BLOCK samples at a time
# pass through short stages (uniforms, polar step, azimuth and rotation) written without
# branches, so that LLVM vectorises each loop; the block buffers stay in the L1 cache (no
# (N, 3) temporaries).

#: Samples per unit of parallel work.
CHUNK = 16384
#: Samples per pass through the stages.
BLOCK = 512

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_TWO_M53 = 2.0 ** -53


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def _fill_uniforms(key, first, u, m, per_sample):  # pragma: no cover - compiled
    """Uniforms of samples ``first .. first + m - 1`` into ``u[k, i]`` (k: angle, azimuth,
    lobe)."""
    step = np.uint64(per_sample) * _GOLDEN
    for k in range(per_sample):
        row = u[k]
        base = key + (np.uint64(first) * np.uint64(per_sample) + np.uint64(k + 1)) * _GOLDEN
        for i in range(m):
            z = base + np.uint64(i) * step
            z = (z ^ (z >> np.uint64(30))) * _MIX1
            z = (z ^ (z >> np.uint64(27))) * _MIX2
            z = z ^ (z >> np.uint64(31))
            row[i] = float(z >> np.uint64(11)) * _TWO_M53


@njit(cache=True, error_model="numpy", nogil=True)
def stream_uniforms(key, n, per_sample):  # pragma: no cover - compiled
    """The uniforms the fused samplers draw for ``n`` samples, shape ``(per_sample, n)``."""
    out = np.empty((per_sample, n))
    stream_uniforms_into(key, out)
    return out


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def stream_uniforms_into(key, out):  # pragma: no cover - compiled
    """:func:`stream_uniforms` into ``out``, shape ``(per_sample, n)``."""
    per_sample, n = out.shape
    for c in prange((n + CHUNK - 1) // CHUNK):
        u = np.empty((per_sample, BLOCK))
        a = c * CHUNK
        for b0 in range(a, min(n, a + CHUNK), BLOCK):
            m = min(BLOCK, n - b0)
            _fill_uniforms(key, b0, u, m, per_sample)
            out[:, b0:b0 + m] = u[:, :m]


def uniforms_per_sample(kind: int) -> int:
    """Uniforms each sample draws, in order: angle, azimuth (and lobe for the mixtures,
    :data:`phasedb.phase.packing.LOBE_KINDS`)."""
    return 3 if kind in LOBE_KINDS else 2


@njit(cache=True, error_model="numpy", nogil=True)
def draws_lobe(kind):  # pragma: no cover - compiled
    """Whether a sample of ``kind`` draws the lobe's uniform (the compiled twin of
    :data:`phasedb.phase.packing.LOBE_KINDS`; tests/test_families.py checks they agree)."""
    return kind == KIND_TWO_TERM_HG or kind == KIND_MHG or kind == KIND_IHG


@njit(cache=True, error_model="numpy", inline="always")
def _hg_block_step(g, q):  # pragma: no cover - compiled
    """:func:`_hg_scatter` without branches (selects), for vector loops.

    Bit for bit the same whenever ``q A (1 - q) A'`` is not subnormal, which holds for
    every generated uniform (0 or at least 2^-53).
    """
    pos = g >= 0
    r = 1.0 - q
    gr = r * g
    gq = q * -g
    a = gr + 1.0 if pos else gq + (1.0 + g)
    a2 = gr + (1.0 - g) if pos else gq + 1.0
    b = gr * 2.0 + (1.0 - g) if pos else gq * 2.0 + (1.0 + g)
    inv = 1.0 / (b * b)
    omc = (((2.0 * (1.0 - g) * (1.0 - g)) * inv) * q) * a
    root = math.sqrt((q * a) * (r * a2))
    sn = ((2.0 * (1.0 - g) * (1.0 + g)) * inv) * root
    ok = b > 0
    omc = min(omc, 2.0) if ok else 0.0
    if g == -1.0:  # the backward delta: exactly reversed for every q > 0
        omc = 2.0 if q > 0 else 0.0
    return omc, (min(sn, 1.0) if ok else 0.0)


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def _polar_block(kind, real, index, u, m, omc, sn):  # pragma: no cover - compiled
    """The polar step for ``m`` samples: uniforms ``u[0]`` (and lobes ``u[2]``) to
    ``omc`` (1 - cos theta) and ``sn`` (sin theta); one vectorisable loop per kind."""
    xa = u[0]
    if kind == KIND_HG:
        g = real[0]
        for i in range(m):
            omc[i], sn[i] = _hg_block_step(g, xa[i])
    elif kind == KIND_TWO_TERM_HG:
        xl = u[2]
        g1, g2, w = real[0], real[1], real[2]
        for i in range(m):
            omc[i], sn[i] = _hg_block_step(g1 if xl[i] < w else g2, xa[i])
    elif kind == KIND_TABLE_THETA or kind == KIND_TABLE_STEP:
        # Two loops: the look-ups (gathers, scalar) and then the half-angle sine and cosine
        # (vectorised); fused, the gathers would keep the whole loop scalar.
        for i in range(m):
            sn[i] = table_theta(kind, real, index, xa[i])
        for i in range(m):
            t, c = half_angle_sin_cos(sn[i])
            omc[i] = 2.0 * t * t
            sn[i] = 2.0 * t * c
    elif kind == KIND_TABLE_MU:
        T = index[0]
        top = real[3 * T + 2]
        for i in range(m):
            omc[i] = min(table_value(real, index, xa[i]), top)
        for i in range(m):
            v = omc[i]
            sn[i] = math.sqrt(v * (2.0 - v))
    elif kind >= KIND_MHG:  # the analytic families: their steps sample by sample
        xl = u[2] if u.shape[0] > 2 else u[0]
        for i in range(m):
            omc[i], sn[i] = sample_scatter(kind, real, index, xa[i], xl[i])
    else:  # isotropic (the arithmetic of sample_scatter, vectorised)
        for i in range(m):
            q = xa[i]
            omc[i] = 2.0 * q
            sn[i] = 2.0 * math.sqrt(q * (1.0 - q))


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def _load_rows(rows, start, m, vx, vy, vz):  # pragma: no cover - compiled
    """Rows ``start .. start + m - 1`` of the (n, 3) array ``rows`` into the component
    buffers (converted to their dtype). Unsigned indices: no negative-index wrap-around
    checks."""
    for i in range(m):
        k = np.uint64(start + i)
        vx[i], vy[i], vz[i] = rows[k, 0], rows[k, 1], rows[k, 2]


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def _store_rows(vx, vy, vz, start, m, out):  # pragma: no cover - compiled
    """The component buffers into rows ``start .. start + m - 1`` of the (n, 3) ``out``,
    through its flat view: LLVM then vectorises the stride-3 stores (three times faster)."""
    flat = out.reshape(out.size)
    for i in range(m):
        k = np.uint64(3 * (start + i))
        flat[k] = vx[i]
        flat[k + _U1] = vy[i]
        flat[k + _U2] = vz[i]


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def _direction_block(incident, start, u, m, omc, sn, vec, out):  # pragma: no cover
    """Azimuths from ``u[1]`` and the rotation of ``m`` samples into ``out[start:start+m]``.

    The vectors pass through the (3, BLOCK) buffer ``vec`` component by component: loops
    over interleaved (n, 3) rows do not vectorise, loops over components do.
    """
    xp = u[1]
    vx, vy, vz = vec[0], vec[1], vec[2]
    if incident.shape[0] == 1:
        ux, uy, uz = incident[0, 0], incident[0, 1], incident[0, 2]
        for i in range(m):
            cp, sp = azimuth_cos_sin(xp[i])
            vx[i], vy[i], vz[i] = rotate_cs(ux, uy, uz, omc[i], sn[i], cp, sp)
    else:
        _load_rows(incident, start, m, vx, vy, vz)
        for i in range(m):
            cp, sp = azimuth_cos_sin(xp[i])
            vx[i], vy[i], vz[i] = rotate_cs(vx[i], vy[i], vz[i], omc[i], sn[i], cp, sp)
    _store_rows(vx, vy, vz, start, m, out)


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def directions_fused(kind, real, index, incident, key, out):  # pragma: no cover
    """Fill ``out`` (n, 3) with scattered directions, drawing the uniforms in the kernel.

    Parameters
    ----------
    kind, real, index
        A :class:`PackedPhase`.
    incident : ndarray, shape (1, 3) or (n, 3), float64
        Unit propagation directions (one for all samples, or one per sample).
    key : uint64
        The stream key (see above).
    out : ndarray, shape (n, 3), float64 or float32
        Receives the directions (float32: each component rounded once from float64).
    """
    n = out.shape[0]
    per_sample = 3 if draws_lobe(kind) else 2
    for c in prange((n + CHUNK - 1) // CHUNK):
        u = np.empty((per_sample, BLOCK))
        omc = np.empty(BLOCK)
        sn = np.empty(BLOCK)
        vec = np.empty((3, BLOCK))
        a = c * CHUNK
        for b0 in range(a, min(n, a + CHUNK), BLOCK):
            m = min(BLOCK, n - b0)
            _fill_uniforms(key, b0, u, m, per_sample)
            _polar_block(kind, real, index, u, m, omc, sn)
            _direction_block(incident, b0, u, m, omc, sn, vec, out)


# -- float32 output: single precision after the polar step's factors ----------------------
#
# A renderer that keeps float32 directions gets them from a pipeline that runs in single
# precision where double precision would only be rounded away: the uniforms and the polar
# step's factors stay double (the angle's 53-bit uniform, HG's 1 - g, a table's read-out,
# the half angle's reduction), their quotient, root, the azimuth's sine and cosine and the
# rotation are float32, eight lanes to a vector register where double has four. Each
# component ends within FLOAT32_DIRECTION_ERROR of the float64 direction of the same
# uniforms (tests/test_kernels.py measures it over every kind and the hard cases).

#: Bound on ``|d32 - d64|`` per component, absolute: ``16 * 2^-24`` (9.5e-7, sixteen float32
#: ulps of 1), for every compiled float32 direction (``dtype=np.float32`` calls of at least
#: COMPILED_MIN_SAMPLES; smaller calls round the float64 direction once). Measured: up to
#: 10.7 for HG (g = -0.2, 4e6 samples; the quotients' roundings in 1 - cos theta, which
#: reaches 2), 8.2 for two-term HG, 5 for the tables.
FLOAT32_DIRECTION_ERROR = 16.0 * 2.0 ** -24

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_FH = np.float32(0.5)
_F2 = np.float32(2.0)
_F3 = np.float32(3.0)
_F4 = np.float32(4.0)
_FQ = np.float32(0.25)
_FPIO2 = np.float32(math.pi / 2.0)
# Cephes' sinf and cosf polynomials for |x| <= pi/4 (within about 1 float32 ulp).
_FS1 = np.float32(-1.6666654611e-1)
_FS2 = np.float32(8.3321608736e-3)
_FS3 = np.float32(-1.9515295891e-4)
_FC1 = np.float32(4.166664568298827e-2)
_FC2 = np.float32(-1.388731625493765e-3)
_FC3 = np.float32(2.443315711809948e-5)


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _sincos_small32(x):  # pragma: no cover - compiled
    """``(sin x, cos x)`` in float32 for float32 ``|x| <= pi/4``."""
    z = x * x
    sn = x + x * z * (_FS1 + z * (_FS2 + z * _FS3))
    cs = (_F1 - _FH * z) + z * z * (_FC1 + z * (_FC2 + z * _FC3))
    return sn, cs


@njit(cache=True, error_model="numpy", nogil=True)
def azimuth_cos_sin32(xi):  # pragma: no cover - compiled
    """:func:`azimuth_cos_sin` in float32 for a float32 ``xi`` in [0, 1]: the quarter turn
    ``k`` and its parity as floats (exact), so that the loop stays in float32 lanes."""
    u = _F4 * xi
    k = np.floor(u + _FH)
    sn, cs = _sincos_small32((u - k) * _FPIO2)
    quadrant = k - _F4 * np.floor(k * _FQ)  # 0, 1, 2 or 3, exactly
    odd = (quadrant == _F1) | (quadrant == _F3)
    a = sn if odd else cs
    b = cs if odd else sn
    sign_c = -_F1 if (quadrant == _F1) | (quadrant == _F2) else _F1
    sign_s = -_F1 if quadrant >= _F2 else _F1
    return sign_c * a, sign_s * b


@njit(cache=True, error_model="numpy", nogil=True)
def half_angle_sin_cos32(theta):  # pragma: no cover - compiled
    """:func:`half_angle_sin_cos` in float32 for a float64 ``theta`` in [0, pi] (the
    reduction to ``pi/2 - h`` in double, the polynomials in float32)."""
    h = 0.5 * theta
    big = h > 0.7853981633974483
    r = ((_PIO2_1 - h) + _PIO2_2) + _PIO2_2T if big else h
    sn, cs = _sincos_small32(np.float32(r))
    return (cs if big else sn), (sn if big else cs)


@njit(cache=True, error_model="numpy", nogil=True)
def rotate_cs32(ux, uy, uz, one_minus_cos, sin_theta, cos_phi, sin_phi):  # pragma: no cover
    """:func:`rotate_cs` in float32 (every argument float32)."""
    sgn = np.float32(math.copysign(1.0, uz))
    a = -_F1 / (sgn + uz)
    b = ux * uy * a
    u0 = cos_phi * (_F1 + sgn * ux * ux * a) + sin_phi * b
    u1 = cos_phi * (sgn * b) + sin_phi * (sgn + uy * uy * a)
    u2 = cos_phi * (-sgn * ux) + sin_phi * (-uy)
    dx = ux + (sin_theta * u0 - one_minus_cos * ux)
    dy = uy + (sin_theta * u1 - one_minus_cos * uy)
    dz = uz + (sin_theta * u2 - one_minus_cos * uz)
    return dx, dy, dz


@njit(cache=True, error_model="numpy", inline="always")
def _hg_block_step32(g, c1, c2, q):  # pragma: no cover - compiled
    """:func:`_hg_block_step` with the quotient and the root in float32: the factors
    ``q A``, ``(1 - q) A'`` and ``B`` are summed in double (exact for needle lobes), and
    ``c1 = 2 (1 - g)^2``, ``c2 = 2 (1 - g)(1 + g)`` come rounded once from double."""
    pos = g >= 0
    r = 1.0 - q
    gr = r * g
    gq = q * -g
    a = gr + 1.0 if pos else gq + (1.0 + g)
    a2 = gr + (1.0 - g) if pos else gq + 1.0
    b = gr * 2.0 + (1.0 - g) if pos else gq * 2.0 + (1.0 + g)
    b32 = np.float32(b)
    qa = np.float32(q * a)
    ra = np.float32(r * a2)
    inv = _F1 / (b32 * b32)
    omc = (c1 * inv) * qa
    sn = (c2 * inv) * np.sqrt(qa * ra)
    ok = b > 0
    omc = min(omc, _F2) if ok else _F0
    if g == -1.0:  # the backward delta: exactly reversed for every q > 0
        omc = _F2 if q > 0 else _F0
    return omc, (min(sn, _F1) if ok else _F0)


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def _polar_block32(kind, real, index, u, m, theta, omc64, sn64, omc,
                   sn):  # pragma: no cover - compiled
    """:func:`_polar_block` into float32 ``omc`` and ``sn``; ``theta``, ``omc64`` and
    ``sn64`` are float64 scratch of BLOCK."""
    xa = u[0]
    if kind == KIND_HG:
        g = real[0]
        c1 = np.float32(2.0 * (1.0 - g) * (1.0 - g))
        c2 = np.float32(2.0 * (1.0 - g) * (1.0 + g))
        for i in range(m):
            omc[i], sn[i] = _hg_block_step32(g, c1, c2, xa[i])
    elif kind == KIND_TWO_TERM_HG:
        xl = u[2]
        g1, g2, w = real[0], real[1], real[2]
        c11 = np.float32(2.0 * (1.0 - g1) * (1.0 - g1))
        c21 = np.float32(2.0 * (1.0 - g1) * (1.0 + g1))
        c12 = np.float32(2.0 * (1.0 - g2) * (1.0 - g2))
        c22 = np.float32(2.0 * (1.0 - g2) * (1.0 + g2))
        for i in range(m):
            first = xl[i] < w
            omc[i], sn[i] = _hg_block_step32(g1 if first else g2, c11 if first else c12,
                                             c21 if first else c22, xa[i])
    elif kind == KIND_TABLE_THETA or kind == KIND_TABLE_STEP:
        for i in range(m):
            theta[i] = table_theta(kind, real, index, xa[i])
        for i in range(m):
            t, c = half_angle_sin_cos32(theta[i])
            omc[i] = _F2 * t * t
            sn[i] = _F2 * t * c
    else:  # tables in 1 - cos theta and the isotropic sphere: the double step, rounded
        _polar_block(kind, real, index, u, m, omc64, sn64)
        for i in range(m):
            omc[i] = np.float32(omc64[i])
            sn[i] = np.float32(sn64[i])


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def _direction_block32(incident, start, u, m, omc, sn, vec, out):  # pragma: no cover
    """:func:`_direction_block` in float32 (``omc``, ``sn``, ``out`` float32; ``vec``
    float32, shape (4, BLOCK); the azimuth's uniform rounded to float32 first, in a loop of
    its own, so that the azimuth's loop holds float32 lanes only)."""
    xp = u[1]
    vx, vy, vz, xf = vec[0], vec[1], vec[2], vec[3]
    for i in range(m):
        xf[i] = np.float32(xp[i])
    if incident.shape[0] == 1:
        ux = np.float32(incident[0, 0])
        uy = np.float32(incident[0, 1])
        uz = np.float32(incident[0, 2])
        for i in range(m):
            cp, sp = azimuth_cos_sin32(xf[i])
            vx[i], vy[i], vz[i] = rotate_cs32(ux, uy, uz, omc[i], sn[i], cp, sp)
    else:
        _load_rows(incident, start, m, vx, vy, vz)  # rounded to float32 as they are stored
        for i in range(m):
            cp, sp = azimuth_cos_sin32(xf[i])
            vx[i], vy[i], vz[i] = rotate_cs32(vx[i], vy[i], vz[i], omc[i], sn[i], cp, sp)
    _store_rows(vx, vy, vz, start, m, out)


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def directions_fused32(kind, real, index, incident, key, out):  # pragma: no cover
    """:func:`directions_fused` into a float32 ``out`` (n, 3), single precision after the
    polar step's factors (within :data:`FLOAT32_DIRECTION_ERROR` of the float64 result)."""
    n = out.shape[0]
    per_sample = 3 if draws_lobe(kind) else 2
    for c in prange((n + CHUNK - 1) // CHUNK):
        u = np.empty((per_sample, BLOCK))
        theta = np.empty(BLOCK)
        omc64 = np.empty(BLOCK)
        sn64 = np.empty(BLOCK)
        omc = np.empty(BLOCK, np.float32)
        sn = np.empty(BLOCK, np.float32)
        vec = np.empty((4, BLOCK), np.float32)
        a = c * CHUNK
        for b0 in range(a, min(n, a + CHUNK), BLOCK):
            m = min(BLOCK, n - b0)
            _fill_uniforms(key, b0, u, m, per_sample)
            _polar_block32(kind, real, index, u, m, theta, omc64, sn64, omc, sn)
            _direction_block32(incident, b0, u, m, omc, sn, vec, out)


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def directions_from_uniforms(kind, real, index, incident, xi_angle, xi_phi, xi_lobe,
                             out):  # pragma: no cover - compiled
    """Like :func:`directions_fused` from given uniforms (``xi_lobe`` may be empty)."""
    n = out.shape[0]
    lobe = xi_lobe.size != 0
    for c in prange((n + CHUNK - 1) // CHUNK):
        u = np.zeros((3, BLOCK))
        omc = np.empty(BLOCK)
        sn = np.empty(BLOCK)
        vec = np.empty((3, BLOCK))
        a = c * CHUNK
        for b0 in range(a, min(n, a + CHUNK), BLOCK):
            m = min(BLOCK, n - b0)
            u[0, :m] = xi_angle[b0:b0 + m]
            u[1, :m] = xi_phi[b0:b0 + m]
            if lobe:
                u[2, :m] = xi_lobe[b0:b0 + m]
            _polar_block(kind, real, index, u, m, omc, sn)
            _direction_block(incident, b0, u, m, omc, sn, vec, out)


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def theta_inplace(kind, real, index, q):  # pragma: no cover - compiled
    """Overwrite the probabilities ``q`` (1-d, in [0, 1]) by their polar angles.

    The table kinds run their own loops with the look-up written out (the arithmetic of
    :func:`table_theta`: the same bits), which keeps them as fast as the uniforms.
    """
    n = q.size
    if kind == KIND_TABLE_STEP:
        T = index[0]
        for i in range(n):
            q[i] = real[_U1 + np.uint64(q[i] * T)]
    elif kind == KIND_TABLE_THETA and index[1] == 0:
        T = index[0]
        top = real[0]
        for i in range(n):
            x = q[i]
            k = _U1 + _U3 * np.uint64(x * T)
            q[i] = min(real[k + _U1] + (x - real[k]) * real[k + _U2], top)
    elif kind == KIND_TABLE_THETA:
        T = index[0]
        G = index[1]
        top = real[0]
        for i in range(n):
            x = q[i]
            j = np.uint64(index[_U2 + np.uint64(x * G)])
            while x >= real[_U4 + _U3 * j]:
                j += _U1
            k = _U1 + _U3 * j
            q[i] = min(real[k + _U1] + (x - real[k]) * real[k + _U2], top)
    else:
        for i in range(n):
            q[i] = polar_angle(kind, real, index, q[i], 0.0)



# -- table sets: per-photon material and wavelength -----------------------------------------
#
# A table set's tables are packed end to end (``real``, ``index``) with per-row offsets
# (``ro``, ``io``); row ``m W + k`` is material ``m`` at built wavelength ``k``. A photon at
# wavelength ``w`` between built ``w_k`` and ``w_(k+1)`` reads rows ``a = m W + k`` and
# ``b = a + 1`` with weight ``t`` (the arithmetic of ``TableSet._bracket``):
# ``theta = theta_a (1 - t) + theta_b t``, or the nearer row for materials sampled "nearest".
#
# Where the time goes (scripts/profile_tableset.py: one thread, CPU time, 4e6 photons of two
# materials at random wavelengths between 30 built ones, the bench's skin set of
# 14-interval angle tables; 8.5 ns a photon at load 4 on 2 cores, 14.5 at load 10): the
# uniform takes about 5 % of it, the rows (checks, wavelength bracket) 30 %, the two
# tables' look-ups and the blend 55-65 %, held by the dependent loads (row -> cell ->
# nodes), not by their count or the cache: a merged cell for the two bracketing tables, a
# smaller cell grid, 32-bit offsets and a record of all of a cell's numbers in one cache
# line each measured the same; one fused loop (rows and look-ups) and two scalar passes
# (cells, then read-outs) were slower. Grouping photons by table cannot pay: photons
# already sorted by table save 15-20 % of the look-ups' time, and a counting sort of each
# block adds 50-150 % to it. LookupTable.sample takes 0.4-0.45 of the sampler's time on the
# same thread (numpy's uniform and a uniform-grid look-up).


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, inline="always")
def wavelength_bracket(wl, uniform, w0, step, w):  # pragma: no cover - compiled
    """The built-wavelength interval ``k`` holding ``w`` and the fraction ``t`` across it
    (clamped to [0, 1]): :func:`phasedb.spectral.interpolate.bracket`'s arithmetic, with a
    division instead of a search when the built wavelengths are evenly spaced."""
    W = wl.size
    if uniform:
        x = (w - w0) / step
        x = min(max(x, 0.0), W - 1.0)
        k = min(int(x), W - 2)
        return k, x - k
    lo = 0
    hi = W
    while lo < hi:  # searchsorted(wl, w, side="right")
        mid = (lo + hi) // 2
        if wl[mid] <= w:
            lo = mid + 1
        else:
            hi = mid
    k = min(max(lo - 1, 0), W - 2)
    t = (w - wl[k]) / (wl[k + 1] - wl[k])
    return k, min(max(t, 0.0), 1.0)


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def _tableset_rows(wl, uniform, w0, step, nearest, mode, clamp, m, w, first, count, rows,
                   weight):  # pragma: no cover - compiled
    """Stage 1 of a table set's block: each photon's first row and its weight toward the
    next one (``rows[i] + 1``, the next built wavelength; the same row when only one
    wavelength is built, with weight 0).

    Returns whether every photon is valid: a material in ``0 .. M - 1`` (``M =
    nearest.size``) and a finite wavelength within 1e-9 nm of the built range (anywhere,
    with ``clamp``). Checked here, as the photons are read, rather than in a pass of their
    own; an invalid photon is read as material 0 at the first built wavelength, so that
    nothing is read out of bounds, and the caller refuses the call.
    """
    W = wl.size
    M = nearest.size
    lo = -np.inf if clamp else wl[0] - 1e-9
    hi = np.inf if clamp else wl[W - 1] + 1e-9
    bad = 0
    # Selects, not branches, and the per-material look-up only when the materials differ
    # (mode 0): for evenly spaced wavelengths the loop then vectorises.
    for i in range(count):
        mi = m[first + i]
        wi = w[first + i]
        good = (mi >= 0) & (mi < M) & (wi - wi == 0.0) & (wi >= lo) & (wi <= hi)
        bad += not good
        mi = mi if good else 0
        wi = wi if good else w0
        if W == 1:
            rows[i] = mi
            weight[i] = 0.0
            continue
        k, t = wavelength_bracket(wl, uniform, w0, step, wi)
        near = nearest[mi] if mode == 0 else mode == 1
        rows[i] = mi * W + k
        weight[i] = (1.0 if t >= 0.5 else 0.0) if near else t  # the nearer built wavelength
    return bad == 0


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def _tableset_theta_block(kind, real, head, grid, index, cell_j, cell_q, exact, wl, uniform, w0,
                          step, nearest, mode, clamp, m, w, first, q, out, count, scratch,
                          weight):  # pragma: no cover - compiled
    """Angles of photons ``first .. first + count - 1`` at ``q[0 .. count - 1]`` into
    ``out[0 .. count - 1]``; ``scratch`` (3, BLOCK) uint64 and ``weight`` (BLOCK) float64
    are scratch.

    ``head`` (rows, 3), uint64, holds each table's offset in ``real``, its offset in
    ``index`` and its offset in ``cell_j`` / ``cell_q``; ``grid`` (rows,), float64, its
    cell count: the split cells of a guided table, or for a table on the uniform grid
    ``j / T`` the T cells ``cell_j = j``, ``cell_q = inf`` (the read-out ``floor(q T)``;
    split cells: :func:`phasedb.phase.packing.split_cells`). The interval is
    ``cell_j + (q >= cell_q)``, then (only where a table could not be split finely
    enough, ``exact`` False) a walk on the guided tables, never entered otherwise. The
    look-ups are written out in the loops: as calls, with their many arguments, they cost
    more than the arithmetic. The arithmetic of :func:`table_theta_at`: the same
    interval, the same bits.
    """
    rows, jb_of, first_row = scratch[0], scratch[1], scratch[2]
    ok = _tableset_rows(wl, uniform, w0, step, nearest, mode, clamp, m, w, first, count, rows,
                        weight)
    nxt = 1 if wl.size > 1 else 0
    if kind != KIND_TABLE_THETA:  # the step table, or 1 - cos tables: the per-row helper
        for i in range(count):
            a = rows[i]
            x = q[i]
            ta = table_theta_at(kind, real, int(head[a, 0]), index, int(head[a, 1]), x)
            tb = table_theta_at(kind, real, int(head[a + nxt, 0]), index,
                                int(head[a + nxt, 1]), x)
            t = weight[i]
            out[i] = ta * (1.0 - t) + tb * t  # exactly ta at t = 0, tb at t = 1
        return ok
    # Unsigned indices throughout (see the table helpers above). Three loops: the two rows'
    # intervals (the first row's overwrites its row number, kept in first_row), the walk
    # where a table could not be split, and the read-out; the first and last branch-free.
    one, two, three = _U1, _U2, _U3
    unxt = np.uint64(nxt)
    ja_of = rows
    for i in range(count):
        x = q[i]
        a = np.uint64(rows[i])
        b = a + unxt
        c = head[a, 2] + np.uint64(x * grid[a])
        ja_of[i] = cell_j[c] + np.uint64(x >= cell_q[c])
        c = head[b, 2] + np.uint64(x * grid[b])
        jb_of[i] = cell_j[c] + np.uint64(x >= cell_q[c])
        first_row[i] = a
    if not exact:  # guided tables only (index[io + 1] = G > 0) walk on
        for i in range(count):
            x = q[i]
            a = np.uint64(first_row[i])
            b = a + unxt
            ra, rb = head[a, 0], head[b, 0]
            ja, jb = np.uint64(ja_of[i]), np.uint64(jb_of[i])
            while index[head[a, 1] + one] != 0 and x >= real[ra + three * ja + _U4]:
                ja += one
            while index[head[b, 1] + one] != 0 and x >= real[rb + three * jb + _U4]:
                jb += one
            ja_of[i], jb_of[i] = ja, jb
    for i in range(count):
        x = q[i]
        a = np.uint64(first_row[i])
        b = a + unxt
        ra, rb = head[a, 0], head[b, 0]
        ka = ra + one + three * np.uint64(ja_of[i])
        kb = rb + one + three * np.uint64(jb_of[i])
        ta = min(real[ka + one] + (x - real[ka]) * real[ka + two], real[ra])
        tb = min(real[kb + one] + (x - real[kb]) * real[kb + two], real[rb])
        t = weight[i]
        out[i] = ta * (1.0 - t) + tb * t  # exactly ta at t = 0, tb at t = 1
    return ok


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, inline="always")
def cell_offset(cell_at, grid, cell_k, cell_q, a, x):  # pragma: no cover - compiled
    """The offset in ``real`` of the interval of row ``a`` (uint64) that holds ``x`` in
    [0, 1]: the row's cell ``cell_at[a] + floor(x grid[a])``, then ``cell_k + 3 (x >=
    cell_q)`` (see :func:`_tableset_cells_block`)."""
    c = cell_at[a] + np.uint64(np.int64(x * grid[a]))  # x grid[a] >= 0: a signed conversion
    return cell_k[c] + _U3 * np.uint64(x >= cell_q[c])


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, inline="always")
def cell_angle(real, top, a, k, x):  # pragma: no cover - compiled
    """The angle ``min(n_j + (x - q_j) s_j, theta_max)`` of row ``a`` on the interval at
    offset ``k`` (from :func:`cell_offset`): :func:`table_theta_at`'s arithmetic."""
    return min(real[k + _U1] + (x - real[k]) * real[k + _U2], top[a])


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def _tableset_cells_block(real, cell_at, grid, cell_k, cell_q, top, wl, uniform, w0, step,
                          nearest, mode, clamp, m, w, first, q, out, count, rows,
                          weight):  # pragma: no cover - compiled
    """:func:`_tableset_theta_block` for angle tables whose cells all split exactly: the
    same intervals, the same arithmetic, the same bits, with one load less per step.

    ``cell_k`` (cells,), uint64, holds each cell's interval as its offset in ``real`` (of
    ``q_j``; the interval's ``(q_j, n_j, s_j)`` follow), so a look-up is: the row's cell
    ``cell_at[a] + floor(q grid[a])``, the interval ``cell_k + 3 (q >= cell_q)``, the
    read-out, clamped to the row's ``top`` (its ``theta_max``, ``real[ro]``). ``rows``
    (BLOCK) uint64 and ``weight`` (BLOCK) float64 are scratch.

    One loop per photon after the rows: scalar on purpose. Vectorised, the loads become
    AVX-512 gathers: a copy of this loop compiled both ways took 7.2 ns per photon for the
    two look-ups vectorised against 4.1 ns scalar (AMD EPYC, one thread, the bench's skin
    set; NUMBA_LOOP_VECTORIZE=0 for the scalar build); the guard on the offset,
    never taken for a well-formed set, is the loop exit that keeps LLVM from vectorising it
    (numba has no per-loop switch) and refuses a damaged packing instead of reading past
    ``real``.
    """
    ok = _tableset_rows(wl, uniform, w0, step, nearest, mode, clamp, m, w, first, count, rows,
                        weight)
    end = np.uint64(real.size - 2)  # the last q_j whose (n_j, s_j) follow
    if mode == 1 or wl.size == 1:
        # Every photon at one table (weight 0 or 1: the nearer row): one look-up, the bits of
        # ta (1 - t) + tb t at t = 0 or 1.
        for i in range(count):
            x = q[i]
            a = rows[i] + np.uint64(np.int64(weight[i]))
            k = cell_offset(cell_at, grid, cell_k, cell_q, a, x)
            if k >= end:
                return False
            out[i] = cell_angle(real, top, a, k, x)
        return ok
    for i in range(count):
        x = q[i]
        a = rows[i]
        b = a + _U1
        ka = cell_offset(cell_at, grid, cell_k, cell_q, a, x)
        kb = cell_offset(cell_at, grid, cell_k, cell_q, b, x)
        if max(ka, kb) >= end:
            return False
        ta = cell_angle(real, top, a, ka, x)
        tb = cell_angle(real, top, b, kb, x)
        t = weight[i]
        out[i] = ta * (1.0 - t) + tb * t  # exactly ta at t = 0, tb at t = 1
    return ok


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def _tableset_angles(kind, real, head, grid, index, cell_j, cell_q, exact, cell_k, top, wl,
                     uniform, w0, step, nearest, mode, clamp, m, w, first, q, out, count,
                     scratch, weight):  # pragma: no cover - compiled
    """Angles of photons ``first .. first + count - 1`` at ``q[0 .. count - 1]`` into
    ``out``: :func:`_tableset_cells_block` where every cell splits exactly (angle tables),
    else :func:`_tableset_theta_block` (step and ``1 - cos`` tables, the rare walk)."""
    if kind == KIND_TABLE_THETA and exact:
        return _tableset_cells_block(real, head[:, 2], grid, cell_k, cell_q, top, wl, uniform,
                                     w0, step, nearest, mode, clamp, m, w, first, q, out,
                                     count, scratch[0], weight)
    return _tableset_theta_block(kind, real, head, grid, index, cell_j, cell_q, exact, wl,
                                 uniform, w0, step, nearest, mode, clamp, m, w, first, q, out,
                                 count, scratch, weight)


# The drivers return whether every photon was valid (see _tableset_rows): the caller then
# refuses the call with the error of the numpy checks. Their table arguments, in order:
# ``kind, real, head, grid, index, cell_j, cell_q, exact, cell_k, top`` (see
# _tableset_theta_block and _tableset_cells_block), then the wavelengths ``wl, uniform,
# w0, step``, the modes ``nearest, mode, clamp``: TableSet._compiled_args.


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def tableset_theta(kind, real, head, grid, index, cell_j, cell_q, exact, cell_k, top, wl,
                   uniform, w0, step, nearest, mode, clamp, m, w, q,
                   out):  # pragma: no cover - compiled
    """Polar angles of photons (materials ``m``, wavelengths ``w``) at probabilities ``q``.

    ``head`` .. ``top``: the packed tables and their split cells (:func:`_tableset_angles`);
    ``clamp``: wavelengths outside the built range are valid (read at the end tables). A NaN
    in ``q`` gives NaN; any other ``q`` outside [0, 1] makes the call invalid (read as 0, so
    nothing is read out of bounds).
    """
    n = q.size
    nc = (n + CHUNK - 1) // CHUNK
    valid = np.ones(nc, np.bool_)
    for c in prange(nc):
        scratch = np.empty((3, BLOCK), np.uint64)
        weight = np.empty(BLOCK)
        qs = np.empty(BLOCK)
        a = c * CHUNK
        for b0 in range(a, min(n, a + CHUNK), BLOCK):
            cnt = min(BLOCK, n - b0)
            bad = 0
            for i in range(cnt):
                x = q[b0 + i]
                inside = (x >= 0.0) & (x <= 1.0)
                bad += not (inside | (x != x))
                qs[i] = x if inside else 0.0
            if bad or not _tableset_angles(kind, real, head, grid, index, cell_j, cell_q, exact,
                                           cell_k, top, wl, uniform, w0, step, nearest, mode,
                                           clamp, m, w, b0, qs, out[b0:b0 + cnt], cnt, scratch,
                                           weight):
                valid[c] = False
            for i in range(cnt):
                if q[b0 + i] != q[b0 + i]:
                    out[b0 + i] = np.nan
    return valid.all()


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def tableset_sample(kind, real, head, grid, index, cell_j, cell_q, exact, cell_k, top, wl,
                    uniform, w0, step, nearest, mode, clamp, m, w, key,
                    out):  # pragma: no cover - compiled
    """:func:`tableset_theta` at uniforms the kernel draws: one per photon, the stream of
    :func:`stream_uniforms` with one uniform per sample."""
    n = out.size
    nc = (n + CHUNK - 1) // CHUNK
    valid = np.ones(nc, np.bool_)
    for c in prange(nc):
        u = np.empty((1, BLOCK))
        scratch = np.empty((3, BLOCK), np.uint64)
        weight = np.empty(BLOCK)
        a = c * CHUNK
        for b0 in range(a, min(n, a + CHUNK), BLOCK):
            cnt = min(BLOCK, n - b0)
            _fill_uniforms(key, b0, u, cnt, 1)
            if not _tableset_angles(kind, real, head, grid, index, cell_j, cell_q, exact, cell_k,
                                    top, wl, uniform, w0, step, nearest, mode, clamp, m, w, b0,
                                    u[0], out[b0:b0 + cnt], cnt, scratch, weight):
                valid[c] = False
    return valid.all()


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def tableset_directions(kind, real, head, grid, index, cell_j, cell_q, exact, cell_k, top, wl,
                        uniform, w0, step, nearest, mode, clamp, m, w, incident, key,
                        out):  # pragma: no cover - compiled
    """Scattered directions of photons (materials ``m``, wavelengths ``w``), uniforms drawn
    in the kernel (the streams of :func:`directions_fused`: angle, azimuth)."""
    n = out.shape[0]
    nc = (n + CHUNK - 1) // CHUNK
    valid = np.ones(nc, np.bool_)
    for c in prange(nc):
        u = np.empty((2, BLOCK))
        omc = np.empty(BLOCK)
        sn = np.empty(BLOCK)
        vec = np.empty((3, BLOCK))
        scratch = np.empty((3, BLOCK), np.uint64)
        weight = np.empty(BLOCK)
        a = c * CHUNK
        for b0 in range(a, min(n, a + CHUNK), BLOCK):
            mm = min(BLOCK, n - b0)
            _fill_uniforms(key, b0, u, mm, 2)
            if not _tableset_angles(kind, real, head, grid, index, cell_j, cell_q, exact, cell_k,
                                    top, wl, uniform, w0, step, nearest, mode, clamp, m, w, b0,
                                    u[0], sn, mm, scratch, weight):
                valid[c] = False
            for i in range(mm):
                t, cc = half_angle_sin_cos(sn[i])
                omc[i] = 2.0 * t * t
                sn[i] = 2.0 * t * cc
            _direction_block(incident, b0, u, mm, omc, sn, vec, out)
    return valid.all()


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def tableset_directions32(kind, real, head, grid, index, cell_j, cell_q, exact, cell_k, top, wl,
                          uniform, w0, step, nearest, mode, clamp, m, w, incident, key,
                          out):  # pragma: no cover - compiled
    """:func:`tableset_directions` into a float32 ``out``: the angle in double, the half
    angle's sine and cosine, the azimuth and the rotation in float32."""
    n = out.shape[0]
    nc = (n + CHUNK - 1) // CHUNK
    valid = np.ones(nc, np.bool_)
    for c in prange(nc):
        u = np.empty((2, BLOCK))
        theta = np.empty(BLOCK)
        omc = np.empty(BLOCK, np.float32)
        sn = np.empty(BLOCK, np.float32)
        vec = np.empty((4, BLOCK), np.float32)
        scratch = np.empty((3, BLOCK), np.uint64)
        weight = np.empty(BLOCK)
        a = c * CHUNK
        for b0 in range(a, min(n, a + CHUNK), BLOCK):
            mm = min(BLOCK, n - b0)
            _fill_uniforms(key, b0, u, mm, 2)
            if not _tableset_angles(kind, real, head, grid, index, cell_j, cell_q, exact, cell_k,
                                    top, wl, uniform, w0, step, nearest, mode, clamp, m, w, b0,
                                    u[0], theta, mm, scratch, weight):
                valid[c] = False
            for i in range(mm):
                t, cc = half_angle_sin_cos32(theta[i])
                omc[i] = _F2 * t * t
                sn[i] = _F2 * t * cc
            _direction_block32(incident, b0, u, mm, omc, sn, vec, out)
    return valid.all()


def drop_stale_cache(folder=None) -> bool:
    """Drop this module's numba cache when the families' steps it calls have changed.

    :func:`sample_scatter` compiles in the steps of :mod:`phasedb.phase.family_kernels`,
    and numba keys a cached function on its own file only
    (:func:`phasedb.phase.numba_cache.drop_stale_numba_cache`). Returns True if the cache was
    dropped. ``folder`` (default: where numba caches this module) is for tests.
    """
    from . import family_kernels
    from .numba_cache import drop_stale_numba_cache

    try:
        cache = sample_scatter._cache._cache_path if folder is None else folder
    except AttributeError:  # another numba: numba decides
        return False
    return drop_stale_numba_cache(__file__, cache, [family_kernels.__file__],
                                  "phasedb-core-families.sha256")


drop_stale_cache()
