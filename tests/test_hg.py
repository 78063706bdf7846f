"""Henyey-Greenstein: exact to a few ulps for every g, the distribution interface, sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from phasedb import ParameterError
from support.hg_reference import cdf_ref, cos_ref, ppf_ref
from phasedb.phase.hg import HenyeyGreenstein, TwoTermHG

# The hard cases of HG's formulas: both deltas, 0, |g| down to 1e-300 (and subnormal), and
# g = +-(1 - 10^-k) for k = 1..15, plus the doubles next to +-1.
HARD_G = sorted(
    {0.0, 1.0, -1.0, 5e-324, -5e-324, 1e-300, -1e-300, 1e-16, 1e-6, -1e-6, 0.3, -0.5, 0.9}
    | {s * (1 - 10.0**-k) for k in range(1, 16) for s in (1, -1)}
    | {float(np.nextafter(1.0, 0.0)), -float(np.nextafter(1.0, 0.0))}
)
HARD_Q = [0.0, 5e-324, 1e-300, 1e-16, 1e-3, 0.5, 0.999, 1 - 1e-16, float(np.nextafter(1.0, 0.0)), 1.0]
HARD_THETA = [
    0.0, 5e-324, 1e-300, 1e-160, 1e-20, 1e-8, 1e-3, 0.1, 1.0, 2.0, 3.0,
    math.pi - 1e-15, float(np.nextafter(math.pi, 0.0)), math.pi,
]
PPF_ULPS = 4  # measured worst over the grid and 12000 random cases: 3
CDF_ULPS = 6  # measured worst: 5 (near cdf = 1 for g close to 1)


def ulps(value, reference) -> float:
    """Distance in units of the last place of the correctly rounded reference."""
    value, reference = float(value), float(reference)
    if value == reference:
        return 0.0
    return abs(value - reference) / float(np.spacing(abs(reference)))


def roundtrip_tolerance(dist, q, theta, k=8):
    """k ulps of q plus what k ulps of theta move the cdf by (its conditioning)."""
    dpdtheta = 2 * np.pi * np.sin(theta) * dist.pdf(theta)
    dpdtheta = np.where(np.isfinite(dpdtheta), dpdtheta, 0.0)
    return k * (np.spacing(q) + np.spacing(theta) * dpdtheta)


# -- accuracy against 50-digit references ---------------------------------------------------
@pytest.mark.parametrize("g", HARD_G)
def test_ppf_within_a_few_ulps_of_mpmath_on_the_hard_grid(g):
    hg = HenyeyGreenstein(g)
    theta = hg.ppf(np.array(HARD_Q))
    for q, th in zip(HARD_Q, theta):
        assert 0.0 <= th <= math.pi
        assert ulps(th, ppf_ref(q, g)) <= PPF_ULPS, (g, q, th, ppf_ref(q, g))


@pytest.mark.parametrize("g", HARD_G)
def test_cdf_within_a_few_ulps_of_mpmath_on_the_hard_grid(g):
    hg = HenyeyGreenstein(g)
    # The fixed angles, and the angles the hard probabilities map to.
    thetas = np.concatenate([HARD_THETA, hg.ppf(np.array(HARD_Q))])
    values = hg.cdf(thetas)
    for th, c in zip(thetas, values):
        assert 0.0 <= c <= 1.0
        assert ulps(c, cdf_ref(th, g)) <= CDF_ULPS, (g, th, c, cdf_ref(th, g))


@pytest.mark.parametrize("g", [g for g in HARD_G if g == 0 or abs(g) >= 1e-6])
def test_cosine_is_accurate_and_inside_the_unit_interval(g):
    """cos(ppf(q)) to a few ulps of max(|mu|, 1/2): near 0 it is conditioned absolutely."""
    hg = HenyeyGreenstein(g)
    mu = hg.ppf_cos(np.array(HARD_Q))
    assert np.all(np.abs(mu) <= 1.0)
    for q, m in zip(HARD_Q, mu):
        ref = cos_ref(q, g)
        assert abs(m - ref) <= 4 * np.spacing(max(abs(ref), 0.5)), (g, q, m, ref)
    v = hg.ppf_one_minus_cos(np.array(HARD_Q))
    for q, x in zip(HARD_Q, v):
        ref = 1.0 - cos_ref(q, g) if abs(cos_ref(q, g)) < 0.5 else None
        if ref is not None:
            assert abs(x - ref) <= 4 * np.spacing(1.0)


def test_one_minus_cos_keeps_relative_precision_for_tiny_angles():
    hg = HenyeyGreenstein(1 - 1e-12)
    q = np.array([1e-280, 1e-100, 1e-10, 0.5])  # v ~ 1e-24 q: representable
    v = hg.ppf_one_minus_cos(q)
    theta = hg.ppf(q)
    expect = 2 * np.sin(theta / 2) ** 2
    assert np.all(v > 0)
    np.testing.assert_allclose(v, expect, rtol=1e-14)


@settings(max_examples=150, deadline=None)
@given(
    g=st.floats(-1.0, 1.0),
    q=st.floats(0.0, 1.0),
    theta=st.floats(0.0, math.pi),
)
def test_random_cases_against_mpmath(g, q, theta):
    hg = HenyeyGreenstein(g)
    assert ulps(hg.ppf(q), ppf_ref(q, g)) <= PPF_ULPS
    assert ulps(hg.cdf(theta), cdf_ref(theta, g)) <= CDF_ULPS


# -- properties ----------------------------------------------------------------------------
g_strategy = st.one_of(
    st.floats(-1.0, 1.0),
    st.integers(1, 16).map(lambda k: 1 - 10.0**-k),
    st.integers(1, 16).map(lambda k: -(1 - 10.0**-k)),
    st.floats(1e-300, 1e-3).map(lambda x: x),
)


@settings(max_examples=200, deadline=None)
@given(g=g_strategy, q=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20))
def test_cdf_of_ppf_is_q_and_ppf_is_monotone_and_finite(g, q):
    hg = HenyeyGreenstein(g)
    q = np.sort(np.array(q))
    theta = hg.ppf(q)
    assert np.all(np.isfinite(theta)) and np.all((theta >= 0) & (theta <= np.pi))
    # Monotone up to rounding: a step back is never more than a few ulps.
    assert np.all(np.diff(theta) >= -PPF_ULPS * np.spacing(theta[1:]))
    if abs(g) < 1:
        err = np.abs(hg.cdf(theta) - q)
        assert np.all(err <= roundtrip_tolerance(hg, q, theta)), (g, q, err)


def test_ppf_is_monotone_on_a_dense_sorted_grid():
    rng = np.random.default_rng(3)
    q = np.sort(np.concatenate([rng.random(20000), 10.0 ** rng.uniform(-300, 0, 2000)]))
    for g in (0.0, 0.5, -0.5, 0.99, 1 - 1e-15, -(1 - 1e-15)):
        assert np.all(np.diff(HenyeyGreenstein(g).ppf(q)) >= 0), g


def test_deltas_and_isotropy():
    fwd, back, iso = HenyeyGreenstein(1), HenyeyGreenstein(-1), HenyeyGreenstein(0)
    q = np.array([0.0, 1e-300, 0.5, 1.0])
    assert fwd.ppf(q).tolist() == [0.0, 0.0, 0.0, 0.0]
    assert back.ppf(q).tolist() == [0.0, math.pi, math.pi, math.pi]
    assert fwd.cdf([0.0, 1e-300, 2.0]).tolist() == [1.0, 1.0, 1.0]
    assert back.cdf([0.0, 3.0, math.pi]).tolist() == [0.0, 0.0, 1.0]
    assert fwd.ppf_cos(q).tolist() == [1.0] * 4 and back.ppf_cos(q).tolist() == [1.0, -1, -1, -1]
    assert back.ppf_one_minus_cos(q).tolist() == [0.0, 2.0, 2.0, 2.0]
    # Isotropic: uniform in mu, cdf = (1 - mu)/2.
    np.testing.assert_allclose(iso.ppf_cos([0.25, 0.5, 0.75]), [0.5, 0.0, -0.5], atol=1e-16)
    np.testing.assert_allclose(iso.pdf([0.1, 2.0]), 1 / (4 * np.pi), rtol=1e-15)
    assert np.all(np.isfinite(fwd.sample(100, rng=0))) and np.all(back.sample(100, rng=0) == np.pi)


def test_ends_and_special_inputs():
    hg = HenyeyGreenstein(0.8)
    assert hg.ppf(0.0) == 0.0 and hg.ppf(1.0) == math.pi
    assert hg.ppf(np.nextafter(1.0, 0.0)) < math.pi
    assert np.isnan(hg.ppf(np.nan)) and np.isnan(hg.cdf(np.nan)) and np.isnan(hg.pdf(np.nan))
    assert hg.ppf(np.array([])).shape == (0,) and hg.cdf([]).shape == (0,)
    assert hg.cdf([-1.0, -0.0, 4.0, 1e300, np.inf]).tolist() == [0.0, 0.0, 1.0, 1.0, 1.0]
    assert hg.pdf([-1.0, 4.0, 1e300]).tolist() == [0.0, 0.0, 0.0]
    assert np.shape(hg.ppf(0.3)) == () and hg.ppf([[0.1, 0.2]]).shape == (1, 2)
    for bad in (-1e-300, 1.0000000000000002, -np.inf):
        with pytest.raises(ParameterError, match="probabilities q"):
            hg.ppf(bad)


def test_float32_in_float32_out_accurate_to_its_last_place():
    rng = np.random.default_rng(7)
    q32 = np.concatenate([
        rng.random(60).astype(np.float32),
        np.array([0, 1e-45, 1e-38, 1e-7, np.nextafter(np.float32(1), np.float32(0)), 1], np.float32),
    ])
    for g in (0.0, 0.3, 0.9, 0.99999, -0.999):
        hg = HenyeyGreenstein(g)
        th = hg.ppf(q32)
        assert th.dtype == np.float32
        for q, t in zip(q32, th):
            ref = np.float32(ppf_ref(float(q), g))
            assert abs(float(t) - float(ref)) <= float(np.spacing(np.abs(ref))), (g, q)
        c = hg.cdf(th)
        assert c.dtype == np.float32 and hg.pdf(th).dtype == np.float32
        assert hg.ppf_cos(q32).dtype == np.float32


@pytest.mark.parametrize("bad", [1.0000000000000002, -1.5, np.nan, np.inf, "x", None])
def test_invalid_g_is_a_parameter_error_naming_g(bad):
    with pytest.raises(ParameterError, match=r"\bg must"):
        HenyeyGreenstein(bad)


# -- density -------------------------------------------------------------------------------
@pytest.mark.parametrize("g", [0.0, 0.5, -0.5, 0.9, 0.99, -0.999])
def test_pdf_integrates_to_one_and_its_mean_cosine_is_g(g):
    hg = HenyeyGreenstein(g)
    pts = [1e-4, 1e-3, 1e-2, 0.1, 3.0, 3.1, 3.14]

    def dens(t):
        return float(hg.pdf(t)) * 2 * np.pi * np.sin(t)

    total = quad(dens, 0, np.pi, points=pts, limit=400, epsabs=0, epsrel=1e-12)[0]
    mean = quad(lambda t: dens(t) * np.cos(t), 0, np.pi, points=pts, limit=400, epsabs=1e-13)[0]
    assert total == pytest.approx(1.0, rel=1e-9)
    assert mean == pytest.approx(g, abs=1e-9)


@pytest.mark.parametrize("g", [0.3, -0.7, 0.99, 1 - 1e-9])
def test_pdf_is_the_derivative_of_the_cdf(g):
    hg = HenyeyGreenstein(g)
    theta = hg.ppf(np.array([0.1, 0.4, 0.7, 0.95]))
    h = 1e-6 * theta
    deriv = (hg.cdf(theta + h) - hg.cdf(theta - h)) / (2 * h)
    np.testing.assert_allclose(deriv, 2 * np.pi * np.sin(theta) * hg.pdf(theta), rtol=1e-6)


# -- sampling --------------------------------------------------------------------------------
def _cos_standard_error(g, n):
    """Standard error of the mean cosine: var(mu) = (1 + 2 g^2)/3 - g^2 for HG."""
    return math.sqrt(max((1 + 2 * g * g) / 3 - g * g, 1e-300) / n)


@pytest.mark.parametrize("g", [-0.7, 0.0, 0.3, 0.9, 0.99, 0.999999])
def test_sample_mean_cosine_is_g(g):
    n = 400_000
    hg = HenyeyGreenstein(g)
    se = _cos_standard_error(g, n)
    assert abs(np.cos(hg.sample(n, rng=11)).mean() - g) < 5 * se
    mu = hg.sample_cos(n, rng=12)
    assert np.all(np.abs(mu) <= 1) and abs(mu.mean() - g) < 5 * se


def test_sampling_is_reproducible_and_shaped():
    hg = HenyeyGreenstein(0.5)
    a, b = hg.sample((3, 4), rng=5), hg.sample((3, 4), rng=np.random.default_rng(5))
    assert a.shape == (3, 4) and np.array_equal(a, b)
    assert np.shape(hg.sample(rng=1)) == () and np.shape(hg.sample_cos(rng=1)) == ()


def test_sample_directions_are_unit_with_mean_cosine_g():
    g, n = 0.95, 200_000
    inc = np.array([0.3, -0.4, np.sqrt(1 - 0.25)])
    d = HenyeyGreenstein(g).sample_directions(inc, n, rng=3)
    assert d.shape == (n, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=4e-16)
    assert abs((d @ inc).mean() - g) < 5 * _cos_standard_error(g, n)
    many = np.tile(inc, (5, 1))
    assert HenyeyGreenstein(g).sample_directions(many, rng=1).shape == (5, 3)
    assert np.array_equal(HenyeyGreenstein(-1).sample_directions(many, rng=1), -many)
    assert np.array_equal(HenyeyGreenstein(1).sample_directions(many, rng=1), many)


def test_sample_directions_exact_for_a_needle_lobe():
    """g = 1 - 1e-12: the deviations are ~1e-12 rad and must come out to full precision."""
    hg = HenyeyGreenstein(1 - 1e-12)
    d = hg.sample_directions([0.0, 0.0, 1.0], 1000, rng=9)
    dev = np.hypot(d[:, 0], d[:, 1])  # = sin(theta) exactly for incident +z
    theta = hg.sample(1000, rng=np.random.default_rng(9))  # the same q stream (first draw)
    q = np.random.default_rng(9).random(1000)
    np.testing.assert_allclose(dev, np.sin(hg.ppf(q)), rtol=1e-14)
    assert np.all(dev > 0) and theta.shape == (1000,)
    np.testing.assert_allclose(dev, np.sin(theta), rtol=1e-14)  # theta: the same draws


# -- two-term HG -----------------------------------------------------------------------------
TWO_TERM = [(0.9, -0.5, 0.8), (0.99999, 0.2, 0.5), (-0.7, 0.95, 0.1), (0.3, 0.3, 0.4)]


@pytest.mark.parametrize("g1,g2,u", TWO_TERM)
def test_two_term_cdf_of_ppf_is_q(g1, g2, u):
    tt = TwoTermHG(g1, g2, u)
    rng = np.random.default_rng(1)
    q = np.sort(np.concatenate([np.array(HARD_Q), rng.random(300), 10.0 ** rng.uniform(-300, 0, 50)]))
    theta = tt.ppf(q)
    assert np.all(np.isfinite(theta)) and np.all(np.diff(theta) >= 0)
    assert theta[0] == 0.0 and theta[-1] == math.pi
    assert np.all(np.abs(tt.cdf(theta) - q) <= roundtrip_tolerance(tt, q, theta))


def test_two_term_with_deltas_steps_at_the_delta():
    tt = TwoTermHG(1.0, -1.0, 0.3)
    assert tt.ppf([0.0, 0.2, 0.3, 0.30000000000000004, 1.0]).tolist() == [0, 0, 0, math.pi, math.pi]
    assert tt.cdf([0.0, 1.0, math.pi]).tolist() == [0.3, 0.3, 1.0]
    tt = TwoTermHG(1.0, 0.5, 0.5)
    q = np.array([0.1, 0.5, 0.6, 0.99])
    theta = tt.ppf(q)
    assert theta[0] == 0 and theta[1] == 0 and theta[2] > 0
    c = tt.cdf(theta)
    assert np.all(c >= q - 1e-15)


@pytest.mark.parametrize("g1,g2,u", TWO_TERM + [(1.0, -1.0, 0.3)])
def test_two_term_sample_mean_cosine(g1, g2, u):
    n = 300_000
    tt = TwoTermHG(g1, g2, u)
    m2 = u * (1 + 2 * g1 * g1) / 3 + (1 - u) * (1 + 2 * g2 * g2) / 3
    se = math.sqrt((m2 - tt.mean_cosine**2) / n)
    assert abs(np.cos(tt.sample(n, rng=4)).mean() - tt.mean_cosine) < 5 * se
    assert abs(tt.sample_cos(n, rng=5).mean() - tt.mean_cosine) < 5 * se


def test_two_term_pdf_integrates_to_one_and_degenerates_to_one_lobe():
    tt = TwoTermHG(0.9, -0.5, 0.8)
    total = quad(lambda t: float(tt.pdf(t)) * 2 * np.pi * np.sin(t), 0, np.pi, points=[0.01, 0.1], limit=200)[0]
    assert total == pytest.approx(1.0, rel=1e-9)
    q = np.array([0.0, 0.3, 0.9, 1.0])
    assert np.array_equal(TwoTermHG(0.9, -0.5, 1.0).ppf(q), HenyeyGreenstein(0.9).ppf(q))
    assert np.array_equal(TwoTermHG(0.9, -0.5, 0.0).ppf(q), HenyeyGreenstein(-0.5).ppf(q))
    assert np.isnan(tt.ppf(np.nan)) and tt.ppf(np.float32(0.5)).dtype == np.float32


@pytest.mark.parametrize(
    "args,name", [((1.5, 0.0, 0.5), "g1"), ((0.0, np.nan, 0.5), "g2"), ((0.1, 0.2, 1.1), "weight")]
)
def test_two_term_validates_its_parameters(args, name):
    with pytest.raises(ParameterError, match=name):
        TwoTermHG(*args)


@pytest.mark.parametrize("g1, g2, u", TWO_TERM + [(1 - 1e-12, -0.3, 0.6), (0.9, -1.0, 0.5)])
def test_two_term_newton_keeps_the_bisection_guarantee(g1, g2, u):
    """Newton's answer is a boundary double (cdf reaches q, the double below does not),
    within a few hundred ulps of the full bisection's (measured worst: 139) where rounding
    makes the cdf non-monotone."""
    tt = TwoTermHG(g1, g2, u)
    q = np.concatenate([np.random.default_rng(2).random(3000), HARD_Q])
    lo, hi = tt._bracket(q)
    a, b = tt._newton(q, lo, hi), tt._bisect(q, lo, hi)

    def cdf_at(bits):
        return tt.cdf(np.asarray(bits, dtype=np.int64).view(np.float64))

    boundary = ((cdf_at(a) >= q) | (a == hi)) & ((a - 1 <= lo) | (cdf_at(a - 1) < q))
    assert np.all(boundary | (hi == lo))
    assert np.max(np.abs(a - b)) <= 256


@pytest.mark.parametrize("g", [0.99, 0.999, 0.9999, 1e-6, 0.0, -0.5, -0.9999, 1.0, -1.0])
def test_the_reports_exact_reference_agrees_with_mpmath(g):
    """The HG accuracy study's reference (exact fractions and decimals, no mpmath) gives the
    same doubles as the 50-digit mpmath references, on the study's own grid of q."""
    from phasedb.validation.hg_accuracy import hg_accuracy_grid
    from phasedb.validation.hg_exact import hg_cos_exact, hg_theta_exact

    for q in hg_accuracy_grid(45):
        assert hg_theta_exact(q, g) == ppf_ref(q, g), (q, g)
        assert hg_cos_exact(q, g) == cos_ref(q, g), (q, g)
