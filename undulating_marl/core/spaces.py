"""The Gymnasium spaces of one robot and of the global state, from the config alone.

Every entry point (the PettingZoo env, the vector env, the SB3 adapter, the Gymnasium
env) takes its spaces from here, so they agree by construction and none has to build
another env to read them. The observation's bounds come from the layout table
(:mod:`undulating_marl.core.observations`).
"""

from __future__ import annotations

import gymnasium
import numpy as np

from undulating_marl.core import observations as obs_layout
from undulating_marl.core.world import DISCRETE_ACTIONS, EnvConfig

__all__ = ["observation_space", "action_space", "state_space"]


def observation_space(config: EnvConfig) -> gymnasium.spaces.Box:
    """One robot's observation: ``Box`` of ``config.obs_size`` with the layout's bounds."""
    low, high = obs_layout.bounds(config.n_neighbours, config.heightmap_patch, config.observed_slots,
                                  config.observes_role)
    return gymnasium.spaces.Box(low, high, dtype=np.float32)


def action_space(config: EnvConfig) -> gymnasium.Space:
    """One robot's action: ``Box(-1, 1, (2,))`` read by the robot model, or
    ``Discrete(9)`` entries of ``world.DISCRETE_ACTIONS``."""
    if config.action_type == "discrete":
        return gymnasium.spaces.Discrete(len(DISCRETE_ACTIONS))
    return gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)


def state_space(config: EnvConfig) -> gymnasium.spaces.Box:
    """The global state of one environment (``World.state``), for centralised critics."""
    return gymnasium.spaces.Box(-1.0, 1.0, (config.state_size,), np.float32)
