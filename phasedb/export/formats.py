"""Exports of a profile to the forms other programs read, and faithful readers of them.

:data:`EXPORT_FORMATS` is a registry, name -> :class:`ExportFormat`; :func:`export_profile`
writes a profile in one format and measures, by *re-reading what it wrote* and interpreting
it the way the target program does, how closely the encoded distribution reproduces the
profile (:attr:`ExportResult.errors`), and refuses an export that misses the format's own
check (:func:`smallest_passing_size` names the smallest size that meets it). The readers
(:func:`read_export`) are small re-implementations of each program's interpretation, with
the distribution interface of :class:`phasedb.foundation.distribution.DistributionMixin` (``pdf`` per
steradian, ``pdf_theta``, ``cdf``, ``ppf``, ``sample``, ``sample_directions``,
``mean_cosine``, ``bin_fractions``), so the goniometer and the tests can measure an exported
table exactly as the renderer will see it.

The formats, one module each: :mod:`phasedb.export.mitsuba`, :mod:`phasedb.export.mcx`,
:mod:`phasedb.export.text` (csv and json); their docstrings state every encoding choice, and
each declares its registry entry (:class:`~phasedb.export.target.ExportFormat`: options and
their checks, the model errors are measured against, metadata, memory, size checks), so
nothing here names a format.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..foundation.errors import ParameterError
from ..measured.profile import Profile
from ..foundation.numerics import check_memory, lookup
from .mcx import MCX, MCXInverseCDF, mcx_invcdf
from .metadata import profile_metadata
from .mitsuba import MITSUBA, MitsubaTabphase, mitsuba_values, theta_from_mu
from .target import ExportFormat
from .text import CSV, JSON


__all__ = [
    "EXPORT_FORMATS",
    "ExportFormat",
    "ExportResult",
    "export_profile",
    "read_export",
    "MitsubaTabphase",
    "MCXInverseCDF",
    "mitsuba_values",
    "mcx_invcdf",
    "encoded_errors",
    "smallest_passing_size",
]


# -- registry ----------------------------------------------------------------------------------
#: Registry of export formats: name -> :class:`~phasedb.export.target.ExportFormat`, each
#: declared by its own module. A new target is a module with its entry, and a line here.
EXPORT_FORMATS: Mapping[str, ExportFormat] = MappingProxyType(
    {f.name: f for f in (MITSUBA, MCX, CSV, JSON)})


def _format(name) -> ExportFormat:
    return lookup(EXPORT_FORMATS, name, "export format")



@dataclass
class ExportResult:
    """What :func:`export_profile` wrote and how well it encodes the profile.

    Attributes
    ----------
    format : str
    text : str
        The exported document (write it to a file as is).
    size : int
        Values (mitsuba, mcx) or table intervals ``T`` (csv, json: ``T + 1`` rows).
    metadata : dict
        Tissue, wavelength, source, citation, database ``source_hash``, the profile's
        estimated error and its basis, units, options.
    errors : dict
        Measured by re-reading ``text`` as the target program does (noise-free):
        ``cdf_error_measured`` (max ``|C_encoded - C_i|`` at the measured angles, a fraction),
        ``bin_error_pct`` (worst ``|F_encoded - F_i| / F_i`` over the measured bins that
        hold probability, in percent), ``empty_bin_leak`` (the probability the encoding puts
        into bins the profile leaves empty, ``F_i = 0``; 0 for a profile without such
        bins), ``leak_beyond_max`` (probability beyond the last measured angle),
        ``cdf_error_sup`` (``sup |C_encoded - C_model|`` over a dense grid of angles,
        against the model named in ``metadata``).
    sidecar : dict or None
        For formats whose document holds no metadata (mitsuba): ``metadata`` and ``errors``
        as one JSON object, to be written beside the document.
    """

    format: str
    text: str
    size: int
    metadata: dict = field(default_factory=dict)
    errors: dict = field(default_factory=dict)
    sidecar: dict | None = None

    def to_dict(self) -> dict:
        return {"format": self.format, "size": self.size, "metadata": self.metadata,
                "errors": self.errors}


def encoded_errors(dist, profile: Profile, model_profile=None) -> dict:
    """Errors of an encoded distribution ``dist`` against ``profile`` (see :class:`ExportResult`).

    Parameters
    ----------
    dist : distribution
        Has ``cdf`` and ``bin_fractions(edges)`` (a reader of :func:`read_export`).
    profile : Profile
        The measured (or reconstructed) profile that was exported.
    model_profile : Profile, optional
        The model between the measured angles for ``cdf_error_sup`` (default ``profile``).
    """
    model = profile if model_profile is None else model_profile
    c = np.asarray(dist.cdf(profile.theta_upper))
    dense = np.linspace(0.0, profile.theta_max, 20001)
    # and the encoding's own grid nodes inside the range (where its read-out kinks)
    nodes = getattr(dist, "mu_nodes", None)
    if nodes is None:
        nodes = getattr(dist, "padded", None)
    if nodes is not None:
        t = theta_from_mu(np.asarray(nodes, dtype=np.float64))
        dense = np.concatenate([dense, t[t <= profile.theta_max]])
    dense = np.union1d(dense, profile.theta_upper)
    want = profile.bin_fractions()
    got = np.asarray(dist.bin_fractions(np.concatenate([[0.0], profile.theta_upper])))
    full = want > 0
    rel = np.abs(got[full] - want[full]) / want[full]
    return {
        "cdf_error_measured": float(np.max(np.abs(c - profile.cumulative))),
        "bin_error_pct": float(100.0 * np.max(rel)),
        # A relative error is undefined for a bin the profile leaves empty: what the
        # encoding puts there is reported as a probability.
        "empty_bin_leak": float(np.sum(np.clip(got[~full], 0.0, None))),
        "leak_beyond_max": float(1.0 - dist.cdf(profile.theta_max)),
        "cdf_error_sup": float(np.max(np.abs(np.asarray(dist.cdf(dense)) - model.cdf(dense)))),
    }


def _encode(fmt, profile, n, options):
    """Write ``profile`` at size ``n`` and measure it: ``(text, dist, read metadata, errors)``."""
    text = fmt.write(profile, n, **options)
    dist, meta = fmt.read(text)
    model = fmt.model(dist, profile, options)
    return text, dist, meta, encoded_errors(dist, profile, model), model


def _passes(fmt, errors) -> bool:
    return ((fmt.cdf_tolerance is None or errors["cdf_error_sup"] <= fmt.cdf_tolerance)
            and (fmt.measured_tolerance is None
                 or errors["cdf_error_measured"] <= fmt.measured_tolerance))


def _failure(fmt, errors) -> str:
    """Which check an export missed, in words with the numbers."""
    if fmt.measured_tolerance is not None and errors["cdf_error_measured"] > fmt.measured_tolerance:
        return (f"misses the measured cumulative by {errors['cdf_error_measured']:.3g} at a "
                f"measured angle (tolerance {fmt.measured_tolerance:g})")
    return (f"strays from the profile's model by {errors['cdf_error_sup']:.3g} between the "
            f"measured angles (worst cumulative error over all angles; tolerance "
            f"{fmt.cdf_tolerance:g})")


#: Sizes below the bisection's answer that :func:`smallest_passing_size` also tries.
SIZE_SCAN = 64


def smallest_passing_size(profile: Profile, format: str, *, start: int | None = None,
                          stop: int = 65536, **options) -> int | None:
    """The smallest size found in ``[start, stop]`` whose export meets the format's checks.

    The sizes double from ``start`` to the first that passes, then bisect down to a passing
    size whose predecessor fails; because the error is not quite monotone in the size (it
    depends on where the grid falls relative to the narrow forward bins), the
    :data:`SIZE_SCAN` sizes below that are tried as well and the smallest passing one is
    returned. None if no doubled size up to ``stop`` (nor ``stop`` itself) passes.
    """
    fmt = _format(format)
    lo = 3 if start is None else int(start)
    seen = {}

    def passes(n):
        if n not in seen:
            try:
                seen[n] = _passes(fmt, _encode(fmt, profile, n, options)[3])
            except ParameterError:
                seen[n] = False
        return seen[n]

    hi = lo
    while hi < stop and not passes(hi):
        hi *= 2
    if hi >= stop:
        hi = stop
        if not passes(hi):
            return None
    fail = max(lo - 1, hi // 2) if hi > lo else lo - 1
    while hi - fail > 1:
        mid = (hi + fail) // 2
        if passes(mid):
            hi = mid
        else:
            fail = mid
    best = hi
    for n in range(hi - 1, max(hi - 1 - SIZE_SCAN, lo - 1), -1):
        if passes(n):
            best = n
    return best


def export_profile(profile: Profile, format: str, *, size: int | None = None, **options) -> ExportResult:
    """Export ``profile`` in ``format``, measure the round trip, and refuse a bad export.

    Parameters
    ----------
    profile : Profile
    format : str
        A key of :data:`EXPORT_FORMATS`.
    size : int, optional
        Values (mitsuba, mcx) or table intervals ``T`` (csv, json). If None, the format's
        default; for mitsuba, if the default misses the cdf tolerance
        (:data:`~phasedb.export.mitsuba.MITSUBA_CDF_TOLERANCE`), the next size that meets it.
    **options
        ``model=`` for mitsuba/mcx (``"linear-mu"`` or ``"linear-theta"``; default the
        format's ``default_model``: linear-mu for mitsuba, linear-theta for mcx),
        ``mcx_version=`` for mcx (a key of :data:`~phasedb.export.mcx.MCX_VERSIONS`),
        ``method=`` for csv/json (a table method, default ``"linear"``).

    Returns
    -------
    ExportResult

    Raises
    ------
    ParameterError
        An unknown option or value; or an explicit ``size`` whose export, read back as the
        target program reads it, misses the format's cdf tolerance (over all angles against
        the model, and at the measured angles)
        (the message names the smallest size found that meets it).
    """
    fmt = _format(format)
    for k in options:
        if k not in fmt.options:
            raise ParameterError(
                f"export format {fmt.name!r} takes no option {k!r}; its options are "
                f"{', '.join(fmt.options) or 'none'}"
            )
    if fmt.check_options is not None:
        fmt.check_options(options)
    n = fmt.default_size if size is None else size
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ParameterError(f"--size for {fmt.name} must be an integer, got {n!r}")
    check_memory(int(n) * fmt.peak_bytes_per_value,
                 f"--size {n} ({fmt.name} export: text, read-back and check)",
                 "choose a smaller --size")
    text, dist, meta, errors, model = _encode(fmt, profile, n, options)
    if not _passes(fmt, errors):
        if size is None:
            n = smallest_passing_size(profile, fmt.name, start=n + 1, stop=4 * n, **options)
            if n is None:
                raise ParameterError(
                    f"no {fmt.name} export of {profile.tissue} at {profile.wavelength_nm:g} nm "
                    f"up to size {4 * fmt.default_size} meets the cdf tolerance "
                    f"{fmt.cdf_tolerance:g} over all angles and {fmt.measured_tolerance:g} at "
                    "the measured ones (its regular grid in cos theta cannot follow this "
                    "profile's jumps between bins); pass a larger --size or another --model, "
                    "or export the table itself (--format csv or json)"
                )
            text, dist, meta, errors, model = _encode(fmt, profile, n, options)
        else:
            best = smallest_passing_size(profile, fmt.name, **options)
            hint = (f"the smallest size that meets both checks is {best}" if best is not None
                    else "no size up to 65536 meets them; try another --model")
            raise ParameterError(
                f"--size {n}: the {fmt.name} export of {profile.tissue} at "
                f"{profile.wavelength_nm:g} nm {_failure(fmt, errors)}; {hint}"
            )
    metadata = fmt.metadata_of(profile, meta, model, options)
    metadata["size"] = int(n)
    sidecar = None
    if not fmt.self_describing:
        sidecar = {"format": f"phasedb-{fmt.name}-sidecar", "version": 1,
                   "describes": f"{fmt.description}; {int(n)} values"} | profile_metadata(
            profile) | {"model": model.interpolation, "size": int(n), "errors": errors,
                        "cdf_tolerance": fmt.cdf_tolerance,
                        "measured_tolerance": fmt.measured_tolerance}
    return ExportResult(fmt.name, text, int(n), metadata, errors, sidecar)


def read_export(text: str, format: str):
    """Read an exported document as its target program would: ``(distribution, metadata)``.

    The distribution has ``cdf``, ``ppf``, ``pdf`` and ``sample``; for mitsuba and mcx it is
    the program's interpretation (:class:`MitsubaTabphase`, :class:`MCXInverseCDF`), for
    csv and json the :class:`~phasedb.table.LookupTable` itself.
    """
    return _format(format).read(text)
