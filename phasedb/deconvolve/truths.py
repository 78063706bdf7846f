"""Validation of the deconvolution on known single-scattering phase functions.

A truth (HG 0.75, HG 0.9, a two-term HG, a Mie suspension from
:mod:`phasedb.spectral.mie`) is traced through the slab as a goniometer would see it, in the
shipped data's 13 bins to 62.5 degrees; the simulated measurement is deconvolved and the
result compared with the truth's own bin fractions over the same range ("truncated as the
data are"): RMS and worst bin difference in percentage points, mean-cosine error over the
measured range (and of the whole sphere with the tail model), and the coverage of the stated
standard errors (the share of bins whose error lies within 1.96 standard errors).
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

from ..measured.profile import Profile
from .forward import GoniometerSlab
from .invert import deconvolve, mean_cosine_measured_range, smooth_correction

__all__ = ["TRUTHS", "MEASUREMENT_EDGES_DEG", "truth_fractions", "simulate_measurement",
           "validate_case", "VALIDATION_TAUS"]

#: The shipped data's bins: [0, 2.5], then 5 degrees wide to 62.5.
MEASUREMENT_EDGES_DEG = np.concatenate([[0.0], 2.5 + 5.0 * np.arange(13)])

#: The optical thicknesses of the validation.
VALIDATION_TAUS = (0.1, 0.5, 1.0, 2.0, 3.0)


def _hg(g):
    def make():
        from ..phase.hg import HenyeyGreenstein

        return HenyeyGreenstein(g), f"HG g = {g:g}", g
    return make


def _two_term():
    from ..phase.hg import TwoTermHG

    g1, g2, w = 0.9, -0.4, 0.95
    label = f"two-term HG ({g1:g}, {g2:g}, weight {w:g})"
    return TwoTermHG(g1, g2, w), label, w * g1 + (1 - w) * g2


def _mie():
    """Mitochondria-like spheres at 550 nm (``TISSUE_PRESETS``), every 0.5 degrees over the
    sphere, as the look-up table of the monotone cubic through those cumulatives."""
    from ..phase.table import LookupTable
    from ..spectral.mie import TISSUE_PRESETS, polydisperse_cumulative

    edges = np.arange(0.0, 180.0 + 1e-9, 0.5)
    cum, g = polydisperse_cumulative([550.0], edges, TISSUE_PRESETS["mitochondria"])
    prof = Profile("mie-truth", 550.0, edges[1:], cum[0], source="measured")
    table = LookupTable.from_profile(prof, method="pchip", size=4096)
    return table, f"Mie, mitochondria-like spheres at 550 nm (g = {float(g[0]):.3f})", float(g[0])


#: Known truths: name -> () -> (distribution, label, mean cosine over the sphere).
TRUTHS: Mapping[str, Callable] = MappingProxyType({
    "hg-0.75": _hg(0.75),
    "hg-0.9": _hg(0.9),
    "two-term-hg": _two_term,
    "mie": _mie,
})


def truth_fractions(dist, edges_deg=MEASUREMENT_EDGES_DEG) -> np.ndarray:
    """The truth's bin fractions over the measured range, renormalised there."""
    c = np.asarray(dist.cdf(np.radians(np.asarray(edges_deg, dtype=np.float64))), dtype=np.float64)
    f = np.diff(c)
    return f / f.sum()


def simulate_measurement(dist, slab: GoniometerSlab, *, photons: int, seed: int,
                         edges_deg=MEASUREMENT_EDGES_DEG, name: str = "truth"):
    """The goniometer's profile of a slab scattering with ``dist``, and its per-bin standard
    error (multinomial over the photons counted in range; exact for albedo 1).

    Returns
    -------
    profile : Profile
    se : ndarray, shape (m,)
    """
    edges = np.asarray(edges_deg, dtype=np.float64)
    if slab.optical_thickness == 0:
        f = truth_fractions(dist, edges)
        se = np.zeros_like(f)
    else:
        r = slab.trace(dist, edges, photons=photons, seed=seed)
        f = r.fractions
        se = np.sqrt(f * (1.0 - f) / max(photons * r.in_range, 1.0))
    c = np.cumsum(f)
    c = np.minimum(c / c[-1], 1.0)
    c[-1] = 1.0
    return Profile(name, 500.0, edges[1:], np.maximum.accumulate(c)), se


def validate_case(truth: str, tau: float, *, photons: int = 400_000,
                  measurement_photons: int = 4_000_000, seed: int = 1, replicates: int = 4,
                  perturbations: int = 4, unscattered: str = "include", tail: str = "hg",
                  sensitivity: bool = False, cache: dict | None = None, threads=None) -> dict:
    """Simulate, deconvolve and compare one truth at one optical thickness.

    Returns a row: ``rms_pp``, ``worst_pp``, ``mean_cosine_error`` (measured range),
    ``mean_cosine_full_error`` (with the tail model, against the truth's g),
    ``coverage`` (share of bins within 1.96 standard errors), ``max_abs_z``, the forward
    check and the iterations.
    """
    cache = {} if cache is None else cache
    if truth not in cache:
        cache[truth] = TRUTHS[truth]()
    dist, label, g_full = cache[truth]
    slab = GoniometerSlab(tau, unscattered=unscattered)
    meas, se_meas = simulate_measurement(dist, slab, photons=measurement_photons,
                                         seed=seed + 7919, name=truth.replace(".", "p"))
    res = deconvolve(meas, tau, unscattered=unscattered, tail=tail, photons=photons,
                     seed=seed, replicates=replicates, perturbations=perturbations,
                     measurement_se=se_meas, sensitivity=sensitivity, threads=threads)
    f_true = truth_fractions(dist)
    err = res.fraction - f_true
    se = res.fraction_se
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(se > 0, err / se, np.inf)
    g_true_in = mean_cosine_measured_range(MEASUREMENT_EDGES_DEG, f_true)
    # What the regularisation alone does to the exact answer (the bias it costs at most).
    smoothed = smooth_correction(f_true, meas.bin_fractions(), res.settings["smoothing_used"],
                                 MEASUREMENT_EDGES_DEG, free_first=slab.include_unscattered)
    return {
        "truth": truth, "label": label, "optical_thickness": tau, "unscattered": unscattered,
        "rms_pp": float(100 * np.sqrt(np.mean(err ** 2))),
        "worst_pp": float(100 * np.max(np.abs(err))),
        "mean_cosine_error": res.mean_cosine_measured_range - g_true_in,
        "mean_cosine_full_error": res.mean_cosine - g_full,
        "coverage": float(np.mean(np.abs(z) <= 1.96)),
        # within each bin's 95 % interval (Student's t on the standard error's own dof)
        "coverage_ci95": float(np.mean(np.abs(err) <= res.fraction_ci95)),
        "inside_ci95": np.abs(err) <= res.fraction_ci95,
        "smoothing": res.settings["smoothing_used"],
        "smoothing_bias_pp": float(100 * np.max(np.abs(smoothed - f_true))),
        "max_abs_z": float(np.max(np.abs(z))),
        "mean_se_pp": float(100 * np.mean(se)),
        "measured_rms_pp": float(100 * np.sqrt(np.mean((meas.bin_fractions() - f_true) ** 2))),
        "forward_check": {k: v for k, v in res.forward_check.items() if k != "fraction"},
        "iterations": res.iterations,
        "tail_fraction": res.tail.fraction,
        "tail_sensitivity": res.tail_sensitivity,
        "photons": photons, "measurement_photons": measurement_photons,
        "errors_pp": 100 * err, "z": z,
    }


#: The issue's targets for optical thickness up to :data:`TARGET_MAX_TAU`.
TARGETS = {"rms_pp": 0.3, "worst_pp": 1.0, "mean_cosine": 0.005}
TARGET_MAX_TAU = 2.0


def validation_rows(truths=tuple(TRUTHS), taus=VALIDATION_TAUS, *, progress=None, **kw) -> list:
    """:func:`validate_case` for every truth and optical thickness (truths that cannot be
    built here, e.g. Mie without miepython, are skipped with their reason)."""
    cache, rows = {}, []
    for truth in truths:
        try:
            cache[truth] = TRUTHS[truth]()
        except ImportError as exc:
            rows.append({"truth": truth, "skipped": str(exc)})
            continue
        for tau in taus:
            rows.append(validate_case(truth, float(tau), cache=cache, **kw))
            if progress is not None:
                progress()
    return rows


def meets_targets(row) -> bool:
    """The issue's targets: RMS, worst bin and mean-cosine error (measured range)."""
    return (row["rms_pp"] <= TARGETS["rms_pp"] and row["worst_pp"] <= TARGETS["worst_pp"]
            and abs(row["mean_cosine_error"]) <= TARGETS["mean_cosine"])


def summary(rows) -> dict:
    """Counts of the table: cases meeting the targets at tau <= 2, pooled coverage."""
    done = [r for r in rows if "skipped" not in r]
    target = [r for r in done if r["optical_thickness"] <= TARGET_MAX_TAU]
    z = np.concatenate([np.asarray(r["z"], dtype=float) for r in done]) if done else np.zeros(0)
    return {
        "cases": len(done),
        "target_cases": len(target),
        "target_met": sum(meets_targets(r) for r in target),
        "coverage_pooled": float(np.mean(np.abs(z) <= 1.96)) if z.size else math.nan,
        "coverage_ci95_pooled": (float(np.mean(np.concatenate(
            [np.asarray(r["inside_ci95"], dtype=bool) for r in done]))) if done else math.nan),
        "bins": int(z.size),
        "worst_rms_pp_target": max((r["rms_pp"] for r in target), default=math.nan),
        "worst_bin_pp_target": max((r["worst_pp"] for r in target), default=math.nan),
        "worst_mean_cosine_error_target": max((abs(r["mean_cosine_error"]) for r in target),
                                              default=math.nan),
        "skipped": {r["truth"]: r["skipped"] for r in rows if "skipped" in r},
    }


def markdown_rows(rows) -> tuple[list, list]:
    """Header and rows of the validation table."""
    head = ["truth", "tau", "RMS (pp)", "worst bin (pp)", "mean cosine error (range)",
            "mean cosine error (with tail)", "coverage (1.96 se)", "coverage (95 % interval)",
            "forward chi2 / dof",
            "iterations", "targets"]
    body = []
    for r in rows:
        if "skipped" in r:
            continue
        tau = r["optical_thickness"]
        met = ("met" if meets_targets(r) else "missed") if tau <= TARGET_MAX_TAU else "(tau > 2)"
        fc = r["forward_check"]
        body.append([r["label"], f"{tau:g}", f"{r['rms_pp']:.3f}", f"{r['worst_pp']:.3f}",
                     f"{r['mean_cosine_error']:+.4f}", f"{r['mean_cosine_full_error']:+.4f}",
                     f"{r['coverage']:.2f}", f"{r['coverage_ci95']:.2f}",
                     f"{fc['chi2']:.1f} / {fc['dof']}",
                     str(r["iterations"]), met])
    return head, body
