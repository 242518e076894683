"""The environment's settings: :class:`EnvConfig`, one frozen, validated dataclass that
holds the nested :class:`~undulating_marl.core.robot.SimConfig`,
:class:`~undulating_marl.core.task.TaskConfig` and
:class:`~undulating_marl.core.robot.RobotConfig`, with every field documented where it
is declared. Every env's ``**settings`` go through :meth:`EnvConfig.from_settings`.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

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
from undulating_marl.core.formation import make_formation
from undulating_marl.core.rewards import RewardWeights
from undulating_marl.core.robot import RobotConfig, SimConfig
from undulating_marl.core.robots import make_robot_model
from undulating_marl.core.splits import SPLITS, split_bank
from undulating_marl.core.task import TaskConfig
from undulating_marl.core.terrain import (
    DEFAULT_BOUNDS,
    GaussianHillsTerrain,
    Terrain,
    make_terrain,
)
from undulating_marl.core.terrain_bank import TerrainBank

__all__ = ["EnvConfig", "DISCRETE_ACTIONS", "SHORTHANDS", "MAX_ROBOTS", "MAX_NEIGHBOURS", "MAX_PATCH"]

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
    a :class:`~undulating_marl.core.terrain.Terrain`, a 2-D heightmap array or a ``.npy``/``.npz`` path.
    """

    n_robots: int = 10
    """Robots per environment, the leader (robot 0) included (2 to 10,000)."""
    formation: Any = "paper"
    """Formation name (``formation.FORMATION_KINDS``), (n, 2) array or Formation."""
    formation_spacing: float = 10.0
    """Metres per unit of a named formation's offsets (the paper's formation: 10 m)."""
    terrain: Any = None
    """None: 14 seeded Gaussian hills over [-100, 100]^2 m (heights -6..10 m). A kind
    name (``terrain.TERRAIN_KINDS``), a Terrain, a 2-D heightmap array, a ``.npy``/``.npz``
    path, a split name ``"train"``, ``"test"`` or ``"real"`` (a bank of fields, each
    environment drawing its own at its reset: :mod:`undulating_marl.core.splits`) or a
    :class:`~undulating_marl.core.terrain_bank.TerrainBank`."""
    terrain_params: Mapping[str, Any] | None = None
    """The fields of the terrain kind named by ``terrain`` (or ``cell_size``/``origin`` of a
    heightmap array or file). For a split or bank: ``size`` and ``seed`` of the split
    (``splits.split_bank``) and ``difficulty``, the curriculum knob in [0, 1]: resets
    draw among the fields of difficulty at most this (default 1: all), and at least
    ``min_difficulty`` (default 0)."""
    terrain_randomize: bool = False
    """Redraw the terrain from the episode's seed at every reset: the default hills,
    ``"hills"`` (``terrain_params`` are ``GaussianHillsTerrain.random``'s: ``n_hills``,
    ``bounds``, ``height_range``, ``width_range``) or ``"procedural"`` (its ``seed`` is
    drawn; the other parameters stay). Any other terrain is refused at construction."""
    task: Any = None
    """The task: a :class:`~undulating_marl.core.task.TaskConfig`, a mapping of its fields,
    with its ``kind``: ``"gathering"`` (the default; reach the formation around a waiting
    leader) or ``"mission"`` (gather, then follow the waypoints; Figure 2). Its waypoints
    are in map coordinates; None: 8 on a 40 m circle around the map's centre. The
    keyword shorthands ``kind``, ``allocation``, ``swap_neighbours``,
    ``formation_tolerance``, ``waypoint_radius``, ``waypoints`` and ``self_allocation``
    set its fields (see :meth:`from_settings`): ``kind="mission"``. The kind alone as
    ``task="mission"`` still works in 0.10 with a ``FutureWarning`` and goes in 1.0; the
    benchmark's named tasks are :mod:`undulating_marl.envs.tasks`."""
    sim: Any = None
    """How motion is integrated: a :class:`~undulating_marl.core.robot.SimConfig` or a
    mapping of its fields (``dt`` 1.2 s, the paper's sampling interval; ``substeps``;
    ``boundary``; ``dtype``). Its ``freeze_toppled`` always follows :attr:`topple`. The
    keyword shorthands ``dt``, ``substeps``, ``boundary`` and ``dtype`` set its fields."""
    controlled: str = "followers"
    """``"followers"`` (the default task: the leader runs the paper's leader law) or
    ``"all"`` robots, the leader included, are agents."""
    action_type: str = "continuous"
    """``"continuous"`` (Box(-1, 1, (2,))) or ``"discrete"`` (Discrete(9))."""
    max_cycles: int = 300
    """Steps before truncation (the default task's 300 steps are 6 minutes at dt 1.2 s)."""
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
    sensing_range: float | None = None
    """Limited sensing: neighbours farther than this (m) are not seen (their entries are
    0, "present" 0); None: unlimited."""
    sensing_dropout: float = 0.0
    """Limited communication: each neighbour entry is lost with this probability in
    [0, 1) at every step, independently (a counter-based hash of the episode's key, the
    step and the pair: the step stays a pure function of the state)."""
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
    """What the two action entries mean: a name of :data:`~undulating_marl.core.robots.base.ROBOT_MODELS`
    (``"diff_drive"``: speed and yaw rate; ``"ackermann"``: speed and steering) or a
    :class:`~undulating_marl.core.robots.base.RobotModel`."""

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
        if self.sensing_range is not None:
            set_field(self, "sensing_range", check_positive("EnvConfig", "sensing_range", self.sensing_range))
        set_field(self, "sensing_dropout", check_range("EnvConfig", "sensing_dropout", self.sensing_dropout,
                                                       0.0, 1.0))
        if self.sensing_dropout >= 1.0:
            raise ValueError("EnvConfig.sensing_dropout must be below 1 (1 would hide every neighbour)")
        set_field(self, "obs_scale", check_positive("EnvConfig", "obs_scale", self.obs_scale))
        check_int("EnvConfig", "heightmap_patch", self.heightmap_patch, minimum=0, maximum=MAX_PATCH)
        set_field(self, "patch_spacing", check_positive("EnvConfig", "patch_spacing", self.patch_spacing))
        set_field(self, "reward_weights", RewardWeights.from_any(self.reward_weights))
        set_field(self, "robot_model", make_robot_model(self.robot_model))
        set_field(self, "robot", _nested("robot", RobotConfig, self.robot))
        if isinstance(self.task, str):
            _warn_kind_string(self.task)
        task = TaskConfig(kind=self.task) if isinstance(self.task, str) else self.task
        set_field(self, "task", _nested("task", TaskConfig, task))
        sim = _nested("sim", SimConfig, self.sim)
        freeze = self.topple == "terminate"
        set_field(self, "sim", sim if sim.freeze_toppled == freeze else dataclasses.replace(sim, freeze_toppled=freeze))
        if self.robot.dynamic is not None:
            self.robot.dynamic.substeps(self.sim.dt)  # a sub-step that does not divide dt, refused here
        if self.terrain_params is not None and not isinstance(self.terrain_params, Mapping):
            raise ValueError(f"EnvConfig.terrain_params must be a mapping, got {self.terrain_params!r}")
        set_field(self, "formation_obj", make_formation(self.formation, self.n_robots, self.formation_spacing))
        if self.terrain_randomize:
            if self.terrain is not None and not (isinstance(self.terrain, str) and self.terrain in _REDRAWN):
                raise ValueError(f"EnvConfig.terrain_randomize redraws the default terrain, 'hills' or "
                                 f"'procedural' at each reset; terrain={_describe(self.terrain)} cannot be "
                                 "redrawn (set terrain_randomize=False; a split such as terrain='train', or a "
                                 "TerrainBank, draws a field per environment at each reset)")
            if self.terrain == "hills":
                unknown = sorted(set(self.terrain_params or {}) - _HILLS_RANDOM)
                if unknown:
                    raise ValueError(f"EnvConfig.terrain_params {unknown} cannot go with terrain='hills' and "
                                     f"terrain_randomize (a random draw takes {sorted(_HILLS_RANDOM)})")
            if self.terrain == "procedural" and "seed" in (self.terrain_params or {}):
                raise ValueError("EnvConfig.terrain_params['seed'] cannot go with terrain_randomize: each reset "
                                 "draws the procedural seed from the episode's seed")
        if self.is_bank:
            knobs = {"difficulty", "min_difficulty"}
            unknown = sorted(set(self.terrain_params or {}) - {"size", "seed"} - knobs)
            if unknown or (isinstance(self.terrain, TerrainBank) and set(self.terrain_params or {}) - knobs):
                raise ValueError(f"EnvConfig.terrain_params {sorted(self.terrain_params or {})}: a split takes "
                                 "'size', 'seed', 'difficulty' and 'min_difficulty', a TerrainBank only the last two")
            check_range("EnvConfig", "terrain_params['difficulty']",
                        (self.terrain_params or {}).get("difficulty", 1.0), 0.0, 1.0)
            low = check_range("EnvConfig", "terrain_params['min_difficulty']",
                              (self.terrain_params or {}).get("min_difficulty", 0.0), 0.0, 1.0)
            if low > self.difficulty:
                raise ValueError(f"EnvConfig.terrain_params: min_difficulty {low} is above difficulty "
                                 f"{self.difficulty}")
        set_field(self, "terrain_obj", self.build_terrain(None))

    @property
    def is_bank(self) -> bool:
        """Whether the terrain is a bank of fields (a split or a TerrainBank)."""
        return isinstance(self.terrain, TerrainBank) or (isinstance(self.terrain, str) and self.terrain in SPLITS)

    @property
    def difficulty(self) -> float:
        """The initial curriculum level of a bank (``terrain_params['difficulty']``, default 1)."""
        return float((self.terrain_params or {}).get("difficulty", 1.0))

    def build_terrain(self, seed: int | None) -> Terrain | TerrainBank:
        """The terrain in map coordinates; with ``terrain_randomize``, the draw for
        ``seed`` (None: the first draw, seed 0)."""
        if self.terrain is None:
            if self.terrain_randomize:
                return GaussianHillsTerrain.random(seed=seed or 0, n_hills=14, bounds=DEFAULT_BOUNDS)
            return _default_terrain()
        params = dict(self.terrain_params or {})
        if self.is_bank:
            if isinstance(self.terrain, TerrainBank):
                return self.terrain
            return split_bank(self.terrain, size=params.get("size"), seed=params.get("seed", 0))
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
        """Length of one robot's observation (:func:`undulating_marl.core.observations.size`)."""
        return obs_layout.size(self.n_neighbours, self.heightmap_patch, self.observed_slots, self.observes_role)

    @property
    def observed_slots(self) -> int:
        """Slots in each observation's ``slots`` block: the followers' with
        ``task.self_allocation``, else 0."""
        return self.n_robots - 1 if self.task.self_allocation else 0

    @property
    def observes_role(self) -> bool:
        """Whether each observation ends (before the slots) with the ``role`` bit, 1 for the
        leader: where the leader is an agent (``controlled="all"``), so that a policy shared
        by every robot can tell the leader's part from a follower's."""
        return self.controlled == "all"

    @property
    def state_size(self) -> int:
        return 10 * self.n_robots + 3 + 2

    @property
    def n_agents(self) -> int:
        """The robots a policy drives: all, or all but the scripted leader (``controlled``)."""
        return self.n_robots - 1 if self.controlled == "followers" else self.n_robots


#: Keyword shorthands of :meth:`EnvConfig.from_settings`: a field of the nested config named.
SHORTHANDS: dict[str, str] = {
    "dt": "sim", "substeps": "sim", "boundary": "sim", "dtype": "sim",
    "allocation": "task", "swap_neighbours": "task", "formation_tolerance": "task",
    "waypoint_radius": "task", "waypoints": "task", "self_allocation": "task", "kind": "task",
}

_KIND_STRING = ("EnvConfig: task={!r} (a task kind given as task=) is deprecated since 0.10.0 and will be refused "
                "in 1.0: give kind={!r}. task= takes a TaskConfig or a mapping of its fields; the benchmark's named "
                "tasks are undulating_marl.envs.tasks (task_settings, make_task, evaluate --task)")


def _warn_kind_string(value: str) -> None:
    import warnings

    if value not in ("gathering", "mission"):
        raise ValueError(f"EnvConfig: task={value!r} is not a task kind ('gathering' or 'mission', given as kind=); "
                         "a named task's settings (gather_steep, paper_mission, ...) come from "
                         "undulating_marl.envs.tasks: task_settings(name, split) or make_task(name, split)")

    from undulating_marl.core._validation import user_stacklevel

    warnings.warn(_KIND_STRING.format(value, value), FutureWarning, stacklevel=user_stacklevel())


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
        if "kind" in extra:
            raise ValueError(f"EnvConfig: task={base!r} and kind={extra['kind']!r} both name the task kind; give "
                             "kind= alone")
        _warn_kind_string(base)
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
