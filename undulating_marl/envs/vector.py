"""The batched environment: B environments of n robots stepped as one array operation.

:class:`FormationVecEnv` is the array-level interface that the SB3 adapter
(:mod:`undulating_marl.envs.sb3`) and the evaluation script build on. It uses the same
:class:`~undulating_marl.core.world.World` as the PettingZoo env (which is this with B = 1
and dicts), so a policy sees the same observations, rewards and dynamics in both.

Arrays are ``(B, n, ...)`` over all robots; with ``controlled="followers"`` the
leader's column is driven by the leader law and its action is ignored (``agent_mask``
says which columns are agents).

Episodes and autoreset
    An environment's episode ends when every robot in it has finished (task done,
    ``max_cycles`` reached, or every robot toppled/out with termination on). It is then
    reset at once inside :meth:`FormationVecEnv.step`: the returned observation is the
    first of the new episode, and ``infos["final_observation"]`` (B, n, obs) holds the
    last one of the old episode where ``infos["_final"]`` (B,) is True (Gymnasium's
    same-step autoreset). A robot that finishes before its team (toppled, with
    ``topple="terminate"``) stays frozen, earns reward 0 and keeps reporting its
    terminal observation until its environment resets; ``alive`` (B, n) says which
    robots are still in their episode. ``terminated``/``truncated`` (B, n) are True on
    the step a robot's episode ends.

Seeding
    ``reset(seed=s)`` seeds the batch's single generator; every start pose of every
    environment, and of every later automatic reset, is drawn from it in order, so a
    run is reproducible from ``s``. Environment 0 of a batch reset with seed ``s`` starts
    exactly like the PettingZoo env reset with seed ``s``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from undulating_marl.core import spaces
from undulating_marl.core._actions import check_continuous, check_discrete
from undulating_marl.core._validation import check_int
from undulating_marl.core.world import DISCRETE_ACTIONS, EnvConfig, World

__all__ = ["FormationVecEnv"]


def refuse_env_object(owner: str, value: Any) -> None:
    """``ValueError`` when a batched entry point is handed an env (a PettingZoo env or one
    of its wrappers) where it takes a batch size: it builds its own batch from settings,
    and a wrapper's per-agent Python reward would not reach it. The message says how to
    get the same reward instead."""
    if hasattr(value, "possible_agents") or hasattr(value, "step") and hasattr(value, "reset"):
        raise ValueError(
            f"{owner} takes a batch size and env settings, and builds its own batched env: it cannot run "
            f"{type(value).__name__}, a wrapped env (a reward wrapper's per-agent hook would not reach the batch). "
            "For your own reward term, register it with @undulating_marl.core.rewards.reward_term('name') and "
            f"give its weight in the settings: {owner}(num_envs, reward_weights={{'name': -0.1}}, ...) "
            "(docs/tutorials/extending.md); ReweightTerms' weights go in reward_weights the same way")


class FormationVecEnv:
    """B environments of one :class:`~undulating_marl.core.config.EnvConfig`; see the module docstring."""

    render_mode = None

    def __init__(self, num_envs: int = 64, config: EnvConfig | None = None, **settings: Any):
        refuse_env_object("FormationVecEnv", num_envs)
        self.config = EnvConfig.resolve(config, settings)
        self.num_envs = check_int("FormationVecEnv", "num_envs", num_envs, minimum=1)
        if self.config.terrain_randomize and num_envs > 1:
            raise ValueError("FormationVecEnv: terrain_randomize draws one terrain for the whole batch at "
                             "each reset; it needs num_envs=1 (or use the PettingZoo env)")
        self.world = World(self.config, batch=num_envs)
        self.n = self.config.n_robots
        self.agent_mask = np.ones(self.n, dtype=bool)
        if self.config.controlled == "followers":
            self.agent_mask[0] = False
        self.single_observation_space = spaces.observation_space(self.config)
        self.single_action_space = spaces.action_space(self.config)
        self.state_space = spaces.state_space(self.config)
        self.episode_returns = np.zeros((num_envs, self.n), dtype=np.float64)
        self.episode_lengths = np.zeros(num_envs, dtype=np.int64)
        # each robot's last observation before it left its episode (rows read only
        # for robots that have left; None before the first reset)
        self._obs: np.ndarray | None = None

    @property
    def alive(self) -> np.ndarray:
        """(B, n) robots still in their episode."""
        return self.world.alive

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every environment; returns observations (B, n, obs) and infos.
        ``options={"fields": (B,) indices}`` pins each environment's field of a terrain
        bank or split (else each draws its own; later resets always draw)."""
        fields = self.world.fields_option(options, "fields")
        self.world.reset(seed=seed, fields=fields)
        self.episode_returns[:] = 0.0
        self.episode_lengths[:] = 0
        obs = self.world.observations()
        self._obs = np.empty_like(obs)
        return obs, {"terms": self.world.last_terms, **self.world.measures()}

    def check_actions(self, actions: Any) -> np.ndarray:
        """Validate (B, n, 2) continuous or (B, n) discrete actions; ``ValueError`` names
        the first bad (environment, robot) and the expected shape."""
        shape = (self.num_envs, self.n)

        def name_of(idx: tuple[int, ...]) -> str:
            return f"env {idx[0]} robot_{idx[1]}"

        if self.config.action_type == "discrete":
            return check_discrete(actions, shape, len(DISCRETE_ACTIONS), name_of)
        return check_continuous(actions, (*shape, 2), name_of)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of every environment. Returns obs (B, n, obs), rewards (B, n)
        float32, terminated and truncated (B, n) bool, and infos (arrays: ``terms``
        by name (B, n), ``P``, ``Q``, ``phase``, ``waypoint`` (B,), and at episode ends
        ``final_observation``, ``_final``, ``episode_return`` (B, n), ``episode_length``
        (B,), ``episode_terminated`` (B, n: the robot's episode ended by termination,
        not the time limit), ``final_state`` (B, state_size: the global state before the
        reset), ``final_measures`` and ``steps_to_formation``, with
        ``_final`` (B,) saying which environments ended)."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        w = self.world
        acts = self.check_actions(actions)
        rewards, terms, term, trunc, was_alive = w.advance(acts)
        rewards = rewards.astype(np.float32, copy=False)
        obs = w.observations()
        # a robot that has finished keeps its terminal observation
        if not was_alive.all():
            obs[~was_alive] = self._obs[~was_alive]
        left = was_alive & ~w.alive
        if left.any():  # kept apart from the array handed out, which the caller may change
            self._obs[left] = obs[left]
        self.episode_returns += rewards
        self.episode_lengths += 1
        infos: dict[str, Any] = {"terms": terms, **w.measures()}
        ended = ~w.alive.any(axis=1)
        infos["_final"] = ended
        if ended.any():
            infos["final_observation"] = obs.copy()
            infos["episode_return"] = self.episode_returns.copy()
            infos["episode_length"] = self.episode_lengths.copy()
            infos["final_measures"] = {k: v.copy() for k, v in infos.items() if k in ("P", "Q", "phase", "waypoint")}
            infos["steps_to_formation"] = w.task.steps_to_formation.copy()
            infos["episode_terminated"] = w.terminated.copy()
            infos["final_state"] = w.state()  # (B, state_size): the last global state, for a critic's bootstrap
            w.reset(envs=ended)
            fresh = w.observations()
            obs[ended] = fresh[ended]
            self.episode_returns[ended] = 0.0
            self.episode_lengths[ended] = 0
        return obs, rewards, term, trunc, infos

    def set_difficulty(self, difficulty: float) -> None:
        """Curriculum knob of a terrain bank: each environment's next reset draws its
        field among those of difficulty at most ``difficulty`` (see
        :meth:`undulating_marl.core.world.World.set_difficulty`). From SB3:
        ``vec_env.env_method("set_difficulty", d)``."""
        self.world.set_difficulty(difficulty)

    def state(self) -> np.ndarray:
        """(B, state_size) global state."""
        return self.world.state()

    @property
    def observation_space(self) -> gymnasium.spaces.Box:
        """Batched space (B, n, obs)."""
        s = self.single_observation_space
        return gymnasium.spaces.Box(np.broadcast_to(s.low, (self.num_envs, self.n) + s.shape),
                                    np.broadcast_to(s.high, (self.num_envs, self.n) + s.shape), dtype=s.dtype)

    def close(self) -> None:
        pass
