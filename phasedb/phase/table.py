"""LookupTable: inverse-CDF tables that sample a scattering profile (docs/method.md section 5).

A table stores the scattering angle as a function of the cumulative fraction ``q`` at
breakpoints ``q_j``: the uniform grid ``j / T`` and, for a profile, every measured (or
interpolated) cumulative ``C_i`` that the grid does not already hold (see "Breakpoints"
below). Four methods
are registered in :data:`TABLE_METHODS`; each fixes the *model* of the cumulative between a
profile's measured points (the continuous distribution the table approximates) and the way
the table reads between its entries:

``"published"`` (the baseline of Baranoski, Krishnaswamy and Kimmel)
    Model: the cumulative linear in theta between measured points (``"linear-theta"``).
    ``T`` entries (default 1000), ``k = 0 .. T-1``; entry ``k`` is the angle at which the model
    reaches ``k / T`` (entry 0 is 0, entry ``T-1`` the angle of ``(T-1) / T``; the angle of
    ``q = 1`` is *not* stored). A sample is ``entry[floor(xi T)]``: a discrete distribution
    of ``T`` equally likely angles, quantised in angle and never beyond entry ``T-1``.
``"linear"``
    Same model; nodes ``theta_j = ppf(q_j)`` at the breakpoints (``T + 1`` of the grid
    ``j / T`` and the cumulatives ``C_i`` off it), read by linear interpolation in theta
    between nodes: a continuous inverse. The model's own inverse is piecewise linear with
    breaks at the measured cumulatives ``C_i``, so the table *is* the model for every ``T``
    and its bias at the measurement bins is zero to rounding (measured or interpolated).
``"linear-mu"``
    Model: the cumulative linear in ``mu = cos theta`` between measured points (constant
    radiance per steradian within each bin; finite density at the forward direction). Nodes
    are stored as ``1 - cos theta`` and read linearly in it; a sample costs an ``arcsin`` and a
    ``sqrt`` more than ``"linear"``.
``"pchip"``
    Model: a monotone cubic (``scipy.interpolate.PchipInterpolator``) of the cumulative as a
    function of ``1 - cos theta`` through ``(0, 0)`` and the measured points: exact at the
    measured points, guaranteed non-decreasing, with a continuous, finite density per
    steradian (a smooth radiance, unlike the kinked linear models). Nodes are the model's
    exact inverse at the breakpoints (solved by bisection to full precision), stored as
    ``1 - cos theta`` and read linearly in it, so the table converges to the model as
    ``T**-2`` (read linearly in theta instead, the ``C ~ theta**2`` start of the model would
    cost a cdf error of ``1 / (4 T)`` in the first interval).

Built from a :class:`~phasedb.profile.Profile` the method chooses the model; built from any
other distribution with a ``ppf`` (``from_distribution``) the distribution itself is the
model and ``"pchip"`` does not apply.

Grid snapping: measured cumulatives are decimal numbers (``0.552``) that binary ``k / T``
reproduces only to an ulp. A grid value within ``1e-9`` of a measured cumulative is replaced
by it, so the node falls exactly on the measured angle and a bin boundary never moves by a
rounding error (for ``"published"`` a moved boundary would shift a whole entry, ``1/T``, to
the next bin).

Breakpoints: the continuous methods also place a node at every cumulative ``C_i`` of a
profile that no grid value snaps onto (an interpolated profile's cumulatives are not
multiples of ``1/T``), so the table is exact at every breakpoint of the profile it
represents -- its bin fractions equal the profile's to rounding whatever ``T`` -- and ``T``
sets only the accuracy between breakpoints (for ``"linear"`` and ``"linear-mu"``, whose
models are linear between breakpoints in the table's own read-out coordinate, none is
needed: they are exact for every ``T``). The published step table keeps the paper's
uniform grid.

The sampling kernel is ``theta = n[j] + (q - q_j) s[j]`` on the interval ``j`` holding ``q``,
with slopes ``s[j] = (n[j+1] - n[j]) / (q_(j+1) - q_j)``; no precomputed intercept
``n[j] - q_j s[j]`` (which cancels for steep slopes). On the uniform grid ``j = floor(q T)``;
with extra breakpoints a guide table (Chen and Asau 1974) on a uniform grid of ``G`` cells
(four per interval) gives the first interval of the cell of ``q``, from which a step or
two of search at most reach ``j``: O(1) per sample. Large calls run the compiled
core (:mod:`phasedb.phase.kernels`) with the same arithmetic, so ``sample(n, rng=r)`` equals
``ppf(r.random(n))`` bit for bit either way. ``q = 1`` reads a padded entry (slope 0); every
angle is clipped to ``theta_max``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..foundation.errors import ParameterError, ParameterTypeError
from ..measured.profile import Profile
from ..foundation.distribution import DistributionMixin
from ..foundation.numerics import (as_float, as_result, as_rng, check_probabilities,
                        check_size, lookup, numeric_array,
                        one_minus_cos, theta_from_one_minus_cos)
from .compiled import COMPILED_MIN_SAMPLES, compiled_core, compiled_if_ready
from .compiled import numpy_only  # noqa: F401  (re-exported: tests and bench reach it here)
from .packing import guide_table, pack_table, register_packer

__all__ = ["LookupTable", "TABLE_METHODS", "DEFAULT_METHOD", "DEFAULT_SIZE", "PchipCumulative",
           "jump_cumulatives"]

#: Table size matching the data's resolution of 0.1 % (docs/method.md section 5).
DEFAULT_SIZE = 1000

#: The method of the default table (``table`` in the CLI); see :class:`LookupTable`.
DEFAULT_METHOD = "linear"

# Uniforms are processed in chunks this long, so the working set stays in cache.
_CHUNK = 16384


# A grid value k/T within this distance of a measured cumulative is snapped onto it.
_SNAP = 1e-9


class PchipCumulative:
    """A monotone cubic model of a profile's cumulative in ``x = 1 - cos theta``.

    ``C(x)`` is the ``scipy.interpolate.PchipInterpolator`` through ``(0, 0)`` and the
    measured points ``(1 - cos theta_i, C_i)``: it passes through every measured point, never
    decreases, and has a continuous derivative, so the density per steradian,
    ``dC/dmu / (2 pi)``, is continuous and finite (also at ``theta = 0``).

    Parameters
    ----------
    profile : Profile
        The measured points (its ``interpolation`` is ignored).
    """

    name = "pchip-mu"

    def __init__(self, profile: Profile):
        from scipy.interpolate import PchipInterpolator

        self.profile = profile
        self._x_nodes = np.concatenate([[0.0], one_minus_cos(profile.theta_upper)])
        self._c_nodes = np.concatenate([[0.0], profile.cumulative])
        self._spline = PchipInterpolator(self._x_nodes, self._c_nodes, extrapolate=False)
        self._dspline = self._spline.derivative()
        self.theta_max = profile.theta_max
        self.theta_nodes = np.concatenate([[0.0], profile.theta_upper])

    def cdf(self, theta):
        """Fraction within ``theta`` (radians); 0 below 0, 1 beyond ``theta_max``."""
        theta = np.asarray(theta, dtype=np.float64)
        x = one_minus_cos(np.clip(theta, 0.0, self.theta_max))
        out = np.clip(self._spline(np.minimum(x, self._x_nodes[-1])), 0.0, 1.0)
        out = np.where(theta < 0, 0.0, out)
        return np.where(np.isnan(theta), np.nan, out)

    def pdf(self, theta):
        """Density per steradian, ``dC/dmu / (2 pi)``; 0 outside ``[0, theta_max]``."""
        theta = np.asarray(theta, dtype=np.float64)
        x = one_minus_cos(np.clip(theta, 0.0, self.theta_max))
        d = self._dspline(np.minimum(x, self._x_nodes[-1])) / (2.0 * np.pi)
        inside = (theta >= 0) & (theta <= self.theta_max)
        return np.where(np.isnan(theta), np.nan, np.where(inside, d, 0.0))

    def ppf(self, q):
        """Inverse of :meth:`cdf` by bisection in ``x`` to full double precision (radians)."""
        q = numeric_array(q, "q").astype(np.float64, copy=False)
        check_probabilities(q)
        qq = np.where(np.isnan(q), 0.0, q)
        c, xn = self._c_nodes, self._x_nodes
        # Bracket within the measured segment: c[k-1] < q <= c[k].
        k = np.clip(np.searchsorted(c, qq, side="left"), 1, c.size - 1)
        lo, hi = np.array(xn[k - 1], dtype=np.float64), np.array(xn[k], dtype=np.float64)
        # The cubic of segment k - 1 in scipy's own order of operations (PPoly: c3 + c2 s
        # + c1 s^2 + c0 s^3, powers by repeated products), so the bisection sees exactly the
        # spline's values; a midpoint stays in [x_(k-1), x_k], and where it rounds onto x_k
        # the answer is x_k either way. One segment per q: no interval search per step.
        c0, c1, c2, c3 = self._spline.c[:, k - 1]
        x0 = self._spline.x[k - 1]
        mid, s, v, z = (np.empty_like(lo) for _ in range(4))
        below = np.empty(lo.shape, dtype=bool)
        for _ in range(64):  # interval halves each step; 64 steps reach adjacent doubles
            np.add(lo, hi, out=mid)
            mid *= 0.5
            np.subtract(mid, x0, out=s)
            np.multiply(c2, s, out=v)
            v += c3
            np.multiply(s, s, out=z)
            v += c1 * z
            z *= s
            v += c0 * z
            np.less(v, qq, out=below)
            np.copyto(lo, mid, where=below)
            np.copyto(hi, mid, where=~below)
        x = np.where(qq >= c[k], xn[k], hi)  # exactly the measured node at q = C_k
        # ... but the lower node where q is also C_(k-1): the left limit of a jump (an
        # empty bin before node k), as Profile.ppf gives
        x = np.where(qq <= c[k - 1], xn[k - 1], x)
        theta = np.where(x == xn[k], self.theta_nodes[k], theta_from_one_minus_cos(x))
        theta = np.where(x == xn[k - 1], self.theta_nodes[k - 1], theta)
        return np.where(np.isnan(q), np.nan, np.minimum(theta, self.theta_max))


def compiled_affine():
    """The compiled table loop (``theta_inplace`` of the core) or None; see
    :func:`~phasedb.phase.compiled.compiled_core`."""
    core = compiled_core()
    return None if core is None else core.theta_inplace


def _distinct(value: float, target: float) -> str:
    """``value`` with just enough digits that it does not print as ``target`` (1.01e-06)."""
    for digits in range(3, 18):
        text = f"{value:.{digits}g}"
        if float(text) != target or value == target:
            return text
    return repr(value)


#: Sizes below the bisection's answer that :func:`smallest_table` also tries.
SIZE_SCAN = 64


#: Smallest cdf tolerance :meth:`LookupTable.sized` accepts: 64 units in the last place of
#: 1, the rounding of a cdf computed in double precision (no table can be shown to meet less).
MIN_CDF_TOLERANCE = 64 * float(np.finfo(np.float64).eps)


def smallest_table(make, error, target_error: float, *, max_size: int, what: str, target: str,
                   floor: float = 0.0):
    """The table of the smallest size ``T`` found whose ``error(table) <= target_error``.

    ``T`` doubles from 2 to the first passing power of two, bisects down to a passing ``T``
    whose predecessor fails, and then, because the error is not monotone in ``T`` (a grid
    can meet the model's breakpoints), also tries the :data:`SIZE_SCAN` sizes below that and
    returns the smallest that passes. Only the errors are kept along the way (not the
    tables), so searching large sizes needs no more memory than one table.

    Parameters
    ----------
    make : callable
        ``make(T) -> LookupTable``.
    error : callable
        ``error(table) -> float``.
    target_error : float
    max_size : int
        Give up with a ParameterError beyond this ``T``.
    what, target : str
        For the error message: what is sized, and the target in words.
    floor : float, optional
        The rounding level of ``error``: once three doublings of ``T`` in a row leave an
        error below ``floor`` without halving it, no larger table gets further and the
        search gives up at once (an exact profile table sits at 1e-16 from ``T = 2``).
    """
    errors = {}

    def err(T):
        if T not in errors:
            errors[T] = error(make(T))
        return errors[T]

    hi = 2
    flat = 0
    while err(hi) > target_error:
        if hi > 2 and errors[hi] < floor and errors[hi] > 0.5 * errors[hi // 2]:
            flat += 1
        else:
            flat = 0
        if flat >= 3:
            raise ParameterError(
                f"no {what} reaches {target}: the error stays at rounding level "
                f"({_distinct(errors[hi], target_error)} at T = {hi}) as T grows; pass a "
                "larger target"
            )
        if hi * 2 > max_size:
            raise ParameterError(
                f"no {what} up to T = {max_size} reaches {target} (error "
                f"{_distinct(errors[hi], target_error)} at T = {hi}); pass a larger target"
            )
        hi *= 2
    lo = hi // 2  # fails (or is below the smallest size, 2)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if err(mid) <= target_error:
            hi = mid
        else:
            lo = mid
    best = hi
    for T in range(hi - 1, max(hi - 1 - SIZE_SCAN, 1), -1):
        if err(T) <= target_error:
            best = T
    return make(best)


@dataclass(frozen=True)
class _Method:
    name: str
    model: str  # "linear-theta", "linear-mu", "pchip-mu" (for Profile sources)
    kind: str  # a key of phasedb.phase.packing.TABLE_KINDS: "step", "theta" or "mu"
    summary: str


#: Registry of table methods: name -> description (model of the cumulative, read-out).
TABLE_METHODS: Mapping[str, _Method] = MappingProxyType(
    {
        m.name: m
        for m in (
            _Method("published", "linear-theta", "step",
                    "T entries, entry[floor(xi T)] (the published baseline)"),
            _Method("linear", "linear-theta", "theta",
                    "T+1 nodes, linear in theta between them (continuous inverse)"),
            _Method("linear-mu", "linear-mu", "mu",
                    "cumulative linear in cos theta (constant radiance per bin)"),
            _Method("pchip", "pchip-mu", "mu",
                    "monotone cubic cumulative in cos theta, read linearly in cos theta"),
        )
    }
)


def _method(name) -> _Method:
    return lookup(TABLE_METHODS, name, "table method")


def _check_size(size) -> int:
    if isinstance(size, (bool, np.bool_)) or not isinstance(size, (int, np.integer)):
        raise ParameterError(f"table size must be an integer >= 2, got {size!r}")
    if size < 2 or size > 2**26:
        raise ParameterError(
            f"table size must lie in [2, {2**26}], got {size}; pass tolerance= to size a "
            "table by its error instead"
        )
    return int(size)


def _check_dtype(dtype) -> np.dtype:
    try:
        dt = np.dtype(dtype)
    except TypeError:
        dt = None
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ParameterError(f"table dtype must be float32 or float64, got {dtype!r}")
    return dt


def table_model(source, method: _Method):
    """The continuous distribution a table of ``method`` approximates."""
    if isinstance(source, Profile):
        if method.model == "pchip-mu":
            return PchipCumulative(source)
        return source.with_interpolation(method.model)
    if method.name == "pchip":
        raise ParameterError(
            "table method 'pchip' interpolates a Profile's measured points; for a "
            "distribution known only through its ppf use method 'linear' or 'linear-mu'"
        )
    if not callable(getattr(source, "ppf", None)):
        raise ParameterError(
            f"a table needs a Profile or a distribution with a ppf method, got "
            f"{type(source).__name__}"
        )
    return source


def _breakpoints(model):
    """The model's measured (or interpolated) cumulatives, or None."""
    nodes = getattr(model, "cumulative", None)
    if nodes is None and isinstance(model, PchipCumulative):
        nodes = model.profile.cumulative
    return None if nodes is None else np.asarray(nodes, dtype=np.float64)


def _grid(size: int, model) -> np.ndarray:
    """``k / T`` for ``k = 0 .. T``, snapped onto the model's measured cumulatives."""
    return _snapped_grid(size, _breakpoints(model))


def _snapped_grid(size: int, cumulative) -> np.ndarray:
    q = np.arange(size + 1, dtype=np.float64) / size
    if cumulative is not None:
        k = np.rint(cumulative * size).astype(np.int64)
        on_grid = np.abs(cumulative * size - k) <= _SNAP * size
        q[k[on_grid]] = cumulative[on_grid]
    q[0], q[-1] = 0.0, 1.0
    return q


def table_grid(size: int, model, *, breakpoints: bool = True) -> np.ndarray:
    """The breakpoints ``q_j`` of a continuous table of ``size`` intervals on the uniform grid.

    The snapped grid ``k / T`` plus every cumulative of the model in (0, 1) that no grid
    value snapped onto, sorted, each once -- except at an empty bin's cumulative
    (:func:`jump_cumulatives`), which appears twice: the angle jumps there, and the table
    holds both its limits. The grid alone for a model without cumulatives or with
    ``breakpoints=False``.

    Parameters
    ----------
    size : int
        ``T``, intervals of the uniform grid.
    model : object
        The table's model (a Profile, PchipCumulative or any distribution).

    Returns
    -------
    ndarray of float64, from 0 to 1, non-decreasing (a value at most twice)
    """
    nodes = _breakpoints(model)
    if not breakpoints or nodes is None:
        return _snapped_grid(size, nodes)
    return breakpoint_grid(size, nodes)


def jump_cumulatives(cumulative) -> np.ndarray:
    """The cumulatives in [0, 1) at which a profile's angle jumps, sorted.

    A bin with ``C_i = C_(i-1)`` (or ``C_0 = 0``) is empty: no probability lies between
    its edges, so the model's quantile jumps at ``q = C_i`` from the bin's lower edge (its
    left limit, what ``ppf`` returns) to the upper edge of the last bin of that cumulative
    (its right limit). A jump at ``q = 1`` carries no probability and is not listed.

    Parameters
    ----------
    cumulative : array_like, shape (m,)
        ``C_0 .. C_(m-1)``, non-decreasing, ending at 1.

    Returns
    -------
    ndarray of float64
    """
    c = np.concatenate([[0.0], np.asarray(cumulative, dtype=np.float64)])
    repeated = c[1:][np.diff(c) == 0]
    return np.unique(repeated[repeated < 1.0])


def breakpoint_grid(size: int, cumulative, *, empty_bins: bool = True) -> np.ndarray:
    """:func:`table_grid` from a profile's cumulatives ``C_i`` alone (the breakpoints of
    every continuous method's model): the snapped grid ``k / T``, the ``C_i`` off it and a
    second copy of each :func:`jump_cumulatives` value.

    ``empty_bins=False`` gives the grid without the second copies: the rule of table-set
    files of layout version 2, which did not hold both limits of a jump (their tables leak
    ``1 / T`` into an empty bin; they are read as written).
    """
    cumulative = np.asarray(cumulative, dtype=np.float64)
    q = _snapped_grid(size, cumulative)
    extra = cumulative[(cumulative > 0.0) & (cumulative < 1.0) & ~np.isin(cumulative, q)]
    if extra.size:
        q = np.unique(np.concatenate([q, extra]))
    jumps = jump_cumulatives(cumulative) if empty_bins else np.zeros(0)
    return np.sort(np.concatenate([q, jumps])) if jumps.size else q


def _right_limits(model, q: np.ndarray):
    """The model's angle just above each ``q`` in ``q`` (radians), or None for a model
    without measured points: the upper edge of the last node whose cumulative is ``q``
    (equal to ``ppf(q)`` except where an empty bin makes the angle jump)."""
    profile = model.profile if isinstance(model, PchipCumulative) else model
    if not isinstance(profile, Profile):
        return None
    c = np.concatenate([[0.0], profile.cumulative])
    theta = np.concatenate([[0.0], profile.theta_upper])
    return theta[np.clip(np.searchsorted(c, q, side="right") - 1, 0, c.size - 1)]


def _uniform_size(q_nodes: np.ndarray) -> int:
    """``T`` of the uniform grid ``j / T`` inside breakpoints ``q_nodes`` (snapped values
    within ``1e-9`` count as grid values)."""
    K = q_nodes.size - 1
    for T in range(K, 0, -1):
        k = np.rint(q_nodes * T)
        on = np.abs(q_nodes * T - k) <= _SNAP * T
        if np.unique(k[on]).size == T + 1:
            return T
    return 1


def _check_theta_max(theta_max) -> float:
    """``theta_max`` as a float in (0, pi] radians, or the error naming it."""
    if theta_max is None or isinstance(theta_max, (bool, np.bool_, str, bytes)):
        raise ParameterTypeError(f"theta_max must be a number of radians in (0, pi], got {theta_max!r}")
    try:
        value = float(theta_max)
    except (TypeError, ValueError):
        raise ParameterTypeError(f"theta_max must be a number of radians in (0, pi], got {theta_max!r}") from None
    if not 0.0 < value <= math.pi:  # also refuses NaN
        raise ParameterError(
            f"theta_max must lie in (0, pi] radians, got {theta_max!r} (degrees? use "
            "math.radians)"
        )
    return value


class LookupTable(DistributionMixin):
    """An inverse-CDF look-up table over the polar scattering angle.

    Build one with :meth:`from_profile` or :meth:`from_distribution`; the constructor takes
    prepared nodes. A table is a distribution: :meth:`ppf`, :meth:`cdf`, :meth:`pdf`,
    :meth:`sample`, :meth:`sample_directions`, and :meth:`bin_fractions` (its exact, noise-free bin
    probabilities).

    Parameters
    ----------
    nodes : array_like, shape (K + 1,) or (T,)
        ``"published"``: the ``T`` entries (radians). ``"linear"``: angles ``theta_j``
        (radians) at the breakpoints ``q_j`` (``q_nodes``; default ``j / T``, ``K = T``).
        ``"linear-mu"``/``"pchip"``: ``1 - cos theta_j``. Non-decreasing, from 0.
    method : str
        A key of :data:`TABLE_METHODS`.
    theta_max : float
        The largest angle of the distribution, radians.
    dtype : {float64, float32}
        Storage precision of the nodes. The kernel works in float64 on the stored
        (rounded) values, so a float32 table is exactly the interpolant of its float32 nodes.
    model : object, optional
        The continuous distribution the table approximates (for :meth:`cdf_error`).
    source : object, optional
        What the table was built from (a Profile or a distribution).
    q_nodes : array_like, shape (len(nodes),), optional
        Continuous methods: the breakpoints ``q_j`` of the nodes, from 0 to 1, strictly
        increasing, containing the uniform grid ``j / T``; default the grid alone.
    grid_size : int, optional
        ``T`` of that uniform grid (found from ``q_nodes`` when not given).

    Examples
    --------
    >>> from phasedb.measured.profile import Profile
    >>> p = Profile("demo", 500.0, [30.0, 60.0], [0.25, 1.0])
    >>> t = LookupTable.from_profile(p, method="linear", size=4)
    >>> np.degrees(t.ppf([0.0, 0.25, 1.0])).round(6).tolist()
    [0.0, 30.0, 60.0]
    >>> t.bin_fractions(np.radians([0.0, 30.0, 60.0])).tolist()
    [0.25, 0.75]
    """

    def __init__(self, nodes, *, method: str, theta_max: float, dtype=np.float64,
                 model=None, source=None, q_nodes=None, grid_size=None):
        self._m = _method(method)
        self.method = self._m.name
        self.dtype = _check_dtype(dtype)
        theta_max = _check_theta_max(theta_max)
        raw = numeric_array(nodes, "nodes").astype(np.float64)
        nodes = raw.astype(self.dtype)
        if nodes.ndim != 1 or nodes.size < 2 or not np.all(np.isfinite(nodes)):
            raise ParameterError("table nodes must be a finite 1-d array of length >= 2")
        if nodes[0] < 0 or np.any(np.diff(nodes) < 0):
            raise ParameterError("table nodes must be non-decreasing from >= 0")
        top_value = one_minus_cos(theta_max) if self._m.kind == "mu" else theta_max
        # Nodes stored in float32 (a table set's) may sit half a float32 ulp above the value
        # they were rounded from.
        slack = max(1e-9, float(np.finfo(self.dtype).eps))
        if raw[-1] > top_value * (1 + slack):
            raise ParameterError(
                f"table nodes reach {raw[-1]:.17g}, beyond theta_max = {theta_max:.17g} rad"
                + (" (as 1 - cos theta)" if self._m.kind == "mu" else "")
                + "; pass the theta_max the nodes were built for"
            )
        if self._m.kind != "mu":
            # Angle nodes never exceed theta_max: round a float32 node that the cast carried
            # above it down to the largest float32 at or below it (mu nodes are clipped as
            # angles in the kernel instead).
            top = np.asarray(theta_max, dtype=self.dtype)
            if float(top) > float(theta_max):
                top = np.nextafter(top, self.dtype.type(0))
            nodes = np.minimum(nodes, top)
        nodes.setflags(write=False)
        self.nodes = nodes
        self.theta_max = float(theta_max)
        self.model = model
        self.source = source
        n64 = nodes.astype(np.float64)
        if self._m.kind == "step":
            self.size = nodes.size
            self._entries = n64
            # Padded entry for q = 1 (the right-continuous quantile: the largest entry).
            self._lut = np.append(n64, n64[-1])
        else:
            self._node64 = n64
            if q_nodes is None:
                qn = np.arange(nodes.size, dtype=np.float64) / (nodes.size - 1)
            else:
                qn = numeric_array(q_nodes, "q_nodes").astype(np.float64)
                dq = np.diff(qn) if qn.shape == nodes.shape else np.zeros(0)
                if (qn.shape != nodes.shape or qn[0] != 0.0 or qn[-1] != 1.0
                        or np.any(dq < 0) or np.any((dq[:-1] == 0) & (dq[1:] == 0))):
                    raise ParameterError(
                        "table q_nodes must rise from 0 to 1, one per node, a value at most "
                        "twice (the two limits of a jump)")
            qn.setflags(write=False)
            self.q_nodes = qn
            K = nodes.size - 1
            # T: intervals of the uniform grid (the extra breakpoints are not counted).
            if q_nodes is None:
                self.size = K
            else:
                self.size = _uniform_size(qn) if grid_size is None else int(grid_size)
            self._uniform = self.size == K
            with np.errstate(divide="ignore", invalid="ignore"):
                slope = np.diff(n64) / np.diff(qn)
            # A repeated q (a jump) is an interval of zero probability, never read.
            slope = np.where(np.isfinite(slope), slope, 0.0)
            # Padded for q = 1 (interval K: q_K = 1 <= q, slope 0, reads node K exactly).
            self._q = np.append(qn, np.inf)
            self._slope = np.append(slope, 0.0)
            self._guide = None if self._uniform else guide_table(qn)

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_profile(cls, profile: Profile, *, method: str = DEFAULT_METHOD, size=None,
                     tolerance=None, dtype=np.float64) -> "LookupTable":
        """A table of a measured (or reconstructed) profile.

        Parameters
        ----------
        profile : Profile
            The measured points; the method chooses the model between them (its own
            ``interpolation`` is not used).
        method : str, optional
            A key of :data:`TABLE_METHODS`; default :data:`DEFAULT_METHOD`.
        size : int, optional
            Number of intervals ``T`` (entries for ``"published"``); default
            :data:`DEFAULT_SIZE`. Exclusive with ``tolerance``.
        tolerance : float, optional
            Size the table as the smallest ``T`` found whose worst-case cdf error against
            the model is at most this (see :meth:`sized`).
        dtype : {numpy.float64, numpy.float32}, optional
            Storage precision.
        """
        if not isinstance(profile, Profile):
            raise ParameterError(
                f"from_profile needs a Profile, got {type(profile).__name__}; use "
                "LookupTable.from_distribution for other distributions"
            )
        return cls._build(profile, method, size, tolerance, dtype)

    @classmethod
    def from_distribution(cls, dist, *, method: str = DEFAULT_METHOD, size=None,
                          tolerance=None, dtype=np.float64) -> "LookupTable":
        """A table of any distribution with ``ppf(q) -> theta`` (radians).

        The distribution itself is the model; ``theta_max`` is ``dist.ppf(1)``.
        Sizing by ``tolerance`` also needs ``dist.cdf``.
        """
        if isinstance(dist, Profile):
            return cls.from_profile(dist, method=method, size=size, tolerance=tolerance,
                                    dtype=dtype)
        return cls._build(dist, method, size, tolerance, dtype)

    @classmethod
    def _build(cls, source, method, size, tolerance, dtype):
        m = _method(method)
        dtype = _check_dtype(dtype)
        if size is not None and tolerance is not None:
            raise ParameterError("pass either size= or tolerance=, not both")
        model = table_model(source, m)
        if tolerance is not None:
            return cls.sized(source, tolerance, method=method, dtype=dtype)
        T = DEFAULT_SIZE if size is None else _check_size(size)
        return cls._from_model(model, m, T, dtype, source)

    @classmethod
    def _from_model(cls, model, m: _Method, T: int, dtype, source):
        q = _grid(T, model) if m.kind == "step" else table_grid(T, model)
        theta = np.asarray(model.ppf(q), dtype=np.float64)
        right = _right_limits(model, q)
        if right is not None:
            # Where the angle jumps (an empty bin), ppf gives the left limit. A continuous
            # table holds the jump's q twice: the second node takes the right limit. A step
            # entry stands for the probability just above its q, so it takes the right
            # limit (else 1/T would land in the empty bin).
            jump = (np.isin(q, jump_cumulatives(_breakpoints(model))) if m.kind == "step"
                    else np.append(False, np.diff(q) == 0))
            theta[jump] = right[jump]
        if not np.all(np.isfinite(theta)):
            raise ParameterError("the distribution's ppf returned non-finite angles")
        theta = np.maximum.accumulate(np.clip(theta, 0.0, None))
        theta_max = float(theta[-1])
        if m.kind == "step":
            nodes = theta[:-1]
        elif m.kind == "mu":
            nodes = one_minus_cos(theta)
        else:
            nodes = theta
        if m.kind == "step" or q.size == T + 1:
            return cls(nodes, method=m.name, theta_max=theta_max, dtype=dtype, model=model,
                       source=source)
        return cls(nodes, method=m.name, theta_max=theta_max, dtype=dtype, model=model,
                   source=source, q_nodes=q, grid_size=T)

    @classmethod
    def sized(cls, source, tolerance: float, *, method: str = DEFAULT_METHOD,
              dtype=np.float64, max_size: int = 2**22) -> "LookupTable":
        """The table of the smallest ``T`` found whose :meth:`cdf_error` is within tolerance.

        Search (:func:`smallest_table`): ``T`` doubles from 2 to the first passing power of
        two, bisects to a passing ``T`` whose predecessor fails, and tries the 64 sizes below
        it as well (the error is not monotone in ``T``), returning the smallest that passes. Profile tables hold every breakpoint of the profile, so
        ``"linear"`` and ``"linear-mu"`` tables are exact (error 0 to rounding) already at
        ``T = 2``.

        Parameters
        ----------
        source : Profile or distribution with ppf and cdf
        tolerance : float
            Largest acceptable ``sup |cdf_table - cdf_model|``, in (0, 1).
        max_size : int, optional
            Give up (ParameterError) beyond this ``T``.
        """
        try:
            tol = float(tolerance)
        except (TypeError, ValueError):
            tol = math.nan
        if not (0.0 < tol < 1.0):
            raise ParameterError(
                f"tolerance must be a cdf error in (0, 1), got {tolerance!r}; e.g. 1e-4"
            )
        if tol < MIN_CDF_TOLERANCE:
            raise ParameterError(
                f"tolerance {tol!r} is below {MIN_CDF_TOLERANCE:.2g}, the rounding of a cdf "
                "in double precision: no table can be shown to meet it; pass a larger one"
            )
        m = _method(method)
        dtype = _check_dtype(dtype)
        model = table_model(source, m)
        if not callable(getattr(model, "cdf", None)):
            raise ParameterError("sizing by tolerance needs a distribution with a cdf method")
        return smallest_table(
            lambda T: cls._from_model(model, m, T, dtype, source),
            lambda t: t.cdf_error(),
            tol,
            max_size=max_size,
            what=f"table of method {m.name!r}",
            target=f"cdf tolerance {tol!r}",
            floor=1e4 * float(np.finfo(dtype).eps),
        )

    # -- properties ---------------------------------------------------------------------
    @property
    def nbytes(self) -> int:
        """Bytes of the stored table (its nodes or entries in :attr:`dtype`)."""
        return int(self.nodes.nbytes)

    @property
    def kernel_nbytes(self) -> int:
        """Bytes of the float64 coefficients the sampling kernel reads (working set)."""
        if self._m.kind == "step":
            return int(self._lut.nbytes)
        guide = 0 if self._guide is None else self._guide.nbytes
        return int(self._q.nbytes + self._node64.nbytes + self._slope.nbytes + guide)

    @property
    def n_intervals(self) -> int:
        """Intervals between nodes: ``T`` plus the extra breakpoints (entries: ``T``)."""
        return self.nodes.size if self._m.kind == "step" else self.nodes.size - 1

    def packed(self):
        """The table for the compiled core (:func:`phasedb.phase.packing.pack_phase`)."""
        cached = getattr(self, "_packed", None)
        if cached is None:
            kind = self._m.kind
            if kind == "step":
                cached = pack_table("step", None, self._entries, self.theta_max)
            else:
                cached = pack_table(kind, self.q_nodes, self._node64, self.theta_max,
                                    self._guide)
            self._packed = cached
        return cached

    @property
    def theta_nodes(self) -> np.ndarray:
        """The table's angles in radians: entries (published) or nodes at :attr:`q_nodes`."""
        if self._m.kind == "mu":
            return np.minimum(theta_from_one_minus_cos(self._node64), self.theta_max)
        return self.nodes.astype(np.float64)

    # -- distribution interface ---------------------------------------------------------
    def _interval(self, q: np.ndarray) -> np.ndarray:
        """Continuous tables: the interval ``j`` with ``q_j <= q < q_(j+1)`` (1-d, in [0, 1];
        ``j = K`` at ``q = 1``), by the guide table of the breakpoints."""
        G = self._guide.size - 1
        j = np.take(self._guide, np.multiply(q, G).astype(np.intp))
        # A step or two for the few q whose guide cell holds a breakpoint: after one pass
        # over all, only those are looked at again.
        ahead = np.flatnonzero(q >= np.take(self._q, j + 1))
        while ahead.size:
            j[ahead] += 1
            ahead = ahead[q[ahead] >= self._q[j[ahead] + 1]]
        return j

    def _kernel(self, q: np.ndarray, out: np.ndarray, rng=None) -> np.ndarray:
        """Evaluate the table at probabilities ``q`` in [0, 1] (float64, 1-d) into ``out``.

        ``n[j] + (q - q_j) s[j]`` on the interval ``j`` of ``q``. With ``rng``, each chunk of
        ``q`` is first filled by ``rng.random(out=...)`` (the same stream as one
        ``rng.random(n)`` call), so uniforms never leave the cache. Large calls of the
        angle kinds run the compiled core (:mod:`phasedb.phase.kernels`), small ones too
        once an earlier call has compiled it; the bits are the same.
        """
        T = self.size
        n = q.size
        kind = self._m.kind
        theta_inplace = None
        if kind != "mu":
            if n >= COMPILED_MIN_SAMPLES:
                core = compiled_core()
                theta_inplace = None if core is None else core.theta_inplace
            else:
                theta_inplace = compiled_if_ready("theta_inplace")
        if theta_inplace is not None:
            pk = self.packed()
            for a in range(0, n, _CHUNK):
                o = out[a:a + _CHUNK]
                if rng is not None:
                    rng.random(out=o)
                elif o is not q[a:a + _CHUNK]:
                    o[...] = q[a:a + _CHUNK]
                theta_inplace(pk.kind, pk.real, pk.index, o)
            return out
        j = np.empty(min(n, _CHUNK), dtype=np.intp)
        tmp = np.empty(min(n, _CHUNK), dtype=np.float64)
        tmp2 = np.empty(min(n, _CHUNK), dtype=np.float64)
        for a in range(0, n, _CHUNK):
            qq, o = q[a:a + _CHUNK], out[a:a + _CHUNK]
            if rng is not None:
                rng.random(out=qq)
            m = qq.size
            if kind == "step":
                jj = j[:m]
                np.multiply(qq, T, out=jj, casting="unsafe")  # floor for q >= 0
                np.take(self._lut, jj, out=o, mode="wrap")
                continue
            if self._uniform:
                jj = j[:m]
                np.multiply(qq, T, out=jj, casting="unsafe")
            else:
                jj = self._interval(qq)
            tt = tmp[:m]
            np.take(self._q, jj, out=tt, mode="wrap")
            np.subtract(qq, tt, out=tt)
            tt *= np.take(self._slope, jj, out=tmp2[:m], mode="wrap")
            np.take(self._node64, jj, out=o, mode="wrap")  # jj <= K: never wraps
            o += tt
            if kind == "mu":
                o *= 0.5
                np.minimum(o, 1.0, out=o)
                np.sqrt(o, out=o)
                np.arcsin(o, out=o)
                o *= 2.0
            np.minimum(o, self.theta_max, out=o)
        return out

    def ppf(self, q):
        """The table's angle (radians) at cumulative fraction ``q``.

        ``ppf(0) = 0``; ``ppf(1) = theta_max`` for the continuous methods and the last
        entry for ``"published"`` (its right-continuous quantile, ``entry[min(floor(qT),
        T-1)]``); results lie in ``[0, theta_max]``. NaN gives NaN.

        Parameters
        ----------
        q : array_like
            Probabilities in [0, 1] (any float dtype; computed in float64).

        Returns
        -------
        ndarray of float64, shape of ``q``
        """
        q, dtype = as_float(q, "q")
        check_probabilities(q)
        nan = np.isnan(q)
        flat = np.where(nan, 0.0, q).ravel()
        out = self._kernel(flat, np.empty_like(flat)).reshape(q.shape)
        if nan.any():
            out[nan] = np.nan
        return as_result(out, dtype)

    def sample(self, size=None, *, rng=None):
        """Draw angles (radians): ``ppf(xi)`` with ``xi = rng.random(size)`` in [0, 1).

        Parameters
        ----------
        size : int or tuple of int, optional
            Output shape; None gives a 0-d array.
        rng : None, int or numpy.random.Generator
            Through ``numpy.random.default_rng``.

        Returns
        -------
        ndarray of float64, shape ``size``
        """
        rng = as_rng(rng)
        size = check_size(size)
        out = np.empty(() if size is None else size, dtype=np.float64)
        flat = out.reshape(-1)
        # In place, chunk by chunk: uniforms are drawn into the output and overwritten by the
        # angles once the chunk's coefficients have been read.
        self._kernel(flat, flat, rng)
        return out if out.ndim else out[()]

    def cdf(self, theta):
        """Fraction of the table's samples within ``theta`` (radians): ``P(Theta <= theta)``.

        For ``"published"`` the step function ``#(entries <= theta) / T``; otherwise the
        exact inverse of the piecewise-linear read-out. 0 below 0, 1 from ``theta_max`` on,
        NaN for NaN.
        """
        theta, dtype = as_float(theta, "theta")
        T = self.size
        if self._m.kind == "step":
            out = np.searchsorted(self._entries, theta, side="right") / T
        else:
            x, j, width = self._locate(theta)
            with np.errstate(invalid="ignore", divide="ignore"):
                frac = np.where(width > 0, (x - self._node64[j]) / width, 1.0)
            qn = self.q_nodes
            out = np.minimum(qn[j] + np.clip(frac, 0.0, 1.0) * (qn[j + 1] - qn[j]), 1.0)
            out = np.where(theta >= self.theta_max, 1.0, out)
        out = np.where(theta < 0, 0.0, out)
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def _locate(self, theta):
        """Continuous tables: the read-out coordinate of ``theta`` (clipped to the table), the
        interval ``j`` holding it and that interval's width in the coordinate."""
        x = np.clip(theta, 0.0, self.theta_max)
        if self._m.kind == "mu":
            x = one_minus_cos(x)
        nodes = self._node64
        j = np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, nodes.size - 2)
        return x, j, nodes[j + 1] - nodes[j]

    def pdf(self, theta):
        """Density per steradian (continuous methods only), shape of ``theta``.

        ``"linear"``: ``dq_j / (dtheta_j 2 pi sin theta)`` in interval ``j``;
        ``"linear-mu"``, ``"pchip"``: ``dq_j / (dx_j 2 pi)`` with ``x = 1 - cos theta``. Zero outside ``[0, theta_max]``.

        For ``"linear"`` (the default) this is **infinite at theta = 0** (and very large
        just above it): the table's density in theta is finite there, and per steradian it
        is divided by ``2 pi sin theta``. A renderer that evaluates the pdf of a sampled
        direction (multiple importance sampling, Mitsuba's ``eval_pdf``) meets it for a
        direction sampled exactly forward (``q`` in the first interval with ``theta = 0``).
        The finite alternatives: a ``"linear-mu"`` or ``"pchip"`` table (density per
        steradian finite everywhere, constant in the first interval), or :meth:`pdf_theta`
        (per radian, finite) divided by ``2 pi sin theta`` only where ``theta > 0``.

        Raises
        ------
        ParameterError
            For ``"published"``, a discrete distribution of ``T`` angles without a density.
        """
        if self._m.kind == "step":
            raise ParameterError(
                "table method 'published' is a discrete distribution of T angles and has no "
                "density; use cdf() or bin_fractions(), or a continuous method such as 'linear'"
            )
        theta, dtype = as_float(theta, "theta")
        x, j, width = self._locate(theta)
        dq = self.q_nodes[j + 1] - self.q_nodes[j]
        with np.errstate(divide="ignore", invalid="ignore"):
            if self._m.kind == "mu":
                dens = dq / (width * 2.0 * np.pi)
            else:
                dens = dq / (width * 2.0 * np.pi * np.sin(x))
        dens = np.where(dq > 0, dens, 0.0)  # an empty bin (and a node repeated in angle)
        inside = (theta >= 0) & (theta <= self.theta_max)
        return as_result(np.where(np.isnan(theta), np.nan, np.where(inside, dens, 0.0)), dtype)

    def pdf_theta(self, theta):
        """Density in theta (per radian), integrating to 1 over ``[0, theta_max]``.

        ``"linear"``: ``dq_j / dtheta_j`` in interval ``j`` (finite at ``theta = 0``, where
        :meth:`pdf` per steradian is infinite); ``"linear-mu"``, ``"pchip"``: ``sin theta
        dq_j / dx_j``. ``"published"`` has no density (ParameterError, as :meth:`pdf`).
        """
        if self._m.kind == "step":
            return self.pdf(theta)  # raises: a discrete distribution
        theta, dtype = as_float(theta, "theta")
        x, j, width = self._locate(theta)
        dq = self.q_nodes[j + 1] - self.q_nodes[j]
        with np.errstate(divide="ignore", invalid="ignore"):
            dens = np.where(dq > 0, dq / width, 0.0)
            if self._m.kind == "mu":
                dens = dens * np.sin(np.clip(theta, 0.0, self.theta_max))
        inside = (theta >= 0) & (theta <= self.theta_max)
        return as_result(np.where(np.isnan(theta), np.nan, np.where(inside, dens, 0.0)), dtype)

    @property
    def mean_cosine(self) -> float:
        """``<cos theta>`` of the table's own distribution, exact per interval.

        ``"published"``: the mean of ``cos`` over the ``T`` entries. ``"linear"`` (theta
        linear in q): ``(sin b - sin a) / (b - a)`` per interval, ``cos a`` where ``a = b``.
        ``"linear-mu"``, ``"pchip"`` (``1 - cos`` linear in q): ``1 - (x_a + x_b) / 2``.
        """
        if self._m.kind == "step":
            return float(np.mean(np.cos(self._entries)))
        dq = np.diff(self.q_nodes)  # probability of each interval
        if self._m.kind == "mu":
            x = self._node64
            return float(np.sum(dq * (1.0 - 0.5 * (x[:-1] + x[1:]))))
        a, b = self._node64[:-1], self._node64[1:]
        w = b - a
        with np.errstate(divide="ignore", invalid="ignore"):
            # sin b - sin a = 2 cos((a + b) / 2) sin(w / 2): no cancellation for narrow intervals
            terms = np.where(w > 0, 2.0 * np.cos(0.5 * (a + b)) * np.sin(0.5 * w) / w, np.cos(a))
        return float(np.sum(dq * terms))

    def cdf_left(self, theta):
        """``P(Theta < theta)``: equal to :meth:`cdf` except at the entries of ``"published"``."""
        if self._m.kind != "step":
            return self.cdf(theta)
        theta, dtype = as_float(theta, "theta")
        out = np.searchsorted(self._entries, theta, side="left") / self.size
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def bin_fractions(self, edges):
        """Exact probabilities of angular bins, from the table's own cdf (no sampling).

        Bins follow ``numpy.histogram`` and :class:`~phasedb.goniometer.Goniometer`:
        ``[edges[i], edges[i+1])``, the last one closed. Under this convention the
        ``"published"`` table's ``T F_i`` entries of bin ``i`` fall exactly in it whenever
        ``T C_i`` is an integer (its entry ``T C_i`` sits on the edge ``theta_i``).

        Parameters
        ----------
        edges : array_like, shape (m + 1,)
            Increasing bin edges in radians.

        Returns
        -------
        ndarray of float64, shape (m,)
            Probabilities (not renormalised; they sum to 1 when the bins cover
            ``[0, theta_max]``).
        """
        edges = np.asarray(edges, dtype=np.float64)
        if edges.ndim != 1 or edges.size < 2 or not np.all(np.diff(edges) > 0):
            raise ParameterError("bin edges must be a strictly increasing 1-d array of >= 2")
        c = np.array(self.cdf_left(edges), dtype=np.float64)
        c[-1] = self.cdf(edges[-1])
        return np.diff(c)

    def cdf_error(self, model=None, *, points_per_interval: int = 15) -> float:
        """Worst-case ``|cdf_table - cdf_model|`` over ``[0, theta_max]``.

        ``"published"``: exact (the step cdf against the continuous model at every entry,
        from both sides). Continuous methods: evaluated at the table's nodes, the model's
        measured angles and ``points_per_interval`` equally spaced angles inside every table
        interval; exact when both cdfs are piecewise linear in the same coordinate
        (``"linear"`` on the linear-theta model, ``"linear-mu"`` on the linear-mu model),
        otherwise a dense-grid estimate.
        """
        model = self.model if model is None else model
        if model is None or not callable(getattr(model, "cdf", None)):
            raise ParameterError("cdf_error needs a model distribution with a cdf method")
        if self._m.kind == "step":
            e = self._entries
            cm = np.asarray(model.cdf(e), dtype=np.float64)
            right = np.searchsorted(e, e, side="right") / self.size
            left = np.searchsorted(e, e, side="left") / self.size
            return float(np.max(np.maximum(np.abs(right - cm), np.abs(left - cm))))
        t = self.theta_nodes
        f = np.linspace(0.0, 1.0, points_per_interval + 2)[1:-1]
        inner = (t[:-1, None] + f[None, :] * np.diff(t)[:, None]).ravel()
        extra = getattr(model, "theta_nodes", None)
        if extra is None and isinstance(model, Profile):
            extra = np.concatenate([[0.0], model.theta_upper])
        pts = np.concatenate([t, inner, [] if extra is None else np.asarray(extra)])
        pts = pts[(pts >= 0) & (pts <= self.theta_max)]
        return float(np.max(np.abs(self.cdf(pts) - np.asarray(model.cdf(pts)))))

    def sample_directions(self, incident, size=None, *, rng=None, dtype=None, out=None):
        """Unit directions scattered about ``incident``: theta from the table, phi uniform.

        The same contract as :meth:`phasedb.phase.hg.HenyeyGreenstein.sample_directions`:
        the polar angle is ``sample`` (one uniform each), then the azimuth ``2 pi xi2``; the
        vector is assembled by :func:`phasedb.foundation.geometry.scatter_directions`. Calls of
        at least :data:`~phasedb.phase.compiled.COMPILED_MIN_SAMPLES` directions run the
        compiled core in one multi-threaded pass (the same table read-out; the sines and
        cosines from fdlibm's polynomials, within 1-2 ulps of numpy's), with uniforms from
        its own counter-based stream keyed by one draw from ``rng``.

        Parameters
        ----------
        incident : array_like, shape (..., 3)
            Direction(s) of propagation before scattering (normalised internally).
        size : int or tuple of int, optional
            Batch shape, broadcast with ``incident.shape[:-1]``; None gives one direction
            per incident direction.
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
            Unit vectors with ``d . n = cos theta``.
        """
        from ..foundation.geometry import (batch_shape, direction_output, scatter_directions,
                                store_directions, unit_vectors)
        from .compiled import compiled_directions

        n = unit_vectors(incident)
        batch = batch_shape(n, size)
        out, dtype = direction_output(out, batch, dtype)
        gen = as_rng(rng)
        core = compiled_core() if int(np.prod(batch)) >= COMPILED_MIN_SAMPLES else None
        if core is not None:
            return compiled_directions(core, self.packed(), n, batch, gen, dtype, out)
        theta = self.sample(batch, rng=gen)
        phi = (2.0 * np.pi) * gen.random(batch)
        d = scatter_directions(np.broadcast_to(n, batch + (3,)), theta, phi)
        return store_directions(out, d, dtype)

    # -- presentation -------------------------------------------------------------------
    def to_dict(self) -> dict:
        """A JSON-ready summary (no nodes)."""
        return {
            "method": self.method,
            "size": self.size,
            "dtype": self.dtype.name,
            "nbytes": self.nbytes,
            "theta_max_deg": math.degrees(self.theta_max),
        }

    def __repr__(self) -> str:
        src = getattr(self.source, "tissue", type(self.source).__name__)
        wl = getattr(self.source, "wavelength_nm", None)
        where = f"{src} {wl:g} nm" if wl is not None else str(src)
        return (f"LookupTable({where}, method={self.method!r}, T={self.size}, "
                f"{self.dtype.name}, {self.nbytes} bytes)")


register_packer(LookupTable, LookupTable.packed)
# A profile packs as its default table.
register_packer(Profile, lambda p: LookupTable.from_profile(p).packed())
