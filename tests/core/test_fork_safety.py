"""Children started by fork, spawn and forkserver step a batch after the parent did.

numba's GNU OpenMP layer (``omp``, its default pick on Linux where libgomp is present) is
not fork safe: a forked child of a process that ran a parallel kernel is terminated as
soon as it runs one. A child forked from a process that launched ``omp`` runs the serial
kernels (``undulating_marl.core._kernels._SERIAL_AFTER_FORK``). Each case runs in a
fresh interpreter, so that the parent's threading layer is launched by the script itself
(B = 64 is the first batch that runs the parallel kernels)."""

import os
import subprocess
import sys
import textwrap

import pytest

from undulating_marl.core import _kernels

B = _kernels.PARALLEL_MIN_BATCH
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

PRELUDE = f"""
import os, sys, numpy as np
from undulating_marl.envs.vector import FormationVecEnv

def go(seed=0):
    v = FormationVecEnv({B})
    v.reset(seed=seed)
    obs = None
    for _ in range(3):
        obs, *_ = v.step(np.zeros(({B}, 10, 2), np.float32))
    return float(np.asarray(obs, np.float64).sum())
"""


def _run(tmp_path, body: str, layer: str | None = None, timeout: float = 240,
         parent_steps: bool = True) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    if layer is not None:
        env["NUMBA_THREADING_LAYER"] = layer
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    # a file, not -c: spawn and forkserver children import the parent's main module by path
    script = tmp_path / "case.py"
    first = "    parent = go()\n" if parent_steps else "    pass\n"
    script.write_text(PRELUDE + 'if __name__ == "__main__":\n' + first
                      + textwrap.indent(textwrap.dedent(body), "    "))
    try:
        out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True,
                             timeout=timeout, cwd=ROOT)
    except subprocess.TimeoutExpired as exc:  # a fork Pool whose worker was killed waits for ever
        pytest.fail(f"the script hung past {timeout} s: {exc.stdout!r} {exc.stderr!r}")
    assert out.returncode == 0, (out.returncode, out.stdout[-2000:], out.stderr[-3000:])
    assert "Terminating" not in out.stderr, out.stderr[-2000:]
    return out


BARE_FORK = """
pid = os.fork()
if pid == 0:
    ok = go() == parent
    os._exit(0 if ok else 3)
_, status = os.waitpid(pid, 0)
assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, f"child ended with wait status {status}"
print("layer", __import__("numba").threading_layer())
"""


def test_bare_fork_child_steps_a_batch(tmp_path):
    out = _run(tmp_path, BARE_FORK)  # numba's own pick of layer: omp where libgomp is present
    assert "layer " in out.stdout


@pytest.mark.parametrize("method", ["fork", "spawn", "forkserver"])
def test_multiprocessing_pool_children_step_a_batch(tmp_path, method):
    _run(tmp_path, f"""
    import multiprocessing as mp
    with mp.get_context({method!r}).Pool(2) as pool:
        res = pool.map_async(go, [0, 0, 0]).get(120)
    assert res == [parent] * 3, (res, parent)
    """)


@pytest.mark.parametrize("method", ["fork", "spawn", "forkserver"])
def test_sb3_subproc_vec_env_children_step_a_batch(tmp_path, method):
    pytest.importorskip("stable_baselines3")
    _run(tmp_path, f"""
    import gymnasium
    from stable_baselines3.common.vec_env import SubprocVecEnv

    class BatchEnv(gymnasium.Env):
        '''A worker env that steps a whole batch of {B} environments per call.'''
        observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (1,), np.float32)
        action_space = gymnasium.spaces.Box(-1, 1, (1,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.v = FormationVecEnv({B})
            self.v.reset(seed=0)
            return np.zeros(1, np.float32), {{}}

        def step(self, action):
            obs, *_ = self.v.step(np.full(({B}, 10, 2), float(action[0]), np.float32))
            return np.array([obs.sum()], np.float32), 0.0, False, False, {{}}

    venv = SubprocVecEnv([BatchEnv, BatchEnv], start_method={method!r})
    venv.reset()
    for _ in range(3):
        obs, *_ = venv.step(np.zeros((2, 1), np.float32))
    assert np.isfinite(obs).all()
    venv.close()
    """)


def test_child_of_an_openmp_parent_uses_the_serial_kernels(tmp_path):
    """The parent runs GNU OpenMP (numba's pick where libgomp is present; forced here): a
    forked child must not enter libgomp, and steps the same numbers with the serial kernels."""
    out = _run(tmp_path, BARE_FORK.replace("ok = go() == parent", "from undulating_marl.core import _kernels\n"
                                           "    ok = go() == parent and _kernels._SERIAL_AFTER_FORK is True"), layer="omp")
    assert "layer omp" in out.stdout


def test_child_of_a_fork_safe_parent_keeps_the_parallel_kernels(tmp_path):
    out = _run(tmp_path, BARE_FORK.replace("ok = go() == parent", "from undulating_marl.core import _kernels\n"
                                           "    ok = go() == parent and _kernels._SERIAL_AFTER_FORK is False"),
               layer="workqueue")
    assert "layer workqueue" in out.stdout


def test_child_of_a_parent_that_ran_torchs_openmp_uses_the_serial_kernels(tmp_path):
    """torch ships a libgomp of the same soname as the one numba's omp layer loads: once
    the parent ran a torch op on OpenMP threads, a child that entered numba's parallel
    kernels hung in libgomp, though numba itself had run nothing in parallel."""
    pytest.importorskip("torch")
    out = _run(tmp_path, """
    import torch
    from undulating_marl.core import _kernels
    x = torch.randn(600, 600)
    float((x @ x).sum())
    pid = os.fork()
    if pid == 0:
        import faulthandler
        faulthandler.dump_traceback_later(60, exit=True)  # a hang ends the child, not the test run
        go()
        os._exit(0 if _kernels._SERIAL_AFTER_FORK is True else 3)
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, f"child ended with wait status {status}"
    """, parent_steps=False)
    assert out.returncode == 0


def test_safe_controller_splits_a_large_batch_in_a_forked_child(tmp_path):
    """``safe`` cuts a batch of 512 x 10 robots across a thread pool (made anew in the
    child) and asks numba for its thread count: both work after a fork, with the same
    commands as the parent's."""
    _run(tmp_path, """
    from undulating_marl.policies.controller import controller_variant
    from undulating_marl.policies.safe import safe_control
    from undulating_marl.core.world import EnvConfig, World

    def commands():
        w = World(EnvConfig(), 512)
        w.reset(seed=1)
        return safe_control(w.robots, w.task, w.terrain, w.robot_cfg, w.sim, w.task_cfg,
                            controller_variant("safe"))

    v0, w0 = commands()
    pid = os.fork()
    if pid == 0:
        v1, w1 = commands()
        os._exit(0 if (np.array_equal(v0, v1) and np.array_equal(w0, w1)) else 3)
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, f"child ended with wait status {status}"
    """, layer="omp")
