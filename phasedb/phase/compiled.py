"""Where the samplers find the compiled core, and when they use it (no numba imported here).

The compiled core (:mod:`phasedb.phase.kernels`) is imported on first use, so ``import
phasedb`` loads no numba and compiles nothing; calls below :data:`COMPILED_MIN_SAMPLES` stay
in numpy. :func:`numpy_only` turns the core off (benchmarks, tests); so does the
environment variable ``PHASEDB_NO_NUMBA=1``.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np

from .packing import stream_key

__all__ = ["COMPILED_MIN_SAMPLES", "compiled_core", "compiled_if_ready", "numpy_only",
           "compiled_directions"]

#: Below this many samples the samplers stay in numpy: the compiled core's first load and
#: its thread start-up would cost more than they save (and small calls keep today's speed).
COMPILED_MIN_SAMPLES = 1 << 15

_COMPILED: dict = {}


def compiled_core():
    """The compiled core (:mod:`phasedb.phase.kernels`), or None without numba or with
    ``PHASEDB_NO_NUMBA=1``; imported on first use, so ``import phasedb`` loads no numba."""
    if "core" not in _COMPILED:
        mod = None
        if os.environ.get("PHASEDB_NO_NUMBA", "") in ("", "0"):
            try:
                from . import kernels as mod
            except ImportError:  # numba missing or broken on this platform: numpy path
                mod = None
        _COMPILED["core"] = mod
    return _COMPILED["core"]


@contextlib.contextmanager
def numpy_only():
    """Within this block every sampler runs with numpy alone (for benchmarks and tests)."""
    saved = dict(_COMPILED)
    _COMPILED["core"] = None
    try:
        yield
    finally:
        _COMPILED.clear()
        _COMPILED.update(saved)


def compiled_if_ready(name: str):
    """The core's function ``name`` if the core is loaded and that function already
    compiled (by an earlier large call), else None: small calls use it then, as it costs
    them neither a compilation nor the core's first load."""
    core = _COMPILED.get("core")
    if core is None:
        return None
    fn = getattr(core, name, None)
    return fn if fn is not None and fn.signatures else None


def compiled_directions(core, packed, n: np.ndarray, batch: tuple, rng, dtype,
                        out=None) -> np.ndarray:
    """Directions from the compiled core in one pass: uniforms, polar step, azimuth, vector.

    The uniforms come from the core's counter-based stream keyed by one draw from ``rng``
    (:func:`phasedb.phase.packing.stream_key`), so the result depends on the seed only, not
    on the number of threads. ``n`` are unit incident directions (from :func:`unit_vectors`).

    Parameters
    ----------
    core : module
        :mod:`phasedb.phase.kernels` (from :func:`phasedb.phase.compiled.compiled_core`).
    packed : PackedPhase
    n : ndarray, shape (3,) or batch + (3,)
    batch : tuple
    rng : numpy.random.Generator
    dtype : float64 or float32
        float32: the core's single-precision pipeline (:func:`phasedb.phase.kernels.
        directions_fused32`), each component within ``FLOAT32_DIRECTION_ERROR`` (16
        float32 ulps of 1, 9.5e-7) of the float64 direction of the same uniforms;
        deviations from ``n`` below about 6e-8 rad are lost to float32 itself.
    out : ndarray, shape batch + (3,), optional
        A checked buffer (:func:`phasedb.foundation.geometry.direction_output`) of ``dtype`` to write.

    Returns
    -------
    ndarray, shape batch + (3,)
    """
    count = int(np.prod(batch))
    if n.ndim == 1:
        inc = n.reshape(1, 3)
    else:
        inc = np.ascontiguousarray(np.broadcast_to(n, batch + (3,))).reshape(count, 3)
    flat = np.empty((count, 3), dtype=dtype) if out is None else out.reshape(count, 3)
    fused = core.directions_fused32 if flat.dtype == np.float32 else core.directions_fused
    fused(packed.kind, packed.real, packed.index, inc, stream_key(rng), flat)
    return flat.reshape(batch + (3,)) if out is None else out

