"""Exports as their target programs read them: refused when they fail, usable as written.

Mitsuba 3 is checked through the installed ``mitsuba`` package (``scalar_rgb``) where present;
MCX through phasedb's re-implementation of fangq/mcx ``src/mcx_utils.c`` / ``src/mcx_core.cu``
(MCX itself needs a GPU and is not run here).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from phasedb.cli import main
from phasedb.foundation.errors import ParameterError
from phasedb.export.formats import export_profile, read_export, smallest_passing_size
from phasedb.export.mcx import MCXInverseCDF, mcx_input, pmcx_snippet
from phasedb.export.mitsuba import (MITSUBA_CDF_TOLERANCE, MITSUBA_MEASURED_TOLERANCE, MitsubaTabphase,
                                    mitsuba_scene, write_mitsuba)


def edges_of(profile):
    return np.concatenate([[0.0], profile.theta_upper])


def measured(db):
    return [m for t in db.tissues for m in db.measured(t)]


# -- Mitsuba: never a file that fails its own check -------------------------------------------
def _mitsuba_errors(p, n):
    """Measured-angle and all-angle cdf errors of the size-n export, computed here from the
    values string (not through export_profile's own check)."""
    dist = MitsubaTabphase(write_mitsuba(p, n).split(","))
    model = p.with_interpolation("linear-mu")
    theta = np.union1d(np.linspace(0.0, p.theta_max, 40001), p.theta_upper)
    return (np.max(np.abs(dist.cdf(p.theta_upper) - p.cumulative)),
            np.max(np.abs(dist.cdf(theta) - model.cdf(theta))))


def test_mitsuba_explicit_bad_size_is_refused_naming_the_smallest_good_size(db):
    p = db.profile("epidermis", 436)
    with pytest.raises(ParameterError, match=r"--size 101: .*misses the measured cumulative by "
                       r"0\.4.*the smallest size that meets both checks is (\d+)") as info:
        export_profile(p, "mitsuba", size=101)
    best = int(info.value.args[0].rsplit(" ", 1)[1])
    # The named size does meet both checks, and the sizes below it checked here do not (all
    # 64 below it, and every 16th further down).
    ok = export_profile(p, "mitsuba", size=best)
    assert ok.errors["cdf_error_measured"] <= MITSUBA_MEASURED_TOLERANCE
    assert ok.errors["cdf_error_sup"] <= MITSUBA_CDF_TOLERANCE
    for n in sorted(set(range(max(3, best - 64), best)) | set(range(3, best, 16))):
        measured_err, sup_err = _mitsuba_errors(p, n)
        assert measured_err > MITSUBA_MEASURED_TOLERANCE or sup_err > MITSUBA_CDF_TOLERANCE, n


def test_mitsuba_export_judged_over_all_angles_error_falls_with_size(db):
    """Size 172 for epidermis at 436 nm meets the measured angles by alignment (4e-9) while
    its cumulative is 5 % off between them: refused, naming the smallest size that meets
    both checks. 1000, 4001 and 8000 are accepted (they were refused: 4001 and 8000 leaked
    past 62.5 deg through the interval holding it), and the error over all angles falls
    with the size."""
    p = db.profile("epidermis", 436)
    measured_err, sup_err = _mitsuba_errors(p, 172)
    assert measured_err < 1e-7 and sup_err > 0.05
    with pytest.raises(ParameterError, match=r"--size 172: .*strays from the profile's model by "
                       r"0\.05\d* between the measured angles.*smallest size that meets both "
                       r"checks is (\d+)") as info:
        export_profile(p, "mitsuba", size=172)
    best = int(info.value.args[0].rsplit(" ", 1)[1])
    assert 172 < best <= 1000
    sups = []
    for n in (1000, 4001, 8000):
        res = export_profile(p, "mitsuba", size=n)
        assert res.size == n and res.errors["cdf_error_measured"] <= MITSUBA_MEASURED_TOLERANCE
        assert res.errors["cdf_error_sup"] == pytest.approx(_mitsuba_errors(p, n)[1], rel=0.02)
        sups.append(res.errors["cdf_error_sup"])
    assert sup_err > sups[0] > sups[1] > sups[2]
    assert sups[2] < 1e-3


def test_cli_refuses_mitsuba_size_101_with_one_line(capsys):
    assert main(["export", "epidermis", "436", "--format", "mitsuba", "--size", "101"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "smallest size that meets both checks is" in err[0]


@pytest.mark.parametrize("key", [("stratum_corneum", 546.0), ("epidermis", 436.0)])
def test_mitsuba_sizes_that_failed_before_are_refused(db, key):
    p = db.profile(*key)
    for n in (151, 331):
        dist = MitsubaTabphase(write_mitsuba(p, n).split(","))
        if np.max(np.abs(dist.cdf(p.theta_upper) - p.cumulative)) > MITSUBA_MEASURED_TOLERANCE:
            with pytest.raises(ParameterError, match="smallest size"):
                export_profile(p, "mitsuba", size=n)


def test_every_default_mitsuba_export_meets_the_tolerance(db):
    for p in measured(db) + [db.profile("epidermis", 500.0)]:
        res = export_profile(p, "mitsuba")
        assert res.size == 8001 and res.errors["cdf_error_measured"] <= 1e-7
        assert res.errors["cdf_error_sup"] <= MITSUBA_CDF_TOLERANCE


def test_smallest_passing_size_is_none_when_nothing_passes(db):
    p = db.profile("epidermis", 436)
    assert smallest_passing_size(p, "mitsuba", start=101, stop=101) is None


def _mitsuba_cdf(mi, dr, pf, mu):
    """P(cos <= mu) under Mitsuba's own float32 sampler: the largest float32 u mapped to <= mu."""
    ctx, mei = mi.PhaseFunctionContext(), mi.MediumInteraction3f()
    mei.wi = mi.Vector3f(0.0, 0.0, -1.0)
    mei.sh_frame = mi.Frame3f(mei.wi)
    as_f = lambda i: float(np.int32(i).view(np.float32))  # noqa: E731
    lo = int(np.float32(0).view(np.int32))
    hi = int(np.float32(np.nextafter(np.float32(1), np.float32(0))).view(np.int32))
    while hi - lo > 1:  # float32 bit patterns of u in [0, 1) are ordered like the values
        mid = (lo + hi) // 2
        wo = pf.sample(ctx, mei, 0.5, mi.Point2f(as_f(mid), 0.25))[0]
        lo, hi = (mid, hi) if -dr.dot(wo, mei.wi) <= mu else (lo, mid)
    return as_f(lo)


def test_mitsuba_own_float32_cdf_error_and_the_reimplementations(db):
    """Mitsuba's cdf at the measured angles errs by up to ~1e-5 (float32), ours by < 1e-7."""
    mi = pytest.importorskip("mitsuba")
    import drjit as dr

    mi.set_variant("scalar_rgb")
    worst_mi, worst_eval, worst_ours = 0.0, 0.0, 0.0
    for p in measured(db):
        res = export_profile(p, "mitsuba")
        pf = mi.load_dict({"type": "tabphase", "values": res.text})
        mu32 = [float(np.float32(np.cos(t))) for t in p.theta_upper]
        c = np.array([1.0 - _mitsuba_cdf(mi, dr, pf, m) for m in mu32])
        worst_mi = max(worst_mi, float(np.max(np.abs(c - p.cumulative))))
        # the same distribution as tabphase builds it, its cdf evaluated by Mitsuba
        d = mi.ContinuousDistribution(mi.ScalarVector2f(-1.0, 1.0),
                                      [float(x) for x in res.text.split(",")])
        ce = np.array([1.0 - float(d.eval_cdf_normalized(m)) for m in mu32])
        worst_eval = max(worst_eval, float(np.max(np.abs(ce - p.cumulative))))
        worst_ours = max(worst_ours, res.errors["cdf_error_measured"])
    assert worst_ours < 1e-7
    # float32 accumulation in ContinuousDistribution: measured 8.3e-6 (sampler inverted)
    # and 1.6e-5 (eval_cdf_normalized) over the nine profiles
    assert worst_mi < 3e-5 and worst_eval < 3e-5
    # Mitsuba's bins still match the measured ones far inside their resolution (1e-3).
    assert worst_mi < 1e-3 * 0.05


# -- The recipes of docs/exports.md, run as written --------------------------------------------
DOC = Path(__file__).resolve().parents[1] / "docs" / "exports.md"


def _blocks(lang):
    return re.findall(rf"```{lang}\n(.*?)\n```", DOC.read_text(), flags=re.S)


@pytest.fixture()
def exported(tmp_path, monkeypatch):
    """Run the doc's `phasedb export` commands in a scratch folder."""
    monkeypatch.chdir(tmp_path)
    for block in _blocks("bash"):
        for line in block.splitlines():
            cmd = line.split("#", 1)[0].split()
            if cmd[:2] == ["phasedb", "export"]:
                if ">" in cmd:
                    i = cmd.index(">")
                    cmd, out = cmd[:i], cmd[i + 1]
                    cmd += ["--out", out]
                assert main(cmd[1:]) == 0, line
    return tmp_path


def test_doc_mitsuba_recipes_render(exported):
    mi = pytest.importorskip("mitsuba")
    py = [b for b in _blocks("python") if "tabphase" in b]
    assert len(py) == 1
    ns: dict = {}
    exec(compile(py[0], "docs/exports.md", "exec"), ns)
    img = np.array(ns["image"])
    assert img.shape == (8, 8, 3) and np.all(np.isfinite(img)) and img.mean() > 0
    # The XML medium, in a scene around it (the same camera and light).
    (medium,) = [b for b in _blocks("xml") if "tabphase" in b]
    values = (exported / "epi436.txt").read_text()
    xml = SCENE_XML.replace("MEDIUM", medium.replace("...contents of epi436.txt...", values))
    img2 = np.array(mi.render(mi.load_string(xml)))
    assert img2.shape == (8, 8, 3) and np.all(np.isfinite(img2)) and img2.mean() > 0
    # phasedb's own helper builds the same scene.
    img3 = np.array(mi.render(mi.load_dict(mitsuba_scene(values, mi))))
    assert img3.shape == (8, 8, 3) and img3.mean() > 0


SCENE_XML = """<scene version="3.0.0">
    <integrator type="volpath"><integer name="max_depth" value="16"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film>
        <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
    </sensor>
    <emitter type="constant"/>
    <shape type="cube">
        <bsdf type="null"/>
        MEDIUM
    </shape>
</scene>"""


def test_doc_mcx_and_pmcx_recipes_run(exported):
    py = [b for b in _blocks("python") if "mitsuba" not in b]
    assert len(py) == 3
    ns: dict = {}
    exec(compile(py[0], "docs/exports.md", "exec"), ns)
    doc = json.loads((exported / "epi436_input.json").read_text())
    assert doc["Session"]["Photons"] == 1000000
    dist, meta = read_export(json.dumps(doc), "mcx")
    assert dist.nphase == 1002
    ns = {}
    exec(compile(py[1], "docs/exports.md", "exec"), ns)
    v = json.loads((exported / "epi436.json").read_text())["Domain"]["InverseCDF"]
    assert ns["cfg"]["invcdf"] == v and len(v) == 1000
    # The old-rule command of the doc wrote the same file name last: it names its version.
    assert json.loads((exported / "epi436.json").read_text())["phasedb"]["mcx_version"] == "2022.10"
    # The per-wavelength recipe: one export and one complete input per wavelength, each input
    # holding its own wavelength's table (MCX applies one table to every medium of a run).
    exec(compile(py[2], "docs/exports.md", "exec"), {})
    tables = {}
    for w in (436, 546):
        export = json.loads((exported / f"epi{w}.json").read_text())
        assert "one_table_per_run" in export["phasedb"] and "0.8.1" in export["phasedb"]["how_to_use"]
        inp = json.loads((exported / f"epi{w}_input.json").read_text())
        assert inp["Domain"]["InverseCDF"] == export["Domain"]["InverseCDF"]
        tables[w] = export["Domain"]["InverseCDF"]
    assert tables[436] != tables[546]


def test_readme_points_to_the_recipes():
    readme = (DOC.parents[1] / "README.md").read_text()
    assert "docs/exports.md" in readme


def test_cli_writes_a_metadata_sidecar_beside_the_mitsuba_values(tmp_path, capsys):
    out = tmp_path / "epi436.txt"
    assert main(["export", "epidermis", "436", "--format", "mitsuba", "--out", str(out)]) == 0
    side = json.loads((tmp_path / "epi436.txt.json").read_text())
    assert side["tissue"] == "epidermis" and side["wavelength_nm"] == 436.0
    assert side["size"] == 8001 and side["errors"]["cdf_error_measured"] < 1e-7
    assert side["citation"] and len(side["source_hash"]) >= 16
    assert "sidecar" not in out.read_text()  # the values file stays what Mitsuba parses
    MitsubaTabphase(out.read_text().split(","))


# -- MCX: the current rule, the old one as an option, the leak spread ---------------------------
def test_mcx_current_rule_accepts_odd_sizes_without_padding():
    d = MCXInverseCDF([-0.5, 0.0, 0.5])
    assert d.nphase == 5 and d.padded.tolist() == [-1.0, -0.5, 0.0, 0.5, 1.0]
    u = (np.arange(400000) + 0.5) / 400000
    assert np.mean(d.sample_mu(u) == 1.0) < 1e-5  # no forward point mass
    assert MCXInverseCDF([-0.5, 0.0, 0.5], mcx_version="2022.10").nphase == 6
    with pytest.raises(ParameterError, match="MCX version"):
        MCXInverseCDF([0.0], mcx_version="2023")


def test_mcx_999_values_put_no_measured_bin_more_than_half_a_percent_off(db):
    worst = 0.0
    for p in measured(db):
        res = export_profile(p, "mcx", size=999)
        dist, meta = read_export(res.text, "mcx")
        assert dist.nphase == 1001 and meta["mcx_version"] == "2024.2"
        got = dist.bin_fractions(edges_of(p))  # MCX's reading, noise-free
        rel = np.abs(got - p.bin_fractions) / p.bin_fractions
        worst = max(worst, float(np.max(rel)))
        assert res.errors["bin_error_pct"] == pytest.approx(100 * np.max(rel), rel=1e-9)
        assert res.errors["leak_beyond_max"] == pytest.approx(1 / 1000, rel=1e-5)
        # No bin is biased more than the others: every one keeps n / (n + 1), up to MCX's
        # float32 storage (half an ulp of cos theta near 1 is 3e-5 of the forward bin).
        np.testing.assert_allclose(got / p.bin_fractions, 999 / 1000, rtol=6e-5)
    assert worst < 0.005


def test_mcx_sampled_bins_match_the_noise_free_reading(db):
    p = db.profile("stratum_corneum", 546)
    dist, _ = read_export(export_profile(p, "mcx", size=999).text, "mcx")
    n = 400_000
    theta = dist.sample(n, rng=5)
    got = np.histogram(theta, edges_of(p))[0] / n
    want = dist.bin_fractions(edges_of(p))
    assert np.all(np.abs(got - want) <= 5 * np.sqrt(want * (1 - want) / n) + 1e-12)


def test_mcx_version_is_named_in_the_file_and_the_old_rule_reads_it(db):
    p = db.profile("epidermis", 436)
    doc = json.loads(export_profile(p, "mcx", size=1000, mcx_version="2022.10").text)
    assert doc["phasedb"]["mcx_version"] == "2022.10" and "rounded up to even" in doc["phasedb"]["mcx_rule"]
    dist, _ = read_export(json.dumps(doc), "mcx")
    assert dist.mcx_version == "2022.10" and dist.nphase == 1002


def test_pmcx_snippet_sets_cfg_invcdf(db, tmp_path):
    path = tmp_path / "epi436.json"
    path.write_text(export_profile(db.profile("epidermis", 436), "mcx").text)
    cfg = {"nphoton": 1000}
    exec(pmcx_snippet(str(path)), {"cfg": cfg})
    assert cfg["invcdf"] == json.loads(path.read_text())["Domain"]["InverseCDF"]
    assert len(cfg["invcdf"]) == 1000


def test_mcx_complete_input_has_what_mcx_loadjson_reads(db):
    """Fields as in MCX's example/shapetest/jsonshape_allinone.json; MCX itself is not run."""
    v = json.loads(export_profile(db.profile("epidermis", 436), "mcx").text)["Domain"]["InverseCDF"]
    doc = json.loads(json.dumps(mcx_input(v)))
    assert doc["Domain"]["InverseCDF"] == v and doc["Domain"]["Dim"] == [60, 60, 60]
    assert {"Session", "Forward", "Domain", "Shapes", "Optode"} <= set(doc)
    assert doc["Session"]["Photons"] > 0 and doc["Forward"]["T1"] > doc["Forward"]["T0"]
    assert len(doc["Domain"]["Media"]) == 2 and doc["Shapes"][0]["Grid"]["Tag"] == 1
    dist, _ = read_export(json.dumps(doc), "mcx")
    assert dist.nphase == 1002


# -- CSV and JSON metadata ---------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_table_exports_say_their_units_size_errors_and_provenance(db, fmt):
    p = db.profile("epidermis", 500.0)
    res = export_profile(p, fmt, size=50)
    _, meta = read_export(res.text, fmt)
    assert "fraction" in meta["units"]["q"] and "fraction" in meta["cumulative_unit"]
    table, _ = read_export(res.text, fmt)
    off_grid = np.count_nonzero(np.abs(p.cumulative[:-1] * 50 - np.rint(p.cumulative[:-1] * 50)) > 1e-9)
    assert meta["size"] == 50 and meta["rows"] == 51 + off_grid and "T + 1 rows" in meta["size_note"]
    assert table.size == 50
    assert "sup over" in meta["cdf_error_note"] and "percent" in meta["bin_error_pct_note"]
    assert meta["citation"] and meta["source_hash"] == db.source_hash
    assert meta["profile_estimated_error_pct"] == pytest.approx(p.estimated_error_pct)
    assert "cross-validation" in meta["profile_estimated_error_basis"]
    if fmt == "csv":
        assert sum(1 for line in res.text.splitlines() if line and line[0].isdigit()) == meta["rows"]
    # the measured size (T = 1000, every cumulative on the grid): exactly T + 1 rows
    _, m1000 = read_export(export_profile(db.profile("epidermis", 436), fmt).text, fmt)
    assert m1000["rows"] == 1001


# -- the readers against closed forms ------------------------------------------------------------
def test_mcx_reader_cdf_ppf_pdf_by_hand():
    """P = [-1, -0.5, 0, 0.5, 1]: four intervals of probability 1/4, uniform in cos theta."""
    d = MCXInverseCDF([-0.5, 0.0, 0.5])
    # cdf(theta) = P(cos >= cos theta) = (1 - cos theta) / 2 for this uniform-in-mu vector
    theta = np.linspace(0, np.pi, 37)
    np.testing.assert_allclose(d.cdf(theta), (1 - np.cos(theta)) / 2,
                               atol=1e-15)
    q = np.linspace(0, 1, 41)
    np.testing.assert_allclose(d.ppf(q), np.arccos(1 - 2 * q), atol=1e-7)
    np.testing.assert_allclose(d.pdf(theta[1:-1]), 1 / (4 * np.pi), rtol=1e-12)
    # an uneven vector: interval k has probability 1/5 and width P[k+1] - P[k]
    v = [-0.9, 0.2, 0.6, 0.95]
    e = MCXInverseCDF(v)
    P = np.array([-1.0, *v, 1.0], dtype=np.float32).astype(float)
    mids = 0.5 * (P[1:] + P[:-1])
    np.testing.assert_allclose(e.pdf(np.arccos(mids)), 0.2 / np.diff(P) / (2 * np.pi), rtol=1e-12)
    np.testing.assert_allclose(e.cdf(np.arccos(P[1:-1])), 1 - np.arange(1, 5) / 5, atol=1e-15)
    np.testing.assert_allclose(e.ppf(1 - np.arange(1, 5) / 5), np.arccos(P[1:-1]), atol=1e-7)
    # ppf(q) is MCX's own float32 arithmetic at u = 1 - q, to float32 rounding
    u = np.linspace(0, 1, 1001)[:-1]
    np.testing.assert_allclose(np.cos(e.ppf(1 - u)), e.sample_mu(u), atol=3e-7)


def test_mitsuba_reader_ppf_against_closed_forms():
    """Flat values: isotropic; values rising linearly 0..1 in mu: F(mu) = ((1 + mu) / 2)^2."""
    flat = MitsubaTabphase([1.0, 1.0, 1.0])
    q = np.linspace(0, 1, 101)
    np.testing.assert_allclose(flat.ppf(q), np.arccos(1 - 2 * q), atol=1e-12)
    ramp = MitsubaTabphase([0.0, 0.5, 1.0])
    np.testing.assert_allclose(np.cos(ramp.ppf(q)), 2 * np.sqrt(1 - q) - 1, atol=1e-12)
    np.testing.assert_allclose(ramp.cdf(np.arccos(np.linspace(-1, 1, 21))),
                               1 - ((1 + np.linspace(-1, 1, 21)) / 2) ** 2, atol=1e-15)
    # density per steradian: (1 + mu) / 2 in mu, normalised, over 2 pi
    mu = np.linspace(-0.95, 0.95, 39)
    np.testing.assert_allclose(ramp.pdf(np.arccos(mu)), (1 + mu) / 2 / (2 * np.pi), rtol=1e-12)
    assert ramp.mean_cosine == pytest.approx(1 / 3, abs=1e-15)  # int mu (1 + mu) / 2 dmu


def test_encoded_errors_against_a_known_distribution(db):
    """HG(0.9) as the 'encoded' distribution of a profile: every error by hand."""
    from phasedb import HenyeyGreenstein
    from phasedb.export.formats import encoded_errors

    p = db.profile("epidermis", 436)
    hg = HenyeyGreenstein(0.9)
    e = encoded_errors(hg, p)
    c = np.array([float(hg.cdf(t)) for t in p.theta_upper])
    assert e["cdf_error_measured"] == pytest.approx(np.max(np.abs(c - p.cumulative)), rel=1e-12)
    f = np.diff(np.concatenate([[0.0], c]))
    want = p.bin_fractions()
    assert e["bin_error_pct"] == pytest.approx(100 * np.max(np.abs(f - want) / want), rel=1e-9)
    assert e["leak_beyond_max"] == pytest.approx(1 - float(hg.cdf(p.theta_max)), rel=1e-12)
    assert e["cdf_error_sup"] >= e["cdf_error_measured"]
    exact = encoded_errors(p, p)
    assert exact == {"cdf_error_measured": 0.0, "bin_error_pct": 0.0, "empty_bin_leak": 0.0,
                     "leak_beyond_max": 0.0, "cdf_error_sup": 0.0}


# -- CLI: user errors are validated up front, bugs keep their traceback -------------------------
def test_cli_export_user_errors_are_one_line(capsys):
    for argv, fragment in [
        (["--format", "mitsuba", "--method", "linear"], "takes no option 'method'"),
        (["--format", "mcx", "--model", "cubic"], "unknown model 'cubic'"),
        (["--format", "mcx", "--mcx-version", "2019"], "MCX version"),
        (["--format", "csv", "--method", "spline"], "unknown table method 'spline'"),
    ]:
        assert main(["export", "epidermis", "436", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and fragment in err[0], (argv, err)


def test_cli_export_bug_is_not_hidden_as_a_user_error(monkeypatch):
    import phasedb.export.formats as formats

    def broken(*a, **k):
        raise TypeError("a bug inside export_profile")

    monkeypatch.setattr(formats, "export_profile", broken)
    with pytest.raises(TypeError, match="a bug inside export_profile"):
        main(["export", "epidermis", "436", "--format", "mitsuba"])
