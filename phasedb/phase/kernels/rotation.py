"""The direction step: a unit vector turned by (theta, phi) about the propagation direction.

``d = n + (sin theta u - (1 - cos theta) n)`` in the frame of Duff et al. (2017), operation
for operation the arithmetic of :mod:`phasedb.foundation.geometry`. Part of the compiled core
(:mod:`phasedb.phase.kernels`).
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy", nogil=True)
def rotate_cs(ux, uy, uz, one_minus_cos, sin_theta, cos_phi, sin_phi):  # pragma: no cover
    """:func:`rotate` given the azimuth's cosine and sine instead of the angle."""
    sgn = math.copysign(1.0, uz)
    a = -1.0 / (sgn + uz)
    b = ux * uy * a
    u0 = cos_phi * (1.0 + sgn * ux * ux * a) + sin_phi * b
    u1 = cos_phi * (sgn * b) + sin_phi * (sgn + uy * uy * a)
    u2 = cos_phi * (-sgn * ux) + sin_phi * (-uy)
    dx = ux + (sin_theta * u0 - one_minus_cos * ux)
    dy = uy + (sin_theta * u1 - one_minus_cos * uy)
    dz = uz + (sin_theta * u2 - one_minus_cos * uz)
    return dx, dy, dz


@njit(cache=True, error_model="numpy", nogil=True)
def rotate(ux, uy, uz, one_minus_cos, sin_theta, phi):  # pragma: no cover - compiled
    """The unit direction at ``(theta, phi)`` about the unit vector ``(ux, uy, uz)``.

    ``d = n + (sin theta (cos phi b1 + sin phi b2) - (1 - cos theta) n)`` with the frame
    ``(b1, b2)`` of Duff et al. (2017) about ``n``; the operations of
    :func:`phasedb.foundation.geometry.scatter_directions` in the same order.

    Parameters
    ----------
    ux, uy, uz : float
        Unit propagation direction before scattering.
    one_minus_cos, sin_theta : float
        From :func:`sample_scatter`.
    phi : float
        Azimuth, radians.

    Returns
    -------
    dx, dy, dz : float
    """
    return rotate_cs(ux, uy, uz, one_minus_cos, sin_theta, math.cos(phi), math.sin(phi))
