"""Flip 1000 single bits (one at a time) of a built database, a built table set and a saved
transport result.

Usage: python scripts/fuzz_files.py [N_FLIPS] [SEED]

Prints, per file kind, how many damaged copies were refused in one line, read back identical,
read back changed (silently wrong) or crashed (any other exception). A second run per kind
flips bits of the numbers only and seals each copy again (a crafted file that passes the
checksum), then reads and uses it: there "changed" is expected, "crashed" must be 0.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from phasedb import PhaseDB
from phasedb.database.db import shipped_data_files
from phasedb.scene.build import build_tables
from phasedb.scene.scene import Scene
from phasedb.transport import Sample, run
import warnings

# The fuzzer serves the tests and this script only, so it lives with the tests.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from support.fuzz import (flip_bits, numeric_data_ranges, read_database_file,  # noqa: E402
                          read_result_file, read_tableset_file, use_database_file,
                          use_result_file, use_tableset_file)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
EXAMPLE = EXAMPLES / "skin_slab.toml"
SAMPLE = EXAMPLES / "two_layer_skin.toml"


def main(n_flips: int = 1000, seed: int = 2026) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        db = PhaseDB.build(shipped_data_files(), out=Path(tmp) / "db.h5")
        ts = build_tables(Scene.from_file(EXAMPLE), db)
        ts.save(Path(tmp) / "tables.h5")
        # the example stack with a radial tally, small enough to flip quickly
        sample = Sample.from_file(SAMPLE)
        sample = replace(sample, radial_bins=10, radial_max_mm=1.0)
        run(sample, photons=2000, seed=seed, threads=1, db=db).save(Path(tmp) / "result.h5")
        for kind, path, read, use, seal_as in (
                ("database", db.path, read_database_file, use_database_file, "phasedb"),
                ("tableset", Path(tmp) / "tables.h5", read_tableset_file, use_tableset_file,
                 "phasedb-tableset"),
                ("transport result", Path(tmp) / "result.h5", read_result_file, use_result_file,
                 "phasedb-transport")):
            t0 = time.perf_counter()
            counts = flip_bits(path, read, n_flips, rng=seed)
            out[kind] = {"file_bytes": path.stat().st_size, **counts.to_dict(),
                         "seconds": round(time.perf_counter() - t0, 1)}
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                counts = flip_bits(path, use, n_flips, rng=seed, reseal=seal_as,
                                   where=numeric_data_ranges(path))
            out[f"{kind} (numbers flipped, sealed again, used)"] = {
                **counts.to_dict(), "seconds": round(time.perf_counter() - t0, 1)}
    return out


if __name__ == "__main__":
    args = [int(float(a)) for a in sys.argv[1:3]]
    print(json.dumps(main(*args), indent=1))
