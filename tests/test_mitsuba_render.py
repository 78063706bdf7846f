"""Renders with the "phasedb" phase function: the same image as tabphase, and the spectral
skin sheet band by band against the transport.

Skipped without Mitsuba; the scalar variants run without LLVM (small images), the llvm ones
where LLVM >= 16 is loaded.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mitsuba")

from phasedb.scene.build import build_tables  # noqa: E402
from phasedb.scene.scene import Scene  # noqa: E402
from phasedb.validation.phantom import render as rmod  # noqa: E402
from phasedb.validation.phantom import spectral as smod  # noqa: E402
from phasedb.validation.phantom.sheets import sheet_phases  # noqa: E402

MONO_SCENE = """
wavelengths = [436.0]
accuracy = { cdf_error = 1e-3 }
[tables]
method = "linear-mu"
[[materials]]
name = "epi"
tissue = "epidermis"
"""


def _llvm():
    from phasedb.mitsuba.variants import llvm_ready

    return llvm_ready()[0]


@pytest.fixture(scope="module")
def mono_tables(tmp_path_factory, db):
    ts = build_tables(Scene.from_toml(MONO_SCENE), db)
    return ts.save(tmp_path_factory.mktemp("mono") / "epi436.h5")


def _pixel_statistics(a, b):
    """Frame-mean z of a - b and the mean over pixels of the squared pass-wise t statistic."""
    d, se = rmod.mean_difference(a, b)
    diff = a.passes - b.passes
    P = diff.shape[0]
    spread = diff.std(axis=0, ddof=1)
    lit = spread > 0  # pixels that see no light are 0 in every pass of both
    t = diff.mean(axis=0)[lit] / (spread[lit] / np.sqrt(P))
    return d / se, float(np.mean(t ** 2)), (P - 1) / (P - 3)


@pytest.mark.parametrize("variant", ["scalar_rgb", "llvm_ad_mono"])
def test_phasedb_medium_renders_the_tabphase_image(variant, mono_tables, db):
    """A back-lit sheet of epidermis at 436 nm: the plugin over the linear-mu table set and
    tabphase from phasedb's export of the same profile give the same image within noise (the
    frame mean and every pixel over passes); HG with the fitted g does not."""
    if variant.startswith("llvm") and not _llvm():
        pytest.skip("no LLVM >= 16 for Mitsuba's llvm variants")
    phases = sheet_phases(db, "epidermis", 436.0)
    plugin = {"type": "phasedb", "tables": str(mono_tables), "wavelengths_nm": 436.0}
    res, spp, P = (10, 16, 8) if variant.startswith("scalar") else (24, 64, 12)
    seeds = list(range(1, P + 1))
    kw = dict(resolution=res, spp=spp, seeds=seeds, variant=variant)
    ours = rmod.render_sheet(plugin, 0.9, "back", **kw)
    tab = rmod.render_sheet(rmod.phase_plugin(phases, "measured"), 0.9, "back", **kw)
    z, t2, expected = _pixel_statistics(ours, tab)
    # t^2 with P - 1 degrees of freedom has mean (P - 1) / (P - 3); over res^2 pixels the
    # mean's own spread is below 0.3 here.
    assert abs(z) < 3.0 and t2 < expected + 1.2, (z, t2, expected)
    hg = rmod.render_sheet(rmod.phase_plugin(phases, "hg-fit"), 0.9, "back", **kw)
    z_hg, t2_hg, _ = _pixel_statistics(ours, hg)
    assert abs(z_hg) > 3.0 or t2_hg > expected + 1.2, (z_hg, t2_hg)


@pytest.fixture(scope="module")
def hg_tissue_db(tmp_path_factory):
    """A database whose one "tissue" is HG(0.8) tabulated over the whole sphere (nodes
    refined towards the forward peak), for the plugin to read as it reads a measured one."""
    from phasedb.database.db import PhaseDB
    from phasedb.phase.hg import HenyeyGreenstein

    deg = np.unique(np.concatenate([np.geomspace(0.01, 2.0, 40), np.arange(2.25, 180.0, 0.25),
                                    [180.0]]))
    cum = 100.0 * HenyeyGreenstein(HG_SHEET_G).cdf(np.radians(deg))
    cum[-1] = 100.0
    folder = tmp_path_factory.mktemp("hgdb")
    csv = folder / "hg.csv"
    csv.write_text("tissue,wavelength_nm," + ",".join(f"{x:.6f}" for x in deg) + "\n"
                   + "hg_sheet,500," + ",".join(f"{c:.12f}" for c in cum) + "\n")
    PhaseDB.build([csv], out=folder / "hg.h5")
    return folder / "hg.h5"


HG_SHEET_G = 0.8


def _mean_z(a, b):
    """(a - b) over its standard error, for renders with independent seeds (each frame
    mean's standard error from the spread of its passes)."""
    (ma, sa), (mb, sb) = a.mean(), b.mean()
    return (ma - mb) / np.hypot(sa, sb)


def test_single_scattering_renders_the_closed_form(hg_tissue_db):
    """A slab under a collimated beam, seen at 30 degrees, single scattering only
    (volpath max_depth 2): the radiance has a closed form (render.single_scattering_radiance).
    Mitsuba's hg, the phasedb plugin over the HG-tabulated tissue and Mitsuba's isotropic
    phase each render theirs within 3 standard errors (estimated from independent seeds);
    forward-peaked against isotropic differs by the computed amount, which is many standard
    errors: the check sees the phase function. With every order of scattering the plugin and
    Mitsuba's hg (there the plugin's sampling matters too) still agree within noise."""
    from phasedb.phase.hg import HenyeyGreenstein

    d, alpha = 0.1, 30.0
    kw = dict(resolution=4, spp=64, variant="scalar_rgb")
    plugin = {"type": "phasedb", "tissue": "hg_sheet", "db": str(hg_tissue_db),
              "wavelengths_nm": 500.0}
    phases = {"hg": ({"type": "hg", "g": HG_SHEET_G},
                     float(HenyeyGreenstein(HG_SHEET_G).pdf(np.radians(alpha)))),
              "plugin": (plugin, float(HenyeyGreenstein(HG_SHEET_G).pdf(np.radians(alpha)))),
              "isotropic": ({"type": "isotropic"}, 1.0 / (4.0 * np.pi))}
    renders, expected = {}, {}
    for k, (name, (phase, pdf)) in enumerate(phases.items()):
        seeds = [10 * k + s for s in range(1, 5)]  # independent seeds per render
        renders[name] = rmod.render_radiance(phase, d, "transmitted", alpha, seeds=seeds,
                                             max_depth=2, **kw)
        expected[name] = rmod.single_scattering_radiance(pdf, d, alpha)
        m, se = renders[name].mean()
        assert se > 0 and abs(m - expected[name]) < 3 * se, (name, m, se, expected[name])
    assert abs(_mean_z(renders["plugin"], renders["hg"])) < 3
    diff = renders["hg"].mean()[0] - renders["isotropic"].mean()[0]
    se = np.hypot(renders["hg"].mean()[1], renders["isotropic"].mean()[1])
    want = expected["hg"] - expected["isotropic"]
    assert want > 10 * se and abs(diff - want) < 3 * se, (diff, want, se)
    full = {name: rmod.render_radiance(phase, 0.9, "transmitted", alpha, seeds=seeds, **kw)
            for (name, phase), seeds in ((("hg", phases["hg"][0]), (41, 42, 43, 44)),
                                         (("plugin", plugin), (51, 52, 53, 54)))}
    assert abs(_mean_z(full["plugin"], full["hg"])) < 3


def test_spectral_skin_bands_agree_with_the_transport(tmp_path, db):
    """The two-layer sheet in a spectral variant, five bands, within 3 standard errors."""
    ts = smod.skin_tables(db)
    path = ts.save(tmp_path / "skin.h5")
    if _llvm():
        c = smod.compare_bands(path, ts, spp=128, passes=8, photons=100_000, seed=3,
                               variant="llvm_ad_spectral")
    else:
        c = smod.compare_bands(path, ts, resolution=4, spp=24, passes=6, photons=50_000, seed=3,
                               variant="scalar_spectral")
    assert np.all(np.isfinite(c.z)) and np.all(np.abs(c.z) < 3.0), smod.band_table(c)
    assert np.all(c.mitsuba > 0) and np.all(c.transport > 0)
    text = smod.band_table(c)
    assert text.count("\n") == 1 + len(smod.BANDS_NM) and "360-400" in text


def test_doc_plugin_recipes_run(tmp_path, monkeypatch):
    """docs/exports.md's plugin recipe (load_dict, RGB with three wavelengths) and its XML
    phase (a spectral variant), as written."""
    import re
    from pathlib import Path

    import mitsuba as mi

    from phasedb.cli import main
    from phasedb.mitsuba import register

    root = Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "exports.md").read_text()
    monkeypatch.chdir(tmp_path)
    assert main(["tables", str(root / "examples" / "skin_slab.toml"), "--out", "skin_slab.h5"]) == 0
    (block,) = [b for b in re.findall(r"```python\n(.*?)\n```", doc, flags=re.S)
                if '"phasedb"' in b]
    ns: dict = {}
    exec(compile(block, "docs/exports.md", "exec"), ns)
    img = np.array(ns["image"])
    assert img.shape == (8, 8, 3) and np.all(np.isfinite(img)) and img.mean() > 0
    (xml,) = [b for b in re.findall(r"```xml\n(.*?)\n```", doc, flags=re.S) if "phasedb" in b]
    mi.set_variant("scalar_spectral")
    register()
    pf = mi.load_string(xml.replace("<phase ", '<phase version="3.0.0" ', 1))
    assert "epidermis" in str(pf) and "clamp" in str(pf)
