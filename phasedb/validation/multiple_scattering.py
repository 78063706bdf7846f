"""The report's section "What the measurements hold of multiple scattering".

Every measured profile is the light a thin sample transmits; :mod:`phasedb.deconvolve`
recovers the single-scattering profile behind it under an assumed optical thickness, which
the data do not record. This section, on whatever database the report is given:

- the single-scattering mean cosine of every measured profile (up to
  :data:`MAX_PROFILES`) against an assumed optical thickness 0.25 to 2 (the unscattered beam
  left out, which every profile allows), and for each the least optical thickness at which
  a profile *with* the beam in its first bin is possible at all (the energy bound);
- a figure of the deconvolved against the measured bin fractions at optical thickness 1;
- the two-layer skin stack of the transport check, its reflectance and transmittance with
  the measured profiles against the deconvolved ones (tail model included);
- a small validation on known truths (the thorough one is scripts/validate_deconvolve.py).

Photon counts are small so that the section runs in seconds; the numbers carry their
standard errors. A quick run deconvolves only the two-layer stack's two profiles and leaves
the validation out, and says so.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["section_multiple_scattering", "ASSUMED_TAUS", "FIGURE_TAU", "MAX_PROFILES"]

#: Assumed optical thicknesses of the mean-cosine curves.
ASSUMED_TAUS = (0.25, 0.5, 1.0, 2.0)
#: Optical thickness of the figure and of the two-layer comparison.
FIGURE_TAU = 1.0
#: Profiles deconvolved at most (the first ones in the database's order).
MAX_PROFILES = 12
#: Sizes of the section, full report and --quick: photons per trace of the mean-cosine
#: curves and the figure, of the small validation, of its simulated measurements, and how
#: many of VALIDATION's cases it runs.
SIZES = {
    False: {"photons": 10_000, "validation_photons": 20_000,
            "measurement_photons": 200_000, "validation_cases": 3},
    True: {"photons": 2_000, "validation_photons": 5_000,
           "measurement_photons": 50_000, "validation_cases": 0},
}
#: Photons of each two-layer transport run (full report; a quick one uses a fifth).
TWO_LAYER_PHOTONS = 100_000
#: The section's small validation: (truth, optical thickness, unscattered beam).
VALIDATION = (("hg-0.9", 1.0, "include"), ("two-term-hg", 1.0, "include"),
              ("two-term-hg", 1.0, "exclude"))
#: Iterations at most per inversion (per smoothing weight tried) of the curves.
CURVE_ITERATIONS = 10


def _profiles(db, quick: bool = False):
    """The profiles the section deconvolves, and how many the database has: the first
    :data:`MAX_PROFILES`, or in a quick run the two-layer stack's two (each inversion
    searches its smoothing weight: most of the section's time), else the first two."""
    from .transport_check import TWO_LAYER

    cases = [(t, float(w)) for t in db.tissues for w in db.wavelengths(t)]
    if not quick:
        return cases[:MAX_PROFILES], len(cases)
    top, bottom, wl = TWO_LAYER
    stack = [c for c in cases if c in ((top, float(wl)), (bottom, float(wl)))]
    return (stack if len(stack) == 2 else cases[:2]), len(cases)


def _deconvolve(prof, tau, seed, photons, **kw):
    from ..deconvolve import deconvolve
    from ..foundation.errors import ParameterError

    try:  # small traces: one thread spends less on starting threads than a second gains
        return deconvolve(prof, tau, unscattered="exclude", photons=photons, seed=seed,
                          replicates=1, perturbations=0, sensitivity=False, check=False,
                          max_iterations=CURVE_ITERATIONS, threads=1, **kw), None
    except ParameterError as exc:  # not reproducible there, or not a transmission profile
        return None, str(exc)


def _curves(db, cases, seed, photons):
    from ..deconvolve.forward import GoniometerSlab
    from ..deconvolve.invert import least_optical_thickness, mean_cosine_measured_range

    rows, results = [], {}
    for tissue, wl in cases:
        prof = db.profile(tissue, wl)
        edges = np.concatenate([[0.0], prof.theta_upper_deg])
        row = {"tissue": tissue, "wavelength_nm": wl,
               "measured": mean_cosine_measured_range(edges, prof.bin_fractions()),
               "first_bin": float(prof.bin_fractions()[0]),
               "min_tau_beam_included": least_optical_thickness(float(prof.bin_fractions()[0]),
                                                         GoniometerSlab(1.0)),
               "single": {}, "single_with_tail": {}, "tail_fraction": {}, "refused": {}}
        # The figure's thickness first, its smoothing weight chosen by the discrepancy
        # principle; the other thicknesses start from its answer with that weight (one
        # inversion each instead of a search: the section's time).
        first, why = _deconvolve(prof, FIGURE_TAU, seed, photons)
        weight = first.settings["smoothing_used"] if first is not None else None
        for tau in ASSUMED_TAUS:
            if tau == FIGURE_TAU:
                r = first
            elif first is None:
                r, why = _deconvolve(prof, tau, seed, photons)
            else:
                r, why = _deconvolve(prof, tau, seed, photons, initial=first.fraction,
                                     smoothing=weight)
            if r is None:
                row["refused"][tau] = why
                continue
            row["single"][tau] = r.mean_cosine_measured_range
            row["single_with_tail"][tau] = r.mean_cosine
            row["tail_fraction"][tau] = r.tail.fraction
            results[(tissue, wl, tau)] = r
        r = results.get((tissue, wl, FIGURE_TAU))
        if r is not None:
            row.update(_smoothness(r, prof, seed))
        rows.append(row)
    return rows, results


def _smoothness(r, prof, seed) -> dict:
    """How smooth the figure's deconvolved profile is: the weight the discrepancy principle
    chose, the largest log-density curvature against the measured profile's, and the bound
    1/s on their ratio (s the single-scattered share of the light in range)."""
    from ..deconvolve.forward import single_scattered_share
    from ..deconvolve.invert import log_density_curvature

    share = single_scattered_share(r.slab, r.edges_deg, r.fraction, r.tail, seed=seed + 77,
                                   threads=1)
    curv = float(np.max(np.abs(log_density_curvature(r.edges_deg, r.fraction))))
    curv_m = float(np.max(np.abs(log_density_curvature(r.edges_deg, prof.bin_fractions()))))
    at = int(np.argmax(np.abs(log_density_curvature(r.edges_deg, r.fraction))))
    return {"smoothing": r.settings["smoothing_used"], "curvature": curv,
            "curvature_measured": curv_m, "single_share": share,
            "curvature_at_deg": float(0.5 * (r.edges_deg[at + 1] + r.edges_deg[at + 2])),
            "edges_last_deg": float(r.edges_deg[-1])}


def _figure(ctx, cases, results):
    return ctx.figure(
        lambda: _draw(cases, results), "deconvolved_fractions",
        f"measured bin fractions (dashed) and the single-scattering fractions deconvolved at "
        f"an assumed optical thickness {FIGURE_TAU:g} (solid; matched slab, albedo 1, beam "
        "left out, smoothing weight by the discrepancy principle), per tissue and wavelength")


def _draw(cases, results):
    import matplotlib.pyplot as plt

    tissues = list(dict.fromkeys(t for t, _ in cases))
    fig, axes = plt.subplots(1, len(tissues), figsize=(5.2 * len(tissues), 3.8), squeeze=False)
    for ax, tissue in zip(axes[0], tissues):
        wls = [w for t, w in cases if t == tissue]
        colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(wls)))
        for w, c in zip(wls, colours):
            r = results.get((tissue, w, FIGURE_TAU))
            if r is None:
                continue
            centres = 0.5 * (r.edges_deg[1:] + r.edges_deg[:-1])
            ax.plot(centres, 100 * r.measured.bin_fractions(), "--", color=c, lw=1)
            ax.plot(centres, 100 * r.fraction, "-", color=c, lw=1.4, label=f"{w:g} nm")
        ax.set_yscale("log")
        ax.set_xlabel("polar angle (deg)")
        ax.set_ylabel("bin fraction (%)")
        ax.set_title(f"{tissue.replace('_', ' ')}: measured (dashed), single scattering (solid)",
                     fontsize=9)
        ax.legend(fontsize=7, title="wavelength", title_fontsize=7)
    fig.tight_layout()
    return fig


def _two_layer(db, results, photons, seed):
    """R and T of the two-layer stack with measured against deconvolved profiles."""
    from ..deconvolve.forward import phase_table
    from ..transport import Layer, Sample, run
    from .transport_check import TWO_LAYER

    top, bottom, wl = TWO_LAYER
    r_top, r_bottom = results.get((top, wl, FIGURE_TAU)), results.get((bottom, wl, FIGURE_TAU))
    if r_top is None or r_bottom is None:
        return None

    def stack(p_top, p_bottom):
        kw = lambda p, t: dict(phase=p, tissue=t, wavelength_nm=wl)  # noqa: E731
        return Sample([Layer(0.02, 1.5, 0.5, 100.0, **kw(p_top, top)),
                       Layer(0.1, 1.34, 0.3, 30.0, **kw(p_bottom, bottom))])

    m = run(stack("measured", "measured"), photons=photons, seed=seed, db=db).to_dict()
    d = run(stack(phase_table(r_top.edges_deg, r_top.fraction, r_top.tail),
                  phase_table(r_bottom.edges_deg, r_bottom.fraction, r_bottom.tail)),
            photons=photons, seed=seed + 1, db=db).to_dict()
    out = {"photons": photons}
    for key in ("diffuse_reflectance", "transmittance"):
        diff = d[key] - m[key]
        se = math.hypot(d[f"{key}_se"], m[f"{key}_se"])
        out[key] = {"measured": m[key], "deconvolved": d[key], "difference": diff,
                    "relative_pct": 100 * diff / m[key] if m[key] else math.nan,
                    "diff_se": diff / se if se > 0 else math.nan}
    out["tail_fraction"] = {top: r_top.tail.fraction, bottom: r_bottom.tail.fraction}
    return out


def section_multiple_scattering(ctx) -> str:
    """The report section; every sentence from this run's numbers."""
    from ..deconvolve.truths import markdown_rows, summary
    from .markdown import md_table

    size = SIZES[bool(ctx.quick)]
    cases, n_all = _profiles(ctx.db, ctx.quick)
    rows, results = _curves(ctx.db, cases, ctx.seed, size["photons"])
    two = _two_layer(ctx.db, results, TWO_LAYER_PHOTONS // (5 if ctx.quick else 1), ctx.seed)
    from ..deconvolve.truths import validate_case

    cache = {}
    vrows = [validate_case(truth, tau, unscattered=mode, photons=size["validation_photons"],
                           measurement_photons=size["measurement_photons"], replicates=2,
                           perturbations=2, seed=ctx.seed, cache=cache, threads=1)
             for truth, tau, mode in VALIDATION[:size["validation_cases"]]]
    vs = summary(vrows)
    ctx.results["multiple_scattering"] = {"curves": rows, "two_layer": two,
                                          "validation": vrows, "validation_summary": vs}
    text = ["## What the measurements hold of multiple scattering\n"]
    which = (f"all {n_all} measured profiles" if n_all == len(cases)
             else f"{len(cases)} of the {n_all} measured profiles (" + (
                 "a quick run deconvolves only the two-layer stack's two; the full report "
                 f"deconvolves up to {MAX_PROFILES}" if ctx.quick else
                 f"the first {len(cases)}") + ")")
    text.append(
        "Each profile is the light a thin sample transmitted, single and multiple scattering "
        "together; `phasedb deconvolve` recovers the single-scattering profile whose slab "
        "transmits it (docs/method.md, \"Single-scattering profiles from thin-sample "
        "goniometry\"). The optical thickness of the measured samples is not in the data, so "
        f"the answer is a family in it: for {which}, the single-scattering mean cosine over "
        f"the measured range at an assumed optical thickness of "
        f"{', '.join(f'{t:g}' for t in ASSUMED_TAUS)} (matched slab, albedo 1, the unscattered "
        f"beam left out, {size['photons']} photons per trace, one seed):\n")
    head = (["profile", "measured"] + [f"tau {t:g}" for t in ASSUMED_TAUS]
            + [f"with tail, tau {FIGURE_TAU:g}", "least tau, beam included"])
    body = []
    for r in rows:
        cells = [f"{r['tissue'].replace('_', ' ')} {r['wavelength_nm']:g} nm",
                 f"{r['measured']:.4f}"]
        cells += [f"{r['single'][t]:.4f}" if t in r["single"] else "refused" for t in ASSUMED_TAUS]
        cells.append(f"{r['single_with_tail'][FIGURE_TAU]:.4f}"
                     if FIGURE_TAU in r["single_with_tail"] else "n/a")
        cells.append(f"{r['min_tau_beam_included']:.2f}")
        body.append(cells)
    text.append(md_table(head, body))
    rises = [r for r in rows if len(r["single"]) == len(ASSUMED_TAUS)
             and all(np.diff([r["single"][t] for t in ASSUMED_TAUS]) > 0)]
    gains = [r["single"][FIGURE_TAU] - r["measured"] for r in rows if FIGURE_TAU in r["single"]]
    refused = sum(len(r["refused"]) for r in rows)
    taus_min = [r["min_tau_beam_included"] for r in rows]
    if gains:
        text.append(
            f"\nAt an assumed optical thickness {FIGURE_TAU:g} the single-scattering mean cosine "
            f"exceeds the measured one by {min(gains):.3f} to {max(gains):.3f}; it rises with "
            f"the assumed thickness for {len(rises)} of {len(rows)} profiles"
            + (f", and {refused} inversions were refused as not reproducible" if refused else "")
            + ". The measured profiles, used as phase functions, are therefore wider than the "
            "single scattering behind them by an amount set by a thickness nobody recorded.")
    text.append(
        f" Counting the unscattered beam in the first bin (what a goniometer sees) bounds the "
        f"thickness from below: the beam alone puts exp(-tau) of the light into that bin, so "
        f"the measured first bins ({100 * min(r['first_bin'] for r in rows):.1f} to "
        f"{100 * max(r['first_bin'] for r in rows):.1f} %) need tau of at least "
        f"{min(taus_min):.2f} to {max(taus_min):.2f}; below that `phasedb deconvolve` with "
        "the beam included refuses the measurement in one line.\n")
    smooth = [r for r in rows if "smoothing" in r]
    if smooth:
        ratios = [r["curvature"] / r["curvature_measured"] for r in smooth]
        bounds = [1.0 / r["single_share"] for r in smooth]
        weights = sorted({r["smoothing"] for r in smooth})
        within = sum(q <= b for q, b in zip(ratios, bounds))
        text.append(
            f"The inversion is regularised by smoothing the log of its correction to the "
            "measurement (second differences over the bin centres, docs/method.md section "
            "14.3), with the weight chosen by the discrepancy principle: the largest whose fit "
            "still meets the measurement with chi-square at most its degrees of freedom plus "
            "one standard deviation (the true phase function's own fit stays below that 85 % "
            "of the time), the noise of the traces and of the data's rounding counted, and "
            "confirmed by tracing its answer with fresh seeds (a smaller weight while those "
            "see a miss beyond that bound). At tau "
            f"{FIGURE_TAU:g} with {size['photons']} photons per trace it chose "
            f"{', '.join(f'{w:g}' for w in weights)} (per bin). A bin-scale feature of the "
            "phase function reaches the measurement diluted by the multiply scattered light, "
            "so the single-scattering profile may be sharper than the measured one by at most "
            f"about 1/s, s the single-scattered share of the light in range (here "
            f"{min(r['single_share'] for r in smooth):.2f} to "
            f"{max(r['single_share'] for r in smooth):.2f}, a bound of "
            f"{min(bounds):.2f} to {max(bounds):.2f}): the largest log-density curvature of the "
            f"deconvolved profiles is {min(ratios):.2f} to {max(ratios):.2f} times the measured "
            f"one's, within the bound for {within} of {len(smooth)}"
            + "".join(
                f"; {r['tissue'].replace('_', ' ')} {r['wavelength_nm']:g} nm exceeds it "
                f"({q:.2f}) at {r['curvature_at_deg']:g} deg"
                for r, q, b in zip(smooth, ratios, bounds) if q > b)
            + (". The bound is one of first order: towards the last angle most of the measured "
               "light scattered more than once, and the single-scattering profile falls faster "
               "than the measured one there" if within < len(smooth) and all(
                   r["curvature_at_deg"] >= 0.8 * r["edges_last_deg"]
                   for r, q, b in zip(smooth, ratios, bounds) if q > b)
               else "") + ".\n")
    text.append(_figure(ctx, cases, results))
    if two is None:
        text.append("The two-layer stack's tissues are not both in this database at its "
                    "wavelength; its comparison is left out.\n")
    else:
        from .transport_check import TWO_LAYER

        top, bottom, wl = TWO_LAYER
        text.append(
            f"The two-layer skin stack of the transport section ({top.replace('_', ' ')} over "
            f"{bottom}, {wl:g} nm, {two['photons']} photons per run), once with the measured "
            f"profiles and once with the single-scattering profiles deconvolved at tau "
            f"{FIGURE_TAU:g} (tail model 'hg', "
            + ", ".join(f"{100 * v:.1f} % beyond the last angle for {k.replace('_', ' ')}"
                        for k, v in two["tail_fraction"].items()) + "):\n\n"
            + md_table(["tally", "measured profiles", "deconvolved profiles", "change",
                        "change (%)", "change (se)"],
                       [[k.replace("_", " "), f"{two[k]['measured']:.5f}",
                         f"{two[k]['deconvolved']:.5f}", f"{two[k]['difference']:+.5f}",
                         f"{two[k]['relative_pct']:+.1f}", f"{two[k]['diff_se']:+.1f}"]
                        for k in ("diffuse_reflectance", "transmittance")]))
    if not vrows:
        text.append(
            "\nNot run in a quick run: the inversion's check on known single-scattering phase "
            f"functions (the full report runs {SIZES[False]['validation_cases']} cases with "
            f"{SIZES[False]['validation_photons']} photons per trace; "
            "`scripts/validate_deconvolve.py` is the thorough table).\n")
        return "\n".join(text)
    head, body = markdown_rows(vrows)
    head.insert(2, "beam")
    for row, v in zip(body, vrows):
        row.insert(2, v["unscattered"] + "d")
    inc = [v for v in vrows if v["unscattered"] == "include"]
    exc = [v for v in vrows if v["unscattered"] == "exclude"]
    text.append(
        "\nThe inversion checked on known single-scattering phase functions, traced as a "
        f"goniometer sees them ({size['measurement_photons']:.0e} photons) and deconvolved "
        f"({size['validation_photons']} photons per trace, 2 seeds; "
        "`scripts/validate_deconvolve.py` is the thorough table, four truths at five "
        "thicknesses in both beam modes with 200000 photons per trace):\n\n"
        + md_table(head, body)
        + f"\n{vs['target_met']} of {vs['target_cases']} cases meet the targets (RMS <= 0.3 pp, "
        f"worst bin <= 1 pp, mean cosine within 0.005) at these photon counts; the stated "
        f"standard errors cover {100 * vs['coverage_pooled']:.0f} % of the {vs['bins']} bins "
        f"within 1.96 of them, and the stated 95 % intervals (Student's t on each standard "
        f"error's degrees of freedom: two seeds here) {100 * vs['coverage_ci95_pooled']:.0f} %.")
    two_term = [v for v in vrows if v["truth"] == "two-term-hg"]
    if len(two_term) == 2 and inc and exc:
        a, b = (next(v for v in two_term if v["unscattered"] == m) for m in ("include", "exclude"))
        text.append(
            f" The two-term HG, whose backward lobe puts more light beyond the last measured "
            f"angle than any tail continued from the measured bins, misses by "
            f"{a['worst_pp']:.2f} pp in its worst bin with the beam included and "
            f"{b['worst_pp']:.2f} pp without: with the beam in the first bin, the light lost "
            "beyond the last angle trades against the first bin's fraction (docs/method.md "
            "section 14.2), so that bin is only as good as the tail model.")
    text.append("\n")
    return "\n".join(text)
