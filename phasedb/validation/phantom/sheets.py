"""The phantom sheets: their geometry, their coefficients and the four phase functions compared.

The last experiment of Baranoski, Krishnaswamy and Kimmel renders thin translucent sheets
whose interior scatters with the measured profile or with HG, at surface separations of
0.2, 0.9, 1.2 and 1.8 length units. The paper gives no coefficients, so phasedb states its
own (in 1 / length unit, the unit the separations are given in):

* scattering ``mu_s = 5`` and absorption ``mu_a = 0.05`` (albedo 0.990): the four sheets
  then have optical thickness ``(mu_s + mu_a) d`` of about 1, 4.5, 6 and 9, from "mostly
  unscattered" to "every photon scattered several times", and the sweep of optical thickness
  (0.1 to 10, the same coefficients, thickness ``tau / (mu_s + mu_a)``) shows the whole range;
* refractive index 1.0 inside and outside: index-matched faces, so that the sheets differ
  only by their phase function (no Fresnel reflection or total internal reflection mixing the
  directions), and so that Mitsuba's next-event estimation reaches the lights through the
  faces (behind a ``dielectric`` face the back-lit renders are dominated by noise at these
  sample counts). :data:`N_SHEET` may be changed; the transport and the renders follow it.

Each sheet is traced and rendered with four phase functions (:data:`METHODS`): the
measured profile (the transport's look-up table; Mitsuba's ``tabphase`` from phasedb's
exporter), HG with the g of the profile's RMS fit truncated at the last measured angle and
renormalised (the fit's own model, :class:`phasedb.phase.truncated.TruncatedHG`), that HG
over the whole sphere, and HG with the literature g of van Gemert et al.
(:data:`phasedb.validation.experiments.LITERATURE_G`). The measured profile scatters
nothing beyond its last measured angle, HG covers the sphere: the truncated HG is the
control that separates the two, measured against it being the profile's shape alone and it
against HG-fit the missing tail alone.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from ...foundation.errors import ParameterError
from ...phase.fit import fit_hg
from ..experiments import EXPERIMENT_CASES, LITERATURE_G

__all__ = [
    "SEPARATIONS",
    "MU_S_PER_UNIT",
    "MU_A_PER_UNIT",
    "N_SHEET",
    "N_AMBIENT",
    "OPTICAL_THICKNESSES",
    "METHODS",
    "METHOD_LABELS",
    "METHOD_SHORT",
    "CASES",
    "SheetPhases",
    "sheet_phases",
    "optical_thickness",
    "thickness_for",
    "check_separations",
    "sheet_seed",
    "available_cases",
]

#: Surface separations of the paper's sheets (length units).
SEPARATIONS = (0.2, 0.9, 1.2, 1.8)
#: Scattering and absorption coefficients of every sheet (1 / length unit).
MU_S_PER_UNIT = 5.0
MU_A_PER_UNIT = 0.05
#: Refractive index of the sheet and of the medium around it.
N_SHEET = 1.0
N_AMBIENT = 1.0
#: Optical thicknesses of the sweep, 0.1 to 10, log-spaced.
OPTICAL_THICKNESSES = tuple(float(t) for t in np.geomspace(0.1, 10.0, 9))
#: The phase functions compared, in the order every table shows them.
METHODS = ("measured", "hg-fit-truncated", "hg-fit", "hg-lit")
METHOD_LABELS = {
    "measured": "measured",
    "hg-fit-truncated": "HG, RMS-fitted g, truncated at the last measured angle",
    "hg-fit": "HG, RMS-fitted g",
    "hg-lit": "HG, literature g",
}
METHOD_SHORT = {"measured": "measured", "hg-fit-truncated": "HG-fit-trunc", "hg-fit": "HG-fit",
                "hg-lit": "HG-lit"}
#: (tissue, wavelength_nm) of the sheets: the published experiments' cases.
CASES = EXPERIMENT_CASES


def optical_thickness(thickness: float) -> float:
    """``(mu_a + mu_s) d`` of a sheet of thickness ``d`` (length units)."""
    return (MU_S_PER_UNIT + MU_A_PER_UNIT) * float(thickness)


def thickness_for(tau: float) -> float:
    """The thickness (length units) of a sheet of optical thickness ``tau``."""
    return float(tau) / (MU_S_PER_UNIT + MU_A_PER_UNIT)


def check_separations(values) -> tuple:
    """Separations as a tuple of positive finite floats, or a ParameterError naming them."""
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not np.isfinite(v) or v <= 0:
            raise ParameterError(
                f"separations must be positive finite lengths, got {v!r}; the paper's are "
                f"{', '.join(f'{s:g}' for s in SEPARATIONS)}"
            )
        out.append(float(v))
    if not out:
        raise ParameterError("separations is empty; give at least one sheet thickness")
    return tuple(out)


@dataclass(frozen=True)
class SheetPhases:
    """The phase functions of one (tissue, wavelength) case.

    Attributes
    ----------
    tissue : str
    wavelength_nm : float
    profile : Profile
        The measured profile (from the database).
    g_fit : float
        g of the profile's RMS fit (:func:`phasedb.phase.fit.fit_hg`).
    g_lit : float
        The literature g (van Gemert et al. 1989).
    """

    tissue: str
    wavelength_nm: float
    profile: object
    g_fit: float
    g_lit: float

    def g(self, method: str) -> float | None:
        """HG's g for ``method`` (None for ``"measured"``)."""
        return {"measured": None, "hg-fit-truncated": self.g_fit, "hg-fit": self.g_fit,
                "hg-lit": self.g_lit}[method]

    @property
    def label(self) -> str:
        return f"{self.tissue.replace('_', ' ')}, {self.wavelength_nm:g} nm"


def available_cases(db, cases=CASES) -> tuple:
    """The cases of ``cases`` that ``db`` measures (the sheets need the literature g, so only
    published cases qualify)."""
    have = {(t, float(w)) for t in db.tissues for w in db.wavelengths(t)}
    return tuple((t, float(w)) for t, w in cases if (t, float(w)) in have)


def sheet_phases(db, tissue: str, wavelength_nm: float) -> SheetPhases:
    """The measured profile and both HG g of a case of :data:`CASES`."""
    key = (tissue, float(wavelength_nm))
    if key not in LITERATURE_G:
        cases = ", ".join(f"{t} {w:g}" for t, w in CASES)
        raise ParameterError(
            f"no literature g for {tissue} at {wavelength_nm:g} nm; the phantom sheets take "
            f"the published cases: {cases}"
        )
    prof = db.profile(tissue, float(wavelength_nm))
    return SheetPhases(tissue, float(wavelength_nm), prof, float(fit_hg(prof, "rms").g),
                       float(LITERATURE_G[key]))


def sheet_seed(seed: int, *keys) -> int:
    """A 32-bit seed from the study's ``seed`` and ``keys`` (case, sheet, view, pass...).

    The same keys give the same seed, so the three phase functions of one sheet share their
    random streams (common random numbers) while different sheets and passes stay
    independent.
    """
    # Each key as 8 bytes of its BLAKE2 digest: long keys stay distinct (no truncation).
    words = [int(seed)] + [int.from_bytes(hashlib.blake2b(repr(k).encode(), digest_size=8).digest(),
                                          "little") for k in keys]
    return int(np.random.SeedSequence(words).generate_state(1, np.uint32)[0])
