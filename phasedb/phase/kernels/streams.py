"""Counter-based uniform streams (SplitMix64), and the chunk and block sizes of the batches.

Part of the compiled core (:mod:`phasedb.phase.kernels`); the comment below says why the
results do not depend on the number of threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..packing import LOBE_KINDS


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
def fill_uniforms(key, first, u, m, per_sample):  # pragma: no cover - compiled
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
            fill_uniforms(key, b0, u, m, per_sample)
            out[:, b0:b0 + m] = u[:, :m]


def uniforms_per_sample(kind: int) -> int:
    """Uniforms each sample draws, in order: angle, azimuth (and lobe for the mixtures,
    :data:`phasedb.phase.packing.LOBE_KINDS`)."""
    return 3 if kind in LOBE_KINDS else 2

