"""Layout 4: a model-only tissue's scores across wavelength stored as a cubic B-spline.

The spline is kept only where every stored profile, reconstructed from the decoded scores
and the stored components, is within the tolerance and the block is smaller than the
scores; the reader decodes exactly the scores the writer checked, and refuses a damaged or
inconsistent block.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline

from phasedb import PhaseDB
from phasedb.cli import main
from phasedb.database.build import model_params
from phasedb.foundation.errors import DatabaseError
from phasedb.measured import score_spline
from phasedb.measured.sealed import seal
from phasedb.measured.store import LAYOUT_VERSION, read_database
from phasedb.spectral import smooth_scores
from phasedb.spectral.pca import SpectralPCA
from phasedb.bench import synthetic_csv

GOLDEN = Path(__file__).parent / "data" / "golden"
MODEL = "tissues/gamma/models/spectral"


# -- the codec ------------------------------------------------------------------------------
def _knots(w, ki):
    b = w[ki]
    return np.concatenate([[b[0]] * 3, b, [b[-1]] * 3])


@settings(max_examples=60, deadline=None)
@given(st.integers(6, 80), st.integers(0, 2**32 - 1))
def test_decode_is_the_clamped_cubic_b_spline_scipy_evaluates(n, seed):
    rng = np.random.default_rng(seed)
    w = np.sort(rng.uniform(300.0, 900.0, n))
    w = np.unique(w)
    if w.size < 6:
        return
    n = w.size
    inner = np.sort(rng.choice(np.arange(1, n - 1), size=int(rng.integers(0, n // 3 + 1)),
                               replace=False))
    ki = np.concatenate([[0], inner, [n - 1]])
    c = rng.normal(size=(ki.size + 2, 3))
    got = score_spline.decode(w, ki, c)
    want = BSpline(_knots(w, ki), c, 3)(w)  # an independent implementation
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(c).max())
    values, _ = score_spline.basis(w, ki)
    np.testing.assert_allclose(values.sum(axis=1), 1.0, rtol=0, atol=8 * 2.0**-53)
    assert np.all(values >= 0)


def test_decode_is_deterministic_and_reads_float32_coefficients_exactly():
    w = np.linspace(400.0, 1000.0, 601)
    ki = np.array([0, 100, 250, 251, 400, 600])
    c = np.random.default_rng(1).normal(size=(ki.size + 2, 4)).astype(np.float32)
    a = score_spline.decode(w, ki, c)
    b = score_spline.decode(w.copy(), ki.astype(np.int32), c.copy())
    assert a.dtype == np.float64 and a.tobytes() == b.tobytes()
    assert np.array_equal(a, score_spline.decode(w, ki, c.astype(np.float64)))
    # at the ends the clamped spline is its end coefficients
    assert np.array_equal(a[0], c[0].astype(np.float64)) and np.array_equal(a[-1], c[-1].astype(np.float64))


def test_digest_is_of_float64_little_endian_values():
    s = np.arange(6.0).reshape(3, 2)
    assert score_spline.digest(s) == score_spline.digest(s.astype(">f8"))
    t = s.copy()
    t[2, 1] = np.nextafter(t[2, 1], np.inf)
    assert score_spline.digest(s) != score_spline.digest(t)
    assert score_spline.digest(s) != score_spline.digest(s.T)  # C order of the shape written


# -- error control --------------------------------------------------------------------------
def test_knots_are_added_where_the_error_demands():
    w = np.linspace(0.0, 1.0, 201)
    # smooth everywhere, one fast ripple near 0.8
    s = np.stack([np.sin(3 * w) + 0.02 * np.exp(-((w - 0.8) / 0.01) ** 2), np.cos(2 * w)], axis=1)

    def check(decoded):
        return (100.0 * np.max(np.abs(decoded - s), axis=1),)

    block, decoded, checked, passes, why = smooth_scores.encode(
        w, s, check, 0.01, np.float64, lambda b: 8 * b["coefficients"].size, 8 * s.size)
    assert block is not None and passes > 1 and why == ""
    assert np.max(checked[0]) <= 0.01
    assert np.array_equal(decoded, score_spline.decode(w, block["knot_index"], block["coefficients"]))
    breaks = w[block["knot_index"]]
    near = np.sum(np.abs(breaks - 0.8) < 0.1)
    far = np.sum(np.abs(breaks - 0.3) < 0.1)
    assert near > 2 * max(far, 1)  # dense knots at the ripple, sparse elsewhere


@settings(max_examples=40, deadline=None)
@given(st.integers(5, 300), st.floats(0.5, 40.0), st.floats(1e-6, 1.0),
       st.sampled_from([np.float32, np.float64]), st.integers(0, 2**32 - 1))
def test_a_kept_spline_meets_the_tolerance_and_decodes_as_checked(n, freq, tol, dtype, seed):
    rng = np.random.default_rng(seed)
    w = np.sort(rng.choice(np.arange(4000), size=n, replace=False)) * 0.25 + 400.0
    x = (w - w[0]) / (w[-1] - w[0])
    s = np.stack([np.sin(freq * x + rng.uniform(0, 6)), x**3 - x], axis=1)

    def check(decoded):
        return (100.0 * np.max(np.abs(decoded - s), axis=1),)

    limit = s.size * np.dtype(dtype).itemsize
    out = smooth_scores.encode(w, s, check, tol, dtype,
                               lambda b: b["coefficients"].nbytes + b["knot_index"].nbytes, limit)
    if out.block is None:
        assert out.why and out.scores is None
        return
    assert np.max(out.checked[0]) <= tol
    assert out.block["coefficients"].dtype == dtype
    assert out.block["coefficients"].nbytes + out.block["knot_index"].nbytes < limit
    read = score_spline.decode_block(out.block, w.copy(), 2)  # as a reader decodes it
    assert read.tobytes() == out.scores.tobytes()


def test_noise_is_not_splined_and_says_why():
    w = np.linspace(0.0, 1.0, 60)
    s = np.random.default_rng(0).normal(size=(60, 2))
    out = smooth_scores.encode(w, s, lambda d: (100 * np.max(np.abs(d - s), axis=1),), 1e-3,
                               np.float32, lambda b: 4 * b["coefficients"].size, 4 * s.size)
    assert out.block is None and out.scores is None and "spline" in out.why


def test_a_block_no_smaller_than_the_array_is_not_kept():
    w = np.linspace(0.0, 1.0, 50)
    s = np.stack([w, w * w], axis=1)
    out = smooth_scores.encode(w, s, lambda d: (np.zeros(50),), 1.0, np.float32,
                               lambda b: 1000, 999)
    assert out.block is None and "1000 bytes" in out.why and "999" in out.why


# -- the stored model -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("spline")
    csv = tmp / "dense.csv"
    synthetic_csv(csv, 150, tissue="gamma")
    raw = PhaseDB.build([csv], out=tmp / "raw.h5")
    model = PhaseDB.build([csv], out=tmp / "model.h5", store="model", tolerance_pct=0.05)
    return raw, model, tmp


def test_smooth_scores_are_stored_as_a_spline_smaller_than_the_array(built):
    _, model, _ = built
    storage = model.compression("gamma")["model_storage"]
    scores = storage["scores"]
    assert scores["kind"] == "cubic B-spline" and storage["precision"] == "float32"
    assert scores["bytes"] < scores["array_bytes"]
    assert storage["arrays"] == ["components", "mean", "scores_spline"]
    with h5py.File(model.path, "r") as f:
        assert f.attrs["layout_version"] == LAYOUT_VERSION == 4
        g = f[MODEL]
        assert "scores" not in g
        ds = g["scores_spline"]
        assert ds.dtype == np.float32 and ds.shape == (scores["coefficients"], 3)
        assert ds.attrs["knot_index"].size == scores["knots"]


def test_the_reader_decodes_the_scores_the_check_used_bit_for_bit(built):
    raw, model, _ = built
    cum = np.stack([p.cumulative for p in raw.measured("gamma")])
    w = raw.wavelengths("gamma")
    fitted = SpectralPCA(**model_params(w.size, 0.05)).fit(w, cum)  # as the build fits it
    state = fitted.storage_state(lambda a, b: cum[a:b])
    assert state["storage"]["scores"]["kind"] == "cubic B-spline"
    read = model.spectral_model("gamma")
    assert read.scores_.tobytes() == np.asarray(state["scores"], np.float64).tobytes()
    assert state["scores_spline"]["sha256"] == score_spline.digest(read.scores_)
    # the recorded errors are those of the stored model: recomputed from what was read
    got = np.stack([p.cumulative for p in model.measured("gamma")])
    actual = 100 * np.max(np.abs(got - cum), axis=1)
    recorded = read.profile_error_pct_
    assert actual.max() <= 0.05
    assert np.all(recorded >= actual)
    np.testing.assert_allclose(recorded, actual, rtol=2 * 2.0**-23, atol=1e-12)


def test_out_of_core_builds_choose_the_spline_with_the_same_check(built):
    raw, _, tmp = built
    db = PhaseDB.build([], hdf5_files=[raw.path], out=tmp / "chunked.h5", store="model",
                       tolerance_pct=0.05, chunk_rows=16)  # rows read in blocks, every pass
    assert db.compression("gamma")["model_storage"]["scores"]["kind"] == "cubic B-spline"
    cum = np.stack([p.cumulative for p in raw.measured("gamma")])
    got = np.stack([p.cumulative for p in db.measured("gamma")])
    actual = 100 * np.max(np.abs(got - cum), axis=1)
    recorded = db.spectral_model("gamma").profile_error_pct_
    assert actual.max() <= 0.05 and np.all(recorded >= actual)


def test_info_json_names_the_spline(built, capsys):
    _, model, _ = built
    assert main(["info", "--db", str(model.path), "--json"]) == 0
    t = json.loads(capsys.readouterr().out)["tissues"]["gamma"]
    assert t["model_storage"]["scores"]["kind"] == "cubic B-spline"
    assert main(["info", "--db", str(model.path)]) == 0
    assert "scores as a cubic B-spline" in capsys.readouterr().out


def test_too_few_wavelengths_keep_the_array_and_say_why(tmp_path):
    csv = tmp_path / "few.csv"
    synthetic_csv(csv, 4, tissue="few")
    db = PhaseDB.build([csv], out=tmp_path / "few.h5", store="model")
    scores = db.compression("few")["model_storage"]["scores"]
    assert scores["kind"] == "array" and "4 wavelengths" in scores["spline"]
    with h5py.File(db.path, "r") as f:
        assert "scores" in f["tissues/few/models/spectral"]


def test_the_layout_4_golden_file_reads_as_written():
    expected = json.loads((GOLDEN / "expected.json").read_text())["layout4-model.h5"]
    db = PhaseDB.open(GOLDEN / "layout4-model.h5")
    assert db.layout_version == expected["layout_version"] == 4
    assert db.compression("gamma")["model_storage"]["scores"]["kind"] == "cubic B-spline"
    assert db.compression("alpha")["model_storage"]["scores"]["kind"] == "array"
    for tissue, digest in expected["scores_sha256"].items():
        # the decoded scores, bit for bit as the writing machine's check saw them
        assert score_spline.digest(db.spectral_model(tissue).scores_) == digest
    for tissue, rows in expected["profiles"].items():
        for wl, (cumulative, source) in rows.items():
            p = db.profile(tissue, float(wl))
            assert p.source == source
            np.testing.assert_allclose(p.cumulative, cumulative, rtol=0, atol=1e-15)


# -- damaged and inconsistent blocks --------------------------------------------------------
def _crafted(tmp_path, edit, *, version=None):
    path = tmp_path / "crafted.h5"
    shutil.copyfile(GOLDEN / "layout4-model.h5", path)
    with h5py.File(path, "r+") as f:
        edit(f[MODEL], f)
        if version is not None:
            f.attrs["layout_version"] = version
    seal(path, "phasedb")  # crafted damage that passes the checksum
    return path


def _replace(g, key, data, attrs=None):
    old = dict(g[key].attrs) if attrs is None else attrs
    del g[key]
    ds = g.create_dataset(key, data=data)
    for k, v in old.items():
        ds.attrs[k] = v


def _attr(key, value):
    def edit(g, _):
        g["scores_spline"].attrs[key] = value
    return edit


def _coefficients(change):
    def edit(g, _):
        _replace(g, "scores_spline", change(g["scores_spline"][()]))
    return edit


def _one_ulp(c):
    c = c.copy()
    c[3, 1] = np.nextafter(c[3, 1], np.float32(np.inf))
    return c


def _nan(c):
    c = c.copy()
    c[0, 0] = np.nan
    return c


BAD_BLOCKS = {
    "knots not increasing": (_attr("knot_index", np.array([0, 30, 20, 59], np.int32)),
        "does not increase strictly"),
    "knots not ending at the last wavelength": (_attr("knot_index", np.array([0, 15, 30, 58], np.int32)),
        "does not increase strictly"),
    "knots of float type": (_attr("knot_index", np.array([0.0, 59.0])), 'not a 1-d integer array'),
    "one knot": (_attr("knot_index", np.array([0], np.int32)), 'not a 1-d integer array'),
    "another kind": (_attr("kind", np.bytes_(b"chebyshev")), "of kind 'chebyshev'"),
    "another degree": (_attr("degree", 2), 'expected 3'),
    "a degree of float type": (_attr("degree", 3.0), 'expected 3'),
    "a shortened digest": (_attr("sha256", np.bytes_(b"0" * 63)), 'not 64 hex digits'),
    "another digest": (_attr("sha256", np.bytes_(b"0" * 64)),
        "differ from those the file was checked with"),
    "an extra attribute": (_attr("origin", 1), 'not a dataset with the attributes'),
    "a coefficient one ulp off": (_coefficients(_one_ulp),
        "differ from those the file was checked with"),
    "a NaN coefficient": (_coefficients(_nan), 'non-finite'),
    "a row of coefficients fewer": (_coefficients(lambda c: c[:-1]), 'expected shape (10, 3)'),
    "a column of coefficients fewer": (_coefficients(lambda c: c[:, :-1]),
        "expected shape (10, 3)"),
    "integer coefficients": (_coefficients(lambda c: np.round(c).astype(np.int32)),
        "of float32 or float64"),
    "float16 coefficients": (_coefficients(lambda c: c.astype(np.float16)),
        "of float32 or float64"),
    "scores stored both ways": (lambda g, _: g.create_dataset("scores", data=np.zeros((60, 3))),
        "both as an array and as a spline"),
    "a group for the block": (lambda g, _: (g.__delitem__("scores_spline"), g.create_group("scores_spline")),
        "not a dataset with the attributes"),
    "no block, a record naming it": (lambda g, _: g.__delitem__("scores_spline"),
        "the file holds none"),
    "a block its record does not name": (lambda g, _: g["storage/scores"].attrs.__setitem__(
        "kind", np.bytes_(b"array")), 'its storage record does not name'),
    "no components to decode against": (lambda g, _: g.__delitem__("components"),
        "components array to decode against"),
}


@pytest.mark.parametrize("what", sorted(BAD_BLOCKS))
def test_a_damaged_or_inconsistent_spline_block_is_refused_in_one_line(tmp_path, what):
    edit, why = BAD_BLOCKS[what]
    path = _crafted(tmp_path, edit)
    with pytest.raises(DatabaseError, match="damaged") as exc:
        read_database(path)
    assert why in str(exc.value) and "\n" not in str(exc.value)


def test_a_spline_block_in_a_layout_3_file_is_refused(tmp_path):
    path = _crafted(tmp_path, lambda g, f: None, version=3)
    with pytest.raises(DatabaseError, match="layout 3 does not have"):
        read_database(path)


def test_the_unchanged_crafted_copy_reads(tmp_path):
    # the crafting itself damages nothing: the refusals above are the edits'
    path = _crafted(tmp_path, lambda g, f: None)
    db = PhaseDB(read_database(path), path)
    want = PhaseDB.open(GOLDEN / "layout4-model.h5").spectral_model("gamma").scores_
    assert db.spectral_model("gamma").scores_.tobytes() == want.tobytes()
