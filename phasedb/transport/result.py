"""TransportResult: the tallies of a run with their standard errors, JSON and HDF5.

A run keeps every batch's tally row (``rows``, shape (W, B, K) for W wavelengths and B
batches; layout: the tally registry, :mod:`phasedb.transport.tallies`). Estimates are the batch rows
summed in batch order over the photon count; standard errors come from the spread of the
independent batches (the ratio estimator's, which for equal batches is the standard
deviation of the batch means over sqrt(B)). Nothing else is stored, so a saved result can be
re-estimated, merged or checked bit for bit.

Fractions are of the incident power. ``diffuse_reflectance`` is all light leaving the top
except the specular part (MCML's Rd, unscattered internal reflections included);
``transmittance`` all light leaving the bottom (MCML's Tt, the unscattered beam included).
The angle-resolved tallies hold the scattered light only: ``sum(reflectance_by_angle) +
unscattered_reflectance = diffuse_reflectance`` and likewise for transmittance, when the bins
cover [0, 90] degrees. ``per_sr`` divides a bin's fraction by the solid angle at its centre,
``2 pi sin(alpha_c) d alpha`` (MCML 1.2.2's ``Rd_a``, ``Tt_a``: no cosine factor).

A run with MCML's grid (``grid``) also has MCML's own arrays, defined as MCML defines them
(:mod:`phasedb.transport.mcml`: every leaving packet, unscattered ones included, overflow in
the last bins); ``to_dict`` adds them under MCML's names (``A_z``, ``Rd_ra``, ...), in mm.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..foundation.errors import DatabaseError
from ..measured.inputs import path_argument
from ..measured.sealed import (USERBLOCK_BYTES, check_hard_links, check_members, check_version,
                               float_attr, int_attr, json_attr, read_array, read_sealed, seal,
                               text_attr)
from .estimate import estimate_rows
from .tallies import Grid, tally_layout

__all__ = ["TransportResult", "load_result", "FORMAT_NAME", "LAYOUT_VERSION", "ENERGY_TOLERANCE"]

FORMAT_NAME = "phasedb-transport"
#: 2: sealed (SHA-256 in the user block), the seed stored as decimal text, MCML's grid
#: (``grid_json``, null without one; its three tallies at the end of a row). Files of layout 1
#: carry no checksum and are refused with the command that writes them again.
LAYOUT_VERSION = 2
READ_VERSIONS = frozenset({2})

_SCALARS = (
    ("specular_reflectance", "specular"),
    ("diffuse_reflectance", "diffuse_r"),
    ("unscattered_reflectance", "unscattered_r"),
    ("transmittance", "total_t"),
    ("unscattered_transmittance", "unscattered_t"),
)


@dataclass
class TransportResult:
    """The outcome of :func:`phasedb.transport.run`.

    Attributes
    ----------
    rows : ndarray, shape (W, B, K)
        Every batch's tally row, per wavelength of the sweep (W = 1 without a sweep).
    counts : ndarray, shape (B,)
        Photons per batch.
    n_layers : int
    edges_deg : ndarray, shape (A + 1,)
        Exit-angle bin edges (degrees).
    radial_edges_mm : ndarray, shape (R + 1,)
        Ring edges of R(r), T(r) (empty without a radial tally).
    grid : Grid or None
        MCML's tally grid (None: no grid tallies).
    seed : int
    sample : dict
        The sample's description (:meth:`Sample.to_dict`).
    layers : list of list of dict
        Per wavelength, per layer: the phase function used and where it came from
        (``source``, ``estimated_error_pct`` of interpolated profiles, fitted ``g``).
    wavelengths_nm : ndarray or None
        The sweep's wavelengths; None for a single run.
    elapsed_s : float
        Wall time of the tracing.
    runner : dict
        How it ran (threads, workers, scheduler): metadata only, the tallies do not depend
        on it.
    """

    rows: np.ndarray
    counts: np.ndarray
    n_layers: int
    edges_deg: np.ndarray
    radial_edges_mm: np.ndarray
    seed: int
    sample: dict
    layers: list
    wavelengths_nm: np.ndarray | None = None
    elapsed_s: float = float("nan")
    runner: dict = field(default_factory=dict)
    grid: Grid | None = None

    # -- estimates -------------------------------------------------------------------------
    @property
    def photons(self) -> int:
        return int(self.counts.sum())

    @property
    def photons_per_second(self) -> float:
        n = self.photons * self.rows.shape[0]
        return n / self.elapsed_s if self.elapsed_s > 0 else float("nan")

    def layout(self):
        """The tally layout of :attr:`rows` (:func:`phasedb.transport.tallies.tally_layout`)."""
        return tally_layout(self.n_layers, self.edges_deg.size - 1,
                            max(self.radial_edges_mm.size - 1, 0), self.grid)

    def estimate(self, name: str):
        """``(value, standard_error)`` of tally ``name`` (a name of the tally registry, or
        ``"absorbed"``), each with a leading wavelength axis of length W and the tally's
        shape after it (``(1,)`` for a scalar)."""
        lay = self.layout()
        if name == "absorbed":
            rows = self.rows[:, :, lay["absorbed_by_layer"]].sum(axis=2, keepdims=True)
        else:
            rows = lay.view(self.rows, name)
        return estimate_rows(rows, self.counts)

    def mcml(self, unit: str = "mm") -> dict:
        """MCML's arrays with their standard errors (:func:`phasedb.transport.mcml.mcml_arrays`)."""
        from .mcml import mcml_arrays

        return mcml_arrays(self, unit)

    def energy_residual(self) -> np.ndarray:
        """specular + diffuse + absorbed + transmittance + lost - (roulette gain - loss) - 1,
        per wavelength: zero to rounding in every run (the roulette's net weight is tallied)."""
        lay = self.layout()
        out = []
        for r in self.rows:
            total = r.sum(axis=0)
            got = (total[lay["specular"]] + total[lay["diffuse_r"]] + total[lay["total_t"]]
                   + total[lay["absorbed_by_layer"]].sum() + total[lay["lost"]]
                   - total[lay["roulette_gain"]] + total[lay["roulette_loss"]])
            out.append(float(got[0]) / self.photons - 1.0)
        return np.array(out)

    def solid_angle_sr(self) -> np.ndarray:
        """Solid angle per bin at its centre, ``2 pi sin(alpha_c) d alpha`` (MCML 1.2.2)."""
        e = np.radians(self.edges_deg)
        return 2.0 * np.pi * np.sin(0.5 * (e[1:] + e[:-1])) * np.diff(e)

    def ring_area_mm2(self) -> np.ndarray:
        """Area of each ring of the radial tally, ``2 pi r_c dr`` (MCML's Rd_r, Tt_r)."""
        r = self.radial_edges_mm
        return 2.0 * np.pi * 0.5 * (r[1:] + r[:-1]) * np.diff(r)

    def to_dict(self) -> dict:
        """The JSON object of ``phasedb transport --json`` (MCML's quantities, named in words).

        Every tally ``X`` has its standard error ``X_se``; for a sweep every tally is a list
        over ``wavelengths_nm``.
        """
        sweep = self.wavelengths_nm is not None

        def pick(a):
            return a if sweep else a[0]

        d = {}
        for key, name in _SCALARS:
            v, se = self.estimate(name)
            d[key], d[f"{key}_se"] = pick(v[:, 0]), pick(se[:, 0])
        v, se = self.estimate("absorbed")
        d["absorbed"], d["absorbed_se"] = pick(v[:, 0]), pick(se[:, 0])
        v, se = self.estimate("absorbed_by_layer")
        d["absorbed_by_layer"], d["absorbed_by_layer_se"] = pick(v), pick(se)
        g, gse = self.estimate("roulette_gain")
        lo, lose = self.estimate("roulette_loss")
        d["roulette_net"] = pick(g[:, 0] - lo[:, 0])
        d["energy_residual"] = pick(self.energy_residual())
        omega = self.solid_angle_sr()
        for key, name in (("reflectance_by_angle", "r_angle"), ("transmittance_by_angle", "t_angle")):
            v, se = self.estimate(name)
            d[key] = {
                "edges_deg": self.edges_deg,
                "fraction": pick(v),
                "fraction_se": pick(se),
                "per_sr": pick(v / omega),
                "per_sr_se": pick(se / omega),
            }
        if self.radial_edges_mm.size > 1:
            area = self.ring_area_mm2()
            for key, name in (("reflectance_by_radius", "r_radial"),
                              ("transmittance_by_radius", "t_radial")):
                v, se = self.estimate(name)
                d[key] = {
                    "edges_mm": self.radial_edges_mm,
                    "fraction": pick(v),
                    "fraction_se": pick(se),
                    "per_mm2": pick(v / area),
                    "per_mm2_se": pick(se / area),
                }
        if self.grid is not None:
            m = self.mcml("mm")
            for name in ("A_l", "A_z", "A_rz", "Rd_r", "Rd_a", "Rd_ra", "Tt_r", "Tt_a", "Tt_ra",
                         "fluence_z", "fluence_rz"):
                d[name], d[f"{name}_se"] = pick(m[name][0]), pick(m[name][1])
            g = self.grid
            d["mcml_grid"] = dict(
                g.to_dict(), da_rad=g.da_rad, z_mm=g.z_mm(), r_mm=g.r_mm(),
                alpha_rad=g.alpha_rad(),
                units={k: v for k, v in m["units"].items() if k in d},
                definition="MCML 1.2.2: every packet leaving (the unscattered beam in "
                           "the first angle bin), overflow in the last bin of each axis; "
                           "A_l credits each depth bin to the layer of its centre",
            )
        d["photons"] = self.photons
        d["seed"] = self.seed
        d["batches"] = int(self.counts.size)
        d["photons_per_second"] = self.photons_per_second
        d["elapsed_s"] = self.elapsed_s
        if sweep:
            d["wavelengths_nm"] = self.wavelengths_nm
        d["layers"] = self.layers if sweep else self.layers[0]
        d["sample"] = self.sample
        d["runner"] = self.runner
        return d

    # -- files -----------------------------------------------------------------------------
    def save(self, path, *, force: bool = False):
        """Write the result to HDF5 ``path`` atomically, sealed with its SHA-256 checksum
        (:func:`phasedb.measured.store.atomic_write`, :mod:`phasedb.measured.sealed`) and
        read back strictly before it replaces anything; returns the resolved path.

        ``force`` replaces a read-only file too.
        """
        import h5py

        from ..measured.store import atomic_write

        def write(tmp):
            with h5py.File(tmp, "w", userblock_size=USERBLOCK_BYTES) as f:
                f.attrs["format"] = FORMAT_NAME
                f.attrs["layout_version"] = LAYOUT_VERSION
                g = f.create_group("result")
                for key, data, units in (
                        ("rows", self.rows, "1"), ("counts", self.counts, "photon"),
                        ("edges_deg", self.edges_deg, "deg"),
                        ("radial_edges_mm", self.radial_edges_mm, "mm")):
                    ds = g.create_dataset(key, data=np.asarray(data))
                    ds.attrs["units"] = units
                if self.wavelengths_nm is not None:
                    ds = g.create_dataset("wavelengths_nm", data=np.asarray(self.wavelengths_nm,
                                                                            dtype=np.float64))
                    ds.attrs["units"] = "nm"
                g.attrs["n_layers"] = int(self.n_layers)
                g.attrs["seed"] = str(int(self.seed))  # text: seeds have any size
                g.attrs["elapsed_s"] = float(self.elapsed_s)
                g.attrs["sample_json"] = json.dumps(self.sample, allow_nan=False)
                g.attrs["layers_json"] = json.dumps(self.layers, allow_nan=False)
                g.attrs["runner_json"] = json.dumps(self.runner, allow_nan=False)
                g.attrs["grid_json"] = json.dumps(None if self.grid is None else self.grid.to_dict())
            seal(tmp, FORMAT_NAME)

        return atomic_write(path, write, verify=load_result, force=force)


#: Most tally columns, batches or wavelengths a result file may claim (a run of 2**62 photons
#: in batches of one would be 2**62 batches; the file's size bounds what is read).
_MAX_AXIS = 2**40
#: Relative rounding a batch's energy balance may show: its weights are sums of at most
#: 10**4-ish packets' float64 parts (measured 1e-15; a changed tally is far off).
ENERGY_TOLERANCE = 1e-9
_REBUILD = "phasedb transport SAMPLE.toml --out FILE"
_REQUIRED = ("rows", "counts", "edges_deg", "radial_edges_mm")
_ATTRS = ("n_layers", "seed", "elapsed_s", "sample_json", "layers_json", "runner_json",
          "grid_json")
_SEED = re.compile(r"(?:0|[1-9][0-9]{0,1000})\Z")


def load_result(path) -> TransportResult:
    """Read a result written by :meth:`TransportResult.save`, strictly.

    The checksum is verified before h5py parses anything; then the layout is checked
    (hard links only, the exact members, every attribute typed, every shape before its
    read), the values (finite, non-negative tallies, increasing edges, batch counts >= 1)
    and every batch's energy balance: specular + diffuse + absorbed + transmitted + lost
    light less roulette's net gain must equal the batch's photons to
    :data:`ENERGY_TOLERANCE`, so a changed tally is refused, not read.

    Raises
    ------
    DatabaseError
        One line naming the file and the problem: missing, not a regular file, no or a
        wrong checksum, not a transport result, a newer layout, or damaged contents.
    """
    path = path_argument(path, "path")
    if not path.exists():
        raise DatabaseError(f"no transport result at {path}; check the path")
    return read_sealed(path, _read_open, what="phasedb transport result", rebuild=_REBUILD,
                       fix=f"rerun '{_REBUILD}'", detail_chars=80)


def _read_open(f, path, max_bytes) -> TransportResult:
    import h5py

    def damaged(why):
        return DatabaseError(f"{path} is damaged: {why}; rerun '{_REBUILD}'")

    def newer(version):
        return DatabaseError(
            f"{path} has transport layout {version}, newer than this phasedb's "
            f"{LAYOUT_VERSION}; upgrade phasedb"
        )

    fmt = f.attrs.get("format")
    fmt = fmt.decode(errors="replace") if isinstance(fmt, bytes) else fmt
    if fmt != FORMAT_NAME:
        raise DatabaseError(f"{path} is not a phasedb transport result (format {str(fmt)[:40]!r})")
    check_version(f.attrs.get("layout_version"), READ_VERSIONS, damaged, newer)
    check_hard_links(f, damaged)
    check_members(f, ("result",), (), damaged)
    g = f["result"]
    if not isinstance(g, h5py.Group):
        raise damaged("/result is not a group")
    check_members(g, _REQUIRED, ("wavelengths_nm",), damaged)
    extra = sorted(set(g.attrs) - set(_ATTRS))
    if extra:
        raise damaged(f"/result carries attribute {extra[0][:40]!r}, which its layout has not")

    def array(key, ndim, shape=None, kind="f"):
        a = read_array(g, key, damaged, ndim=ndim, shape=shape, kind=kind, max_bytes=max_bytes)
        if kind == "f" and not np.all(np.isfinite(a)):
            raise damaged(f"dataset {key!r} holds non-finite values")
        return a

    n_layers = int_attr(g, "n_layers", damaged, lo=1, hi=_MAX_AXIS)
    seed_text = text_attr(g, "seed", damaged, max_chars=1001)
    if not _SEED.match(seed_text):
        raise damaged(f"attribute 'seed' is {seed_text[:40]!r}, not a non-negative integer")
    elapsed = float_attr(g, "elapsed_s", damaged, lo=0.0, nan=True)
    counts = array("counts", 1, kind="i")
    if counts.size == 0 or np.any(counts < 1) or np.any(counts > _MAX_PHOTONS):
        raise damaged("a batch count is below 1 or beyond 2**62 photons")
    counts = counts.astype(np.int64)
    if int(counts.sum(dtype=object)) > _MAX_PHOTONS:
        raise damaged("the batches hold more than 2**62 photons")
    edges = np.asarray(array("edges_deg", 1), dtype=np.float64)
    if edges.size < 2 or edges[0] < 0 or edges[-1] > 90 or np.any(np.diff(edges) <= 0):
        raise damaged("edges_deg are not >= 2 increasing angles in [0, 90] deg")
    radial = np.asarray(array("radial_edges_mm", 1), dtype=np.float64)
    if radial.size == 1 or (radial.size and (radial[0] != 0 or np.any(np.diff(radial) <= 0))):
        raise damaged("radial_edges_mm are neither empty nor increasing edges from 0 mm")
    grid_obj = json_attr(g, "grid_json", damaged)
    try:
        grid = None if grid_obj is None else Grid(**grid_obj)
    except (TypeError, ValueError) as exc:
        raise damaged(f"attribute 'grid_json' is not MCML's grid ({str(exc)[:60]})") from None
    K = tally_layout(n_layers, edges.size - 1, max(radial.size - 1, 0), grid).size
    rows = np.asarray(array("rows", 3, (None, counts.size, K)), dtype=np.float64)
    W = rows.shape[0]
    if W < 1:
        raise damaged("rows hold no wavelength")
    wl = None
    if "wavelengths_nm" in g:
        wl = np.asarray(array("wavelengths_nm", 1, (W,)), dtype=np.float64)
        if np.any(wl <= 0) or np.unique(wl).size != W:
            raise damaged("wavelengths_nm are not distinct positive wavelengths")
    elif W != 1:
        raise damaged(f"rows hold {W} wavelengths but the file lists none")
    _check_tallies(rows, counts, tally_layout(n_layers, edges.size - 1, max(radial.size - 1, 0),
                                              grid), damaged)
    sample = json_attr(g, "sample_json", damaged)
    layers = json_attr(g, "layers_json", damaged)
    runner = json_attr(g, "runner_json", damaged)
    _check_metadata(sample, layers, runner, n_layers, W, edges, radial, damaged)
    return TransportResult(
        rows=rows, counts=counts, n_layers=n_layers, edges_deg=edges, radial_edges_mm=radial,
        seed=int(seed_text), sample=sample, layers=layers, wavelengths_nm=wl,
        elapsed_s=elapsed, runner=runner, grid=grid,
    )


_MAX_PHOTONS = 2**62


def _check_tallies(rows, counts, lay, damaged) -> None:
    """Every tally non-negative, every part within its whole, every batch's energy balanced."""
    if np.any(rows < 0):
        raise damaged("a tally holds a negative weight")
    n = counts.astype(np.float64)

    def col(name):
        return rows[:, :, lay[name]].sum(axis=2)

    slack = ENERGY_TOLERANCE * n
    balance = (col("specular") + col("diffuse_r") + col("total_t") + col("absorbed_by_layer")
               + col("lost") - col("roulette_gain") + col("roulette_loss"))
    bad = np.abs(balance - n) > slack
    if np.any(bad):
        w, b = (int(i[0]) for i in np.nonzero(bad))
        raise damaged(f"batch {b} (wavelength {w}) does not balance its energy: the tallies "
                      f"add up to {balance[w, b] / n[b]:.6g} of its photons, not 1")
    for part, whole in (("unscattered_r", "diffuse_r"), ("unscattered_t", "total_t"),
                        ("r_angle", "diffuse_r"), ("t_angle", "total_t"),
                        ("r_radial", "diffuse_r"), ("t_radial", "total_t"),
                        ("rd_ra", "diffuse_r"), ("tt_ra", "total_t"),
                        ("a_rz", "absorbed_by_layer")):
        if np.any(col(part) > col(whole) + slack):
            raise damaged(f"tally {part} exceeds {whole}, the light it is part of")
    if np.any(col("specular") > n + slack):
        raise damaged("the specular reflectance of a batch exceeds its photons")


def _check_metadata(sample, layers, runner, n_layers, W, edges, radial, damaged) -> None:
    """The sample description, per-layer metadata and runner record agree with the tallies."""
    if not isinstance(sample, dict) or not isinstance(sample.get("layers"), list) \
            or len(sample["layers"]) != n_layers or not isinstance(sample.get("tally"), dict):
        raise damaged(f"sample_json does not describe {n_layers} layer(s) and a tally")
    tally = sample["tally"]
    if tally.get("angle_edges_deg") != edges.tolist() or \
            tally.get("radial_bins") != max(radial.size - 1, 0):
        raise damaged("sample_json's tally does not match the stored bin edges")
    if not isinstance(layers, list) or len(layers) != W or not all(
            isinstance(step, list) and len(step) == n_layers
            and all(isinstance(x, dict) for x in step) for step in layers):
        raise damaged(f"layers_json is not {W} list(s) of {n_layers} layer record(s)")
    for step in layers:
        for x in step:
            err = x.get("estimated_error_pct")
            if err is not None and (isinstance(err, bool) or not isinstance(err, (int, float))
                                    or err < 0):
                raise damaged(f"a layer's estimated_error_pct is {err!r}, not a number >= 0")
            g = x.get("g")
            if g is not None and (isinstance(g, bool) or not isinstance(g, (int, float))
                                  or not -1 <= g <= 1):
                raise damaged(f"a layer's fitted g is {g!r}, not in [-1, 1]")
    if not isinstance(runner, dict):
        raise damaged("runner_json is not an object")
