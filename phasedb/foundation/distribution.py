"""The one interface of every distribution over the polar angle, and its derived half.

Every phase function phasedb has -- a measured profile, a look-up table, HG and its
mixtures, the analytic families, an exported table read back -- is a distribution over the
scattering angle with the same small interface, so that the goniometer, the benchmarks, the
report and a renderer treat them alike. :class:`DistributionMixin` states that interface and
supplies the part of it that follows from ``pdf`` and ``cdf``. Foundation: it imports only
:mod:`phasedb.foundation.numerics` and numpy.
"""

from __future__ import annotations

import numpy as np

from .numerics import as_float, as_result, check_bin_edges

__all__ = ["DistributionMixin"]


class DistributionMixin:
    """The derived half of the distribution interface, for every distribution over theta.

    The interface (each class states its own formulas): ``pdf(theta)`` the density **per
    steradian** (the rendering convention: ``int pdf dOmega = 1``, ``dOmega = 2 pi sin
    theta dtheta``), ``pdf_theta(theta)`` the density in theta (``int_0^pi pdf_theta dtheta
    = 1``), ``cdf(theta)`` the fraction within ``theta`` of forward, ``ppf(q)`` its inverse,
    ``sample(size, *, rng)`` polar angles, ``sample_directions(incident, size, *, rng)``
    unit vectors, ``mean_cosine``, ``bin_fractions(edges)`` exact bin probabilities. Angles
    in radians; scalar input gives a numpy scalar, float32 input gives float32.

    This mixin supplies ``pdf_theta`` and ``bin_fractions`` from ``pdf`` and ``cdf``.
    """

    def pdf_theta(self, theta):
        """Density in theta (per radian): ``2 pi sin(theta) pdf(theta)``; shape and dtype of ``theta``.

        Integrates to 1 over ``[0, pi]`` in ``d theta`` (scipy.stats' convention), unlike
        :meth:`pdf`, which is per steradian. At ``theta = 0`` and ``pi`` it is 0 where
        ``pdf`` is finite.
        """
        t, dtype = as_float(theta, "theta")
        dens = np.asarray(self.pdf(t), dtype=np.float64)
        with np.errstate(invalid="ignore"):
            out = 2.0 * np.pi * np.sin(np.clip(t, 0.0, np.pi)) * dens
        # A finite density vanishes at the poles; an infinite one (a delta) stays infinite.
        out = np.where(dens == 0, 0.0, np.where(np.isinf(dens), np.inf, out))
        return as_result(np.where(np.isnan(t), np.nan, out), dtype)

    def bin_fractions(self, edges):
        """Exact probabilities of the bins ``[edges[i], edges[i+1])`` (radians), from the cdf.

        Parameters
        ----------
        edges : array_like, shape (m + 1,)
            Strictly increasing bin edges in radians.

        Returns
        -------
        ndarray of float64, shape (m,)
            Not renormalised: they sum to 1 when the bins cover the distribution's support.
        """
        e = check_bin_edges(edges)
        left = getattr(self, "cdf_left", None)
        c = np.array(left(e) if callable(left) else self.cdf(e), dtype=np.float64)
        c[-1] = self.cdf(e[-1])
        c[e <= 0] = 0.0
        return np.diff(c)
