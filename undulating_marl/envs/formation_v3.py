"""PettingZoo-style module for the formation environment, version 3 (version history:
:mod:`undulating_marl.envs.parallel_env`).

    from undulating_marl.envs import formation_v3
    env = formation_v3.parallel_env(n_robots=10, kind="mission")   # ParallelEnv
    aec = formation_v3.env()                                       # AEC, by conversion

``raw_env`` is the ParallelEnv class itself (the env is parallel-native).
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import parallel_to_aec, wrappers

from undulating_marl.envs.parallel_env import FormationEnv

__all__ = ["env", "parallel_env", "raw_env"]

raw_env = FormationEnv


def parallel_env(render_mode: str | None = None, **settings: Any) -> FormationEnv:
    """The ParallelEnv; ``settings`` are fields of ``undulating_marl.core.config.EnvConfig`` or its shorthands."""
    return FormationEnv(render_mode=render_mode, **settings)


def env(render_mode: str | None = None, **settings: Any):
    """The AEC version (``parallel_to_aec``, with PettingZoo's order enforcing)."""
    return wrappers.OrderEnforcingWrapper(parallel_to_aec(parallel_env(render_mode, **settings)))
