#!/usr/bin/env python
"""Where does a table set's mixed sampler spend its time, photon by photon?

Builds the peers bench's skin set (two materials, 256-546 nm every 10 nm, 14-interval angle
tables), draws photons of random material and wavelength, and times on one thread, in CPU
time (time.process_time, so that other processes on a shared machine count for little), the
stages of the compiled core's table-set block (phasedb.phase.kernels): the uniforms, the
rows (checks and wavelength bracket), the look-ups of the two bracketing tables, and the
whole sampler; beside them numpy's uniforms and LookupTable.sample on the bench's single
table. Two alternatives are timed too: the look-ups on photons already sorted by table (the
best a grouping of photons could reach) and with a counting sort of each block by table
first. Prints nanoseconds per photon, the best of the rounds.

Run (about a minute on 2 cores)::

    python scripts/profile_tableset.py [--photons 4000000] [--rounds 7]
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np
from numba import njit

from phasedb.database.db import PhaseDB
from phasedb.phase.kernels import tableset as K  # the table-set drivers and their steps
from phasedb.phase.table import LookupTable
from phasedb.scene.build import build_tables
from phasedb.scene.scene import Scene
from phasedb.bench import _BENCH_SCENE


@njit(error_model="numpy", nogil=True, boundscheck=False)
def _uniforms(key, out):
    """The core's uniform stream alone, block by block (one per photon)."""
    u = np.empty((1, K.BLOCK))
    for b0 in range(0, out.size, K.BLOCK):
        m = min(K.BLOCK, out.size - b0)
        K._fill_uniforms(key, b0, u, m, 1)
        out[b0] = u[0, 0]


@njit(error_model="numpy", nogil=True, boundscheck=False)
def _rows(args, m, w, out):
    """The rows stage alone (checks, bracket, row and weight per photon)."""
    wl, uniform, w0, step, nearest, mode, clamp = args[10:17]
    rows = np.empty(K.BLOCK, np.uint64)
    weight = np.empty(K.BLOCK)
    for b0 in range(0, m.size, K.BLOCK):
        cnt = min(K.BLOCK, m.size - b0)
        K._tableset_rows(wl, uniform, w0, step, nearest, mode, clamp, m, w, b0, cnt, rows,
                         weight)
        out[b0] = weight[0]


@njit(error_model="numpy", nogil=True, boundscheck=False)
def _blocks(args, m, w, q, out):
    """Rows and look-ups, the core's block on given uniforms (no uniforms drawn)."""
    rows = np.empty(K.BLOCK, np.uint64)
    weight = np.empty(K.BLOCK)
    real, head, grid, cell_q, cell_k, top = args[1], args[2], args[3], args[6], args[8], args[9]
    wl, uniform, w0, step, nearest, mode, clamp = args[10:17]
    for b0 in range(0, m.size, K.BLOCK):
        cnt = min(K.BLOCK, m.size - b0)
        K._tableset_cells_block(real, head[:, 2], grid, cell_k, cell_q, top, wl, uniform, w0,
                                step, nearest, mode, clamp, m, w, b0, q[b0:b0 + cnt],
                                out[b0:b0 + cnt], cnt, rows, weight)


@njit(error_model="numpy", nogil=True, boundscheck=False)
def _lookups(args, rows, q, t, out, sort_block):
    """The two bracketing tables' look-ups and the blend for given rows and weights; with
    ``sort_block`` > 0, each block of that many photons is first ordered by row (a counting
    sort) and looked up in that order."""
    real, head, grid, cell_q, cell_k, top = args[1], args[2], args[3], args[6], args[8], args[9]
    cell_at = head[:, 2]
    one = np.uint64(1)
    n = q.size
    R = head.shape[0]
    blk = sort_block if sort_block > 0 else n
    count = np.zeros(R + 1, np.int64)
    order = np.arange(blk)
    for b0 in range(0, n, blk):
        cnt = min(blk, n - b0)
        if sort_block > 0:
            count[:] = 0
            for i in range(cnt):
                count[rows[b0 + i] + one] += 1
            for r in range(R):
                count[r + 1] += count[r]
            for i in range(cnt):
                a = rows[b0 + i]
                order[count[a]] = i
                count[a] += 1
        for j in range(cnt):
            i = b0 + order[j]
            x = q[i]
            a = rows[i]
            ka = K.cell_offset(cell_at, grid, cell_k, cell_q, a, x)
            kb = K.cell_offset(cell_at, grid, cell_k, cell_q, a + one, x)
            if max(ka, kb) >= real.size - 2:
                return False
            out[i] = (K.cell_angle(real, top, a, ka, x) * (1.0 - t[i])
                      + K.cell_angle(real, top, a + one, kb, x) * t[i])
    return True


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=4_000_000)
    ap.add_argument("--rounds", type=int, default=7)
    a = ap.parse_args(argv)
    n = a.photons
    numba.set_num_threads(1)
    db = PhaseDB.open()
    table = LookupTable.from_profile(db.profile("stratum_corneum", 546))
    ts = build_tables(Scene.from_toml(_BENCH_SCENE.format(step=10.0), source="bench"))
    args = ts._compiled_args(None, None)
    rng = np.random.default_rng(12345)
    mat = rng.integers(0, 2, n)
    wl = rng.uniform(256.0, 546.0, n)
    q = rng.random(n)
    out = np.empty(n)
    key = np.uint64(99)
    W = ts.wavelengths_nm.size
    x = np.clip((wl - ts.wavelengths_nm[0]) / ts._step, 0.0, W - 1.0)
    k = np.minimum(x.astype(np.int64), W - 2)
    rows = (mat * W + k).astype(np.uint64)
    t = x - k
    by_row = np.argsort(rows, kind="stable")
    rs, qs, tw = rows[by_row], q[by_row], t[by_row]
    cases = {
        "numpy Generator.random": lambda: rng.random(n),
        "LookupTable.sample (numpy uniforms + look-up)": lambda: table.sample(n, rng=rng),
        "core: uniforms alone": lambda: _uniforms(key, out),
        "core: rows alone (checks, bracket)": lambda: _rows(args, mat, wl, out),
        "core: two look-ups and the blend": lambda: _lookups(args, rows, q, t, out, 0),
        "  same, photons sorted by table (bound)": lambda: _lookups(args, rs, qs, tw, out, 0),
        "  same, counting sort per block of 512": lambda: _lookups(args, rows, q, t, out, 512),
        "core: rows and look-ups (given uniforms)": lambda: _blocks(args, mat, wl, q, out),
        "core: the whole sampler (tableset_sample)": lambda: K.tableset_sample(
            *args, mat, wl, key, out),
        "core: snapped to the nearer table": lambda: K.tableset_sample(
            *ts._compiled_args("nearest", None), mat, wl, key, out),
    }
    best = {name: np.inf for name in cases}
    for fn in cases.values():
        fn()  # compile
    for _ in range(a.rounds):
        for name, fn in cases.items():
            t0 = time.process_time()
            fn()
            best[name] = min(best[name], time.process_time() - t0)
    print(f"{n} photons, one thread, CPU time, best of {a.rounds} interleaved rounds")
    for name, s in best.items():
        print(f"{name:<50}{s / n * 1e9:8.2f} ns/photon")


if __name__ == "__main__":
    main()
