"""LookupTable: edges, exactness at the measurement bins, sampling statistics, sizing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phasedb.foundation.errors import ParameterError, PhaseDBError
from phasedb.validation.goniometer import MEASUREMENT_EDGES_DEG
from phasedb.measured.profile import Profile
from phasedb.phase.table import TABLE_METHODS, LookupTable, PchipCumulative

EDGES = np.radians(MEASUREMENT_EDGES_DEG)
CASES = [("stratum_corneum", 436.0), ("stratum_corneum", 546.0),
         ("epidermis", 436.0), ("epidermis", 546.0), ("stratum_corneum", 254.0)]
METHODS = list(TABLE_METHODS)
Q_EDGES = np.array([0.0, np.nextafter(1.0, 0.0), 1.0])


@pytest.fixture(scope="module")
def sc436(shipped_profiles):
    return shipped_profiles[("stratum_corneum", 436.0)]


class _Isotropic:
    """Uniform over the sphere: cdf = (1 - cos theta) / 2, a closed-form reference."""

    def cdf(self, theta):
        return np.sin(0.5 * np.clip(np.asarray(theta, float), 0, np.pi)) ** 2

    def ppf(self, q):
        return 2.0 * np.arcsin(np.sqrt(np.asarray(q, float)))


@pytest.mark.parametrize("method", METHODS)
def test_edges_exact_and_in_range(sc436, method):
    """ppf(0) = 0; ppf(1) is theta_max (last entry for published); nextafter(1,0) in range."""
    t = LookupTable.from_profile(sc436, method=method)
    v = t.ppf(Q_EDGES)
    assert v[0] == 0.0
    if method == "published":
        assert v[1] == v[2] == t.theta_nodes[-1] == sc436.ppf(0.999)
    else:
        assert v[2] == t.theta_max == sc436.theta_max
        assert 0 < t.theta_max - v[1] < 1e-12
    assert np.all(v <= t.theta_max)


@pytest.mark.parametrize("method", METHODS)
def test_nan_empty_float32_shapes(sc436, method):
    t = LookupTable.from_profile(sc436, method=method)
    out = t.ppf(np.array([0.5, np.nan]))
    assert np.isnan(out[1]) and np.isfinite(out[0])
    assert t.ppf(np.array([])).shape == (0,)
    assert t.sample(0, rng=1).shape == (0,)
    # float32 in, float32 out (a renderer's buffers stay float32), computed in float64 and rounded once.
    assert t.ppf(np.float32(0.25)) == np.float32(t.ppf(float(np.float32(0.25))))
    assert t.ppf(np.float32(0.25)).dtype == np.float32
    assert t.sample((3, 4), rng=2).shape == (3, 4)
    assert t.sample(rng=3).shape == ()
    assert np.isnan(t.cdf(np.nan))
    with pytest.raises(ParameterError, match="probabilities q"):
        t.ppf(1.5)
    with pytest.raises(ParameterError):
        t.ppf(-0.1)


@pytest.mark.parametrize("method", METHODS)
def test_sample_equals_ppf_of_uniforms(sc436, method):
    """sample(n, rng=r) is ppf(r.random(n)) bit for bit (one kernel, chunk boundaries too)."""
    t = LookupTable.from_profile(sc436, method=method)
    n = 50_000  # several kernel chunks
    assert np.array_equal(t.sample(n, rng=7), t.ppf(np.random.default_rng(7).random(n)))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", CASES)
def test_bias_zero_at_measurement_bins(shipped_profiles, case, method):
    """Exact (noise-free) bin fractions of every T=1000 table equal the measured ones.

    For 'published' this holds exactly because T C_i is an integer (data resolution 1/1000)
    and bins are [a, b); for the continuous tables because the grid contains every C_i.
    """
    p = shipped_profiles[case]
    t = LookupTable.from_profile(p, method=method)
    np.testing.assert_allclose(t.bin_fractions(EDGES), p.bin_fractions, rtol=0, atol=1e-13)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_float32_storage(sc436, dtype):
    t = LookupTable.from_profile(sc436, method="linear", dtype=dtype)
    assert t.nodes.dtype == dtype and t.nbytes == 1001 * np.dtype(dtype).itemsize
    np.testing.assert_allclose(t.bin_fractions(EDGES), sc436.bin_fractions, atol=1e-6)
    s = t.sample(10_000, rng=0)
    assert s.dtype == np.float64 and s.min() >= 0 and s.max() <= t.theta_max


@pytest.mark.parametrize("method", ["linear", "linear-mu", "pchip"])
def test_cdf_inverts_ppf(sc436, method):
    t = LookupTable.from_profile(sc436, method=method)
    q = np.linspace(0, 1, 2001)
    np.testing.assert_allclose(t.cdf(t.ppf(q)), q, atol=1e-12)


def test_published_is_step_quantile(sc436):
    t = LookupTable.from_profile(sc436, method="published")
    k = np.arange(1000)
    np.testing.assert_array_equal(t.ppf(k / 1000), t.theta_nodes[k])
    np.testing.assert_array_equal(t.theta_nodes, sc436.ppf(k / 1000))
    assert t.cdf_error() == pytest.approx(1e-3, rel=1e-9)
    with pytest.raises(ParameterError, match="no density"):
        t.pdf(0.1)


@pytest.mark.parametrize("method", METHODS)
def test_empirical_cdf_at_nodes_within_standard_error(sc436, method):
    """Empirical cdf of 2e5 samples at every measured angle within 5 standard errors."""
    t = LookupTable.from_profile(sc436, method=method)
    n = 200_000
    s = t.sample(n, rng=11)
    theta = sc436.theta_upper[:-1]
    c = sc436.cumulative[:-1]
    emp = (s[:, None] < theta[None, :]).mean(axis=0)  # P(theta < edge): bins are [a, b)
    se = np.sqrt(c * (1 - c) / n)
    assert np.all(np.abs(emp - c) <= 5 * se)


def test_pdf_integrates_to_one(sc436):
    """Density per steradian times each interval's solid-angle measure gives 1/T per interval."""
    for method in ["linear", "linear-mu", "pchip"]:
        t = LookupTable.from_profile(sc436, method=method)
        th = t.theta_nodes
        a, b = th[:-1], th[1:]
        mid = 0.5 * (a + b)
        if method == "linear":  # pdf * 2 pi sin(theta) is constant within an interval
            mass = t.pdf(mid) * 2 * np.pi * np.sin(mid) * (b - a)
        else:  # pdf is constant within an interval; ring solid angle 2 pi (cos a - cos b)
            mass = t.pdf(mid) * 2 * np.pi * (np.cos(a) - np.cos(b))
        np.testing.assert_allclose(mass, 1.0 / t.size, rtol=1e-6)
        assert mass.sum() == pytest.approx(1.0, abs=1e-9)
        assert t.pdf(-0.1) == 0 and t.pdf(t.theta_max + 0.1) == 0


def test_pchip_model_monotone_and_through_points(shipped_profiles):
    for p in shipped_profiles.values():
        m = PchipCumulative(p)
        np.testing.assert_allclose(m.cdf(p.theta_upper), p.cumulative, atol=1e-15)
        th = np.linspace(0, p.theta_max, 5001)
        assert np.all(np.diff(m.cdf(th)) >= 0)
        assert np.all(m.pdf(th) >= 0) and np.all(np.isfinite(m.pdf(th)))
        q = np.linspace(0, 1, 501)
        np.testing.assert_allclose(m.cdf(m.ppf(q)), q, atol=1e-12)


def _pchip_ppf_by_scipy(m, q):
    """The pchip inverse by bisection on scipy's own spline evaluation (64 halvings): the
    reference :meth:`PchipCumulative.ppf` evaluates the segment's cubic itself, for speed."""
    from phasedb.foundation.numerics import theta_from_one_minus_cos

    qq = np.where(np.isnan(q), 0.0, q)
    c, xn = m._c_nodes, m._x_nodes
    k = np.clip(np.searchsorted(c, qq, side="left"), 1, c.size - 1)
    lo, hi = xn[k - 1].copy(), xn[k].copy()
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        below = m._spline(mid) < qq
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    x = np.where(qq >= c[k], xn[k], hi)
    x = np.where(qq <= c[k - 1], xn[k - 1], x)
    theta = np.where(x == xn[k], m.theta_nodes[k], theta_from_one_minus_cos(x))
    theta = np.where(x == xn[k - 1], m.theta_nodes[k - 1], theta)
    return np.where(np.isnan(q), np.nan, np.minimum(theta, m.theta_max))


def test_pchip_inverse_is_bit_for_bit_the_bisection_on_scipys_spline(shipped_profiles):
    """Shipped profiles and random ones with empty bins, at random q, every measured
    cumulative and its neighbouring doubles, 0, 1 and subnormal q."""
    rng = np.random.default_rng(7)
    profiles = list(shipped_profiles.values())
    for _ in range(60):
        th = np.unique(rng.uniform(1e-3, np.pi, rng.integers(2, 30)))
        w = rng.exponential(size=th.size) * (rng.random(th.size) > 0.25)
        w[-1] += 0.1
        c = np.minimum(np.cumsum(w) / w.sum(), 1.0)
        c[-1] = 1.0
        profiles.append(Profile("random", 500.0, th, c, source="model"))
    for p in profiles:
        m = PchipCumulative(p)
        cum = p.cumulative
        q = np.concatenate([rng.random(300), cum, np.nextafter(cum, 0.0),
                            np.minimum(np.nextafter(cum, 2.0), 1.0), [0.0, 1.0, 5e-324, 1e-300]])
        got, want = m.ppf(q), _pchip_ppf_by_scipy(m, q)
        assert np.array_equal(got.view(np.int64), want.view(np.int64))
        # a scalar and a 0-d array keep their shape, with the same bits
        for one in (float(q[0]), np.float64(q[1]), np.array(q[2])):
            got1 = m.ppf(one)
            assert np.shape(got1) == () and float(got1) == float(_pchip_ppf_by_scipy(
                m, np.asarray(one, dtype=np.float64)))


@pytest.mark.parametrize("method", METHODS)
def test_sized_by_tolerance(sc436, method):
    t = LookupTable.sized(sc436, 1e-4, method=method)
    assert t.cdf_error() <= 1e-4
    # one size smaller fails (the breakpoint tables of "linear" and "linear-mu" are exact
    # at the smallest size, 2, so there is no smaller one)
    if t.size > 2:
        smaller = LookupTable.from_profile(sc436, method=method, size=t.size - 1)
        assert smaller.cdf_error() > 1e-4
    else:
        assert method in ("linear", "linear-mu") and t.cdf_error() <= 1e-15
    assert LookupTable.from_profile(sc436, method=method, tolerance=1e-4).size == t.size


def test_from_distribution_isotropic():
    """A table of a closed-form distribution: its exact bin fractions converge as T^-2."""
    d = _Isotropic()
    edges = np.radians(np.arange(0, 181, 10.0))
    truth = np.diff(d.cdf(edges))
    errs = []
    for T in (100, 200):
        t = LookupTable.from_distribution(d, method="linear-mu", size=T)
        assert t.theta_max == pytest.approx(np.pi)
        errs.append(np.max(np.abs(t.bin_fractions(edges) - truth)))
    # linear-mu reads 1 - cos theta linearly: exact for the isotropic distribution
    assert max(errs) < 1e-12
    # Read linearly in theta, a distribution with finite forward radiance (C ~ theta^2 / 4
    # near 0) is off by 1 / (4 T) in the first interval: first-order convergence.
    for T in (400, 800):
        e = LookupTable.from_distribution(d, method="linear", size=T).cdf_error(d)
        assert e * T == pytest.approx(0.25, rel=0.01)
    with pytest.raises(ParameterError, match="pchip"):
        LookupTable.from_distribution(d, method="pchip")


def test_bad_arguments(sc436):
    with pytest.raises(ParameterError, match="'linear'"):
        LookupTable.from_profile(sc436, method="cubic")
    with pytest.raises(ParameterError, match="size"):
        LookupTable.from_profile(sc436, size=1)
    with pytest.raises(ParameterError, match="size"):
        LookupTable.from_profile(sc436, size=10.5)
    with pytest.raises(ParameterError, match="either"):
        LookupTable.from_profile(sc436, size=10, tolerance=1e-3)
    with pytest.raises(ParameterError, match="tolerance"):
        LookupTable.sized(sc436, 0.0)
    with pytest.raises(ParameterError, match="dtype"):
        LookupTable.from_profile(sc436, dtype=np.int32)
    with pytest.raises(ParameterError, match="ppf"):
        LookupTable.from_distribution(object())
    with pytest.raises(PhaseDBError):
        LookupTable.from_profile("epidermis")


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.integers(0, 300), min_size=2, max_size=8).filter(lambda w: sum(w) > 0),
    st.sampled_from(METHODS),
    st.integers(2, 3000),
    st.lists(st.floats(0.0, 1.0), min_size=1, max_size=50),
)
def test_property_random_profiles(weights, method, size, qs):
    """Any valid profile, empty bins included (weight 0: ``C_i = C_(i-1)`` or ``C_0 = 0``):
    ppf monotone (to 4 ulp), in [0, theta_max], cdf(ppf(q)) ~ q; a continuous table's bin
    fractions are the profile's whatever T (an empty bin exactly 0), the published table's
    within 1/T of them with an empty bin still exactly 0, and no angle the table returns
    lies inside an empty bin."""
    w = np.array(weights, float)
    cum = np.cumsum(w) / w.sum()
    cum[-1] = 1.0
    edges = np.linspace(60.0 / len(w), 60.0, len(w))
    p = Profile("prop", 500.0, edges, cum)
    t = LookupTable.from_profile(p, method=method, size=size)
    q = np.sort(np.concatenate([qs, Q_EDGES]))
    v = t.ppf(q)
    assert np.all(v >= 0) and np.all(v <= t.theta_max)
    assert np.all(np.diff(v) >= -4 * np.spacing(t.theta_max))
    if method != "published":
        np.testing.assert_allclose(t.cdf(v), q, atol=1e-9)
    edges_rad = np.radians(np.concatenate([[0.0], edges]))
    fr = t.bin_fractions(edges_rad)
    assert np.all(fr >= 0) and fr.sum() == pytest.approx(1.0, abs=1e-12)
    want = p.bin_fractions()
    empty = want == 0
    assert np.all(fr[empty] == 0.0)
    if method == "published":
        assert np.all(np.abs(fr - want) <= 1.0 / t.size + 1e-12)
    else:
        np.testing.assert_allclose(fr, want, rtol=0, atol=1e-12)
    # The read-out itself never lands strictly inside an empty bin (a jump of the
    # quantile), on a dense q grid through the numpy loop and through the compiled core.
    qq = np.linspace(0.0, 1.0, 4001)
    for theta in (t.ppf(qq), t.sample(1 << 15, rng=3)):
        inside = (theta[:, None] > edges_rad[:-1][empty]) & (theta[:, None] < edges_rad[1:][empty])
        assert not inside.any()


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("cum", [[0.5, 0.5, 1.0], [0.0, 0.5, 1.0], [0.0, 0.0, 1.0],
                                 [0.3, 0.3, 0.3, 1.0]])
def test_empty_bins_stay_empty(method, cum):
    """A bin with ``C_i = C_(i-1)`` (or ``C_0 = 0``) holds no probability in any table:
    the table stores both limits of the angle's jump at that q, so nothing leaks into it
    (one node per distinct q leaked 1/T: cumulative [0.5, 0.5, 1] at 10/20/30 deg, linear,
    T = 16, gave bins [0.5, 0.056, 0.444], and sizing to 1e-4 took T = 9933)."""
    edges_deg = [10.0, 20.0, 30.0, 40.0][:len(cum)]
    p = Profile("gap", 500.0, edges_deg, cum)
    edges = np.radians(np.concatenate([[0.0], edges_deg]))
    want = p.bin_fractions()
    for T in (10, 20, 1000):
        t = LookupTable.from_profile(p, method=method, size=T)
        got = t.bin_fractions(edges)
        if method == "published":
            # the step table is exact where T C_i is an integer, as here
            np.testing.assert_array_equal(got, want)
        else:
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
        # sampled through the numpy loop (small call) and the compiled core (large call)
        for n in (4096, 1 << 16):
            counts = np.histogram(t.sample(n, rng=7), edges)[0]
            assert np.all(counts[want == 0] == 0)
        # the table's own density is zero inside an empty bin, and its mean cosine is the
        # profile's (exact per interval either way)
        if method != "published":
            mid = 0.5 * (edges[:-1] + edges[1:])
            assert np.all(t.pdf(mid[want == 0]) == 0)
            if method == "linear":
                assert t.mean_cosine == pytest.approx(p.mean_cosine, rel=1e-13)
    if method in ("linear", "linear-mu"):
        # exact at T = 2: sizing to any tolerance stops there
        assert LookupTable.sized(p, 1e-4, method=method).size == 2
        assert LookupTable.from_profile(p, method=method, size=16).cdf_error() < 1e-15


def test_huge_input_chunks(sc436):
    t = LookupTable.from_profile(sc436)
    q = np.random.default_rng(0).random(3 * 16384 + 17)
    np.testing.assert_array_equal(t.ppf(q), np.concatenate([t.ppf(q[:20000]), t.ppf(q[20000:])]))


def test_sample_directions(sc436):
    """Unit vectors whose angle to the incident direction follows the table's theta."""
    t = LookupTable.from_profile(sc436)
    inc = np.array([0.3, -0.2, 0.9])
    d = t.sample_directions(inc, 20_000, rng=5)
    assert d.shape == (20_000, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-14)
    n = inc / np.linalg.norm(inc)
    theta = np.arccos(np.clip(d @ n, -1, 1))
    gen = np.random.default_rng(5)
    np.testing.assert_allclose(theta, t.ppf(gen.random(20_000)), atol=2e-7)
    assert t.sample_directions(np.eye(3)).shape == (3, 3)
    # azimuth uniform: mean of the perpendicular component vanishes (5 sigma)
    perp = d - (d @ n)[:, None] * n
    se = np.sqrt((perp**2).sum(axis=1).mean() / 3 / d.shape[0])
    assert np.all(np.abs(perp.mean(axis=0)) < 5 * se)


@pytest.mark.parametrize("method", sorted(TABLE_METHODS))
def test_float32_tables_never_pass_theta_max(method):
    """float32(theta_max) rounds above theta_max for 62.5 deg; stored nodes are rounded down."""
    from phasedb import Profile

    theta = 2.5 + 5 * np.arange(13)
    cum = np.linspace(0.1, 1.0, 13)
    cum[-1] = 1.0
    p = Profile("t", 500, theta, cum)
    assert float(np.float32(p.theta_max)) > p.theta_max  # the case that matters
    t = LookupTable.from_profile(p, method=method, dtype=np.float32)
    q = np.array([0.0, 0.5, np.nextafter(1.0, 0.0), 1.0])
    assert np.all(t.ppf(q) <= p.theta_max)
    assert np.all(t.sample(50_000, rng=2) <= p.theta_max)


@pytest.mark.parametrize("method", ["published", "linear"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_compiled_loop_gives_the_numpy_bits(method, dtype):
    """The numba loop (large calls) and the numpy path give identical samples and ppf."""
    from phasedb import Profile
    from phasedb.phase.table import COMPILED_MIN_SAMPLES, compiled_affine, numpy_only

    if compiled_affine() is None:
        pytest.skip("numba missing or disabled (PHASEDB_NO_NUMBA): only the numpy path runs")
    theta = 2.5 + 5 * np.arange(13)
    cum = np.array([2.6, 16.1, 30.8, 43.6, 54.5, 63.9, 71.9, 79.0, 85.0, 90.1, 94.3, 97.8, 100.0]) / 100
    cum[-1] = 1.0
    t = LookupTable.from_profile(Profile("e", 436, theta, cum), method=method, dtype=dtype)
    n = 3 * COMPILED_MIN_SAMPLES + 17  # several chunks and a ragged end
    q = np.random.default_rng(5).random(n)
    q[:4] = [0.0, np.nextafter(1.0, 0.0), 1.0, 0.5]
    fast_sample, fast_ppf = t.sample(n, rng=9), t.ppf(q)
    with numpy_only():
        np.testing.assert_array_equal(t.sample(n, rng=9), fast_sample)
        np.testing.assert_array_equal(t.ppf(q), fast_ppf)
    assert fast_ppf[2] == t.theta_nodes[-1] and np.all(fast_ppf <= t.theta_max)


# -- breakpoints, guide table, read-out --------------------------------------------------------
@pytest.fixture(scope="module")
def epi500(db):
    p = db.profile("epidermis", 500)
    assert p.source == "interpolated"
    return p


def _exact_readout(t, q):
    """The stored-node interpolant ``n_j + (q - q_j)(n_(j+1) - n_j)/(q_(j+1) - q_j)`` in
    exact rational arithmetic, rounded once."""
    from fractions import Fraction

    qn, v = t.q_nodes, t.nodes.astype(np.float64)
    j = np.searchsorted(qn, q, side="right") - 1
    out = []
    for qq, jj in zip(q, j):
        if jj >= qn.size - 1:
            out.append(float(v[-1]))
            continue
        dv = Fraction(v[jj + 1]) - Fraction(v[jj])
        dq = Fraction(qn[jj + 1]) - Fraction(qn[jj])
        out.append(float(Fraction(v[jj]) + (Fraction(qq) - Fraction(qn[jj])) * dv / dq))
    return np.array(out)


def test_readout_within_one_ulp_of_exact(shipped_profiles, epi500):
    """n[j] + (q - q_j) s[j], no intercepts: within 1 ulp of the exact interpolant (measured
    on every shipped profile: 1 ulp; the intercept form it replaced erred by up to 12)."""
    rng = np.random.default_rng(0)
    for p in list(shipped_profiles.values()) + [epi500]:
        t = LookupTable.from_profile(p)
        q = np.concatenate([rng.random(200), np.nextafter(t.q_nodes[1:], 0.0), t.q_nodes])
        got, ref = t.ppf(q), _exact_readout(t, q)
        ulps = np.where(got == ref, 0.0, np.abs(got - ref) / np.spacing(np.abs(ref)))
        assert ulps.max() <= 1


@pytest.mark.parametrize("method", ["linear", "linear-mu", "pchip"])
def test_interpolated_profile_tables_exact_at_every_breakpoint(epi500, method):
    t = LookupTable.from_profile(epi500, method=method)
    assert t.size == 1000 and t.nodes.size > 1001  # the cumulatives off the grid added
    assert np.all(np.isin(epi500.cumulative, t.q_nodes))
    edges = np.concatenate([[0.0], epi500.theta_upper])
    np.testing.assert_allclose(t.bin_fractions(edges), epi500.bin_fractions, rtol=1e-12)
    np.testing.assert_allclose(t.cdf(epi500.theta_upper), epi500.cumulative, atol=1e-15)


def test_default_table_of_interpolated_profile_has_zero_goniometer_bias(epi500):
    from phasedb.validation.goniometer import relative_error_pct

    t = LookupTable.from_profile(epi500)
    edges = np.concatenate([[0.0], epi500.theta_upper])
    assert np.max(np.abs(relative_error_pct(t.bin_fractions(edges),
                                            epi500.bin_fractions))) < 1e-10


def test_guide_table_sampling_matches_ppf_compiled_and_numpy(epi500):
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES, numpy_only

    t = LookupTable.from_profile(epi500)
    n = 2 * COMPILED_MIN_SAMPLES + 5
    q = np.random.default_rng(1).random(n)
    q[:4] = [0.0, np.nextafter(1.0, 0.0), 1.0, epi500.cumulative[3]]
    fast = t.ppf(q)
    with numpy_only():
        slow = t.ppf(q)
        slow_sample = t.sample(n, rng=4)
    np.testing.assert_array_equal(fast, slow)
    np.testing.assert_array_equal(t.sample(n, rng=4), slow_sample)
    assert fast[3] == epi500.theta_upper[3] and fast[2] == t.theta_max


def test_sized_finds_a_table_for_1e_6(epi500, sc436):
    for p in (epi500, sc436):
        for method in ("linear", "pchip"):
            t = LookupTable.sized(p, 1e-6, method=method)
            assert t.cdf_error() <= 1e-6
    # linear tables of a profile are exact at every size: the smallest allowed size passes
    assert LookupTable.sized(epi500, 1e-6).size == 2


def test_sizing_error_prints_enough_digits():
    from phasedb.phase.table import _distinct, smallest_table

    assert _distinct(1.01e-6, 1e-6) == "1.01e-06"
    assert _distinct(1.000001e-6, 1e-6) == "1.000001e-06"
    with pytest.raises(ParameterError, match=r"error 1\.0000001e-06 at T = 8"):
        smallest_table(lambda T: T, lambda t: 1.0000001e-6, 1e-6, max_size=8,
                       what="table", target="cdf tolerance 1e-06")


def test_smallest_table_is_not_a_doubling_only_search():
    from phasedb.phase.table import smallest_table

    # errors that fail at every power of two but pass at 37: found by the scan below the
    # bisection's answer
    err = {T: 0.0 if T in (37, 45) or T >= 48 else 1.0 for T in range(2, 200)}
    assert smallest_table(lambda T: T, lambda T: err[T], 0.5, max_size=256, what="t",
                          target="x") == 37


def test_sample_directions_large_calls(sc436):
    from phasedb.phase import kernels as K
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES
    from phasedb.phase.packing import stream_key

    t = LookupTable.from_profile(sc436)
    n = COMPILED_MIN_SAMPLES + 11
    d = t.sample_directions([0.0, 0.0, 1.0], n, rng=5)
    np.testing.assert_array_equal(d, t.sample_directions([0.0, 0.0, 1.0], n, rng=5))
    # the polar angle is the table's at the stream's first uniform of each sample
    u = K.stream_uniforms(stream_key(np.random.default_rng(5)), n, 2)
    np.testing.assert_allclose(d[:, 2], np.cos(t.ppf(u[0])), rtol=0, atol=4e-16)
    d32 = t.sample_directions([0.0, 0.0, 1.0], n, rng=5, dtype=np.float32)
    assert d32.dtype == np.float32  # the single-precision pipeline, within its bound
    assert np.max(np.abs(d32 - d)) <= K.FLOAT32_DIRECTION_ERROR
    with pytest.raises(ParameterError, match="float64 or float32"):
        t.sample_directions([0.0, 0.0, 1.0], 3, dtype=np.int32)


def test_pdf_at_the_forward_direction(sc436):
    """What a renderer meets at theta = 0 (stated in LookupTable.pdf and README): a linear
    table's density per steradian is infinite there and grows as 1/sin theta just above,
    its density in theta is finite; linear-mu and pchip tables are finite per steradian,
    equal to their first interval's constant."""
    lin = LookupTable.from_profile(sc436, method="linear")
    assert np.isinf(lin.pdf(0.0))
    assert np.isfinite(lin.pdf_theta(0.0)) and lin.pdf_theta(0.0) > 0
    tiny = np.array([1e-8, 1e-6])
    np.testing.assert_allclose(lin.pdf(tiny) * 2 * np.pi * np.sin(tiny), lin.pdf_theta(tiny), rtol=1e-12)
    for method in ("linear-mu", "pchip"):
        t = LookupTable.from_profile(sc436, method=method)
        p0 = float(t.pdf(0.0))
        assert np.isfinite(p0) and p0 > 0
        assert float(t.pdf(1e-6)) == pytest.approx(p0, rel=1e-9)
        assert p0 == pytest.approx(t.q_nodes[1] / (t.nodes[1] * 2 * np.pi), rel=1e-12)


def test_table_kinds_are_one_vocabulary():
    """Every method's kind names a TABLE_KINDS entry, whose code is the packed kind; an
    unknown kind is refused with the valid names."""
    from phasedb.foundation.errors import ParameterError
    from phasedb.phase.packing import TABLE_KINDS, pack_table

    assert {m.kind for m in TABLE_METHODS.values()} == set(TABLE_KINDS)
    for name, kind in TABLE_KINDS.items():
        packed = pack_table(name, [0.0, 1.0], [0.0, 1.0], 1.0)
        assert packed.kind == kind.code
    for method in TABLE_METHODS:
        t = LookupTable.from_profile(Profile("kinds", 500.0, [10.0, 20.0, 30.0],
                                             [0.5, 0.8, 1.0]), method=method, size=4)
        assert t.packed().kind == TABLE_KINDS[TABLE_METHODS[method].kind].code
    with pytest.raises(ParameterError, match="step"):
        pack_table("linear", [0.0, 1.0], [0.0, 1.0], 1.0)
