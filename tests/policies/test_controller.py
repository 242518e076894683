"""The paper's controller: eqs. (1), (3), (5), phases, and a full mission, with step caps."""

import math

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.policies.controller import (
    ControllerConfig,
    chase_rate,
    consensus_speeds,
    controller_variant,
)
from undulating_marl.policies.policies import ScriptedPolicy


@pytest.mark.parametrize("psi", [0.0, 1.0, -2.5])
def test_eq1_turns_toward_target_on_either_side(psi):
    pos = np.zeros((1, 2, 2))
    heading = np.full((1, 2), psi)
    left = [math.cos(psi + 0.5), math.sin(psi + 0.5)]
    right = [math.cos(psi - 0.5), math.sin(psi - 0.5)]
    w = chase_rate(pos, heading, np.array([[left, right]]) * 10.0, sigma=0.8)
    assert w[0, 0] == pytest.approx(0.8 * math.sin(0.5))
    assert w[0, 1] == pytest.approx(-0.8 * math.sin(0.5))
    side = chase_rate(pos[:, :1], heading[:, :1],
                      np.array([[[math.cos(psi + math.pi / 2), math.sin(psi + math.pi / 2)]]]), 0.8)
    assert side[0, 0] == pytest.approx(0.8)  # as fast as sigma at 90 degrees
    assert chase_rate(pos[:, :1], heading[:, :1], pos[:, :1], 0.8)[0, 0] == 0.0


def test_eq5_farthest_gets_vmax_leader_slows_and_no_overshoot():
    d = np.array([[0.0, 30.0, 15.0, 0.5, 0.0]])
    v = consensus_speeds(d, v_max=1.0, d0=10.0, dt=1.2)
    assert v[0, 1] == pytest.approx(1.0)
    assert v[0, 2] == pytest.approx(0.5)
    assert v[0, 0] == pytest.approx(1.0 / (1.0 + 30.0 / 10.0))
    assert v[0, 3] * 1.2 <= 0.5 + 1e-12  # capped at d / dt
    assert v[0, 4] == 0.0
    assert np.all(np.isfinite(consensus_speeds(np.zeros((1, 4)), 1.0, 10.0, 1.2)))


def _run(variant, seed, steps=800, **settings):
    env = um.parallel_env(max_cycles=steps, **settings)
    pol = ScriptedPolicy(env, variant)
    obs, _ = env.reset(seed=seed)
    thetas, P = [], []
    for _ in range(steps):  # capped
        obs, rew, term, trunc, info = env.step(pol(obs))
        if info:
            thetas.append(np.mean([i["reward_terms"]["tilt"] for i in info.values()]))
            P.append(next(iter(info.values()))["P"])
        if not env.agents:
            break
    return env, np.array(thetas), np.array(P)


def test_flat_ground_reaches_formation_within_bound_and_stays():
    env, _, P = _run("paper", seed=0, terrain="flat", kind="mission",
                     waypoints=[[80.0, 0.0], [80.0, 80.0]])
    steps_to = int(env.world.task.steps_to_formation[0])
    assert 0 < steps_to < 200
    # the mission ends at the last waypoint (all agents terminated, phase DONE)
    assert env.world.task.phase[0] == 2 and env.agents == []
    assert int(env.world.task.waypoints_passed[0]) == 2


def test_tilt_stabilisation_lowers_mean_theta_on_hills():
    on, off = [], []
    for seed in range(3):
        on.append(_run("paper", seed)[1].mean())
        off.append(_run("paper_no_tilt", seed)[1].mean())
    assert np.mean(on) < np.mean(off)


def test_two_runs_with_one_seed_are_identical():
    a = _run("lookahead", seed=5, steps=150)
    b = _run("lookahead", seed=5, steps=150)
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[0].world.robots.pos, b[0].world.robots.pos)


def test_variants_and_config_validation():
    assert controller_variant("paper").tilt and not controller_variant("paper_no_tilt").tilt
    assert controller_variant("lookahead").lookahead > 1
    with pytest.raises(ValueError, match="unknown controller variant"):
        controller_variant("best")
    with pytest.raises(ValueError, match="sigma"):
        ControllerConfig(sigma=-1.0)
    with pytest.raises(ValueError, match="tilt_candidates"):
        ControllerConfig(tilt_candidates=1)


def test_scripted_policy_returns_actions_in_space_for_discrete_env():
    env = um.parallel_env(action_type="discrete")
    obs, _ = env.reset(seed=0)
    acts = ScriptedPolicy(env, "paper")(obs)
    assert set(acts) == set(env.agents)
    assert all(env.action_space(a).contains(x) for a, x in acts.items())


def test_leader_holds_still_while_the_mission_gathers():
    env, _, _ = _run("paper", seed=1, steps=1, kind="mission")
    start = env.world.robots.pos[0, 0].copy()
    pol = ScriptedPolicy(env, "paper")
    obs = {a: None for a in env.agents}
    for _ in range(40):
        if env.world.task.phase[0] != 0 or not env.agents:
            break
        obs, *_ = env.step(pol(obs))
        np.testing.assert_allclose(env.world.robots.pos[0, 0], start)


def test_clearance_makes_a_blocked_robot_wait_and_others_detour():
    from undulating_marl.core.robot import init_state
    from undulating_marl.core.task import init_task
    from undulating_marl.policies.controller import control

    env = um.parallel_env(terrain="flat", n_robots=3, formation=[[0, 0], [10, 0], [-10, 0]])
    w = env.world
    # robot 1 heads +x to its slot 10 m ahead; robot 2 stands 1.5 m in front of it
    robots = init_state(np.array([[[-20.0, 0.0], [0.0, 0.0], [1.5, 0.0]]]), np.zeros((1, 3)), w.terrain, w.sim)
    task = init_task(robots.pos, robots.psi, w.formation, w.task_cfg)
    task = task.__class__(**{**task.__dict__, "targets": np.array([[[-20.0, 0.0], [10.0, 0.0], [1.5, 0.0]]],
                                                                    dtype=np.float32),
                             "distances": np.array([[0.0, 10.0, 0.0]], dtype=np.float32)})
    args = (robots, task, w.terrain, w.robot_cfg, w.sim, w.task_cfg)
    v_paper, _ = control(*args, controller_variant("paper"))
    v_safe, _ = control(*args, controller_variant("safe_lookahead"))
    assert v_paper[0, 1] > 0.5 and v_safe[0, 1] == 0.0
    assert controller_variant("safe_lookahead").clearance == 2.5
    with pytest.raises(ValueError, match="clearance"):
        ControllerConfig(clearance=-1.0)
