"""Scattering directions about an incident direction, exact for sharply forward-peaked lobes.

A phase function gives the polar angle ``theta`` between the incident and the scattered
direction and an azimuth ``phi`` (uniform for the isotropic media here); a renderer needs the
unit vector. The textbook construction::

    d = cos(theta) n + sin(theta) (cos(phi) b1 + sin(phi) b2)

with ``sin(theta) = sqrt(1 - cos(theta)**2)`` loses everything for small angles: at
``theta = 1e-9`` the cosine rounds to 1 and the sine comes out as 0. This module never forms
``1 - cos**2``. It writes the direction as the incident direction plus a small deviation,

    d = n + delta,   delta = sin(theta) u - (1 - cos theta) n,   u = cos(phi) b1 + sin(phi) b2,

with ``sin(theta)`` and ``1 - cos(theta) = 2 sin(theta/2)**2`` each computed to full relative
precision, so the deviation of ``d`` from ``n`` is exact to a few ulps however small it is;
the only rounding that touches it is the final addition, which is unavoidable in floating
point. The orthonormal frame ``(b1, b2)`` about ``n`` is the branchless construction of Duff
et al., "Building an orthonormal basis, revisited", JCGT 6(1), 2017, which is continuous
away from ``n_z = 0``'s sign flip and accurate to a few ulps for every unit ``n`` (unlike the
Frisvad 2012 original, which breaks down near ``n_z = -1``).

Functions
---------
orthonormal_basis(n)
    Two unit vectors completing ``n`` to a right-handed orthonormal frame.
scatter_directions(incident, theta, phi)
    Unit scattered directions from polar angle(s) and azimuth(s).
scatter_directions_one_minus_cos(incident, one_minus_cos, phi)
    The same from ``1 - cos(theta)`` (what a cosine-only sampler produces).

All of them are vectorised: ``incident`` has shape ``(..., 3)`` and broadcasts against
``theta`` and ``phi`` over the leading ("batch") axes.
"""

from __future__ import annotations

import numpy as np

from .errors import ParameterError
from .numerics import as_rng, check_size, numeric_array

__all__ = ["orthonormal_basis", "scatter_directions", "scatter_directions_one_minus_cos",
           "sample_directions"]


def unit_vectors(incident) -> np.ndarray:
    """Validate ``incident`` (shape (..., 3)) and return it normalised, as float64."""
    n = np.asarray(incident, dtype=np.float64)
    if n.ndim == 0 or n.shape[-1] != 3:
        raise ParameterError(
            f"incident must be an array of 3-vectors with shape (..., 3), got shape {n.shape}"
        )
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    norm = np.sqrt(x * x + y * y + z * z)[..., None]
    bad = ~np.isfinite(norm) | (norm == 0)
    if np.any(bad):
        first = n[np.broadcast_to(bad, n.shape)].reshape(-1, 3)[0]
        raise ParameterError(
            f"incident directions must be finite and non-zero, got {first.tolist()}; "
            "pass unit vectors (they are normalised here)"
        )
    # A vector that is already unit to rounding is left bit-for-bit alone.
    off = np.abs(norm - 1.0) > 4 * np.finfo(np.float64).eps
    return np.where(off, n / norm, n) if off.any() else n


def orthonormal_basis(n):
    """Two unit vectors ``b1, b2`` with ``(b1, b2, n)`` a right-handed orthonormal frame.

    Duff et al. (2017), branchless and robust for every unit ``n``::

        s = copysign(1, n_z);  a = -1 / (s + n_z);  b = n_x n_y a
        b1 = (1 + s n_x^2 a,  s b,  -s n_x)
        b2 = (b,  s + n_y^2 a,  -n_y)

    ``s + n_z`` never cancels because it adds two numbers of the same sign.

    Parameters
    ----------
    n : array_like, shape (..., 3)
        Unit vectors (normalised here if they are not).

    Returns
    -------
    b1, b2 : ndarray, shape (..., 3), float64
    """
    n = unit_vectors(n)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    s = np.copysign(1.0, z)
    a = -1.0 / (s + z)
    b = x * y * a
    b1 = np.stack([1.0 + s * x * x * a, s * b, -s * x], axis=-1)
    b2 = np.stack([b, s + y * y * a, -y], axis=-1)
    return b1, b2


def assemble_directions(n, shape, sin_theta, one_minus_cos, phi):
    """``d = n + (sin_theta u - one_minus_cos n)`` with ``u = cos(phi) b1 + sin(phi) b2``.

    Component by component, with the frame of :func:`orthonormal_basis` written out, so a
    single incident direction costs its frame once (0-d components broadcast for free) and
    no (N, 3) temporaries are built; the arithmetic is the same operation for operation.
    """
    # Contiguous components: arithmetic on strided (N, 3) columns is several times slower.
    x, y, z = (np.ascontiguousarray(n[..., k]) for k in range(3))
    sgn = np.copysign(1.0, z)
    a = -1.0 / (sgn + z)
    b = x * y * a
    cp, sp = np.cos(phi), np.sin(phi)
    out = np.empty(shape + (3,))
    for k, (b1k, b2k, nk) in enumerate(
        ((1.0 + sgn * x * x * a, b, x), (sgn * b, sgn + y * y * a, y), (-sgn * x, -y, z))
    ):
        u = cp * b1k + sp * b2k
        out[..., k] = nk + (sin_theta * u - one_minus_cos * nk)
    return out


def _broadcast(incident, a, phi, name):
    n = unit_vectors(incident)
    a = numeric_array(a, name).astype(np.float64, copy=False)
    phi = numeric_array(phi, "phi").astype(np.float64, copy=False)
    for label, v in ((name, a), ("phi", phi)):
        if not np.all(np.isfinite(v)):  # a NaN angle would give a NaN "unit" vector
            raise ParameterError(f"{label} must hold finite angles in radians, got NaN or infinity")
    try:
        shape = np.broadcast_shapes(n.shape[:-1], a.shape, phi.shape)
    except ValueError:
        raise ParameterError(
            f"incident (batch shape {n.shape[:-1]}), {name} (shape {a.shape}) and phi "
            f"(shape {phi.shape}) do not broadcast together"
        ) from None
    return n, shape, a, phi


def scatter_directions(incident, theta, phi):
    """Unit scattered directions at polar angle ``theta`` and azimuth ``phi`` about ``incident``.

    ``d = n + sin(theta) (cos(phi) b1 + sin(phi) b2) - (1 - cos theta) n`` with
    ``1 - cos theta = 2 sin(theta/2)^2`` and ``(b1, b2)`` from :func:`orthonormal_basis`.
    Exact to a few ulps in the deviation ``d - n`` for every angle, including angles far
    below ``sqrt(eps)`` where ``cos(theta)`` rounds to 1.

    Parameters
    ----------
    incident : array_like, shape (..., 3)
        Propagation direction(s) before scattering (normalised here if not unit).
    theta : array_like
        Polar scattering angle(s) in radians, 0 = forward; broadcast against the batch shape
        ``incident.shape[:-1]``.
    phi : array_like
        Azimuth(s) in radians, broadcast likewise.

    Returns
    -------
    ndarray, shape (broadcast batch shape) + (3,), float64
        Unit vectors; ``d . n = cos(theta)``.

    Examples
    --------
    >>> d = scatter_directions([0.0, 0.0, 1.0], 1e-12, 0.0)
    >>> bool(np.hypot(d[0], d[1]) == 1e-12)
    True
    """
    n, shape, theta, phi = _broadcast(incident, theta, phi, "theta")
    h = np.sin(0.5 * theta)
    return assemble_directions(n, shape, np.sin(theta), 2.0 * h * h, phi)


def scatter_directions_one_minus_cos(incident, one_minus_cos, phi):
    """Unit scattered directions given ``1 - cos(theta)`` in [0, 2] instead of the angle.

    ``sin(theta) = sqrt(v (2 - v))`` with ``v = 1 - cos(theta)``: a product of two accurate
    factors, so it keeps full relative precision for tiny ``v`` (the textbook
    ``sqrt(1 - cos^2)`` is 0 below ``v ~ 1e-16``). Values outside [0, 2] are clipped.

    Parameters
    ----------
    incident : array_like, shape (..., 3)
        Propagation direction(s) before scattering.
    one_minus_cos : array_like
        ``1 - cos(theta)``, broadcast against the batch shape.
    phi : array_like
        Azimuth(s) in radians.

    Returns
    -------
    ndarray, shape (broadcast batch shape) + (3,), float64
    """
    n, shape, v, phi = _broadcast(incident, one_minus_cos, phi, "one_minus_cos")
    v = np.clip(v, 0.0, 2.0)
    return assemble_directions(n, shape, np.sqrt(v * (2.0 - v)), v, phi)


def sample_directions(dist, incident, size=None, *, rng=None):
    """Unit directions scattered about ``incident`` by ``dist``: theta from ``dist.sample``.

    The generic ``sample_directions`` of the distribution interface for any distribution
    with ``sample(size, *, rng)`` (polar angles in radians, by inversion of its cdf): one
    uniform for the polar angle, then the azimuth ``2 pi xi``, assembled by
    :func:`scatter_directions`.

    Parameters
    ----------
    dist : distribution
    incident : array_like, shape (..., 3)
        Direction(s) of propagation before scattering (normalised here if not unit).
    size : int or tuple of int, optional
        Batch shape, broadcast with ``incident.shape[:-1]``; None gives one direction per
        incident direction.
    rng : None, int or numpy.random.Generator

    Returns
    -------
    ndarray, shape (batch) + (3,)
        Unit vectors with ``d . n = cos theta``.
    """
    n = unit_vectors(incident)
    batch = batch_shape(n, size)
    gen = as_rng(rng)
    theta = np.asarray(dist.sample(batch, rng=gen), dtype=np.float64)
    phi = (2.0 * np.pi) * gen.random(batch)
    return scatter_directions(np.broadcast_to(n, batch + (3,)), theta, phi)


def batch_shape(n: np.ndarray, size) -> tuple:
    """The batch shape of a sampler call: ``size`` broadcast with ``n.shape[:-1]``, checked
    (integers, and memory: :func:`phasedb.foundation.numerics.check_size`)."""
    if size is None:
        batch = n.shape[:-1]
    else:
        size = check_size(size if np.ndim(size) == 0 else tuple(size))
        batch = np.broadcast_shapes(n.shape[:-1], (size,) if np.ndim(size) == 0 else size)
    check_size(batch, "the directions' batch shape", bytes_per_item=_BYTES_PER_DIRECTION)
    return batch


#: Bytes a direction sampler needs per sample: its float64 result and the numpy path's
#: temporaries (uniforms, angles, components).
_BYTES_PER_DIRECTION = 96


def output_dtype(dtype) -> np.dtype:
    """float64 (default, also for None) or float32 for sampled directions; ParameterError
    otherwise."""
    if dtype is None:
        return np.dtype(np.float64)
    try:
        dt = np.dtype(dtype)
    except TypeError:
        dt = None
    if dt not in (np.dtype(np.float64), np.dtype(np.float32)):
        raise ParameterError(
            f"dtype of the directions must be float64 or float32, got {dtype!r}"
        )
    return dt


def direction_output(out, batch: tuple, dtype):
    """The ``(out, dtype)`` a ``sample_directions`` call writes: a checked caller's buffer or
    None, and the dtype of the result.

    Parameters
    ----------
    out : None or ndarray
        Where to write the directions: shape ``batch + (3,)``, float64 or float32,
        C-contiguous and writeable (a buffer reused from call to call, as a renderer keeps
        one, costs no allocation: a fresh (N, 3) array is zeroed page by page by the
        operating system, which for float64 takes about as long as sampling into it).
    batch : tuple
        The call's batch shape.
    dtype : None, float64 or float32
        None: ``out``'s dtype, or float64 without ``out``.

    Raises
    ------
    ParameterError
        A buffer of another shape or dtype, not contiguous or read-only.
    """
    if out is None:
        return None, output_dtype(dtype)
    want = batch + (3,)
    if not isinstance(out, np.ndarray):
        raise ParameterError(f"out must be a numpy array of shape {want}, got {type(out).__name__}")
    if out.shape != want:
        raise ParameterError(f"out has shape {out.shape}; this call writes shape {want}")
    dt = output_dtype(out.dtype)
    if dtype is not None and output_dtype(dtype) != dt:
        raise ParameterError(
            f"out has dtype {dt.name} but dtype={np.dtype(dtype).name} was asked for; "
            "pass one of them (out's dtype is used when dtype is left out)"
        )
    if not (out.flags.c_contiguous and out.flags.writeable):
        raise ParameterError("out must be C-contiguous and writeable "
                             "(np.empty(shape + (3,)) gives such an array)")
    return out, dt


def store_directions(out, directions: np.ndarray, dtype) -> np.ndarray:
    """``directions`` (float64) in ``dtype``, written into ``out`` when one is given
    (float32: each component rounded once)."""
    if out is None:
        return directions.astype(dtype, copy=False)
    out[...] = directions
    return out
