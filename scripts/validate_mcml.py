"""phasedb against MCML 1.2.2's shipped sample output, array by array (chi-square per array).

    PYTHONPATH=. python scripts/validate_mcml.py [--photons 1000000] [--seed 1] [--json]

The recorded MCML numbers and their source: tests/support/mcml_check.py. z is
(phasedb - MCML) / combined standard error (phasedb's batches, MCML's 1e6 photons, rounding).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from phasedb.foundation.jsonable import to_jsonable

# The recorded MCML numbers serve the tests and this script only, so they live with the tests.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from support.mcml_check import compare_with_mcml_sample  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    res = compare_with_mcml_sample(args.photons, args.seed)
    if args.json:
        json.dump(to_jsonable(res), sys.stdout, indent=1)
        print()
        return 0
    print(f"phasedb at {args.photons:.0e} photons (seed {args.seed}) against {res['source']}")
    print(f"{'array':8s} {'elements':>8s} {'chi-square':>11s} {'p':>7s} {'max |z|':>8s}")
    for name, a in res["arrays"].items():
        print(f"{name:8s} {a['dof']:8d} {a['chi2']:11.1f} {a['p']:7.3f} {a['max_abs_z']:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
