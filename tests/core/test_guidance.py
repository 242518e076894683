"""The compiled guidance laws (``core/_guidance_kernels.py``) against their numpy
statement (``tests/reference/numpy_routes.py``), edge cases included: a robot on its
goal, a team on its slots, a team of one."""

import numpy as np
import pytest

from tests.reference import numpy_routes
from undulating_marl.core import guidance


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("b", [3, 300])  # the serial and the parallel build
def test_chase_rate_equals_numpy_reference(b, dtype):
    rng = np.random.default_rng(b)
    pos = rng.uniform(-20, 20, (b, 7, 2)).astype(dtype)
    psi = rng.uniform(-4, 4, (b, 7)).astype(dtype)
    goal = rng.uniform(-20, 20, (b, 7, 2)).astype(dtype)
    goal[:, 2] = pos[:, 2]  # on the goal: no turn
    goal[:, 3] = pos[:, 3] + 1e-12
    got = guidance.chase_rate(pos, psi, goal, 0.8)
    want = numpy_routes.chase_rate(pos, psi, goal, 0.8)
    assert got.dtype == dtype and got.shape == psi.shape
    tol = 2e-6 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(got, want, rtol=tol, atol=tol)
    assert np.all(got[:, 2] == 0.0) and np.all(got[:, 3] == 0.0)
    assert np.all(np.abs(got) <= 0.8 * (1 + 1e-6))
    # a leader's column alone, as the env's scripted leader asks for it
    np.testing.assert_allclose(guidance.chase_rate(pos[:, :1], psi[:, :1], goal[:, :1], 0.5),
                               numpy_routes.chase_rate(pos[:, :1], psi[:, :1], goal[:, :1], 0.5), rtol=tol, atol=tol)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("shape", [(4, 1), (4, 2), (5, 10), (200, 10)])
def test_consensus_speeds_equal_numpy_reference(shape, dtype):
    rng = np.random.default_rng(shape[0] * shape[1])
    d = rng.uniform(0, 30, shape).astype(dtype)
    d[0] = 0.0  # a team on its slots: the leader at full speed, no follower moves
    got = guidance.consensus_speeds(d, 1.0, 10.0, 1.2)
    want = numpy_routes.consensus_speeds(d, 1.0, 10.0, 1.2)
    assert got.dtype == dtype and got.shape == shape
    np.testing.assert_allclose(got, want, rtol=2e-6 if dtype == np.float32 else 1e-12, atol=0)
    assert got[0, 0] == 1.0 and np.all(got[0, 1:] == 0.0)
    if shape[1] > 1:  # the farthest follower of each team moves at v_max, unless one step would overshoot
        far = d[1:, 1:].max(axis=1)
        np.testing.assert_allclose(got[1:, 1:].max(axis=1), np.minimum(1.0, far / 1.2), rtol=1e-6)
