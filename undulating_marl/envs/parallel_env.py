"""The PettingZoo ``ParallelEnv``: formation control on undulating terrain.

Agents ``robot_1`` to ``robot_{n-1}``, the followers; the leader ``robot_0`` runs the
paper's leader law. With ``controlled="all"`` the leader is an agent too. Build it with
``undulating_marl.parallel_env(**settings)`` or ``formation_v3.parallel_env(...)``;
every setting is a field of :class:`undulating_marl.core.config.EnvConfig` or one of its
shorthands (``dt=0.6`` for ``sim={"dt": 0.6}``, see ``EnvConfig.from_settings``) and
unknown ones raise ``ValueError``. With no settings it is the default task, ``paper_gather`` (10
robots, the paper's formation, the default hills, followers controlled, 300 steps).

Action space
    ``"continuous"``: ``Box(-1, 1, (2,), float32)``: with the default robot model
    ``"diff_drive"``, (v, omega) as fractions of the robot's ``v_max`` and ``omega_max``;
    with ``robot_model="ackermann"``, (v, steering angle) as fractions of ``v_max`` and
    ``max_steer`` (:mod:`undulating_marl.core.robots`). Values outside [-1, 1] are clipped.
    ``"discrete"``: ``Discrete(9)``: the first entry in {0, 0.5, 1} times the second in
    {-1, 0, 1} (``world.DISCRETE_ACTIONS``), read by the same model.
    A NaN or inf action, a wrong shape, an unknown agent or a missing live agent raise
    ``ValueError`` naming the agent, before any state changes.

Observation space
    ``Box(float32)`` of ``EnvConfig.obs_size``, egocentric; its layout, with each
    part's bounds, is the table in :mod:`undulating_marl.core.observations`. ``state()`` is the global state (``state_space``).

Rewards
    ``info[agent]["reward_terms"]`` holds every named term of
    :mod:`undulating_marl.core.rewards`; the reward is their weighted sum. Infos also carry
    the team measures ``P`` (formation error, m), ``Q`` (shortest inter-robot
    distance, m), ``phase`` and ``waypoint``, with the same keys from ``reset`` on.

Episode end
    Termination: the task is done (formation reached, or last waypoint passed), or
    the agent toppled (``topple="terminate"``) or left the field
    (``boundary="terminate"``). Truncation: ``max_cycles`` steps. Finished agents leave
    ``env.agents`` and do not return; a finished robot stays on the field, frozen.

Seeding
    ``reset(seed=s)`` fixes the start poses (and, with ``terrain_randomize``, the
    terrain); ``reset()`` continues the stream. No global random state is touched.

Rendering
    ``render_mode="rgb_array"`` returns an RGB frame, ``"human"`` opens a window;
    both need the ``render`` extra (matplotlib).

Version history
    v3 (0.11.0): the compiled step runs in parallel over environments with its own
    vectorisable exp, sin, cos, asin, atan and tanh (``core/_fastmath.py``, within 4 ulp
    of numpy's float32 functions), so the same seed and actions give numbers that differ
    from v2's by float32 rounding (about 1e-6 relative per step; the golden trajectories
    of v2 agree to 1e-4 over 40 steps, and longer episodes drift apart as any
    perturbation does). A robot that topples (``topple="terminate"``) gives back the
    ``progress`` it was paid: on the step it falls, its episode's progress becomes
    ``min(0, start - now)`` (in v2 a robot that fell kept the credit of where it fell).
    Observations, dynamics and the other terms are otherwise unchanged.
    v2 (0.4.0): rewards that cannot be farmed: ``progress`` is the change of each robot's
    distance still to go (``guidance.progress_potential``: to its slot, or for the
    leader in the mission its route to the last waypoint), measured against the goals of
    the new state, so slot motion counts and an episode's sum telescopes; in v1 it was
    measured against the goal at the start of the step, and a spinning learned leader
    let its followers farm it. The leader's ``formation`` term is the followers' mean
    slot distance (0 in v1). Observations, dynamics and flags are unchanged.
    v1 (0.2.0): the bare env is the default scenario (``controlled="followers"``,
    ``max_cycles=300``; v0 had every robot an agent and 500 steps); the default
    procedural field is drivable (99th-percentile slope 10 degrees, ``steepness``);
    robots start only where their stability margin is at least ``start_margin`` for
    every heading; maps are simulated in a frame centred on their bounds (float32
    precision no longer depends on where a DEM lies), and the default mission waypoints
    circle the map's centre; ``reward_terms`` gains ``climb`` (weight 0). On the default hills with the scenarios' settings the same
    seed and actions give the same results as v0.
    v0: first release.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from undulating_marl.core import spaces
from undulating_marl.core.world import DISCRETE_ACTIONS, EnvConfig, World
from undulating_marl.envs.rendering import RenderMixin

__all__ = ["FormationEnv"]


class FormationEnv(RenderMixin, ParallelEnv):
    """See the module docstring."""

    metadata = {"name": "formation_v3", "render_modes": ["human", "rgb_array"],
                "render_fps": 10, "is_parallelizable": True}

    def __init__(self, render_mode: str | None = None, config: EnvConfig | None = None, **settings: Any):
        self._set_render_mode(render_mode)
        self.config = EnvConfig.resolve(config, settings)
        self.world = World(self.config, batch=1)
        n = self.config.n_robots
        first = 1 if self.config.controlled == "followers" else 0
        self.possible_agents = [f"robot_{i}" for i in range(first, n)]
        self._index = {a: int(a.split("_")[1]) for a in self.possible_agents}
        self.agents: list[str] = []
        self._obs_space = spaces.observation_space(self.config)
        self._act_space = spaces.action_space(self.config)
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = {a: self._act_space for a in self.possible_agents}
        self.state_space = spaces.state_space(self.config)
        self._needs_reset = True
        self._live: tuple[list[str], list[int]] | None = None

    @property
    def reward_weights(self) -> dict[str, float]:
        """Weight of each named reward term; the reward is their weighted sum."""
        return self.config.reward_weights.as_dict()

    @property
    def reward_terms(self) -> tuple[str, ...]:
        """Names of the terms in ``info[agent]["reward_terms"]``: the built-in ones
        (``rewards.REWARD_TERMS``), then the user terms ``reward_weights`` names."""
        return self.world.term_names

    def observation_space(self, agent: str) -> gymnasium.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.Space:
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options={"field": k}`` pins field k (an integer) of a
        terrain bank or split (else the episode's field is drawn; ``infos[agent]["field"]``
        says which, as an int). Other option keys are ignored, as PettingZoo's API test
        expects of an env."""
        fields = self.world.fields_option(options, "field", strict=False)
        self.world.reset(seed=seed, fields=fields)
        self.agents = list(self.possible_agents)
        self._needs_reset = False
        obs = self._observations()
        infos = self._infos()
        return obs, infos

    def _check_actions(self, actions: Any) -> np.ndarray:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        if self.config.action_type == "continuous" and list(actions) == self.agents:
            # the usual case, one action per live agent in agent order: one array op
            try:
                arr = np.asarray(list(actions.values()), dtype=np.float64)
            except (TypeError, ValueError):
                arr = None
            if arr is not None and arr.shape == (len(self.agents), 2) and np.isfinite(arr).all():
                out = np.zeros((1, self.config.n_robots, 2), dtype=np.float32)
                out[0, self._live_index()] = arr
                return out
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(f"unknown agent(s) {unknown}; agents are {self.possible_agents}")
        live = set(self.agents)
        dead = [a for a in actions if a not in live]
        if dead:
            raise ValueError(f"action for agent(s) {dead} whose episode has ended")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for live agent(s) {missing}")
        n = self.config.n_robots
        if self.config.action_type == "discrete":
            out = np.zeros((1, n), dtype=np.intp)
            for a, act in actions.items():
                arr = np.asarray(act)
                if arr.shape not in ((), (1,)) or not np.issubdtype(arr.dtype, np.integer):
                    raise ValueError(f"action of {a} must be one integer in [0, {len(DISCRETE_ACTIONS)}), got {act!r}")
                k = int(arr.reshape(()))
                if not 0 <= k < len(DISCRETE_ACTIONS):
                    raise ValueError(f"action of {a} must be in [0, {len(DISCRETE_ACTIONS)}), got {k}")
                out[0, self._index[a]] = k
            return out
        out = np.zeros((1, n, 2), dtype=np.float32)
        names = list(actions)
        try:  # fast route: every action a well-formed (2,) array
            arr = np.asarray([actions[a] for a in names], dtype=np.float64)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != (len(names), 2) or not np.isfinite(arr).all():
            for a in names:  # find the culprit and name it
                try:
                    one = np.asarray(actions[a], dtype=np.float64)
                except (TypeError, ValueError) as exc:
                    raise ValueError(f"action of {a} must be numeric, got {actions[a]!r}") from exc
                if one.shape != (2,):
                    raise ValueError(f"action of {a} must have shape (2,), got {one.shape}")
                if not np.isfinite(one).all():
                    raise ValueError(f"action of {a} is not finite: {one.tolist()}")
        if names:
            out[0, [self._index[a] for a in names]] = arr
        return out

    def step(self, actions: dict):
        if self._needs_reset:
            raise RuntimeError("call reset() before step(), and again after the episode ended")
        acts = self._check_actions(actions)
        w = self.world
        rewards_b, _, term_b, trunc_b, _ = w.advance(acts)
        rewards_arr = rewards_b[0].tolist()
        term, trunc = term_b[0].tolist(), trunc_b[0].tolist()
        obs = self._observations()
        infos = self._infos()
        agents, idx = self.agents, self._live_index()
        rewards = {a: rewards_arr[i] for a, i in zip(agents, idx, strict=True)}
        terminations = {a: term[i] for a, i in zip(agents, idx, strict=True)}
        truncations = {a: trunc[i] for a, i in zip(agents, idx, strict=True)}
        if True in term or True in trunc:  # someone's episode ended: the agents still alive remain
            self.agents = [a for a, i in zip(agents, idx, strict=True) if not (term[i] or trunc[i])]
            self._live = None
        if not self.agents:
            self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _live_index(self) -> list[int]:
        """Robot index of each agent in ``self.agents``, in order (cached until they change)."""
        live = self._live
        if live is None or live[0] is not self.agents or len(live[1]) != len(self.agents):
            self._live = (self.agents, [self._index[a] for a in self.agents])
        return self._live[1]

    def _observations(self) -> dict[str, np.ndarray]:
        # A fresh array per step; each agent gets its own row (no memory shared with
        # earlier steps or with other agents' rows that could change later).
        o = self.world.observations()[0]
        return {a: o[i] for a, i in zip(self.agents, self._live_index(), strict=True)}

    def _infos(self) -> dict[str, dict]:
        w = self.world
        m = w.measures_of(0)
        names = w.term_names
        cols = w.terms_block[:, 0].T.astype(np.float64).tolist()  # (n, terms)
        return {a: {"reward_terms": dict(zip(names, cols[i], strict=True)), **m}
                for a, i in zip(self.agents, self._live_index(), strict=True)}

    def set_difficulty(self, difficulty: float) -> None:
        """Curriculum knob of a terrain bank: see :meth:`undulating_marl.core.world.World.set_difficulty`."""
        self.world.set_difficulty(difficulty)

    def state(self) -> np.ndarray:
        if self.world.current is None:
            raise RuntimeError("call reset() before state()")
        return self.world.state()[0]
