"""Henyey-Greenstein truncated at an angle and renormalised: the HG fits' own model.

:func:`phasedb.phase.fit.fit_hg` compares a measured profile with HG *truncated at the
profile's last measured angle and renormalised there* (docs/method.md section 4), because
nothing was measured beyond that angle. :class:`TruncatedHG` is that distribution::

    cdf(theta) = P_g(min(theta, theta_max)) / P_g(theta_max)

with ``P_g`` the HG cumulative: HG's shape inside ``[0, theta_max]`` and nothing beyond. It
is the control that separates the two ways the measured profile differs from the HG
baseline of the full sphere: its *shape* within the measured range (measured against
truncated HG) and its *missing tail* (truncated HG against HG).

For the compiled core (the transport, directions in bulk) it packs as a look-up table of
itself (:meth:`TruncatedHG.table`, read linearly in ``1 - cos theta``, sized to a cdf error
of :data:`TABLE_TOLERANCE`), so no kernel branch of its own is needed.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..foundation.errors import ParameterError
from ..foundation.distribution import DistributionMixin
from ..foundation.numerics import (as_float, as_result, as_rng, check_probabilities, check_size,
                                   gauss_legendre)
from .hg import HenyeyGreenstein
from .packing import register_packer

__all__ = ["TruncatedHG", "TABLE_TOLERANCE"]

#: Worst cdf error of the look-up table a truncated HG packs as (for the compiled core).
TABLE_TOLERANCE = 1e-6


class TruncatedHG(DistributionMixin):
    """HG of mean cosine ``g`` (of the *untruncated* HG) restricted to ``[0, theta_max]``.

    Parameters
    ----------
    g : float
        HG's parameter, in (-1, 1).
    theta_max : float
        The truncation angle in radians, in (0, pi]; at pi this is HG itself.

    Examples
    --------
    >>> t = TruncatedHG(0.8, np.radians(62.5))
    >>> float(t.cdf(t.theta_max)), float(t.cdf(np.pi))
    (1.0, 1.0)
    >>> round(float(t.ppf(0.5)) - float(HenyeyGreenstein(0.8).ppf(0.5 * t.kept)), 15)
    0.0
    """

    name = "hg-truncated"

    def __init__(self, g: float, theta_max: float):
        self.hg = HenyeyGreenstein(g)
        self.g = self.hg.g
        try:
            theta_max = float(theta_max)
        except (TypeError, ValueError):
            theta_max = math.nan
        if not 0.0 < theta_max <= math.pi:
            raise ParameterError(
                f"theta_max must lie in (0, pi] radians, got {theta_max!r} (degrees? use "
                "math.radians)")
        self.theta_max = theta_max
        #: HG's probability within ``theta_max``: what the truncation keeps.
        self.kept = float(self.hg.cdf(theta_max))
        if not self.kept > 0.0:
            raise ParameterError(
                f"HG with g = {self.g:g} puts no probability within {math.degrees(theta_max):g} "
                "deg; nothing to truncate to")

    def __repr__(self) -> str:
        return f"TruncatedHG(g={self.g!r}, theta_max_deg={math.degrees(self.theta_max):g})"

    def cdf(self, theta):
        """Fraction within ``theta`` (radians); 1 from ``theta_max`` on, NaN for NaN."""
        theta, dtype = as_float(theta, "theta")
        inside = np.asarray(self.hg.cdf(np.clip(theta, 0.0, self.theta_max)), dtype=np.float64)
        out = np.where(theta >= self.theta_max, 1.0, np.minimum(inside / self.kept, 1.0))
        out = np.where(theta < 0, 0.0, out)
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def ppf(self, q):
        """Angle (radians) within which fraction ``q`` lies: ``HG.ppf(q * kept)``."""
        q, dtype = as_float(q, "q")
        check_probabilities(q)
        qq = np.where(np.isnan(q), 0.0, q)
        theta = np.asarray(self.hg.ppf(np.minimum(qq * self.kept, 1.0)), dtype=np.float64)
        theta = np.where(qq >= 1.0, self.theta_max, np.minimum(theta, self.theta_max))
        return as_result(np.where(np.isnan(q), np.nan, theta), dtype)

    def pdf(self, theta):
        """Density per steradian: HG's over ``kept`` inside ``[0, theta_max]``, else 0."""
        theta, dtype = as_float(theta, "theta")
        dens = np.asarray(self.hg.pdf(np.clip(theta, 0.0, np.pi)), dtype=np.float64) / self.kept
        inside = (theta >= 0) & (theta <= self.theta_max)
        return as_result(np.where(np.isnan(theta), np.nan, np.where(inside, dens, 0.0)), dtype)

    def sample(self, size=None, *, rng=None):
        """Angles (radians) by inversion: ``ppf(xi)``, ``xi`` uniform on [0, 1)."""
        out = self.ppf(as_rng(rng).random(check_size(size, bytes_per_item=24)))
        return out if np.ndim(out) else out[()]

    @property
    def mean_cosine(self) -> float:
        """``<cos theta>`` over ``[0, theta_max]``, by Gauss-Legendre quadrature in ``mu``
        (256 points over each of a few sub-intervals refined towards the forward peak)."""
        mu0 = math.cos(self.theta_max)
        # The density in mu peaks at mu = 1 with width ~ (1 - g)^2: split there.
        w = max((1.0 - abs(self.g)) ** 2, 1e-12)
        cuts = np.unique(np.clip(1.0 - w * np.array([1e3, 1e2, 10.0, 1.0, 0.0]), mu0, 1.0))
        cuts = np.unique(np.concatenate([[mu0], cuts, [1.0]]))
        x, wt = gauss_legendre(256)
        total = 0.0
        for a, b in zip(cuts[:-1], cuts[1:]):
            mu = 0.5 * (b - a) * x + 0.5 * (a + b)
            theta = np.arccos(np.clip(mu, -1.0, 1.0))
            total += 0.5 * (b - a) * float(np.sum(wt * mu * 2 * np.pi * self.pdf(theta)))
        return total

    def table(self):
        """The look-up table the compiled core reads (``linear-mu``, sized to
        :data:`TABLE_TOLERANCE` in cdf), built once per ``(g, theta_max)`` and process."""
        return _sized_table(self.g, self.theta_max)

    def sample_directions(self, incident, size=None, *, rng=None, **kw):
        """Unit directions about ``incident`` through :meth:`table` (the compiled core's
        read-out, within :data:`TABLE_TOLERANCE` in cdf)."""
        return self.table().sample_directions(incident, size, rng=rng, **kw)


@functools.lru_cache(maxsize=256)
def _sized_table(g: float, theta_max: float):
    """:meth:`TruncatedHG.table` of ``(g, theta_max)``. Shared by every instance with these
    parameters: each transport run packs its phases anew, and sizing the table (a search
    over some 90 sizes) cost more than a small run's tracing."""
    from .table import LookupTable

    return LookupTable.sized(TruncatedHG(g, theta_max), TABLE_TOLERANCE, method="linear-mu")


register_packer(TruncatedHG, lambda d: d.table().packed())
