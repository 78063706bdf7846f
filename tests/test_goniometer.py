"""Goniometer: binning convention, closed-form bin fractions, BTDF, noise floor."""

from __future__ import annotations

import numpy as np
import pytest

from phasedb.foundation.errors import ParameterError
from phasedb.validation.goniometer import (
    MEASUREMENT_EDGES_DEG,
    Goniometer,
    noise_floor,
    relative_error_pct,
)
from phasedb.phase.hg import HenyeyGreenstein


def _isotropic_sample(n, rng):
    return np.arccos(1.0 - 2.0 * np.random.default_rng(rng).random(n))


def test_default_bins():
    g = Goniometer()
    assert g.n_bins == 13
    np.testing.assert_array_equal(g.bins_deg[0], [0.0, 2.5])
    np.testing.assert_array_equal(g.bins_deg[-1], [57.5, 62.5])
    np.testing.assert_array_equal(g.centres_deg, 5.0 * np.arange(13))
    a, b = np.radians(MEASUREMENT_EDGES_DEG[:-1]), np.radians(MEASUREMENT_EDGES_DEG[1:])
    np.testing.assert_allclose(g.solid_angles_sr, 2 * np.pi * (np.cos(a) - np.cos(b)), rtol=1e-12)


def test_bin_convention_half_open_last_closed():
    g = Goniometer([0.0, 10.0, 20.0])
    th = np.radians([0.0, 10.0, 20.0, 20.0000001, 5.0])
    c, n = g.counts(th)
    assert c.tolist() == [2, 2] and n == 5
    m = g.measure(th)
    assert m.n_kept == 4 and m.discarded_share == pytest.approx(0.2)
    g2 = Goniometer([5.0, 10.0])
    assert g2.counts(np.radians([1.0, 5.0, 7.0]))[0].tolist() == [2]
    with pytest.raises(ParameterError, match="NaN"):
        g.counts([0.1, np.nan])


def test_isotropic_fractions_closed_form():
    """Isotropic: F_i = (cos a - cos b) / 2 over the sphere; kept share (1 - cos 62.5)/2."""
    g = Goniometer()
    n = 2_000_000
    m = g.measure(_isotropic_sample(n, 3))
    a, b = g.edges[:-1], g.edges[1:]
    p = (np.cos(a) - np.cos(b)) / 2
    kept = p.sum()
    assert kept == pytest.approx((1 - np.cos(np.radians(62.5))) / 2)
    se_share = np.sqrt(kept * (1 - kept) / n)
    assert abs((1 - m.discarded_share) - kept) < 5 * se_share
    pk = p / kept
    se = np.sqrt(pk * (1 - pk) / m.n_kept)
    assert np.all(np.abs(m.fractions - pk) < 5 * se)
    # BTDF of isotropic fractions: F_i / (dOmega_i cos theta_i) with F_i = dOmega_i / (4 pi)
    np.testing.assert_allclose(g.btdf(p), 1 / (4 * np.pi * np.cos(np.radians(g.centres_deg))))


@pytest.mark.parametrize("gval", [0.0, 0.75, 0.93])
def test_hg_fractions_match_closed_form_cdf(gval):
    g = Goniometer()
    hg = HenyeyGreenstein(gval)
    exact, kept = g.expected_fractions(hg)
    c = hg.cdf(g.edges)
    assert kept == pytest.approx(c[-1] - c[0], rel=1e-12)
    n = 400_000
    m = g.measure(hg.sample(n, rng=8))
    se = np.sqrt(exact * (1 - exact) / m.n_kept)
    assert np.all(np.abs(m.fractions - exact) < 5 * se)
    assert abs(m.discarded_share - (1 - kept)) < 5 * np.sqrt(kept * (1 - kept) / n)


def test_relative_error_and_zero_bins():
    r = relative_error_pct([0.1, 0.3, 0.0], [0.2, 0.3, 0.0])
    assert r[0] == pytest.approx(50.0) and r[1] == 0 and np.isnan(r[2])
    with pytest.raises(ParameterError, match="shape"):
        relative_error_pct([0.1], [0.1, 0.2])


def test_noise_floor_against_multinomial_simulation(shipped_profiles):
    """The analytic expected max/avg relative errors agree with simulated multinomials."""
    p = shipped_profiles[("stratum_corneum", 436.0)].bin_fractions
    n = 100_000
    f = noise_floor(p, n)
    np.testing.assert_allclose(f.sigma_pct, 100 * np.sqrt(p * (1 - p) / n) / p)
    sims = np.random.default_rng(0).multinomial(n, p, size=4000) / n
    rel = np.abs(sims - p) / p * 100
    # standard errors of the simulated means, 5 sigma
    for stat, expect in ((rel.mean(axis=1), f.expected_avg_pct), (rel.max(axis=1), f.expected_max_pct)):
        assert abs(stat.mean() - expect) < 5 * stat.std() / np.sqrt(stat.size) + 0.03 * expect
    assert f.expected_avg_pct == pytest.approx(np.sqrt(2 / np.pi) * f.sigma_pct.mean())
    with pytest.raises(ParameterError):
        noise_floor(p, 0)


def test_bad_edges():
    for bad in ([10.0], [0.0, 5.0, 5.0], [-1.0, 5.0], [0.0, 200.0], [[0.0, 1.0]], [0.0, np.nan]):
        with pytest.raises(ParameterError, match="edges_deg"):
            Goniometer(bad)
    with pytest.raises(ParameterError, match="shape"):
        Goniometer().btdf([0.5, 0.5])
