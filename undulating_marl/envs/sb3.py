"""Stable-Baselines3 adapter: parameter sharing over the batched env.

:class:`SB3VecEnv` is an SB3 ``VecEnv`` in which every (environment, controlled
robot) pair is one SB3 slot, so one SB3 policy is shared by all robots. It is built
directly on :class:`~undulating_marl.envs.vector.FormationVecEnv`: no SuperSuit, no
subprocesses, one array operation per step for all slots.

Episodes: a slot's episode is its environment's episode (see
:mod:`undulating_marl.envs.vector`): ``dones[k]`` is True when the environment of slot k
ends, for every slot of that environment, with ``infos[k]["terminal_observation"]``
and ``infos[k]["TimeLimit.truncated"]`` (True when the end was the ``max_cycles``
limit and the robot had not terminated, so SB3 bootstraps its value). A robot that
topples before its team ends sits in an absorbing state with reward 0 until then,
which is the return a terminal state would give. ``infos[k]["episode"]`` carries the
slot's return and length at its end (what ``VecMonitor`` would record), and
``infos[k]["terms"]`` its named reward terms at every step; ``final_measures`` at
the end holds its environment's last P, Q and phase.

Seeding: ``PPO(..., seed=s)`` calls ``seed`` and then ``reset``, which seeds
the batch's generator with ``s``; nothing else is random.

Requires the ``training`` extra (``pip install torch==2.13.0`` first on CPU machines,
then ``pip install 'undulating_marl[training]'``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as exc:  # pragma: no cover - depends on the install
    raise ImportError(
        "undulating_marl.envs.sb3 needs stable-baselines3: pip install torch==2.13.0 "
        "&& pip install 'undulating_marl[training]'"
    ) from exc

from undulating_marl.core._actions import check_continuous, check_discrete
from undulating_marl.core.world import DISCRETE_ACTIONS, EnvConfig
from undulating_marl.envs.vector import FormationVecEnv, refuse_env_object

__all__ = ["SB3VecEnv"]


class SB3VecEnv(VecEnv):
    """``num_envs`` environments x controlled robots as SB3 slots (parameter sharing)."""

    def __init__(self, num_envs: int = 16, config: EnvConfig | None = None, **settings: Any):
        refuse_env_object("SB3VecEnv", num_envs)
        self.vec = FormationVecEnv(num_envs, config=config, **settings)
        self.config = self.vec.config
        self.cols = np.flatnonzero(self.vec.agent_mask)
        self.n_envs, self.n_agents = self.vec.num_envs, len(self.cols)
        super().__init__(self.n_envs * self.n_agents, self.vec.single_observation_space,
                         self.vec.single_action_space)
        self._actions: np.ndarray | None = None
        self.render_mode = None

    # ------------------------------------------------------------------ helpers
    def _flat(self, a: np.ndarray) -> np.ndarray:
        return a[:, self.cols].reshape(self.num_envs, *a.shape[2:])

    def slot(self, k: int) -> tuple[int, int]:
        """(environment, robot) of SB3 slot ``k``: slots run over the controlled robots
        of environment 0, then of environment 1, and so on."""
        return int(k) // self.n_agents, int(self.cols[int(k) % self.n_agents])

    def _slot_name(self, idx: tuple[int, ...]) -> str:
        k = idx[0] * self.n_agents + idx[1]
        e, r = self.slot(k)
        return f"slot {k} (env {e}, robot_{r})"

    def _full_actions(self, actions: np.ndarray) -> np.ndarray:
        """SB3's (slots, 2) or (slots,) actions -> the batch's (B, n, 2) or (B, n),
        validated: a NaN, a non-integer discrete action or a wrong shape raises
        ``ValueError`` naming the slot and the expected shape."""
        shape = (self.n_envs, self.n_agents)
        if self.config.action_type == "discrete":
            a = np.asarray(actions)
            if a.shape not in ((self.num_envs,), (self.num_envs, 1)):
                raise ValueError(f"actions must have shape ({self.num_envs},): one integer per slot "
                                 f"({self.n_envs} envs x {self.n_agents} robots), got {a.shape}")
            a = check_discrete(a.reshape(shape), shape, len(DISCRETE_ACTIONS), self._slot_name)
            full = np.zeros((self.n_envs, self.vec.n), dtype=np.intp)
        else:
            try:
                a = np.asarray(actions, dtype=np.float32)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"actions must be a numeric array of shape ({self.num_envs}, 2)") from exc
            if a.shape != (self.num_envs, 2):
                raise ValueError(f"actions must have shape ({self.num_envs}, 2): (v, omega) per slot "
                                 f"({self.n_envs} envs x {self.n_agents} robots), got {a.shape}")
            a = check_continuous(a.reshape(*shape, 2), (*shape, 2), self._slot_name)
            full = np.zeros((self.n_envs, self.vec.n, 2), dtype=np.float32)
        full[:, self.cols] = a
        return full

    def _slots(self, indices: Any) -> list[int]:
        """SB3 ``indices`` (None, an int or an iterable of ints) as slot numbers, each
        checked to be in [0, num_envs)."""
        idx = list(self._get_indices(indices))
        for k in idx:
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= int(k) < self.num_envs:
                raise IndexError(f"slot index {k!r} out of range: this VecEnv has {self.num_envs} slots "
                                 f"({self.n_envs} envs x {self.n_agents} robots)")
        return [int(k) for k in idx]

    def _all_slots(self, indices: Any, what: str) -> None:
        if sorted(set(self._slots(indices))) != list(range(self.num_envs)):
            raise ValueError(f"{what}: every slot of SB3VecEnv is one robot of one batched FormationVecEnv, which "
                             "they share; it can only be done for all slots at once (indices=None)")

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        seed = self._seeds[0]
        obs, _ = self.vec.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        return self._flat(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_async() must come before step_wait()")
        obs, rew, _term, _trunc, info = self.vec.step(self._full_actions(self._actions))
        self._actions = None
        dones = np.repeat(info["_final"], self.n_agents)
        names = list(self.vec.world.term_names)
        term_rows = np.stack([self._flat(info["terms"][k]) for k in names], axis=-1).astype(np.float64).tolist()
        infos: list[dict[str, Any]] = [{"terms": dict(zip(names, row, strict=True))} for row in term_rows]
        if dones.any():
            final_obs = self._flat(info["final_observation"])
            ep_ret = self._flat(info["episode_return"])
            ep_len = np.repeat(info["episode_length"], self.n_agents)
            terminated = self._flat(info["episode_terminated"])
            env_of = np.repeat(np.arange(self.n_envs), self.n_agents)
            fm = info["final_measures"]
            for k in np.flatnonzero(dones):
                e = env_of[k]
                infos[k]["final_measures"] = {"P": float(fm["P"][e]), "Q": float(fm["Q"][e]),
                                              "phase": float(fm["phase"][e])}
                infos[k]["terminal_observation"] = final_obs[k]
                # truncated: the time limit ended it while this robot had not terminated
                infos[k]["TimeLimit.truncated"] = bool(not terminated[k])
                infos[k]["episode"] = {"r": float(ep_ret[k]), "l": int(ep_len[k])}
        return self._flat(obs), self._flat(rew), dones, infos

    def close(self) -> None:
        self.vec.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """One value per slot in ``indices``: the shared batched env's attribute, or for
        ``"slot"`` each slot's (environment, robot)."""
        idx = self._slots(indices)
        if attr_name == "slot":
            return [self.slot(k) for k in idx]
        value = getattr(self.vec, attr_name)
        return [value] * len(idx)

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute of the shared batched env; only for all slots at once."""
        self._all_slots(indices, f"set_attr({attr_name!r})")
        setattr(self.vec, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list:
        """Call a method of the shared batched env once, for all slots at once; its
        result is returned for every slot."""
        self._all_slots(indices, f"env_method({method_name!r})")
        out = getattr(self.vec, method_name)(*method_args, **method_kwargs)
        return [out] * self.num_envs

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * len(self._slots(indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs
