"""The compiled step, pose, hills terrain, observations and reward terms
(``undulating_marl.core._step_kernels``) give the numbers of the numpy reference
(``tests/reference/numpy_routes.py``) within a stated tolerance.

Since ``formation_v3`` the kernels use their own vectorisable transcendental functions
(``core/_fastmath.py``, within 4 ulp of numpy's float32 ones) and run in parallel over
environments, so they agree with the reference to rounding, not bit for bit: float32
within ``RTOL32``/``ATOL32``, float64 within ``RTOL64``/``ATOL64``; flags and indices exactly."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import undulating_marl as um
from tests.reference import numpy_routes
from undulating_marl.core.robot import RobotConfig, SimConfig, init_state, step_with_pose
from undulating_marl.core.terrain import (
    FlatTerrain,
    GaussianHillsTerrain,
    HeightmapTerrain,
    ProceduralTerrain,
    SinusoidalTerrain,
    SlopeTerrain,
    Terrain,
)


def _both(monkeypatch, fn, reference_fn=None):
    """fn() with the kernels, then (reference_fn or fn)() with every stage swapped for
    its numpy reference."""
    fast = fn()
    with monkeypatch.context() as m:
        numpy_routes.install(m)
        slow = (reference_fn or fn)()
    return fast, slow


RTOL32, ATOL32 = 2e-5, 2e-5
RTOL64, ATOL64 = 1e-10, 1e-10


def _assert_same(a, b, what="", state_dtype=None):
    """Same dtype and shape; floats within the tolerance of the state's dtype (by default
    their own), everything else exactly."""
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            _assert_same(getattr(a, f.name), getattr(b, f.name), f"{what}.{f.name}", state_dtype)
        return
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype, what
    assert a.shape == b.shape, what
    if a.dtype.kind == "f":
        single = (state_dtype or a.dtype) == np.float32
        rtol, atol = (RTOL32, ATOL32) if single else (RTOL64, ATOL64)
        np.testing.assert_allclose(a, b, rtol=rtol, atol=atol, err_msg=what)
    else:
        np.testing.assert_array_equal(a, b, err_msg=what)


class _Float64Terrain(Terrain):
    """A user terrain that answers float64 whatever it is asked in."""

    bounds = GaussianHillsTerrain().bounds

    def evaluate(self, x, y):
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return 0.02 * x * y, 0.02 * y, 0.02 * x


class _Rounded(Terrain):
    """``terrain``'s answers rounded to the dtype of the query: what the compiled step
    does with a terrain that answers in another dtype."""

    def __init__(self, terrain):
        self.terrain, self.bounds = terrain, terrain.bounds

    def evaluate(self, x, y):
        return tuple(np.asarray(a).astype(np.asarray(x).dtype) for a in self.terrain.evaluate(x, y))


TERRAINS = {
    "hills": GaussianHillsTerrain.random(seed=3, n_hills=14),
    "steep_hills": GaussianHillsTerrain(centers=[[0, 0], [20, 10]], heights=[30, -20], widths=[8, 7]),
    "flat": FlatTerrain(),
    "slope": SlopeTerrain(slope_x=0.3, slope_y=-0.2),
    "sinusoid": SinusoidalTerrain(),
    "procedural": ProceduralTerrain(seed=2),
    "heightmap": HeightmapTerrain(heights=np.random.default_rng(0).normal(0, 3, (30, 40))),
    "user_float64": _Float64Terrain(),
}


@pytest.mark.parametrize("terrain", sorted(TERRAINS))
@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("substeps", [1, 3])
def test_step_with_pose_equals_numpy_reference(monkeypatch, terrain, dtype, substeps):
    ter = TERRAINS[terrain]
    ref = _Rounded(ter) if terrain == "user_float64" else ter
    rng = np.random.default_rng(hash((terrain, dtype, substeps)) % 2**32)
    b, n = 5, 13
    robot = RobotConfig()
    sim = SimConfig(dtype=dtype, substeps=substeps, freeze_toppled=substeps == 1)
    pos = rng.uniform(-110, 110, (b, n, 2))  # some start outside and get clipped
    psi = rng.uniform(-4, 4, (b, n))
    state = init_state(pos, psi, ter, sim)
    state = state.replace(toppled=rng.random((b, n)) < 0.2)
    v = rng.uniform(-2, 2, (b, n)) * (rng.random((b, n)) < 0.9)  # beyond the limits, some zeros
    omega = rng.uniform(-1.5, 1.5, (b, n)) * (rng.random((b, n)) < 0.8)
    v[0, :3] = [1e9, -1e9, -0.0]
    omega[0, :3] = [0.0, 1e-30, -1e9]
    active = rng.random((b, n)) < 0.85
    for act in (None, active):
        fast, slow = _both(monkeypatch, lambda act=act: step_with_pose(state, v, omega, ter, robot, sim, active=act),
                           lambda act=act: step_with_pose(state, v, omega, ref, robot, sim, active=act))
        _assert_same(fast[0], slow[0], "state")
        _assert_same(fast[1], slow[1], "pose")
    # scalars and other leading shapes go the same way
    for shape in [(n,), (2, 3, 4)]:
        st = init_state(rng.uniform(-90, 90, shape + (2,)), rng.uniform(-3, 3, shape), ter, sim)
        fast, slow = _both(monkeypatch, lambda st=st: step_with_pose(st, 0.7, -0.3, ter, robot, sim),
                           lambda st=st: step_with_pose(st, 0.7, -0.3, ref, robot, sim))
        _assert_same(fast[0], slow[0], f"state {shape}")
        _assert_same(fast[1], slow[1], f"pose {shape}")


def test_compiled_step_refuses_non_finite_commands():
    ter = TERRAINS["hills"]
    sim = SimConfig()
    state = init_state(np.zeros((1, 3, 2)), np.zeros((1, 3)), ter, sim)
    for bad in (np.nan, np.inf, 1e300):  # 1e300 is inf in float32
        v = np.array([[0.5, bad, 0.1]])
        with pytest.raises(ValueError, match="finite"), np.errstate(over="ignore"):
            step_with_pose(state, v, np.zeros((1, 3)), ter, RobotConfig(), sim)


@pytest.mark.parametrize("size", [1, 2, 7, 100, 8192, 20001])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_hills_evaluate_equals_numpy_reference(monkeypatch, size, dtype):
    ter = dataclasses.replace(TERRAINS["hills"], base=1.5)
    rng = np.random.default_rng(size)
    x = rng.uniform(-100, 100, size).astype(dtype)
    y = rng.uniform(-100, 100, size).astype(dtype)
    fast, slow = _both(monkeypatch, lambda: ter.evaluate(x, y))
    for f, s in zip(fast, slow, strict=True):
        _assert_same(f, s, f"hills {size}")
    # a 2-D query, a strided one and plain lists take the same route
    xx, yy = x[: size // 2 * 2].reshape(2, -1), y[: size // 2 * 2].reshape(2, -1)
    for args in [(xx, yy), (x[::3], y[::3]), (x[:3].tolist(), y[:3].tolist())]:
        fast, slow = _both(monkeypatch, lambda args=args: ter.evaluate(*args))
        for f, s in zip(fast, slow, strict=True):
            _assert_same(f, s, "hills query")


def _rollout(kwargs, steps=150):
    env = um.parallel_env(**{"max_cycles": steps, **kwargs})
    obs, infos = env.reset(seed=11)
    rng = np.random.default_rng(2)
    out = [np.stack([obs[a] for a in env.agents])]
    ended = 0
    while env.agents:
        acts = {a: rng.integers(0, 9) if kwargs.get("action_type") == "discrete"
                else rng.uniform(-1.3, 1.3, 2).astype(np.float32) for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        ended += sum(term.values())
        w = env.world
        out += [np.stack([obs[a] for a in obs]), np.array([rew[a] for a in rew]),
                np.array([[term[a], trunc[a]] for a in term]), w.terms_block.copy(), w.state(),
                w.robots.pos, w.pose.roll, w.pose.margin,
                np.array([[infos[a]["reward_terms"][k] for k in env.reward_terms] for a in infos])]
    return out, ended


CONFIGS = [
    {},
    {"dtype": "float64"},
    {"substeps": 2, "n_neighbours": 12},
    {"n_neighbours": 0, "heightmap_patch": 3},
    {"kind": "mission", "controlled": "followers", "swap_neighbours": 4},
    {"action_type": "discrete", "allocation": "fixed"},
    {"boundary": "terminate", "start_spread": 195.0},
    {"terrain": "hills", "start_spread": 60.0,  # steep: robots topple
     "terrain_params": {"centers": [[0, 0], [20, 10], [-15, -20]], "heights": [25, -12, 18], "widths": [9, 8, 10]}},
    {"topple": "penalty", "reward_weights": {"formation": -0.3, "collision": -2.5, "toppled": -7.0},
     "terrain": "hills",
     "terrain_params": {"centers": [[0, 0], [20, 10], [-15, -20]], "heights": [25, -12, 18], "widths": [9, 8, 10]}},
    {"terrain": "sinusoid", "n_robots": 40, "formation": "grid", "start_spread": 90.0},
    # the slots block lists slots nearest first: rounding differences reorder near-ties
    # after some steps, so this one compares a short episode
    {"self_allocation": True, "kind": "mission", "controlled": "all", "max_cycles": 6},
]


@pytest.mark.parametrize("kwargs", CONFIGS, ids=[str(i) for i in range(len(CONFIGS))])
def test_env_rollout_equals_numpy_reference(monkeypatch, kwargs):
    (fast, ended_fast), (slow, ended_slow) = _both(monkeypatch, lambda: _rollout(kwargs))
    assert ended_fast == ended_slow
    assert len(fast) == len(slow)
    dtype = np.float64 if kwargs.get("dtype") == "float64" else np.float32
    for i, (f, s) in enumerate(zip(fast, slow, strict=True)):
        _assert_same(f, s, f"item {i}", dtype)


def test_steep_config_exercises_toppling():
    """The toppling config above really topples robots (else it tests nothing)."""
    _, ended = _rollout(CONFIGS[7])
    assert ended > 0


def test_vector_env_equals_numpy_reference(monkeypatch):
    from undulating_marl.envs.vector import FormationVecEnv

    def run():
        venv = FormationVecEnv(num_envs=6, max_cycles=40)
        obs, _ = venv.reset(seed=4)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(90):  # past max_cycles: autoreset included
            res = venv.step(rng.uniform(-1, 1, (6, venv.n, 2)).astype(np.float32))
            out += [np.asarray(r) for r in res[:4]]
        return out

    fast, slow = _both(monkeypatch, run)
    for i, (f, s) in enumerate(zip(fast, slow, strict=True)):
        _assert_same(f, s, f"item {i}")


def test_a_terrain_answering_in_another_dtype_is_rounded_to_the_state():
    sim = SimConfig(dtype="float32")
    state = init_state(np.zeros((2, 3, 2)) + 5.0, np.zeros((2, 3)), TERRAINS["user_float64"], sim)
    new, p = step_with_pose(state, 0.8, 0.1, TERRAINS["user_float64"], RobotConfig(), sim)
    assert new.pos.dtype == new.z.dtype == new.grad.dtype == p.theta.dtype == np.float32
    assert np.isfinite(new.pos).all() and (new.pos[..., 0] > 5.0).all()


def test_a_terrain_answering_the_wrong_shape_is_named():
    class Bad(_Float64Terrain):
        def evaluate(self, x, y):
            return np.zeros(3), np.zeros(3), np.zeros(3)

    sim = SimConfig()
    state = init_state(np.zeros((1, 4, 2)), np.zeros((1, 4)), FlatTerrain(), sim)
    with pytest.raises(ValueError, match="Bad.evaluate returned height of shape"):
        step_with_pose(state, 0.5, 0.0, Bad(), RobotConfig(), sim)


def test_a_subclass_of_a_built_in_kind_is_queried_through_its_own_evaluate():
    """The fused step runs only a class's own compiled form: a subclass that overrides
    ``evaluate`` gets the staged route and its answers."""
    from undulating_marl.core import _terrain_kernels

    class Tilted(GaussianHillsTerrain):
        def evaluate(self, x, y):
            x = np.asarray(x)
            return 0.5 * x, np.full_like(x, 0.5), np.zeros_like(x)

    ter = Tilted()
    assert _terrain_kernels.compiled_terrain(ter, 1) is None
    assert _terrain_kernels.compiled_terrain(GaussianHillsTerrain(), 1) is not None
    state = init_state(np.zeros((1, 3, 2)), np.zeros((1, 3)), ter, SimConfig())
    new, _ = step_with_pose(state, 1.0, 0.0, ter, RobotConfig(), SimConfig())
    np.testing.assert_allclose(new.grad[..., 0], 0.5)
    np.testing.assert_allclose(new.z, 0.5 * new.pos[..., 0], rtol=1e-6)


@pytest.mark.parametrize("b", [3, 100])  # the serial and the parallel build
def test_the_slots_block_kernel_equals_its_numpy_statement(b):
    """Nearest first, ties (two slots at one place) by slot index, as numpy's stable sort."""
    import types

    from tests.reference.numpy_routes import slot_block
    from undulating_marl.core import _step_kernels

    rng = np.random.default_rng(b)
    pos = rng.uniform(-20, 20, (b, 6, 2)).astype(np.float32)
    psi = rng.uniform(-3, 3, (b, 6)).astype(np.float32)
    targets = rng.uniform(-20, 20, (b, 6, 2)).astype(np.float32)
    targets[:, 4] = targets[:, 2]  # a tie in every environment
    state = types.SimpleNamespace(robots=types.SimpleNamespace(pos=pos, psi=psi),
                                  task=types.SimpleNamespace(targets=targets))
    want = slot_block(state, types.SimpleNamespace(config=types.SimpleNamespace(obs_scale=10.0)))
    out = np.full((b, 6, 3 + 10), np.nan, np.float32)
    _step_kernels.slot_block(pos, psi, targets[:, 1:], 10.0, 3, out)
    assert np.isnan(out[..., :3]).all()
    np.testing.assert_allclose(out[..., 3:], want, rtol=2e-6, atol=2e-6)


@pytest.mark.parametrize("settings", [{"sensing_range": 12.0}, {"sensing_dropout": 0.3},
                                      {"sensing_range": 15.0, "sensing_dropout": 0.2, "n_neighbours": 9}])
@pytest.mark.parametrize("b", [3, 100])
def test_limited_sensing_kernel_blanks_what_its_numpy_statement_blanks(settings, b):
    """The same neighbours hidden, entry for entry (the dropout draws are splitmix64 of the
    same key, step, robot and neighbour)."""
    from tests.reference import numpy_routes
    from undulating_marl.core import step as step_mod
    from undulating_marl.envs.vector import FormationVecEnv

    venv = FormationVecEnv(b, **settings)
    venv.reset(seed=5)
    for _ in range(3):
        venv.step(np.random.default_rng(0).uniform(-1, 1, (b, venv.n, 2)).astype(np.float32))
    w = venv.world
    state, params = w._state(), w.params
    base = step_mod._observe_parts(state, params)
    fast, slow = base.copy(), base.copy()
    step_mod._sensing_kernel(fast, state, params)
    numpy_routes.limit_sensing(slow, state, params)
    np.testing.assert_array_equal(fast, slow)
    assert (fast != base).any()  # something was hidden
