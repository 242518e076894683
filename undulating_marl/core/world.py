"""The batched world: B environments of n robots, stepped as one array operation.

:class:`World` holds one :class:`~undulating_marl.core.step.WorldState` and the
random generator, and steps it through the pure core step
(:func:`undulating_marl.core.step.step`), which has the whole order of a step and the
episode bookkeeping. The PettingZoo env is a World with B = 1 plus dict plumbing; the
vectorised env, the SB3 VecEnv and the Gymnasium env use the same class. The settings
are :class:`~undulating_marl.core.config.EnvConfig` (re-exported here).

Observation of one robot: float32, egocentric, bounded; its layout (size, slices,
bounds, meaning) is the one table in :mod:`undulating_marl.core.observations`, printed there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from undulating_marl.core import step as core
from undulating_marl.core._validation import check_field_indices, check_int, check_range
from undulating_marl.core.config import DISCRETE_ACTIONS, SHORTHANDS, EnvConfig
from undulating_marl.core.formation import Formation
from undulating_marl.core.rewards import combine
from undulating_marl.core.robot import Pose, RobotConfig, RobotState, SimConfig, pose
from undulating_marl.core.task import TaskConfig, TaskState
from undulating_marl.core.terrain import Terrain
from undulating_marl.core.terrain_bank import TerrainBank

__all__ = ["EnvConfig", "World", "DISCRETE_ACTIONS", "SHORTHANDS"]


class World:
    """B environments of one config, stepped together. See the module docstring.

    The current state is ``current`` (None before the first reset); ``robots``,
    ``task``, ``pose``, ``steps``, ``alive``, ``terminated`` and ``last_terms`` read it.
    """

    def __init__(self, config: EnvConfig, batch: int = 1):
        self.config = config
        self.batch = check_int("World", "batch", batch, minimum=1)
        self.params: core.Params = core.make_params(config)
        self.n = config.n_robots
        self.rng = np.random.default_rng()
        self.current: core.WorldState | None = None
        self._obs: np.ndarray | None = None  # the last step's observations, until read
        self._no_field = np.zeros(self.batch, np.int64)
        self._view: tuple | None = None
        self._check_pool(self.params.difficulty)

    # ------------------------------------------------------------------ views
    @property
    def terrain(self) -> Terrain:
        """The terrain in the simulation's frame (see :attr:`origin`); with a bank, the
        view of each environment's field (field 0 for all before the first reset)."""
        field = self._no_field if self.current is None else self.current.field
        view = self._view
        if view is None or view[0] is not self.params.terrain or view[1] is not field:
            # one object while the fields stay (renderers compare terrains by identity)
            view = self._view = (self.params.terrain, field, core.terrain_of(self.params, field))
        return view[2]

    def set_difficulty(self, difficulty: float) -> None:
        """The curriculum knob of a terrain bank: from the next reset of each environment
        on, its field is drawn among those of difficulty at most ``difficulty`` (in [0, 1]).
        Running episodes keep their fields."""
        if not self.config.is_bank:
            raise ValueError("set_difficulty needs a terrain bank or split (terrain='train', 'test', 'real' "
                             "or a TerrainBank)")
        d = check_range("World.set_difficulty", "difficulty", difficulty, 0.0, 1.0)
        if d < self.params.min_difficulty:
            raise ValueError(f"World.set_difficulty: difficulty {d!r} is below the config's min_difficulty "
                             f"{self.params.min_difficulty!r}")
        self._check_pool(d)
        self.params = dataclasses.replace(self.params, difficulty=d)

    def fields_option(self, options: Mapping[str, Any] | None, key: str, *, strict: bool = True) -> np.ndarray | None:
        """The field indices a reset's ``options`` pin (``options[key]``: one index when
        ``key == "field"``, one per environment for ``"fields"``), checked as integers in
        range with the option named; None when the option is absent. With ``strict``,
        any other option key is refused (``ValueError``)."""
        if not options:
            return None
        if not isinstance(options, Mapping):
            raise ValueError(f"reset options must be a dict, got {type(options).__name__}")
        if strict:
            unknown = sorted(map(str, set(options) - {key}))
            if unknown:
                raise ValueError(f"unknown reset option(s) {unknown}; accepted: [{key!r}]")
        if key not in options:
            return None
        bank = self.params.terrain
        if not isinstance(bank, TerrainBank):
            raise ValueError(f"reset option {key!r} pins a field of a terrain bank or split; this env's terrain "
                             "has a single field")
        value = options[key]
        if key == "field" and (isinstance(value, (list, tuple)) or getattr(value, "ndim", 0) != 0):
            raise ValueError(f"reset option 'field' must be one integer field index, got {value!r}")
        return check_field_indices(key, value, self.batch, len(bank))

    def _check_pool(self, difficulty: float) -> None:
        """A bank must hold a field in [min_difficulty, difficulty] (``ValueError`` otherwise)."""
        bank = self.params.terrain
        if isinstance(bank, TerrainBank):
            bank.pool(difficulty, self.params.min_difficulty)

    @property
    def difficulty(self) -> float:
        """The current curriculum level (see :meth:`set_difficulty`)."""
        return self.params.difficulty

    @property
    def origin(self) -> tuple[float, float]:
        """The map point that is the simulation's (0, 0): map coordinates are ``pos + origin``."""
        return self.params.origin

    @property
    def task_cfg(self) -> TaskConfig:
        """The task, its waypoints in the simulation's frame."""
        return self.params.task

    @property
    def sim(self) -> SimConfig:
        return self.params.sim

    @property
    def robot_cfg(self) -> RobotConfig:
        return self.params.robot

    @property
    def formation(self) -> Formation:
        return self.params.formation

    @property
    def weights(self) -> dict[str, float]:
        return self.config.reward_weights.as_dict()  # type: ignore[no-any-return]

    def _state(self) -> core.WorldState:
        if self.current is None:
            raise RuntimeError("reset the world first")
        return self.current

    @property
    def robots(self) -> RobotState:
        return self._state().robots

    @robots.setter
    def robots(self, robots: RobotState) -> None:
        """Replace the robots (tests and tools): pose, goals and neighbours follow."""
        s = self._state()
        self.current = core.WorldState(robots=robots, task=s.task, pose=pose(robots, self.robot_cfg),
                                       steps=s.steps, alive=s.alive, terminated=s.terminated, terms=s.terms,
                                       field=s.field, key=s.key, potential_start=s.potential_start,
                                       **core._derived(robots, s.task, self.params))
        self._obs = None

    @property
    def task(self) -> TaskState:
        return self._state().task

    @property
    def pose(self) -> Pose:
        return self._state().pose

    @property
    def steps(self) -> np.ndarray:
        """(B,) steps since each environment's reset."""
        return np.zeros(self.batch, dtype=np.int64) if self.current is None else self.current.steps

    @property
    def alive(self) -> np.ndarray:
        """(B, n) robots still in their episode (all before the first reset)."""
        return np.ones((self.batch, self.n), dtype=bool) if self.current is None else self.current.alive

    @property
    def terminated(self) -> np.ndarray:
        """(B, n) robots whose episode ended by termination (not the time limit), since reset."""
        return np.zeros((self.batch, self.n), dtype=bool) if self.current is None else self.current.terminated

    @property
    def terms_block(self) -> np.ndarray:
        """(terms, B, n) float32: the last step's terms in :attr:`term_names` order."""
        return self._state().terms

    @property
    def last_terms(self) -> dict[str, np.ndarray]:
        """The last step's terms by name, each (B, n) (rows of :attr:`terms_block`)."""
        return dict(zip(self.term_names, self._state().terms, strict=True))

    @property
    def term_names(self) -> tuple[str, ...]:
        """The env's reward terms in order: the built-in ones (``rewards.REWARD_TERMS``),
        then the user terms its ``reward_weights`` name."""
        return self.params.term_names

    # ------------------------------------------------------------------ reset
    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None, envs: np.ndarray | None = None,
              fields: np.ndarray | None = None) -> None:
        """Reset all environments, or only those in the boolean mask ``envs``; with a
        terrain bank, ``fields`` pins the reset environments' fields (else drawn)."""
        if seed is not None:
            self.seed(seed)
        if self.config.terrain_randomize:
            self.params = core.make_params(self.config, self.config.build_terrain(int(self.rng.integers(2**31))))
        idx = np.arange(self.batch) if envs is None else np.flatnonzero(envs)
        fresh = core.initial_state(self.rng, self.params, len(idx), fields)
        self.current = fresh if self.current is None or envs is None else core.merge(self.current, fresh, idx)
        self._obs = None

    # ------------------------------------------------------------------ step
    def advance(self, actions: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray, np.ndarray,
                                                    np.ndarray]:
        """One step of :func:`undulating_marl.core.step.step` (the episode bookkeeping
        every entry point shares): returns ``(rewards, terms, terminated, truncated,
        was_alive)``, each (B, n) (terms by name).

        ``terminated``/``truncated`` are True on the step a robot's episode ends, and
        only for robots that were alive before it (``was_alive``). Afterwards
        :attr:`alive` leaves them out and :attr:`terminated` remembers which ended by
        termination; with ``controlled="followers"`` the scripted leader leaves with the
        last agent. A robot that has left is frozen and earns 0 until its environment
        is reset. ``actions`` are already validated (see ``_actions``)."""
        self.current, res = core.step(self._state(), actions, self.params)
        self._obs = res.obs
        return res.rewards, self.last_terms, res.terminated, res.truncated, res.was_alive

    def goals(self) -> np.ndarray:
        """(B, n, 2) steering goals of the current state."""
        return self._state().goals

    def rewards(self, terms: Mapping[str, np.ndarray]) -> np.ndarray:
        """(B, n) weighted sum of any ``terms`` (name -> (B, n)) with the config's weights."""
        return combine(terms, self.weights)

    # ------------------------------------------------------------------ reading the state
    def observations(self) -> np.ndarray:
        """(B, n, obs_size) float32, laid out as in :mod:`undulating_marl.core.observations`.
        A new array on every call (the first call after a step hands out the step's)."""
        obs, self._obs = self._obs, None
        return obs if obs is not None else core.observe(self._state(), self.params)

    def state(self) -> np.ndarray:
        """(B, state_size) float32 global state for centralised critics (see
        :func:`undulating_marl.core.step.global_state`)."""
        return core.global_state(self._state(), self.params)

    def measures(self) -> dict[str, np.ndarray]:
        """Team measures per environment (B,): P(k), Q(k), phase and waypoint (and with a
        bank ``field``)."""
        return core.measures(self._state(), self.params)

    def measures_of(self, b: int = 0) -> dict[str, float | int]:
        """Environment ``b``'s measures as Python numbers, for an env's ``infos``: floats,
        and ``field`` (with a bank) an int."""
        return {k: (int(v[b]) if k == "field" else float(v[b])) for k, v in self.measures().items()}
