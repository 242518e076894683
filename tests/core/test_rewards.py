"""The reward-term registry: one function and one weight per term, checked at import."""

import dataclasses

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core import rewards
from undulating_marl.core.rewards import (
    COMPILED_TERMS,
    REWARD_TERMS,
    TERM_FUNCTIONS,
    RewardWeights,
    reward_term,
)


def test_every_term_has_one_function_and_one_weight_in_order():
    builtin = tuple(TERM_FUNCTIONS)[:len(REWARD_TERMS)]
    assert builtin == REWARD_TERMS == tuple(f.name for f in dataclasses.fields(RewardWeights) if f.name != "extra")
    assert COMPILED_TERMS == REWARD_TERMS  # every built-in term has its compiled form
    assert all(hasattr(rewards.COMPILED_FORMS[k], "py_func") for k in REWARD_TERMS)
    env = um.parallel_env(max_cycles=3)
    _, infos = env.reset(seed=0)
    assert tuple(infos["robot_1"]["reward_terms"]) == REWARD_TERMS == env.reward_terms


def test_a_term_without_a_weight_is_refused_at_import(monkeypatch):
    monkeypatch.setattr(rewards, "TERM_FUNCTIONS", dict(TERM_FUNCTIONS))
    monkeypatch.setattr(rewards, "_BUILTIN_DONE", False)  # as while the module itself imports
    reward_term("spare")(lambda x: x.theta)
    monkeypatch.setattr(rewards, "REWARD_TERMS", tuple(rewards.TERM_FUNCTIONS))
    with pytest.raises(ImportError, match="one @reward_term function and one weight"):
        rewards._check_registry()
    with pytest.raises(ValueError, match="twice"):
        reward_term("tilt")(lambda x: x.theta)


@pytest.mark.parametrize("direction, climbs", [(1.0, True), (-1.0, False)])
def test_climb_is_the_height_gained(direction, climbs):
    slope = 0.2
    env = um.parallel_env(terrain="slope", terrain_params={"slope_x": slope}, controlled="all", max_cycles=5,
                          start_margin=0.1)
    env.reset(seed=0)
    w = env.world
    w.robots = w.robots.replace(psi=np.zeros_like(w.robots.psi) if direction > 0 else np.full_like(w.robots.psi,
                                                                                                  np.pi))
    z0 = w.robots.z.copy()
    _, rew, _, _, infos = env.step({a: np.array([1.0, 0.0], np.float32) for a in env.agents})
    gained = w.robots.z - z0
    for a in env.possible_agents:
        i = int(a.split("_")[1])
        got = infos[a]["reward_terms"]["climb"]
        if climbs:
            assert got == pytest.approx(float(gained[0, i]), rel=1e-5) and got > 0.1
        else:
            assert got == 0.0
    assert env.reward_weights["climb"] == 0.0  # reported, weighs nothing by default
    env = um.parallel_env(reward_weights={"climb": -1.0}, max_cycles=3)
    assert env.reward_weights["climb"] == -1.0


def _team_return(spin_leader: bool, seed: int) -> tuple[float, float, bool]:
    """gathering_all with the paper controller driving every robot; with ``spin_leader``
    the leader turns in place at full rate instead. Returns (team return, the progress
    part of it, success)."""
    from undulating_marl.envs.tasks import task_settings
    from undulating_marl.policies.policies import ScriptedPolicy

    env = um.parallel_env(**task_settings("paper_gather_lead"))
    obs, _ = env.reset(seed=seed)
    policy = ScriptedPolicy(env, "paper")
    total = progress = 0.0
    success = False
    while env.agents:
        acts = policy(obs)
        if spin_leader and "robot_0" in acts:
            acts["robot_0"] = np.array([0.0, 1.0], np.float32)
        obs, rew, term, _, infos = env.step(acts)
        total += sum(rew.values())
        progress += sum(i["reward_terms"]["progress"] for i in infos.values())
        success |= any(i["reward_terms"]["success"] > 0 for i in infos.values())
    return total, progress, success


@pytest.mark.parametrize("seed", [900000, 900001])  # held-out seeds (tools.seeds 'heldout'): nothing tuned on them
def test_a_spinning_leader_cannot_be_farmed(seed):
    spin, spin_progress, spin_success = _team_return(True, seed)
    paper, paper_progress, paper_success = _team_return(False, seed)
    assert paper_success and not spin_success
    assert spin < paper, (spin, paper)
    # progress telescopes: at most the team's distance to go at the start, whatever the leader does
    assert spin_progress < paper_progress + 1e-3


def test_progress_telescopes_to_the_distance_gained():
    env = um.parallel_env(max_cycles=60, controlled="all", kind="mission")
    obs, _ = env.reset(seed=3)
    from undulating_marl.core.guidance import progress_potential

    w = env.world
    start = progress_potential(w.robots, w.task, w.task_cfg).astype(np.float64)
    summed = np.zeros(env.config.n_robots)
    rng = np.random.default_rng(0)
    while env.agents:
        obs, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        for a, info in infos.items():
            summed[int(a.split("_")[1])] += info["reward_terms"]["progress"]
    end = progress_potential(w.robots, w.task, w.task_cfg).astype(np.float64)
    np.testing.assert_allclose(summed, (start - end)[0], atol=2e-3)


def _episodes_of_falls(seed: int) -> list[tuple[float, float, float]]:
    """Random actions for every robot of a mission on a 40-degree procedural field (the
    field where 0.10 paid a robot that fell at step 2 +1.03); for each robot that
    toppled: (its episode's progress, its return, its return before the step it fell)."""
    env = um.parallel_env(kind="mission", controlled="all", terrain="procedural",
                          terrain_params={"seed": 314159, "steepness": 40.0}, max_cycles=80)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    n = env.config.n_robots
    progress, ret, before = np.zeros(n), np.zeros(n), np.zeros(n)
    fell: dict[int, bool] = {}
    while env.agents:
        acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, rew, term, _, infos = env.step(acts)
        for a, r in rew.items():
            i = int(a.split("_")[1])
            if infos[a]["reward_terms"]["toppled"] > 0:
                fell[i] = True
                before[i] = ret[i]
            ret[i] += r
            progress[i] += infos[a]["reward_terms"]["progress"]
    return [(progress[i], ret[i], before[i]) for i in fell]


def test_no_robot_keeps_progress_credit_by_falling():
    """A robot that topples (and leaves) gives back the progress it was paid: its episode's
    progress is at most 0, and falling lowers its return below what it had before the
    step it fell, so that no toppling policy outscores the same policy stopped upright."""
    falls = [f for seed in range(4) for f in _episodes_of_falls(seed)]
    assert len(falls) >= 3, "the field should topple some robots, else this tests nothing"
    for progress, ret, before in falls:
        assert progress <= 1e-4, falls
        assert ret < before, falls


def _random_inputs(seed, b=60, n=6, dtype=np.float32):
    """TermInputs crossing every branch: robots toppling now or before, with topple_ends
    on and off, tasks completed on this step or earlier, collisions, climbs and descents."""
    from undulating_marl.core.rewards import TermInputs

    rng = np.random.default_rng(seed)
    f = lambda *shape: rng.uniform(-1, 1, shape).astype(dtype)  # noqa: E731
    phase_before = rng.integers(0, 3, b)
    return TermInputs(goals_before=f(b, n, 2), pos_before=f(b, n, 2), pos_after=f(b, n, 2), z_before=f(b, n) * 3,
                      z_after=f(b, n) * 3, slot_distance=np.abs(f(b, n)) * 20, potential_before=np.abs(f(b, n)) * 30,
                      potential_after=np.abs(f(b, n)) * 30, potential_start=np.abs(f(b, n)) * 30, theta=np.abs(f(b, n)),
                      margin=f(b, n), toppled_before=rng.random((b, n)) < 0.3, topple_ends=bool(seed % 2),
                      phase_before=phase_before, phase_after=np.maximum(phase_before, rng.integers(0, 3, b)),
                      done_phase=2, collision=rng.random((b, n)) < 0.2, effort=np.abs(f(b, n)))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("b", [5, 200])  # the serial and the parallel kernel
def test_each_compiled_form_is_its_numpy_definition(seed, b):
    """The step's term kernel, written from the registry's compiled forms, against each
    term's numpy function (the readable definition), term by term."""
    from undulating_marl.core import step as core_step
    from undulating_marl.core.rewards import compute_terms

    x = _random_inputs(seed + 10 * b, b=b)
    alive = np.random.default_rng(seed).random((b, 6)) < 0.8
    pose = type("P", (), {"theta": x.theta, "margin": x.margin})()
    fast = np.full((len(REWARD_TERMS), b, 6), np.nan, np.float32)
    assert core_step._compiled_terms(x, pose, alive, fast, REWARD_TERMS) == []
    slow = np.empty_like(fast)
    compute_terms(x, alive.astype(np.float32), slow, REWARD_TERMS)
    for k, name in enumerate(REWARD_TERMS):
        np.testing.assert_allclose(fast[k], slow[k], rtol=2e-6, atol=2e-6, err_msg=name)
    assert np.all(fast[:, ~alive] == 0)
    if x.topple_ends:  # the branch where a fall gives progress back is taken
        fell = (x.margin < 0) & ~x.toppled_before & alive
        assert fell.any() and np.all(fast[REWARD_TERMS.index("toppled")][fell] == 1)
