"""The natively batched TorchRL env (``integrations.torchrl_native``): specs, partial
resets by mask (root or group), per-robot masks and flags, a collector, the same numbers as
the batched core, and errors that name a bad ``_reset``, action, group name, num_envs or seed."""

import re

import numpy as np
import pytest

pytest.importorskip("torchrl")
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from undulating_marl.envs.vector import FormationVecEnv  # noqa: E402
from undulating_marl.integrations.torchrl_native import FormationTorchRLEnv  # noqa: E402

STEEP = {"terrain": "procedural", "terrain_params": {"seed": 3, "steepness": 40.0}}


@pytest.mark.parametrize("settings", [{}, {"controlled": "all", "kind": "mission"},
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
    lead = {"controlled": "all", "kind": "mission", "max_cycles": 25}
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


def _driven(env, steps=3):
    """``env`` reset and driven ``steps`` steps; returns the last output (a fresh tensordict)."""
    td = env.reset()
    for _ in range(steps):
        for g, cols in env.groups.items():
            td[g, "action"] = torch.full((env.batch_size[0], len(cols), 2), 0.5)
        td = env.step(td)["next"].clone()
    return td


def test_a_groups_reset_resets_only_the_environments_it_marks():
    env = FormationTorchRLEnv(num_envs=3, seed=2, max_cycles=100)
    td = _driven(env)
    before, obs = env.world.robots.pos.copy(), td["robots", "observation"].clone()
    reset = torch.zeros(3, 9, 1, dtype=torch.bool)
    reset[0, 4] = True  # one agent of env 0 marks env 0 (TorchRL reduces over the agents)
    out = env.reset(td.clone().set(("robots", "_reset"), reset))
    np.testing.assert_array_equal(env.world.steps, [0, 3, 3])
    np.testing.assert_array_equal(env.world.robots.pos[1:], before[1:])
    assert torch.equal(out["robots", "observation"][1:], obs[1:])
    # (B, m) is taken too
    env.reset(td.clone().set(("robots", "_reset"), torch.tensor([[False] * 9, [True] * 9, [False] * 9])))
    np.testing.assert_array_equal(env.world.steps, [0, 0, 3])
    # the root entry prevails, as in TorchRL's reset: a collector marks a toppled robot's
    # group entry while its team (the root) drives on
    td = _driven(env)
    root = torch.zeros(3, 1, dtype=torch.bool)
    env.reset(td.clone().set("_reset", root).set(("robots", "_reset"), torch.ones(3, 9, 1, dtype=torch.bool)))
    np.testing.assert_array_equal(env.world.steps, [3, 3, 3])  # none reset
    # with two groups, either marks its environments
    two = FormationTorchRLEnv(num_envs=3, seed=2, controlled="all", group_map="leader_followers", max_cycles=100)
    td = _driven(two)
    lead = torch.tensor([[[False]], [[True]], [[False]]])
    two.reset(td.clone().set(("leader", "_reset"), lead).set(("followers", "_reset"),
                                                              torch.zeros(3, 9, 1, dtype=torch.bool)))
    np.testing.assert_array_equal(two.world.steps, [3, 0, 3])


def test_bad_reset_masks_are_refused_by_name():
    env = FormationTorchRLEnv(num_envs=4, seed=0, max_cycles=100)
    td = _driven(env, 2)
    for key, value, match in [
        ("_reset", torch.ones(4, 9, 1, dtype=torch.bool), r"'_reset' must have shape \(4, 1\) or \(4,\), got \(4, 9, 1\)"),
        ("_reset", torch.ones(4, 2, dtype=torch.bool), r"'_reset' must have shape \(4, 1\)"),
        ("_reset", torch.full((4, 1), 0.5), "'_reset' must be boolean .* dtype torch.float32"),
        ("_reset", torch.full((4, 1), float("nan")), "'_reset' must be boolean"),
        ("_reset", torch.tensor([[0], [2], [0], [1]]), "'_reset' must be boolean .* the value 2"),
        (("robots", "_reset"), torch.ones(4, 9, 2, dtype=torch.bool),
         r"\('robots', '_reset'\) must have shape \(4, 9, 1\) or \(4, 9\), got \(4, 9, 2\)"),
        (("robots", "_reset"), torch.zeros(4, 9, 1), r"\('robots', '_reset'\) must be boolean"),
    ]:
        with pytest.raises(ValueError, match=match):
            env.reset(td.clone().set(key, value))
        np.testing.assert_array_equal(env.world.steps, [2] * 4)  # nothing was reset
    # integers exactly 0/1 are taken as booleans, by TorchRL's bookkeeping after the reset too
    # (it would refuse a (B,) integer mask in a torch.where)
    ints = env.reset(td.clone().set("_reset", torch.tensor([0, 1, 0, 0])))
    np.testing.assert_array_equal(env.world.steps, [2, 0, 2, 2])
    assert torch.equal(ints["robots", "observation"], env._out(env.world.observations(), None)["robots", "observation"])


def test_a_missing_action_is_named():
    env = FormationTorchRLEnv(num_envs=2, seed=0)
    with pytest.raises(ValueError, match=r"lacks \('robots', 'action'\)"):
        env.step(env.reset())
    two = FormationTorchRLEnv(num_envs=2, seed=0, controlled="all", group_map="leader_followers")
    td = two.reset()
    td["followers", "action"] = torch.zeros(2, 9, 2)
    with pytest.raises(ValueError, match=r"lacks \('leader', 'action'\)"):
        two.step(td)


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16, torch.float64, torch.int64])
def test_any_real_action_dtype_is_read_as_its_numbers(dtype):
    rng = np.random.default_rng(0)
    values = torch.from_numpy(rng.uniform(-1, 1, (3, 9, 2)).astype(np.float32))
    if not dtype.is_floating_point:
        values = values.round()
    values = values.to(dtype)  # the numbers the dtype holds
    ref, env = FormationTorchRLEnv(num_envs=3, seed=5), FormationTorchRLEnv(num_envs=3, seed=5)
    a, b = ref.reset(), env.reset()
    a["robots", "action"], b["robots", "action"] = values.float(), values
    assert torch.equal(ref.step(a)["next", "robots", "observation"], env.step(b)["next", "robots", "observation"])


def test_complex_and_bool_actions_are_refused_by_dtype():
    for settings, shape in [({}, (2, 9, 2)), ({"action_type": "discrete"}, (2, 9))]:
        env = FormationTorchRLEnv(num_envs=2, seed=0, **settings)
        td = env.reset()
        for dtype in (torch.complex64, torch.bool):
            td["robots", "action"] = torch.zeros(shape, dtype=dtype)
            with pytest.raises(ValueError, match=rf"\('robots', 'action'\) must hold real numbers.*{dtype}"):
                env.step(td)
    # discrete actions in bfloat16 are read as their whole numbers
    ref, env = FormationTorchRLEnv(num_envs=2, seed=1, action_type="discrete"), FormationTorchRLEnv(
        num_envs=2, seed=1, action_type="discrete")
    a, b = ref.reset(), env.reset()
    a["robots", "action"] = torch.arange(18).reshape(2, 9) % 9
    b["robots", "action"] = a["robots", "action"].to(torch.bfloat16)
    assert torch.equal(ref.step(a)["next", "robots", "observation"], env.step(b)["next", "robots", "observation"])


@pytest.mark.parametrize("name", ["", " ", "next", 5, None, "done", "reward", "_reset", "state", "info", "_private",
                                  "step_count", "is_init"])
def test_bad_group_names_are_refused_by_name(name):
    with pytest.raises(ValueError, match=f"group name.*{re.escape(repr(name))}"):
        FormationTorchRLEnv(num_envs=2, group=name)


def test_duplicate_group_names_are_refused():
    from undulating_marl.integrations.torchrl_native import _check_group_names

    _check_group_names(["leader", "followers"])
    with pytest.raises(ValueError, match="'agents' is given twice"):
        _check_group_names(["agents", "agents"])


def test_num_envs_and_seed_are_checked_up_front():
    from undulating_marl.integrations.torchrl_native import MAX_TOTAL_ROBOTS

    with pytest.raises(ValueError, match=r"num_envs \* n_robots = 1000000000 \* 10 exceeds"):
        FormationTorchRLEnv(num_envs=10**9)  # before: a 1 TB allocation
    with pytest.raises(ValueError, match="use at most num_envs=50000"):
        FormationTorchRLEnv(num_envs=MAX_TOTAL_ROBOTS // 200 + 1, n_robots=200, formation="line")
    for bad in (1.5, True, "4"):
        with pytest.raises(ValueError, match="num_envs must be an integer"):
            FormationTorchRLEnv(num_envs=bad)
    for bad in ("a", 1.5, True):
        with pytest.raises(ValueError, match="seed must be an integer"):
            FormationTorchRLEnv(num_envs=2, seed=bad)
    with pytest.raises(ValueError, match="seed must be >= 0"):
        FormationTorchRLEnv(num_envs=2, seed=-1)
    env = FormationTorchRLEnv(num_envs=2, seed=np.int64(3))
    with pytest.raises(ValueError, match="seed must be an integer"):
        env.set_seed("a")


def test_a_reset_mask_under_an_unknown_group_is_refused():
    """A typo'd group (``("robotz", "_reset")``) was ignored, and every environment reset."""
    env = FormationTorchRLEnv(num_envs=3, seed=2, max_cycles=100)
    td = _driven(env)
    steps = env.world.steps.copy()
    td["robotz"] = TensorDict({"_reset": torch.tensor([[True], [False], [False]])}, batch_size=(3,))
    with pytest.raises(ValueError, match="no group 'robotz'"):
        env.reset(td)
    np.testing.assert_array_equal(env.world.steps, steps)
