"""Start poses: spaced, stable for every heading, reproducible, refused clearly."""

import numpy as np
import pytest

from undulating_marl.core.robot import RobotConfig, SimConfig, worst_margin
from undulating_marl.core.starts import sample_starts
from undulating_marl.core.terrain import ProceduralTerrain, SlopeTerrain


def test_starts_are_spaced_stable_and_reproducible():
    terrain, rc, sim = ProceduralTerrain(seed=3, steepness=40.0), RobotConfig(), SimConfig()
    pos, psi = sample_starts(np.random.default_rng(5), 4, 10, terrain, rc, sim, 150.0, 0.3)
    assert pos.shape == (4, 10, 2) and psi.shape == (4, 10)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1) + np.eye(10) * 1e9
    assert d.min() >= 3.0 * rc.body_radius
    _, hx, hy = terrain.evaluate(pos[..., 0], pos[..., 1])
    assert (worst_margin(np.stack([hx, hy], -1), rc) >= 0.3).all()
    again = sample_starts(np.random.default_rng(5), 4, 10, terrain, rc, sim, 150.0, 0.3)
    np.testing.assert_array_equal(pos, again[0])
    one = sample_starts(np.random.default_rng(5), 1, 10, terrain, rc, sim, 150.0, 0.3)
    np.testing.assert_array_equal(one[0][0], pos[0])  # env 0 of a batch starts like a single env


def test_too_steep_or_too_small_is_a_clear_error():
    rc, sim = RobotConfig(), SimConfig()
    with pytest.raises(ValueError, match="too steep to start on"):
        sample_starts(np.random.default_rng(0), 1, 5, SlopeTerrain(slope_x=0.9), rc, sim, 60.0, 0.3)
    with pytest.raises(ValueError, match="raise start_spread"):
        sample_starts(np.random.default_rng(0), 1, 30, SlopeTerrain(slope_x=0.0), rc, sim, 6.0, 0.3)
