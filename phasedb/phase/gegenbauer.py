r"""The Gegenbauer kernel phase function (Reynolds and McCormick 1980), inverted in closed form.

Per steradian, with ``mu = cos theta``, ``D^2 = 1 + g^2 - 2 g mu``, ``alpha > -1/2`` and
``-1 < g < 1``::

    p(theta) = K D^(-2 (alpha + 1)),
    K = alpha g (1 - g^2)^(2 alpha) / (pi ((1 + g)^(2 alpha) - (1 - g)^(2 alpha))).

``alpha = 1/2`` is HG; ``g`` is a shape parameter, not the mean cosine (except at alpha = 1/2).

Exact forms
-----------
Everything is written with ``L(theta) = 2 ln(D / (1 - g)) = log1p(4 g t^2 / (1 - g)^2)``
(``t = sin(theta/2)``) and its value at pi, ``L_1 = 4 atanh(g) = 2 (log1p(g) - log1p(-g))``,
which both keep full relative precision (for ``g < 0`` and a log1p argument below -1/2,
``L = 2 ln(D / (1 - g))`` with ``D`` from HG's sum of squares, where log is well conditioned).
With ``E_1 = expm1(-alpha L_1)``:

    cdf(theta) = expm1(-alpha L) / E_1                   (L / L_1 at alpha = 0),
    p(theta)   = g N exp(-alpha L) / (pi D^2),           N = alpha / (-E_1) (1 / L_1 at 0),

ratios of expm1 values, which stay accurate as alpha -> 0, g -> 0 and at small angles.

*Inverse.* Solving the cdf for ``L`` and for ``M = L_1 - L`` (the same cdf read from the
back, where ``1 - cdf = expm1(alpha M) ...`` by the symmetry of the formulas) gives the half
angle's sine and cosine separately, each from probabilities that carry their own precision
(``q`` and ``r = 1 - q``)::

    L = -log1p(q E_1) / alpha,        t^2 = sin^2(theta/2) =  (1 - g)^2 expm1(L)  / (4 g),
    M =  log1p(r E_2) / alpha,        c^2 = cos^2(theta/2) = -(1 + g)^2 expm1(-M) / (4 g),

``E_2 = expm1(alpha L_1)``. ``expm1(L)`` is ``expm1(-log1p(q E_1) / alpha)``, except where
both ``|ln S| > 1`` and ``|L| > 1`` (``S = 1 + q E_1``): there ``S^(-1 / alpha) - 1``, as a
power of an accurate base loses about ``1 / alpha`` ulps where exp of the rounded exponent
would lose ``|L|``; ``S`` is ``e^(-alpha L_1) + r (-E_1)`` (non-negative terms) where
``q E_1 < -1/2``; likewise for ``M`` with ``r`` and ``E_2``, and for the cdf's
``expm1(-alpha L)`` (``(D / (1 - g))^(-2 alpha) - 1`` where ``|alpha L| > 1`` and ``|L| > 1``); at
``alpha = 0``, ``L = q L_1`` and ``M = r L_1``. Then ``theta = 2 atan2(t, c)``, ``1 - cos theta = 2 t^2 /
h^2`` and ``sin theta = 2 t c / h^2`` with ``h^2 = t^2 + c^2`` (1 up to rounding). ``g = 0``
is the uniform sphere for every alpha. Parameters with ``|alpha L_1| > 700`` are refused
(``exp(alpha L_1)`` would overflow; that is ``g`` within about ``e^(-175 / |alpha|)`` of +-1).

Moments: ``g_1 = ((1 + g^2) - I) / (2 g)`` with ``I = (1 + g)^2 e^(-alpha L_1) f(1 - alpha) /
f(alpha)``, ``f(k) = -expm1(-k L_1) / k`` (``L_1`` at k = 0), from integrating in ``s = D^2``;
the difference cancels as ``g -> 0``, so below ``|g| = 0.05`` the mean cosine is the
quadrature of :mod:`phasedb.phase.moments` (as are ``g_2`` and ``g_3``).
"""

from __future__ import annotations

import math

import numpy as np

from ..foundation.errors import ParameterError
from ..foundation.distribution import DistributionMixin
from ..foundation.numerics import (as_float, as_number, as_result, as_rng,
                        check_probabilities, check_size)
from .hg import distribution_directions, step_directions
from .packing import KIND_GK, PackedPhase, register_packer

__all__ = ["Gegenbauer"]

#: Largest ``|alpha L_1|`` accepted (exp of it must not overflow).
MAX_EXPONENT = 700.0
_SMALL = 1e-200
_NEGLIGIBLE = 1e-150
#: Below this ``|g|`` and ``|alpha L_1|`` the kernel departs from the uniform sphere by less
#: than 2^-60 relative (about ``(2 alpha + 1) g``), so the uniform forms are exact in double
#: precision; the general forms would divide subnormal quantities there and lose every digit.
_UNIFORM_BELOW = 2.0 ** -60
#: Below this ``|g|`` the closed-form mean cosine cancels; quadrature is used instead.
_G1_CLOSED_MIN = 0.05


def _expm1_power(z, e_big, e_exp, other, power):
    """``(1 + z E)^power - 1`` to full relative precision.

    ``S = 1 + z E`` is formed as ``e^x + (1 - z)(-E)`` (a sum of non-negative terms, with
    ``other = 1 - z`` carried with its own precision) where ``z E < -1/2``. The result is
    ``expm1(power ln S)`` (through log1p) unless both ``|ln S| > 1`` and ``|power ln S| > 1``:
    then ``S^power - 1``, whose error (an ulp plus ``|power|`` times S's) is below the
    ``|power ln S|`` ulps that exp of the rounded exponent would lose.
    """
    ze = z * e_big
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        s = np.where(ze >= -0.5, 1.0 + ze, e_exp + other * (-e_big))
        log_s = np.where(ze >= -0.5, np.log1p(ze), np.log(s))
        # a subnormal z E would lose digits: there log1p(z E) = z E, so power z E = z (E power)
        expo = np.where(np.abs(ze) < _SMALL, z * (e_big * power), power * log_s)
        use_power = (np.abs(log_s) > 1.0) & (np.abs(expo) > 1.0)
        return np.where(use_power, np.power(s, power) - 1.0, np.expm1(expo))


class Gegenbauer(DistributionMixin):
    r"""The Gegenbauer kernel phase function with shape parameters ``alpha`` and ``g``.

    Parameters
    ----------
    alpha : float
        > -1/2; 1/2 gives HG with mean cosine ``g``.
    g : float
        In (-1, 1), a shape parameter (not the mean cosine); 0 gives the uniform sphere.

    Raises
    ------
    ParameterError
        Outside those ranges, or where ``|alpha L_1| > 700`` (module docstring).

    Examples
    --------
    >>> gk = Gegenbauer(0.5, 0.8)          # HG with g = 0.8
    >>> round(gk.mean_cosine, 12)
    0.8
    >>> gk = Gegenbauer(1.0, 0.9)
    >>> float(gk.cdf(gk.ppf(0.25)))   # doctest: +ELLIPSIS
    0.25...
    """

    def __init__(self, alpha: float, g: float):
        a = as_number(alpha, "alpha", "> -1/2")
        gg = as_number(g, "g", "in (-1, 1)")
        if not a > -0.5 or not math.isfinite(a):
            raise ParameterError(f"alpha must be a finite number > -1/2 (the kernel is not "
                                 f"normalisable otherwise), got {alpha!r}")
        if not -1.0 < gg < 1.0:
            raise ParameterError(f"g must lie in (-1, 1) (the kernel's shape parameter), "
                                 f"got {g!r}")
        self.alpha, self.g = a, gg
        self._l1 = 2.0 * (math.log1p(gg) - math.log1p(-gg))  # 4 atanh(g)
        if abs(a * self._l1) > MAX_EXPONENT:
            raise ParameterError(
                f"Gegenbauer(alpha={alpha!r}, g={g!r}): |alpha * 4 atanh(g)| = "
                f"{abs(a * self._l1):.4g} exceeds {MAX_EXPONENT:g} (the normalisation "
                f"overflows); choose g further from +-1 or a smaller |alpha|"
            )
        x = a * self._l1
        # Where alpha L_1 is negligible (below 1e-150) the alpha = 0 forms are exact to that
        # relative order, and E_1 itself could underflow to 0.
        self._a0 = abs(x) < _NEGLIGIBLE
        self._e1 = math.expm1(-x)  # E_1
        self._e2 = math.expm1(x)   # E_2
        self._x1 = math.exp(-x)    # 1 + E_1
        self._x2 = math.exp(x)     # 1 + E_2
        self._n = (a / -self._e1) if not self._a0 else (1.0 / self._l1 if gg != 0.0 else 0.0)
        self._uniform = abs(gg) < _UNIFORM_BELOW and abs(x) < _UNIFORM_BELOW

    @property
    def parameters(self) -> dict:
        """The family's parameters, name to value."""
        return {"alpha": self.alpha, "g": self.g}

    def __repr__(self) -> str:
        return f"Gegenbauer(alpha={self.alpha!r}, g={self.g!r})"

    def __eq__(self, other):
        if not isinstance(other, Gegenbauer):
            return NotImplemented
        return (self.alpha, self.g) == (other.alpha, other.g)

    __hash__ = None

    # -- closed forms ---------------------------------------------------------------------
    def _distance(self, t, c):
        g = self.g
        if g >= 0:
            return np.hypot(1.0 - g, (2.0 * math.sqrt(g)) * t)
        return np.hypot(1.0 + g, (2.0 * math.sqrt(-g)) * c)

    def _log_ratio(self, t, c):
        """``(L, B)``: ``L = 2 ln(D / (1 - g))`` and ``B = e^L = D^2 / (1 - g)^2`` at half-angle
        sine ``t`` and cosine ``c``."""
        g = self.g
        x = (4.0 * g) * (t / (1.0 - g)) ** 2
        if g >= 0:
            return np.log1p(x), 1.0 + x
        with np.errstate(divide="ignore"):
            ratio = self._distance(t, c) / (1.0 - g)
            far = x <= -0.5
            return (np.where(far, 2.0 * np.log(ratio), np.log1p(x)),
                    np.where(far, ratio * ratio, 1.0 + x))

    def _cdf_half(self, t, c):
        a = self.alpha
        lr, base = self._log_ratio(t, c)
        if self._a0:
            return lr / self._l1
        # expm1(-alpha L); where |alpha L| > 1, B^(-alpha) - 1 (a power of an accurate base
        # is accurate to an ulp, where exp of the rounded product alpha L would not be)
        with np.errstate(divide="ignore", over="ignore"):
            big = (np.abs(a * lr) > 1.0) & (np.abs(lr) > 1.0)
            num = np.where(big, np.power(base, -a) - 1.0, np.expm1(-a * lr))
        return num / self._e1

    def pdf(self, theta):
        """Density per steradian at polar angle(s) ``theta`` (radians); 0 outside [0, pi].

        ``g N exp(-alpha L) / (pi D^2)`` (module docstring).
        """
        theta, dtype = as_float(theta, "theta")
        th = np.clip(theta, 0.0, np.pi)
        if self._uniform:
            out = np.full(theta.shape, 1.0 / (4.0 * math.pi))
        else:
            with np.errstate(invalid="ignore"):
                half = 0.5 * th
                t, c = np.sin(half), np.cos(half)
                d = self._distance(t, c)
                _, base = self._log_ratio(t, c)
                out = (self.g * self._n / math.pi) * np.power(base, -self.alpha) / (d * d)
        out = np.where((theta >= 0) & (theta <= np.pi), out, 0.0)
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def cdf(self, theta):
        """Fraction within ``theta`` (radians) of the forward direction (module docstring)."""
        theta, dtype = as_float(theta, "theta")
        th = np.clip(theta, 0.0, np.pi)
        with np.errstate(invalid="ignore"):
            half = 0.5 * th
            t, c = np.sin(half), np.cos(half)
            out = t * t if self._uniform else self._cdf_half(t, c)
        out = np.where(theta >= np.pi, 1.0, np.clip(out, 0.0, 1.0))
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def _half_angle(self, q):
        """``(t, c)``: sine and cosine of half the angle whose cdf is ``q`` (unnormalised:
        ``t^2 + c^2 = 1`` up to rounding)."""
        g, a = self.g, self.alpha
        r = 1.0 - q
        if self._uniform:
            return np.sqrt(q), np.sqrt(r)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            if self._a0:
                em_l, em_m = np.expm1(q * self._l1), np.expm1(-(r * self._l1))
            else:
                em_l = _expm1_power(q, self._e1, self._x1, r, -1.0 / a)   # e^L - 1
                em_m = _expm1_power(r, self._e2, self._x2, q, -1.0 / a)   # e^(-M) - 1
            # t = (1 - g) sqrt(em_l / 4g): the quotient before the root keeps t^2 out of the
            # subnormal range for the tiniest q
            t = (1.0 - g) * np.sqrt(np.maximum(em_l / (4.0 * g), 0.0))
            c = (1.0 + g) * np.sqrt(np.maximum(-em_m / (4.0 * g), 0.0))
        return t, c

    def ppf(self, q):
        """Polar angle (radians) whose cumulative is ``q``: ``2 atan2(t, c)`` in closed form.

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
        t, c = self._half_angle(q)
        theta = 2.0 * np.arctan2(t, c)
        return as_result(np.where(np.isnan(q), np.nan, theta), dtype)

    def _scatter_step(self, q):
        """``(1 - cos theta, sin theta)`` at probabilities ``q``, to full relative precision."""
        t, c = self._half_angle(q)
        with np.errstate(invalid="ignore", divide="ignore"):
            h2 = t * t + c * c
            omc = 2.0 * (t * t) / h2
            sn = 2.0 * (t * c) / h2
        return np.minimum(omc, 2.0), np.minimum(sn, 1.0)

    # -- moments --------------------------------------------------------------------------
    def _mean_cosine_closed(self) -> float:
        """``g_1`` from the closed form (module docstring); cancels as ``g -> 0``."""
        a, g, l1 = self.alpha, self.g, self._l1

        def f(k):
            return -math.expm1(-k * l1) / k if abs(k * l1) >= _NEGLIGIBLE else l1

        integral = (1.0 + g) ** 2 * math.exp(-a * l1) * f(1.0 - a) / f(a)
        return ((1.0 + g * g) - integral) / (2.0 * g)

    @property
    def mean_cosine(self) -> float:
        """``<cos theta>``: the closed form for ``|g| >= 0.05``, else quadrature."""
        if self.g == 0.0:
            return 0.0
        if abs(self.g) >= _G1_CLOSED_MIN:
            return float(self._mean_cosine_closed())
        from .moments import quadrature_one_minus_moments

        return float(1.0 - quadrature_one_minus_moments(self)[0])

    # -- sampling -------------------------------------------------------------------------
    def sample(self, size=None, *, rng=None):
        """Polar angles (radians) by the closed-form inverse.

        Parameters
        ----------
        size : int or tuple of int, optional
        rng : None, int or numpy.random.Generator

        Returns
        -------
        ndarray of float64 in [0, pi]
        """
        q = as_rng(rng).random(check_size(size, bytes_per_item=40))
        return self.ppf(q)

    def sample_directions(self, incident, size=None, *, rng=None, dtype=None, out=None):
        """Unit scattered directions about ``incident`` from the closed-form inverse.

        Two uniforms per sample (angle, azimuth); the polar step gives ``1 - cos theta`` and
        ``sin theta`` from the half angle's sine and cosine (module docstring); see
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
        """The compiled core's form: ``real = [alpha, g, L_1, E_1, E_2, e^(-alpha L_1),
        e^(alpha L_1)]`` (alpha as 0 where ``alpha L_1`` is negligible, as in :meth:`ppf`)."""
        a = 0.0 if self._a0 else self.alpha
        # g as 0 where the kernel is uniform to double precision: the core's uniform branch
        g = 0.0 if self._uniform else self.g
        real = np.array([a, g, self._l1, self._e1, self._e2, self._x1, self._x2])
        return PackedPhase(KIND_GK, real, np.zeros(0, np.int64))

    def _directions_numpy(self, n, batch, gen):
        return step_directions(self._scatter_step, n, batch, gen)

register_packer(Gegenbauer, lambda d: d.packed())
