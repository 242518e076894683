"""The formation task: targets, allocation, phases and waypoints (Figure 2), batched.

Pure functions over a :class:`TaskState` shaped by the batch. The env advances it after
every physics step; the scripted controller only reads it. Phases:

* ``GATHERING`` (0): followers chase their slots around the leader; the leader heads
  for the first waypoint (if any) at its eq. (5) speed.
* ``PATH_FOLLOWING`` (1): entered once the formation error is small; the leader
  follows the waypoints. A waypoint is passed when the leader is within
  ``waypoint_radius`` of it and the formation error is small again.
* ``DONE`` (2): the last waypoint was passed (mission task), or the formation was
  reached (gathering task).

"Small" means the mean follower distance to its slot, P(k) / (n - 1), is at most
``formation_tolerance`` metres. Targets are reallocated every control step by
``allocation`` (``"fixed"``, ``"swap"`` = eq. 4, ``"optimal"``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from undulating_marl.core import _task_kernels
from undulating_marl.core._validation import (
    check_array,
    check_choice,
    check_int,
    check_positive,
    set_field,
)
from undulating_marl.core.formation import (
    ALLOCATION_KINDS,
    Formation,
    allocate,
    assigned_targets,
    formation_targets,
    target_distances,
)

__all__ = [
    "GATHERING",
    "PATH_FOLLOWING",
    "DONE",
    "TaskConfig",
    "TaskState",
    "circle_waypoints",
    "init_task",
    "update_task",
    "advance_task",
]

GATHERING, PATH_FOLLOWING, DONE = 0, 1, 2


def circle_waypoints(center: Any = (0.0, 0.0), radius: float = 40.0, count: int = 8,
                     start_angle: float = -np.pi / 2) -> np.ndarray:
    """``count`` waypoints counter-clockwise on a circle, the last one back at the start."""
    radius = check_positive("circle_waypoints", "radius", radius)
    ang = start_angle + 2 * np.pi * np.arange(1, count + 1) / count
    c = np.asarray(center, dtype=np.float64)
    return np.column_stack([c[0] + radius * np.cos(ang), c[1] + radius * np.sin(ang)])


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """What the robots must do.

    ``kind`` is ``"gathering"`` (reach the formation, then done) or ``"mission"``
    (gather, then follow ``waypoints`` (W, 2) in metres to the last one).
    """

    kind: str = "gathering"
    """``"gathering"``: reach the formation, then done; ``"mission"``: then follow the
    waypoints to the last one."""
    allocation: str = "swap"
    """Target allocation each control step: ``"swap"`` (eq. (4)), ``"fixed"`` or ``"optimal"``."""
    formation_tolerance: float = 1.0
    """Mean follower distance to its slot (m) below which the formation is reached."""
    waypoint_radius: float = 3.0
    """Distance (m) at which the leader has reached a waypoint."""
    waypoints: Any = None
    """(W, 2) waypoints for the mission, in metres; None (kept as None): 8 on a 40 m circle
    around (0, 0), the centre of the map in the simulation's frame (see :attr:`route`)."""
    swap_neighbours: int = 0
    """Eq. (4) over every follower pair (0, the paper), or only over pairs among each
    other's k nearest robots (k > 0): O(n k) per step, for hundreds of robots."""
    self_allocation: bool = False
    """True: the agents share the slots out themselves. No follower observes its
    allocated slot (its goal entries read distance 0; the observation's ``slots`` block
    lists every follower slot instead), and each follower's ``formation`` and ``progress``
    terms are the team's: the followers' mean slot distance and its change. The env still
    allocates (``allocation``) to measure the formation error P(k), so success is
    the same test as without; a privileged policy may read the allocation from the state."""

    def __post_init__(self) -> None:
        check_choice("TaskConfig", "kind", self.kind, ("gathering", "mission"))
        check_choice("TaskConfig", "allocation", self.allocation, ALLOCATION_KINDS)
        check_int("TaskConfig", "swap_neighbours", self.swap_neighbours, minimum=0)
        if not isinstance(self.self_allocation, (bool, np.bool_)):
            raise ValueError(f"TaskConfig.self_allocation must be True or False, got {self.self_allocation!r}")
        set_field(self, "self_allocation", bool(self.self_allocation))
        set_field(self, "formation_tolerance",
                  check_positive("TaskConfig", "formation_tolerance", self.formation_tolerance))
        set_field(self, "waypoint_radius", check_positive("TaskConfig", "waypoint_radius", self.waypoint_radius))
        if self.waypoints is not None:
            wp = check_array("TaskConfig", "waypoints", self.waypoints, ndim=2)
            if wp.shape[1] != 2 or wp.shape[0] < 1:
                raise ValueError(f"TaskConfig.waypoints must be (W, 2) with W >= 1, got {wp.shape}")
            set_field(self, "waypoints", wp)

    @property
    def route(self) -> np.ndarray:
        """(W, 2) float64: :attr:`waypoints`, or the default circle where they are None."""
        return _DEFAULT_ROUTE if self.waypoints is None else self.waypoints  # type: ignore[no-any-return]


_DEFAULT_ROUTE = circle_waypoints()
_DEFAULT_ROUTE.setflags(write=False)


@dataclasses.dataclass(frozen=True)
class TaskState:
    """Per-environment task progress. ``targets`` (B, n, 2) are each robot's slot now."""

    assignment: np.ndarray
    targets: np.ndarray
    distances: np.ndarray
    phase: np.ndarray
    waypoint: np.ndarray
    formation_reached: np.ndarray
    steps_to_formation: np.ndarray
    waypoints_passed: np.ndarray

    def index(self, idx: Any) -> TaskState:
        return TaskState(**{f.name: getattr(self, f.name)[idx] for f in dataclasses.fields(self)})


def _targets(pos: np.ndarray, psi: np.ndarray, formation: Formation, assignment: np.ndarray) -> np.ndarray:
    slots = formation_targets(pos[:, 0], psi[:, 0], formation.offsets)
    return assigned_targets(slots, assignment)


def init_task(pos: np.ndarray, psi: np.ndarray, formation: Formation, cfg: TaskConfig) -> TaskState:
    """Task state at reset: initial allocation, phase GATHERING."""
    bsz, n = psi.shape
    if n != formation.n:
        raise ValueError(f"formation has {formation.n} slots but there are {n} robots")
    fixed = np.tile(np.arange(n, dtype=np.intp), (bsz, 1))
    slots = formation_targets(pos[:, 0], psi[:, 0], formation.offsets)
    asg = allocate(cfg.allocation, pos, slots, fixed, cfg.swap_neighbours)
    targets = assigned_targets(slots, asg)
    d = target_distances(pos, targets)
    return TaskState(
        assignment=asg,
        targets=targets,
        distances=d,
        phase=np.full(bsz, GATHERING, dtype=np.int64),
        waypoint=np.zeros(bsz, dtype=np.int64),
        formation_reached=np.zeros(bsz, dtype=bool),
        steps_to_formation=np.full(bsz, -1, dtype=np.int64),
        waypoints_passed=np.zeros(bsz, dtype=np.int64),
    )


def advance_task(task: TaskState, pos: np.ndarray, psi: np.ndarray, formation: Formation, cfg: TaskConfig,
                 step_count: np.ndarray) -> tuple[TaskState, dict[str, np.ndarray]]:
    """After a physics step: reallocate targets, then advance phases and waypoints, in one
    compiled pass (``undulating_marl.core._task_kernels.advance``). Returns the new
    task state and, of it, each robot's steering ``goals`` (B, n, 2), its distance to go
    (``potential``, B, n) and the distances its formation term is paid on
    (``slot_distance``, B, n; see ``guidance``).

    ``step_count`` (B,) is the number of steps taken so far in each environment (used
    to record the first step at which the formation was reached). Eq. (4) over all
    follower pairs runs in the kernel; over neighbour pairs, and the optimal assignment,
    allocate first (``formation.allocate``).
    """
    if cfg.allocation == "fixed":
        asg, code = task.assignment, _task_kernels.ALLOC_FIXED
    elif cfg.allocation == "swap" and not 0 < cfg.swap_neighbours < pos.shape[1] - 1:
        asg, code = task.assignment, _task_kernels.ALLOC_SWAP
    else:
        slots = formation_targets(pos[:, 0], psi[:, 0], formation.offsets)
        asg = allocate(cfg.allocation, pos, slots, task.assignment, cfg.swap_neighbours)
        code = _task_kernels.ALLOC_FIXED
    out = _task_kernels.advance(pos, psi, formation.offsets, asg, code, task.phase, task.waypoint,
                                task.waypoints_passed, task.formation_reached, task.steps_to_formation, step_count,
                                cfg.route, cfg.waypoint_radius, cfg.formation_tolerance, cfg.kind == "mission",
                                cfg.self_allocation, (GATHERING, PATH_FOLLOWING, DONE))
    new = TaskState(**{f.name: out.pop(f.name) for f in dataclasses.fields(TaskState)})
    return new, out


def update_task(task: TaskState, pos: np.ndarray, psi: np.ndarray, formation: Formation,
                cfg: TaskConfig, step_count: np.ndarray) -> TaskState:
    """After a physics step: reallocate targets, then advance phases and waypoints
    (:func:`advance_task`'s task state).

    ``step_count`` (B,) is the number of steps taken so far in each environment (used
    to record the first step at which the formation was reached).
    """
    return advance_task(task, pos, psi, formation, cfg, step_count)[0]
