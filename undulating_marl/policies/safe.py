"""The ``safe`` scripted controller: spacing by a discrete-time control barrier function,
tilt by a look-ahead on the terrain with switchbacks and a trigger on its peaks, a floor
on the stability margin, a side-aware deadlock breaker, and parking.

It replaces the paper's per-robot choice of a yaw rate (eq. 3) by a choice of a whole
command (v, omega) among sampled candidates, batched over every robot of every
environment, and drives the env only through those commands:

1. **Candidates.** Speeds ``speed_scales`` x the nominal speed (eq. (5); 6 below), each with the
   eq. (1) chasing rate towards the goal, the same towards the detour point (4 below)
   and ``tilt_candidates`` yaw rates over [-omega_max, omega_max], all predicted once.
2. **Spacing: a discrete-time control barrier function** (Agrawal & Sreenath, RSS 2017,
   "Discrete control barrier functions for safety-critical control of discrete
   systems"; for robot teams, Wang, Ames & Egerstedt, IEEE T-RO 2017, "Safety barrier
   certificates for collisions-free multirobot systems"). For every pair,
   ``h_ij = |p_i - p_j|^2 - D^2`` with D = ``spacing`` (2.5 m; collisions count below
   2 body radii, 2 m); a candidate is safe if h_ij(k+1) >= (1 - gamma) h_ij(k) for every
   other robot j, or h_ij(k+1) >= h_ij(k) where the pair is already closer than D (no
   candidate of a robot that cannot reverse restores the barrier in one step; without
   this a pair that came too close stood still for ever), where robot j is
   predicted to hold its current velocity over the step (the velocity-obstacle
   assumption). Each robot assumes the others do not yield, so the constraint is
   conservative for both of an approaching pair. A robot with no safe candidate takes
   the one that keeps the largest barrier value (usually stopping or backing off) among
   those that keep it upright (5 below): a collision step is counted, a topple ends
   the robot.
3. **Tilt: a look-ahead on the terrain.** Each candidate's utility is its first step's
   progress towards the goal as a fraction of the nominal command's (1 full, 0 none),
   less ``heading_weight`` times the heading still to turn after it, (1 - cos error) / 2
   (so that a robot facing away turns in place rather than waits). Each candidate is
   also held for ``lookahead`` steps through :func:`~undulating_marl.core.robot.predict`,
   the env's own motion model, for its worst predicted theta. Among the safe candidates
   that gain at least (1 - ``progress_slack``) of the best candidate's gain in utility
   over standing still, those whose worst theta stays within
   ``theta_cap`` are kept where there are any, and the one with the smallest worst
   theta is taken: the paper's eq. (3) idea (least tilt among approaching commands), but
   over a horizon and without giving up more than a set share of the progress. As in
   the paper, tilt trades progress mainly while gathering: while path following the
   slack is ``progress_slack_following`` (0 takes the most useful safe command), except
   over the tilt trigger (7 below).
4. **Deadlock breaker: a detour to the free side** (the right-hand rule of Zhou et al.,
   IEEE RA-L 2017, "Fast, on-line collision avoidance for dynamic vehicles using
   buffered Voronoi cells", made side-aware as in the bug algorithms' boundary
   following). A robot that is away from its goal and blocked (the barrier takes more
   than ``stall`` of its best utility away), or obstructed (a standing robot ahead
   within 1.2 D of its line to the goal), steers instead for a point rotated ``detour``
   radians from its goal, to the side away from the obstructing robot or, where none
   obstructs it, its nearest robot (:func:`detour_goals`). A head-on pair turns to
   opposite sides and so passes; a standing robot on the right is passed on the left,
   where the fixed right-hand rule drove into it and deadlocked.
5. **Tipping: a floor on the stability margin.** The look-ahead also gives each
   candidate its lowest static stability margin (the core's
   :func:`~undulating_marl.core.robot.stability_margin`: 1 on flat ground, 0 at the
   tipping point, from pitch and roll together). Candidates below ``margin_floor`` are
   dropped from the safe set while any remain; where none does, only those with the
   highest margin stay. Least tilt alone (eq. (3)) turns a robot across the slope, where
   the roll, which theta does not see, tips it sideways.
6. **Speed, switchbacks and parking** (not the paper's eq. (5)). Tilt is paid per
   step, so a robot that crawls on a slope pays it longest: every follower drives at
   ``v_max`` (``full_speed_gathering``, ``full_speed_following``; slowing only so as not
   to overshoot its slot) instead of eq. (5)'s share of it, which also lets one that
   fell behind catch up, so that eq. (5) slows the leader less. While gathering, a
   follower whose slot lies up or down a slope steeper than ``switchback`` (in theta)
   steers for the nearest bearing that is not, and holds that leg until the slot is
   well past the slope's axis: the switchback of mountain roads, a slope-cost path in
   its simplest form (:func:`switchback_goals`). A follower within ``park_radius`` of
   its slot, like the waiting leader, stands and turns in place to the flattest
   heading a safe standing candidate reaches (the leader's turn rotates the slots only
   in the first one or two steps).
7. **Tilt trigger: peaks, not the mean.** A robot whose most useful safe command would
   tilt beyond ``tilt_trigger`` (the leader: ``leader_tilt_trigger``) over the horizon
   has a progress slack of at least ``trigger_slack`` (``leader_trigger_slack``), in
   every phase, and so takes the flattest command that keeps that share of the
   progress. While path following (slack 0 otherwise) this lowers the peak tilt where
   a slot's way crosses a steep flank; the follower then falls behind and catches up
   at ``v_max``. The leader's trigger is higher and its slack smaller, since its
   detours swing every slot.

The route is compiled (numba): one kernel per look-ahead step for the moving candidates'
arcs (:func:`~undulating_marl.core.robot.predict`'s model, with headings carried as cos
and sin), one for the standing candidates (they keep their place and gradient, so they
query no terrain), the barrier, the choice and the deadlock breaker; the terrain is
queried through its own ``evaluate``, so any terrain works. A large batch runs as parts of
consecutive environments on a pool of threads, one per numba thread (:func:`safe_control`), so
that those queries, which numpy runs on one core, use every core; the commands are the
same to the bit. ``tests/reference/safe_numpy.py``
states the same controller in numpy, and the tests check that both take the same
commands.

Everything else is the paper's: the goals and phases (eq. 4, Fig. 2), eq. (1) and
eq. (5). The law and its one variant are both ``safe`` in the registry
(:mod:`~undulating_marl.policies.registry`);
``baselines/reproduce_paper.py`` compares it with the others on its own seeds and on
the held-out seeds, over four terrains.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numba
import numpy as np

from undulating_marl.core import _formulas as F
from undulating_marl.core import _kernels
from undulating_marl.core.guidance import chase_rate, consensus_speeds, steering_goals
from undulating_marl.core.robot import RobotConfig, RobotState, SimConfig, worst_margin
from undulating_marl.core.task import GATHERING, TaskConfig, TaskState
from undulating_marl.core.terrain import Terrain
from undulating_marl.policies.registry import ControllerConfig, control_law, register_variant

__all__ = ["safe_control", "barrier_safe", "detour_goals", "switchback_goals", "tilt_triggers", "goals_and_speeds",
           "GoalsAndSpeeds"]


def _barrier_worst_py(pred_x: np.ndarray, pred_y: np.ndarray, pos: np.ndarray, others: np.ndarray, d2: float,
                      keep: float, out: np.ndarray) -> None:  # pragma: no cover - compiled below
    nb, n, nc = pred_x.shape[0], pred_x.shape[1], pred_x.shape[2]
    for b in numba.prange(nb):
        kept = np.empty(n)  # (1 - gamma) h_ij(k) of robot i's pairs
        for i in range(n):
            for j in range(n):
                ax, ay = pos[b, i, 0] - pos[b, j, 0], pos[b, i, 1] - pos[b, j, 1]
                h0 = ax * ax + ay * ay - d2
                # inside D already (h0 < 0): not closing in further is enough, so that a pair
                # that ends up too close (no candidate backs away) may turn and leave
                kept[j] = keep * h0 if h0 >= 0 else h0
            for c in range(nc):
                px, py = pred_x[b, i, c], pred_y[b, i, c]
                worst = np.inf
                for j in range(n):
                    if j == i:
                        continue
                    bx, by = px - others[b, j, 0], py - others[b, j, 1]
                    slack = (bx * bx + by * by - d2) - kept[j]
                    if slack < worst:
                        worst = slack
                out[b, i, c] = worst


_barrier_worst = _kernels._jit(_barrier_worst_py)  # prange runs as range here
_barrier_worst_par = _kernels._jit_parallel(_barrier_worst_py)


#: Index, in ``rc`` (the robot's ``_formulas.motion_constants`` in float64 and one more
#: entry), of g2: where |grad|^2 <= g2 no heading has a margin below the floor in use.
_FLAT_G2 = F.N_CONSTANTS


def _margin_py(gx: float, gy: float, c: float, s: float, rc: np.ndarray) -> float:  # pragma: no cover
    """The static stability margin (:func:`~undulating_marl.core.robot.stability_margin`)
    of heading (cos c, sin s) on gradient (gx, gy); 1 without computing it where the
    ground is flatter than ``rc[_FLAT_G2]``."""
    sf = gx * c + gy * s
    return _margin_sf(gx, gy, c, s, sf, 1.0 / np.sqrt(1.0 + sf * sf), rc)


def _margin_sf_py(gx: float, gy: float, c: float, s: float, sf: float, inv_f: float,
                  rc: np.ndarray) -> float:  # pragma: no cover
    """:func:`_margin_py` given the slope along the heading ``sf`` and 1 / sqrt(1 + sf^2):
    the core's formula (``_formulas.stability_margin``) on the body axes' z components."""
    g2 = gx * gx + gy * gy
    if g2 <= rc[_FLAT_G2]:  # no heading tips below the floor this flat: skip the margin
        return 1.0
    nz = 1.0 / np.sqrt(1.0 + g2)
    return F.stability_margin(sf * inv_f, (gx * s - gy * c) * inv_f * nz, nz, rc)


_margin_sf = _kernels._jit(_margin_sf_py)
_margin = _kernels._jit(_margin_py)


def _stable_py(safe: np.ndarray, low: np.ndarray, floor: float, slack: np.ndarray) -> None:  # pragma: no cover
    """In place: a robot's safe candidates are those that also keep the stability margin
    ``low`` (M, C) at or above ``floor`` where it has any, else those of highest margin.
    The barrier values ``slack`` of the candidates that are not upright in the same sense
    over all candidates become -inf, so that a robot with no safe candidate, which keeps
    the barrier as high as it can, does not tip over doing so."""
    m_all, nc = safe.shape
    for m in numba.prange(m_all):
        best = -np.inf
        best_all = -np.inf
        any_stable = False
        any_upright = False
        for c in range(nc):
            if low[m, c] >= floor:
                any_upright = True
            if low[m, c] > best_all:
                best_all = low[m, c]
            if safe[m, c]:
                if low[m, c] >= floor:
                    any_stable = True
                if low[m, c] > best:
                    best = low[m, c]
        for c in range(nc):
            if safe[m, c]:
                safe[m, c] = low[m, c] >= (floor if any_stable else best)
            if low[m, c] < (floor if any_upright else best_all):
                slack[m, c] = -np.inf


_stable = _kernels._jit(_stable_py)
_stable_par = _kernels._jit_parallel(_stable_py)


def _move_py(x0: np.ndarray, y0: np.ndarray, c0: np.ndarray, s0: np.ndarray, gx0: np.ndarray, gy0: np.ndarray,
             v: np.ndarray, n_rates: int, duration: float, ch: np.ndarray, sh: np.ndarray, sinc: np.ndarray,
             bounds: np.ndarray, ox: np.ndarray, oy: np.ndarray, oc: np.ndarray, os_: np.ndarray,
             worst: np.ndarray, rc: np.ndarray, low: np.ndarray) -> None:  # pragma: no cover
    """:func:`~undulating_marl.core.robot.predict`'s arc for the moving candidates
    (M, Cm), candidate c = s * n_rates + r turning at rate r: from the start (M, 1) (every
    candidate from the robot) or (M, Cm) (each from its last prediction), given as
    position, cos and sin of the heading and gradient, with the slope factor at the
    start, clipped to ``bounds`` (xmin, xmax, ymin, ymax). ``ch``/``sh``/``sinc`` (M, R)
    are cos h, sin h and sin(h) / h of each rate's half turn h; the new heading's cos and sin come out by
    rotation, so no step after the first needs a trigonometric function. From a
    per-candidate start, the start's theta (its slope along the heading is the slope
    factor's) raises the running maximum ``worst`` (M, Cm), and its stability margin
    (:func:`_margin_py`) lowers the running minimum ``low``."""
    m_all, cm = v.shape[0], ox.shape[1]
    per_cand = x0.shape[1] > 1
    for m in numba.prange(m_all):
        for c in range(cm):
            j = c if per_cand else 0
            r = c % n_rates
            cp, sp = c0[m, j], s0[m, j]
            sl = gx0[m, j] * cp + gy0[m, j] * sp
            root = np.sqrt(1.0 + sl * sl)
            length = v[m, c] * duration / root
            if per_cand:
                th = abs(sl) / root
                if th > worst[m, c]:
                    worst[m, c] = th
                mg = _margin_sf(gx0[m, j], gy0[m, j], cp, sp, sl, 1.0 / root, rc)
                if mg < low[m, c]:
                    low[m, c] = mg
            h_c, h_s = ch[m, r], sh[m, r]
            chord = length * sinc[m, r]  # the chord of an arc of that length turning by 2 h
            cm_ = cp * h_c - sp * h_s  # cos and sin of the mid heading (psi + h)
            sm_ = sp * h_c + cp * h_s
            x = x0[m, j] + chord * cm_
            y = y0[m, j] + chord * sm_
            ox[m, c] = min(max(x, bounds[0]), bounds[1])
            oy[m, c] = min(max(y, bounds[2]), bounds[3])
            oc[m, c] = cm_ * h_c - sm_ * h_s  # psi + 2 h
            os_[m, c] = sm_ * h_c + cm_ * h_s


_move = _kernels._jit(_move_py)
_move_par = _kernels._jit_parallel(_move_py)


def _tilt_py(gx: np.ndarray, gy: np.ndarray, c: np.ndarray, s: np.ndarray, worst: np.ndarray, rc: np.ndarray,
             low: np.ndarray) -> None:  # pragma: no cover - compiled below
    """theta (:func:`~undulating_marl.core.robot.theta_at`) of every candidate, from its
    gradient (M, 1) or (M, C) and the cos and sin of its heading (M, C), into the running
    maximum ``worst``, and its stability margin into the running minimum ``low``."""
    m_all, nc = c.shape
    per_cand = gx.shape[1] > 1
    for m in numba.prange(m_all):
        for k in range(nc):
            j = k if per_cand else 0
            sl = gx[m, j] * c[m, k] + gy[m, j] * s[m, k]
            th = abs(sl) / np.sqrt(1.0 + sl * sl)
            if th > worst[m, k]:
                worst[m, k] = th
            mg = _margin(gx[m, j], gy[m, j], c[m, k], s[m, k], rc)
            if mg < low[m, k]:
                low[m, k] = mg


_tilt = _kernels._jit(_tilt_py)
_tilt_par = _kernels._jit_parallel(_tilt_py)


def _still_py(x0: np.ndarray, y0: np.ndarray, c0: np.ndarray, s0: np.ndarray, gx0: np.ndarray, gy0: np.ndarray,
              c2: np.ndarray, s2: np.ndarray, n_rates: int, n_move: int, steps: int, fx: np.ndarray, fy: np.ndarray,
              fc: np.ndarray, fs: np.ndarray, first_theta: np.ndarray, worst: np.ndarray, rc: np.ndarray,
              low: np.ndarray) -> None:  # pragma: no cover
    """The standing candidates (columns ``n_move`` on): they keep the robot's place and
    gradient and turn by (``c2``, ``s2``) (M, R) per step, for ``steps`` steps: the first
    step's place, heading and theta, the worst theta and the lowest stability margin."""
    m_all, nc = fx.shape
    for m in numba.prange(m_all):
        for c in range(n_move, nc):
            r = (c - n_move) % n_rates
            cp, sp = c0[m, 0], s0[m, 0]
            w = 0.0
            lo = np.inf
            for k in range(steps):
                cp, sp = cp * c2[m, r] - sp * s2[m, r], sp * c2[m, r] + cp * s2[m, r]
                sl = gx0[m, 0] * cp + gy0[m, 0] * sp
                th = abs(sl) / np.sqrt(1.0 + sl * sl)
                if k == 0:
                    fx[m, c], fy[m, c], fc[m, c], fs[m, c] = x0[m, 0], y0[m, 0], cp, sp
                    first_theta[m, c] = th
                if th > w:
                    w = th
                mg = _margin(gx0[m, 0], gy0[m, 0], cp, sp, rc)
                if mg < lo:
                    lo = mg
            worst[m, c] = w
            low[m, c] = lo


_still = _kernels._jit(_still_py)
_still_par = _kernels._jit_parallel(_still_py)


def _choose_py(fx: np.ndarray, fy: np.ndarray, fc: np.ndarray, fs: np.ndarray, worst: np.ndarray, safe: np.ndarray,
               slack: np.ndarray, tx: np.ndarray, ty: np.ndarray, px: np.ndarray, py: np.ndarray, psi: np.ndarray,
               nominal: np.ndarray, slack_u: np.ndarray, trigger: np.ndarray, hot_slack: np.ndarray,
               active: np.ndarray, heading_weight: float, cap: float, stall: float, pick: np.ndarray,
               blocked: np.ndarray) -> None:  # pragma: no cover - compiled below
    """The choice of step 3 (module docstring) for every ``active`` robot (M) among its
    candidates (M, C): the index taken, and whether the barrier blocks it. A robot whose
    most useful safe candidate's worst theta exceeds ``trigger`` (M) has a slack of at
    least ``hot_slack`` (M) (step 7)."""
    m_all, nc = fx.shape
    for m in numba.prange(m_all):
        if not active[m]:
            continue
        util = np.empty(nc)
        t_now = np.sqrt((px[m] - tx[m]) ** 2 + (py[m] - ty[m]) ** 2)
        best = -np.inf
        umax = -np.inf
        kb = -1  # the most useful safe candidate
        for c in range(nc):
            rx, ry = fx[m, c] - tx[m], fy[m, c] - ty[m]
            d1 = np.sqrt(rx * rx + ry * ry)
            # cos of the bearing to the target less the heading, (-r . e) / |r| (1 on it)
            cos_err = (-rx * fc[m, c] - ry * fs[m, c]) / d1 if d1 > 0 else 1.0
            u = (t_now - d1) / nominal[m] - heading_weight * 0.5 * (1.0 - cos_err)
            util[c] = u
            if u > umax:
                umax = u
            if safe[m, c] and u > best:
                best, kb = u, c
        cos_now = ((tx[m] - px[m]) * np.cos(psi[m]) + (ty[m] - py[m]) * np.sin(psi[m])) / t_now if t_now > 0 else 1.0
        stay = -heading_weight * 0.5 * (1.0 - cos_now)
        slack_m = slack_u[m]
        if kb >= 0 and worst[m, kb] > trigger[m] and hot_slack[m] > slack_m:  # tilt trigger (step 7)
            slack_m = hot_slack[m]
        need = (1.0 - slack_m) * max(best - stay, 0.0)
        flat = False
        for c in range(nc):
            if safe[m, c] and util[c] - stay >= need and worst[m, c] <= cap:
                flat = True
                break
        k = -1
        kw = np.inf
        for c in range(nc):
            if safe[m, c] and util[c] - stay >= need and (worst[m, c] <= cap or not flat) and worst[m, c] < kw:
                k, kw = c, worst[m, c]
        if k < 0:  # nothing safe: keep the barrier as high as possible
            k = 0
            for c in range(1, nc):
                if slack[m, c] > slack[m, k]:
                    k = c
        pick[m] = k
        blocked[m] = umax - best > stall


_choose = _kernels._jit(_choose_py)
_choose_par = _kernels._jit_parallel(_choose_py)


def barrier_safe(pred: np.ndarray, pos: np.ndarray, vel: np.ndarray, dt: float, spacing: float,
                 gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """The discrete-time barrier test of candidates ``pred`` (B, n, C, 2) against the
    other robots at ``pos`` (B, n, 2) moving at ``vel`` (B, n, 2) m/s for ``dt`` s.

    Returns (safe (B, n, C): h_ij(k+1) >= (1 - gamma) h_ij(k) for every j != i, or
    h_ij(k+1) >= h_ij(k) for a pair already closer than D (h_ij(k) < 0: no candidate of a
    robot that cannot reverse restores the barrier in one step, so it may stand or turn
    but not close in), worst (B, n, C) float64: the smallest slack over j). One compiled
    pass over the pairs, O(B n^2 C) without the (B, n, C, n) intermediates."""
    pred = np.asarray(pred)
    return _barrier(pred[..., 0], pred[..., 1], pos, vel, dt, spacing, gamma)


def _barrier(pred_x: np.ndarray, pred_y: np.ndarray, pos: np.ndarray, vel: np.ndarray, dt: float, spacing: float,
             gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`barrier_safe` on the candidates' x and y (B, n, C) apart, in any float dtype."""
    pos64 = np.ascontiguousarray(pos, dtype=np.float64)
    others = pos64 + np.asarray(vel, dtype=np.float64) * dt  # each robot where it goes at its velocity
    worst = np.empty(pred_x.shape, dtype=np.float64)
    # the parallel build for large batches on the main thread only, as the core's kernels
    kernel = _barrier_worst_par if _kernels._parallel(pred_x.shape[0]) else _barrier_worst
    kernel(pred_x, pred_y, pos64, others, float(spacing) ** 2, 1.0 - float(gamma), worst)
    return worst >= 0.0, worst


def _detour_py(pos: np.ndarray, speed: np.ndarray, d_goal: np.ndarray, dist: np.ndarray, spacing: float,
               detour: float, v_max: float, goal: np.ndarray, obstructed: np.ndarray) -> None:  # pragma: no cover
    nb, n = dist.shape
    reach, width, still = 3.0 * spacing, 1.2 * spacing, 0.2 * v_max
    cd, sd = np.cos(detour), np.sin(detour)
    for b in numba.prange(nb):
        for i in range(n):
            d = max(dist[b, i], 1e-9)
            ux, uy = d_goal[b, i, 0] / d, d_goal[b, i, 1] / d
            lim = min(dist[b, i], reach)
            best_along, side_ahead, near, side_near = np.inf, 0.0, np.inf, 0.0
            for j in range(n):
                if j == i:
                    continue
                rx, ry = pos[b, j, 0] - pos[b, i, 0], pos[b, j, 1] - pos[b, i, 1]
                along = rx * ux + ry * uy
                side = ux * ry - uy * rx  # > 0: j on i's left
                if 0 < along < lim and abs(side) < width and abs(speed[b, j]) < still and along < best_along:
                    best_along, side_ahead = along, side
                r2 = rx * rx + ry * ry
                if r2 < near:
                    near, side_near = r2, side
            obstructed[b, i] = best_along < np.inf
            s_j = side_ahead if best_along < np.inf else side_near
            sgn = 1.0 if s_j < 0 else -1.0  # j on the right: turn left; else right
            gx, gy = d_goal[b, i, 0], d_goal[b, i, 1]
            goal[b, i, 0] = pos[b, i, 0] + (cd * gx - sgn * sd * gy)
            goal[b, i, 1] = pos[b, i, 1] + (sgn * sd * gx + cd * gy)


_detour = _kernels._jit(_detour_py)
_detour_par = _kernels._jit_parallel(_detour_py)


def detour_goals(pos: np.ndarray, speed: np.ndarray, d_goal: np.ndarray, dist: np.ndarray, spacing: float,
                 detour: float, v_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The deadlock breaker's goals (B, n, 2) and which robots are obstructed (B, n).

    A robot is obstructed by a standing robot (speed below 0.2 ``v_max``: the waiting
    leader, a parked follower) that is ahead of it on the way to its goal, less than 3 D
    and the goal's distance ahead and less than 1.2 D from that line. Its detour goal
    is its goal ``d_goal`` (B, n, 2) from it rotated ``detour`` radians about it, to the
    side away from that robot, or where nothing obstructs it, away from its nearest
    robot: a reciprocal pair passes on the same side (each sees the other on the side
    it leaves), and a standing robot is passed on its free side, which a fixed
    right-hand rule misses when the obstacle is on the right."""
    nb = pos.shape[0]
    goal = np.empty(pos.shape, dtype=pos.dtype)
    obstructed = np.empty(dist.shape, dtype=np.bool_)
    kernel = _detour_par if _kernels._parallel(nb) else _detour
    kernel(np.asarray(pos, dtype=np.float64), np.asarray(speed, dtype=np.float64), np.asarray(d_goal, dtype=np.float64),
           np.asarray(dist, dtype=np.float64), float(spacing), float(detour), float(v_max), goal, obstructed)
    return goal, obstructed


_FLAT_ENOUGH: dict[tuple[Any, float], float] = {}


def _flat_enough(robot: RobotConfig, floor: float) -> float:
    """The largest |grad|^2 at which every heading keeps a stability margin above
    ``floor`` + 0.02 (72 headings, bisection; cached): below it the look-ahead skips the
    margin."""
    key = (robot, floor)
    if key not in _FLAT_ENOUGH:
        lo, hi = 0.0, 4.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            ok = float(worst_margin(np.array([mid, 0.0]), robot, headings=72)) >= floor + 0.02
            lo, hi = (mid, hi) if ok else (lo, mid)
        _FLAT_ENOUGH[key] = lo * lo
    return _FLAT_ENOUGH[key]


def tilt_triggers(cfg: ControllerConfig, nb: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's tilt trigger and the slack it then has (step 7 of the module
    docstring), flat (nb * n,) float64: robot 0 (the leader) has ``leader_tilt_trigger``
    and ``leader_trigger_slack``, the followers ``tilt_trigger`` and ``trigger_slack``;
    a trigger that is off is inf."""
    off = np.inf
    trig = np.full((nb, n), off if cfg.tilt_trigger is None else cfg.tilt_trigger, dtype=np.float64)
    slack = np.full((nb, n), cfg.trigger_slack, dtype=np.float64)
    trig[:, 0] = off if cfg.leader_tilt_trigger is None else cfg.leader_tilt_trigger
    slack[:, 0] = cfg.leader_trigger_slack
    return trig.reshape(nb * n), slack.reshape(nb * n)


def switchback_goals(pos: np.ndarray, psi: np.ndarray, grad: np.ndarray, d_goal: np.ndarray, cap: float) -> np.ndarray:
    """Goals (B, n, 2) at the same distance as ``d_goal`` (goal less position, (B, n, 2))
    along the bearing nearest the goal's that keeps theta (:func:`~undulating_marl.core.robot.theta_at`)
    within ``cap`` on the local slope ``grad`` (B, n, 2): the switchback of a mountain road.

    On a plane whose slope (the gradient's norm) g exceeds s = cap / sqrt(1 - cap^2),
    headings within a = arccos(s / g) of straight up or down the slope tilt more than
    ``cap``; a goal whose bearing lies in one of those cones is moved to the cone's nearer
    edge (a bearing outside them, or ground flatter than that, keeps its goal, as
    position + ``d_goal`` in float64). The side is that of the goal, except that
    a robot keeps the side its heading is on while the goal is within half the cone of
    its axis, so that it holds one leg of the zigzag instead of dithering between them."""
    s_cap = cap / np.sqrt(1.0 - cap * cap)
    g = np.asarray(grad, dtype=np.float64)
    d = np.asarray(d_goal, dtype=np.float64)
    p64 = np.asarray(pos, dtype=np.float64)
    out = p64 + d
    gm = np.sqrt((g * g).sum(axis=-1))
    steep = np.nonzero(gm > s_cap)  # flatter ground has no cone: the trigonometry only here
    if steep[0].size:
        g, d, gm, psi = g[steep], d[steep], gm[steep], np.asarray(psi, dtype=np.float64)[steep]
        up_dir = np.arctan2(g[..., 1], g[..., 0])
        half = np.arccos(np.clip(s_cap / np.maximum(gm, 1e-12), 0.0, 1.0))  # the cone's half-angle a

        def wrap(x: np.ndarray) -> np.ndarray:
            return (x + np.pi) % (2.0 * np.pi) - np.pi

        bearing = np.arctan2(d[..., 1], d[..., 0])
        rel = wrap(bearing - up_dir)  # the goal's bearing from straight up the slope
        up = np.abs(rel) < half
        down = np.abs(rel) > np.pi - half
        side = np.where(rel >= 0, 1.0, -1.0)
        heading_side = np.where(wrap(psi - up_dir) >= 0, 1.0, -1.0)
        hold = (up & (np.abs(rel) < 0.5 * half)) | (down & (np.pi - np.abs(rel) < 0.5 * half))
        side = np.where(hold, heading_side, side)
        phi = np.where(up, up_dir + side * half, up_dir + side * (np.pi - half))
        dist = np.sqrt((d * d).sum(axis=-1))
        turned = dist[..., None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        out[steep] = np.where((up | down)[..., None], p64[steep] + turned, out[steep])
    return out.astype(np.asarray(pos).dtype, copy=False)


class GoalsAndSpeeds(NamedTuple):
    """What the ``safe`` controller's choice starts from (:func:`goals_and_speeds`)."""

    goals: np.ndarray  #: (B, n, 2) steering goals (eq. 4 slots; the waypoint for the leader)
    has_goal: np.ndarray  #: (B, n) whether a robot has one (not the waiting leader)
    gathering: np.ndarray  #: (B, 1) environments still gathering
    v_nom: np.ndarray  #: (B, n) nominal speeds (step 6 of the module docstring)
    d_goal: np.ndarray  #: (B, n, 2) goal less position
    now: np.ndarray  #: (B, n) distance to the goal
    v_max: float


def goals_and_speeds(robots: RobotState, task: TaskState, robot: RobotConfig, sim: SimConfig,
                     task_cfg: TaskConfig, cfg: ControllerConfig) -> GoalsAndSpeeds:
    """The goals, phases and nominal speeds of the ``safe`` controller: eq. (5)'s speeds,
    every follower at ``v_max`` while gathering with ``full_speed_gathering`` and while
    path following with ``full_speed_following`` (no overshoot), the leader slowed so as
    not to overshoot its waypoint; while gathering, each follower's goal turned to its
    switchback (:func:`switchback_goals`, with ``switchback``)."""
    dt = robots.psi.dtype
    v_max = cfg.v_max if cfg.v_max is not None else robot.v_max
    goals, has_goal = steering_goals(robots, task, task_cfg)
    gathering = task.phase[:, None] == GATHERING  # (B, 1)
    distances = task.distances.astype(dt, copy=False)
    v_nom = consensus_speeds(distances, v_max, cfg.d0, sim.dt)
    full_when = (gathering & cfg.full_speed_gathering) | (~gathering & cfg.full_speed_following)
    if full_when.any():  # every follower at v_max, not eq. (5)'s share; no overshoot
        full = np.minimum(dt.type(v_max), distances / dt.type(sim.dt))
        v_nom[:, 1:] = np.where(full_when, full[:, 1:], v_nom[:, 1:])
    if task_cfg.kind == "mission":
        wd = np.sqrt(((goals[:, 0] - robots.pos[:, 0]) ** 2).sum(axis=-1))
        v_nom[:, 0] = np.minimum(v_nom[:, 0], wd / sim.dt)
    d_goal = goals - robots.pos
    if cfg.switchback is not None:  # followers still gathering steer for their switchbacks
        turn = gathering & has_goal
        turn[:, 0] = False
        if turn.any():
            goals = np.where(turn[..., None], switchback_goals(robots.pos, robots.psi, robots.grad, d_goal,
                                                               cfg.switchback), goals)
            d_goal = goals - robots.pos
    now = np.sqrt((d_goal * d_goal).sum(axis=-1))
    return GoalsAndSpeeds(goals, has_goal, gathering, v_nom, d_goal, now, v_max)


#: A batch is split over threads only where each part has at least this many robots:
#: below it the parts' numpy calls, too small to release the GIL for long, contend for
#: it more than the threads gain (10 robots per environment, Intel Xeon, 2 cores: B = 64
#: to 256 in two parts ran at 0.7-1.0x the whole batch, B = 512 at 1.1x, B = 1024 at 1.5x).
SPLIT_MIN_ROBOTS = 2048

_POOL: dict[str, Any] = {}


def _pool(workers: int) -> ThreadPoolExecutor:
    """The module's thread pool, with at least ``workers`` threads; made anew in a forked
    child, whose copy of the parent's pool has no threads."""
    pool, pid = _POOL.get("pool"), os.getpid()
    if pool is None or _POOL["pid"] != pid or _POOL["workers"] < workers:
        if pool is not None and _POOL["pid"] == pid:
            pool.shutdown(wait=False)
        _POOL.update(pool=ThreadPoolExecutor(max_workers=workers, thread_name_prefix="safe_control"), pid=pid,
                     workers=workers)
    return _POOL["pool"]  # type: ignore[no-any-return]


@control_law("safe")
def safe_control(robots: RobotState, task: TaskState, terrain: Terrain, robot: RobotConfig, sim: SimConfig,
                 task_cfg: TaskConfig, cfg: ControllerConfig,
                 threads: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Commands (v, omega), each (B, n), of the ``safe`` controller (module docstring).

    Environments are independent, so a large batch is split into ``threads`` parts of
    consecutive environments (None: ``numba.get_num_threads()``, at most one part per
    :data:`SPLIT_MIN_ROBOTS` robots), each run with the serial kernels on a thread of
    its own: numba and numpy release the GIL, so the terrain queries, which run on one
    core otherwise, run on all of them. The commands are the same to the bit as in one
    part (tested). Called from a thread other than the main one, or with a terrain that
    cannot be split by environment (:meth:`~undulating_marl.core.terrain.Terrain.for_envs`),
    the batch stays whole."""
    nb, n = robots.psi.shape
    if threads is None:  # numba's thread count only where the batch is large enough to split
        cap = (nb * n) // SPLIT_MIN_ROBOTS
        threads = min(numba.get_num_threads(), cap) if cap >= 2 else 1
    elif isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"safe_control: threads must be a positive integer or None, got {threads!r}")
    parts = min(int(threads), nb)
    if parts < 2 or threading.current_thread() is not threading.main_thread():
        return _safe_control(robots, task, terrain, robot, sim, task_cfg, cfg)
    ranges = [(nb * k // parts, nb * (k + 1) // parts) for k in range(parts)]
    try:
        terrains = [terrain.for_envs(lo, hi) for lo, hi in ranges]
    except NotImplementedError:  # a field per environment that cannot be cut: keep the batch whole
        return _safe_control(robots, task, terrain, robot, sim, task_cfg, cfg)
    pool = _pool(parts)
    futures = [pool.submit(_safe_control, robots.index(slice(lo, hi)), task.index(slice(lo, hi)), part, robot, sim,
                           task_cfg, cfg) for (lo, hi), part in zip(ranges, terrains, strict=True)]
    done = [f.result() for f in futures]
    return np.concatenate([d[0] for d in done]), np.concatenate([d[1] for d in done])


def _safe_control(robots: RobotState, task: TaskState, terrain: Terrain, robot: RobotConfig, sim: SimConfig,
                  task_cfg: TaskConfig, cfg: ControllerConfig) -> tuple[np.ndarray, np.ndarray]:
    """:func:`safe_control` on one part: parallel kernels on the main thread for large
    batches, serial ones on the pool's threads."""
    dt = robots.psi.dtype
    goals, has_goal, gathering, v_nom, d_goal, now, v_max = goals_and_speeds(robots, task, robot, sim, task_cfg,
                                                                             cfg)
    sigma = min(cfg.sigma, robot.omega_max)
    detour_goal, obstructed = detour_goals(robots.pos, robots.v, d_goal, now, cfg.spacing, cfg.detour, v_max)

    # Candidates, predicted once: the eq. (1) rate towards the goal, the same towards the
    # detour point, and a grid of yaw rates, each at every speed scale (standing ones last).
    chase_goal = np.clip(chase_rate(robots.pos, robots.psi, goals, sigma), -robot.omega_max, robot.omega_max)
    chase_detour = np.clip(chase_rate(robots.pos, robots.psi, detour_goal, sigma), -robot.omega_max,
                           robot.omega_max)
    grid = np.linspace(-robot.omega_max, robot.omega_max, cfg.tilt_candidates, dtype=dt)
    nb, n = robots.psi.shape
    m_all = nb * n
    rates = np.empty((m_all, cfg.tilt_candidates + 2), dtype=dt)
    rates[:, 0] = chase_goal.reshape(m_all)
    rates[:, 1] = chase_detour.reshape(m_all)
    rates[:, 2:] = grid
    n_rates = rates.shape[1]
    moving = np.asarray([x for x in cfg.speed_scales if x > 0], dtype=dt)
    n_move = moving.size * n_rates
    n_cand = len(cfg.speed_scales) * n_rates
    cand_w = np.tile(rates, len(cfg.speed_scales))  # (M, C): candidate s * R + r has rate r, speed s
    cand_v = np.zeros((m_all, n_cand), dtype=dt)
    cand_v[:, :n_move] = np.repeat(v_nom.reshape(m_all, 1) * moving, n_rates, axis=1)

    # The look-ahead: predict()'s arcs in one compiled pass per step; a standing candidate
    # keeps its place and gradient, so only the moving ones query the terrain. Headings
    # are carried as cos and sin, turned by each rate's half-turn rotation.
    par = _kernels._parallel(nb)
    move, tilt = (_move_par, _tilt_par) if par else (_move, _tilt)
    half = np.empty_like(rates)
    half[:, :2] = rates[:, :2] * dt.type(0.5 * sim.dt)
    grid_half = grid * dt.type(0.5 * sim.dt)
    ch, sh = np.empty_like(half), np.empty_like(half)
    ch[:, :2], sh[:, :2] = np.cos(half[:, :2]), np.sin(half[:, :2])
    ch[:, 2:], sh[:, 2:] = np.cos(grid_half), np.sin(grid_half)
    half[:, 2:] = grid_half
    sinc = np.where(half == 0, dt.type(1.0), sh / np.where(half == 0, dt.type(1.0), half))
    b = terrain.bounds
    bounds = np.array([b.xmin, b.xmax, b.ymin, b.ymax], dtype=np.float64)
    x0 = robots.pos[..., 0].reshape(m_all, 1)
    y0 = robots.pos[..., 1].reshape(m_all, 1)
    c0 = np.cos(robots.psi).reshape(m_all, 1)
    s0 = np.sin(robots.psi).reshape(m_all, 1)
    gx0 = np.ascontiguousarray(robots.grad[..., 0]).reshape(m_all, 1)
    gy0 = np.ascontiguousarray(robots.grad[..., 1]).reshape(m_all, 1)
    vm = cand_v[:, :n_move]
    c2, s2 = ch * ch - sh * sh, 2.0 * sh * ch  # one whole step's turn
    worst = np.zeros((m_all, n_cand), dtype=dt)
    first_theta = np.empty((m_all, n_cand), dtype=dt)  # read for the standing candidates only
    fx, fy, fc, fs = (np.empty((m_all, n_cand), dtype=dt) for _ in range(4))  # the first step's
    rc = np.append(F.motion_constants(robot, None, None, np.float64),
                   np.inf if cfg.margin_floor is None else _flat_enough(robot, cfg.margin_floor))
    low = np.full((m_all, n_cand), np.inf, dtype=dt)  # the lowest stability margin over the look-ahead
    (_still_par if par else _still)(x0, y0, c0, s0, gx0, gy0, c2, s2, n_rates, n_move, cfg.lookahead, fx, fy,
                                    fc, fs, first_theta, worst, rc, low)
    worst_move = np.zeros((m_all, n_move), dtype=dt)
    low_move = np.full((m_all, n_move), np.inf, dtype=dt)
    sx, sy, sc, ss, sgx, sgy = x0, y0, c0, s0, gx0, gy0
    for k in range(cfg.lookahead):
        if k == 0:
            ox, oy, oc, os_ = fx[:, :n_move], fy[:, :n_move], fc[:, :n_move], fs[:, :n_move]
        else:
            ox = np.empty((m_all, n_move), dtype=dt)
            oy, oc, os_ = np.empty_like(ox), np.empty_like(ox), np.empty_like(ox)
        move(sx, sy, sc, ss, sgx, sgy, vm, n_rates, float(sim.dt), ch, sh, sinc, bounds, ox, oy, oc, os_,
             worst_move, rc, low_move)
        # queried as (B, n, Cm): a terrain bank gives each environment its own field by axis 0
        _, gx, gy = terrain.evaluate(ox.reshape(nb, n, n_move), oy.reshape(nb, n, n_move))
        sx, sy, sc, ss = ox, oy, oc, os_
        sgx = np.ascontiguousarray(np.reshape(gx, (m_all, n_move)), dtype=dt)
        sgy = np.ascontiguousarray(np.reshape(gy, (m_all, n_move)), dtype=dt)
    # the last step's theta of the moving candidates (the earlier ones came with each move)
    tilt(sgx, sgy, sc, ss, worst_move, rc, low_move)
    worst[:, :n_move] = worst_move
    low[:, :n_move] = low_move
    vel = np.stack([robots.v * np.cos(robots.psi), robots.v * np.sin(robots.psi)], axis=-1)
    safe3, slack3 = _barrier(fx.reshape(nb, n, n_cand), fy.reshape(nb, n, n_cand), robots.pos, vel, sim.dt,
                             cfg.spacing, cfg.barrier_gamma)
    safe, slack = safe3.reshape(m_all, n_cand), slack3.reshape(m_all, n_cand)
    if cfg.margin_floor is not None:  # tipping: keep the stability margin above the floor
        (_stable_par if par else _stable)(safe, low, float(cfg.margin_floor), slack)
    nominal = np.maximum(v_nom * sim.dt, 1e-6).reshape(m_all).astype(np.float64)
    # tilt trades progress mainly while gathering (as the paper's eq. (3) does only then)
    slack_u = np.broadcast_to(np.where(gathering, dt.type(cfg.progress_slack), dt.type(cfg.progress_slack_following)),
                              (nb, n)).reshape(m_all).astype(np.float64)
    trigger, hot_slack = tilt_triggers(cfg, nb, n)
    px = robots.pos[..., 0].reshape(m_all).astype(np.float64)
    py = robots.pos[..., 1].reshape(m_all).astype(np.float64)
    psi_f = robots.psi.reshape(m_all).astype(np.float64)
    choose_kernel = _choose_par if par else _choose
    rows = np.arange(m_all)

    def choose(target: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pick = np.zeros(m_all, dtype=np.int64)
        blocked = np.zeros(m_all, dtype=np.bool_)
        choose_kernel(fx, fy, fc, fs, worst, safe, slack, target[..., 0].reshape(m_all).astype(np.float64),
                      target[..., 1].reshape(m_all).astype(np.float64), px, py, psi_f, nominal, slack_u,
                      trigger, hot_slack, active.reshape(m_all), float(cfg.heading_weight), float(cfg.theta_cap),
                      float(cfg.stall), pick, blocked)
        return (cand_v[rows, pick].reshape(nb, n), cand_w[rows, pick].reshape(nb, n), blocked.reshape(nb, n))

    v, omega, blocked = choose(goals, np.ones((nb, n), dtype=np.bool_))
    stalled = has_goal & (now > task_cfg.formation_tolerance) & (blocked | obstructed)
    if stalled.any():
        v2, w2, _ = choose(detour_goal, stalled)
        v = np.where(stalled, v2, v)
        omega = np.where(stalled, w2, omega)
    # Parking: while gathering, the waiting leader and a follower within park_radius of
    # its slot stand and turn to the flattest heading a safe standing candidate reaches
    park = (gathering & (~has_goal | (now < cfg.park_radius))).reshape(m_all)
    if park.any() and n_move < n_cand:
        idx = np.nonzero(park)[0]
        ok = safe[idx, n_move:]
        score = np.where(ok, first_theta[idx, n_move:] + 1e-3 * np.abs(cand_w[idx, n_move:]), np.inf)
        heading = np.argmin(score, axis=-1)
        keep = ok.any(axis=-1)  # a robot with no safe standing candidate keeps its choice
        idx, heading = idx[keep], heading[keep]
        v, omega, has_goal = (a.reshape(m_all).copy() for a in (v, omega, has_goal))
        v[idx] = 0.0
        omega[idx] = cand_w[idx, n_move + heading]
        has_goal[idx] = True
        v, omega, has_goal = (a.reshape(nb, n) for a in (v, omega, has_goal))
    v = np.where(has_goal, v, dt.type(0.0))
    omega = np.where(has_goal, omega, dt.type(0.0))
    return v.astype(dt, copy=False), omega.astype(dt, copy=False)


register_variant("safe", ControllerConfig(safe=True, lookahead=3, tilt_candidates=10))
