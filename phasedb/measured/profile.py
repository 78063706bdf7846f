"""Profile: one measured (or reconstructed) cumulative scattering profile.

A profile holds, for one tissue at one wavelength, the cumulative fraction ``C_i`` of the
scattered radiation within polar angle ``theta_i`` of the forward direction, integrated over
solid angle and normalised at the last measured angle (docs/method.md section 2)::

    C(theta) = int_0^theta E(t) sin t dt / int_0^theta_max E(t) sin t dt

Between the measured points the cumulative is interpolated by a named method
(:data:`CDF_INTERPOLATIONS`), from ``C(0) = 0``:

``"linear-theta"`` (the default, the published choice)
    ``C`` linear in the angle between measured points. Its density per steradian,
    ``dC/dtheta / (2 pi sin theta)``, is infinite at ``theta = 0`` (integrably so).
``"linear-mu"``
    ``C`` linear in ``mu = cos theta`` between measured points: constant radiance per
    steradian within each bin, finite everywhere.

Beyond the last measured angle ``theta_max`` nothing was measured; the profile puts no
radiation there (``cdf = 1``, ``pdf = 0``). Any extension beyond is a model choice made
explicitly elsewhere, never here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..foundation.errors import ParameterError, unknown_name_error
from ..foundation.geometry import sample_directions
from ..foundation.distribution import DistributionMixin
from ..foundation.numerics import (as_float, as_result, as_rng, check_probabilities,
                        numeric_array, real_number,
                        check_size, lookup, one_minus_cos,
                        theta_from_one_minus_cos)

__all__ = ["Profile", "ProfileTable", "CDF_INTERPOLATIONS", "SOURCES", "BinFractions",
           "PROFILE_INTERPRETATION"]

#: What the profiles of a database are and how phasedb uses them (docs/method.md section
#: 2.1). Recorded in every database's provenance (``interpretation``), shown by
#: ``phasedb info/query --json`` and carried by every export's metadata.
PROFILE_INTERPRETATION = (
    "Each profile is the angular distribution of the light transmitted through a thin "
    "tissue sample under perpendicular irradiation (a cumulative over solid angle, which "
    "includes the multiple scattering inside the sample). phasedb uses these profiles as "
    "phase functions, the modelling choice of Baranoski, Krishnaswamy and Kimmel; they are "
    "not measured single-scattering phase functions."
)

#: What a profile's numbers are: read from a measurement, reconstructed between measured
#: wavelengths, produced outside them by an explicit extrapolation policy, or reconstructed
#: at a stored wavelength by the PCA model of a database that kept only the model (lossy:
#: the profile carries its recorded ``reconstruction_error_pct``).
SOURCES = ("measured", "interpolated", "extrapolated", "model")


class _LinearTheta:
    """C linear in theta between nodes. ``x(theta) = theta``."""

    name = "linear-theta"

    @staticmethod
    def coordinate(theta):
        return theta

    @staticmethod
    def inverse(x):
        return x

    @staticmethod
    def density_per_sr(slope_per_x, theta):
        # dC/dtheta = slope; per steradian divide by 2 pi sin theta.
        with np.errstate(divide="ignore"):
            return slope_per_x / (2.0 * np.pi * np.sin(theta))


class _LinearMu:
    """C linear in mu between nodes. ``x(theta) = 1 - cos theta`` (increasing, no cancellation)."""

    name = "linear-mu"

    @staticmethod
    def coordinate(theta):
        return one_minus_cos(theta)

    @staticmethod
    def inverse(x):
        return theta_from_one_minus_cos(x)

    @staticmethod
    def density_per_sr(slope_per_x, theta):
        # dC/dmu = slope; per steradian divide by 2 pi.
        return slope_per_x / (2.0 * np.pi) + 0.0 * theta


#: Registry of interpolation methods for the cumulative between measured angles.
CDF_INTERPOLATIONS: Mapping[str, object] = MappingProxyType(
    {m.name: m for m in (_LinearTheta, _LinearMu)}
)


class BinFractions(np.ndarray):
    """A profile's measured bin fractions, shape (m,): an array that is also the method.

    ``profile.bin_fractions(edges)`` is the method of the distribution interface (exact
    probabilities of any bins in radians, under the profile's interpolation);
    ``profile.bin_fractions()`` the measured fractions as a plain array. Read without a
    call, ``profile.bin_fractions`` is still that array (as it was when it was a property).
    Arithmetic on it gives plain arrays.
    """

    def __new__(cls, values, profile):
        obj = np.asarray(values, dtype=np.float64).view(cls)
        obj._profile = profile
        return obj

    def __array_finalize__(self, obj):
        self._profile = getattr(obj, "_profile", None)

    def __array_wrap__(self, array, context=None, return_scalar=False):
        out = np.asarray(array).view(np.ndarray)
        return out[()] if return_scalar else out

    def __call__(self, edges=None):
        if edges is None:
            return np.array(self, dtype=np.float64).view(np.ndarray)
        return DistributionMixin.bin_fractions(self._profile, edges)


def _readonly(a):
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def _error_pct(value, name: str) -> float:
    """An error estimate in percentage points: a number >= 0 (NaN: not known)."""
    v = real_number(value, name)
    if not (math.isnan(v) or 0.0 <= v < math.inf):
        raise ParameterError(f"{name} must be a finite number >= 0 (or NaN: unknown), got {value!r}")
    return v


class Profile(DistributionMixin):
    """A validated cumulative scattering profile of one tissue at one wavelength.

    Parameters
    ----------
    tissue : str
        Tissue name, e.g. ``"epidermis"``.
    wavelength_nm : float
        Wavelength in nanometres (finite, positive).
    theta_upper_deg : array_like, shape (m,)
        Upper edges of the angular bins in degrees, strictly increasing in (0, 180].
    cumulative : array_like, shape (m,)
        Cumulative fraction within each upper edge, in [0, 1], non-decreasing, last
        exactly 1.
    source : {"measured", "interpolated", "extrapolated", "model"}, optional
        Where the numbers come from (:data:`SOURCES`).
    estimated_error_pct : float or None, optional
        For reconstructed profiles: the estimated RMS error of the bin fractions, in
        percentage points (from leave-one-wavelength-out cross-validation).
    reconstruction_error_pct : float or None, optional
        For ``source="model"``: the largest absolute difference between this cumulative and
        the raw profile it replaced, recorded when the database was built, percentage
        points.
    interpolation : str, optional
        How :meth:`cdf`, :meth:`ppf` and :meth:`pdf` interpolate between the measured angles;
        a key of :data:`CDF_INTERPOLATIONS`. Default ``"linear-theta"`` (published).
    provenance : mapping, optional
        Citation and other metadata, carried along unchanged.

    Examples
    --------
    >>> p = Profile("demo", 500.0, [30.0, 60.0], [0.25, 1.0])
    >>> p.bin_fractions().tolist()
    [0.25, 0.75]
    >>> float(p.cdf(np.radians(15.0)))
    0.125
    >>> float(np.degrees(p.ppf(0.625)))
    45.0
    """

    def __init__(
        self,
        tissue: str,
        wavelength_nm: float,
        theta_upper_deg,
        cumulative,
        *,
        source: str = "measured",
        estimated_error_pct: float | None = None,
        reconstruction_error_pct: float | None = None,
        interpolation: str = "linear-theta",
        provenance: Mapping | None = None,
    ):
        if not isinstance(tissue, str) or not tissue:
            raise ParameterError(f"tissue must be a non-empty string, got {tissue!r}")
        wavelength_nm = real_number(wavelength_nm, "wavelength_nm")
        if not (math.isfinite(wavelength_nm) and wavelength_nm > 0):
            raise ParameterError(
                f"wavelength_nm must be finite and positive, got {wavelength_nm!r}"
            )
        theta = numeric_array(theta_upper_deg, "theta_upper_deg").astype(np.float64)
        cum = numeric_array(cumulative, "cumulative").astype(np.float64)
        if theta.ndim != 1 or cum.shape != theta.shape or theta.size == 0:
            raise ParameterError(
                "theta_upper_deg and cumulative must be 1-d arrays of the same non-zero "
                f"length, got shapes {theta.shape} and {cum.shape}"
            )
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(cum))):
            raise ParameterError(
                f"{tissue} at {wavelength_nm:g} nm: angles and cumulative must be finite"
            )
        if theta[0] <= 0 or theta[-1] > 180 or np.any(np.diff(theta) <= 0):
            raise ParameterError(
                f"{tissue} at {wavelength_nm:g} nm: theta_upper_deg must increase strictly "
                f"within (0, 180] degrees, got {theta.tolist()}"
            )
        if cum[0] < 0 or np.any(np.diff(cum) < 0) or cum[-1] != 1.0:
            raise ParameterError(
                f"{tissue} at {wavelength_nm:g} nm: cumulative must be non-decreasing from "
                f">= 0 and end at exactly 1, got {cum.tolist()}"
            )
        if source not in SOURCES:
            raise unknown_name_error("profile source", source, SOURCES)
        if estimated_error_pct is not None:
            estimated_error_pct = _error_pct(estimated_error_pct, "estimated_error_pct")
        if reconstruction_error_pct is not None:
            reconstruction_error_pct = _error_pct(reconstruction_error_pct, "reconstruction_error_pct")
        self._method = lookup(CDF_INTERPOLATIONS, interpolation, "cdf interpolation")
        self.tissue = tissue
        self.wavelength_nm = wavelength_nm
        self.theta_upper_deg = _readonly(theta)
        self.cumulative = _readonly(cum)
        self.source = source
        self.estimated_error_pct = estimated_error_pct
        self.reconstruction_error_pct = reconstruction_error_pct
        self.interpolation = interpolation
        self.provenance = MappingProxyType(dict(provenance or {}))
        # Interpolation nodes including the origin C(0) = 0.
        self._theta_nodes = np.concatenate([[0.0], np.radians(theta)])
        self._cum_nodes = np.concatenate([[0.0], cum])
        self._x_nodes = self._method.coordinate(self._theta_nodes)

    @classmethod
    def _rows(cls, tissues, wavelengths_nm, theta_upper_deg, cumulative, *,
              source: str = "measured", provenance: Mapping | None = None) -> list:
        """Profiles of the rows of ``cumulative`` on one angular grid, built in bulk.

        The same profiles as ``[Profile(t, w, theta_upper_deg, row, source=source,
        provenance=provenance) for ...]`` (the same attribute values, bit for bit), for
        readers of many profiles at a time: the rows are checked all at once, and the
        angles, their nodes and the provenance are shared (read-only) instead of copied per
        profile. If anything fails the check, every row goes through ``__init__``, which
        raises its usual error.

        Parameters
        ----------
        tissues : sequence of str, length n
        wavelengths_nm : array_like, shape (n,)
        theta_upper_deg : array_like, shape (m,)
        cumulative : array_like, shape (n, m)
        source, provenance
            As for :class:`Profile`, the same for every row.

        Returns
        -------
        list of Profile, length n
        """
        tissues = list(tissues)
        w = np.asarray(wavelengths_nm, dtype=np.float64)
        theta = np.asarray(theta_upper_deg, dtype=np.float64)
        cum = np.asarray(cumulative, dtype=np.float64)
        n = len(tissues)
        if w.shape != (n,) or cum.ndim < 1 or cum.shape[0] != n:
            raise ParameterError(
                f"{n} tissue names need wavelengths_nm of shape ({n},) and cumulative of "
                f"{n} rows, got shapes {w.shape} and {cum.shape}"
            )
        ok = (
            source in SOURCES and theta.ndim == 1 and theta.size > 0
            and cum.shape == (n, theta.size)
            and all(isinstance(t, str) and t for t in tissues)
            and bool(np.all(np.isfinite(w)) and np.all(w > 0))
            and bool(np.all(np.isfinite(theta)) and np.all(np.isfinite(cum)))
            and theta[0] > 0 and theta[-1] <= 180 and not np.any(np.diff(theta) <= 0)
            and not np.any(cum[:, 0] < 0) and not np.any(np.diff(cum, axis=1) < 0)
            and bool(np.all(cum[:, -1] == 1.0))
        )
        if not ok:
            return [cls(t, wi, theta_upper_deg, row, source=source, provenance=provenance)
                    for t, wi, row in zip(tissues, wavelengths_nm, cumulative)]
        method = CDF_INTERPOLATIONS["linear-theta"]
        theta_nodes = np.concatenate([[0.0], np.radians(theta)])
        x_nodes = method.coordinate(theta_nodes)
        cum_nodes = np.zeros((n, theta.size + 1))
        cum_nodes[:, 1:] = cum
        for a in (theta_nodes, x_nodes, cum_nodes):
            a.setflags(write=False)
        shared = {
            "_method": method, "theta_upper_deg": _readonly(theta), "source": source,
            "estimated_error_pct": None, "reconstruction_error_pct": None,
            "interpolation": method.name, "provenance": MappingProxyType(dict(provenance or {})),
            "_theta_nodes": theta_nodes, "_x_nodes": x_nodes,
        }
        out = []
        for tissue, wavelength_nm, nodes in zip(tissues, w.tolist(), cum_nodes):
            p = cls.__new__(cls)
            p.__dict__.update(shared, tissue=tissue, wavelength_nm=wavelength_nm,
                              cumulative=nodes[1:], _cum_nodes=nodes)
            out.append(p)
        return out

    # -- derived quantities -------------------------------------------------------------
    @property
    def theta_upper(self) -> np.ndarray:
        """Upper bin edges in radians, shape (m,)."""
        return self._theta_nodes[1:].copy()

    @property
    def theta_lower_deg(self) -> np.ndarray:
        """Lower bin edges in degrees, shape (m,): 0, then the previous upper edges."""
        return np.concatenate([[0.0], self.theta_upper_deg[:-1]])

    @property
    def theta_max(self) -> float:
        """The last measured angle in radians; nothing is scattered beyond it."""
        return float(self._theta_nodes[-1])

    @property
    def bin_fractions(self) -> BinFractions:
        """Bin probabilities: ``bin_fractions()`` the measured ones, ``bin_fractions(edges)`` any.

        ``bin_fractions()``: shape (m,), ``F_0 = C_0, F_i = C_i - C_(i-1)``.
        ``bin_fractions(edges)``: exact probabilities of the bins ``[edges[i], edges[i+1])``
        (radians) under the interpolation, as every distribution has. Uncalled it reads as
        the measured array (see :class:`BinFractions`).
        """
        return BinFractions(np.diff(self._cum_nodes), self)

    @property
    def mean_cosine(self) -> float:
        """Mean cosine ``<cos theta>`` over the measured range under the interpolation, exact.

        For ``linear-theta`` each bin contributes ``slope * (sin b - sin a)``; for
        ``linear-mu`` it contributes ``F_i * (cos a + cos b) / 2``.
        """
        a, b = self._theta_nodes[:-1], self._theta_nodes[1:]
        f = self.bin_fractions()
        if self._method is _LinearTheta:
            terms = f * (np.sin(b) - np.sin(a)) / (b - a)
        else:
            terms = f * 0.5 * (np.cos(a) + np.cos(b))
        return float(np.sum(terms))

    def with_interpolation(self, interpolation: str) -> "Profile":
        """The same measured points with another cdf interpolation method."""
        return self._replace(interpolation=interpolation)

    def _replace(self, **changes) -> "Profile":
        kw = dict(
            tissue=self.tissue,
            wavelength_nm=self.wavelength_nm,
            theta_upper_deg=self.theta_upper_deg,
            cumulative=self.cumulative,
            source=self.source,
            estimated_error_pct=self.estimated_error_pct,
            reconstruction_error_pct=self.reconstruction_error_pct,
            interpolation=self.interpolation,
            provenance=self.provenance,
        )
        kw.update(changes)
        return Profile(**kw)

    # -- distribution interface ---------------------------------------------------------
    def cdf(self, theta):
        """Fraction scattered within ``theta`` (radians) of the forward direction.

        Parameters
        ----------
        theta : array_like
            Polar angles in radians; values below 0 give 0, beyond ``theta_max`` give 1,
            NaN gives NaN.

        Returns
        -------
        ndarray of float64, same shape as ``theta``
        """
        theta, dtype = as_float(theta, "theta")
        x = self._method.coordinate(np.clip(theta, 0.0, self.theta_max))
        out = np.interp(x, self._x_nodes, self._cum_nodes)
        out = np.where(theta < 0, 0.0, out)
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def ppf(self, q):
        """Inverse of :meth:`cdf`: the smallest angle (radians) whose cdf reaches ``q``.

        Parameters
        ----------
        q : array_like
            Probabilities in [0, 1]; ``ppf(0) = 0`` and ``ppf(1) = theta_max``.

        Returns
        -------
        ndarray of float64, same shape as ``q``

        Raises
        ------
        ParameterError
            If any finite ``q`` lies outside [0, 1]. NaN gives NaN.
        """
        q, dtype = as_float(q, "q")
        check_probabilities(q)
        c = self._cum_nodes
        # Segment k spans nodes k-1, k with c[k-1] < q <= c[k]; empty bins are skipped
        # because side="left" finds the first node reaching q.
        k = np.clip(np.searchsorted(c, q, side="left"), 1, c.size - 1)
        c0, c1 = c[k - 1], c[k]
        x0, x1 = self._x_nodes[k - 1], self._x_nodes[k]
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(c1 > c0, (q - c0) / (c1 - c0), 0.0)
        x = np.where(t >= 1.0, x1, x0 + np.clip(t, 0.0, 1.0) * (x1 - x0))
        theta = np.minimum(self._method.inverse(x), self.theta_max)
        return as_result(np.where(np.isnan(q), np.nan, theta), dtype)

    def pdf(self, theta):
        """Density per steradian at ``theta`` (radians), shape of ``theta``.

        Integrates to 1 over the sphere: ``int pdf 2 pi sin theta dtheta = 1``. Zero beyond
        ``theta_max`` and below 0; at ``theta = 0`` it is infinite for ``linear-theta``.
        """
        theta, dtype = as_float(theta, "theta")
        slope = self._slope(theta)
        dens = self._method.density_per_sr(slope, theta)
        inside = (theta >= 0) & (theta <= self.theta_max)
        out = np.where(inside, dens, 0.0)
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def _slope(self, theta):
        """``dC/dx`` of the segment holding each ``theta`` (``x`` the interpolation coordinate)."""
        nodes = self._theta_nodes
        k = np.clip(np.searchsorted(nodes, theta, side="right"), 1, nodes.size - 1)
        return (self._cum_nodes[k] - self._cum_nodes[k - 1]) / (
            self._x_nodes[k] - self._x_nodes[k - 1]
        )

    def pdf_theta(self, theta):
        """Density in theta (per radian), ``dC/dtheta``; integrates to 1 over ``[0, theta_max]``.

        ``linear-theta``: the bin's constant slope (finite at ``theta = 0``, where :meth:`pdf`
        per steradian is infinite). ``linear-mu``: ``dC/dmu * sin theta``.
        """
        theta, dtype = as_float(theta, "theta")
        slope = self._slope(theta)
        if self._method is _LinearMu:
            slope = slope * np.sin(np.clip(theta, 0.0, np.pi))
        inside = (theta >= 0) & (theta <= self.theta_max)
        return as_result(np.where(np.isnan(theta), np.nan, np.where(inside, slope, 0.0)), dtype)

    def sample(self, size=None, *, rng=None):
        """Draw polar angles (radians) by inverse transform: ``ppf(xi)``, ``xi ~ U[0, 1)``.

        Parameters
        ----------
        size : int or tuple of int, optional
            Output shape; None gives a scalar array.
        rng : None, int or numpy.random.Generator
            Passed to ``numpy.random.default_rng``.
        """
        return self.ppf(as_rng(rng).random(check_size(size, bytes_per_item=24)))

    def sample_directions(self, incident, size=None, *, rng=None):
        """Unit directions scattered about ``incident``: theta from :meth:`sample`, phi uniform.

        Through :func:`phasedb.foundation.geometry.sample_directions` (the foundation's geometry).

        Parameters
        ----------
        incident : array_like, shape (..., 3)
        size : int or tuple of int, optional
            Batch shape, broadcast with ``incident.shape[:-1]``.
        rng : None, int or numpy.random.Generator

        Returns
        -------
        ndarray, shape (batch) + (3,)
        """
        return sample_directions(self, incident, size, rng=rng)

    # -- presentation -------------------------------------------------------------------
    def to_dict(self) -> dict:
        """A JSON-ready description (angles in degrees, fractions in [0, 1])."""
        return {
            "tissue": self.tissue,
            "wavelength_nm": self.wavelength_nm,
            "source": self.source,
            "estimated_error_pct": self.estimated_error_pct,
            "reconstruction_error_pct": self.reconstruction_error_pct,
            "interpolation": self.interpolation,
            "theta_upper_deg": self.theta_upper_deg.tolist(),
            "cumulative": self.cumulative.tolist(),
            "bin_fractions": self.bin_fractions().tolist(),
            "mean_cosine": self.mean_cosine,
        }

    def __repr__(self) -> str:
        return (
            f"Profile({self.tissue!r}, {self.wavelength_nm:g} nm, source={self.source!r}, "
            f"{self.theta_upper_deg.size} bins to {self.theta_upper_deg[-1]:g} deg)"
        )

    def __eq__(self, other) -> bool:
        if not isinstance(other, Profile):
            return NotImplemented
        return (
            self.tissue == other.tissue
            and self.wavelength_nm == other.wavelength_nm
            and np.array_equal(self.theta_upper_deg, other.theta_upper_deg)
            and np.array_equal(self.cumulative, other.cumulative)
            and self.source == other.source
            and self.interpolation == other.interpolation
        )

    __hash__ = None


@dataclass(frozen=True, eq=False)
class ProfileTable:
    """Many profiles on one angular grid with one provenance (one measurement file), held as
    arrays: no object per profile until one is asked for.

    A build groups, checks and fits rows of numbers; only a reader that wants
    :class:`Profile` objects pays for them (:meth:`profiles`). Row ``k`` is the profile of
    ``names[codes[k]]`` at ``wavelength_nm[k]``. The arrays are read-only.

    Attributes
    ----------
    names : tuple of str
        The distinct tissue names, in order of their first row.
    codes : ndarray of intp, shape (n,)
        Each row's index into ``names``.
    wavelength_nm : ndarray, shape (n,)
    theta_upper_deg : ndarray, shape (m,)
        Upper bin edges in degrees, strictly increasing in (0, 180].
    cumulative : ndarray, shape (n, m)
        Valid cumulative profiles (non-decreasing from >= 0, last exactly 1).
    source : str
        As :class:`Profile` (:data:`SOURCES`), the same for every row.
    provenance : mapping
        As :class:`Profile`, the same for every row.
    """

    names: tuple
    codes: np.ndarray
    wavelength_nm: np.ndarray
    theta_upper_deg: np.ndarray
    cumulative: np.ndarray
    source: str = "measured"
    provenance: Mapping = None

    def __post_init__(self):
        n = len(self.codes)
        for key in ("codes", "wavelength_nm", "theta_upper_deg", "cumulative"):
            a = np.array(getattr(self, key), dtype=np.intp if key == "codes" else np.float64)
            a.setflags(write=False)
            object.__setattr__(self, key, a)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "provenance", MappingProxyType(dict(self.provenance or {})))
        if (self.codes.shape != (n,) or self.wavelength_nm.shape != (n,)
                or self.cumulative.shape != (n, self.theta_upper_deg.size)
                or (n and not 0 <= self.codes.min() <= self.codes.max() < len(self.names))):
            raise ParameterError(
                f"a table of {n} rows needs {n} codes into its {len(self.names)} names, {n} "
                f"wavelengths and {n} rows of {self.theta_upper_deg.size} bins, got shapes "
                f"{self.codes.shape}, {self.wavelength_nm.shape} and {self.cumulative.shape}"
            )

    def __len__(self) -> int:
        return len(self.codes)

    @property
    def tissues(self) -> list:
        """Each row's tissue name, length n."""
        return [self.names[c] for c in self.codes.tolist()]

    def profiles(self) -> list:
        """The rows as :class:`Profile` objects, in order (built in bulk, checked)."""
        return Profile._rows(self.tissues, self.wavelength_nm, self.theta_upper_deg,
                             self.cumulative, source=self.source, provenance=self.provenance)

    @classmethod
    def of_profiles(cls, profiles) -> list:
        """Tables holding ``profiles`` in order: one per run of consecutive profiles that
        share their angles, source and provenance (one per file read by
        :func:`phasedb.measured.loader.load_csv`)."""
        tables, run = [], []

        def close():
            if run:
                first = run[0]
                names = list(dict.fromkeys(p.tissue for p in run))
                code = {t: i for i, t in enumerate(names)}
                tables.append(cls(names, [code[p.tissue] for p in run],
                                  [p.wavelength_nm for p in run], first.theta_upper_deg,
                                  np.stack([p.cumulative for p in run]), first.source,
                                  first.provenance))
                run.clear()

        for p in profiles:
            if run and not (p.source == run[0].source and _same_grid(p, run[0])
                            and (p.provenance is run[0].provenance
                                 or dict(p.provenance) == dict(run[0].provenance))):
                close()
            run.append(p)
        close()
        return tables


def _same_grid(p: Profile, q: Profile) -> bool:
    return p.theta_upper_deg is q.theta_upper_deg or np.array_equal(p.theta_upper_deg,
                                                                    q.theta_upper_deg)
