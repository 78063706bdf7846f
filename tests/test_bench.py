"""phasedb bench: every section runs (quick) and reports consistent, JSON-ready numbers.

Speeds are never asserted (they are noise on a shared machine); what is checked is that each
section measures what it says: ratios against its own reference, counts, sizes, accuracies.
"""

from __future__ import annotations

import json
import math

import pytest

from phasedb.foundation.errors import ParameterError
from phasedb import bench


@pytest.fixture(scope="module")
def quick():
    text, res = bench.run(quick=True)
    return text, res


def _numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield float(obj)


def test_every_section_runs_and_is_json_ready(quick):
    text, res = quick
    assert set(res) - {"machine"} == set(bench.BENCHMARKS) >= {"hg", "table", "spectral", "scene"}
    for name in bench.BENCHMARKS:
        assert f"== {name} ==" in text
    assert text.startswith("machine at the start: ") and "machine at the end: " in text
    assert set(res["machine"]) == {"start", "end"} and res["machine"]["start"]["cores"] >= 1
    json.loads(json.dumps(res))  # plain JSON types only
    # every measured speed, size and count is finite (only an accuracy may be inf: the
    # textbook HG formula's error where it breaks down)
    speeds = {k: v for k, v in res.items() if k not in ("hg", "machine")} | {"hg": res["hg"]["speed"]}
    assert all(math.isfinite(x) for x in _numbers(speeds))


def test_hg_section_ratios_are_against_its_reference(quick):
    r = quick[1]["hg"]
    speed = r["speed"]
    ref = speed["numpy rng.random (reference)"]
    assert ref["time_ratio"] == 1.0
    for row in speed.values():
        assert row["samples_per_s"] > 0
        # time ratio = reference rate / this rate (same n, same process)
        assert row["time_ratio"] == pytest.approx(ref["samples_per_s"] / row["samples_per_s"], rel=1e-9)
    acc = r["accuracy"]
    assert acc and all(a["n_q"] > 0 for a in acc)


def test_table_section_counts_bytes_and_ratios(quick):
    r = quick[1]["table"]
    assert r["n"] > 0 and r["uniforms_per_s"] > 0 and r["hg_per_s"] > 0
    for name, t in r["tables"].items():
        assert t["nbytes"] >= 8 * t["size"] // (2 if "float32" in name else 1) - 8
        assert t["ratio_vs_uniforms"] == pytest.approx(t["per_s"] / r["uniforms_per_s"], rel=1e-9)
        assert t["ratio_vs_hg"] == pytest.approx(t["per_s"] / r["hg_per_s"], rel=1e-9)


def test_spectral_section_sizes_are_the_models(quick, db):
    r = quick[1]["spectral"]
    for tissue, row in r["tissues"].items():
        model = db.spectral_model(tissue)
        assert row["n_components"] == model.n_components_
        # raw data: each measured profile's cumulative values plus its wavelength
        assert row["raw_values"] == sum(m.cumulative.size + 1 for m in db.measured(tissue))
        assert row["model_values"] == (model.mean_.size + model.components_.size
                                       + model.scores_.size + model.wavelengths_nm_.size)
    assert r["model_bytes_float32"] * 2 == r["model_bytes_float64"]
    assert r["raw_bytes_float64"] == 8 * sum(row["raw_values"] for row in r["tissues"].values())
    assert r["batch_vs_direct"] == pytest.approx(r["predict_batch_s"] / r["direct_batch_s"], rel=1e-9)


def test_scene_section_ratios_are_against_the_uniforms(quick):
    r = quick[1]["scene"]
    cases = r["cases"]
    ref = cases["rng.random(n) alone (reference)"]
    assert ref["time_vs_rng_random"] == 1.0
    for row in cases.values():
        assert row["photons_per_s"] == pytest.approx(1e9 / row["ns_per_photon"], rel=1e-9)
        assert row["time_vs_rng_random"] == pytest.approx(row["ns_per_photon"] / ref["ns_per_photon"], rel=1e-9)


def test_timing_helpers_take_the_best_round(monkeypatch):
    """best_time_s / best_times_s / throughput_per_s on a scripted clock."""
    ticks = iter([0.0, 3.0, 10.0, 11.0, 20.0, 22.0])  # rounds of 3 s, 1 s, 2 s
    monkeypatch.setattr(bench.time, "perf_counter", lambda: next(ticks))
    assert bench.best_time_s(lambda: None, repeat=3) == 1.0
    ticks2 = iter([0.0, 4.0, 4.0, 5.0, 10.0, 12.0, 12.0, 20.0])  # a: 4, 2; b: 1, 8
    monkeypatch.setattr(bench.time, "perf_counter", lambda: next(ticks2))
    assert bench.best_times_s({"a": lambda: None, "b": lambda: None}, repeat=2) == {"a": 2.0, "b": 1.0}
    ticks3 = iter([0.0, 0.5])
    monkeypatch.setattr(bench.time, "perf_counter", lambda: next(ticks3))
    assert bench.throughput_per_s(lambda: None, 1000, repeat=1) == 2000.0


def test_unknown_section_is_refused():
    with pytest.raises(ParameterError, match="unknown benchmark 'nope'"):
        bench.run(["nope"])


def test_mitsuba_section_ratios_are_against_its_own_rows(quick):
    _, res = quick
    m = res["mitsuba"]
    if "ratios" not in m:
        pytest.skip(m["mitsuba"])  # Mitsuba not installed: the section says so
    mono, spec = m["variants"]
    r, rate = m["ratios"], m["per_s"]
    assert r["plugin_vs_tabphase_mono"] == rate[f"{mono} plugin"] / rate[f"{mono} tabphase"]
    assert r["plugin_vs_tabphase_spectral"] == rate[f"{spec} plugin"] / rate[f"{spec} tabphase"]
    assert r["render_time_plugin_vs_tabphase"] == m["render_s"]["plugin"] / m["render_s"]["tabphase"]
    if m["mean_cos"]:  # JIT rows: the directions were computed (epidermis at 436 nm, mono)
        cos = m["mean_cos"][mono]
        assert abs(cos["plugin"] - cos["tabphase"]) < 0.01 and cos["plugin"] > 0.5
    else:
        assert "LLVM" in m["note"]


def test_build_section_compares_the_build_with_loadtxt_of_the_same_file(quick):
    r = quick[1]["build"]["vs_loadtxt"]
    assert (r["tissues"], r["wavelengths"], r["bins"]) == (4, 50, 13)
    assert r["loadtxt_s"] > 0 and r["build_s"] > 0
    assert r["ratio"] == pytest.approx(r["build_s"] / r["loadtxt_s"], rel=1e-12)
    assert r["target_ratio"] == bench.BUILD_TARGET_VS_LOADTXT
    assert "numpy.loadtxt of the same CSV" in quick[0]


def test_synthetic_csv_of_several_tissues_is_read_back_whole(tmp_path):
    from phasedb.measured.loader import load_csv

    bench.synthetic_csv(tmp_path / "m.csv", 7, n_tissues=3)
    profiles = load_csv(tmp_path / "m.csv")
    assert sorted({p.tissue for p in profiles}) == ["synthetic000", "synthetic001", "synthetic002"]
    assert len(profiles) == 21 and all(p.cumulative.size == 13 for p in profiles)


def test_storage_section_measures_whole_files_against_raw_numbers(quick):
    r = quick[1]["storage"]
    assert set(r) == {"intralipid", "beads"}
    for row in r.values():
        assert row["bytes_raw"] == 8 * row["profiles"] * row["bins"]
        assert row["ratio"] == pytest.approx(row["bytes_raw"] / row["file_bytes"], rel=1e-12)
        assert 0 < row["array_bytes"] < row["file_bytes"]
        assert row["precision"] in ("float32", "float64")
        assert row["max_error_pct"] <= bench.STORAGE_TOLERANCE_PCT
        parts = row["bytes_by_part"]
        assert set(parts) == {"scores", "components", "mean", "errors", "grids"}
        assert sum(parts.values()) == row["array_bytes"]  # every dataset of the tissue, once
        assert row["scores"]["kind"] in ("cubic B-spline", "array")
        assert row["scores"]["bytes"] <= row["scores"]["array_bytes"]  # the smaller one kept
        mid = row["mid_gap"]  # interpolated profiles against Mie theory half-way
        assert mid["wavelengths"] >= 2 and 0 < mid["stored_pct"] < 1


def test_peers_compare_mixed_table_sets_with_single_tables(quick):
    r = quick[1]["peers"]
    rate = r["per_s"]
    assert r["ratios"]["tableset_theta_vs_table_theta"] == pytest.approx(
        rate["table set theta, mixed (sample)"] / rate["table theta (sample)"], rel=1e-12)
    assert r["ratios"]["tableset_theta_vs_its_own_table_theta"] == pytest.approx(
        rate["table set theta, mixed (sample)"]
        / rate["one table of the set, theta (LookupTable.sample)"], rel=1e-12)
    assert r["targets"]["tableset_directions_vs_table_directions"] == 0.8


def test_every_verdict_states_the_machine_load(monkeypatch):
    """A target judged "NOT met" on a loaded machine says how loaded it was."""
    import os

    monkeypatch.setattr(os, "getloadavg", lambda: (7.5, 6.0, 5.25))
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert bench.verdict(False) == (
        "NOT met (judged on 2 cores, load average 7.50 / 6.00 / 5.25 (1 / 5 / 15 min); "
        "busier than its cores, so speeds read low)")
    monkeypatch.setattr(os, "getloadavg", lambda: (0.5, 0.25, 0.125))
    assert bench.verdict(True) == "met (judged on 2 cores, load average 0.50 / 0.25 / 0.12 (1 / 5 / 15 min))"
