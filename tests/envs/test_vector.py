"""The batched env: same dynamics as the PettingZoo env, autoreset with final
observations, per-robot flags, determinism, bad input."""

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.envs.vector import FormationVecEnv


def test_env_zero_of_the_batch_matches_the_parallel_env():
    vec = FormationVecEnv(8, max_cycles=40, controlled="all")
    env = um.parallel_env(max_cycles=40, controlled="all")
    vobs, _ = vec.reset(seed=5)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(30):
        acts = rng.uniform(-1, 1, (8, 10, 2)).astype(np.float32)
        vobs, vrew, *_ = vec.step(acts)
        obs, rew, *_ = env.step({a: acts[0, i] for i, a in enumerate(env.agents)})
        np.testing.assert_array_equal(vobs[0], np.stack([obs[a] for a in env.possible_agents]))
        np.testing.assert_allclose(vrew[0], [rew[a] for a in env.possible_agents], rtol=0, atol=0)


def test_autoreset_keeps_the_final_observation_and_flags_truncation():
    vec = FormationVecEnv(3, max_cycles=5)
    obs, _ = vec.reset(seed=0)
    zeros = np.zeros((3, 10, 2), np.float32)
    for _ in range(4):
        obs, rew, term, trunc, info = vec.step(zeros)
        assert not info["_final"].any() and not trunc.any()
    last = obs
    obs, rew, term, trunc, info = vec.step(zeros)
    assert info["_final"].all() and trunc.all() and not term.any()
    assert not info["episode_terminated"].any()
    np.testing.assert_array_equal(info["final_observation"], last)  # zero actions: robots stood still
    assert (info["episode_length"] == 5).all()
    assert not np.array_equal(obs, info["final_observation"])  # new episode, new start poses
    assert (vec.world.steps == 0).all() and vec.alive.all()


def test_toppled_robot_absorbs_until_its_env_ends():
    vec = FormationVecEnv(2, max_cycles=200, terrain="procedural",
                          terrain_params={"seed": 3, "steepness": 40.0}, topple="terminate")
    vec.reset(seed=0)
    acts = np.zeros((2, 10, 2), np.float32)
    acts[..., 0] = 1.0  # drive straight: some robots head down the steep slope and topple
    seen = False
    for _ in range(60):
        prev = vec.alive.copy()
        obs, rew, term, trunc, info = vec.step(acts)
        dead = ~prev
        if dead.any() and not info["_final"].any():
            seen = True
            assert (rew[dead] == 0).all()  # absorbing: no reward after its end
            assert not term[dead].any()  # its end is flagged once
    assert seen


def test_batched_rollouts_are_reproducible_and_bad_actions_refused():
    runs = []
    for _ in range(2):
        vec = FormationVecEnv(4, max_cycles=20)
        vec.reset(seed=9)
        rng = np.random.default_rng(1)
        out = [vec.step(rng.uniform(-1, 1, (4, 10, 2)))[0].tobytes() for _ in range(50)]
        runs.append(out)
    assert runs[0] == runs[1]
    vec = FormationVecEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 10, 2)))
    vec.reset(seed=0)
    bad = np.zeros((2, 10, 2))
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="env 1 robot_3"):
        vec.step(bad)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((2, 9, 2)))
    with pytest.raises(ValueError, match="terrain_randomize"):
        FormationVecEnv(2, terrain="procedural", terrain_randomize=True)
    d = FormationVecEnv(2, action_type="discrete")
    d.reset(seed=0)
    with pytest.raises(ValueError, match=r"env 0 robot_0 must be in \[0, 9\)"):
        d.step(np.full((2, 10), 9))
    d.step(np.full((2, 10), 4))


def test_discrete_nan_and_fractions_are_named_not_cast():
    vec = FormationVecEnv(2, max_cycles=10, action_type="discrete")
    vec.reset(seed=0)
    acts = np.zeros((2, 10))
    acts[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"env 1 robot_4 must be an integer in \[0, 9\), got nan"):
        vec.step(acts)
    acts[1, 4] = 2.5
    with pytest.raises(ValueError, match="whole number"):
        vec.step(acts)
    with pytest.raises(ValueError, match=r"shape \(2, 10\)"):
        vec.step(np.zeros((2, 9), np.int64))
