"""Benchmarks behind ``phasedb bench``: speed measured side by side in one process.

Each benchmark section is a function ``fn(quick: bool) -> (text, results)`` registered in
:data:`BENCHMARKS` with :func:`benchmark`; ``text`` is a human-readable table and
``results`` a JSON-ready dict. Speeds are reported as ratios against a reference measured
in the same process (numpy's uniform generator, HG), because absolute times on a shared
machine are noise. Nothing here is asserted in tests.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from .validation.timing import best_time_s, best_times_s, throughput_per_s

__all__ = ["BENCHMARKS", "benchmark", "best_time_s", "best_times_s", "throughput_per_s", "run",
           "machine_load", "verdict"]

#: Registry: section name -> ``fn(quick) -> (text, results)``.
BENCHMARKS: dict[str, Callable] = {}


def benchmark(name: str):
    """Decorator registering a benchmark section under ``name``."""

    def deco(fn):
        BENCHMARKS[name] = fn
        return fn

    return deco


def machine_load() -> dict:
    """The machine a speed was measured on: usable cores and the load averages (1, 5, 15 min).

    A target judged on a machine whose load exceeds its cores measures the share of the cores
    this process got as much as the code; every verdict is printed with this.
    """
    import os

    try:
        load = [float(x) for x in os.getloadavg()]
    except (AttributeError, OSError):  # not every platform reports one
        load = None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cores": int(cores or 1), "load_average": load}


def _load_text(m: dict) -> str:
    if m["load_average"] is None:
        return f"{m['cores']} cores, load average not available"
    one, five, fifteen = m["load_average"]
    return f"{m['cores']} cores, load average {one:.2f} / {five:.2f} / {fifteen:.2f} (1 / 5 / 15 min)"


def verdict(met: bool) -> str:
    """``met`` or ``NOT met``, with the machine's load at the moment it was judged."""
    m = machine_load()
    busy = m["load_average"] is not None and m["load_average"][0] > m["cores"]
    return ("met" if met else "NOT met") + f" (judged on {_load_text(m)}" + (
        "; busier than its cores, so speeds read low" if busy else "") + ")"


def run(names=None, *, quick: bool = False):
    """Run the named sections (all by default); returns ``(text, {name: results})``.

    ``results`` also holds ``machine``: the cores and load averages at the start and the end.
    """
    from .foundation.errors import unknown_name_error

    names = list(BENCHMARKS) if not names else list(names)
    for n in names:
        if n not in BENCHMARKS:
            raise unknown_name_error("benchmark", n, BENCHMARKS)
    start = machine_load()
    texts, results = [f"machine at the start: {_load_text(start)}"], {}
    for n in names:
        text, res = BENCHMARKS[n](quick)
        texts.append(f"== {n} ==\n{text}")
        results[n] = res
    end = machine_load()
    texts.append(f"machine at the end: {_load_text(end)}")
    results["machine"] = {"start": start, "end": end}
    return "\n\n".join(texts), results


# Sections, one per idea; each owner adds its functions below its own marker.
# --- section: hg ---
@benchmark("hg")
def _bench_hg(quick: bool):
    """HG sampling throughput vs numpy's uniform generator; textbook vs exact accuracy."""
    from .phase.hg import HenyeyGreenstein
    from .validation.hg_accuracy import hg_accuracy, textbook_hg_cos

    n = 100_000 if quick else 2_000_000
    repeat = 3 if quick else 7
    g = 0.9
    hg = HenyeyGreenstein(g)
    rng = np.random.default_rng(12345)
    t_ref = best_time_s(lambda: rng.random(n), repeat=repeat)
    timings = {
        "numpy rng.random (reference)": t_ref,
        "phasedb HG theta (sample)": best_time_s(lambda: hg.sample(n, rng=rng), repeat=repeat),
        "phasedb HG cos (sample_cos)": best_time_s(
            lambda: hg.sample_cos(n, rng=rng), repeat=repeat
        ),
        "textbook HG cos": best_time_s(
            lambda: textbook_hg_cos(g, rng.random(n)), repeat=repeat
        ),
        "textbook HG theta (arccos)": best_time_s(
            lambda: np.arccos(textbook_hg_cos(g, rng.random(n))), repeat=repeat
        ),
    }
    speed = {
        k: {"time_ratio": t / t_ref, "samples_per_s": n / t} for k, t in timings.items()
    }
    lines = [
        f"sampling, n = {n}, g = {g}, best of {repeat} "
        "(time ratio = time / time of rng.random(n) alone, same process)",
        f"  {'method':32} {'time ratio':>10} {'Msamples/s':>11}",
    ]
    for k, v in speed.items():
        lines.append(f"  {k:32} {v['time_ratio']:10.2f} {v['samples_per_s'] / 1e6:11.1f}")
    results = {"n": n, "g": g, "speed": speed}
    acc = hg_accuracy(30 if quick else 600)
    lines += [
        "",
        f"accuracy vs a 50-digit reference, largest error over {acc[0]['n_q']} q in "
        "[0, 1] (both ends on log scales)",
        "  theta in ulps of theta (textbook: arccos of its cosine, NaN excluded and counted);",
        "  cos in ulps of max(|cos|, 1/2) (a cosine near 0 is only conditioned absolutely)",
        f"  {'g':>8} {'theta textbook':>15} {'theta phasedb':>14} {'cos textbook':>13} "
        f"{'cos phasedb':>12} {'textbook |cos|>1':>17} {'textbook NaN':>13}",
    ]
    for r in acc:
        lines.append(
            f"  {r['g']:8g} {r['theta_ulps_textbook']:15.4g} {r['theta_ulps_phasedb']:14.4g} "
            f"{r['cos_ulps_textbook']:13.4g} {r['cos_ulps_phasedb']:12.4g} "
            f"{r['textbook_cos_outside_unit']:17d} {r['textbook_nan']:13d}"
        )
    results["accuracy"] = acc
    return "\n".join(lines), results


# --- section: table ---
@benchmark("table")
def _bench_table(quick: bool):
    """Table sampling throughput vs the uniforms alone and vs HG; bytes per table."""
    from .database.db import PhaseDB
    from .phase.hg import HenyeyGreenstein
    from .phase.fit import fit_hg
    from .phase.table import DEFAULT_METHOD, TABLE_METHODS, LookupTable, compiled_affine, numpy_only

    db = PhaseDB.open()
    prof = db.profile("stratum_corneum", 546)
    compiled = compiled_affine() is not None
    n = 100_000 if quick else 2_000_000
    repeat = 3 if quick else 7
    rng = np.random.default_rng(0)
    hg = HenyeyGreenstein(fit_hg(prof, metric="rms").g)
    cands = [(m, np.float64) for m in TABLE_METHODS] + [(DEFAULT_METHOD, np.float32)]
    tables = {f"{m} ({np.dtype(dt).name})": LookupTable.from_profile(prof, method=m, dtype=dt)
              for m, dt in cands}
    fns = {"uniforms": lambda: rng.random(n), "hg": lambda: hg.sample(n, rng=rng)}
    fns.update({name: (lambda t=t: t.sample(n, rng=rng)) for name, t in tables.items()})
    if compiled:
        default = tables[f"{DEFAULT_METHOD} (float64)"]
        tables[f"{DEFAULT_METHOD} (numpy only)"] = default

        def numpy_path():
            with numpy_only():
                default.sample(n, rng=rng)

        fns[f"{DEFAULT_METHOD} (numpy only)"] = numpy_path
    for fn in fns.values():  # warm-up: first-call costs (compilation, page faults) excluded
        fn()
    times = best_times_s(fns, repeat=repeat)
    ref, hg_tp = n / times["uniforms"], n / times["hg"]
    rows = [(name, t.size, t.nbytes, n / times[name]) for name, t in tables.items()]
    res = {"n": n, "uniforms_per_s": ref, "hg_per_s": hg_tp, "hg_g": hg.g, "tables": {},
           "compiled_kernel": compiled}
    lines = [f"theta only, N = {n}, stratum corneum 546 nm; reference: rng.random(N) "
             f"{ref / 1e6:.1f} M/s, HG(g={hg.g:.3f}).sample {hg_tp / 1e6:.1f} M/s; "
             f"compiled table loop (numba): {'on' if compiled else 'off'}; best of {repeat} "
             "interleaved rounds",
             f"{'table':<22}{'T':>6}{'bytes':>8}{'M/s':>8}{'vs uniforms':>13}{'vs HG':>8}"]
    for name, T, nb, tp in rows:
        res["tables"][name] = {"size": T, "nbytes": nb, "per_s": tp,
                               "ratio_vs_uniforms": tp / ref, "ratio_vs_hg": tp / hg_tp}
        lines.append(f"{name:<22}{T:>6}{nb:>8}{tp / 1e6:>8.1f}{tp / ref:>13.2f}{tp / hg_tp:>8.2f}")
    lines.append(f"{'HG':<22}{'':>6}{'':>8}{hg_tp / 1e6:>8.1f}{hg_tp / ref:>13.2f}{1.0:>8.2f}")
    n_prof = sum(len(db.wavelengths(t)) for t in db.tissues)
    one = LookupTable.from_profile(prof)
    res["all_profiles"] = {"profiles": n_prof, "nbytes_float64": n_prof * one.nbytes,
                           "nbytes_float32": n_prof * one.nbytes // 2}
    lines.append(f"all {n_prof} measured profiles as default tables: {n_prof * one.nbytes} bytes "
                 f"(float64), {n_prof * one.nbytes // 2} bytes (float32)")
    target = res["tables"][f"{DEFAULT_METHOD} (float64)"]["ratio_vs_uniforms"] >= 0.5
    res["target_met"] = bool(target and res["tables"][f"{DEFAULT_METHOD} (float64)"]["ratio_vs_hg"] > 1)
    lines.append(f"target (default >= 0.5 x uniforms and faster than HG): "
                 f"{verdict(res['target_met'])}")
    return "\n".join(lines), res


# --- section: spectral ---
@benchmark("spectral")
def _bench_spectral(quick: bool):
    """Size of the PCA model vs the raw data and the published tables; reconstruction speed.

    Sizes count the arrays a model needs (mean, components, scores, wavelengths) at 8 bytes
    (as stored) and at 4 bytes (float32, like the published tables: nine 1000-entry float32
    tables = 36 000 bytes). Speed: one profile through ``PhaseDB.profile`` and through
    ``SpectralPCA.predict``, and 10^4 wavelengths in one vectorised ``predict`` call, as
    ratios against linear interpolation of the raw cumulative for the same wavelengths.
    """
    from .database.db import PhaseDB

    db = PhaseDB.open()
    rows, res = [], {"tissues": {}}
    model_vals = raw_vals = 0
    for t in db.tissues:
        m = db.spectral_model(t)
        mv = m.mean_.size + m.components_.size + m.scores_.size + m.wavelengths_nm_.size
        rv = m.wavelengths_nm_.size * (m.mean_.size + 1)
        model_vals += mv
        raw_vals += rv
        res["tissues"][t] = {"n_components": m.n_components_, "model_values": mv, "raw_values": rv}
    tables_bytes = 9 * 1000 * 4
    res.update(model_bytes_float64=8 * model_vals, model_bytes_float32=4 * model_vals,
               raw_bytes_float64=8 * raw_vals, published_tables_bytes=tables_bytes)
    rows.append(f"model (all tissues): {8 * model_vals} bytes float64, {4 * model_vals} float32; "
                f"raw data {8 * raw_vals} bytes float64; nine published tables {tables_bytes} bytes")
    rows.append("  (with 4-5 wavelengths the model keeps every component, so it is not smaller "
                "than the raw data; see scripts/mie_scale_study.py for compression at scale)")
    tissue = "epidermis" if "epidermis" in db.tissues else db.tissues[0]
    model = db.spectral_model(tissue)
    lo, hi = model.wavelength_range_nm
    n = 1000 if quick else 10_000
    q = np.random.default_rng(0).uniform(lo, hi, n)
    w = model.wavelengths_nm_
    cum = np.stack([p.cumulative for p in db.measured(tissue)])

    def direct():
        i = np.clip(np.searchsorted(w, q, side="right") - 1, 0, w.size - 2)
        t = ((q - w[i]) / (w[i + 1] - w[i]))[:, None]
        return cum[i] * (1 - t) + cum[i + 1] * t

    mid = 0.5 * (lo + hi)
    rep = 3 if quick else 7
    t_db = best_time_s(lambda: db.profile(tissue, mid), repeat=rep, number=20)
    t_one = best_time_s(lambda: model.predict([mid]), repeat=rep, number=20)
    t_batch = best_time_s(lambda: model.predict(q), repeat=rep)
    t_direct = best_time_s(direct, repeat=rep)
    res.update(tissue=tissue, n_batch=n, profile_s=t_db, predict_one_s=t_one,
               predict_batch_s=t_batch, direct_batch_s=t_direct,
               batch_vs_direct=t_batch / t_direct,
               per_profile_batch_vs_one=(t_batch / n) / t_one)
    rows.append(f"{tissue}: PhaseDB.profile at {mid:g} nm {t_db * 1e6:.0f} us; "
                f"SpectralPCA.predict one wavelength {t_one * 1e6:.0f} us")
    rows.append(f"  predict {n} wavelengths in one call: {t_batch * 1e3:.2f} ms "
                f"({t_batch / n * 1e6:.2f} us per profile, {t_one / (t_batch / n):.0f}x cheaper "
                f"than one at a time); {t_batch / t_direct:.1f}x the time of direct linear "
                "interpolation of the raw cumulative (uncompressed, piecewise linear)")
    return "\n".join(rows), res


# --- section: scene ---


_BENCH_SCENE = """
name = "bench skin slab"
wavelengths = {{ start = 256.0, stop = 546.0, step = {step} }}
accuracy = {{ cdf_error = 1e-3 }}
tables = {{ method = "linear", precision = "float32" }}
[[materials]]
name = "stratum corneum"
tissue = "stratum_corneum"
[[materials]]
name = "epidermis"
tissue = "epidermis"
extrapolate = "clamp"
"""


def _bench_tableset(quick: bool, n: int):
    """The benchmarks' table set (:data:`_BENCH_SCENE`, built wavelengths 58 nm apart when
    ``quick``, else 10 nm), one of its tables to sample alone, and ``n`` photons of mixed
    materials and wavelengths: ``(ts, own, rng, materials, wavelengths_nm)``, the generator
    continuing after those draws."""
    from .scene.build import build_tables
    from .scene.scene import Scene

    scene = Scene.from_toml(_BENCH_SCENE.format(step=58.0 if quick else 10.0), source="bench")
    ts = build_tables(scene)
    own = ts.table(0, ts.wavelengths_nm[-1])
    rng = np.random.default_rng(12345)
    mat = rng.integers(0, 2, n)
    wl = rng.uniform(256.0, 546.0, n)
    return ts, own, rng, mat, wl


@benchmark("scene")
def _bench_scene(quick: bool):
    """Sampling a table set for photons of mixed materials and wavelengths, vs rng.random."""
    n = 100_000 if quick else 1_000_000
    repeat = 3 if quick else 5
    ts, single, rng, mat, wl = _bench_tableset(quick, n)
    wl_built = rng.choice(ts.wavelengths_nm, n)
    inc = np.array([0.0, 0.0, 1.0])

    ref = best_time_s(lambda: rng.random(n), repeat=repeat)
    cases = [
        ("rng.random(n) alone (reference)", lambda: rng.random(n)),
        ("one LookupTable.sample (one table)", lambda: single.sample(n, rng=rng)),
        ("mixed wavelengths, interpolate", lambda: ts.sample(mat, wl, rng=rng)),
        ("mixed wavelengths, nearest", lambda: ts.sample(mat, wl, rng=rng, between="nearest")),
        ("at built wavelengths only", lambda: ts.sample(mat, wl_built, rng=rng)),
        ("directions, mixed, interpolate", lambda: ts.directions(inc, mat, wl, rng=rng)),
    ]
    rows, results = [], {"n_photons": n, "n_tables": int(ts.size.size),
                         "table_nodes_bytes": ts.nbytes, "cases": {}}
    for name, fn in cases:
        t = ref if name.startswith("rng.random") else best_time_s(fn, repeat=repeat)
        ratio = t / ref
        results["cases"][name] = {"ns_per_photon": t / n * 1e9, "time_vs_rng_random": ratio,
                                  "photons_per_s": n / t}
        rows.append(f"  {name:<34} {t / n * 1e9:8.1f} ns/photon  {ratio:6.2f} x rng.random")
    head = (f"{n} photons, 2 materials x {ts.wavelengths_nm.size} wavelengths "
            f"({ts.size.size} tables, {ts.nbytes} bytes of nodes); cost relative to drawing "
            "the uniforms alone:")
    return "\n".join([head] + rows), results


# -- transport ----------------------------------------------------------------------------
#: The transport benchmark's stacks: (name, layers [(mm, n, mu_a, mu_s, phase, tissue)],
#: the HG g per layer MCML traces for it, photons). MCML knows only HG: a measured stack is
#: timed beside MCML's HG stack of the same coefficients. The first is the run of MCML
#: 1.2.2's sample input.
TRANSPORT_STACKS = (
    ("MCML sample.mci, 3 layers, hg", [(1.0, 1.37, 0.1, 10.0, "hg:0.9", None),
                                        (1.0, 1.37, 0.1, 1.0, "hg:0", None),
                                        (2.0, 1.37, 0.2, 1.0, "hg:0.7", None)],
     (0.9, 0.0, 0.7), 200_000),
    ("slab a=0.9 tau=2, hg:0.75", [(0.2, 1.0, 1.0, 9.0, "hg:0.75", None)], (0.75,), 1_000_000),
    ("slab a=0.9 tau=2, measured epidermis", [(0.2, 1.0, 1.0, 9.0, "measured", "epidermis")],
     (0.75,), 1_000_000),
    ("two-layer skin, hg:0.9 / hg:0.75", [(0.02, 1.5, 0.5, 100.0, "hg:0.9", None),
                                          (0.1, 1.34, 0.3, 30.0, "hg:0.75", None)],
     (0.9, 0.75), 200_000),
    ("two-layer skin, measured / measured", [(0.02, 1.5, 0.5, 100.0, "measured", "stratum_corneum"),
                                             (0.1, 1.34, 0.3, 30.0, "measured", "epidermis")],
     (0.9, 0.75), 200_000),
)


def _bench_grid():
    """MCML's grid of its sample input (dz = dr = 0.01 cm, nz 40, nr 50, na 1), in mm: both
    programs score every MCML tally on it (MCML always does)."""
    from .transport import Grid

    return Grid(dz_mm=0.1, nz=40, dr_mm=0.1, nr=50, na=1)


def mcml_input(layers, g, photons: int) -> str:
    """An MCML 1.2.2 input file (.mci; cm and 1/cm) for ``layers`` [(mm, n, mu_a, mu_s, ...)],
    on the benchmark's grid (:func:`_bench_grid`)."""
    grid = _bench_grid()
    lines = ["1.0", "1", "bench.mco A", str(photons), f"{grid.dz_mm / 10:g} {grid.dr_mm / 10:g}",
             f"{grid.nz} {grid.nr} {grid.na}", str(len(layers)), "1.0"]
    lines += [f"{n} {mua * 10} {mus * 10} {gi} {t_mm / 10}"
              for (t_mm, n, mua, mus, *_), gi in zip(layers, g)]
    lines.append("1.0")
    return "\n".join(lines) + "\n"


@benchmark("transport")
def _bench_transport(quick: bool):
    """Photons per second of the slab transport on 1 and on all threads, beside MCML 1.2.2,
    both scoring every MCML tally (A_rz, Rd_ra, Tt_ra and their sums) on MCML's sample grid.

    MCML runs when ``$PHASEDB_MCML`` names its binary (github mhjlam/MCML, folder 1.2.2,
    built with ``gcc -O3``), on the same stacks with HG, in rounds interleaved with
    phasedb's so that both see the same machine load; each keeps its best round. phasedb's
    time is its tracing (``TransportResult.elapsed_s``); MCML's the whole process, whose
    start and output files cost about a millisecond.
    """
    import os
    import subprocess
    import tempfile
    from pathlib import Path

    import numba

    from .transport import Layer, Sample, run

    mcml = os.environ.get("PHASEDB_MCML")
    cores = int(numba.config.NUMBA_NUM_THREADS)
    rounds = 2 if quick else 5  # best of several: on a shared machine some round finds it idle
    results = {"cores": cores, "mcml": mcml, "stacks": {}}
    lines = [f"photons/s, best of {rounds} interleaved rounds, every MCML tally on MCML's "
             "sample grid (40 x 50 x 1); MCML 1.2.2: "
             + (mcml or "not run (set PHASEDB_MCML to its binary)"),
             f"  {'stack':<38}{'1 thread':>10}{f'{cores} threads':>11}{'MCML':>10}"
             f"{'1t/MCML':>9}{f'{cores}t/MCML':>9}{f'{cores}t/1t':>7}"]
    with tempfile.TemporaryDirectory() as folder:
        for name, spec, g, photons in TRANSPORT_STACKS:
            photons = photons // 10 if quick else photons
            sample = Sample([Layer(t, n, mua, mus, phase, tissue=tissue,
                                   wavelength_nm=436 if tissue else None)
                             for t, n, mua, mus, phase, tissue in spec], grid=_bench_grid())
            fns = {"1": lambda s=sample, p=photons: run(s, photons=p, seed=1, threads=1).elapsed_s,
                   "all": lambda s=sample, p=photons: run(s, photons=p, seed=1, threads=cores).elapsed_s}
            if mcml:
                mci = Path(folder) / "bench.mci"

                def mcml_run(text=mcml_input(spec, g, photons)):
                    mci.write_text(text)
                    t0 = time.perf_counter()
                    subprocess.run([mcml], input="bench.mci\n.\n", text=True, cwd=folder,
                                   check=True, capture_output=True)
                    return time.perf_counter() - t0

                fns["mcml"] = mcml_run
            best = {k: np.inf for k in fns}
            for _ in range(rounds):
                for k, fn in fns.items():
                    best[k] = min(best[k], fn())
            rate = {k: photons / v for k, v in best.items()}
            row = {"photons": photons, "phasedb_1_thread_per_s": rate["1"],
                   "phasedb_all_threads_per_s": rate["all"], "threads_speedup": rate["all"] / rate["1"]}
            cells = f"  {name:<38}{rate['1']:>10.3g}{rate['all']:>11.3g}"
            if mcml:
                row.update(mcml_per_s=rate["mcml"], ratio_1_thread=rate["1"] / rate["mcml"],
                           ratio_all_threads=rate["all"] / rate["mcml"])
                cells += (f"{rate['mcml']:>10.3g}{row['ratio_1_thread']:>9.2f}"
                          f"{row['ratio_all_threads']:>9.2f}")
            else:
                cells += f"{'-':>10}{'-':>9}{'-':>9}"
            lines.append(cells + f"{row['threads_speedup']:>7.2f}")
            results["stacks"][name] = row
    return "\n".join(lines), results


# --- section: build ---


def synthetic_csv(path, n_profiles: int, *, tissue: str = "synthetic", n_tissues: int = 1) -> None:
    """A measurement file of ``n_tissues`` tissues at ``n_profiles`` wavelengths each (300 nm
    up, 0.005 nm apart).

    Each profile is HG truncated at 62.5 deg, with g drifting smoothly with wavelength (and
    shifted from tissue to tissue), cumulated at the 13 shipped bin edges and written to
    0.001 %: a dense, smooth spectrum, like a Mie-generated one. One tissue is named
    ``tissue``; several are ``tissue`` followed by their number.
    """
    from .phase.hg import HenyeyGreenstein

    edges = np.arange(2.5, 63.0, 5.0)
    lines = ["# synthetic spectrum for phasedb bench (HG truncated at 62.5 deg)",
             "tissue,wavelength_nm," + ",".join(f"{e:g}" for e in edges)]
    rad = np.radians(edges)
    for j in range(int(n_tissues)):
        name = tissue if n_tissues == 1 else f"{tissue}{j:03d}"
        for k in range(int(n_profiles)):
            g = 0.75 + 0.15 * np.sin(k / max(n_profiles, 2) * 3.0) + 0.001 * j
            hg = HenyeyGreenstein(g)
            cum = np.asarray(hg.cdf(rad)) / float(hg.cdf(rad[-1])) * 100.0
            cells = [f"{v:.3f}" for v in np.minimum(cum[:-1], 100.0)] + ["100"]
            lines.append(f"{name},{300 + 0.005 * k:.3f}," + ",".join(cells))
    Path(path).write_text("\n".join(lines) + "\n")


_BUILD_CHILD = """
import resource, sys, time
import numpy as np
loadtxt = float("nan")
if sys.argv[3] == "1":  # the same file through numpy.loadtxt first, best of three
    loadtxt = min(_timed(lambda: np.loadtxt(sys.argv[1], delimiter=",", skiprows=2,
                                            usecols=range(1, 15))) for _ in range(3))
from phasedb import PhaseDB
t0 = time.perf_counter()
PhaseDB.build([sys.argv[1]], out=sys.argv[2])
t = time.perf_counter() - t0
print(t, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, loadtxt)
if sys.argv[3] == "1":  # the build's stages again, one by one, imports done: best of two
    from pathlib import Path
    from phasedb.database.build import build_contents
    from phasedb.measured.loader import load_csv_table
    from phasedb.measured.sealed import seal
    from phasedb.measured.store import _write_h5, read_database
    out = Path(sys.argv[2] + ".stages")
    stages = {"read_csv": lambda: load_csv_table(sys.argv[1])}
    stages["fit"] = lambda: build_contents([table])
    stages["write"] = lambda: (_write_h5(out, contents), seal(out, "phasedb"))
    stages["verify"] = lambda: read_database(out)
    for name, fn in stages.items():
        best = min(_timed(fn) for _ in range(2))
        if name == "read_csv":
            table = load_csv_table(sys.argv[1])
        elif name == "fit":
            contents = build_contents([table])
        print(name, best)
    out.unlink()
"""
_TIMED = """
import time
def _timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0
"""


def _build_in_child(csv_path, out_path, *, loadtxt: bool = False):
    """Wall time (s) and peak resident memory (bytes) of ``PhaseDB.build`` in a fresh
    process; with ``loadtxt``, also the best of three ``numpy.loadtxt`` reads of the same
    file in that process before it (s; else NaN), and the build's stages timed one by one
    after it (s, best of two: reading the CSV, grouping and fitting, writing and sealing,
    reading the written file back to verify it)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    done = subprocess.run([sys.executable, "-c", _TIMED + _BUILD_CHILD, str(csv_path),
                           str(out_path), "1" if loadtxt else "0"],
                          capture_output=True, text=True, env=env, check=True)
    first, *stages = done.stdout.splitlines()
    seconds, peak, read_s = first.split()
    if loadtxt:
        return float(seconds), int(peak), float(read_s), {
            name: float(v) for name, v in (line.split() for line in stages)}
    return float(seconds), int(peak), float(read_s)


@benchmark("build")
def _bench_build(quick: bool):
    """Database build time and peak memory against the number of profiles (one tissue).

    Each build runs in its own process (``ru_maxrss`` is its peak); a build of 10 profiles
    gives the fixed cost (interpreter, imports) that the per-profile figures leave out.
    """
    import tempfile

    sizes = (50, 100, 200) if quick else (1000, 10_000, 100_000)
    rows, results = [], {"profiles": {}}
    with tempfile.TemporaryDirectory() as tmp:
        def one(n):
            csv_path = Path(tmp) / f"s{n}.csv"
            synthetic_csv(csv_path, n)
            seconds, peak, _ = _build_in_child(csv_path, Path(tmp) / f"s{n}.h5")
            size = (Path(tmp) / f"s{n}.h5").stat().st_size
            return seconds, peak, csv_path.stat().st_size, size

        base_s, base_peak, _, _ = one(10)
        results["fixed"] = {"seconds": base_s, "peak_bytes": base_peak}
        rows.append(f"fixed cost (10 profiles): {base_s:.2f} s, peak {base_peak / 1e6:.0f} MB")
        rows.append(f"  {'profiles':>9} {'build s':>8} {'us/profile':>11} {'peak MB':>8} "
                    f"{'extra MB':>9} {'bytes/profile':>14} {'CSV MB':>7} {'file MB':>8}")
        for n in sizes:
            s, peak, csv_bytes, h5_bytes = one(n)
            extra = max(peak - base_peak, 0)
            results["profiles"][n] = {"seconds": s, "peak_bytes": peak,
                                      "extra_peak_bytes": extra, "csv_bytes": csv_bytes,
                                      "file_bytes": h5_bytes,
                                      "us_per_profile": (s - base_s) / n * 1e6}
            rows.append(f"  {n:9d} {s:8.2f} {(s - base_s) / n * 1e6:11.1f} {peak / 1e6:8.0f} "
                        f"{extra / 1e6:9.1f} {extra / n:14.0f} {csv_bytes / 1e6:7.2f} "
                        f"{h5_bytes / 1e6:8.2f}")
    first, last = sizes[0], sizes[-1]
    beyond = results["profiles"][first]["seconds"] - base_s
    # On a busy machine the smallest build can take less than the 10-profile one: then
    # its time beyond the fixed cost is noise, and no growth factor is stated.
    growth = (results["profiles"][last]["seconds"] - base_s) / beyond if beyond > 0.05 else None
    results["time_growth"] = {"profiles_ratio": last / first, "time_ratio": growth}
    rows.append(f"time beyond the fixed cost grows {growth:.0f}x for {last // first}x the "
                "profiles (linear: the same factor)" if growth is not None else
                f"time beyond the fixed cost: {first} profiles within the fixed cost's noise "
                f"({beyond:+.2f} s), no growth factor")
    tissues, per = (4, 50) if quick else BUILD_VS_LOADTXT
    with tempfile.TemporaryDirectory() as tmp:
        csv_path = Path(tmp) / "many.csv"
        synthetic_csv(csv_path, per, n_tissues=tissues)
        seconds, peak, read_s, stages = _build_in_child(csv_path, Path(tmp) / "many.h5",
                                                        loadtxt=True)
    ratio = seconds / read_s
    results["vs_loadtxt"] = {"tissues": tissues, "wavelengths": per, "bins": 13,
                             "build_s": seconds, "loadtxt_s": read_s, "ratio": ratio,
                             "fixed_s": base_s, "peak_bytes": peak,
                             "target_ratio": BUILD_TARGET_VS_LOADTXT,
                             "stages_s": stages,
                             "stages_vs_loadtxt": {k: v / read_s for k, v in stages.items()}}
    mark = "met" if ratio <= BUILD_TARGET_VS_LOADTXT else "NOT met"
    rows.append(f"{tissues} tissues x {per} wavelengths x 13 bins ({tissues * per} profiles): "
                f"build {seconds:.2f} s, numpy.loadtxt of the same CSV {read_s:.2f} s (same "
                f"process): {ratio:.1f}x [<= {BUILD_TARGET_VS_LOADTXT:g}x] {mark}; the fixed "
                f"cost above is {base_s:.2f} s of it")
    rows.append("  its stages after the imports, in loadtxt's units: " + ", ".join(
        f"{k} {v:.2f} s ({v / read_s:.1f}x)" for k, v in stages.items()))
    return "\n".join(rows), results


#: The build compared with numpy.loadtxt: (tissues, wavelengths per tissue), 13 bins.
BUILD_VS_LOADTXT = (100, 1000)
#: Target: the build within this factor of numpy.loadtxt's read of the same file.
BUILD_TARGET_VS_LOADTXT = 5.0


# --- section: storage ---
#: Model-only files at this tolerance (pp) against their raw float64 numbers: target ratios.
STORAGE_TOLERANCE_PCT = 0.05
STORAGE_TARGETS = {"intralipid": 50.0, "beads": 10.0}


@benchmark("storage")
def _bench_storage(quick: bool):
    """Model-only database files (``--store model`` at 0.05 pp) against the raw float64
    numbers they replace: the whole file's bytes, for the report's Intralipid-10% set
    (601 x 360) and the polystyrene beads (301 x 180), whose profile ripples with
    wavelength. Each dataset is computed by Mie theory once and cached. Also each file's
    data bytes by part (scores, array or spline; components; mean; recorded errors and the
    other model arrays; grids) and the rest (metadata), and the scores' bytes with their
    headers against the scores as an array."""
    import tempfile

    from .database.db import PhaseDB, default_database_path
    from .spectral.mie_datasets import mie_dataset
    from .validation.compression import FULL_GRID, QUICK_GRID

    grids = {"intralipid": QUICK_GRID if quick else FULL_GRID,
             "beads": {"step_nm": 50.0, "bin_deg": 10.0} if quick else {"step_nm": 2.0, "bin_deg": 1.0}}
    cache = default_database_path().parent
    rows = [f"model-only files at {STORAGE_TOLERANCE_PCT:g} pp against the raw float64 numbers",
            f"  {'dataset':<11}{'profiles':>9}{'bins':>6}{'comps':>6}{'precision':>10}"
            f"{'scores as':>16}{'raw B':>10}{'file B':>9}{'ratio':>8}{'array B':>9}  target"]
    parts = [f"  data bytes by part: {'dataset':<11}{'scores':>7}{'components':>11}{'mean':>6}"
             f"{'errors':>7}{'grids':>6}{'metadata':>9}   scores with headers: stored / as array"]
    notes = []
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, grid in grids.items():
            path = mie_dataset(name, cache, **grid)
            out = Path(tmp) / f"{name}.h5"
            db = PhaseDB.build([], hdf5_files=[path], out=out, store="model",
                               tolerance_pct=STORAGE_TOLERANCE_PCT)
            t = db.compression(name)
            array_bytes = t["bytes_stored"]  # the tissue's arrays as stored (compressed)
            file_bytes = out.stat().st_size
            ratio = t["bytes_raw"] / file_bytes
            target = STORAGE_TARGETS[name]
            storage = t["model_storage"]
            scores = storage["scores"]
            kind = (f"spline {scores['coefficients']}/{t['profiles']}"
                    if scores["kind"] == "cubic B-spline" else "array")
            by_part = _stored_parts(out, name)
            mid = _mid_gap_errors_pct(db, name, path, grid, cache)
            results[name] = {"profiles": t["profiles"], "bins": t["bins"],
                             "components": t["components"], "bytes_raw": t["bytes_raw"],
                             "file_bytes": file_bytes, "ratio": ratio,
                             "array_bytes": array_bytes,
                             "precision": storage["precision"], "scores": scores,
                             "bytes_by_part": by_part, "mid_gap": mid,
                             "max_error_pct": t["max_reconstruction_error_pct"],
                             "target_ratio": target, "grid": grid}
            mark = "met" if ratio >= target else "NOT met"
            rows.append(f"  {name:<11}{t['profiles']:>9}{t['bins']:>6}{t['components']:>6}"
                        f"{storage['precision']:>10}{kind:>16}{t['bytes_raw']:>10}"
                        f"{file_bytes:>9}{ratio:>7.1f}x{array_bytes:>9}  >= {target:g}x {mark}")
            parts.append(f"  {'':<20}{name:<11}{by_part['scores']:>7}{by_part['components']:>11}"
                         f"{by_part['mean']:>6}{by_part['errors']:>7}{by_part['grids']:>6}"
                         f"{file_bytes - sum(by_part.values()):>9}   {scores['bytes']} / "
                         f"{scores['array_bytes']} B")
            if scores["kind"] != "cubic B-spline":
                notes.append(f"  {name}: no spline of the scores: {scores['spline']}")
            notes.append(f"  {name}: at {mid['wavelengths']} wavelengths half-way between "
                         f"stored ones (Mie theory there), the stored model errs by at most "
                         f"{mid['stored_pct']:.4f} pp; with float32 array scores "
                         f"{mid['array_scores_pct']:.4f} pp")
    rows += parts + notes
    rows.append("  (scores as spline c/n: c coefficients per component for n wavelengths; "
                "metadata: the file's headers, attributes and checksum block)")
    return "\n".join(rows), results


#: About this many wavelengths half-way between stored ones are computed to check the
#: interpolated profiles against.
MID_GAP_WAVELENGTHS = 25


def _mid_gap_errors_pct(db, tissue: str, dense_path, grid: dict, cache) -> dict:
    """The stored model's profiles half-way between its wavelengths against Mie theory there.

    About :data:`MID_GAP_WAVELENGTHS` gaps, evenly spread, computed on the same bins (and
    cached like the dataset). Returns the number of wavelengths, the stored model's largest
    error (pp of cumulative) and that of the same model (components, mean) with the raw
    profiles' own scores on it, rounded to float32, in place of a spline's.
    """
    import h5py

    from .spectral.pca import SpectralPCA
    from .spectral.mie_datasets import mie_dataset

    model = db.spectral_model(tissue)
    w = model.wavelengths_nm_
    step = float(grid["step_nm"])
    stride = max(1, round((w.size - 1) / MID_GAP_WAVELENGTHS))
    truth = mie_dataset(tissue, cache, start_nm=float(w[0]) + step / 2,
                        stop_nm=float(w[-1]) - step / 2, step_nm=step * stride,
                        bin_deg=grid["bin_deg"])
    with h5py.File(truth, "r") as f:
        q, want = f["tissues"][tissue]["wavelength_nm"][()], f["tissues"][tissue]["cumulative"][()]
    with h5py.File(dense_path, "r") as f:
        cumulative = f["tissues"][tissue]["cumulative"][()]
    state = model.to_state()
    state["scores"] = model.transform(cumulative).astype(np.float32).astype(np.float64)
    array_model = SpectralPCA.from_state(state)

    def worst(m):
        return float(100.0 * np.max(np.abs(m.predict(q) - want)))

    return {"wavelengths": int(q.size), "stored_pct": worst(model),
            "array_scores_pct": worst(array_model)}


def _stored_parts(path, tissue: str) -> dict:
    """Bytes of a model-only tissue's datasets by part: ``scores`` (array or spline),
    ``components``, ``mean``, ``errors`` (the other model arrays: recorded errors,
    explained variance, wavelengths) and ``grids`` (the tissue's wavelength and angle grids)."""
    import h5py

    out = dict.fromkeys(("scores", "components", "mean", "errors", "grids"), 0)
    with h5py.File(path, "r") as f:
        g = f["tissues"][tissue]
        for key in ("wavelength_nm", "theta_upper_deg"):
            out["grids"] += int(g[key].id.get_storage_size())

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                part = name.split("/")[0]
                part = "scores" if part in ("scores", "scores_spline") else part
                out[part if part in out else "errors"] += int(obj.id.get_storage_size())

        g["models/spectral"].visititems(visit)
    return out


# --- section: peers ---
#: Targets: phasedb's throughput over Mitsuba 3's own samplers' (ratios measured in one
#: process on the same number of samples; above 1 is faster than the renderer's sampler).
PEER_TARGETS = {
    "table_directions_vs_tabphase": 2.0,
    "hg_directions_vs_mitsuba_hg": 0.3,
    "tableset_theta_vs_uniforms": 0.5,
    "tableset_directions_vs_tabphase": 1.0,
    # A material and a wavelength per photon at nearly a single table's speed.
    "tableset_theta_vs_table_theta": 0.8,
    "tableset_directions_vs_table_directions": 0.8,
    "tableset_theta_vs_its_own_table_theta": 0.8,
}


def _mitsuba_llvm():
    """``(mitsuba, drjit)`` with the ``llvm_ad_rgb`` variant set, or ``(None, why)``."""
    try:
        import mitsuba as mi
    except ImportError:
        return None, "Mitsuba 3 is not installed (pip install mitsuba)"
    from .mitsuba.variants import llvm_ready

    ok, why = llvm_ready()
    if not ok:  # checked before any kernel: LLVM 14 or 15 would abort the process there
        return None, f"Mitsuba's llvm variant cannot run: {why}"
    try:
        mi.set_variant("llvm_ad_rgb")
        import drjit as dr

        dr.eval(mi.Float(1.0) + 1.0)  # forces the LLVM backend to start
    except Exception as exc:  # noqa: BLE001 - any failure to start the JIT is reported
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return None, (f"Mitsuba's llvm variant cannot run ({why[:120]}); it needs LLVM >= 16 "
                      "(e.g. Debian's libllvm19) found through DRJIT_LIBLLVM_PATH")
    return (mi, dr), None


#: The propagation direction every direction row scatters about (phasedb and Mitsuba alike):
#: oblique, so that neither side's frame reduces to an axis.
PEER_INCIDENT = (0.36, -0.48, 0.8)


def _mitsuba_samplers(mi, dr, n: int, table_values):
    """Timed callables: Mitsuba's tabphase (1000 values) and hg, direction + pdf, from
    uniforms it is given (fresh each call, evaluated before the clock starts), and the
    mean cosine of each one's directions about :data:`PEER_INCIDENT` (a check that the
    directions were computed at all).

    The interaction carries its shading frame, built from ``wi`` (the reversed propagation
    direction, Mitsuba's convention) as an integrator does: without it, the frame is zero,
    every direction comes out (0, 0, 0) and LLVM drops the direction's arithmetic, which
    times the pdf alone.
    """
    phases = {
        "tabphase": mi.load_dict({"type": "tabphase",
                                  "values": ",".join(repr(float(v)) for v in table_values)}),
        "hg": mi.load_dict({"type": "hg", "g": 0.9}),
    }
    return _mitsuba_phase_rows(mi, dr, phases, n, seed=7)


def _one_thread(fn):
    """``fn()`` with the compiled core on one thread (the thread count restored after)."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return fn()
    finally:
        numba.set_num_threads(before)


@benchmark("peers")
def _bench_peers(quick: bool):
    """Directions at renderer speed: phasedb's compiled core against Mitsuba 3 (llvm)."""
    from .database.db import PhaseDB
    from .phase import kernels as K
    from .phase.compiled import compiled_core
    from .phase.hg import HenyeyGreenstein
    from .phase.table import LookupTable

    n = 200_000 if quick else 4_000_000
    repeat = 3 if quick else 5
    core = compiled_core()
    db = PhaseDB.open()
    prof = db.profile("stratum_corneum", 546)
    table = LookupTable.from_profile(prof)
    hg = HenyeyGreenstein(0.9)
    ts, own, rng, mat, wl = _bench_tableset(quick, n)
    inc = np.array(PEER_INCIDENT)
    q, q2 = rng.random(n), rng.random(n)
    out = np.empty((n, 3))
    out32 = np.empty((n, 3), dtype=np.float32)
    pt, ph = table.packed(), K.pack_phase(hg)
    inc1 = inc.reshape(1, 3)
    empty = np.zeros(0)
    key = np.uint64(99)
    u2 = np.empty((2, n))
    piso = K.pack_phase("isotropic")
    fns = {
        "numpy Generator.random (uniforms only)": lambda: rng.random(n),
        "ceiling: the kernel's uniforms alone (2 per sample)":
            lambda: K.stream_uniforms_into(key, u2),
        "ceiling: isotropic directions (azimuth and rotation)":
            lambda: K.directions_fused(piso.kind, piso.real, piso.index, inc1, key, out),
        "ceiling: isotropic directions, float32 out":
            lambda: K.directions_fused32(piso.kind, piso.real, piso.index, inc1, key, out32),
        "ceiling: writing the (N, 3) float64 output alone (fill)": lambda: out.fill(0.5),
        "table theta (sample)": lambda: table.sample(n, rng=rng),
        "table directions (sample_directions)": lambda: table.sample_directions(inc, n, rng=rng),
        "table directions into a reused out= buffer": lambda: table.sample_directions(
            inc, n, rng=rng, out=out),
        "table directions, float32, reused out= (as Mitsuba's)":
            lambda: table.sample_directions(inc, n, rng=rng, out=out32),
        "table directions from given uniforms": lambda: K.directions_from_uniforms(
            pt.kind, pt.real, pt.index, inc1, q, q2, empty, out),
        "table directions, float32 output (as Mitsuba's)": lambda: table.sample_directions(
            inc, n, rng=rng, dtype=np.float32),
        "HG theta (sample)": lambda: hg.sample(n, rng=rng),
        "HG directions (sample_directions)": lambda: hg.sample_directions(inc, n, rng=rng),
        "HG directions into a reused out= buffer": lambda: hg.sample_directions(
            inc, n, rng=rng, out=out),
        "HG directions, float32, reused out= (as Mitsuba's)": lambda: hg.sample_directions(
            inc, n, rng=rng, out=out32),
        "HG directions from given uniforms": lambda: K.directions_from_uniforms(
            ph.kind, ph.real, ph.index, inc1, q, q2, empty, out),
        "HG directions, float32 output (as Mitsuba's)": lambda: hg.sample_directions(
            inc, n, rng=rng, dtype=np.float32),
        "one table of the set, theta (LookupTable.sample)": lambda: own.sample(n, rng=rng),
        "table set theta, mixed (sample)": lambda: ts.sample(mat, wl, rng=rng),
        # On one thread, as LookupTable.sample runs (numpy's generator, then the look-up):
        # the per-core cost, whatever the other core is doing.
        "table set theta, mixed, one thread (sample)": lambda: _one_thread(
            lambda: ts.sample(mat, wl, rng=rng)),
        "table set theta, mixed, nearest (one table per photon)": lambda: ts.sample(
            mat, wl, rng=rng, between="nearest"),
        "table set theta, mixed, given uniforms (ppf)": lambda: ts.ppf(q, mat, wl),
        "table set directions, mixed": lambda: ts.directions(inc, mat, wl, rng=rng),
        "table set directions, mixed, float32, reused out=": lambda: ts.directions(
            inc, mat, wl, rng=rng, out=out32),
    }
    compile_s = {}
    for name, fn in fns.items():  # warm-up: first calls compile or load the core
        t0 = time.perf_counter()
        fn()
        compile_s[name] = time.perf_counter() - t0
    label = {"tabphase": "Mitsuba 3 llvm_ad_rgb tabphase (1000 values), direction + pdf",
             "hg": "Mitsuba 3 llvm_ad_rgb hg, direction + pdf"}
    mitsuba, why = _mitsuba_llvm()
    peers = {}
    if mitsuba is not None:
        values = np.linspace(1.0, 0.01, 1000)
        mi_fns, mean_cos = _mitsuba_samplers(*mitsuba, n, values)
        for name, fn in mi_fns.items():
            fn()  # compiles the kernel
        # Each sampler's mean cosine against its phase function's own (HG: g; the table:
        # its values' density on the regular cos-theta grid), so a row that computed no
        # directions is seen.
        mu_grid = np.linspace(-1.0, 1.0, values.size)
        expected = {"hg": 0.9, "tabphase": float(np.trapezoid(mu_grid * values, mu_grid)
                                                 / np.trapezoid(values, mu_grid))}
        check = {k: (mean_cos(k), v) for k, v in expected.items()}
        peers = {label[k]: fn for k, fn in mi_fns.items()}
    # Mitsuba in the same interleaved rounds: every row finds the caches as the others left
    # them (a peer timed in a row of its own would run on its previous call's warm buffers).
    times = best_times_s({**fns, **peers}, repeat=repeat, self_timed=set(peers))
    rate = {k: n / v for k, v in times.items()}
    tab = rate.get(label["tabphase"])
    mhg = rate.get(label["hg"])
    uni = rate["numpy Generator.random (uniforms only)"]
    ratios = {
        "table_directions_vs_tabphase": None if tab is None
        else rate["table directions (sample_directions)"] / tab,
        "table_directions_from_uniforms_vs_tabphase": None if tab is None
        else rate["table directions from given uniforms"] / tab,
        "hg_directions_vs_mitsuba_hg": None if mhg is None
        else rate["HG directions (sample_directions)"] / mhg,
        "hg_directions_from_uniforms_vs_mitsuba_hg": None if mhg is None
        else rate["HG directions from given uniforms"] / mhg,
        "hg_directions_float32_vs_mitsuba_hg": None if mhg is None
        else rate["HG directions, float32 output (as Mitsuba's)"] / mhg,
        "table_directions_float32_vs_tabphase": None if tab is None
        else rate["table directions, float32 output (as Mitsuba's)"] / tab,
        "table_directions_float32_out_vs_tabphase": None if tab is None
        else rate["table directions, float32, reused out= (as Mitsuba's)"] / tab,
        "hg_directions_float32_out_vs_mitsuba_hg": None if mhg is None
        else rate["HG directions, float32, reused out= (as Mitsuba's)"] / mhg,
        "tableset_directions_float32_out_vs_tabphase": None if tab is None
        else rate["table set directions, mixed, float32, reused out="] / tab,
        "isotropic_float32_ceiling_vs_mitsuba_hg": None if mhg is None
        else rate["ceiling: isotropic directions, float32 out"] / mhg,
        "isotropic_float32_ceiling_vs_tabphase": None if tab is None
        else rate["ceiling: isotropic directions, float32 out"] / tab,
        "tableset_theta_ceiling_vs_tabphase": None if tab is None
        else rate["table set theta, mixed (sample)"] / tab,
        "tableset_theta_vs_uniforms": rate["table set theta, mixed (sample)"] / uni,
        "tableset_directions_vs_tabphase": None if tab is None
        else rate["table set directions, mixed"] / tab,
        "table_theta_vs_uniforms": rate["table theta (sample)"] / uni,
        "tableset_theta_vs_table_theta":
            rate["table set theta, mixed (sample)"] / rate["table theta (sample)"],
        "tableset_directions_vs_table_directions":
            rate["table set directions, mixed"] / rate["table directions (sample_directions)"],
        "tableset_theta_vs_its_own_table_theta":
            rate["table set theta, mixed (sample)"]
            / rate["one table of the set, theta (LookupTable.sample)"],
        "tableset_theta_one_thread_vs_table_theta":
            rate["table set theta, mixed, one thread (sample)"] / rate["table theta (sample)"],
        "tableset_theta_nearest_vs_table_theta":
            rate["table set theta, mixed, nearest (one table per photon)"]
            / rate["table theta (sample)"],
    }
    import numba

    res = {"n": n, "threads": int(numba.get_num_threads()), "compiled_core": core is not None,
           "per_s": rate, "ratios": ratios, "targets": dict(PEER_TARGETS),
           "first_call_s": compile_s, "mitsuba": why or "llvm_ad_rgb",
           "mitsuba_mean_cos": None if mitsuba is None else
           {k: {"measured": a, "expected": b} for k, (a, b) in check.items()}}
    lines = [f"N = {n} samples per call, best of {repeat} interleaved rounds, "
             f"{res['threads']} threads; compiled core: {'on' if core is not None else 'off'}",
             f"{'sampler':<66}{'M/s':>9}"]
    lines += [f"{k:<66}{v / 1e6:>9.1f}" for k, v in rate.items()]
    if why:
        lines.append(f"Mitsuba rows: {why}")
    else:
        lines.append("Mitsuba's directions, mean cosine (measured / expected): " + ", ".join(
            f"{k} {a:.4f} / {b:.4f}" for k, (a, b) in check.items()))
    lines.append("ratios (target in brackets):")
    for k, v in ratios.items():
        tgt = PEER_TARGETS.get(k)
        shown = "n/a (no Mitsuba)" if v is None else f"{v:.2f}"
        mark = "" if tgt is None or v is None else "  " + verdict(v >= tgt)
        lines.append(f"  {k:<48}{shown:>18}" + (f"  [>= {tgt}]" if tgt else "") + mark)
    first = max(compile_s.values())
    lines.append(f"slowest first call (compiles or loads the core from its disk cache): "
                 f"{first:.2f} s")
    return "\n".join(lines), res


# --- section: mitsuba ---
#: Targets of the Mitsuba plugin (ratios of rates in one process; render: a time ratio).
MITSUBA_TARGETS = {
    "plugin_vs_tabphase_mono": 0.8,
    "plugin_vs_tabphase_spectral": 0.5,
    "render_time_plugin_vs_tabphase": 1.3,
}


def _mitsuba_phase_rows(mi, dr, phases: dict, n: int, spectral_nm=None, seed: int = 17):
    """Timed callables: each phase function's ``sample`` (direction, weight, pdf) for ``n``
    interactions from fresh uniforms (and, in spectral variants, fresh path wavelengths),
    evaluated before the clock starts; and each one's mean cosine about
    :data:`PEER_INCIDENT` (a check that the directions were computed)."""
    ctx = mi.PhaseFunctionContext()
    rng = np.random.default_rng(seed)
    ux, uy, uz = PEER_INCIDENT
    last = {}

    def make(name, pf):
        def run_once():
            mei = dr.zeros(mi.MediumInteraction3f, n)
            mei.wi = mi.Vector3f(-ux, -uy, -uz)
            mei.sh_frame = mi.Frame3f(mei.wi)
            if spectral_nm is not None:
                lo, hi = spectral_nm
                mei.wavelengths = mi.Spectrum(*[mi.Float(rng.uniform(lo, hi, n).astype(np.float32))
                                                for _ in range(dr.size_v(mi.Spectrum))])
            u1 = mi.Float(rng.random(n, dtype=np.float32))
            u2 = mi.Point2f(mi.Float(rng.random(n, dtype=np.float32)),
                            mi.Float(rng.random(n, dtype=np.float32)))
            dr.eval(mei, u1, u2)
            dr.sync_thread()
            t0 = time.perf_counter()
            wo, w, pdf = pf.sample(ctx, mei, u1, u2)
            dr.eval(wo, w, pdf)
            dr.sync_thread()  # the LLVM backend runs kernels asynchronously
            elapsed = time.perf_counter() - t0
            last[name] = wo
            return elapsed
        return run_once

    def mean_cos(name):
        wo = last[name]
        return float(np.mean(np.asarray(wo.x) * ux + np.asarray(wo.y) * uy + np.asarray(wo.z) * uz))

    fns = {k: make(k, pf) for k, pf in phases.items()}
    if spectral_nm is not None and "tabphase" in phases:
        # The ceiling of an exact spectral plugin in Mitsuba's own code: tabphase sampling
        # one direction and evaluating three more (distinct) directions, as four channels'
        # densities at the sampled one would cost.
        tab = phases["tabphase"]

        class _FourChannels:
            def sample(self, ctx, mei, u1, u2):
                wo, w, pdf = tab.sample(ctx, mei, u1, u2)
                for k, v in enumerate((mi.Vector3f(wo.y, wo.z, wo.x), mi.Vector3f(wo.z, wo.x, wo.y),
                                       -wo)):
                    pdf = pdf + tab.eval_pdf(ctx, mei, v)[1]
                return wo, w, pdf

        fns["ceiling: tabphase sample + 3 eval_pdf"] = make("ceiling: tabphase sample + 3 eval_pdf",
                                                           _FourChannels())
    return fns, mean_cos


def _mitsuba_scalar_rows(mi, phases: dict, n: int, spectral_nm=None):
    """The scalar variants' rows: one Python call per interaction (no JIT)."""
    ctx = mi.PhaseFunctionContext()
    rng = np.random.default_rng(17)
    mei = mi.MediumInteraction3f()
    mei.wi = mi.Vector3f(*[-float(x) for x in PEER_INCIDENT])
    mei.sh_frame = mi.Frame3f(mei.wi)
    if spectral_nm is not None:
        mei.wavelengths = mi.Spectrum(*[float(w) for w in rng.uniform(*spectral_nm, 4)])
    u = rng.random((n, 3)).astype(np.float32).tolist()

    def make(pf):
        def run_once():
            t0 = time.perf_counter()
            for a, b, c in u:
                pf.sample(ctx, mei, a, mi.Point2f(b, c))
            return time.perf_counter() - t0
        return run_once

    return {k: make(pf) for k, pf in phases.items()}


@benchmark("mitsuba")
def _bench_mitsuba(quick: bool):
    """The "phasedb" Mitsuba phase function against tabphase and hg, and a render with it."""
    from .database.db import PhaseDB
    from .export.formats import export_profile
    from .export.mitsuba import write_mitsuba
    from .mitsuba.plugin import register
    from .mitsuba.variants import import_mitsuba, llvm_ready
    from .phase.fit import fit_hg
    from .validation.phantom import render as rmod
    from .validation.phantom.spectral import BANDS_NM, skin_tables

    try:
        mi, dr = import_mitsuba()
    except ImportError as exc:
        return f"Mitsuba rows: {exc}", {"mitsuba": str(exc)}
    ok, why = llvm_ready()
    jit = ok
    n = (200_000 if quick else 4_000_000) if jit else 2_000
    repeat = 3 if quick else 5
    db = PhaseDB.open()
    prof = db.profile("epidermis", 436)
    g = float(fit_hg(prof, "rms").g)
    # 1000 values, as the peers rows (the export refuses this size, whose cdf misses the
    # measured one by 3e-5 > 1e-6: irrelevant to the cost per sample)
    values = write_mitsuba(prof, 1000)
    ts = skin_tables(db)
    import tempfile

    tmp = tempfile.TemporaryDirectory()
    path = ts.save(Path(tmp.name) / "bench_skin.h5")
    spectral_nm = (BANDS_NM[0][0], BANDS_NM[-1][1])
    variants = ("llvm_ad_mono", "llvm_ad_spectral") if jit else ("scalar_rgb", "scalar_spectral")
    rates, checks = {}, {}
    for variant in variants:
        mi.set_variant(variant)
        register()
        spectral = mi.is_spectral
        plugin = {"type": "phasedb", "tables": str(path), "material": "epidermis",
                  "extrapolate": "clamp"}
        if not spectral:
            plugin["wavelengths_nm"] = 436.0
        phases = {"plugin": mi.load_dict(plugin),
                  "tabphase": mi.load_dict({"type": "tabphase", "values": values}),
                  "hg": mi.load_dict({"type": "hg", "g": g})}
        if jit:
            fns, mean_cos = _mitsuba_phase_rows(mi, dr, phases, n,
                                                spectral_nm=spectral_nm if spectral else None)
            for fn in fns.values():
                fn()  # compiles the kernel
            checks[variant] = {k: mean_cos(k) for k in fns}
        else:
            fns = _mitsuba_scalar_rows(mi, phases, n, spectral_nm if spectral else None)
        times = best_times_s(fns, repeat=repeat, self_timed=set(fns))
        for k, v in times.items():
            rates[f"{variant} {k}"] = n / v
    # The render of the test scene (a back-lit epidermis sheet at 436 nm): plugin vs tabphase.
    mono = variants[0]
    res, spp = ((64, 16) if quick else (128, 32)) if jit else (12, 4)
    mono_scene = build_mono_tables(db)
    mono_path = mono_scene.save(Path(tmp.name) / "bench_epi436.h5")
    renders = {
        "plugin": {"type": "phasedb", "tables": str(mono_path), "wavelengths_nm": 436.0},
        "tabphase": {"type": "tabphase", "values": export_profile(prof, "mitsuba").text},
    }

    def render_fn(phase):
        def once():
            r = rmod.render_sheet(phase, 0.9, "back", resolution=res, spp=spp, seeds=(1,),
                                  variant=mono)
            return r.seconds
        return once

    rfns = {k: render_fn(v) for k, v in renders.items()}
    for fn in rfns.values():
        fn()  # compiles
    render_s = best_times_s(rfns, repeat=3 if quick else 5, self_timed=set(rfns))
    tmp.cleanup()
    m0, m1 = variants
    ratios = {
        "plugin_vs_tabphase_mono": rates[f"{m0} plugin"] / rates[f"{m0} tabphase"],
        "plugin_vs_hg_mono": rates[f"{m0} plugin"] / rates[f"{m0} hg"],
        "plugin_vs_tabphase_spectral": rates[f"{m1} plugin"] / rates[f"{m1} tabphase"],
        "plugin_vs_hg_spectral": rates[f"{m1} plugin"] / rates[f"{m1} hg"],
        "render_time_plugin_vs_tabphase": render_s["plugin"] / render_s["tabphase"],
    }
    ceiling = f"{m1} ceiling: tabphase sample + 3 eval_pdf"
    if ceiling in rates:
        ratios["ceiling_four_channel_tabphase_vs_tabphase_spectral"] = (
            rates[ceiling] / rates[f"{m1} tabphase"])
        ratios["plugin_vs_four_channel_tabphase_spectral"] = rates[f"{m1} plugin"] / rates[ceiling]
    note = None if jit else (f"{why}; the rows ran on the scalar variants (one Python call per "
                             "interaction: not the renderer's speed)")
    res_d = {"n": n, "variants": list(variants), "per_s": rates, "render_s": render_s,
             "render": {"resolution": res, "spp": spp, "scene": "back-lit epidermis sheet, 436 nm"},
             "ratios": ratios, "targets": dict(MITSUBA_TARGETS), "mean_cos": checks,
             "note": note}
    lines = [f"N = {n} interactions per call, best of {repeat} interleaved rounds; "
             f"plugin: epidermis of the skin sheet's table set (spectral: path wavelengths "
             f"uniform in {spectral_nm[0]:g}-{spectral_nm[1]:g} nm); tabphase: the 436 nm "
             f"profile exported with 1000 values; hg: g = {g:.3f}",
             f"{'row':<58}{'M/s':>9}"]
    lines += [f"{k:<58}{v / 1e6:>9.2f}" for k, v in rates.items()]
    lines.append(f"render {res}x{res}, {spp} spp ({mono}): plugin {render_s['plugin']:.2f} s, "
                 f"tabphase {render_s['tabphase']:.2f} s")
    if note:
        lines.append(f"Mitsuba rows: {note}")
    lines.append("ratios (target in brackets):")
    for k, v in ratios.items():
        tgt = MITSUBA_TARGETS.get(k)
        if tgt is None:
            mark = ""
        elif k.startswith("render_time"):
            mark = f"  [<= {tgt}]" + ("  met" if v <= tgt else "  NOT met")
        else:
            mark = f"  [>= {tgt}]" + ("  met" if v >= tgt else "  NOT met")
        lines.append(f"  {k:<52}{v:>8.2f}{mark}")
    return "\n".join(lines), res_d


def build_mono_tables(db):
    """The render test's table set: epidermis at 436 nm, ``"linear-mu"`` (tabphase's model)."""
    from .scene.build import build_tables
    from .scene.scene import Scene

    text = ('wavelengths = [436.0]\naccuracy = { cdf_error = 1e-3 }\n'
            '[tables]\nmethod = "linear-mu"\n[[materials]]\nname = "epidermis"\n'
            'tissue = "epidermis"\n')
    return build_tables(Scene.from_toml(text, source="bench render"), db)
