r"""Henyey-Greenstein phase functions, exact to a few ulps for every g in [-1, 1].

The Henyey-Greenstein (HG) phase function per steradian, with ``mu = cos(theta)``::

    p_g(theta) = (1 / 4 pi) (1 - g^2) / (1 + g^2 - 2 g mu)^(3/2),      -1 <= g <= 1.

g is the mean cosine; g = 0 is isotropic, g = +1 and g = -1 are the forward and backward
deltas. This module evaluates its density, its cumulative from the forward direction and
the inverse of that cumulative without a single subtraction of nearly equal numbers, so the
results are accurate to a few units in the last place (ulps) everywhere, where the textbook
formulas lose all digits (and renderers therefore clamp g to 0.99 or 0.999).

The exact forms
---------------
Write everything with the half angle: ``t = sin(theta/2)``, ``c = cos(theta/2)``, so that
``1 - mu = 2 t^2`` and ``1 + mu = 2 c^2`` carry full relative precision, and let ``r = 1 - q``.

*Distance term.* ``D^2 = 1 + g^2 - 2 g mu`` is rewritten as a sum of non-negative terms::

    D = hypot(1 - g, 2 sqrt(g) t)        for g >= 0,
    D = hypot(1 + g, 2 sqrt(-g) c)       for g <  0.

*Cumulative* (fraction within ``theta`` of the forward direction). The textbook result
``P = (1 + g)/(2 g) (1 - (1 - g)/D)`` cancels catastrophically as ``g -> 0`` (``0/0``) and
for small angles (``1 - (1 - g)/D -> 0``). Multiplying by ``(D + 1 - g)/(D + 1 - g)`` and
using ``D^2 - (1 - g)^2 = 4 g t^2`` removes the ``g`` in the denominator and the
difference::

    P(theta) = 2 (1 + g) (t / D) (t / (D + 1 - g)),

a product and quotient of positive, accurate factors; at ``g = 0`` it is ``t^2 =
(1 - mu)/2``. Forming ``t/D`` before multiplying keeps it free of underflow at tiny angles.

*Density.* ``p = (1 - g)(1 + g) / (4 pi D^3)``; ``1 - g^2`` is never formed as a difference
of squares.

*Inverse.* The inversion formula (Witt 1977) with ``xi = 1 - q``,
``mu = (1 + g^2 - ((1 - g^2)/(1 - g + 2 g xi))^2) / (2 g)``, cancels as ``g -> 0``, as
``|g| -> 1`` and at both ends of ``q``. Factoring its numerator exactly (with
``B = 1 + g - 2 g q``) gives the half-angle sine and cosine as products::

    t^2 = sin^2(theta/2) = (1 - g)^2 q (1 + g - g q) / B^2,
    c^2 = cos^2(theta/2) = (1 + g)^2 r (1 - g q)     / B^2,

so ``theta = 2 atan2((1 - g) sqrt(q A), (1 + g) sqrt(r A'))`` with ``A = 1 + g - g q``,
``A' = 1 - g q``; ``B`` cancels. Every factor is computed as a sum of non-negative terms::

    g >= 0:  A = 1 + g r,            A' = (1 - g) + g r,     B = (1 - g) + 2 g r
    g <  0:  A = (1 + g) + |g| q,    A' = 1 + |g| q,         B = (1 + g) + 2 |g| q

``r = 1 - q`` is exact for ``q >= 1/2`` and within half an ulp otherwise. ``atan2`` of two
non-negative numbers is well conditioned everywhere (``acos`` near 1 and ``asin`` near 1
are not) and lies in ``[0, pi/2]``, so ``theta`` lies in ``[0, pi]`` and its cosine in
``[-1, 1]``: never NaN, never outside the sphere. ``sqrt(q A)`` is taken as
``sqrt(q) sqrt(A)`` where ``q A`` would be subnormal so that no precision is lost there.
``1 - mu = 2 (y/B)^2`` with ``y = (1 - g) sqrt(q A)`` likewise keeps full relative
precision for the direction builder (:mod:`phasedb.foundation.geometry`).

Edges and conventions
---------------------
``ppf(0) = 0`` and ``ppf(1) = pi`` for ``|g| < 1``; the forward delta (``g = 1``) has
``ppf(q) = 0`` for every ``q`` and ``cdf(theta) = 1`` for ``theta >= 0``; the backward
delta (``g = -1``) has ``ppf(q) = pi`` for ``q > 0`` and ``cdf(theta) = 1`` only for
``theta >= pi`` (the double nearest pi stands for pi there). Angles below 0 have cdf 0,
beyond pi cdf 1; NaN gives NaN. float32 (and float16) input is computed in float64 and
rounded once, so it is accurate to its own last place; other input is float64.
"""

from __future__ import annotations

import math
import numpy as np

from ..foundation.errors import ParameterError, ParameterTypeError
from ..foundation.distribution import DistributionMixin
from ..foundation.numerics import as_float, as_result, as_rng, check_probabilities, check_size
from ..foundation.geometry import (assemble_directions, batch_shape, direction_output,
                        store_directions, unit_vectors)
from .compiled import COMPILED_MIN_SAMPLES, compiled_core, compiled_directions
from .packing import pack_hg, pack_two_term_hg, register_packer

__all__ = ["HenyeyGreenstein", "cdf_half_angle", "TwoTermHG", "check_g", "distribution_directions",
           "step_directions"]

_FOUR_PI = 4.0 * math.pi
_TWO_PI = 2.0 * math.pi
# Where q * A is below the smallest normal double it loses precision (it is subnormal);
# there sqrt(q) sqrt(A) is used instead.
_TINY = float(np.finfo(np.float64).tiny)


def check_g(g, name: str = "g") -> float:
    """A mean cosine in [-1, 1] as a float, or the one-line error naming ``name``."""
    return _check_g(g, name)


def _check_g(g, name: str = "g") -> float:
    if g is None or isinstance(g, (bool, np.bool_, str, bytes)):  # float(True) would be g = 1
        raise ParameterTypeError(f"{name} must be a number in [-1, 1], got {g!r}")
    try:
        value = float(g)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number in [-1, 1], got {g!r}") from None
    if not (-1.0 <= value <= 1.0):  # also rejects NaN
        raise ParameterError(
            f"{name} must lie in [-1, 1] (the mean cosine; +1 and -1 are the forward and "
            f"backward deltas), got {g!r}"
        )
    return value


#: Elements per block in the elementwise kernels: blocks that stay in cache run about twice
#: as fast as whole-array numpy temporaries.
_BLOCK = 32768


def _blockwise(fn, q):
    """``fn`` (1-d float64 array -> same-shaped array) applied to ``q`` in cache-sized blocks."""
    flat = q.reshape(-1)
    if flat.size <= _BLOCK:
        return fn(flat).reshape(q.shape)
    out = np.empty_like(flat)
    for i in range(0, flat.size, _BLOCK):
        out[i : i + _BLOCK] = fn(flat[i : i + _BLOCK])
    return out.reshape(q.shape)


def distribution_directions(dist, packed, incident, size, rng, dtype, out):
    """``sample_directions`` of an analytic distribution: the compiled core (``packed``) for
    large calls, else ``dist._directions_numpy(n, batch, generator)``."""
    return _directions(dist, packed, incident, size, rng, dtype, out)


def step_directions(step, n, batch, gen):
    """Directions from a polar step: ``step(q) -> (1 - cos theta, sin theta)`` for 1-d
    probabilities, at uniforms drawn from ``gen`` (angle, then azimuth), about the unit
    incident directions ``n`` -- the numpy path of the families with two uniforms a sample."""
    q = gen.random(batch)
    phi = _TWO_PI * gen.random(batch)
    omc, sn = step(q.reshape(-1))
    return assemble_directions(n, batch, sn.reshape(q.shape), omc.reshape(q.shape), phi)


def _directions(dist, packed, incident, size, rng, dtype, out):
    """``sample_directions`` of an HG distribution: compiled core for large calls, else
    ``dist._directions_numpy(n, batch, generator)``."""
    n = unit_vectors(incident)
    batch = batch_shape(n, size)
    out, dtype = direction_output(out, batch, dtype)
    gen = as_rng(rng)
    core = compiled_core() if int(np.prod(batch)) >= COMPILED_MIN_SAMPLES else None
    if core is not None:
        return compiled_directions(core, packed, n, batch, gen, dtype, out)
    return store_directions(out, dist._directions_numpy(n, batch, gen), dtype)


def _distance(g: float, t, c):
    """``D = sqrt(1 + g^2 - 2 g cos theta)`` from the half-angle sine ``t`` and cosine ``c``."""
    if g >= 0:
        return np.hypot(1.0 - g, (2.0 * math.sqrt(g)) * t)
    return np.hypot(1.0 + g, (2.0 * math.sqrt(-g)) * c)


def cdf_half_angle(g: float, t, c):
    """HG's cumulative ``2 (1 + g) (t / D) (t / (D + 1 - g))`` from the half-angle sine ``t``
    and cosine ``c`` of angles in [0, pi], for ``|g| < 1`` (unchecked): the arithmetic of
    :meth:`HenyeyGreenstein.cdf`, for callers that evaluate many g at the same angles (a
    fit computes ``t`` and ``c`` once)."""
    d = _distance(g, t, c)
    return (2.0 * (1.0 + g)) * (t / d) * (t / (d + (1.0 - g)))


class HenyeyGreenstein(DistributionMixin):
    r"""The Henyey-Greenstein phase function with mean cosine ``g``, exact for every g.

    See the module docstring for the formulas and why they are accurate to a few ulps where
    the textbook ones are not.

    Parameters
    ----------
    g : float
        Mean cosine in [-1, 1]; the ends are the forward (+1) and backward (-1) deltas.

    Raises
    ------
    ParameterError
        If ``g`` is not a number in [-1, 1] (NaN included).

    Examples
    --------
    >>> hg = HenyeyGreenstein(0.9)
    >>> float(hg.cdf(hg.ppf(0.25)))
    0.25
    >>> float(HenyeyGreenstein(1 - 1e-9).ppf(0.5))   # the textbook formula gives 0.0
    1.73205075829446e-09
    >>> mu = hg.sample_cos(200_000, rng=1)   # the mean cosine is g
    >>> bool(abs(mu.mean() - 0.9) < 5 * mu.std() / np.sqrt(mu.size))
    True
    """

    def __init__(self, g: float):
        self.g = _check_g(g)

    @property
    def mean_cosine(self) -> float:
        """The mean cosine ``<cos theta>``, which for HG is ``g``."""
        return self.g

    @property
    def parameters(self) -> dict:
        """The family's parameters, name to value."""
        return {"g": self.g}

    def one_minus_moments(self):
        """``1 - g_n`` for n = 1, 2, 3: HG's Legendre moments are ``g^n``, so these are
        ``(1 - g) (1, 1 + g, 1 + g + g^2)`` (no cancellation as g -> 1)."""
        g = self.g
        return (1.0 - g, (1.0 - g) * (1.0 + g), (1.0 - g) * (1.0 + g + g * g))

    def __repr__(self) -> str:
        return f"HenyeyGreenstein(g={self.g!r})"

    def __eq__(self, other):
        if not isinstance(other, HenyeyGreenstein):
            return NotImplemented
        return self.g == other.g

    __hash__ = None

    # -- density and cumulative ----------------------------------------------------------
    def _distance(self, t, c):
        return _distance(self.g, t, c)

    def pdf(self, theta):
        """Density per steradian at polar angle(s) ``theta`` (radians).

        ``(1 - g)(1 + g) / (4 pi D^3)``, zero outside ``[0, pi]``; integrates to 1 over the
        sphere. For ``g = +1`` (``-1``) it is 0 except ``inf`` at ``theta = 0`` (``pi``).

        Parameters
        ----------
        theta : array_like
            Angles in radians.

        Returns
        -------
        ndarray (float32 for float32 input), shape of ``theta``
        """
        theta, dtype = as_float(theta, "theta")
        g = self.g
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            half = 0.5 * theta
            d = self._distance(np.sin(half), np.cos(half))
            if abs(g) == 1.0:
                at = (theta >= np.pi) if g < 0 else (theta == 0)
                dens = np.where(at, np.inf, 0.0)
            else:
                dens = ((1.0 - g) * (1.0 + g) / _FOUR_PI) / (d * d * d)
        inside = (theta >= 0) & (theta <= np.pi)
        out = np.where(inside, dens, 0.0)
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def cdf(self, theta):
        """Fraction scattered within ``theta`` (radians) of the forward direction.

        ``P = 2 (1 + g) (t / D) (t / (D + 1 - g))`` with ``t = sin(theta/2)`` (module
        docstring); accurate to a few ulps for every ``g`` and every ``theta`` in [0, pi].

        Parameters
        ----------
        theta : array_like
            Angles in radians; below 0 gives 0, beyond pi gives 1, NaN gives NaN.

        Returns
        -------
        ndarray (float32 for float32 input), shape of ``theta``
        """
        theta, dtype = as_float(theta, "theta")
        g = self.g
        if g == 1.0:
            out = np.where(theta >= 0, 1.0, 0.0)
        elif g == -1.0:
            out = np.where(theta >= np.pi, 1.0, 0.0)
        else:
            th = np.clip(theta, 0.0, np.pi)
            with np.errstate(invalid="ignore"):
                half = 0.5 * th
                out = cdf_half_angle(g, np.sin(half), np.cos(half))
            out = np.where(theta > np.pi, 1.0, np.minimum(out, 1.0))
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    # -- inverse --------------------------------------------------------------------------
    def _factors(self, q):
        """``(r, A, A', B)`` of the module docstring, each a sum of non-negative terms.

        ``q`` must be a float64 array of at least one dimension (the arithmetic is in place).
        """
        g = self.g
        r = 1.0 - q
        if g >= 0:
            gr = np.multiply(r, g)
            a = gr + 1.0
            a2 = np.add(gr, 1.0 - g)
            b = np.multiply(gr, 2.0, out=gr)
            b += 1.0 - g
        else:
            gq = np.multiply(q, -g)
            a = gq + (1.0 + g)
            a2 = np.add(gq, 1.0)
            b = np.multiply(gq, 2.0, out=gq)
            b += 1.0 + g
        return r, a, a2, b

    def _half_angle(self, q):
        """``(y, x, B)`` with ``tan(theta/2) = y/x`` and ``y^2 + x^2 = B^2`` (exact forms)."""
        g = self.g
        r, a, a2, b = self._factors(q)
        y = np.multiply(q, a)
        small = y < _TINY  # q A subnormal: take the roots separately
        if np.any(small):
            y = np.where(small, np.sqrt(q) * np.sqrt(a), np.sqrt(y))
        else:
            np.sqrt(y, out=y)
        y *= 1.0 - g
        x = np.multiply(r, a2, out=a2)
        np.sqrt(x, out=x)
        x *= 1.0 + g
        return y, x, b

    def _theta(self, q):
        y, x, _ = self._half_angle(q)
        theta = np.arctan2(y, x, out=y)
        theta *= 2.0
        return theta

    def ppf(self, q):
        """Polar angle (radians) whose cumulative from the forward direction is ``q``.

        ``theta = 2 atan2((1 - g) sqrt(q A), (1 + g) sqrt((1 - q) A'))`` (module
        docstring); accurate to a few ulps for every ``g`` in [-1, 1] and ``q`` in [0, 1],
        always in ``[0, pi]``.

        Parameters
        ----------
        q : array_like
            Probabilities in [0, 1]; NaN gives NaN.

        Returns
        -------
        ndarray (float32 for float32 input), shape of ``q``

        Raises
        ------
        ParameterError
            If a probability lies outside [0, 1].
        """
        q, dtype = as_float(q, "q")
        check_probabilities(q)
        with np.errstate(invalid="ignore"):
            theta = _blockwise(self._theta, q)
        if self.g == -1.0:  # the backward delta: every q > 0 maps to pi
            theta = np.where(q > 0, np.pi, 0.0)
        return as_result(np.where(np.isnan(q), np.nan, theta), dtype)

    def ppf_one_minus_cos(self, q):
        """``1 - cos(ppf(q))`` in [0, 2], to full relative precision (no cancellation).

        ``1 - mu = 2 (y / B)^2`` with ``y = (1 - g) sqrt(q A)``; use it with
        :func:`phasedb.foundation.geometry.scatter_directions_one_minus_cos`.

        Parameters
        ----------
        q : array_like
            Probabilities in [0, 1].

        Returns
        -------
        ndarray, shape of ``q``
        """
        q, dtype = as_float(q, "q")
        check_probabilities(q)
        with np.errstate(invalid="ignore", divide="ignore"):
            y, _, b = self._half_angle(q.reshape(-1))
            s = np.minimum(y / b, 1.0).reshape(q.shape)
            v = 2.0 * s * s
        if self.g == -1.0:
            v = np.where(q > 0, 2.0, 0.0)
        elif self.g == 1.0:
            v = np.zeros_like(q)
        return as_result(np.where(np.isnan(q), np.nan, v), dtype)

    def _cos_unchecked(self, q):
        """``cos(ppf(q))`` without square roots or trigonometry.

        ``1 - mu = 2 (1-g)^2 q A / B^2`` and ``1 + mu = 2 (1+g)^2 r A' / B^2``; the first
        is used for ``mu >= 0``, the second for ``mu < 0``, so ``mu`` is within a few ulps
        of itself for ``|mu| >= 1/2`` and a few ulps of 1 in absolute terms near 0 (its
        conditioning there). Always in [-1, 1].
        """
        g = self.g
        r, a, a2, b = self._factors(q)
        with np.errstate(invalid="ignore", divide="ignore", under="ignore"):
            np.multiply(b, b, out=b)
            inv_b2 = np.reciprocal(b, out=b)
            v = np.multiply(q, a, out=a)
            v *= 2.0 * (1.0 - g) ** 2
            v *= inv_b2
            w = np.multiply(r, a2, out=a2)
            w *= 2.0 * (1.0 + g) ** 2
            w *= inv_b2
            mu = np.subtract(1.0, v, out=r)
            w -= 1.0
            np.copyto(mu, w, where=v > 1.0)
        if abs(g) == 1.0:
            mu = np.where(q > 0, g, 1.0) if g < 0 else np.ones_like(q)
        return mu

    def ppf_cos(self, q):
        """``cos(ppf(q))``: the scattering cosine for probability ``q`` (no trigonometry).

        Parameters
        ----------
        q : array_like
            Probabilities in [0, 1].

        Returns
        -------
        ndarray in [-1, 1], shape of ``q``
        """
        q, dtype = as_float(q, "q")
        check_probabilities(q)
        mu = _blockwise(self._cos_unchecked, q)
        return as_result(np.where(np.isnan(q), np.nan, mu), dtype)

    # -- sampling ------------------------------------------------------------------------
    def sample(self, size=None, *, rng=None):
        """Polar angles (radians) by inversion: ``ppf(xi)``, ``xi ~ U[0, 1)``.

        Parameters
        ----------
        size : int or tuple of int, optional
            Output shape; None gives a 0-d array.
        rng : None, int or numpy.random.Generator
            Passed to ``numpy.random.default_rng``.

        Returns
        -------
        ndarray of float64 in [0, pi]
        """
        q = np.asarray(as_rng(rng).random(check_size(size, bytes_per_item=16)), dtype=np.float64)
        with np.errstate(invalid="ignore"):
            theta = _blockwise(self._theta, q)
        if self.g == -1.0:
            theta = np.where(q > 0, np.pi, 0.0)
        return theta if theta.ndim else theta[()]

    def sample_cos(self, size=None, *, rng=None):
        """Scattering cosines ``cos(ppf(xi))``, computed without trigonometry or roots.

        Parameters
        ----------
        size : int or tuple of int, optional
        rng : None, int or numpy.random.Generator

        Returns
        -------
        ndarray of float64 in [-1, 1]
        """
        q = np.asarray(as_rng(rng).random(check_size(size, bytes_per_item=16)), dtype=np.float64)
        mu = _blockwise(self._cos_unchecked, q)
        return mu if mu.ndim else mu[()]

    def sample_directions(self, incident, size=None, *, rng=None, dtype=None, out=None):
        """Unit scattered directions about ``incident``, exact for sharply peaked lobes.

        The polar step gives ``1 - cos theta = 2 t^2`` and ``sin theta = 2 t c`` from the
        half-angle forms (both to full relative precision, within 6 and 7 ulps of the exact
        values), the azimuth is ``2 pi xi2``, and the vector is assembled as
        ``n + sin(theta) u - (1 - cos theta) n`` (:mod:`phasedb.foundation.geometry`).

        Calls of at least :data:`~phasedb.phase.compiled.COMPILED_MIN_SAMPLES` directions
        run the compiled core (:mod:`phasedb.phase.kernels`) in one multi-threaded pass,
        with uniforms from its own counter-based stream keyed by one draw from ``rng``: the
        same seed gives the same directions whatever the number of threads, but not the
        same as a smaller (numpy) call. Its polar step is the numpy arithmetic bit for bit;
        its azimuth's cosine and sine come from fdlibm's polynomials (within 1 ulp).

        Parameters
        ----------
        incident : array_like, shape (..., 3)
            Direction(s) of propagation before scattering.
        size : int or tuple of int, optional
            Batch shape of the result; broadcast with ``incident.shape[:-1]``. None gives
            one direction per incident direction.
        rng : None, int or numpy.random.Generator
        dtype : {None, numpy.float64, numpy.float32}, optional
            None: ``out``'s dtype, else float64. float32's precision:
            :data:`phasedb.phase.kernels.FLOAT32_DIRECTION_ERROR`.
        out : ndarray, shape (batch) + (3,), optional
            A buffer reused from call to call, written and returned
            (:func:`phasedb.foundation.geometry.direction_output` says what it must be).

        Returns
        -------
        ndarray, shape (batch) + (3,)
        """
        return _directions(self, pack_hg(self.g), incident, size, rng, dtype, out)

    def _directions_numpy(self, n, batch, gen):
        q = gen.random(batch)
        phi = _TWO_PI * gen.random(batch)
        omc, sin_theta = self._scatter_step(q.reshape(-1))
        return assemble_directions(n, batch, sin_theta.reshape(q.shape), omc.reshape(q.shape),
                                   phi)

    def _scatter_step(self, q):
        """``(1 - cos theta, sin theta)`` at probabilities ``q`` (1-d float64), no trigonometry.

        From the half-angle forms, ``1 - cos = 2 t^2 = 2 (1 - g)^2 q A / B^2`` and ``sin =
        2 t c = 2 (1 - g)(1 + g) sqrt(q A (1 - q) A') / B^2``: one root and one division,
        products of accurate factors (the arithmetic of :mod:`phasedb.phase.kernels`,
        operation for operation). ``B = 0`` only at the deltas' own ends (theta = 0).
        """
        g = self.g
        r, a, a2, b = self._factors(q)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            inv = 1.0 / (b * b)
            omc = (((2.0 * (1.0 - g) * (1.0 - g)) * inv) * q) * a
            ra = r * a2
            p = (q * a) * ra
            root = np.sqrt(p)
            small = p < _TINY  # subnormal product: take the roots apart
            if np.any(small):
                root = np.where(small, np.sqrt(q) * np.sqrt(a * ra), root)
            sn = ((2.0 * (1.0 - g) * (1.0 + g)) * inv) * root
        ok = b > 0
        omc = np.where(ok, np.minimum(omc, 2.0), 0.0)
        sn = np.where(ok, np.minimum(sn, 1.0), 0.0)
        if g == -1.0:  # the backward delta: exactly reversed for every q > 0
            omc = np.where(q > 0, 2.0, 0.0)
        return omc, sn


#: Half-width, in doubles, of the bracket the bisection finishes in after Newton's method.
_NEWTON_ULPS = 64


class TwoTermHG(DistributionMixin):
    r"""Two-term Henyey-Greenstein mixture ``u p_g1 + (1 - u) p_g2``.

    Used for profiles with a forward and a backward lobe (typically ``g1 > 0 > g2``).

    Parameters
    ----------
    g1, g2 : float
        Mean cosines of the two lobes, each in [-1, 1].
    weight : float
        Weight ``u`` of the first lobe, in [0, 1].

    Notes
    -----
    ``pdf`` and ``cdf`` are the weighted sums of the components' exact forms. ``ppf`` has
    no closed form: it returns the smallest double ``theta`` with ``cdf(theta) >= q``
    between the components' quantiles (the mixture's quantile lies between them), exact to
    the cdf's own few ulps. Safeguarded Newton steps (the bracket's midpoint when a step
    leaves it) bring the angle within rounding of the quantile; the bisection on the bit
    patterns of the angles then finishes in 128 doubles around it (8 evaluations instead
    of 64), or in the whole bracket where those do not hold the boundary. Where the cdf's
    rounding makes it non-monotone over a few ulps, several doubles satisfy the guarantee
    (cdf reaches ``q``, the double below does not); Newton's answer and a bisection over
    the whole bracket may then pick different ones, a few ulps apart. ``sample`` picks the first component with
    probability ``u`` and draws from it by its own exact inverse (docs/method.md section 3),
    which is much faster than the mixture's numerical inverse.

    Examples
    --------
    >>> tt = TwoTermHG(0.9, -0.5, 0.8)
    >>> round(tt.mean_cosine, 12)
    0.62
    >>> float(tt.cdf(tt.ppf(0.3)))  # doctest: +ELLIPSIS
    0.3...
    """

    def __init__(self, g1: float, g2: float, weight: float):
        self.g1 = _check_g(g1, "g1")
        self.g2 = _check_g(g2, "g2")
        if weight is None or isinstance(weight, (bool, np.bool_, str, bytes)):
            raise ParameterTypeError(f"weight must be a number in [0, 1], got {weight!r}")
        try:
            u = float(weight)
        except (TypeError, ValueError):
            raise ParameterError(f"weight must be a number in [0, 1], got {weight!r}") from None
        if not (0.0 <= u <= 1.0):
            raise ParameterError(
                f"weight (of the first lobe) must lie in [0, 1], got {weight!r}"
            )
        self.weight = u
        self._c1 = HenyeyGreenstein(self.g1)
        self._c2 = HenyeyGreenstein(self.g2)

    @property
    def components(self):
        """The two lobes as :class:`HenyeyGreenstein` objects."""
        return self._c1, self._c2

    @property
    def mean_cosine(self) -> float:
        """``u g1 + (1 - u) g2``."""
        return self.weight * self.g1 + (1.0 - self.weight) * self.g2

    @property
    def parameters(self) -> dict:
        """The family's parameters, name to value."""
        return {"g1": self.g1, "g2": self.g2, "weight": self.weight}

    def one_minus_moments(self):
        """``1 - g_n`` for n = 1, 2, 3: the lobes' (:meth:`HenyeyGreenstein.one_minus_moments`)
        weighted by ``u`` and ``1 - u``."""
        u = self.weight
        a = np.asarray(self._c1.one_minus_moments())
        b = np.asarray(self._c2.one_minus_moments())
        return tuple(float(v) for v in u * a + (1.0 - u) * b)

    def __repr__(self) -> str:
        return f"TwoTermHG(g1={self.g1!r}, g2={self.g2!r}, weight={self.weight!r})"

    def _single(self):
        """The one component that carries all the weight, or None."""
        if self.weight == 1.0 or self.g1 == self.g2:
            return self._c1
        if self.weight == 0.0:
            return self._c2
        return None

    def pdf(self, theta):
        """Density per steradian, ``u p1 + (1 - u) p2``; shape and dtype as ``theta``."""
        theta, dtype = as_float(theta, "theta")
        u = self.weight
        with np.errstate(invalid="ignore"):
            out = u * self._c1.pdf(theta) + (1.0 - u) * self._c2.pdf(theta)
        return as_result(out, dtype)

    def cdf(self, theta):
        """Fraction within ``theta`` (radians) of the forward direction, ``u P1 + (1-u) P2``."""
        theta, dtype = as_float(theta, "theta")
        u = self.weight
        out = u * self._c1.cdf(theta) + (1.0 - u) * self._c2.cdf(theta)
        # u * 1 + (1 - u) * 1 can round below 1: the whole sphere holds exactly 1.
        return as_result(np.where(theta >= np.pi, 1.0, np.minimum(out, 1.0)), dtype)

    def ppf(self, q):
        """Smallest angle (radians) whose cdf reaches ``q``: safeguarded Newton, see Notes.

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
        single = self._single()
        if single is not None:
            return as_result(single.ppf(q), dtype)
        shape = q.shape
        q = q.reshape(-1)
        finite = ~np.isnan(q)
        qq = np.where(finite, q, 0.0)
        lo_i, hi_i = self._bracket(qq)
        theta_i = self._newton(qq, lo_i, hi_i)
        theta = np.where(finite, theta_i.view(np.float64), np.nan).reshape(shape)
        return as_result(theta, dtype)

    def _bracket(self, q):
        """Bit patterns ``(lo, hi)`` of the lobes' quantiles around the mixture's; ``hi = lo``
        where ``cdf(lo)`` already reaches ``q``. Non-negative doubles are ordered like their
        bit patterns, so the search runs on integers."""
        t1, t2 = self._c1.ppf(q), self._c2.ppf(q)
        lo = np.ascontiguousarray(np.minimum(t1, t2))
        hi = np.ascontiguousarray(np.maximum(t1, t2))
        lo_i = lo.view(np.int64).copy()
        hi_i = hi.view(np.int64).copy()
        hi_i = np.where(self.cdf(lo) >= q, lo_i, hi_i)
        return lo_i, hi_i

    def _bisect(self, q, lo_i, hi_i):
        """The bisection on bit patterns (at most 64 cdf evaluations): the smallest double in
        ``(lo, hi]`` whose cdf reaches ``q`` (``hi`` when ``hi = lo``)."""
        lo_i, hi_i = lo_i.copy(), hi_i.copy()
        for _ in range(64):
            gap = hi_i - lo_i
            active = gap > 1
            if not np.any(active):
                break
            mid_i = lo_i + gap // 2
            ok = self.cdf(mid_i.view(np.float64)) >= q
            hi_i = np.where(active & ok, mid_i, hi_i)
            lo_i = np.where(active & ~ok, mid_i, lo_i)
        return hi_i

    def _newton(self, q, lo_i, hi_i):
        """The bisection's kind of answer, found by Newton's method on ``cdf(theta) = q``.

        From the regula-falsi point of the lobes' bracket, Newton steps (density
        ``2 pi sin(theta) pdf(theta)``) that leave the current bracket are replaced by its
        midpoint; once the steps stop shrinking the angle is within rounding of the
        quantile, and the bisection on bit patterns (:meth:`_bisect`) runs in a bracket of
        :data:`_NEWTON_ULPS` doubles either side of it (checked to hold the boundary, else
        the lobes' whole bracket), so the result has the bisection's guarantee -- a double
        whose cdf reaches ``q`` while the double below it does not -- in about 20
        evaluations of the cdf instead of 64.
        """
        out = hi_i.copy()
        todo = np.flatnonzero(hi_i > lo_i)
        if todo.size == 0:
            return out
        qq, lo_t, hi_t = q[todo], lo_i[todo], hi_i[todo]
        a, b = lo_t.view(np.float64).copy(), hi_t.view(np.float64).copy()
        fa, fb = self.cdf(a), self.cdf(b)
        with np.errstate(all="ignore"):
            x = np.where(fb > fa, a + (qq - fa) / (fb - fa) * (b - a), a)
            x = np.clip(x, a, b)
            act = np.arange(todo.size)
            for _ in range(8):
                xa, qa = x[act], qq[act]
                f = self.cdf(xa) - qa
                b[act] = np.where(f >= 0, xa, b[act])
                a[act] = np.where(f < 0, xa, a[act])
                xn = xa - f / ((2.0 * np.pi) * np.sin(xa) * self.pdf(xa))
                ok = (xn >= a[act]) & (xn <= b[act])
                xn = np.where(ok, xn, 0.5 * (a[act] + b[act]))
                x[act] = xn
                act = act[np.abs(xn - xa) > _NEWTON_ULPS * np.spacing(xa)]
                if act.size == 0:
                    break
        x_i = np.clip(x.view(np.int64), lo_t, hi_t)
        lo_n = np.maximum(x_i - _NEWTON_ULPS, lo_t)
        hi_n = np.minimum(x_i + _NEWTON_ULPS, hi_t)
        # the narrow bracket must hold the boundary: cdf(lo) < q (or lo is the lobes' lo)
        # and cdf(hi) >= q (or hi is the lobes' hi); else fall back to the whole bracket
        bad_lo = (lo_n > lo_t) & (self.cdf(lo_n.view(np.float64)) >= qq)
        bad_hi = (hi_n < hi_t) & (self.cdf(hi_n.view(np.float64)) < qq)
        lo_n = np.where(bad_lo | bad_hi, lo_t, lo_n)
        hi_n = np.where(bad_lo | bad_hi, hi_t, hi_n)
        out[todo] = self._bisect(qq, lo_n, hi_n)
        return out

    def sample(self, size=None, *, rng=None):
        """Polar angles (radians): component 1 with probability ``u``, else component 2.

        Parameters
        ----------
        size : int or tuple of int, optional
        rng : None, int or numpy.random.Generator

        Returns
        -------
        ndarray of float64 in [0, pi]
        """
        gen = as_rng(rng)
        pick = gen.random(check_size(size, bytes_per_item=40)) < self.weight
        a = self._c1.sample(size, rng=gen)
        b = self._c2.sample(size, rng=gen)
        return np.where(pick, a, b)[()]

    def sample_cos(self, size=None, *, rng=None):
        """Scattering cosines, component 1 with probability ``u``; in [-1, 1]."""
        gen = as_rng(rng)
        pick = gen.random(check_size(size, bytes_per_item=40)) < self.weight
        a = self._c1.sample_cos(size, rng=gen)
        b = self._c2.sample_cos(size, rng=gen)
        return np.where(pick, a, b)[()]

    def sample_directions(self, incident, size=None, *, rng=None, dtype=None, out=None):
        """Unit scattered directions about ``incident``: one lobe per sample, inverted exactly.

        Each sample draws three uniforms, in order: the angle's, the azimuth's and the
        lobe's (lobe 1 if it is below ``weight``); the chosen lobe's exact inverse gives
        ``1 - cos theta`` and ``sin theta`` (see :meth:`HenyeyGreenstein.sample_directions`,
        also for the compiled path of large calls and ``dtype``).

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
        return _directions(self, pack_two_term_hg(self.g1, self.g2, self.weight), incident,
                           size, rng, dtype, out)

    def _directions_numpy(self, n, batch, gen):
        q = gen.random(batch).reshape(-1)
        phi = _TWO_PI * gen.random(batch)
        first = gen.random(batch).reshape(-1) < self.weight
        omc, sin_theta = np.empty_like(q), np.empty_like(q)
        for lobe, pick in ((self._c1, first), (self._c2, ~first)):
            if pick.any():
                omc[pick], sin_theta[pick] = lobe._scatter_step(q[pick])
        return assemble_directions(n, batch, sin_theta.reshape(phi.shape),
                                   omc.reshape(phi.shape), phi)


register_packer(HenyeyGreenstein, lambda d: pack_hg(d.g))
register_packer(TwoTermHG, lambda d: pack_two_term_hg(d.g1, d.g2, d.weight))
