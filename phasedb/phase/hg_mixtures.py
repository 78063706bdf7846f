r"""HG plus a fixed shape: the modified HG and the isotropic fraction plus HG.

Both families weigh a Henyey-Greenstein lobe ``p_g`` against a fixed second shape with a
fraction ``beta`` in [0, 1]::

    modified HG (Bevilacqua and Depeursinge 1999):  (1 - beta) p_g + beta (3 / 4 pi) cos^2 theta
    isotropic + HG (Jacques et al. 1987):           (1 - beta) p_g + beta / (4 pi)

Their densities and cumulatives are the weighted sums of the components' exact forms:
HG's from :mod:`phasedb.phase.hg`, the isotropic ``sin^2(theta/2)`` and, for the
``cos^2`` shape, ``(1 - cos^3 theta) / 2 = t^2 (1 + mu + mu^2)`` with ``t = sin(theta/2)``
(a product of accurate factors, so it keeps its relative precision at small angles).

Sampling picks the lobe with a uniform of its own (the second shape if it is below
``beta``) and inverts that lobe exactly: HG by its closed form, the isotropic sphere by
``1 - cos = 2 q``, and the ``cos^2`` shape by ``mu = m = cbrt(1 - 2 q)`` written without
cancellation at either pole,

    1 - mu = 2 q / (1 + m + m^2),     1 + mu = 2 (1 - q) / (1 - m + m^2),

(``1 - m^3 = 2 q`` and ``1 + m^3 = 2 (1 - q)`` divided by the other factor), so that
``1 - cos theta`` and ``sin theta = sqrt((1 - mu)(1 + mu))`` carry full relative precision.
``ppf`` (the mixture's own quantile, which has no closed form) is the smallest double whose
cdf reaches ``q``, by :func:`phasedb.phase.inverse.invert_cdf` between the two lobes'
quantiles (the mixture's lies between them).
"""

from __future__ import annotations

import math

import numpy as np

from ..foundation.errors import ParameterError, ParameterTypeError
from ..foundation.geometry import assemble_directions
from ..foundation.distribution import DistributionMixin
from ..foundation.numerics import as_float, as_result, as_rng, check_probabilities, check_size
from .hg import HenyeyGreenstein, check_g, distribution_directions
from .inverse import invert_cdf
from .packing import KIND_IHG, KIND_MHG, PackedPhase, register_packer

__all__ = ["ModifiedHG", "IsotropicHG", "check_fraction"]

_FOUR_PI = 4.0 * math.pi
_TWO_PI = 2.0 * math.pi


def check_fraction(value, name: str = "beta") -> float:
    """A mixing fraction in [0, 1], or the one-line error naming it."""
    if value is None or isinstance(value, (bool, np.bool_, str, bytes)):
        raise ParameterTypeError(f"{name} must be a number in [0, 1], got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number in [0, 1], got {value!r}") from None
    if not 0.0 <= v <= 1.0:  # also NaN
        raise ParameterError(f"{name} (the fraction of the second shape) must lie in [0, 1], "
                             f"got {value!r}")
    return v


class _Isotropic:
    """The uniform sphere as a lobe: exact forms in the half angle."""

    one_minus_moments = (1.0, 1.0, 1.0)

    @staticmethod
    def pdf(theta):
        return np.full(np.shape(theta), 1.0 / _FOUR_PI)

    @staticmethod
    def cdf(theta):
        t = np.sin(0.5 * theta)
        return t * t

    @staticmethod
    def step(q):
        """``(1 - cos theta, sin theta)`` at probabilities ``q``."""
        return 2.0 * q, 2.0 * np.sqrt(q * (1.0 - q))

    @staticmethod
    def theta(q):
        return 2.0 * np.arctan2(np.sqrt(q), np.sqrt(1.0 - q))


class _CosSquared:
    """``(3 / 4 pi) cos^2 theta`` as a lobe (module docstring for the exact inverse)."""

    # g1 = g3 = 0, g2 = <P2> = (3 <mu^2> - 1) / 2 = 2/5
    one_minus_moments = (1.0, 0.6, 1.0)

    @staticmethod
    def pdf(theta):
        mu = np.cos(theta)
        return (3.0 / _FOUR_PI) * mu * mu

    @staticmethod
    def cdf(theta):
        t = np.sin(0.5 * theta)
        mu = np.cos(theta)
        return np.minimum(t * t * (1.0 + mu + mu * mu), 1.0)

    @staticmethod
    def _factors(q):
        m = np.cbrt(1.0 - 2.0 * q)
        v = (2.0 * q) / (1.0 + m + m * m)          # 1 - mu
        w = (2.0 * (1.0 - q)) / (1.0 - m + m * m)  # 1 + mu
        return v, w

    @classmethod
    def step(cls, q):
        v, w = cls._factors(q)
        return np.minimum(v, 2.0), np.minimum(np.sqrt(v * w), 1.0)

    @classmethod
    def theta(cls, q):
        v, w = cls._factors(q)
        return 2.0 * np.arctan2(np.sqrt(v), np.sqrt(w))


class _HGMixture(DistributionMixin):
    """``(1 - beta) p_g + beta * shape`` (the shape set by the subclass)."""

    _shape = None
    _kind = None
    _shape_name = ""

    def __init__(self, beta: float, g: float):
        self.beta = check_fraction(beta, "beta")
        self.g = check_g(g, "g")
        self._hg = HenyeyGreenstein(self.g)

    @property
    def parameters(self) -> dict:
        """The family's parameters, name to value."""
        return {"beta": self.beta, "g": self.g}

    @property
    def mean_cosine(self) -> float:
        """``(1 - beta) g`` (the second shape is symmetric about 90 degrees)."""
        return (1.0 - self.beta) * self.g

    def one_minus_moments(self):
        """``1 - g_n`` for n = 1, 2, 3 (closed form): the weighted sum of the lobes'."""
        hg = np.asarray(self._hg.one_minus_moments(), dtype=np.float64)
        return (1.0 - self.beta) * hg + self.beta * np.asarray(self._shape.one_minus_moments)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(beta={self.beta!r}, g={self.g!r})"

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return (self.beta, self.g) == (other.beta, other.g)

    __hash__ = None

    def pdf(self, theta):
        """Density per steradian, ``(1 - beta) p_g + beta * shape``; 0 outside [0, pi]."""
        theta, dtype = as_float(theta, "theta")
        b = self.beta
        with np.errstate(invalid="ignore"):
            other = np.where((theta >= 0) & (theta <= np.pi), self._shape.pdf(theta), 0.0)
            hg = self._hg.pdf(theta) if b < 1.0 else 0.0
            out = (1.0 - b) * hg + b * other
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def cdf(self, theta):
        """Fraction within ``theta`` (radians) of the forward direction (exact forms)."""
        theta, dtype = as_float(theta, "theta")
        b = self.beta
        th = np.clip(theta, 0.0, np.pi)
        with np.errstate(invalid="ignore"):
            out = (1.0 - b) * self._hg.cdf(theta) + b * self._shape.cdf(th)
        out = np.where(theta >= np.pi, 1.0, np.where(theta < 0, 0.0, np.minimum(out, 1.0)))
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def ppf(self, q):
        """Smallest angle (radians) whose cdf reaches ``q`` (module docstring).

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
        if self.beta == 0.0:
            return as_result(self._hg.ppf(q), dtype)
        shape = q.shape
        flat = q.reshape(-1)
        finite = ~np.isnan(flat)
        qq = np.where(finite, flat, 0.0)
        with np.errstate(invalid="ignore"):
            t1, t2 = self._hg.ppf(qq), self._shape.theta(qq)
        if self.beta == 1.0:
            theta = t2
        else:
            theta = invert_cdf(self.cdf, self.pdf_theta, qq, np.minimum(t1, t2),
                               np.maximum(t1, t2))
        return as_result(np.where(finite, theta, np.nan).reshape(shape), dtype)

    def _pick(self, gen, size):
        """Uniforms for the angle and the lobe (the second shape where ``lobe < beta``)."""
        q = np.asarray(gen.random(check_size(size, bytes_per_item=40)), dtype=np.float64)
        lobe = np.asarray(gen.random(size), dtype=np.float64)
        return q, lobe < self.beta

    def sample(self, size=None, *, rng=None):
        """Polar angles (radians): a lobe per sample, inverted exactly.

        Parameters
        ----------
        size : int or tuple of int, optional
        rng : None, int or numpy.random.Generator

        Returns
        -------
        ndarray of float64 in [0, pi]
        """
        q, second = self._pick(as_rng(rng), size)
        with np.errstate(invalid="ignore"):
            theta = np.where(second, self._shape.theta(q), self._hg.ppf(q))
        return theta[()]

    def sample_directions(self, incident, size=None, *, rng=None, dtype=None, out=None):
        """Unit scattered directions about ``incident``: one lobe per sample, inverted exactly.

        Each sample draws three uniforms, in order: the angle's, the azimuth's and the
        lobe's (the second shape if it is below ``beta``); see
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
        """The compiled core's form: ``real = [beta, g]``."""
        return PackedPhase(self._kind, np.array([self.beta, self.g]), np.zeros(0, np.int64))

    def _directions_numpy(self, n, batch, gen):
        q = gen.random(batch).reshape(-1)
        phi = _TWO_PI * gen.random(batch)
        second = gen.random(batch).reshape(-1) < self.beta
        omc, sin_theta = np.empty_like(q), np.empty_like(q)
        if np.any(~second):
            omc[~second], sin_theta[~second] = self._hg._scatter_step(q[~second])
        if np.any(second):
            omc[second], sin_theta[second] = self._shape.step(q[second])
        return assemble_directions(n, batch, sin_theta.reshape(phi.shape),
                                   omc.reshape(phi.shape), phi)


class ModifiedHG(_HGMixture):
    r"""Modified HG: ``(1 - beta) p_g + beta (3 / 4 pi) cos^2 theta`` (Bevilacqua and
    Depeursinge 1999).

    Parameters
    ----------
    beta : float
        Fraction of the ``cos^2`` shape, in [0, 1].
    g : float
        HG lobe's mean cosine, in [-1, 1].

    Notes
    -----
    Exact forms and sampling: module docstring. Moments: ``g_1 = (1 - beta) g``,
    ``g_2 = (1 - beta) g^2 + 2 beta / 5``, ``g_3 = (1 - beta) g^3``.

    Examples
    --------
    >>> m = ModifiedHG(0.1, 0.9)
    >>> round(m.mean_cosine, 12)
    0.81
    >>> float(m.cdf(m.ppf(0.3)))  # doctest: +ELLIPSIS
    0.3...
    """

    _shape = _CosSquared
    _kind = KIND_MHG


class IsotropicHG(_HGMixture):
    r"""Isotropic fraction plus HG: ``(1 - beta) p_g + beta / (4 pi)`` (Jacques et al. 1987).

    Parameters
    ----------
    beta : float
        Isotropic fraction, in [0, 1].
    g : float
        HG lobe's mean cosine, in [-1, 1].

    Notes
    -----
    Exact forms and sampling: module docstring. Moments: ``g_n = (1 - beta) g^n``.

    Examples
    --------
    >>> m = IsotropicHG(0.05, 0.95)
    >>> round(m.mean_cosine, 12)
    0.9025
    """

    _shape = _Isotropic
    _kind = KIND_IHG


register_packer(ModifiedHG, lambda d: d.packed())
register_packer(IsotropicHG, lambda d: d.packed())
