"""The compiled task update (``core/_task_kernels.py``) against the numpy reference
(``tests/reference/numpy_routes.py``): slots, allocation, targets, phases, waypoints,
steering goals, distances to go and the formation term's distances, on random states
that cross every phase boundary."""

import types

import numpy as np
import pytest

from tests.reference import numpy_routes
from undulating_marl.core import guidance
from undulating_marl.core.formation import make_formation
from undulating_marl.core.task import DONE, GATHERING, PATH_FOLLOWING, TaskConfig, TaskState, advance_task

WAYPOINTS = np.array([[0.0, 0.0], [12.0, 3.0], [-5.0, 9.0]])


def _state(seed, b, n, dtype, task_cfg):
    """Robots near their slots or far from them, leaders near the waypoint or not, in
    every phase; the allocation a random permutation of the followers."""
    rng = np.random.default_rng(seed)
    formation = make_formation("wedge", n=n, spacing=2.0)
    pos = rng.uniform(-15, 15, (b, n, 2))
    psi = rng.uniform(-np.pi, np.pi, (b, n))
    asg = np.stack([np.concatenate([[0], 1 + rng.permutation(n - 1)]) for _ in range(b)])
    from undulating_marl.core.formation import assigned_targets, formation_targets

    slots = formation_targets(pos[:, 0], psi[:, 0], formation.offsets)
    close = rng.random(b) < 0.5  # half the teams within a fraction of the tolerance of their slots
    pos[close] = assigned_targets(slots, asg)[close] + rng.normal(0, 0.05, (close.sum(), n, 2))
    phase = rng.choice([GATHERING, PATH_FOLLOWING, DONE], b) if task_cfg.kind == "mission" \
        else rng.choice([GATHERING, DONE], b)
    waypoint = rng.integers(0, len(task_cfg.route), b)
    at_wp = rng.random(b) < 0.5  # leaders on their waypoint (the team moved with them)
    shift = task_cfg.route[waypoint] - pos[:, 0]
    pos[at_wp] += shift[at_wp, None, :] + rng.normal(0, 0.3, (at_wp.sum(), 1, 2))
    pos, psi = pos.astype(dtype), psi.astype(dtype)
    task = TaskState(assignment=asg, targets=np.zeros((b, n, 2), dtype), distances=np.zeros((b, n), dtype),
                     phase=phase.astype(np.int64), waypoint=waypoint.astype(np.int64),
                     formation_reached=rng.random(b) < 0.3, steps_to_formation=np.where(rng.random(b) < 0.3, 7, -1),
                     waypoints_passed=rng.integers(0, 3, b))
    return task, pos, psi, formation, rng.integers(1, 300, b)


CASES = [
    {"kind": "gathering"},
    {"kind": "gathering", "allocation": "fixed"},
    {"kind": "gathering", "self_allocation": True},
    {"kind": "mission", "waypoints": WAYPOINTS},
    {"kind": "mission", "waypoints": WAYPOINTS, "self_allocation": True},
    {"kind": "mission", "waypoints": WAYPOINTS, "swap_neighbours": 3},
    {"kind": "mission", "waypoints": WAYPOINTS, "allocation": "optimal"},
    {"kind": "mission", "waypoints": WAYPOINTS[:1]},
]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("b", [5, 200])  # the serial and the parallel build
@pytest.mark.parametrize("case", range(len(CASES)))
def test_task_update_equals_numpy_reference(case, b, dtype):
    cfg = TaskConfig(**CASES[case])
    task, pos, psi, formation, steps = _state(case * 100 + b, b, 8, dtype, cfg)
    params = types.SimpleNamespace(task=cfg, formation=formation)
    fast, of_fast = advance_task(task, pos, psi, formation, cfg, steps)
    slow, of_slow = numpy_routes.advance_task(task, pos, psi, params, steps)
    tol = 2e-5 if dtype == np.float32 else 1e-10
    for name in ("assignment", "phase", "waypoint", "formation_reached", "steps_to_formation", "waypoints_passed"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
    for name in ("targets", "distances"):
        got = getattr(fast, name)
        assert got.dtype == dtype, name
        np.testing.assert_allclose(got, getattr(slow, name), rtol=tol, atol=tol, err_msg=name)
    for name in ("goals", "potential", "slot_distance"):
        assert of_fast[name].dtype == dtype, name
        np.testing.assert_allclose(of_fast[name], of_slow[name], rtol=tol, atol=tol, err_msg=name)
    if b < 200:
        return
    # the random states reach every branch: formations reached, phases moving on, waypoints passed
    assert (fast.phase != task.phase).any()
    assert (fast.formation_reached & ~task.formation_reached).any()
    if cfg.kind == "mission":
        assert (fast.waypoints_passed > task.waypoints_passed).any()
    if cfg.allocation != "fixed":
        assert (fast.assignment != task.assignment).any()


def test_guidance_reads_the_same_goals_and_potential_as_the_step():
    """steering_goals and progress_potential of a state are the step's own numbers."""
    cfg = TaskConfig(kind="mission", waypoints=WAYPOINTS, self_allocation=True)
    task, pos, psi, formation, steps = _state(3, 40, 6, np.float32, cfg)
    new, of_task = advance_task(task, pos, psi, formation, cfg, steps)
    robots = types.SimpleNamespace(pos=pos)
    goals, has = guidance.steering_goals(robots, new, cfg)
    np.testing.assert_array_equal(goals, of_task["goals"])
    np.testing.assert_array_equal(has[:, 0], new.phase == PATH_FOLLOWING)
    assert has[:, 1:].all()
    np.testing.assert_array_equal(guidance.progress_potential(robots, new, cfg), of_task["potential"])
