"""Layouts 3 and 4: model-only databases in the precision their tolerance needs, and the
files of earlier layouts still read (the scores' spline of layout 4: test_score_spline.py).

A model-only tissue keeps its model's components, mean and scores in float32 when the model
made of the rounded numbers still reconstructs every stored profile within the tolerance
(checked after rounding), float64 otherwise; its recorded errors are float32 rounded up.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phasedb import PhaseDB
from phasedb.cli import main
from phasedb.foundation.errors import DatabaseError
from phasedb.measured.sealed import seal
from phasedb.measured.store import LAYOUT_VERSION, READ_VERSIONS, read_database
from phasedb.foundation.numerics import lookup
from phasedb.spectral.pca import REPRESENTATIONS, SCORE_INTERPOLATIONS, _float32_up
from phasedb.bench import synthetic_csv

GOLDEN = Path(__file__).parent / "data" / "golden"


# -- earlier layouts ----------------------------------------------------------------------
@pytest.mark.parametrize("name", ["layout1.h5", "layout2.h5", "layout2-model.h5",
                                  "layout3-model.h5"])
def test_files_of_earlier_layouts_read_with_the_profiles_their_version_returned(name):
    expected = json.loads((GOLDEN / "expected.json").read_text())[name]
    db = PhaseDB.open(GOLDEN / name)
    assert db.layout_version == expected["layout_version"] in READ_VERSIONS
    assert db.layout_version < LAYOUT_VERSION == 4
    for tissue, rows in expected["profiles"].items():
        model = db.spectral_model(tissue)
        for wl, (cumulative, source) in rows.items():
            p = db.profile(tissue, float(wl))
            assert p.source == source
            if source != "interpolated" or db.layout_version >= 3:
                # measured, a model-only file's stored profile, or a profile interpolated by
                # today's rule: the same numbers, exactly
                assert p.cumulative.tolist() == cumulative
                continue
            # These full-rank models (every component kept) are now predicted by
            # interpolating the representation itself, not its rotated scores (the two
            # differ for pchip by design). The file must still decode to the same model:
            # the writing version's rule, applied to what today's reader returns, gives
            # the numbers that version returned, exactly.
            assert model.keeps_every_component
            interp = lookup(SCORE_INTERPOLATIONS, model.interpolation, "score interpolation")
            x = model.mean_ + interp(model.wavelengths_nm_, model.scores_)(
                np.array([float(wl)])) @ model.components_
            old, _ = REPRESENTATIONS[model.representation].inverse(x, float(model.pseudocount))
            assert old[0].tolist() == cumulative
            assert np.array_equal(p.cumulative, model.predict(float(wl))[0])
    if name == "layout2-model.h5":
        assert db.compression("alpha")["model_storage"]["precision"] == "float64"
    if name == "layout3-model.h5":  # float32 arrays; its record predates the scores' spline
        storage = db.compression("alpha")["model_storage"]
        assert storage["precision"] == "float32" and "scores" not in storage


# -- layout 3 -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def dense(tmp_path_factory):
    """One smooth tissue of 120 wavelengths x 13 bins, raw and model-only at 0.05 pp."""
    tmp = tmp_path_factory.mktemp("storage")
    csv = tmp / "dense.csv"
    synthetic_csv(csv, 120)
    raw = PhaseDB.build([csv], out=tmp / "raw.h5")
    model = PhaseDB.build([csv], out=tmp / "model.h5", store="model", tolerance_pct=0.05)
    return raw, model, csv, tmp


def _stored_and_raw(raw, model):
    got = model.measured("synthetic")
    want = np.stack([p.cumulative for p in raw.measured("synthetic")])
    return got, want


def test_model_only_arrays_are_float32_when_the_rounded_model_meets_the_tolerance(dense):
    raw, model, _, _ = dense
    with h5py.File(model.path, "r") as f:
        assert f.attrs["layout_version"] == LAYOUT_VERSION
        g = f["tissues/synthetic/models/spectral"]
        for key in ("components", "mean", "scores_spline", "profile_error_pct",
                    "training_rms_pct", "loo_rms_pct"):
            assert g[key].dtype == np.float32, key
        assert g["components"].compression == "gzip"
    storage = model.compression("synthetic")["model_storage"]
    assert storage["precision"] == "float32" and storage["tol_pct"] == 0.05
    assert storage["arrays"] == ["components", "mean", "scores_spline"]  # smooth: a spline
    got, want = _stored_and_raw(raw, model)
    actual = 100 * np.max(np.abs(np.stack([p.cumulative for p in got]) - want), axis=1)
    recorded = np.array([p.reconstruction_error_pct for p in got])
    # every stored profile within the tolerance, and its recorded error never below the
    # actual one, above it by at most a float32 rounding of the error
    assert actual.max() <= 0.05
    assert np.all(recorded >= actual)
    np.testing.assert_allclose(recorded, actual, rtol=2 * 2.0**-23, atol=1e-12)
    assert storage["max_error_pct"] == pytest.approx(recorded.max(), rel=1e-7)


def test_the_raw_tissue_keeps_its_float64_model(dense):
    raw, _, _, _ = dense
    with h5py.File(raw.path, "r") as f:
        g = f["tissues/synthetic/models/spectral"]
        assert g["components"].dtype == np.float64 and g["scores"].dtype == np.float64
        assert f["tissues/synthetic/cumulative"].compression is None  # raw numbers as they are
    assert raw.compression("synthetic")["model_storage"]["precision"] == "float64"


def test_a_tolerance_float32_cannot_meet_keeps_float64(dense):
    _, _, csv, tmp = dense
    tight = PhaseDB.build([csv], out=tmp / "tight.h5", store="model", tolerance_pct=1e-9)
    storage = tight.compression("synthetic")["model_storage"]
    assert storage["precision"] == "float64"
    assert storage["scores"]["kind"] == "array" and "spline" in storage["scores"]
    with h5py.File(tight.path, "r") as f:
        g = f["tissues/synthetic/models/spectral"]
        assert g["components"].dtype == np.float64 and g["scores"].dtype == np.float64
        assert g["profile_error_pct"].dtype == np.float32  # errors: float32 rounded up
    assert storage["max_error_pct"] <= 1e-9


def test_info_json_says_what_was_chosen(dense, capsys):
    _, model, _, _ = dense
    assert main(["info", "--db", str(model.path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    t = info["tissues"]["synthetic"]
    assert info["layout_version"] == 4
    assert t["model_storage"]["precision"] == "float32"
    assert t["model_storage"]["errors"] == "float32, rounded up"


def test_a_damaged_compressed_array_is_refused_in_one_line(dense, tmp_path):
    _, model, _, _ = dense
    broken = tmp_path / "broken.h5"
    broken.write_bytes(model.path.read_bytes())
    with h5py.File(broken, "r") as f:
        ds = f["tissues/synthetic/models/spectral/components"]
        offset = ds.id.get_offset() if ds.chunks is None else ds.id.get_chunk_info(0).byte_offset
    data = bytearray(broken.read_bytes())
    for k in range(8):  # deflate's stream garbled
        data[offset + 2 + k] ^= 0xFF
    broken.write_bytes(bytes(data))
    seal(broken, "phasedb")  # crafted damage that passes the checksum
    with pytest.raises(DatabaseError, match="damaged") as exc:
        read_database(broken)
    assert "\n" not in str(exc.value)


def test_any_flip_of_a_layout_4_file_is_refused(dense, tmp_path):
    _, model, _, _ = dense
    data = model.path.read_bytes()
    rng = np.random.default_rng(3)
    for at in rng.integers(0, len(data), 20):
        flipped = bytearray(data)
        flipped[at] ^= 1 << int(rng.integers(0, 8))
        (tmp_path / "f.h5").write_bytes(bytes(flipped))
        with pytest.raises(DatabaseError):
            read_database(tmp_path / "f.h5")


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 1e30, allow_nan=False) | st.just(np.nan), min_size=1,
                max_size=20))
def test_float32_up_never_understates_and_rounds_by_at_most_one_ulp(values):
    v = np.array(values)
    out = _float32_up(v)
    assert out.dtype == np.float32
    nan = np.isnan(v)
    assert np.all(np.isnan(out[nan]))
    o, w = out[~nan].astype(np.float64), v[~nan]
    assert np.all(o >= w)
    below = np.nextafter(out[~nan], np.float32(0)).astype(np.float64)
    assert np.all((below < w) | (o == w))
