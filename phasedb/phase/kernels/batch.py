"""Batch drivers in float64: uniforms, polar step, azimuth and rotation in one pass.

:func:`directions_fused` draws its uniforms in the kernel, :func:`directions_from_uniforms`
takes them, :func:`theta_inplace` turns probabilities into angles. Each runs in parallel
over chunks of :data:`~phasedb.phase.kernels.streams.CHUNK` samples and, within a chunk, in
branch-free stages of :data:`~phasedb.phase.kernels.streams.BLOCK` that LLVM vectorises.
Part of the compiled core (:mod:`phasedb.phase.kernels`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..packing import (
    FIRST_FAMILY_KIND,
    KIND_HG,
    KIND_TABLE_MU,
    KIND_TABLE_STEP,
    KIND_TABLE_THETA,
    KIND_TWO_TERM_HG,
)
from .polar import (U1, U2, U3, U4, draws_lobe, polar_angle, sample_scatter, table_theta,
                    table_value)
from .rotation import rotate_cs
from .sincos import azimuth_cos_sin, half_angle_sin_cos
from .streams import BLOCK, CHUNK, fill_uniforms


@njit(cache=True, error_model="numpy", inline="always")
def _hg_block_step(g, q):  # pragma: no cover - compiled
    """:func:`phasedb.phase.kernels.polar._hg_scatter` without branches (selects), for vector loops.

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
def polar_block(kind, real, index, u, m, omc, sn):  # pragma: no cover - compiled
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
    elif kind >= FIRST_FAMILY_KIND:  # the analytic families: their steps sample by sample
        xl = u[2] if u.shape[0] > 2 else u[0]
        for i in range(m):
            omc[i], sn[i] = sample_scatter(kind, real, index, xa[i], xl[i])
    else:  # isotropic (the arithmetic of sample_scatter, vectorised)
        for i in range(m):
            q = xa[i]
            omc[i] = 2.0 * q
            sn[i] = 2.0 * math.sqrt(q * (1.0 - q))


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def load_rows(rows, start, m, vx, vy, vz):  # pragma: no cover - compiled
    """Rows ``start .. start + m - 1`` of the (n, 3) array ``rows`` into the component
    buffers (converted to their dtype). Unsigned indices: no negative-index wrap-around
    checks."""
    for i in range(m):
        k = np.uint64(start + i)
        vx[i], vy[i], vz[i] = rows[k, 0], rows[k, 1], rows[k, 2]


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def store_rows(vx, vy, vz, start, m, out):  # pragma: no cover - compiled
    """The component buffers into rows ``start .. start + m - 1`` of the (n, 3) ``out``,
    through its flat view: LLVM then vectorises the stride-3 stores (three times faster)."""
    flat = out.reshape(out.size)
    for i in range(m):
        k = np.uint64(3 * (start + i))
        flat[k] = vx[i]
        flat[k + U1] = vy[i]
        flat[k + U2] = vz[i]


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False)
def direction_block(incident, start, u, m, omc, sn, vec, out):  # pragma: no cover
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
        load_rows(incident, start, m, vx, vy, vz)
        for i in range(m):
            cp, sp = azimuth_cos_sin(xp[i])
            vx[i], vy[i], vz[i] = rotate_cs(vx[i], vy[i], vz[i], omc[i], sn[i], cp, sp)
    store_rows(vx, vy, vz, start, m, out)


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
        The stream key (:mod:`phasedb.phase.kernels.streams`).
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
            fill_uniforms(key, b0, u, m, per_sample)
            polar_block(kind, real, index, u, m, omc, sn)
            direction_block(incident, b0, u, m, omc, sn, vec, out)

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
            polar_block(kind, real, index, u, m, omc, sn)
            direction_block(incident, b0, u, m, omc, sn, vec, out)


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
            q[i] = real[U1 + np.uint64(q[i] * T)]
    elif kind == KIND_TABLE_THETA and index[1] == 0:
        T = index[0]
        top = real[0]
        for i in range(n):
            x = q[i]
            k = U1 + U3 * np.uint64(x * T)
            q[i] = min(real[k + U1] + (x - real[k]) * real[k + U2], top)
    elif kind == KIND_TABLE_THETA:
        T = index[0]
        G = index[1]
        top = real[0]
        for i in range(n):
            x = q[i]
            j = np.uint64(index[U2 + np.uint64(x * G)])
            while x >= real[U4 + U3 * j]:
                j += U1
            k = U1 + U3 * j
            q[i] = min(real[k + U1] + (x - real[k]) * real[k + U2], top)
    else:
        for i in range(n):
            q[i] = polar_angle(kind, real, index, q[i], 0.0)
