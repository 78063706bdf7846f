"""Building a scene's table set from a database: each table the smallest that meets the target."""

from __future__ import annotations

import json

import numpy as np

from .. import __version__
from ..database.db import PhaseDB
from ..foundation.errors import ParameterError
from ..foundation.numerics import MAX_CALL_BYTES
from ..phase.table import TABLE_METHODS, LookupTable
from .table_accuracy import cdf_distance, sized_by_bins, table_bin_error_pct
from .io import MaterialData
from .scene import Scene
from .tableset import TableSet

__all__ = ["build_tables"]


def build_tables(scene: Scene, db=None, *, progress: bool = False) -> TableSet:
    """Build the tables ``scene`` needs from database ``db`` (default: the shipped data).

    Each (material, wavelength) gets the profile ``db.profile(tissue, wavelength_nm,
    extrapolate=policy)`` (measured, interpolated across wavelength, or extrapolated by the
    material's explicit policy) and the smallest table meeting the scene's accuracy target:
    ``LookupTable.sized`` for ``cdf_error``, the same doubling-and-bisection search on the
    exact bin fractions for ``bin_error_pct``. Materials with the same tissue and policy,
    and identical tables (a clamped tissue outside its range), are stored once.

    Raises
    ------
    UnknownTissueError, WavelengthError
        From :meth:`Scene.check`.
    ParameterError
        A target no table up to ``scene.max_size`` reaches (names the material and wavelength).
    """
    if db is None:
        db = PhaseDB.open()
    scene.check(db)
    dtype = np.dtype(scene.precision)
    built = _size_tables(scene, db, dtype, progress)
    nodes, offsets = _pack_nodes(built, dtype)
    M, W = len(scene.materials), scene.wavelengths_nm.size
    size = np.zeros((M, W), np.int64)
    offset = np.zeros((M, W), np.int64)
    theta_max = np.zeros((M, W))
    cdf_err = np.zeros((M, W))
    bin_err = np.zeros((M, W))
    materials = []
    for i, m in enumerate(scene.materials):
        key = (m.tissue, m.extrapolate)
        rows = built[key]
        for k, (prof, t) in enumerate(rows):
            size[i, k] = t.size
            offset[i, k] = offsets[(key, k)]
            theta_max[i, k] = t.theta_max
            cdf_err[i, k] = t.cdf_error()
            bin_err[i, k] = table_bin_error_pct(t, prof)
        materials.append(_material_data(m, rows, scene))
    return TableSet(wavelengths_nm=scene.wavelengths_nm, nodes=nodes, size=size, offset=offset,
                    theta_max=theta_max, cdf_error=cdf_err, bin_error_pct=bin_err,
                    materials=materials, metadata=_metadata(scene, db))


def _size_tables(scene: Scene, db, dtype, progress: bool) -> dict:
    """``(tissue, policy) -> [(profile, table) per wavelength]``, each table sized to target."""
    todo = list(dict.fromkeys((m.tissue, m.extrapolate) for m in scene.materials))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo) * scene.wavelengths_nm.size, desc="tables", unit="table",
                   disable=None, leave=False)
    built = {}
    try:
        for tissue, policy in todo:
            rows = []
            for wl in scene.wavelengths_nm:
                prof = db.profile(tissue, float(wl), extrapolate=None if policy == "error" else policy)
                rows.append((prof, _sized_table(scene, prof, dtype)))
                if bar is not None:
                    bar.update(1)
            built[(tissue, policy)] = rows
    finally:
        if bar is not None:
            bar.close()
    return built


#: Peak memory per table node while a table is built and its errors measured, bytes
#: (1.2 GB at T = 2**20, measured with ru_maxrss): bounds the sizes a search may try.
SIZING_BYTES_PER_NODE = 1100


def _sized_table(scene: Scene, prof, dtype) -> LookupTable:
    """The smallest table of ``prof`` meeting the scene's target, or the one-line error.

    The search tries sizes up to ``tables.max_size``, and no further than the memory one
    call may use (:data:`phasedb.foundation.numerics.MAX_CALL_BYTES`): a target that would need more
    is refused with the memory it would take, not run out of memory.
    """
    cap = min(scene.max_size, MAX_CALL_BYTES // SIZING_BYTES_PER_NODE)
    try:
        if scene.accuracy.kind == "cdf_error":
            return LookupTable.sized(prof, scene.accuracy.value, method=scene.method,
                                     dtype=dtype, max_size=cap)
        return sized_by_bins(prof, scene.accuracy.value, scene.method, dtype, cap)
    except ParameterError as exc:
        if cap < scene.max_size:
            need = scene.max_size * SIZING_BYTES_PER_NODE
            raise ParameterError(
                f"{prof.tissue} at {prof.wavelength_nm:g} nm: {exc}; trying sizes up to "
                f"tables.max_size = {scene.max_size} would need {need / 1e9:.3g} GB of memory, "
                f"more than the {MAX_CALL_BYTES / 1e9:.3g} GB one call may use "
                "(phasedb.foundation.numerics.MAX_CALL_BYTES); loosen [accuracy]"
            ) from None
        raise ParameterError(
            f"{prof.tissue} at {prof.wavelength_nm:g} nm: {exc}; loosen [accuracy] or raise "
            "tables.max_size"
        ) from None


def _pack_nodes(built: dict, dtype):
    """Every distinct table's nodes end to end, and each table's offset into them.

    Identical tables (e.g. a clamped tissue's tables outside its range) are stored once.
    """
    chunks, offsets, seen, pos = [], {}, {}, 0
    for key, rows in built.items():
        for k, (_, t) in enumerate(rows):
            blob = np.asarray(t.nodes).tobytes()
            if blob not in seen:
                seen[blob] = pos
                chunks.append(np.asarray(t.nodes))
                pos += t.nodes.size
            offsets[(key, k)] = seen[blob]
    return np.concatenate(chunks).astype(dtype), offsets


def _material_data(m, rows, scene: Scene) -> MaterialData:
    """A material's record, with its ``between`` mode resolved against the target."""
    dist = np.array([cdf_distance(rows[k][1], rows[k + 1][1]) for k in range(len(rows) - 1)])
    bound = float(dist.max()) if dist.size else 0.0
    between = scene.between
    if between == "auto":
        if scene.accuracy.kind == "cdf_error":
            ok = bound <= scene.accuracy.value
        else:
            fmin = min(float(np.min(p.bin_fractions()[p.bin_fractions() > 0])) for p, _ in rows)
            ok = 2.0 * bound / fmin * 100.0 <= scene.accuracy.value
        between = "nearest" if ok else "interpolate"
    profs = [p for p, _ in rows]
    return MaterialData(
        name=m.name, tissue=m.tissue, extrapolate=m.extrapolate, between=between,
        between_bound=bound,
        theta_upper_deg=np.asarray(profs[0].theta_upper_deg, dtype=np.float64),
        cumulative=np.stack([p.cumulative for p in profs]),
        source=[p.source for p in profs],
        estimated_error_pct=np.array([np.nan if p.estimated_error_pct is None
                                      else p.estimated_error_pct for p in profs]),
        adjacent_cdf_distance=dist,
    )


def _metadata(scene: Scene, db) -> dict:
    """The file's root attributes: provenance of the scene, the database and the method."""
    return {
        "created_by": f"phasedb {__version__}",
        "scene_name": scene.name,
        "scene_toml": scene.text,
        "scene_json": json.dumps(scene.to_dict()),
        "database_path": str(db.path),
        "database_source_hash": db.source_hash,
        "database_layout_version": int(db.layout_version),
        "method": scene.method,
        "kind": TABLE_METHODS[scene.method].kind,
        "model": TABLE_METHODS[scene.method].model,
        "precision": scene.precision,
        # continuous tables hold their profile's cumulatives off the uniform grid
        "grid": "breakpoints",
        "accuracy_kind": scene.accuracy.kind,
        "accuracy_value": float(scene.accuracy.value),
    }
