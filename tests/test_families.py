"""The analytic phase families: exact against mpmath, the compiled core, the registry, moments,
and the transport's phase strings.

The generic interface checks of every family run in tests/test_distributions.py; here each
family's own formulas meet independent references: mpmath at 50-60 digits on the textbook
forms (the closed-form inverse in ulps of the angle, the Newton inverses by the cdf's bracket
property: ``C(theta) >= q`` and ``C(theta^-) <= q`` to a few ulps), scipy quadrature for the
moments, Monte Carlo with fixed seeds and standard-error tolerances.
"""

from __future__ import annotations

import json
import math

import mpmath as mp
import numpy as np
import pytest
from scipy import integrate, stats

from phasedb.foundation.errors import ParameterError
from phasedb.phase import kernels as K
from phasedb.phase.compiled import COMPILED_MIN_SAMPLES
from phasedb.phase.families import FAMILIES, family, phase_syntax
from phasedb.phase.fournier_forand import FournierForand
from phasedb.phase.gegenbauer import Gegenbauer
from phasedb.phase.hg import HenyeyGreenstein, TwoTermHG
from phasedb.phase.hg_mixtures import IsotropicHG, ModifiedHG
from phasedb.phase.moments import (moments, one_minus_moments, profile_moments,
                                   quadrature_one_minus_moments)
from phasedb.phase.packing import LOBE_KINDS, pack_phase
from phasedb.transport import Layer, Sample, run
from phasedb.transport.sample import parse_phase

mp.mp.dps = 60
EPS = np.finfo(np.float64).eps


def _ulps(x, ref):
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    return np.abs(x - ref) / np.spacing(np.maximum(np.abs(ref), np.finfo(float).tiny))


# -- mpmath references (the textbook forms, at 60 digits) -------------------------------------

def gk_ppf_mp(alpha, g, q):
    a, g, q = mp.mpf(alpha), mp.mpf(g), mp.mpf(q)
    l1 = 2 * (mp.log1p(g) - mp.log1p(-g))
    em = mp.expm1(q * l1) if alpha == 0 else mp.expm1(-mp.log1p(q * mp.expm1(-a * l1)) / a)
    return 2 * mp.asin(mp.sqrt((1 - g) ** 2 * em / (4 * g)))


def gk_cdf_mp(alpha, g, theta):
    a, g, th = mp.mpf(alpha), mp.mpf(g), mp.mpf(theta)
    d2 = 1 + g * g - 2 * g * mp.cos(th)
    if alpha == 0:
        return mp.log(d2 / (1 - g) ** 2) / mp.log(((1 + g) / (1 - g)) ** 2)
    return (1 - ((1 - g) ** 2 / d2) ** a) / (1 - ((1 - g) / (1 + g)) ** (2 * a))


def ff_cdf_mp(n, mu, theta):
    n, mu, th = mp.mpf(n), mp.mpf(mu), mp.mpf(theta)
    nu = (3 - mu) / 2
    a = 3 * (n - 1) ** 2 / 4
    x = mp.sin(th / 2) ** 2
    if x == 0:
        return mp.mpf(0)
    d, d180 = x / a, 1 / a
    main = (1 - d ** (nu + 1) - (1 - d ** nu) * x) / ((1 - d) * d ** nu)
    return main + (1 - d180 ** nu) / (8 * (d180 - 1) * d180 ** nu) * mp.cos(th) * mp.sin(th) ** 2


def hg_cdf_mp(g, theta):
    g, mu = mp.mpf(g), mp.cos(mp.mpf(theta))
    if g == 0:
        return (1 - mu) / 2
    return (1 + g) / (2 * g) * (1 - (1 - g) / mp.sqrt(1 + g * g - 2 * g * mu))


def mixture_cdf_mp(shape, beta, g, theta):
    mu = mp.cos(mp.mpf(theta))
    second = (1 - mu ** 3) / 2 if shape == "cos2" else (1 - mu) / 2
    return (1 - mp.mpf(beta)) * hg_cdf_mp(g, theta) + mp.mpf(beta) * second


Q = [1e-300, 1e-12, 1e-6, 0.1, 0.5, 0.9, 1 - 1e-9, float(np.nextafter(1.0, 0.0))]
GK_ALPHA = [0.0, 1e-9, 1e-4, 0.5 - 1e-7, 0.5, 0.5 + 1e-7, 1.0, 2.5, -0.49]
GK_G = [1e-9, 1e-4, 0.3, 0.9, 0.999, 1 - 1e-9, -0.7]


@pytest.mark.parametrize("alpha", GK_ALPHA)
def test_gegenbauer_inverse_and_cdf_against_mpmath_in_ulps(alpha):
    """alpha near 0 and 1/2, g near 0 and 1: the closed-form inverse within a few ulps of the
    angle, except where exp of the large exponent L (up to L_1 = 4 atanh g, 43 at g = 1 - 1e-9)
    costs about L ulps; the cdf within 4 ulps."""
    th_cdf = np.array([1e-9, 1e-4, 0.1, 1.0, 2.0, 3.0, 3.14159])
    for g in GK_G:
        d = Gegenbauer(alpha, g)
        theta = d.ppf(np.array(Q))
        ref = [float(gk_ppf_mp(alpha, g, q)) for q in Q]
        l1 = 4 * math.atanh(g)
        assert np.all(_ulps(theta, ref) <= 6 + 1.1 * abs(l1)), (g, _ulps(theta, ref))
        c_ref = [float(gk_cdf_mp(alpha, g, t)) for t in th_cdf]
        assert np.all(_ulps(d.cdf(th_cdf), c_ref) <= 4), (g, _ulps(d.cdf(th_cdf), c_ref))


def test_gegenbauer_at_one_half_is_hg():
    q = np.concatenate([[0.0, 1e-300, 1e-12], np.linspace(0.01, 0.99, 99), [1 - 1e-12, 1.0]])
    theta = np.linspace(0.0, np.pi, 101)
    for g in (1e-6, 0.3, 0.9, 0.999999, -0.6):
        gk, hg = Gegenbauer(0.5, g), HenyeyGreenstein(g)
        assert np.all(_ulps(gk.ppf(q), hg.ppf(q)) <= 8)
        np.testing.assert_allclose(gk.cdf(theta), hg.cdf(theta), rtol=4 * EPS, atol=1e-300)
        np.testing.assert_allclose(gk.pdf(theta[1:-1]), hg.pdf(theta[1:-1]), rtol=1e-14)
        assert gk.mean_cosine == pytest.approx(g, rel=1e-12, abs=1e-13)


def test_gegenbauer_refuses_invalid_and_overflowing_parameters():
    for alpha, g, what in [(-0.5, 0.5, "alpha"), (1.0, 1.0, "g"), (float("nan"), 0.5, "alpha"),
                           (300.0, 0.9, "overflows"), (True, 0.5, "alpha")]:
        with pytest.raises(ParameterError, match=what):
            Gegenbauer(alpha, g)
    assert Gegenbauer(3.0, 0.0).cdf(1.0) == pytest.approx(math.sin(0.5) ** 2, rel=1e-15)


FF_PARAMS = [(1 + 1e-5, 3.001), (1 + 1e-5, 4.999), (1.05, 3.5), (1.1, 3.2), (1.2, 4.5),
             (2.0, 3.001), (2.0, 4.999)]


@pytest.mark.parametrize("n,mu", FF_PARAMS)
def test_fournier_forand_cdf_against_mpmath_in_ulps(n, mu):
    """Small angles (C ~ x^w), both sides of delta = 1 (the removable singularity), pi."""
    d = FournierForand(n, mu)
    a = 0.75 * (n - 1) ** 2
    xs = [1e-300, 1e-16, 1e-8, a * (1 - 1e-9), a * (1 + 1e-9), 0.5 * a, 0.3, 0.9, 1 - 1e-12]
    theta = np.array([2 * math.asin(math.sqrt(x)) for x in xs if x < 1] + [1e-7, 0.01, 1.0, 3.0])
    ref = [float(ff_cdf_mp(n, mu, t)) for t in theta]
    assert np.all(_ulps(d.cdf(theta), ref) <= 4), _ulps(d.cdf(theta), ref)


def _bracket_ok(cdf_mp, theta, q, k=8):
    """theta is the smallest double whose exact cdf reaches q, to k ulps of q (or the smallest
    doubles, where sin(theta / 2) underflows)."""
    hi = np.array([float(cdf_mp(t)) for t in theta])
    lo = np.array([float(cdf_mp(t)) for t in np.nextafter(theta, 0.0)])
    tol = k * np.spacing(q)
    return ((hi >= q - tol) & ((lo <= q + tol) | (theta == 0))) | (theta <= 1e-322)


@pytest.mark.parametrize("n,mu", FF_PARAMS)
def test_fournier_forand_inverse_is_the_last_double(n, mu):
    d = FournierForand(n, mu)
    q = np.array(Q[:-1] + [0.999, 0.3])
    theta = d.ppf(q)
    assert np.all(_bracket_ok(lambda t: ff_cdf_mp(n, mu, t), theta, q))
    p = pack_phase(d)  # and the compiled core's inverse, sample by sample
    theta_c = np.array([K.polar_angle(p.kind, p.real, p.index, x, 0.0) for x in q])
    assert np.all(_bracket_ok(lambda t: ff_cdf_mp(n, mu, t), theta_c, q))


@pytest.mark.parametrize("cls,shape", [(ModifiedHG, "cos2"), (IsotropicHG, "iso")])
@pytest.mark.parametrize("beta", [1e-12, 0.3, 1 - 1e-12, 1.0])
def test_mixture_inverse_is_the_last_double(cls, shape, beta):
    """beta near 0 and 1, g near 0 and 1."""
    q = np.array([1e-12, 1e-6, 0.1, 0.5, 0.9, 1 - 1e-9])
    for g in (1e-9, 0.5, 0.9, 1 - 1e-9, -0.4):
        d = cls(beta, g)
        theta = d.ppf(q)
        assert np.all(_bracket_ok(lambda t: mixture_cdf_mp(shape, beta, g, t), theta, q)), g


def test_cos_squared_shape_inverse_against_mpmath():
    """The exact 1 - mu and 1 + mu of the cos^2 lobe (no cancellation at either pole)."""
    d = ModifiedHG(1.0, 0.5)
    q = np.array([1e-300, 1e-12, 1e-6, 0.25, 0.5, 0.75, 1 - 1e-9, float(np.nextafter(1.0, 0.0))])
    ref, ref_omc, ref_sin = [], [], []
    for x in q:
        x = mp.mpf(x)
        m = mp.cbrt(1 - 2 * x) if x <= 0.5 else -mp.cbrt(2 * x - 1)
        # 1 - m and 1 + m from 1 -+ m^3 (exact identities; 60 digits would lose 1 - m itself)
        v, w = 2 * x / (1 + m + m * m), 2 * (1 - x) / (1 - m + m * m)  # 1 - mu, 1 + mu
        ref.append(float(2 * mp.atan2(mp.sqrt(v), mp.sqrt(w))))
        ref_omc.append(float(v))
        ref_sin.append(float(mp.sqrt(v * w)))
    assert np.all(_ulps(d.ppf(q), ref) <= 4)
    omc, sn = d._shape.step(q)
    assert np.all(_ulps(omc, ref_omc) <= 4) and np.all(_ulps(sn, ref_sin) <= 4)


def test_fournier_forand_density_is_non_negative_over_its_domain():
    theta = np.concatenate([np.geomspace(1e-10, 1e-2, 200), np.linspace(1e-2, np.pi, 800)])
    for n in np.linspace(1.001, 2.0, 9):
        for mu in np.linspace(3.001, 4.999, 9):
            assert np.all(FournierForand(n, mu).pdf(theta) >= 0), (n, mu)


# -- the compiled core ------------------------------------------------------------------------

ANALYTIC = {
    "mhg": ModifiedHG(0.2, 0.9),
    "ihg": IsotropicHG(0.1, 0.85),
    "gk": Gegenbauer(1.2, 0.9),
    "gk-alpha0": Gegenbauer(0.0, 0.7),
    "gk-negative": Gegenbauer(1.0, -0.6),
    "ff": FournierForand(1.1, 3.5),
}


def test_lobe_kinds_agree_with_the_compiled_core():
    for kind in range(12):
        assert bool(K.draws_lobe(kind)) == (kind in LOBE_KINDS)
        assert K.uniforms_per_sample(kind) == (3 if kind in LOBE_KINDS else 2)


@pytest.mark.parametrize("name", sorted(ANALYTIC))
def test_compiled_polar_step_matches_numpy(name):
    d = ANALYTIC[name]
    p = pack_phase(d)
    q = np.concatenate([[0.0, 1e-300, 1e-12], np.random.default_rng(4).random(500),
                        [float(np.nextafter(1.0, 0.0))]])
    lobe = np.random.default_rng(5).random(q.size)
    got = np.array([K.sample_scatter(p.kind, p.real, p.index, x, u) for x, u in zip(q, lobe)])
    if isinstance(d, (ModifiedHG, IsotropicHG)):
        second = lobe < d.beta
        omc, sn = np.empty_like(q), np.empty_like(q)
        omc[~second], sn[~second] = d._hg._scatter_step(q[~second])
        omc[second], sn[second] = d._shape.step(q[second])
        tol = 4
    elif isinstance(d, Gegenbauer):
        omc, sn = d._scatter_step(q)
        tol = 8
    else:
        # Fournier-Forand: each is the smallest double whose own cdf (libm's sine there,
        # numpy's here) reaches q; where a cdf ulp spans many angles (the back, where the
        # density is small) they may differ by many doubles, but their cdfs agree
        theta_c = np.arctan2(got[:, 1], 1.0 - got[:, 0])
        np.testing.assert_allclose(d.cdf(theta_c), d.cdf(d.ppf(q)), rtol=0, atol=4 * EPS)
        return
    assert np.all(_ulps(got[:, 0], omc) <= tol)
    assert np.all(_ulps(got[:, 1], sn) <= tol)


@pytest.mark.parametrize("name", sorted(ANALYTIC))
def test_compiled_sample_directions_follow_the_cdf(name):
    """Chi-square of the compiled directions (a call large enough for the core) on 20 bins of
    equal probability from the family's own cdf."""
    d = ANALYTIC[name]
    n = 2 * COMPILED_MIN_SAMPLES
    inc = np.array([0.0, 0.6, 0.8])
    dirs = d.sample_directions(inc, n, rng=11)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-14)
    theta = np.arccos(np.clip(dirs @ inc, -1, 1))
    edges = np.unique(np.concatenate([[0.0], d.ppf(np.linspace(0.05, 0.95, 19)), [np.pi]]))
    p = d.bin_fractions(edges)
    counts = np.histogram(theta, edges)[0]
    assert stats.chisquare(counts, n * p / p.sum()).pvalue > 1e-4
    d32 = d.sample_directions(inc, n, rng=11, dtype=np.float32)
    assert d32.dtype == np.float32 and np.all(np.abs(d32 - dirs) <= K.FLOAT32_DIRECTION_ERROR)


# -- moments ----------------------------------------------------------------------------------

def _quad_one_minus(dist):
    """1 - g_n by scipy's adaptive quadrature in theta (independent of the quantile rule)."""
    def w(theta, n):
        v = 2 * math.sin(theta / 2) ** 2
        return [v, 1.5 * v * (2 - v), v * (6 - 7.5 * v + 2.5 * v * v)][n]

    pts = [1e-8, 1e-6, 1e-4, 1e-3, 1e-2, 0.05, 0.2, 0.5, 1.0, 2.0]
    out = []
    for n in range(3):
        val = integrate.quad(lambda t: w(t, n) * float(dist.pdf_theta(t)), 0, np.pi,
                             points=pts, limit=800, epsabs=1e-14, epsrel=1e-12)[0]
        out.append(val)
    return np.array(out)


@pytest.mark.parametrize("dist", [HenyeyGreenstein(0.9), HenyeyGreenstein(-0.3),
                                  ModifiedHG(0.2, 0.9), IsotropicHG(0.05, 0.95),
                                  TwoTermHG(0.95, -0.4, 0.9)], ids=repr)
def test_closed_form_moments_match_quadrature(dist):
    closed = np.asarray(dist.one_minus_moments())
    np.testing.assert_allclose(closed, _quad_one_minus(dist), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(closed, quadrature_one_minus_moments(dist), rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("dist", [Gegenbauer(1.0, 0.8), Gegenbauer(0.2, 0.95),
                                  Gegenbauer(-0.3, 0.6), Gegenbauer(2.0, -0.5),
                                  FournierForand(1.1, 3.5), FournierForand(1.05, 4.2)], ids=repr)
def test_quadrature_moments_match_adaptive_quadrature(dist):
    np.testing.assert_allclose(quadrature_one_minus_moments(dist), _quad_one_minus(dist),
                               rtol=1e-8, atol=1e-11)


def test_gegenbauer_mean_cosine_closed_form_matches_quadrature():
    for alpha in (0.0, 0.2, 0.5, 1.0, 1.0 + 1e-9, 2.5, -0.4):
        for g in (0.05, 0.3, 0.9, 0.999, -0.7):
            d = Gegenbauer(alpha, g)
            quad = 1.0 - quadrature_one_minus_moments(d)[0]
            assert d._mean_cosine_closed() == pytest.approx(quad, abs=1e-11), (alpha, g)


def test_similarity_parameters_of_hg_and_a_needle():
    m = moments(HenyeyGreenstein(0.999999))
    assert m["gamma"] == pytest.approx(1.999999, rel=1e-14)
    assert m["delta"] == pytest.approx(1 + 0.999999 + 0.999999 ** 2, rel=1e-14)
    # the cos^2 shape alone: g2 = 2/5
    assert moments(ModifiedHG(1.0, 0.3))["g2"] == pytest.approx(0.4, abs=1e-15)
    assert np.isnan(moments(HenyeyGreenstein(1.0))["gamma"])


def test_profile_moments_with_a_tail_recover_the_full_distribution():
    """A profile made of HG truncated at 62.5 degrees, completed with that HG's tail, has
    HG's moments (up to the profile's linear interpolation between 1-degree points)."""
    from phasedb.measured.profile import Profile

    hg = HenyeyGreenstein(0.8)
    deg = np.arange(1.0, 62.6, 0.5)
    cum = hg.cdf(np.radians(deg)) / hg.cdf(np.radians(62.5))
    prof = Profile("demo", 500.0, deg, np.minimum(cum, 1.0))
    full = profile_moments(prof, tail=hg)
    inside = profile_moments(prof)
    assert full["inside_fraction"] == pytest.approx(float(hg.cdf(np.radians(62.5))))
    assert full["g"] == pytest.approx(0.8, abs=2e-4)
    assert full["gamma"] == pytest.approx(1.8, abs=2e-3)
    assert inside["theta_max_deg"] == pytest.approx(62.5) and inside["g"] > full["g"]


# -- the registry and the transport's strings ---------------------------------------------------

def test_registry_names_and_syntax():
    assert {"hg", "mhg", "ihg", "gk", "two-term-hg", "ff", "mie"} <= set(FAMILIES)
    assert phase_syntax(family("gk")) == "gk:ALPHA,G"
    assert phase_syntax(family("ff")) == "ff:N,MU"
    with pytest.raises(ParameterError, match="'mhg'"):
        family("nope")
    for entry in FAMILIES.values():
        assert len(entry.bounds) == len(entry.parameters)
        assert all(len(s) == len(entry.parameters) for s in entry.starts)


@pytest.mark.parametrize("text,expected", [
    ("mhg:0.1,0.9", ("mhg", (0.1, 0.9))), ("ihg:0.05,0.8", ("ihg", (0.05, 0.8))),
    ("gk:1.0,0.9", ("gk", (1.0, 0.9))), ("ff:1.1,3.5", ("ff", (1.1, 3.5))),
    ("mie:1.0,0.4,1.04", ("mie", (1.0, 0.4, 1.04))),
])
def test_parse_phase_reads_every_family(text, expected):
    assert parse_phase(text) == expected


@pytest.mark.parametrize("text,fragment", [
    ("gk:-0.7,0.9", "alpha must be a finite number > -1/2"),
    ("ff:0.9,3.5", "n (the particles' relative index)"),
    ("mhg:1.5,0.9", "beta"), ("gk:0.5", "needs 2 number(s): write 'gk:ALPHA,G'"),
    ("mie:1,0.4,1.0", "m_rel"), ("ff:1.1,x", "'x' is not a number"),
])
def test_parse_phase_refuses_bad_family_parameters(text, fragment):
    with pytest.raises(ParameterError, match="phase = ") as info:
        parse_phase(text)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_mie_layer_needs_a_wavelength():
    with pytest.raises(ParameterError, match="wavelength_nm is missing"):
        Sample([Layer(1.0, 1.33, 0.1, 10.0, "mie:1.0,0.4,1.04")])


def _slab(phase, **kw):
    return Sample([Layer(1.0, 1.0, 0.1, 1.8, phase, **kw)])


@pytest.mark.parametrize("text,obj", [
    ("mhg:0.1,0.8", ModifiedHG(0.1, 0.8)), ("ihg:0.1,0.8", IsotropicHG(0.1, 0.8)),
    ("gk:1.0,0.8", Gegenbauer(1.0, 0.8)), ("ff:1.1,3.5", FournierForand(1.1, 3.5)),
])
def test_transport_runs_each_family_string_as_its_object(text, obj):
    a = run(_slab(text), photons=2000, seed=9, threads=1).to_dict()
    b = run(_slab(obj), photons=2000, seed=9, threads=1).to_dict()
    for key in ("diffuse_reflectance", "transmittance", "absorbed"):
        assert a[key] == b[key] and 0 < a[key] < 1


@pytest.mark.parametrize("text", ["gk:0.5,0.75", "mhg:0,0.75", "ihg:0,0.75",
                                  "two-term-hg:0.75,0.75,0.5"])
def test_families_reduced_to_hg_reproduce_van_de_hulst(text):
    """Matched slab, albedo 0.9, optical thickness 2, HG g 0.75: R = 0.09739, T = 0.66096."""
    s = Sample([Layer(1.0, 1.0, 0.2, 1.8, text)])
    d = run(s, photons=40_000, seed=13, threads=1).to_dict()
    assert abs(d["diffuse_reflectance"] - 0.09739) < 3.5 * d["diffuse_reflectance_se"]
    assert abs(d["transmittance"] - 0.66096) < 3.5 * d["transmittance_se"]


def test_transport_runs_the_mie_suspension():
    pytest.importorskip("miepython")
    from phasedb.spectral.mie_suspension import MieSuspension

    s = _slab("mie:1.0,0.4,1.04", wavelength_nm=500.0)
    a = run(s, photons=2000, seed=9, threads=1)
    d = a.to_dict()
    assert 0 < d["transmittance"] < 1
    obj = MieSuspension(1.0, 0.4, 1.04, wavelength_nm=500.0, n_medium=1.0)
    b = run(_slab(obj), photons=2000, seed=9, threads=1).to_dict()
    assert d["transmittance"] == b["transmittance"]


# -- the Mie suspension -------------------------------------------------------------------------

def test_mie_suspension_against_the_mie_series():
    """One size (spread 0): the mean cosine is miepython's asymmetry parameter, and the
    cell-flat representation's bin fractions agree with direct quadrature of the series."""
    miepython = pytest.importorskip("miepython")
    from phasedb.spectral.mie_suspension import MieSuspension, mie_bin_fractions

    d, m, lam, n = 1.2, 1.05, 600.0, 1.33
    mie = MieSuspension(d, 0.0, m, wavelength_nm=lam, n_medium=n)
    x = math.pi * d * n / (lam / 1000.0)
    g_series = float(miepython.efficiencies_mx(m, x)[3])
    assert mie.mean_cosine == pytest.approx(g_series, abs=2e-5)
    edges = np.radians(np.arange(0.0, 181.0, 5.0))
    direct = mie_bin_fractions(d, 0.0, m, edges, wavelength_nm=lam, n_medium=n)
    # the representation's flat density within cells of 0.088 deg, against 16-node quadrature
    np.testing.assert_allclose(mie.bin_fractions(edges), direct, atol=1e-5)
    with pytest.raises(ParameterError, match="spread"):
        MieSuspension(1.0, -0.1, 1.05, wavelength_nm=500.0)


def test_changed_family_steps_drop_the_cached_core(tmp_path):
    """numba keys a cached function on its own file; sample_scatter compiles in the families'
    steps (a stale cache scattered Fournier-Forand with the previous layout of its array)."""
    import shutil
    from pathlib import Path

    from phasedb.phase import family_kernels
    from phasedb.phase.numba_cache import compiled_in_sources, drop_stale_module_cache

    assert Path(family_kernels.__file__).resolve() in compiled_in_sources(K.polar.__file__)
    p = pack_phase(FournierForand(1.1, 3.5))
    K.sample_scatter(p.kind, p.real, p.index, 0.5, 0.5)  # compiled and cached now
    cache = Path(K.sample_scatter._cache._cache_path)
    for f in cache.glob("polar.*.nb[ic]"):  # a copy: other tests load the real one
        shutil.copy(f, tmp_path)
    shutil.copy(cache / "polar.compiled-in.sha256", tmp_path)
    assert drop_stale_module_cache(K.polar, tmp_path) is False  # unchanged since
    (tmp_path / "polar.compiled-in.sha256").write_text("other steps")
    assert list(tmp_path.glob("polar.sample_scatter*.nbi"))
    assert drop_stale_module_cache(K.polar, tmp_path) is True
    assert not list(tmp_path.glob("polar.*.nb[ic]"))
    assert drop_stale_module_cache(K.polar, tmp_path) is False


# -- fits ---------------------------------------------------------------------------------------

def _synthetic(dist, deg=np.arange(2.5, 90.1, 2.5)):
    from phasedb.measured.profile import Profile
    from phasedb.phase.fit import truncated_bin_fractions

    cum = np.cumsum(truncated_bin_fractions(dist, np.radians(deg)))
    return Profile("demo", 500.0, deg, np.minimum(cum.round(13), 1.0))


@pytest.mark.parametrize("name,dist,tol", [
    ("mhg", ModifiedHG(0.2, 0.85), 1e-4), ("ihg", IsotropicHG(0.1, 0.9), 1e-4),
    ("gk", Gegenbauer(1.2, 0.8), 1e-3), ("ff", FournierForand(1.1, 3.6), 1e-3),
    ("two-term-hg", TwoTermHG(0.95, 0.3, 0.7), 1e-3),
])
def test_fit_family_recovers_the_parameters_of_its_own_profile(name, dist, tol):
    from phasedb.phase.fit import fit_family

    r = fit_family(_synthetic(dist), name)
    assert r.error < 1e-4 and not r.at_bounds
    for key, value in dist.parameters.items():
        assert r.parameters[key] == pytest.approx(value, abs=tol), key
    truth = moments(dist)
    assert r.moments["gamma"] == pytest.approx(truth["gamma"], abs=50 * tol)


def test_fit_family_hg_is_fit_hg(db):
    from phasedb.phase.fit import fit_family, fit_hg

    prof = db.profile("stratum_corneum", 546)
    for metric in ("rms", "abs", "rel"):
        a, b = fit_family(prof, "hg", metric), fit_hg(prof, metric)
        assert a.parameters["g"] == pytest.approx(b.g, abs=1e-7)
        assert a.error == pytest.approx(b.error, rel=1e-9, abs=1e-12)
        assert a.errors[metric] == a.error and set(a.errors) == {"rms", "abs", "rel"}
        assert len(a.bin_errors_pct) == prof.theta_upper.size
        assert sum(a.bin_errors_pct) == pytest.approx(0.0, abs=1e-9)  # both sum to 100 %


def test_cli_fit_family_json(capsys):
    from phasedb.cli import main

    assert main(["fit", "epidermis", "436", "--family", "gk", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["families"]) == {"hg", "gk"}
    gk = out["families"]["gk"]
    assert set(gk["parameters"]) == {"alpha", "g"}
    assert set(gk["error"]) == {"rms", "abs", "rel"}
    for key in ("g", "gamma", "delta", "bin_errors_pct"):
        assert key in gk
    assert out["best"] in out["families"]
    assert out["best_rms_pct"] == min(f["error"]["rms"] for f in out["families"].values())
    assert out["best_rms_over_hg"] == pytest.approx(out["best_rms_pct"] / out["hg_rms_pct"])
    pm = out["profile_moments"]
    assert pm["measured_range"]["theta_max_deg"] == pytest.approx(62.5)
    assert pm["measured_range"]["inside_fraction"] == 1.0
    # the tail beyond 62.5 deg lowers g (it scatters further from forward than the range)
    for name in ("hg", "gk"):
        done = pm["completed_with_tail"][name]
        assert 0 < done["inside_fraction"] < 1 and done["g"] < pm["measured_range"]["g"]
    # the existing behaviour without --family is unchanged
    assert main(["fit", "epidermis", "436", "--json"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert plain["g"] == pytest.approx(out["families"]["hg"]["parameters"]["g"], abs=1e-7)


@pytest.mark.parametrize("argv,fragment", [
    (["fit", "epidermis", "436", "--family", "nope"], "unknown phase family 'nope'"),
    (["fit", "--all", "--family", "gk"], "--family fits one profile"),
    (["fit", "--family", "gk"], "needs TISSUE and WAVELENGTH_NM"),
])
def test_cli_fit_family_errors_are_one_line(capsys, argv, fragment):
    from phasedb.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and "\n" not in err


# -- properties ---------------------------------------------------------------------------------

from hypothesis import example, given, settings, strategies as st  # noqa: E402


@pytest.mark.parametrize("alpha, g", [(0.0, 5e-324), (1.0, -5e-324), (0.5, 1e-300),
                                      (-0.4, 2.0 ** -61), (3.0, 1e-200)])
def test_gegenbauer_with_a_vanishing_g_is_the_uniform_sphere(alpha, g):
    """A subnormal or tiny g made the general forms divide subnormal numbers: ppf(0.875)
    was pi. Below 2^-60 the kernel is the uniform sphere to double precision."""
    d = Gegenbauer(alpha, g)
    q = np.array([0.0, 1e-300, 0.125, 0.5, 0.875, np.nextafter(1.0, 0.0), 1.0])
    expected = 2.0 * np.arctan2(np.sqrt(q), np.sqrt(1.0 - q))  # 1 - q is exact here
    np.testing.assert_allclose(d.ppf(q), expected, rtol=4 * EPS, atol=0)
    np.testing.assert_allclose(d.cdf(expected), q, rtol=4 * EPS, atol=0)
    np.testing.assert_allclose(d.pdf(expected), 1.0 / (4.0 * np.pi), rtol=4 * EPS)
    omc, sn = d._scatter_step(q)
    np.testing.assert_allclose(omc, 2.0 * q, rtol=4 * EPS, atol=0)
    assert d.packed().real[1] == 0.0


@settings(max_examples=60, deadline=None)
@example(alpha=0.0, g=5e-324, q=[0.875])
@given(alpha=st.floats(-0.49, 4.0), g=st.floats(-0.99, 0.999),
       q=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20))
def test_gegenbauer_cdf_inverts_ppf_for_any_parameters(alpha, g, q):
    d = Gegenbauer(alpha, g)
    q = np.array(q)
    theta = d.ppf(q)
    assert np.all((theta >= 0) & (theta <= np.pi))
    np.testing.assert_allclose(d.cdf(theta), q, atol=64 * EPS)
    omc, sn = d._scatter_step(q)
    assert np.all((omc >= 0) & (omc <= 2) & (sn >= 0) & (sn <= 1))


@settings(max_examples=40, deadline=None)
@given(beta=st.floats(1e-12, 1.0, exclude_max=True), g=st.floats(-1.0, 1.0),
       cls=st.sampled_from([ModifiedHG, IsotropicHG]),
       q=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=10))
def test_mixture_ppf_is_the_smallest_double_reaching_q(beta, g, cls, q):
    """(At beta = 0 and 1 the mixture is one lobe, inverted by its closed form instead.)"""
    d = cls(beta, g)
    q = np.array(q)
    theta = d.ppf(q)
    assert np.all((theta >= 0) & (theta <= np.pi))
    assert np.all(d.cdf(theta) >= q - 4 * EPS)
    below = np.nextafter(theta, 0.0)
    assert np.all((d.cdf(below) <= q + 4 * EPS) | (theta == 0))
