"""The natively batched TorchRL env (``integrations.torchrl_native``): specs, partial
resets by mask, per-robot masks and flags, a collector, and the same numbers as the
batched core."""

import numpy as np
import pytest

pytest.importorskip("torchrl")
import torch  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from undulating_marl.envs.vector import FormationVecEnv  # noqa: E402
from undulating_marl.integrations.torchrl_native import FormationTorchRLEnv  # noqa: E402

STEEP = {"terrain": "procedural", "terrain_params": {"seed": 3, "steepness": 40.0}}


@pytest.mark.parametrize("settings", [{}, {"controlled": "all", "task": "mission"},
                                      {"action_type": "discrete"}, {"terrain": "train",
                                                                    "terrain_params": {"size": 4}}])
def test_specs_pass_torchrls_own_check(settings):
    env = FormationTorchRLEnv(num_envs=6, seed=0, max_cycles=15, **settings)
    check_env_specs(env)
    td = env.reset()
    m = 10 if settings.get("controlled") == "all" else 9
    assert td["robots", "observation"].shape == (6, m, env.config.obs_size)
    assert td["state"].shape == (6, env.config.state_size)
    assert set(td["robots", "info"].keys()) == set(env.world.last_terms)


def test_the_same_numbers_as_the_batched_core():
    env = FormationTorchRLEnv(num_envs=5, seed=3, max_cycles=40)
    vec = FormationVecEnv(5, max_cycles=40)
    td = env.reset()
    obs, _ = vec.reset(seed=3)
    np.testing.assert_array_equal(td["robots", "observation"].numpy(), obs[:, 1:])
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-1, 1, (5, 10, 2)).astype(np.float32)
        td["robots", "action"] = torch.from_numpy(a[:, 1:].copy())
        out = env.step(td)["next"]
        obs, rew, *_ = vec.step(a)
        np.testing.assert_array_equal(out["robots", "observation"].numpy(), obs[:, 1:])
        np.testing.assert_array_equal(out["robots", "reward"].numpy()[..., 0], rew[:, 1:])
        td = out


def test_partial_reset_resets_only_the_masked_environments():
    env = FormationTorchRLEnv(num_envs=4, seed=1, max_cycles=100)
    td = env.reset()
    td["robots", "action"] = torch.full((4, 9, 2), 0.5)
    for _ in range(5):
        td = env.step(td)["next"].clone()
        td["robots", "action"] = torch.full((4, 9, 2), 0.5)
    before = env.world.robots.pos.copy()
    steps = env.world.steps.copy()
    reset = torch.tensor([[True], [False], [False], [True]])
    env.reset(td.clone().set("_reset", reset))
    after = env.world.robots.pos
    np.testing.assert_array_equal(after[[1, 2]], before[[1, 2]])
    assert (after[[0, 3]] != before[[0, 3]]).any()
    np.testing.assert_array_equal(env.world.steps, [0, steps[1], steps[2], 0])


def test_toppled_robots_are_masked_and_done_while_the_team_drives_on():
    env = FormationTorchRLEnv(num_envs=8, seed=0, max_cycles=80, start_margin=0.05, **STEEP)
    td = env.reset()
    masks, team_done = [], []
    rng = np.random.default_rng(0)
    for _ in range(80):
        td["robots", "action"] = torch.from_numpy(rng.uniform(-1, 1, (8, 9, 2)).astype(np.float32))
        out = env.step(td)["next"]
        masks.append(out["robots", "mask"].numpy().copy())
        team_done.append(out["done"].numpy()[:, 0].copy())
        # a masked robot is done, earns 0 from then on
        m = out["robots", "mask"].numpy()
        assert (out["robots", "done"].numpy()[..., 0] == ~m).all()
        td = out
    masks, team_done = np.array(masks), np.array(team_done)
    some_out_early = (~masks).any(axis=2) & ~team_done  # a robot finished, its team still driving
    assert some_out_early.any()


def test_a_collector_runs_and_resets_finished_environments():
    env = FormationTorchRLEnv(num_envs=16, seed=0, max_cycles=10)
    frames = 0
    for batch in Collector(env, policy=None, frames_per_batch=16 * 12, total_frames=16 * 24):
        frames += batch.numel()
        assert batch["next", "done"].any()  # every environment ended at step 10 and was reset
        assert torch.isfinite(batch["robots", "observation"]).all()
    assert frames == 16 * 24


def test_bad_actions_are_named():
    env = FormationTorchRLEnv(num_envs=2, seed=0)
    td = env.reset()
    a = torch.zeros(2, 9, 2)
    a[1, 4, 0] = float("nan")
    td["robots", "action"] = a
    with pytest.raises(ValueError, match=r"env 1 agent 4 \(robot_5\) is not finite"):
        env.step(td)
    with pytest.raises(ValueError, match="num_envs"):
        FormationTorchRLEnv(num_envs=0)


def test_leader_and_followers_groups_carry_the_one_groups_numbers():
    lead = {"controlled": "all", "task": "mission", "max_cycles": 25}
    two = FormationTorchRLEnv(num_envs=3, seed=4, group_map="leader_followers", **lead)
    one = FormationTorchRLEnv(num_envs=3, seed=4, **lead)
    check_env_specs(FormationTorchRLEnv(num_envs=3, seed=4, group_map="leader_followers", **lead))
    assert two.groups.keys() == {"leader", "followers"} and two.group is None
    a, b = two.reset(), one.reset()
    rng = np.random.default_rng(1)
    for _ in range(20):
        act = torch.from_numpy(rng.uniform(-1, 1, (3, 10, 2)).astype(np.float32))
        a["leader", "action"], a["followers", "action"] = act[:, :1], act[:, 1:]
        b["robots", "action"] = act
        a, b = two.step(a)["next"], one.step(b)["next"]
        for key in (("observation",), ("reward",), ("mask",), ("done",), ("info", "formation")):
            joined = torch.cat([a[("leader",) + key], a[("followers",) + key]], dim=1)
            assert torch.equal(joined, b[("robots",) + key]), key
        assert torch.equal(a["done"], b["done"]) and torch.equal(a["state"], b["state"])


def test_bad_group_maps_are_refused_by_name():
    with pytest.raises(ValueError, match="group_map must be one of"):
        FormationTorchRLEnv(num_envs=2, group_map="pairs")
    with pytest.raises(ValueError, match="controlled='all'"):
        FormationTorchRLEnv(num_envs=2, group_map="leader_followers")  # the leader is scripted by default
    env = FormationTorchRLEnv(num_envs=2, seed=0, controlled="all", group_map="leader_followers")
    td = env.reset()
    td["leader", "action"] = torch.zeros(2, 1, 2)
    td["followers", "action"] = torch.full((2, 9, 2), float("nan"))
    with pytest.raises(ValueError, match="followers agent 0 \\(robot_1\\)"):
        env.step(td)
