"""The task suite (``undulating_marl.envs.tasks``) and its limited-sensing option."""

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core import observations as obs_layout
from undulating_marl.envs.tasks import TASKS, card, make_task, task_settings
from undulating_marl.envs.vector import FormationVecEnv


def test_there_are_six_graded_tasks_each_with_a_card_and_an_env_on_every_split():
    assert len(TASKS) >= 6 and {"easy", "hard"} <= {t.level for t in TASKS.values()} <= {"easy", "medium", "hard"}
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
    with pytest.raises(ValueError, match=r"runs on split\(s\) \['train', 'test', 'real'\], not 'validation'"):
        task_settings("gather", "validation")


def test_one_namespace_the_paper_tasks_are_tasks_and_the_scenarios_their_aliases():
    import warnings

    from undulating_marl.envs import scenarios
    from undulating_marl.envs.tasks import ALL_TASKS, DEFAULT_TASK, PAPER_TASKS, task_fields

    assert set(ALL_TASKS) == set(TASKS) | set(PAPER_TASKS) and not set(TASKS) & set(PAPER_TASKS)
    assert DEFAULT_TASK == "paper_gather"
    # the bare env is the default task
    bare = um.parallel_env().config
    assert bare == um.EnvConfig.from_settings(task_settings(DEFAULT_TASK))
    for old, new in scenarios.SCENARIO_ALIASES.items():
        with pytest.warns(FutureWarning, match=f"it is the task '{new}'"):
            assert scenarios.scenario_settings(old, max_cycles=7) == task_settings(new, max_cycles=7)
        assert "| terrain | the paper's default hills" in card(new)
        assert task_settings(new, "paper") == task_settings(new) == task_settings(PAPER_TASKS[new].id)
        with pytest.raises(ValueError, match=r"runs on split\(s\) \['paper'\], not 'test'"):
            task_settings(new, "test")
        with pytest.raises(ValueError, match="no fields to list"):
            task_fields(new, "test")
    with pytest.raises(ValueError, match="the former scenario 'mission' is the task 'paper_mission'"):
        task_settings("mission")
    assert make_task("paper_mission").config.task.kind == "mission"
    # the kind is a setting of its own; task="mission" still works for a release, warned
    assert um.parallel_env(kind="mission").config.task.kind == "mission"
    with pytest.warns(FutureWarning, match="give kind='mission'"):
        assert um.parallel_env(task="mission").config.task.kind == "mission"
    with pytest.raises(ValueError, match=r"task='gather_steep' is not a task kind.*task_settings\(name, split\)"):
        um.parallel_env(task="gather_steep")
    with pytest.raises(ValueError, match="both name the task kind"):
        um.EnvConfig.from_settings({"task": "mission", "kind": "gathering"})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in ALL_TASKS:
            make_task(name)  # no task of the package uses a deprecated form
    # overrides: the kind as task= is the kind (warned); a terrain cannot stand in for a split
    with pytest.warns(FutureWarning, match="give kind='mission'") as caught:
        assert task_settings("paper_gather", task="mission")["kind"] == "mission"
    assert caught[0].filename == __file__  # the warning names the user's line
    with pytest.raises(ValueError, match="both name the task kind"):
        task_settings("paper_gather", task="mission", kind="gathering")
    with pytest.raises(ValueError, match="terrain='test' contradicts split 'train'"):
        task_settings("gather_steep", "train", terrain="test")
    with pytest.raises(ValueError, match="terrain='hills' replaces the test split.*split 'real'"):
        task_settings("gather_steep", "test", terrain="hills")
    assert task_settings("gather_steep", "real", terrain="hills")["terrain"] == "hills"


def test_deprecation_warnings_name_the_users_line_through_other_libraries():
    import gymnasium

    with pytest.warns(FutureWarning, match="give kind='mission'") as caught:
        gymnasium.make(um.ENV_ID, task="mission")
    assert caught[0].filename == __file__
    torchrl_native = pytest.importorskip("undulating_marl.integrations.torchrl_native")
    with pytest.warns(FutureWarning, match="give kind='mission'") as caught:
        torchrl_native.FormationTorchRLEnv(2, task="mission")
    assert caught[0].filename == __file__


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


def test_self_allocation_hides_the_own_slot_and_lists_every_slot_nearest_first():
    venv = FormationVecEnv(4, self_allocation=True, max_cycles=30)
    obs, _ = venv.reset(seed=11)
    cfg = venv.config
    assert cfg.observed_slots == 9 and cfg.obs_size == obs_layout.size(4, 0, 9) == obs.shape[-1]
    lay = obs_layout.layout(4, 0, 9)
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, *_ = venv.step(rng.uniform(-1, 1, (4, 10, 2)).astype(np.float32))
    w = venv.world
    assert np.all(obs[:, 1:, lay["goal_distance"][0]] == 0.0)  # no follower is told its slot
    block = obs[..., lay["slots"][0]].reshape(4, 10, 9, 2).astype(np.float64)
    fwd, right = np.arctanh(block[..., 0]) * cfg.obs_scale, np.arctanh(block[..., 1]) * cfg.obs_scale
    c, sn = np.cos(w.robots.psi)[..., None], np.sin(w.robots.psi)[..., None]
    x = w.robots.pos[..., 0:1] + fwd * c + right * sn  # back to the world frame
    y = w.robots.pos[..., 1:2] + fwd * sn - right * c
    slots = w.task.targets[:, 1:]
    for b in range(4):
        for i in range(10):
            got = sorted(zip(np.round(x[b, i], 2), np.round(y[b, i], 2), strict=True))
            want = sorted(zip(np.round(slots[b, :, 0], 2), np.round(slots[b, :, 1], 2), strict=True))
            np.testing.assert_allclose(got, want, atol=0.05)
    dist = np.hypot(fwd, right)
    assert np.all(np.diff(dist, axis=-1) >= -1e-3)  # nearest first
    # the default env keeps its layout: no slots block
    assert FormationVecEnv(2).config.obs_size == obs_layout.size(4, 0)


def test_self_allocation_shares_the_formation_and_progress_terms():
    venv = FormationVecEnv(3, self_allocation=True, max_cycles=40)
    venv.reset(seed=2)
    rng = np.random.default_rng(1)
    for _ in range(5):
        venv.step(rng.uniform(-1, 1, (3, 10, 2)).astype(np.float32))
        terms = venv.world.last_terms
        team = venv.world.task.distances[:, 1:].mean(axis=1)
        # the team's mean (accumulated in float64 by the task update, so to float32 rounding)
        np.testing.assert_allclose(terms["formation"], np.repeat(team[:, None], 10, axis=1).astype(np.float32),
                                   rtol=1e-6)
        assert np.all(terms["progress"][:, 1:] == terms["progress"][:, 1:2])
    plain = FormationVecEnv(3, max_cycles=40)
    plain.reset(seed=2)
    plain.step(np.zeros((3, 10, 2), np.float32))
    assert not np.all(plain.world.last_terms["formation"][:, 1:] == plain.world.last_terms["formation"][:, 1:2])
    with pytest.raises(ValueError, match="self_allocation must be True or False"):
        um.parallel_env(self_allocation="yes")


def test_the_privileged_scripted_policy_solves_gather_alloc_on_held_out_seeds():
    from undulating_marl.core.task import DONE
    from undulating_marl.tools.measures import make_policy

    env = make_task("gather_alloc", "test")
    solved = 0
    for seed in (900000, 900001, 900002):  # the held-out set: never tuned on
        obs, _ = env.reset(seed=seed)
        policy = make_policy("paper_no_tilt", env)
        while env.agents:
            obs, _, _, _, infos = env.step(policy.act(env.agents, obs))
        solved += bool(env.unwrapped.world.task.phase[0] == DONE)
    assert solved == 3


def test_levels_follow_the_measured_success_of_the_learned_baselines():
    """The labels are read off the committed table's runs (benchmarks/results/
    baselines_runs.json): a new table that moves a task across a threshold fails here
    until the task is relabelled."""
    import json
    import os

    from undulating_marl.envs.tasks import LEVELS, level_for

    path = os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks", "results", "baselines_runs.json")
    with open(path) as f:
        runs = json.load(f)["runs"]
    assert set(runs) == set(TASKS)
    for name, algos in runs.items():
        best = max(float(np.mean([r["success_rate"] for r in by_split["test"]])) for by_split in algos.values())
        assert TASKS[name].level == level_for(best), (name, best)
    assert [lv for lv, _ in LEVELS] == ["easy", "medium", "hard"] and level_for(0.0) == "hard"
    assert level_for(0.9) == "easy" and level_for(0.5) == "medium" and level_for(0.099) == "hard"


def test_every_suite_task_has_score_references_on_its_held_out_splits():
    from undulating_marl.envs.tasks import SCORE_MEASURES, score_refs, task_score

    refs = score_refs()
    assert set(refs) == {t.id for t in TASKS.values()}  # the current versions, every one
    for name, t in TASKS.items():
        key, higher = SCORE_MEASURES[t.settings["kind"]]
        for split in ("test", "real"):
            r = refs[t.id][split]
            assert r["measure"] == key and r["fields"] == (40 if split == "test" else 56)
            assert (r["scripted"] > r["random"]) if higher else (r["scripted"] < r["random"]), (name, split, r)
            best = (max if higher else min)(r["scripted_all"].values())
            assert r["scripted"] == best == r["scripted_all"][r["scripted_policy"]]
            assert task_score(t.id, split, r["random"]) == 0.0 and task_score(name, split, r["scripted"]) == 1.0
        assert task_score(name, "train", 1.0) is None and task_score(name, "test", None) is None


def test_the_score_references_are_what_the_script_measures():
    """Recompute one task's references (batched, seconds) and compare with the file."""
    import os
    import sys

    from undulating_marl.envs.tasks import score_refs

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks"))
    try:
        import score_refs as script
    finally:
        sys.path.pop(0)
    got = script.refs_of("gather", "test", log=lambda *a: None)
    want = score_refs()["gather-v2"]["test"]
    assert got["random"] == want["random"] and got["scripted_all"] == want["scripted_all"]
