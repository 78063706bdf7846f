"""The float32 pipeline: single precision after the polar step's factors.

:func:`directions_fused32` gives float32 directions within :data:`FLOAT32_DIRECTION_ERROR`
of the float64 directions of the same uniforms. Part of the compiled core
(:mod:`phasedb.phase.kernels`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..packing import KIND_HG, KIND_TABLE_STEP, KIND_TABLE_THETA, KIND_TWO_TERM_HG
from .batch import load_rows, polar_block, store_rows
from .polar import draws_lobe, table_theta
from .sincos import PIO2_1, PIO2_2, PIO2_2T
from .streams import BLOCK, CHUNK, fill_uniforms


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
F2 = np.float32(2.0)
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
    sign_c = -_F1 if (quadrant == _F1) | (quadrant == F2) else _F1
    sign_s = -_F1 if quadrant >= F2 else _F1
    return sign_c * a, sign_s * b


@njit(cache=True, error_model="numpy", nogil=True)
def half_angle_sin_cos32(theta):  # pragma: no cover - compiled
    """:func:`half_angle_sin_cos` in float32 for a float64 ``theta`` in [0, pi] (the
    reduction to ``pi/2 - h`` in double, the polynomials in float32)."""
    h = 0.5 * theta
    big = h > 0.7853981633974483
    r = ((PIO2_1 - h) + PIO2_2) + PIO2_2T if big else h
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
    """:func:`phasedb.phase.kernels.batch._hg_block_step` with the quotient and the root in float32: the factors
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
    omc = min(omc, F2) if ok else _F0
    if g == -1.0:  # the backward delta: exactly reversed for every q > 0
        omc = F2 if q > 0 else _F0
    return omc, (min(sn, _F1) if ok else _F0)


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def _polar_block32(kind, real, index, u, m, theta, omc64, sn64, omc,
                   sn):  # pragma: no cover - compiled
    """:func:`polar_block` into float32 ``omc`` and ``sn``; ``theta``, ``omc64`` and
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
            omc[i] = F2 * t * t
            sn[i] = F2 * t * c
    else:  # tables in 1 - cos theta and the isotropic sphere: the double step, rounded
        polar_block(kind, real, index, u, m, omc64, sn64)
        for i in range(m):
            omc[i] = np.float32(omc64[i])
            sn[i] = np.float32(sn64[i])


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def direction_block32(incident, start, u, m, omc, sn, vec, out):  # pragma: no cover
    """:func:`direction_block` in float32 (``omc``, ``sn``, ``out`` float32; ``vec``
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
        load_rows(incident, start, m, vx, vy, vz)  # rounded to float32 as they are stored
        for i in range(m):
            cp, sp = azimuth_cos_sin32(xf[i])
            vx[i], vy[i], vz[i] = rotate_cs32(vx[i], vy[i], vz[i], omc[i], sn[i], cp, sp)
    store_rows(vx, vy, vz, start, m, out)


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
            fill_uniforms(key, b0, u, m, per_sample)
            _polar_block32(kind, real, index, u, m, theta, omc64, sn64, omc, sn)
            direction_block32(incident, b0, u, m, omc, sn, vec, out)
