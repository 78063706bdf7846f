"""Mitsuba 3 ``tabphase``: the values phasedb writes and how Mitsuba reads them.

Mitsuba 3 (``src/phase/tabphase.cpp``) reads comma-separated phase-function values on
a regular grid of ``mu = cos theta`` from -1 to 1 (``mu = 1`` is forward scattering),
builds a ``ContinuousDistribution`` over [-1, 1] from them (``distr_1d.h``): the density
in ``mu`` is the piecewise-linear interpolant of the values, normalised by its
trapezoidal integral, and sampling inverts that interpolant's cumulative exactly (a
quadratic per interval); ``eval_pdf`` returns it times ``1 / (2 pi)`` per steradian.

Choice of values: a piecewise-linear density on a regular ``mu`` grid cannot follow the
profile's kinks at the measured angles, and the profile's forward bin (0-2.5 deg) is
only ``1 - cos 2.5 deg = 9.5e-4`` wide in ``mu``. phasedb starts from the dual-cell
averages of the profile's density (node ``j``'s value is the profile's probability in
``[mu_j - h/2, mu_j + h/2]`` divided by the cell width, so the linear-theta model's
integrable singularity at ``theta = 0`` is no obstacle) and adds the smallest
correction (see below for its form), relative to those values, that makes the encoded cumulative equal the
measured cumulative at *every measured angle* and the total exactly 1 (a weighted
minimum-norm solution of 14 linear equations, with non-negativity by an active set).
The model between the measured angles is ``"linear-mu"`` by default (constant radiance
per bin, finite at the forward direction).

Mitsuba's sampler solves the quadratic of an interval as ``t = (y0 - sqrt(y0^2 +
2 x (y1 - y0))) / (y0 - y1)`` unless ``y0 == y1`` exactly; for neighbours that differ in
the last bits (``|y1 - y0| / y0 ~ 1e-7``) this cancels catastrophically in 32-bit floats
and piles the samples of a whole interval onto its start (measured: errors up to 0.77 of
an interval in ``cos theta``). So the correction is one factor per measured bin for the
nodes inside it (with the ``"linear-mu"`` model they then carry bitwise *equal* values)
plus one free value per node whose cell holds a bin edge: sampled through Mitsuba, the
directions then agree with the re-implementation here to 2e-7 in ``cos theta``.

Beyond the last measured angle (62.5 deg) the values are **zero**: nothing was measured
there, and the constraint ``C(62.5 deg) = 1 = total`` leaves no probability beyond it
(the measured leak is at rounding level). Default size: 8001 values
(``h = 2.5e-4`` in ``mu``, about four grid intervals across the forward bin).
Values are written per steradian (``p(mu) / (2 pi)``), with 9 significant digits
(Mitsuba parses them into 32-bit floats).

Size check: a grid too coarse for the forward bins cannot meet the measured cumulative (the
correction then goes negative and is clipped); :func:`~phasedb.export.formats.export_profile`
re-reads every export with :class:`MitsubaTabphase` and refuses one whose cumulative strays
from the profile's model by more than :data:`MITSUBA_CDF_TOLERANCE` at any angle, or from the
measured cumulative by more than :data:`MITSUBA_MEASURED_TOLERANCE` at a measured angle. That re-reading is float64 arithmetic
on the float32 values; Mitsuba's own sampler works in float32, and its cdf at the measured
angles (found by inverting its sampler, ``tests/test_export_targets.py``) errs by up to a few
1e-6 more -- both are reported in ``docs/exports.md``.
"""

from __future__ import annotations

import numpy as np

from ..foundation.errors import DataFileError, ParameterError
from ..measured.profile import Profile
from ..foundation.geometry import sample_directions
from ..foundation.distribution import DistributionMixin
from ..foundation.numerics import (as_float, as_result, as_rng, check_probabilities,
                        theta_from_one_minus_cos)
from ..foundation.numerics import check_size as check_sample_size
from .sizes import check_size
from .target import ExportFormat, check_model_option

__all__ = ["MitsubaTabphase", "mitsuba_values", "write_mitsuba", "read_mitsuba", "theta_from_mu",
           "MITSUBA_CDF_TOLERANCE", "MITSUBA_MEASURED_TOLERANCE", "mitsuba_scene", "MITSUBA"]

#: Largest ``|C_encoded - C_model|`` over *all* angles an export may have, against the
#: profile's model between the measured angles (``cdf_error_sup``), read by the float64
#: re-implementation (:class:`MitsubaTabphase`): one percentage point of the cumulative.
#: The grid's piecewise-linear density cannot follow the model's steps at the bin edges, so
#: this error falls with the size, about as ``1 / M`` (epidermis 436 nm: 0.051 at 172 values,
#: 0.0035 at 1000, 0.0013 at 4001, 5.5e-4 at 8001; stratum corneum 546 nm, the narrowest
#: forward bin: 0.0093 at 8001). A grid can match the measured angles alone by alignment
#: (epidermis 436 nm at 172 values, 5 % off between them), so those are checked as well,
#: separately (:data:`MITSUBA_MEASURED_TOLERANCE`).
MITSUBA_CDF_TOLERANCE = 1e-2
#: Largest ``|C_encoded - C_i|`` at the measured angles themselves: good sizes reach 1e-9 to
#: 1e-8 (the 9-digit, float32 values); sizes whose grid cannot resolve the forward bins miss
#: by 1e-3 to 0.6.
MITSUBA_MEASURED_TOLERANCE = 1e-6


def theta_from_mu(mu):
    """``arccos(mu)`` without cancellation near ``mu = 1``: ``2 asin(sqrt((1 - mu) / 2))``."""
    return theta_from_one_minus_cos(1.0 - np.asarray(mu, dtype=np.float64))


# -- Mitsuba 3 tabphase ------------------------------------------------------------------------
class MitsubaTabphase(DistributionMixin):
    """Mitsuba 3's interpretation of a ``tabphase`` ``values`` list, re-implemented.

    As in ``tabphase.cpp`` and ``ContinuousDistribution`` (``distr_1d.h``): values
    ``y_j >= 0`` at ``mu_j = -1 + 2 j / (M - 1)``; density in ``mu`` piecewise linear
    between them, normalised by the trapezoidal integral; sampling inverts the cumulative
    exactly (quadratic per interval). Values are rounded to 32-bit floats as Mitsuba's
    scalar variants parse them; the arithmetic here is float64.

    Parameters
    ----------
    values : array_like, shape (M,), M >= 2
        Non-negative, not all zero.
    """

    def __init__(self, values):
        y = np.asarray(values, dtype=np.float32).astype(np.float64)
        if y.ndim != 1 or y.size < 2 or not np.all(np.isfinite(y)) or np.any(y < 0):
            raise ParameterError("tabphase values must be >= 2 finite non-negative numbers")
        self.values = y
        self.size = y.size
        self.mu_nodes = np.linspace(-1.0, 1.0, y.size)
        self.h = 2.0 / (y.size - 1)
        seg = 0.5 * (y[1:] + y[:-1]) * self.h
        total = float(np.sum(seg))
        if not total > 0:
            raise ParameterError("tabphase values integrate to zero; nothing to sample")
        self._y = y / total  # normalised density in mu
        self._F = np.concatenate([[0.0], np.cumsum(seg / total)])  # P(mu' <= mu_j)
        self._F[-1] = 1.0
        self.theta_max = float(np.pi)

    @property
    def mean_cosine(self) -> float:
        """``<cos theta>`` of the piecewise-linear density in ``mu``, exact (per interval)."""
        a, h = self.mu_nodes[:-1], self.h
        y0, y1 = self._y[:-1], self._y[1:]
        return float(np.sum(a * (y0 + y1) * h / 2 + y0 * h * h / 2 + (y1 - y0) * h * h / 3))

    def _interval(self, mu):
        """Index of the grid interval holding each ``mu`` (NaN maps to 0; callers mask it)."""
        x = np.where(np.isnan(mu), 0.0, (mu + 1.0) / self.h)
        return np.clip(x.astype(np.intp), 0, self.size - 2)

    def _cdf_mu(self, mu):
        """``P(cos Theta <= mu)``, exact for the piecewise-linear density."""
        mu = np.clip(np.asarray(mu, dtype=np.float64), -1.0, 1.0)
        k = self._interval(mu)
        t = mu - self.mu_nodes[k]
        y0, y1 = self._y[k], self._y[k + 1]
        return np.minimum(self._F[k] + y0 * t + 0.5 * (y1 - y0) / self.h * t * t, 1.0)

    def sample_mu(self, u):
        """``cos theta`` for uniforms ``u`` in [0, 1): Mitsuba's ``m_distr.sample(u)``."""
        u = np.asarray(u, dtype=np.float64)
        k = np.clip(np.searchsorted(self._F, u, side="right") - 1, 0, self.size - 2)
        x = u - self._F[k]  # probability into interval k
        y0, y1 = self._y[k], self._y[k + 1]
        h = self.h
        # Solve y0 s + (y1 - y0) s^2 / (2 h) = x for s in [0, h] (stable root).
        disc = np.sqrt(np.maximum(y0 * y0 + 2.0 * (y1 - y0) / h * x, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(y0 + disc > 0, 2.0 * x / (y0 + disc), 0.0)
        return np.clip(self.mu_nodes[k] + np.clip(s, 0.0, h), -1.0, 1.0)

    def cdf(self, theta):
        """Fraction scattered within ``theta`` (radians) of forward: ``P(mu >= cos theta)``."""
        theta, dtype = as_float(theta, "theta")
        out = 1.0 - self._cdf_mu(np.cos(np.clip(theta, 0.0, np.pi)))
        out = np.where(theta < 0, 0.0, np.where(theta >= np.pi, 1.0, out))
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def ppf(self, q):
        """Angle (radians) within which fraction ``q`` is scattered."""
        q, dtype = as_float(q, "q")
        check_probabilities(q)
        out = theta_from_mu(self.sample_mu(1.0 - np.where(np.isnan(q), 0.0, q)))
        return as_result(np.where(np.isnan(q), np.nan, out), dtype)

    def pdf(self, theta):
        """Density per steradian: the normalised interpolant over ``2 pi`` (``eval_pdf``)."""
        theta, dtype = as_float(theta, "theta")
        mu = np.cos(np.clip(theta, 0.0, np.pi))
        k = self._interval(mu)
        t = (mu - self.mu_nodes[k]) / self.h
        out = ((1 - t) * self._y[k] + t * self._y[k + 1]) / (2.0 * np.pi)
        inside = (theta >= 0) & (theta <= np.pi)
        return as_result(np.where(np.isnan(theta), np.nan, np.where(inside, out, 0.0)), dtype)

    def sample(self, size=None, *, rng=None):
        """Angles (radians) as Mitsuba draws them: ``arccos(m_distr.sample(u))``."""
        out = theta_from_mu(self.sample_mu(as_rng(rng).random(check_sample_size(size, bytes_per_item=24))))
        return out if out.ndim else out[()]

    def sample_directions(self, incident, size=None, *, rng=None):
        """Unit directions about ``incident`` (see :func:`phasedb.foundation.geometry.sample_directions`)."""
        return sample_directions(self, incident, size, rng=rng)


def _forward_mass_rows(mu_nodes, mu_points):
    """Matrix ``A`` with ``(A y)_r = int_{mu_r}^1 f`` for the piecewise-linear ``f`` of ``y``."""
    M = mu_nodes.size
    h = mu_nodes[1] - mu_nodes[0]
    A = np.zeros((mu_points.size, M))
    for r, m in enumerate(mu_points):
        k = int(np.clip(np.floor((m + 1.0) / h), 0, M - 2))
        t = m - mu_nodes[k]
        # Partial interval [m, mu_{k+1}]: int_t^h (y_k (1 - s/h) + y_{k+1} s/h) ds.
        b = (h * h - t * t) / (2.0 * h)
        A[r, k] += (h - t) - b
        A[r, k + 1] += b
        # Whole intervals above: trapezoid weights h/2 at both ends.
        A[r, k + 1: M - 1] += 0.5 * h
        A[r, k + 2: M] += 0.5 * h
    return A


def mitsuba_values(profile: Profile, size: int = 8001, *, model: str = "linear-mu") -> np.ndarray:
    """Mitsuba ``tabphase`` values (per steradian) for ``profile``; see the module docstring.

    Parameters
    ----------
    profile : Profile
    size : int, optional
        Number of values ``M`` (grid ``mu_j = -1 + 2 j / (M - 1)``), at least 3.
    model : {"linear-mu", "linear-theta"}, optional
        The profile's interpolation between measured angles for the starting cell
        averages; the measured cumulatives are matched exactly either way.

    Returns
    -------
    ndarray, shape (M,)
        Non-negative; ``values[-1]`` is the forward direction; zero beyond ``theta_max``.
    """
    M = check_size(size, "mitsuba", 3)
    p = profile.with_interpolation(model)
    mu = np.linspace(-1.0, 1.0, M)
    h = 2.0 / (M - 1)
    lo = np.clip(mu - 0.5 * h, -1.0, 1.0)
    hi = np.clip(mu + 0.5 * h, -1.0, 1.0)
    # Dual-cell averages: P(mu' in [lo, hi]) / (hi - lo), with P from the model's cdf.
    mass = p.cdf(theta_from_mu(lo)) - p.cdf(theta_from_mu(hi))
    y0 = np.maximum(mass / (hi - lo), 0.0)
    # Which measured bin each node's cell lies in; cells holding a bin edge are "boundary".
    mu_edges = np.cos(np.concatenate([[0.0], p.theta_upper]))  # decreasing: 1, cos 2.5, ...
    n_bins = p.theta_upper.size
    bin_lo = np.searchsorted(-mu_edges, -hi, side="left")  # bin of the cell's top
    bin_hi = np.searchsorted(-mu_edges, -lo, side="left")  # bin of the cell's bottom
    inside = (bin_lo == bin_hi) & (bin_lo >= 1) & (bin_lo <= n_bins) & (y0 > 0)
    bin_of = np.where(inside, bin_lo - 1, -1)
    if model == "linear-mu":
        # The model's density is constant within a bin: interior nodes get exactly that value,
        # so neighbours inside a bin stay bitwise equal (Mitsuba's sampler needs that;
        # see the module docstring).
        dens = p.bin_fractions() / (mu_edges[:-1] - mu_edges[1:])
        y0 = np.where(inside, dens[np.maximum(bin_of, 0)], y0)
    if p.theta_max < np.pi:
        # The first node at or above cos theta_max starts at zero: the values beyond are
        # zero, and a positive value there would interpolate probability into the interval
        # that holds theta_max, beyond it (up to 2e-5 of leak, which missed the measured
        # cumulative at sizes such as 4001 and 8000).
        edge = int(np.searchsorted(mu, np.cos(p.theta_max), side="left"))
        y0[edge] = 0.0
        inside[edge] = False
        bin_of[edge] = -1
    boundary = np.flatnonzero(~inside & (y0 > 0))
    # Unknowns: one relative factor per bin (interior nodes) and one value per boundary node.
    cols = [np.where(bin_of == b, y0, 0.0) for b in range(n_bins)]
    B = np.column_stack(cols + [np.eye(1, M, j).ravel() for j in boundary])
    wz = np.concatenate([np.ones(n_bins), y0[boundary]])  # corrections relative to the values
    A = _forward_mass_rows(mu, np.concatenate([np.cos(p.theta_upper), [-1.0]]))
    target = np.concatenate([p.cumulative, [1.0]])
    AB = A @ B
    active = np.ones(B.shape[1], dtype=bool)
    base = y0.copy()
    for _ in range(100):
        w2 = np.where(active, wz, 0.0) ** 2
        lam = np.linalg.lstsq((AB * w2) @ AB.T, target - A @ base, rcond=None)[0]
        y = base + B @ (w2 * (AB.T @ lam))
        neg = np.flatnonzero(y[boundary] < 0)
        if neg.size == 0:
            break
        # Boundary nodes that came out negative are fixed at 0 and the rest re-solved.
        active[n_bins + neg] = False
        base[boundary[neg]] = 0.0
    return np.maximum(y, 0.0) / (2.0 * np.pi)


def write_mitsuba(profile, size, **kw):
    values = mitsuba_values(profile, size, **kw)
    return ", ".join(f"{v:.9g}" for v in values)


def mitsuba_scene(values: str, mi, *, sigma_t_per_m: float = 1.0, albedo: float = 0.9,
                  resolution: int = 8, spp: int = 4) -> dict:
    """A small Mitsuba 3 scene (``mi.load_dict``) with the exported ``tabphase`` in a medium.

    A unit cube of homogeneous medium (``sigma_t`` in 1/scene unit, single-scattering
    ``albedo``) with the ``tabphase`` phase function, lit by a constant environment, seen by a
    perspective camera through a ``volpath`` integrator: the README recipe, rendered in the
    tests. The same scene in XML is in the README.

    Parameters
    ----------
    values : str
        The export's text (comma-separated values).
    mi : module
        ``mitsuba``, with a variant set (the camera transform is built by it).
    """
    return {
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": 16},
        "sensor": {
            "type": "perspective", "fov": 40,
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 4], target=[0, 0, 0],
                                                       up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": resolution, "height": resolution},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "light": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
        "cube": {
            "type": "cube",
            "bsdf": {"type": "null"},
            "interior": {
                "type": "homogeneous",
                "sigma_t": sigma_t_per_m,
                "albedo": albedo,
                "phase": {"type": "tabphase", "values": values},
            },
        },
    }


def read_mitsuba(text):
    parts = [s for s in text.replace(",", " ").split() if s]
    try:
        values = [float(s) for s in parts]
    except ValueError as exc:
        raise DataFileError(f"tabphase values: {exc}; expected comma-separated numbers") from None
    return MitsubaTabphase(values), {}


# -- MCX invcdf --------------------------------------------------------------------------------


#: The registry entry (:data:`phasedb.export.formats.EXPORT_FORMATS`): the values string is all
#: Mitsuba parses, so the metadata goes into a sidecar; peak memory measured with
#: /usr/bin/time at --size 262144.
MITSUBA = ExportFormat(
    "mitsuba", ".txt", 8001, write_mitsuba, read_mitsuba, ("model",),
    "Mitsuba 3 tabphase values string (per steradian, cos theta -1..1)",
    cdf_tolerance=MITSUBA_CDF_TOLERANCE, measured_tolerance=MITSUBA_MEASURED_TOLERANCE,
    self_describing=False, default_model="linear-mu", peak_bytes_per_value=520,
    check_options=check_model_option)
