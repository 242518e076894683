"""The compiled task update: formation slots, allocation, targets, phases, steering goals
and distances to go, in one kernel, parallel over environments.

After every physics step the task needs, per environment: the eq. (2) slots around the
leader, the allocation (kept, or one eq. (4) pass over all follower pairs), each robot's
target and distance to it, whether the formation is reached, the phase and waypoint,
each robot's steering goal and its distance still to go (the ``progress`` term's
potential). In numpy these were some twenty passes over (B, n) arrays, about a third of
a step at B = 1024; :func:`advance` makes them one pass, environment by environment.

The functions that read a state elsewhere (:func:`undulating_marl.core.guidance.steering_goals`,
:func:`~undulating_marl.core.guidance.progress_potential`) call :func:`goals_potential`
here, so each formula exists once; the readable numpy statement of all of it is
``tests/reference/numpy_routes.py``, and ``tests/core/test_task_kernels.py`` compares the
two within a stated tolerance (indices, phases and flags exactly).

Numbers: slots, targets and distances are computed in the state's dtype, the eq. (4)
comparisons in float64 (as :func:`undulating_marl.core.formation.allocate_pairwise_swap`
does), the formation error's mean and the leader's route potential in float64, rounded
once.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from undulating_marl.core._kernels import _jit, _numba, _pick, _swap_env, _twin

__all__ = ["advance", "goals_potential", "ALLOC_FIXED", "ALLOC_SWAP"]

#: Allocation codes of :func:`advance` (``TaskConfig.allocation``; the others, eq. (4) over
#: neighbour pairs and the optimal assignment, allocate before the kernel).
ALLOC_FIXED, ALLOC_SWAP = 0, 1


@_jit
def _goals_potential_env(pos: Any, targets: Any, dist: Any, phase: int, waypoint: int, route: Any, rest: Any,
                         mission: bool, self_alloc: bool, following: int, goals: Any, pot: Any,
                         slot_d: Any) -> None:  # pragma: no cover
    """One environment's steering goals (n, 2), distances to go (n,) and the distances its
    formation term is paid on (n,): each follower's own slot distance, or with
    self-allocation the followers' mean; the leader's goal is the current waypoint while
    path following (else its own slot), its distance to go the rest of the route (0
    while gathering)."""
    n = dist.shape[0]
    for i in range(n):
        goals[i, 0] = targets[i, 0]
        goals[i, 1] = targets[i, 1]
        slot_d[i] = dist[i]
    if self_alloc and n > 1:
        acc = 0.0
        for i in range(1, n):
            acc += np.float64(dist[i])
        mean = slot_d.dtype.type(acc / (n - 1))
        for i in range(1, n):
            slot_d[i] = mean
    for i in range(n):
        pot[i] = slot_d[i]
    if mission:
        wx, wy = route[waypoint, 0], route[waypoint, 1]
        if phase == following:
            goals[0, 0] = goals.dtype.type(wx)
            goals[0, 1] = goals.dtype.type(wy)
        dx = wx - np.float64(pos[0, 0])
        dy = wy - np.float64(pos[0, 1])
        pot[0] = pot.dtype.type(np.sqrt(dx * dx + dy * dy) + rest[waypoint])
    else:
        pot[0] = pot.dtype.type(0.0)


def _goals_potential(pos: Any, targets: Any, dist: Any, phase: Any, waypoint: Any, route: Any, rest: Any,
                     mission: bool, self_alloc: bool, following: int, goals: Any, pot: Any,
                     slot_d: Any) -> None:  # pragma: no cover
    for b in _numba.prange(dist.shape[0]):
        _goals_potential_env(pos[b], targets[b], dist[b], phase[b], waypoint[b], route, rest, mission, self_alloc,
                             following, goals[b], pot[b], slot_d[b])


_GOALS_POTENTIAL = _twin(_goals_potential)


def _advance(pos: Any, cos_l: Any, sin_l: Any, off: Any, asg: Any, alloc: int, phase: Any, waypoint: Any, passed: Any,
             reached: Any, steps_to: Any, steps: Any, route: Any, rest: Any, radius: float, tol: float,
             mission: bool, self_alloc: bool, gathering: int, following: int, done: int, o_asg: Any, o_tgt: Any,
             o_dist: Any, o_phase: Any, o_wp: Any, o_passed: Any, o_reached: Any, o_steps_to: Any, o_goals: Any,
             o_pot: Any, o_slot_d: Any) -> None:  # pragma: no cover
    bsz, n = asg.shape
    per = 32  # environments per task: scratch allocated once per task
    n_route = route.shape[0]
    for chunk in _numba.prange((bsz + per - 1) // per):
        slots = np.empty((n, 2), dtype=pos.dtype)
        p64 = np.empty((n, 2), dtype=np.float64)
        s64 = np.empty((n, 2), dtype=np.float64)
        d64 = np.empty((n, n), dtype=np.float64)
        for b in range(chunk * per, min(bsz, (chunk + 1) * per)):
            # eq. (2): D_i = p_L + fwd_i (cos, sin) + right_i (sin, -cos) of the leader's heading
            c = cos_l[b]
            s = sin_l[b]
            px, py = pos[b, 0, 0], pos[b, 0, 1]
            for i in range(n):
                f, r = off[i, 0], off[i, 1]
                slots[i, 0] = px + (f * c + r * s)
                slots[i, 1] = py + (f * s - r * c)
            for i in range(n):
                o_asg[b, i] = asg[b, i]
            if alloc == ALLOC_SWAP and n >= 3:
                for i in range(n):
                    p64[i, 0] = pos[b, i, 0]
                    p64[i, 1] = pos[b, i, 1]
                    s64[i, 0] = slots[i, 0]
                    s64[i, 1] = slots[i, 1]
                _swap_env(p64, s64, o_asg[b], d64)
            total = 0.0
            for i in range(n):
                a = o_asg[b, i]
                tx, ty = slots[a, 0], slots[a, 1]
                o_tgt[b, i, 0] = tx
                o_tgt[b, i, 1] = ty
                dx = tx - pos[b, i, 0]
                dy = ty - pos[b, i, 1]
                d = np.sqrt(dx * dx + dy * dy)
                o_dist[b, i] = d
                if i > 0:
                    total += np.float64(d)
            small = total / max(n - 1, 1) <= tol
            ph = phase[b]
            wp = waypoint[b]
            ps = passed[b]
            o_steps_to[b] = steps[b] if (small and not reached[b]) else steps_to[b]
            o_reached[b] = reached[b] or small
            new_ph = ph
            if ph == gathering and small:
                new_ph = following if mission else done
            if mission and ph == following:
                w = min(wp, n_route - 1)
                dx = pos[b, 0, 0] - pos.dtype.type(route[w, 0])
                dy = pos[b, 0, 1] - pos.dtype.type(route[w, 1])
                if small and np.sqrt(dx * dx + dy * dy) <= radius:
                    wp += 1
                    ps += 1
                if wp >= n_route:
                    new_ph = done
            o_phase[b] = new_ph
            o_wp[b] = min(wp, n_route - 1) if mission else wp
            o_passed[b] = ps
            _goals_potential_env(pos[b], o_tgt[b], o_dist[b], new_ph, o_wp[b], route, rest, mission, self_alloc,
                                 following, o_goals[b], o_pot[b], o_slot_d[b])


_ADVANCE = _twin(_advance)


_NO_ROUTE = (np.zeros((1, 2)), np.zeros(1))
for _a in _NO_ROUTE:
    _a.setflags(write=False)
_ROUTES: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}


def _route_arrays(route: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(route (w, 2) float64, rest (w,) float64: the route's length from waypoint w on);
    one dummy waypoint for the gathering task. Made once per route (keyed by its values:
    every step asks), read-only."""
    if route is None or len(route) == 0:
        return _NO_ROUTE
    r = np.ascontiguousarray(route, dtype=np.float64)
    key = r.tobytes()
    got = _ROUTES.get(key)
    if got is None:
        seg = np.sqrt(((r[1:] - r[:-1]) ** 2).sum(axis=-1))
        rest = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
        r = r.copy()
        for a in (r, rest):
            a.setflags(write=False)
        if len(_ROUTES) > 64:
            _ROUTES.clear()
        got = _ROUTES[key] = (r, rest)
    return got


def goals_potential(pos: np.ndarray, targets: np.ndarray, distances: np.ndarray, phase: np.ndarray,
                    waypoint: np.ndarray, route: np.ndarray | None, mission: bool, self_alloc: bool,
                    following: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(goals (B, n, 2), potential (B, n), slot distances (B, n)) of a task state, in the
    dtype of ``distances`` (see ``guidance.steering_goals`` and ``progress_potential``)."""
    dt = distances.dtype
    pos = np.ascontiguousarray(pos, dtype=dt)
    targets = np.ascontiguousarray(targets, dtype=dt)
    distances = np.ascontiguousarray(distances)
    r, rest = _route_arrays(route if mission else None)
    goals = np.empty(targets.shape, dtype=dt)
    pot = np.empty(distances.shape, dtype=dt)
    slot_d = np.empty(distances.shape, dtype=dt)
    bsz = distances.shape[0]
    kernel = _pick(_GOALS_POTENTIAL, bsz)
    kernel(pos, targets, distances, np.ascontiguousarray(phase, dtype=np.int64),
           np.ascontiguousarray(waypoint, dtype=np.int64), r, rest, mission, self_alloc, following, goals, pot, slot_d)
    return goals, pot, slot_d


def advance(pos: np.ndarray, psi: np.ndarray, offsets: np.ndarray, assignment: np.ndarray, alloc: int,
            phase: np.ndarray, waypoint: np.ndarray, passed: np.ndarray, reached: np.ndarray,
            steps_to: np.ndarray, steps: np.ndarray, route: np.ndarray | None, radius: float, tol: float,
            mission: bool, self_alloc: bool, codes: tuple[int, int, int]) -> dict[str, np.ndarray]:
    """One task update of every environment (see the module docstring). ``assignment``
    (B, n) is the allocation to start from (with ``ALLOC_FIXED``, the one kept); ``codes``
    the phase codes (gathering, path following, done). Returns fresh arrays by name:
    ``assignment``, ``targets``, ``distances``, ``phase``, ``waypoint``,
    ``waypoints_passed``, ``formation_reached``, ``steps_to_formation``, ``goals``,
    ``potential`` and ``slot_distance``."""
    bsz, n = assignment.shape
    dt = pos.dtype
    pos = np.ascontiguousarray(pos)
    r, rest = _route_arrays(route if mission else None)
    out = {
        "assignment": np.empty((bsz, n), dtype=np.intp),
        "targets": np.empty((bsz, n, 2), dtype=dt),
        "distances": np.empty((bsz, n), dtype=dt),
        "phase": np.empty(bsz, dtype=np.int64),
        "waypoint": np.empty(bsz, dtype=np.int64),
        "waypoints_passed": np.empty(bsz, dtype=np.int64),
        "formation_reached": np.empty(bsz, dtype=bool),
        "steps_to_formation": np.empty(bsz, dtype=np.int64),
        "goals": np.empty((bsz, n, 2), dtype=dt),
        "potential": np.empty((bsz, n), dtype=dt),
        "slot_distance": np.empty((bsz, n), dtype=dt),
    }
    kernel = _pick(_ADVANCE, bsz)
    lead = np.ascontiguousarray(psi[:, 0])
    # numpy's cos and sin of the leader's heading (B values): the slots then round as
    # formation.formation_targets rounds them, so that near-ties order alike
    kernel(pos, np.cos(lead), np.sin(lead), np.ascontiguousarray(offsets, dtype=dt),
           np.ascontiguousarray(assignment, dtype=np.intp), alloc, np.ascontiguousarray(phase, dtype=np.int64),
           np.ascontiguousarray(waypoint, dtype=np.int64), np.ascontiguousarray(passed, dtype=np.int64),
           np.ascontiguousarray(reached, dtype=bool), np.ascontiguousarray(steps_to, dtype=np.int64),
           np.ascontiguousarray(steps, dtype=np.int64), r, rest, float(radius), float(tol), bool(mission),
           bool(self_alloc), *codes, out["assignment"], out["targets"], out["distances"], out["phase"],
           out["waypoint"], out["waypoints_passed"], out["formation_reached"], out["steps_to_formation"],
           out["goals"], out["potential"], out["slot_distance"])
    return out
