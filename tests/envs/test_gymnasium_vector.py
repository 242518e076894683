"""gymnasium.make_vec gives the batched CentralisedFormationVectorEnv; PettingZoo's own
registry makes the env."""

import gymnasium
import numpy as np
import pytest

import undulating_marl  # noqa: F401  (registers the ids)
from undulating_marl.envs.gymnasium_env import ENV_ID, PETTINGZOO_ID
from undulating_marl.envs.gymnasium_vector import CentralisedFormationVectorEnv


def test_make_vec_is_the_batched_env_and_matches_the_single_env():
    vec = gymnasium.make_vec(ENV_ID, num_envs=1, max_cycles=30)
    assert isinstance(vec, CentralisedFormationVectorEnv) and vec.world.batch == 1
    one = gymnasium.make(ENV_ID, max_cycles=30)
    o_v, i_v = vec.reset(seed=7)
    o_1, i_1 = one.reset(seed=7)
    np.testing.assert_array_equal(o_v[0], o_1)
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-1, 1, vec.single_action_space.shape).astype(np.float32)
        o_v, r_v, te_v, tr_v, i_v = vec.step(a[None])
        o_1, r_1, te_1, tr_1, i_1 = one.step(a)
        assert r_v[0] == pytest.approx(r_1, rel=1e-6, abs=1e-7) and te_v[0] == te_1 and tr_v[0] == tr_1
        if not (te_1 or tr_1):
            np.testing.assert_array_equal(o_v[0], o_1)
    assert tr_v[0] and "final_obs" in i_v and i_v["_final_obs"][0]
    np.testing.assert_array_equal(i_v["final_obs"][0], o_1)  # the episode's last observation
    assert i_v["final_info"]["P"][0] == pytest.approx(i_1["P"])


def test_same_step_autoreset_and_batched_shapes():
    vec = gymnasium.make_vec(ENV_ID, num_envs=16, max_cycles=10, controlled="all")
    assert vec.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    obs, infos = vec.reset(seed=0)
    assert obs.shape == (16, 10 * vec.config.obs_size) and vec.action_space.shape == (16, 20)
    assert set(infos["reward_terms"]) and infos["P"].shape == (16,)
    for _ in range(10):
        obs, rew, term, trunc, infos = vec.step(vec.action_space.sample())
    assert (term | trunc).all() and (vec.world.steps == 0).all()  # all ended at step 10 and were reset
    assert obs.shape == (16, 10 * vec.config.obs_size) and rew.dtype == np.float64
    disc = CentralisedFormationVectorEnv(4, action_type="discrete")
    disc.reset(seed=1)
    disc.step(disc.action_space.sample())
    with pytest.raises(ValueError, match=r"env 2 robot_3 is not finite"):
        a = np.zeros((16, 20), np.float32)
        a[2, 6] = np.nan
        vec.step(a)
    with pytest.raises(ValueError, match=r"shape \(16, 20\)"):
        vec.step(np.zeros((16, 18)))


def test_pettingzoos_registry_makes_the_env():
    pettingzoo = pytest.importorskip("pettingzoo")
    if not hasattr(pettingzoo, "parallel_registry"):
        pytest.skip("this PettingZoo has no registry")
    env = pettingzoo.make("parallel", PETTINGZOO_ID, max_cycles=20)
    assert env.metadata["name"] == "formation_v3"
    obs, _ = env.reset(seed=0)
    assert len(obs) == 9
    from pettingzoo.test import api_test

    api_test(pettingzoo.make("aec", PETTINGZOO_ID, max_cycles=20), num_cycles=25)


def test_same_step_autoreset_infos_describe_the_new_episode_like_gymnasiums_own_vector_env():
    """At a SAME_STEP autoreset the obs is the new episode's; its infos must be too (the
    finished episode's sit in final_info), as in Gymnasium's SyncVectorEnv of the
    single env. ``P`` held the finished episode's value before."""
    kw = dict(max_cycles=6)
    ours = gymnasium.make_vec(ENV_ID, num_envs=2, **kw)
    sync = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make(ENV_ID, **kw)] * 2,
                                          autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP)
    ours.reset(seed=3)
    a = np.zeros(ours.action_space.shape, np.float32)
    for _ in range(6):
        _, _, te, tr, infos = ours.step(a)
    assert (te | tr).all()
    fresh = ours.world.measures()
    for key in ("P", "Q", "phase", "waypoint"):
        np.testing.assert_array_equal(infos[key], fresh[key])  # the new episode's, as its obs
    for k, v in infos["reward_terms"].items():
        assert v.shape == (2,), k
    assert not np.array_equal(infos["final_info"]["P"], infos["P"])
    # Gymnasium's own vector env of the single env reports the same layout
    sync.reset(seed=0)
    for _ in range(6):
        _, _, _, _, s_inf = sync.step(np.zeros(sync.action_space.shape, np.float32))
    assert {"final_obs", "final_info", "_final_obs", "_final_info"} <= set(s_inf) & set(infos)
    sync_fresh = [e.unwrapped._info()["P"] for e in sync.envs]
    np.testing.assert_allclose(s_inf["P"], sync_fresh)  # theirs: the new episode's too
