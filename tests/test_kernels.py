"""The compiled sampling core against the numpy reference and an mpmath truth."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from numba import njit

from phasedb import ParameterError
from phasedb.measured.profile import Profile
from phasedb.phase import kernels as K
from phasedb.foundation.geometry import scatter_directions_one_minus_cos
from phasedb.phase.hg import HenyeyGreenstein, TwoTermHG
from phasedb.phase.packing import MAX_SPLIT_CELLS, split_cells
from phasedb.phase.table import TABLE_METHODS, LookupTable

EPS = np.finfo(np.float64).eps
NEXT_BELOW_1 = float(np.nextafter(1.0, 0.0))
HARD_G = [0.0, 0.3, -0.5, 0.9, 1e-300, -1e-300, 1 - 1e-12, -(1 - 1e-12), NEXT_BELOW_1,
          -NEXT_BELOW_1, 1.0, -1.0]
# Measured worst over 14 values of g (the hard ones, 0.7, +-0.99, 1e-8) and 2000 random q
# each: 5 ulps in 1 - cos theta (= 2 (1-g)^2 q A / B^2) and 6 in sin theta (one root).
OMC_ULPS = 6
SIN_ULPS = 7
HARD_Q = [0.0, 5e-324, 1e-300, 1e-16, 1e-8, 1e-3, 0.25, 0.5, 0.999, 1 - 1e-16, NEXT_BELOW_1]


def _incidents():
    s = math.sqrt(0.5)
    rows = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],
            [1e-9, 0, -1], [1e-17, 1e-17, -1], [-0.0, -0.0, -1], [s, 0, s], [0.3, -0.4, 0.0]]
    n = np.array(rows, dtype=float)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


@njit
def _scatter_many(kind, real, index, xa, xl):
    v = np.empty(xa.size)
    s = np.empty(xa.size)
    for i in range(xa.size):
        v[i], s[i] = K.sample_scatter(kind, real, index, xa[i], xl[i])
    return v, s


@njit
def _directions(kind, real, index, xa, xl, phi, n):
    out = np.empty((xa.size, 3))
    for i in range(xa.size):
        v, s = K.sample_scatter(kind, real, index, xa[i], xl[i])
        out[i, 0], out[i, 1], out[i, 2] = K.rotate(n[0], n[1], n[2], v, s, phi[i])
    return out


def _hg_exact(g, q):
    """``(1 - cos, sin)`` of HG's inverse at ``q`` with 60 digits (half-angle forms)."""
    with mpmath.workdps(60):
        g, q = mpmath.mpf(g), mpmath.mpf(q)
        b = 1 + g - 2 * g * q
        if b == 0:  # g = -1 with q = 0 or g = 1 with q = 1: the delta's own end
            return (0.0, 0.0) if q == 0 else (2.0, 0.0)
        t2 = (1 - g) ** 2 * q * (1 + g - g * q) / b**2
        c2 = (1 + g) ** 2 * (1 - q) * (1 - g * q) / b**2
        return float(2 * t2), float(2 * mpmath.sqrt(t2 * c2))


def _ulps(got, ref):
    got, ref = np.asarray(got, float), np.asarray(ref, float)
    scale = np.spacing(np.maximum(np.abs(ref), 5e-324))
    return np.where(got == ref, 0.0, np.abs(got - ref) / scale)


def test_import_phasedb_compiles_nothing():
    code = (
        "import sys, phasedb; from phasedb.phase.hg import HenyeyGreenstein;"
        "from phasedb.phase.table import LookupTable;"
        "k = sys.modules.get('phasedb.phase.kernels');"
        "print(0 if k is None else sum(len(f.signatures) for f in"
        " (k.sample_scatter, k.rotate)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "0"


@pytest.mark.parametrize("g", HARD_G)
def test_hg_polar_step_within_a_few_ulps_of_mpmath(g):
    p = K.pack_phase(HenyeyGreenstein(g))
    q = np.array(HARD_Q + list(np.random.default_rng(1).random(200)))
    v, s = _scatter_many(p.kind, p.real, p.index, q, q)
    ref = np.array([_hg_exact(g, x) for x in q])
    if abs(g) < 1:  # the deltas are exact, checked below
        assert _ulps(v, ref[:, 0]).max() <= OMC_ULPS
        assert _ulps(s, ref[:, 1]).max() <= SIN_ULPS
    assert np.all((v >= 0) & (v <= 2) & (s >= 0) & (s <= 1 + 2 * EPS))  # 2 t c rounds


def test_hg_deltas_are_exact():
    q = np.array(HARD_Q)
    for g, v_expected in ((1.0, 0.0), (-1.0, 2.0)):
        p = K.pack_phase(HenyeyGreenstein(g))
        v, s = _scatter_many(p.kind, p.real, p.index, q, q)
        assert np.all(s == 0)
        assert np.all(v[1:] == v_expected) and v[0] == 0.0


@pytest.mark.parametrize("g", HARD_G)
def test_hg_directions_bit_for_bit_with_numpy(g):
    hg = HenyeyGreenstein(g)
    p = K.pack_phase(hg)
    for n in _incidents():
        ref = hg.sample_directions(n, 2000, rng=7)
        r = np.random.default_rng(7)
        q = r.random(2000)
        phi = 2.0 * np.pi * r.random(2000)
        got = _directions(p.kind, p.real, p.index, q, q, phi, n)
        assert np.array_equal(got, ref)


def test_two_term_picks_one_lobe_per_sample():
    tt = TwoTermHG(0.9, -0.5, 0.7)
    p = K.pack_phase(tt)
    rng = np.random.default_rng(2)
    q, lobe = rng.random(5000), rng.random(5000)
    v, s = _scatter_many(p.kind, p.real, p.index, q, lobe)
    for g, pick in ((0.9, lobe < 0.7), (-0.5, lobe >= 0.7)):
        ph = K.pack_phase(HenyeyGreenstein(g))
        v1, s1 = _scatter_many(ph.kind, ph.real, ph.index, q, lobe)
        assert np.array_equal(v[pick], v1[pick]) and np.array_equal(s[pick], s1[pick])
    # the lobe choice gives the mixture: mean cosine u g1 + (1 - u) g2
    mu = 1.0 - v
    assert abs(mu.mean() - tt.mean_cosine) < 5 * mu.std() / math.sqrt(mu.size)


def test_isotropic_polar_step():
    p = K.pack_phase("isotropic")
    q = np.array(HARD_Q)
    v, s = _scatter_many(p.kind, p.real, p.index, q, q)
    assert np.array_equal(v, 2.0 * q)
    ref = [float(2 * mpmath.sqrt(mpmath.mpf(x) * (1 - mpmath.mpf(x)))) for x in q]
    assert _ulps(s, ref).max() <= 2


def _profile():
    return Profile("demo", 500.0, [5.0, 10.0, 20.0, 40.0, 62.5],
                   [0.3, 0.552, 0.8, 0.95, 1.0])


@pytest.mark.parametrize("method", list(TABLE_METHODS))
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_table_polar_step_matches_the_table(method, dtype):
    t = LookupTable.from_profile(_profile(), method=method, size=997, dtype=dtype)
    p = K.pack_phase(t)
    q = np.concatenate([HARD_Q, [1.0], np.random.default_rng(3).random(3000)])
    v, s = _scatter_many(p.kind, p.real, p.index, q, q)
    theta = t.ppf(q)
    h = np.sin(0.5 * theta)
    # 1 - cos from the table's own angle (the read-out differs by rounding only)
    assert np.allclose(v, 2 * h * h, rtol=1e-12, atol=1e-15)
    assert np.allclose(s, np.sin(theta), rtol=1e-12, atol=1e-15)
    assert np.all(v <= 2 * math.sin(0.5 * t.theta_max) ** 2 * (1 + 4 * EPS))


def test_profile_packs_as_its_default_table():
    p = _profile()
    a, b = K.pack_phase(p), K.pack_phase(LookupTable.from_profile(p))
    assert a.kind == b.kind and np.array_equal(a.real, b.real)
    assert np.array_equal(a.index, b.index)


@pytest.mark.parametrize("bad", [object(), "hg", 0.9, None])
def test_pack_phase_refuses_other_objects(bad):
    with pytest.raises(ParameterError, match="pack_phase needs"):
        K.pack_phase(bad)


@njit
def _rotate_many(n, v, s, phi):
    out = np.empty((v.size, 3))
    for i in range(v.size):
        out[i, 0], out[i, 1], out[i, 2] = K.rotate(n[0], n[1], n[2], v[i], s[i], phi[i])
    return out


def test_rotate_bit_for_bit_with_numpy_directions():
    rng = np.random.default_rng(4)
    v = np.concatenate([[0.0, 1e-300, 1e-20, 2e-16, 1.0, 2.0], 2 * rng.random(500)])
    s = np.sqrt(v * (2.0 - v))
    phi = 2 * np.pi * rng.random(v.size)
    for n in _incidents():
        got = _rotate_many(n, v, s, phi)
        ref = scatter_directions_one_minus_cos(n, v, phi)
        assert np.array_equal(got, ref)
        assert np.max(np.abs(np.linalg.norm(got, axis=1) - 1)) <= 4 * EPS


# -- fused batch samplers ------------------------------------------------------------------
def _packs():
    p = _profile()
    interp = Profile("demo", 510.0, [5.0, 10.0, 20.0, 40.0, 62.5],
                     [0.30017, 0.55231, 0.80042, 0.95011, 1.0], source="interpolated")
    out = {"hg": HenyeyGreenstein(0.9), "hg-needle": HenyeyGreenstein(1 - 1e-12),
           "two-term": TwoTermHG(0.9, -0.5, 0.7), "isotropic": "isotropic",
           "guide": LookupTable.from_profile(interp)}
    for m in TABLE_METHODS:
        out[m] = LookupTable.from_profile(p, method=m, size=997)
    return {k: K.pack_phase(v) for k, v in out.items()}


PACKS = _packs()
N_FUSED = 3 * K.CHUNK + 123  # several chunks and blocks, a ragged end


@pytest.mark.parametrize("name", list(PACKS))
def test_fused_equals_its_own_uniforms(name):
    """directions_fused draws exactly stream_uniforms and then runs directions_from_uniforms."""
    p = PACKS[name]
    key = np.uint64(0x1234_5678_9ABC_DEF0)
    per = K.uniforms_per_sample(p.kind)
    u = K.stream_uniforms(key, N_FUSED, per)
    assert u.min() >= 0.0 and u.max() < 1.0
    for inc in (np.array([[0.0, 0.0, 1.0]]), _incidents()[np.arange(N_FUSED) % 11]):
        inc = np.ascontiguousarray(inc)
        a = np.empty((N_FUSED, 3))
        K.directions_fused(p.kind, p.real, p.index, inc, key, a)
        b = np.empty((N_FUSED, 3))
        lobe = u[2] if per == 3 else np.zeros(0)
        K.directions_from_uniforms(p.kind, p.real, p.index, inc, u[0], u[1], lobe, b)
        assert np.array_equal(a, b)
        assert np.max(np.abs(np.linalg.norm(a, axis=1) - 1)) <= 4 * EPS


def test_same_key_same_directions_with_one_and_two_threads():
    import numba

    p = PACKS["two-term"]
    key = np.uint64(99)
    inc = np.array([[0.6, 0.0, 0.8]])
    outs = []
    before = numba.get_num_threads()
    try:
        for threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(threads)
            o = np.empty((N_FUSED, 3))
            K.directions_fused(p.kind, p.real, p.index, inc, key, o)
            outs.append(o)
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(outs[0], outs[1])


def test_stream_is_counter_based_and_keyed():
    a = K.stream_uniforms(np.uint64(5), 1000, 2)
    b = K.stream_uniforms(np.uint64(5), 40_000, 2)
    assert np.array_equal(a, b[:, :1000])  # sample i does not depend on the call's size
    assert not np.array_equal(a, K.stream_uniforms(np.uint64(6), 1000, 2))
    # uniform: mean and variance of 80 000 draws
    assert abs(b.mean() - 0.5) < 5 * math.sqrt(1 / 12 / b.size)
    assert abs(b.var() - 1 / 12) < 0.003


# Compiled against numpy from the same uniforms: the polar steps of HG and two-term HG are
# the numpy arithmetic; the azimuth's cosine and sine (fdlibm polynomials against numpy's
# cos/sin of 2 pi xi) and the tables' half-angle sines differ by an ulp or two, so each
# component of a unit direction agrees to a few eps (measured worst over 20 000 samples and
# the 11 incident directions: 3 eps for HG, two-term HG and isotropic, 2.5 eps for tables).
DIRECTION_ATOL = 4 * EPS


@pytest.mark.parametrize("name", ["hg", "hg-needle", "two-term", "linear", "pchip", "guide",
                                  "published", "linear-mu", "isotropic"])
def test_compiled_directions_match_numpy_reference(name):
    from phasedb.foundation.geometry import assemble_directions

    p = PACKS[name]
    rng = np.random.default_rng(12)
    n = 5000
    xa, xp, xl = rng.random(n), rng.random(n), rng.random(n)
    xa[:4] = [0.0, NEXT_BELOW_1, 1e-16, 0.5]
    for inc in _incidents():
        got = np.empty((n, 3))
        K.directions_from_uniforms(p.kind, p.real, p.index, inc.reshape(1, 3), xa, xp, xl,
                                   got)
        if p.kind in (K.KIND_HG, K.KIND_TWO_TERM_HG):
            gs = p.real[:1] if p.kind == K.KIND_HG else p.real[:2]
            omc, sn = np.empty(n), np.empty(n)
            pick = (xl < p.real[2]) if p.kind == K.KIND_TWO_TERM_HG else np.ones(n, bool)
            for g, sel in zip(gs, (pick, ~pick)):
                if sel.any():
                    omc[sel], sn[sel] = HenyeyGreenstein(g)._scatter_step(xa[sel])
        elif p.kind == K.KIND_ISOTROPIC:
            omc, sn = 2 * xa, 2 * np.sqrt(xa * (1 - xa))
        else:
            t = {k: v for k, v in zip(PACKS, _tables_by_name())}[name]
            theta = t.ppf(xa)
            h = np.sin(0.5 * theta)
            omc, sn = 2 * h * h, np.sin(theta)
        ref = assemble_directions(inc, (n,), sn, omc, 2 * np.pi * xp)
        assert np.max(np.abs(got - ref)) <= DIRECTION_ATOL


def _tables_by_name():
    p = _profile()
    interp = Profile("demo", 510.0, [5.0, 10.0, 20.0, 40.0, 62.5],
                     [0.30017, 0.55231, 0.80042, 0.95011, 1.0], source="interpolated")
    out = [None] * 4 + [LookupTable.from_profile(interp)]
    return out + [LookupTable.from_profile(p, method=m, size=997) for m in TABLE_METHODS]


@pytest.mark.parametrize("name", list(PACKS))
def test_float32_pipeline_within_its_bound_of_float64(name):
    """directions_fused32 (single precision after the polar factors) against the float64
    directions of the same stream: every kind, incident along each axis, oblique, nearly
    antiparallel and per sample; unit length to the same bound; thread count immaterial."""
    import numba

    p = PACKS[name]
    key = np.uint64(0x5EED)
    incs = [np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, -1.0]]),
            np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, -1.0, 0.0]]),
            np.array([[0.36, -0.48, 0.8]]),
            np.ascontiguousarray(_incidents()[np.arange(N_FUSED) % 11])]
    worst = 0.0
    for inc in incs:
        a, b = np.empty((N_FUSED, 3)), np.empty((N_FUSED, 3), dtype=np.float32)
        K.directions_fused(p.kind, p.real, p.index, inc, key, a)
        K.directions_fused32(p.kind, p.real, p.index, inc, key, b)
        worst = max(worst, float(np.max(np.abs(b - a))))
        norm = np.linalg.norm(b.astype(np.float64), axis=1)
        assert np.max(np.abs(norm - 1.0)) <= 2 * K.FLOAT32_DIRECTION_ERROR
    assert worst <= K.FLOAT32_DIRECTION_ERROR
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        c = np.empty((N_FUSED, 3), dtype=np.float32)
        K.directions_fused32(p.kind, p.real, p.index, incs[-1], key, c)
    finally:
        numba.set_num_threads(before)
    K.directions_fused32(p.kind, p.real, p.index, incs[-1], key, b)
    assert np.array_equal(b, c)


def test_float32_pipeline_bound_holds_across_g():
    """The HG quotients are the float32 pipeline's largest error: a sweep over g (both
    signs, the deltas and needle lobes), oblique incidence."""
    inc = np.array([[0.36, -0.48, 0.8]])
    gs = np.concatenate([np.linspace(-0.99, 0.99, 41), [-1.0, 1.0, 1 - 1e-12, -(1 - 1e-12)]])
    worst = 0.0
    for g in gs:
        p = K.pack_phase(HenyeyGreenstein(float(g)))
        a, b = np.empty((20_000, 3)), np.empty((20_000, 3), dtype=np.float32)
        K.directions_fused(p.kind, p.real, p.index, inc, np.uint64(21), a)
        K.directions_fused32(p.kind, p.real, p.index, inc, np.uint64(21), b)
        assert np.all(np.isfinite(b))
        worst = max(worst, float(np.max(np.abs(b - a))))
    assert worst <= K.FLOAT32_DIRECTION_ERROR


def test_float32_needle_directions_keep_their_angle():
    """A needle lobe (g = 1 - 1e-12) through the float32 pipeline: the angle to the
    incident direction stays what float32 can hold (below about 1e-3 rad, as in float64)."""
    p = PACKS["hg-needle"]
    inc = np.array([[0.0, 0.0, 1.0]])
    a, b = np.empty((N_FUSED, 3)), np.empty((N_FUSED, 3), dtype=np.float32)
    K.directions_fused(p.kind, p.real, p.index, inc, np.uint64(4), a)
    K.directions_fused32(p.kind, p.real, p.index, inc, np.uint64(4), b)
    # the transverse components carry the deviation: relative to float32 resolution
    np.testing.assert_allclose(b[:, :2], a[:, :2], rtol=1e-5, atol=1e-12)


def test_float32_output_is_the_float64_directions_rounded_once():
    p = PACKS["hg-needle"]
    inc = np.array([[0.0, 0.0, 1.0]])
    a, b = np.empty((N_FUSED, 3)), np.empty((N_FUSED, 3), dtype=np.float32)
    K.directions_fused(p.kind, p.real, p.index, inc, np.uint64(3), a)
    K.directions_fused(p.kind, p.real, p.index, inc, np.uint64(3), b)
    assert np.array_equal(b, a.astype(np.float32))
    assert np.max(np.abs(np.linalg.norm(b.astype(float), axis=1) - 1)) <= 2.0**-23


@pytest.mark.parametrize("xi", [0.0, 0.125, 0.25, 0.375, 0.5, 0.75, NEXT_BELOW_1, 1e-300,
                                0.1, 0.3, 0.6, 0.9])
def test_azimuth_cos_sin_within_one_ulp(xi):
    with mpmath.workdps(40):
        phi = 2 * mpmath.pi * mpmath.mpf(xi)
        c, s = float(mpmath.cos(phi)), float(mpmath.sin(phi))
    got = K.azimuth_cos_sin(xi)
    # phi itself is the rounded (pi/2) f; both components are within an ulp of 1 (absolute)
    assert abs(got[0] - c) <= EPS and abs(got[1] - s) <= EPS
    assert abs(got[0] ** 2 + got[1] ** 2 - 1) <= 2 * EPS


def test_azimuth_cos_sin_within_one_ulp_for_random_uniforms():
    """The polynomials run with fused multiply-adds allowed (fastmath 'contract' only):
    still within an ulp of 1 of the exact cosine and sine, over 3000 uniforms."""
    xs = np.random.default_rng(17).random(3000)
    worst = 0.0
    with mpmath.workdps(40):
        for xi in xs:
            phi = 2 * mpmath.pi * mpmath.mpf(float(xi))
            c, s = K.azimuth_cos_sin(float(xi))
            worst = max(worst, abs(c - float(mpmath.cos(phi))), abs(s - float(mpmath.sin(phi))))
    assert worst <= EPS


def test_half_angle_sin_cos_within_two_ulps():
    theta = np.concatenate([[0.0, 1e-300, 1e-9, math.pi / 2, math.pi,
                             float(np.nextafter(math.pi, 0))], np.linspace(0, math.pi, 500)])
    for th in theta:
        t, c = K.half_angle_sin_cos(th)
        with mpmath.workdps(40):
            rt, rc = float(mpmath.sin(mpmath.mpf(th) / 2)), float(mpmath.cos(mpmath.mpf(th) / 2))
        assert _ulps(t, rt) <= 2 and _ulps(c, rc) <= 2


def test_compiled_functions_are_cached_on_disk(tmp_path):
    """cache=True: a first process compiles and writes the cache, a second one loads it
    (numba's own hit and miss counters; no timing)."""
    code = (
        "import numpy as np; from phasedb.phase import kernels as K;"
        "from phasedb.phase.hg import HenyeyGreenstein; p = K.pack_phase(HenyeyGreenstein(0.5));"
        "o = np.empty((10, 3));"
        "K.directions_fused(p.kind, p.real, p.index, np.array([[0., 0., 1.]]), np.uint64(1), o);"
        "s = K.directions_fused.stats; print(sum(s.cache_hits.values()),"
        " sum(s.cache_misses.values()))"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))

    def run():
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, env=env).stdout.split()
        return int(out[0]), int(out[1])

    assert run() == (0, 1)  # compiled, and written to the cache
    assert any(tmp_path.rglob("*directions_fused*.nbi"))
    assert run() == (1, 0)  # loaded from the cache, nothing compiled


# -- the classes' samplers on the core ------------------------------------------------------
def test_hg_large_calls_run_the_core_and_stay_exact_for_a_needle():
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES, numpy_only
    from phasedb.phase.packing import stream_key

    g = 1 - 1e-12
    hg = HenyeyGreenstein(g)
    n = COMPILED_MIN_SAMPLES
    d = hg.sample_directions([0.0, 0.0, 1.0], n, rng=9)
    np.testing.assert_array_equal(d, hg.sample_directions([0.0, 0.0, 1.0], n, rng=9))
    u = K.stream_uniforms(stream_key(np.random.default_rng(9)), n, 2)
    dev = np.hypot(d[:, 0], d[:, 1])  # = sin(theta) exactly for incident +z
    np.testing.assert_allclose(dev, np.sin(hg.ppf(u[0])), rtol=1e-14)
    assert np.all(dev > 0)
    with numpy_only():  # the numpy reference path: numpy's stream
        ref = hg.sample_directions([0.0, 0.0, 1.0], n, rng=9)
    q = np.random.default_rng(9).random(n)
    np.testing.assert_allclose(np.hypot(ref[:, 0], ref[:, 1]), np.sin(hg.ppf(q)), rtol=1e-14)


@pytest.mark.parametrize("n", [5000, 40_000])  # numpy, compiled
def test_two_term_directions_mean_cosine(n):
    tt = TwoTermHG(0.9, -0.5, 0.7)
    inc = np.array([0.0, 0.6, 0.8])
    d = tt.sample_directions(inc, n, rng=3)
    mu = d @ inc
    assert d.shape == (n, 3) and np.max(np.abs(np.linalg.norm(d, axis=1) - 1)) <= 4 * EPS
    assert abs(mu.mean() - tt.mean_cosine) < 5 * mu.std() / math.sqrt(n)


def test_two_term_numpy_directions_pick_one_lobe_per_sample():
    tt = TwoTermHG(0.99, -0.9, 0.5)
    r = np.random.default_rng(8)
    q, xp, lobe = r.random(100), r.random(100), r.random(100)
    d = tt.sample_directions([0.0, 0.0, 1.0], 100, rng=8)
    for g, pick in ((0.99, lobe < 0.5), (-0.9, lobe >= 0.5)):
        omc, _ = HenyeyGreenstein(g)._scatter_step(q[pick])
        np.testing.assert_allclose(1.0 - d[pick, 2], omc, rtol=1e-12, atol=1e-16)


def test_bench_peers_section_runs_with_or_without_mitsuba(monkeypatch):
    from phasedb import bench

    monkeypatch.setattr(bench, "_mitsuba_llvm", lambda: (None, "Mitsuba 3 is not installed"))
    text, res = bench.run(["peers"], quick=True)
    r = res["peers"]
    assert "Mitsuba rows: Mitsuba 3 is not installed" in text
    assert r["ratios"]["table_directions_vs_tabphase"] is None
    assert r["ratios"]["tableset_theta_vs_uniforms"] > 0 and r["n"] == 200_000
    assert set(bench.PEER_TARGETS) <= set(r["ratios"])


@njit
def _scalar_steps(kind, real, index, xa, xp, xl, n):
    out = np.empty((xa.size, 3))
    for i in range(xa.size):
        v, s = K.sample_scatter(kind, real, index, xa[i], xl[i])
        c, sn = K.azimuth_cos_sin(xp[i])
        out[i, 0], out[i, 1], out[i, 2] = K.rotate_cs(n[0], n[1], n[2], v, s, c, sn)
    return out


@pytest.mark.parametrize("name", list(PACKS))
def test_vectorised_blocks_equal_the_scalar_steps(name):
    """The batch kernels' branch-free stages give the per-sample steps' bits (the steps the
    transport calls one photon at a time)."""
    p = PACKS[name]
    u = K.stream_uniforms(np.uint64(77), 5000, 3)
    n = np.array([0.6, 0.0, -0.8])
    got = np.empty((5000, 3))
    K.directions_from_uniforms(p.kind, p.real, p.index, n.reshape(1, 3), u[0], u[1], u[2], got)
    np.testing.assert_array_equal(got, _scalar_steps(p.kind, p.real, p.index, u[0], u[1],
                                                     u[2], n))


# -- split cells: the table sets' one-comparison interval search ------------------------------

def _interval(q_nodes, x):
    """The largest j with q_j <= x (j <= K): what every table look-up must find."""
    return np.minimum(np.searchsorted(q_nodes, x, side="right") - 1, q_nodes.size - 1)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=0, max_size=40), st.integers(0, 2**32 - 1))
def test_split_cells_find_every_interval_with_one_comparison(inner, seed):
    q_nodes = np.unique(np.concatenate([[0.0, 1.0], inner]))
    if len(inner) > 3:  # a duplicated breakpoint (a zero-width interval) now and then
        q_nodes = np.sort(np.append(q_nodes, q_nodes[len(q_nodes) // 2]))
    cell_j, cell_q, exact = split_cells(q_nodes)
    G = cell_j.size - 1
    assert G & (G - 1) == 0 and G >= 64
    x = np.random.default_rng(seed).random(2000)
    x = np.concatenate([x, q_nodes, np.nextafter(q_nodes, 0.0), np.nextafter(q_nodes, 2.0)])
    x = np.clip(x, 0.0, 1.0)
    c = np.floor(x * G).astype(np.int64)
    j = cell_j[c] + (x >= cell_q[c])
    if not exact:  # the walk the kernel then takes
        nxt = np.append(q_nodes, np.inf)
        while np.any(x >= nxt[j + 1]):
            j = j + (x >= nxt[j + 1])
    np.testing.assert_array_equal(j, _interval(q_nodes, x))


def test_split_cells_say_when_no_grid_is_fine_enough():
    q_nodes = np.array([0.0, 0.5, 0.5 + 1e-12, 0.5 + 2e-12, 1.0])
    cell_j, cell_q, exact = split_cells(q_nodes)
    assert not exact and cell_j.size - 1 == MAX_SPLIT_CELLS


def test_tableset_walk_past_an_unsplit_cell_keeps_the_numpy_bits(db):
    """Forcing the kernel's rare walk (``exact`` False) on every table changes nothing."""
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES, numpy_only
    from phasedb.scene.build import build_tables
    from phasedb.scene.scene import Scene

    ts = build_tables(Scene.from_toml(
        'name = "w"\nwavelengths = [400, 436]\naccuracy = { cdf_error = 1e-3 }\n'
        '[[materials]]\nname = "epi"\ntissue = "epidermis"\n', source="w.toml"), db)
    assert ts._cells_exact
    ts._cells_exact = False
    n = COMPILED_MIN_SAMPLES + 9
    rng = np.random.default_rng(8)
    q, w = rng.random(n), rng.uniform(400.0, 436.0, n)
    fast = ts.ppf(q, 0, w)
    with numpy_only():
        np.testing.assert_array_equal(fast, ts.ppf(q, 0, w))
