"""Figures of the phantom sheets (matplotlib, Agg): renders side by side, angle curves, the sweep.

Each function returns ``(fig, axes)``; callers save them (:mod:`.study`).
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .sheets import METHOD_LABELS, METHOD_SHORT, METHODS, optical_thickness  # noqa: E402

__all__ = ["exposure", "display", "block_mean", "plot_renders", "plot_angle_curves", "plot_sweep"]

#: Percentile of the pixels of a thickness's three renders that maps to white.
EXPOSURE_PERCENTILE = 99.5
_COLOURS = {"measured": "k", "hg-fit-truncated": "tab:green", "hg-fit": "tab:blue",
            "hg-lit": "tab:red"}
_STYLES = {"hg-fit-truncated": ":", "hg-fit": "-", "hg-lit": "--"}


def exposure(images) -> float:
    """The radiance shown as white for a set of renders: one value for all of them.

    The :data:`EXPOSURE_PERCENTILE` percentile of all their pixels together (the brightest
    half percent clip), so that the methods of one thickness are shown at the same exposure.
    """
    pix = np.concatenate([np.ravel(i) for i in images])
    w = float(np.percentile(pix, EXPOSURE_PERCENTILE))
    return w if w > 0 else float(np.max(pix)) if np.max(pix) > 0 else 1.0


def display(image, white: float) -> np.ndarray:
    """Radiance to display values in [0, 1]: ``(L / white)`` clipped, then the sRGB curve."""
    x = np.clip(np.asarray(image, dtype=np.float64) / white, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def block_mean(image, block: int) -> np.ndarray:
    """Means over ``block`` x ``block`` pixel squares (edges that do not fill a square dropped)."""
    a = np.asarray(image, dtype=np.float64)
    h, w = (a.shape[0] // block) * block, (a.shape[1] // block) * block
    return a[:h, :w].reshape(h // block, block, w // block, block).mean(axis=(1, 3))


def plot_renders(rows, *, title: str = "", labels=None, block: int = 4):
    """Renders side by side, one row per thickness, and the differences with their colour bar.

    Parameters
    ----------
    rows : sequence of (thickness, {method: image (H, W)})
        The three methods' renders of each thickness.
    title : str
    labels : mapping, optional
        Column title per method (default :data:`~.sheets.METHOD_SHORT`).
    block : int
        The difference images are means over ``block`` x ``block`` pixels (the renders
        themselves are shown pixel for pixel, unsmoothed).

    Returns
    -------
    fig, axes
        ``axes`` shape (len(rows), 2 len(METHODS) - 1): the renders of every method at one
        exposure per row, then ``measured - other`` for each other method divided by that
        row's white level (colour bar: the difference as a fraction of white).
    """
    labels = dict(METHOD_SHORT if labels is None else labels)
    n = len(rows)
    k = len(METHODS)
    fig, axes = plt.subplots(n, 2 * k - 1, figsize=(2.2 * (2 * k - 1), 2.2 * n + 0.7), dpi=100,
                             squeeze=False,
                             gridspec_kw={"wspace": 0.06, "hspace": 0.1})
    for r, (thickness, images) in enumerate(rows):
        white = exposure([images[m] for m in METHODS])
        for c, m in enumerate(METHODS):
            ax = axes[r, c]
            ax.imshow(display(images[m], white), cmap="gray", vmin=0, vmax=1, interpolation="nearest")
            if r == 0:
                ax.set_title(labels[m], fontsize=9)
        diffs = [block_mean(images["measured"] - images[o], block) / white for o in METHODS[1:]]
        lim = max(float(np.max(np.abs(np.concatenate([d.ravel() for d in diffs])))), 1e-6)
        for c, (o, d) in enumerate(zip(METHODS[1:], diffs), start=k):
            im = axes[r, c].imshow(d, cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
            if r == 0:
                axes[r, c].set_title(f"measured - {METHOD_SHORT[o]}", fontsize=9)
        cb = fig.colorbar(im, ax=list(axes[r, k:]), fraction=0.046, pad=0.02)
        cb.set_label(f"difference / white\n({block} x {block} px means)", fontsize=7)
        cb.ax.tick_params(labelsize=7)
        axes[r, 0].set_ylabel(f"d = {thickness:g}\ntau = {optical_thickness(thickness):.2f}\n"
                              f"white = {white:.3g}", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=10)
    return fig, axes


def plot_angle_curves(sheets, *, title: str = ""):
    """Transmittance per steradian by exit angle, one panel per thickness, the three methods
    (bands: two standard errors).

    Parameters
    ----------
    sheets : sequence of SheetTallies
    title : str
    """
    n = len(sheets)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.3), dpi=100, squeeze=False, sharey=True)
    axes = axes[0]
    for ax, st in zip(axes, sheets):
        e = st.edges_deg
        centre = 0.5 * (e[1:] + e[:-1])
        for m in METHODS:
            v, se = st.angle(m)
            v = np.where(v > 0, v, np.nan)  # empty bins leave the log axis alone
            ax.plot(centre, v, color=_COLOURS[m], ls=_STYLES.get(m, "-"),
                    lw=1.2 if m == "measured" else 1.0, label=METHOD_LABELS[m])
            # the band: two standard errors, its lower edge kept on the log axis
            ax.fill_between(centre, np.maximum(v - 2 * se, 0.1 * v), v + 2 * se,
                            color=_COLOURS[m], alpha=0.2, lw=0)
        ax.set_yscale("log")
        ax.set_xlabel("exit angle (deg)")
        ax.set_title(f"d = {st.thickness:g}, tau = {st.optical_thickness:.2f}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("transmittance per sr (scattered light)")
    axes[0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig, axes


def plot_sweep(sweeps):
    """Measured minus HG in transmittance and diffuse reflectance against optical thickness.

    Parameters
    ----------
    sweeps : mapping
        ``{label: [SheetTallies, ...]}``, each list over increasing optical thickness.
        Error bars: two standard errors of the paired difference.
    """
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.6), dpi=100)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (label, sheets) in enumerate(sweeps.items()):
        tau = np.array([s.optical_thickness for s in sheets])
        for ax, key in zip(axes, ("transmittance", "diffuse_reflectance")):
            for other in METHODS[1:]:
                d = np.array([s.difference(other, key) for s in sheets])
                ax.errorbar(tau, d[:, 0], yerr=2 * d[:, 1], color=colours[k % len(colours)],
                            ls=_STYLES[other], marker="o", ms=3, capsize=0)
    for ax, name in zip(axes, ("transmittance", "diffuse reflectance")):
        ax.set_xscale("log")
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_xlabel("optical thickness (mu_a + mu_s) d")
        ax.set_ylabel(f"measured - HG, {name}")
        ax.grid(alpha=0.3)
    # Below both panels (inside an axes the legend covered the curves): colour is the
    # profile, line style the HG it is compared with.
    from matplotlib.lines import Line2D

    cases = [Line2D([], [], color=colours[k % len(colours)], marker="o", ms=3, label=label)
             for k, label in enumerate(sweeps)]
    styles = [Line2D([], [], color="0.2", ls=_STYLES[other], label=f"vs {METHOD_LABELS[other]}")
              for other in METHODS[1:]]
    rows = max(len(cases), len(styles))
    fig.legend(handles=cases, loc="lower left", bbox_to_anchor=(0.06, 0.0), fontsize=7,
               frameon=False, title="measured profile", title_fontsize=7)
    fig.legend(handles=styles, loc="lower left", bbox_to_anchor=(0.5, 0.0), fontsize=7,
               frameon=False, title="minus", title_fontsize=7)
    fig.tight_layout(rect=(0.0, min(0.45, 0.04 * rows + 0.06), 1.0, 1.0))
    return fig, axes
