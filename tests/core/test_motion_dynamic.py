"""The dynamic robot (``undulating_marl.core.motion.dynamic``): the kinematic robot's path
where its wheels grip, sliding and swinging where they cannot, toppling when a side of
its support lifts, and its settings refused by name."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core import robot as rb
from undulating_marl.core.motion.dynamic import Dynamic
from undulating_marl.core.robot import RobotConfig, SimConfig
from undulating_marl.core.terrain import FlatTerrain, SlopeTerrain

SIM = SimConfig(dtype="float64")
DYN = RobotConfig(motion="dynamic")
BIG = (-1000.0, 1000.0, -1000.0, 1000.0)


def _plane(deg: float) -> SlopeTerrain:
    return SlopeTerrain(slope_x=math.tan(math.radians(deg)), bounds=BIG)


def _moving(terrain, v, omega, psi=0.0, robot=DYN, sim=SIM, steps=3):
    """A robot brought up to (v, omega) by a few steps of the same command."""
    st = rb.init_state(np.array([[0.0, 0.0]]), np.array([psi]), terrain, sim)
    for _ in range(steps):
        st = rb.step(st, v, omega, terrain, robot, sim)
    return st


def test_settings_pick_the_model_and_bad_ones_are_refused_by_name():
    assert RobotConfig(dynamic={"mass": 80.0}).motion_name == "dynamic"
    assert RobotConfig(motion="dynamic").dynamic == Dynamic()
    for bad, match in (({"mass": -1.0}, "Dynamic.mass"), ({"friction": 2.5}, r"Dynamic.friction must be in \(0, 2\]"),
                       ({"axle": "middle"}, "Dynamic.axle"), ({"yaw_inertia": 0.0}, "Dynamic.yaw_inertia")):
        with pytest.raises(ValueError, match=match):
            RobotConfig(dynamic=bad)
    with pytest.raises(ValueError, match="both traction and dynamic"):
        RobotConfig(traction={}, dynamic={})
    st = rb.init_state(np.zeros((1, 2)), np.zeros(1), FlatTerrain(), SIM)
    with pytest.raises(ValueError, match=r"Dynamic.substep \(0.07 s\) must divide SimConfig.dt \(1.2 s\)"):
        rb.step(st, 1.0, 0.0, FlatTerrain(), RobotConfig(dynamic={"substep": 0.07}), SIM)


def test_where_the_wheels_grip_it_drives_the_kinematic_path():
    """Straight and on a circle of radius v / omega about its driven axle on flat ground,
    once moving (the traction model's exact arcs, which turn about the same axle); and
    straight up and down a gentle plane, as the kinematic robot."""
    flat = FlatTerrain(bounds=BIG)
    for v, omega in ((1.0, 0.0), (0.8, 0.4), (-0.5, 0.0), (0.0, 0.5)):
        st = _moving(flat, v, omega)
        a = rb.step(st, v, omega, flat, DYN, SIM)
        b = rb.step(st, v, omega, flat, RobotConfig(motion="traction"), SIM)
        np.testing.assert_allclose(a.pos, b.pos, atol=0.02)  # within 2% of the step's path
        assert a.psi[0] == pytest.approx(b.psi[0], abs=0.01)
        # the centre, 0.6 m ahead of the rear axle, moves sideways at omega * 0.6
        assert abs(a.slip[0]) < 1e-3 and abs(a.slip_yaw[0]) < 1e-3
        assert a.slip_lateral[0] == pytest.approx(0.6 * omega, abs=1e-3)
    for deg in (5.0, -5.0):
        t = _plane(deg)
        st = _moving(t, 1.0, 0.0)
        a = rb.step(st, 1.0, 0.0, t, DYN, SIM)
        b = rb.step(st, 1.0, 0.0, t, RobotConfig(), SIM)
        np.testing.assert_allclose(a.pos, b.pos, atol=1e-3)


def test_standing_still_on_a_slope_it_holds_and_its_margins_agree():
    """Zero command on 8 degrees, any heading (below the 10.7 degrees where braked wheels
    let go nose down): under a millimetre of creep in 3.6 s (the friction impulses' residual
    after their sweeps); the dynamic margin at rest is the static one, so no topple where
    the static margin is positive."""
    t = _plane(8.0)
    for psi in (0.0, math.pi / 2, math.pi, -2.0):
        st = rb.init_state(np.array([[3.0, -2.0]]), np.array([psi]), t, SIM)
        for _ in range(3):
            st = rb.step(st, 0.0, 0.0, t, DYN, SIM)
        np.testing.assert_allclose(st.pos[0], [3.0, -2.0], atol=1e-3)
        assert abs(math.remainder(float(st.psi[0]) - psi, 2 * math.pi)) < 1e-3
        assert not st.toppled[0]


def test_nose_down_past_the_grip_it_slides_and_uphill_it_holds():
    """The rear-axle robot driving nose down unloads its driven axle and slides (the
    quasi-static onset is 10.7 degrees); nose up, the load moves onto the axle and it
    climbs at nearly the commanded speed."""
    down = _moving(_plane(20.0), 1.0, 0.0, psi=math.pi, steps=4)
    assert down.slip[0] > 1.0  # moving downhill faster than commanded
    up = _moving(_plane(20.0), 1.0, 0.0, psi=0.0, steps=4)
    assert abs(up.slip[0]) < 0.05
    gentle = _moving(_plane(8.0), 1.0, 0.0, psi=math.pi, steps=4)
    assert abs(gentle.slip[0]) < 0.05


def test_across_a_slope_the_casters_end_swings_downhill():
    """Free casters hold no sideways force: driving across a 13 degree plane (downhill
    is -x), the driven wheels cannot hold the casters' end, which swings downhill: the
    rear-axle robot's nose turns left (towards -x), the front-axle robot's right; the
    kinematic robot keeps its heading."""
    t = _plane(13.0)
    rear = _moving(t, 1.0, 0.0, psi=math.pi / 2, steps=1)
    assert rear.psi[0] > math.pi / 2 + 0.05 and rear.pos[0, 0] < -0.1
    front = _moving(t, 1.0, 0.0, psi=math.pi / 2, robot=RobotConfig(dynamic={"axle": "front"}), steps=1)
    assert front.psi[0] < math.pi / 2 - 0.05
    kin = _moving(t, 1.0, 0.0, psi=math.pi / 2, robot=RobotConfig(), steps=3)
    assert kin.psi[0] == pytest.approx(math.pi / 2)


def test_a_hard_turn_loads_the_outer_wheels_and_too_steep_a_side_slope_topples():
    """Standing across 45 degrees, the low side's support lifts: toppled by the dynamic
    margin (the static one says so too); on flat ground, no command topples it."""
    st = rb.init_state(np.zeros((1, 2)), np.array([math.pi / 2]), _plane(45.0), SIM)
    assert rb.step(st, 0.0, 0.0, _plane(45.0), DYN, SIM).toppled[0]
    flat = FlatTerrain(bounds=BIG)
    st = _moving(flat, 1.0, 0.8, steps=4)
    assert not st.toppled[0]


def test_frozen_and_inactive_robots_stay_put_and_the_state_is_batched():
    t = _plane(10.0)
    rng = np.random.default_rng(0)
    st = rb.init_state(rng.uniform(-30, 30, (3, 4, 2)), rng.uniform(-3, 3, (3, 4)), t, SimConfig())
    active = np.ones((3, 4), dtype=bool)
    active[1, 2] = False
    new = rb.step(st, np.full((3, 4), 1.0), np.full((3, 4), 0.3), t, DYN, SimConfig(), active=active)
    assert new.pos.dtype == np.float32 and new.slip_lateral.shape == (3, 4)
    np.testing.assert_array_equal(new.pos[1, 2], st.pos[1, 2])
    assert (np.linalg.norm(new.pos - st.pos, axis=-1)[active] > 0.5).all()


def test_an_env_on_the_dynamic_robot_passes_the_checks():
    from undulating_marl.tools.checks import run_checks

    settings = {"robot": {"motion": "dynamic"}, "terrain": "procedural",
                "terrain_params": {"seed": 3, "steepness": 20.0}, "max_cycles": 40}
    report = run_checks(lambda **kw: um.parallel_env(**{**settings, **kw}),
                        checks=["parallel_api", "determinism", "random_steps", "pickle"], steps=2000)
    assert report.ok, str(report)


def test_a_heavier_robot_with_the_same_friction_drives_the_same_path():
    """Friction forces scale with the load: mass drops out where only the wheels and
    gravity act (the yaw inertia scaled with it)."""
    t = _plane(15.0)
    heavy = dataclasses.replace(DYN, dynamic=Dynamic(mass=130.0, yaw_inertia=47.3, wheel_torque=300.0))
    a = _moving(t, 1.0, 0.3, psi=2.0, steps=4)
    b = _moving(t, 1.0, 0.3, psi=2.0, robot=heavy, steps=4)
    np.testing.assert_allclose(a.pos, b.pos, atol=1e-9)


def test_a_hard_stop_rocks_the_front_axle_robot_without_toppling_it():
    """Halving the speed of a front-axle robot on flat ground lifts its rear for a
    sub-step; only a side lifted for ``lift_time`` topples it."""
    front = RobotConfig(dynamic={"axle": "front"})
    st = _moving(FlatTerrain(bounds=BIG), 1.0, 0.0, robot=front)
    for v in (0.5, 0.0, -1.0):
        st = rb.step(st, v, 0.0, FlatTerrain(bounds=BIG), front, SIM)
        assert not st.toppled[0], v


def test_settings_that_only_the_step_could_refuse_are_refused_when_the_env_is_built():
    with pytest.raises(ValueError, match=r"Dynamic.substep \(0.07 s\) must divide SimConfig.dt"):
        um.parallel_env(robot={"dynamic": {"substep": 0.07}})
    with pytest.raises(ValueError, match="at most 1000"):
        um.parallel_env(robot={"dynamic": {"substep": 1e-6}}, sim={"dt": 1.2})
    with pytest.raises(ValueError, match=r"Dynamic.substep \(0.1 s\) must divide SimConfig.dt \(0.25 s\)"):
        um.parallel_env(robot={"motion": "dynamic"}, sim={"dt": 0.25})
