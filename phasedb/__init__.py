"""phasedb: measured scattering profiles of organic tissue, for light transport.

The public API is re-exported here; see README.md.
"""

__version__ = "0.1.0"  # before the submodules, which record it

from .foundation.errors import (
    DatabaseError,
    DataFileError,
    ParameterError,
    PhaseDBError,
    UnknownTissueError,
    WavelengthError,
)
from .measured.profile import CDF_INTERPOLATIONS, Profile
from .measured.loader import load_csv
from .database.db import PhaseDB

# --- exports: hg ---
from .phase.hg import HenyeyGreenstein, TwoTermHG
from .phase.fit import FIT_METRICS, FitResult, fit_hg
from .foundation.geometry import orthonormal_basis, scatter_directions, scatter_directions_one_minus_cos

# --- exports: table ---
from .phase.table import DEFAULT_METHOD, TABLE_METHODS, LookupTable
from .validation.goniometer import Goniometer, noise_floor

# --- exports: spectral ---
from .spectral.pca import REPRESENTATIONS, SCORE_INTERPOLATIONS  # SpectralPCA: __getattr__
from .spectral.crossval import leave_one_out
from .database.db import EXTRAPOLATIONS

# --- exports: scene ---
from .scene.scene import Scene
from .scene.tableset import TableSet, load_tables
from .scene.build import build_tables
from .export.formats import EXPORT_FORMATS, export_profile, read_export

__all__ = [
    "__version__",
    "PhaseDBError",
    "ParameterError",
    "DataFileError",
    "UnknownTissueError",
    "WavelengthError",
    "DatabaseError",
    "Profile",
    "CDF_INTERPOLATIONS",
    "load_csv",
    "PhaseDB",
    # --- all: hg ---
    "HenyeyGreenstein",
    "TwoTermHG",
    "fit_hg",
    "FitResult",
    "FIT_METRICS",
    "scatter_directions",
    "scatter_directions_one_minus_cos",
    "orthonormal_basis",
    # --- all: table ---
    "LookupTable",
    "TABLE_METHODS",
    "DEFAULT_METHOD",
    "Goniometer",
    "noise_floor",
    # --- all: spectral ---
    "SpectralPCA",
    "REPRESENTATIONS",
    "SCORE_INTERPOLATIONS",
    "leave_one_out",
    "EXTRAPOLATIONS",
    # --- all: scene ---
    "Scene",
    "TableSet",
    "build_tables",
    "load_tables",
    "EXPORT_FORMATS",
    "export_profile",
    "read_export",
]


def __getattr__(name: str):
    # SpectralPCA derives from scikit-learn's BaseEstimator, whose import costs more than
    # phasedb's own: it is made on first use (PEP 562), not by ``import phasedb``.
    if name == "SpectralPCA":
        from .spectral import pca

        return pca.SpectralPCA
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
