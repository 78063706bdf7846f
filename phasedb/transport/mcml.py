"""MCML 1.2.2's output arrays from a run's grid tallies, with MCML's sums and normalisations.

The photon loop scores three arrays on MCML's grid (:class:`~phasedb.transport.tallies.Grid`):
absorbed weight ``A_rz[ir, iz]``, light leaving the top ``Rd_ra[ir, ia]`` and the bottom
``Tt_ra[ir, ia]``. Everything else MCML writes is made from them here, as MCML's
``SumScaleResult`` (mcmlio.c) makes it, batch by batch so that every array has its standard
error from the spread of the batches:

- ``A_z = sum_r A_rz``, ``Rd_r = sum_a Rd_ra``, ``Rd_a = sum_r Rd_ra`` (and the same for Tt);
- ``A_l``: each depth bin's ``A_z`` credited to the layer holding the bin's centre (MCML's
  ``IzToLayer``; it is the true per-layer absorption only when layer boundaries fall on the
  grid's lines and the grid reaches the bottom: ``absorbed_by_layer`` is always that);
- per photon, then divided by MCML's measures, with its ``PI = 3.1415926``:
  ``A_rz`` by the ring volume ``2 PI (ir + 0.5) dr^2 dz``, ``A_z`` by ``dz``, ``Rd_r`` by the ring
  area ``2 PI (ir + 0.5) dr^2``, ``Rd_a`` by the solid angle ``2 PI sin(alpha_c) da`` (no cosine),
  ``Rd_ra`` by ``4 PI^2 dr^2 sin(da / 2) (ir + 0.5) sin(2 alpha_c)`` (ring area times the cosine
  of the exit angle times the exact solid angle ``4 PI sin(alpha_c) sin(da / 2)``);
- fluence ``A / mu_a`` of the layer at the bin's centre, where that mu_a > 0 (NaN in bins
  whose layer does not absorb): ``fluence_rz`` per unit area (what MCML's ``conv`` prints as
  F_rz), ``fluence_z`` = ``A_z / mu_a`` a pure number (the fluence per unit incident
  power density of a wide beam, conv's F_z).

Lengths are in ``unit`` (``"mm"``, phasedb's, or ``"cm"``, MCML's): densities per mm^3 or
per cm^3 and so on.
"""

from __future__ import annotations

import numpy as np

from ..foundation.errors import ParameterError
from .estimate import estimate_rows
from .tallies import MCML_PI, Grid

__all__ = ["mcml_arrays", "grid_layers", "MCML_ARRAYS", "UNITS"]

#: The arrays :func:`mcml_arrays` returns, in the order MCML writes them, then fluence.
MCML_ARRAYS = ("Rsp", "Rd", "A", "Tt", "A_l", "A_z", "Rd_r", "Rd_a", "Tt_r", "Tt_a", "A_rz",
               "Rd_ra", "Tt_ra", "fluence_z", "fluence_rz")

#: Length unit -> millimetres per unit.
UNITS = {"mm": 1.0, "cm": 10.0}


def _unit_of(name, unit):
    """The physical unit of array ``name`` for length unit ``unit``."""
    return {"Rsp": "-", "Rd": "-", "A": "-", "Tt": "-", "A_l": "-", "A_z": f"1/{unit}",
            "Rd_r": f"1/{unit}2", "Tt_r": f"1/{unit}2", "Rd_a": "1/sr", "Tt_a": "1/sr",
            "A_rz": f"1/{unit}3", "Rd_ra": f"1/({unit}2 sr)", "Tt_ra": f"1/({unit}2 sr)",
            "fluence_z": "-", "fluence_rz": f"1/{unit}2"}[name]


def grid_layers(grid: Grid, thickness_mm) -> np.ndarray:
    """Layer (0-based) of each depth bin: the layer holding the bin's centre, the last
    layer below the stack (MCML's ``IzToLayer``). Shape (nz,)."""
    bottoms = np.cumsum(np.asarray(thickness_mm, dtype=float))
    centres = (np.arange(grid.nz) + 0.5) * grid.dz_mm
    # MCML: while (iz + 0.5) dz >= z1[i] and i < L: i += 1
    return np.minimum(np.searchsorted(bottoms, centres, side="right"), bottoms.size - 1)


def mcml_arrays(result, unit: str = "mm") -> dict:
    """MCML's arrays of ``result`` (a :class:`~phasedb.transport.TransportResult` with a grid).

    Parameters
    ----------
    result : TransportResult
    unit : {"mm", "cm"}
        Length unit of the densities and of the grid coordinates.

    Returns
    -------
    dict
        ``name -> (value, standard_error)`` for every name of :data:`MCML_ARRAYS`, each
        with a leading wavelength axis of length W: scalars (W,), ``A_l`` (W, L), ``A_z``
        and ``fluence_z`` (W, nz), ``Rd_r``/``Tt_r`` (W, nr), ``Rd_a``/``Tt_a`` (W, na),
        ``A_rz``/``fluence_rz`` (W, nr, nz), ``Rd_ra``/``Tt_ra`` (W, nr, na); and ``"units"``:
        name -> unit string.
    """
    if unit not in UNITS:
        raise ParameterError(f"unit = {unit!r} is not a length unit here; choose 'mm' or 'cm'")
    grid = result.grid
    if grid is None:
        raise ParameterError("this result has no MCML grid; give [tally] dz_mm, nz, dr_mm, nr "
                             "and na (or an .mci file) to score MCML's arrays")
    per_mm = UNITS[unit]
    lay = result.layout()
    rows = result.rows
    arz = lay.view(rows, "a_rz")    # (W, B, nr, nz)
    rdra = lay.view(rows, "rd_ra")  # (W, B, nr, na)
    ttra = lay.view(rows, "tt_ra")
    thick = [layer["thickness_mm"] for layer in result.sample["layers"]]
    mua = np.array([layer["mu_a_per_mm"] for layer in result.sample["layers"]]) * per_mm
    iz_layer = grid_layers(grid, thick)
    L = len(thick)
    a_z = arz.sum(axis=2)
    a_l = np.stack([a_z[..., iz_layer == k].sum(axis=-1) for k in range(L)], axis=-1)
    per_batch = {
        "Rsp": lay.view(rows, "specular")[..., 0],
        "Rd": rdra.sum(axis=(2, 3)), "A": arz.sum(axis=(2, 3)), "Tt": ttra.sum(axis=(2, 3)),
        "A_l": a_l, "A_z": a_z,
        "Rd_r": rdra.sum(axis=3), "Rd_a": rdra.sum(axis=2),
        "Tt_r": ttra.sum(axis=3), "Tt_a": ttra.sum(axis=2),
        "A_rz": arz, "Rd_ra": rdra, "Tt_ra": ttra,
    }
    dz = grid.dz_mm / per_mm
    dr = grid.dr_mm / per_mm
    da = grid.da_rad
    h = np.arange(grid.nr) + 0.5
    ac = (np.arange(grid.na) + 0.5) * da
    ring = 2.0 * MCML_PI * h * dr * dr
    scale = {
        "A_z": np.full(grid.nz, dz),
        "A_rz": (ring * dz)[:, None],
        "Rd_r": ring, "Tt_r": ring,
        "Rd_a": 2.0 * MCML_PI * np.sin(ac) * da, "Tt_a": 2.0 * MCML_PI * np.sin(ac) * da,
    }
    scale["Rd_ra"] = scale["Tt_ra"] = (4.0 * MCML_PI * MCML_PI * dr * dr * np.sin(da / 2)
                                       * h[:, None] * np.sin(2.0 * ac)[None, :])
    out = {}
    for name, batches in per_batch.items():
        value, se = estimate_rows(batches, result.counts)
        if name in scale:
            value, se = value / scale[name], se / scale[name]
        out[name] = (value, se)
    with np.errstate(divide="ignore", invalid="ignore"):
        mua_z = np.where(mua[iz_layer] > 0, mua[iz_layer], np.nan)
    a_z, a_z_se = out["A_z"]
    out["fluence_z"] = (a_z / mua_z, a_z_se / mua_z)
    a_rz, a_rz_se = out["A_rz"]
    out["fluence_rz"] = (a_rz / mua_z, a_rz_se / mua_z)
    out["units"] = {name: _unit_of(name, unit) for name in MCML_ARRAYS}
    return out
