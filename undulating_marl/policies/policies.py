"""Policies that drive the env through its public interface.

Every policy here is a :class:`Policy`: called with the env's observation dict it
returns one action for each agent in ``env.agents``, the agents still in their episode,
in the env's action space, like a learned policy would. The observation dict returned
by ``env.step`` still holds the agents whose episode ended on that step (PettingZoo's
contract); a policy must not answer for them, and the env refuses actions for them.

* :class:`ScriptedPolicy`: the paper's controller (or a named variant). It reads the
  privileged world state (``env.world``) that a scripted baseline may use and computes
  commands with :func:`~undulating_marl.policies.registry.control`; the env alone advances the simulation.
* :class:`RandomPolicy`: uniform samples of each live agent's action space (seeded).
* :class:`SB3Policy`: a saved Stable-Baselines3 model acting deterministically on each
  robot's own observation. **Loading a model file unpickles it, which runs code that
  the file holds: load only models you trust.**
* ``undulating_marl.integrations.rllib.RLlibPolicy``: an RLlib checkpoint (same warning).

:func:`undulating_marl.tools.measures.make_policy` builds any of them from a name
(it is a tool: it also knows the RLlib policy of the integrations layer).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from undulating_marl.core.world import DISCRETE_ACTIONS, World
from undulating_marl.policies.registry import ControllerConfig, control, controller_variant

__all__ = ["Policy", "ScriptedPolicy", "RandomPolicy", "SB3Policy", "commands_to_actions", "TRUST_WARNING"]

#: Said wherever a model file is loaded (README, ``--help``, docstrings).
TRUST_WARNING = ("loading an SB3 model (.zip) or an RLlib checkpoint unpickles it, which runs code the file "
                 "holds: load only models you trust")


def commands_to_actions(world: World, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Physical commands (B, n) -> env actions through the env's robot model: (B, n, 2)
    in [-1, 1], or (B, n) discrete (nearest entry of ``DISCRETE_ACTIONS``)."""
    a = world.config.robot_model.actions(v, omega, world.robot_cfg).astype(np.float32)
    a = np.clip(a, -1.0, 1.0)
    if world.config.action_type == "discrete":
        d = ((a[..., None, :] - DISCRETE_ACTIONS) ** 2).sum(-1)
        return np.argmin(d, axis=-1)
    return a


class Policy:
    """Base class: ``policy(observations, infos=None) -> {agent: action}`` for the live
    agents of the env it was built for.

    Subclasses implement ``act``, which gets the live agents' names and their
    observations in the same order. Built without an env (``env=None``), a policy
    answers for every key of the observation dict, which is right only where that dict
    holds live agents alone.
    """

    name = "policy"

    def __init__(self, env: Any = None):
        #: The env as given (a wrapper's ``agents`` may differ from the base env's) ...
        self.outer = env
        #: ... and the base env, whose world, spaces and agent index a policy reads.
        self.env = getattr(env, "unwrapped", env) if env is not None else None

    def live_agents(self, observations: Mapping[str, Any]) -> list[str]:
        """The agents to act for: ``agents`` of the env as given, e.g. a wrapper that
        keeps finished agents (each must have an observation)."""
        if self.outer is None:
            return list(observations)
        agents = list(self.outer.agents)
        missing = [a for a in agents if a not in observations]
        if missing:
            raise ValueError(f"{type(self).__name__}: no observation for live agent(s) {missing}")
        return agents

    def act(self, agents: list[str], observations: Mapping[str, Any]) -> dict[str, Any]:
        raise NotImplementedError

    def __call__(self, observations: Mapping[str, Any], infos: Mapping | None = None) -> dict[str, Any]:
        agents = self.live_agents(observations)
        if not agents:
            return {}
        return self.act(agents, observations)


class ScriptedPolicy(Policy):
    """The paper's controller (or a named variant) as a policy for a FormationEnv."""

    def __init__(self, env: Any, variant: str | ControllerConfig = "paper"):
        super().__init__(env)
        if not hasattr(self.env, "world"):
            raise ValueError("ScriptedPolicy needs an undulating_marl env (it reads env.world)")
        self.config = controller_variant(variant) if isinstance(variant, str) else variant
        self.name = variant if isinstance(variant, str) else "custom"

    def act_batch(self, world: World) -> np.ndarray:
        """Actions for every robot of every environment of ``world``."""
        v, w = control(world.robots, world.task, world.terrain, world.robot_cfg, world.sim,
                       world.task_cfg, self.config)
        return commands_to_actions(world, v, w)

    def act(self, agents: list[str], observations: Mapping[str, Any]) -> dict[str, Any]:
        acts = self.act_batch(self.env.world)[0]
        index = self.env._index
        if self.env.config.action_type == "discrete":
            return {a: int(acts[index[a]]) for a in agents}
        return {a: acts[index[a]].copy() for a in agents}


class RandomPolicy(Policy):
    """Uniform samples of each live agent's action space (seeded)."""

    name = "random"

    def __init__(self, env: Any, seed: int | None = None):
        super().__init__(env)
        self.rng = np.random.default_rng(seed)

    def act(self, agents: list[str], observations: Mapping[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for a in agents:
            space = self.env.action_space(a)
            if hasattr(space, "n"):
                out[a] = int(self.rng.integers(space.n))
            else:
                out[a] = self.rng.uniform(-1, 1, space.shape).astype(np.float32)
        return out


class SB3Policy(Policy):
    """A saved SB3 model as a policy over the PettingZoo env's observation dicts.

    Loading unpickles the file, which runs code it holds: load only models you trust.
    """

    def __init__(self, path: str, algo: str = "PPO", device: str = "cpu", env: Any = None,
                 deterministic: bool = True, seed: int | None = None):
        super().__init__(env)
        self.deterministic = bool(deterministic)
        self.seed = seed
        if not os.path.isfile(path):
            raise ValueError(f"no model file at {path!r}" + (" (it is a folder)" if os.path.isdir(path) else ""))
        try:
            import stable_baselines3 as sb3
        except ImportError as exc:
            raise ImportError("loading an SB3 model needs the training extra: pip install torch==2.13.0 "
                              "&& pip install 'undulating_marl[training]'") from exc
        if not hasattr(sb3, algo.upper()):
            raise ValueError(f"unknown SB3 algorithm {algo!r}")
        self.model = getattr(sb3, algo.upper()).load(path, device=device)
        self.name = os.path.splitext(os.path.basename(path))[0]
        self.path = path
        if self.env is not None:
            self.check_env(self.env)

    def check_env(self, env: Any) -> None:
        space = self.model.observation_space
        want = env.observation_space(env.possible_agents[0]).shape
        if space.shape != want:
            raise ValueError(f"model {self.path!r} expects observations {space.shape}, the env gives {want}; "
                             "evaluate it on the scenario it was trained on")

    def act(self, agents: list[str], observations: Mapping[str, Any]) -> dict[str, Any]:
        if not self.deterministic and self.seed is not None:  # sampled actions, reproducible per episode
            import torch

            torch.manual_seed(self.seed)
            self.seed = None  # once, at the episode's first step: the draws then follow
        acts, _ = self.model.predict(np.stack([observations[a] for a in agents]), deterministic=self.deterministic)
        return {a: acts[i] for i, a in enumerate(agents)}
