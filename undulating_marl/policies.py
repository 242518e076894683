"""Policies that drive the env through its public interface.

:class:`ScriptedPolicy` is the paper's controller as a policy: called with the env's
observations it returns an action for every live agent, in the env's action space,
like a learned policy would. It reads the privileged world state (``env.world``) that a
scripted baseline may use, and computes commands with :func:`controller.control`; the
env alone advances the simulation. :class:`RandomPolicy` samples the action spaces.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from undulating_marl.controller import ControllerConfig, control, controller_variant
from undulating_marl.world import DISCRETE_ACTIONS, World

__all__ = ["ScriptedPolicy", "RandomPolicy", "commands_to_actions"]


def commands_to_actions(world: World, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Physical commands (B, n) -> env actions: (B, n, 2) in [-1, 1], or (B, n) discrete
    (nearest entry of ``DISCRETE_ACTIONS``)."""
    rc = world.robot_cfg
    a = np.stack([v / rc.v_max, omega / rc.omega_max], axis=-1).astype(np.float32)
    a = np.clip(a, -1.0, 1.0)
    if world.config.action_type == "discrete":
        d = ((a[..., None, :] - DISCRETE_ACTIONS) ** 2).sum(-1)
        return np.argmin(d, axis=-1)
    return a


class ScriptedPolicy:
    """The paper's controller (or a named variant) as a policy for a FormationEnv."""

    def __init__(self, env: Any, variant: str | ControllerConfig = "paper"):
        self.env = getattr(env, "unwrapped", env)
        self.config = controller_variant(variant) if isinstance(variant, str) else variant
        self.name = variant if isinstance(variant, str) else "custom"

    def act_batch(self, world: World) -> np.ndarray:
        """Actions for every robot of every environment of ``world``."""
        v, w = control(world.robots, world.task, world.terrain, world.robot_cfg, world.sim,
                       world.task_cfg, self.config)
        return commands_to_actions(world, v, w)

    def __call__(self, observations: dict[str, np.ndarray], infos: dict | None = None) -> dict[str, Any]:
        acts = self.act_batch(self.env.world)[0]
        index = self.env._index
        if self.env.config.action_type == "discrete":
            return {a: int(acts[index[a]]) for a in observations}
        return {a: acts[index[a]].copy() for a in observations}


class RandomPolicy:
    """Uniform samples of each agent's action space (seeded)."""

    name = "random"

    def __init__(self, env: Any, seed: int | None = None):
        self.env = getattr(env, "unwrapped", env)
        self.rng = np.random.default_rng(seed)

    def __call__(self, observations: dict[str, np.ndarray], infos: dict | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for a in observations:
            space = self.env.action_space(a)
            if hasattr(space, "n"):
                out[a] = int(self.rng.integers(space.n))
            else:
                out[a] = self.rng.uniform(-1, 1, space.shape).astype(np.float32)
        return out
