"""The transport checked against independent references, for the report and the script.

The slab totals against adding-doubling (iadpython, Prahl's method) and van de Hulst's table,
the single-scattering limit against the measured bins (the transport meets the goniometer),
the energy balance of every run, the honesty of the standard errors (the spread of 20 seeds
against their reported error), and the two-layer stack with measured profiles against hg-fit.
Differences are in units of the run's standard error, ``(phasedb - reference) / se``.
"""

from __future__ import annotations

import math

import numpy as np

from ..transport import Layer, Sample, run

__all__ = ["SLABS", "VAN_DE_HULST", "validation_rows", "single_scattering", "seed_spread",
           "measured_vs_hg_fit", "transport_validation", "section_transport", "REPORT_PHOTONS",
           "SINGLE_SCATTERING_CASES", "TWO_LAYER", "TWO_LAYER_COEFFICIENTS", "TWO_LAYER_PHASES",
           "two_layer_text", "mcx_against_measured", "mcx_text", "MCX_CASE", "MCX_SLABS"]

#: Photons per run in the report (and in a --quick report).
REPORT_PHOTONS = {False: 1_000_000, True: 5_000}

# (albedo, optical thickness, g, slab index, slide index); the slide is glass above and below.
SLABS = [
    (0.9, 2.0, 0.75, 1.0, None),
    (0.5, 1.0, 0.0, 1.0, None),
    (0.99, 4.0, 0.9, 1.0, None),
    (0.9, 2.0, 0.75, 1.4, None),
    (0.5, 1.0, 0.0, 1.33, None),
    (0.95, 0.5, -0.5, 1.5, None),
    (0.99, 4.0, 0.9, 1.4, 1.5),
    (0.8, 10.0, 0.8, 1.4, None),
]

VAN_DE_HULST = {"R": 0.09739, "T": 0.66096}  # albedo 0.9, optical thickness 2, g 0.75, matched


def slab(albedo, tau, g, n=1.0, slide=None, mu_t=10.0) -> Sample:
    """A single HG slab of the given albedo, optical thickness and index (mm, mu_t per mm),
    optionally between glass slides 0.5 mm thick."""
    layers = [Layer(tau / mu_t, n, (1 - albedo) * mu_t, albedo * mu_t, f"hg:{g}")]
    if slide is not None:
        layers = [Layer(0.5, slide, 0.0, 0.0)] + layers + [Layer(0.5, slide, 0.0, 0.0)]
    return Sample(layers)


def adding_doubling(albedo, tau, g, n, slide):
    """iadpython's total reflectance and transmittance, 24 quadrature points (16 are off by
    about 1.5e-4 for a mismatched slab; 32 and more return nonsense)."""
    import iadpython

    s = iadpython.Sample(a=albedo, b=tau, g=g, n=n, n_above=slide or 1.0,
                         n_below=slide or 1.0, quad_pts=24)
    r, t = s.rt()[:2]
    return float(r), float(t)


def totals(d):
    """Total reflectance (specular + diffuse) and transmittance of a result dict."""
    return d["specular_reflectance"] + d["diffuse_reflectance"], d["transmittance"]


def validation_rows(photons: int, seed: int) -> list:
    """Total R (specular included) and T of each slab against adding-doubling (iadpython, 24
    quadrature points) and van de Hulst's table; without iadpython, van de Hulst's row only."""
    rows = []
    try:
        import iadpython  # the test extra: phasedb[test]

        slabs = SLABS if iadpython else []
    except ImportError:
        slabs = []
    for k, (a, b, g, n, slide) in enumerate(slabs):
        d = run(slab(a, b, g, n, slide), photons=photons, seed=seed + k).to_dict()
        r_ad, t_ad = adding_doubling(a, b, g, n, slide)
        r, t = totals(d)
        label = f"a={a} tau={b} g={g} n={n}" + (f" slides {slide}" if slide else "")
        rows.append(dict(case=label, reference="iadpython (24 pts)", R=r, R_se=d["diffuse_reflectance_se"],
                         R_ref=r_ad, T=t, T_se=d["transmittance_se"], T_ref=t_ad,
                         energy_residual=d["energy_residual"]))
    d = run(slab(0.9, 2.0, 0.75), photons=photons, seed=seed + 100).to_dict()
    r, t = totals(d)
    rows.append(dict(case="a=0.9 tau=2 g=0.75 n=1", reference="van de Hulst", R=r,
                     R_se=d["diffuse_reflectance_se"], R_ref=VAN_DE_HULST["R"], T=t,
                     T_se=d["transmittance_se"], T_ref=VAN_DE_HULST["T"],
                     energy_residual=d["energy_residual"]))
    for row in rows:
        row["R_diff_se"] = (row["R"] - row["R_ref"]) / row["R_se"]
        row["T_diff_se"] = (row["T"] - row["T_ref"]) / row["T_se"]
    return rows


#: The single-scattering check's profiles, where the database holds them.
SINGLE_SCATTERING_CASES = (("epidermis", 436.0), ("stratum_corneum", 436.0), ("epidermis", 546.0))

#: The two-layer stack's tissues (top, bottom) and wavelength.
TWO_LAYER = ("stratum_corneum", "epidermis", 436.0)


def _measured(db) -> list:
    return [(t, float(w)) for t in db.tissues for w in db.wavelengths(t)]


def _single_scattering_cases(db) -> list:
    """The preferred cases the database measures, else up to three of its measured profiles."""
    have = _measured(db)
    cases = [c for c in SINGLE_SCATTERING_CASES if c in have]
    return cases or have[:3]


def single_scattering(db, photons: int, seed: int) -> list:
    """tau = 1e-3, matched: transmitted scattered light per measurement bin vs the data."""
    out = []
    for tissue, wl in _single_scattering_cases(db):
        prof = db.profile(tissue, wl)
        edges = np.concatenate([[0.0], prof.theta_upper_deg])
        s = Sample([Layer(1e-3, 1.0, 0.0, 1.0, "measured", tissue=tissue, wavelength_nm=wl)],
                   angle_edges_deg=tuple(edges))
        d = run(s, photons=photons, seed=seed, db=db).to_dict()
        frac = np.asarray(d["transmittance_by_angle"]["fraction"])
        se = np.asarray(d["transmittance_by_angle"]["fraction_se"])
        expected = prof.bin_fractions * frac.sum()
        # A bin no photon reached has no batch spread: use its Poisson error instead.
        se = np.where(se > 0, se, np.sqrt(expected / photons))
        z = (frac - expected) / se
        out.append(dict(tissue=tissue, wavelength_nm=wl, chi2=float(np.sum(z**2)), dof=13,
                        max_abs_z=float(np.max(np.abs(z))), scattered=float(frac.sum())))
    return out


def seed_spread(photons: int, seeds: int = 20) -> dict:
    """Chi-square of the spread of 20 independent runs against their reported errors."""
    sample = slab(0.9, 2.0, 0.75, 1.4)
    runs = [run(sample, photons=photons, seed=1000 + s).to_dict() for s in range(seeds)]
    out = {}
    for key in ("diffuse_reflectance", "transmittance", "absorbed"):
        x = np.array([r[key] for r in runs])
        se = math.sqrt(np.mean([r[f"{key}_se"] ** 2 for r in runs]))
        out[key] = dict(chi2=float(np.sum((x - x.mean()) ** 2) / se**2), dof=seeds - 1)
    return out


#: The two-layer stack's layers: (tissue, thickness mm, refractive index, mu_a 1/mm,
#: mu_s 1/mm), top first (at the wavelength of :data:`TWO_LAYER`).
TWO_LAYER_COEFFICIENTS = ((TWO_LAYER[0], 0.02, 1.5, 0.5, 100.0),
                          (TWO_LAYER[1], 0.1, 1.34, 0.3, 30.0))
#: The phase functions the two-layer stack is traced with: the measured profile, HG of the
#: RMS-fitted g, and that HG truncated at the last measured angle and renormalised (the
#: control: measured against it is the profile's shape alone; it against hg-fit is the tail
#: beyond the measured range alone).
TWO_LAYER_PHASES = ("measured", "hg-fit", "hg-fit-truncated")


def measured_vs_hg_fit(photons: int, seed: int, db=None) -> dict | None:
    """The two-layer skin stack (:data:`TWO_LAYER`) with both layers measured, against both
    as hg-fit and as hg-fit-truncated; None when the database does not measure both tissues
    at that wavelength.

    Returns
    -------
    dict
        ``g_fit`` per layer; ``layers`` (the stack's coefficients); per tally
        (``diffuse_reflectance``, ``transmittance``, ``absorbed``) the three values with
        ``diff_se`` (measured - hg-fit), ``shape_diff_se`` (measured - hg-fit-truncated) and
        ``tail_diff_se`` (hg-fit-truncated - hg-fit), in standard errors of independent runs;
        ``transmittance_by_angle`` likewise per exit-angle bin.
    """
    top, bottom, wl = TWO_LAYER
    if db is not None and not {(top, wl), (bottom, wl)} <= set(_measured(db)):
        return None

    def stack(phase):
        return Sample([Layer(d, n, mua, mus, phase, tissue=t, wavelength_nm=wl)
                       for t, d, n, mua, mus in TWO_LAYER_COEFFICIENTS])

    # independent streams
    m, h, c = (run(stack(ph), photons=photons, seed=seed + k, db=db).to_dict()
               for k, ph in enumerate(TWO_LAYER_PHASES))

    def diff(a, b, sa, sb):
        return (np.asarray(a) - np.asarray(b)) / np.sqrt(np.asarray(sa) ** 2 + np.asarray(sb) ** 2)

    out = {"g_fit": [lay.get("g") for lay in h["layers"]],
           "theta_max_deg": [lay.get("theta_max_deg") for lay in c["layers"]],
           "layers": [dict(tissue=t, thickness_mm=d, n=n, mu_a_per_mm=mua, mu_s_per_mm=mus,
                           wavelength_nm=wl)
                      for t, d, n, mua, mus in TWO_LAYER_COEFFICIENTS]}
    for key in ("diffuse_reflectance", "transmittance", "absorbed"):
        se = {k: r[f"{key}_se"] for k, r in zip("mhc", (m, h, c))}
        out[key] = dict(measured=m[key], hg_fit=h[key], hg_fit_truncated=c[key],
                        diff_se=float(diff(m[key], h[key], se["m"], se["h"])),
                        shape_diff_se=float(diff(m[key], c[key], se["m"], se["c"])),
                        tail_diff_se=float(diff(c[key], h[key], se["c"], se["h"])))
    tm, th, tc = (r["transmittance_by_angle"] for r in (m, h, c))
    out["transmittance_by_angle"] = dict(
        edges_deg=tm["edges_deg"], measured=tm["fraction"], hg_fit=th["fraction"],
        hg_fit_truncated=tc["fraction"],
        diff_se=diff(tm["fraction"], th["fraction"], tm["fraction_se"], th["fraction_se"]),
        shape_diff_se=diff(tm["fraction"], tc["fraction"], tm["fraction_se"], tc["fraction_se"]))
    return out


#: The MCX comparison's profile and slabs: matched (n = 1), albedo 0.99, optical thickness
#: 0.1 (thin: mostly single scattering) and 1 (thickness mm, mu_a 1/mm, mu_s 1/mm).
MCX_CASE = ("epidermis", 436.0)
MCX_SLABS = {"thin": (0.01, 0.1, 9.9), "tau=1": (0.1, 0.1, 9.9)}


def mcx_against_measured(db, photons: int, seed: int, *, size: int = 1000) -> dict | None:
    """The MCX export, sampled as MCX reads it, against the transport's ``measured`` phase.

    The transport traces each slab of :data:`MCX_SLABS` with the profile's default table
    (``measured``), with MCX's reading of the default export (:meth:`MCXInverseCDF.table`,
    model linear-theta) and with MCX's reading of a ``model="linear-mu"`` export, all on
    the same seed and batches: differences are paired, in standard errors of the batch-wise
    differences. Transmittance by exit angle in 3-degree bins; R and T totals.

    Returns
    -------
    dict or None
        None when the database lacks :data:`MCX_CASE`.
    """
    from dataclasses import replace

    from ..export.formats import export_profile, read_export
    from ..phase.table import LookupTable

    tissue, wl = MCX_CASE
    if (tissue, wl) not in set(_measured(db)):
        return None
    prof = db.profile(tissue, wl)
    phases = {"measured": LookupTable.from_profile(prof)}
    for label, model in (("mcx", None), ("mcx-linear-mu", "linear-mu")):
        opts = {} if model is None else {"model": model}
        dist, _ = read_export(export_profile(prof, "mcx", size=size, **opts).text, "mcx")
        phases[label] = dist.table()
    out = {"tissue": tissue, "wavelength_nm": wl, "size": size, "photons": photons, "slabs": {}}
    for name, (d, mua, mus) in MCX_SLABS.items():
        res = {k: run(Sample([Layer(d, 1.0, mua, mus, ph)], angle_bins=30), photons=photons,
                      seed=seed, db=db) for k, ph in phases.items()}
        base = res["measured"]
        row = {"thickness_mm": d, "mu_a_per_mm": mua, "mu_s_per_mm": mus,
               "optical_thickness": (mua + mus) * d}
        for tally, key in (("diffuse_r", "R"), ("total_t", "T")):
            v, se = base.estimate(tally)
            row[key] = {"measured": float(v[0, 0]), "measured_se": float(se[0, 0])}
        edges = base.edges_deg
        angle = {"edges_deg": edges}
        for k in ("mcx", "mcx-linear-mu"):
            r = res[k]
            for tally, key in (("diffuse_r", "R"), ("total_t", "T")):
                v, _ = r.estimate(tally)
                dv, dse = replace(r, rows=r.rows - base.rows).estimate(tally)
                row[key][k] = float(v[0, 0])
                row[key][f"{k}_diff"] = float(dv[0, 0])
                row[key][f"{k}_diff_se"] = float(dse[0, 0])
            tv, _ = r.estimate("t_angle")
            bv, _ = base.estimate("t_angle")
            dv, dse = replace(r, rows=r.rows - base.rows).estimate("t_angle")
            with np.errstate(divide="ignore", invalid="ignore"):
                angle[k] = {"relative": np.where(bv[0] > 0, dv[0] / bv[0], np.nan),
                            "z": np.where(dse[0] > 0, dv[0] / dse[0], 0.0)}
        angle["measured"] = base.estimate("t_angle")[0][0]
        row["transmittance_by_angle"] = angle
        out["slabs"][name] = row
    return out


def mcx_text(mc) -> str:
    """The report's paragraph on the MCX export against the transport's ``measured``."""
    from .markdown import md_table

    thin, one = mc["slabs"]["thin"], mc["slabs"]["tau=1"]
    a = thin["transmittance_by_angle"]
    rows = []
    for k, label in (("mcx", "MCX, default export (linear-theta)"),
                     ("mcx-linear-mu", "MCX, linear-mu export")):
        z = np.asarray(a[k]["z"])
        rel = np.asarray(a[k]["relative"])
        rows.append([label, f"{100 * rel[0]:+.1f} % ({z[0]:+.1f})",
                     f"{100 * rel[1]:+.1f} % ({z[1]:+.1f})",
                     f"{int(np.sum(np.abs(z) >= 3))} of {z.size}",
                     f"{100 * one['R'][k + '_diff'] / one['R']['measured']:+.1f} % "
                     f"({one['R'][k + '_diff'] / one['R'][k + '_diff_se']:+.1f})",
                     f"{100 * one['T'][k + '_diff'] / one['T']['measured']:+.2f} % "
                     f"({one['T'][k + '_diff'] / one['T'][k + '_diff_se']:+.1f})"])
    return (
        f"MCX against the transport: the MCX export of {mc['tissue'].replace('_', ' ')} at "
        f"{mc['wavelength_nm']:g} nm ({mc['size']} values), sampled exactly as MCX reads it "
        "(its float32 vector, linear in cos theta at u (nphase - 1)) and carried by the "
        "transport, against the transport's `measured` phase, on the same random numbers "
        f"({mc['photons']:.0e} photons; differences in standard errors of the paired batches). "
        f"Matched slabs of albedo {thin['mu_s_per_mm'] / (thin['mu_a_per_mm'] + thin['mu_s_per_mm']):.2f}: "
        f"thin (optical thickness {thin['optical_thickness']:g}) for the shape, by exit angle, "
        f"and {one['optical_thickness']:g} for the totals, where MCX's forced 1/(n + 1) beyond "
        "62.5 deg shows.\n\n"
        + md_table(["phase", "T 0-3 deg vs measured (z)", "T 3-6 deg (z)",
                    "3-deg bins with |z| >= 3 (thin)", "R_d at tau 1 vs measured (z)",
                    "T at tau 1 (z)"], rows) + "\n")


def transport_validation(db, photons: int, seed: int) -> dict:
    """Every check above at ``photons`` per run (10x for the single-scattering limit)."""
    return {
        "photons": photons,
        "totals": validation_rows(photons, seed),
        "single_scattering": single_scattering(db, 10 * photons, seed),
        "seed_spread": seed_spread(max(photons // 50, 1000)),
        "measured_vs_hg_fit": measured_vs_hg_fit(photons, seed, db),
        "mcx_against_measured": mcx_against_measured(db, photons, seed),
    }


def section_transport(ctx) -> str:
    """The report's transport section, every sentence from this run's numbers."""
    from scipy.stats import chi2

    from .markdown import md_table

    photons = REPORT_PHOTONS[bool(ctx.quick)]
    res = transport_validation(ctx.db, photons, ctx.seed)
    ctx.results["transport_validation"] = res
    rows = res["totals"]
    table = md_table(
        ["slab", "reference", "R phasedb", "R reference", "R diff (se)", "T phasedb",
         "T reference", "T diff (se)", "energy residual"],
        [[r["case"], r["reference"], f"{r['R']:.5f} +- {r['R_se']:.5f}", f"{r['R_ref']:.5f}",
          f"{r['R_diff_se']:+.2f}", f"{r['T']:.5f} +- {r['T_se']:.5f}", f"{r['T_ref']:.5f}",
          f"{r['T_diff_se']:+.2f}", f"{r['energy_residual']:.1e}"] for r in rows])
    diffs = np.abs([[r["R_diff_se"], r["T_diff_se"]] for r in rows]).ravel()
    n_ad = sum(r["reference"].startswith("iadpython") for r in rows)
    within = int(np.sum(diffs < 3))
    worst_energy = max(abs(r["energy_residual"]) for r in rows)
    text = [
        "## Light through layers: the transport validated\n",
        f"phasedb's layered Monte Carlo (MCML's physics with phasedb's phase functions) at "
        f"{photons:.0e} photons per run against "
        + (f"adding-doubling (iadpython, 24 quadrature points) for {n_ad} HG slabs and " if n_ad
           else "(iadpython is not installed: `pip install 'phasedb[test]'` adds the "
                "adding-doubling comparison) ")
        + "van de Hulst's tabulated slab. R is the total reflectance (specular included); "
        "a difference is (phasedb - reference) / standard error.\n",
        table,
        f"{within} of {diffs.size} totals lie within 3 standard errors of their reference "
        f"(largest |difference| {diffs.max():.2f}); the energy balance closes to "
        f"{worst_energy:.1e} or better in every run.\n",
    ]
    ss = res["single_scattering"]
    text.append(
        "Single scattering ties the transport to the goniometer: a matched slab of optical "
        f"thickness 1e-3 ({10 * photons:.0e} photons) transmits, per measurement bin, the "
        "measured bin fractions within noise:\n\n"
        + md_table(["profile", "chi-square (13 bins)", "p", "largest z (abs)"],
                   [[f"{s['tissue']} {s['wavelength_nm']} nm", f"{s['chi2']:.1f}",
                     f"{chi2.sf(s['chi2'], s['dof']):.2f}", f"{s['max_abs_z']:.2f}"] for s in ss]))
    sp = res["seed_spread"]
    lo, hi = chi2.ppf([0.025, 0.975], 19)
    inside = [k for k, v in sp.items() if lo <= v["chi2"] <= hi]
    text.append(
        "Standard errors are honest: over 20 independent seeds the spread of each tally "
        "against its reported error gives chi-square "
        + ", ".join(f"{v['chi2']:.1f} ({k.replace('_', ' ')})" for k, v in sp.items())
        + f" on 19 degrees of freedom; {len(inside)} of {len(sp)} lie in the central 95 % "
        f"interval [{lo:.1f}, {hi:.1f}].\n")
    mh = res["measured_vs_hg_fit"]
    if mh is None:
        top, bottom, wl = TWO_LAYER
        text.append(f"The two-layer stack ({top} over {bottom} at {wl:g} nm) needs both "
                    "measured profiles, which this database does not hold.\n")
        return "\n".join(text)
    text.append(two_layer_text(mh))
    if res["mcx_against_measured"] is not None:
        text.append(mcx_text(res["mcx_against_measured"]))
    return "\n".join(text)


def two_layer_text(mh) -> str:
    """The report's two-layer paragraph from :func:`measured_vs_hg_fit`'s result."""
    from .markdown import md_table

    ta = np.asarray(mh["transmittance_by_angle"]["diff_se"], dtype=float)
    tc = np.asarray(mh["transmittance_by_angle"]["shape_diff_se"], dtype=float)
    stack = "; ".join(
        f"{lay['tissue'].replace('_', ' ')}: {1000 * lay['thickness_mm']:g} um, n "
        f"{lay['n']:g}, mu_a {lay['mu_a_per_mm']:g} /mm, mu_s {lay['mu_s_per_mm']:g} /mm "
        f"(optical thickness {(lay['mu_a_per_mm'] + lay['mu_s_per_mm']) * lay['thickness_mm']:g})"
        for lay in mh["layers"])
    keys = ("diffuse_reflectance", "transmittance", "absorbed")
    rd = mh["diffuse_reflectance"]
    tail_share = ((rd["hg_fit"] - rd["hg_fit_truncated"]) / (rd["hg_fit"] - rd["measured"])
                  if rd["hg_fit"] != rd["measured"] else float("nan"))
    cut = ", ".join(f"{t:g}" for t in dict.fromkeys(mh["theta_max_deg"]))
    return (
        f"Two layers at {TWO_LAYER[2]:g} nm, top first, between air (n 1) above and below "
        f"({stack}), each scattering with its measured profile, with HG of its RMS-fitted g "
        f"({', '.join(f'{g:.3f}' for g in mh['g_fit'])}), and with that HG truncated at the "
        f"last measured angle ({cut} deg) and renormalised: the fit's own model, the control "
        "that separates the two ways the measured profile differs from HG. The measured "
        "profile scatters nothing beyond its last measured angle, so a single event never "
        "sends light backward, while HG covers the sphere: measured against the truncated HG "
        "is the profile's shape within the measured range alone, the truncated HG against HG "
        "the missing tail alone.\n\n"
        + md_table(["tally", "measured", "hg-fit-truncated", "hg-fit",
                    "measured - hg-fit (se)", "shape: measured - truncated (se)",
                    "tail: truncated - hg-fit (se)"],
                   [[k.replace("_", " "), f"{mh[k]['measured']:.5f}",
                     f"{mh[k]['hg_fit_truncated']:.5f}", f"{mh[k]['hg_fit']:.5f}",
                     f"{mh[k]['diff_se']:+.1f}", f"{mh[k]['shape_diff_se']:+.1f}",
                     f"{mh[k]['tail_diff_se']:+.1f}"] for k in keys])
        + f"\nOf the diffuse reflectance's difference between the measured profile and hg-fit, "
        f"the missing tail accounts for {100 * tail_share:.0f} % and the profile's shape within "
        f"the measured range for {100 * (1 - tail_share):+.0f} %. "
        f"By exit angle, the measured profile transmits more than hg-fit in "
        f"{int(np.sum(ta > 0))} of {ta.size} bins ({int(np.sum(np.abs(ta) >= 3))} of them by 3 "
        f"standard errors or more), and more than the truncated HG in {int(np.sum(tc > 0))} "
        f"({int(np.sum(np.abs(tc) >= 3))} by 3 or more).\n")
