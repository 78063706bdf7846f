"""Phantom sheets: the transport's tallies and differences, Mitsuba's tabphase orientation,
tiny renders against the transport's prediction, figures, the study and its command.

References: Mitsuba 3 ``src/phase/tabphase.cpp`` evaluates its table at
``cos theta = -dot(wo, mi.wi)`` (``mi.wi`` points back along the ray), so ``cos theta = 1``
is forward scattering, the order phasedb's exporter writes; ``hg`` with ``g > 0`` is
forward in the same sense.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phasedb.cli import main
from phasedb.foundation.errors import ParameterError
from phasedb.foundation.jsonable import to_jsonable
from phasedb.export.formats import export_profile
from phasedb.validation.phantom import render as rmod
from phasedb.validation.phantom.figures import block_mean, display, exposure, plot_renders
from phasedb.validation.phantom.sheets import (
    CASES,
    METHODS,
    MU_A_PER_UNIT,
    MU_S_PER_UNIT,
    check_separations,
    optical_thickness,
    sheet_phases,
    sheet_seed,
    thickness_for,
)
from phasedb.validation.phantom.study import phantom_markdown, run_phantom
from phasedb.validation.phantom.tallies import paired_difference, sheet_sample, transport_sheet


@pytest.fixture(scope="module")
def epi436(db):
    return sheet_phases(db, "epidermis", 436.0)


@pytest.fixture(scope="module")
def sc436(db):
    return sheet_phases(db, "stratum_corneum", 436.0)


# -- sheets ------------------------------------------------------------------------------------
def test_phases_are_the_fit_and_the_literature(db, sc436):
    from phasedb.phase.fit import fit_hg

    assert sc436.g_lit == 0.900
    assert sc436.g_fit == pytest.approx(fit_hg(db.profile("stratum_corneum", 436), "rms").g, abs=0)
    assert sc436.g("measured") is None and sc436.g("hg-lit") == 0.900
    assert {(t, w) for t, w in CASES} == {("stratum_corneum", 436.0), ("stratum_corneum", 546.0),
                                          ("epidermis", 436.0), ("epidermis", 546.0)}
    with pytest.raises(ParameterError, match="literature g"):
        sheet_phases(db, "epidermis", 500.0)


def test_thickness_and_optical_thickness_are_inverse():
    for d in (0.2, 0.9, 1.2, 1.8, np.nextafter(0, 1)):
        assert thickness_for(optical_thickness(d)) == pytest.approx(d, rel=1e-15)
    assert optical_thickness(1.0) == MU_S_PER_UNIT + MU_A_PER_UNIT


@pytest.mark.parametrize("bad", [[], [0.0], [-1.0], [float("nan")], [float("inf")], [True], ["1"]])
def test_bad_separations_are_one_line_errors(bad):
    with pytest.raises(ParameterError, match="separations"):
        check_separations(bad)


def test_seeds_are_reproducible_and_distinct():
    a = sheet_seed(1, "render", "epidermis", 436.0, 0.2, "back", 0)
    assert a == sheet_seed(1, "render", "epidermis", 436.0, 0.2, "back", 0)
    others = {sheet_seed(1, "render", "epidermis", 436.0, 0.2, "back", 1),
              sheet_seed(2, "render", "epidermis", 436.0, 0.2, "back", 0),
              sheet_seed(1, "render", "epidermis", 436.0, 0.9, "back", 0),
              # keys longer than 8 characters are not truncated
              sheet_seed(1, "render", "epidermis", 436.0, 0.2, "back", 0, "x" * 20),
              sheet_seed(1, "render", "epidermis", 436.0, 0.2, "back", 0, "x" * 21)}
    assert a not in others and len(others) == 5
    assert 0 <= a < 2**32


def test_sheet_sample_has_the_stated_coefficients(sc436):
    for m in METHODS:
        s = sheet_sample(sc436, m, 0.9)
        (lay,) = s.layers
        assert (lay.thickness_mm, lay.mu_s_per_mm, lay.mu_a_per_mm) == (0.9, MU_S_PER_UNIT, MU_A_PER_UNIT)
        assert s.n_above == s.n_below == lay.n
    assert sheet_sample(sc436, "hg-lit", 0.9).layers[0].phase == "hg:0.9"
    assert sheet_sample(sc436, "measured", 0.9).layers[0].tissue == "stratum_corneum"
    with pytest.raises(ParameterError, match="method"):
        sheet_sample(sc436, "hg", 0.9)


# -- tallies -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def epi_sheet(db, epi436):
    return transport_sheet(epi436, 1.8, photons=20_000, seed=3, db=db, threads=1)


def test_paired_difference_is_the_difference_of_the_estimates(epi_sheet):
    a, b = epi_sheet.results["measured"], epi_sheet.results["hg-fit"]
    d, se = paired_difference(a, b, "total_t")
    va, sa = a.estimate("total_t")
    vb, sb = b.estimate("total_t")
    assert d[0] == pytest.approx(va[0, 0] - vb[0, 0], abs=1e-14)
    assert 0 < se[0] < np.inf
    # A run against itself differs by nothing, with no spread.
    z, zse = paired_difference(a, a, "total_t")
    assert z[0] == 0 and zse[0] == 0
    # The sheet's hg-fit run used the same g as the study states.
    assert a.layers[0][0]["phase"] == "measured"
    assert b.layers[0][0]["g"] == pytest.approx(epi_sheet.phases.g_fit, abs=0)


def test_paired_difference_refuses_unpaired_runs(db, epi436, epi_sheet):
    other = transport_sheet(epi436, 1.8, photons=20_000, seed=4, db=db, threads=1)
    with pytest.raises(ParameterError, match="same seed"):
        paired_difference(epi_sheet.results["measured"], other.results["measured"], "total_t")


def test_measured_epidermis_transmits_more_than_hg(epi_sheet):
    # No light beyond 62.5 deg in the measured profile: less turns back, more gets through.
    for other in ("hg-fit", "hg-lit"):
        dT, se, z = epi_sheet.difference(other, "transmittance")
        dR, _, zR = epi_sheet.difference(other, "diffuse_reflectance")
        assert z > 3 and zR < -3, (other, z, zR)
    d = epi_sheet.to_dict()
    assert d["differences"]["hg-fit"]["transmittance"]["significant"]
    t = d["methods"]["measured"]["transmittance_by_angle"]
    assert len(t["per_sr"]) == len(t["edges_deg"]) - 1 == 30
    assert np.all(np.asarray(t["per_sr"]) >= 0)


def test_truncated_hg_control_separates_shape_from_missing_tail(epi_sheet):
    """The sheet is also traced with HG-fit truncated at 62.5 deg and renormalised (the
    fit's own model): nothing goes beyond the measured range there either, so most of the
    measured profile's deficit in diffuse reflectance against HG-fit is the tail (the
    truncated HG reflects much less than HG-fit), and the control's own difference against
    HG-fit is significant."""
    assert set(epi_sheet.results) == set(METHODS) and "hg-fit-truncated" in METHODS
    lay = epi_sheet.results["hg-fit-truncated"].layers[0][0]
    assert lay["phase"] == "hg-fit-truncated" and lay["theta_max_deg"] == 62.5
    assert lay["g"] == pytest.approx(epi_sheet.phases.g_fit, abs=0)
    full, _, z_full = epi_sheet.difference("hg-fit", "diffuse_reflectance")
    shape, _, _ = epi_sheet.difference("hg-fit-truncated", "diffuse_reflectance")
    assert z_full < -3 and abs(shape) < 0.5 * abs(full)
    d = epi_sheet.to_dict()
    assert set(d["differences"]) == set(METHODS[1:])


# -- Mitsuba ------------------------------------------------------------------------------------
def _mitsuba():
    mi = pytest.importorskip("mitsuba")
    return mi


def test_tabphase_orientation_matches_hg_in_mitsuba(db):
    mi = _mitsuba()
    import drjit as dr

    mi.set_variant("scalar_rgb")
    prof = db.profile("stratum_corneum", 436)
    text = export_profile(prof, "mitsuba").text
    values = np.array([float(v) for v in text.split(",")])
    reversed_text = ", ".join(f"{v:.9g}" for v in values[::-1])
    ctx = mi.PhaseFunctionContext()
    mei = mi.MediumInteraction3f()
    mei.wi = mi.Vector3f(0.0, 0.0, -1.0)  # the ray travels along +z
    mei.sh_frame = mi.Frame3f(mei.wi)
    n = 4000
    u = (np.arange(n) + 0.5) / n

    def mean_forward_cosine(plugin):
        pf = mi.load_dict(plugin)
        # cosine between the outgoing direction and the ray's direction of travel (-wi)
        return np.mean([-dr.dot(pf.sample(ctx, mei, 0.5, mi.Point2f(float(x), 0.3), True)[0], mei.wi)
                        for x in u])

    assert mean_forward_cosine({"type": "hg", "g": 0.9}) == pytest.approx(0.9, abs=0.01)
    assert mean_forward_cosine({"type": "tabphase", "values": text}) == pytest.approx(prof.mean_cosine, abs=2e-3)
    # The same values in the other order scatter backwards: the order is what is tested.
    assert mean_forward_cosine({"type": "tabphase", "values": reversed_text}) == pytest.approx(
        -prof.mean_cosine, abs=2e-3)
    # Density: forward (wo along the ray) high, beyond 62.5 deg nothing.
    pf = mi.load_dict({"type": "tabphase", "values": text})
    fwd = pf.eval_pdf(ctx, mei, mi.Vector3f(0, 0, 1))[1]
    back = pf.eval_pdf(ctx, mei, mi.Vector3f(0, 0, -1))[1]
    assert fwd > 1.0 and back == 0.0
    assert values[-1] > 0 and values[0] == 0  # the exporter writes forward last


@pytest.fixture(scope="module")
def tiny_renders(epi436):
    _mitsuba()
    out = {}
    for view in ("back", "front"):
        seeds = [sheet_seed(5, "test", view, p) for p in range(2)]
        out[view] = {m: rmod.render_sheet(rmod.phase_plugin(epi436, m), 1.8, view, resolution=16,
                                          spp=32, seeds=seeds, variant="scalar_rgb")
                     for m in ("measured", "hg-fit")}
    return out


def test_tiny_render_is_finite_and_differs_as_the_transport_predicts(tiny_renders, epi_sheet):
    for view, tally in (("back", "transmittance"), ("front", "diffuse_reflectance")):
        r = tiny_renders[view]
        for m in r:
            img = r[m].image
            assert img.shape == (16, 16) and np.all(np.isfinite(img)) and np.all(img >= 0)
            assert img.max() > 0
        d, se = rmod.mean_difference(r["measured"], r["hg-fit"])
        t_d, _, t_z = epi_sheet.difference("hg-fit", tally)
        assert abs(t_z) > 3
        # back-lit: more light through the measured sheet; front-lit: less scattered back
        assert np.sign(d) == np.sign(t_d) and abs(d) > 3 * se, (view, d, se, t_d)


def test_mitsuba_radiance_agrees_with_the_transport(db, epi436):
    from phasedb.validation.phantom.crosscheck import radiance_check

    _mitsuba()
    checks = radiance_check(epi436, thickness=0.9, photons=200_000, resolution=4, spp=128, passes=8,
                            methods=("measured", "hg-fit"), sides=("transmitted", "reflected"),
                            seed=2, db=db, variant="scalar_rgb", threads=1)
    assert [(c.method, c.side) for c in checks] == [("measured", "transmitted"), ("measured", "reflected"),
                                                    ("hg-fit", "transmitted"), ("hg-fit", "reflected")]
    for c in checks:
        assert np.isfinite(c.mitsuba) and c.mitsuba > 0 and c.transport > 0 and c.alpha_deg == 30.0
        assert abs(c.z) < 4, c.to_dict()
    # The check can tell the phase functions apart: measured and HG differ by far more.
    m, h = checks[0], checks[2]
    assert abs(m.mitsuba - h.transport) > 10 * np.hypot(m.mitsuba_se, h.transport_se)


def test_renders_are_deterministic_and_variants_agree(epi436):
    _mitsuba()
    plugin = rmod.phase_plugin(epi436, "measured")
    a = rmod.render_sheet(plugin, 0.9, "back", resolution=12, spp=8, seeds=(7, 8), variant="scalar_rgb")
    b = rmod.render_sheet(plugin, 0.9, "back", resolution=12, spp=8, seeds=(7, 8), variant="scalar_rgb")
    np.testing.assert_array_equal(a.passes, b.passes)
    c = rmod.render_sheet(plugin, 0.9, "back", resolution=12, spp=8, seeds=(9, 10), variant="scalar_rgb")
    assert not np.array_equal(a.passes, c.passes)
    try:
        variant = rmod.select_variant("llvm_ad_mono")
    except rmod.RenderUnavailable:
        pytest.skip("no LLVM for Mitsuba's llvm variants here")
    lv = rmod.render_sheet(plugin, 0.9, "back", resolution=12, spp=8, seeds=(7, 8), variant=variant)
    (ma, sa), (ml, sl) = a.mean(), lv.mean()
    assert abs(ma - ml) < 4 * np.hypot(sa, sl)


def test_render_arguments_are_checked(epi436):
    _mitsuba()
    plugin = rmod.phase_plugin(epi436, "hg-fit")
    assert plugin == {"type": "hg", "g": epi436.g_fit}
    for kw in ({"resolution": 0}, {"spp": 1.5}, {"resolution": True}):
        with pytest.raises(ParameterError):
            rmod.render_sheet(plugin, 0.9, "back", seeds=(1,), variant="scalar_rgb", **kw)
    with pytest.raises(ParameterError, match="thickness"):
        rmod.render_sheet(plugin, float("nan"), "back", seeds=(1,), variant="scalar_rgb")
    with pytest.raises(ParameterError, match="view"):
        rmod.render_sheet(plugin, 0.9, "side", seeds=(1,), variant="scalar_rgb")


def test_one_pass_has_no_standard_error(tiny_renders):
    one = rmod.RenderedSheet(tiny_renders["back"]["measured"].passes[:1], "scalar_rgb")
    assert np.all(np.isnan(one.pixel_se))


def test_without_mitsuba_the_renders_are_refused_or_skipped(db, monkeypatch):
    monkeypatch.setitem(sys.modules, "mitsuba", None)  # import mitsuba now raises ImportError
    assert not rmod.mitsuba_available()
    with pytest.raises(rmod.RenderUnavailable, match="pip install"):
        rmod.select_variant()
    kw = dict(photons=500, separations=(0.2,), optical_thicknesses=(1.0,), cases=CASES[:1], threads=1)
    with pytest.raises(rmod.RenderUnavailable):
        run_phantom(db, render=True, **kw)
    study = run_phantom(db, render=None, **kw)
    assert study.renders == [] and "pip install" in study.render_note
    text = phantom_markdown(study, lambda fig, name, caption: f"[{name}]")
    assert "phasedb phantom --out DIR" in text and "### Closing note" in text


# -- figures -----------------------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(st.integers(1, 4), st.integers(1, 6), st.integers(1, 6))
def test_block_mean_keeps_the_mean(block, h, w):
    rng = np.random.default_rng(h * 7 + w)
    a = rng.random((h * block, w * block))
    b = block_mean(a, block)
    assert b.shape == (h, w)
    assert b.mean() == pytest.approx(a.mean(), rel=1e-12)


def test_display_is_monotone_and_bounded():
    x = np.array([-1.0, 0.0, 1e-4, 0.0031308, 0.1, 0.5, 1.0, 2.0, np.inf])
    y = display(x, 1.0)
    assert y[0] == 0 and y[-1] == pytest.approx(1.0, abs=1e-15) and np.all(np.diff(y) >= 0)
    assert np.all((y >= 0) & (y <= 1))
    assert display(0.5, 0.5) == pytest.approx(1.0)
    assert exposure([np.zeros((2, 2))]) == 1.0  # an all-black set still gets a white level
    assert exposure([np.full((2, 2), 3.0), np.zeros((2, 2))]) == 3.0


def test_plot_renders_shares_one_exposure_per_row():
    rng = np.random.default_rng(0)
    imgs = {m: rng.random((8, 8)) * (1 + k) for k, m in enumerate(METHODS)}
    fig, axes = plot_renders([(0.2, imgs), (1.8, imgs)], block=2)
    k = len(METHODS)
    assert axes.shape == (2, 2 * k - 1)
    assert axes[0, k].images[0].get_array().shape == (4, 4)
    lims = axes[0, k].images[0].get_clim()
    assert lims[0] == -lims[1] and lims[1] > 0  # symmetric colour scale around zero
    white = exposure(list(imgs.values()))
    for c, m in enumerate(METHODS):  # the renders of a row at the same white level
        np.testing.assert_array_equal(axes[1, c].images[0].get_array(), display(imgs[m], white))


# -- study and command ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_study(db):
    return run_phantom(db, photons=2000, render=False, separations=(0.2, 1.8),
                       optical_thicknesses=(0.1, 10.0), cases=CASES[::3], threads=1)


def test_markdown_is_built_from_the_numbers(small_study):
    names = []
    text = phantom_markdown(small_study, lambda fig, name, caption: names.append(name) or f"[{name}]\n")
    d = small_study.to_dict()
    sh = d["cases"][0]["sheets"][0]
    z = sh["differences"]["hg-fit"]["transmittance"]["z"]
    dT = sh["differences"]["hg-fit"]["transmittance"]["difference"]
    assert f"{dT:+.4f} ({z:+.1f})" in text
    v, se = sh["methods"]["measured"]["diffuse_reflectance"], sh["methods"]["measured"]["diffuse_reflectance_se"]
    assert f"{v:.4f} ± {se:.4f}" in text
    assert "switched off" in text and "phantom_sweep" in names
    assert sum(n.startswith("phantom_angle_") for n in names) == 2
    n_sig = sum(abs(s["differences"]["hg-fit"][k]["z"]) >= 3 for c in d["cases"] for s in c["sheets"]
                for k in ("transmittance", "diffuse_reflectance"))
    assert f"Against HG with the RMS-fitted g, {n_sig} of 8 (sheet, tally)" in text
    # the control's decomposition, from the same numbers
    assert "HG-fit-trunc" in text and "the tail accounts for" in text
    num = den = 0.0
    for c in d["cases"]:
        for s in c["sheets"]:
            full = s["differences"]["hg-fit"]["diffuse_reflectance"]["difference"]
            shape = s["differences"]["hg-fit-truncated"]["diffuse_reflectance"]["difference"]
            num, den = num + abs(full - shape), den + abs(full)
    assert f"the tail accounts for {num / den:.0%} of the size of the diffuse-reflectance" in text


def test_study_is_reproducible(db, small_study):
    again = run_phantom(db, photons=2000, render=False, separations=(0.2, 1.8),
                        optical_thicknesses=(0.1, 10.0), cases=CASES[::3], threads=1)
    assert json.dumps(to_jsonable(again.to_dict()["cases"])) == \
        json.dumps(to_jsonable(small_study.to_dict()["cases"]))


def test_phantom_command_writes_its_files(tmp_path, capsys):
    out = tmp_path / "ph"
    assert main(["phantom", "--out", str(out), "--photons", "500", "--no-render", "--threads", "1",
                 "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["photons"] == 500 and len(obj["cases"]) == 4
    assert [s["thickness"] for s in obj["cases"][0]["sheets"]] == [0.2, 0.9, 1.2, 1.8]
    assert len(obj["cases"][0]["sweep"]) == 9
    assert (out / "index.md").read_text().startswith("# phasedb phantom sheets")
    assert json.loads((out / "phantom.json").read_text())["seed"] == obj["seed"]
    for f in obj["figures"]:
        assert (out / f["file"]).stat().st_size > 1000


@pytest.mark.parametrize("argv,word", [
    (["--seed", "-1"], "seed"),
    (["--photons", "0"], "--photons"),
    (["--photons", "50"], "photons"),
])
def test_phantom_command_bad_values_exit_2(tmp_path, capsys, argv, word):
    assert main(["phantom", "--out", str(tmp_path / "x"), "--no-render", *argv]) == 2
    err = capsys.readouterr().err
    assert word in err and len(err.strip().splitlines()) == 1


def test_phantom_command_render_without_mitsuba_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "mitsuba", None)
    assert main(["phantom", "--out", str(tmp_path / "x"), "--photons", "500", "--render"]) == 2
    assert "pip install" in capsys.readouterr().err


def test_databases_without_the_published_cases(db):
    from phasedb.validation.phantom.sheets import available_cases

    class OnlyEpidermis302:
        tissues = ("epidermis",)

        def wavelengths(self, tissue):
            return np.array([302.0])

    assert available_cases(db) == CASES
    study = run_phantom(OnlyEpidermis302(), photons=500, render=False)
    assert study.cases == [] and study.missing == list(CASES)
    text = phantom_markdown(study, lambda *a: "")
    assert text.startswith("## Phantom sheets") and "holds none of them" in text

    class NoSC546(OnlyEpidermis302):
        tissues = ("stratum_corneum", "epidermis")

        def wavelengths(self, tissue):
            return np.array([436.0, 546.0]) if tissue == "epidermis" else np.array([436.0])

    assert available_cases(NoSC546()) == (("stratum_corneum", 436.0), ("epidermis", 436.0),
                                          ("epidermis", 546.0))


def test_no_render_advice_fits_the_installation(db, monkeypatch):
    """Without renders the advice names `phasedb phantom`, never a flag `report` lacks, and the
    [mitsuba] extra only when Mitsuba is missing; the closing note does not repeat the table."""
    import phasedb.validation.phantom.study as smod

    kw = dict(photons=500, separations=(0.2, 0.9), optical_thicknesses=(1.0,), cases=CASES[:1],
              threads=1)
    study = run_phantom(db, render=False, **kw)
    for installed in (True, False):
        monkeypatch.setattr(smod, "mitsuba_available", lambda: installed)
        text = phantom_markdown(study, lambda fig, name, caption: f"[{name}]")
        advice = text.split("No images in this run: ", 1)[1].split("\n", 1)[0]
        assert "--no-render" not in advice.replace("`phasedb phantom --no-render`", "")
        assert "phasedb phantom --out DIR" in advice
        assert ("pip install 'phasedb[mitsuba]'" in advice) is (not installed), advice
        closing = text.split("### Closing note", 1)[1]
        assert "z = " not in closing and "\n- " not in closing, closing
    monkeypatch.setitem(sys.modules, "mitsuba", None)
    with pytest.raises(rmod.RenderUnavailable) as err:
        rmod.select_variant()
    assert "--no-render" not in str(err.value)


@pytest.mark.parametrize("thickness, alpha_deg", [(0.1, 30.0), (1e-9, 30.0), (0.9, 1e-6),
                                                  (2.0, 85.0)])
def test_single_scattering_radiance_is_its_integral(thickness, alpha_deg):
    """The closed form equals the integral over depth it solves (adaptive quadrature), also
    where tau (1/mu - 1) is tiny (near-normal exit, thin slab) and the exponentials cancel."""
    from scipy import integrate

    from phasedb.validation.phantom.sheets import MU_A_PER_UNIT, MU_S_PER_UNIT

    p, mu, st_ = 0.3, np.cos(np.radians(alpha_deg)), MU_S_PER_UNIT + MU_A_PER_UNIT
    f = lambda z: np.exp(-st_ * z - st_ * (thickness - z) / mu)  # noqa: E731
    want = MU_S_PER_UNIT * p / mu * integrate.quad(f, 0.0, thickness, epsabs=0, epsrel=1e-13)[0]
    got = rmod.single_scattering_radiance(p, thickness, alpha_deg)
    assert got == pytest.approx(want, rel=1e-9)
    for bad in (0.0, 90.0, float("nan")):
        with pytest.raises(ParameterError, match="alpha_deg"):
            rmod.single_scattering_radiance(p, thickness, bad)
