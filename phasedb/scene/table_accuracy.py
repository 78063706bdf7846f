"""How a table's accuracy is measured against the profile it represents, and sized by it.

Used by the table sets (the errors each file records and :meth:`TableSet.verify` recomputes),
their builder, and the text exports (which carry the same two numbers).
"""

from __future__ import annotations

import numpy as np

from ..measured.profile import Profile
from ..phase.table import TABLE_METHODS, LookupTable, smallest_table, table_model

__all__ = ["table_bin_error_pct", "table_model_for", "sized_by_bins", "cdf_distance"]


def table_bin_error_pct(table: LookupTable, profile: Profile) -> float:
    """Largest relative error of the table's exact bin fractions, percent.

    ``max_i |F_table,i - F_i| / F_i * 100`` over the profile's measurement bins with
    ``F_i > 0``; a bin with ``F_i = 0`` that the table gives any weight is infinite.
    """
    edges = np.radians(np.concatenate([[0.0], profile.theta_upper_deg]))
    got = table.bin_fractions(edges)
    want = profile.bin_fractions()
    diff = np.abs(got - want)
    pos = want > 0
    rel = np.zeros_like(want)
    rel[pos] = diff[pos] / want[pos] * 100.0
    rel[~pos] = np.where(diff[~pos] > 1e-15, np.inf, 0.0)
    return float(np.max(rel))


def table_model_for(profile: Profile, method: str):
    """The continuous model a table of ``method`` (a name) approximates for ``profile``."""
    return table_model(profile, TABLE_METHODS[method])


def sized_by_bins(profile, target_pct, method, dtype, max_size):
    """Smallest T found (doubling, then bisection) whose bin error is within target."""
    return smallest_table(
        lambda T: LookupTable.from_profile(profile, method=method, size=T, dtype=dtype),
        lambda t: table_bin_error_pct(t, profile),
        target_pct,
        max_size=max_size,
        what=f"table of method {method!r}",
        target=f"per-bin error {target_pct:g} %",
    )


def cdf_distance(a: LookupTable, b: LookupTable) -> float:
    """``sup |cdf_a - cdf_b|`` over angles: exact at the union of both tables' nodes."""
    pts = np.union1d(a.theta_nodes, b.theta_nodes)
    d = np.abs(a.cdf(pts) - b.cdf(pts))
    d2 = np.abs(a.cdf_left(pts) - b.cdf_left(pts))
    return float(max(d.max(), d2.max()))
