"""The observation layout table is what the env observes: size, bounds, meaning."""

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core import observations as obs


@pytest.mark.parametrize("k, m", [(4, 0), (0, 0), (7, 3)])
def test_size_and_bounds_come_from_the_table(k, m):
    env = um.parallel_env(n_neighbours=k, heightmap_patch=m, max_cycles=3)
    space = env.observation_space("robot_1")
    low, high = obs.bounds(k, m)
    assert space.shape == (obs.size(k, m),) == (env.config.obs_size,)
    np.testing.assert_array_equal(space.low, low)
    np.testing.assert_array_equal(space.high, high)
    lay = obs.layout(k, m)
    assert lay["patch"][0].stop == obs.size(k, m) and lay["neighbours"][0].stop - lay["neighbours"][0].start == 3 * k


def test_each_named_part_holds_its_quantity():
    env = um.parallel_env(max_cycles=5, terrain="sinusoid")
    o, _ = env.reset(seed=0)
    o, *_ = env.step({a: np.array([1.0, 0.5], np.float32) for a in env.agents})
    w = env.world
    x = o["robot_3"]
    p = w.pose
    assert x[obs.index("pitch")] == p.pitch[0, 3] and x[obs.index("theta")] == p.theta[0, 3]
    assert x[obs.index("margin")] == p.margin[0, 3]
    assert x[obs.index("speed")] == pytest.approx(float(w.robots.v[0, 3]) / w.robot_cfg.v_max)
    phase = x[obs.index("phase"):obs.index("phase") + 3]
    assert phase.tolist() == [1.0, 0.0, 0.0]  # gathering


def test_the_table_documents_every_part():
    text = obs.table(4, 2)
    for f in obs.FIELDS:
        assert f"``{f.name}``" in text
    assert obs.table() in obs.__doc__  # the module's documentation is generated from the table


@pytest.mark.parametrize("settings", [{}, {"heightmap_patch": 3}, {"self_allocation": True}])
def test_the_leader_is_told_it_leads_where_it_is_an_agent(settings):
    """With controlled="all" one policy may drive every robot: the ``role`` entry (after the
    patch, before the slots) is 1 for robot 0 and 0 for the others, in the space's bounds;
    with a scripted leader there is no such entry."""
    env = um.parallel_env(controlled="all", max_cycles=4, **settings)
    cfg = env.config
    assert cfg.observes_role
    lay = obs.layout(cfg.n_neighbours, cfg.heightmap_patch, cfg.observed_slots, True)
    col = lay["role"][0].start
    assert lay["role"][0].stop == col + 1 == lay["slots"][0].start
    o, _ = env.reset(seed=0)
    for _ in range(2):
        assert o["robot_0"][col] == 1.0 and all(o[a][col] == 0.0 for a in env.agents if a != "robot_0")
        assert all(env.observation_space(a).contains(o[a]) for a in env.agents)
        o, *_ = env.step({a: np.array([0.5, 0.2], np.float32) for a in env.agents})
    plain = um.parallel_env(max_cycles=4, **settings).config
    assert not plain.observes_role and plain.obs_size == cfg.obs_size - 1
    assert obs.layout(plain.n_neighbours, plain.heightmap_patch, plain.observed_slots)["role"][0].stop == \
        obs.layout(plain.n_neighbours, plain.heightmap_patch, plain.observed_slots)["role"][0].start
