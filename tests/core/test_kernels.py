"""The compiled kernels (eq. (4), neighbour search) against the numpy reference
(``tests/reference/numpy_routes.py``)."""

import numpy as np
import pytest

import undulating_marl as um
from tests.reference import numpy_routes
from undulating_marl.core import _kernels
from undulating_marl.core.formation import allocate_pairwise_swap


def _case(seed, b, n):
    rng = np.random.default_rng(seed)
    slots = rng.uniform(-50, 50, (b, n, 2))
    spread = rng.choice([0.3, 3.0, 40.0], size=(b, 1, 1))
    pos = slots + rng.normal(0, 1, (b, n, 2)) * spread
    start = np.stack([np.concatenate([[0], 1 + rng.permutation(n - 1)]) for _ in range(b)])
    return pos, slots, start


@pytest.mark.parametrize("n,b", [(3, 1), (4, 50), (10, 1), (10, 33), (10, 200), (24, 20), (25, 3), (60, 2)])
def test_swap_kernel_equals_numpy_reference(n, b):
    pos, slots, start = _case(n * 1000 + b, b, n)
    fast = allocate_pairwise_swap(pos, slots, start)
    np.testing.assert_array_equal(fast, numpy_routes.allocate_pairwise_swap(pos, slots, start))
    assert np.any(fast != start)
    for k in (3, 6):
        np.testing.assert_array_equal(allocate_pairwise_swap(pos, slots, start, neighbours=k),
                                      numpy_routes.allocate_pairwise_swap(pos, slots, start, neighbours=k))


_all_pairs_nearest = numpy_routes.nearest  # the reference: all n^2 offsets, a stable sort of each row


@pytest.mark.parametrize("layout", ["uniform", "cluster", "ties", "line", "tiny"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_neighbour_search_equals_all_pairs(layout, dtype):
    rng = np.random.default_rng(sum(map(ord, layout)))
    for n in (2, 3, 10, 32, 33, 90, 400):
        b = 3
        if layout == "uniform":
            pos = rng.uniform(-100, 100, (b, n, 2))
        elif layout == "cluster":  # a dense clump plus outliers: uneven cells
            pos = np.concatenate([rng.normal(0, 0.5, (b, n - n // 4, 2)), rng.uniform(-90, 90, (b, n // 4, 2))], 1)
        elif layout == "ties":  # integer grid points: many equal distances and duplicates
            pos = np.round(rng.uniform(-4, 4, (b, n, 2)))
        elif layout == "line":  # zero-area bounding box
            pos = np.stack([np.linspace(-50, 50, n), np.full(n, 3.0)], -1)[None].repeat(b, 0)
        else:
            pos = rng.uniform(-1e-3, 1e-3, (b, n, 2))
        pos = pos.astype(dtype)
        for k in sorted({1, min(4, n - 1), n - 1}):
            got = _kernels.nearest_from_positions(pos, k)
            for g, w in zip(got, _all_pairs_nearest(pos, k), strict=True):
                np.testing.assert_array_equal(g, w, err_msg=f"{layout} n={n} k={k}")
                assert g.dtype == w.dtype


@pytest.mark.parametrize("kwargs", [{}, {"n_robots": 30, "formation": "grid", "n_neighbours": 5, "start_spread": 80.0},
                                    {"n_robots": 60, "formation": "grid", "n_neighbours": 0, "start_spread": 40.0},
                                    {"kind": "mission", "controlled": "followers", "swap_neighbours": 4}])
def test_rollout_agrees_with_the_numpy_reference(monkeypatch, kwargs):
    """120 steps of the env against the reference route: float32 to rounding (the kernels
    use their own transcendental functions since formation_v3; the step's kernels are
    compared more tightly, one step at a time, in test_step_kernels.py)."""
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
    numpy_routes.install(monkeypatch)
    slow = rollout()
    assert len(fast) == len(slow)
    for f, s in zip(fast, slow, strict=True):
        np.testing.assert_allclose(f, s, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("batch, n", [(128, 10), (70, 60)])
def test_parallel_kernels_give_the_serial_numbers(batch, n, monkeypatch):
    rng = np.random.default_rng(batch)
    pos = rng.uniform(-40, 40, (batch, n, 2)).astype(np.float32)
    par = _kernels.nearest_from_positions(pos, 4)
    slots = rng.uniform(-40, 40, (batch, n, 2))
    asg_par = np.tile(np.arange(n), (batch, 1))
    _kernels.swap_pass(pos.astype(np.float64), slots, asg_par)
    monkeypatch.setattr(_kernels, "PARALLEL_MIN_BATCH", 10**9)
    ser = _kernels.nearest_from_positions(pos, 4)
    asg_ser = np.tile(np.arange(n), (batch, 1))
    _kernels.swap_pass(pos.astype(np.float64), slots, asg_ser)
    assert all(np.array_equal(a, b) for a, b in zip(par, ser, strict=True))
    np.testing.assert_array_equal(asg_par, asg_ser)


def test_batched_envs_in_threads_use_the_serial_kernels_and_agree():
    import threading

    from undulating_marl.envs.vector import FormationVecEnv

    def run(out, key):
        vec = FormationVecEnv(96, max_cycles=50, controlled="all")
        obs, _ = vec.reset(seed=1)
        acts = np.random.default_rng(2).uniform(-1, 1, (96, 10, 2)).astype(np.float32)
        for _ in range(10):
            obs, *_ = vec.step(acts)
        out[key] = obs

    out: dict = {}
    threads = [threading.Thread(target=run, args=(out, k)) for k in range(2)]
    for t in threads:
        t.start()
    run(out, "main")  # the main thread's parallel kernels run at the same time
    for t in threads:
        t.join(timeout=120)
    assert np.array_equal(out[0], out["main"]) and np.array_equal(out[1], out["main"])


def test_without_numba_the_import_says_what_to_install():
    import subprocess
    import sys

    code = "import sys; sys.modules['numba'] = None; import undulating_marl"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode != 0
    assert "ImportError: undulating_marl needs numba" in res.stderr
    assert "pip install 'numba>=0.59'" in res.stderr


def test_serial_and_parallel_builds_never_share_a_disk_cache_entry():
    """numba keys its cache by qualified name, line and signature, not by ``parallel``: a
    shared entry made the serial dispatcher load the parallel build (threads at batch 1,
    and in threads other than the main one). Every kernel pair must have its own files."""
    import numba

    from undulating_marl.core import _step_kernels
    from undulating_marl.policies import safe

    pairs = [(getattr(mod, name), getattr(mod, name + "_par")) for mod in (_kernels, _step_kernels, safe)
             for name in dir(mod) if name + "_par" in dir(mod)
             and isinstance(getattr(mod, name), numba.core.registry.CPUDispatcher)]
    assert len(pairs) >= 5
    for serial, parallel in pairs:
        assert not serial.targetoptions.get("parallel") and parallel.targetoptions.get("parallel")
        if serial._cache is not None and hasattr(serial._cache, "_cache_file"):
            assert serial._cache._cache_file._index_name != parallel._cache._cache_file._index_name


def test_a_changed_compiled_file_drops_the_cached_kernels(tmp_path):
    """numba's cache checks only a kernel's own file; the package's guard clears every
    cached kernel when any compiled file changed, and keeps them otherwise."""
    for rel in _kernels._COMPILED_FILES:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(f"# {rel}\n")
    cache = tmp_path / "core" / "__pycache__"
    cache.mkdir()
    (tmp_path / "policies" / "__pycache__").mkdir()
    old = [cache / "_step_kernels._fused-1.py311.nbi", tmp_path / "policies" / "__pycache__" / "safe._still-1.py311.nbc"]
    for f in old:
        f.write_text("stale")
    keep = cache / "step.cpython-311.pyc"
    keep.write_text("bytecode")
    _kernels._drop_stale_cache(str(tmp_path))  # no stamp yet: cleared
    assert not any(f.exists() for f in old) and keep.exists()
    fresh = cache / "_step_kernels._fused-1.py311.nbc"
    fresh.write_text("compiled")
    _kernels._drop_stale_cache(str(tmp_path))  # nothing changed: kept
    assert fresh.exists()
    (tmp_path / "core" / "_formulas.py").write_text("# a formula changed\n")
    _kernels._drop_stale_cache(str(tmp_path))
    assert not fresh.exists() and keep.exists()
