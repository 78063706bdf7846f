"""Layered-slab transport against independent references (adding-doubling, van de Hulst, the
measured bins), its energy balance, honest standard errors and bit-identical reproducibility.

Monte Carlo tests use fixed seeds and tolerances in units of the run's own standard error;
the 1e6-photon table is scripts/validate_transport.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from phasedb.phase.hg import HenyeyGreenstein, TwoTermHG
from phasedb.transport import Layer, Sample, load_result, run
from phasedb.transport.photon_loop import fresnel
from phasedb.transport.runner import batch_counts, batch_states

iadpython = pytest.importorskip("iadpython")


def slab(albedo, tau, g, n=1.0, *, mu_t=10.0, slide=None, **kw):
    """One HG slab of optical thickness ``tau`` (optionally between glass slides of index ``slide``)."""
    layers = [Layer(tau / mu_t, n, (1 - albedo) * mu_t, albedo * mu_t, f"hg:{g}")]
    if slide is not None:
        layers = [Layer(0.5, slide, 0.0, 0.0)] + layers + [Layer(0.5, slide, 0.0, 0.0)]
    return Sample(layers, **kw)


def adding_doubling(albedo, tau, g, n=1.0, slide=None):
    """Total reflectance and transmittance (iadpython, 24 quadrature points: 16 are off by
    ~1.5e-4 for mismatched slabs, 32 and more fail)."""
    s = iadpython.Sample(a=albedo, b=tau, g=g, n=n, n_above=slide or 1.0,
                         n_below=slide or 1.0, quad_pts=24)
    r, t = s.rt()[:2]
    return float(r), float(t)


# (albedo, optical thickness, g, slab index, slide index)
AD_CASES = [
    (0.9, 2.0, 0.75, 1.0, None),
    (0.5, 1.0, 0.0, 1.0, None),
    (0.99, 4.0, 0.9, 1.0, None),
    (0.9, 2.0, 0.75, 1.4, None),
    (0.5, 1.0, 0.0, 1.33, None),
    (0.95, 0.5, -0.5, 1.5, None),
    (0.99, 4.0, 0.9, 1.4, 1.5),
]


@pytest.mark.parametrize("case", AD_CASES, ids=lambda c: "a{}-b{}-g{}-n{}-s{}".format(*c))
def test_totals_match_adding_doubling(case):
    albedo, tau, g, n, slide = case
    res = run(slab(albedo, tau, g, n, slide=slide), photons=100_000, seed=11, threads=1)
    d = res.to_dict()
    r_ad, t_ad = adding_doubling(albedo, tau, g, n, slide)
    r_mc = d["specular_reflectance"] + d["diffuse_reflectance"]
    assert abs(r_mc - r_ad) < 3.5 * d["diffuse_reflectance_se"]
    assert abs(d["transmittance"] - t_ad) < 3.5 * d["transmittance_se"]


def test_van_de_hulst_slab():
    """Matched slab, albedo 0.9, optical thickness 2, g 0.75: R = 0.09739, T = 0.66096."""
    d = run(slab(0.9, 2.0, 0.75), photons=200_000, seed=3, threads=1).to_dict()
    assert d["specular_reflectance"] == 0.0
    assert abs(d["diffuse_reflectance"] - 0.09739) < 3 * d["diffuse_reflectance_se"]
    assert abs(d["transmittance"] - 0.66096) < 3 * d["transmittance_se"]


ENERGY_SAMPLES = [
    slab(0.9, 2.0, 0.75),
    slab(0.3, 5.0, 0.0, 1.5),  # strongly absorbing: roulette often
    slab(0.99, 4.0, 0.9, 1.4, slide=1.5, incidence_deg=40.0),
    Sample([Layer(0.02, 1.5, 0.5, 100.0, "two-term-hg:0.9,-0.3,0.95"),
            Layer(0.1, 1.34, 0.3, 30.0, "isotropic")], n_below=1.33,
           angle_edges_deg=(0, 10, 20, 45)),
    Sample([Layer(1.0, 1.2, 0.0, 0.0)], n_above=1.5),  # glass only: nothing scatters
]


@pytest.mark.parametrize("sample", ENERGY_SAMPLES)
def test_energy_balance_closes_to_rounding(sample):
    """Bookkeeping: every weight the kernel moves is tallied somewhere. An invariant of the
    code, not a check of its physics (a wrong Fresnel or step closes just as well); the
    totals are checked against adding-doubling, van de Hulst and the pure absorber."""
    res = run(sample, photons=5000, seed=5, threads=1)
    assert abs(res.energy_residual()[0]) < 1e-12
    d = res.to_dict()
    total = d["specular_reflectance"] + d["diffuse_reflectance"] + d["absorbed"] + d["transmittance"]
    # Roulette creates and destroys weight; only its net keeps the sum from being 1 exactly.
    assert total - d["roulette_net"] == pytest.approx(1.0, abs=1e-12)
    assert np.sum(d["absorbed_by_layer"]) == pytest.approx(d["absorbed"], abs=1e-15)


@pytest.mark.parametrize("n, tau", [(1.0, 0.7), (1.5, 0.7), (1.5, 2.0), (2.4, 0.1)])
def test_pure_absorber_follows_beer_lambert_between_fresnel_faces(n, tau, seed):
    """mu_s = 0: each crossing survives with exp(-tau) and each face reflects R = ((n - 1) /
    (n + 1))^2 at normal incidence, so T = (1 - R)^2 e^-tau / (1 - R^2 e^-2tau) and the light
    that re-emerges at the top R_d = R (1 - R)^2 e^-2tau / (1 - R^2 e^-2tau), independently
    of the kernel's own bookkeeping."""
    mu_a = 10.0
    res = run(Sample([Layer(tau / mu_a, n, mu_a, 0.0, "hg:0")]), photons=40_000, seed=seed % 2**32,
              threads=1)
    d = res.to_dict()
    r = ((n - 1.0) / (n + 1.0)) ** 2
    e = math.exp(-tau)
    t_exact = (1 - r) ** 2 * e / (1 - r * r * e * e)
    rd_exact = r * (1 - r) ** 2 * e * e / (1 - r * r * e * e)
    assert d["specular_reflectance"] == pytest.approx(r, rel=1e-12, abs=1e-300)
    assert abs(d["transmittance"] - t_exact) < 4 * d["transmittance_se"]
    if r > 0:
        assert abs(d["diffuse_reflectance"] - rd_exact) < 4 * d["diffuse_reflectance_se"]
    else:
        assert d["diffuse_reflectance"] == 0.0
    assert d["absorbed"] == pytest.approx(1 - r - t_exact - rd_exact,
                                          abs=4 * (d["transmittance_se"] + d["diffuse_reflectance_se"]))


def test_roulette_is_unbiased():
    """The weight roulette creates balances the weight it destroys, within noise."""
    res = run(slab(0.3, 5.0, 0.0, 1.5), photons=50_000, seed=8, threads=1)
    gain, gse = res.estimate("roulette_gain")
    loss, lse = res.estimate("roulette_loss")
    assert gain[0, 0] > 0 and loss[0, 0] > 0
    assert abs(gain[0, 0] - loss[0, 0]) < 4 * math.hypot(gse[0, 0], lse[0, 0])


def test_angle_bins_and_unscattered_add_up_to_the_totals():
    res = run(slab(0.9, 1.0, 0.5, 1.4), photons=20_000, seed=2, threads=1)
    d = res.to_dict()
    rba, tba = d["reflectance_by_angle"], d["transmittance_by_angle"]
    assert np.sum(rba["fraction"]) + d["unscattered_reflectance"] == pytest.approx(
        d["diffuse_reflectance"], abs=1e-13)
    assert np.sum(tba["fraction"]) + d["unscattered_transmittance"] == pytest.approx(
        d["transmittance"], abs=1e-13)
    # Unscattered transmission through a mismatched slab: exp(-tau) through two Fresnel
    # boundaries, with the internal reflections summed (a geometric series).
    r = ((1.4 - 1.0) / 2.4) ** 2
    e = math.exp(-1.0)
    t_un = (1 - r) ** 2 * e / (1 - r * r * e * e)
    assert abs(d["unscattered_transmittance"] - t_un) < 4 * d["unscattered_transmittance_se"]
    # Per steradian: the fraction over 2 pi sin(alpha_c) d alpha (MCML 1.2.2).
    e_rad = np.radians(rba["edges_deg"])
    omega = 2 * np.pi * np.sin(0.5 * (e_rad[1:] + e_rad[:-1])) * np.diff(e_rad)
    np.testing.assert_allclose(rba["per_sr"], np.asarray(rba["fraction"]) / omega)


def test_single_scattering_limit_returns_the_measured_bins(db):
    """A matched, optically thin slab (tau = 1e-3) scattering with the measured profile
    transmits, in the 13 measurement bins, the measured bin fractions."""
    prof = db.profile("epidermis", 436)
    edges = np.concatenate([[0.0], prof.theta_upper_deg])
    sample = Sample([Layer(1e-3, 1.0, 0.0, 1.0, "measured", tissue="epidermis",
                           wavelength_nm=436)], angle_edges_deg=tuple(edges))
    res = run(sample, photons=2_000_000, seed=4)
    d = res.to_dict()
    frac = np.asarray(d["transmittance_by_angle"]["fraction"])
    se = np.asarray(d["transmittance_by_angle"]["fraction_se"])
    scattered = frac.sum()
    assert scattered == pytest.approx(1 - math.exp(-1e-3), rel=0.1)
    expected = prof.bin_fractions * scattered
    chi2 = float(np.sum(((frac - expected) / se) ** 2))
    assert chi2 < 34.5  # chi-square, 13 degrees of freedom, p = 0.001
    assert d["reflectance_by_angle"]["fraction"] == pytest.approx(np.zeros(13), abs=1e-6)


def test_standard_errors_are_honest():
    """Over 20 seeds the spread of each tally matches its reported standard error."""
    sample = slab(0.9, 2.0, 0.75, 1.4)
    runs = [run(sample, photons=4000, seed=100 + s, threads=1).to_dict() for s in range(20)]
    for key in ("diffuse_reflectance", "transmittance", "absorbed"):
        x = np.array([r[key] for r in runs])
        se = np.sqrt(np.mean([r[f"{key}_se"] ** 2 for r in runs]))
        chi2 = float(np.sum((x - x.mean()) ** 2) / se**2)
        assert 6.8 < chi2 < 38.6, key  # chi-square, 19 degrees of freedom, two-sided p = 0.01


def test_same_bits_whatever_the_threads():
    sample = slab(0.9, 2.0, 0.75, 1.4)
    one = run(sample, photons=30_000, seed=9, threads=1)
    two = run(sample, photons=30_000, seed=9, threads=2)
    assert np.array_equal(one.rows, two.rows)
    assert one.to_dict()["transmittance"] == two.to_dict()["transmittance"]
    other = run(sample, photons=30_000, seed=10, threads=1)
    assert not np.array_equal(one.rows, other.rows)


def test_same_bits_on_a_dask_cluster_of_two_worker_processes():
    from phasedb.transport import local_client

    sample = Sample([Layer(0.02, 1.5, 0.5, 100.0, "measured", tissue="stratum_corneum",
                           wavelength_nm=436), Layer(0.1, 1.34, 0.3, 30.0, "hg:0.75")])
    threaded = run(sample, photons=20_000, seed=1, threads=2)
    with local_client(2) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        distributed = run(sample, photons=20_000, seed=1, client=client)
    assert np.array_equal(threaded.rows, distributed.rows)
    assert distributed.runner["workers"] == 2


def test_a_distribution_object_scatters_as_its_name():
    a = run(Sample([Layer(0.1, 1.0, 1.0, 9.0, "hg:0.75")]), photons=3000, seed=1, threads=1)
    b = run(Sample([Layer(0.1, 1.0, 1.0, 9.0, HenyeyGreenstein(0.75))]), photons=3000,
            seed=1, threads=1)
    assert np.array_equal(a.rows, b.rows)
    tt = run(Sample([Layer(0.1, 1.0, 1.0, 9.0, TwoTermHG(0.75, 0.75, 0.5))]), photons=3000,
             seed=1, threads=1)
    assert tt.energy_residual()[0] == pytest.approx(0.0, abs=1e-12)


def test_hg_fit_uses_the_fitted_g(db):
    from phasedb.phase.fit import fit_hg

    s = Sample([Layer(0.05, 1.4, 0.1, 20.0, "hg-fit", tissue="epidermis", wavelength_nm=546)])
    d = run(s, photons=1000, seed=1, threads=1).to_dict()
    assert d["layers"][0]["g"] == pytest.approx(fit_hg(db.profile("epidermis", 546)).g)
    assert d["layers"][0]["source"] == "measured"


def test_sweep_gives_every_tally_per_wavelength():
    s = Sample([Layer(0.05, 1.4, 0.1, 20.0, "measured", tissue="epidermis",
                      wavelength_nm=(400.0, 436.0))])
    d = run(s, photons=2000, seed=1, threads=1).to_dict()
    assert d["wavelengths_nm"] == pytest.approx([400.0, 436.0])
    assert len(d["transmittance"]) == 2 and len(d["transmittance_se"]) == 2
    assert np.shape(d["transmittance_by_angle"]["fraction"]) == (2, 30)
    src = [step[0]["source"] for step in d["layers"]]
    assert src == ["interpolated", "measured"]
    assert d["layers"][0][0]["estimated_error_pct"] > 0  # carried from the database


def test_hdf5_round_trip(tmp_path):
    res = run(Sample([Layer(0.1, 1.4, 1.0, 9.0, "hg:0.5")], radial_bins=10,
                     radial_max_mm=0.5), photons=2000, seed=3, threads=1)
    path = res.save(tmp_path / "r.h5")
    back = load_result(path)
    assert np.array_equal(back.rows, res.rows) and np.array_equal(back.counts, res.counts)
    a, b = res.to_dict(), back.to_dict()
    for key in ("transmittance", "diffuse_reflectance_se", "photons", "seed", "sample"):
        assert a[key] == b[key]
    assert np.array_equal(a["reflectance_by_radius"]["fraction"],
                          b["reflectance_by_radius"]["fraction"])


def test_load_refuses_what_is_not_a_result(tmp_path):
    import h5py

    from phasedb.foundation.errors import DatabaseError

    bad = tmp_path / "other.h5"
    with h5py.File(bad, "w") as f:
        f.attrs["format"] = "something"
    with pytest.raises(DatabaseError, match="not a phasedb transport result"):
        load_result(bad)
    with pytest.raises(DatabaseError, match="no transport result"):
        load_result(tmp_path / "missing.h5")


def test_radial_tally_sums_to_what_lands_inside():
    res = run(Sample([Layer(0.1, 1.0, 1.0, 9.0, "hg:0.5")], radial_bins=50,
                     radial_max_mm=100.0), photons=3000, seed=3, threads=1)
    d = res.to_dict()
    assert np.sum(d["reflectance_by_radius"]["fraction"]) == pytest.approx(
        d["diffuse_reflectance"], abs=1e-13)


def test_one_photon_and_uneven_batches():
    counts = batch_counts(1)
    assert counts.tolist() == [1]
    assert batch_counts(45, 10).tolist() == [10, 10, 10, 10, 5]
    assert batch_counts(1_000_000).tolist() == [10_000] * 100
    res = run(slab(0.9, 1.0, 0.5), photons=1, seed=0, threads=1)
    d = res.to_dict()
    assert math.isnan(d["transmittance_se"])  # one batch: no spread to estimate from
    st_ = batch_states(0, 3)
    assert st_.dtype == np.uint64 and st_.shape == (3, 4)
    np.testing.assert_array_equal(st_, batch_states(0, 3))


# -- Fresnel ---------------------------------------------------------------------------------
def _fresnel_reference(n1, n2, ca1):
    sa2 = n1 / n2 * math.sqrt(max(0.0, 1 - ca1 * ca1))
    if sa2 >= 1:
        return 1.0
    ca2 = math.sqrt(1 - sa2 * sa2)
    rs = ((n1 * ca1 - n2 * ca2) / (n1 * ca1 + n2 * ca2)) ** 2
    rp = ((n1 * ca2 - n2 * ca1) / (n1 * ca2 + n2 * ca1)) ** 2
    return 0.5 * (rs + rp)


def test_fresnel_edges():
    assert fresnel(1.0, 1.0, 0.3) == (0.0, 0.3)
    assert fresnel(1.0, 1.5, 1.0) == pytest.approx((0.04, 1.0))
    assert fresnel(1.5, 1.0, 0.5) == (1.0, 0.0)  # beyond the critical angle (cos 0.745)
    assert fresnel(1.0, 1.5, 0.0) == (1.0, 0.0)  # grazing


@settings(max_examples=200, deadline=None)
@given(st.floats(1.0, 2.5), st.floats(1.0, 2.5), st.floats(1e-5, 1 - 1e-11))
def test_fresnel_matches_the_s_and_p_formulas(n1, n2, ca1):
    r, ca2 = fresnel(n1, n2, ca1)
    assert 0.0 <= r <= 1.0
    assert r == pytest.approx(_fresnel_reference(n1, n2, ca1), abs=1e-9)
    if r < 1.0 and n1 != n2:  # reciprocity: the same reflectance from the other side
        assert fresnel(n2, n1, ca2)[0] == pytest.approx(r, abs=1e-9)


def test_glass_on_top_folds_its_reflections_into_the_specular_part():
    from phasedb.transport.geometry import geometry

    s = Sample([Layer(1.0, 1.5, 0.0, 0.0), Layer(1.0, 1.33, 1.0, 9.0, "hg:0.5")])
    r1 = (0.5 / 2.5) ** 2
    r2 = (0.17 / 2.83) ** 2
    geo = geometry(s)
    assert geo.specular == pytest.approx(r1 + (1 - r1) ** 2 * r2 / (1 - r1 * r2))
    assert geo.launch[1] == 1 and geo.launch[0] == pytest.approx(1 - geo.specular)


@settings(max_examples=25, deadline=None)
@example(albedo=0.125, tau=13.0, g=1.0, n=1.0, n_out=1.0, inc=0.0)
@given(albedo=st.floats(0.0, 1.0), tau=st.floats(1e-3, 20.0), g=st.floats(-1.0, 1.0),
       n=st.floats(1.0, 2.0), n_out=st.floats(1.0, 1.6), inc=st.floats(0.0, 89.0))
def test_energy_balance_holds_for_any_slab(albedo, tau, g, n, n_out, inc):
    s = Sample([Layer(tau / 10.0, n, (1 - albedo) * 10.0, albedo * 10.0, f"hg:{g!r}")],
               n_above=n_out, n_below=n_out, incidence_deg=inc)
    res = run(s, photons=300, seed=1, threads=1)
    assert abs(res.energy_residual()[0]) < 1e-12
    d = res.to_dict()
    # Russian roulette is unbiased, not conserving: a run's tallies may exceed the launched
    # weight by the weight roulette added to its survivors (g = 1, tau = 13 gave 1 + 2.4e-6)
    lay = res.layout()
    gain = float(res.rows[0].sum(axis=0)[lay["roulette_gain"]][0]) / res.photons
    for key in ("diffuse_reflectance", "transmittance", "absorbed", "unscattered_transmittance"):
        assert 0.0 <= d[key] <= 1.0 + gain + 1e-12


def test_a_pure_absorber_transmits_exp_minus_tau_unscattered():
    d = run(Sample([Layer(0.1, 1.0, 7.0, 0.0)]), photons=50_000, seed=6, threads=1).to_dict()
    assert d["transmittance"] == d["unscattered_transmittance"]
    p = math.exp(-0.7)
    assert abs(d["transmittance"] - p) < 4 * math.sqrt(p * (1 - p) / 50_000)
    assert d["transmittance"] + d["absorbed"] == pytest.approx(1.0, abs=1e-12)


def test_float32_and_numpy_numbers_are_accepted():
    f = np.float32
    a = run(Sample([Layer(f(0.25), f(1.5), f(0.5), f(4.0), "hg:0.5")], n_above=np.float64(1.0)),
            photons=500, seed=2, threads=1)
    b = run(Sample([Layer(0.25, 1.5, 0.5, 4.0, "hg:0.5")]), photons=500, seed=2, threads=1)
    assert np.array_equal(a.rows, b.rows)  # 0.25, 1.5, 0.5, 4.0 are exact in float32


def test_hdf5_round_trip_of_a_sweep(tmp_path):
    s = Sample([Layer(0.05, 1.4, 0.1, 20.0, "measured", tissue="epidermis",
                      wavelength_nm=(436.0, 546.0))])
    res = run(s, photons=500, seed=1, threads=1)
    back = load_result(res.save(tmp_path / "sweep.h5"))
    assert back.wavelengths_nm.tolist() == [436.0, 546.0]
    assert np.array_equal(back.to_dict()["transmittance"], res.to_dict()["transmittance"])
    assert back.layers == res.layers


@pytest.mark.parametrize("threads", [0, -2, 10_000, 1.5, True])
def test_threads_outside_what_numba_may_use_are_refused(threads):
    from phasedb.foundation.errors import ParameterError

    with pytest.raises(ParameterError, match="threads"):
        run(slab(0.9, 1.0, 0.5), photons=10, threads=threads)


def test_local_client_needs_a_positive_worker_count():
    from phasedb.foundation.errors import ParameterError
    from phasedb.transport import local_client

    with pytest.raises(ParameterError, match="workers must be an integer >= 1"):
        with local_client(0):
            pass


def test_a_changed_core_drops_the_cached_photon_loop(tmp_path):
    """numba keys a cached function on its own file; the loop inlines the core's steps."""
    import shutil
    from pathlib import Path

    from phasedb.transport import photon_loop

    run(slab(0.9, 1.0, 0.5), photons=10, threads=1)  # the loop is in numba's cache now
    cache = Path(photon_loop.trace_serial._cache._cache_path)
    for f in cache.glob("photon_loop.*.nb[ic]"):  # a copy: other tests load the real one
        shutil.copy(f, tmp_path)
    shutil.copy(cache / "photon_loop.compiled-in.sha256", tmp_path)
    assert photon_loop.drop_stale_cache(tmp_path) is False  # the core has not changed since
    (tmp_path / "photon_loop.compiled-in.sha256").write_text("another core")
    assert list(tmp_path.glob("photon_loop._trace_batch*.nbi"))
    assert photon_loop.drop_stale_cache(tmp_path) is True
    assert not list(tmp_path.glob("photon_loop.*.nb[ic]"))
    assert photon_loop.drop_stale_cache(tmp_path) is False


def test_oblique_beam_through_an_absorber_and_a_glass_plate():
    """Oblique incidence: exp(-tau / cos(theta_t)) through a matched absorber; a glass plate
    reflects 2r / (1 + r) and transmits (1 - r) / (1 + r) (incoherent multiple reflections)
    with r the Fresnel reflectance at the angle."""
    d = run(Sample([Layer(0.1, 1.0, 5.0, 0.0)], incidence_deg=60.0), photons=40_000, seed=3,
            threads=1).to_dict()
    p = math.exp(-0.5 / 0.5)
    assert abs(d["unscattered_transmittance"] - p) < 4 * math.sqrt(p * (1 - p) / 40_000)
    d = run(Sample([Layer(1.0, 1.5, 0.0, 0.0)], incidence_deg=50.0), photons=40_000, seed=3,
            threads=1).to_dict()
    r = _fresnel_reference(1.0, 1.5, math.cos(math.radians(50.0)))
    assert d["specular_reflectance"] == pytest.approx(r, rel=1e-12)
    assert abs(d["specular_reflectance"] + d["diffuse_reflectance"] - 2 * r / (1 + r)) < \
        4 * d["diffuse_reflectance_se"]
    assert abs(d["transmittance"] - (1 - r) / (1 + r)) < 4 * d["transmittance_se"]
    assert d["unscattered_transmittance"] == d["transmittance"]


def test_pieces_of_batches_give_the_bits_of_whole_batches(monkeypatch):
    """The runner traces batches in pieces (so that signals are seen between compiled
    calls); a batch's stream and row carry over, so the bits are those of whole batches."""
    import phasedb.transport.runner as runner
    s = Sample([Layer(0.5, 1.4, 0.5, 20.0, "hg:0.8"), Layer(0.3, 1.3, 0.1, 5.0, "isotropic")],
               radial_bins=5)
    counts = batch_counts(3000)
    args, _ = runner._kernel_args(s, None)
    width = runner.sample_layout(s).size
    whole = runner.trace_task(counts, batch_states(7, counts.size), args, width)
    monkeypatch.setattr(runner, "CALL_SECONDS", 1e-9)  # pieces of one photon per batch
    pieces = run(s, photons=3000, seed=7, threads=2)
    assert np.array_equal(pieces.rows[0], whole)


def test_two_layer_comparison_carries_the_truncated_hg_control(db):
    """The report's two-layer stack is traced with measured, hg-fit-truncated and hg-fit; the
    control's R_d lies far below hg-fit's (the tail beyond 62.5 deg), and the paragraph
    states the three, the decomposition and every layer's coefficients."""
    from phasedb.validation.transport_check import (TWO_LAYER_COEFFICIENTS, measured_vs_hg_fit,
                                                    two_layer_text)

    mh = measured_vs_hg_fit(20_000, 5, db)
    rd = mh["diffuse_reflectance"]
    assert rd["hg_fit_truncated"] < rd["hg_fit"] and rd["tail_diff_se"] < -3
    assert abs(rd["shape_diff_se"]) < abs(rd["diff_se"])
    assert mh["theta_max_deg"] == [62.5, 62.5]
    text = two_layer_text(mh)
    for t, d, n, mua, mus in TWO_LAYER_COEFFICIENTS:
        assert f"{1000 * d:g} um, n {n:g}, mu_a {mua:g} /mm, mu_s {mus:g} /mm" in text
    assert f"{rd['hg_fit_truncated']:.5f}" in text and f"{rd['shape_diff_se']:+.1f}" in text
    share = (rd["hg_fit"] - rd["hg_fit_truncated"]) / (rd["hg_fit"] - rd["measured"])
    assert f"the missing tail accounts for {100 * share:.0f} % and the profile's shape" in text
