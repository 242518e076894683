"""The compiled kernels (numba, extra ``fast``) against the numpy / Python routes."""

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl import _kernels
from undulating_marl.formation import allocate_pairwise_swap

pytestmark = pytest.mark.skipif(not _kernels.HAVE_NUMBA, reason="numba not installed (extra 'fast')")


def _case(seed, b, n):
    rng = np.random.default_rng(seed)
    slots = rng.uniform(-50, 50, (b, n, 2))
    spread = rng.choice([0.3, 3.0, 40.0], size=(b, 1, 1))
    pos = slots + rng.normal(0, 1, (b, n, 2)) * spread
    start = np.stack([np.concatenate([[0], 1 + rng.permutation(n - 1)]) for _ in range(b)])
    return pos, slots, start


@pytest.mark.parametrize("n,b", [(3, 1), (4, 50), (10, 1), (10, 33), (10, 200), (24, 20), (25, 3), (60, 2)])
def test_swap_kernel_equals_numpy_routes(monkeypatch, n, b):
    pos, slots, start = _case(n * 1000 + b, b, n)
    fast = allocate_pairwise_swap(pos, slots, start)
    monkeypatch.setattr(_kernels, "HAVE_NUMBA", False)
    slow = allocate_pairwise_swap(pos, slots, start)
    np.testing.assert_array_equal(fast, slow)
    assert np.any(fast != start)
    for k in (3, 6):
        monkeypatch.setattr(_kernels, "HAVE_NUMBA", False)
        slow_k = allocate_pairwise_swap(pos, slots, start, neighbours=k)
        monkeypatch.setattr(_kernels, "HAVE_NUMBA", True)
        np.testing.assert_array_equal(allocate_pairwise_swap(pos, slots, start, neighbours=k), slow_k)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n,k", [(2, 1), (5, 4), (10, 4), (10, 9), (40, 6)])
def test_nearest_kernel_is_a_stable_sort(dtype, n, k):
    rng = np.random.default_rng(n + k)
    d2 = rng.integers(0, 6, (30, n, n)).astype(dtype)  # many exact ties
    idx = np.arange(n)
    d2[:, idx, idx] = np.inf
    want = np.argsort(d2, axis=-1, kind="stable")[..., :k]
    np.testing.assert_array_equal(_kernels.nearest(d2, k), want)


@pytest.mark.parametrize("kwargs", [{}, {"n_robots": 30, "formation": "grid", "n_neighbours": 5, "start_spread": 80.0},
                                    {"task": "mission", "controlled": "followers", "swap_neighbours": 4}])
def test_rollout_is_identical_with_and_without_kernels(monkeypatch, kwargs):
    def rollout():
        env = um.parallel_env(max_cycles=120, **kwargs)
        obs, _ = env.reset(seed=5)
        rng = np.random.default_rng(0)
        out = [np.stack([obs[a] for a in env.agents])]
        while env.agents:
            obs, rew, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
            out.append(np.stack([obs[a] for a in obs] + [np.full_like(obs[a], rew[a]) for a in rew]))
        return out

    fast = rollout()
    monkeypatch.setattr(_kernels, "HAVE_NUMBA", False)
    slow = rollout()
    assert len(fast) == len(slow)
    for f, s in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(f, s)
