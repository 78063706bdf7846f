"""Noise one scattering adds per spectral channel: the plugin's MIS against hero sampling.

    python scripts/mitsuba_spectral_sampling.py [--samples N]

Builds examples/skin_slab.toml's table set, registers the "phasedb" phase function in
llvm_ad_spectral (scalar_spectral without LLVM >= 16: slow, use a small --samples) and
prints, per material and set of four path wavelengths, the variance of each channel's weight
and of weight * cos(theta) for both strategies (scripts/mitsuba_channel_variances.py). docs/method.md
quotes its output.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from phasedb.mitsuba import choose_variant, register
from phasedb.scene.build import build_tables
from phasedb.scene.scene import Scene

# beside this script (its folder is on the path when it runs)
from mitsuba_channel_variances import channel_variances

ROOT = Path(__file__).resolve().parent.parent
SETS = ([380.0, 430.0, 480.0, 530.0], [400.0, 410.0, 420.0, 430.0])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=float, default=2e6)
    n = int(ap.parse_args().samples)
    variant = choose_variant("llvm_ad_spectral", "scalar_spectral")
    register()
    ts = build_tables(Scene.from_file(ROOT / "examples" / "skin_slab.toml"))
    with tempfile.TemporaryDirectory() as tmp:
        path = ts.save(Path(tmp) / "skin.h5")
        print(f"{variant}, {n} samples per strategy; variance per channel (4 path wavelengths)")
        print(f"{'material':<16}{'wavelengths nm':<24}{'strategy':<9}{'var(weight)':<34}"
              f"{'sum':>7}  {'var(weight cos)':<34}{'max w':>6}")
        for mat in ts.materials:
            for wl in SETS:
                r = channel_variances({"type": "phasedb", "tables": str(path), "material": mat,
                                       "extrapolate": "clamp"}, wl, n=n)
                for s in ("mis", "hero"):
                    v, c = r[s]["weight_var"], r[s]["cos_var"]
                    print(f"{mat:<16}{', '.join(f'{w:g}' for w in wl):<24}{s:<9}"
                          f"{' '.join(f'{x:.4f}' for x in v):<34}{sum(v):>7.4f}  "
                          f"{' '.join(f'{x:.4f}' for x in c):<34}{r[s]['weight_max']:>6.2f}")


if __name__ == "__main__":
    main()
