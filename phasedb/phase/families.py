"""The registry of analytic phase-function families: one entry per family.

Each :class:`Family` names its class (which validates its parameters and implements the one
distribution interface), its parameters in order, the bounds a fit keeps them in (so that
every trial is a valid distribution) and the fit's starting points. Everything that handles
families by name reads this registry and nothing else: the transport's phase strings
(``"gk:ALPHA,G"`` is the entry ``"gk"`` with its parameters in order, see
:func:`phase_syntax`), the fits (:func:`phasedb.phase.fit.fit_family`), ``phasedb fit
--family`` and the report. Adding a family is its module (its class and its packer) and one
entry here; a family with a compiled step of its own also adds its row (code, lobe flag) to
:data:`phasedb.phase.packing.COMPILED_KINDS` and its step with its dispatch line to
:mod:`phasedb.phase.family_kernels` (numba dispatches only over codes compiled in as
constants, from files the core watches); :mod:`phasedb.spectral.mie_suspension` registers ``"mie"`` from the layer above
(:func:`register_family`), as its Mie code lives there.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping

from ..foundation.numerics import lookup
from .fournier_forand import FournierForand
from .gegenbauer import Gegenbauer
from .hg import HenyeyGreenstein, TwoTermHG
from .hg_mixtures import IsotropicHG, ModifiedHG

__all__ = ["Family", "FAMILIES", "register_family", "family", "phase_syntax"]


@dataclass(frozen=True)
class Family:
    """One phase-function family.

    Attributes
    ----------
    name : str
        Its registry name (the transport's phase-string prefix).
    build : callable
        ``build(*parameters, **context) -> distribution``; raises ParameterError for values
        that do not make a valid distribution.
    parameters : tuple of str
        Parameter names, in the order of the phase string and of ``build``.
    summary : str
        One line for help texts.
    bounds : tuple of (float, float)
        Per parameter, the closed interval a fit searches (inside the valid domain).
    starts : tuple of tuple
        Starting points of the fits (several: the error surfaces have more than one basin).
    needs_wavelength : bool
        ``build`` takes ``wavelength_nm=`` (and ``n_medium=``): the Mie suspension.
    check : callable, optional
        ``check(*parameters)`` raises ParameterError for invalid values, for families whose
        ``build`` needs more than the parameters (default: ``build`` is the check).
    truncated_fractions : callable, optional
        ``f(*parameters, theta_upper, **context)``: the bin fractions truncated at the last
        edge and renormalised, for families with a faster way to them than building the
        distribution (the fits call it; default: from the built distribution's cdf).
    """

    name: str
    build: Callable
    parameters: tuple
    summary: str
    bounds: tuple = ()
    starts: tuple = ()
    needs_wavelength: bool = False
    check: Callable | None = None
    truncated_fractions: Callable | None = None


_FAMILIES: dict = {}

#: Name -> :class:`Family` (read-only view; :func:`register_family` adds to it).
FAMILIES: Mapping[str, Family] = MappingProxyType(_FAMILIES)


def register_family(entry: Family) -> None:
    """Add a family to :data:`FAMILIES` (by its name; registering a name again replaces it)."""
    _FAMILIES[entry.name] = entry


def family(name) -> Family:
    """The registered family ``name``, or the one-line error listing the valid names."""
    return lookup(FAMILIES, name, "phase family")


def phase_syntax(entry: Family) -> str:
    """The family's phase-string form, e.g. ``"gk:ALPHA,G"``."""
    return f"{entry.name}:" + ",".join(p.upper() for p in entry.parameters)


register_family(Family(
    "hg", HenyeyGreenstein, ("g",), "Henyey-Greenstein with mean cosine G",
    bounds=((-1.0, 1.0),), starts=((0.8,), (0.95,), (0.5,)),
))
register_family(Family(
    "mhg", ModifiedHG, ("beta", "g"), "modified HG: (1 - BETA) HG(G) + BETA 3 cos^2 / (4 pi)",
    bounds=((0.0, 1.0), (-1.0, 1.0)),
    starts=((0.05, 0.9), (0.2, 0.95), (0.5, 0.8), (0.01, 0.7)),
))
register_family(Family(
    "ihg", IsotropicHG, ("beta", "g"), "isotropic fraction BETA plus HG(G)",
    bounds=((0.0, 1.0), (-1.0, 1.0)),
    starts=((0.05, 0.9), (0.2, 0.95), (0.5, 0.8), (0.01, 0.7)),
))
register_family(Family(
    "gk", Gegenbauer, ("alpha", "g"), "Gegenbauer kernel with shape parameters ALPHA and G",
    bounds=((-0.49, 5.0), (-0.995, 0.995)),
    starts=((0.5, 0.9), (1.0, 0.8), (0.1, 0.95), (2.0, 0.6)),
))
register_family(Family(
    "two-term-hg", TwoTermHG, ("g1", "g2", "weight"), "W HG(G1) + (1 - W) HG(G2)",
    bounds=((-1.0, 1.0), (-1.0, 1.0), (0.0, 1.0)),
    starts=((0.95, 0.5, 0.5), (0.9, -0.3, 0.95), (0.98, 0.7, 0.3), (0.8, 0.0, 0.9)),
))
register_family(Family(
    "ff", FournierForand, ("n", "mu"), "Fournier-Forand: relative index N, Junge slope MU",
    bounds=((1.001, 1.5), (3.001, 4.999)),
    starts=((1.1, 3.5), (1.05, 4.0), (1.2, 3.2), (1.02, 4.5)),
))
