"""Table sets sampled for photons of mixed materials and wavelengths: the compiled core's
look-up through the cells' offsets gives the numpy path's bits on the hard cases."""

from __future__ import annotations

import numpy as np
import pytest

from phasedb.foundation.errors import ParameterError, WavelengthError
from phasedb.phase.compiled import COMPILED_MIN_SAMPLES, numpy_only
from phasedb.scene.build import build_tables
from support.scenes import small_scene

N = COMPILED_MIN_SAMPLES + 1031  # not a multiple of the core's blocks


def _set(db, wl="280, 302, 400, 436", between="interpolate"):
    return build_tables(small_scene(wl=wl, between=between), db)


@pytest.fixture(scope="module")
def ts(db):
    return _set(db)


def _same_as_numpy(ts, q, m, w, **kw):
    fast = ts.ppf(q, m, w, **kw)
    with numpy_only():
        slow = ts.ppf(q, m, w, **kw)
    np.testing.assert_array_equal(fast, slow)
    return fast


def _edges(ts, rng):
    """Wavelengths at the built ones, the ends and their neighbours in float64."""
    wl = ts.wavelengths_nm
    lo, hi = wl[0], wl[-1]
    hard = np.concatenate([wl, [np.nextafter(lo, np.inf), np.nextafter(hi, -np.inf)],
                           np.nextafter(wl[1:-1], np.inf), np.nextafter(wl[1:-1], -np.inf)])
    w = rng.uniform(lo, hi, N)
    w[:hard.size] = hard
    w[-hard.size:] = hard
    return w


def test_the_fast_path_is_taken(ts):
    """The bench's tables (angle tables, every cell split) read through the cells' offsets:
    each one's offset lands on a q_j of its own row."""
    from phasedb.phase.packing import KIND_TABLE_THETA

    assert ts._kind_code == KIND_TABLE_THETA
    assert ts._cells_exact and ts._cell_k.dtype == np.uint64
    assert ts._cell_k.size == ts._cell_j.size and ts._top.size == ts._head.shape[0]
    for r in range(ts._head.shape[0]):
        ro, at, G = int(ts._head[r, 0]), int(ts._head[r, 2]), int(ts._grid[r])
        k = ts._cell_k[at: at + G + 1].astype(np.int64)
        T = int(ts._index[ts._head[r, 1]])
        assert np.all((k - ro - 1) % 3 == 0) and k.min() >= ro + 1 and k.max() <= ro + 1 + 3 * T
        assert ts._top[r] == ts._real[ro]


@pytest.mark.parametrize("between", [None, "interpolate", "nearest"])
def test_bits_at_the_wavelength_edges_and_q_edges(ts, between):
    rng = np.random.default_rng(3)
    q = rng.random(N)
    q[:5] = [0.0, np.nextafter(0.0, 1.0), 0.5, np.nextafter(1.0, 0.0), 1.0]
    m = rng.integers(0, ts.n_materials, N)
    w = _edges(ts, rng)
    got = _same_as_numpy(ts, q, m, w, between=between)
    assert np.all((got >= 0) & (got <= np.pi))


def test_each_material_its_own_mode(db):
    """One material snapped to the nearer table, the other interpolated, in one call: the
    per-material mode (the core's mode 0) against the numpy path."""
    ts = _set(db)
    ts._nearest = np.array([True, False])
    ts._any_nearest, ts._all_nearest = True, False
    rng = np.random.default_rng(5)
    q, m, w = rng.random(N), rng.integers(0, 2, N), _edges(ts, rng)
    got = _same_as_numpy(ts, q, m, w)
    # The snapped material reads exactly one of its built tables.
    sel = m == 0
    k = np.clip(np.searchsorted(ts.wavelengths_nm, w[sel]), 1, 3)
    lo = ts.ppf(q[sel], 0, ts.wavelengths_nm[k - 1], between="nearest")
    hi = ts.ppf(q[sel], 0, ts.wavelengths_nm[k], between="nearest")
    assert np.all((got[sel] == lo) | (got[sel] == hi))


@pytest.mark.parametrize("between", ["interpolate", "nearest"])
def test_one_built_wavelength(db, between):
    ts = _set(db, wl="436", between=between)
    rng = np.random.default_rng(7)
    q, m = rng.random(N), rng.integers(0, 2, N)
    got = _same_as_numpy(ts, q, m, np.full(N, 436.0))
    np.testing.assert_array_equal(got[m == 1], ts.table(1, 436.0).ppf(q[m == 1]))
    with pytest.raises(WavelengthError, match="outside the built range"):
        ts.ppf(q, m, np.full(N, np.nextafter(436.0 + 1e-9, np.inf)))


def test_float32_and_narrow_integer_inputs(ts):
    """float32 probabilities and wavelengths, int8 / uint16 / int32 material codes: the
    bits of the float64 / intp call."""
    rng = np.random.default_rng(9)
    q32 = rng.random(N).astype(np.float32)
    w32 = rng.uniform(280.0, 436.0, N).astype(np.float32)
    m = rng.integers(0, 2, N)
    ref = _same_as_numpy(ts, q32.astype(np.float64), m, w32.astype(np.float64))
    for codes in (m.astype(np.int8), m.astype(np.uint16), m.astype(np.int32)):
        np.testing.assert_array_equal(ts.ppf(q32, codes, w32), ref)
    s = ts.sample(m.astype(np.int32), w32, rng=2)
    np.testing.assert_array_equal(s, ts.sample(m, w32.astype(np.float64), rng=2))


def test_empty_calls(ts):
    for between in (None, "nearest"):
        assert ts.ppf(np.zeros(0), np.zeros(0, int), np.zeros(0), between=between).shape == (0,)
        assert ts.sample(np.zeros(0, int), np.zeros(0), rng=1, between=between).shape == (0,)
    assert ts.directions([0.0, 0.0, 1.0], np.zeros(0, int), np.zeros(0), rng=1).shape == (0, 3)


@pytest.mark.parametrize("call", ["ppf", "sample", "directions", "directions32"])
def test_bad_photons_at_block_boundaries(ts, call):
    """A bad material or wavelength at the first and last photon of a block and of a chunk
    (512 and 16384 photons in the core): the numpy checks' one-line errors."""
    from phasedb.phase.kernels import BLOCK, CHUNK

    n = 2 * CHUNK + 7
    rng = np.random.default_rng(11)
    q = rng.random(n)
    m = np.zeros(n, dtype=np.intp)
    w = np.full(n, 400.0)

    def run(m, w):
        if call == "ppf":
            return ts.ppf(q, m, w)
        if call == "sample":
            return ts.sample(m, w, rng=1)
        dtype = np.float32 if call == "directions32" else None
        return ts.directions([0.0, 0.0, 1.0], m, w, rng=1, dtype=dtype)

    assert np.all(np.isfinite(run(m, w)))
    for k in (BLOCK - 1, BLOCK, CHUNK - 1, CHUNK, n - 1):
        for bad, err, match in ((2, ParameterError, "material index 2 is out of range"),
                                (-1, ParameterError, "material index -1 is out of range"),
                                (2**40, ParameterError, "out of range")):
            mb = m.copy()
            mb[k] = bad
            with pytest.raises(err, match=match):
                run(mb, w)
        for value, match in ((np.nan, "finite"), (-np.inf, "finite"),
                             (np.nextafter(280.0 - 1e-9, 0.0), "280-436 nm")):
            wb = w.copy()
            wb[k] = value
            with pytest.raises(WavelengthError, match=match):
                run(m, wb)


def test_a_damaged_packing_is_refused_not_read(db):
    """A cell offset past the packed nodes (never made by _prepare_kernel) stops the core:
    the call fails loudly instead of reading beyond the array."""
    ts = _set(db)
    ts._cell_k = ts._cell_k.copy()
    ts._cell_k[:] = np.uint64(ts._real.size)
    rng = np.random.default_rng(13)
    with pytest.raises(RuntimeError, match="compiled core refused"):
        ts.ppf(rng.random(N), rng.integers(0, 2, N), rng.uniform(280.0, 436.0, N))
