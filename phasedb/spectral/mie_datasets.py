"""Dense datasets computed from Mie theory, written as dense HDF5 inputs and cached.

``phasedb build --mie intralipid`` builds a database from :func:`mie_dataset`'s file: the
Intralipid-10% phantom (:func:`phasedb.spectral.mie.intralipid_cumulative`) from 400 to
1000 nm every 1 nm, on 0.5-degree bins over the full sphere (601 x 360 profiles), by
default. The file has the layout of :mod:`phasedb.measured.dense` plus the ensemble's
``g`` and scattering cross-section per wavelength, and records how it was made. It is
computed once per grid and kept in a cache folder (a few tens of seconds for the default
grid on one core; reduced grids for tests take well under a second).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from types import MappingProxyType

import numpy as np

from ..foundation.errors import ParameterError, unknown_name_error
from ..measured.store import atomic_write
from ..foundation.numerics import check_memory

__all__ = ["MIE_DATASETS", "mie_dataset", "write_intralipid", "write_beads", "BEADS"]

#: Bumped whenever the generator's numbers change, so cached files are recomputed.
GENERATOR_VERSION = 1

_INTRALIPID_CITATION = (
    "Intralipid-10% computed by Mie theory (phasedb.spectral.mie.intralipid_cumulative): "
    "droplet diameters after Michels, Foschum & Kienle, Opt. Express 16, 5907 (2008), "
    "doi:10.1364/OE.16.005907 (Table 2 coefficients; a soybean oil index attributed to it, "
    "not checked against its text), water index of "
    "Daimon & Masumura, Appl. Opt. 46, 3811 (2007), doi:10.1364/AO.46.003811 (24 deg C). "
    "Computed, not measured."
)


def write_intralipid(path, *, start_nm: float = 400.0, stop_nm: float = 1000.0,
                     step_nm: float = 1.0, bin_deg: float = 0.5, n_diameters: int = 48,
                     nodes_per_bin: int = 4, chunk_rows: int = 64) -> Path:
    """Compute the Intralipid-10% profiles and write them as a dense HDF5 file.

    Wavelengths ``start_nm..stop_nm`` every ``step_nm``; bins of ``bin_deg`` from 0 to
    180 deg. Computed and written ``chunk_rows`` wavelengths at a time (memory bounded by
    a chunk, not the grid). Atomic: a failure leaves no file.

    Returns
    -------
    pathlib.Path
    """
    from .mie import intralipid_cumulative

    def compute(w, edges):
        return intralipid_cumulative(w, edges, n_diameters=n_diameters,
                                     nodes_per_bin=nodes_per_bin)

    return _write_dense(path, "intralipid", _INTRALIPID_CITATION,
                        "10.1364/OE.16.005907, 10.1364/AO.46.003811",
                        {"function": "phasedb.spectral.mie.intralipid_cumulative",
                         "version": GENERATOR_VERSION, "n_diameters": n_diameters,
                         "nodes_per_bin": nodes_per_bin},
                        _grid(start_nm, stop_nm, step_nm), bin_deg, compute, chunk_rows,
                        "um^2 per droplet")


#: Polystyrene microspheres in water (a common calibration phantom): radius 1 um, a
#: log-normal spread of 5 % (sigma of ln r), relative index 1.59 / 1.33. Spheres this large
#: and this alike scatter with ripples that move with wavelength: a dense spectrum that is
#: hard to compress.
BEADS = {"median_radius_um": 1.0, "sigma_ln": 0.05, "m_rel": 1.59 / 1.33}

_BEADS_CITATION = (
    "Polystyrene microspheres (radius 1 um, 5 % log-normal spread, relative index "
    "1.59/1.33) in water, computed by Mie theory (phasedb.spectral.mie."
    "polydisperse_cumulative; Bohren & Huffman 1983). Made-up test data: computed, not "
    "measured."
)


def write_beads(path, *, start_nm: float = 400.0, stop_nm: float = 1000.0,
                step_nm: float = 2.0, bin_deg: float = 1.0, nodes_per_bin: int = 4,
                chunk_rows: int = 64) -> Path:
    """Compute the :data:`BEADS` suspension's profiles and write them as a dense HDF5 file.

    As :func:`write_intralipid` (by default 301 wavelengths x 180 one-degree bins); the
    size-parameter grid is fine enough (0.5 % steps) that the narrow size distribution's
    ripples are resolved rather than aliased.
    """
    from .mie import SizeDistribution, mie_kernel, angular_nodes, polydisperse_cumulative, \
        size_parameter_grid

    dist = SizeDistribution(((1.0, BEADS["median_radius_um"], BEADS["sigma_ln"]),),
                            r_min_um=0.75, r_max_um=1.35)
    state = {}

    def compute(w, edges):
        if "kernel" not in state:  # one kernel for every chunk of wavelengths
            k = 2.0 * np.pi * 1.33 / (np.array([float(start_nm), float(stop_nm)]) / 1000.0)
            state["x"] = size_parameter_grid(k.min() * dist.r_min_um, k.max() * dist.r_max_um,
                                             rel_step=0.005)
            theta, _ = angular_nodes(edges, nodes_per_bin)
            state["kernel"] = mie_kernel(state["x"], np.cos(theta.ravel()), m_rel=BEADS["m_rel"])
        cum, g = polydisperse_cumulative(w, edges, dist, kernel=state["kernel"],
                                         x_grid=state["x"], m_rel=BEADS["m_rel"],
                                         nodes_per_bin=nodes_per_bin)
        return cum, g, np.full(w.shape, np.nan)

    return _write_dense(path, "beads", _BEADS_CITATION, "",
                        {"function": "phasedb.spectral.mie.polydisperse_cumulative",
                         "version": GENERATOR_VERSION, **BEADS,
                         "nodes_per_bin": nodes_per_bin},
                        _grid(start_nm, stop_nm, step_nm), bin_deg, compute, chunk_rows,
                        "not computed (NaN)")


def _write_dense(path, name, citation, doi, generator, w, bin_deg, compute, chunk_rows,
                 sigma_units) -> Path:
    """A dense HDF5 file of tissue ``name``: ``compute(w_chunk, edges) -> (cumulative, g,
    sigma_sca_um2)`` on bins of ``bin_deg`` over the full sphere, written ``chunk_rows``
    wavelengths at a time, atomically."""
    import h5py

    bin_deg = float(bin_deg)
    if not (np.isfinite(bin_deg) and 0.0 < bin_deg <= 90.0):
        raise ParameterError(f"--mie-bin-deg must divide 180 into two or more bins, got {bin_deg!r}")
    n_bins = int(round(180.0 / bin_deg))
    if not (n_bins >= 2 and abs(n_bins * bin_deg - 180.0) < 1e-9):
        raise ParameterError(f"--mie-bin-deg must divide 180 into two or more bins, got {bin_deg!r}")
    # The angular nodes and their work arrays (about 16 float64 per node) and one chunk of
    # cumulatives, before anything is allocated.
    rows = max(1, min(int(chunk_rows), w.size))
    check_memory(n_bins * (16 * 8 * int(generator["nodes_per_bin"]) + 8 * rows),
                 f"--mie-bin-deg {bin_deg:g} ({n_bins} bins)", "choose a wider --mie-bin-deg")
    edges = np.linspace(0.0, 180.0, n_bins + 1)

    def write(tmp):
        with h5py.File(tmp, "w") as f:
            f.attrs["description"] = citation
            g = f.create_group(f"tissues/{name}")
            g.attrs["citation"] = citation
            if doi:
                g.attrs["doi"] = doi
            g.attrs["quantity"] = ("cumulative fraction of singly scattered light within theta, "
                                   "over solid angle, full sphere")
            g.attrs["generator"] = json.dumps(generator)
            g.create_dataset("wavelength_nm", data=w).attrs["units"] = "nm"
            g.create_dataset("theta_upper_deg", data=edges[1:]).attrs["units"] = "deg"
            cum = g.create_dataset("cumulative", shape=(w.size, n_bins), dtype=np.float64,
                                   chunks=(rows, n_bins))
            cum.attrs["units"] = "1"
            gd = g.create_dataset("g", shape=(w.size,), dtype=np.float64)
            gd.attrs["units"] = "1"
            sd = g.create_dataset("sigma_sca_um2", shape=(w.size,), dtype=np.float64)
            sd.attrs["units"] = sigma_units
            for a in range(0, w.size, rows):
                b = min(w.size, a + rows)
                cum[a:b], gd[a:b], sd[a:b] = compute(w[a:b], edges)

    return atomic_write(path, write)


def _grid(start_nm, stop_nm, step_nm) -> np.ndarray:
    try:
        lo, hi, step = float(start_nm), float(stop_nm), float(step_nm)
    except (TypeError, ValueError):
        lo = hi = step = float("nan")
    if not (np.isfinite(lo) and np.isfinite(hi) and np.isfinite(step) and 0 < lo < hi
            and step > 0):
        raise ParameterError(
            f"need 0 < start_nm < stop_nm and step_nm > 0, got {start_nm!r}, {stop_nm!r}, "
            f"{step_nm!r} (--mie-step-nm)"
        )
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    if n < 2:
        raise ParameterError(f"--mie-step-nm {step_nm!r} leaves fewer than two wavelengths")
    return lo + step * np.arange(n)


#: Datasets ``phasedb build --mie NAME`` can compute: name -> writer(path, **grid).
MIE_DATASETS = MappingProxyType({"intralipid": write_intralipid, "beads": write_beads})


def mie_dataset(name: str, cache_dir, **grid) -> Path:
    """The dense HDF5 file of dataset ``name`` on ``grid``, computed once and cached.

    Parameters
    ----------
    name : str
        A key of :data:`MIE_DATASETS`.
    cache_dir : path-like
        Folder of the cached files (created if missing).
    **grid
        Passed to the writer (``step_nm``, ``bin_deg``, ...).

    Returns
    -------
    pathlib.Path
        ``<cache_dir>/mie-<name>-<hash of the grid and generator version>.h5``.
    """
    if name not in MIE_DATASETS:
        raise unknown_name_error("--mie dataset", name, MIE_DATASETS)
    key = json.dumps({"name": name, "version": GENERATOR_VERSION, **grid}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    folder = Path(cache_dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"mie-{name}-{digest}.h5"
    if not path.exists():
        MIE_DATASETS[name](path, **grid)
    return path
