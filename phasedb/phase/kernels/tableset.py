"""Table-set drivers: per-photon material and wavelength.

Part of the compiled core (:mod:`phasedb.phase.kernels`); :mod:`phasedb.scene.tableset`
calls them.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..packing import KIND_TABLE_THETA
from .batch import direction_block as _direction_block
from .float32 import F2 as _F2
from .float32 import direction_block32 as _direction_block32
from .float32 import half_angle_sin_cos32
from .polar import U1 as _U1
from .polar import U2 as _U2
from .polar import U3 as _U3
from .polar import U4 as _U4
from .polar import table_theta_at
from .sincos import half_angle_sin_cos
from .streams import BLOCK, CHUNK
from .streams import fill_uniforms as _fill_uniforms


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
