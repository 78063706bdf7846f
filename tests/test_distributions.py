"""One interface, checked generically over every distribution (as scipy.stats checks its own).

Every distribution over the polar angle -- HenyeyGreenstein, TwoTermHG, the analytic families
(ModifiedHG, IsotropicHG, Gegenbauer, FournierForand, MieSuspension), LookupTable (each
method), Profile (each interpolation) and the export readers MitsubaTabphase and
MCXInverseCDF -- has ``pdf`` (per steradian), ``pdf_theta`` (per radian), ``cdf``, ``ppf``,
``sample(size, *, rng)``, ``sample_directions(incident, size, *, rng)``, ``mean_cosine`` and
``bin_fractions(edges)``, scalar in -> scalar out, float32 kept. The checks below use only
that interface and independent references (quadrature, KS and chi-square tests with fixed
seeds, the cdf's own definition).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from phasedb import HenyeyGreenstein, LookupTable, TwoTermHG
from phasedb.phase.fournier_forand import FournierForand
from phasedb.phase.gegenbauer import Gegenbauer
from phasedb.phase.hg_mixtures import IsotropicHG, ModifiedHG
from phasedb.foundation.errors import ParameterError
from phasedb.export.formats import export_profile, read_export


def _profile(db, interp="linear-theta"):
    return db.profile("epidermis", 436).with_interpolation(interp)


FACTORIES = {
    "hg-0.5": lambda db: HenyeyGreenstein(0.5),
    "hg-0.95": lambda db: HenyeyGreenstein(0.95),
    "hg--0.4": lambda db: HenyeyGreenstein(-0.4),
    "two-term": lambda db: TwoTermHG(0.9, -0.5, 0.8),
    "profile-linear-theta": lambda db: _profile(db),
    "profile-linear-mu": lambda db: _profile(db, "linear-mu"),
    "profile-interpolated": lambda db: db.profile("stratum_corneum", 500),
    "table-linear": lambda db: LookupTable.from_profile(_profile(db), method="linear"),
    "table-linear-mu": lambda db: LookupTable.from_profile(_profile(db), method="linear-mu"),
    "table-pchip": lambda db: LookupTable.from_profile(_profile(db), method="pchip"),
    "table-published": lambda db: LookupTable.from_profile(_profile(db), method="published"),
    "table-float32": lambda db: LookupTable.from_profile(_profile(db), dtype=np.float32),
    "table-of-hg": lambda db: LookupTable.from_distribution(HenyeyGreenstein(0.7), size=4096),
    "mitsuba": lambda db: read_export(export_profile(_profile(db), "mitsuba").text, "mitsuba")[0],
    "mcx": lambda db: read_export(export_profile(_profile(db), "mcx", size=999).text, "mcx")[0],
    "mhg": lambda db: ModifiedHG(0.15, 0.9),
    "mhg-backward": lambda db: ModifiedHG(0.6, -0.5),
    "ihg": lambda db: IsotropicHG(0.05, 0.95),
    "gk-1": lambda db: Gegenbauer(1.0, 0.85),
    "gk-small-alpha": lambda db: Gegenbauer(1e-3, 0.9),
    "gk-negative": lambda db: Gegenbauer(-0.3, -0.6),
    "ff": lambda db: FournierForand(1.08, 3.6),
    "mie": lambda db: _mie(),
}


def _mie():
    pytest.importorskip("miepython")
    from phasedb.spectral.mie_suspension import MieSuspension

    return MieSuspension(0.8, 0.4, 1.05, wavelength_nm=500.0)
DISCRETE = {"table-published"}


@pytest.fixture(scope="module", params=sorted(FACTORIES))
def case(request, db):
    return request.param, FACTORIES[request.param](db)


def _support_max(dist):
    return float(getattr(dist, "theta_max", np.pi))


def _cdf_tolerance(name):
    # The readers invert float32 nodes/values in float64; the others are exact to rounding.
    return 1e-9 if name in ("mitsuba", "mcx") else 1e-12


Q = np.concatenate([[0.0, 1e-12, 1e-6], np.linspace(0.001, 0.999, 999), [1 - 1e-9, 1.0]])


def test_cdf_of_ppf_is_q(case):
    name, dist = case
    theta = dist.ppf(Q)
    if name in DISCRETE:  # right-continuous quantile of T equally likely angles
        assert np.all(dist.cdf(theta) >= Q - 1e-15)
        assert np.all(dist.cdf_left(theta) <= Q + 1e-15)
    else:
        np.testing.assert_allclose(dist.cdf(theta), Q, rtol=0, atol=_cdf_tolerance(name))


def test_cdf_is_monotone_from_0_to_1(case):
    _, dist = case
    theta = np.linspace(0.0, np.pi, 20001)
    c = dist.cdf(theta)
    assert np.all(np.diff(c) >= 0) and c[0] >= 0 and c[-1] == 1.0
    assert dist.cdf(-0.1) == 0.0 and dist.cdf(4.0) == 1.0 and dist.cdf(_support_max(dist)) == 1.0


def _kinks(dist):
    """Angles where a density may jump or bend: the nodes the distribution is built on."""
    # quantile levels, mapped below; geometric near 0 for densities singular there
    # (Fournier-Forand's forward peak), so that every piece is smooth
    out = [np.unique(np.concatenate([np.linspace(0, 1, 2049), np.geomspace(1e-15, 1e-3, 60)]))]
    th = [getattr(dist, "theta_upper", None), getattr(dist, "theta_nodes", None)]
    for nodes in ("mu_nodes", "padded"):  # readers: grids in cos theta
        v = getattr(dist, nodes, None)
        th.append(None if v is None else np.arccos(np.clip(np.asarray(v, float), -1, 1)))
    return out, [np.asarray(t, float) for t in th if t is not None]


def _integrate(fn, dist):
    """int_0^pi fn(theta) dtheta by 8-point Gauss-Legendre between the distribution's own
    quantiles and nodes (so every piece is smooth), independent of the cdf's formulas."""
    (levels,), angles = _kinks(dist)
    b = np.unique(np.concatenate([[0.0, np.pi], dist.ppf(levels), *angles]))
    b = b[(b >= 0) & (b <= np.pi)]
    x, w = np.polynomial.legendre.leggauss(8)
    lo, hi = b[:-1, None], b[1:, None]
    t = 0.5 * (hi - lo) * x[None, :] + 0.5 * (hi + lo)
    return float(np.sum(0.5 * (hi - lo) * w[None, :] * fn(t)))


def test_both_densities_integrate_to_one(case):
    name, dist = case
    if name in DISCRETE:
        with pytest.raises(ParameterError, match="no density"):
            dist.pdf(0.1)
        return
    assert _integrate(dist.pdf_theta, dist) == pytest.approx(1.0, abs=1e-9)
    assert _integrate(lambda t: 2 * np.pi * np.sin(t) * dist.pdf(t), dist) == pytest.approx(
        1.0, abs=1e-9)
    # The two densities are one density in two measures.
    t = np.linspace(0.01, _support_max(dist) - 0.01, 101)
    np.testing.assert_allclose(dist.pdf_theta(t), 2 * np.pi * np.sin(t) * dist.pdf(t), rtol=1e-12)
    # pdf_theta is the derivative of the cdf (central differences inside smooth pieces).
    (levels,), angles = _kinks(dist)
    b = np.unique(np.concatenate([[0.0], dist.ppf(levels[::64]), *angles]))
    h = 1e-7
    mid = 0.5 * (b[:-1] + b[1:])
    mid = mid[(np.diff(b) > 100 * h) & (mid > 2 * h)][::7]
    fd = (dist.cdf(mid + h) - dist.cdf(mid - h)) / (2 * h)
    np.testing.assert_allclose(dist.pdf_theta(mid), fd, rtol=1e-5, atol=1e-5)


def _quadrature_fractions(dist, edges, pieces: int = 2000):
    """Probability of each bin from the density alone: composite 5-point Gauss-Legendre of
    ``pdf_theta`` on ``pieces`` sub-intervals per bin (independent of cdf, ppf and sampler;
    good to about 2e-5 on the profiles and the readers). A bin from 0 has its first step split
    geometrically towards 0 too, where a density may have an integrable singularity
    (Fournier-Forand's forward peak)."""
    x, w = np.polynomial.legendre.leggauss(5)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        sub = np.linspace(a, b, pieces + 1)
        if a == 0:
            sub = np.concatenate([[0.0], np.geomspace(b * 1e-12, sub[1], 400)[:-1], sub[1:]])
        mid, half = 0.5 * (sub[1:] + sub[:-1]), 0.5 * np.diff(sub)
        nodes = (mid[:, None] + half[:, None] * x[None, :]).ravel()
        dens = np.asarray(dist.pdf_theta(nodes), dtype=np.float64).reshape(-1, 5)
        out.append(np.sum(np.sum(dens * w, axis=1) * half))
    return np.array(out)


def test_samples_follow_the_cdf(case, rng):
    name, dist = case
    n = 20_000
    theta = dist.sample(n, rng=rng)
    top = _support_max(dist)
    assert theta.shape == (n,) and np.all((theta >= 0) & (theta <= top))
    # Chi-square on bins fixed in advance (equal steps of 1 - cos theta up to the support's end,
    # not chosen by the sampler's own ppf), expected counts from quadrature of the density (the
    # published table, a set of point masses, has no density: its cdf steps are used).
    edges = np.arccos(1.0 - np.linspace(0.0, 1.0 - np.cos(top), 41))
    edges[-1] = top
    if name in DISCRETE:
        p = np.diff(np.asarray(dist.cdf(edges), dtype=np.float64))
    else:
        p = _quadrature_fractions(dist, edges)
        assert p.sum() == pytest.approx(1.0, abs=5e-5), p.sum()  # the density integrates to 1
    counts = np.histogram(theta, edges)[0]
    # Merge neighbouring bins until each expects at least 20 samples (the chi-square regime).
    merged_p, merged_c, acc_p, acc_c = [], [], 0.0, 0
    for pi, ci in zip(p, counts):
        acc_p, acc_c = acc_p + pi, acc_c + ci
        if acc_p * n >= 20:
            merged_p.append(acc_p)
            merged_c.append(acc_c)
            acc_p, acc_c = 0.0, 0
    merged_p[-1] += acc_p
    merged_c[-1] += acc_c
    assert len(merged_p) >= 5, merged_p
    expected = n * np.array(merged_p) / np.sum(merged_p)
    assert stats.chisquare(merged_c, expected).pvalue > 1e-4
    if name not in DISCRETE:
        assert stats.kstest(theta, lambda t: dist.cdf(t)).pvalue > 1e-4


def test_sample_mean_cosine_matches_mean_cosine(case):
    _, dist = case
    mu = np.cos(dist.sample(200_000, rng=7))
    assert abs(mu.mean() - dist.mean_cosine) < 5 * mu.std() / np.sqrt(mu.size) + 1e-12
    # and the mean cosine is the integral of cos against the cdf: E[cos] = int cos dC.
    q = (np.arange(50_000) + 0.5) / 50_000
    assert dist.mean_cosine == pytest.approx(np.mean(np.cos(dist.ppf(q))), abs=1e-4)


def test_bin_fractions_are_cdf_differences_and_sum_to_one(case):
    name, dist = case
    edges = np.radians([0.0, 2.5, 10.0, 30.0, 62.5, 90.0, 180.0])
    f = dist.bin_fractions(edges)
    assert f.shape == (6,) and np.all(f >= 0) and f.sum() == pytest.approx(1.0, abs=1e-12)
    if name not in DISCRETE:
        np.testing.assert_allclose(f, np.diff(dist.cdf(edges)) + np.eye(6)[0] * dist.cdf(0.0),
                                   atol=1e-15)
    with pytest.raises(ParameterError, match="bin edges"):
        dist.bin_fractions([0.5, 0.1])


def test_edge_values_of_q_and_theta(case):
    name, dist = case
    tmax = _support_max(dist)
    assert dist.ppf(0.0) >= 0.0 and dist.ppf(0.0) <= dist.ppf(1e-12)
    assert 0 <= dist.ppf(np.nextafter(1.0, 0.0)) <= dist.ppf(1.0) <= tmax
    assert np.isnan(dist.ppf(np.nan)) and np.isnan(dist.cdf(np.nan))
    for bad in (-1e-12, 1 + 1e-12, np.inf):
        with pytest.raises(ParameterError, match="probabilities q"):
            dist.ppf(bad)
    assert dist.ppf(np.array([])).shape == (0,) and dist.cdf(np.array([])).shape == (0,)
    if name not in DISCRETE:
        assert dist.pdf(-0.5) == 0.0 and dist.pdf_theta(-0.5) == 0.0
        assert np.isnan(dist.pdf(np.nan)) and np.isnan(dist.pdf_theta(np.nan))
        assert dist.pdf(tmax + 0.1) == 0.0 if tmax < np.pi else True


def test_scalar_in_scalar_out_and_float32_kept(case):
    name, dist = case
    calls = [dist.cdf, dist.ppf] + ([] if name in DISCRETE else [dist.pdf, dist.pdf_theta])
    for fn in calls:
        out = fn(0.25)
        assert np.ndim(out) == 0 and not isinstance(out, np.ndarray), fn.__name__
        out32 = fn(np.float32(0.25))
        assert out32.dtype == np.float32 and np.ndim(out32) == 0, fn.__name__
        assert fn(np.float32([0.25, 0.5])).dtype == np.float32
        assert fn(np.array([0.25])).dtype == np.float64
    one = dist.sample(rng=1)
    assert np.ndim(one) == 0 and not isinstance(one, np.ndarray)
    assert isinstance(dist.mean_cosine, float)


def test_sample_directions_follow_sample(case):
    _, dist = case
    n = np.array([0.0, 0.6, 0.8])
    d = dist.sample_directions(n, 20_000, rng=3)
    assert d.shape == (20_000, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-14)
    theta = np.arccos(np.clip(d @ n, -1, 1))
    edges = np.unique(np.concatenate([[0.0], dist.ppf(np.linspace(0.1, 0.9, 9)), [np.pi]]))
    p = dist.bin_fractions(edges)
    keep = p > 0
    counts = np.histogram(theta, edges)[0]
    assert stats.chisquare(counts[keep], 20_000 * p[keep] / p[keep].sum()).pvalue > 1e-4
    # one per incident direction, and batch shapes broadcast
    assert dist.sample_directions(np.tile(n, (5, 1)), rng=1).shape == (5, 3)
    assert dist.sample_directions(n, (2, 3), rng=1).shape == (2, 3, 3)


def test_every_distribution_has_the_whole_interface(case):
    """The same names and call shapes everywhere: rng is keyword-only, size comes first."""
    import inspect

    case_name, dist = case
    for name in ("pdf", "pdf_theta", "cdf", "ppf", "sample", "sample_directions", "bin_fractions"):
        assert callable(getattr(dist, name)), name
    assert isinstance(dist.mean_cosine, float)
    for name in ("sample", "sample_directions"):
        params = inspect.signature(getattr(dist, name)).parameters
        assert params["rng"].kind is inspect.Parameter.KEYWORD_ONLY
        assert "size" in params and params["size"].default is None
    assert list(inspect.signature(dist.sample_directions).parameters)[:2] == ["incident", "size"]
    # pdf is per steradian: times the ring's 2 pi sin(theta) it is the density per radian,
    # whose integral is checked against the cdf above (a docstring saying so proves nothing).
    if case_name in DISCRETE:  # point masses: no density to compare
        return
    t = np.linspace(0.01, 0.99, 37) * _support_max(dist)
    np.testing.assert_allclose(np.asarray(dist.pdf(t)) * 2 * np.pi * np.sin(t), dist.pdf_theta(t),
                               rtol=1e-6, atol=1e-12)
