"""The PCA model across wavelength: always valid output, measured profiles reproduced,
leave-one-out errors, storage round trips, the database and CLI integration, Mie data."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phasedb.foundation.errors import ParameterError, PhaseDBError, WavelengthError
from phasedb.spectral.crossval import LOO_METHODS, leave_one_out
from phasedb.spectral.cumulative import valid_cumulative
from phasedb.spectral.pca import REPRESENTATIONS, SCORE_INTERPOLATIONS, SpectralPCA

TOL = 0.05 / 100  # 0.05 percentage points of cumulative: half the data's resolution


@pytest.fixture(scope="module")
def tissues():
    """{tissue: (wavelengths_nm (n,), cumulative (n, 13), theta_upper_deg (13,))}."""
    from phasedb.database.db import shipped_data_files
    from phasedb.measured.loader import load_csv

    out = {}
    for f in shipped_data_files():
        for p in load_csv(f):
            out.setdefault(p.tissue, []).append(p)
    return {
        t: (np.array([p.wavelength_nm for p in ps]), np.stack([p.cumulative for p in ps]),
            ps[0].theta_upper_deg)
        for t, ps in out.items()
    }


def assert_valid(cum):
    """Non-negative fractions, non-decreasing, within [0, 1], last exactly 1.0."""
    cum = np.asarray(cum)
    assert np.all(np.isfinite(cum))
    f = np.diff(cum, axis=-1, prepend=0.0)
    assert np.all(f >= 0.0)
    assert np.all(cum >= 0.0) and np.all(cum <= 1.0)
    assert np.all(cum[..., -1] == 1.0)


# -- validity: property tests ------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(
    tissue=st.sampled_from(["stratum_corneum", "epidermis"]),
    representation=st.sampled_from(sorted(REPRESENTATIONS)),
    interpolation=st.sampled_from(sorted(SCORE_INTERPOLATIONS)),
    k=st.integers(1, 4),
    u=st.lists(st.floats(0.0, 1.0), min_size=0, max_size=30),
)
def test_predictions_are_valid_distributions_for_any_wavelength_and_components(
    tissues, tissue, representation, interpolation, k, u
):
    w, c, _ = tissues[tissue]
    k = min(k, w.size - 1)
    model = SpectralPCA(k, representation=representation, interpolation=interpolation,
                        cross_validate=False).fit(w, c)
    q = w[0] + np.asarray(u) * (w[-1] - w[0])
    cum = model.predict(q)
    assert cum.shape == (q.size, c.shape[1])
    assert_valid(cum)


@st.composite
def spectra(draw):
    """Random valid profiles (some bins empty) at 2..6 random distinct wavelengths."""
    n = draw(st.integers(2, 6))
    m = draw(st.integers(2, 15))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    f = rng.dirichlet(np.full(m, 0.5), size=n)
    f[rng.random((n, m)) < 0.2] = 0.0  # empty bins
    f[:, -1] += 1e-3  # never an all-empty row
    f = np.round(f / f.sum(axis=1, keepdims=True), 3)  # the data's resolution
    cum = valid_cumulative(np.maximum(f, 0))
    w = np.sort(rng.choice(np.arange(250, 1000), size=n, replace=False)).astype(float)
    return w, cum


@settings(max_examples=60, deadline=None)
@given(data=spectra(), rep=st.sampled_from(sorted(REPRESENTATIONS)),
       interp=st.sampled_from(sorted(SCORE_INTERPOLATIONS)), k=st.integers(1, 5),
       u=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20))
def test_random_spectra_with_empty_bins_stay_valid(data, rep, interp, k, u):
    w, c = data
    k = min(k, w.size - 1, c.shape[1])
    model = SpectralPCA(k, representation=rep, interpolation=interp, cross_validate=False).fit(w, c)
    assert_valid(model.predict(w[0] + np.asarray(u) * (w[-1] - w[0])))
    assert_valid(model.predict(w))
    if k == min(w.size - 1, c.shape[1]):  # all components: the training profiles come back
        assert np.max(np.abs(model.predict(w) - c)) <= 1e-9


# -- reproducing the measurements -----------------------------------------------------------
@pytest.mark.parametrize("representation", sorted(REPRESENTATIONS))
def test_auto_reproduces_every_measured_profile_within_resolution(tissues, representation):
    for w, c, _ in tissues.values():
        model = SpectralPCA(representation=representation, cross_validate=False).fit(w, c)
        rec = model.predict(w)
        assert np.max(np.abs(rec - c)) <= TOL
        assert model.reconstruction_error_pct_ <= 0.05
        # ... and it is the fewest components that do.
        if model.n_components_ > 1:
            fewer = SpectralPCA(model.n_components_ - 1, representation=representation,
                                cross_validate=False).fit(w, c)
            assert np.max(np.abs(fewer.predict(w) - c)) > TOL


def test_auto_picks_few_components_for_a_low_rank_spectrum():
    # Profiles that are mixtures of two fixed shapes: rank 1 after centring, in cumulative.
    w = np.linspace(300, 800, 8)
    a = valid_cumulative(np.array([[0.6, 0.3, 0.1, 0.0]]))[0]
    b = valid_cumulative(np.array([[0.1, 0.2, 0.3, 0.4]]))[0]
    t = np.linspace(0, 1, w.size)[:, None]
    c = valid_cumulative(np.diff((1 - t) * a + t * b, axis=1, prepend=0.0))
    model = SpectralPCA(representation="cumulative", cross_validate=False).fit(w, c)
    assert model.n_components_ == 1
    assert model.explained_variance_ratio_[0] > 0.999999


def test_clr_reproduces_empty_bins_exactly_with_all_components():
    w = np.array([400.0, 500.0, 600.0])
    c = valid_cumulative(np.array([[0.5, 0.0, 0.5, 0.0], [0.2, 0.3, 0.5, 0.0], [0.0, 0.0, 0.0, 1.0]]))
    model = SpectralPCA(2, cross_validate=False).fit(w, c)
    rec = model.predict(w)
    assert np.max(np.abs(rec - c)) < 1e-12
    empty = np.diff(c, axis=1, prepend=0) == 0
    assert np.all(np.diff(rec, axis=1, prepend=0)[empty] <= 1e-15)  # empty to rounding


def test_cumulative_representation_repairs_and_counts():
    # Mass moving bin by bin: one cumulative component cannot follow it without negative
    # fractions; the reconstruction is repaired (and still valid), and that is counted.
    w = np.array([400.0, 500.0, 600.0])
    c = valid_cumulative(np.eye(3))
    model = SpectralPCA(1, representation="cumulative", cross_validate=False).fit(w, c)
    cum, repaired = model.predict(np.linspace(400, 600, 21), return_repaired=True)
    assert_valid(cum)
    assert repaired.any()
    assert model.n_repaired_ >= 1
    clr = SpectralPCA(1, representation="clr", cross_validate=False).fit(w, c)
    assert_valid(clr.predict(np.linspace(400, 600, 21)))


def test_predict_is_vectorised_and_handles_edge_shapes(tissues):
    w, c, _ = tissues["epidermis"]
    model = SpectralPCA().fit(w, c)
    q = np.random.default_rng(1).uniform(w[0], w[-1], 10_000)
    cum = model.predict(q)
    assert cum.shape == (10_000, 13)
    assert_valid(cum)
    assert model.predict(500.0).shape == (1, 13)
    assert model.predict(np.array([], dtype=float)).shape == (0, 13)
    assert np.allclose(model.predict(np.float32(500.0)), model.predict(500.0), atol=1e-5)
    assert model.predict([w[0], w[-1]]).shape == (2, 13)  # the ends are in range
    # Interpolated scores pass through the training scores.
    for name in SCORE_INTERPOLATIONS:
        m2 = SpectralPCA(interpolation=name, cross_validate=False).fit(w, c)
        assert np.allclose(m2.predict_scores(w), m2.scores_, atol=1e-12)


def test_pchip_scores_do_not_overshoot_their_neighbours(tissues):
    w, c, _ = tissues["stratum_corneum"]
    model = SpectralPCA(interpolation="pchip", cross_validate=False).fit(w, c)
    q = np.linspace(w[0], w[-1], 2001)
    s = model.predict_scores(q)
    i = np.clip(np.searchsorted(w, q, side="right") - 1, 0, w.size - 2)
    lo = np.minimum(model.scores_[i], model.scores_[i + 1]) - 1e-12
    hi = np.maximum(model.scores_[i], model.scores_[i + 1]) + 1e-12
    assert np.all((s >= lo) & (s <= hi))


# -- bad input -----------------------------------------------------------------------------
def test_unknown_names_list_the_valid_ones(tissues):
    w, c, _ = tissues["epidermis"]
    with pytest.raises(ParameterError, match="unknown representation 'ilr'.*'clr', 'cumulative'"):
        SpectralPCA(representation="ilr").fit(w, c)
    with pytest.raises(ParameterError, match="unknown score interpolation 'cubic'.*'linear', 'pchip'"):
        SpectralPCA(interpolation="cubic").fit(w, c)
    with pytest.raises(ParameterError, match="unknown leave-one-out method"):
        leave_one_out(w, c, methods=("pca", "magic"))


@pytest.mark.parametrize("k, fragment", [
    (4, "n_components=4 is outside 1..3"), (0, "outside 1..3"), ("many", "'auto'"),
    (2.5, "positive integer"), (True, "positive integer"),
])
def test_bad_n_components(tissues, k, fragment):
    w, c, _ = tissues["epidermis"]
    with pytest.raises(ParameterError, match=fragment):
        SpectralPCA(k).fit(w, c)


@pytest.mark.parametrize("q", [301.0, 547.0, np.nan, [400.0, 1000.0]])
def test_wavelengths_outside_the_range_are_refused(tissues, q):
    w, c, _ = tissues["epidermis"]
    model = SpectralPCA(cross_validate=False).fit(w, c)
    with pytest.raises(WavelengthError, match="outside the model's range 302-546 nm.*clamp"):
        model.predict(q)


@pytest.mark.parametrize("w, c, fragment", [
    ([500.0], [[0.5, 1.0]], "two or more wavelengths"),
    ([500.0, 500.0], [[0.5, 1.0], [0.4, 1.0]], "500 nm appears twice"),
    ([400.0, 500.0], [[0.5, 1.0], [0.6, 0.9]], "at 500 nm is not a valid profile"),
    ([400.0, 500.0], [[0.5, 1.0]], "shape"),
    ([400.0, np.nan], [[0.5, 1.0], [0.5, 1.0]], "finite and positive"),
])
def test_bad_training_data(w, c, fragment):
    with pytest.raises(ParameterError, match=fragment):
        SpectralPCA().fit(w, c)


def test_other_bad_parameters(tissues):
    w, c, _ = tissues["epidermis"]
    with pytest.raises(ParameterError, match="pseudocount"):
        SpectralPCA(pseudocount=-1).fit(w, c)
    with pytest.raises(ParameterError, match="tol_pct"):
        SpectralPCA(tol_pct=0).fit(w, c)
    with pytest.raises(ParameterError, match="not fitted"):
        SpectralPCA().predict(400.0)
    with pytest.raises(ParameterError, match="pseudocount > 0"):
        SpectralPCA(pseudocount=0).fit([1.0, 2.0], [[0.0, 1.0], [0.5, 1.0]])
    with pytest.raises(ParameterError, match="unknown SpectralPCA parameter"):
        SpectralPCA().set_params(colour="red")
    assert isinstance(ParameterError("x"), (PhaseDBError, ValueError))


# -- leave one out ---------------------------------------------------------------------
def test_leave_one_out_is_computed_at_fit_and_matches_the_function(tissues):
    for w, c, _ in tissues.values():
        model = SpectralPCA().fit(w, c)
        res = leave_one_out(w, c, methods=("pca", "direct", "nearest"),
                            pca_params=dict(model.get_params(), cross_validate=False))
        assert model.loo_wavelengths_nm_.tolist() == w[1:-1].tolist()
        assert np.allclose(model.loo_rms_pct_, res.rms_pct["pca"][1:-1])
        assert np.isnan(res.rms_pct["pca"][[0, -1]]).all()  # ends: extrapolation, not scored
        assert np.isfinite(res.rms_pct["nearest"]).all()  # ... except by the clamp policy
        assert np.isclose(model.loo_summary_pct_, res.summary_pct("pca"))
        # Interpolating the data beats the nearest measured profile by far.
        assert res.summary_pct("pca") < 0.5 * res.summary_pct("nearest")


def test_leave_one_out_by_hand(tissues):
    """The 'direct' row at one held-out wavelength, recomputed from its definition."""
    w, c, _ = tissues["stratum_corneum"]
    res = leave_one_out(w, c, methods=("direct",))
    t = (w[2] - w[1]) / (w[3] - w[1])
    pred = (1 - t) * c[1] + t * c[3]
    want = np.sqrt(np.mean((100 * (np.diff(pred, prepend=0) - np.diff(c[2], prepend=0))) ** 2))
    assert np.isclose(res.rms_pct["direct"][2], want)


def test_pca_beats_hg_with_interpolated_g(tissues):
    for w, c, theta in tissues.values():
        res = leave_one_out(w, c, theta_upper_deg=theta, methods=tuple(LOO_METHODS))
        assert np.all(np.isfinite(res.g[1:-1])) and np.all((res.g > 0.5) & (res.g < 1))
        assert res.summary_pct("pca") < 0.5 * res.summary_pct("hg")
        d = res.to_dict()
        json.dumps(d)
        assert d["rows"][0]["pca"] is None and d["rows"][1]["hg"] > 0


def test_estimated_error_between_and_at_measured_wavelengths(tissues):
    w, c, _ = tissues["stratum_corneum"]  # 254, 302, 365, 436, 546
    model = SpectralPCA().fit(w, c)
    loo = dict(zip(model.loo_wavelengths_nm_, model.loo_rms_pct_))
    tr = dict(zip(w, model.training_rms_pct_))
    q = [280.0, 330.0, 400.0, 500.0, 302.0]
    e = model.estimated_error_pct(q)

    def scaled(node, lo, hi, x):
        """Leave-one-out error of ``node`` scaled to the gap lo-hi at x (its own gaps
        h1, h2 either side: L t (1 - t) h^2 / (h1 h2))."""
        k = list(w).index(node)
        h1, h2 = w[k] - w[k - 1], w[k + 1] - w[k]
        t = (x - lo) / (hi - lo)
        return loo[node] * t * (1 - t) * (hi - lo) ** 2 / (h1 * h2)

    def floor(lo, hi, x):
        t = (x - lo) / (hi - lo)
        return (1 - t) * tr[lo] + t * tr[hi]

    assert np.isclose(e[0], floor(254, 302, 280) + scaled(302.0, 254, 302, 280))  # 254 is an end
    assert np.isclose(e[1], floor(302, 365, 330) + max(scaled(302.0, 302, 365, 330),
                                                       scaled(365.0, 302, 365, 330)))
    assert np.isclose(e[2], floor(365, 436, 400) + max(scaled(365.0, 365, 436, 400),
                                                       scaled(436.0, 365, 436, 400)))
    assert np.isclose(e[3], floor(436, 546, 500) + scaled(436.0, 436, 546, 500))  # 546 an end
    assert e[4] <= 0.05  # a training wavelength: the reconstruction error
    # mid-gap the estimate is well below the unscaled leave-one-out error (a gap half as wide)
    assert e[2] < 0.6 * max(loo[365.0], loo[436.0])
    two = SpectralPCA().fit(w[:2], c[:2])
    assert np.isnan(two.estimated_error_pct([280.0])[0])  # no interior wavelength


# -- storage ---------------------------------------------------------------------------------
def test_state_round_trips_through_hdf5(tissues, tmp_path):
    import h5py

    from phasedb.measured.store import read_state, write_state

    w, c, _ = tissues["stratum_corneum"]
    for rep in REPRESENTATIONS:
        model = SpectralPCA(representation=rep, interpolation="linear").fit(w, c)
        state = model.to_state()
        assert all(isinstance(v, (np.ndarray, int, float, str)) for v in state.values())
        path = tmp_path / f"{rep}.h5"
        with h5py.File(path, "w") as f:
            write_state(f.create_group("m"), state)
        with h5py.File(path, "r") as f:
            back = SpectralPCA.from_state(read_state(f["m"]))
        q = np.linspace(w[0], w[-1], 101)
        assert np.array_equal(back.predict(q), model.predict(q))
        assert np.array_equal(back.estimated_error_pct(q), model.estimated_error_pct(q))
        assert back.get_params() == model.get_params()


def test_damaged_states_are_refused(tissues):
    w, c, _ = tissues["epidermis"]
    state = SpectralPCA().fit(w, c).to_state()
    for key, value, fragment in [
        ("scores", np.zeros((2, 2)), "inconsistent shapes"),
        ("mean", np.full(13, np.nan), "non-finite"),
        ("representation", "ilr", "unknown representation"),
        ("state_version", 99, "newer"),
        ("loo_wavelengths_nm", np.array([1.0, 2.0]), "loo_wavelengths_nm"),
    ]:
        bad = dict(state, **{key: value})
        with pytest.raises(ParameterError, match=fragment):
            SpectralPCA.from_state(bad)
    with pytest.raises(ParameterError, match="lacks components"):
        SpectralPCA.from_state({k: v for k, v in state.items() if k != "components"})


def test_out_of_core_fit_matches_the_in_memory_fit():
    # A smooth synthetic spectrum of 60 wavelengths, fed in batches of 20 rows.
    w = np.linspace(400, 700, 60)
    theta = np.linspace(5, 90, 18)
    g = 0.6 + 0.3 * (w - 400) / 300
    f = np.exp(-theta[None, :] * (1 - g[:, None]) / 8.0)
    c = valid_cumulative(np.round(f / f.sum(axis=1, keepdims=True), 6))
    full = SpectralPCA(cross_validate=False).fit(w, c)
    batches = lambda: (c[i:i + 20] for i in range(0, 60, 20))  # noqa: E731
    ooc = SpectralPCA(cross_validate=False).fit_batches(w, batches, max_components=15)
    assert ooc.reconstruction_error_pct_ <= 0.05
    assert abs(ooc.n_components_ - full.n_components_) <= 1
    q = np.linspace(400, 700, 333)
    assert np.max(np.abs(ooc.predict(q) - full.predict(q))) < 1e-3
    with pytest.raises(ParameterError, match="rows for 60 wavelengths"):
        SpectralPCA().fit_batches(w, lambda: iter([c[:20]]), max_components=5)


# -- database and command line ---------------------------------------------------------------
def test_database_profiles_say_their_source(db, tissues):
    w, c, _ = tissues["epidermis"]
    m = db.profile("epidermis", 436.0)
    assert m.source == "measured" and m.estimated_error_pct is None
    assert m.cumulative.tolist() == c[2].tolist()
    p = db.profile("epidermis", 500.0)
    assert p.source == "interpolated"
    assert_valid(p.cumulative)
    model = db.spectral_model("epidermis")
    assert np.array_equal(p.cumulative, model.predict([500.0])[0])
    assert p.estimated_error_pct == pytest.approx(model.estimated_error_pct([500.0])[0])
    assert 0 < p.estimated_error_pct < 1
    assert m.mean_cosine < p.mean_cosine < db.profile("epidermis", 546.0).mean_cosine
    e = db.profile("epidermis", 700.0, extrapolate="clamp")
    assert e.source == "extrapolated" and e.wavelength_nm == 700.0
    assert e.cumulative.tolist() == c[-1].tolist() and e.estimated_error_pct is None
    lo = db.profile("stratum_corneum", 200.0, extrapolate="clamp")
    assert lo.cumulative.tolist() == db.profile("stratum_corneum", 254.0).cumulative.tolist()


def test_database_refuses_outside_the_range(db):
    with pytest.raises(WavelengthError, match=r"700 nm is outside the measured range 302-546 nm "
                       r"for epidermis; pass extrapolate='clamp'"):
        db.profile("epidermis", 700.0)
    with pytest.raises(ParameterError, match="unknown extrapolation policy 'linear'.*'clamp'"):
        db.profile("epidermis", 700.0, extrapolate="linear")


def test_database_stores_the_model(db):
    for t in db.tissues:
        model = db.spectral_model(t)
        assert model.wavelengths_nm_.tolist() == db.wavelengths(t).tolist()
        assert model.loo_rms_pct_.size == db.wavelengths(t).size - 2
        assert "spectral" in db.info()["tissues"][t]["models"]


def _cli(capsys, *argv):
    from phasedb.cli import main

    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_query_between_and_outside(capsys):
    code, out, _ = _cli(capsys, "query", "epidermis", "500", "--json")
    obj = json.loads(out)
    assert code == 0 and obj["source"] == "interpolated"
    assert 0 < obj["estimated_error"]["rms_bin_fraction_pct"] < 1
    code, out, _ = _cli(capsys, "query", "epidermis", "436", "--json")
    assert json.loads(out)["source"] == "measured" and json.loads(out)["estimated_error"] is None
    code, out, _ = _cli(capsys, "query", "epidermis", "700", "--extrapolate", "clamp", "--json")
    obj = json.loads(out)
    assert obj["source"] == "extrapolated" and "546 nm" in obj["extrapolation"]
    code, out, err = _cli(capsys, "query", "epidermis", "700")
    assert code == 2 and "outside the measured range 302-546 nm" in err and err.count("\n") == 1
    code, out, err = _cli(capsys, "query", "epidermis", "500")
    assert code == 0 and "interpolated; estimated error" in out


def test_cli_validate_loo(capsys):
    code, out, _ = _cli(capsys, "validate", "--loo", "--json")
    obj = json.loads(out)
    assert code == 0
    sc = obj["tissues"]["stratum_corneum"]
    assert [r["held_out_nm"] for r in sc["rows"]] == [254, 302, 365, 436, 546]
    assert sc["interior_rms_pct"]["pca"] < sc["interior_rms_pct"]["hg"]
    code, out, _ = _cli(capsys, "validate", "--loo")
    assert code == 0 and "extrapolation" in out and "interior" in out


# -- Mie generator and the scale study ---------------------------------------------------------
def test_mie_profiles_are_valid_and_forward_scattering():
    pytest.importorskip("miepython")
    from phasedb.spectral.mie import SizeDistribution, polydisperse_cumulative

    d = SizeDistribution(((1.0, 0.2, 0.3),), r_max_um=0.6)
    w = np.array([400.0, 600.0, 800.0])
    edges = np.linspace(0, 180, 37)
    cum, g = polydisperse_cumulative(w, edges, d, nodes_per_bin=3)
    assert_valid(cum)
    assert np.all((g > 0.5) & (g < 1)) and np.all(np.diff(g) < 0)  # longer: less forward
    # Full sphere: the fraction in the forward hemisphere is large.
    assert np.all(cum[:, 17] > 0.9)


def test_mie_scale_study_small_runs(tmp_path):
    pytest.importorskip("miepython")
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "scripts" / "mie_scale_study.py"
    spec = importlib.util.spec_from_file_location("mie_scale_study", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    result = mod.main(["--small", "--out", str(tmp_path)])
    assert (tmp_path / "mie_compression.png").exists()
    assert (tmp_path / "mie_query_time.png").exists()
    summary = json.loads((tmp_path / "mie_scale_study.json").read_text())
    assert summary == json.loads(json.dumps(result))
    for t in summary["tissues"].values():
        assert t["out_of_core"]["reconstruction_error_pct"] <= 0.05
        assert t["curve"][0]["compression_ratio"] > 1


# -- repairs counted, leave-one-out and transform against references --------------------------
def test_n_repaired_counts_only_real_repairs():
    """Exact clr reconstructions of empty bins are not repairs; real negative fractions are."""
    w = np.array([400.0, 500.0, 600.0])
    c = valid_cumulative(np.array([[0.5, 0.0, 0.5, 0.0], [0.2, 0.3, 0.5, 0.0], [0.0, 0.0, 0.0, 1.0]]))
    full = SpectralPCA(2, cross_validate=False).fit(w, c)
    assert np.max(np.abs(full.predict(w) - c)) < 1e-12
    assert full.n_repaired_ == 0
    # 7 wavelengths, 10 bins, a third of them empty, all 6 components: every reconstruction
    # is exact, yet 5 of them carry fractions of -1e-18 from rounding (once counted as repairs).
    rng = np.random.default_rng(0)
    n, m = rng.integers(3, 8), rng.integers(3, 14)
    f = rng.random((n, m))
    f[rng.random((n, m)) < 0.3] = 0
    f[:, -1] += 1e-3
    cr = valid_cumulative(f / f.sum(1, keepdims=True))
    wr = np.sort(rng.choice(np.arange(300, 700), n, replace=False)).astype(float)
    exact = SpectralPCA(int(min(n - 1, m - 1)), cross_validate=False).fit(wr, cr)
    assert (n, m) == (7, 10) and np.max(np.abs(exact.predict(wr) - cr)) < 1e-12
    assert exact.n_repaired_ == 0
    # One component cannot follow mass moving bin by bin: count the training rows whose
    # unrepaired clr reconstruction has a fraction below -1e-12, by hand.
    c3 = valid_cumulative(np.eye(4)[:3] * 0.7 + 0.075)
    one = SpectralPCA(1, cross_validate=False).fit(w, c3)
    x = one.mean_ + one.scores_ @ one.components_
    e = np.exp(x - x.max(axis=1, keepdims=True))
    f = e / e.sum(axis=1, keepdims=True) * (1 + 4 * one.pseudocount) - one.pseudocount
    assert one.n_repaired_ == int(np.count_nonzero((f < -1e-12).any(axis=1)))
    cum = valid_cumulative(np.eye(3))
    lin = SpectralPCA(1, representation="cumulative", cross_validate=False).fit(w, cum)
    assert lin.n_repaired_ >= 1


def test_fit_leave_one_out_equals_refits_by_hand(tissues):
    """The errors fit() keeps, against refits on the other wavelengths (not leave_one_out)."""
    w, c, _ = tissues["stratum_corneum"]
    model = SpectralPCA().fit(w, c)
    params = dict(model.get_params(), cross_validate=False)
    want = []
    for k in range(1, w.size - 1):
        keep = np.arange(w.size) != k
        pred = SpectralPCA(**params).fit(w[keep], c[keep]).predict([w[k]])[0]
        err = 100 * (np.diff(pred, prepend=0) - np.diff(c[k], prepend=0))
        want.append(np.sqrt(np.mean(err ** 2)))
    np.testing.assert_allclose(model.loo_rms_pct_, want, rtol=1e-12, atol=1e-12)


def test_transform_is_the_projection_of_the_representation(tissues):
    """transform(c) = (rep(c) - mean) @ components.T, computed here from the clr by hand."""
    w, c, _ = tissues["epidermis"]
    model = SpectralPCA(cross_validate=False).fit(w, c)
    f = np.diff(c, axis=1, prepend=0.0)
    z = np.log(f + model.pseudocount)
    z -= z.mean(axis=1, keepdims=True)
    want = (z - model.mean_) @ model.components_.T
    np.testing.assert_allclose(model.transform(c), want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(model.transform(c), model.scores_, atol=1e-12)
    np.testing.assert_allclose(model.inverse_transform(model.transform(c)), c, atol=2e-6)


def test_cli_validate_without_loo_gives_the_summary_only(capsys):
    code, out, _ = _cli(capsys, "validate", "--json")
    sc = json.loads(out)["tissues"]["stratum_corneum"]
    assert code == 0 and "rows" not in sc and sc["interior_rms_pct"]["pca"] > 0
    code, text, _ = _cli(capsys, "validate")
    code_loo, text_loo, _ = _cli(capsys, "validate", "--loo")
    assert "interior" in text and "extrapolation" not in text  # no per-wavelength rows
    assert len(text_loo.splitlines()) > len(text.splitlines()) + 5


def test_prediction_with_every_component_kept_interpolates_the_log_ratios(db):
    """With auto keeping n - 1 components PCA is a rotation of the centred log-ratios, and a
    pchip of rotated scores depends on the rotation (up to 0.027 pp on the shipped data);
    the model then interpolates the log-ratios themselves: equal to a pchip of the clr rows,
    and unchanged by any rotation of components and scores."""
    from scipy.interpolate import PchipInterpolator

    from phasedb.spectral.pca import REPRESENTATIONS, SpectralPCA

    w = db.wavelengths("epidermis")
    c = np.stack([p.cumulative for p in db.measured("epidermis")])
    m = SpectralPCA(cross_validate=False).fit(w, c)
    assert m.n_components_ == w.size - 1 and m.keeps_every_component
    clr = REPRESENTATIONS["clr"]
    q = np.linspace(w[0], w[-1], 41)
    want = clr.inverse(PchipInterpolator(w, clr.forward(c, m.pseudocount), axis=0)(q), m.pseudocount)[0]
    np.testing.assert_allclose(m.predict(q), want, rtol=0, atol=1e-13)
    rot = SpectralPCA(cross_validate=False).fit(w, c)
    Q, _ = np.linalg.qr(np.random.default_rng(4).standard_normal((3, 3)))
    rot.components_, rot.scores_ = Q.T @ rot.components_, rot.scores_ @ Q
    rot._interpolant = rot._x_interpolant = None
    np.testing.assert_allclose(rot.predict(q), m.predict(q), rtol=0, atol=1e-13)
    # a truncated model still interpolates its scores; linear interpolation is rotation-free
    lin = SpectralPCA(cross_validate=False, interpolation="linear").fit(w, c)
    np.testing.assert_allclose(lin.predict(q), lin.inverse_transform(lin.predict_scores(q)),
                               rtol=0, atol=1e-13)
    two = SpectralPCA(cross_validate=False, n_components=1).fit(w, c)
    assert not two.keeps_every_component
    np.testing.assert_array_equal(two.predict(q), two.inverse_transform(two.predict_scores(q)))


def test_report_says_which_of_pca_and_direct_predicts_better():
    """The report's verdict on PCA against direct interpolation is computed from the
    leave-one-out numbers: a mixed, sub-resolution comparison keeps the default and says
    why; a uniform one by more than the resolution says the comparison does not support it."""
    from phasedb.validation.report import _loo_verdict

    class DB:
        def provenance(self, t):
            return {"resolution_pct": 0.1}

    def loo(pairs):
        rows = [{"interior": True, "pca": a, "direct": b} for a, b in pairs]
        rms = lambda k: float(np.sqrt(np.mean([r[k] ** 2 for r in rows])))  # noqa: E731
        return {"rows": rows, "interior_rms_pct": {"pca": rms("pca"), "direct": rms("direct")}}

    mixed = _loo_verdict({"a": loo([(0.18, 0.21), (0.23, 0.13)]),
                          "b": loo([(0.17, 0.22), (0.20, 0.18), (0.23, 0.29)])}, DB())
    assert "a: direct interpolation" in mixed and "b: the PCA model" in mixed
    assert "The default stays the PCA model" in mixed and "below the data's resolution" in mixed
    assert "changes from tissue to tissue" in mixed
    clear = _loo_verdict({"a": loo([(0.5, 0.2), (0.6, 0.2)]), "b": loo([(0.7, 0.3), (0.5, 0.1)])}, DB())
    assert "Direct interpolation is better for every tissue" in clear
    assert "does not support" in clear and "The default stays" not in clear


def test_estimated_error_covers_the_actual_error_of_smooth_spectra():
    """Coverage of estimated_error_pct on spectra it was not derived from: a two-lobe HG
    mixture (truncated at 62.5 deg, the measurement bins) whose g's and weight vary smoothly
    from 400 to 1000 nm, known every 2 nm, the model fitted to every 56, 88 or 136 nm. The
    estimate must cover the error the model actually makes at most wavelengths inside the
    gaps without overstating it several times over (the unscaled leave-one-out errors it
    used to return were 4-10 times the actual error)."""
    from phasedb.phase.fit import hg_bin_fractions
    from phasedb.spectral.cumulative import rms_bin_error_pct

    theta = np.radians(np.arange(2.5, 63.0, 5.0))
    wl = np.arange(400.0, 1000.0 + 1e-9, 2.0)
    x = (wl - 400.0) / 600.0
    g1, g2, u = 0.72 + 0.2 * x - 0.1 * x**2, 0.3 + 0.3 * np.sin(2.5 * x), 0.6 + 0.3 * x * (1 - x)
    f = np.stack([a * hg_bin_fractions(b, theta) + (1 - a) * hg_bin_fractions(c, theta)
                  for a, b, c in zip(u, g1, g2)])
    cum = valid_cumulative(f)
    est, act = [], []
    for step in (56, 88, 136):
        for off in (0, step // 2):
            sub = np.arange(400.0 + off, 1000.0 + 1e-9, step)
            idx = np.searchsorted(wl, sub)
            m = SpectralPCA().fit(wl[idx], cum[idx])
            inside = (wl > sub[0]) & (wl < sub[-1]) & ~np.isin(wl, sub)
            est.append(m.estimated_error_pct(wl[inside]))
            act.append(rms_bin_error_pct(m.predict(wl[inside]), cum[inside]))
    est, act = np.concatenate(est), np.concatenate(act)
    ok = np.isfinite(est)
    assert ok.mean() > 0.8
    coverage = np.mean(act[ok] <= est[ok])
    ratio = np.median(est[ok] / act[ok])
    assert coverage >= 0.7, coverage
    assert 1.0 <= ratio <= 3.0, ratio


# -- the scikit-learn estimator contract --------------------------------------------------
def test_estimator_contract_round_trips():
    """get_params, set_params, clone and repr come from scikit-learn's BaseEstimator: the
    parameters of __init__ round-trip, clone copies them unfitted, repr names the changed."""
    import pickle

    from sklearn.base import BaseEstimator, clone

    params = {"n_components": 2, "representation": "cumulative", "interpolation": "linear",
              "pseudocount": 1e-3, "tol_pct": 0.2, "cross_validate": False}
    model = SpectralPCA(**params)
    assert isinstance(model, BaseEstimator)
    assert model.get_params() == model.get_params(deep=False) == params
    assert SpectralPCA().set_params(**params).get_params() == params
    assert repr(SpectralPCA()) == "SpectralPCA()"
    assert repr(SpectralPCA(tol_pct=0.2, cross_validate=False)) == \
        "SpectralPCA(cross_validate=False, tol_pct=0.2)"
    assert eval(repr(model), {"SpectralPCA": SpectralPCA}).get_params() == params
    w = np.array([400.0, 500.0, 600.0])
    c = np.array([[0.5, 0.8, 1.0], [0.4, 0.7, 1.0], [0.3, 0.6, 1.0]])
    model.fit(w, c)
    twin = clone(model)
    assert type(twin) is SpectralPCA and twin.get_params() == params
    assert not hasattr(twin, "components_")  # clone copies hyperparameters, not the fit
    np.testing.assert_array_equal(twin.fit(w, c).predict([450.0]), model.predict([450.0]))
    back = pickle.loads(pickle.dumps(SpectralPCA(**params)))  # the class found by its path
    assert type(back) is SpectralPCA and back.get_params() == params
    with pytest.raises(ParameterError, match="unknown SpectralPCA parameter 'tol'.*'tol_pct'"):
        model.set_params(tol=0.1)


def test_import_phasedb_does_not_import_sklearn():
    """``import phasedb`` (and opening the default database) stays free of scikit-learn,
    whose import costs more than phasedb's; the first use of SpectralPCA imports it."""
    import subprocess
    import sys

    code = ("import sys, phasedb, phasedb.spectral.pca as pca\n"
            "before = sorted(m for m in sys.modules if m.split('.')[0] == 'sklearn')\n"
            "cls = phasedb.SpectralPCA\n"
            "print(before, cls is pca.SpectralPCA, 'sklearn.base' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["[]", "True", "True"]
    with pytest.raises(AttributeError, match="no attribute 'NotThere'"):
        import phasedb.spectral.pca as pca

        pca.NotThere  # noqa: B018
