"""The phantom sheets carried by the transport: reflectance, transmittance, their differences.

Each sheet (:mod:`.sheets`) is one layer of the transport (:func:`phasedb.transport.run`),
lit by a pencil beam at normal incidence, traced once per phase function of
:data:`~.sheets.METHODS`: with the measured profile (``phase = "measured"``: the database
profile through the default look-up table), with HG of the RMS-fitted g truncated at the
last measured angle (``"hg-fit-truncated"``, the control), with HG of the RMS-fitted g
(``"hg-fit"``) and with HG of the literature g (``"hg:G"``). The
transport takes lengths in mm and coefficients in 1/mm; a length unit is passed as 1 mm
(the tallies depend only on the optical thickness, the albedo and the indices).

The runs of one sheet share their seed and their batches (common random numbers), so
batch ``b`` of every method starts from the same stream: the difference of two methods is
estimated batch by batch, and the spread of those independent batch differences is its
standard error (:func:`paired_difference`) whatever the correlation between the methods.
A difference is called significant at ``|z| >= 3`` (:data:`SIGNIFICANT_Z`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ...foundation.errors import ParameterError
from ...transport import Layer, Sample, run
from .sheets import (
    METHODS,
    MU_A_PER_UNIT,
    MU_S_PER_UNIT,
    N_AMBIENT,
    N_SHEET,
    SheetPhases,
    optical_thickness,
    sheet_seed,
)

__all__ = [
    "SIGNIFICANT_Z",
    "ANGLE_BINS",
    "TALLIES",
    "sheet_sample",
    "transport_sheet",
    "paired_difference",
    "SheetTallies",
]

#: |difference| / standard error from which a difference is called significant.
SIGNIFICANT_Z = 3.0
#: Exit-angle bins of the transmittance by angle (uniform over 0-90 deg: 3 deg each).
ANGLE_BINS = 30
#: The scalar tallies compared: result key -> transport tally name.
TALLIES = {"diffuse_reflectance": "diffuse_r", "transmittance": "total_t"}


def sheet_sample(phases: SheetPhases, method: str, thickness: float) -> Sample:
    """The transport sample of one sheet of ``thickness`` (length units) with ``method``."""
    if method not in METHODS:
        raise ParameterError(f"method = {method!r} is not one of {', '.join(METHODS)}")
    if method == "hg-lit":
        phase, tissue, wl = f"hg:{phases.g_lit!r}", None, None
    else:
        phase, tissue, wl = method, phases.tissue, phases.wavelength_nm
    layer = Layer(float(thickness), N_SHEET, MU_A_PER_UNIT, MU_S_PER_UNIT, phase, tissue=tissue,
                  wavelength_nm=wl)
    return Sample([layer], n_above=N_AMBIENT, n_below=N_AMBIENT, angle_bins=ANGLE_BINS)


def paired_difference(a, b, tally: str):
    """``(a - b, standard error)`` of transport tally ``tally`` from paired batches.

    ``a`` and ``b`` are :class:`~phasedb.transport.TransportResult` of the same photons,
    seed and batches; the estimate is that of the batch-wise differences (the transport's
    own batch estimator applied to ``a.rows - b.rows``). Arrays have the wavelength axis
    of the results removed (one wavelength).
    """
    if a.seed != b.seed or not np.array_equal(a.counts, b.counts):
        raise ParameterError("paired differences need runs with the same seed and batches")
    value, se = replace(a, rows=a.rows - b.rows).estimate(tally)
    return value[0], se[0]


def _z(value, se):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(se > 0, value / se, np.where(value == 0, 0.0, np.inf * np.sign(value)))


@dataclass
class SheetTallies:
    """The runs of one sheet (one per method) and their comparison.

    Attributes
    ----------
    phases : SheetPhases
    thickness : float
        Length units.
    results : dict
        method -> :class:`~phasedb.transport.TransportResult`.
    """

    phases: SheetPhases
    thickness: float
    results: dict

    @property
    def optical_thickness(self) -> float:
        return optical_thickness(self.thickness)

    def value(self, method: str, key: str):
        """``(value, standard error)`` of a scalar tally (a key of :data:`TALLIES`)."""
        v, se = self.results[method].estimate(TALLIES[key])
        return float(v[0, 0]), float(se[0, 0])

    def angle(self, method: str):
        """Transmittance by exit angle: ``(per_sr, per_sr_se)``, each shape (ANGLE_BINS,)."""
        r = self.results[method]
        v, se = r.estimate("t_angle")
        omega = r.solid_angle_sr()
        return v[0] / omega, se[0] / omega

    @property
    def edges_deg(self) -> np.ndarray:
        return self.results[METHODS[0]].edges_deg

    def difference(self, other: str, key: str):
        """``(measured - other, standard error, z)`` of a scalar tally."""
        v, se = paired_difference(self.results["measured"], self.results[other], TALLIES[key])
        return float(v[0]), float(se[0]), float(_z(v[0], se[0]))

    def angle_difference(self, other: str):
        """Per exit-angle bin: ``(measured - other, standard error, z)`` of the transmittance."""
        v, se = paired_difference(self.results["measured"], self.results[other], "t_angle")
        return v, se, _z(v, se)

    def to_dict(self) -> dict:
        """Every number of the sheet (values, standard errors, differences), JSON-ready."""
        out = {"thickness": self.thickness, "optical_thickness": self.optical_thickness,
               "methods": {}, "differences": {}}
        for m in METHODS:
            row = {}
            for key in TALLIES:
                row[key], row[f"{key}_se"] = self.value(m, key)
            per_sr, per_sr_se = self.angle(m)
            row["transmittance_by_angle"] = {"edges_deg": self.edges_deg, "per_sr": per_sr,
                                             "per_sr_se": per_sr_se}
            row["layer"] = self.results[m].layers[0][0]
            out["methods"][m] = row
        for other in METHODS[1:]:
            row = {}
            for key in TALLIES:
                d, se, z = self.difference(other, key)
                row[key] = {"difference": d, "se": se, "z": z,
                            "significant": bool(abs(z) >= SIGNIFICANT_Z)}
            d, se, z = self.angle_difference(other)
            finite = np.isfinite(z)
            row["transmittance_by_angle"] = {
                "difference": d, "se": se, "z": z,
                "max_abs_z": float(np.max(np.abs(z[finite]))) if finite.any() else 0.0,
                "bins_significant": int(np.sum(np.abs(z[finite]) >= SIGNIFICANT_Z)),
                "bins": int(z.size),
            }
            out["differences"][other] = row
        return out


def transport_sheet(phases: SheetPhases, thickness: float, *, photons: int, seed: int, db=None,
                    threads=None) -> SheetTallies:
    """Trace one sheet with every method of :data:`METHODS` (shared seed and batches)."""
    s = sheet_seed(seed, "transport", phases.tissue, phases.wavelength_nm, float(thickness))
    results = {m: run(sheet_sample(phases, m, thickness), photons=photons, seed=s, threads=threads,
                      db=db)
               for m in METHODS}
    return SheetTallies(phases, float(thickness), results)
