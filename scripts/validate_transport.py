"""The transport's validation table: phasedb vs adding-doubling (iadpython) and van de Hulst,
the single-scattering limit against the measured bins, the energy balance, the honesty of the
standard errors, and the two-layer measured-vs-hg-fit differences.

    PYTHONPATH=. python scripts/validate_transport.py [--photons 1000000] [--json]

Differences are in units of the run's standard error, ``(phasedb - reference) / se``; agreement
means |difference| < 3 at 1e6 photons (three standard errors).
"""

from __future__ import annotations

import argparse
import json
import sys

from phasedb import PhaseDB
from phasedb.foundation.jsonable import to_jsonable
from phasedb.validation.transport_check import transport_validation

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    db = PhaseDB.open()
    result = transport_validation(db, args.photons, args.seed)
    if args.json:
        json.dump(to_jsonable(result), sys.stdout, indent=1)
        print()
        return 0
    print(f"Totals at {args.photons:.0e} photons (R includes the specular part; diff = (phasedb - ref) / se)")
    print(f"{'case':36s} {'reference':18s} {'R phasedb':>10s} {'R ref':>8s} {'diff':>6s} "
          f"{'T phasedb':>10s} {'T ref':>8s} {'diff':>6s} {'energy':>9s}")
    for r in result["totals"]:
        print(f"{r['case']:36s} {r['reference']:18s} {r['R']:10.5f} {r['R_ref']:8.5f} "
              f"{r['R_diff_se']:6.2f} {r['T']:10.5f} {r['T_ref']:8.5f} {r['T_diff_se']:6.2f} "
              f"{r['energy_residual']:9.1e}")
    print(f"\nSingle scattering (tau = 1e-3, matched, {10 * args.photons:.0e} photons): "
          "transmitted light per measurement bin vs the measured fractions")
    for s in result["single_scattering"]:
        print(f"  {s['tissue']:16s} {s['wavelength_nm']} nm: chi2 = {s['chi2']:.1f} "
              f"on {s['dof']} bins, max |z| = {s['max_abs_z']:.2f}")
    print("\nStandard errors over 20 seeds (chi-square of the spread, 19 dof; 95 % in 8.9-32.9)")
    for k, v in result["seed_spread"].items():
        print(f"  {k:22s} chi2 = {v['chi2']:.1f}")
    mh = result["measured_vs_hg_fit"]
    print(f"\nTwo layers (stratum corneum 436 nm over epidermis 436 nm): measured vs hg-fit "
          f"(g = {', '.join(f'{g:.3f}' for g in mh['g_fit'])})")
    for k in ("diffuse_reflectance", "transmittance", "absorbed"):
        v = mh[k]
        print(f"  {k:22s} measured {v['measured']:.5f}  hg-fit-truncated "
              f"{v['hg_fit_truncated']:.5f}  hg-fit {v['hg_fit']:.5f}  diff {v['diff_se']:+.1f} se "
              f"(shape {v['shape_diff_se']:+.1f}, tail {v['tail_diff_se']:+.1f})")
    ta = mh["transmittance_by_angle"]
    print("  transmittance by angle, diff in se per 3-degree bin:")
    print("   " + " ".join(f"{z:+.0f}" for z in ta["diff_se"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
