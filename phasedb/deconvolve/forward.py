"""The forward model: what a goniometer sees through a thin slab of a given phase function.

A collimated beam falls at normal incidence on a plane-parallel sample of optical thickness
``tau`` (scattering plus absorption, albedo ``a``), refractive index ``n_sample``, between
two media of index ``n_outside`` (index-matched by default). The goniometer records the
transmitted light by exit angle in the outside medium, in the measurement's bins, normalised
over the measured range; the unscattered beam lands in the first bin (``"include"``, what a
goniometer sees) or is left out (``"exclude"``).

The slab is traced by phasedb's transport (:func:`phasedb.transport.run`, MCML's physics)
through its public API only: one :class:`~phasedb.transport.Layer` of thickness ``tau`` mm
with ``mu_t = 1/mm``, explicit exit-angle edges, and the tallies ``transmittance_by_angle``
(scattered light) and ``unscattered_transmittance``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..foundation.errors import ParameterError, unknown_name_error
from ..foundation.numerics import gauss_legendre
from ..measured.profile import Profile
from ..transport.sample import check_number
from .tails import Tail

__all__ = ["GoniometerSlab", "SlabReading", "UNSCATTERED_MODES", "phase_profile",
           "phase_table", "single_scattered_share", "single_scattered_transmittance",
           "unscattered_bounds"]

#: What happens to the unscattered beam: in the first bin, or left out of the measurement.
UNSCATTERED_MODES = ("include", "exclude")

#: Attenuation coefficient of the traced slab, 1/mm (its thickness in mm is then tau).
MU_T_PER_MM = 1.0

#: Table method of the phase functions the forward model scatters with: a monotone cubic
#: cumulative in cos theta (smooth, finite density per steradian, exact at the bin edges).
PHASE_TABLE_METHOD = "pchip"
#: Its grid size: the table holds every bin edge as a breakpoint and the cubic is smooth
#: between them; with 256 intervals the table is within 1.2e-4 of it in cumulative (largest
#: over the validation truths and the shipped profiles; 5e-6 at 1000), a tenth of the
#: data's resolution, at a quarter of the cost (the inversion builds a table per iteration).
PHASE_TABLE_SIZE = 256


@dataclass(frozen=True)
class SlabReading:
    """One traced slab: the scattered transmitted light per bin and the unscattered beam.

    Attributes
    ----------
    scattered : ndarray, shape (m,)
        Scattered light transmitted into each bin, fraction of the incident power.
    unscattered : float
        The unscattered transmitted beam (exit angle 0), fraction of the incident power.
    include_unscattered : bool
    """

    scattered: np.ndarray
    unscattered: float
    include_unscattered: bool

    @property
    def in_range(self) -> float:
        """All light the goniometer counts over the measured range (fraction of incident)."""
        return float(self.scattered.sum() + (self.unscattered if self.include_unscattered else 0.0))

    @property
    def fractions(self) -> np.ndarray:
        """The goniometer's profile: bin fractions normalised over the measured range."""
        x = self.scattered.astype(np.float64, copy=True)
        if self.include_unscattered:
            x[0] += self.unscattered
        total = x.sum()
        return x / total if total > 0 else np.full_like(x, np.nan)


@dataclass(frozen=True)
class GoniometerSlab:
    """The sample and the geometry of the measurement (the forward model's inputs).

    Parameters
    ----------
    optical_thickness : float
        ``tau = (mu_a + mu_s) d``, >= 0 (0: no sample, the measurement is the phase itself).
    albedo : float
        ``mu_s / (mu_a + mu_s)``, in (0, 1]; default 1 (no absorption).
    n_sample, n_outside : float
        Refractive indices of the sample and of the media on both sides (> 0; default 1,
        index-matched).
    unscattered : {"include", "exclude"}
        The unscattered beam in the first bin, or left out of the measurement.
    """

    optical_thickness: float
    albedo: float = 1.0
    n_sample: float = 1.0
    n_outside: float = 1.0
    unscattered: str = "include"

    def __post_init__(self):
        tau = check_number(self.optical_thickness, "optical_thickness", lo=0.0,
                      way="; give the sample's optical thickness (mu_a + mu_s) d, >= 0")
        if not 0.0 < check_number(self.albedo, "albedo") <= 1.0:
            raise ParameterError(
                f"albedo = {self.albedo!r} must lie in (0, 1]: mu_s / (mu_a + mu_s) of a "
                "scattering sample (1: no absorption)")
        n_s = check_number(self.n_sample, "n_sample", lo=0.0, lo_open=True)
        n_o = check_number(self.n_outside, "n_outside", lo=0.0, lo_open=True)
        if self.unscattered not in UNSCATTERED_MODES:
            raise unknown_name_error("unscattered mode", self.unscattered, UNSCATTERED_MODES)
        object.__setattr__(self, "optical_thickness", tau)
        object.__setattr__(self, "albedo", float(self.albedo))
        object.__setattr__(self, "n_sample", n_s)
        object.__setattr__(self, "n_outside", n_o)

    @property
    def include_unscattered(self) -> bool:
        return self.unscattered == "include"

    def sample(self, phase, edges_deg):
        """The transport :class:`~phasedb.transport.Sample` of this slab scattering with
        ``phase`` (any phasedb distribution), tallying exit angles in ``edges_deg``."""
        from ..transport import Layer, Sample

        tau = self.optical_thickness
        if tau <= 0:
            raise ParameterError("a slab of optical thickness 0 has nothing to trace")
        layer = Layer(tau / MU_T_PER_MM, self.n_sample, (1.0 - self.albedo) * MU_T_PER_MM,
                      self.albedo * MU_T_PER_MM, phase)
        return Sample([layer], n_above=self.n_outside, n_below=self.n_outside,
                      angle_edges_deg=tuple(float(e) for e in edges_deg))

    def trace(self, phase, edges_deg, *, photons: int, seed: int, threads=None) -> SlabReading:
        """Trace the slab with ``phase``; the same ``seed`` gives the same random streams
        (common random numbers across calls)."""
        from ..transport import run

        res = run(self.sample(phase, edges_deg), photons=photons, seed=seed, threads=threads)
        # Only the two tallies the goniometer sees (the inversion traces a slab per
        # iteration; the whole result's estimates cost more than the photons of a small one).
        by_angle, _ = res.estimate("t_angle")
        unscattered, _ = res.estimate("unscattered_t")
        return SlabReading(np.asarray(by_angle[0], dtype=np.float64),
                           float(unscattered[0, 0]), self.include_unscattered)

    def to_dict(self) -> dict:
        return {"optical_thickness": self.optical_thickness, "albedo": self.albedo,
                "n_sample": self.n_sample, "n_outside": self.n_outside,
                "unscattered": self.unscattered}


def unscattered_bounds(slab: GoniometerSlab) -> tuple[float, float]:
    """``(unscattered transmittance, largest scattered light any phase can transmit)``.

    Exact expectations of the traced process: entry through a Fresnel boundary of normal
    reflectance ``r``, then bounces of the unscattered beam between the two faces, each pass
    attenuated by ``exp(-tau)``. The bound is all light that is neither specularly
    reflected, nor unscattered (transmitted or reflected), nor absorbed at the first
    interaction's level: ``1 - r - T_u - R_u``. It is generous; any phase transmits less.
    """
    tau = slab.optical_thickness
    n0, n1 = slab.n_outside, slab.n_sample
    r = ((n1 - n0) / (n1 + n0)) ** 2
    att = math.exp(-tau)
    denom = 1.0 - (r * att) ** 2
    t_u = (1.0 - r) ** 2 * att / denom
    r_u = (1.0 - r) ** 2 * r * att * att / denom
    return t_u, max(0.0, 1.0 - r - t_u - r_u)


def phase_profile(edges_deg, fractions, tail: Tail, *, name: str = "single-scattering") -> Profile:
    """The full single-scattering phase function: measured-range ``fractions`` scaled by
    ``1 - tail.fraction``, then the tail's cumulative to 180 degrees."""
    f = np.asarray(fractions, dtype=np.float64)
    c = np.cumsum(f) / f.sum()
    c[-1] = 1.0
    edges = np.asarray(edges_deg, dtype=np.float64)
    if tail.fraction > 0 and tail.nodes_deg.size:
        keep = 1.0 - tail.fraction
        theta = np.concatenate([edges[1:], tail.nodes_deg])
        cum = np.concatenate([keep * c, keep + tail.fraction * tail.cumulative])
    else:
        theta, cum = edges[1:], c
    cum = np.minimum(np.maximum.accumulate(cum), 1.0)
    cum[-1] = 1.0
    return Profile(name, 500.0, theta, cum, source="model")


def phase_table(edges_deg, fractions, tail: Tail):
    """:func:`phase_profile` as the look-up table the transport scatters with."""
    from ..phase.table import LookupTable

    return LookupTable.from_profile(phase_profile(edges_deg, fractions, tail),
                                    method=PHASE_TABLE_METHOD, size=PHASE_TABLE_SIZE)


def single_scattered_transmittance(slab: GoniometerSlab, edges_deg, sphere_fractions,
                                   *, nodes: int = 16) -> np.ndarray:
    """Light scattered exactly once that an index-matched slab transmits into each bin, per
    incident photon (closed form), shape (m,).

    A photon reaches depth ``z`` (optical units) unscattered with density ``e^-z``, scatters
    there (probability ``a``) into exit cosine ``mu`` and leaves through the bottom face
    with ``e^-(tau - z) / mu``; integrated over ``z``, ``a p(mu) mu (e^-tau - e^-tau/mu) /
    (1 - mu)`` per steradian (``a tau e^-tau p`` at ``mu = 1``). The phase function is taken
    uniform per steradian inside each bin, holding ``sphere_fractions`` (its bin fractions
    of the whole sphere; the tail's share is not in them), and the bin's factor is a
    Gauss-Legendre mean over its cosine range with ``nodes`` nodes. This is what the
    multiply scattered light is measured against: the share of a bin's transmitted light
    that scattered once carries the phase function's detail from bin to bin.

    Raises
    ------
    ParameterError
        A slab whose indices differ (refraction at the faces is not in the closed form).
    """
    if slab.n_sample != slab.n_outside:
        raise ParameterError(
            "the closed form of single scattering holds for an index-matched slab only "
            f"(n_sample {slab.n_sample:g}, n_outside {slab.n_outside:g}); trace the slab "
            "instead")
    tau = slab.optical_thickness
    e = np.radians(np.asarray(edges_deg, dtype=np.float64))
    f = np.asarray(sphere_fractions, dtype=np.float64)
    x, w = gauss_legendre(int(nodes))
    mu_hi, mu_lo = np.cos(e[:-1]), np.cos(e[1:])
    mu = 0.5 * (mu_hi - mu_lo)[:, None] * x[None, :] + 0.5 * (mu_hi + mu_lo)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(1.0 - mu > 1e-12,
                     mu * (math.exp(-tau) - np.exp(-tau / mu)) / (1.0 - mu),
                     tau * math.exp(-tau))
    return slab.albedo * f * (g @ w) / 2.0


def single_scattered_share(slab: GoniometerSlab, edges_deg, fractions, tail: Tail, *,
                           photons: int = 100_000, seed: int = 77, threads=None) -> float:
    """The share of the scattered light an index-matched slab transmits into the measured
    range that scattered exactly once (:func:`single_scattered_transmittance` over a trace
    of the whole phase function: ``fractions`` over the measured range and ``tail``).

    A bin-scale feature of the phase function reaches the measurement diluted by the
    multiply scattered light, so the measured log-density curvature is about this share
    times the phase's: its inverse bounds how much sharper than the measurement a
    deconvolved profile may be (0.58 at optical thickness 1)."""
    f = np.asarray(fractions, dtype=np.float64)
    f = f / f.sum()
    r = slab.trace(phase_table(edges_deg, f, tail), edges_deg, photons=photons, seed=seed,
                   threads=threads)
    t1 = single_scattered_transmittance(slab, edges_deg, f * (1.0 - tail.fraction))
    return float(t1.sum() / r.scattered.sum())
