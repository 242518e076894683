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
