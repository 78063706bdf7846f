"""The fast paths of a build give the same numbers as the plain ones (to the last bit, or
to rounding where the fast path computes differently: the leave-one-out folds).

Building a dense spectrum (thousands of wavelengths) takes the vectorised CSV reader, the batch
construction of profiles and the cheaper leave-one-out folds of the spectral model. Each is
checked here against the path it shortcuts: the same values bit for bit on valid input, the
same error on invalid input.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phasedb.foundation.errors import DataFileError, ParameterError
from phasedb.measured import loader
from phasedb.measured.loader import parse_csv
from phasedb.measured.profile import Profile
from phasedb.spectral.cumulative import valid_cumulative
from phasedb.spectral.interpolate import SCORE_AT_GAP, SCORE_INTERPOLATIONS
from phasedb.spectral.pca import (REPRESENTATIONS, SpectralModel, SpectralPCA, holdout_rms_pct,
                                  pca_predictor)


def _spectrum(n, m, seed, *, empty_bins=False):
    """Valid cumulative profiles (n, m) drifting smoothly with wavelength, plus noise."""
    rng = np.random.default_rng(seed)
    w = np.sort(rng.choice(np.arange(300.0, 300.0 + 7 * n), size=n, replace=False))
    t = np.linspace(0, 1, n)[:, None]
    a, b = rng.random(m) + 0.1, rng.random(m) + 0.1
    f = a * (1 - t) + b * t + 0.05 * rng.random((n, m))
    if empty_bins:
        f[:, -2] = 0.0
    return w, valid_cumulative(f)


# -- leave-one-out folds ----------------------------------------------------------------
def _refit_folds(model, w, c, inner):
    """The folds by their definition: sklearn refits on the other rows at the full fit's
    number of components (capped per fold by pca_predictor)."""
    params = dict(model.get_params(), n_components=model.n_components_, cross_validate=False)
    return holdout_rms_pct(w, c, pca_predictor, inner, pca_params=params)


@pytest.mark.parametrize("params", [
    {},
    {"interpolation": "linear"},
    {"representation": "cumulative"},
    {"n_components": 2},
    {"n_components": 4, "tol_pct": 1e-3},
    {"cross_validate": 5},
    {"tol_pct": 10.0},
])
@pytest.mark.parametrize("n, m, seed", [(3, 4, 0), (4, 13, 1), (5, 3, 6), (12, 5, 2), (40, 13, 3)])
def test_fit_folds_equal_refits_at_the_full_fits_component_count(params, n, m, seed):
    w, c = _spectrum(n, m, seed, empty_bins=seed == 6)
    if params.get("n_components", 0) > min(n - 1, m):
        pytest.skip("more components than the data supports")
    model = SpectralPCA(**params).fit(w, c)
    inner = model._held_out(n)
    np.testing.assert_allclose(model.loo_rms_pct_, _refit_folds(model, w, c, inner),
                               rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(model.loo_wavelengths_nm_, w[inner])


def test_fit_folds_equal_refits_on_the_shipped_data(shipped_profiles):
    for tissue in ("stratum_corneum", "epidermis"):
        ps = sorted((p for (t, _), p in shipped_profiles.items() if t == tissue),
                    key=lambda p: p.wavelength_nm)
        w = np.array([p.wavelength_nm for p in ps])
        c = np.stack([p.cumulative for p in ps])
        model = SpectralPCA().fit(w, c)
        np.testing.assert_allclose(model.loo_rms_pct_,
                                   _refit_folds(model, w, c, np.arange(1, w.size - 1)),
                                   rtol=1e-10, atol=1e-12)


def test_fit_folds_of_a_dense_spectrum_equal_refits():
    """32 folds of 600 rows, as a build holds out: the rank-one downdate stays accurate
    where many rows make the scatter matrix large."""
    w, c = _spectrum(600, 13, 8)
    model = SpectralPCA(cross_validate=32, tol_pct=0.01).fit(w, c)
    inner = model._held_out(600)
    assert inner.size == 32 and model.n_components_ > 3
    np.testing.assert_allclose(model.loo_rms_pct_, _refit_folds(model, w, c, inner),
                               rtol=1e-9, atol=1e-12)


def _fewest_within(model, c, tol):
    """The number of components ``auto`` keeps, from the whole reconstruction at once."""
    rep = REPRESENTATIONS[model.representation]
    k_max = model.components_.shape[0]
    for k in range(1, k_max + 1):
        x = model.mean_ + model.scores_[:, :k] @ model.components_[:k]
        rec, _ = rep.inverse(x, model.pseudocount)
        if 100.0 * np.max(np.abs(rec - c)) <= tol:
            return k
    return k_max


@pytest.mark.parametrize("chunk_rows", [1, 3, 7, 4096])
@pytest.mark.parametrize("tol", [1e-6, 0.05, 0.5, 3.0])
def test_component_choice_by_row_blocks_equals_the_whole_array(monkeypatch, chunk_rows, tol):
    w, c = _spectrum(60, 9, 7, empty_bins=True)
    full = SpectralPCA(n_components=8, cross_validate=False).fit(w, c)
    want = _fewest_within(full, c, tol)
    monkeypatch.setattr(SpectralModel, "_CHUNK_ROWS", chunk_rows)
    auto = SpectralPCA(tol_pct=tol, cross_validate=False).fit(w, c)
    assert auto.n_components_ == want


def test_component_choice_sees_a_bad_row_in_the_last_block(monkeypatch):
    """Only the last row is hard to reconstruct: every block must be looked at."""
    w, c = _spectrum(30, 8, 11)
    c[-1] = valid_cumulative(np.eye(8)[3:4] + 1e-3)[0]
    full = SpectralPCA(n_components=7, cross_validate=False).fit(w, c)
    want = _fewest_within(full, c, 0.05)
    monkeypatch.setattr(SpectralModel, "_CHUNK_ROWS", 4)
    assert SpectralPCA(cross_validate=False).fit(w, c).n_components_ == want
    assert want > 1


@settings(max_examples=80, deadline=None)
@given(st.integers(4, 30), st.integers(1, 3), st.integers(0, 2**32 - 1),
       st.sampled_from(sorted(SCORE_AT_GAP)))
def test_gap_interpolants_equal_the_folds_interpolant(n, k, seed, name):
    """SCORE_AT_GAP at every held-out row against the registered interpolant built on the
    other rows: to rounding, for flat, repeated and monotone values (PCHIP's special cases)."""
    rng = np.random.default_rng(seed)
    x = np.unique(rng.uniform(300.0, 900.0, n))
    if x.size < 4:
        return
    n = x.size
    y = rng.normal(size=(n, k))
    if seed % 3 == 0:
        y[rng.integers(0, n, 2)] = y[0]  # flat and repeated values
    if seed % 5 == 0:
        y[:, -1] = 0.0
    y[:, 0] = np.cumsum(np.abs(y[:, 0]))  # a monotone column too
    held = np.arange(1, n - 1)
    near = np.clip(held[:, None] + np.array([-2, -1, 1, 2]), 0, n - 1)
    got = SCORE_AT_GAP[name](x[near], y[near], x[held], held >= 2, held <= n - 3)
    build = SCORE_INTERPOLATIONS[name]
    for j, i in enumerate(held):
        keep = np.arange(n) != i
        want = build(x[keep], y[keep])(x[i:i + 1])[0]
        np.testing.assert_allclose(got[j], want, rtol=1e-12, atol=1e-12 * np.abs(y).max())


# -- reading CSV a block of rows at a time -----------------------------------------------
_ATTRS = ("tissue", "wavelength_nm", "theta_upper_deg", "cumulative", "source",
          "estimated_error_pct", "reconstruction_error_pct", "interpolation", "_theta_nodes",
          "_cum_nodes", "_x_nodes")


def _same_profiles(a, b):
    assert len(a) == len(b)
    for p, q in zip(a, b):
        for name in _ATTRS:
            x, y = getattr(p, name), getattr(q, name)
            if isinstance(x, np.ndarray):
                assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
                assert not x.flags.writeable or name.startswith("_")
            else:
                assert type(x) is type(y) and x == y, name
        assert dict(p.provenance) == dict(q.provenance)
        assert type(p.provenance["resolution_pct"]) is float


def _row_by_row(text, **kw):
    """parse_csv with the block reader switched off: every row through _parse_row."""
    with pytest.MonkeyPatch.context() as m:
        m.setattr(loader, "_plain_rows", lambda *a, **k: None)
        return parse_csv(text, **kw)


def _took_blocks(text, renormalize=False):
    lines = loader._LINE_END.split(text)
    _, header, _, start = loader._preamble(lines, "x")
    return loader._plain_rows(lines[start:], len(header), renormalize) is not None


@st.composite
def _plain_files(draw):
    """A valid file of plain rows: names, wavelengths and cumulative percentages written in
    the many ways a plain decimal can be (leading zeros, '.5', '5.', trailing zeros)."""
    m = draw(st.integers(1, 6))
    edges = sorted(draw(st.sets(st.integers(1, 1800), min_size=m, max_size=m)))
    header = "tissue,wavelength_nm," + ",".join(f"{e / 10:g}" for e in edges)
    renormalize = draw(st.booleans())

    def plain(units, d):
        text = f"{units / 10 ** d:.{d}f}"
        style = draw(st.integers(0, 4))
        if style == 1 and text.startswith("0."):
            text = text[1:]
        elif style == 2 and d == 0:
            text += "."
        elif style == 3:
            text = "0" + text
        elif style == 4 and d:
            text += "0"
        return text

    rows, seen = [], set()
    for _ in range(draw(st.integers(1, 25))):
        tissue = draw(st.sampled_from(["skin", "A", "b-2", "Stratum_corneum"]))
        d_wl = draw(st.integers(0, 4))
        wl_units = draw(st.integers(10 * 10 ** d_wl, 2000 * 10 ** d_wl))
        if (tissue, wl_units / 10 ** d_wl) in seen:
            continue
        seen.add((tissue, wl_units / 10 ** d_wl))
        d = draw(st.integers(0, 6))
        if renormalize:
            last = draw(st.integers(1, 100 * 10 ** d))
        else:
            last = draw(st.sampled_from([100 * 10 ** d, 100 * 10 ** d - (5 * 10 ** d) // 100]))
        values = sorted(draw(st.lists(st.integers(0, last), min_size=m - 1, max_size=m - 1)))
        cells = [plain(v, d) for v in values + [last]]
        if not renormalize and last == 100 * 10 ** d and draw(st.booleans()):
            cells[-1] = "100"
        rows.append(f"{tissue},{plain(wl_units, d_wl)}," + ",".join(cells))
    newline = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    lines = [header] + rows
    if draw(st.booleans()):
        lines.insert(1, "")
    text = draw(st.sampled_from(["", "# a comment\n# and another\n"])) + newline.join(lines)
    return text + draw(st.sampled_from(["", newline, newline * 2])), renormalize


@settings(max_examples=150, deadline=None)
@given(_plain_files(), st.sampled_from([1, 2, 3, 8192]))
def test_block_reader_equals_the_row_reader_on_plain_files(case, block_rows):
    text, renormalize = case
    with pytest.MonkeyPatch.context() as m:
        m.setattr(loader, "_BLOCK_ROWS", block_rows)
        assert _took_blocks(text, renormalize)
        fast = parse_csv(text, renormalize=renormalize)
    _same_profiles(fast, _row_by_row(text, renormalize=renormalize))


HEADER = "tissue,wavelength_nm,2.5,7.5,12.5"
ROWS = ["skin,500,10.0,60.0,100.0", "skin,501,10.5,60.0,100", "fat,500,1,2,99.96"]


@pytest.mark.parametrize("bad_row", [
    "skin,2_54,10,60,100", "skin,500,4_0.2,60,100", "skin,1e308,10,60,100",
    "skin,1e9,10,60,100", "skin,1e-300,10,60,100", "skin,5,10,60,100", "skin,2000000,10,60,100",
    "skin,500,10,60,100.5", "skin,500,60,10,100", "skin,500.0,10,60,100", "skin,500,10,60",
    "skin,500,10,60,100,1", "bad/name,600,10,60,100", "9skin,600,10,60,100", ",600,10,60,100",
    "skin,600,,60,100", "skin,600,1.2.3,60,100", "skin,600,.,60,100", "skin,600,nan,60,100",
    "skin,600,inf,60,100", "skin,600,10,60,99.9", "skin,600,0,0,0",
    "skin,600,٣,60,100", "skin,600,1" + "0" * 400 + ",60,100", "skin," + "9" * 400 + ",10,60,100",
    "skin,600,10,60,1" + "0" * 30, 'skin,600,"10",60,"x"', "skin,600,10,60,100 x",
    "s" * 200_000 + ",600,10,60,100",
])
@pytest.mark.parametrize("where", [0, 2, 3])
def test_block_reader_refuses_what_the_row_reader_refuses(monkeypatch, bad_row, where):
    rows = ROWS[:where] + [bad_row] + ROWS[where:]
    text = HEADER + "\n" + "\n".join(rows) + "\n"
    with pytest.raises(DataFileError) as want:
        _row_by_row(text, name="m.csv")
    monkeypatch.setattr(loader, "_BLOCK_ROWS", 2)
    assert not _took_blocks(text)
    with pytest.raises(DataFileError) as got:
        parse_csv(text, name="m.csv")
    assert str(got.value) == str(want.value)
    assert got.value.__dict__ == want.value.__dict__


@pytest.mark.parametrize("odd_row", [
    "skin,+600,10,60,100", "skin,6e2,10,60,100", "skin,600,1e1,60,100", " skin , 600 ,10,60,100",
    '"skin","600",10,60,100', "skin,600,10,60,100 ", "# a comment after the header",
    "   ", "skin,600,10,60,1e2", "skin,600,-0,60,100",
])
def test_rows_that_are_not_plain_are_read_row_by_row(odd_row):
    text = HEADER + "\n" + "\n".join(ROWS + [odd_row]) + "\n"
    assert not _took_blocks(text)
    _same_profiles(parse_csv(text), _row_by_row(text))


def test_a_cell_beyond_the_csv_field_limit_is_one_line_not_a_traceback():
    for text in (HEADER + "\n" + "s" * 200_000 + ",600,10,60,100\n",
                 "tissue,wavelength_nm," + "1" * 200_000 + "\nskin,600,100\n"):
        with pytest.raises(DataFileError, match="line [12]: is not readable as CSV"):
            parse_csv(text)


def test_renormalize_in_blocks_refuses_a_zero_last_value(monkeypatch):
    text = HEADER + "\nskin,500,0,0,0\n"
    assert not _took_blocks(text, renormalize=True)
    with pytest.raises(DataFileError, match="not 100"):
        parse_csv(text, renormalize=True)
    text = HEADER + "\nskin,500,1,2,50\nskin,600,10,20,100\n"
    assert _took_blocks(text, renormalize=True)
    _same_profiles(parse_csv(text, renormalize=True),
                   _row_by_row(text, renormalize=True))


def test_a_low_decimal_precision_sends_long_cells_row_by_row(monkeypatch):
    """float(Decimal(cell) / 100) rounds to the context's precision first: the block reader
    steps aside when a cell has more digits than that."""
    import decimal

    text = HEADER + "\nskin,500,10.123456,60.654321,100\n"
    with decimal.localcontext(prec=5):
        assert not _took_blocks(text)
        _same_profiles(parse_csv(text), _row_by_row(text))
    assert _took_blocks(text)


def test_resolution_counts_the_value_cells_only(monkeypatch):
    text = HEADER + "\nskin,500.12345,10.5,60.25,100\nskin,600,1,2.125,100\n"
    (p, _) = parse_csv(text)
    assert p.provenance["resolution_pct"] == 10.0 ** -3
    _same_profiles(parse_csv(text), _row_by_row(text))


def test_a_file_of_many_blocks(monkeypatch):
    from phasedb.bench import synthetic_csv
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.csv"
        synthetic_csv(path, 300)
        text = path.read_text()
    monkeypatch.setattr(loader, "_BLOCK_ROWS", 64)
    assert _took_blocks(text)
    _same_profiles(parse_csv(text), _row_by_row(text))


# -- profiles in bulk -------------------------------------------------------------------
def test_profile_rows_equal_profiles_one_by_one():
    w, c = _spectrum(7, 5, 3)
    theta = [5.0, 10.0, 30.0, 90.0, 180.0]
    names = ["a", "b", "a", "c", "a", "b", "a"]
    bulk = Profile._rows(names, w, theta, c, source="model", provenance={"file": "x"})
    one = [Profile(t, wi, theta, ci, source="model", provenance={"file": "x"})
           for t, wi, ci in zip(names, w, c)]
    assert bulk == one
    for p, q in zip(bulk, one):
        assert vars(p).keys() == vars(q).keys()
        for k in vars(q):
            x, y = getattr(p, k), getattr(q, k)
            if isinstance(x, np.ndarray):
                assert x.tobytes() == y.tobytes()
            elif k == "provenance":
                assert dict(x) == dict(y)
            else:
                assert x == y or x is y
        assert p.cdf(0.3) == q.cdf(0.3) and p.mean_cosine == q.mean_cosine


@pytest.mark.parametrize("change", ["decreasing", "last", "nan", "wavelength", "theta", "name",
                                    "source"])
def test_profile_rows_raise_what_profile_raises(change):
    w, c = _spectrum(4, 3, 9)
    c = c.copy()
    theta = np.array([10.0, 20.0, 30.0])
    names = ["a"] * 4
    source = "measured"
    if change == "decreasing":
        c[2, 1] = c[2, 0] - 0.01
    elif change == "last":
        c[1, -1] = 1.0 - 1e-16
    elif change == "nan":
        c[3, 0] = np.nan
    elif change == "wavelength":
        w = w.copy()
        w[0] = -1.0
    elif change == "theta":
        theta = np.array([10.0, 10.0, 30.0])
    elif change == "name":
        names = ["a", "", "a", "a"]
    else:
        source = "guessed"
    with pytest.raises(ParameterError) as want:
        [Profile(t, wi, theta, ci, source=source) for t, wi, ci in zip(names, w, c)]
    with pytest.raises(ParameterError) as got:
        Profile._rows(names, w, theta, c, source=source)
    assert str(got.value) == str(want.value)


def test_profile_rows_refuse_mismatched_lengths():
    w, c = _spectrum(4, 3, 9)
    with pytest.raises(ParameterError, match="3 tissue names"):
        Profile._rows(["a"] * 3, w, [1.0, 2.0, 3.0], c)
    assert Profile._rows([], np.empty(0), [1.0], np.empty((0, 1))) == []


# -- one BLAS thread --------------------------------------------------------------------
def test_fit_does_not_depend_on_the_callers_blas_threads():
    """LAPACK's SVD of a large matrix changes in the last bits with its thread count; the
    fit runs on one thread whatever the caller set (a difference shows on 2+ cores)."""
    import sklearn.decomposition  # noqa: F401 (its BLAS loaded before the limits below)
    from threadpoolctl import threadpool_limits

    w, c = _spectrum(100_000, 13, 4)
    states = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads, user_api="blas"):
            model = SpectralPCA(n_components=5, cross_validate=False).fit(w, c)
        states.append(model.to_state())
    for key, value in states[0].items():
        np.testing.assert_array_equal(np.asarray(value), np.asarray(states[1][key]), err_msg=key)


# -- the written database is read once ------------------------------------------------------
def test_build_reads_the_written_file_once_and_returns_what_it_verified(tmp_path, monkeypatch):
    from phasedb import PhaseDB
    from phasedb.database import db as db_module
    from phasedb.measured import store

    reads = []
    real = store._read_verified
    monkeypatch.setattr(store, "_read_verified", lambda *a: reads.append(a[1]) or real(*a))
    built = PhaseDB.build(db_module.shipped_data_files(), out=tmp_path / "x.h5")
    assert len(reads) == 1  # the verification before the rename; no second read after it
    again = PhaseDB.open(tmp_path / "x.h5")
    assert built.tissues == again.tissues
    for t in built.tissues:
        np.testing.assert_array_equal(built.wavelengths(t), again.wavelengths(t))
        assert built._record(t).models.keys() == again._record(t).models.keys()


# -- the fit's PCA without importing scikit-learn ----------------------------------------
@pytest.mark.parametrize("n, m, seed", [(2, 5, 0), (3, 13, 1), (40, 13, 2), (13, 40, 3),
                                        (1000, 13, 4), (6, 6, 5)])
def test_full_pca_equals_scikit_learns_bit_for_bit(n, m, seed):
    from sklearn.decomposition import PCA

    from phasedb.spectral.pca import _full_pca

    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, m)) @ rng.normal(size=(m, m))
    if seed == 5:
        x[:, 3] = x[:, 2]  # rank-deficient: a zero singular value, its sign rule included
    k = min(n - 1, m)
    pca = PCA(n_components=k, svd_solver="full").fit(x)
    mean, components, scores, variance, ratio = _full_pca(x, k)
    for got, want in ((mean, pca.mean_), (components, pca.components_),
                      (scores, pca.transform(x)), (variance, pca.explained_variance_),
                      (ratio, pca.explained_variance_ratio_)):
        assert got.dtype == want.dtype and got.shape == want.shape
        assert got.tobytes() == want.tobytes()


def test_a_build_does_not_import_scikit_learn(tmp_path):
    """Its import takes longer than the fits of a hundred tissues."""
    import subprocess
    import sys

    code = ("import sys; from phasedb import PhaseDB; from phasedb.database.db import "
            "shipped_data_files; PhaseDB.build(shipped_data_files(), out=sys.argv[1]); "
            "print('sklearn' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "x.h5")],
                          capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["False"]
    # nor does reading it back, an interpolated query or the compression summary; the
    # model handed to a user is the estimator
    code = ("import sys; from phasedb import PhaseDB; db = PhaseDB.open(sys.argv[1]); "
            "t = next(t for t in db.tissues if len(db.wavelengths(t)) > 1); "
            "w = db.wavelengths(t); db.profile(t, (w[0] + w[1]) / 2); db.compression(t); "
            "print('sklearn' in sys.modules); m = db.spectral_model(t); "
            "print('sklearn' in sys.modules, type(m).__name__)")
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "x.h5")],
                          capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["False", "True", "SpectralPCA"]


def test_the_users_model_is_the_databases_numbers_with_scikit_learns_protocol(tmp_path):
    from sklearn.base import clone

    from phasedb import PhaseDB
    from phasedb.database.db import shipped_data_files
    from phasedb.spectral.pca import as_estimator

    db = PhaseDB.build(shipped_data_files(), out=tmp_path / "x.h5")
    t = next(t for t in db.tissues if len(db.wavelengths(t)) > 1)
    inner, model = db._model(t), db.spectral_model(t)
    assert type(inner) is SpectralModel and isinstance(model, SpectralPCA)
    w = np.linspace(*model.wavelength_range_nm, 7)
    assert np.array_equal(model.predict(w), inner.predict(w))
    assert model.get_params() == clone(model).get_params()
    assert as_estimator(model) is model and db.spectral_model(t) is model
    with pytest.raises(TypeError, match="takes a SpectralModel"):
        as_estimator(object())


# -- tables of profiles ---------------------------------------------------------------------
def test_csv_tables_hold_the_profiles_load_csv_returns(tmp_path):
    from phasedb.measured.loader import load_csv, load_csv_table
    from phasedb.measured.profile import ProfileTable

    path = tmp_path / "t.csv"
    path.write_text(HEADER + "\n" + "\n".join(ROWS + ["skin2,700,5,50,100"]) + "\n")
    table = load_csv_table(path)
    assert table.names == ("skin", "fat", "skin2") and table.codes.tolist() == [0, 0, 1, 2]
    assert not table.cumulative.flags.writeable and len(table) == 4
    _same_profiles(table.profiles(), load_csv(path))
    (again,) = ProfileTable.of_profiles(load_csv(path))
    for key in ("codes", "wavelength_nm", "theta_upper_deg", "cumulative"):
        assert getattr(again, key).tobytes() == getattr(table, key).tobytes()
    assert again.names == table.names and dict(again.provenance) == dict(table.provenance)


def test_profile_tables_of_mixed_profiles_split_where_the_grid_or_provenance_changes():
    from phasedb.measured.profile import ProfileTable

    a = Profile("a", 500.0, [10.0, 20.0], [0.5, 1.0], provenance={"file": "x"})
    b = Profile("b", 510.0, [10.0, 20.0], [0.25, 1.0], provenance={"file": "x"})
    c = Profile("a", 520.0, [10.0, 30.0], [0.5, 1.0], provenance={"file": "x"})
    d = Profile("a", 530.0, [10.0, 30.0], [0.5, 1.0], provenance={"file": "y"})
    tables = ProfileTable.of_profiles([a, b, c, d])
    assert [len(t) for t in tables] == [2, 1, 1]
    assert [p for t in tables for p in t.profiles()] == [a, b, c, d]
    with pytest.raises(ParameterError, match="a table of 2 rows"):
        ProfileTable(("a",), [0, 1], [500.0, 510.0], [10.0], [[1.0], [1.0]])


def test_long_number_cells_are_read_by_float_in_blocks(monkeypatch):
    """Cells of more than 15 characters (more digits than a double holds exactly as an
    integer) take float() cell by cell, to the same numbers."""
    rows = ["skin,500.123456789012345,10.1234567890123456,60,100",
            "skin,501,0.30000000000000004,60.00000000000000001,100.000000000000000",
            "fat,500,1,2,99.96"]
    text = HEADER + "\n" + "\n".join(rows) + "\n"
    monkeypatch.setattr(loader, "_BLOCK_ROWS", 2)
    assert _took_blocks(text)
    _same_profiles(parse_csv(text), _row_by_row(text))
    for bad in ("skin,600,10.1234567890123456.1,60,100", "skin,600,10.12345678901234567,6x,100"):
        assert not _took_blocks(text + bad + "\n")


def test_names_in_blocks_keep_their_first_appearance_order(monkeypatch):
    rows = [f"{t},{500 + k},10,60,100" for k, t in enumerate(
        ["b", "a", "a", "c", "b", "a" * 70, "c", "a" * 70, "d1", "d1"])]
    text = HEADER + "\n" + "\n".join(rows) + "\n"
    for block_rows in (1, 3, 8192):
        monkeypatch.setattr(loader, "_BLOCK_ROWS", block_rows)
        assert _took_blocks(text)
        _same_profiles(parse_csv(text), _row_by_row(text))
        table = loader.parse_csv_table(text)
        assert table.names == ("b", "a", "c", "a" * 70, "d1")
    for bad in ("a\0,700,10,60,100", "a.b,700,10,60,100", "é,700,10,60,100"):
        assert not _took_blocks(text + bad + "\n")


def test_read_whole_equals_reading_the_dataset_with_h5py():
    """The low-level read a database's verification uses: the same value, type and shape as
    ``ds[()]`` for every kind of dataset phasedb writes (and strings, which it hands on)."""
    import io

    import h5py

    from phasedb.measured.sealed import read_whole

    cases = {"scalar": np.float64(3.5), "int": np.int64(7), "empty": np.empty(0),
             "empty2": np.empty((0, 3)), "matrix": np.arange(12.0).reshape(3, 4),
             "big_endian": np.arange(5, dtype=">f8"), "f32": np.arange(4, dtype=np.float32),
             "bool": np.array([True, False]), "bool_scalar": np.bool_(True), "text": "hello",
             "u8": np.arange(3, dtype=np.uint8), "nan": np.array([np.nan, -np.inf, 0.0])}
    with h5py.File(io.BytesIO(), "w") as f:
        for key, value in cases.items():
            f[key] = value
        f.create_dataset("gzip", data=np.arange(1000.0), chunks=(1000,), compression="gzip",
                         shuffle=True)
        f.create_dataset("unwritten", shape=(3,), dtype="f8")
        for key in f:
            want, got = f[key][()], read_whole(f[key])
            assert type(got) is type(want), key
            assert np.asarray(got).dtype == np.asarray(want).dtype, key
            assert np.asarray(got).shape == np.asarray(want).shape, key
            assert np.asarray(got).tobytes() == np.asarray(want).tobytes(), key


# -- memory bounded by the chunked paths -------------------------------------------------
@pytest.mark.parametrize("store", ["both", "model"])
def test_a_chunked_build_never_reads_more_than_a_chunk_of_rows(tmp_path, monkeypatch, store):
    """Out of core (``chunk_rows``) the rows of a dense file are read, fitted and written
    a chunk at a time: no read of the whole tissue, whatever is stored. (A model-only
    tissue's storage check reads blocks of SpectralPCA._STORAGE_ROWS, 4096 rows, whatever
    ``chunk_rows`` is: a bound of its own, set to the chunk here.)"""
    import h5py

    from phasedb import PhaseDB
    from phasedb.measured import dense

    w, c = _spectrum(60, 9, 12)
    path = tmp_path / "dense.h5"
    with h5py.File(path, "w") as f:
        g = f.create_group("tissues/tissue")
        g["wavelength_nm"], g["theta_upper_deg"], g["cumulative"] = w, 5.0 * np.arange(1, 10), c
    monkeypatch.setattr(SpectralModel, "_STORAGE_ROWS", 8)
    reads = []
    real = dense.DenseTissue.read
    monkeypatch.setattr(dense.DenseTissue, "read",
                        lambda self, a, b: reads.append(b - a) or real(self, a, b))
    db = PhaseDB.build([], hdf5_files=[path], out=tmp_path / "x.h5", store=store,
                       chunk_rows=8, tolerance_pct=0.5)
    assert reads and max(reads) <= 8 and sum(reads) >= 2 * 60
    np.testing.assert_array_equal(db.wavelengths("tissue"), w)


def test_the_csv_block_reader_holds_one_block_of_rows_at_a_time(monkeypatch):
    """The temporaries of the block reader grow with _BLOCK_ROWS, not with the file."""
    seen = []
    real = loader._plain_block
    monkeypatch.setattr(loader, "_plain_block",
                        lambda block, *a: seen.append(len(block)) or real(block, *a))
    monkeypatch.setattr(loader, "_BLOCK_ROWS", 4)
    text = HEADER + "\n" + "\n".join(f"skin,{500 + k},10,60,100" for k in range(10)) + "\n"
    assert len(parse_csv(text)) == 10
    assert seen == [4, 4, 2]


@pytest.mark.parametrize("data", ["shipped", "synthetic"])
def test_a_build_from_blocks_writes_the_file_a_row_by_row_build_writes(tmp_path, data):
    """End to end: the block reader and tables against the row reader and Profile objects
    (each file's Profiles gathered into a table again), the two files byte for byte."""
    from phasedb import PhaseDB
    from phasedb.database import db as db_module
    from phasedb.measured.loader import load_csv
    from phasedb.measured.profile import ProfileTable
    from phasedb.bench import synthetic_csv

    def via_profiles(path, **kw):
        (table,) = ProfileTable.of_profiles(load_csv(path, **kw))
        return table

    if data == "shipped":
        files = db_module.shipped_data_files()
    else:
        files = [tmp_path / "s.csv"]
        synthetic_csv(files[0], 40, n_tissues=3)
    fast = PhaseDB.build(files, out=tmp_path / "fast.h5")
    with pytest.MonkeyPatch.context() as m:
        m.setattr(loader, "_plain_rows", lambda *a, **k: None)
        m.setattr(db_module, "load_csv_table", via_profiles)
        slow = PhaseDB.build(files, out=tmp_path / "slow.h5")
    assert (tmp_path / "fast.h5").read_bytes() == (tmp_path / "slow.h5").read_bytes()
    assert fast.tissues == slow.tissues
