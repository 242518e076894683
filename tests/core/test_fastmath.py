"""The kernels' own exp, sin/cos, asin, atan and tanh (``core/_fastmath.py``) against
numpy: float32 within 4 ulp over each domain the step uses and beyond, float64 the C
library's."""

from __future__ import annotations

import math

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from undulating_marl.core._fastmath import fasin, fatan, fexp, fsincos, ftanh  # noqa: E402


@numba.njit(error_model="numpy")
def _apply(x, out):  # pragma: no cover
    for i in range(x.size):
        out[0, i] = fexp(x[i])
        s, c = fsincos(x[i])
        out[1, i] = s
        out[2, i] = c
        out[3, i] = fatan(x[i])
        out[4, i] = ftanh(x[i])


@numba.njit(error_model="numpy")
def _asin(x, out):  # pragma: no cover
    for i in range(x.size):
        out[i] = fasin(x[i])


def _ulp(got, want):
    """Largest error in units of float32's last place at the true value."""
    want64 = want.astype(np.float64)
    spacing = np.spacing(np.abs(want).astype(np.float32)).astype(np.float64)
    return float(np.max(np.abs(got.astype(np.float64) - want64) / spacing))


def _inputs(lo, hi, n=200_000, seed=0):
    x = np.random.default_rng(seed).uniform(lo, hi, n).astype(np.float32)
    return np.concatenate([x, np.array([0.0, -0.0, lo, hi, 0.5, -0.5, 1.0, -1.0], dtype=np.float32)])


@pytest.mark.parametrize("lo, hi", [(-12.0, 12.0), (-80.0, 0.0), (-3.5, 3.5)])
def test_float32_functions_are_within_4_ulp_of_numpy(lo, hi):
    x = _inputs(lo, hi)
    out = np.empty((5, x.size), dtype=np.float32)
    _apply(x, out)
    x64 = x.astype(np.float64)
    keep = x <= 80  # exp's range here
    assert _ulp(out[0][keep], np.exp(x64[keep]).astype(np.float32)) <= 4
    # sin and cos: absolute error (their zeros have no relative scale)
    assert np.max(np.abs(out[1] - np.sin(x64))) < 2e-7
    assert np.max(np.abs(out[2] - np.cos(x64))) < 2e-7
    assert _ulp(out[3], np.arctan(x64).astype(np.float32)) <= 4
    assert np.max(np.abs(out[4] - np.tanh(x64))) < 2e-7
    assert _ulp(out[4][np.abs(x) > 1e-3], np.tanh(x64[np.abs(x) > 1e-3]).astype(np.float32)) <= 4


def test_float32_asin_over_its_domain_and_the_edges():
    x = _inputs(-1.0, 1.0)
    out = np.empty(x.size, dtype=np.float32)
    _asin(x, out)
    assert _ulp(out, np.arcsin(x.astype(np.float64)).astype(np.float32)) <= 4
    assert out[x == 1.0][0] == np.float32(math.pi / 2) and out[x == -1.0][0] == -np.float32(math.pi / 2)


def test_extremes_saturate_instead_of_overflowing():
    x = np.array([-1e4, -100.0, 100.0, 1e4, 50.0, -50.0], dtype=np.float32)
    out = np.empty((5, x.size), dtype=np.float32)
    with np.errstate(all="ignore"):
        _apply(x, out)
    assert 0.0 < out[0, 0] == out[0, 1] < 2e-38  # clamped at exp(-87): the smallest normal range, no denormals
    assert np.isfinite(out[0, 2]) and out[0, 2] > 1e38  # clamped at exp(88), no inf
    np.testing.assert_array_equal(out[4], np.sign(x))  # tanh saturates to +-1
    np.testing.assert_allclose(out[3], np.arctan(x.astype(np.float64)), rtol=1e-6)


def test_float64_is_the_c_library():
    x = np.random.default_rng(1).uniform(-5, 5, 1000)
    out = np.empty((5, x.size))
    _apply(x, out)
    np.testing.assert_array_equal(out[0], [math.exp(v) for v in x])
    np.testing.assert_array_equal(out[1], [math.sin(v) for v in x])
    np.testing.assert_array_equal(out[3], [math.atan(v) for v in x])
    np.testing.assert_array_equal(out[4], [math.tanh(v) for v in x])
