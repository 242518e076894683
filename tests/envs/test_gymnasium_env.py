"""The single-agent Gymnasium env: registration, both checkers, flags, bad input."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import undulating_marl as um
from undulating_marl.envs.gymnasium_env import ENV_ID, CentralisedFormationEnv


@pytest.mark.parametrize("settings", [{}, {"action_type": "discrete"}, {"controlled": "followers", "kind": "mission"}])
def test_registered_and_passes_gymnasium_and_sb3_checkers_without_warnings(settings):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make(ENV_ID, max_cycles=30, **settings)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=False)
        sb3_check_env(CentralisedFormationEnv(max_cycles=30, **settings), warn=True)
    env.close()


def test_episode_flags_reward_and_truncation():
    env = CentralisedFormationEnv(max_cycles=4, n_robots=4, formation="wedge", controlled="all")
    obs, info = env.reset(seed=0)
    assert obs.shape == (4 * env.config.obs_size,) and env.observation_space.contains(obs)
    assert set(info["reward_terms"]) == set(um.core.rewards.REWARD_TERMS)
    for _k in range(4):
        obs, rew, term, trunc, info = env.step(env.action_space.sample())
        assert isinstance(rew, float) and type(term) is bool and type(trunc) is bool
    assert trunc and not term
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())
    # flat ground, scripted actions through the same world: the task completes -> terminated
    env = CentralisedFormationEnv(terrain="flat", max_cycles=400)
    env.reset(seed=0)
    from undulating_marl.policies.policies import ScriptedPolicy

    pol = ScriptedPolicy(um.parallel_env(), "paper_no_tilt")
    for _ in range(400):
        a = pol.act_batch(env.world)[0][env.cols].reshape(-1)
        obs, rew, term, trunc, info = env.step(a)
        if term or trunc:
            break
    assert term and not trunc and info["phase"] == 2.0


def test_reset_seeding_and_bad_actions():
    a, b = CentralisedFormationEnv(controlled="all"), CentralisedFormationEnv(controlled="all")
    np.testing.assert_array_equal(a.reset(seed=3)[0], b.reset(seed=3)[0])
    assert not np.array_equal(a.reset()[0], a.reset(seed=3)[0])
    with pytest.raises(ValueError, match="shape"):
        a.step(np.zeros(3))
    bad = np.zeros(20, np.float32)
    bad[7] = np.nan
    with pytest.raises(ValueError, match="robot_3"):
        a.step(bad)
    with pytest.raises(ValueError, match="n_robtos"):
        gymnasium.make(ENV_ID, n_robtos=3)
