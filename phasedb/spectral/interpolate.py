"""The one interpolation across wavelength that phasedb uses for arrays of numbers.

:func:`bracket` finds, for each query wavelength, the measured interval that holds it and the
fraction of the way across; :func:`linear` interpolates rows of values with it. The PCA scores,
the direct interpolation of cumulatives, the HG baseline's g and the table sets' blends all
use these, so "linear in wavelength" means the same arithmetic everywhere.
:data:`SCORE_INTERPOLATIONS` names the interpolants the PCA model offers for its scores.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

__all__ = ["bracket", "linear", "SCORE_INTERPOLATIONS", "SCORE_SUPPORT"]


def bracket(grid_nm: np.ndarray, query_nm: np.ndarray):
    """The interval of ``grid_nm`` that holds each query, and the fraction across it.

    Parameters
    ----------
    grid_nm : ndarray, shape (n,)
        Increasing wavelengths, ``n >= 2``.
    query_nm : ndarray, shape (q,)
        Query wavelengths (outside the grid they extrapolate from the end interval).

    Returns
    -------
    i : ndarray of intp, shape (q,)
        ``grid_nm[i] <= query < grid_nm[i + 1]`` (clipped to ``0 .. n - 2``).
    t : ndarray of float64, shape (q,)
        ``(query - grid_nm[i]) / (grid_nm[i + 1] - grid_nm[i])``: 0 exactly at a grid point.
    """
    i = np.clip(np.searchsorted(grid_nm, query_nm, side="right") - 1, 0, grid_nm.size - 2)
    t = (query_nm - grid_nm[i]) / (grid_nm[i + 1] - grid_nm[i])
    return i, t


def linear(grid_nm: np.ndarray, values: np.ndarray, query_nm: np.ndarray) -> np.ndarray:
    """Rows of ``values`` (n, ...) interpolated linearly in wavelength at ``query_nm`` (q,).

    ``values[i] (1 - t) + values[i + 1] t`` with :func:`bracket`'s ``i, t``: a convex
    combination, so interpolated cumulatives stay valid.
    """
    i, t = bracket(grid_nm, query_nm)
    t = t.reshape(t.shape + (1,) * (values.ndim - 1))
    return values[i] * (1.0 - t) + values[i + 1] * t


def _linear(wavelengths_nm: np.ndarray, scores: np.ndarray) -> Callable:
    """Piecewise-linear interpolant of the score rows, vectorised over query wavelengths."""

    def evaluate(q: np.ndarray) -> np.ndarray:
        return linear(wavelengths_nm, scores, q)

    return evaluate


def _pchip(wavelengths_nm: np.ndarray, scores: np.ndarray) -> Callable:
    """Monotone piecewise-cubic (PCHIP, Fritsch-Carlson) interpolant of the score rows."""
    from scipy.interpolate import PchipInterpolator

    spline = PchipInterpolator(wavelengths_nm, scores, axis=0, extrapolate=False)

    def evaluate(q: np.ndarray) -> np.ndarray:
        return spline(q)

    return evaluate


#: Registry of score interpolations: name -> ``build(wavelengths_nm (n,), scores (n, k))``
#: returning ``evaluate(query_nm (q,)) -> (q, k)`` for query wavelengths inside the range.
SCORE_INTERPOLATIONS: Mapping[str, Callable] = MappingProxyType(
    {"linear": _linear, "pchip": _pchip}
)

#: Local score interpolations: name -> ``s`` such that the value in the interval between
#: nodes ``j`` and ``j + 1`` is the same (to the last bit) when the interpolant is built on
#: the nodes ``j - s .. j + 1 + s`` only. Linear uses the interval's two nodes; PCHIP's
#: derivative at a node uses its two neighbours (one is enough each side; two are kept).
#: Leave-one-out folds use it to avoid building the interpolant on every node.
SCORE_SUPPORT: Mapping[str, int] = MappingProxyType({"linear": 1, "pchip": 2})
