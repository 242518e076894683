"""Kinematics and pose on analytic ground: straight lines, circles, slopes, tipping."""

import math

import numpy as np
import pytest

from undulating_marl.core.robot import (
    RobotConfig,
    SimConfig,
    init_state,
    limit_commands,
    pose,
    stability_margin,
    step,
    tipping_angles,
    wheel_speeds,
)
from undulating_marl.core.terrain import FlatTerrain, GaussianHillsTerrain, ProceduralTerrain, SlopeTerrain

ROBOT = RobotConfig()
SIM64 = SimConfig(dtype="float64")
BIG = (-1e4, 1e4, -1e4, 1e4)


def _one(x=0.0, y=0.0, psi=0.0, terrain=None, sim=SIM64):
    return init_state([[[x, y]]], [[psi]], terrain or FlatTerrain(bounds=BIG), sim)


def test_straight_on_flat_is_straight_and_exact():
    t = FlatTerrain(bounds=BIG)
    s = _one(psi=0.7, terrain=t)
    for _ in range(50):
        s = step(s, 0.9, 0.0, t, ROBOT, SIM64)
    d = 0.9 * 1.2 * 50
    np.testing.assert_allclose(s.pos[0, 0], [d * math.cos(0.7), d * math.sin(0.7)], atol=1e-9)
    assert s.psi[0, 0] == pytest.approx(0.7)
    assert s.distance[0, 0] == pytest.approx(d)


def test_turn_in_place_does_not_drift():
    t = SlopeTerrain(slope_x=0.2, slope_y=0.1, bounds=BIG)
    s = _one(3.0, -2.0, terrain=t)
    for _ in range(100):
        s = step(s, 0.0, 0.5, t, ROBOT, SIM64)
    np.testing.assert_array_equal(s.pos[0, 0], [3.0, -2.0])
    assert s.psi[0, 0] == pytest.approx(math.remainder(0.5 * 1.2 * 100, 2 * math.pi))


def test_constant_turn_closes_circle_of_radius_v_over_omega():
    t = FlatTerrain(bounds=BIG)
    v, w = 0.8, 0.2
    sim = SimConfig(dt=math.pi / 20, dtype="float64")  # 2 pi / w = 200 steps
    s = _one(terrain=t, sim=sim)
    pts = []
    for _ in range(200):
        s = step(s, v, w, t, ROBOT, sim)
        pts.append(s.pos[0, 0].copy())
    pts = np.array(pts)
    center = np.array([0.0, v / w])  # turning left from heading +x
    np.testing.assert_allclose(np.linalg.norm(pts - center, axis=1), v / w, atol=1e-9)
    np.testing.assert_allclose(pts[-1], [0.0, 0.0], atol=1e-9)


def test_surface_distance_on_slope_and_horizontal_shortening():
    a = math.radians(15)
    t = SlopeTerrain(slope_x=math.tan(a), bounds=BIG)
    s = _one(terrain=t)
    s = step(s, 1.0, 0.0, t, ROBOT, SIM64)
    # 1.2 m along the surface uphill: 1.2 cos(a) horizontally, 1.2 sin(a) up
    assert s.pos[0, 0, 0] == pytest.approx(1.2 * math.cos(a))
    assert s.z[0, 0] == pytest.approx(1.2 * math.sin(a))


def test_theta_pitch_roll_on_slope():
    a = math.radians(20)
    t = SlopeTerrain(slope_x=math.tan(a), bounds=BIG)
    up = pose(_one(psi=0.0, terrain=t), ROBOT)
    assert up.theta[0, 0] == pytest.approx(math.sin(a))
    assert up.pitch[0, 0] == pytest.approx(a)  # nose up
    assert up.roll[0, 0] == pytest.approx(0.0, abs=1e-12)
    down = pose(_one(psi=math.pi, terrain=t), ROBOT)
    assert down.pitch[0, 0] == pytest.approx(-a)
    along = pose(_one(psi=math.pi / 2, terrain=t), ROBOT)  # heading +y: uphill is on the right
    assert along.theta[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert along.roll[0, 0] == pytest.approx(-a)  # right side higher: negative roll
    other = pose(_one(psi=-math.pi / 2, terrain=t), ROBOT)
    assert other.roll[0, 0] == pytest.approx(a)


def test_stability_margin_flat_is_one_and_zero_at_tipping_angles():
    assert stability_margin(_one(), ROBOT)[0, 0] == pytest.approx(1.0)
    angles = tipping_angles(ROBOT)
    for name, psi in [("nose_down", math.pi), ("nose_up", 0.0), ("sideways", math.pi / 2)]:
        a = angles[name]
        t = SlopeTerrain(slope_x=math.tan(a), bounds=BIG)
        assert stability_margin(_one(psi=psi, terrain=t), ROBOT)[0, 0] == pytest.approx(0.0, abs=1e-9), name
        t2 = SlopeTerrain(slope_x=math.tan(a * 0.5), bounds=BIG)
        assert 0.0 < stability_margin(_one(psi=psi, terrain=t2), ROBOT)[0, 0] < 1.0
        t3 = SlopeTerrain(slope_x=math.tan(a + 0.02), bounds=BIG)
        assert pose(_one(psi=psi, terrain=t3), ROBOT).toppled[0, 0], name
    # forward-heavy robot tips nose-down first, as in the paper
    assert angles["nose_down"] < angles["nose_up"]


def test_toppled_robot_is_frozen_and_stays_toppled():
    a = tipping_angles(ROBOT)["nose_down"] + 0.05
    t = SlopeTerrain(slope_x=math.tan(a), bounds=BIG)
    s = step(_one(psi=math.pi, terrain=t), 0.5, 0.0, t, ROBOT, SIM64)
    assert s.toppled[0, 0]
    p = s.pos.copy()
    s2 = step(s, 1.0, 0.3, t, ROBOT, SIM64)
    np.testing.assert_array_equal(s2.pos, p)
    assert s2.toppled[0, 0]


def test_batched_equals_looped():
    t = ProceduralTerrain(seed=2)
    rng = np.random.default_rng(1)
    pos = rng.uniform(-60, 60, (4, 5, 2))
    psi = rng.uniform(-3, 3, (4, 5))
    v = rng.uniform(-1, 1, (4, 5))
    w = rng.uniform(-0.8, 0.8, (4, 5))
    batched = step(init_state(pos, psi, t, SIM64), v, w, t, ROBOT, SIM64)
    for b in range(4):
        for i in range(5):
            single = step(init_state(pos[b:b + 1, i:i + 1], psi[b:b + 1, i:i + 1], t, SIM64),
                          v[b, i], w[b, i], t, ROBOT, SIM64)
            np.testing.assert_allclose(batched.pos[b, i], single.pos[0, 0], rtol=0, atol=1e-12)
            np.testing.assert_allclose(batched.psi[b, i], single.psi[0, 0], atol=1e-12)


def test_one_substep_is_close_to_many_on_hills():
    t = GaussianHillsTerrain()
    rng = np.random.default_rng(0)
    pos = rng.uniform(-60, 60, (1, 50, 2))
    psi = rng.uniform(-3, 3, (1, 50))
    coarse, fine = SimConfig(dtype="float64"), SimConfig(dtype="float64", substeps=32)
    a = init_state(pos, psi, t, coarse)
    b = init_state(pos, psi, t, fine)
    for _ in range(20):
        a = step(a, 1.0, 0.3, t, ROBOT, coarse)
        b = step(b, 1.0, 0.3, t, ROBOT, fine)
    # 20 steps (24 m driven): one sub-step stays within 5 cm of the converged path
    assert np.max(np.linalg.norm(a.pos - b.pos, axis=-1)) < 0.05


def test_limits_and_wheel_speeds():
    v, w = limit_commands(np.array([5.0, -5.0]), np.array([0.0, 3.0]), ROBOT)
    assert v[0] == ROBOT.v_max and abs(w[1]) <= ROBOT.omega_max
    ws = wheel_speeds(v, w, ROBOT)
    assert np.all(np.abs(ws) <= ROBOT.wheel_speed_max + 1e-9)
    slow = RobotConfig(wheel_speed_max=2.0)
    v2, w2 = limit_commands(np.array([1.0]), np.array([0.5]), slow)
    assert np.max(np.abs(wheel_speeds(v2, w2, slow))) == pytest.approx(2.0)
    assert w2[0] / v2[0] == pytest.approx(0.5)  # curvature kept
    with pytest.raises(ValueError, match="finite"):
        limit_commands(np.array([np.nan]), np.array([0.0]), ROBOT)


def test_border_clips_and_flags():
    t = FlatTerrain(bounds=(-10, 10, -10, 10))
    s = _one(9.5, 0.0, terrain=t)
    s = step(s, 1.0, 0.0, t, ROBOT, SIM64)
    assert s.pos[0, 0, 0] == 10.0 and s.out_of_bounds[0, 0]
    s = step(s, -1.0, 0.0, t, ROBOT, SIM64)
    assert s.pos[0, 0, 0] == pytest.approx(8.8) and not s.out_of_bounds[0, 0]


def test_float32_state_stays_float32():
    t = ProceduralTerrain(seed=0)
    s = init_state(np.zeros((2, 3, 2)), np.zeros((2, 3)), t, SimConfig())
    s = step(s, 1.0, 0.2, t, ROBOT, SimConfig())
    for name in ("pos", "psi", "z", "grad", "v", "omega", "distance"):
        assert getattr(s, name).dtype == np.float32, name


@pytest.mark.parametrize(
    "field,value",
    [("r1", -0.1), ("r2", 0.0), ("track_width", float("nan")), ("v_max", float("inf")),
     ("cog_offset", 0.7), ("body_radius", "big")],
)
def test_robot_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        RobotConfig(**{field: value})


@pytest.mark.parametrize(
    "field,value", [("dt", 0.0), ("dt", -1.0), ("substeps", 0), ("boundary", "wrap"), ("dtype", "int8")]
)
def test_sim_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        SimConfig(**{field: value})
