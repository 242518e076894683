"""The numpy statement of the ``safe`` controller (``undulating_marl.policies.safe``),
kept for the tests only: the package's route is compiled (one kernel per look-ahead
step, the choice and the deadlock breaker), and ``tests/baselines/test_safe.py`` checks
that it takes the same commands as this one. The compiled route carries headings as
cos and sin and takes its functions from numba rather than numpy, so the two may
round the last bit apart; the test allows a choice between near-equal candidates to
differ for a few robots in a thousand."""

from __future__ import annotations

from typing import Any

import numpy as np

from tests.reference.numpy_routes import _pose, predict
from undulating_marl.core.guidance import chase_rate
from undulating_marl.core.robot import theta_at
from undulating_marl.policies.safe import barrier_safe, goals_and_speeds, tilt_triggers


def detour_goals_numpy(pos: np.ndarray, speed: np.ndarray, d_goal: np.ndarray, dist: np.ndarray, spacing: float,
                 detour: float, v_max: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`undulating_marl.policies.safe.detour_goals` (its docstring says what it
    does) over (B, i, j) arrays instead of a loop per robot."""
    n = pos.shape[1]
    rel = pos[:, None, :, :] - pos[:, :, None, :]  # (B, i, j, 2): robot j seen from robot i
    u = d_goal / np.maximum(dist, 1e-9)[..., None]
    along = (rel * u[:, :, None, :]).sum(axis=-1)
    side = u[:, :, None, 0] * rel[..., 1] - u[:, :, None, 1] * rel[..., 0]  # > 0: j on i's left
    eye = np.eye(n, dtype=bool)[None]
    ahead = ((along > 0) & (along < np.minimum(dist[..., None], 3.0 * spacing)) & (np.abs(side) < 1.2 * spacing)
             & (np.abs(speed) < 0.2 * v_max)[:, None, :] & ~eye)
    obstructed = ahead.any(axis=-1)
    near = np.where(eye, np.inf, (rel * rel).sum(axis=-1))
    j = np.where(obstructed, np.argmin(np.where(ahead, along, np.inf), axis=-1), np.argmin(near, axis=-1))
    s_j = np.take_along_axis(side, j[..., None], axis=-1)[..., 0]
    ang = np.where(s_j < 0, detour, -detour)  # j on the right: turn left; else right
    c, s = np.cos(ang), np.sin(ang)
    goal = pos + np.stack([c * d_goal[..., 0] - s * d_goal[..., 1], s * d_goal[..., 0] + c * d_goal[..., 1]],
                          axis=-1).astype(pos.dtype)
    return goal, obstructed


def safe_control_numpy(robots: Any, task: Any, terrain: Any, robot: Any, sim: Any,
                       task_cfg: Any, cfg: Any) -> tuple[np.ndarray, np.ndarray]:
    """Commands (v, omega), each (B, n), of the ``safe`` controller (module docstring)."""
    dt = robots.psi.dtype
    goals, has_goal, gathering, v_nom, d_goal, now, v_max = goals_and_speeds(robots, task, robot, sim, task_cfg,
                                                                             cfg)
    sigma = min(cfg.sigma, robot.omega_max)
    detour_goal, obstructed = detour_goals_numpy(robots.pos, robots.v, d_goal, now, cfg.spacing, cfg.detour, v_max)

    # tilt trades progress mainly while gathering (as the paper's eq. (3) does only then)
    slack_u = np.where(gathering, dt.type(cfg.progress_slack), dt.type(cfg.progress_slack_following))[..., None]
    # the tilt triggers (step 7): the leader's and the followers'
    trigger, hot_slack = (a.reshape(now.shape + (1,)) for a in tilt_triggers(cfg, *now.shape))

    # Candidates, predicted once: the eq. (1) rate towards the goal, the same towards the
    # detour point, and a grid of yaw rates, each at every speed scale.
    chase_goal = np.clip(chase_rate(robots.pos, robots.psi, goals, sigma), -robot.omega_max, robot.omega_max)
    chase_detour = np.clip(chase_rate(robots.pos, robots.psi, detour_goal, sigma), -robot.omega_max,
                           robot.omega_max)
    grid = np.linspace(-robot.omega_max, robot.omega_max, cfg.tilt_candidates, dtype=dt)
    rates = np.concatenate([chase_goal[..., None], chase_detour[..., None],
                            np.broadcast_to(grid, chase_goal.shape + (cfg.tilt_candidates,))], axis=-1)
    scales = np.asarray(cfg.speed_scales, dtype=dt)
    cand_w = np.broadcast_to(rates[..., None, :], rates.shape[:-1] + (len(scales), rates.shape[-1]))
    cand_v = np.broadcast_to((v_nom[..., None] * scales)[..., None], cand_w.shape)
    cand_w = cand_w.reshape(rates.shape[:-1] + (-1,))  # (B, n, C), eq. (1) towards the goal first
    cand_v = cand_v.reshape(cand_w.shape)
    pos = np.broadcast_to(robots.pos[..., None, :], cand_w.shape + (2,))
    psi = np.broadcast_to(robots.psi[..., None], cand_w.shape)
    grad = np.broadcast_to(robots.grad[..., None, :], cand_w.shape + (2,))
    worst_theta = first = first_psi = first_theta = None
    low = None  # the lowest stability margin over the look-ahead
    for k in range(cfg.lookahead):
        pos, psi, grad = predict(pos, psi, grad, cand_v, cand_w, terrain, sim.dt)
        margin = _pose(psi, grad[..., 0], grad[..., 1], np.zeros(psi.shape, bool), robot).margin
        low = margin if low is None else np.minimum(low, margin)
        th = theta_at(grad, psi)
        worst_theta = th if worst_theta is None else np.maximum(worst_theta, th)
        if k == 0:
            first, first_psi, first_theta = pos, psi, th
    assert first is not None and first_psi is not None and worst_theta is not None
    vel = np.stack([robots.v * np.cos(robots.psi), robots.v * np.sin(robots.psi)], axis=-1)
    safe, slack = barrier_safe(first, robots.pos, vel, sim.dt, cfg.spacing, cfg.barrier_gamma)
    if cfg.margin_floor is not None:  # tipping: the margin floor, else the highest margin
        stable = safe & (low >= cfg.margin_floor)
        best_low = np.where(safe, low, -np.inf).max(axis=-1, keepdims=True)
        safe = np.where(stable.any(axis=-1, keepdims=True), stable, safe & (low >= best_low))
        # with nothing safe, the barrier is kept as high as possible among the upright candidates
        upright = low >= cfg.margin_floor
        upright = np.where(upright.any(axis=-1, keepdims=True), upright, low >= low.max(axis=-1, keepdims=True))
        slack = np.where(upright, slack, -np.inf)
    nominal = np.maximum(v_nom * sim.dt, 1e-6)[..., None]

    def choose(target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # utility: the first step's progress as a fraction of the nominal command's (1: full,
        # 0: none) less the heading still to turn after it, (1 - cos err) / 2 (so that a
        # robot facing away turns in place rather than waits); the horizon is for tilt only
        rel = first - target[..., None, :]
        dist1 = np.sqrt((rel * rel).sum(axis=-1))
        t_now = np.sqrt(((robots.pos - target) ** 2).sum(axis=-1))[..., None]
        bearing = np.arctan2(-rel[..., 1], -rel[..., 0])
        turn = np.where(dist1 > 0, 0.5 * (1.0 - np.cos(bearing - first_psi)), 0.0)  # on the target: none
        util = (t_now - dist1) / nominal - cfg.heading_weight * turn
        best_util = np.where(safe, util, -np.inf).max(axis=-1, keepdims=True)
        # eligible: safe, and gaining at least (1 - progress_slack) of the best gain over
        # standing still (no progress, the heading error of now); among them the flattest,
        # one within theta_cap where there is one
        d_now = target - robots.pos
        err_now = np.arctan2(d_now[..., 1], d_now[..., 0]) - robots.psi
        on = (d_now * d_now).sum(axis=-1) == 0
        stay = np.where(on, 0.0, -cfg.heading_weight * 0.5 * (1.0 - np.cos(err_now)))[..., None]
        gain_best = np.maximum(best_util - stay, 0.0)
        # the tilt trigger: a robot whose most useful safe candidate tilts above its trigger
        # over the horizon has at least the trigger's slack
        useful = np.argmax(np.where(safe, util, -np.inf), axis=-1)[..., None]
        hot = safe.any(axis=-1, keepdims=True) & (np.take_along_axis(worst_theta, useful, axis=-1) > trigger)
        slack_m = np.where(hot, np.maximum(slack_u, hot_slack), slack_u)
        pool = safe & (util - stay >= (1.0 - slack_m) * gain_best)
        flat = pool & (worst_theta <= cfg.theta_cap)
        pool = np.where(flat.any(axis=-1, keepdims=True), flat, pool)
        score = np.where(pool, worst_theta, np.inf)
        best = np.argmin(score, axis=-1)
        fallback = np.argmax(slack, axis=-1)  # nothing safe: keep the barrier as high as possible
        pick = np.where(pool.any(axis=-1), best, fallback)[..., None]
        v = np.take_along_axis(cand_v, pick, axis=-1)[..., 0]
        w = np.take_along_axis(cand_w, pick, axis=-1)[..., 0]
        # blocked: the barrier costs it most of its utility (what the others take away)
        blocked = (util.max(axis=-1) - best_util[..., 0]) > cfg.stall
        return v, w, blocked

    v, omega, blocked = choose(goals)
    stalled = has_goal & (now > task_cfg.formation_tolerance) & (blocked | obstructed)
    if stalled.any():
        v2, w2, _ = choose(detour_goal)
        v = np.where(stalled, v2, v)
        omega = np.where(stalled, w2, omega)
    # Parking: while gathering, the waiting leader and a follower within park_radius of
    # its slot stand and turn to the flattest heading a safe standing candidate reaches
    park = gathering & (~has_goal | (now < cfg.park_radius))
    if park.any():
        still = (cand_v == 0) & safe
        heading = np.argmin(np.where(still, first_theta + 1e-3 * np.abs(cand_w), np.inf), axis=-1)
        park &= still.any(axis=-1)
        v = np.where(park, dt.type(0.0), v)
        omega = np.where(park, np.take_along_axis(cand_w, heading[..., None], axis=-1)[..., 0], omega)
        has_goal = has_goal | park
    v = np.where(has_goal, v, dt.type(0.0))
    omega = np.where(has_goal, omega, dt.type(0.0))
    return v.astype(dt, copy=False), omega.astype(dt, copy=False)
