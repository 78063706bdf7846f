"""Accuracy of the HG sampler against a 50-digit reference, beside the textbook formula.

The report's "HG baseline" section and ``phasedb bench --only hg`` both show this study: the
largest error, in units of the last place, of the sampled angle and cosine over probabilities
that cover both ends of [0, 1] on log scales, for phasedb's cancellation-free HG inversion and
for the textbook one (Witt 1977; Prahl 1988) that renderers use. The reference is
:mod:`phasedb.validation.hg_exact` (exact fractions and 70-digit decimals, the standard
library only).
"""

from __future__ import annotations

import numpy as np

__all__ = ["HG_ACCURACY_G", "hg_accuracy", "hg_accuracy_grid", "textbook_hg_cos", "ulps"]


def textbook_hg_cos(g: float, xi):
    """The textbook HG inversion (Witt 1977; Prahl 1988), as renderers write it, unclamped.

    ``xi`` counts from the backward direction, so the forward cumulative is ``q = 1 - xi``.
    """
    if g == 0.0:
        return 2.0 * xi - 1.0
    s = (1.0 - g * g) / (1.0 - g + 2.0 * g * xi)
    return (1.0 + g * g - s * s) / (2.0 * g)


def ulps(values, reference) -> np.ndarray:
    """Distance in units of the last place of the (correctly rounded) reference."""
    values = np.asarray(values, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    with np.errstate(all="ignore"):
        u = np.abs(values - reference) / np.spacing(np.abs(reference))
    u = np.where(values == reference, 0.0, u)
    return np.where(np.isnan(values), np.inf, u)


#: The g values at which the textbook formula's accuracy is compared with phasedb's.
HG_ACCURACY_G = (0.99, 0.999, 0.9999, 1e-6)


def hg_accuracy_grid(n: int) -> np.ndarray:
    """Probabilities covering both ends on a log scale and the middle uniformly."""
    m = max(n // 3, 4)
    edges = [0.0, 5e-324, 1e-300, 1e-16, 0.5, 1 - 1e-16, float(np.nextafter(1.0, 0.0)), 1.0]
    return np.unique(np.concatenate([
        edges,
        np.logspace(-300, -0.31, m),
        1.0 - np.logspace(-16, -0.31, m),
        np.linspace(0.0, 1.0, m),
    ]))


def hg_accuracy(n: int) -> list[dict]:
    """Largest errors of phasedb's HG sampler and of the textbook formula, against the
    50-digit reference (:mod:`phasedb.validation.hg_exact`).

    Parameters
    ----------
    n : int
        About how many probabilities to test per g (see :func:`hg_accuracy_grid`).

    Returns
    -------
    list of dict
        One row per g of :data:`HG_ACCURACY_G`: theta and cosine errors in ulps for both
        formulas, and how often the textbook formula gives NaN or a cosine outside [-1, 1].
    """
    from ..phase.hg import HenyeyGreenstein
    from .hg_exact import hg_cos_exact, hg_theta_exact

    q = hg_accuracy_grid(n)
    rows = []
    for g in HG_ACCURACY_G:
        hg = HenyeyGreenstein(g)
        th_ref = np.array([hg_theta_exact(x, g) for x in q])
        mu_ref = np.array([hg_cos_exact(x, g) for x in q])
        with np.errstate(all="ignore"):
            mu_tb = textbook_hg_cos(g, 1.0 - q)
            th_tb = np.arccos(mu_tb)  # NaN where the textbook cosine leaves [-1, 1]
        th_ours, mu_ours = hg.ppf(q), hg.ppf_cos(q)
        # Cosines near 0 are conditioned absolutely: measure them in ulps of max(|mu|, 1/2).
        mu_scale = np.maximum(np.abs(mu_ref), 0.5)
        rows.append({
            "g": g,
            "n_q": int(q.size),
            "theta_ulps_textbook": float(np.max(ulps(th_tb, th_ref)[~np.isnan(th_tb)])),
            "theta_ulps_phasedb": float(np.max(ulps(th_ours, th_ref))),
            "cos_ulps_textbook": float(np.max(np.abs(mu_tb - mu_ref) / np.spacing(mu_scale))),
            "cos_ulps_phasedb": float(np.max(np.abs(mu_ours - mu_ref) / np.spacing(mu_scale))),
            "textbook_cos_outside_unit": int(np.sum(np.abs(mu_tb) > 1)),
            "textbook_nan": int(np.sum(np.isnan(th_tb))),
        })
    return rows
