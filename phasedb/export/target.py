"""What an export target is: :class:`ExportFormat`, the entry each target module declares.

Every target module (:mod:`.mitsuba`, :mod:`.mcx`, :mod:`.text`) ends with its entry (or
entries); :data:`phasedb.export.formats.EXPORT_FORMATS` lists them. Everything
:func:`~phasedb.export.formats.export_profile` does differently per target -- which options
it takes and how they are checked, which model its errors are measured against, what its
metadata says, how much memory a value costs, which checks a size must pass -- is a field
here, so a new target is one module with its entry and one line in the registry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from ..measured.profile import CDF_INTERPOLATIONS
from ..foundation.numerics import lookup

__all__ = ["ExportFormat", "check_model_option", "profile_model", "profile_document_metadata"]


def check_model_option(options) -> None:
    """Refuse a ``model=`` that is not a cdf interpolation (one line naming the valid ones)."""
    if "model" in options:
        lookup(CDF_INTERPOLATIONS, options["model"], "model")


def profile_model(fmt: "ExportFormat"):
    """``model_of`` for targets that encode the profile under a ``model=`` option: the profile
    with that interpolation (the format's ``default_model`` when not given)."""

    def model_of(dist, profile, options):
        return profile.with_interpolation(options.get("model", fmt.default_model))

    return model_of


def profile_document_metadata(profile, read_meta, model, options) -> dict:
    """``metadata_of`` for targets whose document does not restate the profile: the
    profile's own metadata (without its measured points) and the model."""
    from .metadata import profile_metadata

    out = profile_metadata(profile) | {"model": model.interpolation}
    out.pop("cumulative")
    out.pop("theta_upper_deg")
    return out


@dataclass(frozen=True)
class ExportFormat:
    """One export target: how to write a profile, how the target program reads it back, and
    everything :func:`~phasedb.export.formats.export_profile` needs to know about it.

    Attributes
    ----------
    name, suffix : str
        Registry key and the file suffix.
    default_size : int
        Values (or table intervals) when ``size`` is not given.
    write : callable
        ``write(profile, size, **options) -> str``.
    read : callable
        ``read(text) -> (distribution, metadata)``, the program's interpretation.
    options : tuple of str
        Keyword options ``write`` accepts.
    description : str
    cdf_tolerance, measured_tolerance : float or None
        Largest ``cdf_error_sup`` (over all angles, against the model) and
        ``cdf_error_measured`` (at the measured angles) an export may have; None: no
        size-dependent check.
    self_describing : bool
        Whether the document carries its metadata; if not, a sidecar is made.
    default_model : str or None
        The profile's model between the measured angles when ``model=`` is not given.
    peak_bytes_per_value : int
        Peak memory per value while writing, re-reading and checking an export.
    check_options : callable or None
        ``check_options(options)``: refuse bad option values (ParameterError).
    model_of : callable or None
        ``model_of(dist, profile, options)``: the model the errors are measured against;
        None: :func:`profile_model` of this format.
    metadata_of : callable
        ``metadata_of(profile, read_meta, model, options) -> dict``.
    """

    name: str
    suffix: str
    default_size: int
    write: Callable
    read: Callable
    options: tuple = ()
    description: str = ""
    cdf_tolerance: float | None = None
    measured_tolerance: float | None = None
    self_describing: bool = True
    default_model: str | None = None
    peak_bytes_per_value: int = 1100
    check_options: Callable | None = None
    model_of: Callable | None = None
    metadata_of: Callable = profile_document_metadata

    def model(self, dist, profile, options):
        """The model this export's errors are measured against."""
        fn = self.model_of if self.model_of is not None else profile_model(self)
        return fn(dist, profile, options)
