"""The measurements: reading, validating and storing measured scattering profiles.

``loader`` reads and validates the CSV files, ``profile`` holds :class:`Profile` (one cumulative
profile with its interpolation between measured angles), ``store`` owns the HDF5 layout of a
database and the atomic write every phasedb file goes through, ``score_spline`` the stored
form of a model's scores as a cubic B-spline and its deterministic decoder. This is the
lowest layer above the foundation (:mod:`phasedb.foundation.errors`, :mod:`phasedb.foundation.numerics`, :mod:`phasedb.foundation.jsonable`): it
imports nothing else of phasedb.
"""
