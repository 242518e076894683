"""The pure core step (``undulating_marl.core.step``): a function of the state, the
actions and the params, that never writes into its input."""

import dataclasses

import numpy as np
import pytest

from undulating_marl.core import step as core
from undulating_marl.core.config import EnvConfig


def _arrays(state):
    """Every array of a WorldState, copied."""
    out = {}
    for f in dataclasses.fields(state):
        v = getattr(state, f.name)
        if dataclasses.is_dataclass(v):
            out.update({f"{f.name}.{g.name}": np.copy(getattr(v, g.name)) for g in dataclasses.fields(v)})
        elif isinstance(v, tuple):
            out.update({f"{f.name}[{i}]": np.copy(a) for i, a in enumerate(v)})
        else:
            out[f.name] = np.copy(v)
    return out


@pytest.mark.parametrize("settings", [{}, {"controlled": "all", "kind": "mission", "heightmap_patch": 2},
                                      {"action_type": "discrete", "topple": "penalty"}])
def test_step_is_pure_and_repeatable(settings):
    cfg = EnvConfig.from_settings({"max_cycles": 20, **settings})
    params = core.make_params(cfg)
    state = core.initial_state(np.random.default_rng(0), params, 4)
    rng = np.random.default_rng(1)
    if cfg.action_type == "discrete":
        acts = rng.integers(0, 9, (4, cfg.n_robots))
    else:
        acts = rng.uniform(-1, 1, (4, cfg.n_robots, 2)).astype(np.float32)
    before = _arrays(state)
    s1, r1 = core.step(state, acts, params)
    s2, r2 = core.step(state, acts, params)
    after = _arrays(state)
    for k, v in before.items():  # the input state is untouched
        np.testing.assert_array_equal(after[k], v, err_msg=k)
    for a, b in zip(_arrays(s1).values(), _arrays(s2).values(), strict=True):
        np.testing.assert_array_equal(a, b)
    for f in dataclasses.fields(r1):
        np.testing.assert_array_equal(getattr(r1, f.name), getattr(r2, f.name))
    assert (s1.steps == 1).all() and r1.obs.shape == (4, cfg.n_robots, cfg.obs_size)
    np.testing.assert_array_equal(r1.obs, core.observe(s1, params))  # obs of the new state


def test_world_is_a_holder_of_the_pure_step():
    from undulating_marl.core.world import World

    cfg = EnvConfig.from_settings({"max_cycles": 30})
    world = World(cfg, batch=3)
    world.reset(seed=5)
    params = core.make_params(cfg)
    state = core.initial_state(np.random.default_rng(5), params, 3)
    acts = np.random.default_rng(2).uniform(-1, 1, (3, cfg.n_robots, 2)).astype(np.float32)
    for _ in range(30):
        rew, _, term, trunc, _ = world.advance(acts)
        state, res = core.step(state, acts, params)
        np.testing.assert_array_equal(rew, res.rewards)
        np.testing.assert_array_equal(term, res.terminated)
        np.testing.assert_array_equal(trunc, res.truncated)
        np.testing.assert_array_equal(world.observations(), res.obs)
        np.testing.assert_array_equal(world.state(), core.global_state(state, params))
    assert trunc[:, 1:].all() and not world.alive.any()


def test_merge_replaces_only_the_reset_environments():
    cfg = EnvConfig.from_settings({})
    params = core.make_params(cfg)
    state = core.initial_state(np.random.default_rng(0), params, 5)
    state, _ = core.step(state, np.full((5, 10, 2), 0.5, np.float32), params)
    fresh = core.initial_state(np.random.default_rng(9), params, 2)
    merged = core.merge(state, fresh, np.array([1, 3]))
    np.testing.assert_array_equal(merged.steps, [1, 0, 1, 0, 1])
    np.testing.assert_array_equal(merged.robots.pos[[1, 3]], fresh.robots.pos)
    np.testing.assert_array_equal(merged.robots.pos[[0, 2, 4]], state.robots.pos[[0, 2, 4]])
    assert (merged.terms[:, [1, 3]] == 0).all() and (merged.terms[:, [0, 2, 4]] == state.terms[:, [0, 2, 4]]).all()
    assert (state.steps == 1).all()  # the input is untouched
