"""``phasedb report``: the validation report, every claim recomputed on the database given.

The report is a list of sections (:data:`SECTIONS`), each a function ``section(ctx)`` that
computes its numbers, stores them in ``ctx.results[name]``, saves its figures through
:meth:`ReportContext.figure` and returns its Markdown. :func:`write_report` runs them in
order under a progress bar and writes ``index.md``, the PNG figures and ``results.json``
(every number ``index.md`` shows, unrounded) into the output folder.

Every number is deterministic for a given seed except the measured speeds, which depend on
the machine and its load; those are reported as ratios against references timed in the
same process, and are the only numbers that change between runs.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .. import __version__
from ..foundation.errors import ParameterError
from ..foundation.jsonable import to_jsonable
from ..measured.store import atomic_write
from .compression import section_compression
from .transport_check import section_transport
from .families_report import section_families
from .experiments import check_samples
from .markdown import md_table
from .multiple_scattering import section_multiple_scattering
from .phantom.study import report_section as _section_phantom

__all__ = ["write_report", "SECTIONS", "ReportContext", "DEFAULT_SAMPLES", "QUICK_SAMPLES"]

#: Samples per sampler in Experiment 1 (published: 1e5); Experiment 2 uses 10 times more.
DEFAULT_SAMPLES = 100_000
QUICK_SAMPLES = 20_000
DEFAULT_SEED = 20031


@dataclass
class ReportContext:
    """What every section sees: the database, the settings, and where results go."""

    db: object
    out_dir: Path
    samples: int
    seed: int
    quick: bool
    draw_figures: bool = True
    results: dict = field(default_factory=dict)
    figures: list = field(default_factory=list)

    def rng(self, *keys) -> np.random.Generator:
        """A generator seeded by the report seed and ``keys``: sections stay independent.

        Each key enters the seed whole (its UTF-8 bytes as one integer, with its length so
        that trailing NUL bytes count): distinct keys give distinct streams however long.
        """
        words = [self.seed]
        for k in keys:
            b = str(k).encode()
            words += [int.from_bytes(b, "little"), len(b)]
        return np.random.default_rng(np.random.SeedSequence(words))

    def figure(self, draw, name: str, caption: str) -> str:
        """Save the figure ``draw`` makes as ``name``.png and return its Markdown.

        ``draw`` is a function of no arguments returning a matplotlib figure (or
        ``(fig, axes)``), or a figure already made. Without ``draw_figures`` a function is
        never called, so an undrawn figure costs nothing (laying out and drawing figures were
        most of a quick run's time), and the caption, whose numbers the section computed, is
        kept as text.
        """
        if not self.draw_figures:
            if not callable(draw):  # made already: free it
                import matplotlib.pyplot as plt

                plt.close(draw)
            return f"*Figure `{name}` not drawn in this run: {caption}*\n"
        from .figures import figure_of

        fig = figure_of(draw)
        path = self.out_dir / f"{name}.png"
        fig.savefig(path, dpi=110, metadata={"Software": None})
        import matplotlib.pyplot as plt

        plt.close(fig)
        self.figures.append({"file": path.name, "caption": caption})
        return f"![{caption}]({path.name})\n\n*Figure: {caption}*\n"


def fmt(x, digits: int = 3) -> str:
    """Format a number with ``digits`` decimals the way every table in the report does."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}f}"


# -- wording helpers -------------------------------------------------------------------------
def _span(values, digits: int = 2, unit: str = "") -> str:
    """``"a to b"`` (or one value when they agree at the shown digits) of finite values."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return "n/a"
    lo, hi = fmt(min(v), digits), fmt(max(v), digits)
    return f"{lo}{unit}" if lo == hi else f"{lo} to {hi}{unit}"


def _at_most(x: float, unit: str) -> str:
    """``"differs from the data by at most x unit"``, or ``"equals the data exactly"`` when the
    largest difference is 0 (a bound of "at most 0" says less than that)."""
    if x == 0:
        return "equals the data exactly"
    return f"differs from the data by at most {x:.2g} {unit}"


def _plural(n: int, noun: str, plural: str | None = None) -> str:
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"


def _tissue(t: str) -> str:
    return t.replace("_", " ")


def _case_list(cases) -> str:
    return ", ".join(f"{_tissue(t)} at {w:g} nm" for t, w in cases)


def _decimals(x: float) -> int:
    """Decimals of a published value as written (0.93445 -> 5, 0.935 -> 3)."""
    s = repr(float(x))
    return len(s.split(".")[1]) if "." in s and "e" not in s else 6


def _grid(n: int):
    """(rows, columns) of a figure grid for ``n`` panels, two per row."""
    cols = 1 if n == 1 else 2
    return (n + cols - 1) // cols, cols


def _n_bins_text(db) -> str:
    """The bin counts of the database's tissues, in words (``13`` or ``13 for a, 7 for b``)."""
    counts = {t: int(db.profile(t, db.wavelengths(t)[0]).theta_upper_deg.size) for t in db.tissues}
    if len(set(counts.values())) == 1:
        return str(next(iter(counts.values())))
    return ", ".join(f"{n} for {_tissue(t)}" for t, n in counts.items())


def _profile_count(db) -> int:
    return sum(len(db.wavelengths(t)) for t in db.tissues)


# -- sections --------------------------------------------------------------------------------
def _section_data(ctx: ReportContext) -> str:
    db = ctx.db
    rows, res = [], {}
    for t in db.tissues:
        wl = db.wavelengths(t).tolist()
        prof = db.profile(t, wl[0])
        prov = db.provenance(t)
        res[t] = {
            "wavelengths_nm": wl,
            "n_bins": int(prof.theta_upper_deg.size),
            "theta_max_deg": float(prof.theta_upper_deg[-1]),
            "resolution_pct": prov.get("resolution_pct"),
            "mean_cosine": {str(w): db.profile(t, w).mean_cosine for w in wl},
        }
        rows.append(
            [
                t,
                ", ".join(f"{w:g}" for w in wl),
                res[t]["n_bins"],
                f"{res[t]['theta_max_deg']:g}",
                ", ".join(fmt(v, 3) for v in res[t]["mean_cosine"].values()),
            ]
        )
    ctx.results["data"] = res
    provs = [db.provenance(t) for t in db.tissues]
    citations = list(dict.fromkeys(p.get("citation", "") for p in provs if p.get("citation")))
    meanings = list(dict.fromkeys(p.get("interpretation") for p in provs if p.get("interpretation")))
    n_prof = _profile_count(db)
    return (
        "## The data\n\n"
        f"{_plural(n_prof, 'measured profile')} of {_plural(len(db.tissues), 'tissue')}."
        + (f" Source: {' '.join(citations)}" if citations else "") + "\n\n"
        + (" ".join(meanings) + " See docs/method.md section 2.\n\n" if meanings else
           "This database records no statement of what its profiles are.\n\n")
        + "Each profile is the cumulative fraction of the transmitted radiation within polar "
        "angle theta, integrated over solid angle and normalised at the last measured angle; "
        "nothing was measured beyond it.\n\n"
        + md_table(
            ["tissue", "wavelengths (nm)", "bins", "last angle (deg)", "mean cosine over the measured range"],
            rows,
        )
        + "\nThe mean cosine is that of the measured profile, linear in angle between the "
        "measured points and zero beyond the last angle; it is not the g of an HG fit.\n"
    )


def _section_fits(ctx: ReportContext) -> str:
    from .experiments import LITERATURE_G, PUBLISHED_RMS_G
    from ..phase.fit import FIT_METRICS, fit_hg, hg_bin_fractions

    db = ctx.db
    metrics = list(FIT_METRICS)
    fits, rows, spread, resid = [], [], [], []
    for t in db.tissues:
        for w in db.wavelengths(t):
            prof = db.profile(t, w)
            row = [t, f"{w:g}"]
            gs = []
            for m in metrics:
                r = fit_hg(prof, m)
                fits.append(r.to_dict())
                gs.append(r.g)
                row += [fmt(r.g, 4), fmt(r.error, 3)]
                if m == "rms":
                    fg = hg_bin_fractions(r.g, prof.theta_upper)
                    resid.append(100.0 * float(np.max(np.abs(fg - prof.bin_fractions()))))
            spread.append(max(gs) - min(gs))
            rows.append(row)
    n_ok = sum(1 for f in fits if f["success"])
    cmp_rows, cmp = [], []
    for (t, w), pub in PUBLISHED_RMS_G.items():
        if t not in db.tissues or w not in db.wavelengths(t):
            continue
        g = next(f["g"] for f in fits if f["tissue"] == t and f["wavelength_nm"] == w and f["metric"] == "rms")
        d = _decimals(pub)
        same = fmt(g, d) == fmt(pub, d)
        lit = LITERATURE_G.get((t, w))
        cmp.append({"tissue": t, "wavelength_nm": w, "g_fit": g, "g_published": pub,
                    "published_decimals": d, "reproduced": same, "g_literature": lit})
        cmp_rows.append([t, f"{w:g}", fmt(g, 5), fmt(pub, d), fmt(lit, 3), fmt(g - pub, 5),
                         "yes" if same else "no"])
    ctx.results["fits"] = {"fits": fits, "published_comparison": cmp}
    heads = ["tissue", "nm"] + [h for m in metrics for h in (f"g ({m})", f"{m} error")]
    conv = (f"All {len(fits)} fits converged" if n_ok == len(fits)
            else f"{n_ok} of {len(fits)} fits converged")
    text = (
        "## Henyey-Greenstein fits\n\n"
        f"HG truncated at the last measured angle and renormalised, fitted to the bin "
        f"fractions (percent; {_n_bins_text(db)} bins per profile) by Nelder-Mead over g in "
        "[-1, 1] for each error metric (docs/method.md section 4). RMS and ABS errors are in "
        "percentage points, REL in percent.\n\n"
        + md_table(heads, rows)
        + f"\n{conv}. Across the {len(metrics)} metrics the fitted g of a profile differs by "
        f"{_span(spread, 3)}; the RMS fits leave a worst per-bin residual of "
        f"{_span(resid, 2)} percentage points.\n\n"
    )
    if not cmp:
        return text + ("This database holds none of the cases with published fits, so there "
                       "is nothing to compare them with.\n")
    n_same = sum(c["reproduced"] for c in cmp)
    text += (
        "Against the published RMS fits (Baranoski et al., to the digits they give) and the "
        "literature's values (van Gemert et al. 1989):\n\n"
        + md_table(["tissue", "nm", "g (this fit)", "g (published)", "g (literature)",
                    "fit - published", "same to the published digits"], cmp_rows)
        + f"\n{n_same} of {len(cmp)} published values are reproduced to the digits published."
    )
    sc = next((c for c in cmp if (c["tissue"], c["wavelength_nm"]) == ("stratum_corneum", 436.0)), None)
    if sc is not None:
        text += (
            f" For stratum corneum at 436 nm the fit gives g = {sc['g_fit']:.6f}; Baranoski et "
            f"al.'s per-metric table (their Table 4) gives {fmt(sc['g_published'], sc['published_decimals'])}, "
            "and the 0.935 of their summary table is that value rounded twice (to 0.9345, then "
            "to 0.935), so the summary's 0.935 is not a different fit."
        )
    lits = [c for c in cmp if c["g_literature"] is not None]
    if lits:
        text += (" The literature's g differs from these fits by "
                 f"{_span([abs(c['g_literature'] - c['g_fit']) for c in lits], 3)}.")
    return text + "\n"


def _section_hg_accuracy(ctx: ReportContext) -> str:
    from .hg_accuracy import hg_accuracy

    rows = hg_accuracy(60 if ctx.quick else 600)
    ctx.results["hg_accuracy"] = rows
    table = md_table(
        ["g", "theta error, textbook (ulps)", "theta error, phasedb (ulps)",
         "cos error, textbook (ulps)", "cos error, phasedb (ulps)", "textbook NaN or |cos| > 1"],
        [[f"{r['g']:g}", f"{r['theta_ulps_textbook']:.3g}", f"{r['theta_ulps_phasedb']:.3g}",
          f"{r['cos_ulps_textbook']:.3g}", f"{r['cos_ulps_phasedb']:.3g}",
          r["textbook_nan"] + r["textbook_cos_outside_unit"]] for r in rows],
    )
    worst_t = max(r["theta_ulps_phasedb"] for r in rows)
    worst_c = max(r["cos_ulps_phasedb"] for r in rows)
    lost = [r["g"] for r in rows if not r["theta_ulps_textbook"] < 1e6]
    broken = [r["g"] for r in rows if r["textbook_nan"] + r["textbook_cos_outside_unit"] > 0]
    text = (
        f"\nOver these {len(rows)} values of g, phasedb's largest errors are {worst_t:.3g} ulps "
        f"in the angle and {worst_c:.3g} ulps in the cosine."
    )
    if lost:
        text += (" The textbook formula errs by 1e6 ulps or more in the angle at g = "
                 + ", ".join(f"{g:g}" for g in lost) + ".")
    if broken:
        text += (" It returns NaN or a cosine outside [-1, 1] at g = "
                 + ", ".join(f"{g:g}" for g in broken) + ".")
    return (
        "## The HG baseline: exact sampling\n\n"
        "The comparison is only fair if HG itself is sampled exactly. Largest error of the "
        f"sampled angle and cosine over {rows[0]['n_q']} probabilities q in [0, 1] (both ends on "
        "log scales) against a 50-digit reference (exact fractions and decimals), for the textbook inversion formula "
        "(Witt 1977; Prahl 1988) and for phasedb's cancellation-free form (docs/method.md "
        "section 3). Theta errors are in ulps of theta (an error of about 9e15 ulps means the "
        "textbook returns 0 for a small non-zero angle; inf, a non-zero angle where the answer "
        "is 0); cosine errors in ulps of max(|cos|, 1/2).\n\n"
        + table + text + "\n"
    )


def _experiment_rows(results):
    from .experiments import sampler_label

    rows, flat = [], []
    for r in results:
        for name, s in r["samplers"].items():
            f = s["noise_floor"]
            flat.append({
                "tissue": r["tissue"], "wavelength_nm": r["wavelength_nm"], "sampler": name,
                "label": sampler_label(name, s), "kind": s.get("kind"),
                "n": r["n"], "n_kept": s["n_kept"], "discarded_share": s["discarded_share"],
                "relative_error_max_pct": s["relative_error_max_pct"],
                "relative_error_avg_pct": s["relative_error_avg_pct"],
                "noise_floor_max_pct": f["expected_max_pct"], "noise_floor_avg_pct": f["expected_avg_pct"],
                "bias_max_pct": s["bias_max_pct"], "bias_avg_pct": s["bias_avg_pct"],
                "g": s.get("g"), "g_source": s.get("g_source"),
                "n_bins": int(len(r["measured_fractions"])),
                "theta_max_deg": float(r["bins_deg"][-1][1]) if len(r["bins_deg"]) else None,
            })
            e = flat[-1]
            rows.append([
                r["tissue"], f"{r['wavelength_nm']:g}", e["label"], fmt(100 * e["discarded_share"], 2),
                fmt(e["relative_error_max_pct"], 2), fmt(e["relative_error_avg_pct"], 2),
                fmt(e["noise_floor_max_pct"], 2), fmt(e["noise_floor_avg_pct"], 2),
                fmt(e["bias_max_pct"], 2), fmt(e["bias_avg_pct"], 2),
            ])
    heads = ["tissue", "nm", "sampler", "discarded (%)", "max error (%)", "avg error (%)",
             "noise floor max (%)", "noise floor avg (%)", "bias max (%)", "bias avg (%)"]
    return heads, rows, flat


def _experiment_summary(flat) -> str:
    """What the experiment's table shows, in sentences built from its own numbers."""
    tables = [e for e in flat if e["kind"] == "table"]
    parts = []
    if tables:
        bias = max(e["bias_max_pct"] for e in tables)
        ratio = [e["relative_error_max_pct"] / e["noise_floor_max_pct"] for e in tables
                 if e["noise_floor_max_pct"] > 0]
        parts.append(
            f"The tables' largest exact bias at the measurement bins is {bias:.2g} %, and "
            f"{sum(e['discarded_share'] == 0 for e in tables)} of {len(tables)} put every "
            "sample inside the measured range; their sampled worst-bin errors are "
            f"{_span(ratio)} times the noise floor's expected maximum.")
    for src, words in (("rms-fit", "fitted"), ("literature", "literature")):
        hg = [e for e in flat if e["kind"] == "hg" and e["g_source"] == src]
        if hg:
            parts.append(
                f"HG with the {words} g has a worst-bin bias of {_span([e['bias_max_pct'] for e in hg], 1)} % "
                f"and puts {_span([100 * e['discarded_share'] for e in hg], 1)} % of its samples "
                "beyond the last measured angle (discarded).")
    return " ".join(parts)


def _experiment_cases(ctx):
    from .experiments import EXPERIMENT_CASES, cases_in

    cases = cases_in(ctx.db)
    note = ""
    missing = [c for c in EXPERIMENT_CASES if c not in cases]
    if missing and len(missing) < len(EXPERIMENT_CASES):
        note = (f" The published case{'s' if len(missing) > 1 else ''} {_case_list(missing)} "
                f"{'are' if len(missing) > 1 else 'is'} not in this database.")
    elif missing:
        note = (" This database holds none of the published cases; the first measured "
                "wavelength of each tissue stands in.")
    return cases, note


def _section_experiment1(ctx: ReportContext) -> str:
    from .experiments import experiment1

    cases, note = _experiment_cases(ctx)
    res = experiment1(ctx.db, n=ctx.samples, seed=ctx.seed, cases=cases)
    heads, rows, flat = _experiment_rows(res)
    ctx.results["experiment1"] = flat
    ctx.results["experiment_cases"] = [list(c) for c in cases]
    return (
        f"## Experiment 1: per-bin relative errors, N = {ctx.samples}\n\n"
        f"Cases: {_case_list(cases)}.{note} Each sampler draws N angles; HG samples beyond "
        "the last measured angle are discarded, as published. The per-bin relative error "
        "|F_sampled - F| / F is given as its maximum and average over the "
        f"{_n_bins_text(ctx.db)} measurement bins. The noise floor is the error an exact sampler "
        "would show with the same number of kept samples (multinomial standard error of the "
        "measured bin probabilities); the bias is the same error computed from each sampler's "
        "exact, noise-free bin fractions, without sampling (docs/method.md section 7).\n\n"
        + md_table(heads, rows)
        + "\n" + _experiment_summary(flat) + "\n"
    )


def _section_experiment2(ctx: ReportContext) -> str:
    from .experiments import default_samplers, experiment2

    n2 = 10 * ctx.samples
    cases, _ = _experiment_cases(ctx)
    res = experiment2(ctx.db, n=n2, seed=ctx.seed + 100, cases=cases)
    heads, rows, flat = _experiment_rows(res)
    ctx.results["experiment2"] = flat
    ctx.results["experiment2_btdf"] = [
        {"tissue": r["tissue"], "wavelength_nm": r["wavelength_nm"], "centres_deg": r["centres_deg"],
         "measured_btdf_per_sr": r["measured_btdf_per_sr"],
         "samplers": {k: v["btdf_per_sr"] for k, v in r["samplers"].items()}}
        for r in res
    ]
    cdf_gap = {"table": [], "hg": []}
    samplers = []
    for r in res:
        prof = ctx.db.profile(r["tissue"], r["wavelength_nm"])
        samplers.append((prof, default_samplers(prof, literature=True)))
        for dist, info in samplers[-1][1].values():
            # P(Theta < theta): the published table's entry at a measured angle counts above it.
            left = getattr(dist, "cdf_left", dist.cdf)
            c = np.asarray(left(prof.theta_upper)) / float(dist.cdf(prof.theta_max))
            cdf_gap[info["kind"]].append(100 * float(np.max(np.abs(c - prof.cumulative))))

    def panels(plot, polar=False):
        import matplotlib.pyplot as plt

        nr, nc = _grid(len(res))
        size = (6.2 * nc, 5.6 * nr) if polar else (5.6 * nc, 4.2 * nr)
        fig, axes = plt.subplots(nr, nc, figsize=size, dpi=100, squeeze=False,
                                 subplot_kw={"projection": "polar"} if polar else None)
        for ax, r, ps in zip(axes.ravel(), res, samplers):
            plot(ax, r, ps)
        for ax in axes.ravel()[len(res):]:
            ax.set_axis_off()
        fig.tight_layout(**({"h_pad": 3.0} if polar else {}))
        return fig

    def cumulative_fig():
        from .figures import plot_cumulative
        return panels(lambda ax, r, ps: plot_cumulative(ps[0], ps[1], ax=ax))

    def btdf_fig():
        from .figures import plot_btdf
        return panels(lambda ax, r, ps: plot_btdf(r, ax=ax))

    def polar_fig():
        from .figures import plot_btdf_polar
        return panels(lambda ax, r, ps: plot_btdf_polar(r, ax=ax), polar=True)

    figs = [ctx.figure(cumulative_fig, "cumulative", (
        "Cumulative fraction within theta: the measured points (markers), the published and the "
        "default tables, and HG with the fitted and (where known) the literature g, each "
        "renormalised at the last measured angle. At the measured angles the tables' cumulative "
        f"{_at_most(max(cdf_gap['table']), 'percentage points')}, HG's differs by "
        f"{_span(cdf_gap['hg'], 1)} percentage points (largest per case)."))]
    tab = [e["relative_error_max_pct"] for e in flat if e["kind"] == "table"]
    hgs = [e["relative_error_max_pct"] for e in flat if e["kind"] == "hg"]
    figs.append(ctx.figure(btdf_fig, "btdf", (
        f"BTDF per bin (1/sr, log scale) of the data (markers) and of {n2} samples of each "
        f"sampler (lines). In the worst bin the tables' sampled BTDF is {_span(tab)} % off the "
        f"measured one, HG's {_span(hgs, 1)} %.")))
    figs.append(ctx.figure(polar_fig, "btdf_polar", (
        "The same BTDF as polar scattering diagrams in the plane of incidence: the forward "
        "direction points down, the diagram is mirrored about the normal and spans the measured "
        "angles, and the radius is the BTDF on a log scale (decades labelled, 1/sr).")))
    e1 = {(e["tissue"], e["wavelength_nm"], e["sampler"]): e for e in ctx.results.get("experiment1", [])}
    fall = {"table": [], "hg": []}
    floor_fall = []
    for e in flat:
        a = e1.get((e["tissue"], e["wavelength_nm"], e["sampler"]))
        if a and e["relative_error_avg_pct"] > 0:
            fall[e["kind"]].append(a["relative_error_avg_pct"] / e["relative_error_avg_pct"])
            floor_fall.append(a["noise_floor_avg_pct"] / e["noise_floor_avg_pct"])
    change = ""
    if floor_fall:
        change = (
            f"From {ctx.samples} to {n2} samples the noise floor's expected average error falls "
            f"by a factor {_span(floor_fall)}; the tables' average errors fell by "
            f"{_span(fall['table'])} and HG's by {_span(fall['hg'])}. ")
    return (
        f"## Experiment 2: the virtual goniometer, N = {n2}\n\n"
        "The BTDF per bin is f_i = F_i / (dOmega_i cos theta_i), with dOmega_i the solid angle of "
        "bin i's ring and theta_i its centre; the same formula is applied to sampled fractions, "
        "so the BTDF's relative errors equal those of the fractions below.\n\n"
        + md_table(heads, rows)
        + "\n" + change + _experiment_summary(flat) + "\n\n"
        + "\n".join(figs)
    )


def _section_samplers(ctx: ReportContext) -> str:
    """Speed against error for every table method, sizes and precisions (the trade-off)."""
    from .tradeoff import tradeoff_study

    res = tradeoff_study(ctx.db, quick=ctx.quick, mie=not ctx.quick, rng=ctx.rng("tradeoff"))
    ctx.results["samplers"] = res
    rows = [r for r in res["rows"] if not r.get("refused")]
    refused = [r for r in res["rows"] if r.get("refused")]
    truths = res["truths"]
    interp = res["interpolated"]
    cols = [("speed_vs_uniforms", "speed vs uniforms", 2)]
    short = res["truth_names"]
    for k in truths:
        cols += [(f"{k}_cdf_error", f"{short[k]}: sup cdf error", "e"),
                 (f"{k}_bin_error_pct", f"{short[k]}: worst bin (%)", "e")]
    if interp:
        cols.append(("interpolated_bin_bias_pct", "interpolated profile: bin bias (%)", "e"))

    def cell(v, d):
        if v is None:
            return "-"
        return f"{v:.2e}" if d == "e" else fmt(v, d)

    def line(name, r):
        return [name, r.get("dtype", "-"), r.get("size", "-"), r["nbytes"]] + [
            cell(r.get(k), d) for k, _, d in cols]

    table_rows = [line(f"table '{r['method']}'", r) for r in rows]
    pts = res["points"]
    if "published" in pts:
        table_rows.append(line(pts["published"]["label"], pts["published"]))
    table_rows.append(line(pts["hg"]["label"], dict(pts["hg"], dtype="-", size="-")))
    table = md_table(["sampler", "precision", "T", "bytes"] + [h for _, h, _ in cols], table_rows)

    # Sentences from the numbers: the cheapest table within a target, speeds per method.
    said = []
    for key, target, what in (("hg_cdf_error", 1e-4, "a sup cdf error of 1e-4 against " + truths.get("hg", "")),
                              ("mie_cdf_error", 1e-4, "a sup cdf error of 1e-4 against " + truths.get("mie", "")),
                              ("interpolated_bin_bias_pct", 0.1, "a bin bias of 0.1 % on the interpolated profile")):
        ok = [r for r in rows if r.get(key) is not None and r[key] <= target]
        if key.split("_")[0] in truths or (key.startswith("interpolated") and interp):
            if ok:
                best = min(ok, key=lambda r: (r["nbytes"], -r["speed_vs_uniforms"]))
                said.append(f"The smallest table within {what} is '{best['method']}' in "
                            f"{best['dtype']} at T = {best['size']} ({best['nbytes']} bytes).")
            else:
                said.append(f"No table of the study reaches {what}.")
    for m in dict.fromkeys(r["method"] for r in rows):
        sp = [r["speed_vs_uniforms"] for r in rows if r["method"] == m]
        said.append(f"'{m}' samples at {_span(sp)} times numpy's uniform rate across sizes and precisions.")
    said.append(f"HG samples at {pts['hg']['speed_vs_uniforms']:.2f} times that rate.")
    if "published" in pts:
        p = pts["published"]
        said.append(f"The published table ({p['size']} entries in float32, {p['nbytes']} bytes) "
                    f"samples at {p['speed_vs_uniforms']:.2f} times it"
                    + (f", with a bin bias of {p['interpolated_bin_bias_pct']:.2f} % on the "
                       "interpolated profile" if p.get("interpolated_bin_bias_pct") is not None else "")
                    + ".")
    tab = sorted({r["method"] for r in rows
                  if "tabulated truth" in (r.get("built_from") or {}).values()})
    if tab:
        said.append(f"Built from the tabulated truths: {', '.join(repr(m) for m in tab)}.")
    if refused:
        said.append("Refused (not measured): " + "; ".join(
            f"'{r['method']}' {r['dtype']} T = {r['size_requested']}" for r in refused) + ".")
    if res["skipped"]:
        names = res.get("skipped_names", {})
        said.append("Not computed: " + "; ".join(f"the {names.get(k, k)} ({v})"
                                                 for k, v in res["skipped"].items()) + ".")

    def tradeoff_fig(x):
        from .figures import plot_tradeoff
        return plot_tradeoff(res, x=x)

    f1 = ctx.figure(lambda: tradeoff_fig("speed"), "speed_error", (
        "Error against sampling speed (throughput relative to numpy drawing the same number of "
        "uniforms, in this process) for every table method, size and storage precision, with HG "
        "and the published table as single points; one panel per error measure."))
    f2 = ctx.figure(lambda: tradeoff_fig("bytes"), "storage_error", (
        "The same errors against the stored bytes of each table; HG stores one number, g."))
    where = ""
    if interp:
        where = (f" The interpolated profile is {_tissue(interp['tissue'])} at "
                 f"{interp['wavelength_nm']:g} nm, in the widest gap between measured wavelengths.")
    return (
        "## The samplers compared: speed against error\n\n"
        f"Every table method at T = {', '.join(str(s) for s in res['sizes'])}, with float64 and "
        "float32 nodes, measured without sampling against known smooth truths ("
        + "; ".join(f"{short[k]}: {v}, binned in {res['truth_bins'][k]}" for k, v in truths.items())
        + "): the sup |cdf_table - cdf_truth| on a dense grid of angles and the worst per-bin "
        "relative error of the table's exact bin fractions; and the bin bias (worst per-bin "
        "relative error) of a table of a profile interpolated across wavelength. A table is built "
        "from the truth itself where its method takes a distribution, and from the truth "
        f"tabulated at many angles where it models a profile's points.{where} Speed (of each "
        "method's table of the HG truth): samples per second relative "
        f"to numpy drawing {res['n']} uniforms, best of {res['repeat']} interleaved rounds "
        "(machine-dependent; every other number in this report is deterministic). Bytes: the "
        "stored nodes (docs/method.md section 5).\n\n"
        + table + "\n" + " ".join(said) + "\n\n" + f1 + "\n" + f2
    )


def _section_storage(ctx: ReportContext) -> str:
    from ..phase.table import LookupTable
    from .tradeoff import PUBLISHED_SIZE

    db = ctx.db
    profiles = [p for t in db.tissues for p in db.measured(t)]
    n_prof = len(profiles)
    n_values = sum(p.theta_upper_deg.size for p in profiles)
    sizes = {
        "database_file_bytes": db.path.stat().st_size,
        "raw_values_bytes_float64": 8 * n_values,
        "published_tables_bytes_float32": n_prof * PUBLISHED_SIZE * 4,
        "default_tables_bytes_float64": sum(LookupTable.from_profile(p).nbytes for p in profiles),
        "default_tables_bytes_float32": sum(LookupTable.from_profile(p, dtype=np.float32).nbytes
                                            for p in profiles),
    }
    ctx.results["storage"] = sizes
    rows = [[k.replace("_", " "), v] for k, v in sizes.items()]
    pub = sizes["published_tables_bytes_float32"]
    rel = "less than" if sizes["database_file_bytes"] < pub else "more than"
    return (
        "## Storage\n\n"
        f"The {_plural(n_prof, 'measured profile')} ({n_values} numbers) against their tables:\n\n"
        + md_table(["what", "bytes"], rows)
        + f"\nPublished tables hold {PUBLISHED_SIZE} entries in 4-byte floats per profile: "
        f"{pub} bytes for the {_plural(n_prof, 'profile')} of this database. The database file, "
        "which holds the measurements, their provenance and the spectral models of the tissues "
        "measured at several wavelengths, takes "
        f"{sizes['database_file_bytes']} bytes, {rel} that.\n"
    )


def _sweep_within(sweep, cum, wl, measured) -> tuple[int, int]:
    """(pairs whose swept values stay between the two measurements, all pairs) over the
    (angle, gap between neighbouring measured wavelengths) pairs."""
    inside = total = 0
    for i in range(len(wl) - 1):
        sel = (sweep >= wl[i]) & (sweep <= wl[i + 1])
        if not np.any(sel):
            continue
        lo = np.minimum(measured[i], measured[i + 1]) - 1e-12
        hi = np.maximum(measured[i], measured[i + 1]) + 1e-12
        ok = np.all((cum[sel] >= lo) & (cum[sel] <= hi), axis=0)
        inside += int(np.count_nonzero(ok))
        total += ok.size
    return inside, total


def _loo_verdict(loo, db) -> str:
    """Which of the PCA model and direct interpolation predicts held-out wavelengths better,
    per tissue, and whether the difference says anything (against the data's resolution and
    the agreement between tissues and between held-out wavelengths)."""
    parts, betters, mixed, small, counts = [], set(), False, True, []
    for t, d in loo.items():
        if not d:
            continue
        s_ = d["interior_rms_pct"]
        if not all(s_.get(m) is not None and math.isfinite(s_[m]) for m in ("pca", "direct")):
            continue
        diffs = np.array([r["pca"] - r["direct"] for r in d["rows"] if r["interior"]])
        better = "the PCA model" if s_["pca"] < s_["direct"] else "direct interpolation"
        betters.add(better)
        res = db.provenance(t).get("resolution_pct")
        gap = abs(s_["pca"] - s_["direct"])
        small &= res is not None and gap < res
        n_pca = int(np.sum(diffs < 0))
        mixed |= 0 < n_pca < diffs.size
        counts.append(diffs.size)
        res_txt = f", below the data's resolution of {res:g}" if res is not None and gap < res else ""
        parts.append(
            f"{_tissue(t)}: {better} ({s_['pca']:.3f} against direct {s_['direct']:.3f}; "
            f"difference {gap:.3f}{res_txt}; PCA better at {n_pca} of {diffs.size} held-out "
            "wavelengths)")
    if not parts:
        return ""
    why = []
    if small:
        why.append("every difference lies below the data's resolution")
    if len(betters) > 1:
        why.append("the better method changes from tissue to tissue")
    if mixed:
        why.append("within a tissue it changes from one held-out wavelength to the next")
    n = f"{min(counts)}" if min(counts) == max(counts) else f"{min(counts)} to {max(counts)}"
    if why:
        verdict = (f"The default stays the PCA model for every tissue: {', '.join(why)}, on "
                   f"{n} held-out wavelengths per tissue, so these numbers do not single out a "
                   "better method; the PCA model is what compresses the database, and with "
                   "every component kept it interpolates the log-ratios themselves (no "
                   "rotation enters).")
    else:
        verdict = (f"{betters.pop().capitalize()} is better for every tissue here, by more "
                   "than the data's resolution; the database still uses the PCA model "
                   "(its compression), which this comparison does not support.")
    return " Which predicts better, the PCA model or direct interpolation: " + "; ".join(parts) + ". " + verdict


def _section_spectral(ctx: ReportContext) -> str:
    from ..spectral.crossval import LOO_DESCRIPTIONS

    db = ctx.db
    step = 10.0 if ctx.quick else 2.0
    modelled = [t for t in db.tissues if len(db.wavelengths(t)) >= 2]
    single = [t for t in db.tissues if t not in modelled]
    head = "## Across wavelength: the spectral model\n\n"
    if not modelled:
        ctx.results["spectral"] = {"sweep": {}, "loo": {}}
        return head + ("Every tissue of this database is measured at one wavelength only, so "
                       "there is no model across wavelength.\n")
    sweep_res, model_rows, notes, within, curves = {}, [], [], [0, 0], []
    for t in modelled:
        wl = db.wavelengths(t)
        # A regular sweep that also hits every measured wavelength, the range's ends included.
        sweep = np.unique(np.concatenate([np.arange(np.ceil(wl[0] / step) * step, wl[-1], step), wl]))
        model = db.spectral_model(t)
        cum = model.predict(sweep)  # one vectorised call for the whole sweep
        measured = np.stack([m.cumulative for m in db.measured(t)])
        curves.append((sweep, cum, wl, measured, db.measured(t)[0].theta_upper_deg, _tissue(t)))
        a, b = _sweep_within(sweep, cum, wl, measured)
        within[0] += a
        within[1] += b
        err = model.estimated_error_pct(sweep)
        n, m = measured.shape
        k = model.n_components_
        stored = m + k * m + n * k  # mean, components, scores
        sweep_res[t] = {"step_nm": step, "wavelengths_nm": sweep, "estimated_error_pct": err,
                        "n_components": k, "max_components": n - 1, "model_numbers": stored,
                        "measured_numbers": n * m}
        model_rows.append([t, f"{k} of {n - 1}", model.representation, model.interpolation,
                           stored, n * m, fmt(model.reconstruction_error_pct_, 4),
                           fmt(float(np.nanmax(err)) if np.any(np.isfinite(err)) else None, 3)])
        verdict = ("fewer numbers than the measurements: a compression by "
                   f"{n * m / stored:.2f}" if stored < n * m else
                   "more numbers than the measurements themselves: nothing is compressed")
        notes.append(f"for {_tissue(t)} the model keeps {k} of the at most {n - 1} components "
                     f"and stores {stored} numbers (mean, components, scores) against {n * m} "
                     f"measured values, {verdict}")

    def sweep_fig():
        import matplotlib.pyplot as plt

        from .figures import plot_wavelength_sweep

        fig, axes = plt.subplots(1, len(curves), figsize=(6.6 * len(curves), 4.6), dpi=100,
                                 squeeze=False)
        for ax, (*args, title) in zip(axes.ravel(), curves):
            plot_wavelength_sweep(*args, ax=ax, title=title)
        fig.tight_layout()
        return fig

    sweep_md = ctx.figure(sweep_fig, "wavelength_sweep", (
        f"The cumulative at each measured angle across wavelength: the PCA model evaluated every "
        f"{step:g} nm (lines, coloured by angle as the colour bar shows) through the measurements "
        f"(markers). In {within[0]} of {within[1]} (angle, gap between neighbouring measured "
        "wavelengths) pairs the model stays between the two measured values."))
    loo = {t: db.cross_validate(t) for t in db.tissues}
    methods = ("pca", "direct", "hg", "hg-own", "nearest")
    rows, compare = [], []
    for t, d in loo.items():
        if not d:
            continue
        for r in d["rows"]:
            rows.append([t, f"{r['held_out_nm']:g}", "interpolated" if r["interior"] else "end (clamp only)"]
                        + [fmt(r[m], 3) for m in methods])
        s_ = d["interior_rms_pct"]
        rows.append([t, "all interior", "summary"] + [fmt(s_[m], 3) for m in methods])
        if all(s_.get(m) is not None and math.isfinite(s_[m]) for m in ("pca", "direct", "hg", "hg-own")):
            compare.append(
                f"For {_tissue(t)} (RMS over the interior held-out wavelengths), HG with "
                f"interpolated g errs by {s_['hg']:.2f} percentage points, "
                f"{s_['hg'] / s_['pca']:.1f} times the PCA model's {s_['pca']:.2f} and "
                f"{s_['hg'] / s_['direct']:.1f} times direct interpolation's {s_['direct']:.2f}; "
                f"with g fitted at the held-out wavelength itself HG errs by {s_['hg-own']:.2f}.")
    ctx.results["spectral"] = {"sweep": sweep_res, "loo": loo}
    verdict = _loo_verdict(loo, db)
    loo_text = ""
    if rows:
        def loo_fig():
            from .figures import plot_loo
            return plot_loo(loo)

        loo_md = ctx.figure(loo_fig, "loo", (
            "Leave-one-wavelength-out: each interior measured wavelength predicted from the "
            "others, RMS error of the bin fractions (percentage points) per method. "
            + " ".join(compare)))
        loo_text = (
            "Leave-one-wavelength-out cross-validation (RMS error of the bin fractions at the "
            "held-out wavelength, percentage points): "
            + "; ".join(f"{m} = {LOO_DESCRIPTIONS[m]}" for m in methods)
            + ". Only the nearest profile (the clamp policy) is scored at the end wavelengths, "
            "where anything else would be extrapolation.\n\n"
            + md_table(["tissue", "held out (nm)", "kind"] + list(methods), rows)
            + "\n" + " ".join(compare) + verdict
            + " Interpolated profiles carry the PCA model's leave-one-out errors, scaled to "
            "their gap, as their estimated_error_pct (docs/method.md section 6).\n\n" + loo_md)
    else:
        loo_text = ("No tissue of this database is measured at three or more wavelengths, so "
                    "there is no leave-one-out estimate.\n")
    tol = {float(db.spectral_model(t).tol_pct) for t in modelled}
    res_pct = {db.provenance(t).get("resolution_pct") for t in modelled} - {None}
    return (
        head
        + "Each tissue's profiles are modelled by PCA on the centred log-ratio of the bin "
        "fractions (so every reconstruction is a valid distribution), with scores interpolated "
        "across wavelength by a monotone cubic; the number of components is the fewest that "
        f"reproduce every measurement within {', '.join(f'{v:g}' for v in sorted(tol))} "
        "percentage points of cumulative"
        + (f" (the data are given to {', '.join(f'{v:g}' for v in sorted(res_pct))} percentage points)"
           if res_pct else "")
        + " (docs/method.md section 6)."
        + (f" Measured at one wavelength only, {', '.join(_tissue(t) for t in single)} "
           "has no model." if single else "")
        + "\n\n"
        + md_table(["tissue", "components kept", "representation", "score interpolation",
                    "model numbers", "measured numbers", "reconstruction error (pp)",
                    "largest estimated error (pp)"], model_rows)
        + "\n" + "; ".join(n[0].upper() + n[1:] if i == 0 else n for i, n in enumerate(notes)) + ".\n\n"
        + sweep_md + "\n" + loo_text
    )


#: The report's sections, in order: (name, title for the progress bar, function).
SECTIONS: list[tuple[str, str, Callable]] = [
    ("data", "data", _section_data),
    ("fits", "HG fits", _section_fits),
    ("hg_accuracy", "HG accuracy", _section_hg_accuracy),
    ("experiment1", "experiment 1", _section_experiment1),
    ("experiment2", "experiment 2", _section_experiment2),
    ("spectral", "spectral model", _section_spectral),
    ("samplers", "speed and error", _section_samplers),
    ("storage", "storage", _section_storage),
    ("transport", "transport", section_transport),
    ("multiple_scattering", "multiple scattering", section_multiple_scattering),
    ("families", "analytic families", section_families),
    ("compression", "compression", section_compression),
    ("phantom", "phantom sheets", _section_phantom),
]


def write_report(
    out_dir="phasedb-report",
    *,
    db=None,
    samples: int | None = None,
    seed: int = DEFAULT_SEED,
    quick: bool = False,
    figures: bool | None = None,
    sections=None,
    progress: bool = True,
) -> dict:
    """Run every section and write ``index.md``, the figures and ``results.json``.

    Parameters
    ----------
    out_dir : path-like
        Output folder, created if needed; files of a previous report there are replaced.
    db : PhaseDB, optional
        Default: ``PhaseDB.open()`` (the shipped data).
    samples : int, optional
        Samples per sampler for Experiment 1 (Experiment 2 uses ten times as many);
        default :data:`DEFAULT_SAMPLES`, or :data:`QUICK_SAMPLES` with ``quick``.
    seed : int
        Seed of every random draw; the same seed gives the same numbers (speeds apart).
    quick : bool
        Small sizes everywhere and no figures, for tests and a first look (seconds).
    figures : bool, optional
        Draw the PNG figures (default: unless ``quick``). Undrawn figures keep their
        captions, as text.
    sections : sequence of str, optional
        Names of :data:`SECTIONS` to run, in the report's order (default: all); a section
        that reads another's results (Experiment 2 those of Experiment 1) needs it listed too.
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    dict
        The contents of ``results.json``.
    """
    from ..database.db import PhaseDB
    from ..foundation.errors import unknown_name_error

    chosen = SECTIONS
    if sections is not None:
        names = [name for name, _, _ in SECTIONS]
        for name in sections:
            if name not in names:
                raise unknown_name_error("report section", name, names)
        chosen = [s for s in SECTIONS if s[0] in set(sections)]
    if samples is None:
        samples = QUICK_SAMPLES if quick else DEFAULT_SAMPLES
    samples = check_samples(samples, "samples")  # the goniometer's minimum and memory bound
    check_samples(10 * samples, "10 x samples (Experiment 2's draw)")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"cannot create report folder {out}: {exc.strerror}; choose another --out") from None
    import matplotlib

    matplotlib.use("Agg")
    ctx = ReportContext(
        db=db if db is not None else PhaseDB.open(), out_dir=out, samples=int(samples), seed=int(seed), quick=quick,
        draw_figures=not quick if figures is None else bool(figures),
    )
    from tqdm import tqdm

    parts = [
        "# phasedb validation report\n",
        f"phasedb {__version__}, database `{ctx.db.path.name}` (source hash "
        f"`{ctx.db.source_hash[:12]}`), seed {ctx.seed}, {ctx.samples} samples per sampler in "
        f"Experiment 1{' (quick run: small sizes)' if quick else ''}"
        f"{'' if ctx.draw_figures else '; figures not drawn (their captions are kept)'}.\n\n"
        f"This report recomputes, on this database ({_plural(_profile_count(ctx.db), 'measured profile')} "
        f"of {_plural(len(ctx.db.tissues), 'tissue')}), the Henyey-Greenstein fits, the "
        "published sampling experiments, the spectral model and the speed-against-error "
        "trade-off of the samplers; every number and comparison in its text is taken from this "
        "run. The method is described in docs/method.md.\n",
    ]
    timings = {}
    bar = tqdm(chosen, desc="phasedb report", unit="section", disable=not progress, leave=False)
    for name, title, section in bar:
        bar.set_postfix_str(title)
        t0 = time.perf_counter()
        parts.append(section(ctx))
        timings[name] = time.perf_counter() - t0
    results = {
        "phasedb_version": __version__,
        "seed": ctx.seed,
        "samples": ctx.samples,
        "quick": quick,
        "figures_drawn": ctx.draw_figures,
        "database": {"file": ctx.db.path.name, "source_hash": ctx.db.source_hash},
        "figures": ctx.figures,
        "section_seconds": timings,
        **ctx.results,
    }
    _write_text(out / "index.md", "\n".join(parts))
    _write_text(out / "results.json", json.dumps(to_jsonable(results), indent=1, allow_nan=False))
    return results


def _write_text(path: Path, text: str) -> None:
    """Write a report file through the project's one atomic writer."""
    atomic_write(path, lambda tmp: tmp.write_text(text))
