"""The traction option (``undulating_marl.core.motion.traction``): off by default; with it the
robot turns about its driven axle and slides where friction cannot hold it."""

from __future__ import annotations

import math

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core import robot as rb
from undulating_marl.core.motion.traction import Traction, axle_load
from undulating_marl.core.robot import RobotConfig, SimConfig
from undulating_marl.core.terrain import FlatTerrain, SlopeTerrain

SIM = SimConfig(dt=1.2, dtype="float64")


def _start(terrain, psi=0.0, x=0.0, y=0.0):
    return rb.init_state(np.array([[x, y]]), np.array([psi]), terrain, SIM)


def test_off_by_default_and_the_kinematic_step_keeps_slip_at_zero():
    assert RobotConfig().traction is None
    t = SlopeTerrain(slope_x=0.5)
    st = rb.step(_start(t, psi=math.pi), 1.0, 0.3, t, RobotConfig(), SIM)
    assert np.all(st.slip == 0)


def test_turning_on_the_spot_pivots_about_the_driven_axle():
    t = FlatTerrain()
    for axle, xa in (("rear", -0.6), ("front", 0.6)):
        robot = RobotConfig(traction=Traction(axle=axle))
        st = _start(t, psi=0.3, x=5.0, y=-2.0)
        new = rb.step(st, 0.0, 0.5, t, robot, SIM)
        assert new.psi[0] == pytest.approx(0.3 + 0.6)
        axle_before = st.pos[0] + xa * np.array([math.cos(0.3), math.sin(0.3)])
        axle_after = new.pos[0] + xa * np.array([math.cos(0.9), math.sin(0.9)])
        np.testing.assert_allclose(axle_after, axle_before, atol=1e-12)  # the axle's midpoint stays
        assert np.linalg.norm(new.pos[0] - st.pos[0]) == pytest.approx(2 * 0.6 * math.sin(0.3))
        kin = rb.step(st, 0.0, 0.5, t, RobotConfig(), SIM)
        np.testing.assert_allclose(kin.pos, st.pos, atol=1e-12)  # the kinematic robot turns about its centre


def test_straight_on_flat_ground_is_the_kinematic_step():
    t = FlatTerrain()
    robot = RobotConfig(traction=Traction())
    st = _start(t, psi=1.0)
    a, b = rb.step(st, 0.8, 0.0, t, robot, SIM), rb.step(st, 0.8, 0.0, t, RobotConfig(), SIM)
    np.testing.assert_allclose(a.pos, b.pos, atol=1e-12)
    assert a.distance[0] == pytest.approx(b.distance[0]) and a.slip[0] == 0


@pytest.mark.parametrize("axle, psi, onset", [("rear", math.pi, 10.7), ("front", 0.0, 20.6)])
def test_the_wheels_hold_below_the_load_transfer_onset_and_slide_above(axle, psi, onset):
    # rear axle nose down, front axle nose up: where the driven axle carries least weight
    robot = RobotConfig(traction=Traction(axle=axle, friction=0.9))
    for deg, slides in ((onset - 1.0, False), (onset + 2.0, True)):
        t = SlopeTerrain(slope_x=math.tan(math.radians(deg)), bounds=(-500, 500, -500, 500))
        st = kin = _start(t, psi=psi)
        for _ in range(5):
            st = rb.step(st, 1.0, 0.0, t, robot, SIM)
            kin = rb.step(kin, 1.0, 0.0, t, RobotConfig(), SIM)
        if slides:
            assert abs(st.slip[0]) > 0.5 and np.sign(st.slip[0]) == (1 if psi else -1), (deg, st.slip[0])
            assert (st.pos[0, 0] < kin.pos[0, 0] - 1.0), (deg, st.pos, kin.pos)  # further downhill (-x)
        else:
            assert st.slip[0] == 0
            np.testing.assert_allclose(st.pos, kin.pos, atol=1e-9)


def test_sliding_stops_where_the_wheels_hold_again_and_frozen_robots_keep_no_slip():
    robot = RobotConfig(traction=Traction())
    t = FlatTerrain()
    st = _start(t)
    st = rb.RobotState(**{**{f: getattr(st, f) for f in st.__dataclass_fields__}, "slip": np.array([2.0])})
    new = rb.step(st, 0.0, 0.0, t, robot, SIM)
    assert 0 <= new.slip[0] < 2.0  # decays at the spare friction
    frozen = rb.step(st, 1.0, 0.0, t, robot, SIM, active=np.array([False]))
    assert frozen.slip[0] == 0 and np.all(frozen.pos == st.pos)


def test_the_axle_load_is_the_static_share_of_the_weight():
    robot = RobotConfig()
    assert float(axle_load(np.float64(0.0), np.float64(1.0), robot, Traction(axle="rear"))) == pytest.approx(1 / 3)
    assert float(axle_load(np.float64(0.0), np.float64(1.0), robot, Traction(axle="front"))) == pytest.approx(2 / 3)
    up, down = (float(axle_load(np.float64(math.sin(a)), np.float64(math.cos(a)), robot, Traction()))
                for a in (0.2, -0.2))
    assert up > 1 / 3 > down  # nose up loads the rear axle


def test_bad_traction_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="friction"):
        Traction(friction=-0.5)
    with pytest.raises(ValueError, match="axle"):
        Traction(axle="middle")
    with pytest.raises(ValueError, match="traction"):
        RobotConfig(traction=3)
    with pytest.raises(ValueError, match="grip"):
        um.parallel_env(robot={"traction": {"grip": 1.0}})


def test_an_env_with_traction_runs_and_passes_the_checks():
    from undulating_marl.tools.checks import run_checks

    settings = {"robot": {"traction": {"friction": 0.7}}, "terrain": "procedural",
                "terrain_params": {"seed": 3, "steepness": 20.0}, "max_cycles": 40}
    env = um.parallel_env(**settings)
    assert env.unwrapped.world.robot_cfg.traction == Traction(friction=0.7)
    report = run_checks(lambda **kw: um.parallel_env(**{**settings, **kw}),
                        checks=["parallel_api", "determinism", "random_steps", "pickle"], steps=2000)
    assert report.ok, str(report)
