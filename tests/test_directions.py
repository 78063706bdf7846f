"""Scattering directions: an orthonormal frame for every n, exact deviations for tiny angles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from phasedb import ParameterError
from phasedb.foundation.geometry import (
    orthonormal_basis,
    scatter_directions,
    scatter_directions_one_minus_cos,
)

EPS = np.finfo(np.float64).eps


def hard_normals():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(200, 3))
    special = [
        [0, 0, 1], [0, 0, -1], [1, 0, 0], [0, -1, 0], [-0.0, -0.0, -1],
        [1e-9, 0, -1], [1e-17, 1e-17, -1], [1e-17, 0, 1], [0.6, 0.8, 0], [1, 1, 1],
    ]
    n = np.vstack([n, special]).astype(float)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_frame_is_orthonormal_and_right_handed_for_every_normal():
    n = hard_normals()
    b1, b2 = orthonormal_basis(n)
    for a, b in ((b1, n), (b2, n), (b1, b2)):
        assert np.max(np.abs(np.sum(a * b, axis=1))) <= 4 * EPS
    for a in (b1, b2):
        assert np.max(np.abs(np.linalg.norm(a, axis=1) - 1)) <= 4 * EPS
    assert np.max(np.abs(np.cross(b1, b2) - n)) <= 4 * EPS


@pytest.mark.parametrize("theta", [0.0, 1e-300, 1e-160, 1e-12, 1e-8, 0.3, 1.5, 3.0, math.pi])
def test_deviation_is_exact_for_an_axis_aligned_incident_direction(theta):
    """With n = +z the transverse part of d is exactly sin(theta), at any angle."""
    phi = np.linspace(0, 2 * np.pi, 7)
    d = scatter_directions([0.0, 0.0, 1.0], theta, phi)
    np.testing.assert_allclose(np.hypot(d[:, 0], d[:, 1]), np.sin(theta), rtol=4 * EPS, atol=0)
    np.testing.assert_allclose(d[:, 2], np.cos(theta), rtol=0, atol=2 * EPS)
    # The angle recovered from the vector is theta to full relative precision.
    back = np.arctan2(np.hypot(d[:, 0], d[:, 1]), d[:, 2])
    np.testing.assert_allclose(back, theta, rtol=4 * EPS, atol=0)


def test_the_textbook_construction_would_lose_tiny_angles():
    """The reason for this module: sqrt(1 - cos^2) is 0 at 1e-9 rad; ours is not."""
    theta = 1e-9
    assert math.sqrt(1 - math.cos(theta) ** 2) == 0.0
    d = scatter_directions([0.0, 0.0, 1.0], theta, 0.0)
    assert d[0] == pytest.approx(theta, rel=1e-15)


def test_random_incident_directions_angle_and_norm():
    n = hard_normals()
    rng = np.random.default_rng(1)
    theta = rng.uniform(0, np.pi, n.shape[0])
    phi = rng.uniform(0, 2 * np.pi, n.shape[0])
    d = scatter_directions(n, theta, phi)
    assert d.shape == n.shape
    assert np.max(np.abs(np.linalg.norm(d, axis=1) - 1)) <= 6 * EPS
    cosang = np.sum(d * n, axis=1)
    sinang = np.linalg.norm(np.cross(n, d), axis=1)
    np.testing.assert_allclose(np.arctan2(sinang, cosang), theta, rtol=0, atol=8 * EPS)


def test_azimuth_goes_round_the_incident_direction():
    n = np.array([0.0, 0.6, 0.8])
    b1, b2 = orthonormal_basis(n)
    d0 = scatter_directions(n, 0.5, 0.0)
    d90 = scatter_directions(n, 0.5, np.pi / 2)
    np.testing.assert_allclose(d0, np.cos(0.5) * n + np.sin(0.5) * b1, atol=4 * EPS)
    np.testing.assert_allclose(d90, np.cos(0.5) * n + np.sin(0.5) * b2, atol=4 * EPS)


def test_one_minus_cos_form_agrees_with_the_angle_form():
    rng = np.random.default_rng(2)
    n = hard_normals()[:50]
    theta = np.concatenate([10.0 ** rng.uniform(-150, 0, 40), rng.uniform(1, np.pi, 10)])
    phi = rng.uniform(0, 2 * np.pi, 50)
    v = 2 * np.sin(theta / 2) ** 2
    a = scatter_directions(n, theta, phi)
    b = scatter_directions_one_minus_cos(n, v, phi)
    np.testing.assert_allclose(a, b, rtol=0, atol=8 * EPS)
    np.testing.assert_allclose(a - n, b - n, rtol=1e-13, atol=8 * EPS)


def test_broadcasting_and_normalisation():
    assert scatter_directions([0, 0, 2.0], np.zeros((4, 2)), 0.0).shape == (4, 2, 3)
    np.testing.assert_array_equal(scatter_directions([0, 0, 2.0], 0.0, 0.0), [0, 0, 1.0])
    n = np.tile([1.0, 0, 0], (3, 1))
    assert scatter_directions(n, [0.1, 0.2, 0.3], 0.0).shape == (3, 3)
    assert scatter_directions(np.zeros((0, 3)) + 1, [], []).shape == (0, 3)
    np.testing.assert_array_equal(scatter_directions([0, 1.0, 0], np.pi, 0.3)[1], -1.0)


@pytest.mark.parametrize(
    "incident,match",
    [([0, 0, 0], "non-zero"), ([np.nan, 0, 1], "finite"), ([1, 0], r"shape \(\.\.\., 3\)"), (1.0, "shape")],
)
def test_bad_incident_directions(incident, match):
    with pytest.raises(ParameterError, match=match):
        scatter_directions(incident, 0.1, 0.0)


def test_shapes_that_do_not_broadcast():
    with pytest.raises(ParameterError, match="broadcast"):
        scatter_directions(np.ones((3, 3)), [0.1, 0.2], 0.0)


# -- out=: directions written into the caller's buffer ---------------------------------------


def _direction_samplers():
    from phasedb.database.db import PhaseDB
    from phasedb.phase.hg import HenyeyGreenstein, TwoTermHG
    from phasedb.phase.table import LookupTable

    table = LookupTable.from_profile(PhaseDB.open().profile("epidermis", 436))
    return {"hg": HenyeyGreenstein(0.95), "tthg": TwoTermHG(0.9, -0.3, 0.8), "table": table}


@pytest.mark.parametrize("name", ["hg", "tthg", "table"])
@pytest.mark.parametrize("size", [(5, 7), 40_000])  # the numpy path and the compiled one
def test_out_receives_the_same_directions(name, size):
    dist = _direction_samplers()[name]
    inc = np.array([0.36, -0.48, 0.8])
    ref = dist.sample_directions(inc, size, rng=11)
    for dtype in (np.float64, np.float32):
        buf = np.full(np.shape(ref), np.nan, dtype=dtype)
        got = dist.sample_directions(inc, size, rng=11, out=buf)
        assert got is buf
        np.testing.assert_array_equal(buf, dist.sample_directions(inc, size, rng=11, dtype=dtype))
        np.testing.assert_array_equal(
            buf, dist.sample_directions(inc, size, rng=11, dtype=dtype, out=np.empty_like(buf)))
        if dtype == np.float64 or np.prod(size) < 32768:  # small float32 calls round once
            np.testing.assert_array_equal(buf, ref.astype(dtype))
        else:  # the compiled single-precision pipeline, within its bound
            from phasedb.phase.kernels import FLOAT32_DIRECTION_ERROR

            assert np.max(np.abs(buf - ref)) <= FLOAT32_DIRECTION_ERROR


def test_tableset_directions_into_out():
    from phasedb.database.db import PhaseDB
    from phasedb.phase.compiled import COMPILED_MIN_SAMPLES
    from phasedb.scene.build import build_tables
    from phasedb.scene.scene import Scene

    ts = build_tables(Scene.from_toml(
        'name = "o"\nwavelengths = [400, 436]\naccuracy = { cdf_error = 1e-3 }\n'
        '[[materials]]\nname = "epi"\ntissue = "epidermis"\n', source="o.toml"), PhaseDB.open())
    for n in (9, COMPILED_MIN_SAMPLES + 3):
        w = np.linspace(400.0, 436.0, n)
        ref = ts.directions([0.0, 0.0, 1.0], 0, w, rng=2, dtype=np.float32)
        buf = np.empty((n, 3), dtype=np.float32)
        assert ts.directions([0.0, 0.0, 1.0], 0, w, rng=2, out=buf) is buf
        np.testing.assert_array_equal(buf, ref)
        with pytest.raises(ParameterError, match="shape"):
            ts.directions([0.0, 0.0, 1.0], 0, w, rng=2, out=np.empty((n + 1, 3)))


@pytest.mark.parametrize("bad, match", [
    (np.empty((4, 3)), "shape"),
    (np.empty((5, 2)), "shape"),
    (np.empty((5, 3), dtype=np.int64), "float64 or float32"),
    (np.empty((3, 5)).T, "C-contiguous"),
    ([[0.0] * 3] * 5, "numpy array"),
])
def test_bad_out_is_refused_in_one_line(bad, match):
    for dist in _direction_samplers().values():
        with pytest.raises(ParameterError, match=match):
            dist.sample_directions([0.0, 0.0, 1.0], 5, rng=1, out=bad)


def test_read_only_out_and_dtype_mismatch_are_refused():
    ro = np.empty((5, 3))
    ro.flags.writeable = False
    for dist in _direction_samplers().values():
        with pytest.raises(ParameterError, match="writeable"):
            dist.sample_directions([0.0, 0.0, 1.0], 5, rng=1, out=ro)
        with pytest.raises(ParameterError, match="dtype float32 but dtype=float64"):
            dist.sample_directions([0.0, 0.0, 1.0], 5, rng=1, dtype=np.float64,
                                   out=np.empty((5, 3), dtype=np.float32))
