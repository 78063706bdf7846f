"""The inversion: single-scattering bin fractions whose slab transmits the measured profile.

:func:`deconvolve` solves ``forward(p) = m`` for the single-scattering fractions ``p`` of the
measured bins (normalised over the measured range), given the measured profile ``m`` and the
slab (:class:`~phasedb.deconvolve.forward.GoniometerSlab`). The method (docs/method.md,
"Single-scattering profiles from thin-sample goniometry"):

1. Start from the measurement itself with the unscattered beam's expected share removed
   from the first bin (the single-scattering limit of the forward model).
2. Multiplicative fixed-point update on the bin fractions (Richardson-Lucy's form):
   ``p_i <- p_i * s_i / S_i(p)``, renormalised, where ``S_i(p)`` is the scattered light the
   traced slab transmits into bin ``i`` and ``s_i`` the scattered light the measurement
   implies there at the same total (``m_i (U + sum S) - U [i = 0]`` with the beam included,
   ``m_i sum S`` without). Positive and normalised by construction.
3. Every trace of the iteration uses the same seed (common random numbers), so the forward
   model is one deterministic function of ``p`` rather than fresh noise at each step, and
   the unscattered beam enters at its exact expectation (no noise).
4. Regularisation: after each update the log of the correction ``p / m`` is smoothed by a
   Whittaker smoother (:func:`smooth_correction`; second divided differences over the bin
   centres, so unequal bins are weighed by their widths). Its weight is chosen by the
   discrepancy principle (:func:`deconvolve`, ``smoothing="discrepancy"``): the largest
   weight whose fixed point still meets the measurement within the combined noise of the
   trace and of the measurement (chi-square at most its degrees of freedom plus one
   standard deviation of chi-square), then confirmed with fresh seeds: while the answer,
   traced with seeds the inversion never used, misses the measurement beyond that bound,
   the next smaller weight is taken (an inversion under common random numbers also fits
   its own seed's noise, so its own chi-square is optimistic). Fitting closer would fit
   noise, which the deconvolution amplifies into bin-to-bin oscillation.
5. Standard errors: the inversion is repeated with ``replicates`` independent seeds (the
   estimate is their mean, its Monte Carlo error their spread over sqrt(R)), and with the
   measurement perturbed by its own noise at the first seed (warm-started; the spread is
   the measurement's share); the bias is the larger of the change of the first seed's
   answer between the chosen weight and the next smaller one tried and the change one more
   update against the forward check (6.) would make; the three add in quadrature, and a
   95 % interval takes Student's t on their Welch-Satterthwaite degrees of freedom.
6. Forward check: the estimate traced again with fresh seeds (``CHECK_RUNS`` runs,
   ``CHECK_TRACES`` traces' worth of photons), against the measurement: largest difference
   in percentage points, chi-square (the traces' noise, the estimate's and the
   measurement's) and degrees of freedom.
7. Tail sensitivity: the inversion is repeated with every other tail model
   (:data:`~phasedb.deconvolve.tails.TAIL_MODELS`); the largest change of a bin and of the
   mean cosine is reported.

A measurement no single-scattering profile can produce at that optical thickness raises
:class:`~phasedb.foundation.errors.InfeasibleMeasurementError` with one line saying why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..foundation.errors import InfeasibleMeasurementError, ParameterError
from ..measured.profile import Profile
from .forward import GoniometerSlab, phase_table, unscattered_bounds
from .tails import DEFAULT_TAIL, TAIL_MODELS, Tail, tail_for

__all__ = ["deconvolve", "DeconvolutionResult", "DEFAULT_PHOTONS", "DEFAULT_REPLICATES",
           "DEFAULT_SMOOTHING", "DISCREPANCY", "SMOOTHING_WEIGHTS", "log_density_curvature",
           "smooth_correction",
           "CHECK_RUNS", "CHECK_TRACES", "se_degrees_of_freedom",
           "measurement_se_from_resolution", "mean_cosine_measured_range"]

#: Photons per trace of the forward model unless told otherwise.
DEFAULT_PHOTONS = 200_000
#: Independent seeds of the inversion (for the estimate and its Monte Carlo error).
DEFAULT_REPLICATES = 4
#: Measurement perturbations propagated (for the measurement's share of the error).
DEFAULT_PERTURBATIONS = 4
#: Independent runs of the forward check (their spread gives its per-bin error).
CHECK_RUNS = 8
#: Photons of the forward check in all, in traces' worth: four, so that its own noise is
#: the estimate's (one trace's over the four replicates) and a bias shows above both; a
#: few traces against the hundreds of the inversions.
CHECK_TRACES = 4
#: Iterations of one inversion at most.
MAX_ITERATIONS = 60
#: An unregularised inversion may stop when its chi-square against the measurement is at
#: most this times the free bins (the traced profile then meets the measurement to about a
#: third of the noise per bin: closer would only fit noise).
CONVERGED_CHI2 = 0.1
#: A regularised inversion has reached its fixed point when no bin moves by more than this
#: relative amount in one iteration (the update contracts by about the share of multiply
#: scattered light per step, so this takes some 5 to 10 iterations).
FIXED_POINT_TOLERANCE = 1e-3
#: Largest factor by which one iteration may raise or lower a bin's fraction.
MAX_STEP = 4.0
#: Iterations without improvement after which an unregularised inversion stops.
PATIENCE = 4
#: The smoother's weight is chosen by the discrepancy principle (:func:`deconvolve`).
DISCREPANCY = "discrepancy"
#: Weight of the smoothness penalty on the log of the correction p / m
#: (:func:`smooth_correction`): by default chosen from the data (:data:`DISCREPANCY`); a
#: number fixes it.
DEFAULT_SMOOTHING = DISCREPANCY
#: The weights the discrepancy principle chooses among, half a decade apart where it
#: usually lands (the penalty is on second
#: differences scaled to the median bin width, so a weight is per bin). At 1e4 the
#: correction over the penalised bins is a straight line in theta to within 1e-4 of its
#: curvature (the smallest non-zero eigenvalue of the penalty on 12 bins is ~5e-3): more
#: cannot smooth further.
SMOOTHING_WEIGHTS = (0.0, 1e-4, 1e-3, 1e-2, 3e-2, 1e-1, 3e-1, 1.0, 3.0, 1e1, 3e1, 1e2, 1e3, 1e4)
#: Smallest share a bin's scattered light may be given (keeps the update multiplicative).
_FLOOR = 1e-9


def measurement_se_from_resolution(profile: Profile, resolution_pct: float) -> np.ndarray:
    """Per-bin standard error of bin fractions whose cumulatives were rounded to
    ``resolution_pct`` percent: each interior cumulative carries a uniform rounding error of
    variance ``r^2 / 12`` (the last is exactly 1), and a bin is the difference of two."""
    r = float(resolution_pct) / 100.0
    m = profile.cumulative.size
    var_c = np.full(m, r * r / 12.0)
    var_c[-1] = 0.0
    var = var_c + np.concatenate([[0.0], var_c[:-1]])
    return np.sqrt(var)


def mean_cosine_measured_range(edges_deg, fractions) -> float:
    """Mean cosine over the measured range, renormalised there, with the cumulative linear
    in theta inside each bin (the database's convention, :attr:`Profile.mean_cosine`)."""
    a, b = np.radians(edges_deg[:-1]), np.radians(edges_deg[1:])
    f = np.asarray(fractions, dtype=np.float64)
    return float(np.sum(f * (np.sin(b) - np.sin(a)) / (b - a)) / f.sum())


def mean_cosine_with_tail(edges_deg, fractions, tail: Tail) -> float:
    """Mean cosine of the whole phase function: measured range and the tail model's part."""
    inside = mean_cosine_measured_range(edges_deg, fractions)
    if tail.fraction <= 0:
        return inside
    return (1.0 - tail.fraction) * inside + tail.fraction * tail.mean_cosine


@dataclass
class _Inversion:
    fractions: np.ndarray
    tail: Tail
    iterations: int
    residual_pp: float
    chi2: float
    converged: bool


@dataclass
class DeconvolutionResult:
    """The single-scattering profile recovered from a measured one (see :func:`deconvolve`).

    Attributes
    ----------
    measured : Profile
        The measurement.
    slab : GoniometerSlab
        The forward model's assumptions.
    edges_deg : ndarray, shape (m + 1,)
        The measured bins' edges, degrees.
    fraction, fraction_se : ndarray, shape (m,)
        Single-scattering bin fractions normalised over the measured range, and their
        standard errors (Monte Carlo, measurement noise and the estimated bias, whose parts
        are ``settings["fraction_se_parts"]``; not the tail model's choice, which
        ``tail_sensitivity`` states).
    tail : Tail
        The tail model's answer for ``fraction``.
    iterations : int
        Iterations of the first seed's inversions (every weight the discrepancy principle
        tried).
    forward_check : dict
        ``max_abs_pp``, ``chi2``, ``dof``, ``photons``: the estimate traced with fresh seeds
        against the measurement.
    tail_sensitivity : dict
        Per other tail model: ``max_abs_pp`` (largest change of a bin fraction),
        ``mean_cosine_measured_range_change``, ``mean_cosine_change``, ``tail_fraction``.
    settings : dict
        Photons, seed, replicates, perturbations, tail model, measurement noise.
    """

    measured: Profile
    slab: GoniometerSlab
    edges_deg: np.ndarray
    fraction: np.ndarray
    fraction_se: np.ndarray
    tail: Tail
    iterations: int
    forward_check: dict
    tail_sensitivity: dict
    settings: dict
    unscattered_share: float = math.nan
    measured_tail: Tail | None = field(default=None, repr=False)

    @property
    def cumulative(self) -> np.ndarray:
        c = np.cumsum(self.fraction)
        c = np.minimum(c / c[-1], 1.0)
        c[-1] = 1.0
        return np.maximum.accumulate(c)

    @property
    def fraction_ci95(self) -> np.ndarray:
        """Half-width of each bin's 95 % interval, ``t(0.975, nu) x fraction_se``: Student's
        t on the standard error's Welch-Satterthwaite degrees of freedom ``nu``
        (:func:`se_degrees_of_freedom`; 1.96 where it is not estimated)."""
        from scipy.stats import t

        nu = np.asarray(self.settings.get("fraction_se_dof", np.inf), dtype=np.float64)
        factor = np.where(np.isfinite(nu), t.ppf(0.975, np.where(np.isfinite(nu), nu, 1.0)),
                          1.959963984540054)
        return factor * self.fraction_se

    @property
    def mean_cosine_measured_range(self) -> float:
        return mean_cosine_measured_range(self.edges_deg, self.fraction)

    @property
    def mean_cosine(self) -> float:
        return mean_cosine_with_tail(self.edges_deg, self.fraction, self.tail)

    def profile(self, tissue: str | None = None) -> Profile:
        """The result as a :class:`Profile` on the measured bins (normalised there), with
        the assumptions in its provenance."""
        name = tissue or default_tissue_name(self.measured.tissue, self.slab.optical_thickness)
        return Profile(name, self.measured.wavelength_nm, self.measured.theta_upper_deg,
                       self.cumulative, source="measured", provenance=self.provenance())

    def provenance(self) -> dict:
        """The assumptions behind the result, as recorded in its CSV and profile."""
        s = self.slab
        return {
            "deconvolved_from": f"{self.measured.tissue} at {self.measured.wavelength_nm:g} nm",
            "optical_thickness": s.optical_thickness, "albedo": s.albedo,
            "n_sample": s.n_sample, "n_outside": s.n_outside, "unscattered": s.unscattered,
            "tail_model": self.tail.model, "tail_fraction": self.tail.fraction,
            "tail_parameter": self.tail.parameter,
            "photons": self.settings["photons"], "seed": self.settings["seed"],
            "replicates": self.settings["replicates"],
            "smoothing": self.settings.get("smoothing_used", 0.0),
        }

    def to_dict(self) -> dict:
        """The JSON object of ``phasedb deconvolve --json``."""
        m = self.measured
        mt = self.measured_tail
        s = self.slab
        return {
            "tissue": m.tissue,
            "wavelength_nm": m.wavelength_nm,
            "source": m.source,
            "optical_thickness": s.optical_thickness,
            "albedo": s.albedo,
            "n_sample": s.n_sample,
            "n_outside": s.n_outside,
            "unscattered": s.unscattered,
            "photons": self.settings["photons"],
            "seed": self.settings["seed"],
            "replicates": self.settings["replicates"],
            "smoothing": self.settings.get("smoothing_used", 0.0),
            "smoothing_requested": self.settings["smoothing"],
            "single_scattering": {
                "edges_deg": self.edges_deg,
                "cumulative": self.cumulative,
                "fraction": self.fraction,
                "fraction_se": self.fraction_se,
                # the standard error's three parts (their squares add up to its square)
                "fraction_se_parts": self.settings.get("fraction_se_parts", {}),
                "fraction_ci95": self.fraction_ci95,
            },
            "tail_model": self.tail.model,
            "tail_parameter": self.tail.parameter,
            "tail_fraction": self.tail.fraction,
            "mean_cosine_measured_range": self.mean_cosine_measured_range,
            "mean_cosine": self.mean_cosine,
            "measured": {
                "edges_deg": self.edges_deg,
                "cumulative": m.cumulative,
                "fraction": m.bin_fractions(),
                "mean_cosine_measured_range": mean_cosine_measured_range(self.edges_deg,
                                                                         m.bin_fractions()),
                "mean_cosine": (mean_cosine_with_tail(self.edges_deg, m.bin_fractions(), mt)
                                if mt is not None else math.nan),
                "tail_fraction": mt.fraction if mt is not None else math.nan,
            },
            "unscattered_share": self.unscattered_share,
            "forward_check": self.forward_check,
            "iterations": self.iterations,
            "tail_sensitivity": self.tail_sensitivity,
            "measurement_se": self.settings["measurement_se"],
        }

    def csv_text(self, tissue: str | None = None) -> str:
        """The result in the measurement-file format (:func:`phasedb.load_csv`): comment
        lines with the assumptions, the header of the measured bins, one row in percent."""
        prof = self.profile(tissue)
        prov = self.provenance()
        m = self.measured
        lines = [
            f"# Single-scattering profile of {m.tissue} at {m.wavelength_nm:g} nm, deconvolved "
            "by phasedb (phasedb deconvolve) from the goniometric transmission profile.",
            "# Forward model: collimated normal beam on a plane-parallel slab; "
            f"optical thickness {prov['optical_thickness']:g}, albedo {prov['albedo']:g}, "
            f"sample index {prov['n_sample']:g}, outside index {prov['n_outside']:g}, "
            f"unscattered beam {prov['unscattered']}d"
            f"{' in the first bin' if prov['unscattered'] == 'include' else ''}.",
            f"# Tail beyond {m.theta_upper_deg[-1]:g} deg: model {prov['tail_model']!r} "
            f"(parameter {prov['tail_parameter']:.6g}), share of the sphere "
            f"{prov['tail_fraction']:.6f}; the values below are normalised over the measured "
            "range and hold no tail.",
            f"# Monte Carlo: {prov['photons']} photons per trace, seed {prov['seed']}, "
            f"{prov['replicates']} seeds, smoothing {prov['smoothing']:g}; forward check "
            "max |difference| "
            f"{self.forward_check['max_abs_pp']:.4f} pp, chi-square "
            f"{self.forward_check['chi2']:.2f} on {self.forward_check['dof']} dof.",
            "# Measured profile: " + (m.provenance.get("citation") or m.provenance.get("file")
                                      or "see its database"),
            "# Values: cumulative percent of the single-scattering phase function within each "
            "upper bin edge (degrees), over solid angle; these are single-scattering "
            "estimates, not transmission profiles.",
            "tissue,wavelength_nm," + ",".join(f"{e:g}" for e in prof.theta_upper_deg),
        ]
        cells = [f"{100.0 * c:.4f}" for c in prof.cumulative[:-1]] + ["100"]
        lines.append(f"{prof.tissue},{m.wavelength_nm:g}," + ",".join(cells))
        return "\n".join(lines) + "\n"

    def write_csv(self, path, tissue: str | None = None, *, force: bool = False):
        """Write :meth:`csv_text` to ``path`` atomically, read back by the loader."""
        from ..measured.loader import load_csv
        from ..measured.store import atomic_write

        text = self.csv_text(tissue)
        return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"),
                            verify=load_csv, force=force)


def default_tissue_name(tissue: str, optical_thickness: float) -> str:
    """``epidermis_single_tau1``, ``epidermis_single_tau0p5``: a loader-valid tissue name."""
    tau = f"{optical_thickness:g}".replace(".", "p").replace("-", "m").replace("+", "")
    return f"{tissue}_single_tau{tau}"


def _check_int(value, name, lo) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < lo:
        raise ParameterError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


def _edges(profile: Profile) -> np.ndarray:
    return np.concatenate([[0.0], profile.theta_upper_deg])


def least_optical_thickness(m0: float, slab: GoniometerSlab) -> float:
    """The least optical thickness at which a first bin holding the share ``m0`` of the
    measured light is possible with the unscattered beam in it (the bound of
    :func:`~phasedb.deconvolve.forward.unscattered_bounds`; the slab's albedo and indices,
    its own thickness ignored). Index-matched this is ``-ln(m0)``."""
    def share(tau):
        s = GoniometerSlab(tau, slab.albedo, slab.n_sample, slab.n_outside)
        t_u, room = unscattered_bounds(s)
        return t_u / (t_u + room)

    lo, hi = 0.0, 1.0
    while share(hi) > m0 and hi < 1e3:
        lo, hi = hi, 2 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if share(mid) > m0 else (lo, mid)
    return hi


def _check_feasible(measured: Profile, m: np.ndarray, slab: GoniometerSlab):
    """The energy bound of the unscattered beam (include mode): raise if no phase can do."""
    if not slab.include_unscattered:
        return
    t_u, room = unscattered_bounds(slab)
    least = t_u / (t_u + room) if t_u + room > 0 else 1.0
    if m[0] < least:
        tau_min = least_optical_thickness(float(m[0]), slab)
        raise InfeasibleMeasurementError(
            f"{measured.tissue} at {measured.wavelength_nm:g} nm: the first bin holds "
            f"{100 * m[0]:.3g} % of the measured light, but at optical thickness "
            f"{slab.optical_thickness:g} the unscattered beam alone is at least "
            f"{100 * least:.3g} % of it whatever the phase function; no single-scattering "
            f"profile produces this measurement there (give --optical-thickness >= "
            f"{tau_min:.3g}, or --unscattered exclude)"
        )


def _expected_reading(slab, reading):
    """The reading with the unscattered beam replaced by its exact expectation."""
    from .forward import SlabReading

    t_u, _ = unscattered_bounds(slab)
    return SlabReading(reading.scattered, t_u, reading.include_unscattered)


def _noise_var(F, reading, photons):
    """Binomial variance of the traced profile's fractions (exact for albedo 1)."""
    n = max(photons * reading.in_range, 1.0)
    return F * (1.0 - F) / n


def _invert(m, var_m, slab, edges, start, tail_model, photons, seed, threads,
            max_iterations, smoothing) -> _Inversion:
    """One inversion at one seed and one smoothing weight.

    Unregularised (``smoothing == 0``) it stops as soon as the traced profile meets the
    measurement to a third of the noise (chi-square <= CONVERGED_CHI2 x free bins), or stops
    improving for PATIENCE iterations, or after ``max_iterations``, and returns the best
    iterate: stopping there is what keeps it from fitting noise. Regularised, it runs to
    the fixed point of update-then-smooth (no bin moving by FIXED_POINT_TOLERANCE) or
    ``max_iterations``, and returns that last iterate: the fixed point is a property of the
    weight alone, which the discrepancy principle needs (an earlier iterate fits closer
    only because it is less smooth)."""
    p = np.maximum(np.asarray(start, dtype=np.float64), _FLOOR)
    # A start from a less smoothed answer is smoothed at this weight first, so that the
    # iteration begins on the smooth side of its fixed point rather than walking there.
    free_first = slab.include_unscattered
    p = smooth_correction(p / p.sum(), m, smoothing, edges, free_first=free_first)
    dof = m.size - 1
    it = 0
    best = None
    stale = 0
    relax = np.ones(m.size)
    last_step = None
    while True:
        tail = tail_for(tail_model, edges, p)
        reading = _expected_reading(slab, slab.trace(phase_table(edges, p, tail), edges,
                                                     photons=photons, seed=seed,
                                                     threads=threads))
        F = reading.fractions
        var = _noise_var(F, reading, photons) + var_m
        chi2 = float(np.sum((F - m) ** 2 / np.where(var > 0, var, np.inf)))
        resid = float(np.max(np.abs(F - m)))
        current = _Inversion(p.copy(), tail, it, 100 * resid, chi2, False)
        if smoothing > 0:
            best = current
        elif best is None or chi2 < best.chi2:
            best = current
            stale = 0
        else:
            stale += 1
        if smoothing == 0 and chi2 <= CONVERGED_CHI2 * dof:
            best.converged = True
            return best
        if it >= max_iterations or stale >= PATIENCE:
            # The common random numbers make the forward model piecewise constant at the
            # scale of single photons: an iterate within the noise has converged.
            best.converged = best.chi2 <= dof
            return best
        if smoothing > 0 and it > 0 and np.max(np.abs(np.log(p / previous))) \
                < FIXED_POINT_TOLERANCE:
            best.converged = True
            return best
        S = reading.scattered
        total = S.sum()
        if total <= 0:
            raise InfeasibleMeasurementError(
                "the traced slab transmits no scattered light into the measured range; "
                "raise --photons or check the optical thickness")
        # A trust region on the update: a bin moves by at most MAX_STEP either way per
        # iteration, so that an early iterate whose scattered total is off (the beam's
        # share then asks a bin for less than nothing) does not empty a bin it cannot refill.
        ratio = np.clip(_update_ratio(m, S, reading.unscattered
                                      if slab.include_unscattered else 0.0),
                        1.0 / MAX_STEP, MAX_STEP)
        # Damping where the update overshoots: a bin whose correction changes sign from one
        # iteration to the next has its step halved from then on (the last bins and the
        # tail continued from them feed back on each other with a gain above one).
        step = np.log(ratio)
        if last_step is not None:
            relax = np.where(step * last_step < 0, np.maximum(relax / 2, 1 / 16), relax)
        last_step = step
        previous = p
        p = p * np.exp(relax * step)
        p = smooth_correction(p / p.sum(), m, smoothing, edges, free_first=free_first)
        it += 1


def _chi2_99(dof: int) -> float:
    from scipy.stats import chi2

    return float(chi2.ppf(0.99, dof))


#: 99th percentiles of chi-square, by degrees of freedom, computed once per size.
CHI2_FIT_QUANTILE_99: dict = {}


def discrepancy_chi2(dof: int) -> float:
    """The discrepancy principle's bound on the fit's chi-square: its degrees of freedom plus
    one standard deviation of chi-square, ``dof + sqrt(2 dof)``. The true phase function's
    own fit lies below it 85 % of the time (at 12 dof); holding the fit to ``dof`` alone
    would ask for a better fit than the truth's half the time, and fit noise."""
    return dof + math.sqrt(2.0 * dof)


def _choose_smoothing(fit, smoothing, dof, fits, judge=None):
    """The weight and the first seed's inversion at it.

    ``fit(weight, start)`` inverts at ``weight`` from ``start`` (None: the thin limit).
    With ``smoothing == DISCREPANCY``: the discrepancy principle, the largest weight of
    :data:`SMOOTHING_WEIGHTS` whose fixed point meets the measurement with chi-square at most
    ``dof`` (:func:`discrepancy_chi2` of the degrees of freedom),
    searched from 0.01 upward (each weight warm-started from the last) or downward if 0.01
    already misses; if none does, the unregularised inversion if it is within the noise's
    99th percentile ``fits``. With ``judge`` (an answer's chi-square traced with fresh
    seeds, :func:`_forward_check` of it alone), the weight so found is confirmed: while the
    fresh traces see its answer miss the measurement beyond ``dof``, the next smaller weight
    is taken (down to 0.01, where the search began): under common random numbers an inversion
    also fits its own seed's noise, so its own chi-square lets more smoothing pass than the
    data allow. With a number: that weight, or (if it misses ``fits``) a tenth, a
    hundredth, then none. Returns ``(weight, inversion, iterations, less)``: ``less`` is
    the inversion at the next smaller weight tried (None if none was), whose difference
    from the chosen one measures what the smoothing moved."""
    iterations = 0
    if smoothing != DISCREPANCY:
        ladder = [smoothing, smoothing / 10, smoothing / 100, 0.0] if smoothing > 0 else [0.0]
        for lam in ladder:
            inv = fit(lam, None)
            iterations += inv.iterations
            if inv.chi2 <= fits:
                return lam, inv, iterations, None
        return lam, inv, iterations, None
    weights = SMOOTHING_WEIGHTS
    k = weights.index(1e-2)
    inv = fit(weights[k], None)
    iterations += inv.iterations
    if inv.chi2 <= dof:
        less = None
        while k + 1 < len(weights):
            trial = fit(weights[k + 1], inv.fractions)
            iterations += trial.iterations
            if trial.chi2 > dof:
                break
            k, inv, less = k + 1, trial, inv
        if less is None:
            less = fit(weights[k - 1], inv.fractions)
            iterations += less.iterations
        while judge is not None and k > weights.index(1e-2) and judge(inv) > dof:
            k, inv = k - 1, less
            less = fit(weights[k - 1], inv.fractions)
            iterations += less.iterations
        return weights[k], inv, iterations, less
    while k > 0:
        k -= 1
        inv = fit(weights[k], None)
        iterations += inv.iterations
        if inv.chi2 <= dof:
            less = fit(weights[k - 1], inv.fractions) if k > 0 else None
            iterations += less.iterations if less is not None else 0
            return weights[k], inv, iterations, less
    return 0.0, inv, iterations, None


def roughness_matrix(edges_deg, free_first: bool = True) -> np.ndarray:
    """Second divided differences of a function of the bin centres (theta), scaled by the
    median centre spacing squared: shape (k - 2, m) for the k bins it covers (all ``m``, or
    bins 1 .. m-1 with ``free_first``). On equal bins a row is (1, -2, 1); on unequal ones
    each difference is divided by its own spacing, so a bin's width does not pass for
    curvature."""
    e = np.asarray(edges_deg, dtype=np.float64)
    x = np.radians(0.5 * (e[1:] + e[:-1]))
    m = x.size
    idx = np.arange(1 if free_first else 0, m)
    d = np.zeros((max(idx.size - 2, 0), m))
    if idx.size < 3:
        return d
    h_ref = float(np.median(np.diff(x[idx])))
    for r, (a, b, c) in enumerate(zip(idx[:-2], idx[1:-1], idx[2:])):
        h1, h2 = x[b] - x[a], x[c] - x[b]
        scale = 2.0 * h_ref ** 2 / (h1 + h2)
        d[r, a], d[r, b], d[r, c] = scale / h1, -scale * (1 / h1 + 1 / h2), scale / h2
    return d


def log_density_curvature(edges_deg, fractions) -> np.ndarray:
    """Second divided differences of the log of the density per steradian over the bin
    centres, per radian squared, shape (m - 2,): the curvature of the profile as a log plot
    of its density shows it, for bins of any widths (a bin's fraction over its solid
    angle)."""
    e = np.radians(np.asarray(edges_deg, dtype=np.float64))
    f = np.asarray(fractions, dtype=np.float64)
    y = np.log(np.maximum(f, _FLOOR) / (2 * np.pi * (np.cos(e[:-1]) - np.cos(e[1:]))))
    d = roughness_matrix(edges_deg, free_first=False)
    if d.shape[0] == 0:
        return np.zeros(0)
    x = 0.5 * (e[1:] + e[:-1])
    return d @ y / float(np.median(np.diff(x))) ** 2


def smooth_correction(p, m, smoothing, edges_deg=None, *, free_first: bool = True):
    """``p`` (bin fractions, shape (m,)) after the regularisation step against the
    measurement ``m`` (same shape), renormalised. The step: a Whittaker smoother of
    ``log(p / m)``, the correction the deconvolution applies to the measurement, with weight
    ``smoothing`` on its squared second differences over the bins' centres
    (:func:`roughness_matrix` of ``edges_deg``; equal bins if None). With ``free_first``
    the first bin is left out of the penalty: the inversion leaves it free when it holds
    the unscattered beam, whose share no smoothness governs.
    Multiple scattering broadens by a smooth kernel, so the correction is smooth where the
    data are; what the step removes is the bin-to-bin alternation the inversion amplifies
    from noise. The correction is the same for fractions as for densities per steradian
    (a bin's solid angle cancels)."""
    if smoothing <= 0 or p.size < 4:
        return p
    if edges_deg is None:
        edges_deg = np.arange(p.size + 1, dtype=np.float64)
    ref = np.maximum(m, _FLOOR)
    x = np.log(np.maximum(p, _FLOOR) / ref)
    d = roughness_matrix(edges_deg, free_first=free_first)
    x = np.linalg.solve(np.eye(p.size) + smoothing * d.T @ d, x)
    q = np.exp(x - x.max()) * ref
    return q / q.sum()


def _start(m, slab, edges):
    """The single-scattering limit: the measurement without the unscattered beam's share."""
    p = m.astype(np.float64, copy=True)
    if slab.include_unscattered:
        t_u, room = unscattered_bounds(slab)
        # Scattered light in range is at most `room`; remove the beam's share at that level.
        p[0] = max(p[0] - t_u / (t_u + room), _FLOOR)
    return p / p.sum()


def _rng_seeds(seed: int, n: int) -> list[int]:
    ss = np.random.SeedSequence(seed).spawn(n)
    return [int(s.generate_state(1, np.uint32)[0]) for s in ss]


def deconvolve(measured: Profile, optical_thickness: float, *, albedo: float = 1.0,
               n_sample: float = 1.0, n_outside: float = 1.0, unscattered: str = "include",
               tail: str = DEFAULT_TAIL, photons: int = DEFAULT_PHOTONS, seed: int = 0,
               replicates: int = DEFAULT_REPLICATES,
               perturbations: int = DEFAULT_PERTURBATIONS, measurement_se=None,
               sensitivity: bool = True, smoothing: float = DEFAULT_SMOOTHING,
               initial=None, check: bool = True, max_iterations: int = MAX_ITERATIONS,
               threads=None, progress: bool = False) -> DeconvolutionResult:
    """The single-scattering profile whose slab transmits ``measured`` (module docstring).

    Parameters
    ----------
    measured : Profile
        The goniometric transmission profile (bins from 0 to its last measured angle).
    optical_thickness : float
        The sample's ``tau`` (>= 0; 0 returns the measurement itself).
    albedo : float
        In (0, 1]; default 1.
    n_sample, n_outside : float
        Refractive indices (default 1 and 1: index-matched).
    unscattered : {"include", "exclude"}
        Whether the measurement holds the unscattered beam in its first bin.
    tail : str
        Tail model beyond the last measured angle (:data:`~phasedb.deconvolve.TAIL_MODELS`).
    photons : int
        Photon packets per trace (each iteration traces once).
    seed : int
        Seed of every trace (replicates and checks use seeds spawned from it).
    replicates : int
        Independent seeds of the inversion, >= 1 (>= 2 for a Monte Carlo error).
    perturbations : int
        Measurement perturbations propagated, >= 0 (0: the measurement taken as exact).
    measurement_se : array_like, shape (m,), optional
        Per-bin standard errors of the measured fractions; default from the profile's
        recorded resolution (rounding of the cumulative), else 0.
    sensitivity : bool
        Run the tail-sensitivity check (one more inversion per other tail model).
    smoothing : "discrepancy" or float
        Weight of the regularisation: ``"discrepancy"`` (default) chooses it by the
        discrepancy principle among :data:`SMOOTHING_WEIGHTS`; a number >= 0 fixes it (0:
        none). The weight used is ``settings["smoothing_used"]``.
    initial : array_like, shape (m,), optional
        Fractions to start every inversion from instead of the thin limit (e.g. the answer
        at a nearby optical thickness); positive entries, renormalised.
    check : bool
        Run the forward check (otherwise its entries are NaN).
    max_iterations : int
    threads : int, optional
        Transport threads (default: all).
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    DeconvolutionResult

    Raises
    ------
    ParameterError
        A bad argument (optical thickness < 0, albedo outside (0, 1], ...).
    InfeasibleMeasurementError
        No single-scattering profile produces the measurement at this optical thickness.
    """
    if not isinstance(measured, Profile):
        raise ParameterError(f"deconvolve needs a Profile, got {type(measured).__name__}")
    slab = GoniometerSlab(optical_thickness, albedo, n_sample, n_outside, unscattered)
    if tail not in TAIL_MODELS:
        from ..foundation.errors import unknown_name_error

        raise unknown_name_error("tail model", tail, TAIL_MODELS)
    from ..transport.sample import check_photons, check_seed

    photons = check_photons(photons, "photons")
    seed = check_seed(seed, "seed")
    replicates = _check_int(replicates, "replicates", 1)
    perturbations = _check_int(perturbations, "perturbations", 0)
    max_iterations = _check_int(max_iterations, "max_iterations", 0)
    if smoothing != DISCREPANCY:
        if isinstance(smoothing, (bool, np.bool_)) or not isinstance(
                smoothing, (int, float, np.integer, np.floating)) \
                or not 0 <= smoothing < math.inf:
            raise ParameterError(f"smoothing must be {DISCREPANCY!r} or a finite number >= 0, "
                                 f"got {smoothing!r}")
        smoothing = float(smoothing)
    edges = _edges(measured)
    if edges[-1] > 90.0:
        raise ParameterError(
            f"{measured.tissue} at {measured.wavelength_nm:g} nm has bins to {edges[-1]:g} deg; "
            "a transmission goniometer sees exit angles up to 90 deg only, so only profiles "
            "measured within 90 deg of the normal can be deconvolved")
    m = measured.bin_fractions()
    if measurement_se is None:
        res_pct = measured.provenance.get("resolution_pct")
        se_m = (measurement_se_from_resolution(measured, res_pct) if res_pct
                else np.zeros_like(m))
    else:
        se_m = np.asarray(measurement_se, dtype=np.float64)
        if se_m.shape != m.shape or not np.all(np.isfinite(se_m)) or np.any(se_m < 0):
            raise ParameterError(
                f"measurement_se must be {m.size} finite values >= 0, one per bin")
    settings = {"photons": photons, "seed": seed, "replicates": replicates,
                "perturbations": perturbations, "tail": tail, "smoothing": smoothing,
                "measurement_se": se_m, "max_iterations": max_iterations}
    measured_tail = tail_for(tail, edges, m)
    if slab.optical_thickness == 0.0:
        settings["smoothing_used"] = 0.0
        return DeconvolutionResult(
            measured, slab, edges, m.copy(), se_m.copy(), measured_tail, 0,
            {"max_abs_pp": 0.0, "chi2": 0.0, "dof": int(m.size - 1), "photons": 0},
            {}, settings, 0.0, measured_tail)
    _check_feasible(measured, m, slab)
    var_m = se_m ** 2
    seeds = _rng_seeds(seed, replicates + perturbations + 2 * CHECK_RUNS + len(TAIL_MODELS))
    rep_seeds = [seed] + seeds[:replicates - 1]
    from tqdm import tqdm

    steps = replicates + perturbations + (len(TAIL_MODELS) - 1 if sensitivity else 0) + 1
    bar = tqdm(total=steps, desc="phasedb deconvolve", unit="inversion", disable=not progress,
               delay=2.0, leave=False)
    with bar:
        start = _start(m, slab, edges)
        if initial is not None:
            start = np.asarray(initial, dtype=np.float64)
            if start.shape != m.shape or not np.all(np.isfinite(start)) or np.any(start < 0) \
                    or not start.sum() > 0:
                raise ParameterError(f"initial must be {m.size} finite fractions >= 0, one per bin")
            start = start / start.sum()
        # The smoothing actually used (the discrepancy principle, or the weight given):
        # the data decide how smooth.
        dof = m.size - 1
        fits = CHI2_FIT_QUANTILE_99.setdefault(dof, _chi2_99(dof))

        def fit(lam, warm):
            return _invert(m, var_m, slab, edges, start if warm is None else warm, tail,
                           photons, seed, threads, max_iterations, lam)

        confirm_seeds = seeds[replicates + perturbations + CHECK_RUNS:
                              replicates + perturbations + 2 * CHECK_RUNS]

        def judge(inv):  # the answer alone traced with fresh seeds, its own noise counted
            return _forward_check(m, var_m, inv.fractions, inv.tail, slab, edges, photons, 1,
                                  confirm_seeds, threads)["chi2"]

        smoothing, first, searched, less = _choose_smoothing(fit, smoothing,
                                                             discrepancy_chi2(dof), fits, judge)
        settings["smoothing_used"] = smoothing
        settings["smoothing_iterations"] = searched
        bar.update()
        if first.chi2 > fits:
            raise InfeasibleMeasurementError(
                f"{measured.tissue} at {measured.wavelength_nm:g} nm: after "
                f"{first.iterations} iterations the closest single-scattering profile at "
                f"optical thickness {slab.optical_thickness:g} still transmits a profile "
                f"{first.residual_pp:.2g} pp away from the measurement (chi-square "
                f"{first.chi2:.3g} on {dof} bins, noise allows {fits:.3g}); no "
                "single-scattering profile reproduces it there (try another "
                "--optical-thickness or --unscattered)")
        runs = [first]
        for s in rep_seeds[1:]:
            runs.append(_invert(m, var_m, slab, edges, first.fractions if smoothing > 0
                                else start, tail, photons, s, threads, max_iterations,
                                smoothing))
            bar.update()
        stack = np.stack([r.fractions for r in runs])
        est = stack.mean(axis=0)
        var_mc = stack.var(axis=0, ddof=1) / replicates if replicates >= 2 else np.zeros_like(est)
        # The measurement's share: perturb it by its noise, same seed, warm start.
        rng = np.random.default_rng(seeds[replicates - 1] if replicates > 1 else seed + 1)
        pert = []
        for k in range(perturbations if np.any(se_m > 0) else 0):
            mk = np.maximum(m + rng.normal(0.0, se_m), 0.0)
            mk /= mk.sum()
            pert.append(_invert(mk, var_m, slab, edges, first.fractions if smoothing > 0
                                else _start(mk, slab, edges), tail, photons, seed, threads,
                                max_iterations, smoothing).fractions)
            bar.update()
        var_meas = np.stack(pert).var(axis=0, ddof=1) if len(pert) >= 2 else np.zeros_like(est)
        # The bias, which the seeds' spread does not show, estimated twice: what the last
        # step of the weight (half a decade) moved the first seed's answer, and (with the
        # forward check) what one more update against the independent check would move
        # the estimate. The larger counts.
        var_smooth = (first.fractions - less.fractions) ** 2 if less is not None \
            else np.zeros_like(est)
        est_tail = tail_for(tail, edges, est)
        if check:
            check = _forward_check(m, var_m, est, est_tail, slab, edges, photons, replicates,
                                   seeds[replicates + perturbations:replicates + perturbations
                                         + CHECK_RUNS], threads)
            var_update = check.pop("bias_variance")
        else:
            check = {"max_abs_pp": math.nan, "chi2": math.nan, "dof": int(m.size - 1),
                     "photons": 0}
            var_update = np.zeros_like(est)
        var_bias = np.maximum(var_smooth, var_update)
        se = np.sqrt(var_mc + var_meas + var_bias)
        settings["fraction_se_parts"] = {"monte_carlo": np.sqrt(var_mc),
                                         "measurement": np.sqrt(var_meas),
                                         "bias": np.sqrt(var_bias)}
        settings["fraction_se_dof"] = se_degrees_of_freedom(
            [(var_mc, replicates - 1), (var_meas, len(pert) - 1)], var_bias)
        bar.update()
        sens = {}
        if sensitivity:
            base_in = mean_cosine_measured_range(edges, first.fractions)
            base_all = mean_cosine_with_tail(edges, first.fractions, first.tail)
            for other in TAIL_MODELS:
                if other == tail:
                    continue
                alt = _invert(m, var_m, slab, edges, first.fractions, other, photons, seed,
                              threads, max_iterations, smoothing)
                sens[other] = {
                    "max_abs_pp": float(100 * np.max(np.abs(alt.fractions - first.fractions))),
                    "mean_cosine_measured_range_change":
                        mean_cosine_measured_range(edges, alt.fractions) - base_in,
                    "mean_cosine_change":
                        mean_cosine_with_tail(edges, alt.fractions, alt.tail) - base_all,
                    "tail_fraction": alt.tail.fraction,
                }
                bar.update()
    t_u, _ = unscattered_bounds(slab)
    share = t_u / (t_u + _in_range_light(first, slab, edges, photons, seed, threads)) \
        if slab.include_unscattered else 0.0
    return DeconvolutionResult(measured, slab, edges, est, se, est_tail, searched,
                               check, sens, settings, share, measured_tail)


def _in_range_light(inv: _Inversion, slab, edges, photons, seed, threads) -> float:
    """Scattered light the slab transmits into the measured range with ``inv``'s phase."""
    r = slab.trace(phase_table(edges, inv.fractions, inv.tail), edges, photons=photons,
                   seed=seed, threads=threads)
    return float(r.scattered.sum())


def se_degrees_of_freedom(parts, fixed) -> np.ndarray:
    """Welch-Satterthwaite degrees of freedom of a variance that sums ``parts``, each
    ``(variance, its degrees of freedom)`` estimated from that many (spread of R seeds: R -
    1), and ``fixed`` (a variance taken as known: no degrees of freedom of its own), per
    bin; infinite where nothing estimated contributes. Few seeds make a standard error
    itself uncertain: with 4 of them alone, 1.96 standard errors cover 86 %, not 95 %."""
    total = np.asarray(fixed, dtype=np.float64).copy()
    denom = np.zeros_like(total)
    for var, dof in parts:
        var = np.asarray(var, dtype=np.float64)
        total = total + var
        if dof >= 1:
            denom = denom + var ** 2 / dof
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denom > 0, total ** 2 / denom, np.inf)


def _forward_check(m, var_m, est, tail, slab, edges, photons, replicates, seeds,
                   threads) -> dict:
    """The estimate traced afresh in ``len(seeds)`` runs (:data:`CHECK_TRACES` x
    ``photons`` in all) vs ``m`` (whose own variance per bin is ``var_m``)."""
    table = phase_table(edges, est, tail)
    per = max(1, CHECK_TRACES * photons // len(seeds))
    readings = [_expected_reading(slab, slab.trace(table, edges, photons=per, seed=s,
                                                   threads=threads)) for s in seeds]
    Fs = np.stack([r.fractions for r in readings])
    F = Fs.mean(axis=0)
    var_check = Fs.var(axis=0, ddof=1) / len(seeds)
    # The estimate's own Monte Carlo noise moves its forward profile by about one trace's
    # noise over sqrt(replicates) (each replicate fits the measurement at its own seed).
    # The measurement is noisy too (its rounding): the true phase function's forward
    # profile differs from it by that noise, which the fit's chi-square counts as well.
    var = var_check * (1.0 + per * len(seeds) / (photons * replicates)) + var_m
    dof = int(m.size - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        z2 = np.where(var > 0, (F - m) ** 2 / var, 0.0)
    return {"max_abs_pp": float(100 * np.max(np.abs(F - m))), "chi2": float(np.sum(z2)),
            "dof": dof, "photons": int(per * len(seeds)), "fraction": F,
            "bias_variance": _update_bias_variance(m, est, readings, slab)}


def _update_bias_variance(m, est, readings, slab) -> np.ndarray:
    """The squared change one more multiplicative update would make to ``est`` with the
    forward check's traces (``readings``) against ``m``: the estimate's bias as the
    independent check sees it, whatever its cause (smoothing, an unfinished iteration).

    Not reduced by the change's own noise (the traces' and the measurement's, about the
    estimate's own Monte Carlo error): the biases it is there to catch are of that size, and
    an estimate that subtracts its noise, floored at zero, misses them about half the time;
    squared whole it errs on the safe side."""
    S = np.mean([r.scattered for r in readings], axis=0)
    u = readings[0].unscattered if slab.include_unscattered else 0.0  # exact expectation
    p = est * _update_ratio(m, S, u)
    return (p / p.sum() - est) ** 2


def _update_ratio(m, scattered, unscattered: float) -> np.ndarray:
    """The multiplicative update of each bin: the scattered light the measurement ``m`` asks
    of it over what the trace gave (``scattered`` per bin, ``unscattered`` the beam counted
    in the first bin, 0 when left out), both floored at a bin's least share."""
    total = scattered.sum()
    target = m * (unscattered + total)
    target[0] -= unscattered
    return np.maximum(target, _FLOOR * total) / np.maximum(scattered, _FLOOR * total)
