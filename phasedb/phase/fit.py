"""Fitting Henyey-Greenstein's g to a measured profile, exactly as published.

HG is truncated at the profile's last measured angle and renormalised there
(:func:`hg_bin_fractions`); an error metric over the bins (:data:`FIT_METRICS`: RMS, ABS, REL,
in percentage points or percent) is minimised over g in [-1, 1] with the Nelder-Mead simplex
(:func:`fit_hg`). The fitted HG is the baseline the measured tables are compared against; note
that :meth:`HenyeyGreenstein.sample` covers the whole sphere, while the fit only sees the
truncated part. :func:`fit_family` fits any family of :data:`phasedb.phase.families.FAMILIES`
the same way (truncated, renormalised, the same metrics), within the family's bounds and from
several starting points.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

from ..foundation.errors import ParameterError, ParameterTypeError, unknown_name_error
from .hg import HenyeyGreenstein

__all__ = ["FitResult", "FIT_METRICS", "METRIC_UNITS", "fit_hg", "hg_bin_fractions",
           "FamilyFit", "fit_family", "fit_distribution", "truncated_bin_fractions"]




def hg_bin_fractions(g: float, theta_upper) -> np.ndarray:
    """HG bin fractions truncated at the last edge and renormalised there.

    ``C^g_i = P_g(theta < theta_i+) / P_g(theta < theta_max)``, ``F^g_0 = C^g_0``,
    ``F^g_i = C^g_i - C^g_(i-1)`` (docs/method.md section 4).

    Parameters
    ----------
    g : float
        Mean cosine in [-1, 1].
    theta_upper : array_like, shape (m,)
        Upper bin edges in radians, increasing; the last is the truncation angle.

    Returns
    -------
    ndarray, shape (m,)
        Fractions summing to 1. NaN if ``P_g(theta < theta_max) = 0`` (only for the
        backward delta, g = -1, with ``theta_max < pi``).
    """
    cum = HenyeyGreenstein(g).cdf(np.asarray(theta_upper, dtype=np.float64))
    with np.errstate(invalid="ignore", divide="ignore"):
        cum = cum / cum[-1]
    return np.diff(np.concatenate([[0.0], cum]))


def _rms(f, fg):
    return float(np.sqrt(np.mean((f - fg) ** 2)))


def _abs(f, fg):
    return float(np.mean(np.abs(f - fg)))


def _rel(f, fg):
    return float(np.mean(np.abs(f - fg) / f) * 100.0)


#: Registry of fit metrics: name -> ``fn(F_measured_pct, F_model_pct) -> error``. RMS and ABS
#: are in percentage points, REL in percent of each bin's measured fraction (docs/method.md section 4).
FIT_METRICS: Mapping[str, Callable[[np.ndarray, np.ndarray], float]] = MappingProxyType(
    {"rms": _rms, "abs": _abs, "rel": _rel}
)

#: Units of each metric's value, for presentation.
METRIC_UNITS = MappingProxyType({"rms": "pct points", "abs": "pct points", "rel": "%"})


@dataclass(frozen=True)
class FitResult:
    """The outcome of :func:`fit_hg`.

    Attributes
    ----------
    g : float
        The fitted mean cosine, in [-1, 1].
    error : float
        The metric at ``g`` (percentage points for rms/abs, percent for rel).
    metric : str
        The metric's name, a key of :data:`FIT_METRICS`.
    success : bool
        Whether the optimiser reports convergence.
    message : str
        The optimiser's message.
    tissue : str or None
        The profile's tissue.
    wavelength_nm : float or None
        The profile's wavelength.
    nfev : int
        Number of metric evaluations.
    """

    g: float
    error: float
    metric: str
    success: bool
    message: str
    tissue: str | None = None
    wavelength_nm: float | None = None
    nfev: int = field(default=0, compare=False)

    @property
    def model(self) -> HenyeyGreenstein:
        """The fitted phase function."""
        return HenyeyGreenstein(self.g)

    def to_dict(self) -> dict:
        """JSON-ready: ``{"tissue", "wavelength_nm", "metric", "g", "error", ...}``."""
        return {
            "tissue": self.tissue,
            "wavelength_nm": self.wavelength_nm,
            "metric": self.metric,
            "g": self.g,
            "error": self.error,
            "success": self.success,
            "message": self.message,
        }


@functools.lru_cache(maxsize=1024)
def _fit_g(metric: str, theta_bytes: bytes, f_bytes: bytes, x0: float):
    """``(g, error, success, message)`` of :func:`fit_hg` on bin upper edges ``theta``
    (radians) and measured fractions ``f`` (percent), both as float64 bytes. Cached: the
    report's sections and the transport's phase resolver fit the same profiles again and
    again, and a fit is hundreds of evaluations."""
    from scipy.optimize import minimize

    fn = FIT_METRICS[metric]
    theta = np.frombuffer(theta_bytes, dtype=np.float64)
    f = np.frombuffer(f_bytes, dtype=np.float64)

    def objective(x):
        g = float(np.clip(x[0], -1.0, 1.0))
        fg = 100.0 * hg_bin_fractions(g, theta)
        if not np.all(np.isfinite(fg)):
            return np.inf
        return fn(f, fg)

    res = minimize(
        objective,
        [x0],
        method="Nelder-Mead",
        bounds=[(-1.0, 1.0)],
        options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 2000},
    )
    g = float(np.clip(res.x[0], -1.0, 1.0))
    return g, float(objective([g])), bool(res.success), str(res.message), int(res.nfev)


def fit_hg(profile, metric: str = "rms", *, x0: float | None = None) -> FitResult:
    """Fit HG's g to a measured profile as docs/method.md section 4 states it.

    The HG cumulative is truncated at the profile's last measured angle and renormalised
    there; model and measured bin fractions (percent) are compared over all ``m`` bins with
    the chosen metric, which is minimised over g in [-1, 1] by the Nelder-Mead simplex
    (``scipy.optimize.minimize(method="Nelder-Mead")`` with bounds (-1, 1)).

    Parameters
    ----------
    profile : Profile
        The measured profile (its ``theta_upper`` and ``bin_fractions`` are used).
    metric : {"rms", "abs", "rel"}
        Key of :data:`FIT_METRICS`.
    x0 : float, optional
        Starting g; default the profile's mean cosine over its measured range, clipped
        to [-0.99, 0.99].

    Returns
    -------
    FitResult

    Raises
    ------
    ParameterError
        For an unknown metric, or ``"rel"`` on a profile with an empty bin.

    Examples
    --------
    >>> from phasedb.measured.profile import Profile
    >>> p = Profile("demo", 500.0, [30.0, 60.0, 90.0], hg_bin_fractions(
    ...     0.5, np.radians([30.0, 60.0, 90.0])).cumsum().round(12).clip(0, 1))
    >>> round(fit_hg(p).g, 6)
    0.5
    """
    if not isinstance(metric, str) or metric not in FIT_METRICS:
        raise unknown_name_error("fit metric", metric, FIT_METRICS)
    if not (hasattr(profile, "theta_upper") and callable(getattr(profile, "bin_fractions", None))):
        raise ParameterTypeError(
            f"profile must be a Profile (from PhaseDB.profile or Profile(...)), got {profile!r:.60}"
        )
    theta = np.asarray(profile.theta_upper, dtype=np.float64)
    f = _measured_pct(profile, metric)
    if x0 is None:
        x0 = float(np.clip(profile.mean_cosine, -0.99, 0.99))
    f = np.asarray(f, dtype=np.float64)
    g, error, success, message, nfev = _fit_g(metric, theta.tobytes(), f.tobytes(), float(x0))
    return FitResult(
        g=g,
        error=error,
        metric=metric,
        success=success,
        message=message,
        tissue=getattr(profile, "tissue", None),
        wavelength_nm=getattr(profile, "wavelength_nm", None),
        nfev=nfev,
    )


# -- the analytic families ------------------------------------------------------------------

def truncated_bin_fractions(dist, theta_upper) -> np.ndarray:
    """Bin fractions of any distribution truncated at the last edge and renormalised there
    (what :func:`hg_bin_fractions` is for HG): ``C(theta_i+) / C(theta_max)`` differenced."""
    cum = np.asarray(dist.cdf(np.asarray(theta_upper, dtype=np.float64)), dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        cum = cum / cum[-1]
    return np.diff(np.concatenate([[0.0], cum]))


@dataclass(frozen=True)
class FamilyFit:
    """The outcome of :func:`fit_family`.

    Attributes
    ----------
    family : str
        The family's registry name (:data:`phasedb.phase.families.FAMILIES`).
    parameters : dict
        Fitted parameters, name to value.
    metric : str
        The metric that was minimised.
    error : float
        Its value at the fit.
    errors : dict
        Every metric of :data:`FIT_METRICS` at the fitted parameters.
    bin_errors_pct : tuple of float
        Model minus measured bin fraction per bin, percentage points (truncated model).
    moments : dict
        ``g``, ``g2``, ``g3``, ``gamma``, ``delta`` of the fitted family over the whole sphere.
    success : bool
        Whether the best start's optimiser reports convergence.
    message : str
    at_bounds : tuple of str
        Parameters that ended on a bound of the search (the family's best lies at or
        beyond the edge of its valid or searched domain).
    starts : int
        Starting points tried.
    nfev : int
        Metric evaluations over all starts.
    tissue, wavelength_nm
        The profile's.
    """

    family: str
    parameters: dict
    metric: str
    error: float
    errors: dict
    bin_errors_pct: tuple
    moments: dict
    success: bool
    message: str
    at_bounds: tuple = ()
    starts: int = 0
    nfev: int = field(default=0, compare=False)
    tissue: str | None = None
    wavelength_nm: float | None = None

    def to_dict(self) -> dict:
        """JSON-ready: parameters, ``error`` by metric, per-bin errors, g, gamma, delta."""
        return {
            "parameters": dict(self.parameters),
            "metric": self.metric,
            "error": dict(self.errors),
            "bin_errors_pct": list(self.bin_errors_pct),
            "g": self.moments["g"],
            "g2": self.moments["g2"],
            "g3": self.moments["g3"],
            "gamma": self.moments["gamma"],
            "delta": self.moments["delta"],
            "at_bounds": list(self.at_bounds),
            "success": self.success,
            "message": self.message,
        }


def _measured_pct(profile, metric):
    f = 100.0 * np.asarray(profile.bin_fractions(), dtype=np.float64)
    if metric == "rel" and np.any(f <= 0):
        i = int(np.flatnonzero(f <= 0)[0])
        raise ParameterError(
            f"metric 'rel' divides by each bin's fraction, but bin {i} of {profile!r} is "
            "empty; use metric='rms' or 'abs'"
        )
    return f


def fit_family(profile, name: str, metric: str = "rms", *, context=None) -> FamilyFit:
    """Fit a registered family to a measured profile as :func:`fit_hg` fits HG.

    The family is truncated at the profile's last measured angle and renormalised there;
    the metric over the bins is minimised by Nelder-Mead inside the family's bounds (every
    trial a valid distribution; an invalid one scores infinity) from each of the family's
    starting points (:class:`phasedb.phase.families.Family`), keeping the best.

    Parameters
    ----------
    profile : Profile
    name : str
        A key of :data:`phasedb.phase.families.FAMILIES`.
    metric : {"rms", "abs", "rel"}
    context : dict, optional
        Extra keyword arguments of the family's ``build`` (the Mie suspension's
        ``wavelength_nm`` and ``n_medium``; by default the profile's wavelength).

    Returns
    -------
    FamilyFit

    Examples
    --------
    >>> from phasedb.measured.profile import Profile
    >>> from phasedb.phase.hg_mixtures import IsotropicHG
    >>> deg = [10.0, 30.0, 60.0, 90.0]
    >>> p = Profile("demo", 500.0, deg, truncated_bin_fractions(
    ...     IsotropicHG(0.1, 0.8), np.radians(deg)).cumsum().round(12).clip(0, 1))
    >>> r = fit_family(p, "ihg")
    >>> round(r.parameters["beta"], 4), round(r.parameters["g"], 4)
    (0.1, 0.8)
    """
    from scipy.optimize import minimize

    from .families import family
    from .moments import moments

    entry = family(name)
    try:
        fn = FIT_METRICS[metric]
    except (KeyError, TypeError):
        raise unknown_name_error("fit metric", metric, FIT_METRICS) from None
    theta = np.asarray(profile.theta_upper, dtype=np.float64)
    f = _measured_pct(profile, metric)
    ctx = dict(context or {})
    if entry.needs_wavelength:
        ctx.setdefault("wavelength_nm", float(profile.wavelength_nm))
    model_fractions = entry.truncated_fractions
    lo = np.array([b[0] for b in entry.bounds])
    hi = np.array([b[1] for b in entry.bounds])

    def fractions(x):
        if model_fractions is not None:
            return 100.0 * model_fractions(*x, theta, **ctx)
        return 100.0 * truncated_bin_fractions(entry.build(*x, **ctx), theta)

    def objective(x):
        x = np.clip(np.asarray(x, dtype=np.float64), lo, hi)
        try:
            fg = fractions(x)
        except ParameterError:
            return np.inf
        if not np.all(np.isfinite(fg)):
            return np.inf
        return fn(f, fg)

    best, nfev = None, 0
    for x0 in entry.starts:
        res = minimize(objective, np.clip(np.asarray(x0, dtype=np.float64), lo, hi),
                       method="Nelder-Mead", bounds=list(entry.bounds),
                       options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 4000,
                                "maxfev": 4000})
        nfev += int(res.nfev)
        if best is None or res.fun < best.fun:
            best = res
    x = np.clip(best.x, lo, hi)
    fg = fractions(x)
    errors = {m: FIT_METRICS[m](f, fg) for m in FIT_METRICS if m != "rel" or np.all(f > 0)}
    dist = entry.build(*x, **ctx)  # the whole-sphere moments below
    return FamilyFit(
        family=entry.name,
        parameters={p: float(v) for p, v in zip(entry.parameters, x)},
        metric=metric,
        error=float(fn(f, fg)),
        errors={k: float(v) for k, v in errors.items()},
        bin_errors_pct=tuple(float(v) for v in fg - f),
        moments=moments(dist),
        success=bool(best.success),
        message=str(best.message),
        at_bounds=tuple(p for p, v, a, b in zip(entry.parameters, x, lo, hi)
                        if abs(v - a) <= 1e-6 * max(1.0, abs(a))
                        or abs(v - b) <= 1e-6 * max(1.0, abs(b))),
        starts=len(entry.starts),
        nfev=nfev,
        tissue=getattr(profile, "tissue", None),
        wavelength_nm=getattr(profile, "wavelength_nm", None),
    )


def fit_distribution(profile, fit: FamilyFit, *, context=None):
    """The distribution of a :class:`FamilyFit` (the Mie suspension at the profile's
    wavelength unless ``context`` says otherwise)."""
    from .families import family

    entry = family(fit.family)
    ctx = dict(context or {})
    if entry.needs_wavelength:
        ctx.setdefault("wavelength_nm", float(profile.wavelength_nm))
    return entry.build(*fit.parameters.values(), **ctx)
