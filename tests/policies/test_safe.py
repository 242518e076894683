"""The ``safe`` scripted controller (``undulating_marl.policies.safe``): its barrier
test, its config, and a batched gathering on the reproduction's own (tuning) seeds
that keeps every pair apart. The held-out comparison is ``baselines/reproduce_paper.py``'s
``scripted.md``."""

import dataclasses

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core.robot import theta_at
from undulating_marl.core.task import DONE
from undulating_marl.core.world import World
from undulating_marl.envs.vector import FormationVecEnv
from undulating_marl.policies.controller import CONTROLLER_VARIANTS, ControllerConfig, control
from undulating_marl.policies.policies import ScriptedPolicy
from undulating_marl.policies.safe import (
    _choose,
    _stable,
    barrier_safe,
    detour_goals,
    switchback_goals,
    tilt_triggers,
)


def test_barrier_refuses_closing_in_and_allows_passing_by():
    pos = np.array([[[0.0, 0.0], [4.0, 0.0]]])  # two robots 4 m apart, both still
    vel = np.zeros_like(pos)
    # robot 0's candidates: 1.5 m straight at robot 1, 1.5 m sideways, stay
    pred = np.array([[[[1.5, 0.0], [0.0, 1.5], [0.0, 0.0]], [[4.0, 0.0]] * 3]])
    safe, slack = barrier_safe(pred, pos, vel, 1.0, spacing=2.5, gamma=0.5)
    # h0 = 16 - 6.25 = 9.75; straight: h1 = 6.25 - 6.25 = 0 < 4.875; sideways: 18.25 - 6.25 = 12
    assert safe[0, 0].tolist() == [False, True, True]
    np.testing.assert_allclose(slack[0, 0], [0.0 - 4.875, 12.0 - 4.875, 9.75 - 4.875])
    # the other robot coming on at 2 m/s makes standing still unsafe too
    vel[0, 1] = [-2.0, 0.0]
    safe, _ = barrier_safe(pred, pos, vel, 1.0, spacing=2.5, gamma=0.5)
    assert not safe[0, 0, 2]


@pytest.mark.parametrize("field,value", [("speed_scales", (1.0, 1.5)), ("speed_scales", ()),
                                         ("barrier_gamma", 0.0), ("barrier_gamma", 1.5), ("spacing", -1.0),
                                         ("progress_slack", -0.1), ("stall", float("nan")),
                                         ("park_radius", -0.5), ("full_speed_gathering", 1),
                                         ("margin_floor", 1.0), ("margin_floor", float("nan")),
                                         ("full_speed_following", "yes"), ("tilt_trigger", 1.0),
                                         ("leader_tilt_trigger", -0.1), ("trigger_slack", 1.5),
                                         ("leader_trigger_slack", float("nan")), ("switchback", 0.0)])
def test_bad_safe_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        ControllerConfig(safe=True, **{field: value})


def test_detour_passes_a_standing_robot_on_its_free_side():
    # robot 0 at the origin heads for (10, 0); robot 1 stands 3 m ahead, 1 m to one side
    d_goal = np.array([[[10.0, 0.0], [0.0, 0.0]]])
    dist = np.array([[10.0, 0.0]])
    for y, expect_left in ((-1.0, True), (1.0, False)):
        pos = np.array([[[0.0, 0.0], [3.0, y]]])
        goal, obstructed = detour_goals(pos, np.zeros((1, 2)), d_goal, dist, spacing=2.5, detour=1.5, v_max=1.0)
        assert obstructed[0, 0]
        assert (goal[0, 0, 1] > 0) == expect_left  # rotated to the side away from robot 1
    # the same robot driving past does not obstruct (the barrier and its blocked test handle it)
    _, obstructed = detour_goals(pos, np.array([[0.0, 1.0]]), d_goal, dist, spacing=2.5, detour=1.5, v_max=1.0)
    assert not obstructed[0, 0]
    # nor does one behind, or one beyond the goal
    for x in (-3.0, 12.0):
        pos = np.array([[[0.0, 0.0], [x, 0.5]]])
        _, obstructed = detour_goals(pos, np.zeros((1, 2)), d_goal, dist, spacing=2.5, detour=1.5, v_max=1.0)
        assert not obstructed[0, 0]


def test_a_head_on_pair_detours_to_opposite_sides_and_so_passes():
    # 0 goes east, 1 goes west, 1 slightly north of 0's line: each leaves the other on
    # the side it does not turn to, so both keep right of each other
    pos = np.array([[[0.0, 0.0], [4.0, 0.3]]])
    d_goal = np.array([[[10.0, 0.0], [-10.0, 0.0]]])
    goal, _ = detour_goals(pos, np.ones((1, 2)), d_goal, np.full((1, 2), 10.0), spacing=2.5, detour=1.5, v_max=1.0)
    assert goal[0, 0, 1] < 0 < goal[0, 1, 1]  # 0 turns south (right), 1 turns north (its right)


def test_waiting_leader_and_arrived_followers_park_on_their_flattest_heading():
    env = um.parallel_env(controlled="all", max_cycles=300)
    world = env.unwrapped.world
    cfg = CONTROLLER_VARIANTS["safe"]
    policy = ScriptedPolicy(env, "safe")
    obs, _ = env.reset(seed=20002)
    start = float(theta_at(world.robots.grad, world.robots.psi)[0, 0])
    tilts, parked = [], 0
    while world.task.phase[0] == 0 and env.agents:
        v, _ = control(world.robots, world.task, world.terrain, world.robot_cfg, world.sim, world.task_cfg, cfg)
        near = world.task.distances[0, 1:] < cfg.park_radius
        assert v[0, 0] == 0.0 and (v[0, 1:][near] == 0.0).all()  # the leader and arrived followers stand
        parked += int(near.sum())
        obs, _, _, _, info = env.step(policy(obs))
        tilts.append(info["robot_0"]["reward_terms"]["tilt"])
    assert parked > 0 and len(tilts) > 5
    assert max(tilts[3:]) < 0.01 < start  # the leader turned from its start heading to the contour


def test_safe_keeps_every_pair_apart_while_gathering_on_its_own_seeds():
    """Own seeds of the reproduction (20000...), where its parameters were set; the
    held-out claim is the comparison table's, not this test's."""
    venv = FormationVecEnv(6, controlled="all", kind="gathering", max_cycles=200)
    policy = ScriptedPolicy(venv, "safe")
    world = World(venv.config, batch=6)  # no autoreset: a formed environment stays DONE
    world.reset(seed=20000)
    min_q = np.inf
    for _ in range(200):
        world.advance(policy.act_batch(world))
        min_q = min(min_q, float(world.measures()["Q"].min()))
        if (world.task.phase == DONE).all():
            break
    assert min_q >= 2.0  # never two robots within the collision distance (2 body radii)
    assert (world.task.phase == DONE).all()  # and every environment formed


def test_safe_drives_the_pettingzoo_env_through_its_actions_only():
    env = um.parallel_env(controlled="all", max_cycles=40)
    policy = ScriptedPolicy(env, "safe")
    obs, _ = env.reset(seed=20001)
    before = dataclasses.replace(env.unwrapped.world.robots)
    actions = policy(obs)
    assert set(actions) == set(env.agents)
    assert all(env.action_space(a).contains(actions[a]) for a in actions)
    np.testing.assert_array_equal(env.unwrapped.world.robots.pos, before.pos)  # acting moved nothing
    assert CONTROLLER_VARIANTS["safe"].safe


@pytest.mark.parametrize("terrain", ["hills", "procedural", "heightmap", "steep"])
def test_compiled_safe_takes_the_numpy_statements_commands(terrain):
    """The compiled route against tests/reference/safe_numpy.py on the states of a mission
    (gathering, parking, path following), batched over 8 environments."""
    from tests.reference.safe_numpy import detour_goals_numpy, safe_control_numpy
    from undulating_marl.policies.controller import controller_variant
    from undulating_marl.policies.safe import safe_control

    if terrain == "heightmap":  # crop 10 of the real DEM, as in the reproduction's comparison
        from undulating_marl.core.splits import split_bank
        from undulating_marl.core.terrain import HeightmapTerrain

        bank = split_bank("real")
        kwargs = {"terrain": HeightmapTerrain(heights=bank.heights[10], cell_size=bank.cell_size, origin=bank.origin)}
    else:
        kwargs = {"hills": {}, "procedural": {"terrain": "procedural",
                                              "terrain_params": {"seed": 7, "steepness": 14.0}},
                  # steep enough that the margin floor acts
                  "steep": {"terrain": "procedural", "terrain_params": {"seed": 11, "steepness": 26.0}}}[terrain]
    venv = FormationVecEnv(8, controlled="all", kind="mission", max_cycles=400, **kwargs)
    policy = ScriptedPolicy(venv, "safe")
    world = World(venv.config, batch=8)
    world.reset(seed=20003)
    cfg = controller_variant("safe")
    same = total = detour_same = detour_total = floor_acts = 0
    no_floor = dataclasses.replace(cfg, margin_floor=None)
    for k in range(400):
        w = world
        args = (w.robots, w.task, w.terrain, w.robot_cfg, w.sim, w.task_cfg, cfg)
        v, om = safe_control(*args)
        v_ref, om_ref = safe_control_numpy(*args)
        if k % 20 == 0:  # the deadlock breaker (float64 here, float32 there: a robot on the
            # line or two at one distance may fall to the other side)
            d_goal = w.task.targets - w.robots.pos
            dist = np.sqrt((d_goal ** 2).sum(-1))
            goal, obs = detour_goals(w.robots.pos, w.robots.v, d_goal, dist, 2.5, 1.5, 1.0)
            goal_ref, obs_ref = detour_goals_numpy(w.robots.pos, w.robots.v, d_goal, dist, 2.5, 1.5, 1.0)
            detour_same += int((np.isclose(goal, goal_ref, atol=1e-4).all(-1) & (obs == obs_ref)).sum())
            detour_total += obs.size
        if terrain == "steep" and k % 10 == 0:
            v_nf, om_nf = safe_control(*args[:-1], no_floor)
            floor_acts += int((~np.isclose(v, v_nf, atol=1e-5) | ~np.isclose(om, om_nf, atol=1e-5)).sum())
        agree = np.isclose(v, v_ref, atol=1e-5) & np.isclose(om, om_ref, atol=1e-5)
        same += int(agree.sum())
        total += agree.size
        world.advance(policy.act_batch(world))
    # float64 margins here, float32 there: near the floor a candidate may fall either side
    assert same / total >= (0.99 if terrain == "steep" else 0.995), f"{same} of {total} commands agree"
    assert terrain != "steep" or floor_acts > 0  # the margin floor changed some commands there
    assert detour_same / detour_total >= 0.98, f"{detour_same} of {detour_total} detours agree"
    assert (world.task.phase >= 1).any()  # the states included path following


def _mission_topples(variant: str, seed: int) -> int:
    """Robots toppled over 8 missions (start seeds of reset seed 0) with every robot driven
    by ``variant``, on a procedural field of 99th-percentile slope 24 degrees."""
    from baselines.benchmark import scripted
    from undulating_marl.envs.tasks import task_settings
    from undulating_marl.envs.vector import FormationVecEnv

    settings = {**task_settings("mission_steep", "train"), "terrain": "procedural",
                "terrain_params": {"seed": seed, "steepness": 24.0}}
    vec = FormationVecEnv(8, **settings)
    act = scripted(variant)
    obs, _ = vec.reset(seed=0)
    toppled, done = 0, np.zeros(8, bool)
    while not done.all():
        obs, _, _, _, info = vec.step(act(vec, obs))
        toppled += int(info["terms"]["toppled"][~done].sum())
        done |= info["_final"]
    return toppled


def test_the_margin_floor_keeps_robots_upright_where_least_tilt_tips_them():
    """Four procedural fields of slope 24 degrees with mission_steep's settings (not a
    split, and no held-out seed: tuning is allowed here) where paper topples robots: safe
    keeps every robot on its wheels on each, and the same controller without the floor
    does not. Which fields tip which controller moves with rounding (until formation_v2
    this used four of mission_steep's train fields; since formation_v3 two fields per
    controller), so the claim is over the four: on at least two of them."""
    from undulating_marl.policies.registry import register_variant

    seeds = range(4)
    assert sum(_mission_topples("paper", seed) >= 1 for seed in seeds) >= 2
    assert all(_mission_topples("safe", seed) == 0 for seed in seeds)
    register_variant("_safe_no_floor", dataclasses.replace(CONTROLLER_VARIANTS["safe"], margin_floor=None))
    try:
        assert sum(_mission_topples("_safe_no_floor", seed) >= 1 for seed in seeds) >= 2
    finally:
        del CONTROLLER_VARIANTS["_safe_no_floor"]


def test_the_look_aheads_margin_is_the_cores():
    from undulating_marl.core._formulas import motion_constants
    from undulating_marl.core.robot import RobotConfig, _pose
    from undulating_marl.policies.safe import _margin

    robot = RobotConfig()
    rc = np.append(motion_constants(robot, None, None, np.float64), -1.0)  # -1: never skip
    rng = np.random.default_rng(0)
    grad, psi = rng.normal(0, 0.6, (500, 2)), rng.uniform(-np.pi, np.pi, 500)
    core = _pose(psi, grad[:, 0], grad[:, 1], np.zeros(500, bool), robot).margin
    mine = [_margin(g[0], g[1], np.cos(p), np.sin(p), rc) for g, p in zip(grad, psi, strict=True)]
    np.testing.assert_allclose(mine, core, atol=1e-12)
    assert (core < 0.2).sum() > 50  # the slopes include steep ones
    # where it skips the margin (ground flatter than _flat_enough's bound), no heading is
    # below the floor: checked on 72 headings x slopes up to the bound
    from undulating_marl.policies.safe import _flat_enough

    g_max = np.sqrt(_flat_enough(robot, 0.2))
    psi = np.linspace(-np.pi, np.pi, 720)
    for g in np.linspace(0.0, g_max, 25):
        for direction in (0.0, 0.7, 2.0):
            gx, gy = g * np.cos(direction), g * np.sin(direction)
            assert _pose(psi, np.full(720, gx), np.full(720, gy), np.zeros(720, bool), robot).margin.min() >= 0.2


def test_a_pair_already_too_close_may_turn_away_but_not_close_in():
    pos = np.array([[[0.0, 0.0], [2.4, 0.0]]])  # closer than D = 2.5: h0 < 0
    vel = np.zeros_like(pos)
    # robot 0: stand (turn in place), 0.5 m further in, 0.5 m away
    pred = np.array([[[[0.0, 0.0], [0.5, 0.0], [-0.5, 0.0]], [[2.4, 0.0]] * 3]])
    safe, _ = barrier_safe(pred, pos, vel, 1.0, spacing=2.5, gamma=0.5)
    assert safe[0, 0].tolist() == [True, False, True]


def test_switchback_turns_a_goal_up_a_steep_slope_to_the_cap_and_leaves_the_rest():
    cap = 0.22
    g = np.array([0.5, 0.0])  # theta straight up: 0.447 > cap
    pos = np.zeros((1, 6, 2))
    grad = np.broadcast_to(g, (1, 6, 2)).copy()
    grad[0, 5] = [0.1, 0.0]  # flatter than the cap: any bearing tilts less
    d_goal = np.array([[[10.0, 1.0], [10.0, -1.0], [-10.0, 0.5], [0.0, 10.0], [10.0, 0.1], [10.0, 0.0]]])
    psi = np.array([[0.3, -0.3, np.pi, 0.0, -1.0, 0.0]])
    out = switchback_goals(pos, psi, grad, d_goal, cap)
    d = out - pos
    np.testing.assert_allclose(np.hypot(d[..., 0], d[..., 1]), np.hypot(d_goal[..., 0], d_goal[..., 1]))
    th = theta_at(grad, np.arctan2(d[..., 1], d[..., 0]))
    np.testing.assert_allclose(th[0, :3], cap, rtol=1e-9)  # up (either side) and down: on the cone's edge
    assert d[0, 0, 1] > 0 and d[0, 1, 1] < 0  # the side of the goal (and heading)
    np.testing.assert_allclose(d[0, 3], d_goal[0, 3])  # across the slope: unchanged
    assert d[0, 4, 1] < 0  # goal just left of the axis, heading on the right leg: holds the right leg
    assert th[0, 4] == pytest.approx(cap)
    np.testing.assert_allclose(d[0, 5], d_goal[0, 5])  # flat enough: unchanged


def test_tilt_triggers_give_the_leader_its_own_trigger_and_slack():
    cfg = CONTROLLER_VARIANTS["safe"]
    trig, slack = tilt_triggers(cfg, 2, 3)
    assert trig.tolist() == [cfg.leader_tilt_trigger, cfg.tilt_trigger, cfg.tilt_trigger] * 2
    assert slack.tolist() == [cfg.leader_trigger_slack, cfg.trigger_slack, cfg.trigger_slack] * 2
    off, _ = tilt_triggers(dataclasses.replace(cfg, tilt_trigger=None, leader_tilt_trigger=None), 1, 2)
    assert np.isinf(off).all()


def test_a_robot_over_its_tilt_trigger_gives_up_progress_for_a_flatter_command():
    """One robot at the origin facing its goal 10 m ahead (+x); candidates: straight on
    (full progress, worst theta 0.3), a slight turn (0.8 of the progress, 0.1), standing."""
    fx = np.array([[1.0, 0.8, 0.0]])
    fy = np.array([[0.0, 0.05, 0.0]])
    fc, fs = np.ones((1, 3)), np.zeros((1, 3))
    worst = np.array([[0.3, 0.1, 0.05]])
    safe = np.ones((1, 3), dtype=bool)
    args = (fx, fy, fc, fs, worst, safe, np.zeros((1, 3)), np.array([10.0]), np.array([0.0]), np.array([0.0]),
            np.array([0.0]), np.array([0.0]), np.array([1.0]), np.array([0.0]))

    def pick(trigger: float, hot: float) -> int:
        out, blocked = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.bool_)
        _choose(*args, np.array([trigger]), np.array([hot]), np.ones(1, dtype=np.bool_), 1.0, 0.25, 0.5, out,
                blocked)
        return int(out[0])

    assert pick(np.inf, 0.7) == 0  # no slack while following: the most useful
    assert pick(0.2, 0.7) == 1  # over the trigger: the flatter one within 0.7 of the gain
    assert pick(0.35, 0.7) == 0  # under it: unchanged
    assert pick(0.2, 0.1) == 0  # too little slack to reach the flatter one


def test_a_robot_with_nothing_safe_keeps_the_barrier_high_only_among_upright_candidates():
    """The fallback of the barrier (no candidate safe) must not tip the robot over: the
    candidate of largest barrier value below the margin floor is not taken (found on a
    mission_steep train field, where a robot hemmed in by the waiting leader toppled
    turning in place)."""
    safe = np.zeros((2, 3), dtype=bool)
    low = np.array([[0.5, -0.1, 0.3], [0.1, -0.1, 0.05]])
    slack = np.array([[1.0, 5.0, 2.0], [1.0, 5.0, 2.0]])
    _stable(safe, low, 0.2, slack)
    assert not safe.any()
    assert slack[0].tolist() == [1.0, -np.inf, 2.0]  # the tipping one is out; argmax is now upright
    assert slack[1].tolist() == [1.0, -np.inf, -np.inf]  # none above the floor: the highest margin only


def test_goals_and_speeds_turn_every_gathering_follower_to_its_switchback():
    """goals_and_speeds applies switchback_goals to the gathering followers only where the
    ground is steeper than the cap; the result is the function's on all of them."""
    from undulating_marl.core.guidance import steering_goals
    from undulating_marl.policies.safe import goals_and_speeds

    venv = FormationVecEnv(8, controlled="all", terrain="procedural",
                           terrain_params={"seed": 11, "steepness": 26.0})
    world = World(venv.config, batch=8)
    world.reset(seed=3)
    cfg = CONTROLLER_VARIANTS["safe"]
    w = world
    for _ in range(5):
        out = goals_and_speeds(w.robots, w.task, w.robot_cfg, w.sim, w.task_cfg, cfg)
        goals, has = steering_goals(w.robots, w.task, w.task_cfg)
        want = switchback_goals(w.robots.pos, w.robots.psi, w.robots.grad, goals - w.robots.pos, cfg.switchback)
        turn = has.copy()
        turn[:, 0] = False
        expect = np.where(turn[..., None], want, goals)
        assert np.array_equal(out.goals, expect)
        assert (out.goals != goals).any()  # some follower is on a steep flank here
        off = goals_and_speeds(w.robots, w.task, w.robot_cfg, w.sim, w.task_cfg,
                               dataclasses.replace(cfg, switchback=None))
        assert np.array_equal(off.goals, goals)
        world.advance(ScriptedPolicy(venv, "safe").act_batch(world))


# ------------------------------------------------------------------ threads
def _safe_args(venv):
    w = venv.world
    return (w.robots, w.task, w.terrain, w.robot_cfg, w.sim, w.task_cfg, CONTROLLER_VARIANTS["safe"])


@pytest.mark.parametrize("terrain", ["hills", "bank"])
def test_a_batch_split_over_threads_takes_the_same_commands_to_the_bit(terrain):
    """Parts of consecutive environments on the pool's threads against the whole batch on
    this one, over a mission (gathering, parking, path following); on a bank each part
    must query its own environments' fields (a wrong view raises on the first axis)."""
    from undulating_marl.policies.policies import commands_to_actions
    from undulating_marl.policies.safe import safe_control

    kwargs = {"terrain": "train", "terrain_params": {"size": 8}} if terrain == "bank" else {}
    venv = FormationVecEnv(12, controlled="all", kind="mission", max_cycles=400, **kwargs)
    venv.reset(seed=20007)
    if terrain == "bank":
        assert len(set(venv.world.current.field.tolist())) > 2
    following = False
    for k in range(400):
        following |= bool((venv.world.task.phase >= 1).any())
        whole = safe_control(*_safe_args(venv), threads=1)
        for threads in (2, 5, 40) if k % 4 == 0 else ():  # 40: more than environments, one each
            split = safe_control(*_safe_args(venv), threads=threads)
            for a, b in zip(whole, split, strict=True):
                assert a.dtype == b.dtype and a.shape == b.shape == (12, 10)
                np.testing.assert_array_equal(a, b)
        venv.step(commands_to_actions(venv.world, *whole))
    assert following


def test_large_batches_split_by_default_and_the_rest_stay_whole(monkeypatch):
    import numba

    from undulating_marl.policies import safe

    calls = []
    real_pool = safe._pool

    def spy(workers):
        calls.append(workers)
        return real_pool(workers)

    monkeypatch.setattr(safe, "_pool", spy)
    monkeypatch.setattr(numba, "get_num_threads", lambda: 2)
    venv = FormationVecEnv(4, controlled="all", max_cycles=5)
    venv.reset(seed=1)
    args = _safe_args(venv)
    monkeypatch.setattr(safe, "SPLIT_MIN_ROBOTS", 21)  # 40 robots: one part
    safe.safe_control(*args)
    assert calls == []
    monkeypatch.setattr(safe, "SPLIT_MIN_ROBOTS", 20)  # two parts of 20 robots
    split = safe.safe_control(*args)
    assert calls == [2]
    for a, b in zip(split, safe.safe_control(*args, threads=1), strict=True):
        np.testing.assert_array_equal(a, b)

    # from another thread the batch stays whole (the pool is the main thread's)
    import threading

    out = []
    t = threading.Thread(target=lambda: out.append(safe.safe_control(*args, threads=2)))
    t.start()
    t.join()
    assert calls == [2] and len(out) == 1
    np.testing.assert_array_equal(out[0][1], split[1])


def test_a_terrain_that_cannot_be_cut_by_environment_keeps_the_batch_whole(monkeypatch):
    from undulating_marl.core.terrain import Terrain
    from undulating_marl.policies import safe

    class PerEnvSlope(Terrain):  # a field per environment that overrides for_env only
        def __init__(self, slopes):
            self.slopes = np.asarray(slopes)
            self.bounds = um.core.terrain.FlatTerrain().bounds

        def evaluate(self, x, y):
            x, y = np.asarray(x), np.asarray(y)
            s = self.slopes.reshape((-1,) + (1,) * (x.ndim - 1)).astype(x.dtype)
            return s * x, np.broadcast_to(s, x.shape).copy(), np.zeros_like(y)

        def for_env(self, b):
            return PerEnvSlope(self.slopes[b:b + 1])

    venv = FormationVecEnv(4, controlled="all", max_cycles=5)
    venv.reset(seed=2)
    terrain = PerEnvSlope([0.0, 0.1, 0.2, 0.3])
    with pytest.raises(NotImplementedError, match="overrides for_env but not for_envs"):
        terrain.for_envs(0, 2)
    monkeypatch.setattr(safe, "_pool", lambda workers: pytest.fail("split a terrain it cannot cut"))
    w = venv.world
    v, om = safe.safe_control(w.robots, w.task, terrain, w.robot_cfg, w.sim, w.task_cfg,
                              CONTROLLER_VARIANTS["safe"], threads=2)
    assert v.shape == om.shape == (4, 10) and np.isfinite(v).all() and np.isfinite(om).all()


@pytest.mark.parametrize("threads", [0, -2, 1.5, True, "2"])
def test_bad_thread_counts_are_refused_by_name(threads):
    from undulating_marl.policies.safe import safe_control

    venv = FormationVecEnv(2, controlled="all", max_cycles=5)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="threads must be a positive integer or None"):
        safe_control(*_safe_args(venv), threads=threads)


def test_the_thread_pool_is_made_anew_in_a_forked_child_and_grows_on_demand(monkeypatch):
    from undulating_marl.policies import safe

    monkeypatch.setattr(safe, "_POOL", {})
    first = safe._pool(2)
    assert safe._pool(2) is first and safe._pool(1) is first
    bigger = safe._pool(3)
    assert bigger is not first and safe._pool(2) is bigger
    monkeypatch.setattr(safe.os, "getpid", lambda: -1)  # as in a child after fork
    child = safe._pool(2)
    assert child is not bigger
    assert child.submit(lambda: 7).result() == 7
