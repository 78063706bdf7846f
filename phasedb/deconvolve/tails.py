"""The phase function beyond the last measured angle: explicit tail models (a registry).

A goniometric profile stops at ``theta_max`` (62.5 degrees for the shipped data); the
single-scattering phase function of the sample does not. Light the sample scatters beyond
``theta_max`` is lost to the measurement once, and part of it comes back into the measured
range by a second scattering, so the inversion needs *some* tail. Each model here turns the
measured-range bin fractions into a full phase function over [0, 180] degrees:

``"hg"`` (the default)
    The shape of the Henyey-Greenstein function whose truncated, renormalised bins fit the
    measured-range fractions best (RMS, the objective of :func:`phasedb.phase.fit.fit_hg`),
    scaled so that its density per steradian at the centre of the last measured bin equals
    that bin's mean density: continuous at the cut, decaying as HG decays.
``"exponential"``
    The log of the density per steradian continued linearly in theta from the last three
    measured bins (slope clipped at zero, so the tail never rises): a purely local
    continuation that knows nothing of HG.
``"none"``
    No light beyond ``theta_max`` (the convention of the measured profiles themselves).

A tail is stated by its share of the whole sphere (``tail_fraction``) and its cumulative on
nodes every :data:`TAIL_STEP_DEG` degrees; the measured-range fractions are never changed by
it. The inversion reports how much its answer moves when another model replaces the chosen
one (the sensitivity check).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

from ..foundation.errors import unknown_name_error
from ..foundation.numerics import gauss_legendre

__all__ = ["TAIL_MODELS", "DEFAULT_TAIL", "Tail", "tail_for", "solid_angle_sr", "TAIL_STEP_DEG"]

#: Spacing of the tail's cumulative nodes beyond the last measured angle, degrees.
TAIL_STEP_DEG = 2.5

#: Gauss-Legendre nodes per tail interval (the integrands are smooth there).
_GAUSS_NODES = 8


@dataclass(frozen=True)
class Tail:
    """A tail model's answer for one set of measured-range fractions.

    Attributes
    ----------
    model : str
        The key of :data:`TAIL_MODELS`.
    fraction : float
        The share of the whole sphere beyond ``theta_max``, in [0, 1).
    nodes_deg : ndarray, shape (k,)
        Upper edges of the tail's intervals beyond ``theta_max``, the last 180 (empty for
        ``"none"``).
    cumulative : ndarray, shape (k,)
        The tail's own cumulative at ``nodes_deg``, from its start at ``theta_max``; ends at 1.
    mean_cosine : float
        The tail's mean cosine (of its own normalised distribution); NaN without a tail.
    parameter : float
        The model's parameter: HG's g, the exponential's slope per radian, NaN for none.
    """

    model: str
    fraction: float
    nodes_deg: np.ndarray
    cumulative: np.ndarray
    mean_cosine: float
    parameter: float


def solid_angle_sr(edges_deg) -> np.ndarray:
    """Solid angle of each ring between consecutive edges (degrees), ``2 pi (cos a - cos b)``."""
    e = np.radians(np.asarray(edges_deg, dtype=np.float64))
    # 2 pi (cos a - cos b) = 4 pi sin((b - a) / 2) sin((a + b) / 2), without cancellation
    return 4.0 * np.pi * np.sin(0.5 * np.diff(e)) * np.sin(0.5 * (e[1:] + e[:-1]))


def _density_per_sr(edges_deg, fractions) -> np.ndarray:
    return np.asarray(fractions, dtype=np.float64) / solid_angle_sr(edges_deg)


def _tail_grid(theta_max_deg: float) -> np.ndarray:
    """Tail interval edges from theta_max to 180 degrees, about TAIL_STEP_DEG apart."""
    n = max(1, int(math.ceil((180.0 - theta_max_deg) / TAIL_STEP_DEG - 1e-9)))
    return np.linspace(theta_max_deg, 180.0, n + 1)


def _integrate(edges_deg, density) -> tuple[np.ndarray, float]:
    """Mass in each interval of ``density(theta_rad)`` per steradian, and its first moment."""
    x, w = gauss_legendre(_GAUSS_NODES)
    e = np.radians(edges_deg)
    a, b = e[:-1, None], e[1:, None]
    t = 0.5 * (b - a) * x[None, :] + 0.5 * (a + b)
    dw = 0.5 * (b - a) * w[None, :] * 2.0 * np.pi * np.sin(t) * density(t)
    return dw.sum(axis=1), float(np.sum(dw * np.cos(t)))


def _finish(model, edges, mass, moment, parameter) -> Tail:
    total = float(mass.sum())
    if not (total > 0 and math.isfinite(total)):
        return _none(edges[0])
    cum = np.cumsum(mass) / total
    cum[-1] = 1.0
    # The tail's share of the sphere: measured range normalised to 1, tail mass beside it.
    return Tail(model, total / (1.0 + total), edges[1:].copy(), np.maximum.accumulate(cum),
                moment / total, float(parameter))


def _none(theta_max_deg) -> Tail:
    return Tail("none", 0.0, np.zeros(0), np.zeros(0), math.nan, math.nan)


def _hg_shape(edges_deg, fractions) -> float:
    """g of the truncated, renormalised HG closest to ``fractions`` in RMS: the objective of
    :func:`phasedb.phase.fit.fit_hg` (docs/method.md section 4), minimised by bounded Brent
    (one dimension; the inversion calls this at every iteration)."""
    from scipy.optimize import minimize_scalar

    from ..phase.hg import cdf_half_angle

    half = 0.5 * np.radians(np.asarray(edges_deg, dtype=np.float64))
    t, c = np.sin(half), np.cos(half)  # once: the objective is evaluated at many g
    f = np.asarray(fractions, dtype=np.float64)

    def rms(g):
        c_g = np.minimum(cdf_half_angle(g, t, c), 1.0)
        return float(np.sum((np.diff(c_g) / (c_g[-1] - c_g[0]) - f) ** 2))

    best = minimize_scalar(rms, bounds=(-0.999, 0.9999), method="bounded",
                           options={"xatol": 1e-4})
    return float(best.x)


def _hg_tail(edges_deg, fractions) -> Tail:
    from ..phase.hg import HenyeyGreenstein

    g = _hg_shape(edges_deg, fractions)
    hg = HenyeyGreenstein(g)
    centre = math.radians(0.5 * (edges_deg[-2] + edges_deg[-1]))
    level = _density_per_sr(edges_deg, fractions)[-1]
    at_centre = float(hg.pdf(centre))
    if not at_centre > 0:  # a fitted forward delta has no density there to take a shape from
        return _exponential_tail(edges_deg, fractions)
    scale = level / at_centre
    grid = _tail_grid(float(edges_deg[-1]))
    c = np.asarray(hg.cdf(np.radians(grid)), dtype=np.float64)
    mass = scale * np.diff(c)
    _, moment = _integrate(grid, lambda t: scale * np.asarray(hg.pdf(t)))
    return _finish("hg", grid, mass, moment, g)


def _exponential_tail(edges_deg, fractions) -> Tail:
    rho = _density_per_sr(edges_deg, fractions)
    centres = np.radians(0.5 * (edges_deg[1:] + edges_deg[:-1]))
    k = min(3, rho.size)
    y = np.log(np.maximum(rho[-k:], 1e-300))
    slope = float(np.polyfit(centres[-k:], y, 1)[0]) if k >= 2 else 0.0
    slope = min(slope, 0.0)
    grid = _tail_grid(float(edges_deg[-1]))
    c0, level = centres[-1], rho[-1]

    def density(t):
        return level * np.exp(slope * (t - c0))

    mass, moment = _integrate(grid, density)
    return _finish("exponential", grid, mass, moment, slope)


def _cumulative(fractions) -> np.ndarray:
    c = np.cumsum(np.asarray(fractions, dtype=np.float64))
    c = np.minimum(c / c[-1], 1.0)
    c[-1] = 1.0
    return np.maximum.accumulate(c)


#: Registry of tail models: name -> function(edges_deg, fractions) -> Tail.
TAIL_MODELS: Mapping[str, Callable] = MappingProxyType({
    "hg": _hg_tail,
    "exponential": _exponential_tail,
    "none": lambda edges_deg, fractions: _none(edges_deg[-1]),
})

#: The tail model of :func:`phasedb.deconvolve.deconvolve` unless told otherwise.
DEFAULT_TAIL = "hg"


def tail_for(model: str, edges_deg, fractions) -> Tail:
    """The tail of ``model`` (a key of :data:`TAIL_MODELS`) for measured-range ``fractions``.

    Parameters
    ----------
    model : str
    edges_deg : array_like, shape (m + 1,)
        Bin edges of the measured range, degrees, from 0.
    fractions : array_like, shape (m,)
        Bin fractions normalised over the measured range.
    """
    if model not in TAIL_MODELS:
        raise unknown_name_error("tail model", model, TAIL_MODELS)
    edges = np.asarray(edges_deg, dtype=np.float64)
    if edges[-1] >= 180.0:
        return _none(edges[-1])  # nothing beyond the whole sphere
    return TAIL_MODELS[model](edges, np.asarray(fractions, dtype=np.float64))
