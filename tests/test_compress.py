"""Compressed databases: --store model answers from the model within the recorded error,
dense HDF5 input, out-of-core and dask fits equal to the in-memory one, the Intralipid data."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phasedb import PhaseDB
from phasedb.cli import main
from phasedb.foundation.errors import DataFileError, DatabaseError, ParameterError
from phasedb.measured.dense import chunk_bounds, dense_file_hash, open_dense
from phasedb.measured.sealed import seal
from phasedb.measured.store import LAYOUT_VERSION
from phasedb.measured.store import read_database
from phasedb.spectral.pca import SpectralPCA
from phasedb.spectral.mie_datasets import mie_dataset, write_intralipid

ROOT = Path(__file__).resolve().parent.parent
TOL = 0.05


@pytest.fixture(scope="module")
def dense_file(tmp_path_factory):
    """A reduced Intralipid grid (400-1000 nm every 20 nm, 5-degree bins): 31 x 36."""
    return write_intralipid(tmp_path_factory.mktemp("dense") / "il.h5", step_nm=20.0,
                            bin_deg=5.0, n_diameters=24, nodes_per_bin=2)


@pytest.fixture(scope="module")
def raw(dense_file):
    with h5py.File(dense_file, "r") as f:
        g = f["tissues/intralipid"]
        return g["wavelength_nm"][()], g["theta_upper_deg"][()], g["cumulative"][()]


@pytest.fixture(scope="module")
def model_db(dense_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("db") / "model.h5"
    return PhaseDB.build([], hdf5_files=[dense_file], out=out, tolerance_pct=TOL, store="model")


def _valid(cum):
    f = np.diff(cum, prepend=0.0)
    return bool(np.all(f >= 0) and cum[-1] == 1.0)


def test_model_store_answers_within_the_recorded_error_of_the_raw_profiles(model_db, raw):
    w, _, cum = raw
    assert model_db.stored("intralipid") == "model"
    with h5py.File(model_db.path, "r") as f:
        assert "cumulative" not in f["tissues/intralipid"]  # nothing raw is kept
    for k, wl in enumerate(w):
        p = model_db.profile("intralipid", wl)
        assert p.source == "model" and p.reconstruction_error_pct is not None
        err = 100 * np.max(np.abs(p.cumulative - cum[k]))
        assert err <= p.reconstruction_error_pct + 1e-9
        assert p.reconstruction_error_pct <= TOL
        assert _valid(p.cumulative)
    mid = model_db.profile("intralipid", 0.5 * (w[3] + w[4]))
    assert mid.source == "interpolated" and _valid(mid.cumulative)
    clamp = model_db.profile("intralipid", 1100.0, extrapolate="clamp")
    assert clamp.source == "extrapolated" and "model reconstruction" in clamp.provenance["extrapolation"]
    assert [p.source for p in model_db.measured("intralipid")] == ["model"] * w.size


def test_tolerance_picks_fewest_components_and_info_reports_storage(dense_file, raw, tmp_path):
    w, _, cum = raw
    infos = {}
    for tol in (0.2, 0.01):
        db = PhaseDB.build([], hdf5_files=[dense_file], out=tmp_path / f"{tol}.h5",
                           tolerance_pct=tol, store="model")
        t = db.info()["tissues"]["intralipid"]
        infos[tol] = t
        k = t["components"]
        assert t["max_reconstruction_error_pct"] <= tol
        assert t["mean_reconstruction_error_pct"] <= t["max_reconstruction_error_pct"]
        assert t["profiles"] == w.size and t["bins"] == cum.shape[1]
        assert t["bytes_raw"] == 8 * cum.size
        assert t["compression_ratio"] == pytest.approx(t["bytes_raw"] / t["bytes_stored"])
        if k > 1:  # one component fewer misses the tolerance: the fewest were kept
            fewer = SpectralPCA(k - 1, cross_validate=False).fit(w, cum)
            assert fewer.reconstruction_error_pct_ > tol
    assert infos[0.01]["components"] > infos[0.2]["components"]
    assert infos[0.01]["bytes_stored"] > infos[0.2]["bytes_stored"]
    code = main(["info", "--db", str(tmp_path / "0.2.h5"), "--json"])
    assert code == 0


def test_both_store_keeps_raw_and_is_larger(dense_file, raw, tmp_path):
    db = PhaseDB.build([], hdf5_files=[dense_file], out=tmp_path / "both.h5", tolerance_pct=TOL)
    _, _, cum = raw
    t = db.info()["tissues"]["intralipid"]
    assert t["store"] == "both" and t["bytes_stored"] > t["bytes_raw"]
    p = db.profile("intralipid", 400.0)
    assert p.source == "measured" and np.array_equal(p.cumulative, cum[0])


def test_model_store_cuts_scene_tables(model_db, tmp_path):
    from phasedb.scene.build import build_tables
    from phasedb.scene.scene import Scene

    scene = Scene.from_toml(
        'name = "il"\nwavelengths = [420, 633, 1000]\naccuracy = { cdf_error = 1e-3 }\n'
        '[[materials]]\nname = "phantom"\ntissue = "intralipid"\n', source="il.toml")
    ts = build_tables(scene, model_db)
    recs = ts.records()
    assert [r["source"] for r in recs] == ["model", "interpolated", "model"]
    assert all(r["cdf_error"] <= 1e-3 for r in recs)
    assert ts.verify() == 0.0
    ts.save(tmp_path / "il_tables.h5")
    x = ts.sample("phantom", np.full(1000, 633.0), rng=1)
    assert x.shape == (1000,) and np.all((x >= 0) & (x <= np.pi))


def test_out_of_core_build_matches_in_memory_within_tolerance(dense_file, raw, tmp_path):
    w, _, cum = raw
    mem = PhaseDB.build([], hdf5_files=[dense_file], out=tmp_path / "m.h5", tolerance_pct=TOL,
                        store="model")
    ooc = PhaseDB.build([], hdf5_files=[dense_file], out=tmp_path / "o.h5", tolerance_pct=TOL,
                        store="model", chunk_rows=8)
    a = np.stack([p.cumulative for p in mem.measured("intralipid")])
    b = np.stack([p.cumulative for p in ooc.measured("intralipid")])
    assert 100 * np.max(np.abs(b - cum)) <= TOL and 100 * np.max(np.abs(a - cum)) <= TOL
    assert 100 * np.max(np.abs(a - b)) <= 2 * TOL
    # --store both out of core streams the raw rows into the database unchanged
    both = PhaseDB.build([], hdf5_files=[dense_file], out=tmp_path / "ob.h5", chunk_rows=8)
    assert np.array_equal(np.stack([p.cumulative for p in both.measured("intralipid")]), cum)


def test_dask_fit_on_a_two_worker_local_cluster_matches_in_memory(dense_file, raw, tmp_path):
    from phasedb.foundation.cluster import dask_client

    w, _, cum = raw
    mem = SpectralPCA(tol_pct=TOL, cross_validate=False).fit(w, cum)
    tissue = open_dense(dense_file)[0]
    with dask_client(workers=2) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        dist = SpectralPCA(tol_pct=TOL, cross_validate=False).fit_dask(
            w, tissue, chunk_bounds(w.size, 8), cum.shape[1], client=client)
        db = PhaseDB.build([], hdf5_files=[dense_file], out=tmp_path / "d.h5",
                           tolerance_pct=TOL, store="model", chunk_rows=8, client=client)
    assert dist.n_components_ == mem.n_components_
    q = np.linspace(w[0], w[-1], 97)
    assert np.max(np.abs(dist.predict(q) - mem.predict(q))) < 1e-9  # exact SVD: to rounding
    np.testing.assert_allclose(dist.profile_error_pct_, mem.profile_error_pct_, atol=1e-9)
    assert db.info()["tissues"]["intralipid"]["components"] == mem.n_components_


def test_dask_fit_without_a_cluster_and_bad_bounds(raw):
    w, _, cum = raw
    rows = lambda a, b: cum[a:b]  # noqa: E731 - the local scheduler needs no pickling
    m = SpectralPCA(tol_pct=TOL, cross_validate=False).fit_dask(w, rows, chunk_bounds(w.size, 5),
                                                                cum.shape[1])
    assert m.reconstruction_error_pct_ <= TOL
    with pytest.raises(ParameterError, match="bounds must cover"):
        SpectralPCA().fit_dask(w, rows, [(0, 5), (6, w.size)], cum.shape[1])


def test_cli_build_compressed_from_mie_and_option_errors(tmp_path, capsys):
    out = tmp_path / "il.h5"
    code = main(["build", "--no-shipped", "--mie", "intralipid", "--mie-step-nm", "50",
                 "--mie-bin-deg", "10", "--store", "model", "--model-tolerance-pp", "0.05",
                 "--out", str(out), "--json"])
    assert code == 0
    info = json.loads(capsys.readouterr().out)
    t = info["tissues"]["intralipid"]
    assert t["store"] == "model" and info["layout_version"] == LAYOUT_VERSION == 4
    assert t["wavelengths_nm"][0] == 400 and t["wavelengths_nm"][-1] == 1000 and t["bins"] == 18
    for argv, needle in (
        (["--model-tolerance-pp", "0"], "--model-tolerance-pp must be"),
        (["--mie", "milk"], "unknown --mie dataset 'milk'"),
        (["--mie-step-nm", "-1"], "step_nm"),
    ):
        code = main(["build", "--no-shipped", "--mie", "intralipid", "--mie-step-nm", "50",
                     "--mie-bin-deg", "10", "--out", str(tmp_path / "x.h5")] + argv)
        err = capsys.readouterr().err
        assert code == 2 and needle in err and err.count("\n") == 1, err
    # one place or the other, not both
    assert main(["build", "--workers", "2", "--scheduler", "tcp://x:1"]) == 2
    assert "not allowed with argument --workers" in capsys.readouterr().err


def test_tolerance_out_of_reach_out_of_core_is_one_line(dense_file, tmp_path):
    with pytest.raises(ParameterError, match="raise the tolerance"):
        PhaseDB.build([], hdf5_files=[dense_file], out=tmp_path / "t.h5", tolerance_pct=1e-9,
                      store="model", chunk_rows=2)


def test_dense_import_refuses_bad_files_in_one_line(tmp_path, raw):
    w, th, cum = raw
    path = tmp_path / "bad.h5"
    with h5py.File(path, "w") as f:
        g = f.create_group("tissues/t")
        g["wavelength_nm"], g["theta_upper_deg"] = w, th
        bad = cum.copy()
        bad[3, 5] = bad[3, 4] - 0.01  # decreasing
        g["cumulative"] = bad
    (tissue,) = open_dense(path)
    assert tissue.read(0, 3).shape == (3, th.size)
    with pytest.raises(DataFileError, match=f"at {w[3]:g} nm is not a valid"):
        tissue.read(0, w.size)
    with h5py.File(path, "a") as f:
        del f["tissues/t/theta_upper_deg"]
        f["tissues/t/theta_edges_deg"] = np.concatenate([[0.0], th])
    assert np.array_equal(open_dense(path)[0].theta_upper_deg, th)
    with h5py.File(path, "a") as f:
        f["tissues/t/wavelength_nm"][0] = 2000.0
    with pytest.raises(DataFileError, match="strictly increasing"):
        open_dense(path)
    with pytest.raises(DataFileError, match="no such file"):
        open_dense(tmp_path / "missing.h5")
    (tmp_path / "x.h5").write_bytes(b"not hdf5")
    with pytest.raises(DataFileError, match="not a readable HDF5"):
        open_dense(tmp_path / "x.h5")


def test_layout_1_files_still_read_and_model_files_need_a_model(model_db, tmp_path, db):
    import shutil

    old = tmp_path / "old.h5"
    shutil.copy(db.path, old)
    with h5py.File(old, "a") as f:
        f.attrs["layout_version"] = 1  # a file written before layout 2
    seal(old, "phasedb")
    assert PhaseDB.open(old).tissues == db.tissues
    broken = tmp_path / "broken.h5"
    shutil.copy(model_db.path, broken)
    with h5py.File(broken, "a") as f:
        del f["tissues/intralipid/models"]
    seal(broken, "phasedb")  # crafted damage that passes the checksum
    with pytest.raises(DatabaseError, match="stored as a model but has no models"):
        read_database(broken)


def test_subsampled_cross_validation_and_recorded_errors(raw):
    w, _, cum = raw
    m = SpectralPCA(cross_validate=5).fit(w, cum)
    assert m.loo_wavelengths_nm_.size == 5
    est = m.estimated_error_pct(0.5 * (w[1:] + w[:-1]))
    assert np.all(np.isfinite(est[1:-1]))  # every interior gap has an estimate
    assert m.profile_error_pct_.max() == pytest.approx(m.reconstruction_error_pct_)
    st = m.to_state()
    del st["profile_error_pct"]  # a model stored before per-profile errors were recorded
    assert np.all(np.isnan(SpectralPCA.from_state(st).profile_error_pct_))
    for bad in (0, -2, 1.5, "x"):
        with pytest.raises(ParameterError, match="cross_validate must be"):
            SpectralPCA(cross_validate=bad).fit(w, cum)


def test_intralipid_reproduces_the_published_anisotropy_and_scattering_slope():
    from phasedb.spectral.mie import intralipid_cumulative, soybean_oil_index, water_index

    # Water's n_D (589.3 nm) is 1.3330 at 20 deg C and 1.3325 at 25 deg C (textbook values).
    assert 1.3325 - 3e-4 < water_index(589.3) < 1.3330 + 3e-4
    assert soybean_oil_index(589.3) == pytest.approx(1.4749, abs=1e-3)
    lam = np.array([400.0, 500.0, 600.0, 700.0, 800.0])
    _, g, sigma = intralipid_cumulative(lam, np.linspace(0, 180, 37), n_diameters=32,
                                        nodes_per_bin=2)
    michels_g = 1.018 - 8.820e-4 * lam  # Michels et al. 2008, Table 3, Intralipid-10%
    np.testing.assert_allclose(g, michels_g, atol=0.015)
    slope = np.polyfit(np.log(lam), np.log(sigma), 1)[0]  # Table 4: mu_s ~ lambda^-2.644
    assert slope == pytest.approx(-2.644, abs=0.12)


def test_mie_dataset_is_cached(tmp_path):
    a = mie_dataset("intralipid", tmp_path, step_nm=300.0, bin_deg=30.0)
    mtime = a.stat().st_mtime_ns
    assert mie_dataset("intralipid", tmp_path, step_nm=300.0, bin_deg=30.0) == a
    assert a.stat().st_mtime_ns == mtime
    assert mie_dataset("intralipid", tmp_path, step_nm=200.0, bin_deg=30.0) != a
    with pytest.raises(ParameterError, match="--mie-bin-deg"):
        write_intralipid(tmp_path / "x.h5", bin_deg=7.0)


def test_readme_compression_commands_run(tmp_path, monkeypatch, raw):
    """README's three commands for a compressed database, run on a small dense file."""
    w, th, cum = raw
    text = (ROOT / "README.md").read_text()
    section = text.split("## Compressed databases from your own dense data", 1)[1]
    block = re.findall(r"```bash\n(.*?)\n```", section, flags=re.S)[1]  # [0] makes a file
    commands = [line for line in block.splitlines() if line.startswith("phasedb ")]
    assert len(commands) == 3
    monkeypatch.chdir(tmp_path)
    with h5py.File("my_spectra.h5", "w") as f:
        g = f.create_group("tissues/intralipid")
        g["wavelength_nm"], g["theta_upper_deg"], g["cumulative"] = w, th, cum
    for line in commands:
        assert main(shlex.split(line)[1:]) == 0, line


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 5000), rows=st.integers(1, 700))
def test_chunk_bounds_cover_the_rows_consecutively_within_the_chunk_size(n, rows):
    b = chunk_bounds(n, rows)
    assert b[0][0] == 0 and b[-1][1] == n
    assert all(x[1] == y[0] for x, y in zip(b, b[1:]))
    sizes = [hi - lo for lo, hi in b]
    assert max(sizes) <= rows and min(sizes) >= 1 and max(sizes) - min(sizes) <= 1


def test_dense_file_hash_is_sha256_of_the_bytes(tmp_path):
    import hashlib

    data = np.random.default_rng(0).bytes(3_000_001)
    (tmp_path / "f").write_bytes(data)
    assert dense_file_hash(tmp_path / "f", block_bytes=4096) == hashlib.sha256(data).hexdigest()


def test_compression_study_quick_is_consistent(tmp_path):
    from phasedb.validation.compression import compression_study

    r = compression_study(quick=True, cache_dir=tmp_path, rng=0)
    assert [x["tolerance_pct"] for x in r["rows"]] == [0.01, 0.05, 0.2]
    for x in r["rows"]:
        assert x["checked_max_error_pct"] == pytest.approx(x["max_reconstruction_error_pct"])
        assert x["checked_max_error_pct"] <= x["tolerance_pct"]
    ks = [x["components"] for x in r["rows"]]
    assert ks == sorted(ks, reverse=True)
    assert all(b["max_error_pct"] <= 0.05 for b in r["builds"].values())


def test_dense_csv_with_many_angle_columns_compresses(tmp_path, raw):
    w, th, cum = raw
    lines = ["# Intralipid-10% by Mie theory (phasedb test data), percent.",
             "tissue,wavelength_nm," + ",".join(f"{t:g}" for t in th)]
    pct = np.round(100 * cum, 4)
    for wl, row in zip(w, pct):
        lines.append(f"il_csv,{wl:g}," + ",".join(f"{v:.4f}" for v in row))
    (tmp_path / "il.csv").write_text("\n".join(lines) + "\n")
    db = PhaseDB.build([tmp_path / "il.csv"], out=tmp_path / "csv.h5", tolerance_pct=0.05,
                       store="model")
    t = db.compression("il_csv")
    assert t["store"] == "model" and t["bins"] == th.size and t["profiles"] == w.size
    for k, p in enumerate(db.measured("il_csv")):
        assert p.source == "model"
        assert 100 * np.max(np.abs(p.cumulative - pct[k] / 100)) <= p.reconstruction_error_pct + 1e-9


def test_unreachable_scheduler_is_one_line(monkeypatch):
    import phasedb.foundation.cluster as dist

    monkeypatch.setattr(dist, "CONNECT_TIMEOUT_S", 1)
    with pytest.raises(ParameterError, match="cannot reach a dask scheduler"):
        with dist.dask_client(scheduler="tcp://127.0.0.1:9"):
            pass
    with pytest.raises(ParameterError, match="not both"):
        with dist.dask_client(workers=1, scheduler="tcp://127.0.0.1:9"):
            pass
    with pytest.raises(ParameterError, match="--workers must be"):
        with dist.dask_client(workers=0):
            pass


def test_dense_float32_input_and_nan_rows(tmp_path, raw):
    w, th, cum = raw
    path = tmp_path / "f32.h5"
    c32 = cum.astype(np.float32)
    below = np.nextafter(np.float32(1), np.float32(0))  # a float32 sum ending just short of 1
    c32[:, -1] = below
    c32[:, -2] = np.minimum(c32[:, -2], below)
    with h5py.File(path, "w") as f:
        g = f.create_group("tissues/t")
        g["wavelength_nm"], g["theta_upper_deg"], g["cumulative"] = w, th, c32
    (tissue,) = open_dense(path)
    rows = tissue.read(0, w.size)
    assert rows.dtype == np.float64 and np.all(rows[:, -1] == 1.0)
    np.testing.assert_allclose(rows, cum, atol=1e-6)
    db = PhaseDB.build([], hdf5_files=[path], out=tmp_path / "f32db.h5", store="model")
    assert db.compression("t")["max_reconstruction_error_pct"] <= 0.05
    with h5py.File(path, "a") as f:
        f["tissues/t/cumulative"][2, 0] = np.nan
    with pytest.raises(DataFileError, match=f"at {w[2]:g} nm is not a valid"):
        open_dense(path)[0].read(0, w.size)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(3, 40), m=st.integers(2, 30),
       tol=st.floats(0.001, 2.0), chunk=st.integers(2, 16))
def test_recorded_errors_are_the_true_errors_and_meet_the_tolerance(seed, n, m, tol, chunk):
    from phasedb.spectral.cumulative import valid_cumulative

    rng = np.random.default_rng(seed)
    w = np.sort(rng.choice(np.arange(400.0, 1000.0), n, replace=False))
    a, b = rng.random((2, m)) + 1e-3
    t = ((w - w[0]) / (w[-1] - w[0]))[:, None]
    cum = valid_cumulative(a * (1 - t) + b * t + 0.05 * rng.random((n, m)))
    bounds = chunk_bounds(n, chunk)
    cap = min(min(j - i for i, j in bounds), m, n - 1)  # IncrementalPCA: k <= rows per batch
    full = SpectralPCA(tol_pct=tol, cross_validate=False).fit(w, cum)
    ooc = SpectralPCA(tol_pct=tol, cross_validate=False).fit_batches(
        w, lambda: (cum[i:j] for i, j in bounds), max_components=cap)
    for model in (full, ooc):
        rec = model.inverse_transform(model.scores_)
        true = 100 * np.max(np.abs(rec - cum), axis=1)
        np.testing.assert_allclose(model.profile_error_pct_, true, atol=1e-12)
        assert model.reconstruction_error_pct_ == pytest.approx(true.max(), abs=1e-12)
        assert np.all(np.diff(rec, axis=1, prepend=0.0) >= 0) and np.all(rec[:, -1] == 1.0)
    # In memory every component is a candidate, so the tolerance is always met; out of core
    # it is missed only when all the computed candidates were used.
    assert full.reconstruction_error_pct_ <= tol
    assert ooc.reconstruction_error_pct_ <= tol or ooc.n_components_ == cap
    if full.n_components_ > 1:
        fewer = SpectralPCA(full.n_components_ - 1, cross_validate=False).fit(w, cum)
        assert fewer.reconstruction_error_pct_ > tol  # the fewest components were kept


def test_exclusions_name_csv_measurements_only(dense_file, tmp_path):
    with pytest.raises(ParameterError, match="exclusions apply to CSV measurements only"):
        PhaseDB.build([], hdf5_files=[dense_file], out=tmp_path / "x.h5",
                      exclude=[("intralipid", 400.0)])
    with pytest.raises(DataFileError, match="matches no measurement"):
        PhaseDB.build([], hdf5_files=[dense_file], out=tmp_path / "x.h5",
                      exclude=[("epidermis", 436.0)])


def test_without_miepython_the_mie_build_is_one_line_and_the_report_section_skips(
        tmp_path, capsys, monkeypatch):
    """miepython is an extra: without it `build --mie` names the extra in one line (exit 2),
    and the report's Compression section says why it is skipped instead of failing."""
    import sys

    from phasedb.cli import main
    from phasedb.validation.compression import section_compression

    monkeypatch.setitem(sys.modules, "miepython", None)  # import miepython -> ImportError
    code = main(["build", "--no-shipped", "--mie", "intralipid", "--mie-step-nm", "40",
                 "--mie-bin-deg", "10", "--out", str(tmp_path / "m.h5")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "pip install 'phasedb[mie]'" in err

    class Ctx:
        quick, results = True, {}

        def rng(self, *keys):
            return np.random.default_rng(0)

    monkeypatch.setenv("PHASEDB_CACHE_DIR", str(tmp_path / "cache"))  # no cached dataset
    text = section_compression(Ctx())
    assert text.startswith("## Compression") and "Skipped" in text and "phasedb[mie]" in text
