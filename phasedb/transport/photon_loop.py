"""The compiled photon loop: MCML 1.2.2's physics, one batch of photon packets at a time.

Every step follows MCML 1.2.2 (``mcmlgo.c``; Wang, Jacques and Zheng 1995), named at its
place below; the only departures are stated where they are made:

- random numbers: one xoshiro256+ stream per batch (Blackman and Vigna 2018), seeded from
  ``numpy.random.SeedSequence(seed).spawn``, instead of MCML's single global ``ran3``
  (float, 1e-9 resolution, seeded from the clock), so that results do not depend on how
  batches are spread over threads or machines;
- scattering samples the layer's phase function through the compiled core
  (:func:`phasedb.phase.kernels.sample_scatter`, accurate to the last place for any g)
  instead of MCML's textbook HG inversion ``SpinTheta``, and turns the direction with
  :func:`phasedb.phase.kernels.rotate_cs` (azimuth by ``azimuth_cos_sin``) instead of
  MCML's ``Spin``;
- a packet that reaches a boundary is put exactly on the boundary plane (MCML adds
  ``s * uz`` and may land an ulp outside its layer);
- the absorbed part ``w mu_a / mu_t`` is capped at ``w`` (for a pure absorber it rounds an
  ulp above it in MCML's arithmetic, leaving a negative weight);
- the unscattered light and the weight Russian roulette creates and destroys are tallied
  on their own, so that the energy balance closes to rounding in every run.

A batch's tallies are one float64 row laid out by the tally registry
(:mod:`phasedb.transport.tallies`; the loop writes at the offsets it is given); the caller
sums rows in batch order, so the result does not depend on the number of threads, processes
or workers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..phase.kernels import azimuth_cos_sin, draws_lobe, rotate_cs, sample_scatter
from .tallies import TALLY_ID, tally_layout

__all__ = [
    "WEIGHT_THRESHOLD",
    "ROULETTE_CHANCE",
    "fresnel",
    "tally_layout",
    "grid_array",
    "trace_serial",
    "trace_parallel",
]

#: MCML's ``WEIGHT`` (mcml.h): packets lighter than this play Russian roulette.
WEIGHT_THRESHOLD = 1e-4
#: MCML's ``CHANCE``: a packet survives roulette with this probability, its weight / CHANCE.
ROULETTE_CHANCE = 0.1
#: MCML's ``COSZERO``: |cos| above this is normal incidence in Fresnel.
COSZERO = 1.0 - 1.0e-12
#: MCML's ``COS90D``: cos below this is grazing, reflected entirely.
COS90D = 1.0e-6

# Tally indices into the layout's offsets (phasedb.transport.tallies is the one table).
_SPECULAR = TALLY_ID["specular"]
_DIFFUSE_R = TALLY_ID["diffuse_r"]
_UNSCATTERED_R = TALLY_ID["unscattered_r"]
_TOTAL_T = TALLY_ID["total_t"]
_UNSCATTERED_T = TALLY_ID["unscattered_t"]
_ROULETTE_GAIN = TALLY_ID["roulette_gain"]
_ROULETTE_LOSS = TALLY_ID["roulette_loss"]
_LOST = TALLY_ID["lost"]
_ABSORBED = TALLY_ID["absorbed_by_layer"]
_R_ANGLE = TALLY_ID["r_angle"]
_T_ANGLE = TALLY_ID["t_angle"]
_R_RADIAL = TALLY_ID["r_radial"]
_T_RADIAL = TALLY_ID["t_radial"]
_A_RZ = TALLY_ID["a_rz"]
_RD_RA = TALLY_ID["rd_ra"]
_TT_RA = TALLY_ID["tt_ra"]

# Columns of the per-layer float table the kernel reads.
_Z0, _Z1, _MUA, _MUT, _CC_UP, _CC_DN = range(6)

_TO_UNIT = 2.0 ** -53  # 53 random bits to a double


def grid_array(grid) -> np.ndarray:
    """MCML's grid as the kernel reads it: ``(dz, dr, da, nz, nr, na)`` (mm, rad); zeros
    without a grid (its tallies then take no room and are never scored)."""
    if grid is None:
        return np.zeros(6)
    return np.array([grid.dz_mm, grid.dr_mm, grid.da_rad, grid.nz, grid.nr, grid.na], dtype=float)


@njit(cache=True, nogil=True)
def _grid_bin(value, step, n):
    """MCML's bin of ``value`` >= 0: ``int(value / step)``, the overflow in bin ``n - 1``."""
    q = value / step
    return n - 1 if q > n - 1 else int(q)


@njit(cache=True, nogil=True)
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True, nogil=True)
def _next(s0, s1, s2, s3):
    """xoshiro256+: the top 53 bits of ``s0 + s3`` and the advanced state."""
    result = (s0 + s3) >> np.uint64(11)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return result, s0, s1, s2, s3


@njit(cache=True, nogil=True)
def fresnel(n1, n2, ca1):
    """MCML's ``RFresnel``: unpolarised Fresnel reflectance and the transmitted cosine.

    Parameters
    ----------
    n1, n2 : float
        Refractive indices of the incident and the transmitting medium.
    ca1 : float
        Cosine of the angle of incidence, in [0, 1].

    Returns
    -------
    r : float
        Reflectance, the mean of the s and p reflectances (1 beyond the critical angle).
    ca2 : float
        Cosine of the angle of refraction (0 under total internal reflection).
    """
    if n1 == n2:  # matched boundary
        return 0.0, ca1
    if ca1 > COSZERO:  # normal incidence
        r = (n2 - n1) / (n2 + n1)
        return r * r, ca1
    if ca1 < COS90D:  # very slant
        return 1.0, 0.0
    sa1 = math.sqrt(1.0 - ca1 * ca1)
    sa2 = n1 * sa1 / n2
    if sa2 >= 1.0:  # total internal reflection
        return 1.0, 0.0
    ca2 = math.sqrt(1.0 - sa2 * sa2)
    cap = ca1 * ca2 - sa1 * sa2  # cos(a1 + a2)
    cam = ca1 * ca2 + sa1 * sa2  # cos(a1 - a2)
    sap = sa1 * ca2 + ca1 * sa2  # sin(a1 + a2)
    sam = sa1 * ca2 - ca1 * sa2  # sin(a1 - a2)
    # MCML's arrangement of (sin^2(a1-a2)/sin^2(a1+a2) + tan^2(a1-a2)/tan^2(a1+a2)) / 2
    return 0.5 * sam * sam * (cam * cam + cap * cap) / (sap * sap * cam * cam), ca2


@njit(cache=True, nogil=True)
def _angle_bin(alpha, edges, uniform_width):
    """Bin of exit angle ``alpha`` (rad): MCML's ``int(alpha / da)`` clamped, or a search."""
    na = edges.size - 1
    if uniform_width > 0.0:
        ia = int(alpha / uniform_width)
        return na - 1 if ia > na - 1 else ia
    if alpha < edges[0] or alpha > edges[na]:
        return -1  # outside the explicit edges: in the totals only
    lo, hi = 0, na
    while hi - lo > 1:  # edges[lo] <= alpha < edges[hi]
        mid = (lo + hi) >> 1
        if alpha >= edges[mid]:
            lo = mid
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def _trace_batch(n_photons, state, lay, n_media, launch, kind, real, ro, index, io,
                 edges, uniform_width, radial_width, grid, off, out):
    """Trace ``n_photons`` packets with the xoshiro state ``state`` (4 uint64), add to ``out``.

    ``lay`` is (L, 6): z0, z1, mu_a, mu_t, cos_crit_up, cos_crit_down per layer (mm, 1/mm);
    ``n_media`` (L + 2,) the indices above, of each layer, below; ``launch`` = (weight,
    layer, z, ux, uz, specular) after the entry boundary; ``edges`` the exit-angle edges
    (rad); ``uniform_width`` MCML's ``da`` for uniform bins, 0 for explicit edges;
    ``radial_width`` the ring width (mm; unused without a radial tally); ``grid`` MCML's
    grid (:func:`grid_array`); ``off`` the tally offsets of ``out``
    (:attr:`phasedb.transport.tallies.Layout.offsets`).
    """
    n_layers = lay.shape[0]
    na = edges.size - 1
    nr = off[_R_RADIAL + 1] - off[_R_RADIAL]
    a0 = off[_ABSORBED]
    ra0 = off[_R_ANGLE]
    ta0 = off[_T_ANGLE]
    rr0 = off[_R_RADIAL]
    tr0 = off[_T_RADIAL]
    # MCML's grid; gnz = 0 (no grid) scores none of its tallies.
    gdz, gdr, gda = grid[0], grid[1], grid[2]
    gnz, gnr, gna = int(grid[3]), int(grid[4]), int(grid[5])
    arz0 = off[_A_RZ]
    rdra0 = off[_RD_RA]
    ttra0 = off[_TT_RA]
    # the scalars' places, read once (the loop's stores to out cannot move them)
    o_spec, o_lost, o_tt, o_ut = off[_SPECULAR], off[_LOST], off[_TOTAL_T], off[_UNSCATTERED_T]
    o_rd, o_ur = off[_DIFFUSE_R], off[_UNSCATTERED_R]
    o_gain, o_loss = off[_ROULETTE_GAIN], off[_ROULETTE_LOSS]
    s0, s1, s2, s3 = state[0], state[1], state[2], state[3]
    w_launch, l_launch, z_launch = launch[0], int(launch[1]), launch[2]
    ux_launch, uz_launch, specular = launch[3], launch[4], launch[5]
    one = np.uint64(1)
    zero = np.uint64(0)
    for _ in range(n_photons):
        # MCML LaunchPhoton: weight 1 - Rsp, at the origin, heading down (normal incidence).
        out[o_spec] += specular
        w = w_launch
        if w <= 0.0:
            continue
        l = l_launch
        x = 0.0
        y = 0.0
        z = z_launch
        ux = ux_launch
        uy = 0.0
        uz = uz_launch
        tau = 0.0  # MCML's sleft: optical depth left of the current free path
        scattered = False
        while True:
            mut = lay[l, _MUT]
            if uz > 0.0:
                db = (lay[l, _Z1] - z) / uz
            elif uz < 0.0:
                db = (lay[l, _Z0] - z) / uz
            else:
                db = math.inf
            if mut == 0.0:
                # MCML HopInGlass: boundary to boundary; a horizontal packet never returns.
                if uz == 0.0:
                    out[o_lost] += w
                    break
                hit = True
                s = db
            else:
                # MCML StepSizeInTissue: a new free path s = -ln(xi) / mu_t when none is
                # left, xi in (0, 1] (MCML redraws xi = 0); otherwise the leftover depth.
                if tau == 0.0:
                    u, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                    tau = -math.log((u + one) * _TO_UNIT)
                s = tau / mut
                tau = 0.0
                # MCML HitBoundary: the step is cut at the boundary and the remaining
                # optical depth carried into the next medium.
                hit = uz != 0.0 and s > db
                if hit:
                    tau = (s - db) * mut
                    s = db
            if hit:
                x += s * ux
                y += s * uy
                if uz > 0.0:
                    z = lay[l, _Z1]
                    ni = n_media[l + 1]
                    nt = n_media[l + 2]
                    ca = uz
                    crit = lay[l, _CC_DN]
                else:
                    z = lay[l, _Z0]
                    ni = n_media[l + 1]
                    nt = n_media[l]
                    ca = -uz
                    crit = lay[l, _CC_UP]
                # MCML CrossUpOrNot / CrossDnOrNot: total internal reflection at or beyond
                # the critical cosine, else Fresnel; a uniform number against r decides
                # (MCML's statistical reflection, PARTIALREFLECTION = 0).
                if ca <= crit:
                    r = 1.0
                    ca2 = 0.0
                else:
                    r, ca2 = fresnel(ni, nt, ca)
                u, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                if (u + one) * _TO_UNIT > r:  # in (0, 1]: r = 0 always crosses, r = 1 never
                    down = uz > 0.0
                    if (down and l == n_layers - 1) or ((not down) and l == 0):
                        # MCML RecordR / RecordT: the whole packet leaves the stack.
                        alpha = math.acos(ca2)
                        # Through the bottom: total transmittance, its angle bins and the
                        # unscattered beam; through the top, the same for reflectance.
                        o_all, o_angle, o_unscattered = ((o_tt, ta0, o_ut) if down
                                                         else (o_rd, ra0, o_ur))
                        out[o_all] += w
                        if scattered:
                            ia = _angle_bin(alpha, edges, uniform_width)
                            if ia >= 0:
                                out[o_angle + ia] += w
                        else:
                            out[o_unscattered] += w
                        if nr > 0 or gnz > 0:
                            rho = math.sqrt(x * x + y * y)
                            if nr > 0:
                                # compared as a float first: int() of an overflowed radius
                                # (a long grazing path) would wrap to a negative index
                                rr = rho / radial_width
                                if rr < nr:
                                    out[(tr0 if down else rr0) + int(rr)] += w
                            if gnz > 0:
                                # MCML RecordR / RecordT: every leaving packet, the
                                # unscattered beam included; overflow in the last bins.
                                ir = _grid_bin(rho, gdr, gnr)
                                ia = _grid_bin(alpha, gda, gna)
                                out[(ttra0 if down else rdra0) + ir * gna + ia] += w
                        break
                    ratio = ni / nt  # Snell: the tangential components scale by ni / nt
                    ux *= ratio
                    uy *= ratio
                    if down:
                        l += 1
                        uz = ca2
                    else:
                        l -= 1
                        uz = -ca2
                else:
                    uz = -uz  # reflected
            else:
                # MCML Hop, Drop, Spin: move, deposit w mu_a / mu_t, scatter.
                x += s * ux
                y += s * uy
                z += s * uz
                dw = w * lay[l, _MUA] / mut
                if dw > w:  # mu_a = mu_t: w mu_a / mu_t may round an ulp above w
                    dw = w
                w -= dw
                out[a0 + l] += dw
                if gnz > 0:  # MCML Drop: A_rz[ir][iz], overflow in the last bins
                    ir = _grid_bin(math.sqrt(x * x + y * y), gdr, gnr)
                    iz = _grid_bin(z, gdz, gnz)
                    out[arz0 + ir * gnz + iz] += dw
                u1, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                k = kind[l]
                u2 = zero
                if draws_lobe(k):  # only the mixtures read the lobe's uniform
                    u2, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                u3, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                omc, sint = sample_scatter(
                    k, real[ro[l]:ro[l + 1]], index[io[l]:io[l + 1]],
                    u1 * _TO_UNIT, u2 * _TO_UNIT,
                )
                # MCML's psi = 2 pi xi, its cosine and sine by the core's fdlibm kernels
                cos_phi, sin_phi = azimuth_cos_sin(u3 * _TO_UNIT)
                ux, uy, uz = rotate_cs(ux, uy, uz, omc, sint, cos_phi, sin_phi)
                scattered = True
            # MCML Roulette, after every step: below WEIGHT survive with CHANCE, w / CHANCE.
            if w < WEIGHT_THRESHOLD:
                if w == 0.0:
                    break
                u, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
                if u * _TO_UNIT < ROULETTE_CHANCE:
                    grown = w / ROULETTE_CHANCE
                    out[o_gain] += grown - w
                    w = grown
                else:
                    out[o_loss] += w
                    break
    state[0], state[1], state[2], state[3] = s0, s1, s2, s3


@njit(cache=True, nogil=True)
def trace_serial(counts, states, lay, n_media, launch, kind, real, ro, index, io,
                 edges, uniform_width, radial_width, grid, off, out):
    """Trace batch ``b`` (``counts[b]`` packets, stream ``states[b]``) into row ``out[b]``."""
    for b in range(counts.size):
        _trace_batch(counts[b], states[b], lay, n_media, launch, kind, real, ro, index, io,
                     edges, uniform_width, radial_width, grid, off, out[b])


@njit(cache=True, nogil=True, parallel=True)
def trace_parallel(counts, states, lay, n_media, launch, kind, real, ro, index, io,
                   edges, uniform_width, radial_width, grid, off, out):
    """:func:`trace_serial` with the batches spread over numba's threads (same bits)."""
    for b in prange(counts.size):
        _trace_batch(counts[b], states[b], lay, n_media, launch, kind, real, ro, index, io,
                     edges, uniform_width, radial_width, grid, off, out[b])


def drop_stale_cache(folder=None) -> bool:
    """Drop this module's numba cache when a file it compiles in has changed.

    numba's ``cache=True`` keys a compiled function on its own source file only; the photon
    loop inlines the core's steps (:mod:`phasedb.phase.kernels`, reading the layout of
    :mod:`phasedb.phase.packing`, with the families' steps of
    :mod:`phasedb.phase.family_kernels`) and the tallies, so after a change there alone the
    cached loop would keep the old steps. The fingerprint of every file it compiles in
    (:func:`phasedb.phase.numba_cache.compiled_in_sources`) is kept beside the cache; when it
    differs the cached loop is deleted and numba compiles it afresh. Returns True if it was
    dropped. Runs at import; a cache folder that cannot be written is left to numba.
    ``folder`` (default: where numba caches this module) is for tests.
    """
    import sys

    from ..phase.numba_cache import drop_stale_module_cache

    return drop_stale_module_cache(sys.modules[__name__], folder)


drop_stale_cache()
