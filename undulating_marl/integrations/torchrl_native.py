"""A natively batched TorchRL env over the batched core (like TorchRL's VMAS env).

    from undulating_marl.integrations.torchrl_native import FormationTorchRLEnv
    env = FormationTorchRLEnv(num_envs=1024, device="cpu", max_cycles=300)
    td = env.rollout(10)                                   # batch_size [1024, 10]
    from torchrl.envs.utils import check_env_specs
    check_env_specs(env)

One :class:`~undulating_marl.core.world.World` of ``num_envs`` environments is the whole
env: a step is one call of the batched core, not a loop over PettingZoo envs (the route
of :mod:`undulating_marl.integrations.torchrl_env`, about 20x slower at B = 1024; see
``benchmarks/bench_torchrl.py``). Keys, with B = ``num_envs`` and m the controlled robots
(the nine followers by default, all ten with ``controlled="all"``):

==============================  ==============  ==================================================
key                             shape           what
==============================  ==============  ==================================================
``("robots", "observation")``   (B, m, obs)     each robot's egocentric observation (float32)
``("robots", "mask")``          (B, m)          True while the robot is in its episode: False
                                                once it toppled (``topple="terminate"``) or its
                                                team is done. Use it to drop finished robots
                                                from the loss (``baselines/train_mappo_torchrl.py``)
``("robots", "action")``        (B, m, 2)       (v, omega) in [-1, 1] (or (B, m) in [0, 9) with
                                                ``action_type="discrete"``)
``("robots", "reward")``        (B, m, 1)       the weighted sum of the terms; 0 once finished
``("robots", "info", term)``    (B, m)          every reward term by name, from reset on
``("robots", "done")`` etc.     (B, m, 1)       per robot: done (not in its episode), terminated,
                                                truncated
``"done"``, ``"terminated"``,   (B, 1)          per environment: every controlled robot done;
``"truncated"``                                 truncated when the time limit ended it
``"state"``                     (B, state)      the global state (``World.state``) for a
                                                centralised critic
``("info", "P")`` etc.          (B,)            team measures P(k), Q(k), phase, waypoint
==============================  ==============  ==================================================

With ``group_map="leader_followers"`` (tasks where the leader is an agent) the robots'
keys sit in two groups instead, ``"leader"`` (robot_0, m = 1) and ``"followers"``, each
with the keys above, so that a library can train one policy per group (BenchMARL does);
the root flags stay the team's.

Partial resets follow TorchRL's ``"_reset"`` masks: only the environments marked are
reset, the others keep their state (what the collectors do for finished environments).
The root ``"_reset"`` is (B, 1) (or (B,)); a group's ``(group, "_reset")`` is (B, m, 1)
(or (B, m)) and marks an environment when any of its agents is marked. As in TorchRL's own
reset, the root entry prevails where both are given (a collector writes both, the group's
True for a toppled robot whose team drives on); without a root entry the groups' entries
decide. A ``"_reset"`` must be boolean (integers exactly 0 or 1 are taken as such) and of
those shapes, else ``ValueError`` naming the key. ``seed`` (or ``set_seed``), an integer
>= 0 or None, seeds the world's generator. The core's arrays live in numpy on the CPU; with
``device="cuda"`` they are moved to the device once per step.

Actions may be any real dtype: floating (float16 and bfloat16 included, read as float32)
or integer; complex and bool actions are refused with ``ValueError`` naming the dtype, a
missing ``(group, "action")`` with ``ValueError`` naming the key. Group names must be
non-empty strings, not a key TorchRL or this env uses at the root (:data:`RESERVED_KEYS`)
nor private (a leading ``"_"``: the collectors drop such keys). ``num_envs`` times
``n_robots`` may not exceed :data:`MAX_TOTAL_ROBOTS` (about 1 KB of memory a robot).

Needs the ``torchrl`` extra (``pip install torch==2.13.0`` first on CPU machines, then
``pip install 'undulating_marl[torchrl]'``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    import torch
    from tensordict import TensorDict, TensorDictBase
    from torchrl.data import Bounded, Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase
except ImportError as exc:  # pragma: no cover - exercised without the extra
    raise ImportError("the native TorchRL env needs torchrl: pip install torch==2.13.0 && "
                      "pip install 'undulating_marl[torchrl]'") from exc

from undulating_marl.core import spaces
from undulating_marl.core._actions import check_continuous, check_discrete
from undulating_marl.core._validation import check_int
from undulating_marl.core.config import DISCRETE_ACTIONS, EnvConfig
from undulating_marl.core.world import World

__all__ = ["FormationTorchRLEnv", "GROUP_MAPS", "MAX_TOTAL_ROBOTS", "RESERVED_KEYS"]

_MEASURES = ("P", "Q", "phase", "waypoint")
#: ``"one"``: every controlled robot in one group (named by ``group``, ``"robots"`` by
#: default); ``"leader_followers"``: groups ``"leader"`` (robot_0) and ``"followers"``,
#: for tasks where the leader is an agent (``controlled="all"``), e.g. one policy each.
GROUP_MAPS = ("one", "leader_followers")
#: Most robots (``num_envs * n_robots``) one env may hold: the core keeps about 1 KB of
#: arrays a robot, so this is about 10 GB, past any sane batch.
MAX_TOTAL_ROBOTS = 10**7
#: Keys a group may not be named: TorchRL's own (``"next"``, ``"_reset"``, the done keys,
#: ``"reward"``, ``"action"``, ``"observation"``, the collectors' ``"collector"``, the keys
#: of its ``StepCounter`` and ``InitTracker`` transforms) and the root entries of this env
#: (``"state"``, ``"info"``).
RESERVED_KEYS = frozenset({"next", "_reset", "done", "terminated", "truncated", "reward", "action", "observation",
                           "collector", "state", "info", "step_count", "is_init"})


def _check_group_names(names: Any) -> None:
    """Every group name a non-empty, public string that no TorchRL or root key uses, once."""
    seen: set[str] = set()
    for name in names:
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"FormationTorchRLEnv: a group name must be a non-empty string, got {name!r}")
        if name in RESERVED_KEYS:
            raise ValueError(f"FormationTorchRLEnv: group name {name!r} is reserved (TorchRL or this env uses it "
                             f"as a root key); reserved: {sorted(RESERVED_KEYS)}")
        if name.startswith("_"):
            raise ValueError(f"FormationTorchRLEnv: group name {name!r} starts with '_' (TorchRL treats such keys "
                             "as private and its collectors drop them)")
        if name in seen:
            raise ValueError(f"FormationTorchRLEnv: group name {name!r} is given twice")
        seen.add(name)


def _check_seed(seed: Any) -> int | None:
    return None if seed is None else check_int("FormationTorchRLEnv", "seed", seed, minimum=0)


class FormationTorchRLEnv(EnvBase):
    """``num_envs`` formation environments as one TorchRL env with ``batch_size=[num_envs]``
    (see the module docstring). Settings are :class:`~undulating_marl.core.config.EnvConfig`'s (``config=`` or keywords).

    ``group`` names the one group of ``group_map="one"`` (``group_map="leader_followers"``
    names its groups ``"leader"`` and ``"followers"`` and ignores it). A bad ``num_envs``
    (not an integer, < 1, or ``num_envs * n_robots`` > :data:`MAX_TOTAL_ROBOTS`), ``seed``,
    ``group`` or ``group_map`` raises ``ValueError`` naming it, before anything is built."""

    def __init__(self, num_envs: int = 64, device: Any = "cpu", seed: int | None = None,
                 config: EnvConfig | None = None, group: str = "robots", group_map: str = "one",
                 **settings: Any):
        from undulating_marl.envs.vector import refuse_env_object

        refuse_env_object("FormationTorchRLEnv", num_envs)
        cfg = EnvConfig.resolve(config, settings)
        num_envs = check_int("FormationTorchRLEnv", "num_envs", num_envs, minimum=1)
        if num_envs * cfg.n_robots > MAX_TOTAL_ROBOTS:
            raise ValueError(f"FormationTorchRLEnv: num_envs * n_robots = {num_envs} * {cfg.n_robots} exceeds "
                             f"{MAX_TOTAL_ROBOTS:g} robots (about 1 KB of memory a robot); use at most "
                             f"num_envs={MAX_TOTAL_ROBOTS // cfg.n_robots}")
        seed = _check_seed(seed)
        if group_map not in GROUP_MAPS:
            raise ValueError(f"group_map must be one of {GROUP_MAPS}, got {group_map!r}")
        if group_map == "leader_followers" and cfg.controlled != "all":
            raise ValueError("group_map 'leader_followers' needs the leader as an agent (controlled='all'), "
                             f"got controlled={cfg.controlled!r}")
        mask = np.ones(cfg.n_robots, dtype=bool)
        if cfg.controlled == "followers":
            mask[0] = False
        cols = np.flatnonzero(mask)
        groups = [(group, cols)] if group_map == "one" else [("leader", cols[:1]), ("followers", cols[1:])]
        _check_group_names([g for g, _ in groups])
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.config = cfg
        self.cols = cols
        self.n_agents = len(self.cols)
        #: group name -> the robot indices of its agents, in order
        self.groups: dict[str, np.ndarray] = dict(groups)
        self.group = group if group_map == "one" else None
        self.world = World(cfg, batch=num_envs)
        self._cpu = torch.device(self.device).type == "cpu"
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, dev = self.batch_size[0], self.device
        ospace = spaces.observation_space(self.config)
        obs, actions, rewards, flags = {}, {}, {}, {}
        for g, cols in self.groups.items():
            m = len(cols)
            low = torch.as_tensor(np.broadcast_to(ospace.low, (b, m) + ospace.shape).copy())
            high = torch.as_tensor(np.broadcast_to(ospace.high, (b, m) + ospace.shape).copy())
            info = Composite({k: Unbounded((b, m), dtype=torch.float32, device=dev)
                              for k in self.world.term_names},
                             shape=(b, m), device=dev)
            obs[g] = Composite({"observation": Bounded(low, high, (b, m) + ospace.shape, dtype=torch.float32,
                                                       device=dev),
                                "mask": Categorical(2, (b, m), dtype=torch.bool, device=dev),
                                "info": info}, shape=(b, m), device=dev)
            if self.config.action_type == "discrete":
                action = Categorical(len(DISCRETE_ACTIONS), (b, m), dtype=torch.int64, device=dev)
            else:
                action = Bounded(-1.0, 1.0, (b, m, 2), dtype=torch.float32, device=dev)
            actions[g] = Composite({"action": action}, shape=(b, m), device=dev)
            rewards[g] = Composite({"reward": Unbounded((b, m, 1), dtype=torch.float32, device=dev)},
                                   shape=(b, m), device=dev)
            flags[g] = Composite({k: Categorical(2, (b, m, 1), dtype=torch.bool, device=dev)
                                  for k in ("done", "terminated", "truncated")}, shape=(b, m), device=dev)
        self.observation_spec = Composite({
            **obs,
            "state": Unbounded((b, self.config.state_size), dtype=torch.float32, device=dev),
            "info": Composite({k: Unbounded((b,), dtype=torch.float32, device=dev) for k in _MEASURES},
                              shape=(b,), device=dev),
        }, shape=(b,), device=dev)
        self.action_spec = Composite(actions, shape=(b,), device=dev)
        self.reward_spec = Composite(rewards, shape=(b,), device=dev)
        root = {k: Categorical(2, (b, 1), dtype=torch.bool, device=dev) for k in ("done", "terminated", "truncated")}
        self.done_spec = Composite({**root, **flags}, shape=(b,), device=dev)

    # ------------------------------------------------------------------ helpers
    def _t(self, a: np.ndarray) -> torch.Tensor:
        # every array handed here is fresh (the core's step is pure): sharing its memory is safe
        t = torch.from_numpy(a if a.flags.c_contiguous else np.ascontiguousarray(a))
        return t if self._cpu else t.to(self.device)

    def _out(self, obs: np.ndarray, rewards: np.ndarray | None) -> TensorDictBase:
        w, cols = self.world, self.cols
        alive_all, terminated_all = w.alive, w.terminated
        # the team (every controlled robot) decides the root flags, whatever the groups
        team_done = ~alive_all[:, cols].any(axis=1, keepdims=True)
        team_term = team_done & terminated_all[:, cols].all(axis=1, keepdims=True)
        b = alive_all.shape[0]
        out: dict[str, Any] = {}
        for g, gcols in self.groups.items():
            alive = alive_all[:, gcols]
            terminated = terminated_all[:, gcols]
            done = ~alive
            terms = w.terms_block[:, :, gcols]
            m = len(gcols)
            agents: dict[str, Any] = {
                "observation": self._t(obs[:, gcols]),
                "mask": self._t(alive),
                "info": TensorDict({k: self._t(terms[i]) for i, k in enumerate(w.term_names)}, batch_size=(b, m),
                                   device=self.device),
                "done": self._t(done[..., None]),
                "terminated": self._t(terminated[..., None]),
                "truncated": self._t((done & ~terminated)[..., None]),
            }
            if rewards is not None:
                agents["reward"] = self._t(rewards[:, gcols, None].astype(np.float32, copy=False))
            out[g] = TensorDict(agents, batch_size=(b, m), device=self.device)
        meas = w.measures()
        return TensorDict({
            **out,
            "state": self._t(w.state()),
            "info": TensorDict({k: self._t(meas[k].astype(np.float32)) for k in _MEASURES}, batch_size=(b,),
                               device=self.device),
            "done": self._t(team_done),
            "terminated": self._t(team_term),
            "truncated": self._t(team_done & ~team_term),
        }, batch_size=self.batch_size, device=self.device)

    def _action(self, tensordict: TensorDictBase, g: str, shape: tuple[int, ...]) -> np.ndarray:
        """The group's action as a numpy array: any real dtype (half floats read as float32);
        a missing key, a complex or a bool tensor raise ``ValueError`` naming it."""
        key = (g, "action")
        a = tensordict.get(key, None)
        if a is None:
            raise ValueError(f"no action: the tensordict lacks {key!r} (shape {shape})")
        if not isinstance(a, torch.Tensor):
            raise ValueError(f"{key!r} must be a tensor of shape {shape}, got {type(a).__name__}")
        if a.is_complex() or a.dtype == torch.bool:
            raise ValueError(f"{key!r} must hold real numbers (a floating or integer tensor), got dtype {a.dtype}")
        if a.is_floating_point() and a.dtype not in (torch.float32, torch.float64):
            a = a.float()  # float16, bfloat16 (which numpy lacks), float8: exact in float32
        a = a.detach().cpu()
        try:
            return a.numpy()
        except TypeError as exc:  # a dtype numpy lacks (e.g. a quantized one)
            raise ValueError(f"{key!r} has dtype {a.dtype}, which cannot be read as numbers") from exc

    # ------------------------------------------------------------------ EnvBase
    def _set_seed(self, seed: int | None) -> None:
        self.world.seed(_check_seed(seed))

    def _reset_entry(self, tensordict: TensorDictBase, key: Any, shapes: tuple[tuple[int, ...], ...]
                     ) -> np.ndarray | None:
        """The (B,) environments a ``_reset`` entry marks (None when absent), after checking
        its dtype, values and shape; a 0/1 integer entry is written back as bool, since
        TorchRL's own reset bookkeeping masks with it."""
        value = tensordict.get(key, None)
        if value is None:
            return None
        want = " or ".join(str(s) for s in shapes)
        if not isinstance(value, torch.Tensor):
            raise ValueError(f"{key!r} must be a boolean tensor of shape {want}, got {type(value).__name__}")
        if tuple(value.shape) not in shapes:
            raise ValueError(f"{key!r} must have shape {want}, got {tuple(value.shape)}")
        if value.dtype != torch.bool:
            if value.is_floating_point() or value.is_complex():
                raise ValueError(f"{key!r} must be boolean (or integers 0/1), got dtype {value.dtype}")
            if ((value != 0) & (value != 1)).any():
                bad = value[(value != 0) & (value != 1)][0].item()
                raise ValueError(f"{key!r} must be boolean (or integers 0/1), got the value {bad}")
            value = value.bool()
            tensordict.set(key, value)
        return value.reshape(self.batch_size[0], -1).any(-1).cpu().numpy()

    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        """The (B,) environments to reset, or None for all (no ``_reset`` entry given)."""
        if tensordict is None:
            return None
        b = self.batch_size[0]
        for key in tensordict.keys():
            sub = tensordict.get(key)
            if (key not in self.groups and key not in ("next", "collector") and isinstance(sub, TensorDictBase)
                    and "_reset" in sub.keys()):
                raise ValueError(f"{(key, '_reset')!r}: this env has no group {key!r} (groups: {list(self.groups)}); "
                                 "a mask under another name would be ignored and every environment reset")
        root = self._reset_entry(tensordict, "_reset", ((b, 1), (b,)))
        grouped = [self._reset_entry(tensordict, (g, "_reset"), ((b, len(cols), 1), (b, len(cols))))
                   for g, cols in self.groups.items()]
        if root is not None:  # the root prevails, as in TorchRL's reset (the groups' may mark toppled robots)
            return root
        marks = [m for m in grouped if m is not None]
        return np.logical_or.reduce(marks) if marks else None

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        envs = self._reset_mask(tensordict)
        if envs is not None and envs.all():
            envs = None
        if envs is None or self.world.current is None:
            self.world.reset()
        elif envs.any():
            self.world.reset(envs=envs)
        return self._out(self.world.observations(), None)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        b, n = self.batch_size[0], self.config.n_robots
        discrete = self.config.action_type == "discrete"
        full: np.ndarray = np.zeros((b, n), dtype=np.intp) if discrete else np.zeros((b, n, 2), dtype=np.float32)
        for g, gcols in self.groups.items():
            a = self._action(tensordict, g, (b, len(gcols)) if discrete else (b, len(gcols), 2))

            def name(idx: tuple[int, ...], g: str = g if self.group is None else "", gcols: np.ndarray = gcols) -> str:
                return f"env {idx[0]} {g + ' ' if g else ''}agent {idx[1]} (robot_{gcols[idx[1]]})"

            if discrete:
                a = check_discrete(a, (b, len(gcols)), len(DISCRETE_ACTIONS), name)
            else:
                a = check_continuous(a, (b, len(gcols), 2), name)
            full[:, gcols] = a
        rewards, _, _, _, _ = self.world.advance(full)
        return self._out(self.world.observations(), rewards)
