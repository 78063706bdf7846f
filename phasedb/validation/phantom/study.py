"""The phantom-sheet study: every sheet traced and rendered, its Markdown and its numbers.

:func:`run_phantom` traces every case of :data:`~.sheets.CASES` at the separations and over
the optical-thickness sweep (:mod:`.tallies`) and, when Mitsuba is there, renders the
separations in both views (:mod:`.render`); :func:`phantom_markdown` writes the section
"Phantom sheets" from that run's numbers (the report's section and ``phasedb phantom``'s
``index.md`` are the same text); :func:`write_phantom` is the command's body.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...foundation.errors import ParameterError
from ...foundation.jsonable import to_jsonable
from ...measured.store import atomic_write
from ..markdown import md_table
from .render import (
    DEFAULT_PASSES,
    DEFAULT_RESOLUTION,
    DEFAULT_SPP,
    VIEWS,
    RenderUnavailable,
    mean_difference,
    mitsuba_available,
    phase_plugin,
    render_sheet,
    select_variant,
)
from .sheets import (
    CASES,
    METHOD_LABELS,
    METHOD_SHORT,
    METHODS,
    MU_A_PER_UNIT,
    MU_S_PER_UNIT,
    N_AMBIENT,
    N_SHEET,
    OPTICAL_THICKNESSES,
    SEPARATIONS,
    available_cases,
    check_separations,
    optical_thickness,
    sheet_phases,
    sheet_seed,
    thickness_for,
)
from .crosscheck import CHECK_EDGES_DEG, CHECK_THICKNESS, radiance_check
from .tallies import SIGNIFICANT_Z, transport_sheet

__all__ = ["DEFAULT_PHOTONS", "DEFAULT_SEED", "PhantomStudy", "run_phantom", "phantom_markdown",
           "write_phantom", "report_section"]

#: Photons per sheet and method of ``phasedb phantom``.
DEFAULT_PHOTONS = 1_000_000
DEFAULT_SEED = 15
_TALLY_NAMES = {"diffuse_reflectance": "diffuse reflectance", "transmittance": "transmittance"}
#: Which transport tally each view's image brightness follows.
_VIEW_TALLY = {"back": "transmittance", "front": "diffuse_reflectance"}


def _check_count(value, name, lo=1):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ParameterError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


@dataclass
class RenderSet:
    """The renders of one case, thickness and view: method -> RenderedSheet."""

    tissue: str
    wavelength_nm: float
    thickness: float
    view: str
    renders: dict

    def difference(self, other: str):
        """``(measured - other frame mean, its standard error, z, relative to other)``."""
        d, se = mean_difference(self.renders["measured"], self.renders[other])
        base = self.renders[other].mean()[0]
        return d, se, d / se if se > 0 else float("inf") * np.sign(d), d / base if base else float("nan")

    def to_dict(self) -> dict:
        out = {"tissue": self.tissue, "wavelength_nm": self.wavelength_nm, "thickness": self.thickness,
               "view": self.view, "frame_mean": {}, "differences": {}}
        for m, r in self.renders.items():
            v, se = r.mean()
            out["frame_mean"][m] = {"value": v, "se": se, "seconds": r.seconds, "seeds": r.seeds}
        for o in METHODS[1:]:
            d, se, z, rel = self.difference(o)
            out["differences"][o] = {"difference": d, "se": se, "z": z, "relative": rel,
                                     "significant": bool(abs(z) >= SIGNIFICANT_Z)}
        return out


@dataclass
class PhantomStudy:
    """Everything one phantom run computed."""

    photons: int
    seed: int
    separations: tuple
    optical_thicknesses: tuple
    cases: list = field(default_factory=list)  # dicts: phases, sheets, sweep
    renders: list = field(default_factory=list)  # RenderSet
    render_settings: dict = field(default_factory=dict)
    render_note: str = ""
    checks: list = field(default_factory=list)  # RadianceCheck: Mitsuba against the transport
    missing: list = field(default_factory=list)  # published cases the database does not hold

    def to_dict(self) -> dict:
        albedo = MU_S_PER_UNIT / (MU_S_PER_UNIT + MU_A_PER_UNIT)
        return {
            "coefficients": {"mu_s_per_unit": MU_S_PER_UNIT, "mu_a_per_unit": MU_A_PER_UNIT,
                             "albedo": albedo, "n_sheet": N_SHEET, "n_ambient": N_AMBIENT,
                             "transport_length_unit": "mm"},
            "photons": self.photons,
            "seed": self.seed,
            "significant_z": SIGNIFICANT_Z,
            "separations": list(self.separations),
            "missing_cases": [list(c) for c in self.missing],
            "optical_thicknesses": list(self.optical_thicknesses),
            "cases": [
                {"tissue": c["phases"].tissue, "wavelength_nm": c["phases"].wavelength_nm,
                 "g_fit": c["phases"].g_fit, "g_lit": c["phases"].g_lit,
                 "sheets": [s.to_dict() for s in c["sheets"]],
                 "sweep": [s.to_dict() for s in c["sweep"]]}
                for c in self.cases
            ],
            "renders": {"settings": self.render_settings, "note": self.render_note,
                        "images": [r.to_dict() for r in self.renders],
                        "radiance_check": [c.to_dict() for c in self.checks]},
        }


def run_phantom(db=None, *, photons: int = DEFAULT_PHOTONS, seed: int = DEFAULT_SEED, render=None,
                resolution: int = DEFAULT_RESOLUTION, spp: int = DEFAULT_SPP,
                passes: int = DEFAULT_PASSES, separations=SEPARATIONS,
                optical_thicknesses=OPTICAL_THICKNESSES, cases=None, threads=None,
                variant=None, progress: bool = False) -> PhantomStudy:
    """Trace (and render) every phantom sheet.

    Parameters
    ----------
    db : PhaseDB, optional
        Default: the shipped database.
    photons : int
        Photon packets per sheet and method.
    seed : int
        Seed of every transport run and render (the same seed gives the same numbers).
    render : bool or None
        True: render (a :class:`~.render.RenderUnavailable` error without Mitsuba); False:
        transport only; None: render when Mitsuba loads, else say how to get the images.
    resolution, spp, passes : int
        Render width = height in pixels, samples per pixel per pass, independent passes (>= 2
        for the standard errors).
    separations, optical_thicknesses : sequence of float
        Sheet thicknesses (length units) traced and rendered; optical thicknesses of the sweep.
    cases : sequence of (tissue, wavelength_nm), optional
        Default: the published cases (:data:`~.sheets.CASES`) the database measures.
    threads : int, optional
        Transport threads (default: all numba may use).
    variant : str, optional
        Mitsuba variant (default: llvm_ad_mono, else scalar_rgb).
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    PhantomStudy
    """
    from tqdm import tqdm

    from ...database.db import PhaseDB

    photons = _check_count(photons, "photons", 1)
    if photons < 100:
        raise ParameterError(f"photons = {photons} is too few for standard errors from the "
                             "transport's 20 batches; give at least 100")
    seed = _check_count(seed, "seed", 0)
    separations = check_separations(separations)
    taus = check_separations(optical_thicknesses)
    resolution = _check_count(resolution, "resolution")
    spp = _check_count(spp, "spp")
    passes = _check_count(passes, "passes", 2)
    db = PhaseDB.open() if db is None else db
    held = available_cases(db)
    cases = held if cases is None else tuple(cases)
    study = PhantomStudy(photons, seed, separations, taus, missing=[c for c in CASES if c not in held])
    note = ""
    if render is None or render:
        try:
            variant = select_variant(variant)
        except RenderUnavailable as exc:
            if render:
                raise
            note = str(exc)
            render = False
        else:
            render = True
    study.render_note = note
    phases = [sheet_phases(db, t, w) for t, w in cases]
    n_steps = len(phases) * (len(separations) + len(taus)) + \
        (len(phases) * (len(separations) * len(VIEWS) + 1) if render else 0)
    bar = tqdm(total=n_steps, desc="phasedb phantom", unit="sheet", disable=not progress, leave=False)
    with bar:
        for ph in phases:
            sheets, sweep = [], []
            for d in separations:
                sheets.append(transport_sheet(ph, d, photons=photons, seed=seed, db=db, threads=threads))
                bar.update()
            for tau in taus:
                sweep.append(transport_sheet(ph, thickness_for(tau), photons=photons, seed=seed, db=db,
                                             threads=threads))
                bar.update()
            study.cases.append({"phases": ph, "sheets": sheets, "sweep": sweep})
        if render:
            study.render_settings = {"variant": variant, "resolution": resolution, "spp": spp,
                                     "passes": passes}
            for ph in phases:
                plugins = {m: phase_plugin(ph, m) for m in METHODS}  # one export per case
                for d in separations:
                    for view in VIEWS:
                        seeds = [sheet_seed(seed, "render", ph.tissue, ph.wavelength_nm, d, view, p)
                                 for p in range(passes)]
                        renders = {m: render_sheet(plugins[m], d, view, resolution=resolution,
                                                   spp=spp, seeds=seeds, variant=variant)
                                   for m in METHODS}
                        study.renders.append(RenderSet(ph.tissue, ph.wavelength_nm, d, view, renders))
                        bar.update()
                study.checks.extend(radiance_check(ph, photons=photons, seed=seed, variant=variant,
                                                   db=db, threads=threads))
                bar.update()
    return study


# -- Markdown -------------------------------------------------------------------------------
def _pm(v, se, digits=4):
    return f"{v:.{digits}f} ± {se:.{digits}f}"


def _zf(z):
    return f"{z:+.1f}" if np.isfinite(z) else ("+inf" if z > 0 else "-inf")


def _label(ph):
    return ph.label


def _table_values(study):
    head = (["tissue, wavelength", "d", "tau"] + [f"R_d {METHOD_SHORT[m]}" for m in METHODS]
            + [f"T {METHOD_SHORT[m]}" for m in METHODS])
    rows = []
    for c in study.cases:
        for s in c["sheets"]:
            row = [_label(c["phases"]), f"{s.thickness:g}", f"{s.optical_thickness:.2f}"]
            for key in ("diffuse_reflectance", "transmittance"):
                row += [_pm(*s.value(m, key)) for m in METHODS]
            rows.append(row)
    return head, rows


def _table_differences(study):
    others = METHODS[1:]
    head = (["tissue, wavelength", "d"] + [f"dR_d vs {METHOD_SHORT[o]} (z)" for o in others]
            + [f"dT vs {METHOD_SHORT[o]} (z)" for o in others]
            + [f"T by angle vs {METHOD_SHORT[others[0]]}: max abs z (bins >= 3)"]
            + [f"vs {METHOD_SHORT[o]}" for o in others[1:]])
    rows = []
    for c in study.cases:
        for s in c["sheets"]:
            row = [_label(c["phases"]), f"{s.thickness:g}"]
            for key in ("diffuse_reflectance", "transmittance"):
                for o in METHODS[1:]:
                    d, se, z = s.difference(o, key)
                    row.append(f"{d:+.4f} ({_zf(z)})")
            for o in METHODS[1:]:
                _, _, z = s.angle_difference(o)
                z = np.abs(z[np.isfinite(z)])
                row.append(f"{z.max():.1f} ({int(np.sum(z >= SIGNIFICANT_Z))} of {s.edges_deg.size - 1})"
                           if z.size else "n/a")
            rows.append(row)
    return head, rows


def _sweep_sentence(c):
    ph = c["phases"]
    parts = []
    for o in METHODS[1:]:
        for key in ("transmittance", "diffuse_reflectance"):
            d = np.array([s.difference(o, key) for s in c["sweep"]])
            tau = np.array([s.optical_thickness for s in c["sweep"]])
            sig = np.abs(d[:, 2]) >= SIGNIFICANT_Z
            k = int(np.argmax(np.abs(d[:, 0])))
            where = (f"significant at {int(sig.sum())} of {sig.size} optical thicknesses"
                     + (f" (the smallest of them {tau[sig].min():.2f})" if sig.any() else ""))
            parts.append(f"{_TALLY_NAMES[key]} vs {METHOD_LABELS[o]} is {where}, largest "
                         f"{d[k, 0]:+.4f} (z = {_zf(d[k, 2])}) at tau = {tau[k]:.2f}")
    return f"- {ph.label}: " + "; ".join(parts) + ".\n"


def _render_sentences(study):
    out = []
    for c in study.cases:
        ph = c["phases"]
        by_d = {s.thickness: s for s in c["sheets"]}
        for view in VIEWS:
            sets = [r for r in study.renders if r.tissue == ph.tissue and r.wavelength_nm == ph.wavelength_nm
                    and r.view == view]
            bits, agree, n = [], 0, 0
            for r in sets:
                for o in METHODS[1:]:
                    d, se, z, rel = r.difference(o)
                    td = by_d[r.thickness].difference(o, _VIEW_TALLY[view])
                    n += 1
                    agree += int(np.sign(d) == np.sign(td[0]))
                    if o == "hg-fit":
                        bits.append(f"d = {r.thickness:g}: {rel:+.1%} (z = {_zf(z)})")
            out.append(
                f"- {ph.label}, {view}-lit: the measured sheet's frame mean against HG-fit is "
                + ", ".join(bits) + f"; the sign matches the transport's {_TALLY_NAMES[_VIEW_TALLY[view]]} "
                f"difference in {agree} of {n} comparisons (every HG).\n"
            )
    return "".join(out)


def _check_text(study):
    """The table of Mitsuba against the transport and its one-sentence verdict."""
    if not study.checks:
        return ""
    rows = [[f"{c.tissue.replace('_', ' ')}, {c.wavelength_nm:g} nm", METHOD_SHORT[c.method], c.side,
             _pm(c.transport, c.transport_se, 5), _pm(c.mitsuba, c.mitsuba_se, 5), _zf(c.z)]
            for c in study.checks]
    z = np.array([c.z for c in study.checks])
    a = study.checks[0].alpha_deg
    return (
        f"Mitsuba against the transport: a wide sheet of thickness {CHECK_THICKNESS:g} under a "
        "collimated beam at normal incidence, seen by an orthographic camera at "
        f"{a:g} deg from the normal, sends out the radiance L = T(alpha) / cos(alpha) per unit "
        "irradiance, T(alpha) being the transport's scattered fraction per steradian in the bin "
        f"{CHECK_EDGES_DEG[0]:g}-{CHECK_EDGES_DEG[1]:g} deg (for the measured profile the "
        "transport is given the linear-mu table, the model of the exported tabphase). Of "
        f"{z.size} comparisons, {int(np.sum(np.abs(z) < 2))} agree within 2 and "
        f"{int(np.sum(np.abs(z) < 3))} within 3 combined standard errors (largest |z| "
        f"{np.max(np.abs(z)):.2f}).\n\n"
        + md_table(["tissue, wavelength", "phase", "side", "L transport", "L Mitsuba", "z"], rows)
    )


def _tail_sentence(study) -> str:
    """How much of the measured-minus-HG-fit difference the truncation alone accounts for."""
    shares = {}
    for key in ("diffuse_reflectance", "transmittance"):
        num = den = 0.0
        for c in study.cases:
            for s in c["sheets"]:
                full = s.difference("hg-fit", key)[0]
                shape = s.difference("hg-fit-truncated", key)[0]
                num += abs(full - shape)
                den += abs(full)
        shares[key] = num / den if den > 0 else float("nan")
    return (
        "The measured profile scatters nothing beyond its last measured angle; HG-fit covers "
        "the sphere. The control splits each difference against HG-fit into the missing tail "
        "(HG-fit-trunc minus HG-fit) and the profile's shape within the measured range "
        "(measured minus HG-fit-trunc): summed over the sheets, the tail accounts for "
        f"{shares['diffuse_reflectance']:.0%} of the size of the diffuse-reflectance "
        f"differences and {shares['transmittance']:.0%} of the transmittance differences; "
        "the rest is the shape.\n"
    )


def _closing(study):
    """The closing summary: counts of significant differences and where they are largest
    (the differences themselves are in the table above, not repeated here)."""
    counts = {o: [0, 0] for o in METHODS[1:]}
    rel = {}
    for c in study.cases:
        ph = c["phases"]
        for s in c["sheets"]:
            for key in ("diffuse_reflectance", "transmittance"):
                for o in METHODS[1:]:
                    z = s.difference(o, key)[2]
                    counts[o][0] += int(abs(z) >= SIGNIFICANT_Z)
                    counts[o][1] += 1
            d, se, z = s.difference("hg-fit", "transmittance")
            rel.setdefault(ph.tissue, []).append(abs(d) / s.value("hg-fit", "transmittance")[0])
    worst = max(rel, key=lambda t: np.mean(rel[t]))
    summary = (
        f"Against HG with the RMS-fitted g, {counts['hg-fit'][0]} of {counts['hg-fit'][1]} "
        f"(sheet, tally) differences are significant (|z| >= {SIGNIFICANT_Z:g}); against the "
        f"literature g, {counts['hg-lit'][0]} of {counts['hg-lit'][1]}; against the control, "
        f"HG-fit truncated at the last measured angle, {counts['hg-fit-truncated'][0]} of "
        f"{counts['hg-fit-truncated'][1]}. The mean relative "
        f"transmittance difference against HG-fit over the four thicknesses is largest for "
        f"{worst.replace('_', ' ')} ("
        + ", ".join(f"{t.replace('_', ' ')} {np.mean(v):.1%}" for t, v in rel.items()) + ").\n"
        + _tail_sentence(study)
    )
    if study.renders:
        bits = []
        for view in VIEWS:
            sets = [r for r in study.renders if r.view == view]
            for o in METHODS[1:]:
                z = np.array([r.difference(o)[2] for r in sets])
                bits.append(f"{view}-lit against {METHOD_SHORT[o]} in "
                            f"{int(np.sum(np.abs(z) >= SIGNIFICANT_Z))} of {z.size}")
        summary += ("In the renders, the measured sheet's frame mean differs significantly "
                    "(|z| >= 3) " + ", ".join(bits) + " sheets.")
        if study.checks:
            z = np.abs([c.z for c in study.checks])
            summary += (f" Mitsuba's radiance and the transport's agree within 3 standard errors "
                        f"in {int(np.sum(z < 3))} of {z.size} checks.")
        summary += "\n"
    return summary


def phantom_markdown(study: PhantomStudy, figure) -> str:
    """The section "Phantom sheets" of ``study``; ``figure(draw, name, caption)`` saves the
    figure ``draw()`` makes and returns its Markdown
    (:meth:`phasedb.validation.report.ReportContext.figure`, which calls ``draw`` only when it
    draws figures)."""
    from functools import partial

    def plot(name, *args, **kw):  # matplotlib is imported only when a figure is drawn
        from .figures import plot_angle_curves, plot_renders, plot_sweep

        return {"plot_angle_curves": plot_angle_curves, "plot_renders": plot_renders,
                "plot_sweep": plot_sweep}[name](*args, **kw)

    taus = ", ".join(f"{optical_thickness(d):.2f}" for d in study.separations)
    albedo = MU_S_PER_UNIT / (MU_S_PER_UNIT + MU_A_PER_UNIT)
    missing = "".join(f"The published case {t.replace('_', ' ')} at {w:g} nm is not in this "
                      "database; its sheets are left out.\n\n" for t, w in study.missing)
    if not study.cases:
        names = ", ".join(f"{t.replace('_', ' ')} {w:g} nm" for t, w in CASES)
        return ("## Phantom sheets\n\nThe phantom sheets compare the measured profile with HG "
                f"of the literature g, known for the published cases ({names}); this database "
                "holds none of them, so there are no sheets to trace.\n")
    parts = [
        "## Phantom sheets\n\n" + missing +
        "The paper's last experiment, rebuilt with the transport and Mitsuba 3. Sheets of "
        f"thickness d = {', '.join(f'{d:g}' for d in study.separations)} length units, scattering "
        f"coefficient {MU_S_PER_UNIT:g} and absorption coefficient {MU_A_PER_UNIT:g} per length "
        f"unit (albedo {albedo:.3f}; optical thickness {taus}), refractive index {N_SHEET:g} in a "
        f"medium of index {N_AMBIENT:g}; each scatters with the measured profile, with HG of the "
        "RMS-fitted g truncated at the last measured angle and renormalised (HG-fit-trunc: the "
        "fit's own model, the control that separates the profile's shape from its missing "
        "tail beyond that angle), with that HG over the whole sphere (HG-fit) and with HG of "
        "the literature g (HG-lit). The transport traces "
        f"{study.photons} photon packets per sheet and method (pencil beam at normal incidence; "
        "seed "
        f"{study.seed}); the runs of a sheet share seed and batches, and differences "
        "(measured minus HG) are estimated batch by batch, in standard errors z; "
        f"|z| >= {SIGNIFICANT_Z:g} is called significant. R_d is the diffuse reflectance, T "
        "the total transmittance (unscattered beam included).\n\n"
        + md_table(["tissue, wavelength", "g fit", "g lit"],
                   [[_label(c["phases"]), f"{c['phases'].g_fit:.3f}", f"{c['phases'].g_lit:.3f}"]
                    for c in study.cases]),
        "\n" + md_table(*_table_values(study)),
        "\nDifferences, measured minus HG (z in brackets; by angle: the largest |z| over the "
        "exit-angle bins of the transmittance, and how many bins reach "
        f"{SIGNIFICANT_Z:g}):\n\n" + md_table(*_table_differences(study)),
    ]
    for c in study.cases:
        ph = c["phases"]
        draw = partial(plot, "plot_angle_curves", c["sheets"], title=ph.label)
        parts.append("\n" + figure(draw, f"phantom_angle_{ph.tissue}_{ph.wavelength_nm:g}",
                                   f"Transmittance by exit angle, {ph.label}: measured against the HG "
                                   "(bands: two standard errors)"))
    draw = partial(plot, "plot_sweep", {c["phases"].label: c["sweep"] for c in study.cases})
    span = f"{min(study.optical_thicknesses):g} to {max(study.optical_thicknesses):g}"
    parts.append(
        f"\n### Optical-thickness sweep ({span})\n\n"
        + "".join(_sweep_sentence(c) for c in study.cases) + "\n"
        + figure(draw, "phantom_sweep", "Measured minus HG (dotted: HG-fit-trunc, solid: HG-fit, "
                 "dashed: HG-lit) in "
                 "transmittance and diffuse reflectance against optical thickness (error bars two "
                 "standard errors)")
    )
    parts.append("\n### Rendered sheets\n\n")
    if study.renders:
        st = study.render_settings
        parts.append(
            f"Mitsuba 3 (`{st['variant']}`, `volpath`), {st['resolution']} x {st['resolution']} pixels, "
            f"{st['passes']} passes of {st['spp']} samples per pixel with independent seeds (their "
            "spread is each pixel's standard error); `tabphase` with phasedb's exported values "
            "against `hg`. Back-lit: a checkerboard area light behind the sheet; front-lit: a broad "
            "area light behind the camera. The renders of one thickness share one exposure "
            "(white = the 99.5th percentile of their pixels); the difference columns are "
            "measured minus HG over that white level, averaged over 4 x 4 pixel squares (the renders "
            "themselves are shown unsmoothed).\n\n" + _render_sentences(study) + "\n"
            + _check_text(study) + "\n"
        )
        for c in study.cases:
            ph = c["phases"]
            for view in VIEWS:
                rows = [(r.thickness, {m: r.renders[m].image for m in METHODS}) for r in study.renders
                        if r.tissue == ph.tissue and r.wavelength_nm == ph.wavelength_nm and r.view == view]
                labels = {m: METHOD_SHORT[m] + ("" if ph.g(m) is None else f" (g = {ph.g(m):.3f})")
                          for m in METHODS}
                draw = partial(plot, "plot_renders", rows, title=f"{ph.label}, {view}-lit",
                               labels=labels)
                parts.append(figure(draw, f"phantom_render_{view}_{ph.tissue}_{ph.wavelength_nm:g}",
                                    f"Rendered sheets, {ph.label}, {view}-lit") + "\n")
    else:
        parts.append("No images in this run: " + _render_advice(study) + ".\n")
    parts.append("\n### Closing note\n\n" + _closing(study))
    return "".join(parts)


def _render_advice(study) -> str:
    """Why a run has no renders and the one way to get them that fits this installation."""
    if study.render_note:  # Mitsuba missing, or none of its variants loads: the note says which
        return f"{study.render_note}; then `phasedb phantom --out DIR` renders them"
    how = "`phasedb phantom --out DIR` renders them"
    if not mitsuba_available():
        how += " once Mitsuba 3 is installed (`pip install 'phasedb[mitsuba]'`)"
    return ("rendering was switched off (a quick report draws none, nor does "
            f"`phasedb phantom --no-render`); {how}")


# -- entry points -----------------------------------------------------------------------------
def write_phantom(out_dir="phasedb-phantom", *, db=None, progress: bool = False, **kw) -> dict:
    """Run the study and write ``index.md``, its figures and ``phantom.json`` into ``out_dir``.

    Keyword arguments go to :func:`run_phantom`. Returns the contents of ``phantom.json``.
    """
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"cannot create folder {out}: {exc.strerror}; choose another --out") from None
    study = run_phantom(db, progress=progress, **kw)
    figures = []

    def figure(draw, name, caption):
        from ..figures import figure_of

        fig = figure_of(draw)
        path = out / f"{name}.png"
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None}))
        plt.close(fig)
        figures.append({"file": path.name, "caption": caption})
        return f"![{caption}]({path.name})\n\n*Figure: {caption}*\n"

    text = "# phasedb phantom sheets\n\n" + phantom_markdown(study, figure)
    results = study.to_dict()
    results["figures"] = figures
    atomic_write(out / "index.md", lambda tmp: tmp.write_text(text))
    atomic_write(out / "phantom.json",
                 lambda tmp: tmp.write_text(json.dumps(to_jsonable(results), indent=1, allow_nan=False)))
    return results


#: Photons per sheet and method in the report (quick: for tests).
REPORT_PHOTONS = 200_000
REPORT_QUICK_PHOTONS = 2_000
#: Render size of the report (smaller than the command's).
REPORT_RESOLUTION = 96
REPORT_SPP = 32


def report_section(ctx) -> str:
    """The report's section "Phantom sheets" (renders when Mitsuba loads and not ``quick``)."""
    kw = {"photons": REPORT_QUICK_PHOTONS, "render": False, "optical_thicknesses": (0.1, 10.0),
          "threads": 1} \
        if ctx.quick else {"photons": REPORT_PHOTONS, "render": None,
                           "resolution": REPORT_RESOLUTION, "spp": REPORT_SPP}
    study = run_phantom(ctx.db, seed=ctx.seed, **kw)
    text = phantom_markdown(study, ctx.figure)
    ctx.results["phantom"] = study.to_dict()
    if study.renders:  # Mitsuba is installed: a spectral sheet through the phasedb plugin
        from .spectral import report_subsection

        more, ctx.results["phantom"]["spectral"] = report_subsection(ctx.db, ctx.figure,
                                                                    seed=ctx.seed)
        text += more
    return text
