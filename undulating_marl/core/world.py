"""The batched world: B environments of n robots, stepped as one array operation.

:class:`World` owns the terrain, the robot states, the task state and the random
generator, and produces observations, the global state, reward terms and done flags.
The PettingZoo env is a World with B = 1 plus dict plumbing; the vectorised env uses
the same class with B > 1. The physics comes from :mod:`undulating_marl.core.robot` only.

Observation of one robot: float32, egocentric, bounded; its layout (size, slices,
bounds, meaning) is the one table in :mod:`undulating_marl.core.observations`, printed there.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from undulating_marl.core import _kernels, _step_kernels
from undulating_marl.core import observations as obs_layout
from undulating_marl.core._validation import (
    check_bool,
    check_choice,
    check_int,
    check_positive,
    check_range,
    from_mapping,
    set_field,
)
from undulating_marl.core.formation import Formation, make_formation
from undulating_marl.core.guidance import leader_law, steering_goals
from undulating_marl.core.rewards import (
    COMPILED_TERMS,
    REWARD_TERMS,
    RewardWeights,
    TermInputs,
    combine,
    compute_terms,
)
from undulating_marl.core.robot import (
    Pose,
    RobotConfig,
    RobotState,
    SimConfig,
    init_state,
    pose,
    step_with_pose,
)
from undulating_marl.core.robots import make_robot_model
from undulating_marl.core.starts import sample_starts
from undulating_marl.core.task import DONE, TaskConfig, TaskState, init_task, update_task
from undulating_marl.core.terrain import (
    DEFAULT_BOUNDS,
    GaussianHillsTerrain,
    Terrain,
    local_frame,
    make_terrain,
)

__all__ = ["EnvConfig", "World", "DISCRETE_ACTIONS"]

#: Discrete action k -> (v, omega) as fractions of (v_max, omega_max).
DISCRETE_ACTIONS = np.array(
    [[v, w] for v in (0.0, 0.5, 1.0) for w in (-1.0, 0.0, 1.0)], dtype=np.float32
)


#: Sane upper bounds of the size settings (each costs memory per robot or per step).
MAX_ROBOTS = 10_000
MAX_NEIGHBOURS = 256
MAX_PATCH = 64
_REDRAWN = ("hills", "procedural")
_HILLS_RANDOM = frozenset({"n_hills", "bounds", "height_range", "width_range"})


def _describe(terrain: Any) -> str:
    if isinstance(terrain, (str, os.PathLike)):
        return repr(os.fspath(terrain))
    return type(terrain).__name__


def _default_terrain() -> Terrain:
    return GaussianHillsTerrain.random(seed=0, n_hills=14, bounds=DEFAULT_BOUNDS)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Every setting of the environment. Unknown keyword arguments raise ``ValueError``.

    ``terrain`` is a kind name (see ``terrain.TERRAIN_KINDS``) with ``terrain_params``,
    a :class:`Terrain`, a 2-D heightmap array or a ``.npy``/``.npz`` path.
    """

    n_robots: int = 10
    """Robots per environment, the leader (robot 0) included (2 to 10,000)."""
    formation: Any = "paper"
    """Formation name (``formation.FORMATION_KINDS``), (n, 2) array or Formation."""
    formation_spacing: float = 10.0
    """Metres per unit of a named formation's offsets (the paper's formation: 10 m)."""
    terrain: Any = None
    """None: 14 seeded Gaussian hills over [-100, 100]^2 m (heights -6..10 m)."""
    terrain_params: Mapping[str, Any] | None = None
    """The fields of the terrain kind named by ``terrain`` (or ``cell_size``/``origin`` of a
    heightmap array or file)."""
    terrain_randomize: bool = False
    """Redraw the terrain from the episode's seed at every reset: the default hills,
    ``"hills"`` (``terrain_params`` are ``GaussianHillsTerrain.random``'s: ``n_hills``,
    ``bounds``, ``height_range``, ``width_range``) or ``"procedural"`` (its ``seed`` is
    drawn; the other parameters stay). Any other terrain is refused at construction."""
    task: Any = None
    """The task: a :class:`~undulating_marl.core.task.TaskConfig`, a mapping of its fields,
    or its ``kind`` alone: ``"gathering"`` (None; reach the formation around a waiting
    leader) or ``"mission"`` (gather, then follow the waypoints; Figure 2). Its waypoints
    are in map coordinates; None: 8 on a 40 m circle around the map's centre. The
    keyword shorthands ``allocation``, ``swap_neighbours``, ``formation_tolerance``,
    ``waypoint_radius`` and ``waypoints`` set its fields (see :meth:`from_settings`)."""
    sim: Any = None
    """How motion is integrated: a :class:`~undulating_marl.core.robot.SimConfig` or a
    mapping of its fields (``dt`` 1.2 s, the paper's sampling interval; ``substeps``;
    ``boundary``; ``dtype``). Its ``freeze_toppled`` always follows :attr:`topple`. The
    keyword shorthands ``dt``, ``substeps``, ``boundary`` and ``dtype`` set its fields."""
    controlled: str = "followers"
    """``"followers"`` (the default scenario: the leader runs the paper's leader law) or
    ``"all"`` robots, the leader included, are agents."""
    action_type: str = "continuous"
    """``"continuous"`` (Box(-1, 1, (2,))) or ``"discrete"`` (Discrete(9))."""
    max_cycles: int = 300
    """Steps before truncation (the default scenario's 300 steps are 6 minutes at dt 1.2 s)."""
    topple: str = "terminate"
    """A toppled robot ends its agent's episode (``"terminate"``) or is only penalised
    and keeps driving (``"penalty"``)."""
    start_spread: float = 60.0
    """Side (m) of the square, centred on the field, where robots start."""
    start_margin: float = 0.3
    """Smallest stability margin (1 flat, 0 tipping), over every heading, of the ground
    where a robot may start: starts are drawn only where a robot can turn on the spot
    and stay comfortably stable. Reset raises ``ValueError`` if the start square has too
    little such ground."""
    n_neighbours: int = 4
    """Nearest other robots in each observation (3 entries each; 0 to 256)."""
    obs_scale: float = 20.0
    """Length scale s (m) of the observation's tanh(d / s) distances."""
    heightmap_patch: int = 0
    """Side (cells) of an egocentric height patch in the observation; 0 for none."""
    patch_spacing: float = 2.0
    """Distance (m) between the height patch's sample points."""
    reward_weights: Any = None
    """A RewardWeights or a mapping term -> weight (others keep their defaults; see
    :mod:`undulating_marl.core.rewards`)."""
    robot: Any = None
    """A RobotConfig or a mapping of its fields."""
    robot_model: Any = "diff_drive"
    """What the two action entries mean: a name of :data:`undulating_marl.core.robots.ROBOT_MODELS`
    (``"diff_drive"``: speed and yaw rate; ``"ackermann"``: speed and steering) or a
    :class:`~undulating_marl.core.robots.RobotModel`."""

    def __post_init__(self) -> None:
        check_int("EnvConfig", "n_robots", self.n_robots, minimum=2, maximum=MAX_ROBOTS)
        set_field(self, "formation_spacing",
                  check_positive("EnvConfig", "formation_spacing", self.formation_spacing))
        check_bool("EnvConfig", "terrain_randomize", self.terrain_randomize)
        check_choice("EnvConfig", "controlled", self.controlled, ("all", "followers"))
        check_choice("EnvConfig", "action_type", self.action_type, ("continuous", "discrete"))
        check_int("EnvConfig", "max_cycles", self.max_cycles, minimum=1, maximum=2**62)  # an int64 step count
        check_choice("EnvConfig", "topple", self.topple, ("terminate", "penalty"))
        set_field(self, "start_spread", check_positive("EnvConfig", "start_spread", self.start_spread))
        set_field(self, "start_margin", check_range("EnvConfig", "start_margin", self.start_margin, 0.0, 1.0,
                                                    inclusive=False))
        check_int("EnvConfig", "n_neighbours", self.n_neighbours, minimum=0, maximum=MAX_NEIGHBOURS)
        set_field(self, "obs_scale", check_positive("EnvConfig", "obs_scale", self.obs_scale))
        check_int("EnvConfig", "heightmap_patch", self.heightmap_patch, minimum=0, maximum=MAX_PATCH)
        set_field(self, "patch_spacing", check_positive("EnvConfig", "patch_spacing", self.patch_spacing))
        set_field(self, "reward_weights", RewardWeights.from_any(self.reward_weights))
        set_field(self, "robot_model", make_robot_model(self.robot_model))
        set_field(self, "robot", _nested("robot", RobotConfig, self.robot))
        task = TaskConfig(kind=self.task) if isinstance(self.task, str) else self.task
        set_field(self, "task", _nested("task", TaskConfig, task))
        sim = _nested("sim", SimConfig, self.sim)
        freeze = self.topple == "terminate"
        set_field(self, "sim", sim if sim.freeze_toppled == freeze else dataclasses.replace(sim, freeze_toppled=freeze))
        if self.terrain_params is not None and not isinstance(self.terrain_params, Mapping):
            raise ValueError(f"EnvConfig.terrain_params must be a mapping, got {self.terrain_params!r}")
        set_field(self, "formation_obj", make_formation(self.formation, self.n_robots, self.formation_spacing))
        if self.terrain_randomize:
            if self.terrain is not None and not (isinstance(self.terrain, str) and self.terrain in _REDRAWN):
                raise ValueError(f"EnvConfig.terrain_randomize redraws the default terrain, 'hills' or "
                                 f"'procedural' at each reset; terrain={_describe(self.terrain)} cannot be "
                                 "redrawn (set terrain_randomize=False, or give a bank of terrains per reset)")
            if self.terrain == "hills":
                unknown = sorted(set(self.terrain_params or {}) - _HILLS_RANDOM)
                if unknown:
                    raise ValueError(f"EnvConfig.terrain_params {unknown} cannot go with terrain='hills' and "
                                     f"terrain_randomize (a random draw takes {sorted(_HILLS_RANDOM)})")
            if self.terrain == "procedural" and "seed" in (self.terrain_params or {}):
                raise ValueError("EnvConfig.terrain_params['seed'] cannot go with terrain_randomize: each reset "
                                 "draws the procedural seed from the episode's seed")
        set_field(self, "terrain_obj", self.build_terrain(None))

    def build_terrain(self, seed: int | None) -> Terrain:
        """The terrain in map coordinates; with ``terrain_randomize``, the draw for
        ``seed`` (None: the first draw, seed 0)."""
        if self.terrain is None:
            if self.terrain_randomize:
                return GaussianHillsTerrain.random(seed=seed or 0, n_hills=14, bounds=DEFAULT_BOUNDS)
            return _default_terrain()
        params = dict(self.terrain_params or {})
        if self.terrain_randomize:
            if self.terrain == "procedural":
                params["seed"] = seed or 0
            elif self.terrain == "hills":
                return GaussianHillsTerrain.random(seed=seed or 0, **params)
        return make_terrain(self.terrain, params)

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any]) -> EnvConfig:
        """An EnvConfig from flat keyword settings, as every env takes them: the fields
        above, plus the shorthands of :data:`SHORTHANDS` for fields of the nested
        ``sim`` and ``task`` configs (``dt=0.6`` is ``sim={"dt": 0.6}``). A shorthand
        and the same field in the nested setting is refused, and so is a misspelled
        name (``ValueError`` listing the accepted ones)."""
        values = dict(settings)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known - set(SHORTHANDS))
        if unknown:
            raise ValueError(f"unknown EnvConfig setting(s) {unknown}; accepted: {sorted(known | set(SHORTHANDS))}")
        for owner in ("sim", "task"):
            extra = {k: values.pop(k) for k in list(values) if SHORTHANDS.get(k) == owner}
            if extra:
                values[owner] = _merge(owner, values.get(owner), extra)
        return cls(**values)

    @classmethod
    def resolve(cls, config: EnvConfig | None, settings: Mapping[str, Any]) -> EnvConfig:
        """``config`` as given, or one built from keyword ``settings`` by
        :meth:`from_settings`; giving both is refused. Every entry point's
        ``__init__(config=None, **settings)`` calls this."""
        if config is not None and settings:
            raise ValueError("pass either config or keyword settings, not both")
        return config if config is not None else cls.from_settings(settings)

    @property
    def obs_size(self) -> int:
        """Length of one robot's observation (:func:`observations.size`)."""
        return obs_layout.size(self.n_neighbours, self.heightmap_patch)

    @property
    def state_size(self) -> int:
        return 10 * self.n_robots + 3 + 2


#: Keyword shorthands of :meth:`EnvConfig.from_settings`: a field of the nested config named.
SHORTHANDS: dict[str, str] = {
    "dt": "sim", "substeps": "sim", "boundary": "sim", "dtype": "sim",
    "allocation": "task", "swap_neighbours": "task", "formation_tolerance": "task",
    "waypoint_radius": "task", "waypoints": "task",
}


def _nested(name: str, cls: type, value: Any) -> Any:
    """EnvConfig's nested config ``name``: None (defaults), a ``cls`` or a mapping of its fields."""
    if value is None:
        return cls()
    if isinstance(value, Mapping):
        return from_mapping(cls, value)
    if not isinstance(value, cls):
        kind = " or a task kind" if name == "task" else ""
        raise ValueError(f"EnvConfig.{name} must be a {cls.__name__}, a mapping of its fields{kind}, got {value!r}")
    return value


def _merge(owner: str, base: Any, extra: dict[str, Any]) -> Any:
    """Nested setting ``base`` of ``owner`` with the shorthand fields ``extra`` added."""
    if base is None:
        return extra
    if isinstance(base, str) and owner == "task":
        return {"kind": base, **extra}
    given = set(base) if isinstance(base, Mapping) else (
        {f.name for f in dataclasses.fields(base)} if dataclasses.is_dataclass(base) else set())
    if isinstance(base, Mapping):
        both = sorted(given & set(extra))
        if both:
            raise ValueError(f"EnvConfig: {both} given both as shorthand and in {owner}=...; give each once")
        return {**base, **extra}
    if dataclasses.is_dataclass(base):
        return dataclasses.replace(base, **extra)  # type: ignore[type-var]
    return base  # not a config: EnvConfig.__post_init__ names the bad value


class World:
    """B environments of one config, stepped together. See the module docstring."""

    def __init__(self, config: EnvConfig, batch: int = 1):
        self.config = config
        self.batch = check_int("World", "batch", batch, minimum=1)
        #: The terrain in the simulation's frame: the map moved so that its bounds are
        #: centred on (0, 0). Every position of the state is local; map coordinates are
        #: ``pos + origin`` (float64). A centred map (the default) is its own local frame.
        self.terrain: Terrain
        self.terrain, self.origin = local_frame(config.terrain_obj)  # type: ignore[attr-defined]
        self.formation: Formation = config.formation_obj  # type: ignore[attr-defined]
        self.sim: SimConfig = config.sim
        #: The task with its waypoints in the simulation's frame (given ones moved by
        #: ``-origin``; the default circle is already around the map's centre).
        self.task_cfg: TaskConfig = config.task
        if config.task.waypoints is not None and self.origin != (0.0, 0.0):
            self.task_cfg = dataclasses.replace(config.task, waypoints=config.task.waypoints - np.asarray(self.origin))
        elif config.task.waypoints is None:
            self.task_cfg = dataclasses.replace(config.task, waypoints=config.task.route)
        self.robot_cfg: RobotConfig = config.robot
        self.weights = config.reward_weights.as_dict()
        # float32 weights for the compiled sum: numpy rounds a Python float so against a float32 term
        self._weights32 = np.array([self.weights[k] for k in REWARD_TERMS], dtype=np.float32)
        self.n = config.n_robots
        self.rng = np.random.default_rng()
        self.robots: RobotState | None = None
        self.task: TaskState | None = None
        self.pose: Pose | None = None
        self._pair: np.ndarray | None = None
        self._near: tuple[np.ndarray, ...] | None = None
        self._goals: np.ndarray | None = None
        self.steps = np.zeros(batch, dtype=np.int64)
        self.alive = np.ones((batch, self.n), dtype=bool)
        #: (B, n) robots whose episode ended by termination (not the time limit), since reset.
        self.terminated = np.zeros((batch, self.n), dtype=bool)
        self.last_terms: dict[str, np.ndarray] = {}
        self._terms_block: np.ndarray | None = None

    # ------------------------------------------------------------------ reset
    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None, envs: np.ndarray | None = None) -> None:
        """Reset all environments, or only those in the boolean mask ``envs``."""
        if seed is not None:
            self.seed(seed)
        if self.config.terrain_randomize:
            self.terrain, self.origin = local_frame(self.config.build_terrain(int(self.rng.integers(2**31))))
        idx = np.arange(self.batch) if envs is None else np.flatnonzero(envs)
        pos, psi = sample_starts(self.rng, len(idx), self.n, self.terrain, self.robot_cfg, self.sim,
                                 self.config.start_spread, self.config.start_margin)
        fresh = init_state(pos, psi, self.terrain, self.sim)
        fresh_task = init_task(fresh.pos, fresh.psi, self.formation, self.task_cfg)
        if self.robots is None or envs is None:
            self._set_state(fresh, fresh_task)
        else:
            self._set_state(_scatter(self.robots, fresh, idx), _scatter(self.task, fresh_task, idx))
        self.steps[idx] = 0
        self.alive[idx] = True
        self.terminated[idx] = False
        if self._terms_block is None:
            block = np.zeros((len(REWARD_TERMS), self.batch, self.n), dtype=np.float32)
        else:  # a new block: the old one may have been handed out in infos
            keep = np.ones((self.batch, 1), dtype=np.float32)
            keep[idx] = 0.0
            block = self._terms_block * keep
        self._terms_block = block
        self.last_terms = dict(zip(REWARD_TERMS, block, strict=True))

    @property
    def terms_block(self) -> np.ndarray:
        """(terms, B, n) float32: the rows of :attr:`last_terms` in ``REWARD_TERMS`` order."""
        assert self._terms_block is not None, "reset first"
        return self._terms_block

    # ------------------------------------------------------------------ step
    def clip_actions(self, actions: np.ndarray) -> np.ndarray:
        """Actions as (B, n, 2) fractions of (v_max, omega_max) in [-1, 1]."""
        if self.config.action_type == "discrete":
            return DISCRETE_ACTIONS[actions]
        return np.minimum(np.maximum(actions, -1.0), 1.0)

    def step_actions(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`step` from policy actions, (B, n, 2) fractions of (v_max, omega_max)
        clipped to [-1, 1] or (B, n) discrete (see :meth:`clip_actions`); the control
        term is half the squared norm of the clipped action."""
        a = self.clip_actions(actions)
        effort = 0.5 * (a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1])
        v, omega = self.config.robot_model.commands(a, self.robot_cfg)
        return self.step(v, omega, effort)

    def advance(self, actions: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray, np.ndarray,
                                                    np.ndarray]:
        """One step with the episode bookkeeping every entry point shares: returns
        ``(rewards, terms, terminated, truncated, was_alive)``, each (B, n).

        ``terminated``/``truncated`` are True on the step a robot's episode ends, and
        only for robots that were alive before it (``was_alive``). Afterwards
        :attr:`alive` leaves them out and :attr:`terminated` remembers which ended by
        termination; with ``controlled="followers"`` the scripted leader leaves with the
        last agent. A robot that has left is frozen and earns 0 until its environment
        is reset. ``actions`` are already validated (see ``_actions``)."""
        was_alive = self.alive.copy()
        terms = self.step_actions(actions)
        rewards = self._block_rewards(self._terms_block)
        term, trunc = self.done_flags()
        term &= was_alive
        trunc &= was_alive
        self.alive &= ~(term | trunc)
        self.terminated |= term
        if self.config.controlled == "followers":
            self.alive[:, 0] &= self.alive[:, 1:].any(axis=1)
        return rewards, terms, term, trunc, was_alive

    def _set_state(self, robots: RobotState, task: TaskState, p: Pose | None = None) -> None:
        self.robots, self.task = robots, task
        self.pose = p if p is not None else pose(robots, self.robot_cfg)
        self._pair = None
        self._near: tuple[np.ndarray, ...] | None = None
        self._goals: np.ndarray | None = None

    def goals(self) -> np.ndarray:
        """(B, n, 2) steering goals of the current state (see module docstring), cached."""
        if self._goals is None:
            assert self.robots is not None and self.task is not None
            self._goals = steering_goals(self.robots, self.task, self.task_cfg)[0]
        return self._goals

    def _nearest_parts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(order, rx, ry, d2), each (B, n, K) with K = max(n_neighbours, 1) capped at
        n - 1: every robot's K nearest others (nearest first, ties by lower index), their
        offsets x_j - x_i, y_j - y_i and squared distances, the same numbers as
        an all-pairs search would give, from the compiled neighbour search (all pairs for
        few robots, a cell grid for many). Cached per step."""
        if self._near is None:
            assert self.robots is not None
            k = min(max(self.config.n_neighbours, 1), self.n - 1)
            self._near = _kernels.nearest_from_positions(self.robots.pos, k)
        return self._near  # type: ignore[return-value]

    def _collisions(self) -> np.ndarray:
        """(B, n) bool: a robot within two body radii of another."""
        thr = (2.0 * self.robot_cfg.body_radius) ** 2
        return self._nearest_parts()[3][..., 0] < thr  # nearest other within the radius <=> any other

    def _min_d2(self) -> np.ndarray:
        """(B,) smallest squared distance between two robots of each environment."""
        return self._nearest_parts()[3][..., 0].min(axis=-1)

    def step(self, v: np.ndarray, omega: np.ndarray, effort: np.ndarray) -> dict[str, np.ndarray]:
        """Advance every environment one control step under commands (B, n).

        ``effort`` (B, n) is the control term of the scaled action. When
        ``controlled == "followers"`` column 0 of v/omega is replaced by the leader law.
        Returns the reward terms; done flags are read with :meth:`done_flags`.
        """
        assert self.robots is not None and self.task is not None, "reset first"
        robots, task = self.robots, self.task
        if self.config.controlled == "followers":
            lv, lw = leader_law(robots, task, self.task_cfg, self.robot_cfg, self.sim)
            v = np.array(v, dtype=lv.dtype, copy=True)
            omega = np.array(omega, dtype=lw.dtype, copy=True)
            v[:, 0], omega[:, 0] = lv, lw
        goals_before = self.goals()
        new, p = step_with_pose(robots, v, omega, self.terrain, self.robot_cfg, self.sim, active=self.alive)
        self.steps += 1
        new_task = update_task(task, new.pos, new.psi, self.formation, self.task_cfg, self.steps)
        self._set_state(new, new_task, p)
        inputs = TermInputs(goals_before=goals_before, pos_before=robots.pos, pos_after=new.pos, z_before=robots.z,
                            z_after=new.z, slot_distance=new_task.distances, theta=p.theta, margin=p.margin,
                            toppled_before=robots.toppled, topple_ends=self.config.topple == "terminate",
                            phase_before=task.phase, phase_after=new_task.phase, done_phase=DONE,
                            collision=self._collisions(), effort=effort)
        # One fresh float32 block (terms, B, n) per step; each term is a row of it,
        # computed in the state's dtype and rounded once to float32 on the way in.
        block = np.empty((len(REWARD_TERMS), self.batch, self.n), dtype=np.float32)
        k = len(COMPILED_TERMS)
        self._compiled_terms(inputs, block[:k])
        if len(REWARD_TERMS) > k:  # terms added to the registry: their Python functions
            alive = self.alive.astype(np.float32) if not self.alive.all() else np.float32(1.0)
            compute_terms(inputs, alive, block[k:], REWARD_TERMS[k:])
        terms = dict(zip(REWARD_TERMS, block, strict=True))
        self._terms_block = block
        self.last_terms = terms
        return terms

    def _compiled_terms(self, inputs: TermInputs, out: np.ndarray) -> None:
        """The built-in terms (``rewards.COMPILED_TERMS``) in one kernel, into ``out``
        (terms, B, n): the numbers of their functions in :mod:`undulating_marl.core.rewards`."""
        _step_kernels.reward_terms(
            inputs.goals_before, inputs.pos_before, inputs.pos_after, inputs.slot_distance, self.pose,
            inputs.toppled_before, inputs.topple_ends, inputs.phase_after, inputs.phase_before, DONE,
            inputs.collision, inputs.effort, self.alive, out=out)

    def rewards(self, terms: Mapping[str, np.ndarray]) -> np.ndarray:
        """(B, n) weighted sum of any ``terms`` (name -> (B, n)) with the config's weights."""
        return combine(terms, self.weights)

    def _block_rewards(self, block: np.ndarray) -> np.ndarray:
        """(B, n) weighted sum of a term block (terms in ``REWARD_TERMS`` order), the
        same numbers as :meth:`rewards` of its rows, compiled."""
        return _step_kernels.combine(block, self._weights32)

    def done_flags(self) -> tuple[np.ndarray, np.ndarray]:
        """(terminated, truncated), each (B, n) bool, for robots alive before this step."""
        assert self.robots is not None and self.task is not None
        return _step_kernels.done_flags(
            self.task.phase, DONE, self.robots.toppled, self.robots.out_of_bounds,
            self.config.topple == "terminate", self.sim.boundary == "terminate", self.steps,
            self.config.max_cycles)

    # ------------------------------------------------------------------ observations
    def observations(self) -> np.ndarray:
        """(B, n, obs_size) float32, laid out as in the module docstring. A new array
        on every call."""
        assert self.robots is not None and self.task is not None
        return _step_kernels.observations(self)

    def _patch(self, c: np.ndarray, sn: np.ndarray) -> np.ndarray:
        r = self.robots
        assert r is not None
        m = self.config.heightmap_patch
        g = (np.arange(m) - 0.5 * (m - 1)) * self.config.patch_spacing
        fw, rt = np.meshgrid(g[::-1], g, indexing="ij")  # rows: ahead first
        fw, rt = fw.ravel(), rt.ravel()
        x = r.pos[..., 0:1] + fw * c[..., None] + rt * sn[..., None]
        y = r.pos[..., 1:2] + fw * sn[..., None] - rt * c[..., None]
        x, y = self.terrain.bounds.clip(x, y)
        z = self.terrain.height(x.astype(r.pos.dtype), y.astype(r.pos.dtype))
        return np.tanh((z - r.z[..., None]) / 2.0).astype(np.float32)

    def state(self) -> np.ndarray:
        """(B, state_size) float32 global state for centralised critics.

        Per robot: x, y scaled to [-1, 1] over the bounds, cos psi, sin psi, v / v_max,
        omega / omega_max, theta, margin, target offset tanh(dx / s), tanh(dy / s);
        then the phase one-hot and the current waypoint scaled to [-1, 1].
        """
        assert self.robots is not None and self.task is not None
        r, b, s, p = self.robots, self.terrain.bounds, self.config.obs_scale, self.pose
        sx = 2.0 / (b.xmax - b.xmin)
        sy = 2.0 / (b.ymax - b.ymin)
        d = self.task.targets - r.pos
        per = np.stack([
            (r.pos[..., 0] - b.xmin) * sx - 1.0, (r.pos[..., 1] - b.ymin) * sy - 1.0,
            np.cos(r.psi), np.sin(r.psi), r.v / self.robot_cfg.v_max, r.omega / self.robot_cfg.omega_max,
            p.theta, p.margin, np.tanh(d[..., 0] / s), np.tanh(d[..., 1] / s),
        ], axis=-1).reshape(self.batch, -1)
        wp = self.task_cfg.waypoints[self.task.waypoint]
        wps = np.clip(np.stack([(wp[:, 0] - b.xmin) * sx - 1.0, (wp[:, 1] - b.ymin) * sy - 1.0], -1), -1, 1)
        phase = _PHASE_ONE_HOT[self.task.phase]
        return np.concatenate([np.clip(per, -1.0, 1.0), phase, wps], axis=-1).astype(np.float32)

    def measures(self) -> dict[str, np.ndarray]:
        """Team measures per environment (B,): P(k), Q(k), phase and waypoint."""
        assert self.robots is not None and self.task is not None
        return {
            "P": self.task.distances.sum(-1).astype(np.float64),
            "Q": np.sqrt(self._min_d2()).astype(np.float64),
            "phase": self.task.phase.astype(np.float64),
            "waypoint": self.task.waypoint.astype(np.float64),
        }


_PHASE_ONE_HOT = np.eye(3, dtype=np.float32)


def _scatter(old: Any, new: Any, idx: np.ndarray) -> Any:
    """Copy of dataclass ``old`` with rows ``idx`` replaced by ``new``'s rows."""
    out = {}
    for f in dataclasses.fields(old):
        arr = getattr(old, f.name).copy()
        arr[idx] = getattr(new, f.name)
        out[f.name] = arr
    return type(old)(**out)
