"""The virtual goniometer: sampled angles binned like the measurements (docs/method.md section 7).

A :class:`Goniometer` has angular bins (by default the 13 measurement bins ``[0, 2.5]``,
``[2.5, 7.5]``, ..., ``[57.5, 62.5]`` degrees). It turns a set of sampled polar angles into
bin fractions, compares them with measured fractions (per-bin relative error in percent),
and converts fractions into the BTDF in the plane of incidence,

    f_i = F_i / (dOmega_i cos theta_i),    dOmega_i = 2 pi (cos a_i - cos b_i)   [1/sr],

with ``dOmega_i`` the solid angle of bin ``i``'s ring and ``theta_i`` its centre: 0 for a
bin that starts at the forward direction (a cone about it, as bin 0 of the data, whose
centre is the pole; docs/method.md section 7), the midpoint otherwise (``5 i`` degrees for the default bins).

Bin convention (as ``numpy.histogram``): ``[e_i, e_(i+1))``, the last bin closed. Samples
outside ``[e_0, e_m]`` (a sampler that reaches beyond the last measured angle, such as HG) are
discarded, as published, and the discarded share is reported; fractions are over the kept
samples.

Noise floor: with ``N`` kept samples and bin probabilities ``p_i`` the counts are
multinomial; the relative error of bin ``i`` has standard deviation
``sigma_i = sqrt(p_i (1 - p_i) / N) / p_i``. An unbiased sampler's expected average error
over the bins is ``sqrt(2 / pi) mean(sigma_i)`` (the mean of a half-normal), and its
expected maximum is ``int_0^inf [1 - prod_i erf(x / (sigma_i sqrt 2))] dx`` (independent
normal bins; the multinomial's weak negative correlations are neglected).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..foundation.errors import ParameterError
from ..foundation.numerics import numeric_array

__all__ = [
    "Goniometer",
    "Measurement",
    "NoiseFloor",
    "MEASUREMENT_EDGES_DEG",
    "noise_floor",
    "relative_error_pct",
]

#: Edges of the 13 measurement bins of Bruls and van der Leun (1984), degrees.
MEASUREMENT_EDGES_DEG = np.concatenate([[0.0], 2.5 + 5.0 * np.arange(13)])
MEASUREMENT_EDGES_DEG.setflags(write=False)


@dataclass(frozen=True)
class NoiseFloor:
    """Expected per-bin relative error of an unbiased sampler with ``n`` samples.

    Attributes
    ----------
    n : int
        Number of (kept) samples.
    sigma_pct : ndarray, shape (m,)
        Standard deviation of each bin's relative error, percent.
    expected_avg_pct : float
        Expected average over bins of ``|F_hat - p| / p``, percent.
    expected_max_pct : float
        Expected maximum over bins, percent.
    """

    n: int
    sigma_pct: np.ndarray
    expected_avg_pct: float
    expected_max_pct: float

    def to_dict(self) -> dict:
        return {
            "n": self.n,
            "sigma_pct": self.sigma_pct.tolist(),
            "expected_avg_pct": self.expected_avg_pct,
            "expected_max_pct": self.expected_max_pct,
        }


def noise_floor(p, n) -> NoiseFloor:
    """The Monte Carlo noise floor of per-bin relative errors (see the module docstring).

    Parameters
    ----------
    p : array_like, shape (m,)
        Bin probabilities (zeros are skipped: their relative error is undefined).
    n : int
        Number of samples binned.
    """
    p = numeric_array(p, "p").astype(np.float64)
    if np.any(np.isnan(p)) or np.any(p < 0) or np.any(p > 1):
        raise ParameterError(f"noise_floor: p must be bin probabilities in [0, 1], got {p.tolist()!r:.80}")
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise ParameterError(f"noise_floor needs n >= 1 samples (an integer), got {n!r}")
    pos = p > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.where(pos, np.sqrt(p * (1.0 - p) / n) / p, np.nan)
    s = sigma[pos]
    if s.size == 0:
        return NoiseFloor(int(n), sigma * 100.0, math.nan, math.nan)
    avg = math.sqrt(2.0 / math.pi) * float(np.mean(s))
    from scipy import integrate, special

    def tail(x):
        return 1.0 - float(np.prod(special.erf(x / (s * math.sqrt(2.0)))))

    top = float(s.max()) * 12.0
    mx, _ = integrate.quad(tail, 0.0, top, limit=200, epsabs=1e-12 * top)
    return NoiseFloor(int(n), sigma * 100.0, 100.0 * avg, 100.0 * mx)


def relative_error_pct(fractions, reference) -> np.ndarray:
    """Per-bin ``|F - F_ref| / F_ref * 100``; NaN where ``F_ref == 0``. Shape (m,)."""
    f = np.asarray(fractions, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    if f.shape != r.shape:
        raise ParameterError(
            f"fractions and reference must have the same shape, got {f.shape} and {r.shape}"
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(r > 0, np.abs(f - r) / r * 100.0, np.nan)


@dataclass(frozen=True)
class Measurement:
    """What the goniometer read from a set of sampled angles.

    Attributes
    ----------
    counts : ndarray of int64, shape (m,)
        Samples per bin.
    n_total : int
        All samples given.
    n_kept : int
        Samples inside ``[e_0, e_m]``.
    fractions : ndarray, shape (m,)
        ``counts / n_kept``.
    btdf_per_sr : ndarray, shape (m,)
        The BTDF of the fractions, 1/sr.
    """

    counts: np.ndarray
    n_total: int
    n_kept: int
    fractions: np.ndarray
    btdf_per_sr: np.ndarray = field(repr=False)

    @property
    def discarded_share(self) -> float:
        """Fraction of the samples outside the bins (beyond the last measured angle)."""
        return (self.n_total - self.n_kept) / self.n_total if self.n_total else 0.0


class Goniometer:
    """Angular bins, binning of sampled angles, BTDF and errors against measured fractions.

    Parameters
    ----------
    edges_deg : array_like, shape (m + 1,), optional
        Increasing bin edges in degrees within [0, 180]; default
        :data:`MEASUREMENT_EDGES_DEG` (the 13 measurement bins).

    Examples
    --------
    >>> g = Goniometer()
    >>> g.centres_deg[:3].tolist()
    [0.0, 5.0, 10.0]
    >>> m = g.measure(np.radians([1.0, 1.0, 4.0, 70.0]))
    >>> m.counts[:3].tolist(), m.discarded_share
    ([2, 1, 0], 0.25)
    """

    def __init__(self, edges_deg=None):
        e = MEASUREMENT_EDGES_DEG if edges_deg is None else edges_deg
        e = np.array(e, dtype=np.float64)
        if e.ndim != 1 or e.size < 2 or not np.all(np.isfinite(e)):
            raise ParameterError(
                f"edges_deg must be a finite 1-d array of at least 2 edges, got {edges_deg!r}"
            )
        if e[0] < 0 or e[-1] > 180 or not np.all(np.diff(e) > 0):
            raise ParameterError(
                f"edges_deg must increase strictly within [0, 180] degrees, got {e.tolist()}"
            )
        e.setflags(write=False)
        self.edges_deg = e
        self.edges = np.radians(e)
        self.edges.setflags(write=False)
        mid = 0.5 * (e[:-1] + e[1:])
        if e[0] == 0:
            mid[0] = 0.0  # a cone about the forward direction: its centre is the pole
        self.centres_deg = mid
        a, b = self.edges[:-1], self.edges[1:]
        # 2 pi (cos a - cos b) = 4 pi (sin^2(b/2) - sin^2(a/2)), without cancellation.
        self.solid_angles_sr = 4.0 * np.pi * (np.sin(0.5 * b) ** 2 - np.sin(0.5 * a) ** 2)
        # Search edges: the last one nudged up so that theta == e_m falls in the last bin.
        self._search = self.edges.copy()
        self._search[-1] = np.nextafter(self._search[-1], np.inf)

    @property
    def bins_deg(self) -> np.ndarray:
        """Bins as ``(lower, upper)`` pairs in degrees, shape (m, 2)."""
        return np.stack([self.edges_deg[:-1], self.edges_deg[1:]], axis=1)

    @property
    def n_bins(self) -> int:
        return self.edges.size - 1

    def counts(self, theta) -> tuple[np.ndarray, int]:
        """Samples per bin and the number of samples given.

        Parameters
        ----------
        theta : array_like
            Sampled polar angles in radians (any shape; flattened). NaN is refused.

        Returns
        -------
        counts : ndarray of int64, shape (m,)
        n_total : int
        """
        theta = np.asarray(theta, dtype=np.float64).ravel()
        idx = np.searchsorted(self._search, theta, side="right")
        # idx 0: below e_0; 1..m: bins; m+1: beyond e_m (NaN sorts there too).
        full = np.bincount(idx, minlength=self.n_bins + 2)
        if full[-1] and np.isnan(theta).any():
            raise ParameterError("sampled angles contain NaN; a sampler must never return NaN")
        return full[1:-1].astype(np.int64), int(theta.size)

    def measure(self, theta) -> Measurement:
        """Bin sampled angles (radians): counts, kept share, fractions and BTDF."""
        c, n = self.counts(theta)
        kept = int(c.sum())
        with np.errstate(invalid="ignore", divide="ignore"):
            f = c / kept if kept else np.full(self.n_bins, np.nan)
        return Measurement(c, n, kept, f, self.btdf(f))

    def btdf(self, fractions) -> np.ndarray:
        """BTDF ``F_i / (dOmega_i cos theta_i)`` in 1/sr, shape (m,).

        NaN for a bin centred at or beyond 90 degrees (no transmitted radiance there).
        """
        f = np.asarray(fractions, dtype=np.float64)
        if f.shape != (self.n_bins,):
            raise ParameterError(
                f"fractions must have shape ({self.n_bins},) for these bins, got {f.shape}"
            )
        cos_c = np.cos(np.radians(self.centres_deg))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(cos_c > 0, f / (self.solid_angles_sr * cos_c), np.nan)

    def expected_fractions(self, dist) -> tuple[np.ndarray, float]:
        """A distribution's exact bin fractions among kept samples, and its kept share.

        Uses ``dist.bin_fractions(edges)``, which every phasedb distribution has (exact,
        also for the discrete ``"published"`` table); an object from elsewhere with only a
        ``cdf`` (scipy.stats style) gets differences of its cdf at the edges. The
        fractions are renormalised over the bins, as the goniometer discards samples
        outside them.

        Returns
        -------
        fractions : ndarray, shape (m,)
        kept_share : float
            Probability that a sample lands inside the bins.
        """
        if hasattr(dist, "bin_fractions"):
            p = np.asarray(dist.bin_fractions(self.edges), dtype=np.float64)
        else:
            c = np.asarray(dist.cdf(self.edges), dtype=np.float64)
            if self.edges[0] == 0:
                c = c.copy()
                c[0] = 0.0
            p = np.diff(c)
        p = np.clip(p, 0.0, None)
        kept = float(p.sum())
        if kept <= 0:
            raise ParameterError(
                f"{dist!r} puts no probability inside the bins {self.edges_deg[0]:g}-"
                f"{self.edges_deg[-1]:g} deg; its samples would all be discarded"
            )
        return p / kept, kept

    def compare(self, theta, reference) -> dict:
        """Bin samples and compare with reference fractions (e.g. the measured ones).

        Returns
        -------
        dict
            ``fractions``, ``relative_error_pct`` (per bin), ``relative_error_max_pct``,
            ``relative_error_avg_pct`` (NaN-bins excluded), ``n``, ``n_kept``,
            ``discarded_share``, ``btdf_per_sr``.
        """
        m = self.measure(theta)
        rel = relative_error_pct(m.fractions, reference)
        ok = np.isfinite(rel)
        return {
            "fractions": m.fractions,
            "relative_error_pct": rel,
            "relative_error_max_pct": float(rel[ok].max()) if ok.any() else math.nan,
            "relative_error_avg_pct": float(rel[ok].mean()) if ok.any() else math.nan,
            "n": m.n_total,
            "n_kept": m.n_kept,
            "discarded_share": m.discarded_share,
            "btdf_per_sr": m.btdf_per_sr,
        }

    def __repr__(self) -> str:
        return (f"Goniometer({self.n_bins} bins, {self.edges_deg[0]:g}-"
                f"{self.edges_deg[-1]:g} deg)")
