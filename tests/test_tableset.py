"""Table sets: built to target, the file says what it holds, bulk sampling is exact and vectorised."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phasedb import load_tables
from phasedb.cli import main
from phasedb.foundation.errors import DatabaseError, ParameterError, WavelengthError
from phasedb.measured.sealed import seal
from phasedb.scene.scene import Scene
from phasedb.phase.table import LookupTable
from phasedb.scene.table_accuracy import table_bin_error_pct
from phasedb.scene.build import build_tables
from support.scenes import SCENE, small_scene

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "skin_slab.toml"


@pytest.fixture(scope="module")
def built(db):
    return build_tables(small_scene(), db)


@pytest.fixture(scope="module")
def saved(built, tmp_path_factory):
    path = tmp_path_factory.mktemp("ts") / "small.h5"
    built.save(path)
    return path


def test_tables_meet_target_and_match_independent_build(built, db):
    ts = built
    assert ts.materials == ("sc", "epi")
    for i, m in enumerate(ts.material_data):
        for k, wl in enumerate(ts.wavelengths_nm):
            prof = db.profile(m.tissue, wl, extrapolate=None if m.extrapolate == "error" else m.extrapolate)
            ref = LookupTable.sized(prof, 1e-3, method="linear", dtype=np.float32)
            t = ts.table(i, wl)
            assert t.size == ref.size == ts.size[i, k]
            np.testing.assert_array_equal(t.nodes, ref.nodes)
            assert ts.cdf_error[i, k] == ref.cdf_error() <= 1e-3
            assert ts.bin_error_pct[i, k] == table_bin_error_pct(ref, prof)
    # sources: sc 280 interpolated, epi 280 extrapolated (clamped), 302/436 measured.
    recs = {(r["material"], r["wavelength_nm"]): r for r in ts.records()}
    assert recs[("sc", 280.0)]["source"] == "interpolated"
    assert recs[("sc", 280.0)]["profile_estimated_error_pct"] > 0
    assert recs[("epi", 280.0)]["source"] == "extrapolated"
    assert recs[("epi", 302.0)]["source"] == "measured"


def test_clamped_duplicates_stored_once(built):
    # epidermis at 280 nm is the measured 302 nm profile: the same table, stored once.
    assert built.offset[1, 0] == built.offset[1, 1]
    assert built.summary()["n_distinct_tables"] == built.size.size - 1


def test_summary_matches_reread_file(built, saved):
    back = load_tables(saved, verify=True)
    a, b = built.summary(), back.summary()
    for key in ("tables", "materials", "wavelengths_nm", "accuracy", "method", "precision",
                "nodes_nbytes", "n_tables", "n_distinct_tables"):
        assert a[key] == b[key], key
    assert back.verify() == 0.0
    np.testing.assert_array_equal(back.nodes, built.nodes)
    assert back.nodes.dtype == np.float32
    with h5py.File(saved, "r") as f:
        assert f.attrs["format"] == "phasedb-tableset"
        assert f.attrs["scene_toml"] == built.metadata["scene_toml"]
        assert f.attrs["database_source_hash"] == built.metadata["database_source_hash"]
        np.testing.assert_array_equal(f["size"][()], built.size)
        np.testing.assert_array_equal(f["cdf_error"][()], built.cdf_error)
        assert f["nodes"].attrs["units"] == "rad"
        assert int(np.sum(f["nbytes"][()])) >= built.nbytes
    # nodes per table: size + 1 on the uniform grid, plus the profile's cumulatives off it
    assert sum(r["nbytes"] for r in b["tables"]) == int(np.sum(back.node_counts())) * 4
    assert np.all(back.node_counts() >= back.size + 1)


def test_sampler_equals_lookup_table_bit_for_bit(built):
    q = np.concatenate([[0.0, 1.0, np.nextafter(1.0, 0.0), 0.5, 1e-300],
                        np.random.default_rng(3).random(2000)])
    for i in range(2):
        for wl in built.wavelengths_nm:
            t = built.table(i, wl)
            np.testing.assert_array_equal(built.ppf(q, i, wl), t.ppf(q))
            # q = 1 gives the last stored node: float32 here, never above theta_max
            assert built.ppf(1.0, i, wl) == t.nodes[-1] <= t.theta_max
    assert built.ppf(0.0, 0, 400.0) == 0.0


def test_quantile_interpolation_between_wavelengths(built):
    q = np.random.default_rng(4).random(1000)
    a, b = built.ppf(q, 0, 302.0), built.ppf(q, 0, 400.0)
    for t in (0.25, 0.5, 0.9):
        w = 302.0 + t * 98.0
        np.testing.assert_allclose(built.ppf(q, 0, w), (1 - t) * a + t * b, rtol=0, atol=1e-15)
        # the blended cdf lies between the two tables' cdfs at every angle
        theta = np.linspace(0, built.theta_max[0].max(), 50)
        emp = np.searchsorted(np.sort(built.ppf(np.linspace(0, 1, 20001), 0, w)), theta) / 20001
        lo = np.minimum(built.table(0, 302.0).cdf(theta), built.table(0, 400.0).cdf(theta))
        hi = np.maximum(built.table(0, 302.0).cdf(theta), built.table(0, 400.0).cdf(theta))
        assert np.all(emp >= lo - 1e-4) and np.all(emp <= hi + 1e-4)


def test_nearest_snaps(built):
    q = np.random.default_rng(5).random(500)
    np.testing.assert_array_equal(built.ppf(q, 1, 340.0, between="nearest"), built.ppf(q, 1, 302.0))
    np.testing.assert_array_equal(built.ppf(q, 1, 360.0, between="nearest"), built.ppf(q, 1, 400.0))


def test_mixed_batch_equals_photon_by_photon(built):
    rng = np.random.default_rng(6)
    n = 300
    m = rng.integers(0, 2, n)
    w = rng.uniform(280.0, 436.0, n)
    q = rng.random(n)
    batch = built.ppf(q, m, w)
    one = np.array([built.ppf(q[i], int(m[i]), w[i]) for i in range(n)])
    np.testing.assert_array_equal(batch, one)
    names = np.array(built.materials)[m]
    np.testing.assert_array_equal(built.ppf(q, names, w), batch)


def test_sample_is_ppf_of_the_generator(built):
    m = np.array([0, 1, 1, 0])
    w = np.array([280.0, 300.0, 436.0, 350.0])
    got = built.sample(m, w, rng=7)
    np.testing.assert_array_equal(got, built.ppf(np.random.default_rng(7).random(4), m, w))
    assert built.sample(0, np.full((2, 3), 400.0), rng=1).shape == (2, 3)


def test_edges(built):
    assert built.ppf(np.array([]), 0, 400.0).shape == (0,)
    assert built.sample(np.array([], int), np.array([]), rng=1).shape == (0,)
    out = built.ppf([np.nan, 0.5], 0, 400.0)
    assert np.isnan(out[0]) and np.isfinite(out[1])
    np.testing.assert_array_equal(built.ppf(np.float32(0.25), 0, 436.0),
                                  built.ppf(float(np.float32(0.25)), 0, 436.0))
    with pytest.raises(ParameterError, match=r"\[0, 1\]"):
        built.ppf(1.5, 0, 400.0)
    with pytest.raises(WavelengthError, match=r"280-436 nm.*extrapolate='clamp'"):
        built.sample(0, 500.0, rng=1)
    with pytest.raises(WavelengthError, match="finite"):
        built.sample(0, np.nan, rng=1)
    np.testing.assert_array_equal(built.ppf(0.3, 0, 900.0, extrapolate="clamp"), built.ppf(0.3, 0, 436.0))
    with pytest.raises(ParameterError, match="unknown material 'dermis'"):
        built.sample("dermis", 400.0)
    with pytest.raises(ParameterError, match="material index 2 is out of range"):
        built.sample(2, 400.0)
    with pytest.raises(ParameterError, match="between must be"):
        built.ppf(0.5, 0, 400.0, between="blend")
    with pytest.raises(WavelengthError, match="no table built at 401 nm"):
        built.table(0, 401.0)


@settings(max_examples=40, deadline=None)
@given(q=st.floats(0.0, 1.0), w=st.floats(280.0, 436.0), m=st.integers(0, 1))
def test_property_angles_in_range_and_monotone_in_q(built, q, w, m):
    a = built.ppf(q, m, w)
    b = built.ppf(min(1.0, q + 1e-3), m, w)
    # float32 storage rounds the last node down, so angles never pass theta_max
    assert 0.0 <= a <= b <= np.radians(62.5)


def test_monte_carlo_bins_match_table(built):
    n = 200_000
    theta = built.sample(1, np.full(n, 436.0), rng=11)
    t = built.table(1, 436.0)
    edges = np.radians(np.concatenate([[0.0], np.arange(2.5, 63, 5.0)]))
    p = t.bin_fractions(edges)
    counts = np.histogram(theta, edges)[0] / n
    sigma = np.sqrt(p * (1 - p) / n)
    assert np.all(np.abs(counts - p) <= 5 * sigma + 1e-12)


def test_directions(built):
    inc = np.array([0.0, 0.6, 0.8])
    m = np.array([0, 1] * 500)
    w = np.linspace(280, 436, 1000)
    d = built.directions(inc, m, w, rng=9)
    theta = built.sample(m, w, rng=np.random.default_rng(9))
    assert d.shape == (1000, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-14)
    np.testing.assert_allclose(d @ inc, np.cos(theta), atol=1e-12)


def test_between_auto_resolves_by_target(db):
    loose = build_tables(small_scene(wl="436, 546", acc="cdf_error = 0.4"), db)
    assert [m.between for m in loose.material_data] == ["nearest", "nearest"]
    tight = build_tables(small_scene(wl="436, 546", acc="cdf_error = 1e-3"), db)
    assert [m.between for m in tight.material_data] == ["interpolate", "interpolate"]
    # nearest materials sample the nearer table by default
    q = np.linspace(0, 1, 11)
    np.testing.assert_array_equal(loose.ppf(q, 0, 480.0), loose.ppf(q, 0, 436.0))


def test_bin_target_float64_and_pchip(db):
    ts = build_tables(small_scene(wl="436, 500", acc="bin_error_pct = 1.0", precision="float64",
                           method="linear-mu", between="interpolate"), db)
    assert ts.nodes.dtype == np.float64 and np.all(ts.bin_error_pct <= 1.0)
    for i in range(2):
        for k, wl in enumerate(ts.wavelengths_nm):
            assert table_bin_error_pct(ts.table(i, wl), ts.profile(i, k)) == ts.bin_error_pct[i, k]
    assert ts.verify() == 0.0


def test_unreachable_target_names_table(db):
    s = Scene.from_toml(SCENE.format(wl="436", acc="cdf_error = 1e-9", method="published",
                                     precision="float64", between="auto").replace(
        "between", "max_size = 64, between"), source="x")
    with pytest.raises(ParameterError, match="stratum_corneum at 436 nm.*tables.max_size"):
        build_tables(s, db)


def test_damaged_files_refused(saved, tmp_path, db):
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(saved.read_bytes()[:2000])
    with pytest.raises(DatabaseError, match="not a readable HDF5"):
        load_tables(trunc)
    with pytest.raises(DatabaseError, match="not a phasedb table set"):
        load_tables(db.path)
    with pytest.raises(DatabaseError, match="no table set at"):
        load_tables(tmp_path / "none.h5")
    newer = tmp_path / "newer.h5"
    newer.write_bytes(saved.read_bytes())
    with h5py.File(newer, "a") as f:
        f.attrs["layout_version"] = 99
    seal(newer, "phasedb-tableset")  # crafted: passes the checksum, reaches the deeper checks
    with pytest.raises(DatabaseError, match="layout version 99"):
        load_tables(newer)
    bad = tmp_path / "bad.h5"
    bad.write_bytes(saved.read_bytes())
    with h5py.File(bad, "a") as f:
        f["cdf_error"][0, 0] = 0.5
    seal(bad, "phasedb-tableset")
    load_tables(bad)  # structure is fine ...
    with pytest.raises(DatabaseError, match="records"):
        load_tables(bad, verify=True)  # ... but the recorded error is not what the nodes give


def test_failed_save_leaves_previous_file(built, saved, tmp_path):
    before = saved.read_bytes()
    with pytest.raises(DatabaseError, match="does not exist"):
        built.save(tmp_path / "missing" / "x.h5")
    assert saved.read_bytes() == before


def test_example_scene_cli_summary_matches_file(tmp_path, capsys):
    out = tmp_path / "skin.h5"
    assert main(["tables", str(EXAMPLE), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    back = load_tables(out, verify=True).summary()
    assert summary["tables"] == back["tables"]
    assert summary["file_bytes"] == out.stat().st_size
    assert summary["n_tables"] == 60
    for r in summary["tables"]:
        assert r["cdf_error"] <= 1e-3
    srcs = {m["name"]: m["sources"] for m in summary["materials"]}
    assert srcs["epidermis"] == {"extrapolated": 5, "interpolated": 23, "measured": 2}
    assert srcs["stratum corneum"] == {"interpolated": 28, "measured": 2}
    # the human summary prints the same numbers
    assert main(["tables", str(EXAMPLE), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    first = summary["tables"][0]
    assert f"{first['size']:6d} {first['nbytes']:6d} {first['cdf_error']:9.2e}" in text


def test_bench_section_runs():
    from phasedb import bench

    text, res = bench.run(["scene"], quick=True)
    cases = res["scene"]["cases"]
    assert "mixed wavelengths, interpolate" in cases and res["scene"]["n_photons"] == 100_000
    assert all(c["time_vs_rng_random"] > 0 for c in cases.values())


def test_large_calls_run_the_compiled_core_with_the_numpy_bits(built):
    """Mixed materials and wavelengths, interpolated and snapped: the core's angles are the
    numpy path's bit for bit; its directions follow from its own stream of uniforms."""
    from phasedb.phase import kernels as K
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES, numpy_only
    from phasedb.foundation.geometry import scatter_directions
    from phasedb.phase.packing import stream_key

    n = COMPILED_MIN_SAMPLES + 77
    rng = np.random.default_rng(21)
    q = rng.random(n)
    q[:3] = [0.0, np.nextafter(1.0, 0.0), 1.0]
    m = rng.integers(0, built.n_materials, n)
    lo, hi = built.wavelengths_nm[0], built.wavelengths_nm[-1]
    w = rng.uniform(lo, hi, n)
    w[:50] = rng.choice(built.wavelengths_nm, 50)
    for between in (None, "interpolate", "nearest"):
        fast = built.ppf(q, m, w, between=between)
        with numpy_only():
            slow = built.ppf(q, m, w, between=between)
        np.testing.assert_array_equal(fast, slow)
    inc = np.array([0.0, 0.6, 0.8])
    d = built.directions(inc, m, w, rng=5)
    np.testing.assert_array_equal(d, built.directions(inc, m, w, rng=5))
    u = K.stream_uniforms(stream_key(np.random.default_rng(5)), n, 2)
    ref = scatter_directions(inc, built.ppf(u[0], m, w), 2 * np.pi * u[1])
    assert np.max(np.abs(d - ref)) <= 4 * np.finfo(np.float64).eps
    # float32: the core's single-precision pipeline, within its stated bound of float64
    d32 = built.directions(inc, m, w, rng=5, dtype=np.float32)
    assert d32.dtype == np.float32
    assert np.max(np.abs(d32 - d)) <= K.FLOAT32_DIRECTION_ERROR


@pytest.mark.parametrize("method, wl", [("linear", "436"), ("published", "280, 302, 400"),
                                        ("pchip", "280, 302, 400"),
                                        ("linear", "280, 302, 400, 436")])
def test_compiled_core_matches_numpy_for_every_table_kind(db, method, wl):
    """The core's table-set read-out (row header, one branch-free guide step, then the rare
    loop) gives the numpy path's bits for guided, uniform-grid and step tables, and for a
    single built wavelength (both rows the same)."""
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES, numpy_only

    ts = build_tables(small_scene(wl=wl, method=method), db)
    n = COMPILED_MIN_SAMPLES + 5
    rng = np.random.default_rng(4)
    q = rng.random(n)
    q[:4] = [0.0, np.nextafter(1.0, 0.0), 1.0, 0.5]
    ro, io = int(ts._head[0, 0]), int(ts._head[0, 1])
    T = int(ts._index[io])  # the first table's intervals
    if method != "published":  # the first table's T + 1 breakpoints and their neighbours
        b = ts._real[ro + 1: ro + 2 + 3 * T: 3]
        assert b.size == T + 1 and b[0] == 0.0 and b[-1] == 1.0 and 4 + 3 * b.size <= n
        edges = np.concatenate([b, np.nextafter(b, 0.0), np.nextafter(b, 1.0)])
        q[4:4 + edges.size] = np.clip(edges, 0.0, 1.0)
    m = rng.integers(0, ts.n_materials, n)
    w = rng.uniform(ts.wavelengths_nm[0], ts.wavelengths_nm[-1], n)
    for between in (None, "nearest"):
        fast = ts.ppf(q, m, w, between=between)
        with numpy_only():
            slow = ts.ppf(q, m, w, between=between)
        np.testing.assert_array_equal(fast, slow)


def test_large_samples_come_from_the_core_stream(built):
    """Large calls draw their uniforms in the core: reproducible by seed, independent of the
    thread count, and the ppf of that stream to the last bit."""
    import numba

    from phasedb.phase import kernels as K
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES
    from phasedb.phase.packing import stream_key

    n = COMPILED_MIN_SAMPLES + 31
    rng = np.random.default_rng(3)
    m = rng.integers(0, built.n_materials, n)
    w = rng.uniform(built.wavelengths_nm[0], built.wavelengths_nm[-1], n)
    got = built.sample(m, w, rng=12)
    u = K.stream_uniforms(stream_key(np.random.default_rng(12)), n, 1)[0]
    np.testing.assert_array_equal(got, built.ppf(u, m, w))
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        np.testing.assert_array_equal(built.sample(m, w, rng=12), got)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(built.sample(m, w, rng=12, between="nearest"),
                                  built.ppf(u, m, w, between="nearest"))


@pytest.mark.parametrize("call", ["sample", "directions"])
def test_large_calls_refuse_bad_photons_with_the_small_calls_messages(built, call):
    """The compiled paths check materials and wavelengths in one pass (photon_bounds): the
    same one-line errors as the numpy checks, wherever the bad photon sits."""
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES

    n = COMPILED_MIN_SAMPLES + 3

    def run(m, w):
        if call == "sample":
            return built.sample(m, w, rng=1)
        return built.directions([0.0, 0.0, 1.0], m, w, rng=1)

    m = np.zeros(n, dtype=int)
    w = np.full(n, 400.0)
    assert run(m, w).shape[0] == n
    for k in (0, n // 2, n - 1):
        bad_m = m.copy()
        bad_m[k] = 2
        with pytest.raises(ParameterError, match="material index 2 is out of range"):
            run(bad_m, w)
        bad_m[k] = -1
        with pytest.raises(ParameterError, match="material index -1 is out of range"):
            run(bad_m, w)
        for value, match in ((np.nan, "finite"), (np.inf, "finite"), (500.0, r"280-436 nm")):
            bad_w = w.copy()
            bad_w[k] = value
            with pytest.raises(WavelengthError, match=match):
                run(m, bad_w)


def test_large_clamped_calls_accept_wavelengths_beyond_the_range(built):
    from phasedb.phase import kernels as K
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES
    from phasedb.phase.packing import stream_key

    n = COMPILED_MIN_SAMPLES + 3
    m = np.zeros(n, dtype=int)
    w = np.linspace(100.0, 900.0, n)
    got = built.sample(m, w, rng=4, extrapolate="clamp")
    u = K.stream_uniforms(stream_key(np.random.default_rng(4)), n, 1)[0]
    np.testing.assert_array_equal(got, built.ppf(u, m, np.clip(w, 280.0, 436.0)))
    d = built.directions([0.0, 0.0, 1.0], m, w, rng=4, extrapolate="clamp")
    assert np.all(np.isfinite(d))
    with pytest.raises(ParameterError, match="extrapolate must be"):
        built.directions([0.0, 0.0, 1.0], m, w, rng=4, extrapolate="bogus")


def test_large_ppf_checks_q_in_the_core(built):
    """Large ppf calls: NaN gives NaN, a q outside [0, 1] (or infinite) is refused with the
    small calls' message wherever it sits, a broadcast scalar q works, and the angles are
    the numpy path's bits."""
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES, numpy_only

    n = COMPILED_MIN_SAMPLES + 9
    rng = np.random.default_rng(6)
    q = rng.random(n)
    q[[0, n // 3, n - 1]] = np.nan
    m = rng.integers(0, built.n_materials, n)
    w = rng.uniform(280.0, 436.0, n)
    got = built.ppf(q, m, w)
    assert np.all(np.isnan(got[[0, n // 3, n - 1]])) and np.isfinite(got).sum() == n - 3
    with numpy_only():
        np.testing.assert_array_equal(got, built.ppf(q, m, w))
        ref = built.ppf(0.25, m, w)
    np.testing.assert_array_equal(built.ppf(0.25, m, w), ref)
    for bad in (1.5, -0.1, np.inf, -np.inf):
        for k in (0, n // 2, n - 1):
            qb = q.copy()
            qb[k] = bad
            with pytest.raises(ParameterError, match=r"\[0, 1\]"):
                built.ppf(qb, m, w)
    wb = w.copy()
    wb[n // 2] = np.nan
    with pytest.raises(WavelengthError, match="finite"):
        built.ppf(q, m, wb)


GAP_CSV = """# profiles with empty bins (C_0 = 0 and C_5 = C_4), for the table-set tests
tissue,wavelength_nm,2.5,7.5,12.5,17.5,22.5,27.5,32.5,37.5,42.5,47.5,52.5,57.5,62.5
gap,400,0.0,10.0,25.0,40.0,55.0,55.0,70.0,80.0,88.0,93.0,96.0,98.5,100.0
gap,500,0.0,12.0,28.0,43.0,57.0,57.0,71.0,81.0,89.0,94.0,97.0,99.0,100.0
gap,600,0.0,14.0,31.0,46.0,59.0,59.0,72.0,82.0,90.0,95.0,97.5,99.0,100.0
"""


@pytest.mark.parametrize("method", ["published", "linear", "linear-mu", "pchip"])
def test_empty_bins_stay_empty_through_table_sets(tmp_path, method):
    """A profile's empty bins (``C_0 = 0``, ``C_i = C_(i-1)``) hold nothing in a table set's
    tables, sampled through the numpy path and the compiled core, before and after a save
    and load (one node per distinct q leaked 1/T into each)."""
    from phasedb import PhaseDB

    csv = tmp_path / "gap.csv"
    csv.write_text(GAP_CSV)
    db = PhaseDB.build([csv], out=tmp_path / "gap.h5")
    scene = Scene.from_toml(
        'name = "gap"\nwavelengths = [400, 500, 600]\naccuracy = { cdf_error = 2e-3 }\n'
        f'tables = {{ method = "{method}", precision = "float64" }}\n'
        '[[materials]]\nname = "g"\ntissue = "gap"\n', source="gap.toml")
    ts = build_tables(scene, db)
    path = ts.save(tmp_path / "gap_ts.h5")
    edges = np.radians(np.array([0.0, 2.5, 7.5, 12.5, 17.5, 22.5, 27.5, 32.5, 37.5, 42.5,
                                 47.5, 52.5, 57.5, 62.5]))
    for s in (ts, load_tables(path)):
        for k, wl in enumerate(s.wavelengths_nm):
            prof = s.profile(0, k)
            empty = prof.bin_fractions() == 0
            assert empty[0] and empty[5]
            got = s.table(0, wl).bin_fractions(edges)
            assert np.all(got[empty] == 0.0)
            for n in (4096, 1 << 16):  # numpy path, compiled core
                theta = s.sample(np.zeros(n, np.int64), np.full(n, wl), rng=5)
                assert np.all(np.histogram(theta, edges)[0][empty] == 0)


GOLDEN = Path(__file__).resolve().parent / "data" / "tablesets"


@pytest.mark.parametrize("version", [1, 2, 3])
def test_golden_files_of_every_layout_decode_as_written(version):
    """A table set of each layout version decodes to what its writer's code decoded it to
    (tests/data/tablesets/README.md): angles within a few ulps (version 1's read-out had
    intercepts), bit for bit from version 2 on."""
    from phasedb.scene.io import LAYOUT_VERSION, READ_VERSIONS

    assert version in READ_VERSIONS and LAYOUT_VERSION == 3
    with h5py.File(GOLDEN / f"tableset_v{version}.h5") as f:
        assert int(f.attrs["layout_version"]) == version
    want = json.loads((GOLDEN / f"tableset_v{version}.json").read_text())
    ts = load_tables(GOLDEN / f"tableset_v{version}.h5")
    q = np.array([float.fromhex(x) for x in want["q"]])
    for key, values in want["ppf"].items():
        material, wl = key.split("/")
        got = ts.ppf(q, np.full(q.size, ts.materials.index(material)), np.full(q.size, float(wl)))
        expect = np.array([float.fromhex(x) for x in values])
        if version == 1:
            np.testing.assert_allclose(got, expect, rtol=0, atol=8 * np.finfo(float).eps)
        else:
            np.testing.assert_array_equal(got, expect)


def test_layout_3_stores_the_breakpoints_it_reads(monkeypatch, tmp_path):
    """Layout 3 decodes from the breakpoints it stores, never from the rule that placed them:
    with the rule replaced by a different one, a layout-3 file reads the same; a layout-2
    file, which has only the rule, would not. What is stored is each table's own q_j."""
    import phasedb.scene.io as io
    import phasedb.scene.tableset as tableset

    path = GOLDEN / "tableset_v3.h5"
    before = load_tables(path)
    with h5py.File(path) as f:
        assert int(f.attrs["layout_version"]) == 3
        q_nodes, q_offset, count = f["q_nodes"][()], f["q_offset"][()], f["count"][()]
    for (i, k), q in before.breakpoints().items():
        t = before._table_at(i, k)
        np.testing.assert_array_equal(q_nodes[q_offset[i, k]: q_offset[i, k] + count[i, k]], q)
        np.testing.assert_array_equal(t.q_nodes, q)
    assert any(np.any(np.diff(q) == 0) for q in before.breakpoints().values())  # a jump

    def other_rule(size, cumulative, *, empty_bins=True):
        return np.linspace(0.0, 1.0, size + 1)

    monkeypatch.setattr(io, "breakpoint_grid", other_rule)
    monkeypatch.setattr(tableset, "breakpoint_grid", other_rule)
    after = load_tables(path)
    q = np.linspace(0, 1, 513)
    for i in range(len(after.materials)):
        for wl in after.wavelengths_nm:
            m, w = np.full(q.size, i), np.full(q.size, wl)
            np.testing.assert_array_equal(after.ppf(q, m, w), before.ppf(q, m, w))
    # layout 2 has only the rule: the same file, checksum valid, now decodes differently
    v2 = load_tables(GOLDEN / "tableset_v2.h5")
    want = json.loads((GOLDEN / "tableset_v2.json").read_text())
    qq = np.array([float.fromhex(x) for x in want["q"]])
    key = "epi/450"  # interpolated: it has breakpoints off the grid
    got = v2.ppf(qq, np.zeros(qq.size, np.int64), np.full(qq.size, 450.0))
    assert not np.array_equal(got, [float.fromhex(x) for x in want["ppf"][key]])


def test_layout_3_damaged_breakpoints_refused(saved, tmp_path):
    """Breakpoints that do not rise from 0 to 1, or a count that disagrees, are refused."""
    import shutil

    for damage in ("q_not_rising", "count"):
        bad = tmp_path / f"{damage}.h5"
        shutil.copy(GOLDEN / "tableset_v3.h5", bad)
        with h5py.File(bad, "r+") as f:
            if damage == "q_not_rising":
                q = f["q_nodes"][()]
                q[3] = q[2] - 1e-3
                f["q_nodes"][...] = q
            else:
                c = f["count"][()]
                c[0, 1] += 1
                f["count"][...] = c
        seal(bad, "phasedb-tableset")
        with pytest.raises(DatabaseError, match="damaged"):
            load_tables(bad)
