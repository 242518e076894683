"""TorchRL (and BenchMARL) route: our ParallelEnv through TorchRL's ``PettingZooWrapper``.

    from undulating_marl.integrations.torchrl_env import make_torchrl_env
    env = make_torchrl_env(max_cycles=200)          # a TorchRL EnvBase
    from torchrl.envs.utils import check_env_specs
    check_env_specs(env)

What TorchRL needs from our side, and what this module gives it:

* Numeric, flat infos with the same keys from ``reset`` on: TorchRL builds its specs
  from the infos ``reset`` returns, cannot hold a nested dict, and drops keys that
  appear later. :class:`FlatInfos` flattens ``info["reward_terms"]["tilt"]`` into
  ``info["reward_terms_tilt"]`` (and any other nested dict the same way).
* A group map: every robot in one group, ``"robots"`` (one shared policy, as in
  BenchMARL); pass ``group_map`` to change it.
* Masks for robots that leave early (toppled, with ``topple="terminate"``):
  ``use_mask=True``, so TorchRL keeps every agent's slot and marks the finished ones.

Needs the ``torchrl`` extra (``pip install torch==2.13.0`` first on CPU machines, then
``pip install 'undulating_marl[torchrl]'``).
"""

from __future__ import annotations

from typing import Any

from pettingzoo import ParallelEnv

from undulating_marl.envs.wrappers import ParallelWrapper

__all__ = ["FlatInfos", "make_torchrl_env"]


def _flatten(info: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in info.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "_"))
        else:
            out[key] = v
    return out


class FlatInfos(ParallelWrapper):
    """Flattens nested info dicts (``{"reward_terms": {"tilt": x}}`` becomes
    ``{"reward_terms_tilt": x}``); everything else passes through."""

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs, {a: _flatten(i) for a, i in infos.items()}

    def step(self, actions: dict):
        obs, rew, term, trunc, infos = self.env.step(actions)
        return obs, rew, term, trunc, {a: _flatten(i) for a, i in infos.items()}


def make_torchrl_env(env: ParallelEnv | None = None, group_map: Any = None, seed: int | None = 0,
                     **settings: Any) -> Any:
    """A TorchRL ``PettingZooWrapper`` (parallel mode) over ``env`` or over
    ``undulating_marl.parallel_env(**settings)``, with flat infos, one ``"robots"``
    group by default, masks for finished robots and the global state."""
    try:
        from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    except ImportError as exc:
        raise ImportError("the TorchRL route needs torchrl: pip install torch==2.13.0 && "
                          "pip install 'undulating_marl[torchrl]'") from exc
    if env is None:
        from undulating_marl.envs.formation_v3 import parallel_env

        env = parallel_env(**settings)
    elif settings:
        raise ValueError("pass either an env or settings, not both")
    if group_map is None:
        group_map = {"robots": list(env.possible_agents)}
    return PettingZooWrapper(FlatInfos(env), group_map=group_map, use_mask=True, return_state=True, seed=seed)
