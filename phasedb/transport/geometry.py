"""A sample's geometry as the kernel reads it: boundaries, critical cosines, the launch.

Kept apart from the kernel so that the choices MCML makes before the first step (its
``CriticalAngle``, ``Rspecular`` and ``LaunchPhoton``) read as Python, in one place.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .photon_loop import fresnel
from .sample import Sample

__all__ = ["Geometry", "geometry"]


class Geometry(NamedTuple):
    """Arrays for :func:`phasedb.transport.photon_loop.trace_serial`.

    Attributes
    ----------
    lay : ndarray, shape (L, 6)
        Per layer: top z0 and bottom z1 (mm), mu_a and mu_t (1/mm), the critical cosines
        at the top and at the bottom boundary (0 where none).
    n_media : ndarray, shape (L + 2,)
        Refractive indices: above, each layer, below.
    launch : ndarray, shape (6,)
        Packet weight after entry, starting layer, starting z (mm), ux and uz of the
        refracted beam, and the specular reflectance.
    specular : float
    """

    lay: np.ndarray
    n_media: np.ndarray
    launch: np.ndarray
    specular: float


def _critical_cos(n1: float, n2: float) -> float:
    # MCML CriticalAngle: cos of the critical angle going from n1 into n2; 0 when n1 <= n2.
    return math.sqrt(1.0 - n2 * n2 / (n1 * n1)) if n1 > n2 else 0.0


def geometry(sample: Sample) -> Geometry:
    """The kernel's arrays for ``sample``.

    Specular reflection (MCML ``Rspecular``): the Fresnel reflectance of the top boundary
    at the beam's angle (at normal incidence ``((n0 - n1) / (n0 + n1))**2``). When the top
    layer is glass, MCML folds the multiple reflections inside it into the specular part,
    ``r1 + (1 - r1)**2 r2 / (1 - r1 r2)``, and launches the packet in the second layer with
    weight ``1 - Rsp``; so does this. The packet's direction is the refracted beam
    (MCML: normal incidence only; oblique incidence follows Snell's law).
    """
    layers = sample.layers
    L = len(layers)
    n = np.array([sample.n_above] + [lay.n for lay in layers] + [sample.n_below], dtype=float)
    lay = np.zeros((L, 6))
    z = 0.0
    for i, layer in enumerate(layers):
        lay[i, 0] = z
        z += layer.thickness_mm
        lay[i, 1] = z
        lay[i, 2] = layer.mu_a_per_mm
        lay[i, 3] = layer.mu_a_per_mm + layer.mu_s_per_mm
        lay[i, 4] = _critical_cos(n[i + 1], n[i])
        lay[i, 5] = _critical_cos(n[i + 1], n[i + 2])
    inc = math.radians(sample.incidence_deg)
    sin_i = math.sin(inc)
    r1, ca1 = fresnel(n[0], n[1], math.cos(inc))
    specular, start, ca, nn = r1, 0, ca1, n[1]
    if layers[0].is_glass and L > 1:
        r2, ca2 = fresnel(n[1], n[2], ca1)
        specular = r1 + (1.0 - r1) ** 2 * r2 / (1.0 - r1 * r2) if r1 * r2 < 1.0 else 1.0
        start, ca, nn = 1, ca2, n[2]
    weight = 1.0 - specular
    ux = n[0] * sin_i / nn  # Snell: n0 sin(inc) is conserved across parallel boundaries
    launch = np.array([weight, start, lay[start, 0], ux, ca, specular], dtype=float)
    return Geometry(lay, n, launch, float(specular))
