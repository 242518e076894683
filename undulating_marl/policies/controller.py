"""The paper's controller, batched: target chasing (eq. 1), tilt stabilisation (eq. 3)
and speed consensus (eq. 5), on top of the task's allocation and phases (eq. 4, Fig. 2).

:func:`paper_control`, the control law ``paper`` of the registry
(:mod:`~undulating_marl.policies.registry`), maps the world state (robot states and task
state, all (B, n, ...)) to commands ``v`` (m/s) and ``omega`` (rad/s) for every robot.
It runs no simulation of its own: the tilt stabiliser's one-step look-ahead calls
:func:`~undulating_marl.core.robot.predict`, the same motion model the env steps with.
Eqs. (1) and (5) and the steering goals live in :mod:`undulating_marl.core.guidance`,
which the env's scripted leader uses too.

Steering goal of each robot: a follower chases its allocated slot; the leader chases
the current waypoint while path following (mission task) and holds still while the
formation gathers around it.

The variants this module registers
(:data:`~undulating_marl.policies.registry.CONTROLLER_VARIANTS`), picked by name:

* ``"paper"``: the paper's controller exactly, tilt stabilisation during gathering only.
* ``"paper_no_tilt"``: the same without tilt stabilisation (the paper's Fig. 5).
* Beyond the paper (its conclusion names the limits):

  - ``"lookahead"``: candidate yaw rates are judged by the worst tilt over a 3-step
    look-ahead instead of the next step only;
  - ``"lookahead_pf"``: the same, kept on while path following;
  - ``"safe_lookahead"``: ``lookahead`` plus collision awareness: candidates must keep
    2.5 m from the other robots, and a robot with none waits.

The variant ``"safe"`` (whole commands (v, omega) chosen under a discrete-time control
barrier function on spacing, a 3-step terrain look-ahead on tilt with switchbacks and a
trigger on its peaks, full-speed followers, parking while gathering, and a side-aware
deadlock breaker) is another law, in :mod:`undulating_marl.policies.safe`.
``ControllerConfig``, ``CONTROLLER_VARIANTS``, ``controller_variant`` and ``control``
are the registry's, importable from here too.
"""

from __future__ import annotations

import numpy as np

from undulating_marl.core.guidance import chase_rate, consensus_speeds, steering_goals
from undulating_marl.core.robot import RobotConfig, RobotState, SimConfig, predict, theta_at
from undulating_marl.core.task import GATHERING, PATH_FOLLOWING, TaskConfig, TaskState
from undulating_marl.core.terrain import Terrain
from undulating_marl.policies.registry import (
    CONTROLLER_VARIANTS,
    ControllerConfig,
    control,
    control_law,
    controller_variant,
    register_variant,
)

__all__ = [
    "ControllerConfig",
    "CONTROLLER_VARIANTS",
    "controller_variant",
    "chase_rate",
    "consensus_speeds",
    "steering_goals",
    "tilt_stabilise",
    "paper_control",
    "control",
]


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


@control_law("paper")
def paper_control(
    robots: RobotState,
    task: TaskState,
    terrain: Terrain,
    robot: RobotConfig,
    sim: SimConfig,
    task_cfg: TaskConfig,
    cfg: ControllerConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Commands (v, omega), each (B, n), of the paper's law: eq. (1) chasing, eq. (5)
    speeds, and eq. (3) tilt stabilisation (with ``cfg.clearance``, collision awareness)
    where ``cfg`` turns it on."""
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


register_variant("paper", ControllerConfig())
register_variant("paper_no_tilt", ControllerConfig(tilt=False))
register_variant("lookahead", ControllerConfig(lookahead=3))
register_variant("lookahead_pf", ControllerConfig(lookahead=3, tilt_in_path_following=True))
register_variant("safe_lookahead", ControllerConfig(lookahead=3, clearance=2.5))
