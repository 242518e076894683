"""The task suite (``undulating_marl.envs.tasks``) and its limited-sensing option."""

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core import observations as obs_layout
from undulating_marl.envs.tasks import TASKS, card, make_task, task_settings
from undulating_marl.envs.vector import FormationVecEnv


def test_there_are_six_graded_tasks_each_with_a_card_and_an_env_on_every_split():
    assert len(TASKS) >= 6 and {t.level for t in TASKS.values()} == {"easy", "medium", "hard"}
    for name in TASKS:
        text = card(name)
        for row in ("agents", "observation", "action", "reward", "success", "episode", "terrain"):
            assert f"| {row} |" in text, (name, row)
    env = make_task("gather_steep", "test", terrain_params={"difficulty": 1.0, "size": 5})
    obs, infos = env.reset(seed=0)
    assert obs["robot_1"].shape == (env.config.obs_size,) and env.config.heightmap_patch == 5
    assert task_settings("gather", "real")["terrain"] == "real"
    with pytest.raises(ValueError, match="unknown task"):
        task_settings("gather_fast")
    with pytest.raises(ValueError, match="split must be"):
        task_settings("gather", "validation")


def _neighbour_block(obs, k):
    f = obs_layout.FIXED
    return obs[..., f:f + 3 * k].reshape(obs.shape[:-1] + (k, 3))


def test_limited_sensing_hides_far_neighbours_and_drops_some_at_the_given_rate():
    k = 4
    full = FormationVecEnv(32, controlled="all", max_cycles=50)
    near = FormationVecEnv(32, controlled="all", max_cycles=50, sensing_range=12.0)
    lossy = FormationVecEnv(32, controlled="all", max_cycles=50, sensing_dropout=0.25)
    o_full, _ = full.reset(seed=4)
    o_near, _ = near.reset(seed=4)
    o_lossy, _ = lossy.reset(seed=4)
    np.testing.assert_array_equal(o_full[..., :obs_layout.FIXED], o_near[..., :obs_layout.FIXED])
    d2 = near.world.current.near[3][..., :k]
    far = d2 > 144.0
    assert far.any() and (~far).any()
    blk_full, blk_near = _neighbour_block(o_full, k), _neighbour_block(o_near, k)
    assert (blk_near[far] == 0).all()
    np.testing.assert_array_equal(blk_near[~far], blk_full[~far])
    # dropout: about a quarter of the entries lost, different ones each step, and the
    # same again from the same seed (a pure function of the state)
    lost = []
    acts = np.zeros((32, 10, 2), np.float32)
    for _ in range(20):
        o_lossy, *_ = lossy.step(acts)
        lost.append(_neighbour_block(o_lossy, k)[..., 2] == 0)
    rate = np.mean(lost)
    assert 0.2 < rate < 0.3, rate
    assert (lost[0] != lost[1]).any()
    again = FormationVecEnv(32, controlled="all", max_cycles=50, sensing_dropout=0.25)
    again.reset(seed=4)
    for _ in range(20):
        o_again, *_ = again.step(acts)
    np.testing.assert_array_equal(o_again, o_lossy)
    with pytest.raises(ValueError, match="sensing_dropout must be below 1"):
        um.parallel_env(sensing_dropout=1.0)
    with pytest.raises(ValueError, match="sensing_range"):
        um.parallel_env(sensing_range=-3.0)
