"""The report's Compression section: a dense dataset stored as PCA models at several tolerances.

On the Intralipid-10% phantom computed by Mie theory (:mod:`phasedb.spectral.mie_datasets`;
400-1000 nm every 1 nm on 0.5-degree bins over the full sphere, or a reduced grid with
``--quick``), :func:`compression_study` builds one ``--store model`` database per
tolerance and measures, in the run: the components kept, stored bytes and compression
ratio, the largest and mean reconstruction errors of the stored profiles, the
leave-one-wavelength-out error of the same models, and the query time per profile from the
model against linear interpolation of the raw profiles. It also times one build in memory
and out of core (chunks of rows, IncrementalPCA) with their peak traced memory.
:func:`section_compression` turns that into the report's Markdown and figure.
"""

from __future__ import annotations

import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

__all__ = ["compression_study", "section_compression", "TOLERANCES_PCT", "QUICK_GRID", "FULL_GRID"]

#: Tolerances of the curve, percentage points of cumulative.
TOLERANCES_PCT = (0.01, 0.02, 0.05, 0.1, 0.2)
FULL_GRID = {"step_nm": 1.0, "bin_deg": 0.5}
QUICK_GRID = {"step_nm": 25.0, "bin_deg": 10.0}
#: Rows per chunk of the out-of-core builds.
CHUNK_ROWS = (16, 64, 256)


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _measured_build(path, out, **options):
    """(db, seconds, peak traced bytes) of one build (allocations traced by tracemalloc)."""
    from ..database.db import PhaseDB

    tracemalloc.start()
    t0 = time.perf_counter()
    db = PhaseDB.build([], hdf5_files=[path], out=out, **options)
    seconds = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return db, seconds, peak


def compression_study(*, quick: bool = False, cache_dir=None, rng=None) -> dict:
    """Measure the compressed Intralipid databases (see the module docstring).

    Returns
    -------
    dict
        ``grid`` (profiles, bins, step, bin width), ``rows`` (one per tolerance: components,
        bytes_stored, bytes_raw, compression_ratio, max/mean reconstruction error pp,
        loo_rms_pct, model_query_us, raw_interp_us, db_query_us) and ``builds`` (in memory
        and out of core: seconds, peak_traced_mb, components, max error).
    """
    from ..database.build import model_params
    from ..database.db import default_database_path
    from ..spectral.interpolate import linear
    from ..spectral.pca import SpectralPCA
    from ..spectral.mie_datasets import mie_dataset

    grid = QUICK_GRID if quick else FULL_GRID
    cache = Path(cache_dir) if cache_dir is not None else default_database_path().parent
    path = mie_dataset("intralipid", cache, **grid)
    tolerances = (0.01, 0.05, 0.2) if quick else TOLERANCES_PCT
    rng = np.random.default_rng(rng)
    repeat = 3 if quick else 7
    rows, builds = [], {}
    with tempfile.TemporaryDirectory(prefix="phasedb-compression-") as tmp:
        raw_db, _, _ = _measured_build(path, Path(tmp) / "raw.h5", store="both")
        raw = raw_db.measured("intralipid")
        w = np.array([p.wavelength_nm for p in raw])
        cum = np.stack([p.cumulative for p in raw])
        q = rng.uniform(w[0], w[-1], 1000)
        for tol in tolerances:
            db, seconds, peak = _measured_build(path, Path(tmp) / f"model-{tol}.h5",
                                                tolerance_pct=tol, store="model")
            t = db.compression("intralipid")
            model = db.spectral_model("intralipid")
            stored = np.stack([p.cumulative for p in db.measured("intralipid")])
            checked = float(100 * np.max(np.abs(stored - cum)))  # against the raw data
            t_model = _best(lambda: model.predict(q), repeat) / q.size
            t_raw = _best(lambda: linear(w, cum, q), repeat) / q.size
            one = q[: 50]
            t_db = _best(lambda: [db.profile("intralipid", x) for x in one], repeat) / one.size
            rows.append({
                "tolerance_pct": tol, **t, "checked_max_error_pct": checked,
                "build_s": seconds, "model_query_us": 1e6 * t_model,
                "raw_interp_us": 1e6 * t_raw, "db_query_us": 1e6 * t_db,
            })
            if tol == 0.05:
                builds["in memory"] = {"seconds": seconds, "peak_traced_mb": peak / 1e6,
                                       "components": t["components"],
                                       "max_error_pct": t["max_reconstruction_error_pct"]}
        # The in-memory build above includes its leave-one-out folds; the model fit alone:
        tracemalloc.start()
        t0 = time.perf_counter()
        fit = SpectralPCA(**dict(model_params(w.size, 0.05), cross_validate=False)).fit(w, cum)
        seconds = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        builds["in memory, model fit only (no leave-one-out)"] = {
            "seconds": seconds, "peak_traced_mb": peak / 1e6, "components": fit.n_components_,
            "max_error_pct": fit.reconstruction_error_pct_}
        for chunk in CHUNK_ROWS:
            db, seconds, peak = _measured_build(path, Path(tmp) / f"ooc{chunk}.h5",
                                                tolerance_pct=0.05, store="model", chunk_rows=chunk)
            t = db.compression("intralipid")
            builds[f"out of core, {chunk} rows per chunk"] = {
                "seconds": seconds, "peak_traced_mb": peak / 1e6, "components": t["components"],
                "max_error_pct": t["max_reconstruction_error_pct"]}
    return {"grid": {"profiles": int(w.size), "bins": int(cum.shape[1]), **grid,
                     "bytes_raw": int(8 * cum.size)},
            "rows": rows, "builds": builds, "published": _published_check(path)}


def _published_check(path) -> dict:
    """The dataset's g and scattering slope against Michels et al.'s fits (Tables 3, 4)."""
    import h5py

    with h5py.File(path, "r") as f:
        g = f["tissues/intralipid"]
        w, gg, sigma = g["wavelength_nm"][()], g["g"][()], g["sigma_sca_um2"][()]
    fit_range = (w >= 400) & (w <= 900)  # their measurements: 350-900 nm
    michels_g = 1.018 - 8.820e-4 * w[fit_range]
    slope = float(np.polyfit(np.log(w[fit_range]), np.log(sigma[fit_range]), 1)[0])
    return {"max_abs_g_difference": float(np.max(np.abs(gg[fit_range] - michels_g))),
            "g_range": [float(gg.min()), float(gg.max())],
            "mu_s_exponent": slope, "michels_mu_s_exponent": -2.644}


def _table(headers, rows) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]) + "\n"


def section_compression(ctx) -> str:
    """The report section (``ctx``: the report's context: quick, rng, figure, results)."""
    from ..foundation.errors import MissingDependencyError

    try:
        study = compression_study(quick=ctx.quick, rng=ctx.rng("compression"))
    except MissingDependencyError as exc:
        ctx.results["compression"] = None
        return f"## Compression\n\nSkipped: the dense Intralipid dataset is computed by Mie theory ({exc}).\n"
    ctx.results["compression"] = study
    g, rows, builds, pub = study["grid"], study["rows"], study["builds"], study["published"]
    table = _table(
        ["tolerance (pp)", "components", "stored bytes", "ratio", "max error (pp)",
         "checked against raw (pp)", "mean error (pp)", "LOO RMS (pp)", "model query (us/profile)",
         "raw interpolation (us/profile)", "PhaseDB.profile (us)"],
        [[f"{r['tolerance_pct']:g}", r["components"], r["bytes_stored"],
          f"{r['compression_ratio']:.1f}", f"{r['max_reconstruction_error_pct']:.4f}",
          f"{r['checked_max_error_pct']:.4f}", f"{r['mean_reconstruction_error_pct']:.4f}",
          "n/a" if r["loo_rms_pct"] is None else f"{r['loo_rms_pct']:.5f}",
          f"{r['model_query_us']:.2f}", f"{r['raw_interp_us']:.2f}", f"{r['db_query_us']:.0f}"]
         for r in rows])
    ooc_mb = [b["peak_traced_mb"] for name, b in builds.items() if name.startswith("out of core")]
    build_table = _table(
        ["build (tolerance 0.05 pp)", "seconds", "peak traced memory (MB)", "components",
         "max error (pp)"],
        [[name, f"{b['seconds']:.3f}", f"{b['peak_traced_mb']:.2f}", b["components"],
          f"{b['max_error_pct']:.4f}"] for name, b in builds.items()])
    def draw():
        import matplotlib.pyplot as plt
        from matplotlib.ticker import NullFormatter

        fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.2), layout="constrained")
        err = [r["max_reconstruction_error_pct"] for r in rows]
        axes[0].plot(err, [r["bytes_stored"] for r in rows], "o-", label="stored bytes (model only)")
        axes[0].axhline(g["bytes_raw"], color="grey", ls="--", label="raw float64 profiles")
        axes[0].set_ylabel("bytes")
        ax2 = axes[0].twinx()
        loo = [np.nan if r["loo_rms_pct"] is None else r["loo_rms_pct"] for r in rows]
        ax2.plot(err, loo, "s:", color="C3", label="leave-one-wavelength-out RMS (right axis)")
        ax2.set_ylabel("LOO RMS bin error (pp)", color="C3")
        ax2.set_yscale("log")
        axes[0].set_xlabel("largest reconstruction error of a stored profile (pp of cumulative)")
        axes[1].plot(err, [r["model_query_us"] for r in rows], "o-", label="model, 1000 wavelengths per call")
        axes[1].plot(err, [r["raw_interp_us"] for r in rows], "s--", label="raw profiles, linear in wavelength")
        axes[1].set_xlabel("largest reconstruction error of a stored profile (pp)")
        axes[1].set_ylabel("microseconds per profile")
        for ax in (axes[0], axes[1], ax2):
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
        for ax in (axes[0], axes[1]):
            ax.set_yscale("log")  # minor ticks keep their labels: a range within one decade
            ax.grid(True, which="major", lw=0.3)  # would otherwise show no number at all
        handles = axes[0].get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
        axes[0].legend(handles, [h.get_label() for h in handles], fontsize=7, loc="center right")
        axes[1].legend(fontsize=7)
        return fig

    caption = (f"Intralipid-10% ({g['profiles']} wavelengths x {g['bins']} bins): stored bytes "
               "and leave-one-out error (left) and query time per profile (right) against the "
               "largest reconstruction error, one point per tolerance")
    fig_md = ctx.figure(draw, "compression", caption)
    return (
        "## Compression\n\n"
        f"A dense dataset: Intralipid-10% computed by Mie theory ({g['profiles']} wavelengths "
        f"400-1000 nm every {g['step_nm']:g} nm, {g['bins']} bins of {g['bin_deg']:g} deg over "
        f"the full sphere; {g['bytes_raw']} bytes as raw float64; g from {pub['g_range'][0]:.3f} "
        f"to {pub['g_range'][1]:.3f}). Against Michels et al.'s (2008) fits to their "
        "measurements from 400 to 900 nm, its anisotropy differs by at most "
        f"{pub['max_abs_g_difference']:.3f} and its scattering falls as lambda^"
        f"{pub['mu_s_exponent']:.2f} (theirs: lambda^{pub['michels_mu_s_exponent']:.3f}). "
        "One database is built with "
        "`--store model` per tolerance: the fewest PCA components reconstructing every stored "
        "profile's cumulative within the tolerance. Errors are checked against the raw "
        "profiles; the leave-one-out column is the RMS bin-fraction error of the same model "
        "fitted without each held-out wavelength (at most 32 held out); query times are the "
        "best of several calls in this process.\n\n" + table
        + "\nBuild time and peak memory traced by tracemalloc (numpy arrays included; "
        "timed under tracing, so slower than untraced) at 0.05 pp, in memory (with its "
        "leave-one-out folds, and the model fit alone) and out of core (no leave-one-out): "
        f"out of core peaks at {ooc_mb[0]:.2f}-{ooc_mb[-1]:.2f} MB for "
        f"{CHUNK_ROWS[0]}-{CHUNK_ROWS[-1]} rows per chunk, in memory at "
        f"{builds['in memory']['peak_traced_mb']:.2f} MB.\n\n" + build_table + "\n" + fig_md
    )
