"""The report's section on the analytic families: which form reproduces each measured profile.

Every measured profile is fitted by every family of :data:`phasedb.phase.families.FAMILIES`
(truncated at the last measured angle and renormalised, RMS metric, the other metrics at the
same fit); the Mie suspension, whose fit costs a Mie series per trial, is fitted for the
published cases only. A figure compares the families' truncated cumulatives with the measured
points for the published cases, and the two-layer skin stack of the transport section runs with
each layer's best family against its measured profile and HG, with the best family also
truncated at the last measured angle (the control that separates the family's shape inside
the measured range from its tail beyond it). Every sentence is computed from this run.
"""

from __future__ import annotations

import numpy as np

from ..phase.families import FAMILIES
from ..phase.fit import fit_distribution, fit_family
from ..phase.moments import profile_moments
from ..phase.table import LookupTable
from ..spectral import mie_suspension  # noqa: F401 (registers the family "mie")
from ..transport import Layer, Sample, run
from .experiments import cases_in
from .markdown import md_table
from .transport_check import REPORT_PHOTONS, TWO_LAYER

__all__ = ["family_fits", "section_families", "TruncatedFamily"]

#: Families fitted to the published cases only (a Mie series per trial).
_PUBLISHED_ONLY = ("mie",)


class TruncatedFamily:
    """A family cut at ``theta_max`` and renormalised there (the fits' model), as a
    distribution with ``cdf`` and ``ppf`` for :meth:`LookupTable.from_distribution`."""

    def __init__(self, dist, theta_max: float):
        self.dist, self.theta_max = dist, float(theta_max)
        self._mass = float(dist.cdf(self.theta_max))

    def cdf(self, theta):
        th = np.minimum(np.asarray(theta, dtype=np.float64), self.theta_max)
        return np.where(np.asarray(theta) >= self.theta_max, 1.0, self.dist.cdf(th) / self._mass)

    def ppf(self, q):
        q = np.asarray(q, dtype=np.float64)
        return np.minimum(self.dist.ppf(np.minimum(q * self._mass, 1.0)), self.theta_max)


def family_fits(db, *, quick: bool) -> list:
    """Every measured profile by every family (Mie: the published cases; none in quick runs).

    A quick run fits the experiments' cases only (:func:`~.experiments.cases_in`): the fits,
    hundreds of evaluations of the model per family and profile, were most of a quick
    report's time.
    """
    published = set(cases_in(db))
    rows = []
    for tissue in db.tissues:
        for prof in db.measured(tissue):
            case = (tissue, float(prof.wavelength_nm))
            if quick and case not in published:  # published: the experiments' cases
                continue
            for name in FAMILIES:
                if name in _PUBLISHED_ONLY and (quick or case not in published):
                    continue
                fit = fit_family(prof, name, "rms")
                tail = profile_moments(prof, tail=fit_distribution(prof, fit))
                rows.append({"tissue": tissue, "wavelength_nm": case[1], "fit": fit,
                             "completed": tail})
    return rows


def _figure(ctx, db, rows):
    return ctx.figure(lambda: _draw(db, rows), "families_cumulative",
                      "each family's best RMS fit (truncated at the last measured angle and "
                      "renormalised) against the measured cumulative, the published cases")


def _draw(db, rows):
    import matplotlib.pyplot as plt

    cases = cases_in(db)
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), sharex=True)
    for ax, (tissue, wl) in zip(axes.ravel(), cases):
        prof = db.profile(tissue, wl)
        deg = np.asarray(prof.theta_upper_deg, dtype=float)
        grid = np.linspace(0.0, deg[-1], 251)
        for r in rows:
            if (r["tissue"], r["wavelength_nm"]) != (tissue, wl):
                continue
            dist = fit_distribution(prof, r["fit"])
            c = np.asarray(dist.cdf(np.radians(grid)), dtype=float)
            ax.plot(grid, 100 * c / c[-1], lw=1.1,
                    label=f"{r['fit'].family} (RMS {r['fit'].errors['rms']:.2f})")
        ax.plot(deg, 100 * np.asarray(prof.cumulative, dtype=float), "ko", ms=4, label="measured")
        ax.set_title(f"{tissue.replace('_', ' ')} {wl:g} nm")
        ax.set_ylabel("cumulative within theta (%)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    for ax in axes[-1]:
        ax.set_xlabel("polar angle theta (deg)")
    fig.tight_layout()
    return fig


def _phase_string(fit) -> str:
    return f"{fit.family}:" + ",".join(repr(float(v)) for v in fit.parameters.values())


def _two_layer(db, rows, photons: int, seed: int):
    """The transport section's skin stack: measured, hg-fit, each layer's best family, and
    that family truncated at the last measured angle."""
    top, bottom, wl = TWO_LAYER
    have = {(r["tissue"], r["wavelength_nm"]) for r in rows}
    if not {(top, wl), (bottom, wl)} <= have:
        return None
    best = {}
    for tissue in (top, bottom):
        mine = [r["fit"] for r in rows if (r["tissue"], r["wavelength_nm"]) == (tissue, wl)]
        best[tissue] = min(mine, key=lambda f: f.errors["rms"])
    coeffs = [(0.02, 1.5, 0.5, 100.0, top), (0.1, 1.34, 0.3, 30.0, bottom)]

    def stack(kind):
        layers = []
        for t, n, mua, mus, tissue in coeffs:
            prof = db.profile(tissue, wl)
            fit = best[tissue]
            if kind in ("measured", "hg-fit"):
                phase = kind
            elif kind == "family":
                phase = (_phase_string(fit) if not FAMILIES[fit.family].needs_wavelength
                         else fit_distribution(prof, fit))
            else:  # the family truncated where the measurements end
                phase = LookupTable.from_distribution(
                    TruncatedFamily(fit_distribution(prof, fit), prof.theta_max), size=4096)
            layers.append(Layer(t, n, mua, mus, phase, tissue=tissue, wavelength_nm=wl))
        return Sample(layers, angle_bins=9)

    out = {"best": {t: {"family": f.family, "parameters": f.parameters,
                        "rms": f.errors["rms"]} for t, f in best.items()},
           "coefficients": [dict(thickness_mm=t, n=n, mu_a_per_mm=a, mu_s_per_mm=s, tissue=ti)
                            for t, n, a, s, ti in coeffs],
           "photons": photons, "runs": {}}
    for i, kind in enumerate(("measured", "hg-fit", "family", "family-truncated")):
        d = run(stack(kind), photons=photons, seed=seed + i, db=db).to_dict()
        out["runs"][kind] = {k: d[k] for k in ("diffuse_reflectance", "diffuse_reflectance_se",
                                                 "transmittance", "transmittance_se",
                                                 "absorbed", "absorbed_se")}
        tba = d["transmittance_by_angle"]
        out["runs"][kind]["t_by_angle"] = (list(tba["fraction"]), list(tba["fraction_se"]),
                                           list(tba["edges_deg"]))
    return out


def _z(a, b, key):
    return (a[key] - b[key]) / np.hypot(a[f"{key}_se"], b[f"{key}_se"])


def section_families(ctx) -> str:
    """The report's section: table, figure, two-layer transport; every sentence computed."""
    db = ctx.db
    rows = family_fits(db, quick=ctx.quick)
    names = list(dict.fromkeys(r["fit"].family for r in rows))
    table = md_table(
        ["profile", "family", "RMS (pp)", "ABS (pp)", "REL (%)", "parameters", "gamma",
         "g", "at a bound"],
        [[f"{r['tissue'].replace('_', ' ')} {r['wavelength_nm']:g}", r["fit"].family,
          f"{r['fit'].errors['rms']:.3f}", f"{r['fit'].errors['abs']:.3f}",
          f"{r['fit'].errors.get('rel', float('nan')):.2f}",
          ", ".join(f"{k} {v:.4g}" for k, v in r["fit"].parameters.items()),
          f"{r['fit'].moments['gamma']:.3f}", f"{r['fit'].moments['g']:.3f}",
          ", ".join(r["fit"].at_bounds) or "-"] for r in rows])
    profiles = sorted({(r["tissue"], r["wavelength_nm"]) for r in rows})
    n_all = sum(len(db.wavelengths(t)) for t in db.tissues)
    left_out = ("" if len(profiles) == n_all else
                f" This quick run fits the experiments' {len(profiles)} cases only ("
                + ", ".join(f"{t.replace('_', ' ')} at {w:g} nm" for t, w in profiles)
                + f"), not all {n_all} measured profiles; the full report fits every one.")
    wins, ratios = {}, []
    for case in profiles:
        mine = [r["fit"] for r in rows if (r["tissue"], r["wavelength_nm"]) == case]
        best = min(mine, key=lambda f: f.errors["rms"])
        hg = next(f for f in mine if f.family == "hg")
        wins[best.family] = wins.get(best.family, 0) + 1
        ratios.append(best.errors["rms"] / hg.errors["rms"])
    ranking = sorted(names, key=lambda n: np.median(
        [r["fit"].errors["rms"] for r in rows if r["fit"].family == n]))
    median_rms = {n: float(np.median([r["fit"].errors["rms"] for r in rows
                                      if r["fit"].family == n])) for n in names}
    measured_range = {f"{t} {w:g}": profile_moments(db.profile(t, w)) for t, w in profiles}
    gam_in = [m["gamma"] for m in measured_range.values()]
    gam_done = [r["completed"]["gamma"] for r in rows]
    ctx.results["families"] = {
        "fits": [{"tissue": r["tissue"], "wavelength_nm": r["wavelength_nm"],
                  **r["fit"].to_dict(), "family": r["fit"].family,
                  "completed_moments": r["completed"]} for r in rows],
        "best_counts": wins, "best_over_hg_rms": ratios, "median_rms": median_rms,
        "measured_range_moments": measured_range,
    }
    text = [
        "## Beyond HG: analytic families fitted to every profile\n",
        f"Each family is truncated at the last measured angle and renormalised, and fitted by "
        f"RMS within its bounds from several starts (docs/method.md section 4.3); the other "
        f"metrics are at the same fit. {len(profiles)} profiles by "
        f"{len([n for n in names if n not in _PUBLISHED_ONLY])} families"
        + ("" if "mie" not in names else
           ", and the Mie suspension (a Mie series per trial) for the published cases") + ". "
        "gamma and g are the fitted family's over the whole sphere." + left_out + "\n",
        table,
        "Best family by RMS: " + ", ".join(f"{n} for {_plural(k, 'profile')}"
                                           for n, k in sorted(wins.items(), key=lambda x: -x[1]))
        + f". The best family's RMS error is {min(ratios):.2f} to {max(ratios):.2f} times HG's "
        f"(median {np.median(ratios):.2f}). By median RMS over the profiles the families rank "
        + ", ".join(f"{n} ({median_rms[n]:.3f})" for n in ranking) + " percentage points.\n",
        f"The measurements alone (over 0 to the last measured angle, normalised there) have "
        f"gamma from {min(gam_in):.2f} to {max(gam_in):.2f}; completed with a fitted family's "
        f"tail beyond that angle, gamma ranges from {min(gam_done):.2f} to {max(gam_done):.2f} "
        "over the families and profiles"
        + (": the tail beyond the measured range, which no measurement constrains, sets gamma"
           if max(gam_done) - min(gam_done) > 0.1 * np.mean(gam_done) else
           ", within 10 % of their mean: the measured range nearly fixes gamma")
        + " (results.json lists each completion).\n",
    ]
    text.append(_figure(ctx, db, rows))
    photons = REPORT_PHOTONS[bool(ctx.quick)] // 4
    tl = _two_layer(db, rows, photons, ctx.seed)
    ctx.results["families"]["two_layer"] = tl
    if tl is None:
        top, bottom, wl = TWO_LAYER
        text.append(f"The two-layer stack ({top} over {bottom} at {wl:g} nm) needs both "
                    "measured profiles, which this database does not hold.\n")
        return "\n".join(text)
    r = tl["runs"]
    keys = ("diffuse_reflectance", "transmittance", "absorbed")
    kinds = ("hg-fit", "family", "family-truncated")
    best_text = "; ".join(
        f"{t.replace('_', ' ')}: {b['family']} ("
        + ", ".join(f"{k} {v:.4g}" for k, v in b["parameters"].items()) + ")"
        for t, b in tl["best"].items())
    coeff = "; ".join(f"{c['tissue'].replace('_', ' ')} {1000 * c['thickness_mm']:g} um, n "
                      f"{c['n']:g}, mu_a {c['mu_a_per_mm']:g}/mm, mu_s {c['mu_s_per_mm']:g}/mm"
                      for c in tl["coefficients"])
    tab = md_table(
        ["tally", "measured"] + [f"{k} (z vs measured)" for k in kinds],
        [[k.replace("_", " "), f"{r['measured'][k]:.5f}"]
         + [f"{r[kind][k]:.5f} ({_z(r[kind], r['measured'], k):+.1f})" for kind in kinds]
         for k in keys])
    z = {kind: np.array([_z(r[kind], r["measured"], k) for k in keys]) for kind in kinds}

    def close(kind):
        return int(np.sum(np.abs(z[kind]) < 3))

    angle = {}
    for kind in kinds:
        a, sa, _ = r[kind]["t_by_angle"]
        m, sm, _ = r["measured"]["t_by_angle"]
        zz = (np.asarray(a) - np.asarray(m)) / np.hypot(sa, sm)
        angle[kind] = int(np.sum(np.abs(zz) < 3)), len(zz)
    text.append(
        f"The transport section's two-layer skin stack ({coeff}) at {photons} photons per "
        f"run, each layer scattering with its measured profile, with HG of its RMS-fitted g, "
        f"with its best family ({best_text}), and with that family truncated at the last "
        "measured angle and renormalised (the measured profile scatters nothing beyond it, so "
        "this control separates the family's shape inside the measured range from its tail); "
        "z is the difference from the measured run in standard errors:\n\n" + tab
        + f"\nOf the three totals, {close('family-truncated')} lie within 3 standard errors of "
        f"the measured run for the truncated best family, {close('family')} for the full family "
        f"and {close('hg-fit')} for HG; of the {angle['hg-fit'][1]} transmittance-by-angle bins, "
        f"{angle['family-truncated'][0]}, {angle['family'][0]} and {angle['hg-fit'][0]} "
        "respectively.\n")
    return "\n".join(text)


def _plural(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")
