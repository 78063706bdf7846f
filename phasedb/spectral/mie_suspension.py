r"""A log-normal suspension of spheres as a phase function family, through the Mie code.

:class:`MieSuspension` is the single-scattering phase function of homogeneous,
non-absorbing spheres whose *diameters* follow a log-normal number distribution (median
``median_diameter_um``, standard deviation ``spread`` of ``ln d``), with real relative index
``m_rel`` in a medium of index ``n_medium``, at a vacuum wavelength.

Method. The ``ln d`` axis over ``median * exp(+-4 spread)`` is cut into
:data:`DIAMETER_CELLS` cells, each weighted by its exact number fraction (differences of the
normal cdf) times its scattering cross-section ``Q_sca x^2`` at the cell's centre
(``x = pi d n_medium / lambda``); the single-sphere phase functions come from
:func:`phasedb.spectral.mie.mie_kernel`. The sphere is cut into :data:`ANGLE_CELLS` equal
cells in theta, each cell's probability integrated by Gauss-Legendre quadrature
(:data:`NODES_PER_CELL` nodes). The distribution is then *exactly* the one whose cumulative
passes through those cell probabilities and whose density is constant in ``cos theta``
within each cell: a :class:`~phasedb.phase.table.LookupTable` of method ``linear-mu`` on
those breakpoints, so its ``ppf``, ``sample`` and ``sample_directions`` (and the compiled
core's table kind) sample it exactly. Its only approximation of the Mie series is the
flat density within a cell of 180 / ANGLE_CELLS degrees.

:func:`mie_bin_fractions` computes the same suspension's probabilities in given angular bins
directly (quadrature in each bin), which is what the fits need, at a fraction of the cost.

Importing this module registers the family ``"mie"`` in
:data:`phasedb.phase.families.FAMILIES`.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..foundation.errors import ParameterError
from ..phase.families import Family, register_family
from ..foundation.numerics import as_number
from ..phase.table import LookupTable
from .mie import angular_nodes, mie_kernel

__all__ = ["MieSuspension", "mie_bin_fractions", "DIAMETER_CELLS", "ANGLE_CELLS",
           "NODES_PER_CELL", "DEFAULT_N_MEDIUM"]

#: Cells of ``ln d`` over median * exp(+-4 spread).
DIAMETER_CELLS = 48
#: Equal cells in theta over the sphere.
ANGLE_CELLS = 2048
#: Gauss-Legendre nodes per angular cell.
NODES_PER_CELL = 3
#: Water-like host medium.
DEFAULT_N_MEDIUM = 1.33
_SPREAD_CELLS = 4.0


def _check(median_diameter_um, spread, m_rel, wavelength_nm, n_medium):
    d = as_number(median_diameter_um, "median_diameter_um", "> 0 (micrometres)")
    s = as_number(spread, "spread", ">= 0 (standard deviation of ln d)")
    m = as_number(m_rel, "m_rel", "> 0 (the spheres' index relative to the medium)")
    lam = as_number(wavelength_nm, "wavelength_nm", "> 0")
    n = as_number(n_medium, "n_medium", ">= 1")
    if not (0.0 < d <= 50.0):
        raise ParameterError(f"median_diameter_um must lie in (0, 50] micrometres, got {median_diameter_um!r}")
    if not (0.0 <= s <= 1.5):
        raise ParameterError(f"spread (the standard deviation of ln d) must lie in [0, 1.5], got {spread!r}")
    if not (0.5 <= m <= 3.0) or m == 1.0:
        raise ParameterError(f"m_rel must lie in [0.5, 3] and differ from 1 (1 scatters nothing), got {m_rel!r}")
    if not (100.0 <= lam <= 5000.0):
        raise ParameterError(f"wavelength_nm must lie in [100, 5000], got {wavelength_nm!r}")
    if not (1.0 <= n <= 3.0):
        raise ParameterError(f"n_medium must lie in [1, 3], got {n_medium!r}")
    return d, s, m, lam, n


def _size_weights(d, s, lam, n_medium):
    """Size parameters of the diameter cells and their number fractions."""
    from scipy.special import ndtr

    if s == 0.0:
        return np.array([math.pi * d * n_medium / (lam / 1000.0)]), np.ones(1)
    z = np.linspace(-_SPREAD_CELLS, _SPREAD_CELLS, DIAMETER_CELLS + 1)
    prob = np.diff(ndtr(z))
    centre = np.exp(math.log(d) + s * 0.5 * (z[1:] + z[:-1]))
    x = math.pi * centre * n_medium / (lam / 1000.0)
    return x, prob / prob.sum()


@lru_cache(maxsize=64)
def _kernel(x_key: tuple, m_rel: float, edges_key: tuple, nodes: int):
    theta, wsr = angular_nodes(np.degrees(np.asarray(edges_key)), nodes)
    phase, qsca = mie_kernel(np.asarray(x_key), np.cos(theta.ravel()), m_rel=m_rel)
    return phase.reshape(len(x_key), *theta.shape), qsca, wsr


def _cell_masses(d, s, m, lam, n, edges_rad, nodes):
    x, prob = _size_weights(d, s, lam, n)
    phase, qsca, wsr = _kernel(tuple(x.tolist()), m, tuple(np.asarray(edges_rad).tolist()), nodes)
    weight = prob * qsca * x * x
    per_bin = np.einsum("j,jbk,bk->b", weight, phase, wsr)
    return np.maximum(per_bin, 0.0)


def mie_bin_fractions(median_diameter_um, spread, m_rel, edges_rad, *, wavelength_nm,
                      n_medium=DEFAULT_N_MEDIUM, nodes_per_bin: int = 16) -> np.ndarray:
    """Probabilities of the suspension in the bins ``[edges[i], edges[i+1]]`` (radians),
    normalised over the bins (so edges that stop short of pi give the truncated,
    renormalised model of the fits).

    Returns
    -------
    ndarray, shape (len(edges) - 1,)
    """
    d, s, m, lam, n = _check(median_diameter_um, spread, m_rel, wavelength_nm, n_medium)
    mass = _cell_masses(d, s, m, lam, n, np.asarray(edges_rad, dtype=np.float64), nodes_per_bin)
    return mass / mass.sum()


class MieSuspension(LookupTable):
    r"""The phase function of a log-normal suspension of spheres (Mie theory).

    Parameters
    ----------
    median_diameter_um : float
        Median of the number distribution of diameters, micrometres, in (0, 50].
    spread : float
        Standard deviation of ``ln d``, in [0, 1.5] (0: one size).
    m_rel : float
        Real index of the spheres relative to the medium.
    wavelength_nm : float
        Vacuum wavelength, nanometres.
    n_medium : float, optional
        Index of the host medium (default 1.33).

    Notes
    -----
    A :class:`~phasedb.phase.table.LookupTable` (method ``linear-mu``) through the exact cell
    probabilities of :data:`ANGLE_CELLS` cells (module docstring), so every method of the
    distribution interface is exact for that representation. Needs miepython.
    """

    def __init__(self, median_diameter_um, spread, m_rel, *, wavelength_nm,
                 n_medium=DEFAULT_N_MEDIUM):
        d, s, m, lam, n = _check(median_diameter_um, spread, m_rel, wavelength_nm, n_medium)
        edges = np.linspace(0.0, math.pi, ANGLE_CELLS + 1)
        mass = _cell_masses(d, s, m, lam, n, edges, NODES_PER_CELL)
        cum = np.concatenate([[0.0], np.cumsum(mass)])
        cum /= cum[-1]
        keep = np.concatenate([[True], np.diff(cum) > 0])  # cells of no mass merge
        keep[-1] = True
        q_nodes = cum[keep]
        q_nodes[-1] = 1.0
        half = np.sin(0.5 * edges[keep])
        v_nodes = 2.0 * half * half
        super().__init__(v_nodes, method="linear-mu", theta_max=math.pi, q_nodes=q_nodes,
                         grid_size=1)
        self.median_diameter_um, self.spread, self.m_rel = d, s, m
        self.wavelength_nm, self.n_medium = lam, n

    @property
    def parameters(self) -> dict:
        """The family's parameters, name to value (the wavelength and medium are fixed)."""
        return {"median_diameter_um": self.median_diameter_um, "spread": self.spread,
                "m_rel": self.m_rel}

    def __repr__(self) -> str:
        return (f"MieSuspension(median_diameter_um={self.median_diameter_um!r}, "
                f"spread={self.spread!r}, m_rel={self.m_rel!r}, "
                f"wavelength_nm={self.wavelength_nm!r}, n_medium={self.n_medium!r})")


register_family(Family(
    name="mie",
    build=MieSuspension,
    parameters=("median_diameter_um", "spread", "m_rel"),
    summary="log-normal suspension of spheres, Mie theory (needs the wavelength)",
    bounds=((0.05, 5.0), (0.0, 1.2), (1.005, 1.25)),
    starts=((0.5, 0.4, 1.04), (1.5, 0.3, 1.06), (0.3, 0.8, 1.1), (1.0, 0.6, 1.02)),
    needs_wavelength=True,
    check=lambda d, s, m: _check(d, s, m, 500.0, DEFAULT_N_MEDIUM),
    truncated_fractions=lambda d, s, m, theta_upper, **ctx: mie_bin_fractions(
        d, s, m, np.concatenate([[0.0], theta_upper]), **ctx),
))
