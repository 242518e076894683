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
    assert tuple(TERM_FUNCTIONS) == REWARD_TERMS == tuple(f.name for f in dataclasses.fields(RewardWeights))
    assert REWARD_TERMS[:len(COMPILED_TERMS)] == COMPILED_TERMS
    env = um.parallel_env(max_cycles=3)
    _, infos = env.reset(seed=0)
    assert tuple(infos["robot_1"]["reward_terms"]) == REWARD_TERMS


def test_a_term_without_a_weight_is_refused_at_import(monkeypatch):
    monkeypatch.setattr(rewards, "TERM_FUNCTIONS", dict(TERM_FUNCTIONS))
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
