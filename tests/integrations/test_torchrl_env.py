"""TorchRL's PettingZooWrapper (parallel mode) runs our env: specs check, a collector,
and robots that topple mid-episode masked rather than breaking the batch."""

import warnings

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.integrations.torchrl_env import FlatInfos, make_torchrl_env

pytest.importorskip("torchrl")
from torchrl.collectors import Collector  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")


def test_check_env_specs_and_collect_a_few_hundred_frames():
    env = make_torchrl_env(max_cycles=60, controlled="all")
    check_env_specs(env)
    assert env.group_map == {"robots": [f"robot_{i}" for i in range(10)]}
    frames = 0
    for batch in Collector(env, policy=None, frames_per_batch=100, total_frames=400):
        frames += batch.numel()
        obs = batch["robots", "observation"]
        assert obs.shape[-2:] == (10, env.full_observation_spec["robots", "observation"].shape[-1])
        assert np.isfinite(obs.numpy()).all()
        assert ("robots", "info", "reward_terms_tilt") in batch.keys(True, True)
    assert frames == 400


def test_toppling_robots_are_masked():
    env = make_torchrl_env(max_cycles=80, terrain="procedural", terrain_params={"seed": 3, "steepness": 40.0},
                           topple="terminate")
    td = env.rollout(60, break_when_any_done=False)
    mask = td["next", "robots", "mask"]
    assert (~mask).any(), "some robots should have toppled on a field this steep"
    assert np.isfinite(td["next", "robots", "observation"].numpy()).all()


def test_flat_infos_keeps_every_key_from_reset_on():
    env = FlatInfos(um.parallel_env(max_cycles=5))
    _, info0 = env.reset(seed=0)
    _, _, _, _, info1 = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert set(info0["robot_1"]) == set(info1["robot_1"])
    assert all(isinstance(v, float) for v in info0["robot_1"].values())
    with pytest.raises(ValueError, match="ParallelEnv"):
        FlatInfos("not an env")
