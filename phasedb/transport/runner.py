"""Running a sample: batches, random streams, threads, dask, the wavelength sweep.

The photons of a run are cut into fixed-size batches (:func:`batch_counts`, a function of
the photon count alone); batch ``b`` draws from its own xoshiro256+ stream, seeded with
``SeedSequence(seed).spawn(B)[b]``; each batch fills its own tally row, and rows are summed
in batch order (:mod:`phasedb.transport.result`). Who traces which batch -- one thread,
numba's threads over the machine's cores, or dask tasks on many machines -- therefore never
changes a bit of the result.

A sweep runs every wavelength with the same streams (common random numbers): the spectrum
of a tally is smoother than its per-wavelength errors suggest, and differences between
wavelengths are more precise than the errors of the two values combined.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..foundation.cluster import dask_client
from ..foundation.errors import ParameterError
from .geometry import geometry
from .photon_loop import grid_array, trace_parallel, trace_serial
from .phases import pack_stack, resolve_phases
from .result import TransportResult
from .sample import Sample, check_photons, check_seed
from .tallies import tally_layout

__all__ = ["run", "batch_counts", "batch_states", "trace_task", "local_client",
           "DEFAULT_PHOTONS", "MAX_BATCH_PHOTONS"]

#: Photons of a run when neither the call nor the sample file says.
DEFAULT_PHOTONS = 100_000
#: Largest batch: 10 000 photons (a few milliseconds of tracing), so that a run has enough
#: batches for its standard errors and for load balance.
MAX_BATCH_PHOTONS = 10_000
#: A run of fewer photons still gets this many batches (for its standard errors).
MIN_BATCHES = 20


def batch_counts(photons: int, batch_photons: int | None = None) -> np.ndarray:
    """Photons per batch: ``batch_photons`` each (default ``min(10 000, ceil(photons /
    20))``), the last batch taking the remainder."""
    photons = check_photons(photons)
    if batch_photons is None:
        batch_photons = min(MAX_BATCH_PHOTONS, max(1, -(-photons // MIN_BATCHES)))
    else:
        batch_photons = check_photons(batch_photons, "batch_photons")
    B = -(-photons // batch_photons)
    counts = np.full(B, batch_photons, dtype=np.int64)
    counts[-1] = photons - batch_photons * (B - 1)
    return counts


def batch_states(seed: int, n_batches: int) -> np.ndarray:
    """The xoshiro256+ state of every batch, shape (B, 4) uint64, from ``SeedSequence(seed).spawn``."""
    kids = np.random.SeedSequence(check_seed(seed)).spawn(n_batches)
    states = np.stack([k.generate_state(4, np.uint64) for k in kids]) if n_batches else \
        np.zeros((0, 4), np.uint64)
    # xoshiro's one forbidden state is all zeros (probability 2**-256; checked anyway).
    states[~states.any(axis=1), 0] = 1
    return states


def _kernel_args(sample: Sample, db):
    """Everything the kernel reads for one (non-sweep) sample, and the layers' metadata."""
    dists, meta = resolve_phases(sample, db)
    ps = pack_stack(dists)
    geo = geometry(sample)
    edges = np.radians(sample.edges_deg)
    # Uniform bins are found as MCML finds them, int(alpha / da) with da = pi / (2 na);
    # explicit edges by bisection (0 says so).
    uniform = math.pi / 2 / sample.angle_bins if sample.angle_edges_deg is None else 0.0
    radial_w = sample.radial_max_mm / sample.radial_bins if sample.radial_bins else 1.0
    layout = sample_layout(sample)
    args = (geo.lay, geo.n_media, geo.launch, ps.kind, ps.real, ps.real_offset, ps.index,
            ps.index_offset, edges, uniform, radial_w, grid_array(sample.grid), layout.offsets)
    return args, meta


def sample_layout(sample: Sample):
    """The tally layout of a run of ``sample`` (:func:`phasedb.transport.tallies.tally_layout`)."""
    return tally_layout(len(sample.layers), sample.edges_deg.size - 1, sample.radial_bins,
                        sample.grid)


def trace_task(counts, states, args, width):
    """Trace a run of batches on one thread; returns their rows (B, width). A dask task."""
    out = np.zeros((counts.size, width))
    trace_serial(counts, states.copy(), *args, out)
    return out


def _check_threads(threads) -> int:
    import numba

    top = numba.config.NUMBA_NUM_THREADS
    if threads is None:
        return top
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ParameterError(f"threads must be an integer >= 1, got {threads!r}")
    if threads > top:
        raise ParameterError(
            f"threads = {threads} exceeds the {top} threads numba may use here "
            "(NUMBA_NUM_THREADS); pass at most that, or dask workers for more machines"
        )
    return int(threads)


def _bar(total, desc, enabled):
    from tqdm import tqdm

    # delay: the bar appears only on runs longer than a few seconds
    return tqdm(total=total, desc=desc, unit="photon", unit_scale=True, disable=not enabled,
                delay=3.0, leave=False, file=sys.stderr)


#: Wall time one compiled call aims at (seconds): between calls Python sees signals, so a
#: Ctrl-C or SIGTERM ends a run of any length within about this long.
CALL_SECONDS = 0.4


def _run_threads(counts, states, args, width, threads, bar):
    """Trace every batch in pieces: a compiled call traces up to ``piece`` photons of each
    of a window of batches, then returns, so that signals are seen between calls.

    A batch's stream state and tally row carry over from one piece to the next (the kernel
    writes the state back), so the pieces trace exactly the packets, draws and sums of the
    whole batch: the bits do not depend on the piece size. The piece adapts to the measured
    speed so that a call takes about :data:`CALL_SECONDS`.
    """
    import numba

    out = np.zeros((counts.size, width))
    st = states.copy()
    left = counts.copy()
    # A window of batches per call: 64 per thread, so that the threads rarely wait for
    # each other at the end of a call.
    window = threads * 64
    # The parallel kernel on one thread too: numba compiles its loop about 10 % faster than
    # the serial one (same operations, same bits; the dask tasks run the serial one).
    numba.set_num_threads(threads)
    kernel = trace_parallel
    piece = 16  # photons per batch in the first call; then from the measured speed
    lo = 0
    # One batch at a time to whichever thread is free (numba's default splits the range in
    # equal static shares, and a thread slowed by other work on the machine holds all up).
    with numba.parallel_chunksize(1):
        while lo < counts.size:
            hi = min(lo + window, counts.size)
            now = np.minimum(left[lo:hi], piece)
            t0 = time.perf_counter()
            kernel(now, st[lo:hi], *args, out[lo:hi])
            dt = time.perf_counter() - t0
            left[lo:hi] -= now
            traced = int(now.sum())
            bar.update(traced)
            while lo < counts.size and left[lo] == 0:
                lo += 1
            # aim the next call at CALL_SECONDS, growing at most 4-fold a call
            per_batch = traced / max(1, int(np.count_nonzero(now)))
            scale = CALL_SECONDS / dt if dt > 0 else 4.0
            piece = int(min(max(1.0, per_batch * min(scale, 4.0)), MAX_BATCH_PHOTONS))
    return out


def _run_dask(client, counts, states, args, width, progress):
    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    per_task = max(1, -(-counts.size // (4 * n_workers)))
    futures = [
        client.submit(trace_task, counts[lo:lo + per_task], states[lo:lo + per_task], args,
                      width, pure=False)
        for lo in range(0, counts.size, per_task)
    ]
    if progress:
        from distributed import progress as dask_progress

        with contextlib.redirect_stdout(sys.stderr):  # keep stdout for --json
            dask_progress(futures)
    parts = client.gather(futures)
    return np.concatenate(parts, axis=0)


def _warm(args, width):
    # Load the compiled kernels (from numba's disk cache) before the clock starts.
    empty = np.zeros(0, np.int64)
    trace_serial(empty, np.zeros((0, 4), np.uint64), *args, np.zeros((0, width)))
    trace_parallel(empty, np.zeros((0, 4), np.uint64), *args, np.zeros((0, width)))


def run(sample, photons=None, seed=None, threads=None, client=None, *, db=None,
        batch_photons=None, progress=False) -> TransportResult:
    """Trace photon packets through ``sample``; the tallies with their standard errors.

    Parameters
    ----------
    sample : Sample or path-like
        The layer stack (a path is read as a TOML sample file).
    photons : int, optional
        Photon packets per wavelength (default: the sample file's, else 100 000).
    seed : int, optional
        Seed of the run's streams (default: the sample file's, else 0).
    threads : int, optional
        numba threads over the batches (default: all numba may use); ignored with ``client``.
    client : distributed.Client, optional
        Trace the batches as dask tasks on this cluster instead.
    db : PhaseDB, optional
        Database of the ``measured`` and ``hg-fit`` layers (default: the shipped one).
    batch_photons : int, optional
        Photons per batch (default :func:`batch_counts`); part of what fixes the bits.
    progress : bool
        A progress bar on stderr for runs longer than a few seconds.

    Returns
    -------
    TransportResult
        The same bits for the same sample, photons, seed and batch size, whatever
        ``threads`` and ``client``.

    Examples
    --------
    >>> from phasedb.transport import Layer, Sample, run
    >>> s = Sample([Layer(1.0, 1.0, 0.1, 0.9, "hg:0.75")])
    >>> r = run(s, photons=2000, seed=1, threads=1)
    >>> bool(abs(r.energy_residual()[0]) < 1e-12)
    True
    """
    if not isinstance(sample, Sample):
        sample = Sample.from_file(Path(sample))
    photons = check_photons(photons if photons is not None else (sample.photons or DEFAULT_PHOTONS))
    seed = check_seed(seed if seed is not None else (sample.seed or 0))
    counts = batch_counts(photons, batch_photons)
    states = batch_states(seed, counts.size)
    sweep = sample.wavelengths_nm
    steps = range(len(sweep)) if sweep is not None else [None]
    if client is None:
        threads = _check_threads(threads)
        runner = {"threads": threads}
    else:
        info = client.scheduler_info()
        runner = {"scheduler": info.get("address"), "workers": len(info.get("workers", {}))}
    rows, metas, elapsed = [], [], 0.0
    bar = _bar(photons * len(steps), "phasedb transport", progress and client is None)
    with bar:
        for k in steps:
            sk = sample.at_wavelength(k) if k is not None else sample
            args, meta = _kernel_args(sk, db)
            width = sample_layout(sk).size
            if client is None:
                _warm(args, width)
            else:  # every worker loads the compiled kernel before the clock starts
                client.run(trace_task, counts[:0], states[:0], args, width)
            t0 = time.perf_counter()
            if client is None:
                out = _run_threads(counts, states, args, width, threads, bar)
            else:
                out = _run_dask(client, counts, states, args, width, progress)
            elapsed += time.perf_counter() - t0
            rows.append(out)
            metas.append(meta)
    radial = (np.linspace(0.0, sample.radial_max_mm, sample.radial_bins + 1)
              if sample.radial_bins else np.zeros(0))
    return TransportResult(
        rows=np.stack(rows), counts=counts, n_layers=len(sample.layers),
        edges_deg=sample.edges_deg, radial_edges_mm=radial, grid=sample.grid, seed=seed,
        sample=sample.to_dict(), layers=metas,
        wavelengths_nm=None if sweep is None else np.array(sweep, dtype=float),
        elapsed_s=elapsed, runner=runner,
    )


def local_client(workers: int):
    """A dask LocalCluster of ``workers`` single-threaded worker processes, and its Client
    (a context manager: :func:`phasedb.foundation.cluster.dask_client` with ``workers``)."""
    return dask_client(workers=workers)
