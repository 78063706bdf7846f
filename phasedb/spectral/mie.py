"""Scattering profiles from Mie theory: tissue-like suspensions and the Intralipid phantom.

:func:`intralipid_cumulative` computes Intralipid-10%, a standard tissue phantom, from its
published droplet size distribution and the refractive indices of soybean oil and water
across wavelength (sources at the constants below); the rest of this module generates
tissue-like test data, as follows.

Cells scatter light mostly from organelles (granules, lysosomes, mitochondria, nuclei)
whose refractive index is a few per cent above the cytoplasm's. A crude but standard
stand-in is a polydisperse suspension of homogeneous, non-absorbing spheres: log-normal
number distributions of radii, relative index ``m = 1.04`` in a water-like medium
(``n = 1.33``). This module turns such a suspension into cumulative profiles over the full
sphere on a fine angular grid, at many wavelengths, with miepython (the optional extra
``phasedb[mie]``). It is a generator of realistic-looking multispectral data for the scale
study (scripts/mie_scale_study.py), not a tissue model to draw conclusions from.

Method. With a constant relative index the single-sphere phase function depends only on
the size parameter ``x = 2 pi n_medium r / lambda``. The normalised phase function
``p(x, mu)`` and efficiency ``Q_sca(x)`` are computed once on a grid of ``x`` (log-spaced,
``Delta x <= 0.2`` at large ``x``; :func:`size_parameter_grid`) and reused at every
wavelength: the ensemble at wavelength ``lambda`` weights grid node ``x_j`` by the
probability of its cell in ``ln r`` (radii ``r = x lambda / (2 pi n_medium)``), times the
scattering cross-section ``Q_sca pi r^2``. Cell probabilities are exact differences of the
normal CDF in ``ln r``, so the profiles vary smoothly with wavelength. Each angular bin is
integrated by Gauss-Legendre quadrature in ``theta`` (``nodes_per_bin`` nodes).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..foundation.errors import MissingDependencyError, ParameterError
from ..foundation.numerics import gauss_legendre

__all__ = [
    "SizeDistribution",
    "TISSUE_PRESETS",
    "size_parameter_grid",
    "angular_nodes",
    "mie_kernel",
    "polydisperse_cumulative",
    "WATER_SELLMEIER_24C",
    "SOYBEAN_OIL_CAUCHY",
    "INTRALIPID_10",
    "water_index",
    "soybean_oil_index",
    "intralipid_diameters",
    "intralipid_cumulative",
]


def _miepython():
    """The miepython module, or the one-line error that names the extra to install.

    miepython reads ``MIEPYTHON_USE_JIT`` once, at its first import, and keeps that choice
    for the process: set here, before any phasedb import of it, so every Mie computation
    gets its compiled series (about 50x the pure-Python one on the dense grids) unless the
    user set the variable otherwise.
    """
    os.environ.setdefault("MIEPYTHON_USE_JIT", "1")
    try:
        import miepython
    except ImportError:
        raise MissingDependencyError(
            "Mie profiles need miepython, which is not installed: pip install 'phasedb[mie]'"
        ) from None
    return miepython


@dataclass(frozen=True)
class SizeDistribution:
    """A mixture of log-normal number distributions of sphere radii.

    Parameters
    ----------
    modes : tuple of (weight, median_radius_um, sigma_ln)
        Number weight of each mode (any positive scale), its median radius in micrometres
        and the standard deviation of ``ln r``.
    r_min_um, r_max_um : float
        Radii outside this interval are left out (default 0.05 to 2 micrometres).
    """

    modes: tuple
    r_min_um: float = 0.05
    r_max_um: float = 2.0

    def __post_init__(self):
        if not self.modes:
            raise ParameterError("a SizeDistribution needs at least one mode")
        for w, r, s in self.modes:
            if not (w > 0 and r > 0 and s > 0):
                raise ParameterError(
                    f"mode (weight={w}, median_radius_um={r}, sigma_ln={s}) needs all three > 0"
                )
        if not (0 < self.r_min_um < self.r_max_um):
            raise ParameterError(
                f"need 0 < r_min_um < r_max_um, got {self.r_min_um}, {self.r_max_um}"
            )

    def cell_probabilities(self, ln_r_edges: np.ndarray) -> np.ndarray:
        """Number fraction of spheres in each cell between ``ln r`` edges (..., c+1).

        Radii outside ``[r_min_um, r_max_um]`` count zero.
        """
        from scipy.special import ndtr

        e = np.clip(ln_r_edges, np.log(self.r_min_um), np.log(self.r_max_um))
        total = sum(w for w, _, _ in self.modes)
        out = 0.0
        for w, r, s in self.modes:
            cdf = ndtr((e - np.log(r)) / s)
            out = out + (w / total) * np.diff(cdf, axis=-1)
        return out


#: Example tissue-like suspensions (all in micrometres of radius). Number-weighted, so the
#: few large spheres dominate the scattering.
TISSUE_PRESETS: Mapping[str, SizeDistribution] = MappingProxyType({
    "granular": SizeDistribution(((0.9, 0.08, 0.40), (0.1, 0.60, 0.30))),
    "organelles": SizeDistribution(((0.7, 0.10, 0.50), (0.3, 0.50, 0.40))),
    "mitochondria": SizeDistribution(((1.0, 0.40, 0.35),)),
    "broad": SizeDistribution(((1.0, 0.30, 0.80),)),
})


def size_parameter_grid(x_min: float, x_max: float, *, rel_step: float = 0.03,
                        max_step: float = 0.2) -> np.ndarray:
    """Size parameters from ``x_min`` to ``x_max``: log-spaced (``Delta x / x =
    rel_step``) while ``rel_step x < max_step``, then steps of ``max_step``.

    Mie resonances of one sphere recur with a period of order 1 in ``x``; 0.2 resolves
    them well enough for a polydisperse ensemble, which averages them out.
    """
    if not (0 < x_min < x_max):
        raise ParameterError(f"need 0 < x_min < x_max, got {x_min}, {x_max}")
    x_switch = max_step / rel_step
    xs = []
    if x_min < x_switch:
        top = min(x_switch, x_max)
        n = max(2, int(np.ceil(np.log(top / x_min) / np.log1p(rel_step))) + 1)
        xs.append(np.geomspace(x_min, top, n))
    if x_max > x_switch:
        lo = max(x_switch, x_min)
        n = max(2, int(np.ceil((x_max - lo) / max_step)) + 1)
        xs.append(np.linspace(lo, x_max, n))
    return np.unique(np.concatenate(xs))


def angular_nodes(theta_edges_deg, nodes_per_bin: int = 4):
    """Gauss-Legendre nodes and solid-angle weights per bin.

    Parameters
    ----------
    theta_edges_deg : array_like, shape (b+1,)
        Bin edges in degrees, increasing, from 0 to at most 180.
    nodes_per_bin : int

    Returns
    -------
    theta : ndarray, shape (b, nodes_per_bin)
        Node angles in radians.
    weight_sr : ndarray, shape (b, nodes_per_bin)
        ``2 pi sin(theta) dtheta`` quadrature weights (steradians); row sums are the bins'
        solid angles.
    """
    e = np.radians(np.asarray(theta_edges_deg, dtype=np.float64))
    t, wt = gauss_legendre(int(nodes_per_bin))
    a, b = e[:-1, None], e[1:, None]
    theta = 0.5 * (a + b) + 0.5 * (b - a) * t
    weight = 0.5 * (b - a) * wt * 2.0 * np.pi * np.sin(theta)
    return theta, weight


def mie_kernel(x_grid, mu, *, m_rel: float = 1.04):
    """Single-sphere phase functions and scattering efficiencies on a size grid.

    Parameters
    ----------
    x_grid : array_like, shape (n_x,)
        Size parameters (in the medium).
    mu : array_like, shape (n_mu,)
        Cosines of the scattering angle.
    m_rel : float
        Real relative refractive index (no absorption).

    Returns
    -------
    phase_per_sr : ndarray, shape (n_x, n_mu)
        Unpolarised phase function normalised to 1 over 4 pi steradians.
    qsca : ndarray, shape (n_x,)
        Scattering efficiencies.
    """
    miepython = _miepython()
    x_grid = np.asarray(x_grid, dtype=np.float64)
    mu = np.ascontiguousarray(mu, dtype=np.float64)
    phase = np.empty((x_grid.size, mu.size))
    qsca = np.empty(x_grid.size)
    for j, x in enumerate(x_grid):  # one Mie series per size; all angles at once
        phase[j] = miepython.i_unpolarized(m_rel, float(x), mu, norm="one")
        qsca[j] = miepython.efficiencies_mx(m_rel, float(x))[1]
    return phase, qsca


def polydisperse_cumulative(wavelengths_nm, theta_edges_deg, distribution: SizeDistribution,
                            *, kernel=None, x_grid=None, n_medium: float = 1.33,
                            m_rel: float = 1.04, nodes_per_bin: int = 4):
    """Cumulative profiles of a polydisperse sphere suspension at many wavelengths.

    Parameters
    ----------
    wavelengths_nm : array_like, shape (n,)
        Vacuum wavelengths in nanometres.
    theta_edges_deg : array_like, shape (b+1,)
        Angular bin edges in degrees, from 0 (the profile is normalised over the bins, so
        edges to 180 give the full sphere).
    distribution : SizeDistribution
    kernel : tuple (phase_per_sr, qsca), optional
        A precomputed :func:`mie_kernel` on ``x_grid`` and the nodes of
        :func:`angular_nodes` (``cos`` of ``theta.ravel()``), to reuse across calls.
    x_grid : ndarray, optional
        Size-parameter grid; default :func:`size_parameter_grid` covering the
        distribution's radii at all wavelengths. Needed with ``kernel``.
    n_medium, m_rel : float
        Medium index and relative index of the spheres.
    nodes_per_bin : int
        Gauss-Legendre nodes per angular bin.

    Returns
    -------
    cumulative : ndarray, shape (n, b)
        Valid cumulative fractions at the upper bin edges, last exactly 1.
    g : ndarray, shape (n,)
        The ensemble's mean cosine at each wavelength (from the quadrature).
    """
    from .cumulative import valid_cumulative

    lam_um = np.asarray(wavelengths_nm, dtype=np.float64) / 1000.0
    theta, wsr = angular_nodes(theta_edges_deg, nodes_per_bin)
    k_factor = 2.0 * np.pi * n_medium / lam_um  # x = k r, (n,)
    if x_grid is None:
        x_grid = size_parameter_grid(k_factor.min() * distribution.r_min_um,
                                     k_factor.max() * distribution.r_max_um)
    x_grid = np.asarray(x_grid, dtype=np.float64)
    if kernel is None:
        kernel = mie_kernel(x_grid, np.cos(theta.ravel()), m_rel=m_rel)
    phase, qsca = kernel
    # Cells in ln x around each node (midpoints; the end cells are half-open to the node).
    ln_x = np.log(x_grid)
    mid = 0.5 * (ln_x[1:] + ln_x[:-1])
    edges = np.concatenate([[ln_x[0]], mid, [ln_x[-1]]])
    ln_r_edges = edges[None, :] - np.log(k_factor)[:, None]  # (n, n_x+1)
    prob = distribution.cell_probabilities(ln_r_edges)  # (n, n_x)
    # Scattering cross-section ~ Q_sca x^2 at fixed wavelength (the 1/k^2 cancels).
    weight = prob * (qsca * x_grid**2)[None, :]
    intensity = weight @ phase  # (n, n_nodes), per steradian, unnormalised
    per_bin = intensity.reshape(lam_um.size, *theta.shape) * wsr[None]
    fractions = per_bin.sum(axis=-1)
    g = (per_bin * np.cos(theta)[None]).sum(axis=(-1, -2)) / fractions.sum(axis=-1)
    return valid_cumulative(np.maximum(fractions, 0.0)), g


# -- Intralipid: a standard tissue phantom -------------------------------------------------
# Intralipid-10% is soybean-oil droplets (100 g/l) in water, stabilised by egg phospholipid
# (Michels, Foschum & Kienle 2008, Table 1). Its profile at a wavelength follows from the
# droplets' size distribution and the two refractive indices, all wavelength-dependent
# through the indices and the size parameter, so a fine wavelength grid is dense and smooth.

#: Sellmeier coefficients (B_i, C_i in um^2) of distilled water at 24.0 deg C, Daimon &
#: Masumura 2007, Appl. Opt. 46(18), 3811-3820, doi:10.1364/AO.46.003811 (as tabulated by
#: refractiveindex.info, "Daimon-24.0C"; valid 182-1129 nm).
WATER_SELLMEIER_24C = ((5.666959820e-1, 5.084151894e-3), (1.731900098e-1, 1.818488474e-2),
                       (2.095951857e-2, 2.625439472e-2), (1.125228406e-1, 1.073842352e1))

#: Cauchy coefficients of soybean oil, n = A + B / lambda^2 + C / lambda^4 (lambda in nm),
#: attributed to Michels, Foschum & Kienle 2008, Opt. Express 16(8), 5907-5925,
#: doi:10.1364/OE.16.005907 (gives n = 1.4749 at 589 nm). Caution: these coefficients were
#: not checked against the paper's text (it was not available here); what is checked is
#: their consequence, the ensemble's g and mu_s slope against the paper's Tables 3-4.
SOYBEAN_OIL_CAUCHY = (1.451, 1.154e4, -1.132e9)

#: Intralipid-10% droplet diameters, Michels et al. 2008 Table 2: alpha = 7.884e6 1/m,
#: d_max = 0.3497e-6 m. See :func:`intralipid_diameters` for the form used.
INTRALIPID_10 = {"alpha_per_um": 7.884, "d_max_um": 0.3497}


def water_index(wavelength_nm):
    """Refractive index of water at 24 deg C (Daimon & Masumura 2007 Sellmeier), (n,)."""
    lam2 = (np.asarray(wavelength_nm, dtype=np.float64) / 1000.0) ** 2
    n2 = 1.0 + sum(b / (1.0 - c / lam2) for b, c in WATER_SELLMEIER_24C)
    return np.sqrt(n2)


def soybean_oil_index(wavelength_nm):
    """Refractive index of soybean oil (Cauchy form of Michels et al. 2008), (n,)."""
    lam = np.asarray(wavelength_nm, dtype=np.float64)
    a, b, c = SOYBEAN_OIL_CAUCHY
    return a + b / lam**2 + c / lam**4


def intralipid_diameters(n_nodes: int = 48, *, alpha_per_um: float = INTRALIPID_10["alpha_per_um"],
                         d_max_um: float = INTRALIPID_10["d_max_um"]):
    """Quadrature nodes and number weights of the Intralipid droplet diameters.

    The number distribution used is ``N(d) ~ d^-2 exp(-alpha d)`` for ``0 < d <= d_max``
    (an exponential distribution of droplet surface area), with Michels et al.'s Table 2
    coefficients. The text of their Eq. 7 was not available to check its exact form; this
    form is the one of those tried (also ``exp(-alpha d)``, ``d exp(-alpha d)``,
    ``d^-3 exp(-alpha d)``) that best reproduces their published fits of the anisotropy
    (Table 3, g = 1.018 - 8.820e-4 lambda/nm: within 0.015 from 400 to 800 nm, as the
    tests check; the report computes the difference up to 900 nm) and of the scattering
    coefficient's exponent (Table 4, mu_s ~ lambda^-2.644: within 0.12 from 400 to 800 nm).
    Gauss-Legendre nodes in ``d`` over ``(0, d_max]``.

    Returns
    -------
    d_um : ndarray, shape (n_nodes,)
        Diameters in micrometres.
    weight : ndarray, shape (n_nodes,)
        Number weights (sum 1).
    """
    if not (alpha_per_um > 0 and d_max_um > 0 and int(n_nodes) >= 2):
        raise ParameterError(
            f"need alpha_per_um > 0, d_max_um > 0 and n_nodes >= 2, got {alpha_per_um}, "
            f"{d_max_um}, {n_nodes}"
        )
    t, wt = gauss_legendre(int(n_nodes))
    d = 0.5 * d_max_um * (t + 1.0)
    w = 0.5 * d_max_um * wt * np.exp(-alpha_per_um * d) / d**2
    return d, w / w.sum()


def intralipid_cumulative(wavelengths_nm, theta_edges_deg, *, n_diameters: int = 48,
                          nodes_per_bin: int = 4):
    """Cumulative profiles of Intralipid-10% (single scattering by its droplets).

    At each wavelength: relative index ``m = n_oil / n_water`` (:func:`soybean_oil_index`,
    :func:`water_index`), size parameters ``x = pi n_water d / lambda`` of the diameters of
    :func:`intralipid_diameters`, their unpolarised Mie phase functions (miepython) weighted
    by number times scattering cross-section, each angular bin integrated by Gauss-Legendre
    quadrature in ``theta``.

    Parameters
    ----------
    wavelengths_nm : array_like, shape (n,)
        Vacuum wavelengths, nm (the indices are valid from about 400 to 1100 nm).
    theta_edges_deg : array_like, shape (b+1,)
        Bin edges from 0; to 180 for the full sphere.
    n_diameters : int
        Quadrature nodes over the diameters.
    nodes_per_bin : int
        Gauss-Legendre nodes per angular bin.

    Returns
    -------
    cumulative : ndarray, shape (n, b)
        Valid cumulative fractions at the upper bin edges, last exactly 1.
    g : ndarray, shape (n,)
        Mean cosine of the ensemble (from the quadrature).
    sigma_sca_um2 : ndarray, shape (n,)
        Mean scattering cross-section per droplet, um^2 (its wavelength dependence is that
        of the scattering coefficient at fixed concentration).
    """
    miepython = _miepython()
    from .cumulative import valid_cumulative

    lam_nm = np.atleast_1d(np.asarray(wavelengths_nm, dtype=np.float64))
    theta, wsr = angular_nodes(theta_edges_deg, nodes_per_bin)
    mu = np.ascontiguousarray(np.cos(theta.ravel()))
    d_um, number = intralipid_diameters(n_diameters)
    n_water = water_index(lam_nm)
    m_rel = soybean_oil_index(lam_nm) / n_water
    cum = np.empty((lam_nm.size, theta.shape[0]))
    g = np.empty(lam_nm.size)
    sigma = np.empty(lam_nm.size)
    for i, lam in enumerate(lam_nm):
        x = np.pi * n_water[i] * d_um / (lam / 1000.0)
        weight = np.empty(d_um.size)
        intensity = np.zeros(mu.size)
        for j, xj in enumerate(x):
            qsca = miepython.efficiencies_mx(float(m_rel[i]), float(xj))[1]
            weight[j] = number[j] * qsca * np.pi * (d_um[j] / 2.0) ** 2  # um^2 per droplet
            intensity += weight[j] * miepython.i_unpolarized(float(m_rel[i]), float(xj), mu,
                                                             norm="one")
        per_bin = intensity.reshape(theta.shape) * wsr
        fractions = per_bin.sum(axis=-1)
        g[i] = float((per_bin * np.cos(theta)).sum() / fractions.sum())
        sigma[i] = weight.sum()
        cum[i] = valid_cumulative(np.maximum(fractions, 0.0)[None])[0]
    return cum, g, sigma
