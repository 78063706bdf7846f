"""The Mitsuba 3 phase function "phasedb": the table set's distribution inside the renderer.

Without Mitsuba only the numpy layer runs (the arrays, the blended table, the property
checks) and the Mitsuba tests skip; without LLVM >= 16 the llvm variants skip and the scalar
ones run (Mitsuba's chi-square test needs a JIT variant). CUDA variants run where Dr.Jit
finds a GPU.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from phasedb.foundation.errors import MissingDependencyError, ParameterError, WavelengthError
from phasedb.mitsuba.tables import blended_table, bracket_wavelength, plugin_tables
from phasedb.scene.build import build_tables
from phasedb.scene.scene import Scene

SCENE = """
name = "plugin test"
wavelengths = [302.0, 365.0, 436.0, 546.0]
accuracy = {{ cdf_error = 1e-3 }}
[tables]
method = "{method}"
between = "{between}"
[[materials]]
name = "sc"
tissue = "stratum_corneum"
[[materials]]
name = "epi"
tissue = "epidermis"
"""
#: Built wavelengths of SCENE, and wavelengths between them.
AT_TABLES = (365.0, 436.0)
BETWEEN = (400.0, 500.0)


@pytest.fixture(scope="module")
def table_files(tmp_path_factory, db):
    """Table-set files of SCENE: the default method, the 1 - cos theta one, nearest mode."""
    out = {}
    for key, method, between in (("linear", "linear", "interpolate"),
                                 ("linear-mu", "linear-mu", "interpolate"),
                                 ("nearest", "linear", "nearest")):
        ts = build_tables(Scene.from_toml(SCENE.format(method=method, between=between)), db)
        out[key] = (ts, ts.save(tmp_path_factory.mktemp("tables") / f"{key}.h5"))
    return out


# -- without Mitsuba ---------------------------------------------------------------------------
def test_importable_without_mitsuba_and_one_line_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mitsuba", None)  # import mitsuba now raises ImportError
    import phasedb.mitsuba as pm

    with pytest.raises(MissingDependencyError) as exc:
        pm.register()
    msg = str(exc.value)
    assert "[mitsuba]" in msg and "\n" not in msg
    with pytest.raises(MissingDependencyError):
        pm.choose_variant("llvm_ad_mono", "scalar_rgb")


def test_blended_table_is_the_tableset_distribution(table_files):
    ts, _ = table_files["linear"]
    q = np.concatenate([np.linspace(0, 1, 2001), [np.nextafter(1.0, 0.0)]])
    for m in (0, 1):
        for w in AT_TABLES + BETWEEN + (302.0, 546.0):
            t = blended_table(ts, m, w)
            np.testing.assert_allclose(t.ppf(q), ts.ppf(q, m, w), rtol=0, atol=1e-12)
    nearest, _ = table_files["nearest"]
    t = blended_table(nearest, 1, 420.0)  # nearer to 436 nm
    np.testing.assert_array_equal(t.ppf(q), nearest.ppf(q, 1, 436.0))
    with pytest.raises(WavelengthError, match="clamp"):
        blended_table(ts, 1, 600.0)
    mu, _ = table_files["linear-mu"]
    with pytest.raises(ParameterError, match="linear"):
        blended_table(mu, 1, 400.0)


def test_plugin_arrays_reproduce_the_tables_at_their_nodes(table_files):
    """Each pair's float32 arrays are its two tables read at the union breakpoints."""
    for key in ("linear", "linear-mu"):
        ts, _ = table_files[key]
        pt = plugin_tables(ts, "epi")
        assert pt.n_pairs == ts.wavelengths_nm.size - 1 and pt.kind == ts.kind
        for p in range(pt.n_pairs):
            s = slice(pt.start[p], pt.start[p] + pt.count[p])
            q = pt.q[s].astype(np.float64)
            assert q[0] == 0.0 and q[-1] == 1.0 and np.all(np.diff(q) > 0)
            for arr, k in ((pt.ta, p), (pt.tb, p + 1)):
                theta = ts.ppf(q, 1, ts.wavelengths_nm[k])
                np.testing.assert_allclose(arr[s], theta, rtol=0, atol=4e-7)
            # the guide: cell c's first interval lies at or below c / G
            g = pt.guide[pt.guide_start[p]: pt.guide_start[p] + pt.guide_cells[p] + 2]
            cells = np.arange(pt.guide_cells[p] + 1) / pt.guide_cells[p]
            assert np.all(pt.q[g[:-1]] <= cells.astype(np.float32))


def test_bracket_follows_the_tableset_rule(table_files):
    ts, _ = table_files["nearest"]
    pt = plugin_tables(ts, 1)
    pair, t = bracket_wavelength(pt, [302.0, 330.0, 340.0, 436.0, 546.0])
    assert pair.tolist() == [0, 0, 0, 2, 2] and t.tolist() == [0.0, 0.0, 1.0, 0.0, 1.0]
    with pytest.raises(WavelengthError, match="302-546 nm.*clamp"):
        bracket_wavelength(pt, [600.0])
    pair, t = bracket_wavelength(plugin_tables(ts, 1, extrapolate="clamp"), [250.0, 600.0])
    assert pair.tolist() == [0, 2] and t.tolist() == [0.0, 1.0]


def test_the_published_step_table_is_refused(db):
    ts = build_tables(Scene.from_toml(SCENE.format(method="published", between="auto")), db)
    with pytest.raises(ParameterError, match="discrete set of angles"):
        plugin_tables(ts, 0)


def test_property_errors_are_one_line(table_files):
    from phasedb.mitsuba.plugin import load_plugin_tables

    _, path = table_files["linear"]
    base = {"tables": str(path), "material": "epi"}
    cases = [
        ({**base, "wavelength_nm": 436.0}, "unknown property 'wavelength_nm'"),
        (base, "wavelengths_nm is required"),
        ({**base, "wavelengths_nm": "436, 500"}, "one wavelength .* or three"),
        ({**base, "wavelengths_nm": "436 nm"}, "not a list of numbers"),
        ({**base, "wavelengths_nm": 436.0, "extrapolate": "nearest"}, "'error' or 'clamp'"),
        ({**base, "wavelengths_nm": 436.0, "spectral_sampling": "x"}, "mis, hero"),
        ({"tables": str(path), "wavelengths_nm": 436.0}, "material is required"),
        ({**base, "tissue": "epidermis", "wavelengths_nm": 436.0}, "either tables"),
        ({**base, "material": "dermis", "wavelengths_nm": 436.0}, "unknown material 'dermis'"),
    ]
    for props, match in cases:
        with pytest.raises(ParameterError, match=match) as exc:
            load_plugin_tables(props)
        assert "\n" not in str(exc.value)
    with pytest.raises(WavelengthError, match="600 nm is outside .*clamp"):
        load_plugin_tables({**base, "wavelengths_nm": 600.0})
    with pytest.raises(WavelengthError, match="360-830 nm.*clamp"):
        load_plugin_tables(base, spectral_range_nm=(360.0, 830.0))
    with pytest.raises(ParameterError, match="non-spectral"):
        load_plugin_tables({**base, "wavelengths_nm": 436.0}, spectral_range_nm=(360.0, 830.0))
    pt, ch, _ = load_plugin_tables({**base, "extrapolate": "clamp"}, spectral_range_nm=(360.0, 830.0))
    assert ch is None and pt.clamp


def test_tissue_tables_built_on_the_fly(db):
    from phasedb.mitsuba.plugin import load_plugin_tables

    pt, ch, _ = load_plugin_tables({"tissue": "epidermis", "wavelengths_nm": 436.0})
    assert ch == [436.0] and pt.wavelengths_nm.tolist() == [436.0]
    pt, _, _ = load_plugin_tables({"tissue": "epidermis", "extrapolate": "clamp"},
                                  spectral_range_nm=(360.0, 830.0))
    assert pt.wavelengths_nm[0] == 360.0 and pt.wavelengths_nm[-1] == 546.0
    assert np.allclose(np.diff(pt.wavelengths_nm)[:-1], 10.0)


# -- the LLVM guard (no Mitsuba needed for the logic; a real LLVM 15 where installed) -----------
def test_llvm_guard_falls_back_with_one_line(monkeypatch, capsys):
    pytest.importorskip("mitsuba")
    from phasedb.mitsuba import variants

    monkeypatch.setattr(variants, "llvm_version", lambda: (15, 0, 6))
    assert variants.choose_variant("llvm_ad_mono", "scalar_rgb") == "scalar_rgb"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "LLVM 15.0.6" in err[0] and "DRJIT_LIBLLVM_PATH" in err[0]
    monkeypatch.setattr(variants, "llvm_version", lambda: None)
    ok, why = variants.llvm_ready()
    assert not ok and "no LLVM" in why
    # register() in an llvm variant refuses (one line) instead of an abort at the first kernel
    import mitsuba as mi

    from phasedb.mitsuba import register

    if "llvm_ad_mono" in mi.variants():
        mi.set_variant("llvm_ad_mono")
        monkeypatch.setattr(variants, "llvm_version", lambda: (15, 0, 6))
        with pytest.raises(ParameterError, match="LLVM 15.0.6.*choose_variant") as exc:
            register()
        assert "\n" not in str(exc.value)
        mi.set_variant("scalar_rgb")


LLVM15 = Path("/usr/lib/x86_64-linux-gnu/libLLVM-15.so")


@pytest.mark.skipif(not LLVM15.exists(), reason="no LLVM 15 library to load")
def test_with_llvm15_loaded_the_plugin_runs_on_scalar(tmp_path, table_files):
    pytest.importorskip("mitsuba")
    _, path = table_files["linear"]
    code = (
        "from phasedb.mitsuba import choose_variant, register\n"
        "import mitsuba as mi\n"
        "v = choose_variant('llvm_ad_mono', 'scalar_rgb')\n"
        "register()\n"
        f"pf = mi.load_dict({{'type': 'phasedb', 'tables': {str(path)!r}, 'material': 'epi',"
        " 'wavelengths_nm': 436.0})\n"
        "mei = mi.MediumInteraction3f(); mei.wi = mi.Vector3f(0, 0, 1)\n"
        "mei.sh_frame = mi.Frame3f(mei.wi)\n"
        "print(v, pf.sample(mi.PhaseFunctionContext(), mei, 0.5, mi.Point2f(0.5, 0.5))[2] > 0)\n"
    )
    env = {**__import__("os").environ, "DRJIT_LIBLLVM_PATH": str(LLVM15)}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["scalar_rgb", "True"]
    lines = [s for s in r.stderr.splitlines() if "phasedb" in s]
    assert len(lines) == 1 and "LLVM 15" in lines[0] and ">= 16" in lines[0]


# -- inside Mitsuba ----------------------------------------------------------------------------
def _variants():
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError:
        return []
    from phasedb.mitsuba.variants import llvm_ready

    out = ["scalar_rgb", "scalar_spectral"]
    if llvm_ready()[0]:
        out += ["llvm_ad_mono", "llvm_ad_spectral"]
    if dr.has_backend(dr.JitBackend.CUDA):
        out += ["cuda_ad_mono", "cuda_ad_spectral"]
    return [v for v in out if v in mi.variants()]


VARIANTS = _variants()
JIT = [v for v in VARIANTS if not v.startswith("scalar")]


def _set(variant):
    import mitsuba as mi

    from phasedb.mitsuba import register

    mi.set_variant(variant)
    register()
    return mi


def _plugin(path, material, wavelength_nm, mi, **extra):
    d = {"type": "phasedb", "tables": str(path), "material": material, **extra}
    if mi.is_spectral:
        d.setdefault("extrapolate", "clamp")  # Mitsuba may draw 360-830 nm; the set ends at 546
    else:
        d["wavelengths_nm"] = float(wavelength_nm)
    return d


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("key", ["linear", "linear-mu"])
def test_sampled_angles_are_the_tableset_ppf(variant, key, table_files):
    """Given the same uniform, the plugin's angle is TableSet.ppf's (float32 directions)."""
    from phasedb.mitsuba.checks import sample_angles

    mi = _set(variant)
    ts, path = table_files[key]
    n = 400 if variant.startswith("scalar") else 20000
    rng = np.random.default_rng(5)
    q = rng.random(n).astype(np.float32)
    q[:3] = [0.0, 0.5, np.nextafter(np.float32(1), np.float32(0))]
    phi, s1 = rng.random(n), rng.random(n)
    # JIT spectral kernels of the 1 - cos theta tables (Newton steps in four channels) take
    # seconds to compile: one table wavelength and one between there.
    wls = AT_TABLES[:1] + BETWEEN[:1] if (mi.is_spectral and key == "linear-mu"
                                          and variant not in ("scalar_spectral",)) else AT_TABLES + BETWEEN
    for m, name in ((0, "sc"), (1, "epi")):
        for w in wls:
            theta, weight, pdf = sample_angles(_plugin(path, name, w, mi), q, phi, s1,
                                               wavelengths_nm=[w] * 4)
            ref = ts.ppf(q.astype(np.float64), m, w)
            # float32: the blend and the direction's components (a few 1e-7 rad)
            assert np.max(np.abs(theta - ref)) < 1e-6, (variant, key, name, w)
            assert np.all(weight == 1.0) and np.all(np.isfinite(pdf)) and np.all(pdf > 0)


@pytest.mark.parametrize("variant", VARIANTS)
def test_samples_against_the_bin_fractions(variant, table_files):
    """Histograms of the plugin's angles in the measured bins against the table set's exact
    bin fractions (Pearson chi-square), at table wavelengths and between them."""
    from phasedb.mitsuba.checks import sample_angles

    mi = _set(variant)
    ts, path = table_files["linear"]
    n = 3000 if variant.startswith("scalar") else 200_000
    rng = np.random.default_rng(11)
    edges = np.radians(np.concatenate([[0.0], ts.material_data[0].theta_upper_deg]))
    for m, name in ((0, "sc"), (1, "epi")):
        for w in (AT_TABLES[0], BETWEEN[0], AT_TABLES[1]):
            theta, _, _ = sample_angles(_plugin(path, name, w, mi), rng.random(n), rng.random(n),
                                        rng.random(n), wavelengths_nm=[w] * 4)
            expected = blended_table(ts, m, w).bin_fractions(edges) * n
            counts = np.histogram(theta, edges)[0]
            assert counts.sum() == n
            chi2 = np.sum((counts - expected) ** 2 / expected)
            assert stats.chi2.sf(chi2, edges.size - 2) > 1e-4, (variant, name, w, counts, expected)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("sampling", ["mis", "hero"])
def test_spectral_weights_are_unbiased_per_channel(variant, sampling, table_files):
    """E[weight_c] = integral of p_c = 1 in every channel; MIS weights stay below 4."""
    from phasedb.mitsuba.checks import sample_angles

    mi = _set(variant)
    if not mi.is_spectral:
        pytest.skip("one distribution per path in non-spectral variants")
    _, path = table_files["linear"]
    n = 3000 if variant.startswith("scalar") else 400_000
    rng = np.random.default_rng(3)
    wl = [365.0, 400.0, 436.0, 546.0]
    _, w, pdf = sample_angles(_plugin(path, "epi", 0, mi, spectral_sampling=sampling),
                              rng.random(n), rng.random(n), rng.random(n), wavelengths_nm=wl)
    mean, se = w.mean(axis=0), w.std(axis=0, ddof=1) / np.sqrt(n)
    assert np.all(np.abs(mean - 1.0) < 4 * se + 1e-6), (mean, se)
    assert np.all(pdf > 0)
    if sampling == "mis":
        assert w.max() <= 4.0 + 1e-5
    else:
        np.testing.assert_array_equal(w[:, 0], 1.0)


@pytest.mark.parametrize("variant", JIT)
def test_mitsuba_chi2(variant, table_files):
    """mitsuba.chi2.ChiSquareTest (PhaseFunctionAdapter) for both tissues at three or more
    wavelengths each, at table wavelengths and between them; spectral: mixed wavelengths per
    path, both sampling strategies."""
    from phasedb.mitsuba.checks import chi2_check

    mi = _set(variant)
    for key in ("linear", "linear-mu"):
        _, path = table_files[key]
        for name in ("sc", "epi"):
            if mi.is_spectral:
                cases = [({"spectral_sampling": s}, [365.0, 400.0, 436.0, 500.0])
                         for s in (("mis", "hero") if key == "linear" else ("mis",))]
                # one wavelength per path: each distribution on its own
                cases += [({}, [w] * 4) for w in ((AT_TABLES[:1] + BETWEEN) if key == "linear"
                                                  else (436.0,))]
            else:
                cases = [({}, [w] * 4) for w in AT_TABLES + BETWEEN]
            for extra, wl in cases:
                test = chi2_check(_plugin(path, name, wl[0], mi, **extra), wavelengths_nm=wl,
                                  sample_count=400_000, res=61)
                assert test.passed, (variant, key, name, wl, extra, test.messages)


@pytest.mark.parametrize("variant", JIT[:1])
def test_mitsuba_chi2_rejects_another_wavelengths_pdf(variant, table_files):
    """The check has power: samples at 365 nm against the pdf at 436 nm are rejected."""
    from mitsuba.chi2 import ChiSquareTest, PhaseFunctionAdapter

    from phasedb.mitsuba.checks import CHI2_IRES, ForwardPolarDomain, _with_jacobian

    mi = _set(variant)
    _, path = table_files["linear"]
    sf, _ = PhaseFunctionAdapter("phasedb", _plugin(path, "epi", 365.0, mi), wi=[0, 0, 1])
    _, pf = PhaseFunctionAdapter("phasedb", _plugin(path, "epi", 436.0, mi), wi=[0, 0, 1])
    test = ChiSquareTest(ForwardPolarDomain(), sf, _with_jacobian(pf), sample_dim=3,
                         sample_count=400_000, res=61, ires=CHI2_IRES)
    assert not test.run(quiet=True)


@pytest.mark.parametrize("variant", VARIANTS)
def test_spectral_load_refuses_uncovered_range_and_polarized_register(variant, table_files):
    mi = _set(variant)
    _, path = table_files["linear"]
    if mi.is_spectral:
        with pytest.raises(RuntimeError, match="clamp"):
            mi.load_dict({"type": "phasedb", "tables": str(path), "material": "epi"})
    else:
        with pytest.raises(RuntimeError, match="wavelengths_nm is required"):
            mi.load_dict({"type": "phasedb", "tables": str(path), "material": "epi"})
    from phasedb.mitsuba import register

    if "scalar_spectral_polarized" in mi.variants():
        mi.set_variant("scalar_spectral_polarized")
        with pytest.raises(ParameterError, match="polarized"):
            register()


def test_phantom_renders_and_bench_rows_take_the_guard(monkeypatch, capsys):
    """Where phasedb picks an llvm variant (the phantom renders, the bench's Mitsuba rows), an
    LLVM below 16 means scalar (or no rows), one line, never a kernel compiled."""
    pytest.importorskip("mitsuba")
    from phasedb.mitsuba import variants
    from phasedb import bench
    from phasedb.validation.phantom import render as rmod

    monkeypatch.setattr(variants, "llvm_version", lambda: (15, 0, 6))
    monkeypatch.setattr(variants, "_SAID", set())
    assert rmod.select_variant() == "scalar_rgb"
    assert rmod.select_variant() == "scalar_rgb"  # the line is said once
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "instead of llvm_ad_mono" in err[0] and "LLVM 15.0.6" in err[0]
    with pytest.raises(rmod.RenderUnavailable, match="LLVM 15.0.6"):
        rmod.select_variant("llvm_ad_mono")
    mods, why = bench._mitsuba_llvm()
    assert mods is None and "LLVM 15.0.6" in why and ">= 16" in why
