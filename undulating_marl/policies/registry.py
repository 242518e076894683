"""The scripted controllers' registry: :class:`ControllerConfig` (every variant's
parameters), the control laws by name (:data:`CONTROL_LAWS`, filled by
:func:`control_law`) and the named variants (:data:`CONTROLLER_VARIANTS`, filled by
:func:`register_variant`).

Two laws register here: ``paper`` (:mod:`~undulating_marl.policies.controller`, eqs.
(1), (3) and (5), with the variants ``paper``, ``paper_no_tilt``, ``lookahead``,
``lookahead_pf`` and ``safe_lookahead``) and ``safe``
(:mod:`~undulating_marl.policies.safe`, the variant ``safe``). Neither imports the
other: :func:`control` runs the law that a config names (:attr:`ControllerConfig.law`).
The package imports both, so the tables are full once any part of it is imported.
A variant of your own is ``register_variant("name", ControllerConfig(...))``; every
place that takes a policy by name (``ScriptedPolicy``, ``evaluate --policies``,
``make_policy``) then knows it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from undulating_marl.core._validation import check_bool, check_int, check_positive, check_real, set_field
from undulating_marl.core.robot import RobotConfig, RobotState, SimConfig
from undulating_marl.core.task import TaskConfig, TaskState
from undulating_marl.core.terrain import Terrain

__all__ = ["ControllerConfig", "ControlLaw", "CONTROL_LAWS", "control_law", "CONTROLLER_VARIANTS",
           "register_variant", "controller_variant", "control"]


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """Parameters of the scripted controller (the paper gives none; these are ours)."""

    sigma: float = 0.8
    """Eq. (1) gain (rad/s): the yaw rate when the target is 90 degrees off the heading."""
    d0: float = 10.0
    """Eq. (5) leader slow-down distance (m): v_1 = v_max / (1 + max_j d_j / d0)."""
    v_max: float | None = None
    """Eq. (5) top speed (m/s); None uses the robot's ``v_max``."""
    tilt: bool = True
    """Tilt stabilisation (eq. 3) during gathering."""
    tilt_in_path_following: bool = False
    """Keep tilt stabilisation on during path following (the paper turns it off)."""
    tilt_candidates: int = 21
    """Candidate yaw rates, evenly over [-omega_max, omega_max], plus the eq. (1) rate."""
    lookahead: int = 1
    """Steps a candidate yaw rate is held for when its tilt is predicted (paper: 1)."""
    clearance: float = 0.0
    """Collision awareness (not in the paper; 0 turns it off): a candidate yaw rate must
    keep the robot's predicted position at least this far (m) from every other robot's
    current position. Where no approaching candidate does, the robot steps aside with
    the clear candidate nearest the eq. (1) rate, and waits (v = 0) if none is clear."""

    safe: bool = False
    """Use the ``safe`` controller (:mod:`undulating_marl.policies.safe`) instead of
    eq. (3): whole commands chosen under a discrete-time barrier on spacing, a terrain
    look-ahead on tilt, parking and a side-aware deadlock breaker. The fields below are its."""
    speed_scales: tuple[float, ...] = (1.0, 0.5, 0.0)
    """``safe``: candidate speeds as fractions of the nominal speed (eq. (5)'s, or
    ``v_max`` while gathering with ``full_speed_gathering``)."""
    spacing: float = 2.5
    """``safe``: the barrier's distance D (m); collisions are counted below 2 body radii."""
    barrier_gamma: float = 0.5
    """``safe``: the barrier's decay rate gamma in (0, 1]: h(k+1) >= (1 - gamma) h(k)."""
    theta_cap: float = 0.25
    """``safe``: candidates whose worst predicted theta exceeds this are dropped while others remain."""
    progress_slack: float = 0.8
    """``safe``: candidates that gain at least (1 - this) of the best gain in utility over
    standing still (progress as a fraction of the nominal command's, less the heading
    still to turn) compete on tilt."""
    progress_slack_following: float = 0.0
    """``safe``: the same slack while path following (0: the most useful safe command)."""
    heading_weight: float = 1.0
    """``safe``: weight of the heading still to turn at the horizon, (1 - cos error) / 2."""
    stall: float = 0.5
    """``safe``: a robot whose best safe utility is more than this below its best unconstrained one is blocked."""
    detour: float = 1.5
    """``safe``: a stalled robot steers for its goal rotated this far (rad), to the side
    away from the robot that obstructs it or, where none does, its nearest one."""
    full_speed_gathering: bool = True
    """``safe``: while gathering, followers drive at ``v_max`` (slowing only so as not to
    overshoot their slots) instead of eq. (5)'s share, so that near robots arrive early and
    park instead of crawling on slopes."""
    margin_floor: float | None = 0.2
    """``safe``: candidates whose lowest predicted stability margin (1 flat, 0 tipping)
    falls below this are unsafe while others remain; None turns the floor off."""
    park_radius: float = 0.8
    """``safe``: while gathering, a follower this close (m) to its slot, and the waiting
    leader, stand and turn to their flattest heading (0: the leader only)."""
    full_speed_following: bool = True
    """``safe``: while path following too, followers drive at ``v_max`` (no overshoot)
    instead of eq. (5)'s share, so that one that fell behind (a slot that swung at a
    waypoint, a detour for tilt) catches up at once and eq. (5) slows the leader less."""
    tilt_trigger: float | None = 0.2
    """``safe``: a follower whose most useful safe command has a worst predicted theta
    above this trades progress for tilt with at least ``trigger_slack`` (while path
    following too, where ``progress_slack_following`` is 0); None turns it off."""
    trigger_slack: float = 0.7
    """``safe``: the progress slack of a follower over ``tilt_trigger``."""
    leader_tilt_trigger: float | None = 0.24
    """``safe``: ``tilt_trigger`` for the leader (higher: its detours swing every slot); None: off."""
    leader_trigger_slack: float = 0.3
    """``safe``: the progress slack of the leader over ``leader_tilt_trigger``."""
    switchback: float | None = 0.22
    """``safe``: while gathering, a follower whose bearing to its slot would tilt it above
    this theta on the local slope steers instead along the nearest bearing that does not,
    as a mountain road's switchback (:func:`~undulating_marl.policies.safe.switchback_goals`);
    None turns it off."""

    def __post_init__(self) -> None:
        check_bool("ControllerConfig", "safe", self.safe)
        check_bool("ControllerConfig", "full_speed_gathering", self.full_speed_gathering)
        if self.margin_floor is not None:
            set_field(self, "margin_floor", check_real("ControllerConfig", "margin_floor", self.margin_floor))
            if not -1.0 <= self.margin_floor < 1.0:
                raise ValueError(f"ControllerConfig.margin_floor must be in [-1, 1) or None, got {self.margin_floor}")
        check_bool("ControllerConfig", "full_speed_following", self.full_speed_following)
        # thetas in [0, 1), the switchback's above 0 (a cap of 0 would leave only the contours)
        for name, open_low in (("tilt_trigger", False), ("leader_tilt_trigger", False), ("switchback", True)):
            if getattr(self, name) is not None:
                value = check_real("ControllerConfig", name, getattr(self, name))
                set_field(self, name, value)
                low_ok = value > 0.0 if open_low else value >= 0.0
                if not (low_ok and value < 1.0):
                    raise ValueError(f"ControllerConfig.{name} must be a theta in {'(' if open_low else '['}0, 1) "
                                     f"or None, got {value}")
        for name in ("trigger_slack", "leader_trigger_slack"):
            set_field(self, name, check_real("ControllerConfig", name, getattr(self, name)))
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"ControllerConfig.{name} must be in [0, 1], got {getattr(self, name)}")
        set_field(self, "park_radius", check_real("ControllerConfig", "park_radius", self.park_radius))
        if self.park_radius < 0:
            raise ValueError(f"ControllerConfig.park_radius must be >= 0, got {self.park_radius}")
        scales = tuple(float(x) for x in np.atleast_1d(np.asarray(self.speed_scales, dtype=float)))
        if not scales or not all(np.isfinite(x) and 0.0 <= x <= 1.0 for x in scales):
            raise ValueError(f"ControllerConfig.speed_scales must be fractions in [0, 1], got {self.speed_scales!r}")
        set_field(self, "speed_scales", scales)
        for name in ("spacing", "theta_cap", "detour"):
            set_field(self, name, check_positive("ControllerConfig", name, getattr(self, name)))
        for name in ("progress_slack", "progress_slack_following", "heading_weight", "stall"):
            set_field(self, name, check_real("ControllerConfig", name, getattr(self, name)))
            if getattr(self, name) < 0:
                raise ValueError(f"ControllerConfig.{name} must be >= 0, got {getattr(self, name)}")
        gamma = check_real("ControllerConfig", "barrier_gamma", self.barrier_gamma)
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"ControllerConfig.barrier_gamma must be in (0, 1], got {gamma}")
        set_field(self, "barrier_gamma", gamma)
        set_field(self, "sigma", check_positive("ControllerConfig", "sigma", self.sigma))
        set_field(self, "d0", check_positive("ControllerConfig", "d0", self.d0))
        if self.v_max is not None:
            set_field(self, "v_max", check_positive("ControllerConfig", "v_max", self.v_max))
        check_bool("ControllerConfig", "tilt", self.tilt)
        check_bool("ControllerConfig", "tilt_in_path_following", self.tilt_in_path_following)
        check_int("ControllerConfig", "tilt_candidates", self.tilt_candidates, minimum=2)
        check_int("ControllerConfig", "lookahead", self.lookahead, minimum=1)
        set_field(self, "clearance", check_real("ControllerConfig", "clearance", self.clearance))
        if self.clearance < 0:
            raise ValueError(f"ControllerConfig.clearance must be >= 0, got {self.clearance}")

    @property
    def law(self) -> str:
        """The name of the control law that runs this config (:data:`CONTROL_LAWS`)."""
        return "safe" if self.safe else "paper"


#: A control law: the world state and a config -> commands ``(v, omega)``, each (B, n),
#: in m/s and rad/s.
ControlLaw = Callable[[RobotState, TaskState, Terrain, RobotConfig, SimConfig, TaskConfig, ControllerConfig],
                      tuple[np.ndarray, np.ndarray]]

#: Control law name -> function, filled by :func:`control_law`.
CONTROL_LAWS: dict[str, ControlLaw] = {}

#: Variant name -> its config, filled by :func:`register_variant`. ``paper`` is the
#: paper's controller exactly (the default baseline); ``paper_no_tilt`` is it without
#: eq. (3). Beyond the paper: ``lookahead`` scores a candidate by its worst tilt over 3
#: steps; ``lookahead_pf`` keeps that on while path following too; ``safe_lookahead``
#: adds collision awareness (2.5 m clearance) to ``lookahead``; ``safe`` is the law of
#: :mod:`~undulating_marl.policies.safe`. ``baselines/reproduce_paper.py`` measures
#: where each helps.
CONTROLLER_VARIANTS: dict[str, ControllerConfig] = {}


def control_law(name: str) -> Callable[[ControlLaw], ControlLaw]:
    """Function decorator: register a control law under ``name``; a name registered
    twice raises ``ValueError``."""
    def register(law: ControlLaw) -> ControlLaw:
        if name in CONTROL_LAWS:
            raise ValueError(f"control law {name!r} is registered twice")
        CONTROL_LAWS[name] = law
        return law

    return register


def register_variant(name: str, config: ControllerConfig) -> ControllerConfig:
    """Register ``config`` as the scripted variant ``name`` (a policy by that name is then
    the scripted controller with it). A name registered twice raises ``ValueError``, and
    a config that is not a :class:`ControllerConfig` raises ``TypeError``."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a scripted variant's name must be a non-empty string, got {name!r}")
    if not isinstance(config, ControllerConfig):
        raise TypeError(f"scripted variant {name!r} must be a ControllerConfig, got {type(config).__name__}")
    if name in CONTROLLER_VARIANTS:
        raise ValueError(f"scripted variant {name!r} is registered twice")
    CONTROLLER_VARIANTS[name] = config
    return config


def controller_variant(name: str) -> ControllerConfig:
    """The config of a named variant; unknown names raise ``ValueError`` naming the known ones."""
    if name not in CONTROLLER_VARIANTS:
        raise ValueError(f"unknown controller variant {name!r}; known: {sorted(CONTROLLER_VARIANTS)}")
    return CONTROLLER_VARIANTS[name]


def control(robots: RobotState, task: TaskState, terrain: Terrain, robot: RobotConfig, sim: SimConfig,
            task_cfg: TaskConfig, cfg: ControllerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Commands (v, omega), each (B, n), for every robot from the world state: the law
    that ``cfg`` names (:attr:`ControllerConfig.law`) with ``cfg``."""
    return CONTROL_LAWS[cfg.law](robots, task, terrain, robot, sim, task_cfg, cfg)
