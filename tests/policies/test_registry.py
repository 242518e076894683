"""The scripted controllers' registry: every variant by name, through one table, wherever
a policy is named; variants of your own; the laws that ``control`` runs."""

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.policies.controller import paper_control
from undulating_marl.policies.policies import ScriptedPolicy
from undulating_marl.policies.registry import (
    CONTROL_LAWS,
    CONTROLLER_VARIANTS,
    ControllerConfig,
    control,
    control_law,
    controller_variant,
    register_variant,
)
from undulating_marl.policies.safe import safe_control
from undulating_marl.tools.measures import make_policy

#: The variants the package ships, and the law that runs each.
VARIANTS = {"paper": "paper", "paper_no_tilt": "paper", "lookahead": "paper", "lookahead_pf": "paper",
            "safe_lookahead": "paper", "safe": "safe"}


def test_every_variant_is_registered_with_its_law():
    assert {name: CONTROLLER_VARIANTS[name].law for name in VARIANTS} == VARIANTS
    assert CONTROL_LAWS == {"paper": paper_control, "safe": safe_control}
    assert controller_variant("safe") is CONTROLLER_VARIANTS["safe"]


def test_an_unknown_name_is_refused_naming_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown controller variant 'best'; known: \['lookahead', "):
        controller_variant("best")
    env = um.parallel_env(max_cycles=2)
    with pytest.raises(ValueError, match="unknown controller variant 'best'"):
        ScriptedPolicy(env, "best")
    with pytest.raises(ValueError, match=r"unknown policy 'best': use random, lookahead, lookahead_pf, paper, "):
        make_policy("best", env)


def test_control_runs_the_law_a_config_names():
    env = um.parallel_env(max_cycles=5)
    env.reset(seed=3)
    w = env.world
    state = (w.robots, w.task, w.terrain, w.robot_cfg, w.sim, w.task_cfg)
    for name, law in (("safe", safe_control), ("lookahead", paper_control)):
        cfg = controller_variant(name)
        other = paper_control if law is safe_control else safe_control
        commands = np.concatenate(control(*state, cfg))
        np.testing.assert_array_equal(commands, np.concatenate(law(*state, cfg)))
        assert not np.array_equal(commands, np.concatenate(other(*state, cfg)))  # the choice matters


@pytest.fixture
def slow_variant():
    """``paper`` at a third of its speed, registered as ``test_slow`` for one test."""
    config = register_variant("test_slow", ControllerConfig(v_max=0.3))
    yield config
    del CONTROLLER_VARIANTS["test_slow"]


def test_a_variant_of_your_own_is_a_policy_by_name_everywhere(slow_variant):
    assert controller_variant("test_slow") is slow_variant
    for policy in (ScriptedPolicy(um.parallel_env(max_cycles=5), "test_slow"),
                   make_policy("test_slow", um.parallel_env(max_cycles=5))):
        assert isinstance(policy, ScriptedPolicy) and policy.config is slow_variant
        obs, _ = policy.env.reset(seed=0)
        actions = policy(obs)
        # continuous actions are (v / v_max, omega / omega_max): 0.3 m/s of the robot's 1 m/s at most
        assert max(float(a[0]) for a in actions.values()) <= 0.3 + 1e-6
        assert max(float(a[0]) for a in ScriptedPolicy(policy.env, "paper")(obs).values()) > 0.3


def test_a_name_registered_twice_or_a_config_of_another_type_is_refused(slow_variant):
    with pytest.raises(ValueError, match="'test_slow' is registered twice"):
        register_variant("test_slow", ControllerConfig())
    with pytest.raises(ValueError, match="'paper' is registered twice"):
        register_variant("paper", ControllerConfig(tilt=False))
    with pytest.raises(TypeError, match="must be a ControllerConfig, got dict"):
        register_variant("test_dict", {"tilt": False})
    with pytest.raises(ValueError, match="non-empty string"):
        register_variant("", ControllerConfig())
    with pytest.raises(ValueError, match="control law 'safe' is registered twice"):
        control_law("safe")(paper_control)
    assert CONTROLLER_VARIANTS["paper"].tilt and CONTROL_LAWS["safe"] is safe_control
    assert "test_dict" not in CONTROLLER_VARIANTS
