"""Experiments 1 and 2 of docs/method.md section 7, as functions returning plain data.

Experiment 1: for stratum corneum and epidermis at 436 and 546 nm, ``N = 1e5`` angles from
each sampler (the published table, the default table, HG with the RMS-fitted g and with the
literature g), binned into the 13 measurement bins (HG samples beyond 62.5 degrees are
discarded); the per-bin relative error ``|F_sampled - F| / F * 100`` is reported as its
maximum and its average over the bins.

Experiment 2 (the virtual goniometer): the same with ``N = 1e6``, and the BTDF per bin of the
data and of every sampler (:meth:`phasedb.goniometer.Goniometer.btdf`).

Next to every sampled figure stands

* ``bias_max_pct`` / ``bias_avg_pct``: the same error computed from the sampler's exact,
  noise-free bin fractions (no sampling), i.e. its systematic error;
* ``noise_floor``: the error an unbiased sampler would show with the same number of kept
  samples, from the multinomial standard error of the measured bin probabilities
  (:func:`phasedb.goniometer.noise_floor`). A sampled error at the floor means "no bias
  visible at this N"; an error far above it is the sampler's bias.

Everything returned is plain Python / numpy data (dicts, lists, arrays) so that
``phasedb goniometer`` and ``phasedb report`` can print or plot it.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from ..foundation.errors import ParameterError
from ..foundation.numerics import check_size
from .goniometer import Goniometer, noise_floor, relative_error_pct
from ..measured.profile import Profile
from ..phase.table import DEFAULT_METHOD, LookupTable

__all__ = [
    "EXPERIMENT_CASES",
    "LITERATURE_G",
    "PUBLISHED_RMS_G",
    "DEFAULT_SEED",
    "hg_sampler_name",
    "sampler_label",
    "cases_in",
    "default_samplers",
    "run_samplers",
    "experiment1",
    "experiment2",
    "format_results",
]

#: The (tissue, wavelength_nm) pairs of the published experiments.
EXPERIMENT_CASES = (
    ("stratum_corneum", 436.0),
    ("stratum_corneum", 546.0),
    ("epidermis", 436.0),
    ("epidermis", 546.0),
)

#: Literature g (van Gemert et al. 1989, least squares; docs/method.md section 4).
LITERATURE_G: Mapping[tuple, float] = {
    ("stratum_corneum", 436.0): 0.900,
    ("stratum_corneum", 546.0): 0.917,
    ("epidermis", 436.0): 0.748,
    ("epidermis", 546.0): 0.781,
}

#: Published RMS fits (Baranoski, Krishnaswamy and Kimmel; docs/method.md section 4): the
#: values :func:`phasedb.phase.fit.fit_hg` is checked against, to the digits published.
#: Stratum corneum at 436 nm is their per-metric table's 0.93445 (their Table 4); their
#: summary table's 0.935 is that value rounded twice (0.93445 -> 0.9345 -> 0.935).
PUBLISHED_RMS_G: Mapping[tuple, float] = {
    ("stratum_corneum", 436.0): 0.93445,
    ("stratum_corneum", 546.0): 0.943,
    ("epidermis", 436.0): 0.761,
    ("epidermis", 546.0): 0.821,
}

#: Seed of the experiments and of ``phasedb goniometer`` unless one is given.
DEFAULT_SEED = 1984


def hg_sampler_name(g: float) -> str:
    """The sampler name of HG with asymmetry ``g``: ``"hg:G"`` (G to 6 significant digits)."""
    return f"hg:{float(g):.6g}"


def sampler_label(name: str, info: Mapping) -> str:
    """What a sampler is, in words, for tables and legends.

    ``info`` is a sampler's info (as :func:`default_samplers` gives it, or a
    :func:`run_samplers` entry, which carries it): tables by method and size, HG by its g and
    where that g comes from. Without info the name itself is returned.

    Examples
    --------
    >>> sampler_label("hg:0.934454", {"kind": "hg", "g": 0.934454, "g_source": "rms-fit"})
    'HG, g fitted (RMS) = 0.934'
    >>> sampler_label("table-published", {"kind": "table", "method": "published", "size": 1000})
    'published table (T = 1000)'
    """
    kind = info.get("kind")
    if kind == "table":
        method, size = info.get("method"), info.get("size")
        if method == "published":
            return f"published table (T = {size})"
        which = "phasedb default table" if name == "table" else "table"
        return f"{which} '{method}' (T = {size})"
    if kind == "hg":
        g = float(info["g"])
        return {"rms-fit": f"HG, g fitted (RMS) = {g:.3f}",
                "literature": f"HG, literature g = {g:.3f}"}.get(info.get("g_source"),
                                                                 f"HG, g = {g:.3f}")
    return str(name)


def cases_in(db, cases=EXPERIMENT_CASES, *, limit: int = 4) -> tuple:
    """The experiment cases a database holds.

    The published cases (:data:`EXPERIMENT_CASES`) that ``db`` measures; if it measures none
    of them, the first measured wavelength of each tissue (up to ``limit``), so that the
    experiments run on any database.
    """
    have = {(t, float(w)) for t in db.tissues for w in db.wavelengths(t)}
    out = tuple((t, float(w)) for t, w in cases if (t, float(w)) in have)
    if out:
        return out
    return tuple((t, float(db.wavelengths(t)[0])) for t in db.tissues)[:limit]


def default_samplers(profile: Profile, g_values=None, *, literature: bool = False,
                     table_method: str = DEFAULT_METHOD) -> dict:
    """The samplers compared in the experiments, by name.

    Parameters
    ----------
    profile : Profile
    g_values : sequence of float, optional
        HG asymmetry parameters; default the RMS fit of :func:`phasedb.hg.fit_hg`.
    literature : bool, optional
        Also add HG with the literature g of :data:`LITERATURE_G` (when it has the profile).
    table_method : str, optional
        Method of the ``"table"`` sampler.

    Returns
    -------
    dict
        ``{name: (distribution, info)}`` with ``info`` a dict (``kind``, and for HG ``g``
        and ``g_source``) in insertion order: ``table-published``, ``table``, ``hg:...``.
    """
    from ..phase.hg import HenyeyGreenstein
    from ..phase.fit import fit_hg

    out = {
        "table-published": (LookupTable.from_profile(profile, method="published"),
                            {"kind": "table", "method": "published", "size": 1000}),
    }
    t = LookupTable.from_profile(profile, method=table_method)
    out["table"] = (t, {"kind": "table", "method": t.method, "size": t.size})
    if g_values is None:
        gs = [(float(fit_hg(profile, metric="rms").g), "rms-fit")]
    else:
        gs = [(float(g), "given") for g in g_values]
    if literature:
        key = (profile.tissue, float(profile.wavelength_nm))
        if key in LITERATURE_G:
            gs.append((LITERATURE_G[key], "literature"))
    for g, src in gs:
        out.setdefault(hg_sampler_name(g), (HenyeyGreenstein(g), {"kind": "hg", "g": g,
                                                                  "g_source": src}))
    return out


#: Fewest samples per sampler an experiment accepts (fewer give noise, not errors).
MIN_SAMPLES = 100
#: Bytes per sample a goniometer run needs at once (the angles and their bin indices).
SAMPLE_BYTES = 24


def check_samples(n, name: str = "n") -> int:
    """A sample count of an experiment: an integer >= :data:`MIN_SAMPLES` that fits in memory.

    Integral floats (``1e5``) are accepted, as the command line writes them.

    Raises
    ------
    ParameterError
        Not an integer, below :data:`MIN_SAMPLES`, or needing more than
        :data:`phasedb.foundation.numerics.MAX_CALL_BYTES` (the message states how much).
    """
    if isinstance(n, (float, np.floating)) and np.isfinite(n) and float(n).is_integer():
        n = int(n)
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < MIN_SAMPLES:
        raise ParameterError(f"{name} must be an integer >= {MIN_SAMPLES}, got {n!r}")
    return check_size(int(n), name, bytes_per_item=SAMPLE_BYTES)


def run_samplers(profile: Profile, samplers: Mapping, n: int, *, seed=DEFAULT_SEED,
                 goniometer: Goniometer | None = None, progress=None) -> dict:
    """Sample every sampler ``n`` times and read the samples with the goniometer.

    Parameters
    ----------
    profile : Profile
        The measured profile; its bin fractions are the reference.
    samplers : mapping
        ``{name: distribution}`` or ``{name: (distribution, info_dict)}``; a distribution
        has ``sample(size, rng=)`` and ``cdf`` (or ``bin_fractions(edges)``).
    n : int
        Samples per sampler (before discarding).
    seed : int, optional
        Sampler ``k`` (in mapping order) draws from ``SeedSequence(seed).spawn(K)[k]``.
    goniometer : Goniometer, optional
        Default: the measurement bins. With other bins the reference is the profile's
        cumulative (its own interpolation) at those bins.
    progress : callable, optional
        Called with each sampler name before it runs.

    Returns
    -------
    dict
        ``tissue``, ``wavelength_nm``, ``n``, ``seed``, ``bins_deg``, ``centres_deg``,
        ``measured_fractions``, ``measured_btdf_per_sr`` and ``samplers``: name ->
        ``fractions``, ``relative_error_pct``, ``relative_error_max_pct``,
        ``relative_error_avg_pct``, ``bias_pct``, ``bias_max_pct``, ``bias_avg_pct``,
        ``n_kept``, ``discarded_share``, ``expected_discarded_share``, ``btdf_per_sr``,
        ``noise_floor`` (dict) and the sampler's info.
    """
    n = check_samples(n, "n")
    gon = Goniometer() if goniometer is None else goniometer
    if goniometer is None and np.array_equal(gon.edges_deg[1:], profile.theta_upper_deg):
        ref = profile.bin_fractions()
    else:
        ref, _ = gon.expected_fractions(profile)
    names = list(samplers)
    seeds = np.random.SeedSequence(seed).spawn(len(names))
    out = {}
    for name, ss in zip(names, seeds):
        if progress is not None:
            progress(name)
        entry = samplers[name]
        dist, info = entry if isinstance(entry, tuple) else (entry, {})
        theta = dist.sample(n, rng=np.random.default_rng(ss))
        res = gon.compare(theta, ref)
        exact, kept = gon.expected_fractions(dist)
        bias = relative_error_pct(exact, ref)
        ok = np.isfinite(bias)
        floor = noise_floor(ref, max(res["n_kept"], 1))
        res.update(
            bias_pct=bias,
            bias_max_pct=float(bias[ok].max()) if ok.any() else math.nan,
            bias_avg_pct=float(bias[ok].mean()) if ok.any() else math.nan,
            expected_fractions=exact,
            expected_discarded_share=1.0 - kept,
            noise_floor=floor.to_dict(),
        )
        res.update(info)
        out[name] = res
    return {
        "tissue": profile.tissue,
        "wavelength_nm": profile.wavelength_nm,
        "n": n,
        "seed": seed,
        "bins_deg": gon.bins_deg,
        "centres_deg": gon.centres_deg,
        "measured_fractions": np.asarray(ref, dtype=np.float64),
        "measured_btdf_per_sr": gon.btdf(ref),
        "samplers": out,
    }


def _profiles(source, cases):
    """Profiles for ``cases`` from a PhaseDB, a mapping or None (the shipped database)."""
    if source is None:
        from ..database.db import PhaseDB

        source = PhaseDB.open()
    if hasattr(source, "profile"):
        return [source.profile(t, w) for t, w in cases]
    return [source[(t, float(w))] for t, w in cases]


def experiment1(source=None, *, n: int = 100_000, seed=DEFAULT_SEED, cases=EXPERIMENT_CASES,
                progress=None) -> list:
    """Experiment 1: per-bin relative errors of every sampler at ``N = 1e5``.

    Parameters
    ----------
    source : PhaseDB or mapping ``{(tissue, wavelength_nm): Profile}``, optional
        Where the profiles come from; default the shipped database.
    n, seed : int
        Samples per sampler; base seed (case ``k`` uses ``seed + k``).
    cases : sequence of (tissue, wavelength_nm)

    Returns
    -------
    list of dict
        One :func:`run_samplers` result per case; samplers ``table-published``, ``table``,
        ``hg:<rms fit>``, ``hg:<literature>``.
    """
    out = []
    for k, prof in enumerate(_profiles(source, cases)):
        s = default_samplers(prof, literature=True)
        out.append(run_samplers(prof, s, n, seed=seed + k, progress=progress))
    return out


def experiment2(source=None, *, n: int = 1_000_000, seed=DEFAULT_SEED + 100,
                cases=EXPERIMENT_CASES, progress=None) -> list:
    """Experiment 2, the virtual goniometer: as :func:`experiment1` with ``N = 1e6``.

    Each result carries the BTDF (1/sr) per bin of the data (``measured_btdf_per_sr``) and
    of every sampler (``samplers[name]["btdf_per_sr"]``); the BTDF's per-bin relative error
    equals that of the fractions (the same factor ``1 / (dOmega_i cos theta_i)`` divides both).
    """
    return experiment1(source, n=n, seed=seed, cases=cases, progress=progress)


def format_results(results: list) -> str:
    """A plain-text table: one row per case and sampler, errors next to their noise floor."""
    head = (f"{'tissue':<16}{'nm':>5}  {'sampler':<16}{'N kept':>9}{'disc%':>7}"
            f"{'max%':>8}{'avg%':>8}{'floor max%':>11}{'floor avg%':>11}"
            f"{'bias max%':>11}{'bias avg%':>11}")
    lines = [head, "-" * len(head)]
    for r in results:
        for name, s in r["samplers"].items():
            f = s["noise_floor"]
            lines.append(
                f"{r['tissue']:<16}{r['wavelength_nm']:>5g}  {name:<16}{s['n_kept']:>9d}"
                f"{100 * s['discarded_share']:>7.2f}{s['relative_error_max_pct']:>8.2f}"
                f"{s['relative_error_avg_pct']:>8.2f}{f['expected_max_pct']:>11.2f}"
                f"{f['expected_avg_pct']:>11.2f}{s['bias_max_pct']:>11.2g}"
                f"{s['bias_avg_pct']:>11.2g}"
            )
    return "\n".join(lines)
