r"""The one compiled (numba) sampling core: each step a small jitted function, one job a module.

Every caller that turns uniforms into scattering directions -- the Henyey-Greenstein
classes, the look-up tables, the table sets and the slab Monte Carlo -- runs the same
steps, compiled on first use and cached on disk (``cache=True``); importing phasedb imports
no numba and compiles nothing (:mod:`phasedb.phase.compiled` loads this package lazily and
reaches every step through this one namespace).

Modules
-------
:mod:`~phasedb.phase.kernels.sincos`
    fdlibm's sine and cosine polynomials after an exact reduction (within 1 ulp).
:mod:`~phasedb.phase.kernels.polar`
    The polar step of any packed phase function (:func:`sample_scatter`,
    :func:`polar_angle`) and the table read-outs.
:mod:`~phasedb.phase.kernels.rotation`
    The direction step (:func:`rotate`, :func:`rotate_cs`).
:mod:`~phasedb.phase.kernels.streams`
    The counter-based uniform streams and the batches' chunk and block sizes.
:mod:`~phasedb.phase.kernels.batch`
    Batches in float64: :func:`directions_fused` (uniforms drawn in the kernel),
    :func:`directions_from_uniforms` (given uniforms), :func:`theta_inplace`.
:mod:`~phasedb.phase.kernels.float32`
    The single-precision pipeline (:func:`directions_fused32`).
:mod:`~phasedb.phase.kernels.tableset`
    Per-photon material and wavelength: :func:`tableset_theta`, :func:`tableset_sample`,
    :func:`tableset_directions`, :func:`tableset_directions32`.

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
    :mod:`phasedb.foundation.geometry`.

The fused kernels run in parallel over chunks of :data:`CHUNK` samples and, within a chunk,
in vectorised stages of :data:`BLOCK`; :mod:`~phasedb.phase.kernels.streams` says why their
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

numba's disk cache keys a compiled function on its own file only, while the modules here
compile in each other's functions (and the families' steps, and the packed layout's
constants): :func:`drop_stale_cache` drops a module's cache whenever a file it compiles in
has changed (:func:`phasedb.phase.numba_cache.drop_stale_module_cache`).
"""

from __future__ import annotations

from ..packing import (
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
from . import batch, float32, polar, rotation, sincos, streams, tableset
from .batch import directions_from_uniforms, directions_fused, theta_inplace
from .float32 import (FLOAT32_DIRECTION_ERROR, azimuth_cos_sin32, directions_fused32,
                      half_angle_sin_cos32, rotate_cs32)
from .polar import (draws_lobe, hg_half_angle, hg_theta, polar_angle, sample_scatter,
                    table_theta, table_theta_at, table_value, table_value_at)
from .rotation import rotate, rotate_cs
from .sincos import TWO_PI, azimuth, azimuth_cos_sin, half_angle_sin_cos
from .streams import BLOCK, CHUNK, stream_uniforms, stream_uniforms_into, uniforms_per_sample
from .tableset import (tableset_directions, tableset_directions32, tableset_sample,
                       tableset_theta, wavelength_bracket)

__all__ = [  # the whole core, one namespace (phasedb.phase.compiled.compiled_core)
    "KIND_FF", "KIND_GK", "KIND_HG", "KIND_IHG", "KIND_ISOTROPIC", "KIND_MHG",
    "KIND_TABLE_MU", "KIND_TABLE_STEP", "KIND_TABLE_THETA", "KIND_TWO_TERM_HG",
    "LOBE_KINDS", "PackedPhase", "pack_phase", "directions_from_uniforms",
    "directions_fused", "theta_inplace", "FLOAT32_DIRECTION_ERROR", "azimuth_cos_sin32",
    "directions_fused32", "half_angle_sin_cos32", "rotate_cs32", "draws_lobe",
    "hg_half_angle", "hg_theta", "polar_angle", "sample_scatter", "table_theta",
    "table_theta_at", "table_value", "table_value_at", "rotate", "rotate_cs", "TWO_PI",
    "azimuth", "azimuth_cos_sin", "half_angle_sin_cos", "BLOCK", "CHUNK", "stream_uniforms",
    "stream_uniforms_into", "uniforms_per_sample", "tableset_directions",
    "tableset_directions32", "tableset_sample", "tableset_theta", "wavelength_bracket",
]

#: The modules holding the core's compiled functions, callees first.
MODULES = (sincos, polar, rotation, streams, batch, float32, tableset)


def drop_stale_cache(folder=None) -> dict:
    """Drop each core module's numba cache when a file it compiles in has changed.

    numba keys a cached function on its own file only, while :func:`sample_scatter`
    compiles in the families' steps (:mod:`phasedb.phase.family_kernels`), the batches
    compile in the polar step, and so on
    (:func:`phasedb.phase.numba_cache.compiled_in_sources` lists each module's files).
    Runs at import. Returns ``{module stem: dropped}``; ``folder`` (default: where numba
    caches each module) is for tests.
    """
    from ..numba_cache import drop_stale_module_cache

    return {m.__name__.rsplit(".", 1)[1]: drop_stale_module_cache(m, folder) for m in MODULES}


drop_stale_cache()
