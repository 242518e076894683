"""A truly batched Gymnasium ``VectorEnv`` of the centralised env, from the batched core.

    import gymnasium, undulating_marl
    envs = gymnasium.make_vec("UndulatingFormation-v3", num_envs=1024)   # this class
    obs, infos = envs.reset(seed=0)                # (1024, 9 * obs_size)

``gymnasium.make_vec`` uses it whenever ``vectorization_mode`` is left out (or is
``"vector_entry_point"``); ``"sync"``/``"async"`` still give Gymnasium's own copies of
:class:`~undulating_marl.envs.gymnasium_env.CentralisedFormationEnv`. Each sub-env is
that env (same observation, action, reward and episode end), but all B of them are one
:class:`~undulating_marl.core.world.World` stepped as one array operation, not B
Python envs.

Autoreset is ``SAME_STEP`` (``metadata["autoreset_mode"]``): an environment whose
episode ends is reset in the same ``step``; the observation returned is its new
episode's first, and ``infos["final_obs"]`` / ``infos["final_info"]`` (with the masks
``infos["_final_obs"]`` / ``infos["_final_info"]``) hold the last one, as Gymnasium's
own vector envs do in that mode. Infos also carry, per environment, the team means of
every reward term (``infos["reward_terms"][name]``) and ``P``, ``Q``, ``phase``,
``waypoint``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from undulating_marl.core._actions import check_continuous, check_discrete
from undulating_marl.core.config import DISCRETE_ACTIONS, EnvConfig
from undulating_marl.core.task import DONE
from undulating_marl.core.world import World
from undulating_marl.envs.gymnasium_env import centralised_spaces

__all__ = ["CentralisedFormationVectorEnv"]


class CentralisedFormationVectorEnv(VectorEnv):
    """``num_envs`` centralised formation envs as one batched world (module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 16, config: EnvConfig | None = None, **settings: Any):
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.config = EnvConfig.resolve(config, settings)
        self.num_envs = num_envs
        self.world = World(self.config, batch=num_envs)
        self.cols, self.single_observation_space, self.single_action_space = centralised_spaces(self.config)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)
        self._started = False

    def _obs(self, full: np.ndarray) -> np.ndarray:
        return full[:, self.cols].reshape(self.num_envs, -1)

    def _infos(self) -> dict[str, Any]:
        w = self.world
        alive = w.alive[:, self.cols]
        weight = np.where(alive.any(axis=1, keepdims=True), alive, True).astype(np.float64)
        weight /= weight.sum(axis=1, keepdims=True)
        terms = {k: (w.last_terms[k][:, self.cols] * weight).sum(axis=1) for k in w.term_names}
        return {"reward_terms": terms, **w.measures()}

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if isinstance(seed, (list, tuple)):  # Gymnasium may pass one seed per env: the first seeds the batch
            seed = seed[0] if seed else None
        # options={"fields": (num_envs,) integers} pins each environment's field of a bank
        fields = self.world.fields_option(options, "fields")
        self.world.reset(seed=seed, fields=fields)
        self._started = True
        return self._obs(self.world.observations()), self._infos()

    def step(self, actions: Any):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        b, k, n = self.num_envs, len(self.cols), self.config.n_robots

        def name_of(idx: tuple[int, ...]) -> str:
            return f"env {idx[0]} robot_{int(self.cols[idx[1]])}"

        if self.config.action_type == "discrete":
            a = check_discrete(actions, (b, k), len(DISCRETE_ACTIONS), name_of)
            full: np.ndarray = np.zeros((b, n), dtype=np.intp)
        else:
            try:
                flat = np.asarray(actions, dtype=np.float32)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"actions must be numeric of shape ({b}, {2 * k})") from exc
            if flat.shape != (b, 2 * k):
                raise ValueError(f"actions must have shape ({b}, {2 * k}): (v, omega) of each of the {k} robots "
                                 f"of each environment, got {flat.shape}")
            a = check_continuous(flat.reshape(b, k, 2), (b, k, 2), name_of)
            full = np.zeros((b, n, 2), dtype=np.float32)
        full[:, self.cols] = a
        w = self.world
        rewards, _, _, _, was_alive = w.advance(full)
        live = was_alive[:, self.cols]
        count = live.sum(axis=1)
        reward = np.where(count > 0, (rewards[:, self.cols] * live).sum(axis=1) / np.maximum(count, 1), 0.0)
        ended = ~w.alive[:, self.cols].any(axis=1)
        terminated = ended & (w.terminated[:, self.cols].all(axis=1) | (w.task.phase == DONE))
        truncated = ended & ~terminated
        obs = self._obs(w.observations())
        infos = self._infos()
        if ended.any():
            infos["final_obs"] = obs.copy()
            infos["_final_obs"] = ended.copy()
            infos["final_info"] = {key: (dict(val) if isinstance(val, dict) else val.copy())
                                   for key, val in infos.items() if key not in ("final_obs", "_final_obs")}
            infos["_final_info"] = ended.copy()
            w.reset(envs=ended)
            obs[ended] = self._obs(w.observations())[ended]
            # Gymnasium's SAME_STEP convention: an ended environment's entries describe the
            # episode that just started, as its obs does; the finished one's are in final_info
            fresh = self._infos()
            for key, val in fresh.items():
                if isinstance(val, dict):
                    infos[key] = {k: np.where(ended, v, infos[key][k]) for k, v in val.items()}
                else:
                    infos[key] = np.where(ended, val, infos[key])
        return obs, reward.astype(np.float64), terminated, truncated, infos
