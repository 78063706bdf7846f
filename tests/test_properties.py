"""Property-based tests (hypothesis): directions, goniometer, export round trips, two-term HG,
the loader. Each property is checked against an independent statement of what must hold."""

from __future__ import annotations

import math

import numpy as np

from phasedb.foundation.errors import ParameterError
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from phasedb import HenyeyGreenstein, Profile, TwoTermHG, scatter_directions
from phasedb.export.formats import EXPORT_FORMATS, export_profile, read_export
from phasedb.measured.loader import parse_csv
from phasedb.validation.goniometer import Goniometer

EDGES_DEG = [2.5, 7.5, 12.5, 17.5, 22.5, 27.5, 32.5, 37.5, 42.5, 47.5, 52.5, 57.5, 62.5]
FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

unit_floats = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def unit_vectors(draw):
    v = np.array([draw(unit_floats), draw(unit_floats), draw(unit_floats)])
    assume(np.linalg.norm(v) > 1e-3)
    return v / np.linalg.norm(v)


@st.composite
def profiles(draw, min_fraction=0.0):
    """A valid 13-bin profile on the measurement angles, fractions summing to 1; with
    ``min_fraction=0`` bins may be empty (``C_i = C_(i-1)``, ``C_0 = 0``), which a
    profile accepts and every table and export must keep empty."""
    weight = st.floats(min_fraction + 1e-3, 1.0)
    if min_fraction == 0.0:
        weight = st.one_of(st.just(0.0), weight)
    w = np.array([draw(weight) for _ in EDGES_DEG])
    assume(w.sum() > 0)
    f = w / w.sum()
    c = np.cumsum(f)
    c[-1] = 1.0
    c = np.minimum(np.maximum.accumulate(c), 1.0)
    return Profile("prop", 500.0, EDGES_DEG, c)


# -- directions ------------------------------------------------------------------------------
@FAST
@given(unit_vectors(), st.floats(0.0, math.pi), st.floats(0.0, 2 * math.pi))
def test_scattered_direction_is_unit_at_the_right_angle(n, theta, phi):
    d = scatter_directions(n, theta, phi)
    assert abs(np.linalg.norm(d) - 1.0) < 4e-16 * 4
    # |d - n| = 2 sin(theta / 2): the deviation is exact however small the angle
    dev = np.linalg.norm(d - n)
    assert dev == pytest.approx(2 * math.sin(theta / 2), rel=1e-12, abs=2e-16)


@FAST
@given(unit_vectors(), st.floats(0.0, math.pi))
def test_azimuth_turns_about_the_incident_direction(n, theta):
    """Directions at one theta and several phi lie on one cone: equal dot with n, and phi
    and phi + pi are mirror images through n's axis."""
    d = scatter_directions(np.tile(n, (3, 1)), theta, np.array([0.3, 0.3 + math.pi, 2.0]))
    dots = d @ n
    assert np.ptp(dots) < 1e-14
    mirror = d[0] + d[1] - 2 * dots[0] * n
    assert np.linalg.norm(mirror) < 1e-12


# -- goniometer ------------------------------------------------------------------------------
@FAST
@given(st.floats(-0.99, 0.99), st.integers(0, 2**31))
def test_goniometer_fractions_and_expected_fractions(g, seed):
    gon = Goniometer()
    hg = HenyeyGreenstein(g)
    p, kept = gon.expected_fractions(hg)
    assert p.sum() == pytest.approx(1.0, abs=1e-12)
    assert kept == pytest.approx(float(hg.cdf(np.radians(62.5))), rel=1e-12)
    theta = hg.sample(2000, rng=seed)
    m = gon.measure(theta)
    assert m.counts.sum() == np.count_nonzero(theta <= np.radians(62.5))
    assert m.n_kept == m.counts.sum() and m.discarded_share == pytest.approx(1 - m.n_kept / 2000)
    if m.n_kept:
        assert m.fractions.sum() == pytest.approx(1.0)


# -- export round trips ------------------------------------------------------------------------
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(profiles())
def test_mitsuba_export_never_fails_its_own_check(p):
    """Every export meets its check, or none is written: a profile whose density jumps by
    orders of magnitude between neighbouring bins (e.g. weights 1, 0.004, 1, ... found by
    hypothesis) needs a grid finer than any default size, and is refused in one line."""
    try:
        res = export_profile(p, "mitsuba")
    except ParameterError as exc:
        msg = str(exc)
        assert "\n" not in msg and "meets the cdf tolerance" in msg and "--format csv" in msg
        return
    dist, _ = read_export(res.text, "mitsuba")
    assert np.max(np.abs(dist.cdf(p.theta_upper) - p.cumulative)) <= 1e-6
    assert res.errors["cdf_error_measured"] <= 1e-6
    assert res.errors["cdf_error_sup"] <= EXPORT_FORMATS["mitsuba"].cdf_tolerance


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(profiles(min_fraction=0.2), st.integers(200, 2000))
def test_mcx_export_keeps_n_over_n_plus_1_of_every_bin(p, n):
    """Each bin keeps n/(n+1) of its probability, up to MCX's float32 storage of the nodes:
    a node moved by half a float32 ulp shifts ``ulp/2 / (its interval's width) / (n + 1)``
    of probability across the bin edge it stands for (the bound checked, edge by edge)."""
    res = export_profile(p, "mcx", size=n)
    dist, meta = read_export(res.text, "mcx")
    assert dist.nphase == n + 2 and meta["size"] == n
    edges = np.concatenate([[0.0], p.theta_upper])
    got = dist.bin_fractions(edges)
    P = dist.padded.astype(np.float64)
    mu_edges = np.cos(edges)
    k = np.clip(np.searchsorted(P, mu_edges) - 1, 0, P.size - 2)  # interval holding each edge
    width = np.maximum(P[k + 1] - P[k], np.finfo(np.float32).eps)
    shift = 0.5 * np.spacing(np.abs(mu_edges).astype(np.float32)).astype(np.float64) / width / (n + 1)
    bound = shift[:-1] + shift[1:] + 1e-12  # both edges of each bin
    want = p.bin_fractions() * n / (n + 1)
    assert np.all(np.abs(got - want) <= bound), (np.abs(got - want) - bound).max()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(profiles(), st.sampled_from(["csv", "json"]), st.integers(2, 300))
def test_table_exports_read_back_bit_for_bit(p, fmt, size):
    from phasedb.phase.table import LookupTable

    res = export_profile(p, fmt, size=size)
    table, _ = read_export(res.text, fmt)
    want = LookupTable.from_profile(p, size=size)
    np.testing.assert_array_equal(table.theta_nodes, want.theta_nodes)
    q = np.linspace(0, 1, 257)
    np.testing.assert_array_equal(table.ppf(q), want.ppf(q))


# -- two-term HG ------------------------------------------------------------------------------
@FAST
@given(st.floats(-0.99, 0.999), st.floats(-0.99, 0.999), st.floats(0.0, 1.0),
       st.floats(0.0, 1.0))
def test_two_term_ppf_inverts_cdf_between_its_lobes(g1, g2, u, q):
    tt = TwoTermHG(g1, g2, u)
    theta = float(tt.ppf(q))
    assert 0.0 <= theta <= math.pi
    assert float(tt.cdf(theta)) >= q - 1e-12
    # the smallest such angle: a little less falls short of q (beyond rounding)
    if theta > 0:
        assert float(tt.cdf(theta * (1 - 1e-9))) <= q + 1e-9
    lobes = sorted([float(tt.components[0].ppf(q)), float(tt.components[1].ppf(q))])
    assert lobes[0] - 1e-12 <= theta <= lobes[1] + 1e-12
    assert tt.mean_cosine == pytest.approx(u * g1 + (1 - u) * g2)


# -- the loader ------------------------------------------------------------------------------
@st.composite
def csv_files(draw):
    n = draw(st.integers(1, 4))
    rows, truth = [], []
    for k in range(n):
        w = [draw(st.integers(1, 100)) for _ in EDGES_DEG]
        c = np.cumsum(w) / sum(w) * 100
        cells = [f"{x:.1f}" for x in c[:-1]] + ["100.0"]
        # rounding to 0.1 may break monotonicity: keep it non-decreasing as a file would be
        vals = np.maximum.accumulate([float(x) for x in cells])
        cells = [f"{x:.1f}" for x in vals]
        rows.append(f"tissue_{k},{400 + 10 * k}," + ",".join(cells))
        truth.append(vals / 100)
    header = "tissue,wavelength_nm," + ",".join(f"{e:g}" for e in EDGES_DEG)
    return "# a test file\n" + header + "\n" + "\n".join(rows) + "\n", truth


@FAST
@given(csv_files())
def test_loader_reads_what_was_written(file):
    text, truth = file
    profiles_ = parse_csv(text)
    assert len(profiles_) == len(truth)
    for k, (p, c) in enumerate(zip(profiles_, truth)):
        assert p.tissue == f"tissue_{k}" and p.wavelength_nm == 400 + 10 * k
        np.testing.assert_allclose(p.cumulative, c, atol=1e-12)
        assert p.theta_upper_deg.tolist() == EDGES_DEG and p.cumulative[-1] == 1.0
    assert profiles_[0].provenance["resolution_pct"] == pytest.approx(0.1)


# -- smallest_table ---------------------------------------------------------------------------
def _passing_errors(threshold, holes, top=8192):
    passing = {T for T in range(threshold, top + 1) if T not in holes}
    return passing, (lambda T: 0.0 if T in passing else 1.0)


@FAST
@given(st.integers(2, 5000), st.sets(st.integers(2, 5000), max_size=20))
def test_smallest_table_against_a_brute_force_scan(threshold, holes):
    """Errors that pass from ``threshold`` on, except at ``holes``: the search returns a
    passing size, and the brute-force smallest when passing is monotone in T."""
    from phasedb.phase.table import smallest_table

    passing, error = _passing_errors(threshold, holes)
    assume(8192 in passing)
    got = smallest_table(lambda T: T, error, 0.5, max_size=8192, what="t", target="x")
    assert got in passing
    if not any(h >= threshold for h in holes):
        assert got == min(passing)


@pytest.mark.xfail(strict=True, reason="smallest_table scans only SIZE_SCAN = 64 sizes below "
                   "its bisection's answer (a wider scan costs a build per size)")
def test_smallest_table_finds_a_passing_size_far_below_a_failing_power_of_two():
    """Passing from 257 on except at 512: doubling fails at 512, bisection lands on 513 and
    the scan reaches down to 449; the smallest passing size is 257 (found by hypothesis)."""
    from phasedb.phase.table import smallest_table

    passing, error = _passing_errors(257, {512})
    assert smallest_table(lambda T: T, error, 0.5, max_size=8192, what="t", target="x") == 257
