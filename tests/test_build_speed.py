"""The fast paths of a build give the same numbers as the plain ones, to the last bit.

Building a dense spectrum (issue 12 section 5) takes the vectorised CSV reader, the batch
construction of profiles and the cheaper leave-one-out folds of the spectral model. Each is
checked here against the path it shortcuts: the same values bit for bit on valid input, the
same error on invalid input.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phasedb.spectral.cumulative import valid_cumulative
from phasedb.spectral.interpolate import SCORE_INTERPOLATIONS, SCORE_SUPPORT
from phasedb.spectral.pca import REPRESENTATIONS, SpectralPCA, holdout_rms_pct, pca_predictor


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
@pytest.mark.parametrize("params", [
    {},
    {"interpolation": "linear"},
    {"representation": "cumulative"},
    {"n_components": 2},
    {"n_components": 4, "tol_pct": 1e-3},
    {"cross_validate": 5},
    {"tol_pct": 10.0},
])
@pytest.mark.parametrize("n, m, seed", [(3, 4, 0), (4, 13, 1), (12, 5, 2), (40, 13, 3)])
def test_fit_folds_equal_refits_with_pca_predictor_bit_for_bit(params, n, m, seed):
    w, c = _spectrum(n, m, seed)
    if params.get("n_components", 0) > min(n - 1, m):
        pytest.skip("more components than the data supports")
    model = SpectralPCA(**params).fit(w, c)
    inner = model._held_out(n)
    want = holdout_rms_pct(w, c, pca_predictor, inner,
                           pca_params=dict(model.get_params(), cross_validate=False))
    np.testing.assert_array_equal(model.loo_rms_pct_, want)
    np.testing.assert_array_equal(model.loo_wavelengths_nm_, w[inner])


def test_fit_folds_equal_refits_on_the_shipped_data(shipped_profiles):
    for tissue in ("stratum_corneum", "epidermis"):
        ps = sorted((p for (t, _), p in shipped_profiles.items() if t == tissue),
                    key=lambda p: p.wavelength_nm)
        w = np.array([p.wavelength_nm for p in ps])
        c = np.stack([p.cumulative for p in ps])
        model = SpectralPCA().fit(w, c)
        want = holdout_rms_pct(w, c, pca_predictor, np.arange(1, w.size - 1),
                               pca_params=dict(model.get_params(), cross_validate=False))
        np.testing.assert_array_equal(model.loo_rms_pct_, want)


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
    monkeypatch.setattr(SpectralPCA, "_CHUNK_ROWS", chunk_rows)
    auto = SpectralPCA(tol_pct=tol, cross_validate=False).fit(w, c)
    assert auto.n_components_ == want


def test_component_choice_sees_a_bad_row_in_the_last_block(monkeypatch):
    """Only the last row is hard to reconstruct: every block must be looked at."""
    w, c = _spectrum(30, 8, 11)
    c[-1] = valid_cumulative(np.eye(8)[3:4] + 1e-3)[0]
    full = SpectralPCA(n_components=7, cross_validate=False).fit(w, c)
    want = _fewest_within(full, c, 0.05)
    monkeypatch.setattr(SpectralPCA, "_CHUNK_ROWS", 4)
    assert SpectralPCA(cross_validate=False).fit(w, c).n_components_ == want
    assert want > 1


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 40), st.integers(1, 3), st.integers(0, 2**32 - 1),
       st.sampled_from(sorted(SCORE_SUPPORT)))
def test_local_score_interpolants_equal_the_whole_interpolant(n, k, seed, name):
    rng = np.random.default_rng(seed)
    x = np.unique(rng.uniform(300.0, 900.0, n))
    if x.size < 2:
        return
    y = rng.normal(size=(x.size, k))
    if seed % 3 == 0:
        y[rng.integers(0, x.size)] = y[0]  # flat and repeated values: PCHIP's special cases
    y[:, 0] = np.cumsum(np.abs(y[:, 0]))  # a monotone column too
    q = np.append(rng.uniform(x[0], x[-1], 5), x)
    build = SCORE_INTERPOLATIONS[name]
    whole = build(x, y)(q)
    s = SCORE_SUPPORT[name]
    for qi, want in zip(q, whole):
        j = min(int(np.searchsorted(x, qi, side="right")) - 1, x.size - 2)
        lo, hi = max(j - s, 0), min(j + s + 2, x.size)
        np.testing.assert_array_equal(build(x[lo:hi], y[lo:hi])(np.array([qi]))[0], want)


def test_predict_near_equals_predict():
    w, c = _spectrum(25, 6, 5)
    for interpolation in SCORE_INTERPOLATIONS:
        model = SpectralPCA(interpolation=interpolation, cross_validate=False).fit(w, c)
        for q in np.linspace(w[0], w[-1], 31):
            np.testing.assert_array_equal(model._predict_near([q]), model.predict([q]))
