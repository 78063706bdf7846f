"""The ``phasedb`` command.

Each subcommand is one function ``_add_NAME(subparsers)`` that declares its arguments and
sets ``func``, a callable ``func(args) -> (human_text, json_object)``. :func:`main` prints
the text, or with ``--json`` the object as one JSON document on stdout. A
:class:`~phasedb.foundation.errors.PhaseDBError` (a user error) prints one line on stderr and exits
with status 2; nothing else is caught, so a bug still shows its traceback.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from . import __version__
from .foundation.errors import PhaseDBError
from .foundation.jsonable import to_jsonable

__all__ = ["main"]


def _common(parser: argparse.ArgumentParser, *, db: bool = True) -> None:
    """Options every subcommand shares."""
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    if db:
        parser.add_argument(
            "--db",
            metavar="PATH",
            default=None,
            help="database file (default: the one built from the shipped data)",
        )


def _float_arg(name):
    """An argparse type for a finite float whose error names the argument (plain ASCII
    decimals only: :func:`phasedb.foundation.numerics.parse_number`, the reader of measurement files)."""

    def parse(text):
        from .foundation.numerics import parse_number

        v = parse_number(text)
        if v is None or not np.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number, got {text!r}")
        return v

    return parse


def _add_force(parser: argparse.ArgumentParser) -> None:
    """The --force option of every subcommand that writes --out FILE."""
    parser.add_argument(
        "--force", action="store_true",
        help="replace --out even if it is read-only (a symlink is written through either way)",
    )


def _positive_int(name):
    """An argparse type for a count >= 1 (``1000``, ``1e3``: :func:`_count_arg`)."""
    return _count_arg(name, minimum=1)


def _add_extrapolate(parser: argparse.ArgumentParser) -> None:
    """The --extrapolate option of every subcommand that takes TISSUE WAVELENGTH_NM."""
    parser.add_argument(
        "--extrapolate",
        metavar="POLICY",
        default=None,
        help="outside the measured range: 'clamp' uses the nearest measured profile "
        "(default: refuse)",
    )


def _requested_profile(args, db=None):
    """The profile TISSUE WAVELENGTH_NM asks for, under ``--extrapolate``, from ``db`` (default:
    the database ``--db`` names)."""
    db = _open_db(args) if db is None else db
    return db.profile(args.tissue, args.wavelength_nm, extrapolate=args.extrapolate)


def _refuse_out_over_inputs(out, *inputs) -> None:
    """Refuse ``--out`` naming one of the command's inputs, given as ``(what, path)`` pairs
    (the database, a scene or sample file): the write would replace what the command reads."""
    import os

    from .foundation.errors import OutputError

    if out is None or not str(out):
        return
    for what, path in inputs:
        if path is None or not str(path):
            continue
        try:
            same = os.path.samefile(out, path)
        except (OSError, ValueError):  # either does not exist (yet): nothing to replace
            continue
        if same:
            raise OutputError(
                f"--out {out} is the {what} this command reads ({path}); writing it would "
                "replace it: choose another --out"
            )


def _db_path(args):
    """The database file a command reads: --db, else the default database's cache file."""
    from .database.db import default_database_path

    return args.db if args.db else default_database_path()


def _open_db(args):
    from .database.db import PhaseDB

    return PhaseDB.open(args.db)


# Subcommands register themselves in this list, in the order --help shows them.
_COMMANDS = []


def command(fn):
    """Decorator adding a subcommand declaration to :data:`_COMMANDS`."""
    _COMMANDS.append(fn)
    return fn


# --- commands: database (build, info, query) ---
def _parse_exclusion(text: str):
    from .foundation.errors import ParameterError
    from .foundation.numerics import parse_number

    tissue, sep, nm = text.rpartition(":")
    try:
        if not sep or not tissue:
            raise ValueError
        v = parse_number(nm)
        if v is None:
            raise ValueError
        return tissue, v
    except ValueError:
        raise ParameterError(
            f"--exclude {text!r} is not TISSUE:NM; write e.g. --exclude epidermis:436"
        ) from None


@command
def _add_build(sub):
    p = sub.add_parser(
        "build",
        help="build a database from the shipped data and/or measurement files",
        description="Build a database file from measurement CSVs (written atomically: a "
        "failed build leaves an existing file unchanged).",
    )
    _common(p, db=False)
    p.add_argument("--data", metavar="CSV", action="append", default=[], help="a measurement file (repeatable)")
    p.add_argument("--no-shipped", action="store_true", help="leave the shipped measurements out")
    p.add_argument("--out", metavar="PATH", default="phasedb.h5", help="database file (default: phasedb.h5)")
    _add_force(p)
    p.add_argument(
        "--exclude", metavar="TISSUE:NM", action="append", default=[], help="leave one measurement out (repeatable)"
    )
    p.add_argument("--renormalize", action="store_true", help="divide profiles not ending at 100 by their last value")
    p.add_argument("--hdf5", metavar="FILE", action="append", default=[],
                   help="a dense HDF5 file: /tissues/<name>/{wavelength_nm, theta_upper_deg, "
                   "cumulative} (repeatable)")
    p.add_argument("--mie", metavar="NAME", action="append", default=[],
                   help="add a dataset computed by Mie theory: 'intralipid' (Intralipid-10%%) "
                   "or 'beads' (polystyrene microspheres, hard to compress); computed once "
                   "and cached")
    p.add_argument("--mie-step-nm", metavar="NM", type=_float_arg("--mie-step-nm"), default=1.0,
                   help="--mie wavelength step, 400-1000 nm (default 1)")
    p.add_argument("--mie-bin-deg", metavar="DEG", type=_float_arg("--mie-bin-deg"), default=0.5,
                   help="--mie angular bin width over 0-180 deg (default 0.5)")
    p.add_argument("--model-tolerance-pp", metavar="TOL", type=_float_arg("--model-tolerance-pp"),
                   default=None,
                   help="keep the fewest PCA components that reconstruct every profile's "
                   "cumulative within TOL percentage points (default 0.05)")
    p.add_argument("--store", choices=("both", "model"), default="both",
                   help="both: raw profiles and model (default); model: the model only "
                   "(lossy; queries answered from it with the recorded error)")
    p.add_argument("--chunk-rows", metavar="N", type=_positive_int("--chunk-rows"), default=None,
                   help="fit --hdf5/--mie tissues out of core, N wavelengths at a time "
                   "(memory grows with N x bins, not with the number of wavelengths)")
    _add_cluster(p)

    def run(args):
        from .database.db import PhaseDB, default_database_path, shipped_data_files
        from .foundation.errors import DataFileError
        from .foundation.cluster import dask_client

        files = ([] if args.no_shipped else shipped_data_files()) + list(args.data)
        dense = list(args.hdf5)
        _refuse_out_over_inputs(args.out, *(("measurement file", f) for f in files + dense))
        if args.mie:
            from .spectral.mie_datasets import mie_dataset

            cache = default_database_path().parent
            dense += [mie_dataset(name, cache, step_nm=args.mie_step_nm, bin_deg=args.mie_bin_deg)
                      for name in args.mie]
        if not files and not dense:
            raise DataFileError("--no-shipped without --data, --hdf5 or --mie leaves nothing to "
                                "build; pass --data CSV")
        exclude = [_parse_exclusion(e) for e in args.exclude]
        with dask_client(args.workers, args.scheduler) as client:
            db = PhaseDB.build(files, out=args.out, exclude=exclude, renormalize=args.renormalize,
                               hdf5_files=dense, tolerance_pct=args.model_tolerance_pp,
                               store=args.store, chunk_rows=args.chunk_rows, client=client,
                               force=args.force)
        info = db.info()
        lines = [f"wrote {info['path']} ({info['size_bytes']} bytes, layout {info['layout_version']})"]
        for name, t in info["tissues"].items():
            lines.append(f"  {name}: {_wavelength_list(t['wavelengths_nm'])} nm; {_storage_line(t)}")
        return "\n".join(lines), info

    p.set_defaults(func=run)


def _add_cluster(parser: argparse.ArgumentParser) -> None:
    """Where a distributed computation runs (the same options as ``phasedb transport``)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--workers", metavar="N", type=_positive_int("--workers"), default=None,
                       help="run on a local dask cluster of N worker processes")
    group.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="run on the dask cluster whose scheduler is at ADDRESS")


def _wavelength_list(wavelengths_nm) -> str:
    """All wavelengths, or for dense grids the range and count."""
    w = list(wavelengths_nm)
    if len(w) <= 12:
        return ", ".join(f"{x:g}" for x in w)
    return f"{len(w)} wavelengths {w[0]:g}-{w[-1]:g}"


def _storage_line(t: dict) -> str:
    """One line: how a tissue is stored and what the model costs."""
    text = f"store {t['store']}, {t['components']} components"
    if t.get("model_storage") and t["store"] == "model":
        text += f" in {t['model_storage']['precision']}"
        scores = t["model_storage"].get("scores")
        if isinstance(scores, dict) and scores.get("kind") == "cubic B-spline":
            text += (f" (scores as a cubic B-spline, {scores['coefficients']} coefficients "
                     f"per component for {t['profiles']} wavelengths)")
    text += f", {t['bytes_stored']} of {t['bytes_raw']} raw bytes"
    if t["compression_ratio"] is not None:
        text += f" (ratio {t['compression_ratio']:.3g})"
    if t["max_reconstruction_error_pct"] is not None:
        text += (f", reconstruction error max {t['max_reconstruction_error_pct']:.3g} pp, "
                 f"mean {t['mean_reconstruction_error_pct']:.3g} pp")
    if t["store"] == "model" and t["compression_ratio"] is not None and t["compression_ratio"] < 1:
        text += "; the model is larger than the raw profiles here (few wavelengths)"
    return text


@command
def _add_info(sub):
    p = sub.add_parser("info", help="what a database holds: tissues, wavelengths, provenance")
    _common(p)

    def run(args):
        info = _open_db(args).info()
        lines = [
            f"database {info['path']} ({info['size_bytes']} bytes, layout {info['layout_version']})"
        ]
        for name, t in info["tissues"].items():
            resolution = ("" if t["resolution_pct"] is None
                          else f"; resolution {t['resolution_pct']:g} %")
            lines.append(
                f"  {name}: {_wavelength_list(t['wavelengths_nm'])} nm; "
                f"{len(t['theta_upper_deg'])} bins to {t['theta_upper_deg'][-1]:g} deg"
                f"{resolution}"
            )
            lines.append(f"    {_storage_line(t)}")
            lines.append(f"    {t['citation']}")
        meanings = list(dict.fromkeys(t.get("interpretation") for t in info["tissues"].values()))
        lines += [f"  {m}" for m in meanings if m]  # what the profiles are (transmission)
        return "\n".join(lines), info

    p.set_defaults(func=run)


@command
def _add_query(sub):
    p = sub.add_parser("query", help="one profile: cumulative and bin fractions per angle")
    _common(p)
    p.add_argument("tissue", metavar="TISSUE")
    p.add_argument("wavelength_nm", metavar="WAVELENGTH_NM", type=_float_arg("WAVELENGTH_NM"))
    _add_extrapolate(p)

    def run(args):
        prof = _requested_profile(args)
        obj = prof.to_dict()
        obj["estimated_error"] = _estimated_error(prof)
        obj["interpretation"] = prof.provenance.get("interpretation")
        if prof.source == "extrapolated":
            obj["extrapolation"] = prof.provenance.get("extrapolation")
        note = ""
        if prof.source == "model" and prof.reconstruction_error_pct is not None:
            note = (f"; reconstructed, within {prof.reconstruction_error_pct:.3g} pp of the raw "
                    "cumulative it replaced")
        elif prof.estimated_error_pct is not None:
            note = f"; estimated error {prof.estimated_error_pct:.2f} pp RMS per bin"
        elif prof.source == "extrapolated":
            note = f"; {prof.provenance.get('extrapolation')}, error unknown"
        lines = [
            f"{prof.tissue} at {prof.wavelength_nm:g} nm ({prof.source}{note}); mean cosine over "
            f"0-{prof.theta_upper_deg[-1]:g} deg: {prof.mean_cosine:.4f}",
            f"  {'upper edge (deg)':>16} {'cumulative':>10} {'bin fraction':>12}",
        ]
        for th, c, f in zip(prof.theta_upper_deg, prof.cumulative, prof.bin_fractions()):
            lines.append(f"  {th:16g} {c:10.4f} {f:12.4f}")
        return "\n".join(lines), obj

    p.set_defaults(func=run)

def _estimated_error(prof):
    """The JSON ``estimated_error`` of a queried profile (None when measured or unknown)."""
    if prof.estimated_error_pct is None:
        return None
    if prof.source == "model":
        return {
            "rms_bin_fraction_pct": prof.estimated_error_pct,
            "max_cumulative_pct": prof.reconstruction_error_pct,
            "basis": "the model's reconstruction of the stored raw profile, recorded at build time",
        }
    return {
        "rms_bin_fraction_pct": prof.estimated_error_pct,
        "basis": "leave-one-wavelength-out cross-validation of the PCA model at build time",
    }


# --- commands: hg (fit) ---
def _fit_line(r) -> str:
    from .phase.fit import METRIC_UNITS

    flag = "" if r.success else f"  (not converged: {r.message})"
    return (
        f"{r.tissue:>16} {r.wavelength_nm:6g} nm  {r.metric:>3}  g = {r.g:.4f}  "
        f"error = {r.error:.4f} {METRIC_UNITS[r.metric]}{flag}"
    )


@command
def _add_fit(sub):
    p = sub.add_parser(
        "fit",
        help="fit Henyey-Greenstein's g to measured profiles (docs/method.md section 4)",
        description="Fit g of a Henyey-Greenstein phase function, truncated at the last "
        "measured angle and renormalised, to a measured profile's bin fractions by "
        "Nelder-Mead. With --all: every measured tissue and wavelength, and every metric "
        "(or only --metric); --json then prints a JSON list of the per-fit objects.",
    )
    _common(p)
    p.add_argument("tissue", metavar="TISSUE", nargs="?")
    _add_extrapolate(p)
    p.add_argument(
        "wavelength_nm", metavar="WAVELENGTH_NM", nargs="?", type=_float_arg("WAVELENGTH_NM")
    )
    p.add_argument(
        "--metric",
        default=None,
        help="error metric: rms (default), abs or rel; with --all, restricts to this one",
    )
    p.add_argument(
        "--all", action="store_true", help="fit every measured tissue, wavelength and metric"
    )
    p.add_argument(
        "--family", default=None, metavar="NAME",
        help="fit analytic families instead: hg, mhg, ihg, gk, two-term-hg, ff, mie (the "
        "registry phasedb.phase.families) or all; prints each family's parameters, errors by "
        "metric, per-bin errors, g, gamma and delta, and the best family's RMS against HG's",
    )

    def run(args):
        from .foundation.errors import ParameterError, unknown_name_error
        from .phase.fit import FIT_METRICS, fit_hg

        if args.metric is not None and args.metric not in FIT_METRICS:
            raise unknown_name_error("fit metric", args.metric, FIT_METRICS)
        db = _open_db(args)
        if args.family is not None:
            return _fit_families(args, db)
        if args.all:
            if args.tissue is not None:
                raise ParameterError(
                    "--all fits every tissue and wavelength; leave out TISSUE and "
                    "WAVELENGTH_NM, or drop --all"
                )
            metrics = [args.metric] if args.metric else list(FIT_METRICS)
            fits = [
                fit_hg(prof, m)
                for tissue in db.tissues
                for prof in db.measured(tissue)
                for m in metrics
            ]
            # A bare JSON list, one object per fit: what a script iterating over fits expects.
            return "\n".join(_fit_line(r) for r in fits), [r.to_dict() for r in fits]
        if args.tissue is None or args.wavelength_nm is None:
            raise ParameterError(
                "fit needs TISSUE and WAVELENGTH_NM (e.g. 'phasedb fit epidermis 436'), "
                "or --all"
            )
        prof = _requested_profile(args, db)
        r = fit_hg(prof, args.metric or "rms")
        # Say what was fitted: a measurement, an interpolated or an extrapolated profile.
        return f"{_fit_line(r)} [{prof.source}]", {**r.to_dict(), "source": prof.source}

    p.set_defaults(func=run)


def _family_line(name, r) -> str:
    from .phase.fit import METRIC_UNITS

    pars = ", ".join(f"{k} = {v:.4g}" for k, v in r.parameters.items())
    bound = f"  (at the bound of {', '.join(r.at_bounds)})" if r.at_bounds else ""
    errs = "  ".join(f"{m} {v:.4f}" for m, v in r.errors.items())
    return (f"{name:>12}  {pars:<58} {r.metric} = {r.error:.4f} {METRIC_UNITS[r.metric]}  "
            f"[{errs}]  g = {r.moments['g']:.4f}  gamma = {r.moments['gamma']:.4f}  "
            f"delta = {r.moments['delta']:.4f}{bound}")


def _fit_families(args, db):
    """``phasedb fit TISSUE WL --family NAME|all``: every requested family fitted."""
    from .foundation.errors import ParameterError
    from .phase.families import FAMILIES, family
    from .phase.fit import fit_distribution, fit_family
    from .phase.moments import profile_moments
    from .spectral import mie_suspension  # noqa: F401 (registers "mie")

    if args.all:
        raise ParameterError("--family fits one profile; give TISSUE and WAVELENGTH_NM "
                             "instead of --all")
    if args.tissue is None or args.wavelength_nm is None:
        raise ParameterError("fit --family needs TISSUE and WAVELENGTH_NM (e.g. 'phasedb fit "
                             "epidermis 436 --family all')")
    names = list(FAMILIES) if args.family == "all" else [family(args.family).name]
    if "hg" not in names:  # the baseline the best is compared with
        names = ["hg"] + names
    prof = _requested_profile(args, db)
    metric = args.metric or "rms"
    fits = {name: fit_family(prof, name, metric) for name in names}
    best = min(fits, key=lambda k: fits[k].errors["rms"])
    hg_rms = fits["hg"].errors["rms"]
    lines = [f"{prof.tissue} {prof.wavelength_nm:g} nm [{prof.source}], each family truncated "
             f"at {float(np.degrees(prof.theta_max)):g} deg and renormalised, fitted by {metric}:"]
    for name, r in fits.items():
        lines.append(_family_line(name, r))
        lines.append(" " * 14 + "per-bin error (model - measured, pct points): "
                     + " ".join(f"{v:+.3f}" for v in r.bin_errors_pct))
    lines.append(f"best by RMS: {best}, {fits[best].errors['rms']:.4f} pct points against HG's "
                 f"{hg_rms:.4f} ({fits[best].errors['rms'] / hg_rms:.3f} of it)")
    inside = profile_moments(prof)
    completed = {name: profile_moments(prof, tail=fit_distribution(prof, r))
                 for name, r in fits.items()}
    lines.append(f"the profile over its measured range (0-{inside['theta_max_deg']:g} deg, "
                 f"normalised there): g = {inside['g']:.4f}  gamma = {inside['gamma']:.4f}  "
                 f"delta = {inside['delta']:.4f}")
    for name, m in completed.items():
        lines.append(f"  completed with the {name} fit's tail ({1 - m['inside_fraction']:.4f} "
                     f"beyond): g = {m['g']:.4f}  gamma = {m['gamma']:.4f}  "
                     f"delta = {m['delta']:.4f}")
    obj = {
        "tissue": prof.tissue,
        "wavelength_nm": float(prof.wavelength_nm),
        "source": prof.source,
        "metric": metric,
        "truncated_at_deg": float(np.degrees(prof.theta_max)),
        "families": {name: r.to_dict() for name, r in fits.items()},
        "best": best,
        "best_rms_pct": fits[best].errors["rms"],
        "hg_rms_pct": hg_rms,
        "best_rms_over_hg": fits[best].errors["rms"] / hg_rms,
        "profile_moments": {
            "measured_range": inside,
            "completed_with_tail": completed,
        },
    }
    return "\n".join(lines), obj


# --- commands: table (goniometer) ---
@command
def _add_goniometer(sub):
    p = sub.add_parser(
        "goniometer",
        help="virtual goniometer: sampled bin fractions of table and HG samplers vs the data",
        description="Sample the published table, the default table and HG (RMS-fitted g, or "
        "each --g) and bin the angles into the 13 measurement bins; HG samples beyond the "
        "last measured angle are discarded. Errors are per-bin |F_sampled - F| / F in "
        "percent; bias_max_pct uses the sampler's exact noise-free bin fractions.",
    )
    _common(p)
    p.add_argument("tissue", metavar="TISSUE")
    p.add_argument("wavelength_nm", metavar="WAVELENGTH_NM", type=_float_arg("WAVELENGTH_NM"))
    _add_extrapolate(p)
    p.add_argument("--samples", metavar="N", type=_samples_arg("--samples"), default=100_000,
                   help="samples per sampler, an integer >= 100 such as 100000 or 1e5 "
                   "(default 100000)")
    p.add_argument("--seed", metavar="S", type=_count_arg("--seed"), default=None,
                   help="random seed (default: a fixed seed, 1984)")
    p.add_argument("--g", metavar="G", type=_float_arg("--g"), action="extend", nargs="+",
                   default=None,
                   help="HG asymmetry parameters to compare (--g 0.76 0.748, or --g repeated; "
                   "default the RMS fit)")
    p.add_argument("--plot", metavar="DIR", default=None,
                   help="write cumulative, BTDF and polar BTDF figures (PNG) into DIR")

    def run(args):
        from .foundation.errors import ParameterError
        from .validation.experiments import DEFAULT_SEED, default_samplers, run_samplers

        for g in args.g or ():
            if not -1.0 < g <= 1.0:
                raise ParameterError(
                    f"--g {g:g} lies outside (-1, 1]; HG needs -1 <= g <= 1, and g = -1 (the "
                    "backward delta) puts no sample inside the measured bins"
                )
        prof = _requested_profile(args)
        seed = DEFAULT_SEED if args.seed is None else args.seed
        samplers = default_samplers(prof, args.g)
        res = run_samplers(prof, samplers, args.samples, seed=seed)
        obj, lines = _goniometer_table(prof, res, seed)
        if args.plot:
            obj["figures"] = _goniometer_figures(prof, samplers, res, args.plot)
            lines.extend(f"wrote {f}" for f in obj["figures"])
        return "\n".join(lines), obj

    p.set_defaults(func=run)


def _goniometer_table(prof, res, seed):
    """The goniometer's JSON object and its text table, from :func:`run_samplers`'s result."""
    obj = {
        "tissue": prof.tissue,
        "wavelength_nm": prof.wavelength_nm,
        "n": res["n"],
        "seed": seed,
        "bins_deg": res["bins_deg"].tolist(),
        "measured_fractions": res["measured_fractions"].tolist(),
        "samplers": {},
    }
    lines = [
        f"{prof.tissue} at {prof.wavelength_nm:g} nm: N = {res['n']} samples per sampler, "
        f"seed {seed}",
        f"{'sampler':<18}{'max %':>8}{'avg %':>8}{'bias max %':>12}{'floor max %':>13}"
        f"{'floor avg %':>13}{'discarded %':>13}",
    ]
    for name, s in res["samplers"].items():
        entry = {
            "fractions": s["fractions"].tolist(),
            "relative_error_max_pct": s["relative_error_max_pct"],
            "relative_error_avg_pct": s["relative_error_avg_pct"],
            "bias_max_pct": s["bias_max_pct"],
            "noise_floor_max_pct": s["noise_floor"]["expected_max_pct"],
            "noise_floor_avg_pct": s["noise_floor"]["expected_avg_pct"],
        }
        if s.get("kind") == "hg":
            entry["g"] = s["g"]
            entry["discarded_share"] = s["discarded_share"]
        else:
            entry["method"] = s["method"]
        obj["samplers"][name] = entry
        lines.append(
            f"{name:<18}{s['relative_error_max_pct']:>8.2f}{s['relative_error_avg_pct']:>8.2f}"
            f"{s['bias_max_pct']:>12.3g}{s['noise_floor']['expected_max_pct']:>13.2f}"
            f"{s['noise_floor']['expected_avg_pct']:>13.2f}"
            f"{100 * s['discarded_share']:>13.2f}"
        )
    lines.append("floor: expected error of an unbiased sampler with the same N "
                 "(multinomial standard error)")
    return obj, lines


def _goniometer_figures(prof, samplers, res, folder) -> list:
    """Write the cumulative, BTDF and polar BTDF figures (PNG) into ``folder``; their paths."""
    from pathlib import Path

    import matplotlib.pyplot as plt

    from .foundation.errors import ParameterError
    from .validation import figures as plotting

    out = Path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"--plot {folder!r}: cannot create the folder ({exc})") from None
    stem = f"{prof.tissue}_{prof.wavelength_nm:g}nm"
    files = []
    for kind, fn, a in (("cumulative", plotting.plot_cumulative, (prof, samplers)),
                        ("btdf", plotting.plot_btdf, (res,)),
                        ("btdf_polar", plotting.plot_btdf_polar, (res,))):
        fig, _ = fn(*a)
        path = out / f"{stem}_{kind}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight", metadata={"Software": None})
        plt.close(fig)
        files.append(str(path))
    return files


# --- commands: spectral (validate) ---
@command
def _add_validate(sub):
    p = sub.add_parser(
        "validate",
        help="cross-validation across wavelength: PCA model vs direct interpolation vs HG",
        description="Leave-one-wavelength-out cross-validation per tissue: each measured "
        "wavelength is held out, predicted from the others, and compared with the "
        "measurement (RMS of the bin fractions, percentage points). End wavelengths are "
        "extrapolation: only the nearest-profile (clamp) policy is scored there.",
    )
    _common(p)
    p.add_argument("--loo", action="store_true",
                   help="list every held-out wavelength (default: each tissue's RMS over its "
                   "interior held-out wavelengths only)")
    p.add_argument("--tissue", metavar="TISSUE", action="append", default=None, help="only this tissue (repeatable)")

    def run(args):
        from .database.build import SPECTRAL_PARAMS
        from .database.db import LOO_METHODS
        from .spectral.crossval import LOO_DESCRIPTIONS

        db = _open_db(args)
        tissues = args.tissue or list(db.tissues)
        methods = LOO_METHODS
        lines = [
            "leave-one-wavelength-out: RMS error of the 13 bin fractions at the held-out "
            "wavelength, percentage points",
            "  " + "; ".join(f"{m} = {LOO_DESCRIPTIONS[m]}" for m in methods),
            f"  PCA model as built: {SPECTRAL_PARAMS['representation']} representation, "
            f"{SPECTRAL_PARAMS['interpolation']} scores, n_components "
            f"{SPECTRAL_PARAMS['n_components']}",
            "",
            f"  {'tissue':<16} {'held out':>8}  {'pca':>6} {'direct':>6} {'hg':>6} "
            f"{'hg-own':>6} {'nearest':>7}  {'g fit':>6}",
        ]
        out = {"params": dict(SPECTRAL_PARAMS), "methods": dict(LOO_DESCRIPTIONS), "tissues": {}}
        for t in tissues:
            d = db.cross_validate(t, methods)
            if d is None:
                lines.append(f"  {t:<16} fewer than three wavelengths: nothing to hold out")
                out["tissues"][t] = None
                continue
            for row in d["rows"] if args.loo else ():
                cells = " ".join(
                    f"{row[m]:6.3f}" if row[m] is not None else f"{'-':>6}" for m in methods[:4]
                )
                tag = "" if row["interior"] else "  (end: extrapolation, clamp only)"
                lines.append(
                    f"  {t:<16} {row['held_out_nm']:8g}  {cells} {row['nearest']:7.3f}  "
                    f"{row['g_fitted']:6.3f}{tag}"
                )
            s = d["interior_rms_pct"]
            lines.append(
                f"  {t:<16} {'interior':>8}  {s['pca']:6.3f} {s['direct']:6.3f} {s['hg']:6.3f} "
                f"{s['hg-own']:6.3f} {s['nearest']:7.3f}  (RMS over interior held-out wavelengths)"
            )
            out["tissues"][t] = d if args.loo else {k: v for k, v in d.items() if k != "rows"}
        return "\n".join(lines), out

    p.set_defaults(func=run)


# --- commands: scene (tables, export) ---
@command
def _add_tables(sub):
    p = sub.add_parser(
        "tables",
        help="build the look-up tables a scene file needs into one compact file",
        description="Read a TOML scene (materials, wavelengths, accuracy target, precision, "
        "extrapolation policy), build only the (tissue, wavelength) tables it needs, each the "
        "smallest meeting the target, and write them atomically to one HDF5 file.",
    )
    _common(p)
    p.add_argument("scene", metavar="SCENE.toml")
    p.add_argument("--out", metavar="FILE", required=True, help="table-set file to write")
    _add_force(p)

    def run(args):
        from .scene.scene import Scene
        from .scene.build import build_tables
        from .scene.tableset import load_tables

        _refuse_out_over_inputs(args.out, ("scene file", args.scene), ("database", _db_path(args)))
        scene = Scene.from_file(args.scene)
        ts = build_tables(scene, _open_db(args), progress=True)
        ts.save(args.out, force=args.force)
        back = load_tables(args.out, verify=True)  # the summary is what the file holds
        summary = back.summary()
        lines = [
            f"wrote {summary['path']} ({summary['file_bytes']} bytes; table nodes "
            f"{summary['nodes_nbytes']} bytes, {summary['n_distinct_tables']} distinct of "
            f"{summary['n_tables']} tables)",
            f"  scene {summary['scene']!r}: method {summary['method']}, {summary['precision']}, "
            f"target {', '.join(f'{k} <= {v:g}' for k, v in summary['accuracy'].items())}; "
            f"{len(summary['wavelengths_nm'])} wavelengths "
            f"{summary['wavelengths_nm'][0]:g}-{summary['wavelengths_nm'][-1]:g} nm",
            f"  database {summary['database']['path']} (source {summary['database']['source_hash'][:12]})",
        ]
        for m in summary["materials"]:
            src = ", ".join(f"{n} {s}" for s, n in m["sources"].items())
            lines.append(
                f"  material {m['name']!r} ({m['tissue']}, extrapolate={m['extrapolate']}): "
                f"{src}; between wavelengths: {m['between']} (adjacent cdf distance <= "
                f"{m['between_bound_cdf']:.2g})"
            )
        lines.append(
            f"  {'material':<18} {'nm':>6} {'source':<12} {'est.err%':>8} {'T':>6} "
            f"{'bytes':>6} {'cdf err':>9} {'bin err%':>9}"
        )
        for r in summary["tables"]:
            est = "" if r["profile_estimated_error_pct"] is None else f"{r['profile_estimated_error_pct']:.2f}"
            lines.append(
                f"  {r['material']:<18} {r['wavelength_nm']:6g} {r['source']:<12} {est:>8} "
                f"{r['size']:6d} {r['nbytes']:6d} {r['cdf_error']:9.2e} {r['bin_error_pct']:9.3f}"
            )
        return "\n".join(lines), summary

    p.set_defaults(func=run)


@command
def _add_export(sub):
    from .export.formats import EXPORT_FORMATS

    p = sub.add_parser(
        "export",
        help="export one profile for a renderer: mitsuba tabphase, mcx invcdf, csv, json",
        description="Write the profile of TISSUE at WAVELENGTH_NM in a renderer's format and "
        "report how well the written table, read back as that program reads it, reproduces "
        "the profile. An export that misses its own check is not written. Recipes for each "
        "program: docs/exports.md.",
    )
    _common(p)
    p.add_argument("tissue", metavar="TISSUE")
    p.add_argument("wavelength_nm", metavar="WAVELENGTH_NM", type=_float_arg("WAVELENGTH_NM"))
    p.add_argument("--format", required=True, choices=sorted(EXPORT_FORMATS))
    p.add_argument("--size", type=_count_arg("--size"), default=None,
                   help="number of values (mitsuba default 8001, mcx 1000) or table intervals T "
                   "(csv/json, default 1000); a mitsuba size that misses the measured "
                   "cumulative is refused, naming the smallest size that meets it")
    p.add_argument("--out", metavar="FILE", default=None,
                   help="write here (default: stdout); mitsuba also writes FILE.json, the metadata")
    _add_force(p)
    _add_extrapolate(p)
    p.add_argument("--model", default=None,
                   help="mitsuba/mcx: linear-mu or linear-theta (default: mitsuba linear-mu, "
                        "mcx linear-theta, the transport's measured model)")
    p.add_argument("--method", default=None, help="csv/json: table method (default linear)")
    p.add_argument("--mcx-version", default=None, metavar="VERSION",
                   help="mcx: the MCX release that reads the file: 2024.2 (default; v2024.2 and "
                   "later, any size) or 2022.10 (v2022.10-v2023, which pad an odd size)")

    def run(args):
        from .export.formats import export_profile
        from .measured.store import atomic_write

        if args.out is not None:
            _refuse_out_over_inputs(args.out, ("database", _db_path(args)))
            _refuse_out_over_inputs(args.out + ".json", ("database", _db_path(args)))
        prof = _requested_profile(args)
        options = {}
        if args.model is not None:
            options["model"] = args.model
        if args.method is not None:
            options["method"] = args.method
        if args.mcx_version is not None:
            options["mcx_version"] = args.mcx_version
        # export_profile validates every option and the size up front (ParameterError).
        res = export_profile(prof, args.format, size=args.size, **options)
        obj = res.to_dict()
        e = res.errors
        report = (
            f"{args.format} export of {prof.tissue} at {prof.wavelength_nm:g} nm ({prof.source}), "
            f"size {res.size}: read back as the program does, cdf error at the measured angles "
            f"{e['cdf_error_measured']:.3g}, worst bin {e['bin_error_pct']:.3g} %, "
            + (f"in its empty bins {e['empty_bin_leak']:.3g}, "
               if np.any(prof.bin_fractions() == 0) else "")
            + f"beyond "
            f"{prof.theta_upper_deg[-1]:g} deg {e['leak_beyond_max']:.3g}, worst over all angles "
            f"vs {res.metadata.get('model')} {e['cdf_error_sup']:.3g}"
        )
        if res.sidecar is not None:
            obj["sidecar"] = res.sidecar
        if args.out is not None:
            def write(tmp):
                tmp.write_text(res.text, encoding="utf-8")

            path = atomic_write(args.out, write, force=args.force)
            obj["path"] = str(path)
            lines = f"wrote {path}"
            if res.sidecar is not None:
                side = atomic_write(str(path) + ".json", lambda tmp: tmp.write_text(
                    json.dumps(res.sidecar, indent=1), encoding="utf-8"))
                obj["sidecar_path"] = str(side)
                lines += f" and its metadata {side}"
            return f"{lines}\n{report}", obj
        if args.json:
            obj["text"] = res.text
            return "", obj
        sys.stderr.write(report + "\n")
        return res.text, obj

    p.set_defaults(func=run)


def _count_arg(name, minimum: int = 0):
    """An argparse type for a count written as an integer (``1000``) or a power (``1e3``),
    at least ``minimum``: every count flag reads through :func:`phasedb.foundation.numerics.parse_count`
    (plain ASCII decimals, as in measurement files: no ``1_000``, no other scripts' digits)."""

    def parse(text):
        from .foundation.numerics import parse_count

        v = parse_count(text)
        if v is None or v < minimum:
            what = "a positive integer" if minimum == 1 else \
                "a non-negative integer" if minimum == 0 else f"an integer >= {minimum}"
            raise argparse.ArgumentTypeError(
                f"{name} must be {what} such as 1000 or 1e3, got {text!r}")
        return v

    return parse


def _samples_arg(name):
    """An argparse type for a sample count: an integer (``100000``, ``1e5``) >= MIN_SAMPLES."""

    def parse(text):
        from .foundation.errors import ParameterError
        from .foundation.numerics import parse_count
        from .validation.experiments import check_samples

        v = parse_count(text)
        try:
            return check_samples(text if v is None else v, name)
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse


# --- commands: transport ---
@command
def _add_transport(sub):
    p = sub.add_parser(
        "transport",
        help="layered-slab Monte Carlo (MCML's physics) scattering with measured or HG phases",
        description="Trace photon packets through the layers of SAMPLE.toml (MCML 1.2.2's "
        "physics: specular entry, exponential paths, Fresnel boundaries, roulette) and print "
        "reflectance, absorption and transmittance with standard errors from independent "
        "batches; the same seed gives the same bits with any --threads or --workers. "
        "Given an MCML input file (FILE.mci), every run of it is traced and written as "
        "MCML 1.2.2's .mco, next to FILE.mci or under --out DIR.",
    )
    _common(p)
    p.add_argument("sample", metavar="SAMPLE.toml|FILE.mci",
                   help="the layer stack (see phasedb.transport.sample), or an MCML input file")
    p.add_argument("--photons", metavar="N", type=_positive_int("--photons"), default=None,
                   help="photon packets per wavelength (default: the file's, else 100000)")
    p.add_argument("--seed", metavar="S", type=_count_arg("--seed"), default=None,
                   help="seed of the random streams (default: the file's, else 0)")
    p.add_argument("--threads", metavar="T", type=_positive_int("--threads"), default=None,
                   help="threads on this machine (default: all cores)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", metavar="N", type=_positive_int("--workers"), default=None,
                       help="start a local dask cluster of N worker processes")
    where.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="join the dask cluster whose scheduler is at ADDRESS")
    p.add_argument("--out", metavar="RESULT.h5|DIR", default=None,
                   help="also save the result (HDF5); for FILE.mci the folder of the .mco files "
                   "(default: FILE.mci's folder)")
    _add_force(p)
    p.add_argument("--plot", metavar="DIR", default=None,
                   help="write the reflectance and transmittance by exit angle (PNG) into DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def run(args):
        from .foundation.cluster import dask_client
        from .transport import Sample
        from .transport import run as trace

        if args.threads is not None and (args.workers or args.scheduler):
            raise _UsageError("phasedb transport: --threads applies on this machine; with "
                              "--workers or --scheduler the cluster's workers trace")
        if str(args.sample).lower().endswith(".mci"):
            return _transport_mci(args)
        _refuse_out_over_inputs(args.out, ("sample file", args.sample), ("database", _db_path(args)))
        sample = Sample.from_file(args.sample)
        with dask_client(args.workers, args.scheduler) as client:
            res = trace(sample, photons=args.photons, seed=args.seed, threads=args.threads,
                        client=client, db=_open_db(args) if args.db else None,
                        progress=not args.no_progress)
        obj = res.to_dict()
        lines = _transport_lines(obj)
        if args.out is not None:
            obj["out"] = str(res.save(args.out, force=args.force))
            lines.append(f"wrote {obj['out']}")
        if args.plot:
            obj["figures"] = _transport_figures(res, args.plot)
            lines.extend(f"wrote {f}" for f in obj["figures"])
        return "\n".join(lines), obj

    p.set_defaults(func=run)


def _transport_mci(args):
    """``phasedb transport FILE.mci``: every run traced, each written as MCML's .mco."""
    from pathlib import Path

    from .foundation.cluster import dask_client
    from .foundation.errors import DataFileError, PhaseDBError
    from .transport import run as trace
    from .transport.mci import read_mci
    from .transport.mco import write_mco
    from .transport.phases import resolve_phases

    if args.plot:
        raise _UsageError("phasedb transport: --plot takes a SAMPLE.toml; an .mci run writes "
                          "its .mco (read it with phasedb.transport.read_mco)")
    runs = read_mci(args.sample)
    folder = Path(args.out) if args.out else Path(args.sample).parent
    if args.out:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DataFileError(f"--out {args.out}: for an .mci input --out names the folder "
                                f"of the .mco files, and it cannot be made ({exc.strerror or exc})") from None
    db = _open_db(args) if args.db else None
    samples = []
    for r in runs:  # every run checked (phases resolved) before the first is traced
        sample = r.to_sample()
        for i, (lay, ml) in enumerate(zip(sample.layers, r.layers), start=1):
            if lay.tissue is None:
                continue
            try:
                resolve_phases(type(sample)([lay]), db)
            except PhaseDBError as exc:
                raise r.error(ml.line, f"layer {i} g = {ml.g}: {exc}") from None
        samples.append(sample)
    lines, objs = [], []
    with dask_client(args.workers, args.scheduler) as client:
        for r, sample in zip(runs, samples):
            res = trace(sample, photons=args.photons, seed=args.seed, threads=args.threads,
                        client=client, db=db, progress=not args.no_progress)
            path = write_mco(res, folder / r.out_name, r.out_name)
            d = res.to_dict()
            d["run"], d["out"] = r.index, str(path)
            objs.append(d)
            lines.append(
                f"run {r.index}: {d['photons']} photons: Rsp {d['specular_reflectance']:.6g}, "
                f"Rd {d['diffuse_reflectance']:.6g} +- {d['diffuse_reflectance_se']:.2g}, "
                f"A {d['absorbed']:.6g} +- {d['absorbed_se']:.2g}, "
                f"Tt {d['transmittance']:.6g} +- {d['transmittance_se']:.2g}")
            lines.append(f"wrote {path}")
    return "\n".join(lines), {"input": str(args.sample), "runs": objs}


def _transport_lines(d) -> list:
    """The human-readable tallies of ``phasedb transport`` (value +- standard error)."""
    sweep = "wavelengths_nm" in d
    cols = d["wavelengths_nm"] if sweep else [None]
    head = f"{d['photons']} photons per run, seed {d['seed']}, {d['batches']} batches, " \
           f"{d['photons_per_second']:.3g} photons/s"
    lines = [head, f"{'tally':<28}" + "".join(
        f"{(f'{w:g} nm' if w is not None else 'value'):>22}" for w in cols)]

    def cell(v, se):
        return f"{v:>12.5f} +- {se:<7.1e}" if np.isfinite(se) else f"{v:>12.5f}{'':11}"

    keys = ["specular_reflectance", "diffuse_reflectance", "unscattered_reflectance", "absorbed",
            "transmittance", "unscattered_transmittance"]
    for key in keys:
        vals, ses = np.atleast_1d(d[key]), np.atleast_1d(d[f"{key}_se"])
        lines.append(f"{key:<28}" + "".join(cell(v, s) for v, s in zip(vals, ses)))
    by_layer = np.atleast_2d(d["absorbed_by_layer"])
    se_layer = np.atleast_2d(d["absorbed_by_layer_se"])
    for i in range(by_layer.shape[1]):
        lines.append(f"{f'  absorbed in layer {i}':<28}" + "".join(
            cell(v, s) for v, s in zip(by_layer[:, i], se_layer[:, i])))
    lines.append(f"energy balance residual: {np.max(np.abs(d['energy_residual'])):.1e} "
                 "(roulette's net weight included)")
    for step in (d["layers"] if sweep else [d["layers"]]):
        for i, lay in enumerate(step):
            if lay.get("source") == "interpolated":
                lines.append(f"layer {i}: {lay['tissue']} at {lay['wavelength_nm']:g} nm is "
                             f"interpolated, estimated error {lay['estimated_error_pct']:.2g} pct points")
            if "g" in lay:
                cut = (f", truncated at {lay['theta_max_deg']:g} deg" if "theta_max_deg" in lay
                       else "")
                lines.append(f"layer {i}: {lay['phase']} g = {lay['g']:.4f} ({lay['tissue']}, "
                             f"{lay['wavelength_nm']:g} nm{cut})")
    return lines


def _transport_figures(res, folder) -> list:
    """Write the by-angle figure(s) of a transport result into ``folder``; their paths."""
    from pathlib import Path

    import matplotlib.pyplot as plt

    from .foundation.errors import ParameterError
    from .validation.figures import plot_exit_angles

    out = Path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"--plot {folder!r}: cannot create the folder ({exc})") from None
    d = res.to_dict()
    steps = d["wavelengths_nm"] if "wavelengths_nm" in d else [None]
    files = []
    for k, wl in enumerate(steps):
        fig, _ = plot_exit_angles(d, step=k if wl is not None else None)
        path = out / ("transport_by_angle.png" if wl is None else f"transport_by_angle_{wl:g}nm.png")
        fig.savefig(path, dpi=110, bbox_inches="tight", metadata={"Software": None})
        plt.close(fig)
        files.append(str(path))
    return files


# --- commands: deconvolve ---
@command
def _add_deconvolve(sub):
    p = sub.add_parser(
        "deconvolve",
        help="single-scattering profile of a thin-sample measurement (inverts the slab Monte Carlo)",
        description="Recover the single-scattering bin fractions whose slab (optical thickness "
        "TAU, albedo, indices; collimated normal beam) transmits the measured profile, by a "
        "multiplicative fixed-point iteration on phasedb's transport with common random "
        "numbers (docs/method.md). Prints the fractions with standard errors, the mean cosines, "
        "the tail model's share beyond the last measured angle and its sensitivity, and the "
        "forward check. A measurement no single-scattering profile produces at TAU is "
        "refused in one line.",
    )
    _common(p)
    p.add_argument("tissue", metavar="TISSUE")
    p.add_argument("wavelength_nm", metavar="WAVELENGTH_NM", type=_float_arg("WAVELENGTH_NM"))
    _add_extrapolate(p)
    p.add_argument("--optical-thickness", metavar="TAU", type=_float_arg("--optical-thickness"),
                   required=True, help="the sample's optical thickness (mu_a + mu_s) d, >= 0")
    p.add_argument("--albedo", metavar="A", type=_float_arg("--albedo"), default=1.0,
                   help="mu_s / (mu_a + mu_s), in (0, 1] (default 1)")
    p.add_argument("--n-sample", metavar="N", type=_float_arg("--n-sample"), default=1.0,
                   help="refractive index of the sample (default 1)")
    p.add_argument("--n-outside", metavar="N", type=_float_arg("--n-outside"), default=1.0,
                   help="refractive index on both sides (default 1: index-matched)")
    p.add_argument("--unscattered", choices=("include", "exclude"), default="include",
                   help="the unscattered beam is in the first bin (include, default) or not")
    p.add_argument("--tail", metavar="MODEL", default=None,
                   help="phase beyond the last measured angle: hg (default), exponential, none")
    p.add_argument("--photons", metavar="N", type=_positive_int("--photons"), default=None,
                   help="photon packets per trace (default 200000)")
    p.add_argument("--seed", metavar="S", type=int, default=0, help="seed (default 0)")
    p.add_argument("--replicates", metavar="R", type=_positive_int("--replicates"), default=None,
                   help="independent seeds of the inversion (default 4)")
    p.add_argument("--out", metavar="FILE.csv", default=None,
                   help="write the result as a measurement CSV (phasedb build --data FILE.csv)")
    p.add_argument("--name", metavar="TISSUE", default=None,
                   help="tissue name in --out (default TISSUE_single_tauTAU)")
    _add_force(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def run(args):
        from .deconvolve import DEFAULT_TAIL, deconvolve
        from .deconvolve.invert import DEFAULT_PHOTONS, DEFAULT_REPLICATES, default_tissue_name
        from .measured.loader import TISSUE_NAME_PATTERN

        if args.name is not None and not TISSUE_NAME_PATTERN.match(args.name):
            from .foundation.errors import ParameterError

            raise ParameterError(
                f"--name {args.name!r} is not a plain tissue name; use letters, digits, '_' or "
                "'-', starting with a letter")
        prof = _requested_profile(args)
        res = deconvolve(
            prof, args.optical_thickness, albedo=args.albedo, n_sample=args.n_sample,
            n_outside=args.n_outside, unscattered=args.unscattered,
            tail=args.tail or DEFAULT_TAIL, photons=args.photons or DEFAULT_PHOTONS,
            seed=args.seed, replicates=args.replicates or DEFAULT_REPLICATES,
            progress=not args.no_progress and not args.json)
        obj = res.to_dict()
        lines = _deconvolve_lines(obj)
        if args.out:
            name = args.name or default_tissue_name(prof.tissue, args.optical_thickness)
            obj["out"] = str(res.write_csv(args.out, name, force=args.force))
            obj["out_tissue"] = name
            lines.append(f"wrote {obj['out']} (tissue {name}; phasedb build --data {args.out})")
        return "\n".join(lines), obj

    p.set_defaults(func=run)


def _deconvolve_lines(d) -> list:
    """The human-readable result of ``phasedb deconvolve``."""
    ss, ms, fc = d["single_scattering"], d["measured"], d["forward_check"]
    lines = [
        f"{d['tissue']} at {d['wavelength_nm']:g} nm ({d['source']}), optical thickness "
        f"{d['optical_thickness']:g}, albedo {d['albedo']:g}, n {d['n_sample']:g} in "
        f"{d['n_outside']:g}, unscattered beam {d['unscattered']}d; {d['photons']} photons "
        f"per trace, {d['replicates']} seeds, {d['iterations']} iterations",
        f"  {'upper edge (deg)':>16} {'measured':>9} {'single':>9} {'+- se':>7} {'+- 95 %':>8}"
        "  (percent)",
    ]
    for e, fm, f, se, ci in zip(ss["edges_deg"][1:], ms["fraction"], ss["fraction"],
                                ss["fraction_se"], ss["fraction_ci95"]):
        lines.append(f"  {e:16g} {100 * fm:9.3f} {100 * f:9.3f} {100 * se:7.3f} {100 * ci:8.3f}")
    lines.append(
        f"mean cosine over the measured range: measured {ms['mean_cosine_measured_range']:.4f}, "
        f"single scattering {d['mean_cosine_measured_range']:.4f}")
    lines.append(
        f"with the {d['tail_model']} tail ({100 * d['tail_fraction']:.2f} % of the sphere beyond "
        f"{ss['edges_deg'][-1]:g} deg): single scattering {d['mean_cosine']:.4f}")
    for other, v in d["tail_sensitivity"].items():
        lines.append(f"  with the {other} tail instead: bins change by up to {v['max_abs_pp']:.3f} pp, "
                     f"mean cosine (range) by {v['mean_cosine_measured_range_change']:+.4f}")
    lines.append(f"forward check: max |difference| {fc['max_abs_pp']:.3f} pp, chi-square "
                 f"{fc['chi2']:.1f} on {fc['dof']} dof ({fc['photons']} fresh photons)")
    how = ("chosen by the discrepancy principle" if d["smoothing_requested"] == "discrepancy"
           else f"asked {d['smoothing_requested']:g}")
    lines.append(f"regularisation: smoothing weight {d['smoothing']:g} per bin on the log "
                 f"correction's second differences ({how})")
    return lines


# --- commands: report ---

@command
def _add_report(sub):
    p = sub.add_parser(
        "report",
        help="the validation report: every experiment recomputed, with figures",
        description="Write index.md, PNG figures and results.json into --out.",
    )
    _common(p)
    p.add_argument("--out", metavar="DIR", default="phasedb-report", help="output folder (default: phasedb-report)")
    p.add_argument("--samples", metavar="N", type=_samples_arg("--samples"), default=None,
                   help="samples per sampler in Experiment 1, an integer >= 100 such as 1e5 "
                   "(default 100000; Experiment 2 uses 10x)")
    p.add_argument("--seed", metavar="S", type=_count_arg("--seed"), default=None, help="seed of every random draw")
    p.add_argument("--quick", action="store_true",
                   help="small sizes, fewer cases and no figures (their captions kept), for tests "
                   "and a first look; its text says what it shortened")
    p.add_argument("--figures", action="store_true", help="draw the figures in a --quick run too")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def run(args):
        from .validation.report import DEFAULT_SEED, write_report

        results = write_report(
            args.out,
            db=_open_db(args) if args.db else None,
            samples=args.samples,
            seed=DEFAULT_SEED if args.seed is None else args.seed,
            quick=args.quick,
            figures=True if args.figures else None,
            progress=not args.no_progress and not args.json,
        )
        total = sum(results["section_seconds"].values())
        text = (
            f"wrote {args.out}/index.md, {len(results['figures'])} figures and results.json "
            f"in {total:.1f} s"
        )
        return text, {"out": str(args.out), "figures": [f["file"] for f in results["figures"]], "seconds": total}

    p.set_defaults(func=run)


# --- commands: phantom ---
@command
def _add_phantom(sub):
    p = sub.add_parser(
        "phantom",
        help="phantom sheets: the paper's third experiment, traced (transport) and rendered (Mitsuba 3)",
        description="Trace single-layer sheets of stratum corneum and epidermis (436, 546 nm) at "
        "the paper's four surface separations and over optical thickness 0.1-10, each with the "
        "measured profile, HG with the RMS-fitted g and HG with the literature g; render them "
        "with Mitsuba 3 (volpath, tabphase against hg) when it is installed. Writes index.md, "
        "PNG figures and phantom.json into --out.",
    )
    _common(p)
    p.add_argument("--out", metavar="DIR", default="phasedb-phantom",
                   help="output folder (default: phasedb-phantom)")
    p.add_argument("--photons", metavar="N", type=_positive_int("--photons"), default=None,
                   help="photon packets per sheet and phase function (default 1000000)")
    p.add_argument("--seed", metavar="S", type=_count_arg("--seed"), default=None, help="seed of every run and render")
    p.add_argument("--render", action=argparse.BooleanOptionalAction, default=None,
                   help="render with Mitsuba 3 (default: when it is installed)")
    p.add_argument("--resolution", metavar="PX", type=_positive_int("--resolution"), default=None,
                   help="render width and height in pixels (default 128)")
    p.add_argument("--spp", metavar="N", type=_positive_int("--spp"), default=None,
                   help="samples per pixel of each of the two render passes (default 32)")
    p.add_argument("--threads", metavar="T", type=_positive_int("--threads"), default=None,
                   help="transport threads (default: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def run(args):
        from .validation.phantom import study

        kw = {k: v for k, v in (("photons", args.photons), ("seed", args.seed),
                                ("resolution", args.resolution), ("spp", args.spp),
                                ("threads", args.threads)) if v is not None}
        res = study.write_phantom(args.out, db=_open_db(args) if args.db else None, render=args.render,
                                  progress=not args.no_progress and not args.json, **kw)
        n_img = len(res["renders"]["images"])
        lines = [f"wrote {args.out}/index.md, {len(res['figures'])} figures and phantom.json "
                 f"({res['photons']} photons per sheet and method, seed {res['seed']})"]
        for c in res["cases"]:
            for sh in c["sheets"]:
                dz = sh["differences"]
                lines.append(
                    f"{c['tissue']:<16} {c['wavelength_nm']:>4g} nm  d = {sh['thickness']:<4g} "
                    f"T measured {sh['methods']['measured']['transmittance']:.4f}  "
                    f"z vs HG-fit-trunc: T {dz['hg-fit-truncated']['transmittance']['z']:+6.1f} "
                    f"R_d {dz['hg-fit-truncated']['diffuse_reflectance']['z']:+6.1f}  "
                    f"vs HG-fit: T {dz['hg-fit']['transmittance']['z']:+6.1f} "
                    f"R_d {dz['hg-fit']['diffuse_reflectance']['z']:+6.1f}  "
                    f"vs HG-lit: T {dz['hg-lit']['transmittance']['z']:+6.1f} "
                    f"R_d {dz['hg-lit']['diffuse_reflectance']['z']:+6.1f}")
        lines.append(f"{n_img} rendered sheet sets" if n_img else
                     f"no renders: {res['renders']['note'] or 'switched off (--no-render)'}")
        return "\n".join(lines), res

    p.set_defaults(func=run)


@command
def _add_bench(sub):
    p = sub.add_parser("bench", help="speed benchmarks, side by side in one process, as ratios")
    _common(p, db=False)
    p.add_argument("--quick", action="store_true", help="small sizes (seconds, for tests)")
    p.add_argument(
        "--only", metavar="NAME", action="append", default=None, help="run only this section"
    )

    def run(args):
        from .bench import run as run_benchmarks

        return run_benchmarks(args.only, quick=args.quick)

    p.set_defaults(func=run)


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors raise instead of exiting, so main() owns exits."""

    def error(self, message):
        raise _UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


class _UsageError(Exception):
    pass


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (used by :func:`main` and by the docs)."""
    parser = _Parser(
        prog="phasedb",
        description="Measured scattering profiles of tissue: database, fits, tables, samplers.",
    )
    parser.add_argument("--version", action="version", version=f"phasedb {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND", parser_class=_Parser)
    sub.required = True
    for declare in _COMMANDS:
        declare(sub)
    return parser


class _Terminated(BaseException):
    """SIGTERM, raised as an exception so that writers clean up their temporary files."""


#: Seconds between re-raises of a signal whose first exception was swallowed.
_RERAISE_S = 0.05
_EXIT = {"interrupted": 130, "terminated": 143}


class _Signals:
    """SIGINT and SIGTERM as exceptions that always end the run.

    The first delivery raises KeyboardInterrupt (SIGINT) or :class:`_Terminated` (SIGTERM).
    Code that swallows it (a ``__del__`` or callback, where Python prints "Exception
    ignored", as numba's compiler may run) would let the run go on; so a repeating timer
    raises it again every :data:`_RERAISE_S` seconds, whenever no exception is being
    handled (cleanup code in ``except`` and ``finally`` blocks runs undisturbed), until
    :func:`main` catches it.
    """

    def __init__(self, quiet_after_stop=False):
        self.signum = None
        self.previous = {}
        self.hook = None
        self.quiet_after_stop = quiet_after_stop

    def install(self):
        import signal

        for sig, fn in ((signal.SIGINT, self._deliver), (signal.SIGTERM, self._deliver),
                        (signal.SIGALRM, self._again)):
            self.previous[sig] = signal.signal(sig, fn)
        self.hook, sys.unraisablehook = sys.unraisablehook, self._unraisable

    def restore(self):
        import signal

        if self.previous:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            for sig, fn in self.previous.items():
                signal.signal(sig, fn)
            self.previous = {}
            if self.signum is None or not self.quiet_after_stop:
                sys.unraisablehook = self.hook
            # In the executable the quiet hook stays after a stop until the process ends:
            # objects the signal cut short (numba's compiler, half-built) fail in their
            # finalizers whenever the collector reaches them, and "Exception ignored" would
            # follow the one-line message.

    def _unraisable(self, unraisable):
        # Once a signal was delivered, a finalizer's error is the interruption's doing (our
        # own exception swallowed, or an object it left half-built); the timer raises the
        # stop again, so the report would only add a traceback to the one-line message.
        if self.signum is None:
            self.hook(unraisable)

    def _exception(self):
        import signal

        return KeyboardInterrupt() if self.signum == signal.SIGINT else _Terminated()

    def _deliver(self, signum, frame):
        import signal

        if self.signum is None:
            self.signum = signum
            signal.setitimer(signal.ITIMER_REAL, _RERAISE_S, _RERAISE_S)
        raise self._exception()

    def _again(self, signum, frame):
        if self.signum is not None and sys.exc_info()[1] is None:
            raise self._exception()

    @property
    def word(self):
        import signal

        return None if self.signum is None else \
            "interrupted" if self.signum == signal.SIGINT else "terminated"


def _one_line(text: str) -> str:
    """A message as one line: control characters (a newline in a file name) escaped."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _stopped(word) -> int:
    print(f"phasedb: {word}; a file being written was left as it was before", file=sys.stderr)
    return _EXIT[word]


def main(argv=None, *, _exiting=False) -> int:
    """Run the command line; returns the exit status (0 ok, 2 user error, 130 SIGINT, 143 SIGTERM).

    ``_exiting`` (for :func:`entry`): the process ends after this call, so after a stop the
    finalizer reports of what the signal cut short stay silenced until it does.
    """
    import threading

    parser = build_parser()
    signals = _Signals(quiet_after_stop=_exiting)
    if threading.current_thread() is threading.main_thread():
        signals.install()
    try:
        args = parser.parse_args(argv)
        text, obj = args.func(args)
    except _UsageError as exc:
        signals.restore()
        print(_one_line(str(exc)), file=sys.stderr)
        return 2
    except PhaseDBError as exc:
        signals.restore()
        print(_one_line(f"phasedb: error: {exc}"), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        signals.restore()
        return _stopped(signals.word or "interrupted")
    except _Terminated:
        signals.restore()
        return _stopped(signals.word or "terminated")
    except Exception:
        # After a stop was asked, an error is the interruption's doing (numba, stopped inside
        # its compiler, later reports "no compiled object yet"): the stop, in one line.
        # Without a signal, a bug still shows its traceback.
        signals.restore()
        if signals.word is not None:
            return _stopped(signals.word)
        raise
    finally:
        signals.restore()
    if signals.word is not None:  # delivered, swallowed, and the command ended before the timer
        return _stopped(signals.word)
    try:
        if getattr(args, "json", False):
            json.dump(to_jsonable(obj), sys.stdout, allow_nan=False)
            sys.stdout.write("\n")
        elif text:
            print(text)
        sys.stdout.flush()
    except BrokenPipeError:  # e.g. piped into head: the reader left, nothing to report
        sys.stderr.close()
    return 0


def entry() -> None:
    """The ``phasedb`` executable: :func:`main`, then exit with its status.

    After a signal the exit is immediate once the exit handlers have run (``atexit``: dask
    clusters, temporary folders): tearing down numba, scipy and friends module by module
    takes seconds on a busy machine, and a stopped run should end at once.
    """
    code = main(_exiting=True)
    if code in _EXIT.values():
        import atexit
        import os

        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        atexit._run_exitfuncs()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
