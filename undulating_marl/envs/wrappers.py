"""Reward wrappers for the ParallelEnv, in the Gymnasium hook style.

Every step the env reports each agent's named reward terms in
``info[agent]["reward_terms"]`` (see :mod:`undulating_marl.core.rewards`). These wrappers
reshape the reward from those terms without touching the env, so two learned
policies can be compared under one reward while the env stays the same:

* :class:`ReweightTerms`: a new weight for any term (the others keep theirs).
* :class:`CostChannel`: move terms out of the reward into a separate cost signal,
  ``info[agent]["cost"]`` (and ``info[agent]["costs"]`` by term), for constrained RL.
* :class:`TeamReward`: every agent gets the team's mean (or sum) reward; its own is
  kept in ``info[agent]["individual_reward"]``.

:class:`BlackDeath` is not a reward wrapper: it keeps finished agents in the episode
(zero observations) for libraries that need a fixed agent set (SuperSuit's vector
converters). They stack (``TeamReward(CostChannel(ReweightTerms(env, ...)))``). Each wrapper's
``reward_weights`` says the weights its reward is the weighted sum of, or ``None``
when the reward is no longer a per-agent weighted sum (team reward). To write a new
one, subclass :class:`RewardTermsWrapper` and override :meth:`~RewardTermsWrapper.reward`
(one agent) or :meth:`~RewardTermsWrapper.rewards` (all agents at once). Keys a wrapper
adds to the infos are present from ``reset`` on, with the same types.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from undulating_marl.core.rewards import REWARD_TERMS

__all__ = ["ParallelWrapper", "RewardTermsWrapper", "ReweightTerms", "CostChannel", "TeamReward", "BlackDeath"]


def _known_terms(env: Any) -> tuple[str, ...]:
    return tuple(getattr(env, "reward_terms", REWARD_TERMS))


class ParallelWrapper(BaseParallelWrapper):
    """PettingZoo's base parallel wrapper with the env checked, ``agents``,
    ``possible_agents`` and ``metadata`` explicit (its ``__getattr__`` hides them from
    checkers), and safe to unpickle."""

    def __init__(self, env: ParallelEnv):
        if not isinstance(env, ParallelEnv):
            raise ValueError(f"{type(self).__name__} wraps a PettingZoo ParallelEnv, got {type(env).__name__}")
        super().__init__(env)

    def __getattr__(self, name: str) -> Any:
        if name == "env":  # during unpickling, before __dict__ is filled
            raise AttributeError(name)
        return super().__getattr__(name)

    @property
    def possible_agents(self) -> list:  # type: ignore[override]
        return self.env.possible_agents

    @property
    def agents(self) -> list:  # type: ignore[override]
        return self.env.agents

    @property
    def metadata(self) -> dict:  # type: ignore[override]
        return self.env.metadata


class RewardTermsWrapper(ParallelWrapper):
    """Base class: passes everything through and lets :meth:`rewards` rewrite the
    rewards of each step from the infos. :meth:`reset_info` adds keys at reset."""

    @property
    def reward_weights(self) -> dict[str, float] | None:
        """The weights the reward is the weighted sum of (None: not a weighted sum)."""
        return getattr(self.env, "reward_weights", None)

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        for a, info in infos.items():
            self.reset_info(a, info)
        return obs, infos

    def step(self, actions: dict):
        obs, rewards, term, trunc, infos = self.env.step(actions)
        return obs, self.rewards(rewards, infos), term, trunc, infos

    def reset_info(self, agent: str, info: dict) -> None:
        """Add this wrapper's info keys at reset (in place). Default: none."""

    def rewards(self, rewards: dict[str, float], infos: dict[str, dict]) -> dict[str, float]:
        """New rewards for one step. Default: :meth:`~RewardTermsWrapper.reward` agent by agent."""
        return {a: float(self.reward(a, r, infos[a])) for a, r in rewards.items()}

    def reward(self, agent: str, reward: float, info: dict) -> float:
        """New reward of one agent from its old reward and its info."""
        return reward


class ReweightTerms(RewardTermsWrapper):
    """Reward = sum of ``weight * term`` with ``weights`` replacing the wrapped env's
    weights for the terms it names. ``ReweightTerms(env, {"tilt": -2.0})`` makes tilt
    four times as costly as by default; a weight of 0 removes a term."""

    def __init__(self, env: ParallelEnv, weights: Mapping[str, float]):
        super().__init__(env)
        if not isinstance(weights, Mapping) or not weights:
            raise ValueError(f"ReweightTerms needs a non-empty mapping term -> weight, got {weights!r}")
        known = _known_terms(env)
        unknown = sorted(set(weights) - set(known))
        if unknown:
            raise ValueError(f"ReweightTerms: unknown reward term(s) {unknown}; known: {list(known)}")
        for k, w in weights.items():
            if isinstance(w, bool) or not isinstance(w, int | float) or not math.isfinite(w):
                raise ValueError(f"ReweightTerms: weight of {k!r} must be a finite number, got {w!r}")
        base = getattr(env, "reward_weights", None)
        if base is None:
            raise ValueError("ReweightTerms needs an env whose reward is a weighted sum of its terms "
                             "(wrap before TeamReward, not after)")
        self._weights = {**base, **{k: float(w) for k, w in weights.items()}}

    @property
    def reward_weights(self) -> dict[str, float]:
        return dict(self._weights)

    def reward(self, agent: str, reward: float, info: dict) -> float:
        terms = info["reward_terms"]
        return sum(w * terms[k] for k, w in self._weights.items())


class CostChannel(RewardTermsWrapper):
    """Take ``terms`` out of the reward and report them as a cost.

    ``info[agent]["cost"]`` is ``sum(cost_weights[k] * term_k)`` (default weight 1, so
    the cost counts events: collision steps, topples) and ``info[agent]["costs"]`` holds
    each weighted term. The reward no longer contains these terms. Both keys are in
    the infos from ``reset`` on (zero there).
    """

    def __init__(self, env: ParallelEnv, terms: Iterable[str] = ("collision", "toppled"),
                 cost_weights: Mapping[str, float] | None = None):
        super().__init__(env)
        names = (terms,) if isinstance(terms, str) else tuple(terms)
        known = _known_terms(env)
        bad = sorted(set(names) - set(known))
        if not names or bad:
            raise ValueError(f"CostChannel: terms must be a non-empty subset of {list(known)}, got {list(names)}")
        cw = dict.fromkeys(names, 1.0)
        for k, w in (cost_weights or {}).items():
            if k not in cw:
                raise ValueError(f"CostChannel: cost weight for {k!r}, which is not one of the cost terms {names}")
            if isinstance(w, bool) or not isinstance(w, int | float) or not math.isfinite(w):
                raise ValueError(f"CostChannel: cost weight of {k!r} must be a finite number, got {w!r}")
            cw[k] = float(w)
        base = getattr(env, "reward_weights", None)
        if base is None:
            raise ValueError("CostChannel needs an env whose reward is a weighted sum of its terms "
                             "(wrap before TeamReward, not after)")
        self.cost_terms = names
        self.cost_weights = cw
        self._base = dict(base)

    @property
    def reward_weights(self) -> dict[str, float]:
        return {k: (0.0 if k in self.cost_weights else w) for k, w in self._base.items()}

    def reset_info(self, agent: str, info: dict) -> None:
        info["cost"] = 0.0
        info["costs"] = dict.fromkeys(self.cost_terms, 0.0)

    def reward(self, agent: str, reward: float, info: dict) -> float:
        terms = info["reward_terms"]
        costs = {k: w * terms[k] for k, w in self.cost_weights.items()}
        info["costs"] = costs
        info["cost"] = sum(costs.values())
        return reward - sum(self._base.get(k, 0.0) * terms[k] for k in self.cost_terms)


class TeamReward(RewardTermsWrapper):
    """Every agent that acted this step gets the team reward: the ``"mean"`` (default)
    or ``"sum"`` of their rewards. Its own reward is kept in
    ``info[agent]["individual_reward"]``."""

    def __init__(self, env: ParallelEnv, mode: str = "mean"):
        super().__init__(env)
        if mode not in ("mean", "sum"):
            raise ValueError(f"TeamReward.mode must be 'mean' or 'sum', got {mode!r}")
        self.mode = mode

    @property
    def reward_weights(self) -> None:
        return None

    def reset_info(self, agent: str, info: dict) -> None:
        info["individual_reward"] = 0.0

    def rewards(self, rewards: dict[str, float], infos: dict[str, dict]) -> dict[str, float]:
        if not rewards:
            return {}
        total = float(sum(rewards.values()))
        team = total / len(rewards) if self.mode == "mean" else total
        for a, r in rewards.items():
            infos[a]["individual_reward"] = float(r)
        return dict.fromkeys(rewards, team)


class BlackDeath(ParallelWrapper):
    """Keeps every agent in the episode until its whole team has finished ("black
    death"), for libraries that need a fixed set of agents, such as SuperSuit's
    ``pettingzoo_env_to_vec_env_v1``.

    An agent whose own episode ended (it toppled, with ``topple="terminate"``) stays in
    ``agents``: it gets its real observation on the step it ended, then zeros, reward 0
    and its last info, and its actions are ignored. Every agent's done flags stay False
    until the team's episode ends; on that step they are the team's end, per agent:
    ``terminated`` if the agent's own episode ended by termination (at any step),
    ``truncated`` otherwise. Use this instead of SuperSuit's ``black_death_v3``, which
    (SuperSuit 3.11) tests ``terminations & truncations`` where it means "or", so it
    never sees the episode end and steps a finished env.
    """

    def __init__(self, env: ParallelEnv):
        super().__init__(env)
        self._agents: list[str] = []
        self._terminated: dict[str, bool] = {}
        self._last_info: dict[str, dict] = {}

    @property
    def agents(self) -> list:  # type: ignore[override]
        return self._agents

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self._agents = list(self.env.agents)
        self._terminated = dict.fromkeys(self._agents, False)
        self._last_info = dict(infos)
        return obs, infos

    def step(self, actions: dict):
        if not self._agents:
            raise RuntimeError("call reset() before step(), and again after the episode ended")
        unknown = [a for a in actions if a not in self._terminated]
        if unknown:
            raise ValueError(f"unknown agent(s) {unknown}; agents are {self._agents}")
        live = list(self.env.agents)
        missing = [a for a in self._agents if a not in actions]
        if missing:
            raise ValueError(f"no action for agent(s) {missing}")
        obs, rew, term, trunc, infos = self.env.step({a: actions[a] for a in live})
        for a in live:
            self._terminated[a] = self._terminated[a] or bool(term[a])
        self._last_info.update(infos)
        team_done = not self.env.agents
        out_obs, out_rew, out_term, out_trunc, out_info = {}, {}, {}, {}, {}
        for a in self._agents:
            out_obs[a] = obs[a] if a in obs else np.zeros_like(self.observation_space(a).low)
            out_rew[a] = float(rew.get(a, 0.0))
            out_term[a] = bool(team_done and self._terminated[a])
            out_trunc[a] = bool(team_done and not self._terminated[a])
            out_info[a] = infos.get(a, self._last_info.get(a, {}))
        if team_done:
            self._agents = []
        return out_obs, out_rew, out_term, out_trunc, out_info
