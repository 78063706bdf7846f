"""Fitting HG's g to the measured profiles as docs/method.md section 4 states it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from phasedb import ParameterError, Profile
from phasedb.cli import main
from phasedb.phase.hg import HenyeyGreenstein
from phasedb.phase.fit import FIT_METRICS, FitResult, fit_hg, hg_bin_fractions

#: Published RMS fits (docs/method.md section 4), to three decimals.
PUBLISHED_RMS = {
    ("stratum_corneum", 546.0): 0.943,
    ("epidermis", 436.0): 0.761,
    ("epidermis", 546.0): 0.821,
}
#: Stratum corneum at 436 nm: 0.935 in the published summary; the minimum of the stated
#: objective on the shipped data is 0.934454 (robust to the start, the tolerances and the
#: optimiser), the 0.93445 of the published per-metric table (see SC436_TABLE4 below).
SC436_PUBLISHED, SC436_MINIMUM = 0.935, 0.934454


@pytest.mark.parametrize("key,g_pub", sorted(PUBLISHED_RMS.items()))
def test_published_rms_fits_are_reproduced_to_three_decimals(shipped_profiles, key, g_pub):
    r = fit_hg(shipped_profiles[key], "rms")
    assert r.metric == "rms"
    assert round(r.g, 3) == g_pub


def test_stratum_corneum_436_is_the_true_minimum_within_a_thousandth_of_published(shipped_profiles):
    p = shipped_profiles[("stratum_corneum", 436.0)]
    r = fit_hg(p, "rms")
    assert r.g == pytest.approx(SC436_MINIMUM, abs=2e-6)
    assert abs(r.g - SC436_PUBLISHED) < 1e-3
    # It is the minimum: the published value has a larger RMS error.
    f = 100 * p.bin_fractions
    rms = lambda g: FIT_METRICS["rms"](f, 100 * hg_bin_fractions(g, p.theta_upper))  # noqa: E731
    assert rms(r.g) < rms(SC436_PUBLISHED) and rms(r.g) <= rms(r.g + 1e-5) and rms(r.g) <= rms(r.g - 1e-5)


#: Baranoski et al.'s per-metric table (their Table 4) gives the RMS fit of stratum corneum at
#: 436 nm as 0.93445; the 0.935 of their summary table is that value rounded twice.
SC436_TABLE4 = 0.93445


def test_stratum_corneum_436_is_the_published_per_metric_value(shipped_profiles):
    assert round(fit_hg(shipped_profiles[("stratum_corneum", 436.0)], "rms").g, 5) == SC436_TABLE4
    from decimal import ROUND_HALF_UP, Decimal

    twice = Decimal(str(SC436_TABLE4)).quantize(Decimal("0.0001"), ROUND_HALF_UP)
    assert twice.quantize(Decimal("0.001"), ROUND_HALF_UP) == Decimal(str(SC436_PUBLISHED))


@pytest.mark.parametrize("metric", sorted(FIT_METRICS))
@pytest.mark.parametrize("g", [0.2, 0.75, 0.95])
def test_fit_recovers_g_from_exact_hg_data(metric, g):
    edges = np.arange(2.5, 63, 5.0)
    cum = np.cumsum(hg_bin_fractions(g, np.radians(edges)))
    cum[-1] = 1.0
    r = fit_hg(Profile("synthetic", 500.0, edges, np.minimum(cum, 1.0)), metric)
    assert r.g == pytest.approx(g, abs=1e-6) and r.error < 1e-5


def test_metrics_follow_the_formulas():
    f, fg = np.array([10.0, 30.0, 60.0]), np.array([12.0, 27.0, 61.0])
    assert FIT_METRICS["rms"](f, fg) == pytest.approx(np.sqrt((4 + 9 + 1) / 3))
    assert FIT_METRICS["abs"](f, fg) == pytest.approx(2.0)
    assert FIT_METRICS["rel"](f, fg) == pytest.approx((0.2 + 0.1 + 1 / 60) / 3 * 100)


def test_truncated_hg_bins_are_renormalised_at_the_last_edge():
    th = np.radians(np.arange(2.5, 63, 5.0))
    fr = hg_bin_fractions(0.8, th)
    assert fr.sum() == pytest.approx(1.0, abs=1e-15) and np.all(fr > 0)
    c = HenyeyGreenstein(0.8).cdf(th)
    np.testing.assert_allclose(np.cumsum(fr), c / c[-1], rtol=1e-14)
    assert np.all(np.isnan(hg_bin_fractions(-1.0, th)))  # nothing inside 62.5 deg


def _textbook_objective(p, metric, g):
    """The fit's objective for each g (array), from the textbook HG distribution of the
    cosine, ``P(cos < mu) = (1 - g^2) / (2 g) (1 / sqrt(1 + g^2 - 2 g mu) - 1 / (1 + g))``,
    written here independently of phasedb's HG."""
    g = np.asarray(g, dtype=np.float64)[:, None]
    mu = np.cos(np.radians(p.theta_upper_deg))[None, :]
    cum = 1 - (1 - g * g) / (2 * g) * (1 / np.sqrt(1 + g * g - 2 * g * mu) - 1 / (1 + g))
    fg = 100 * np.diff(np.concatenate([np.zeros((g.shape[0], 1)), cum / cum[:, -1:]], axis=1), axis=1)
    f = 100 * p.bin_fractions()[None, :]
    if metric == "rms":
        return np.sqrt(np.mean((f - fg) ** 2, axis=1))
    if metric == "abs":
        return np.mean(np.abs(f - fg), axis=1)
    return np.mean(np.abs(f - fg) / f, axis=1) * 100


def test_every_fit_is_the_minimum_of_its_objective(shipped_profiles):
    """Each fit against a scan of g every 1e-4 over (-0.99, 0.999) of the objective computed
    from the textbook formula: its error is that objective at its g, no scanned g does better,
    and its g lies within a step of the scan's best (the optimiser's success flag proves none
    of this)."""
    grid = np.arange(-0.99, 0.999, 1e-4) + 0.5e-4  # never g = 0, where the textbook form divides
    for p in shipped_profiles.values():
        for m in FIT_METRICS:
            r = fit_hg(p, m)
            assert isinstance(r, FitResult) and -1 <= r.g <= 1 and r.error > 0
            assert r.error == pytest.approx(float(_textbook_objective(p, m, [r.g])[0]), rel=1e-9)
            scan = _textbook_objective(p, m, grid)
            assert r.error <= scan.min() * (1 + 1e-9), (p.tissue, p.wavelength_nm, m)
            assert abs(r.g - grid[np.argmin(scan)]) <= 2e-4, (p.tissue, p.wavelength_nm, m)
            assert r.tissue == p.tissue and r.wavelength_nm == p.wavelength_nm
            assert r.model == HenyeyGreenstein(r.g)


def test_unknown_metric_and_empty_bins():
    p = Profile("demo", 500.0, [10.0, 20.0, 30.0], [0.5, 0.5, 1.0])
    with pytest.raises(ParameterError, match="'abs', 'rel', 'rms'"):
        fit_hg(p, "chi2")
    with pytest.raises(ParameterError, match="bin 1 .* empty"):
        fit_hg(p, "rel")
    r = fit_hg(p, "abs")  # an empty bin is fine for ABS: the fit is still its objective's minimum
    grid = np.arange(-0.99, 0.999, 1e-4) + 0.5e-4
    assert r.error == pytest.approx(float(_textbook_objective(p, "abs", [r.g])[0]), rel=1e-9)
    assert r.error <= _textbook_objective(p, "abs", grid).min() * (1 + 1e-9)


# -- command line ----------------------------------------------------------------------------
def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_fit_json_reports_the_published_value(capsys):
    code, out, err = run(capsys, "fit", "epidermis", "436", "--json")
    assert code == 0 and err == ""
    obj = json.loads(out)
    assert {"tissue", "wavelength_nm", "metric", "g", "error"} <= set(obj)
    assert obj["tissue"] == "epidermis" and obj["wavelength_nm"] == 436 and obj["metric"] == "rms"
    assert round(obj["g"], 3) == 0.761
    code, out, _ = run(capsys, "fit", "stratum_corneum", "546", "--metric", "abs")
    assert code == 0 and "abs" in out and "g = 0.94" in out


def test_cli_fit_all_is_a_json_list_of_every_tissue_wavelength_and_metric(capsys):
    code, out, _ = run(capsys, "fit", "--all", "--json")
    fits = json.loads(out)
    assert code == 0 and isinstance(fits, list) and len(fits) == 9 * 3
    keys = {(f["tissue"], f["wavelength_nm"], f["metric"]) for f in fits}
    assert len(keys) == 27
    pub = {(f["tissue"], f["wavelength_nm"]): f["g"] for f in fits if f["metric"] == "rms"}
    for (tissue, nm), g in PUBLISHED_RMS.items():
        assert round(pub[(tissue, nm)], 3) == g
    code, out, _ = run(capsys, "fit", "--all", "--json", "--metric", "rel")
    assert {f["metric"] for f in json.loads(out)} == {"rel"}


@pytest.mark.parametrize(
    "argv,fragment",
    [
        (["fit"], "needs TISSUE"),
        (["fit", "skin", "436"], "unknown tissue"),
        (["fit", "epidermis", "700"], "outside the measured range 302-546 nm"),  # 500 interpolates
        (["fit", "epidermis", "436", "--metric", "chi2"], "unknown fit metric"),
        (["fit", "--all", "epidermis"], "leave out TISSUE"),
        (["fit", "epidermis", "x"], "WAVELENGTH_NM"),
    ],
)
def test_cli_fit_user_errors(capsys, argv, fragment):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == "" and fragment in err and len(err.strip().splitlines()) == 1


def test_fit_hg_cache_returns_the_uncached_fit():
    """fit_hg remembers fits by the profile's numbers: a second fit of equal numbers is the
    same fit, and a changed profile is fitted afresh."""
    from phasedb.measured.profile import Profile
    from phasedb.phase.fit import _fit_g, fit_hg, hg_bin_fractions

    deg = np.array([10.0, 30.0, 60.0])
    cum = hg_bin_fractions(0.7, np.radians(deg)).cumsum().round(12).clip(0, 1)
    p = Profile("demo", 500.0, deg, cum)
    q = Profile("other", 510.0, deg, cum)
    r1, r2 = fit_hg(p), fit_hg(q)
    assert (r1.g, r1.error, r1.nfev) == (r2.g, r2.error, r2.nfev)
    assert (r2.tissue, r2.wavelength_nm) == ("other", 510.0)  # the profile's own labels
    theta = np.asarray(p.theta_upper, dtype=np.float64)
    f = 100.0 * np.asarray(p.bin_fractions(), dtype=np.float64)
    fresh = _fit_g.__wrapped__("rms", theta.tobytes(), f.tobytes(),
                               float(np.clip(p.mean_cosine, -0.99, 0.99)))
    assert fresh == (r1.g, r1.error, r1.success, r1.message, r1.nfev)
    cum2 = hg_bin_fractions(0.6, np.radians(deg)).cumsum().round(12).clip(0, 1)
    assert abs(fit_hg(Profile("demo", 500.0, deg, cum2)).g - 0.6) < 1e-6
