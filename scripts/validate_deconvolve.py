"""The deconvolution validated on known single-scattering phase functions.

    PYTHONPATH=. python scripts/validate_deconvolve.py [--photons 200000] [--quick] [--json]
        [--unscattered include|exclude] [--truth NAME] [--tau TAU] [--tail MODEL]
        [--threads N] [--out rows.json]

HG 0.75, HG 0.9, a two-term HG and a Mie suspension (phasedb.spectral.mie) are traced as a
goniometer sees them through a matched slab (unscattered beam in the first bin) at optical
thickness 0.1, 0.5, 1, 2 and 3, in the shipped data's 13 bins to 62.5 degrees; each
simulated measurement (4e6 photons) is deconvolved and compared with the truth's own bin
fractions over the measured range. Targets for tau <= 2: RMS <= 0.3 pp, worst bin <= 1 pp,
mean cosine (measured range) within 0.005; coverage is the share of bins whose error lies
within 1.96 stated standard errors, and within the stated 95 % intervals (Student's t on
each standard error's own degrees of freedom; 0.95 expected).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from phasedb.deconvolve.tails import DEFAULT_TAIL, TAIL_MODELS
from phasedb.deconvolve.truths import (TRUTHS, VALIDATION_TAUS, markdown_rows, summary,
                                       validation_rows)
from phasedb.foundation.jsonable import to_jsonable
from phasedb.validation.markdown import md_table


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=200_000, help="photons per trace")
    ap.add_argument("--measurement-photons", type=int, default=4_000_000)
    ap.add_argument("--replicates", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--unscattered", choices=("include", "exclude"), default="include")
    ap.add_argument("--truth", action="append", default=None, choices=sorted(TRUTHS))
    ap.add_argument("--tau", action="append", type=float, default=None)
    ap.add_argument("--tail", choices=sorted(TAIL_MODELS), default=DEFAULT_TAIL,
                    help="tail model of the inversion (default %(default)s)")
    ap.add_argument("--threads", type=int, default=None,
                    help="transport threads per trace (default all; the streams depend on it)")
    ap.add_argument("--quick", action="store_true", help="20000 photons, 4e5 measured")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    ap.add_argument("--out", metavar="FILE.json", default=None, help="also write the rows as JSON")
    args = ap.parse_args(argv)
    if args.quick:
        args.photons, args.measurement_photons = 20_000, 400_000
    t0 = time.perf_counter()
    rows = validation_rows(args.truth or tuple(TRUTHS), args.tau or VALIDATION_TAUS,
                           photons=args.photons, measurement_photons=args.measurement_photons,
                           replicates=args.replicates, perturbations=args.replicates,
                           seed=args.seed, unscattered=args.unscattered, tail=args.tail,
                           threads=args.threads,
                           progress=lambda: print(".", end="", file=sys.stderr, flush=True))
    print(file=sys.stderr)
    s = summary(rows)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(to_jsonable({"rows": rows, "summary": s}), f, indent=1)
    if args.json:
        json.dump(to_jsonable({"rows": rows, "summary": s}), sys.stdout, indent=1)
        print()
        return 0
    head, body = markdown_rows(rows)
    print(f"Deconvolution on known truths: {args.photons} photons per trace, measurement "
          f"{args.measurement_photons} photons, {args.replicates} seeds, beam "
          f"{args.unscattered}d, tail model {args.tail!r}, {time.perf_counter() - t0:.0f} s\n")
    print(md_table(head, body))
    print(f"\ntau <= 2: {s['target_met']} of {s['target_cases']} cases meet every target "
          f"(worst RMS {s['worst_rms_pp_target']:.3f} pp, worst bin "
          f"{s['worst_bin_pp_target']:.3f} pp, worst mean-cosine error "
          f"{s['worst_mean_cosine_error_target']:.4f}); pooled coverage over {s['bins']} "
          f"bins: {s['coverage_pooled']:.2f} within 1.96 standard errors, "
          f"{s['coverage_ci95_pooled']:.2f} within the stated 95 % intervals.")
    for t, why in s["skipped"].items():
        print(f"skipped {t}: {why}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
