"""Exports: what is written, re-read the way the target program reads it, encodes the profile.

The readers in phasedb.export.formats re-implement each program's interpretation:
Mitsuba 3 ``tabphase`` (src/phase/tabphase.cpp, ContinuousDistribution in
include/mitsuba/core/distr_1d.h: piecewise-linear density in cos theta on a regular grid,
normalised, inverted exactly) and MCX ``invcdf`` (fangq/mcx src/mcx_utils.c and
src/mcxlab.cpp: padding with -1 and +1, to an even length before v2024.2; src/mcx_core.cu:
linear interpolation at u * (nphase - 1)). The Mitsuba reader is additionally checked against
Mitsuba itself when it is installed.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from phasedb.cli import main
from phasedb.foundation.errors import ParameterError
from phasedb.export.formats import (
    EXPORT_FORMATS,
    MCXInverseCDF,
    MitsubaTabphase,
    export_profile,
    mcx_invcdf,
    read_export,
)
from phasedb.phase.table import LookupTable

CASES = [("epidermis", 436.0), ("stratum_corneum", 254.0), ("epidermis", 500.0)]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"{c[0]}-{c[1]:g}")
def profile(request, db):
    return db.profile(*request.param)


def multinomial_ok(theta, p, edges):
    """Sampled bin fractions within 5 standard errors of p."""
    n = theta.size
    got = np.histogram(theta, edges)[0] / n
    sigma = np.sqrt(np.maximum(p * (1 - p), 1e-300) / n)
    return np.abs(got - p) <= 5 * sigma + 1e-12


def edges_of(profile):
    return np.concatenate([[0.0], profile.theta_upper])


# -- Mitsuba ------------------------------------------------------------------------------------
def test_mitsuba_round_trip(profile):
    res = export_profile(profile, "mitsuba")
    dist, _ = read_export(res.text, "mitsuba")
    assert isinstance(dist, MitsubaTabphase) and dist.size == 8001
    # Cumulative at the measured angles: exact up to the 9-digit, float32 values (< 1e-7).
    c = dist.cdf(profile.theta_upper)
    assert np.max(np.abs(c - profile.cumulative)) < 1e-7
    assert res.errors["cdf_error_measured"] == pytest.approx(np.max(np.abs(c - profile.cumulative)))
    # Zero beyond the last measured angle: values, probability and density.
    v = np.array([float(x) for x in res.text.split(",")])
    assert np.all(v[dist.mu_nodes < np.cos(profile.theta_max)] == 0.0)
    assert 1.0 - dist.cdf(profile.theta_max) < 1e-9
    assert dist.pdf(np.radians(70.0)) == 0.0
    assert v[-1] > 0  # forward at mu = +1
    # Sampling the re-implementation reproduces the measured bins.
    theta = dist.sample(200_000, rng=1)
    assert np.all(multinomial_ok(theta, profile.bin_fractions, edges_of(profile)))


def test_mitsuba_values_inside_bins_are_equal(db):
    dist, _ = read_export(export_profile(db.profile("epidermis", 436), "mitsuba").text, "mitsuba")
    mu_edges = np.cos(np.radians([0.0, 2.5, 7.5, 12.5]))
    for top, bottom in zip(mu_edges[:-1], mu_edges[1:]):
        inside = (dist.mu_nodes - dist.h > bottom) & (dist.mu_nodes + dist.h < top)
        if inside.sum() > 1:
            assert np.unique(dist.values[inside]).size == 1


def test_mitsuba_reimplementation_is_consistent():
    d = MitsubaTabphase([0.1, 0.5, 2.0, 0.0, 3.0])
    u = np.linspace(0, 1, 1001)[:-1]
    np.testing.assert_allclose(d._cdf_mu(d.sample_mu(u)), u, atol=1e-12)
    # the density integrates to 1 over the sphere
    th = np.linspace(0, np.pi, 200001)
    assert np.trapezoid(d.pdf(th) * 2 * np.pi * np.sin(th), th) == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ParameterError):
        MitsubaTabphase([0.0, 0.0])


def test_mitsuba_through_mitsuba(db):
    mi = pytest.importorskip("mitsuba")
    import drjit as dr

    mi.set_variant("scalar_rgb")
    prof = db.profile("epidermis", 436)
    res = export_profile(prof, "mitsuba")
    ours, _ = read_export(res.text, "mitsuba")
    pf = mi.load_dict({"type": "tabphase", "values": res.text})
    ctx = mi.PhaseFunctionContext()
    mei = mi.MediumInteraction3f()
    mei.wi = mi.Vector3f(0.0, 0.0, -1.0)  # Mitsuba's wi points back along the ray
    mei.sh_frame = mi.Frame3f(mei.wi)
    n = 20_000
    u = (np.arange(n) + 0.5) / n  # stratified: the bins are then hit to within 1/n
    cos_theta = np.empty(n)
    for i, x in enumerate(u):
        wo, _, _ = pf.sample(ctx, mei, 0.5, mi.Point2f(float(x), 0.25))
        cos_theta[i] = -dr.dot(wo, mei.wi)  # physics convention: +1 is forward
    # Same uniforms, same directions as the re-implementation, to float32 precision.
    # (2e-7 in cos theta, as phasedb.export.mitsuba states; measured 1.9e-7 over the shipped data)
    np.testing.assert_allclose(cos_theta, ours.sample_mu(u), rtol=0, atol=2e-7)
    theta = np.arccos(np.clip(cos_theta, -1, 1))
    got = np.searchsorted(np.sort(theta), prof.theta_upper, side="right") / n
    assert np.max(np.abs(got - prof.cumulative)) <= 2.0 / n + 1e-6
    # Mitsuba's density per steradian equals ours.
    for deg in (0.5, 5.0, 30.0, 60.0, 80.0):
        t = np.radians(deg)
        wo = mi.Vector3f(float(np.sin(t)), 0.0, float(np.cos(t)))
        assert pf.eval_pdf(ctx, mei, wo)[1] == pytest.approx(float(ours.pdf(t)), rel=1e-4, abs=1e-7)  # float32 in Mitsuba


# -- MCX ----------------------------------------------------------------------------------------
def test_mcx_round_trip(profile):
    res = export_profile(profile, "mcx")
    dist, meta = read_export(res.text, "mcx")
    doc = json.loads(res.text)
    v = np.array(doc["Domain"]["InverseCDF"])
    assert v.size == 1000 and np.all(np.diff(v) >= 0) and v[0] > -1 and v[-1] <= 1
    assert isinstance(dist, MCXInverseCDF) and dist.nphase == 1002
    assert meta["tissue"] == profile.tissue and meta["wavelength_nm"] == profile.wavelength_nm
    # v_1 = cos theta_max, then the default model's quantiles (linear-theta, the library's)
    # at (k - 1) / n from the back: the leak is spread over every bin instead of taken from
    # the last one.
    assert meta["model"] == "linear-theta"
    model = profile.with_interpolation("linear-theta")
    # One node per interval holding a bin edge may move, so MCX's read-out meets the edge.
    q = np.arange(1000) / 1000
    off = np.abs(dist.padded[1:-1] - np.cos(model.ppf(1 - q))) > 1e-7
    assert off.sum() <= profile.theta_upper.size - 1
    # Every bin, read as MCX reads it, keeps n / (n + 1) of its probability, up to MCX's
    # float32 storage: half a float32 ulp of cos theta near 1 (3e-8) is 3e-5 of the forward
    # bin's width in cos theta (9.5e-4), and an edge node may sit that far off.
    got = dist.bin_fractions(edges_of(profile))
    np.testing.assert_allclose(got, profile.bin_fractions * 1000 / 1001, rtol=6e-5, atol=1e-9)
    # MCX's first interval (-1 .. v_1) necessarily leaks 1/(n+1) of it beyond 62.5 deg.
    leak = (np.cos(profile.theta_max) + 1) / (dist.padded[1] + 1) / 1001
    assert res.errors["leak_beyond_max"] == pytest.approx(leak, rel=1e-4)
    assert res.errors["cdf_error_measured"] <= 1 / 1001 + 1e-6
    # MCX's float32 kernel samples the encoded distribution.
    theta = dist.sample(200_000, rng=2)
    edges = np.concatenate([edges_of(profile), [np.pi]])
    enc = np.diff(np.concatenate([[0.0], dist.cdf(edges[1:])]))
    assert np.all(multinomial_ok(theta, enc, edges))
    assert np.max(np.abs(np.cumsum(enc)[:-1] - profile.cumulative)) <= 1 / 1001 + 1e-6


def test_mcx_odd_size_refused_and_reader_pads_like_mcx(db):
    # The padding rule of MCX v2022.10-v2023, kept as an explicit option for users of those releases.
    with pytest.raises(ParameterError, match="must be even.*point mass"):
        mcx_invcdf(db.profile("epidermis", 436), 999, mcx_version="2022.10")
    d = MCXInverseCDF([-0.5, 0.0, 0.5], mcx_version="2022.10")  # odd: MCX appends an extra +1
    assert d.nphase == 6 and d.padded.tolist() == [-1.0, -0.5, 0.0, 0.5, 1.0, 1.0]
    u = np.linspace(0, 1, 100001)[:-1]
    assert np.mean(d.sample_mu(u) == 1.0) == pytest.approx(0.2, abs=1e-4)  # 1/(nphase-1)
    with pytest.raises(ParameterError, match="monotonically increasing"):
        MCXInverseCDF([0.5, 0.0])
    with pytest.raises(ParameterError, match="between -1 and 1"):
        MCXInverseCDF([0.5, 1.5])


def test_mcx_leak_shrinks_with_size(db):
    p = db.profile("stratum_corneum", 546)
    small = export_profile(p, "mcx", size=1000).errors["leak_beyond_max"]
    big = export_profile(p, "mcx", size=4000).errors["leak_beyond_max"]
    assert big == pytest.approx(small * 1001 / 4001, rel=1e-2)


# -- CSV and JSON -------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_table_round_trip(profile, fmt):
    res = export_profile(profile, fmt)
    table, meta = read_export(res.text, fmt)
    ref = LookupTable.from_profile(profile, size=1000)
    np.testing.assert_array_equal(table.nodes, ref.nodes)  # bit for bit
    for key in ("tissue", "wavelength_nm", "source", "cdf_error", "bin_error_pct", "units", "method"):
        assert key in meta
    assert meta["tissue"] == profile.tissue and meta["source"] == profile.source
    assert meta["units"]["theta_rad"].startswith("rad")
    assert meta["cdf_error"] == ref.cdf_error()
    c = table.cdf(profile.theta_upper)
    assert np.max(np.abs(c - profile.cumulative)) <= meta["cdf_error"] + 1e-15
    if profile.source == "measured":  # T = 1000 holds every measured cumulative exactly
        assert np.max(np.abs(c - profile.cumulative)) < 1e-12
    theta = table.sample(100_000, rng=3)
    assert np.all(multinomial_ok(theta, table.bin_fractions(edges_of(profile)), edges_of(profile)))


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_table_methods_round_trip(db, fmt):
    p = db.profile("stratum_corneum", 436)
    for method in ("published", "linear-mu", "pchip"):
        table, meta = read_export(export_profile(p, fmt, size=200, method=method).text, fmt)
        ref = LookupTable.from_profile(p, method=method, size=200)
        np.testing.assert_array_equal(table.nodes, ref.nodes)
        assert meta["method"] == method and meta["size"] == 200


def test_registry_and_bad_options(db):
    assert set(EXPORT_FORMATS) == {"mitsuba", "mcx", "csv", "json"}
    p = db.profile("epidermis", 436)
    with pytest.raises(ParameterError, match="unknown export format 'pbrt'.*'mitsuba'"):
        export_profile(p, "pbrt")
    with pytest.raises(ParameterError, match="takes no option 'method'"):
        export_profile(p, "mitsuba", method="linear")
    with pytest.raises(ParameterError, match="unknown model"):
        export_profile(p, "mcx", model="cubic")
    with pytest.raises(ParameterError, match="--size for mitsuba"):
        export_profile(p, "mitsuba", size=2)


# -- CLI ----------------------------------------------------------------------------------------
def test_cli_export_writes_file_and_reports(tmp_path, capsys):
    out = tmp_path / "epi436.txt"
    assert main(["export", "epidermis", "436", "--format", "mitsuba", "--out", str(out), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    dist, _ = read_export(out.read_text(), "mitsuba")
    assert obj["path"] == str(out.resolve()) and obj["size"] == 8001
    assert obj["errors"]["cdf_error_measured"] < 1e-7
    assert main(["export", "epidermis", "436", "--format", "csv", "--size", "50"]) == 0
    cap = capsys.readouterr()
    table, meta = read_export(cap.out, "csv")
    assert table.size == 50 and "cdf error at the measured angles" in cap.err


def test_cli_export_errors(capsys):
    assert main(["export", "epidermis", "436", "--format", "mcx", "--size", "999",
                 "--mcx-version", "2022.10"]) == 2
    assert "must be even" in capsys.readouterr().err
    assert main(["export", "epidermis", "700", "--format", "mcx"]) == 2
    assert "302-546 nm" in capsys.readouterr().err
    assert main(["export", "epidermis", "700", "--format", "json", "--extrapolate", "clamp"]) == 0
    assert json.loads(capsys.readouterr().out)["source"] == "extrapolated"
    assert main(["export", "skin", "436", "--format", "csv"]) == 2
    assert "unknown tissue" in capsys.readouterr().err


def _with_empty_bins(profile, empty):
    f = profile.bin_fractions().copy()
    f[list(empty)] = 0.0
    c = np.cumsum(f) / f.sum()
    c[-1] = 1.0
    from phasedb.measured.profile import Profile

    return Profile(profile.tissue, profile.wavelength_nm, profile.theta_upper_deg, c)


@pytest.mark.parametrize("empty", [(0,), (5, 9)])
def test_empty_bins_through_every_export(db, empty):
    """A profile with empty bins, read back as each program reads the export: the tables
    (csv, json) keep them exactly empty, Mitsuba's grid within its cdf tolerance; MCX's
    read-out is continuous in u, so a jump of the quantile (an empty bin) always receives
    part of the interval holding it, and the edge fix cannot act on the jump's second edge
    (measured: 1.3/(n + 1) per empty bin, bounded here by 2/(n + 1)): reported as
    ``empty_bin_leak`` (a relative bin error is undefined there; it was reported as inf)."""
    p = _with_empty_bins(db.profile("epidermis", 436), empty)
    edges = np.concatenate([[0.0], p.theta_upper])
    for fmt in EXPORT_FORMATS:
        res = export_profile(p, fmt)
        dist, _ = read_export(res.text, fmt)
        got = dist.bin_fractions(edges)[list(empty)]
        assert res.errors["empty_bin_leak"] == pytest.approx(got.sum(), rel=1e-12, abs=1e-300)
        assert np.isfinite(res.errors["bin_error_pct"])
        if fmt in ("csv", "json"):
            assert np.all(got == 0.0)
        elif fmt == "mitsuba":
            assert got.sum() <= 2 * len(empty) * EXPORT_FORMATS["mitsuba"].cdf_tolerance
        else:
            assert 0 < got.sum() <= 2 * len(empty) / (res.size + 1)


def test_mcx_default_is_the_transports_model_and_matches_it_in_a_thin_slab(db):
    """The MCX export defaults to the library's model (linear-theta: the transport's
    ``measured``, every default table); sampled exactly as MCX reads it, it transmits what
    the transport's measured phase transmits through a thin slab, bin by bin within noise
    (paired runs), while a linear-mu export (the old default) is 15 % and 10 % low at 0-3
    and 3-6 deg."""
    from phasedb.phase.table import DEFAULT_METHOD, TABLE_METHODS
    from phasedb.validation.transport_check import mcx_against_measured

    p = db.profile("epidermis", 436)
    res = export_profile(p, "mcx")
    assert res.metadata["model"] == TABLE_METHODS[DEFAULT_METHOD].model == "linear-theta"
    mc = mcx_against_measured(db, 50_000, 3)
    a = mc["slabs"]["thin"]["transmittance_by_angle"]
    assert np.max(np.abs(a["mcx"]["z"])) < 4
    assert a["mcx-linear-mu"]["z"][0] < -4 and a["mcx-linear-mu"]["relative"][0] < -0.1
    # the forced mass raises a tau = 1 slab's reflectance, significantly
    r = mc["slabs"]["tau=1"]["R"]
    assert r["mcx_diff"] / r["mcx_diff_se"] > 4


def test_mcx_reading_as_a_table_is_mcxs_read_out():
    d = MCXInverseCDF(np.linspace(-0.2, 0.999, 50))
    t = d.table()
    q = np.linspace(0.0, 1.0, 2001)
    np.testing.assert_allclose(t.ppf(q), d.ppf(q), rtol=0, atol=2e-12)
    assert t.theta_max == np.pi and t.size == d.nphase - 1


def test_mcx_forced_mass_and_its_single_scattering_reflectance(db):
    """The metadata's forced mass: 1/(n + 1) beyond 62.5 deg, 1/(1 + cos 62.5 deg) of it
    backward (the least any vector keeping the profile's angles sends back), and the
    reflectance it adds to a matched tau = 1 slab by single scattering, against quadrature."""
    from scipy import integrate

    from phasedb.export.mcx import forced_mass

    p = db.profile("epidermis", 436)
    res = export_profile(p, "mcx", size=1000)
    fm = json.loads(res.text)["phasedb"]["forced_mass"]
    mu0 = np.cos(p.theta_max)
    assert fm["mass"] == pytest.approx(1 / 1001, rel=1e-12)
    assert fm["backward"] == pytest.approx(1 / 1001 / (1 + mu0), rel=1e-6)
    dens = 1 / 1001 / (1 + mu0)

    def integrand(mu):
        k = 1 + 1 / abs(mu)
        return dens * (1 - np.exp(-k)) / k

    want = integrate.quad(integrand, -1.0, 0.0, epsabs=1e-15)[0]
    assert fm["single_scattering_dR"] == pytest.approx(want, rel=1e-6)
    # any other v_1 below cos theta_max sends more back: a point mass straight back the most
    d, _ = read_export(res.text, "mcx")
    back = {}
    for v1 in (float(d.values[0]), 0.0, -1.0):
        v = d.values.astype(np.float64).copy()
        v[0] = v1
        back[v1] = forced_mass(MCXInverseCDF(v), p.theta_max)["single_scattering_dR"]
    assert back[float(d.values[0])] < back[0.0] < back[-1.0]


def test_a_new_export_target_is_one_entry(db, monkeypatch):
    """Adding a target touches its own module (here: this test) and the registry only:
    export_profile names no format, and a new ExportFormat works through it -- options
    refused unless declared, its own checks run, errors measured against its model,
    metadata from its own function, refusal of a size that misses its tolerance."""
    import ast
    import inspect

    import phasedb.export.formats as formats
    from phasedb.export.target import ExportFormat, check_model_option

    tree = ast.parse(inspect.getsource(formats))
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.FunctionDef, ast.ClassDef)) and n.body
                  and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    constants = {n.value for n in ast.walk(tree)
                 if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docstrings}
    assert not constants & set(formats.EXPORT_FORMATS), constants & set(formats.EXPORT_FORMATS)

    def write(profile, size, model="linear-theta"):
        method = "linear" if model == "linear-theta" else "linear-mu"
        t = LookupTable.from_profile(profile, method=method, size=size)
        return "\n".join(f"{float(q)!r} {float(th)!r}" for q, th in zip(t.q_nodes, t.theta_nodes))

    def read(text):
        q, theta = np.array([[float(x) for x in line.split()] for line in text.splitlines()]).T
        return LookupTable(theta, method="linear", theta_max=theta[-1], q_nodes=q), {}

    def metadata_of(profile, read_meta, model, options):
        return {"tissue": profile.tissue, "model": model.interpolation}

    toy = ExportFormat("toy", ".txt", 64, write, read, ("model",), "q and theta per line",
                       cdf_tolerance=1e-9, default_model="linear-theta",
                       check_options=check_model_option, metadata_of=metadata_of)
    monkeypatch.setattr(formats, "EXPORT_FORMATS", dict(formats.EXPORT_FORMATS, toy=toy))
    p = db.profile("epidermis", 436)
    res = export_profile(p, "toy", size=50)
    assert res.metadata == {"tissue": "epidermis", "model": "linear-theta", "size": 50}
    assert res.errors["cdf_error_sup"] < 1e-12 and res.errors["bin_error_pct"] < 1e-9
    assert export_profile(p, "toy").size == 64  # its default size
    # measured against its own model: the linear-mu encoding, judged against linear-theta
    # by a read-back linear in theta, misses the tolerance and is refused
    with pytest.raises(ParameterError, match="--size 50: the toy export .* strays"):
        export_profile(p, "toy", size=50, model="linear-mu")
    with pytest.raises(ParameterError, match="takes no option 'method'"):
        export_profile(p, "toy", method="linear")
    with pytest.raises(ParameterError, match="unknown model 'cubic'"):
        export_profile(p, "toy", model="cubic")
