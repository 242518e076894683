"""The motion models (``undulating_marl.core.motion``): one signature, a registry chosen by
``RobotConfig.motion``, and a model that a user registers plugs into the env."""

from __future__ import annotations

import dataclasses
import importlib
import sys
import warnings

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core import motion
from undulating_marl.core import robot as rb
from undulating_marl.core.motion import MOTION_MODELS, MotionResult, MotionState, motion_model
from undulating_marl.core.motion.traction import Traction
from undulating_marl.core.robot import RobotConfig, SimConfig
from undulating_marl.core.terrain import GaussianHillsTerrain

SIM = SimConfig(dtype="float64")


def test_the_built_in_models_are_registered_and_chosen_by_name():
    assert {"kinematic", "traction"} <= set(MOTION_MODELS)
    assert RobotConfig().motion_name == "kinematic" and RobotConfig().traction is None
    assert RobotConfig(traction={"friction": 0.5}).motion_name == "traction"
    assert RobotConfig(motion="traction").traction == Traction()
    # settings added to a config later pick their model too
    assert dataclasses.replace(RobotConfig(), traction=Traction()).motion_name == "traction"


def test_a_bad_motion_setting_is_refused_by_name():
    with pytest.raises(ValueError, match=r"RobotConfig.motion must be one of \['dynamic', 'kinematic', 'traction'"):
        RobotConfig(motion="dynamc")
    with pytest.raises(ValueError, match="traction is the traction model's settings, but motion is 'kinematic'"):
        RobotConfig(motion="kinematic", traction=Traction())
    with pytest.raises(ValueError, match="registered twice"):
        motion_model("kinematic", "again")(lambda *a: None)


@pytest.mark.parametrize("name", sorted(MOTION_MODELS))
def test_every_model_keeps_the_signature(name):
    """Fresh (B, n) arrays in the state's dtype, in MotionResult's order; on a compiled
    terrain and a Python one alike."""
    terrain = GaussianHillsTerrain.random(np.random.default_rng(0), n_hills=6)
    rng = np.random.default_rng(1)
    b, n = 3, 4
    for dtype in (np.float32, np.float64):
        sim = SimConfig(dtype=np.dtype(dtype).name)
        st = rb.init_state(rng.uniform(-20, 20, (b, n, 2)), rng.uniform(-3, 3, (b, n)), terrain, sim)
        robot = RobotConfig(motion=name)
        motion_state = MotionState(st.v, st.omega, st.slip, st.slip_lateral, st.slip_yaw)
        out = MOTION_MODELS[name].step(st.pos, st.psi, st.grad, st.distance, st.toppled, motion_state,
                                       rng.uniform(-1, 1, (b, n)).astype(dtype),
                                       rng.uniform(-1, 1, (b, n)).astype(dtype), terrain, robot, sim, None)
        assert isinstance(out, MotionResult)
        for field, a in zip(MotionResult._fields, out, strict=True):
            assert a.shape == ((b, n, 2) if field in ("pos", "grad") else (b, n)), field
            want = bool if field in ("toppled", "out_of_bounds") else dtype
            assert a.dtype == want, field
        assert np.isfinite(out.pos).all() and (np.abs(out.psi) <= np.pi).all()


@pytest.mark.parametrize("name", sorted(MOTION_MODELS))
def test_every_model_refuses_a_nan_command(name):
    terrain = GaussianHillsTerrain()
    st = rb.init_state(np.zeros((1, 2, 2)), np.zeros((1, 2)), terrain, SIM)
    with pytest.raises(ValueError, match="must be finite"):
        rb.step(st, np.array([[np.nan, 0.0]]), 0.0, terrain, RobotConfig(motion=name), SIM)


@pytest.fixture
def parked_model():
    """A model registered by a test: the robots stay where they are (and say so)."""
    from undulating_marl.core.motion.kinematic import step as kinematic

    @motion_model("parked_for_test", "never moves")
    def parked(pos, psi, grad, distance, toppled, motion, v, omega, terrain, robot, sim, active):
        res = kinematic(pos, psi, grad, distance, toppled, motion, np.zeros_like(v), np.zeros_like(omega), terrain,
                        robot, sim, active)
        return res._replace(slip=np.full_like(motion.slip, 0.25))

    yield "parked_for_test"
    del MOTION_MODELS["parked_for_test"]


def test_a_registered_model_plugs_into_the_env(parked_model):
    env = um.parallel_env(robot={"motion": parked_model})
    obs, _ = env.reset(seed=0)
    start = env.world.current.robots.pos.copy()
    env.step({a: np.ones(2, dtype=np.float32) for a in env.agents})
    np.testing.assert_allclose(env.world.current.robots.pos, start, atol=1e-5)
    assert np.all(env.world.current.robots.slip == 0.25)


def test_the_old_traction_module_is_an_alias_that_warns():
    sys.modules.pop("undulating_marl.core.traction", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        old = importlib.import_module("undulating_marl.core.traction")
    assert old is motion.traction and old.Traction is Traction
    assert any(issubclass(w.category, FutureWarning) and "core.motion.traction" in str(w.message) for w in caught)


@pytest.mark.parametrize("broken, match", [
    (lambda r: r._replace(psi=r.psi[:, :-1]), r"returned psi of shape \(1, 9\), expected \(1, 10\)"),
    (lambda r: r._replace(pos=r.pos[..., 0]), r"returned pos of shape \(1, 10\), expected \(1, 10, 2\)"),
    (lambda r: r._replace(margin=r.margin * np.nan), "returned a non-finite margin"),
    (lambda r: r._replace(toppled=r.toppled.astype(float)), "returned toppled of dtype float64, expected bool"),
    (lambda r: tuple(r)[:-1], "must return a MotionResult of 16 arrays, got tuple of 15"),
    (lambda r: None, "must return a MotionResult of 16 arrays, got NoneType"),
])
def test_a_users_model_that_returns_a_broken_result_is_refused_by_name(broken, match):
    from undulating_marl.core.motion.kinematic import step as kinematic

    @motion_model("broken_for_test", "returns a broken result")
    def bad(*args):
        return broken(kinematic(*args))

    try:
        env = um.parallel_env(robot={"motion": "broken_for_test"})
        env.reset(seed=0)
        with pytest.raises(ValueError, match="motion model 'broken_for_test' " + match):
            env.step({a: np.ones(2, dtype=np.float32) for a in env.agents})
    finally:
        del MOTION_MODELS["broken_for_test"]


def test_registering_a_model_checks_its_name_and_function():
    for name in (1, None, "", "two words"):
        with pytest.raises(ValueError, match="must be a Python identifier"):
            motion_model(name, "x")
    with pytest.raises(ValueError, match="is not callable"):
        motion_model("not_callable_for_test", "x")(5)
    assert "not_callable_for_test" not in MOTION_MODELS
