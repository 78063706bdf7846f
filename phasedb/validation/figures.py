"""Figures (matplotlib, Agg backend). Each function returns ``(fig, ax)`` and accepts ``ax=``.

Nothing here writes files: callers (cli.py, report.py) save the returned figures. Legends name
what a curve is in words (:func:`phasedb.validation.experiments.sampler_label`), never a code
name.

* :func:`plot_cumulative` - measured cumulative points and each sampler's cumulative curve;
* :func:`plot_btdf` - BTDF per bin (Cartesian, log scale), data and sampled, from an
  :func:`phasedb.validation.experiments.run_samplers` result;
* :func:`plot_btdf_polar` - the same BTDF as a polar scattering diagram in the plane of
  incidence (mirrored to both sides of the normal);
* :func:`plot_tradeoff` - the speed-against-error study of the table samplers;
* :func:`plot_wavelength_sweep` - the cumulative at each measured angle across wavelength,
  the angle on a colour bar;
* :func:`plot_loo` - leave-one-wavelength-out errors per method.
"""

from __future__ import annotations

import math
from typing import Mapping

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["figure_of", "plot_cumulative", "plot_btdf", "plot_btdf_polar", "plot_tradeoff",
           "plot_wavelength_sweep", "plot_loo", "plot_exit_angles"]

_STYLES = ["-", "--", "-.", ":"]


def figure_of(draw):
    """The figure of ``draw``: a figure, or a function of no arguments returning a figure or
    ``(fig, axes)`` (called here: a report that draws no figures never calls it)."""
    made = draw() if callable(draw) else draw
    return made[0] if isinstance(made, tuple) else made


def _new(ax, **kw):
    if ax is not None:
        return ax.figure, ax
    fig = plt.figure(figsize=(6.4, 4.4), dpi=110)
    return fig, fig.add_subplot(1, 1, 1, **kw)


def _title(result_or_profile):
    t = getattr(result_or_profile, "tissue", None)
    w = getattr(result_or_profile, "wavelength_nm", None)
    if t is None and isinstance(result_or_profile, Mapping):
        t, w = result_or_profile.get("tissue"), result_or_profile.get("wavelength_nm")
    return f"{str(t).replace('_', ' ')}, {w:g} nm" if t is not None else ""


def _label(name, info) -> str:
    from .experiments import sampler_label

    return sampler_label(name, info if isinstance(info, Mapping) else {})


def plot_cumulative(profile, samplers: Mapping, *, ax=None, points: int = 2000):
    """Cumulative fraction vs polar angle: the measured points and each sampler's curve.

    Each sampler's curve is its exact cdf (no sampling) renormalised over the measured
    range, ``cdf(theta) / cdf(theta_max)``, as the goniometer sees it after discarding
    samples beyond ``theta_max``.

    Parameters
    ----------
    profile : Profile
        The measured points (markers, including the origin).
    samplers : mapping
        ``{name: distribution}`` or ``{name: (distribution, info)}``; each needs ``cdf``.
        The legend names each curve from its info (kind, method, size, g and its source).
    ax : matplotlib Axes, optional
    points : int
        Angles per curve.

    Returns
    -------
    (Figure, Axes)
    """
    fig, ax = _new(ax)
    tmax = profile.theta_max
    th = np.linspace(0.0, tmax, points)
    for k, (name, entry) in enumerate(samplers.items()):
        dist, info = entry if isinstance(entry, tuple) else (entry, {})
        c = np.asarray(dist.cdf(th), dtype=float)
        c = c / float(dist.cdf(tmax))
        ax.plot(np.degrees(th), 100 * c, _STYLES[k % 4], lw=1.4, label=_label(name, info))
    ax.plot(np.concatenate([[0.0], profile.theta_upper_deg]),
            100 * np.concatenate([[0.0], profile.cumulative]), "ko", ms=4,
            label="measured", zorder=5)
    ax.set_xlabel("polar angle theta (deg)")
    ax.set_ylabel("cumulative fraction within theta (%)")
    ax.set_xlim(0, np.degrees(tmax))
    ax.set_ylim(0, 101)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"Cumulative profile: {_title(profile)}")
    return fig, ax


def plot_btdf(result: Mapping, *, ax=None, samplers=None):
    """BTDF per bin, data (markers) and sampled fractions (lines), log scale.

    Parameters
    ----------
    result : dict
        A :func:`phasedb.validation.experiments.run_samplers` result.
    samplers : sequence of str, optional
        Names to draw (default all); the legend names them in words.
    ax : matplotlib Axes, optional

    Returns
    -------
    (Figure, Axes)
    """
    fig, ax = _new(ax)
    x = np.asarray(result["centres_deg"])
    names = list(result["samplers"]) if samplers is None else list(samplers)
    for k, name in enumerate(names):
        s = result["samplers"][name]
        ax.plot(x, s["btdf_per_sr"], _STYLES[k % 4], marker=".", lw=1.3, label=_label(name, s))
    ax.plot(x, result["measured_btdf_per_sr"], "ko", ms=5, mfc="none", label="measured",
            zorder=5)
    ax.set_yscale("log")
    ax.set_xlabel("bin centre theta (deg)")
    ax.set_ylabel("BTDF F / (dOmega cos theta) (1/sr)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(f"Virtual goniometer, N = {result['n']:.0e}: {_title(result)}")
    return fig, ax


def plot_btdf_polar(result: Mapping, *, ax=None, samplers=None, legend: bool = True):
    """Polar scattering diagram of the BTDF in the plane of incidence.

    The transmitted hemisphere is drawn below the sheet (0 deg pointing down, the forward
    direction of normal incidence), mirrored to both sides of the normal, over the measured
    angles only (a sector a little wider than the last bin centre); the radius is the BTDF in
    1/sr on a log scale whose decades are labelled. The measured values are markers, each
    sampler a line named in words.

    Parameters
    ----------
    result : dict
        A :func:`phasedb.validation.experiments.run_samplers` result.
    samplers : sequence of str, optional
        Names to draw (default all).
    ax : matplotlib polar Axes, optional
    legend : bool
        Draw a legend below the diagram (a figure of several diagrams may draw one itself).

    Returns
    -------
    (Figure, Axes)
    """
    fig, ax = _new(ax, projection="polar")
    c = np.radians(np.asarray(result["centres_deg"]))
    ang = np.concatenate([-c[::-1], c[1:] if c[0] == 0 else c])

    def mirror(v):
        v = np.asarray(v, dtype=float)
        return np.concatenate([v[::-1], v[1:] if c[0] == 0 else v])

    names = list(result["samplers"]) if samplers is None else list(samplers)
    widths = [2.6, 1.6, 1.8, 1.8]
    for k, name in enumerate(names):
        s = result["samplers"][name]
        ax.plot(ang, mirror(s["btdf_per_sr"]), _STYLES[k % 4], lw=widths[k % 4],
                color=f"C{k % 10}", alpha=0.6 if k == 0 else 1.0, label=_label(name, s))
    ax.plot(ang, mirror(result["measured_btdf_per_sr"]), "ko", ms=5, mfc="none", mew=1.2,
            label="measured", zorder=5)
    ax.set_theta_zero_location("S")
    edge = min(90.0, 5.0 * math.ceil((math.degrees(float(c.max())) + 5.0) / 5.0))
    ax.set_thetamin(-edge)
    ax.set_thetamax(edge)
    step = 15 if edge > 45 else 10
    ticks = np.arange(-(edge // step) * step, edge + 1e-9, step)
    ax.set_thetagrids(ticks, [f"{t:g} deg" for t in ticks], fontsize=8)
    ax.set_rscale("log")
    allv = np.concatenate([mirror(result["measured_btdf_per_sr"])] + [
        mirror(result["samplers"][n]["btdf_per_sr"]) for n in names])
    allv = allv[np.isfinite(allv) & (allv > 0)]
    if allv.size:
        # Half a decade below the smallest value, so the tail of the lobe stands off the centre.
        lo, hi = allv.min() / 3.0, allv.max() * 1.2
        ax.set_rlim(lo, hi)
        decades = np.arange(math.ceil(math.log10(lo)), math.floor(math.log10(hi)) + 1)
        ax.set_rticks(10.0 ** decades)
        ax.set_yticklabels([f"1e{int(d)}" for d in decades], fontsize=7)
        ax.set_rlabel_position(edge - 4)
    ax.grid(alpha=0.45)
    ax.set_xlabel("radius: BTDF (1/sr, log scale); angle: from the normal", fontsize=8,
                  labelpad=-30)
    ax.set_title(_title(result), fontsize=10, pad=6)
    if legend:
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=2)
    return fig, ax


TRADEOFF_MEASURES = (
    ("hg_cdf_error", "sup |cdf error|", "hg"),
    ("mie_cdf_error", "sup |cdf error|", "mie"),
    ("interpolated_bin_bias_pct", "worst bin bias (%)", "interpolated"),
    ("hg_bin_error_pct", "worst per-bin error (%)", "hg"),
    ("mie_bin_error_pct", "worst per-bin error (%)", "mie"),
)

_MARKERS = "osv^Dp<>h"


def _panel_floor(values) -> float:
    """A power of ten below the smallest positive value (zeros are drawn there)."""
    pos = [v for v in values if v is not None and v > 0 and math.isfinite(v)]
    return 10.0 ** (math.floor(math.log10(min(pos))) - 1) if pos else 1e-12


def plot_tradeoff(result, *, x: str = "speed", fig=None):
    """The speed-against-error trade-off of :func:`phasedb.validation.tradeoff.tradeoff_study`.

    Five panels, one per error measure (sup cdf error and worst per-bin relative error
    against each smooth truth, bin bias of the interpolated profile), each plotting that
    error (log scale) against ``x``: one line per table method and storage precision
    through its sizes (marker size grows with the size), HG and the published table as
    single points. Zero errors (exact to rounding) are drawn on a dotted line a decade below
    the smallest non-zero error of the panel.

    Parameters
    ----------
    result : dict
        The study's result.
    x : {"speed", "bytes"}
        Throughput relative to numpy's uniforms, or stored bytes (log scale).
    fig : matplotlib Figure, optional

    Returns
    -------
    (Figure, ndarray of Axes)
    """
    if x not in ("speed", "bytes"):
        from ..foundation.errors import ParameterError

        raise ParameterError(f"x must be 'speed' or 'bytes', got {x!r}")
    key = "speed_vs_uniforms" if x == "speed" else "nbytes"
    fig = fig if fig is not None else plt.figure(figsize=(14, 8.6), dpi=100)
    axes = fig.subplots(2, 3).ravel()
    rows = [r for r in result["rows"] if not r.get("refused")]
    methods = list(dict.fromkeys(r["method"] for r in rows))
    colour = {m: f"C{k % 10}" for k, m in enumerate(methods)}
    marker = {m: _MARKERS[k % len(_MARKERS)] for k, m in enumerate(methods)}
    labels = dict(result.get("truths", {}))
    interp = result.get("interpolated")
    if interp:
        labels["interpolated"] = (f"profile interpolated at {interp['wavelength_nm']:g} nm "
                                  f"({interp['tissue'].replace('_', ' ')})")
    handles = {}
    for ax, (measure, ylabel, truth) in zip(axes, TRADEOFF_MEASURES):
        if truth not in labels:
            ax.text(0.5, 0.5, "not computed\n(" + result.get("skipped", {}).get(truth, "no data")
                    + ")", ha="center", va="center", transform=ax.transAxes, fontsize=8,
                    wrap=True)
            ax.set_axis_off()
            continue
        pts = result.get("points", {})
        floor = _panel_floor([r.get(measure) for r in rows]
                             + [p.get(measure) for p in pts.values()])
        for m in methods:
            for dt, ls, mfc in (("float64", "-", None), ("float32", "--", "none")):
                sel = sorted((r for r in rows if r["method"] == m and r["dtype"] == dt
                              and r.get(measure) is not None), key=lambda r: r["size"])
                if not sel:
                    continue
                xs = [r[key] for r in sel]
                ys = [max(float(r[measure]), floor) for r in sel]
                (h,) = ax.plot(xs, ys, ls, color=colour[m], lw=1.2, marker=marker[m], ms=4,
                               mfc=mfc if mfc else colour[m])
                for r, xv, yv in zip(sel, xs, ys):
                    ax.plot(xv, yv, marker[m], color=colour[m], mfc=mfc if mfc else colour[m],
                            ms=3 + 0.5 * math.log2(r["size"] / sel[0]["size"]))
                handles[f"table '{m}', {dt} nodes"] = h
        for name, sym, col, text in (("hg", "*", "k", "HG (one g; fitted by RMS where "
                                          "the truth is not HG)"),
                                         ("published", "D", "0.35", None)):
            pt = pts.get(name)
            if pt is None or pt.get(measure) is None or pt.get(key) is None:
                continue
            (h,) = ax.plot(pt[key], max(float(pt[measure]), floor), sym, color=col, ms=11,
                           mfc="none" if name == "published" else col, mew=1.6, ls="none")
            handles[text or pt["label"]] = h
        ax.set_yscale("log")
        if x == "bytes":
            ax.set_xscale("log")
        ax.set_xlabel("throughput relative to numpy's uniforms (higher is faster)" if x == "speed"
                      else "stored bytes")
        ax.set_ylabel(ylabel)
        ax.set_title(labels[truth], fontsize=9)
        ax.grid(alpha=0.3)
        ax.axhline(floor, color="0.6", lw=0.8, ls=":")
    leg = axes[-1]
    leg.set_axis_off()
    leg.legend(list(handles.values()), list(handles.keys()), loc="center", fontsize=8,
               title=f"lines: table sizes {min(r['size'] for r in rows)} to "
                     f"{max(r['size'] for r in rows)}\n(larger markers, larger tables);\n"
                     "zero errors drawn on the dotted line", title_fontsize=8)
    fig.suptitle("Table samplers: error against "
                 + ("sampling speed" if x == "speed" else "storage"), fontsize=11)
    fig.tight_layout()
    return fig, axes


def plot_wavelength_sweep(wavelengths_nm, cumulative, measured_nm, measured_cumulative,
                          theta_upper_deg, *, ax=None, title=""):
    """The cumulative at each measured angle as a function of wavelength.

    Lines: the reconstructed profiles on a regular wavelength sweep; markers: the
    measurements. One line per upper bin edge, coloured by that angle; a colour bar gives the
    angle of every line.

    Parameters
    ----------
    wavelengths_nm : array_like, shape (n,)
        The sweep.
    cumulative : array_like, shape (n, m)
        Reconstructed cumulative fractions at the sweep.
    measured_nm : array_like, shape (k,)
    measured_cumulative : array_like, shape (k, m)
    theta_upper_deg : array_like, shape (m,)
    ax : matplotlib Axes, optional
    title : str

    Returns
    -------
    (Figure, Axes)
    """
    fig, ax = _new(ax)
    w = np.asarray(wavelengths_nm, dtype=float)
    c = np.asarray(cumulative, dtype=float)
    th = np.asarray(theta_upper_deg, dtype=float)
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import BoundaryNorm

    cmap = plt.get_cmap("viridis")
    # One colour per measured angle: boundaries halfway between neighbouring angles.
    mids = 0.5 * (th[1:] + th[:-1])
    bounds = np.concatenate([[th[0] - (mids[0] - th[0] if th.size > 1 else 1.0)], mids,
                             [th[-1] + (th[-1] - mids[-1] if th.size > 1 else 1.0)]])
    norm = BoundaryNorm(bounds, cmap.N)
    for i in range(th.size):
        col = cmap(norm(th[i]))
        ax.plot(w, 100 * c[:, i], "-", color=col, lw=1.1)
        ax.plot(measured_nm, 100 * np.asarray(measured_cumulative)[:, i], "o", color=col, ms=4,
                mec="k", mew=0.5)
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, ticks=th, pad=0.02)
    bar.set_label("upper bin edge theta (deg): the angle of each line")
    bar.ax.tick_params(labelsize=7)
    ax.set_xlabel("wavelength (nm)")
    ax.set_ylabel("cumulative fraction within theta (%)")
    ax.set_ylim(0, 101)
    ax.grid(alpha=0.3)
    ax.set_title(title or "Profiles across wavelength (markers: measured)")
    return fig, ax


def plot_loo(table: Mapping, *, ax=None, methods=("pca", "direct", "hg", "nearest")):
    """Leave-one-wavelength-out errors per tissue and held-out wavelength, grouped bars.

    Parameters
    ----------
    table : dict
        ``{tissue: LOOResult.to_dict()}`` (rows with ``held_out_nm``, ``interior`` and one
        error per method, percentage points).
    methods : sequence of str
        Methods to draw (keys of :data:`phasedb.spectral.crossval.LOO_DESCRIPTIONS`, which
        name them in the legend); only interior (interpolated) held-out wavelengths are drawn.
    ax : matplotlib Axes, optional

    Returns
    -------
    (Figure, Axes)
    """
    from ..spectral.crossval import LOO_DESCRIPTIONS

    fig, ax = _new(ax)
    labels, x0 = [], 0
    width = 0.8 / len(methods)
    for tissue, d in table.items():
        if not d:
            continue
        for row in d["rows"]:
            if not row["interior"]:
                continue
            for k, m in enumerate(methods):
                v = row.get(m)
                ax.bar(x0 + (k - (len(methods) - 1) / 2) * width, np.nan if v is None else v,
                       width, color=f"C{k}",
                       label=LOO_DESCRIPTIONS.get(m, m) if x0 == 0 else None)
            labels.append(f"{tissue.replace('_', chr(10))}\n{row['held_out_nm']:g} nm")
            x0 += 1
    ax.set_xticks(range(len(labels)))
    ax.set_xticklabels(labels, fontsize=8)
    ax.set_ylabel("RMS error of the bin fractions (percentage points)")
    ax.grid(alpha=0.3, axis="y")
    top = ax.get_ylim()[1]
    ax.set_ylim(0, 1.35 * top)  # room above the bars for the legend
    ax.legend(fontsize=8, ncol=2, loc="upper center")
    ax.set_title("Held-out wavelengths predicted from the others")
    return fig, ax


def plot_exit_angles(result: Mapping, *, step=None, ax=None):
    """Reflectance and transmittance per steradian by exit angle, with standard errors.

    Parameters
    ----------
    result : mapping
        :meth:`phasedb.transport.TransportResult.to_dict` (scattered light only; the
        unscattered beam is a tally of its own and not drawn).
    step : int, optional
        For a sweep: which wavelength to draw.
    ax : matplotlib Axes, optional
    """
    fig, ax = _new(ax)
    for key, label, style in (("reflectance_by_angle", "reflectance", "-"),
                              ("transmittance_by_angle", "transmittance", "--")):
        t = result[key]
        e = np.asarray(t["edges_deg"], dtype=float)
        v = np.asarray(t["per_sr"], dtype=float)
        se = np.asarray(t["per_sr_se"], dtype=float)
        if step is not None:
            v, se = v[step], se[step]
        centre = 0.5 * (e[1:] + e[:-1])
        ax.errorbar(centre, v, yerr=se, ls=style, marker=".", capsize=2, label=label)
    ax.set_xlabel("exit angle alpha from the normal (deg)")
    ax.set_ylabel("fraction of incident power per sr (1/sr)")
    title = f"{result['photons']} photons"
    if step is not None:
        title += f", {result['wavelengths_nm'][step]:g} nm"
    ax.set_title(title)
    ax.set_xlim(0, 90)
    ax.legend()
    return fig, ax
