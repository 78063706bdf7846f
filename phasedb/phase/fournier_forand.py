r"""The Fournier-Forand phase function, with its closed-form cumulative, inverted exactly.

Fournier and Forand (1994) derived the phase function of a Junge (power-law, slope ``mu``)
size distribution of particles with real relative index ``n`` in the anomalous-diffraction
approximation; Mobley et al. (2002) give the form normalised over the sphere. With
``nu = (3 - mu) / 2``, ``w = -nu`` in (0, 1), ``x = sin^2(theta/2)``, ``a = 3 (n - 1)^2 / 4``,
``delta = x / a`` and ``delta_180 = 1 / a``::

    4 pi p = [nu (1 - delta) - (1 - delta^nu) + (delta (1 - delta^nu) - nu (1 - delta)) / x]
             / ((1 - delta)^2 delta^nu)
           + (1 - delta_180^nu) (3 cos^2 theta - 1) / (4 (delta_180 - 1) delta_180^nu).

Integrating over solid angle (``d Omega = 4 pi dx``) gives the cumulative in closed form,

    C(theta) = [1 - delta^(nu + 1) - (1 - delta^nu) x] / ((1 - delta) delta^nu)
               + K_180 cos(theta) sin^2(theta),     K_180 = (1 - delta_180^nu) /
                                                            (8 (delta_180 - 1) delta_180^nu),

which phasedb evaluates without cancellation: with ``s = ln delta`` the first term is

    [e^(w s) (-expm1((1 - w) s)) + x (-expm1(w s))] / (-expm1(s)),

a ratio of sums of same-signed terms on both sides of ``delta = 1`` (the removable
singularity, where the limit ``(1 - w) + a w`` is used), accurate to the last digits at the
smallest angles (where C behaves as ``x^w``) and across ``delta = 1``. Each ``e^(k s) - 1`` is
``expm1(k s)`` where ``|k s| < 1`` and ``delta^k - 1`` (a power of the accurate ``delta``)
beyond, where exp of the rounded ``k ln delta`` would lose ``|k s|`` ulps; ``K_180`` is
``expm1(w s_180) / (8 expm1(s_180))``. The density uses ``phi(k, s) = expm1(k s) -
k expm1(s)`` (a series for ``|s| < 0.1``): ``4 pi p = [phi(-w, s) - phi(1 - w, s) / x] /
(expm1(s)^2 e^(-w s))`` plus the ``cos^2`` term. It diverges at theta = 0 as
``theta^(-2 (1 - w))``, integrably.

There is no closed-form inverse: ``ppf`` is :func:`phasedb.phase.inverse.invert_cdf` (Newton in
``ln theta``, exact for that power law, and a final bisection to the last double) started
from a guide of 1025 quantiles computed once per distribution (on first use); the compiled
core runs the same steps per sample. Over the accepted domain (``1 < n <= 2``, ``3 < mu < 5``) the density is
non-negative everywhere (the ``cos^2`` correction never outweighs the first term there;
tests/test_families.py checks it on a grid of parameters and angles).
"""

from __future__ import annotations

import math

import numpy as np

from ..foundation.errors import ParameterError
from ..foundation.distribution import DistributionMixin
from ..foundation.numerics import (as_float, as_number, as_result, as_rng,
                        check_probabilities, check_size)
from .hg import distribution_directions, step_directions
from .inverse import invert_cdf, quantile_nodes
from .packing import KIND_FF, PackedPhase, register_packer

__all__ = ["FournierForand", "GUIDE_SIZE"]

#: Guide quantiles per distribution (levels k / GUIDE_SIZE).
GUIDE_SIZE = 1024
_SERIES = 0.1


def _phi(k, s):
    """``expm1(k s) - k expm1(s)`` without cancellation at small ``|s|`` (series there)."""
    s = np.asarray(s, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        direct = np.expm1(k * s) - k * np.expm1(s)
    small = np.abs(s) < _SERIES
    if np.any(small):
        z = np.where(small, s, 0.0)
        acc = np.zeros_like(z)
        term = np.ones_like(z)  # s^j / j!
        kj = 1.0
        for j in range(1, 20):
            term = term * z / j
            kj *= k
            if j >= 2:
                acc = acc + (kj - k) * term
        direct = np.where(small, acc, direct)
    return direct


class FournierForand(DistributionMixin):
    r"""The Fournier-Forand phase function of a Junge suspension.

    Parameters
    ----------
    n : float
        Real refractive index of the particles relative to the medium, in (1, 2].
    mu : float
        Slope of the Junge (power-law) size distribution, in (3, 5).

    Raises
    ------
    ParameterError
        Outside those ranges.

    Examples
    --------
    >>> ff = FournierForand(1.1, 3.5)
    >>> float(ff.cdf(ff.ppf(0.5)))   # doctest: +ELLIPSIS
    0.5...
    >>> bool(ff.pdf(1e-6) > ff.pdf(1e-3) > ff.pdf(0.1))   # the forward peak diverges
    True
    """

    def __init__(self, n: float, mu: float):
        nn = as_number(n, "n", "in (1, 2]")
        mm = as_number(mu, "mu", "in (3, 5)")
        if not 1.0 < nn <= 2.0 or nn - 1.0 < 1e-6:
            raise ParameterError(f"n (the particles' relative index) must lie in (1 + 1e-6, 2], "
                                 f"got {n!r}")
        if not 3.0 < mm < 5.0:
            raise ParameterError(f"mu (the Junge slope) must lie in (3, 5), got {mu!r}")
        self.n, self.mu = nn, mm
        self._w = 0.5 * (mm - 3.0)
        self._a = 0.75 * (nn - 1.0) ** 2
        self._ln_a = math.log(self._a)
        self._sqrt_a = math.sqrt(self._a)
        s180 = -self._ln_a
        self._k180 = (math.expm1(self._w * s180) / (8.0 * math.expm1(s180))
                      if s180 != 0.0 else self._w / 8.0)
        self._guide_nodes = None

    @property
    def parameters(self) -> dict:
        """The family's parameters, name to value."""
        return {"n": self.n, "mu": self.mu}

    @property
    def _guide(self) -> np.ndarray:
        """The guide quantiles at ``k / GUIDE_SIZE``, computed on first use (a fit evaluates
        only the cdf and never needs them)."""
        if self._guide_nodes is None:
            nodes = quantile_nodes(self.cdf, self.pdf_theta,
                                   np.arange(GUIDE_SIZE + 1) / GUIDE_SIZE)
            nodes[-1] = np.pi
            self._guide_nodes = nodes
        return self._guide_nodes

    def __repr__(self) -> str:
        return f"FournierForand(n={self.n!r}, mu={self.mu!r})"

    def __eq__(self, other):
        if not isinstance(other, FournierForand):
            return NotImplemented
        return (self.n, self.mu) == (other.n, other.mu)

    __hash__ = None

    # -- closed forms ---------------------------------------------------------------------
    def _main_cdf(self, t):
        """The first term of the cumulative at ``t = sin(theta/2)`` (module docstring).

        ``delta = rho^2`` with ``rho = t / sqrt(a)``, and ``delta^w = rho^(2 w)``: no square of
        ``t`` underflows before the powers are taken (C is still ``> 0`` at ``theta = 1e-300``).
        """
        w = self._w
        x = t * t
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            rho = t / self._sqrt_a
            u = rho * rho  # delta
            s = 2.0 * np.log(rho)
            uw = np.power(rho, 2.0 * w)
            em_w = np.where(np.abs(w * s) < 1.0, np.expm1(w * s), uw - 1.0)
            em_1w = np.where(np.abs((1.0 - w) * s) < 1.0, np.expm1((1.0 - w) * s),
                             np.power(rho, 2.0 * (1.0 - w)) - 1.0)
            em_1 = np.where(np.abs(s) < 1.0, np.expm1(s), u - 1.0)
            out = (uw * -em_1w + x * -em_w) / -em_1
        out = np.where(s == 0, (1.0 - w) + self._a * w, out)
        return np.where(t > 0, out, 0.0)

    def cdf(self, theta):
        """Fraction within ``theta`` (radians) of the forward direction (closed form)."""
        theta, dtype = as_float(theta, "theta")
        th = np.clip(theta, 0.0, np.pi)
        half = 0.5 * th
        t, c = np.sin(half), np.cos(half)
        x, c2 = t * t, c * c
        corr = self._k180 * (1.0 - 2.0 * x) * (4.0 * x * c2)
        out = self._main_cdf(t) + corr
        out = np.where(theta >= np.pi, 1.0, np.clip(out, 0.0, 1.0))
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def pdf(self, theta):
        """Density per steradian at polar angle(s) ``theta`` (radians); 0 outside [0, pi],
        ``inf`` at 0 (the forward singularity)."""
        theta, dtype = as_float(theta, "theta")
        th = np.clip(theta, 0.0, np.pi)
        w = self._w
        t = np.sin(0.5 * th)
        x = t * t
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            s = np.log(x) - self._ln_a
            em = np.expm1(s)
            main = (_phi(-w, s) - _phi(1.0 - w, s) / x) / (em * em * np.exp(-w * s))
            # at delta = 1 exactly: the series' limit, phi(k, s) ~ (k^2 - k) s^2 / 2
            lim = 0.5 * (w * (w + 1.0) + w * (1.0 - w) / self._a)
            main = np.where(s == 0, lim, main)
            mu = 1.0 - 2.0 * x
            out = (main + 2.0 * self._k180 * (3.0 * mu * mu - 1.0)) / (4.0 * math.pi)
        out = np.where(x > 0, out, np.inf)
        out = np.where((theta >= 0) & (theta <= np.pi), out, 0.0)
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    # -- inverse --------------------------------------------------------------------------
    def ppf(self, q):
        """Smallest angle (radians) whose cdf reaches ``q`` (Newton and bisection from the
        guide quantiles, module docstring).

        Parameters
        ----------
        q : array_like
            Probabilities in [0, 1]; NaN gives NaN.

        Returns
        -------
        ndarray (float32 for float32 input), shape of ``q``
        """
        q, dtype = as_float(q, "q")
        check_probabilities(q)
        shape = q.shape
        flat = q.reshape(-1)
        finite = ~np.isnan(flat)
        qq = np.where(finite, flat, 0.0)
        k = np.minimum((qq * GUIDE_SIZE).astype(np.intp), GUIDE_SIZE - 1)
        theta = invert_cdf(self.cdf, self.pdf_theta, qq, self._guide[k], self._guide[k + 1])
        return as_result(np.where(finite, theta, np.nan).reshape(shape), dtype)

    def _scatter_step(self, q):
        theta = self.ppf(q)
        half = 0.5 * theta
        t, c = np.sin(half), np.cos(half)
        return 2.0 * t * t, 2.0 * t * c

    @property
    def mean_cosine(self) -> float:
        """``<cos theta>`` by the quadrature of :mod:`phasedb.phase.moments`."""
        from .moments import quadrature_one_minus_moments

        return float(1.0 - quadrature_one_minus_moments(self)[0])

    def sample(self, size=None, *, rng=None):
        """Polar angles (radians): :meth:`ppf` of uniforms.

        Parameters
        ----------
        size : int or tuple of int, optional
        rng : None, int or numpy.random.Generator

        Returns
        -------
        ndarray of float64 in [0, pi]
        """
        q = as_rng(rng).random(check_size(size, bytes_per_item=64))
        return self.ppf(q)

    def sample_directions(self, incident, size=None, *, rng=None, dtype=None, out=None):
        """Unit scattered directions about ``incident``, the angle inverted to the last double.

        Two uniforms per sample (angle, azimuth); see
        :meth:`HenyeyGreenstein.sample_directions` for the compiled path of large calls,
        ``dtype`` and ``out``.

        Parameters
        ----------
        incident : array_like, shape (..., 3)
        size : int or tuple of int, optional
        rng : None, int or numpy.random.Generator
        dtype : {None, numpy.float64, numpy.float32}, optional
        out : ndarray, shape (batch) + (3,), optional

        Returns
        -------
        ndarray, shape (batch) + (3,)
        """
        return distribution_directions(self, self.packed(), incident, size, rng, dtype, out)

    def packed(self) -> PackedPhase:
        """The compiled core's form: ``real = [w, ln a, a, K_180, sqrt a, guide_0 .. guide_G]``."""
        real = np.concatenate([[self._w, self._ln_a, self._a, self._k180, self._sqrt_a],
                               self._guide])
        return PackedPhase(KIND_FF, real, np.zeros(0, np.int64))

    def _directions_numpy(self, n, batch, gen):
        return step_directions(self._scatter_step, n, batch, gen)

register_packer(FournierForand, lambda d: d.packed())
