"""`phasedb report --quick`: every table and figure present, index.md agrees with results.json."""

from __future__ import annotations

import json
import re

import pytest

from phasedb.cli import main
from phasedb.foundation.errors import ParameterError
from phasedb.validation.report import SECTIONS, fmt, write_report

HEADINGS = [
    "## The data",
    "## Henyey-Greenstein fits",
    "## The HG baseline: exact sampling",
    "## Experiment 1",
    "## Experiment 2",
    "## Across wavelength",
    "## The samplers compared",
    "## Storage",
    "## Light through layers: the transport validated",
    "## What the measurements hold of multiple scattering",
    "## Beyond HG: analytic families fitted to every profile",
    "## Compression",
    "## Phantom sheets",
]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    assert main(["report", "--quick", "--figures", "--out", str(out), "--no-progress"]) == 0
    return out, (out / "index.md").read_text(), json.loads((out / "results.json").read_text())


def _table_rows(md, heading):
    """Rows (lists of cells) of the first Markdown table after ``heading``."""
    part = md.split(heading, 1)[1]
    lines = [ln for ln in part.splitlines() if ln.startswith("|")]
    rows = []
    for ln in lines[2:]:
        rows.append([c.strip() for c in ln.strip("|").split("|")])
        nxt = part.splitlines()[part.splitlines().index(ln) + 1] if ln in part.splitlines() else ""
        if not nxt.startswith("|"):
            break
    return rows


def test_every_section_and_figure_is_present(report):
    out, md, res = report
    assert "at most 0 percentage points" not in md  # a bound of zero is said as equality
    for h in HEADINGS:
        assert h in md, h
    assert len(SECTIONS) == len(HEADINGS)
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", md)
    assert sorted(figures) == sorted(f["file"] for f in res["figures"])
    assert {"cumulative.png", "btdf.png", "btdf_polar.png", "wavelength_sweep.png", "loo.png", "speed_error.png"} <= set(figures)
    for f in figures:
        data = (out / f).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, f


def test_fits_in_markdown_match_results(report):
    _, md, res = report
    rows = _table_rows(md, "## Henyey-Greenstein fits")
    fits = {(f["tissue"], f["wavelength_nm"], f["metric"]): f for f in res["fits"]["fits"]}
    assert len(rows) == len(fits) // 3 == 9
    for row in rows:
        tissue, nm = row[0], float(row[1])
        for k, metric in enumerate(("rms", "abs", "rel")):
            f = fits[(tissue, nm, metric)]
            assert row[2 + 2 * k] == fmt(f["g"], 4) and row[3 + 2 * k] == fmt(f["error"], 3)
    for c in res["fits"]["published_comparison"]:
        assert abs(c["g_fit"] - c["g_published"]) < 1e-3


@pytest.mark.parametrize("key, heading", [("experiment1", "## Experiment 1"), ("experiment2", "## Experiment 2")])
def test_experiment_tables_match_results(report, key, heading):
    _, md, res = report
    rows = _table_rows(md, heading)
    flat = res[key]
    assert len(rows) == len(flat) == 16
    for row, e in zip(rows, flat):
        assert row[0] == e["tissue"] and float(row[1]) == e["wavelength_nm"]
        assert row[4] == fmt(e["relative_error_max_pct"], 2) and row[5] == fmt(e["relative_error_avg_pct"], 2)
        assert row[6] == fmt(e["noise_floor_max_pct"], 2) and row[8] == fmt(e["bias_max_pct"], 2)
    # The claims the report's sentences make, checked on its own numbers.
    for e in flat:
        if e["sampler"].startswith("table"):
            assert e["bias_max_pct"] < 1e-9 and e["discarded_share"] == 0
        else:
            assert e["bias_max_pct"] > 25 and e["discarded_share"] > 0.02


def test_hg_accuracy_table_matches_results(report):
    _, md, res = report
    rows = _table_rows(md, "## The HG baseline: exact sampling")
    assert [float(r[0]) for r in rows] == [a["g"] for a in res["hg_accuracy"]]
    for row, a in zip(rows, res["hg_accuracy"]):
        assert row[2] == f"{a['theta_ulps_phasedb']:.3g}" and a["theta_ulps_phasedb"] <= 4
        assert row[4] == f"{a['cos_ulps_phasedb']:.3g}" and a["cos_ulps_phasedb"] <= 4


def test_loo_table_matches_results(report):
    _, md, res = report
    rows = _table_rows(md, "Leave-one-wavelength-out cross-validation")
    loo = res["spectral"]["loo"]
    expected = []
    for t, d in loo.items():
        for r in d["rows"]:
            expected.append([t, r["pca"], r["hg"]])
        expected.append([t, d["interior_rms_pct"]["pca"], d["interior_rms_pct"]["hg"]])
    assert len(rows) == len(expected)
    for row, (t, pca, hg) in zip(rows, expected):
        assert row[0] == t and row[3] == fmt(pca, 3) and row[5] == fmt(hg, 3)
    for t, d in loo.items():
        assert d["interior_rms_pct"]["pca"] < d["interior_rms_pct"]["hg"] / 3


def test_same_seed_same_numbers(tmp_path, report):
    from phasedb.foundation.jsonable import to_jsonable

    _, _, res = report
    # The deterministic sections only: the others hold speeds, which no seed repeats.
    again = write_report(tmp_path, quick=True, progress=False, sections=(
        "data", "fits", "hg_accuracy", "experiment1", "experiment2", "spectral", "storage"))
    assert set(again["section_seconds"]) == {"data", "fits", "hg_accuracy", "experiment1",
                                             "experiment2", "spectral", "storage"}
    for key in ("data", "fits", "hg_accuracy", "experiment1", "experiment2", "experiment2_btdf", "spectral", "storage"):
        assert json.loads(json.dumps(to_jsonable(again[key]))) == res[key], key


def test_bad_arguments(tmp_path):
    with pytest.raises(ParameterError, match="unknown report section 'nope'"):
        write_report(tmp_path, sections=("data", "nope"), progress=False)
    with pytest.raises(ParameterError, match="samples must be an integer"):
        write_report(tmp_path, samples=10, progress=False)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ParameterError, match="cannot create report folder"):
        write_report(blocker / "sub", quick=True, progress=False)


def test_report_rng_keys_are_used_whole():
    """Keys that share their first 8 bytes (or differ by trailing NULs) get distinct streams."""
    from pathlib import Path

    from phasedb.validation.report import ReportContext

    ctx = ReportContext(db=None, out_dir=Path("."), samples=10, seed=1, quick=True)
    draws = {k: ctx.rng(k).random(4).tolist()
             for k in ("experiment-1", "experiment-2", "experime", "experime\0", "speed")}
    assert len({tuple(v) for v in draws.values()}) == len(draws)
    assert ctx.rng("speed").random(4).tolist() == draws["speed"]  # reproducible
    assert ctx.rng("a", "b").random() != ctx.rng("ab").random()
def test_phantom_section_agrees_with_results(report):
    out, md, res = report
    ph = res["phantom"]
    part = md.split("## Phantom sheets", 1)[1].split("| tissue, wavelength | d | tau |", 1)[1]
    rows = []
    for ln in part.splitlines()[2:]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip("|").split("|")])
    first = ph["cases"][0]["sheets"][0]
    assert rows[0][0] == "stratum corneum, 436 nm" and rows[0][1] == f"{first['thickness']:g}"
    m = first["methods"]["measured"]
    assert rows[0][3] == f"{m['diffuse_reflectance']:.4f} ± {m['diffuse_reflectance_se']:.4f}"
    assert len(rows) == len(ph["cases"]) * len(ph["separations"])
    assert ph["renders"]["images"] == [] and "phasedb phantom --out DIR" in md  # quick: no renders
    for c in ph["cases"]:
        assert (out / f"phantom_angle_{c['tissue']}_{c['wavelength_nm']:g}.png").exists()


def test_transport_table_matches_results_and_stands_on_its_numbers(report):
    """The transport section's slab table is results.json's, and its sentence counts it."""
    _, md, res = report
    heading = "## Light through layers: the transport validated"
    rows = _table_rows(md, heading)
    tv = res["transport_validation"]
    assert len(rows) == len(tv["totals"]) >= 1
    for row, r in zip(rows, tv["totals"]):
        assert row[0] == r["case"] and row[4] == f"{r['R_diff_se']:+.2f}"
        assert row[7] == f"{r['T_diff_se']:+.2f}" and abs(r["energy_residual"]) < 1e-10
    diffs = [abs(x) for r in tv["totals"] for x in (r["R_diff_se"], r["T_diff_se"])]
    within = sum(d < 3 for d in diffs)
    assert f"{within} of {len(diffs)} totals lie within 3 standard errors" in md
    # van de Hulst's slab is always there, whether or not iadpython is installed
    assert tv["totals"][-1]["reference"] == "van de Hulst"


def test_families_table_matches_results_and_stands_on_its_numbers(report):
    """Every profile by every family in the table, as results.json holds them; the best
    family's ratio to HG and the two-layer counts are computed from those numbers."""
    out, md, res = report
    heading = "## Beyond HG: analytic families fitted to every profile"
    rows = _table_rows(md, heading)
    fam = res["families"]
    assert len(rows) == len(fam["fits"]) == 4 * 6  # quick: the 4 experiment cases, 6 families
    assert "not all 9 measured profiles; the full report fits every one" in md
    for row, f in zip(rows, fam["fits"]):
        assert row[1] == f["family"] and row[2] == f"{f['error']['rms']:.3f}"
        assert row[6] == f"{f['gamma']:.3f}"
    ratios = fam["best_over_hg_rms"]
    assert f"{min(ratios):.2f} to {max(ratios):.2f} times HG's" in md
    assert all(r <= 1 + 1e-9 for r in ratios)  # HG is one of the families compared
    assert "families_cumulative.png" in {f["file"] for f in res["figures"]}
    runs = fam["two_layer"]["runs"]
    assert set(runs) == {"measured", "hg-fit", "family", "family-truncated"}


def test_multiple_scattering_section_rows_are_its_results(report):
    """One mean-cosine row per deconvolved profile (a quick run: the two-layer stack's two),
    each rising above the measured one at the figure's optical thickness, and the table's
    cells are the results' numbers."""
    _, md, res = report
    ms = res["multiple_scattering"]
    rows = _table_rows(md, "## What the measurements hold of multiple scattering")
    assert [(c["tissue"], c["wavelength_nm"]) for c in ms["curves"]] == [
        ("epidermis", 436.0), ("stratum_corneum", 436.0)]
    assert len(rows) == 2
    assert "2 of the 9 measured profiles (a quick run deconvolves only the two-layer" in md
    assert "Not run in a quick run: the inversion's check on known" in md
    assert ms["validation"] == []
    for row, c in zip(rows, ms["curves"]):
        assert row[1] == f"{c['measured']:.4f}"
        assert float(row[4]) == pytest.approx(c["single"]["1.0"], abs=5e-5)
        assert c["single"]["1.0"] > c["measured"]
    assert "deconvolved_fractions.png" in md
    assert "The optical thickness of the measured samples is not in the data" in md
    two = ms["two_layer"]
    assert set(two) >= {"diffuse_reflectance", "transmittance"}


def test_the_full_multiple_scattering_section_deconvolves_every_shipped_profile(db):
    from phasedb.validation.multiple_scattering import MAX_PROFILES, SIZES, _profiles

    cases, n_all = _profiles(db)
    assert n_all == 9 <= MAX_PROFILES and len(cases) == 9
    assert SIZES[False]["validation_cases"] == 3 and SIZES[True]["validation_cases"] == 0


def test_undrawn_figures_are_never_made(tmp_path, monkeypatch):
    """Without figures no matplotlib figure is built at all (laying them out was most of a
    quick run's time), and each caption stays, as text, with its computed numbers."""
    import matplotlib.figure

    made = []
    init = matplotlib.figure.Figure.__init__

    def counting(self, *a, **kw):
        made.append(1)
        init(self, *a, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "__init__", counting)
    res = write_report(tmp_path, quick=True, figures=False, progress=False,
                       sections=("data", "experiment1", "experiment2", "spectral"))
    md = (tmp_path / "index.md").read_text()
    assert made == [] and res["figures"] == [] and not list(tmp_path.glob("*.png"))
    for name in ("cumulative", "btdf", "btdf_polar", "wavelength_sweep", "loo"):
        assert f"*Figure `{name}` not drawn in this run: " in md
    hg = [e["relative_error_max_pct"] for e in res["experiment2"] if e["kind"] == "hg"]
    assert f"HG's {min(hg):.1f} to {max(hg):.1f} %" in md.split("`btdf` not drawn", 1)[1]


def test_quick_report_says_what_it_left_out(report):
    """A quick run names what it shortened: the Mie truth, the families' profiles, and the
    photon counts it ran (each number as results.json holds it)."""
    _, md, res = report
    assert res["quick"] is True
    assert "Not computed: the Mie truth (left out of a quick run; the full report computes it)" in md
    assert "mie" not in res["samplers"]["truths"] and "65536" not in str(res["samplers"]["sizes"])
    photons = res["transport_validation"]["photons"]
    assert f"{photons:.0e} photons per run" in md
    assert "(quick run: small sizes)" in md
