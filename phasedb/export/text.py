"""The inverse-CDF table itself, as CSV or JSON, with its metadata.

A :class:`~phasedb.table.LookupTable` (default method ``"linear"``, ``T = 1000``) as
rows ``q, theta_rad, one_minus_cos_theta`` with its metadata (tissue, wavelength,
source, the profile's estimated error, method, model, achieved cdf and bin errors,
units) in ``#`` comment lines (CSV) or keys (JSON); numbers with 17 significant digits,
so reading them back gives the table bit for bit.
"""

from __future__ import annotations

import csv
import io
import json

import numpy as np

from ..foundation.errors import DataFileError
from ..measured.profile import Profile
from ..foundation.numerics import lookup, one_minus_cos
from ..phase.table import TABLE_METHODS, LookupTable
from ..scene.table_accuracy import table_bin_error_pct, table_model_for
from .metadata import profile_metadata
from .target import ExportFormat

__all__ = ["write_csv", "read_csv", "write_json", "read_json", "CSV", "JSON"]


def _table_for(profile, size, method="linear"):

    return LookupTable.from_profile(profile, method=method, size=size)


def _table_payload(profile, size, method="linear"):

    t = _table_for(profile, size, method)

    kind = TABLE_METHODS[t.method].kind
    T = t.size
    n = t.nodes.size
    # the breakpoints: the grid j / T plus the profile's cumulatives off it (table module)
    q = np.arange(n) / T if kind == "step" else np.asarray(t.q_nodes)
    theta = t.theta_nodes
    omc = one_minus_cos(theta)
    if kind == "mu":
        omc = t.nodes.astype(np.float64)
    meta = profile_metadata(profile) | {
        "method": t.method,
        "model": _model_name(t.method),
        "size": T,
        "theta_max_rad": t.theta_max,
        "rows": n,
        "size_note": ("size counts the intervals T of the table's uniform grid q = j / T; a "
                      "continuous table has T + 1 rows on that grid plus one row at each of "
                      "the profile's cumulatives that falls off it (rows gives the count); "
                      "'published' has T rows (entries)"),
        "cdf_error": t.cdf_error(),
        "cdf_error_note": ("sup over [0, theta_max] of |C_table(theta) - C_model(theta)|, a "
                           "fraction, against the model named in 'model' (noise-free)"),
        "bin_error_pct": table_bin_error_pct(t, profile),
        "bin_error_pct_note": ("worst |F_table - F_i| / F_i over the measured bins, in percent "
                               "(exact bin probabilities of the table, no sampling)"),
        "units": {"q": "fraction (0..1): cumulative probability from the forward direction",
                  "cumulative": "fraction (0..1)",
                  "theta_rad": "rad (polar scattering angle, 0 = forward)",
                  "one_minus_cos_theta": "1"},
        "reading": _reading(t.method),
    }
    return t, meta, q, theta, omc


def _model_name(method):

    return TABLE_METHODS[method].model


def _reading(method):

    kind = TABLE_METHODS[method].kind
    if kind == "step":
        return "theta = theta_rad[floor(xi * size)] (T equally likely angles)"
    if kind == "mu":
        return ("1 - cos theta linear in q between rows j and j + 1 with q_j <= xi < q_(j+1); "
                "theta = 2 asin(sqrt((1 - cos theta) / 2))")
    return "theta linear in q between rows j and j + 1 with q_j <= xi < q_(j+1)"


def write_csv(profile, size, method="linear"):
    t, meta, q, theta, omc = _table_payload(profile, size, method)
    buf = io.StringIO()
    buf.write("# phasedb inverse-CDF look-up table\n")
    for k, v in meta.items():
        buf.write(f"# {k}: {json.dumps(v)}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["q", "theta_rad", "one_minus_cos_theta"])
    for a, b, c in zip(q, theta, omc):
        w.writerow([repr(float(a)), repr(float(b)), repr(float(c))])
    return buf.getvalue()


def _table_from(meta, theta, omc, q=None):
    method = meta.get("method")
    kind = lookup(TABLE_METHODS, method, "table method", DataFileError).kind
    nodes = omc if kind == "mu" else theta
    prof = None
    if "cumulative" in meta and "theta_upper_deg" in meta:
        prof = Profile(meta.get("tissue", "unknown"), meta.get("wavelength_nm", 1.0),
                       meta["theta_upper_deg"], meta["cumulative"],
                       source=meta.get("source", "measured"),
                       estimated_error_pct=meta.get("profile_estimated_error_pct"))
    model = None
    if prof is not None:

        model = table_model_for(prof, method)
    grid = {}
    if kind != "step" and q is not None:
        grid = {"q_nodes": np.asarray(q, dtype=np.float64), "grid_size": meta.get("size")}
    return LookupTable(np.asarray(nodes), method=method, theta_max=float(meta["theta_max_rad"]),
                       model=model, source=prof, **grid)


def read_csv(text):
    meta, rows = {}, []
    lines = text.splitlines()
    body = []
    for line in lines:
        if line.startswith("#"):
            key, sep, value = line[1:].partition(":")
            if sep:
                try:
                    meta[key.strip()] = json.loads(value)
                except json.JSONDecodeError:
                    meta[key.strip()] = value.strip()
        elif line.strip():
            body.append(line)
    reader = csv.reader(body)
    header = next(reader, None)
    if header != ["q", "theta_rad", "one_minus_cos_theta"]:
        raise DataFileError(f"table CSV: expected header q,theta_rad,one_minus_cos_theta, got {header}")
    for i, row in enumerate(reader, start=2):
        try:
            rows.append([float(x) for x in row])
        except ValueError:
            raise DataFileError(f"table CSV row {i}: not numbers: {row}") from None
    a = np.asarray(rows, dtype=np.float64)
    return _table_from(meta, a[:, 1], a[:, 2], a[:, 0]), meta


def write_json(profile, size, method="linear"):
    t, meta, q, theta, omc = _table_payload(profile, size, method)
    doc = {"format": "phasedb-table", "version": 1} | meta | {
        "q": q.tolist(), "theta_rad": theta.tolist(), "one_minus_cos_theta": omc.tolist()}
    return json.dumps(doc, indent=1)


def read_json(text):
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataFileError(f"table JSON: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != "phasedb-table":
        raise DataFileError("table JSON: not a phasedb table (format != 'phasedb-table')")
    meta = {k: v for k, v in doc.items() if k not in ("q", "theta_rad", "one_minus_cos_theta")}
    return _table_from(meta, np.asarray(doc["theta_rad"], float),
                       np.asarray(doc["one_minus_cos_theta"], float),
                       np.asarray(doc["q"], float)), meta


def _table_model(dist, profile, options):
    """The table's own model (the one its method interpolates the profile with)."""
    return dist.model


def _document_metadata(profile, read_meta, model, options) -> dict:
    """The document restates everything: its metadata, without the arrays."""
    return {k: v for k, v in read_meta.items() if k not in ("cumulative", "theta_upper_deg", "q")}


#: The registry entries (:data:`phasedb.export.formats.EXPORT_FORMATS`); peak memory measured
#: with /usr/bin/time (4.5 GB at --size 4194304).
CSV = ExportFormat("csv", ".csv", 1000, write_csv, read_csv, ("method",),
                   "the inverse-CDF table as CSV rows with # metadata",
                   model_of=_table_model, metadata_of=_document_metadata)
JSON = ExportFormat("json", ".json", 1000, write_json, read_json, ("method",),
                    "the inverse-CDF table as one JSON object with metadata",
                    model_of=_table_model, metadata_of=_document_metadata)
