"""Deconvolution of thin-sample goniometry: the forward model, the tails, the inversion on
known truths, the CLI and its CSV (small photon counts, fixed seeds, tolerances from the
stated standard errors)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from phasedb.cli import main
from phasedb.deconvolve import TAIL_MODELS, GoniometerSlab, deconvolve, tail_for
from phasedb.deconvolve.forward import phase_profile, unscattered_bounds
from phasedb.deconvolve.invert import (default_tissue_name, mean_cosine_measured_range,
                                       measurement_se_from_resolution)
from phasedb.deconvolve.truths import (MEASUREMENT_EDGES_DEG, TRUTHS, simulate_measurement,
                                       truth_fractions)
from phasedb.foundation.errors import InfeasibleMeasurementError, ParameterError
from phasedb.measured.loader import load_csv
from phasedb.phase.hg import HenyeyGreenstein

EDGES = MEASUREMENT_EDGES_DEG
QUICK = dict(photons=40_000, replicates=2, perturbations=2, sensitivity=False)


@pytest.fixture(scope="module")
def hg09():
    return HenyeyGreenstein(0.9)


@pytest.fixture(scope="module")
def measured_hg09(hg09):
    """HG 0.9 seen through a matched slab of optical thickness 0.5, beam included."""
    slab = GoniometerSlab(0.5)
    return simulate_measurement(hg09, slab, photons=400_000, seed=11)


# -- the forward model -----------------------------------------------------------------------
@pytest.mark.parametrize("kw, fragment", [
    (dict(optical_thickness=-0.1), "optical_thickness"),
    (dict(optical_thickness=math.nan), "finite"),
    (dict(optical_thickness=math.inf), "finite"),
    (dict(optical_thickness=1.0, albedo=0.0), "albedo"),
    (dict(optical_thickness=1.0, albedo=1.0 + 1e-12), "albedo"),
    (dict(optical_thickness=1.0, albedo=math.nan), "albedo"),
    (dict(optical_thickness=1.0, n_sample=0.0), "n_sample"),
    (dict(optical_thickness=1.0, n_outside=-1.0), "n_outside"),
    (dict(optical_thickness=1.0, unscattered="both"), "unscattered"),
    (dict(optical_thickness="1"), "number"),
    (dict(optical_thickness=True), "number"),
])
def test_bad_slab_arguments_name_the_value(kw, fragment):
    with pytest.raises(ParameterError, match=fragment):
        GoniometerSlab(**kw)


def test_the_smallest_albedo_and_the_largest_double_below_one_are_accepted():
    assert GoniometerSlab(1.0, albedo=np.nextafter(1.0, 0.0)).albedo < 1.0
    assert GoniometerSlab(1.0, albedo=5e-324).albedo > 0.0


@pytest.mark.parametrize("n_sample", [1.0, 1.4])
def test_unscattered_expectation_matches_the_transport_tally(n_sample):
    """The exact expectation of the unscattered beam against the traced tally (the
    forward model replaces the tally by it)."""
    from phasedb.transport import run

    slab = GoniometerSlab(0.7, n_sample=n_sample)
    t_u, room = unscattered_bounds(slab)
    d = run(slab.sample("isotropic", EDGES), photons=40_000, seed=3).to_dict()
    se = math.sqrt(t_u * (1 - t_u) / 40_000)
    assert abs(d["unscattered_transmittance"] - t_u) < 4 * se
    assert room <= 1.0 - t_u and d["transmittance"] - d["unscattered_transmittance"] <= room
    if n_sample == 1.0:
        assert t_u == pytest.approx(math.exp(-0.7), rel=1e-15)


def test_a_trace_is_its_seed_and_counts_every_transmitted_photon(hg09):
    slab = GoniometerSlab(1.0)
    a = slab.trace(hg09, EDGES, photons=5000, seed=4)
    b = slab.trace(hg09, EDGES, photons=5000, seed=4)
    assert np.array_equal(a.scattered, b.scattered) and a.unscattered == b.unscattered
    assert a.fractions.sum() == pytest.approx(1.0, abs=1e-12)
    assert GoniometerSlab(1.0, unscattered="exclude").trace(
        hg09, EDGES, photons=5000, seed=4).fractions[0] < a.fractions[0]


def test_the_thin_limit_transmits_the_phase_function_itself(hg09):
    """At tau -> 0 the scattered light is tau p (1/cos theta path factor aside), so the
    profile without the beam is the phase function's measured-range fractions."""
    f = truth_fractions(hg09)
    r = GoniometerSlab(1e-3, unscattered="exclude").trace(hg09, EDGES, photons=200_000, seed=2)
    n = 200_000 * r.in_range
    se = np.sqrt(f * (1 - f) / n)
    path = 1.0 / np.cos(np.radians(0.5 * (EDGES[1:] + EDGES[:-1])))
    expected = f * path / np.sum(f * path)
    assert np.all(np.abs(r.fractions - expected) < 5 * se + 2e-3 * expected)


# -- tails ------------------------------------------------------------------------------------
@pytest.mark.parametrize("model", sorted(TAIL_MODELS))
def test_every_tail_is_a_valid_distribution_beyond_the_cut(model, hg09):
    t = tail_for(model, EDGES, truth_fractions(hg09))
    assert 0.0 <= t.fraction < 1.0
    if model == "none":
        assert t.fraction == 0.0 and t.nodes_deg.size == 0
        return
    assert t.nodes_deg[0] > EDGES[-1] and t.nodes_deg[-1] == 180.0
    assert t.cumulative[-1] == 1.0 and np.all(np.diff(t.cumulative) >= 0)
    assert -1.0 <= t.mean_cosine <= math.cos(math.radians(EDGES[-1]))
    prof = phase_profile(EDGES, truth_fractions(hg09), t)
    assert prof.theta_upper_deg[-1] == 180.0 and prof.cumulative[-1] == 1.0


def test_the_hg_tail_of_an_hg_phase_is_that_phase(hg09):
    """HG 0.9's measured-range fractions give back g = 0.9 and, anchored at the last bin,
    nearly HG's own share beyond 62.5 degrees."""
    t = tail_for("hg", EDGES, truth_fractions(hg09))
    assert t.parameter == pytest.approx(0.9, abs=1e-3)
    true_tail = 1.0 - float(hg09.cdf(math.radians(62.5)))
    assert t.fraction == pytest.approx(true_tail, rel=0.02)


def test_the_exponential_tail_never_rises_and_a_full_sphere_has_no_tail(hg09):
    from phasedb.deconvolve.tails import solid_angle_sr

    rising = solid_angle_sr(EDGES) * np.linspace(1.0, 2.0, 13)  # density per sr rises
    t = tail_for("exponential", EDGES, rising / rising.sum())
    assert t.parameter == 0.0  # clipped: a flat continuation at the last bin's density
    full = np.linspace(0.0, 180.0, 10)
    assert tail_for("hg", full, np.full(9, 1 / 9)).fraction == 0.0


def test_an_unknown_tail_lists_the_valid_ones(hg09):
    with pytest.raises(ParameterError, match="'exponential', 'hg', 'none'"):
        tail_for("gaussian", EDGES, truth_fractions(hg09))


# -- the inversion ----------------------------------------------------------------------------
def test_zero_optical_thickness_returns_the_measurement(shipped_profiles):
    prof = shipped_profiles[("epidermis", 436.0)]
    r = deconvolve(prof, 0.0)
    assert np.array_equal(r.fraction, prof.bin_fractions()) and r.iterations == 0
    assert np.array_equal(r.cumulative, prof.cumulative)
    assert r.mean_cosine_measured_range == pytest.approx(prof.mean_cosine, rel=1e-12)
    assert r.forward_check["max_abs_pp"] == 0.0


def test_a_first_bin_below_the_unscattered_beam_is_refused_in_one_line(shipped_profiles):
    prof = shipped_profiles[("epidermis", 436.0)]
    with pytest.raises(InfeasibleMeasurementError) as e:
        deconvolve(prof, 1.0)
    msg = str(e.value)
    assert "\n" not in msg and "36.8 %" in msg and "--unscattered exclude" in msg
    tau_min = float(msg.split(">= ")[1].split(",")[0])
    # exp(-tau_min) is the first bin's share at that thickness (index-matched bound)
    assert math.exp(-tau_min) == pytest.approx(0.026, rel=1e-2)


def test_hg_truth_is_recovered_within_its_stated_errors(hg09, measured_hg09):
    meas, se_meas = measured_hg09
    r = deconvolve(meas, 0.5, measurement_se=se_meas, seed=5, **QUICK)
    truth = truth_fractions(hg09)
    err = r.fraction - truth
    assert np.all(r.fraction > 0) and r.fraction.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(r.fraction_se > 0)
    # errors from the stated standard errors (two seeds: a wide margin), plus a small bias
    assert np.all(np.abs(err) <= 5 * r.fraction_se + 2e-3)
    assert 100 * np.sqrt(np.mean(err ** 2)) < 0.3
    g_true = mean_cosine_measured_range(EDGES, truth)
    assert abs(r.mean_cosine_measured_range - g_true) < 0.005
    # the measurement itself is much wider than the phase: deconvolution moved it
    assert abs(meas.mean_cosine - g_true) > 5 * abs(r.mean_cosine_measured_range - g_true)
    fc = r.forward_check
    assert fc["dof"] == 12 and fc["chi2"] < 40 and fc["max_abs_pp"] < 0.5


def test_the_standard_error_is_its_three_parts_and_the_bias_the_larger_estimate(
        hg09, measured_hg09):
    """se^2 = Monte Carlo^2 + measurement^2 + bias^2, and the bias part is at least what the
    smoothing's last step moved (the forward check's update may only raise it)."""
    meas, se_meas = measured_hg09
    r = deconvolve(meas, 0.5, measurement_se=se_meas, seed=5, **QUICK)
    parts = r.settings["fraction_se_parts"]
    assert set(parts) == {"monte_carlo", "measurement", "bias"}
    total = sum(np.asarray(v) ** 2 for v in parts.values())
    np.testing.assert_allclose(r.fraction_se ** 2, total, rtol=1e-12)
    unchecked = deconvolve(meas, 0.5, measurement_se=se_meas, seed=5, check=False, **QUICK)
    np.testing.assert_array_equal(unchecked.fraction, r.fraction)  # the check moves no answer
    assert np.all(parts["bias"] >= unchecked.settings["fraction_se_parts"]["bias"])


def test_welch_satterthwaite_degrees_of_freedom_and_the_95_interval():
    from scipy.stats import t

    from phasedb.deconvolve.invert import DeconvolutionResult, se_degrees_of_freedom

    one = np.ones(3)
    assert np.all(se_degrees_of_freedom([(one, 3)], 0 * one) == 3.0)
    assert np.all(se_degrees_of_freedom([(one, 3), (one, 3)], 0 * one) == 6.0)
    # a known part adds variance, not uncertainty: (1 + 1)^2 / (1 / 3)
    assert np.all(se_degrees_of_freedom([(one, 3)], one) == 12.0)
    # nothing estimated (one seed, no perturbations): the normal quantile
    nu = se_degrees_of_freedom([(0 * one, 0), (0 * one, -1)], one)
    assert np.all(np.isinf(nu))
    r = DeconvolutionResult(None, None, None, one, np.array([1.0, 2.0, 3.0]), None, 0, {},
                            {}, {"fraction_se_dof": np.array([3.0, np.inf, 1e9])})
    np.testing.assert_allclose(r.fraction_ci95, [t.ppf(0.975, 3), 2 * 1.959963984540054,
                                                 3 * 1.959963984540054], rtol=1e-8)


def test_the_update_bias_is_zero_where_the_check_meets_the_measurement_and_grows_with_a_miss():
    """An estimate whose traced profile is the measurement has no update to make; one whose
    traced profile misses a bin gets about that miss, scaled to the bin's fraction, as its
    bias; with the beam in the first bin, the beam's exact share is not the phase's."""
    from phasedb.deconvolve.forward import SlabReading
    from phasedb.deconvolve.invert import _update_bias_variance

    est = np.full(4, 0.25)
    scattered = np.array([0.1, 0.2, 0.3, 0.4])
    for mode in ("exclude", "include"):
        slab = GoniometerSlab(1.0, unscattered=mode)
        readings = [SlabReading(scattered, 0.3, mode == "include")] * 2
        m = readings[0].fractions
        assert np.all(_update_bias_variance(m, est, readings, slab) < 1e-30)
        miss = m.copy()
        miss[3] *= 1.04
        miss /= miss.sum()
        b2 = _update_bias_variance(miss, est, readings, slab)
        if mode == "exclude":
            # bin 3's ratio rises by about 4 %, the others fall by the renormalisation
            assert np.sqrt(b2[3]) == pytest.approx(0.25 * 0.04 * (1 - 0.25), rel=0.15)
            assert np.argmax(b2) == 3
        else:  # the beam's share is taken out of bin 0 first: its scattered part moves too
            assert b2[3] > 1e-6 and b2[0] > 1e-6 and b2[1] < 1e-6


def test_the_forward_check_counts_the_measurements_own_noise(measured_hg09):
    """The same estimate checked against a measurement said to be noisier has a smaller
    chi-square (the true phase's forward profile differs from the data by their noise)."""
    meas, se_meas = measured_hg09
    quiet = deconvolve(meas, 0.5, measurement_se=se_meas, seed=5, check=False, **QUICK)
    from phasedb.deconvolve.invert import _forward_check

    est, tail = quiet.fraction, quiet.tail
    args = (meas.bin_fractions(), None, est, tail, quiet.slab, quiet.edges_deg, 40_000, 2,
            [3, 4, 5, 6], 1)
    low = _forward_check(args[0], se_meas ** 2, *args[2:])
    high = _forward_check(args[0], 4 * se_meas ** 2, *args[2:])
    assert high["chi2"] < low["chi2"] and high["max_abs_pp"] == low["max_abs_pp"]


def test_the_same_seed_gives_the_same_answer(measured_hg09):
    meas, se = measured_hg09
    kw = dict(photons=10_000, replicates=1, perturbations=0, sensitivity=False, seed=9)
    a, b = deconvolve(meas, 0.5, **kw), deconvolve(meas, 0.5, **kw)
    assert np.array_equal(a.fraction, b.fraction) and a.iterations == b.iterations


def test_tail_sensitivity_reports_every_other_model(measured_hg09):
    meas, se = measured_hg09
    r = deconvolve(meas, 0.5, photons=10_000, replicates=1, perturbations=0, seed=1)
    assert set(r.tail_sensitivity) == set(TAIL_MODELS) - {"hg"}
    none = r.tail_sensitivity["none"]
    assert none["tail_fraction"] == 0.0 and none["max_abs_pp"] > 0


def test_bad_inversion_arguments(measured_hg09):
    meas, _ = measured_hg09
    for kw, frag in [(dict(replicates=0), "replicates"), (dict(photons=0), "photons"),
                     (dict(tail="flat"), "tail model"), (dict(seed=-1), "seed"),
                     (dict(measurement_se=[0.1]), "measurement_se"),
                     (dict(smoothing="auto"), "discrepancy"), (dict(smoothing=-1.0), "smoothing"),
                     (dict(smoothing=math.nan), "smoothing")]:
        with pytest.raises(ParameterError, match=frag):
            deconvolve(meas, 0.5, **kw)
    with pytest.raises(ParameterError, match="Profile"):
        deconvolve(np.ones(13) / 13, 0.5)


def test_rounding_noise_of_the_cumulative():
    from phasedb.measured.profile import Profile

    p = Profile("x", 500.0, [10.0, 20.0, 30.0], [0.2, 0.7, 1.0])
    se = measurement_se_from_resolution(p, 0.1)
    r = 1e-3 / math.sqrt(12)
    assert se == pytest.approx([r, r * math.sqrt(2), r])


def test_tissue_names_are_loader_names():
    from phasedb.measured.loader import TISSUE_NAME_PATTERN

    for tau in (0.0, 0.5, 1.0, 2.25, 1e-7):
        assert TISSUE_NAME_PATTERN.match(default_tissue_name("stratum_corneum", tau))


# -- the CLI and its CSV ----------------------------------------------------------------------
def deconv(capsys, *argv):
    code = main(["deconvolve", *map(str, argv), "--no-progress"])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_holds_the_issues_fields(capsys):
    code, out, err = deconv(capsys, "epidermis", 436, "--optical-thickness", 1,
                            "--unscattered", "exclude", "--photons", 5000, "--replicates", 2,
                            "--json")
    assert code == 0, err
    d = json.loads(out)
    ss = d["single_scattering"]
    assert set(ss) >= {"edges_deg", "cumulative", "fraction", "fraction_se"}
    assert len(ss["edges_deg"]) == 14 and len(ss["fraction"]) == 13
    assert sum(ss["fraction"]) == pytest.approx(1.0)
    for key in ("tail_fraction", "mean_cosine_measured_range", "mean_cosine", "iterations",
                "optical_thickness", "albedo", "n_sample", "n_outside", "unscattered"):
        assert key in d
    assert set(d["measured"]) >= {"mean_cosine_measured_range", "mean_cosine"}
    assert set(d["forward_check"]) >= {"max_abs_pp", "chi2", "dof"}
    # single scattering is more forward than what the slab transmits
    assert d["mean_cosine_measured_range"] > d["measured"]["mean_cosine_measured_range"]


@pytest.mark.parametrize("argv, fragment", [
    (["epidermis", 436, "--optical-thickness", -1], "optical_thickness = -1.0 must be >= 0"),
    (["epidermis", 436, "--optical-thickness", 1, "--albedo", 0], "albedo = 0.0"),
    (["epidermis", 436, "--optical-thickness", 1, "--albedo", 1.5], "albedo = 1.5"),
    (["liver", 436, "--optical-thickness", 1], "liver"),
    (["epidermis", 436, "--optical-thickness", 1], "unscattered beam alone"),
    (["epidermis", 436, "--optical-thickness", "nan"], "finite"),
    (["epidermis", 436], "--optical-thickness"),
    (["epidermis", 436, "--optical-thickness", 1, "--tail", "flat"], "tail model"),
])
def test_bad_arguments_are_one_line_and_exit_2(capsys, argv, fragment):
    code, out, err = deconv(capsys, *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and fragment in err


def test_out_csv_builds_into_a_database_that_deconvolves(capsys, tmp_path):
    """--out writes a measurement CSV that ``phasedb build --data`` accepts, with the
    assumptions in its provenance; the built profile deconvolves from that database."""
    csv = tmp_path / "sc.csv"
    code, out, err = deconv(capsys, "stratum_corneum", 436, "--optical-thickness", 0.5,
                            "--unscattered", "exclude", "--photons", 10000, "--replicates", 1,
                            "--out", csv, "--json")
    assert code == 0, err
    d = json.loads(out)
    (prof,) = load_csv(csv)
    assert prof.tissue == d["out_tissue"] == "stratum_corneum_single_tau0p5"
    assert prof.cumulative == pytest.approx(d["single_scattering"]["cumulative"], abs=5e-7)
    header = prof.provenance["header"]
    for fragment in ("optical thickness 0.5", "albedo 1", "sample index 1",
                     "unscattered beam excluded", "model 'hg'"):
        assert fragment in header
    db = tmp_path / "ss.h5"
    assert main(["build", "--data", str(csv), "--out", str(db)]) == 0
    capsys.readouterr()
    code, out, err = deconv(capsys, prof.tissue, 436, "--optical-thickness", 0, "--db", db,
                            "--json")
    assert code == 0, err
    assert json.loads(out)["single_scattering"]["cumulative"] == pytest.approx(prof.cumulative)




def test_the_least_thickness_with_the_beam_is_minus_log_of_the_first_bin(shipped_profiles):
    """README's statement: the epidermis profiles need TAU of at least 3.2 to 4.3 when the
    beam is counted in the first bin (index-matched: -ln C_0)."""
    from phasedb.deconvolve.invert import least_optical_thickness

    taus = [least_optical_thickness(float(p.bin_fractions()[0]), GoniometerSlab(1.0))
            for (t, _), p in shipped_profiles.items() if t == "epidermis"]
    firsts = [p.bin_fractions()[0] for (t, _), p in shipped_profiles.items() if t == "epidermis"]
    assert taus == pytest.approx([-math.log(f) for f in firsts], rel=1e-9)
    assert f"{min(taus):.1f} to {max(taus):.1f}" == "3.2 to 4.3"
    # a mismatched slab reflects part of the beam at its faces: it needs less thickness
    assert least_optical_thickness(0.026, GoniometerSlab(1.0, n_sample=1.4)) < -math.log(0.026)


def test_smoothing_leaves_a_smooth_correction_alone_and_damps_alternation():
    from phasedb.deconvolve.invert import smooth_correction

    m = np.linspace(2.0, 1.0, 13)
    m /= m.sum()
    p = m * np.exp(0.05 * np.arange(13))  # a correction linear in the bin index
    p /= p.sum()
    assert smooth_correction(p, m, 10.0) == pytest.approx(p, rel=1e-10)
    wiggle = m * np.exp(0.2 * (-1.0) ** np.arange(13))
    wiggle /= wiggle.sum()
    out = smooth_correction(wiggle, m, 0.1)
    inner = slice(2, -2)  # the ends of a second-difference penalty are held less
    assert np.ptp(np.log(out[inner] / m[inner])) < 0.5 * np.ptp(np.log(wiggle[inner] / m[inner]))
    assert smooth_correction(wiggle, m, 0.0) is wiggle
    assert out.sum() == pytest.approx(1.0) and np.all(out > 0)


# -- smoothness: the regularisation and how much it smooths ----------------------------------
def test_the_roughness_matrix_divides_by_each_spacing():
    """Second divided differences: (1, -2, 1) on equal bins; exact (zero) on a straight line
    and constant on a parabola in theta whatever the widths; the first bin left free."""
    from phasedb.deconvolve.invert import roughness_matrix

    d = roughness_matrix(np.arange(0.0, 7.0), free_first=False)
    assert d.shape == (4, 6) and np.allclose(d[0, :3], [1.0, -2.0, 1.0])
    edges = EDGES  # a half-width first bin
    x = np.radians(0.5 * (edges[1:] + edges[:-1]))
    d = roughness_matrix(edges, free_first=False)
    h = np.median(np.diff(x))
    assert np.allclose(d @ (3.0 - 2.0 * x), 0.0, atol=1e-12)
    assert np.allclose(d @ x ** 2, 2.0 * h ** 2, rtol=1e-12)
    free = roughness_matrix(edges)
    assert free.shape == (10, 13) and np.all(free[:, 0] == 0.0)
    assert roughness_matrix([0.0, 1.0, 2.0]).shape == (0, 2)


def test_log_density_curvature_of_an_exponential_in_theta():
    """A density per steradian exp(c theta^2) has log curvature 2c at every centre."""
    from phasedb.deconvolve.invert import log_density_curvature

    e = np.radians(EDGES)
    # bin fractions of the density exp(-4 theta^2) per steradian, by fine quadrature
    t = np.linspace(e[0], e[-1], 200_001)
    w = np.exp(-4.0 * t ** 2) * np.sin(t)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
    frac = np.diff(np.interp(e, t, cum))
    curv = log_density_curvature(EDGES, frac)
    # a bin's mean density is not its value at the centre: 2 % on the 5-degree bins; the
    # first point leans on the half-width bin at the pole, whose solid-angle centroid is
    # two thirds out (its mean density sits 0.8 degrees from its centre in theta)
    assert curv[1:] == pytest.approx(np.full(10, -8.0), rel=0.02)
    assert curv[0] == pytest.approx(-8.0, rel=0.2)


def test_the_discrepancy_principle_takes_the_largest_weight_within_the_noise():
    """With a fit whose chi-square grows with the weight, the choice is the largest weight of
    the ladder at or below the degrees of freedom; the next smaller weight is returned for
    the smoothing's share of the error; below 0.01 the search goes down."""
    from phasedb.deconvolve.invert import (DISCREPANCY, SMOOTHING_WEIGHTS, _choose_smoothing,
                                           _Inversion)

    def fitter(chi2_of):
        def fit(lam, warm):
            return _Inversion(np.full(3, lam), None, 1, 0.0, chi2_of(lam), True)
        return fit

    lam, inv, its, less = _choose_smoothing(fitter(lambda w: 4.0 * w), DISCREPANCY, 12, 26.2)
    assert lam == 3.0 and inv.chi2 <= 12 and less.fractions[0] == 1.0
    assert 4.0 * SMOOTHING_WEIGHTS[SMOOTHING_WEIGHTS.index(lam) + 1] > 12
    lam, _, _, less = _choose_smoothing(fitter(lambda w: 1e4 * w), DISCREPANCY, 12, 26.2)
    assert lam == 1e-3 and less.fractions[0] == 1e-4
    lam, inv, _, _ = _choose_smoothing(fitter(lambda w: 20.0 + w), DISCREPANCY, 12, 26.2)
    assert lam == 0.0 and inv.chi2 == 20.0  # within the 99th percentile: accepted unsmoothed
    lam, _, _, less = _choose_smoothing(fitter(lambda w: 4.0 * w), 0.5, 12, 26.2)
    assert lam == 0.5 and less is None  # a weight given is used as given


def test_fresh_seeds_confirm_the_weight_or_take_the_next_smaller_one():
    """The fit's own chi-square lets 3 pass; fresh traces see a miss above 0.3, so 0.3 is
    taken (each step down fits the next smaller weight for the smoothing's share); a judge
    that passes everything changes nothing, and none goes below 0.01."""
    from phasedb.deconvolve.invert import DISCREPANCY, _choose_smoothing, _Inversion

    def fit(lam, warm):
        return _Inversion(np.full(3, lam), None, 1, 0.0, 4.0 * lam, True)

    lam, inv, _, less = _choose_smoothing(fit, DISCREPANCY, 12, 26.2,
                                          judge=lambda i: 100.0 if i.fractions[0] > 0.3 else 5.0)
    assert lam == 0.3 and inv.fractions[0] == 0.3 and less.fractions[0] == 0.1
    assert _choose_smoothing(fit, DISCREPANCY, 12, 26.2, judge=lambda i: 0.0)[0] == 3.0
    assert _choose_smoothing(fit, DISCREPANCY, 12, 26.2, judge=lambda i: 1e9)[0] == 0.01


def test_single_scattering_closed_form_is_the_thin_slab(hg09):
    """At tau = 0.02 the traced scattered light is single scattering but for O(tau): the
    closed form of single_scattered_transmittance against the transport, bin by bin."""
    from phasedb.deconvolve.forward import single_scattered_transmittance

    slab = GoniometerSlab(0.02, unscattered="exclude")
    photons = 400_000
    r = slab.trace(hg09, EDGES, photons=photons, seed=8)
    t1 = single_scattered_transmittance(slab, EDGES, np.diff(hg09.cdf(np.radians(EDGES))))
    se = np.sqrt(r.scattered / photons)
    assert np.all(np.abs(t1 - r.scattered) <= 5 * se + 0.02 * t1)
    assert abs(t1.sum() / r.scattered.sum() - 1.0) < 0.02
    with pytest.raises(ParameterError, match="index-matched"):
        single_scattered_transmittance(GoniometerSlab(0.02, n_sample=1.4), EDGES, t1)


def _single_share(slab, edges, fractions, tail):
    from phasedb.deconvolve.forward import single_scattered_share

    return single_scattered_share(slab, edges, fractions, tail)


def _max_curvature(edges, fractions):
    from phasedb.deconvolve.invert import log_density_curvature

    return float(np.max(np.abs(log_density_curvature(edges, fractions))))


@pytest.mark.parametrize("truth", ["hg-0.9", "two-term-hg"])
def test_single_scattering_is_at_most_one_over_its_share_sharper_than_the_slab(truth):
    """The bound the smoothness test below uses, checked on known truths: a bin-scale feature
    of the phase function reaches the measurement diluted by the multiply scattered light,
    so the measured log-density curvature is about the single-scattered share s times the
    phase's, and the phase's is at most 1/s times the measured (at tau 1, s = 0.58)."""
    dist = TRUTHS[truth]()[0]
    slab = GoniometerSlab(1.0, unscattered="exclude")
    meas, _ = simulate_measurement(dist, slab, photons=1_000_000, seed=4)
    f = truth_fractions(dist)
    s = _single_share(slab, EDGES, f, tail_for("hg", EDGES, f))
    assert 0.5 < s < 0.7
    assert _max_curvature(EDGES, f) <= _max_curvature(EDGES, meas.bin_fractions()) / s


@pytest.mark.parametrize("key", [("epidermis", 302.0), ("stratum_corneum", 436.0)])
def test_deconvolved_shipped_profiles_are_no_rougher_than_the_slab_allows(shipped_profiles, key):
    """The report's figure: a shipped profile deconvolved as the report does (its photons,
    one seed, beam left out, its optical thickness) has a log-density curvature at most 1/s
    times the measured profile's (s its single-scattered share, the bound the truths obey
    above): no bin-to-bin oscillation beyond what the data carry. The weight 0.01 fixed
    (before the discrepancy principle) fitted the traces' noise: 1.8 and 6.9 times the
    measured curvature for these two."""
    from phasedb.validation.multiple_scattering import (CURVE_ITERATIONS, FIGURE_TAU, SIZES)
    from phasedb.validation.report import DEFAULT_SEED

    prof = shipped_profiles[key]
    edges = np.concatenate([[0.0], prof.theta_upper_deg])
    r = deconvolve(prof, FIGURE_TAU, unscattered="exclude", photons=SIZES[False]["photons"],
                   seed=DEFAULT_SEED, replicates=1, perturbations=0, sensitivity=False, check=False,
                   max_iterations=CURVE_ITERATIONS, threads=1)
    s = _single_share(r.slab, edges, r.fraction, r.tail)
    assert _max_curvature(edges, r.fraction) <= _max_curvature(edges, prof.bin_fractions()) / s
    assert r.settings["smoothing_used"] > 0


def test_a_profile_beyond_90_degrees_is_not_a_transmission_measurement():
    from phasedb.measured.profile import Profile

    p = Profile("mie", 500.0, [30.0, 90.0, 180.0], [0.5, 0.9, 1.0])
    with pytest.raises(ParameterError, match="90 deg"):
        deconvolve(p, 1.0)
