"""Robot models: one file each, registered by name; diff-drive is the paper's robot and
Ackermann a car-like one that cannot turn on the spot."""

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core.robot import RobotConfig
from undulating_marl.core.robots import ROBOT_MODELS, RobotModel, make_robot_model
from undulating_marl.core.robots.ackermann import Ackermann
from undulating_marl.core.robots.diff_drive import DiffDrive
from undulating_marl.tools.checks import run_checks


def test_models_are_registered_by_their_files():
    assert {"diff_drive", "ackermann"} <= set(ROBOT_MODELS)
    assert isinstance(make_robot_model("ackermann"), Ackermann)
    assert um.parallel_env().config.robot_model == DiffDrive()
    with pytest.raises(ValueError, match="robot_model"):
        um.parallel_env(robot_model="hovercraft")
    with pytest.raises(ValueError, match="max_steer"):
        Ackermann(max_steer=2.0)


def test_ackermann_steering_near_a_right_angle_is_refused_and_full_lock_turns_left():
    """pi/2 - 1e-8 passed in float64 and rounded past pi/2 in float32: tan flipped sign and
    full left lock turned every robot right."""
    from undulating_marl.core.robots.ackermann import MAX_STEER_LIMIT

    for bad in (np.pi / 2 - 1e-8, np.pi / 2 - 1e-3, MAX_STEER_LIMIT + 1e-6):
        with pytest.raises(ValueError, match="max_steer must be at most"):
            Ackermann(max_steer=bad)
    model, rc = Ackermann(max_steer=MAX_STEER_LIMIT), RobotConfig()
    for dtype in (np.float32, np.float64):
        v, w = model.commands(np.array([[1.0, 1.0], [1.0, -1.0]], dtype), rc)
        assert w[0] > 0 > w[1]


@pytest.mark.parametrize("model", [DiffDrive(), Ackermann(), Ackermann(max_steer=0.3)], ids=repr)
def test_actions_invert_commands(model):
    rc = RobotConfig()
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (50, 2))
    a[:, 0] = np.where(np.abs(a[:, 0]) < 0.05, 0.3, a[:, 0])  # Ackermann: no steering at v = 0
    v, w = model.commands(a, rc)
    np.testing.assert_allclose(model.actions(v, w, rc), a, atol=1e-9)


def test_ackermann_cannot_turn_on_the_spot_and_keeps_its_turning_radius():
    env = um.parallel_env(terrain="flat", robot_model="ackermann", controlled="all", max_cycles=200)
    env.reset(seed=0)
    w = env.world
    p0 = w.robots.pos[0].copy()
    psi0 = w.robots.psi[0].copy()
    env.step({a: np.array([0.0, 1.0], np.float32) for a in env.agents})  # full lock, standing still
    np.testing.assert_array_equal(w.robots.psi[0], psi0)
    np.testing.assert_array_equal(w.robots.pos[0], p0)
    model, rc = Ackermann(), RobotConfig()
    # slow enough that omega stays below omega_max: a circle of the minimum radius
    v_frac = 0.3
    radius = model.min_turning_radius(rc)
    assert v_frac * rc.v_max / radius < rc.omega_max
    pts = []
    for _ in range(40):
        env.step({a: np.array([v_frac, 1.0], np.float32) for a in env.agents})
        pts.append(w.robots.pos[0, 3].astype(np.float64))
    pts = np.array(pts)
    # least-squares circle: x^2 + y^2 + D x + E y + F = 0
    A = np.column_stack([pts, np.ones(len(pts))])
    d, e, f = np.linalg.lstsq(A, -(pts ** 2).sum(axis=1), rcond=None)[0]
    centre = np.array([-d / 2, -e / 2])
    r = np.hypot(*(pts - centre).T)
    assert r.mean() == pytest.approx(radius, rel=1e-3) and r.std() < 1e-3 * radius


def test_ackermann_env_passes_the_battery_and_the_scripted_controller_drives_it():
    report = run_checks(lambda **kw: um.parallel_env(**{"robot_model": "ackermann", **kw}), steps=2_000)
    report.raise_if_failed()
    from undulating_marl.envs.tasks import task_settings
    from undulating_marl.tools.evaluation import evaluate

    res = evaluate(task_settings("paper_gather", robot_model="ackermann"), ["paper_no_tilt"], [0, 1, 2])
    assert res.summary["paper_no_tilt"]["success"]["mean"] == 1.0


def test_a_new_model_is_one_class():
    from undulating_marl.core.robots import base

    class Slow(RobotModel):
        action_meaning = ("speed / (2 v_max)", "yaw rate / omega_max")

        def commands(self, a, robot):
            return 0.5 * a[..., 0] * robot.v_max, a[..., 1] * robot.omega_max

        def actions(self, v, omega, robot):
            return np.stack([2 * v / robot.v_max, omega / robot.omega_max], -1)

    env = um.parallel_env(robot_model=Slow(), terrain="flat", max_cycles=3)
    env.reset(seed=0)
    env.step({a: np.array([1.0, 0.0], np.float32) for a in env.agents})
    assert np.allclose(env.world.robots.v[0, 1:], 0.5)
    assert "Slow" not in base.ROBOT_MODELS  # an instance needs no registration
