"""The polar step: ``(1 - cos theta, sin theta)`` or theta for any packed phase function.

:func:`sample_scatter` dispatches on the packed kind (HG, two-term HG, the analytic families
of :mod:`phasedb.phase.family_kernels`, isotropic, the three table kinds); the table
read-outs here take offsets into flat arrays so that a table set's tables share one. Part
of the compiled core (:mod:`phasedb.phase.kernels`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..family_kernels import family_scatter, family_theta
from ..packing import (
    FIRST_FAMILY_KIND,
    KIND_FLAGS,
    KIND_HG,
    KIND_ISOTROPIC,
    KIND_TABLE_MU,
    KIND_TABLE_STEP,
    KIND_TWO_TERM_HG,
)
from .sincos import half_angle_sin_cos

_TINY = float(np.finfo(np.float64).tiny)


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
U1 = np.uint64(1)
U2 = np.uint64(2)
U3 = np.uint64(3)
U4 = np.uint64(4)


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def _interval_at(real, ro, index, io, q):  # pragma: no cover - compiled
    """The interval ``j`` of a continuous table holding ``q`` (``q_j <= q < q_(j+1)``)."""
    uio = np.uint64(io)
    T = index[uio]
    G = index[uio + U1]
    if G == 0:
        return np.uint64(q * T)
    j = np.uint64(index[uio + U2 + np.uint64(q * G)])
    nxt = np.uint64(ro) + U4
    while q >= real[nxt + U3 * j]:  # q_(j+1); a step or two (Chen-Asau guide)
        j += U1
    return j


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def table_value_at(real, ro, index, io, q):  # pragma: no cover - compiled
    """The read-out ``n[j] + (q - q_j) s[j]`` (angle or ``1 - cos``) of the table at (ro, io)."""
    j = _interval_at(real, ro, index, io, q)
    k = np.uint64(ro) + U1 + U3 * j  # the interval's (q_j, n_j, s_j)
    return real[k + U1] + (q - real[k]) * real[k + U2]


@njit(cache=True, error_model="numpy", nogil=True, boundscheck=False, _nrt=False)
def table_theta_at(kind, real, ro, index, io, q):  # pragma: no cover - compiled
    """Polar angle (radians) at ``q`` in [0, 1] of the table at offsets (ro, io)."""
    uro = np.uint64(ro)
    if kind == KIND_TABLE_STEP:
        return real[uro + U1 + np.uint64(q * index[np.uint64(io)])]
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
    # the analytic families (phasedb.phase.family_kernels dispatches them); a family that
    # draws a lobe is HG with a second shape, real = [beta, g, ...]: the shape if xi_lobe < beta
    if kind >= FIRST_FAMILY_KIND:
        if KIND_FLAGS[kind] and xi_lobe >= real[0]:
            return _hg_scatter(real[1], q)
        return family_scatter(kind, real, q)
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
    if kind >= FIRST_FAMILY_KIND:
        theta = family_theta(kind, real, xi_angle)
        if theta >= 0.0:
            return theta
    if kind == KIND_ISOTROPIC or kind >= FIRST_FAMILY_KIND:
        v, s = sample_scatter(kind, real, index, xi_angle, xi_lobe)
        return math.atan2(s, 1.0 - v)
    return table_theta(kind, real, index, xi_angle)


@njit(cache=True, error_model="numpy", nogil=True)
def draws_lobe(kind):  # pragma: no cover - compiled
    """Whether a sample of ``kind`` draws the lobe's uniform (read from
    :data:`phasedb.phase.packing.KIND_FLAGS`, compiled in; tests/test_families.py checks it
    against :data:`~phasedb.phase.packing.LOBE_KINDS`)."""
    return KIND_FLAGS[kind] != 0
