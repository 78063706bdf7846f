"""The speed-against-error trade-off of the table samplers (docs/method.md section 7).

For every registered table method (:data:`~phasedb.phase.table.TABLE_METHODS`, whatever it
holds), every size in :data:`SIZES` and both storage precisions, a table is built with the
public :class:`~phasedb.phase.table.LookupTable` API and measured three ways, none of them
by sampling:

* against **known smooth truths** seen at full angular resolution (:func:`hg_truth`: HG
  with g = 0.9 truncated at 62.5 degrees; :func:`mie_truth`: a polydisperse Mie
  suspension over the whole sphere): the sup of ``|cdf_table - cdf_truth|`` on a grid of
  angles denser than the truth's own nodes, and the worst per-bin relative error of the
  table's exact bin fractions against the truth's;
* against the **profile of a wavelength between measurements** (the spectral model's
  reconstruction, as a user would get it): the worst per-bin relative error (the bin bias);
* its **cost**: sampling throughput (of the table of the HG truth) relative to numpy drawing
  the same number of uniforms, timed in interleaved rounds in this process, and the stored
  bytes (``nbytes``).

HG and the published table are added as single points. Everything but the throughput is
deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..foundation.errors import ParameterError

__all__ = ["SIZES", "QUICK_SIZES", "Truth", "TruncatedHG", "hg_truth", "mie_truth", "interpolated_case",
           "tradeoff_study"]

#: Table sizes of the study (requested ``size``; a table reports its own ``size``).
SIZES = (16, 64, 256, 1024, 4096, 16384, 65536)
#: Sizes of a quick run (tests, ``--quick``): building the tables of 65536 entries was most
#: of the study's time there.
QUICK_SIZES = (16, 256, 4096)
#: Entries of the published baseline table, which its authors stored in 4-byte floats.
PUBLISHED_SIZE = 1000
#: Storage precisions compared.
DTYPES = (np.float64, np.float32)

#: g of the HG truth.
HG_TRUTH_G = 0.9



@dataclass(frozen=True)
class Truth:
    """A known distribution, a tabulation of it, and the points where it is checked.

    Attributes
    ----------
    name : str
        Short key (``"hg"``, ``"mie"``).
    label : str
        What it is, in words (for tables and legends).
    dist : object
        The truth itself, with exact ``cdf`` and ``ppf`` (radians); tables are built from it
        with ``LookupTable.from_distribution``.
    profile : Profile
        The truth tabulated at many angles, for the methods that model a profile's points
        (``from_distribution`` refuses them) and for fitting HG.
    eval_theta : ndarray, shape (k,)
        Angles (radians) of the sup cdf error: a uniform grid and the tabulation's nodes.
    eval_cdf : ndarray, shape (k,)
        The truth's cumulative there.
    bin_edges : ndarray, shape (b + 1,)
        Edges (radians) of the bins of the per-bin error.
    bin_fractions : ndarray, shape (b,)
        The truth's exact fractions in those bins.
    """

    name: str
    label: str
    dist: object
    profile: object
    eval_theta: np.ndarray
    eval_cdf: np.ndarray
    bin_edges: np.ndarray
    bin_fractions: np.ndarray

    @classmethod
    def of(cls, name, label, dist, profile, bin_edges, *, points: int = 20001):
        theta_max = float(dist.ppf(1.0))
        ev = np.unique(np.concatenate([np.linspace(0.0, theta_max, points),
                                       np.radians(profile.theta_upper_deg)]))
        ev = ev[ev <= theta_max]
        fr = np.diff(np.asarray(dist.cdf(bin_edges), dtype=np.float64))
        return cls(name, label, dist, profile, ev, np.asarray(dist.cdf(ev), dtype=np.float64),
                   np.asarray(bin_edges, dtype=np.float64), fr)

    def table(self, method, size, dtype):
        """The table of ``method`` for this truth, and what it was built from."""
        from ..phase.table import LookupTable

        try:
            return LookupTable.from_distribution(self.dist, method=method, size=size,
                                                 dtype=dtype), "truth"
        except ParameterError:
            # Methods that model a profile's measured points take the tabulation.
            return LookupTable.from_profile(self.profile, method=method, size=size,
                                            dtype=dtype), "tabulated truth"

    def errors(self, dist) -> tuple[float, float]:
        """``(sup cdf error, worst per-bin relative error in %)`` of ``dist`` (with ``cdf``
        and optionally ``bin_fractions(edges)``) against this truth."""
        from .goniometer import relative_error_pct

        c = np.asarray(dist.cdf(self.eval_theta), dtype=np.float64)
        sup = float(np.max(np.abs(c - self.eval_cdf)))
        if callable(getattr(dist, "bin_fractions", None)):
            f = np.asarray(dist.bin_fractions(self.bin_edges), dtype=np.float64)
        else:
            f = np.diff(np.asarray(dist.cdf(self.bin_edges), dtype=np.float64))
        return sup, float(np.nanmax(relative_error_pct(f, self.bin_fractions)))


class TruncatedHG:
    """HG renormalised inside ``[0, theta_max]`` (the experiments' view of HG).

    ``cdf(theta) = P_g(min(theta, theta_max)) / P_g(theta_max)`` and its exact inverse
    ``ppf(q) = ppf_g(q P_g(theta_max))``, both from :class:`~phasedb.phase.hg.HenyeyGreenstein`.
    """

    def __init__(self, g: float, theta_max: float):
        from ..phase.hg import HenyeyGreenstein

        self.hg = HenyeyGreenstein(g)
        self.theta_max = float(theta_max)
        self._total = float(self.hg.cdf(self.theta_max))

    def cdf(self, theta):
        theta = np.asarray(theta, dtype=np.float64)
        c = np.asarray(self.hg.cdf(np.minimum(theta, self.theta_max))) / self._total
        return np.where(theta >= self.theta_max, 1.0, np.minimum(c, 1.0))

    def ppf(self, q):
        q = np.asarray(q, dtype=np.float64)
        t = np.minimum(np.asarray(self.hg.ppf(np.minimum(q * self._total, 1.0))), self.theta_max)
        return np.where(q >= 1.0, self.theta_max, t)


def hg_truth(g: float = HG_TRUTH_G, theta_max_deg: float = 62.5, *, step_deg: float = 0.1,
             pole_deg: float = 0.5, pole_nodes: int = 40) -> Truth:
    """HG(g) truncated at ``theta_max_deg``, binned in the measurement bins.

    The tabulation has ``pole_nodes`` angles geometric from 1e-3 to ``pole_deg`` degrees
    (the density per steradian is finite at the pole, so a cumulative linear in theta
    needs fine steps there) and one every ``step_deg`` above.
    """
    from .goniometer import MEASUREMENT_EDGES_DEG
    from ..measured.profile import Profile

    if not (0.0 < theta_max_deg <= 180.0):
        raise ParameterError(f"theta_max_deg must lie in (0, 180], got {theta_max_deg!r}")
    truth = TruncatedHG(g, math.radians(theta_max_deg))
    nodes_deg = np.unique(np.concatenate([
        np.geomspace(1e-3, pole_deg, pole_nodes),
        np.arange(pole_deg + step_deg, theta_max_deg, step_deg), [theta_max_deg]]))
    cum = np.asarray(truth.cdf(np.radians(nodes_deg)), dtype=np.float64)
    prof = Profile("hg-truth", 500.0, nodes_deg, np.maximum.accumulate(cum), source="measured")
    edges = np.radians(MEASUREMENT_EDGES_DEG[MEASUREMENT_EDGES_DEG <= theta_max_deg])
    return Truth.of("hg", f"HG with g = {g:g}, truncated at {theta_max_deg:g} deg", truth,
                    prof, edges)


def mie_truth(preset: str = "mitochondria", wavelength_nm: float = 550.0, *,
              step_deg: float = 0.5, bin_deg: float = 5.0, nodes_per_bin: int = 4) -> Truth:
    """A Mie suspension (``phasedb.spectral.mie.TISSUE_PRESETS[preset]``) over the whole sphere.

    The cumulative is computed every ``step_deg`` degrees (Gauss-Legendre in each
    interval, ``nodes_per_bin`` nodes) and joined by the monotone cubic in ``1 - cos theta`` of
    :class:`~phasedb.phase.table.PchipCumulative`: a smooth distribution, exact at every
    computed angle, with an exact inverse. Bins are ``bin_deg`` wide.

    Raises
    ------
    ImportError
        Without miepython (``pip install 'phasedb[mie]'``).
    """
    from ..spectral.mie import TISSUE_PRESETS, polydisperse_cumulative
    from ..measured.profile import Profile
    from ..phase.table import PchipCumulative

    if preset not in TISSUE_PRESETS:
        raise ParameterError(f"unknown Mie preset {preset!r}; known: {sorted(TISSUE_PRESETS)}")
    edges_deg = np.arange(0.0, 180.0 + 1e-9, step_deg)
    cum, g = polydisperse_cumulative([wavelength_nm], edges_deg, TISSUE_PRESETS[preset],
                                     nodes_per_bin=nodes_per_bin)
    prof = Profile("mie-truth", float(wavelength_nm), edges_deg[1:], cum[0], source="measured")
    return Truth.of("mie", f"Mie, {preset.replace('_', ' ')} spheres at {wavelength_nm:g} nm "
                    f"(g = {float(g[0]):.3f})", PchipCumulative(prof), prof,
                    np.radians(np.arange(0.0, 180.0 + 1e-9, bin_deg)))


def interpolated_case(db):
    """The profile of the middle of the widest gap between measured wavelengths.

    Taken from the first tissue (in the database's order) measured at two or more
    wavelengths; None when no tissue is. The wavelength is rounded to a whole nanometre.
    """
    for t in db.tissues:
        wl = np.asarray(db.wavelengths(t), dtype=np.float64)
        if wl.size < 2:
            continue
        i = int(np.argmax(np.diff(wl)))
        w = float(np.round(0.5 * (wl[i] + wl[i + 1])))
        if not (wl[i] < w < wl[i + 1]):
            continue
        return db.profile(t, w)
    return None


#: Short names of the truths, for table headers.
_SHORT = {"hg": f"HG({HG_TRUTH_G:g}) truth", "mie": "Mie truth"}


def _bins_text(edges_rad) -> str:
    """The bins of a per-bin error, in words."""
    e = np.degrees(np.asarray(edges_rad, dtype=np.float64))
    w = np.diff(e)
    if np.allclose(w, w[0]):
        return f"{w.size} bins of {w[0]:g} deg up to {e[-1]:g} deg"
    return f"{w.size} bins up to {e[-1]:g} deg (the measurement bins)"


def _bin_bias_pct(dist, profile) -> float:
    from .goniometer import relative_error_pct

    edges = np.radians(np.concatenate([[0.0], profile.theta_upper_deg]))
    return float(np.nanmax(relative_error_pct(dist.bin_fractions(edges), profile.bin_fractions())))


def tradeoff_study(db, *, quick: bool = False, rng=None, n: int | None = None,
                   repeat: int | None = None, sizes=None, mie: bool = True,
                   progress=None) -> dict:
    """Run the trade-off study on ``db`` (see the module docstring).

    Parameters
    ----------
    db : PhaseDB
        Source of the interpolated profile.
    quick : bool
        :data:`QUICK_SIZES`, fewer samples and rounds, a coarser Mie truth (every 2 degrees).
    rng : None, int or numpy.random.Generator
        Stream of the timed sampling.
    n, repeat : int, optional
        Samples per timed call and interleaved timing rounds (default 2e6 and 5, quick
        1e5 and 2).
    sizes : sequence of int, optional
        Overrides :data:`SIZES` / :data:`QUICK_SIZES`.
    mie : bool
        Include the Mie truth (False: listed in ``skipped``, with the reason).
    progress : callable, optional
        Called with a short status string between steps.

    Returns
    -------
    dict
        ``rows`` (one per method, dtype and size: ``method``, ``dtype``, ``size_requested``,
        ``size``, ``nbytes``, ``speed_vs_uniforms``, and per truth ``<name>_cdf_error``,
        ``<name>_bin_error_pct``, plus ``interpolated_bin_bias_pct``; a size a method
        refuses is listed with ``refused`` and its message), ``points`` (``hg``,
        ``published``), ``truths`` (name -> label; a missing truth has its reason in
        ``skipped``), ``interpolated`` (tissue, wavelength_nm, source), ``n``, ``repeat``,
        ``uniforms_seconds``.
    """
    from .timing import best_times_s
    from ..phase.fit import fit_hg, hg_bin_fractions
    from ..phase.hg import HenyeyGreenstein
    from ..foundation.numerics import as_rng
    from ..phase.table import TABLE_METHODS, LookupTable

    say = progress or (lambda s: None)
    sizes = tuple(sizes) if sizes is not None else (QUICK_SIZES if quick else SIZES)
    n = int(n if n is not None else (100_000 if quick else 2_000_000))
    repeat = int(repeat if repeat is not None else (2 if quick else 5))
    gen = as_rng(rng)

    say("truths")
    truths, skipped = {"hg": hg_truth(HG_TRUTH_G)}, {}
    try:
        if mie:
            truths["mie"] = mie_truth(step_deg=2.0, nodes_per_bin=2) if quick else mie_truth()
        else:
            skipped["mie"] = "left out of a quick run; the full report computes it"
    except ImportError as exc:
        skipped["mie"] = str(exc)
    interp = interpolated_case(db)

    rows, timers = [], {}

    def measure(method, dtype, size):
        row = {"method": method, "dtype": np.dtype(dtype).name, "size_requested": size}
        try:
            built, row["built_from"] = {}, {}
            for k, tr in truths.items():
                built[k], row["built_from"][k] = tr.table(method, size, dtype)
            if interp is not None:
                built["interpolated"] = LookupTable.from_profile(
                    interp, method=method, size=size, dtype=dtype)
        except ParameterError as exc:
            row.update(refused=True, message=str(exc))
            return row, None
        ref = built["hg"]
        row.update(size=int(ref.size), nbytes=int(ref.nbytes), refused=False)
        for k, tr in truths.items():
            row[f"{k}_cdf_error"], row[f"{k}_bin_error_pct"] = tr.errors(built[k])
        row["interpolated_bin_bias_pct"] = (
            _bin_bias_pct(built["interpolated"], interp) if interp is not None else None)
        return row, (lambda t=ref: t.sample(n, rng=gen))

    for method in TABLE_METHODS:
        for dtype in DTYPES:
            for size in sizes:
                say(f"{method} {np.dtype(dtype).name} T={size}")
                row, timer = measure(method, dtype, size)
                if timer is not None:
                    timers[len(rows)] = timer
                rows.append(row)

    # HG as a point: the HG truth's own sampler (exact against it), HG fitted (RMS) to the
    # Mie truth and to the interpolated profile.
    g_true = HG_TRUTH_G
    hg_true = HenyeyGreenstein(g_true)
    hg_point = {"label": "HG (one parameter g)", "nbytes": 8, "hg_g": g_true}
    hg_point["hg_cdf_error"], hg_point["hg_bin_error_pct"] = truths["hg"].errors(
        TruncatedHG(g_true, truths["hg"].profile.theta_max))
    if "mie" in truths:
        gm = fit_hg(truths["mie"].profile, "rms").g
        hm = HenyeyGreenstein(gm)
        hg_point["mie_g"] = gm
        hg_point["mie_cdf_error"], hg_point["mie_bin_error_pct"] = truths["mie"].errors(hm)
    if interp is not None:
        gi = fit_hg(interp, "rms").g
        from .goniometer import relative_error_pct

        fr = hg_bin_fractions(gi, interp.theta_upper)
        hg_point["interpolated_g"] = gi
        hg_point["interpolated_bin_bias_pct"] = float(
            np.nanmax(relative_error_pct(fr, interp.bin_fractions())))
    points = {"hg": hg_point}
    if "published" in TABLE_METHODS:
        say("published baseline")
        row, timer = measure("published", np.float32, PUBLISHED_SIZE)
        if timer is not None:
            timers["published"] = timer
            points["published"] = dict(row, label=f"published table (T = {row['size']}, float32)")

    timers["hg"] = lambda: hg_true.sample(n, rng=gen)
    timers["uniforms"] = lambda: gen.random(n)

    say("timing")
    times = best_times_s(timers, repeat=repeat)
    t_u = times.pop("uniforms")
    hg_point["speed_vs_uniforms"] = t_u / times.pop("hg")
    if "published" in times:
        points["published"]["speed_vs_uniforms"] = t_u / times.pop("published")
    for i, t in times.items():
        rows[i]["speed_vs_uniforms"] = t_u / t
    return {
        "rows": rows,
        "points": points,
        "truths": {k: t.label for k, t in truths.items()},
        "truth_names": {k: _SHORT[k] for k in truths},
        "skipped_names": {k: _SHORT.get(k, k) for k in skipped},
        "truth_bins": {k: _bins_text(t.bin_edges) for k, t in truths.items()},
        "skipped": skipped,
        "interpolated": None if interp is None else {
            "tissue": interp.tissue, "wavelength_nm": float(interp.wavelength_nm),
            "source": interp.source},
        "sizes": list(sizes),
        "n": n,
        "repeat": repeat,
        "uniforms_seconds": t_u,
    }
