"""phasedb against MCML 1.2.2's own shipped sample run, array by array.

MCML 1.2.2 ships an input, ``sample/sample.mci``, and the output of one run of it,
``sample/sample.mco`` (github mhjlam/MCML, folder 1.2.2, commit c465aec6; 10^6 photons, "User
time: 1488.13 sec"). :data:`SAMPLE_MCI` is an input written here with the same run: three
layers of index 1.37 between air, (mua, mus, g, d) = (1/cm, 100/cm, 0.9, 0.1 cm),
(1, 10, 0, 0.1) and (2, 10, 0.7, 0.2), on MCML's grid dz = dr = 0.01 cm, nz = 40, nr = 50,
na = 1. :data:`MCML_SAMPLE_MCO` records the numbers of the shipped output as it prints them
(RAT to 6 significant digits, A_l to 4, the arrays to 5); the files themselves are not part
of phasedb.

:func:`compare_with_mcml_sample` traces the input with phasedb and returns, per array, the
differences in units of the combined standard error: phasedb's (from its batches) and
MCML's (the same spread at MCML's 10^6 photons), with the rounding of the printed digits
added in quadrature; and the chi-square of each array on as many degrees of freedom as it
has elements.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SAMPLE_MCI", "MCML_SAMPLE_MCO", "MCML_SAMPLE_PHOTONS", "MCML_SAMPLE_SOURCE",
           "compare_with_mcml_sample"]

#: Where the recorded numbers come from.
MCML_SAMPLE_SOURCE = ("MCML 1.2.2 sample/sample.mco (github mhjlam/MCML, folder 1.2.2, "
                      "commit c465aec6), a run of 1e6 photons")

#: Photons of MCML's shipped run.
MCML_SAMPLE_PHOTONS = 1_000_000

#: An MCML input with the runs and layers of MCML 1.2.2's sample.mci.
SAMPLE_MCI = """\
# The run of MCML 1.2.2's sample input (sample/sample.mci), written for phasedb's check.
1.0                     # file version
1                       # number of runs

sample.mco  A           # output file name, ASCII
1000000                 # photons
0.01  0.01              # dz dr (cm)
40  50  1               # nz nr na

3                       # number of layers
1.0                     # n above
# n     mua   mus   g     d (cm)
1.37    1     100   0.90  0.1
1.37    1     10    0     0.1
1.37    2     10    0.70  0.2
1.0                     # n below
"""

#: The shipped sample.mco's numbers: RAT, then the arrays (A_z in 1/cm, Rd_r and Tt_r in
#: 1/cm^2, Rd_a and Tt_a in 1/sr, Rd_ra and Tt_ra in 1/(cm^2 sr); na = 1, so the last two are
#: over the rings).
MCML_SAMPLE_MCO = {
    "Rsp": (0.0243729,),
    "Rd": (0.237544,),
    "A": (0.641594,),
    "Tt": (0.0964896,),
    "A_l": (
        0.2612, 0.1488, 0.2316,
    ),
    "A_z": (
        2.799, 2.8099, 2.8125, 2.7845, 2.7265, 2.6497, 2.5552, 2.4446, 2.3323, 2.2037, 2.0549,
        1.9209, 1.7779, 1.6612, 1.5438, 1.4102, 1.2974, 1.1851, 1.0694, 0.95971, 1.7314,
        1.6297, 1.5446, 1.4724, 1.4007, 1.3238, 1.2726, 1.2104, 1.1565, 1.1089, 1.0698, 1.0307,
        0.9916, 0.9589, 0.93477, 0.90365, 0.87446, 0.86162, 0.8477, 0.83724,
    ),
    "Rd_r": (
        30.924, 10.071, 6.1187, 4.4015, 3.5138, 2.8528, 2.4344, 2.0692, 1.7715, 1.5409, 1.3425,
        1.2006, 1.0319, 0.89424, 0.793, 0.70183, 0.61493, 0.54537, 0.48518, 0.42576, 0.37759,
        0.329, 0.29997, 0.26421, 0.23595, 0.20775, 0.18657, 0.16498, 0.1486, 0.14064, 0.12364,
        0.10955, 0.099937, 0.089281, 0.083917, 0.071952, 0.065441, 0.058384, 0.053626,
        0.048753, 0.045503, 0.038753, 0.036688, 0.031858, 0.031348, 0.026778, 0.025402,
        0.022791, 0.020812, 0.31424,
    ),
    "Rd_a": (
        0.034038,
    ),
    "Tt_r": (
        0.58942, 0.60085, 0.56453, 0.55132, 0.53655, 0.53603, 0.52027, 0.49193, 0.46582,
        0.43591, 0.41109, 0.39854, 0.36636, 0.33945, 0.32122, 0.29694, 0.28041, 0.26182,
        0.23866, 0.22141, 0.21004, 0.19047, 0.17161, 0.16091, 0.15083, 0.13239, 0.12549,
        0.11543, 0.099789, 0.094186, 0.084806, 0.078703, 0.074215, 0.066476, 0.060723,
        0.056045, 0.051798, 0.046792, 0.043551, 0.040498, 0.036332, 0.034432, 0.030875,
        0.029627, 0.026649, 0.023876, 0.022584, 0.021318, 0.018962, 0.33392,
    ),
    "Tt_a": (
        0.013826,
    ),
    "Rd_ra": (
        6.2665, 2.0408, 1.2399, 0.89192, 0.71204, 0.57809, 0.49331, 0.4193, 0.35898, 0.31224,
        0.27205, 0.24329, 0.20911, 0.18121, 0.1607, 0.14222, 0.12461, 0.11051, 0.098317,
        0.086277, 0.076516, 0.066669, 0.060786, 0.053541, 0.047814, 0.0421, 0.037807, 0.033432,
        0.030113, 0.028499, 0.025054, 0.022198, 0.020252, 0.018092, 0.017005, 0.01458,
        0.013261, 0.011831, 0.010867, 0.0098794, 0.0092208, 0.0078531, 0.0074345, 0.0064558,
        0.0063524, 0.0054264, 0.0051475, 0.0046185, 0.0042175, 0.063678,
    ),
    "Tt_ra": (
        0.11944, 0.12176, 0.1144, 0.11172, 0.10873, 0.10862, 0.10543, 0.099685, 0.094394,
        0.088334, 0.083305, 0.080762, 0.07424, 0.068787, 0.065094, 0.060172, 0.056823,
        0.053056, 0.048362, 0.044868, 0.042564, 0.038598, 0.034775, 0.032608, 0.030565,
        0.026829, 0.025429, 0.023391, 0.020222, 0.019086, 0.017185, 0.015949, 0.015039,
        0.013471, 0.012305, 0.011357, 0.010496, 0.009482, 0.0088253, 0.0082067, 0.0073625,
        0.0069774, 0.0062567, 0.0060037, 0.0054003, 0.0048383, 0.0045766, 0.00432, 0.0038424,
        0.067666,
    ),
}

#: The shipped file predates MCML 1.2.2's normalisation of Rd_ra and Tt_ra: it divides by
#: ``2 PI^2 dr^2 da (ir + 1/2) sin(2 alpha)`` where 1.2.2's source (and its binary, checked:
#: Rd_r / Rd_ra = 4.4429 = 2 PI sin(da / 2) at na = 1, against the shipped 4.9348 = PI da)
#: divides by ``4 PI^2 dr^2 sin(da / 2) (ir + 1/2) sin(2 alpha)``. Its numbers are compared
#: after the factor that turns the one into the other, ``da / (2 sin(da / 2))``.
OLD_RA_SCALE = {"Rd_ra", "Tt_ra"}

#: Significant digits the shipped file prints per array (its C formats).
_DIGITS = {"Rsp": 6, "Rd": 6, "A": 6, "Tt": 6, "A_l": 4}


def _rounding_se(values, digits):
    """Standard deviation of the rounding to ``digits`` significant digits (uniform, ulp^2/12)."""
    v = np.abs(np.asarray(values, dtype=float))
    with np.errstate(divide="ignore"):
        exp = np.floor(np.log10(np.where(v > 0, v, 1.0)))
    return 10.0 ** (exp - digits + 1) / math.sqrt(12.0)


def compare_with_mcml_sample(photons: int, seed: int = 1, threads=None,
                             batch_photons=None) -> dict:
    """phasedb on :data:`SAMPLE_MCI` against :data:`MCML_SAMPLE_MCO`.

    Returns
    -------
    dict
        ``photons``, ``seed``, ``source`` and ``arrays``: name -> ``phasedb``, ``mcml``,
        ``z`` (per element, (phasedb - MCML) / combined standard error), ``chi2``, ``dof``,
        ``p`` (upper tail of chi-square), ``max_abs_z``.
    """
    from scipy.stats import chi2 as chi2_dist

    from phasedb.transport import run
    from phasedb.transport.mci import parse_mci

    mci = parse_mci(SAMPLE_MCI, "SAMPLE_MCI")[0]
    res = run(mci.to_sample(), photons=photons, seed=seed, threads=threads,
              batch_photons=batch_photons)
    da = res.grid.da_rad
    m = res.mcml("cm")
    share = photons / MCML_SAMPLE_PHOTONS  # MCML's variance relative to phasedb's
    out = {}
    for name, ref in MCML_SAMPLE_MCO.items():
        ref = np.asarray(ref, dtype=float)
        if name in OLD_RA_SCALE:
            ref = ref * (da / (2.0 * math.sin(da / 2.0)))
        value, se = (np.ravel(a[0]) for a in m[name])
        if name == "Rsp":  # a closed form, not a tally: equal to the printed digits
            z = np.array([(value[0] - ref[0]) / _rounding_se(ref, 6)[0]])
        else:
            total = np.sqrt(se**2 * (1.0 + share) + _rounding_se(ref, _DIGITS.get(name, 5)) ** 2)
            z = (value - ref) / total
        c2 = float(np.sum(z**2))
        out[name] = dict(phasedb=value, mcml=ref, z=z, chi2=c2, dof=int(z.size),
                         p=float(chi2_dist.sf(c2, z.size)), max_abs_z=float(np.max(np.abs(z))))
    return {"photons": int(photons), "seed": int(seed), "source": MCML_SAMPLE_SOURCE,
            "elapsed_s": res.elapsed_s, "arrays": out}
