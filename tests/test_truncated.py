"""TruncatedHG: HG restricted to [0, theta_max] and renormalised (the HG fits' own model),
checked against quadrature of HG's density, and carried by the transport as
``phase = "hg-fit-truncated"``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from phasedb.foundation.errors import ParameterError
from phasedb.phase.hg import HenyeyGreenstein
from phasedb.phase.truncated import TABLE_TOLERANCE, TruncatedHG

CUT = math.radians(62.5)


def _hg_density(g, mu):
    return (1 - g * g) / (4 * math.pi * (1 + g * g - 2 * g * mu) ** 1.5)


@pytest.mark.parametrize("g", [-0.5, 0.0, 0.3, 0.7608, 0.935, 0.99])
def test_against_quadrature_of_hg(g):
    """cdf, pdf and mean cosine against adaptive quadrature of HG's closed-form density."""
    t = TruncatedHG(g, CUT)
    mu0 = math.cos(CUT)
    pts = [max(mu0, 1 - 10 * (1 - abs(g)) ** 2), 1.0] if g > 0 else None
    kept = integrate.quad(lambda m: 2 * math.pi * _hg_density(g, m), mu0, 1.0, points=pts,
                          epsabs=1e-14, epsrel=1e-13, limit=200)[0]
    assert t.kept == pytest.approx(kept, rel=1e-10)
    for deg in (0.5, 2.5, 10.0, 30.0, 62.5):
        th = math.radians(deg)
        want = integrate.quad(lambda m: 2 * math.pi * _hg_density(g, m), math.cos(th), 1.0,
                              epsabs=1e-14, epsrel=1e-13, limit=200)[0] / kept
        assert float(t.cdf(th)) == pytest.approx(want, rel=1e-9, abs=1e-13)
        assert float(t.pdf(th)) == pytest.approx(_hg_density(g, math.cos(th)) / kept, rel=1e-12)
    mean = integrate.quad(lambda m: m * 2 * math.pi * _hg_density(g, m), mu0, 1.0, points=pts,
                          epsabs=1e-14, epsrel=1e-13, limit=200)[0] / kept
    assert t.mean_cosine == pytest.approx(mean, rel=1e-10)
    # nothing beyond the cut
    assert float(t.cdf(CUT)) == 1.0 and float(t.pdf(CUT + 1e-9)) == 0.0
    q = np.linspace(0, 1, 101)
    theta = t.ppf(q)
    assert np.all(theta <= CUT) and theta[-1] == CUT and theta[0] == 0.0
    np.testing.assert_allclose(t.cdf(theta), q, atol=1e-12)


def test_table_within_tolerance_and_edges():
    t = TruncatedHG(0.8, CUT)
    tab = t.table()
    assert tab.cdf_error() <= TABLE_TOLERANCE and tab.theta_max == pytest.approx(CUT)
    assert tab.mean_cosine == pytest.approx(t.mean_cosine, abs=2 * TABLE_TOLERANCE)
    full = TruncatedHG(0.8, math.pi)  # no truncation: HG itself
    th = np.linspace(0, math.pi, 50)
    np.testing.assert_allclose(full.cdf(th), HenyeyGreenstein(0.8).cdf(th), rtol=1e-14, atol=1e-16)
    assert np.isnan(t.cdf(np.nan)) and float(t.cdf(-1.0)) == 0.0 and float(t.cdf(4.0)) == 1.0
    for bad in (0.0, -1.0, 4.0, math.nan, "x", None):
        with pytest.raises(ParameterError, match="theta_max"):
            TruncatedHG(0.8, bad)
    with pytest.raises(ParameterError):
        TruncatedHG(1.5, CUT)
    with pytest.raises(ParameterError):
        t.ppf(1.5)
    d = t.sample_directions([0.0, 0.0, 1.0], 50000, rng=2)
    cos_cut = math.cos(CUT)
    assert np.all(d[:, 2] >= cos_cut - 1e-12)
    assert np.mean(d[:, 2]) == pytest.approx(t.mean_cosine, abs=4 * np.std(d[:, 2]) / math.sqrt(5e4))


def test_transport_hg_fit_truncated_is_the_fit_cut_at_the_last_measured_angle(db):
    """``phase = "hg-fit-truncated"``: the RMS fit's g, truncated at 62.5 deg. In the single
    scattering limit (matched slab, tau = 1e-3) nothing is reflected by one event and the
    transmitted scattered light per measurement bin is the truncated HG's bin fractions
    (chi-square on the 13 bins), unlike hg-fit, which sends light beyond 62.5 deg."""
    from scipy.stats import chi2

    from phasedb.phase.fit import fit_hg
    from phasedb.transport import Layer, Sample, run

    prof = db.profile("epidermis", 436)
    g = fit_hg(prof).g
    edges = np.concatenate([[0.0], prof.theta_upper_deg, [90.0]])
    n = 200_000
    out = {}
    for ph in ("hg-fit-truncated", "hg-fit"):
        s = Sample([Layer(1e-3, 1.0, 0.0, 1.0, ph, tissue="epidermis", wavelength_nm=436)],
                   angle_edges_deg=tuple(edges))
        out[ph] = run(s, photons=n, seed=4, db=db).to_dict()
    lay = out["hg-fit-truncated"]["layers"][0]
    assert lay["g"] == pytest.approx(g) and lay["theta_max_deg"] == 62.5
    frac = np.asarray(out["hg-fit-truncated"]["transmittance_by_angle"]["fraction"])
    scattered = frac[:-1].sum()
    assert frac[-1] == 0.0  # nothing transmitted beyond 62.5 deg
    expected = TruncatedHG(g, prof.theta_max).bin_fractions(np.radians(edges[:-1])) * scattered
    se = np.sqrt(expected / n)
    assert np.sum(((frac[:-1] - expected) / se) ** 2) < chi2.ppf(0.999, 13)
    assert out["hg-fit-truncated"]["diffuse_reflectance"] == 0.0  # one event never goes back
    assert out["hg-fit"]["diffuse_reflectance"] > 0.0
    assert np.asarray(out["hg-fit"]["transmittance_by_angle"]["fraction"])[-1] > 0.0


def test_table_is_sized_once_per_parameters():
    """Every TruncatedHG of one (g, theta_max) shares one sized table (each transport run
    packs its phases anew), and other parameters get their own, within tolerance."""
    from phasedb.phase.truncated import TABLE_TOLERANCE, TruncatedHG

    a, b = TruncatedHG(0.83, np.radians(62.5)), TruncatedHG(0.83, np.radians(62.5))
    c = TruncatedHG(0.84, np.radians(62.5))
    assert a.table() is b.table() and a.table() is not c.table()
    for d in (a, c):
        assert d.table().cdf_error(d) <= TABLE_TOLERANCE
