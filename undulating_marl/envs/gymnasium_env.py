"""A single-agent Gymnasium env: one centralised controller drives every robot.

Registered on import of :mod:`undulating_marl` as ``"UndulatingFormation-v3"``::

    import gymnasium, undulating_marl
    env = gymnasium.make("UndulatingFormation-v3", n_robots=5, kind="mission")

Settings are the fields of :class:`~undulating_marl.core.config.EnvConfig` and its
shorthands (see ``EnvConfig.from_settings``; unknown ones raise ``ValueError``).

* Observation: the controlled robots' egocentric observations (the PettingZoo env's,
  see :mod:`undulating_marl.core.observations`) concatenated in robot order, ``Box`` of
  ``n_controlled * obs_size``.
* Action: ``Box(-1, 1, (n_controlled * 2,))``, (v, omega) per robot in order, or
  ``MultiDiscrete([9] * n_controlled)`` with ``action_type="discrete"``.
* Reward: the mean over the robots still in the episode of their rewards (the
  weighted named terms); ``info["reward_terms"]`` has the team means of each term,
  and ``P``, ``Q``, ``phase`` and ``waypoint``.
* Episode end: when every robot has finished. ``terminated`` when the task is done or
  every robot terminated (toppled or out, with termination on); ``truncated`` at
  ``max_cycles``. A robot that finishes early is frozen and contributes nothing.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from undulating_marl.core import spaces
from undulating_marl.core._actions import check_continuous, check_discrete
from undulating_marl.core.task import DONE
from undulating_marl.core.world import DISCRETE_ACTIONS, EnvConfig, World
from undulating_marl.envs.rendering import RenderMixin

__all__ = ["CentralisedFormationEnv", "ENV_ID", "PETTINGZOO_ID"]

ENV_ID = "UndulatingFormation-v3"


def centralised_spaces(config: EnvConfig) -> tuple[np.ndarray, gymnasium.spaces.Box, gymnasium.Space]:
    """The controlled robots' columns and the centralised env's observation and action
    spaces (see the module docstring); the batched VectorEnv's single spaces too."""
    cols = np.arange(1 if config.controlled == "followers" else 0, config.n_robots)
    space = spaces.observation_space(config)
    k = len(cols)
    obs = gymnasium.spaces.Box(np.tile(space.low, k), np.tile(space.high, k), dtype=np.float32)
    if config.action_type == "discrete":
        act: gymnasium.Space = gymnasium.spaces.MultiDiscrete([len(DISCRETE_ACTIONS)] * k)
    else:
        act = gymnasium.spaces.Box(-1.0, 1.0, (2 * k,), np.float32)
    return cols, obs, act


class CentralisedFormationEnv(RenderMixin, gymnasium.Env):
    """See the module docstring."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, config: EnvConfig | None = None, **settings: Any):
        self._set_render_mode(render_mode)
        self.config = EnvConfig.resolve(config, settings)
        self.world = World(self.config, batch=1)
        self.cols, self.observation_space, self.action_space = centralised_spaces(self.config)
        self._done = True

    def _obs(self) -> np.ndarray:
        return self.world.observations()[0, self.cols].reshape(-1)

    def _info(self) -> dict[str, Any]:
        w = self.world
        alive = w.alive[0, self.cols]
        idx = self.cols[alive] if alive.any() else self.cols
        terms = {k: float(w.last_terms[k][0, idx].mean()) for k in w.term_names}
        return {"reward_terms": terms, **w.measures_of(0)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # options={"field": k} pins field k of a bank; any other key is refused
        fields = self.world.fields_option(options, "field")
        self.world.reset(seed=seed, fields=fields)  # seed=None continues the world's stream
        self._done = False
        if self.render_mode == "human":
            self.render()
        return self._obs(), self._info()

    def step(self, action: Any):
        if self._done:
            raise RuntimeError("call reset() before step(), and again after the episode ended")
        k = len(self.cols)
        w = self.world

        def name_of(idx: tuple[int, ...]) -> str:
            return f"robot_{int(self.cols[idx[0]])}"

        if self.config.action_type == "discrete":
            a = check_discrete(action, (k,), len(DISCRETE_ACTIONS), name_of)
            full = np.zeros((1, self.config.n_robots), dtype=np.intp)
            full[0, self.cols] = a
        else:
            try:
                flat = np.asarray(action, dtype=np.float32)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"action must be numeric of shape ({2 * k},)") from exc
            if flat.shape != (2 * k,):
                raise ValueError(f"action must have shape ({2 * k},): (v, omega) of each of the {k} robots, "
                                 f"got {flat.shape}")
            a = check_continuous(flat.reshape(k, 2), (k, 2), name_of)
            full = np.zeros((1, self.config.n_robots, 2), dtype=np.float32)
            full[0, self.cols] = a
        rewards, _, _, _, was_alive = w.advance(full)
        live = was_alive[0, self.cols]
        reward = float(rewards[0, self.cols][live].mean()) if live.any() else 0.0
        ended = not w.alive[0, self.cols].any()
        terminated = ended and bool(w.terminated[0, self.cols].all() or w.task.phase[0] == DONE)
        truncated = ended and not terminated
        self._done = ended
        obs, info = self._obs(), self._info()
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info


#: The env's ids in PettingZoo's own registry (``pettingzoo.make("parallel", ...)``).
PETTINGZOO_ID = "undulating_marl/Formation-v3"


def register() -> None:
    """Register ``UndulatingFormation-v3`` with Gymnasium (``gymnasium.make``, and
    ``gymnasium.make_vec``, whose default is the batched
    :class:`~undulating_marl.envs.gymnasium_vector.CentralisedFormationVectorEnv`), and
    ``undulating_marl/Formation-v3`` with PettingZoo's registry where it has one
    (1.28: ``pettingzoo.make("parallel" | "aec", id, **settings)``). Idempotent."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="undulating_marl.envs.gymnasium_env:CentralisedFormationEnv",
                           vector_entry_point="undulating_marl.envs.gymnasium_vector:CentralisedFormationVectorEnv")
    import pettingzoo

    if hasattr(pettingzoo, "register") and hasattr(pettingzoo, "parallel_registry"):
        if PETTINGZOO_ID not in pettingzoo.parallel_registry:
            pettingzoo.register("parallel", PETTINGZOO_ID, entry_point="undulating_marl.envs.formation_v3:parallel_env")
        if PETTINGZOO_ID not in pettingzoo.aec_registry:
            pettingzoo.register("aec", PETTINGZOO_ID, entry_point="undulating_marl.envs.formation_v3:env")
