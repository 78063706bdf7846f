"""Leave-one-wavelength-out cross-validation: how well each method predicts a measured
wavelength it did not see.

Each measured wavelength is held out in turn; each method of :data:`LOO_METHODS` is given the
others and predicts the held-out profile; the error is the RMS over bins of the bin-fraction
difference, in percentage points. Holding out an end wavelength would be extrapolation, which
only ``"nearest"`` (the ``clamp`` policy) does; those rows are reported separately and never
enter the interpolation error estimate. The baselines: the PCA model, the cumulative linear in
wavelength, HG with fitted g linear in wavelength, HG fitted to the held-out profile itself
(HG's floor), the nearest measured profile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

from ..foundation.errors import ParameterError
from ..measured.profile import Profile
from ..foundation.numerics import lookup
from ..phase.fit import fit_hg, hg_bin_fractions
from . import interpolate
from .cumulative import fractions, rms, valid_cumulative
from .pca import check_training, holdout_rms_pct, pca_predictor

__all__ = ["LOO_METHODS", "LOO_DESCRIPTIONS", "LOOResult", "leave_one_out"]


def _loo_direct(train_w, train_c, query_w, **_):
    """The measured cumulative interpolated linearly in wavelength, bin by bin.

    A convex combination of two valid profiles is valid; the last value is set to 1.
    """
    cum = interpolate.linear(train_w, train_c, query_w)
    return valid_cumulative(np.maximum(fractions(cum), 0.0))


def _loo_nearest(train_w, train_c, query_w, **_):
    """The nearest measured profile (the ``clamp`` policy at the ends); ties go down."""
    i = np.searchsorted(train_w, query_w)
    lo = np.clip(i - 1, 0, train_w.size - 1)
    hi = np.clip(i, 0, train_w.size - 1)
    pick = np.where(np.abs(train_w[hi] - query_w) < np.abs(query_w - train_w[lo]), hi, lo)
    return train_c[pick].copy()


def _loo_hg(train_w, train_c, query_w, *, g_by_wavelength, theta_upper_deg, **_):
    """Henyey-Greenstein with g fitted (RMS metric) per training wavelength and
    interpolated linearly in wavelength; truncated at the last measured angle and
    renormalised, as the fits themselves (docs/method.md section 4)."""

    g_train = np.array([g_by_wavelength[float(v)] for v in train_w])
    g = interpolate.linear(train_w, g_train, query_w)
    theta = np.radians(np.asarray(theta_upper_deg, dtype=np.float64))
    # One HG evaluation per held-out wavelength (a handful per tissue).
    fractions = np.array([hg_bin_fractions(float(gi), theta) for gi in g])
    return valid_cumulative(np.maximum(fractions, 0.0))


def _loo_hg_own(train_w, train_c, query_w, *, g_by_wavelength, theta_upper_deg, **_):
    """HG with g fitted to the held-out profile itself: not a prediction, but the floor of
    any HG-with-interpolated-g scheme (how far the HG shape alone is from the data)."""

    theta = np.radians(np.asarray(theta_upper_deg, dtype=np.float64))
    fractions = np.array([hg_bin_fractions(g_by_wavelength[float(v)], theta) for v in query_w])
    return valid_cumulative(np.maximum(fractions, 0.0))


#: Registry of across-wavelength predictors compared by :func:`leave_one_out`:
#: ``fn(train_w (n,), train_c (n, m), query_w (q,), **context) -> (q, m)``.
#: ``"nearest"`` can also extrapolate (it is the ``clamp`` policy); the others
#: interpolate only.
LOO_METHODS: Mapping[str, Callable] = MappingProxyType(
    {"pca": pca_predictor, "direct": _loo_direct, "hg": _loo_hg, "hg-own": _loo_hg_own,
     "nearest": _loo_nearest}
)

#: What each LOO method is, for tables.
LOO_DESCRIPTIONS = MappingProxyType({
    "pca": "PCA model (scores interpolated)",
    "direct": "cumulative linear in wavelength",
    "hg": "HG, fitted g linear in wavelength",
    "hg-own": "HG, g fitted at the held-out wavelength (HG's floor)",
    "nearest": "nearest measured profile (clamp)",
})


@dataclass(frozen=True)
class LOOResult:
    """Leave-one-wavelength-out errors for one tissue.

    Attributes
    ----------
    wavelengths_nm : ndarray, shape (n,)
        Every measured wavelength; row i is the fold that held it out.
    interior : ndarray of bool, shape (n,)
        False for the two end wavelengths: holding one out is extrapolation, so only
        ``"nearest"`` (the clamp policy) has a value there; the others are NaN.
    rms_pct : mapping str -> ndarray, shape (n,)
        RMS bin-fraction error of each method at each held-out wavelength, pp.
    g : ndarray, shape (n,) or None
        The HG g fitted (RMS) at each wavelength, when "hg" or "hg-own" was run.
    """

    wavelengths_nm: np.ndarray
    interior: np.ndarray
    rms_pct: Mapping[str, np.ndarray]
    g: np.ndarray | None = None
    methods: tuple = field(default=())

    def summary_pct(self, method: str) -> float:
        """RMS over the interior held-out wavelengths of ``method``'s errors, pp."""
        return rms(self.rms_pct[method][self.interior])

    def endpoint_summary_pct(self, method: str = "nearest") -> float:
        """RMS over the two end wavelengths (extrapolation by ``method``), pp."""
        return rms(self.rms_pct[method][~self.interior])

    def to_dict(self) -> dict:
        """JSON-ready: rows per held-out wavelength and interior/endpoint summaries."""
        rows = []
        for i, w in enumerate(self.wavelengths_nm):
            row = {"held_out_nm": float(w), "interior": bool(self.interior[i])}
            for mth in self.methods:
                v = float(self.rms_pct[mth][i])
                row[mth] = v if math.isfinite(v) else None
            if self.g is not None:
                row["g_fitted"] = float(self.g[i])
            rows.append(row)
        return {
            "rows": rows,
            "interior_rms_pct": {m: self.summary_pct(m) for m in self.methods},
            "endpoint_rms_pct": {"nearest": self.endpoint_summary_pct("nearest")}
            if "nearest" in self.methods else {},
        }


def leave_one_out(wavelengths_nm, cumulative, *, theta_upper_deg=None,
                  methods=("pca", "direct", "hg", "nearest"), pca_params=None) -> LOOResult:
    """Leave-one-wavelength-out cross-validation of across-wavelength predictors.

    Each measured wavelength is held out in turn; each method is given the others and
    predicts the held-out profile; the error is the RMS over bins of the bin-fraction
    difference, in percentage points (:func:`rms_bin_error_pct`). End wavelengths are
    extrapolation: only ``"nearest"`` is evaluated there (see :class:`LOOResult`).

    Parameters
    ----------
    wavelengths_nm : array_like, shape (n,)
    cumulative : array_like, shape (n, m)
    theta_upper_deg : array_like, shape (m,), optional
        Bin upper edges in degrees; needed by ``"hg"``.
    methods : sequence of str
        Keys of :data:`LOO_METHODS`.
    pca_params : dict, optional
        Hyperparameters of the :class:`SpectralPCA` evaluated by ``"pca"``.

    Returns
    -------
    LOOResult
    """
    methods = tuple(methods)
    for mth in methods:
        lookup(LOO_METHODS, mth, "leave-one-out method")
    w, c = check_training(wavelengths_nm, cumulative)
    n = w.size
    if n < 3:
        raise ParameterError(
            f"leave-one-out needs three or more wavelengths (one interior), got {n}"
        )
    interior = np.zeros(n, dtype=bool)
    interior[1:-1] = True
    context = {"pca_params": pca_params, "theta_upper_deg": theta_upper_deg}
    g = None
    if "hg" in methods or "hg-own" in methods:
        if theta_upper_deg is None:
            raise ParameterError("leave-one-out methods 'hg' and 'hg-own' need theta_upper_deg")
        g = _fit_g(w, c, theta_upper_deg)
        context["g_by_wavelength"] = {float(v): float(gi) for v, gi in zip(w, g)}
    errors = {}
    for mth in methods:
        held_out = np.arange(n) if mth == "nearest" else np.flatnonzero(interior)
        errors[mth] = np.full(n, np.nan)
        errors[mth][held_out] = holdout_rms_pct(w, c, LOO_METHODS[mth], held_out, **context)
    return LOOResult(w, interior, MappingProxyType(errors), g, methods)


def _fit_g(w, c, theta_upper_deg) -> np.ndarray:
    """HG g fitted with the RMS metric at each wavelength (phasedb.hg.fit_hg)."""

    out = []
    for wi, ci in zip(w, c):
        res = fit_hg(Profile("loo", float(wi), theta_upper_deg, ci), metric="rms")
        out.append(float(res.g))
    return np.array(out)
