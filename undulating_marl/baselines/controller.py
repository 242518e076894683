"""The paper's controller, batched: target chasing (eq. 1), tilt stabilisation (eq. 3)
and speed consensus (eq. 5), on top of the task's allocation and phases (eq. 4, Fig. 2).

:func:`control` maps the world state (robot states and task state, all (B, n, ...))
to commands ``v`` (m/s) and ``omega`` (rad/s) for every robot. It runs no simulation of
its own: the tilt stabiliser's one-step look-ahead calls :func:`~undulating_marl.core.robot.predict`, the
same motion model the env steps with. Eqs. (1) and (5) and the steering goals live in
:mod:`undulating_marl.core.guidance`, which the env's scripted leader uses too.

Steering goal of each robot: a follower chases its allocated slot; the leader chases
the current waypoint while path following (mission task) and holds still while the
formation gathers around it.

Variants (:data:`CONTROLLER_VARIANTS`), picked by name:

* ``"paper"``: the paper's controller exactly, tilt stabilisation during gathering only.
* ``"paper_no_tilt"``: the same without tilt stabilisation (the paper's Fig. 5).
* Beyond the paper (its conclusion names the limits):

  - ``"lookahead"``: candidate yaw rates are judged by the worst tilt over a 3-step
    look-ahead instead of the next step only;
  - ``"lookahead_pf"``: the same, kept on while path following;
  - ``"safe_lookahead"``: ``lookahead`` plus collision awareness: candidates must keep
    2.5 m from the other robots, and a robot with none waits;
  - ``"safe"``: whole commands (v, omega) chosen under a discrete-time control barrier
    function on spacing, a 3-step terrain look-ahead on tilt with switchbacks and a
    trigger on its peaks, full-speed followers, parking while gathering, and a
    side-aware deadlock breaker (:mod:`undulating_marl.baselines.safe`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from undulating_marl.core._validation import check_bool, check_int, check_positive, check_real, set_field
from undulating_marl.core.guidance import chase_rate, consensus_speeds, steering_goals
from undulating_marl.core.robot import RobotConfig, RobotState, SimConfig, predict, theta_at
from undulating_marl.core.task import GATHERING, PATH_FOLLOWING, TaskConfig, TaskState
from undulating_marl.core.terrain import Terrain

__all__ = [
    "ControllerConfig",
    "CONTROLLER_VARIANTS",
    "controller_variant",
    "chase_rate",
    "consensus_speeds",
    "steering_goals",
    "tilt_stabilise",
    "control",
]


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
    """Use the ``safe`` controller (:mod:`undulating_marl.baselines.safe`) instead of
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
    as a mountain road's switchback (:func:`~undulating_marl.baselines.safe.switchback_goals`);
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


#: Named variants. ``paper`` is the paper's controller exactly (the default baseline);
#: ``paper_no_tilt`` is it without eq. (3). Beyond the paper: ``lookahead`` scores a
#: candidate by its worst tilt over 3 steps; ``lookahead_pf`` keeps that on while path
#: following too; ``safe_lookahead`` adds collision awareness (2.5 m clearance) to
#: ``lookahead``. ``baselines/reproduce_paper.py`` measures where each helps.
CONTROLLER_VARIANTS: dict[str, ControllerConfig] = {
    "paper": ControllerConfig(),
    "paper_no_tilt": ControllerConfig(tilt=False),
    "lookahead": ControllerConfig(lookahead=3),
    "lookahead_pf": ControllerConfig(lookahead=3, tilt_in_path_following=True),
    "safe_lookahead": ControllerConfig(lookahead=3, clearance=2.5),
    "safe": ControllerConfig(safe=True, lookahead=3, tilt_candidates=10),
}


def controller_variant(name: str) -> ControllerConfig:
    """The config of a named variant; unknown names raise ``ValueError``."""
    if name not in CONTROLLER_VARIANTS:
        raise ValueError(f"unknown controller variant {name!r}; known: {sorted(CONTROLLER_VARIANTS)}")
    return CONTROLLER_VARIANTS[name]


def tilt_stabilise(
    robots: RobotState,
    goals: np.ndarray,
    v: np.ndarray,
    omega_chase: np.ndarray,
    terrain: Terrain,
    robot: RobotConfig,
    sim: SimConfig,
    cfg: ControllerConfig,
    use_tilt: np.ndarray | bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (3), minimising theta: among candidate yaw rates (a grid over the allowed
    range plus the eq. (1) rate), keep those whose predicted distance to the goal one
    step ahead is no larger than now; take the one with the smallest predicted theta
    (worst over ``cfg.lookahead`` steps). Where none qualifies, keep eq. (1).

    With ``cfg.clearance`` > 0 a candidate must also keep that distance from the other
    robots; where ``use_tilt`` is False the qualifying candidate nearest the eq. (1)
    rate is taken instead of the least tilted. A robot with no approaching candidate
    that keeps the clearance steps aside (the clear candidate nearest eq. (1)). Returns
    the yaw rates and a mask of the robots that should wait (v = 0): no candidate at
    all keeps the clearance.
    """
    dt = robots.psi.dtype
    grid = np.linspace(-robot.omega_max, robot.omega_max, cfg.tilt_candidates, dtype=dt)
    shape = robots.psi.shape + (cfg.tilt_candidates + 1,)
    # The eq. (1) rate comes first so that it wins ties (argmin takes the first): on
    # flat ground every candidate has theta = 0 and the robot should just chase.
    cand = np.empty(shape, dtype=dt)
    cand[..., 0] = omega_chase
    cand[..., 1:] = grid
    # A candidate axis of size 1 on the start state: predict() broadcasts it, so what
    # depends on the start only (its slope factor) is computed once per robot.
    pos = robots.pos[..., None, :]
    psi = robots.psi[..., None]
    grad = robots.grad[..., None, :]
    vv = v[..., None]
    gx, gy = goals[..., 0, None], goals[..., 1, None]
    d0 = goals - robots.pos
    now = np.sqrt(d0[..., 0] * d0[..., 0] + d0[..., 1] * d0[..., 1])[..., None]
    worst = None
    ok = None
    clear = None
    for k in range(cfg.lookahead):
        pos, psi, grad = predict(pos, psi, grad, vv, cand, terrain, sim.dt)
        th = theta_at(grad, psi)
        worst = th if worst is None else np.maximum(worst, th)
        if k == 0:
            dx, dy = pos[..., 0] - gx, pos[..., 1] - gy
            ok = np.sqrt(dx * dx + dy * dy) <= now + 1e-6
            if cfg.clearance > 0:
                clear = _clear_of_others(pos, robots.pos, cfg.clearance)
                ok = ok & clear
    score = np.where(use_tilt if np.ndim(use_tilt) == 0 else np.asarray(use_tilt)[..., None],
                     worst, np.abs(cand - cand[..., :1]))
    score = np.where(ok, score, np.inf)
    best = np.argmin(score, axis=-1)
    chosen = np.take_along_axis(cand, best[..., None], axis=-1)[..., 0]
    any_ok = ok.any(axis=-1)
    omega = np.where(any_ok, chosen, omega_chase)
    if clear is None:
        return omega, np.zeros(robots.psi.shape, dtype=bool)
    # Blocked: no approaching candidate keeps the clearance. Step aside instead, with the
    # clear candidate nearest the eq. (1) rate; wait only if no candidate is clear.
    aside = np.where(clear, np.abs(cand - cand[..., :1]), np.inf)
    aside_rate = np.take_along_axis(cand, np.argmin(aside, axis=-1)[..., None], axis=-1)[..., 0]
    any_clear = clear.any(axis=-1)
    omega = np.where(any_ok, omega, np.where(any_clear, aside_rate, omega_chase))
    wait = ~any_ok & ~any_clear
    return omega, wait


def _clear_of_others(pred: np.ndarray, pos: np.ndarray, clearance: float) -> np.ndarray:
    """(B, n, C): predicted positions (B, n, C, 2) at least ``clearance`` from every other
    robot's current position (B, n, 2)."""
    n = pos.shape[-2]
    dx = pred[:, :, :, None, 0] - pos[:, None, None, :, 0]  # (B, n, C, n)
    dy = pred[:, :, :, None, 1] - pos[:, None, None, :, 1]
    d2 = dx * dx + dy * dy
    eye = np.eye(n, dtype=bool)[None, :, None, :]
    d2 = np.where(eye, np.inf, d2)
    return d2.min(axis=-1) >= clearance * clearance


def control(
    robots: RobotState,
    task: TaskState,
    terrain: Terrain,
    robot: RobotConfig,
    sim: SimConfig,
    task_cfg: TaskConfig,
    cfg: ControllerConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Commands (v, omega), each (B, n), for every robot from the world state."""
    if cfg.safe:
        from undulating_marl.baselines.safe import safe_control

        return safe_control(robots, task, terrain, robot, sim, task_cfg, cfg)
    dt = robots.psi.dtype
    v_max = cfg.v_max if cfg.v_max is not None else robot.v_max
    goals, has_goal = steering_goals(robots, task, task_cfg)
    omega = np.clip(chase_rate(robots.pos, robots.psi, goals, min(cfg.sigma, robot.omega_max)),
                    -robot.omega_max, robot.omega_max)
    v = consensus_speeds(task.distances.astype(dt, copy=False), v_max, cfg.d0, sim.dt)
    if task_cfg.kind == "mission":
        # the leader does not overshoot its waypoint either
        wd = np.sqrt(((goals[:, 0] - robots.pos[:, 0]) ** 2).sum(axis=-1))
        v[:, 0] = np.minimum(v[:, 0], wd / sim.dt)
    v = np.where(has_goal, v, dt.type(0.0))
    omega = np.where(has_goal, omega, dt.type(0.0))
    phase = task.phase[:, None]
    use_tilt = np.zeros(robots.psi.shape, dtype=bool)
    if cfg.tilt:
        use_tilt |= phase == GATHERING
        if cfg.tilt_in_path_following:
            use_tilt |= phase == PATH_FOLLOWING
    use_tilt &= has_goal
    use_cand = use_tilt | (has_goal if cfg.clearance > 0 else False)
    if use_cand.any():
        stab, wait = tilt_stabilise(robots, goals, v, omega, terrain, robot, sim, cfg, use_tilt)
        omega = np.where(use_cand, stab, omega)
        v = np.where(use_cand & wait, dt.type(0.0), v)
    return v.astype(dt, copy=False), omega.astype(dt, copy=False)
