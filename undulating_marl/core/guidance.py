"""Guidance laws of the task: the steering goals, eq. (1) target chasing and eq. (5)
speed consensus, batched over (B, n, ...).

They belong to the core because the task itself uses them: with
``controlled="followers"`` the leader is not an agent and the env drives it by
:func:`leader_law` (the paper's leader, tilt stabilisation off), and every observation
and the ``progress`` term are measured against :func:`steering_goals`. The scripted
controller (:mod:`undulating_marl.policies.controller`) builds on the same functions, so the
env's leader and the scripted policy's leader are one law.
"""

from __future__ import annotations

import numpy as np

from undulating_marl.core import _guidance_kernels, _task_kernels
from undulating_marl.core.robot import RobotConfig, RobotState, SimConfig
from undulating_marl.core.task import PATH_FOLLOWING, TaskConfig, TaskState

__all__ = ["chase_rate", "consensus_speeds", "steering_goals", "progress_potential", "leader_law", "LEADER_SIGMA", "LEADER_D0"]

#: Eq. (1) gain (rad/s) and eq. (5) slow-down distance (m) of the env's scripted leader:
#: the scripted controller's defaults (``ControllerConfig.sigma``, ``.d0``).
LEADER_SIGMA = 0.8
LEADER_D0 = 10.0


def chase_rate(pos: np.ndarray, psi: np.ndarray, goal: np.ndarray, sigma: float) -> np.ndarray:
    """Eq. (1): omega = sigma * sign(e x f) * sin(arccos(e . f)) = sigma * sin(alpha).

    ``e`` is the heading and ``f`` the unit vector to the goal, in the ground plane;
    alpha is the signed angle from e to f (positive: goal on the left, turn left).
    Zero when the robot is on its goal.
    """
    return _guidance_kernels.chase_rate(pos, psi, goal, sigma)


def consensus_speeds(distances: np.ndarray, v_max: float, d0: float, dt: float) -> np.ndarray:
    """Eq. (5) speeds (B, n) from each robot's distance to its slot (B, n).

    Leader (column 0): v_max / (1 + max_j d_j / d0). Follower i: v_max * d_i / max_j d_j,
    so the farthest moves at v_max and all arrive together; 0 when every follower is
    on its slot (the division is guarded). No follower overshoots its slot in one step:
    its speed is capped at d_i / dt here.
    """
    return _guidance_kernels.consensus_speeds(distances, v_max, d0, dt)


def steering_goals(robots: RobotState, task: TaskState, task_cfg: TaskConfig) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's steering goal (B, n, 2) and whether it has one (B, n).

    Followers steer to their allocated slots. The leader steers to the current
    waypoint while path following and has no goal otherwise (Figure 2: the followers
    gather around a leader that waits; its "goal" is then its own position). Compiled
    (``_task_kernels.goals_potential``, the kernel the step's task update runs)."""
    goals = _of_task(robots, task, task_cfg)[0]
    has = np.ones(task.distances.shape, dtype=bool)
    has[:, 0] = task.phase == PATH_FOLLOWING
    return goals, has


def _of_task(robots: RobotState, task: TaskState, task_cfg: TaskConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return _task_kernels.goals_potential(robots.pos, task.targets, task.distances, task.phase, task.waypoint,
                                         task_cfg.route, task_cfg.kind == "mission", task_cfg.self_allocation,
                                         PATH_FOLLOWING)


def progress_potential(robots: RobotState, task: TaskState, task_cfg: TaskConfig) -> np.ndarray:
    """(B, n) each robot's distance still to go (m), the potential whose change is the
    ``progress`` reward term: a follower's distance to its allocated slot; the leader's,
    in the mission task, the distance to its current waypoint plus the length of the
    route from there to the last waypoint (0 in the gathering task, where the leader
    has no goal of its own). Slot motion and reallocation are part of the change, so
    the term's sum over an episode telescopes to (start - end potential): a goal that
    moves cannot be farmed (a spinning leader's followers gain nothing by chasing).
    With ``task_cfg.self_allocation`` every follower's is the team's, the followers' mean."""
    return _of_task(robots, task, task_cfg)[1]


def leader_law(robots: RobotState, task: TaskState, task_cfg: TaskConfig, robot: RobotConfig, sim: SimConfig,
               sigma: float = LEADER_SIGMA, d0: float = LEADER_D0,
               goals: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Commands (v, omega), each (B,), of the scripted leader (robot 0): the paper's
    law with tilt stabilisation off, exactly column 0 of the scripted controller's
    ``paper_no_tilt`` commands. It waits while the formation gathers, then chases the
    current waypoint at its eq. (5) speed, never overshooting it in one step. ``goals``
    may pass the state's steering goals where the caller has them (``WorldState.goals``:
    :func:`steering_goals` of the same robots and task)."""
    dt = robots.psi.dtype
    if goals is None:
        goals = steering_goals(robots, task, task_cfg)[0]
    omega = np.clip(chase_rate(robots.pos[:, :1], robots.psi[:, :1], goals[:, :1], min(sigma, robot.omega_max)),
                    -robot.omega_max, robot.omega_max)[:, 0]
    v = consensus_speeds(task.distances.astype(dt, copy=False), robot.v_max, d0, sim.dt)[:, 0]
    if task_cfg.kind == "mission":
        wd = np.sqrt(((goals[:, 0] - robots.pos[:, 0]) ** 2).sum(axis=-1))
        v = np.minimum(v, wd / sim.dt)
    has = task.phase == PATH_FOLLOWING  # the leader has a goal only then (steering_goals)
    v = np.where(has, v, dt.type(0.0))
    omega = np.where(has, omega, dt.type(0.0))
    return v.astype(dt, copy=False), omega.astype(dt, copy=False)
