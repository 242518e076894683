"""The numpy reference of every compiled stage of the core, kept for the tests only.

The package has one runtime route: the numba kernels of ``undulating_marl.core._kernels``
and ``undulating_marl.core._step_kernels`` (numba is a required dependency since 0.3.0).
Until 0.2.0 each stage also had a numpy route, chosen at run time when numba was
missing; those routes live on here, unchanged, as the readable statement of what the
kernels compute. Until ``formation_v2`` the kernels reproduced them bit for bit; since
``formation_v3`` they use their own vectorisable transcendental functions and agree
within a stated tolerance, which ``tests/core/test_kernels.py`` and
``tests/core/test_step_kernels.py`` check on random cases and on whole rollouts through
:func:`install`, which swaps every compiled stage of a running env for its reference here.
"""

from __future__ import annotations

import math
import types
from typing import Any

import numpy as np

from undulating_marl.core import _step_kernels
from undulating_marl.core import formation as formation_mod
from undulating_marl.core import guidance as guidance_mod
from undulating_marl.core import observations as obs_layout
from undulating_marl.core import robot as robot_mod
from undulating_marl.core import step as step_mod
from undulating_marl.core.formation import (
    Formation,
    allocate,
    assigned_targets,
    distance_matrix,
    formation_targets,
    target_distances,
)
from undulating_marl.core.rewards import REWARD_TERMS, combine, compute_terms
from undulating_marl.core.robot import Pose, RobotConfig, RobotState, _stack2
from undulating_marl.core.task import DONE, GATHERING, PATH_FOLLOWING, TaskConfig, TaskState
from undulating_marl.core.terrain import GaussianHillsTerrain, _prepare

# ---------------------------------------------------------------------- robot model formulas
# (the compiled ones: core/_formulas.py, over arrays in core/_robot_kernels.py)


def limit_commands(
    v: np.ndarray, omega: np.ndarray, robot: RobotConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Clip commands to the robot's speed, yaw-rate and wheel-speed limits.

    Non-finite commands raise ``ValueError``: a NaN must never reach the state.
    """
    v = np.asarray(v)
    omega = np.asarray(omega)
    if not (np.isfinite(v).all() and np.isfinite(omega).all()):
        raise ValueError("commands v and omega must be finite (got NaN or inf)")
    dt = v.dtype if v.dtype.kind == "f" else np.dtype(np.float64)
    v = np.minimum(np.maximum(v, dt.type(-robot.v_max)), dt.type(robot.v_max))
    omega = np.minimum(np.maximum(omega, dt.type(-robot.omega_max)), dt.type(robot.omega_max))
    # Largest wheel speed |v| + |omega| W/2, over r2; scale both to keep the curvature.
    wheel = (np.abs(v) + np.abs(omega) * dt.type(0.5 * robot.track_width)) * dt.type(1.0 / robot.r2)
    scale = np.minimum(dt.type(1.0), dt.type(robot.wheel_speed_max) / np.maximum(wheel, dt.type(1e-12)))
    return (v * scale).astype(dt, copy=False), (omega * scale).astype(dt, copy=False)


def _slope_factor(grad_x: np.ndarray, grad_y: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """``|e_xy|``: horizontal distance per unit of surface distance along heading psi."""
    s = grad_x * np.cos(psi) + grad_y * np.sin(psi)
    return 1.0 / np.sqrt(1.0 + s * s)


def _chord_factor(dpsi: np.ndarray) -> np.ndarray:
    """sin(dpsi/2) / (dpsi/2): chord over arc length for a turn of ``dpsi`` (1 at 0)."""
    half = 0.5 * dpsi
    zero = half == 0
    # At 0 the ratio reads sin(0) / 1 + 1 = 1; elsewhere sin(h) / h + 0 (exact in
    # floating point even for tiny h, as sin(h) rounds to h).
    return np.sin(half) / (half + zero) + zero


def _arc(x: np.ndarray, y: np.ndarray, psi: np.ndarray, length: np.ndarray, dpsi: np.ndarray):
    """End point of a planar arc of ``length`` turning by ``dpsi`` (exact, any dpsi)."""
    chord = length * _chord_factor(dpsi)
    mid = psi + 0.5 * dpsi
    return x + chord * np.cos(mid), y + chord * np.sin(mid)


def _margin_from_axes(fwd_z: np.ndarray, right_z: np.ndarray, normal_z: np.ndarray, robot: RobotConfig) -> np.ndarray:
    """Margin from the z components of the orthonormal body axes (forward, lateral right,
    normal)."""
    # Gravity (0, 0, -1) in body coordinates: -fwd_z along forward, -right_z along right,
    # -normal_z along the normal. Moving the CoG along gravity down to the support plane
    # shifts it by cog_height / normal_z times the in-plane components.
    dt = fwd_z.dtype.type
    k = dt(robot.cog_height) / normal_z
    f = dt(robot.cog_offset) - k * fwd_z
    half_l = 0.5 * robot.wheelbase
    half_w = 0.5 * robot.track_width
    front = (dt(half_l) - f) * dt(1.0 / (half_l - robot.cog_offset))
    rear = (dt(half_l) + f) * dt(1.0 / (half_l + robot.cog_offset))
    side = 1.0 - np.abs(k * right_z) * dt(1.0 / half_w)
    margin = np.minimum(np.minimum(front, rear), side)
    return np.minimum(np.maximum(margin, dt(-1.0)), dt(1.0))


def _pose(psi: np.ndarray, gx: np.ndarray, gy: np.ndarray, toppled: np.ndarray, robot: RobotConfig,
          cos_psi: np.ndarray | None = None, sin_psi: np.ndarray | None = None) -> Pose:
    """Pose from heading and gradient, with only the z components of the body axes:
    e_z = s_f / sqrt(1 + s_f^2), n_z = 1 / sqrt(1 + |grad|^2) and
    (e x n)_z = e_x n_y - e_y n_x = s_r e_n / (sqrt(1 + s_f^2)), where s_f and s_r are
    the slopes along the heading and along the right direction. ``cos_psi`` and
    ``sin_psi`` may be passed when the caller has them."""
    c = np.cos(psi) if cos_psi is None else cos_psi
    s = np.sin(psi) if sin_psi is None else sin_psi
    sf = gx * c + gy * s
    sr = gx * s - gy * c
    inv_f = 1.0 / np.sqrt(1.0 + sf * sf)
    nz = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
    fz = sf * inv_f
    lz = sr * inv_f * nz
    margin = _margin_from_axes(fz, lz, nz, robot)
    one = fz.dtype.type(1.0)
    return Pose(
        # Rounding can put |e_z| a hair above 1 on extreme slopes: clip before asin.
        pitch=np.arcsin(np.minimum(np.maximum(fz, -one), one)),
        roll=-np.arcsin(np.minimum(np.maximum(lz, -one), one)),
        theta=np.abs(fz),
        margin=margin,
        toppled=toppled | (margin < 0),
    )


def predict(
    pos: np.ndarray,
    psi: np.ndarray,
    grad: np.ndarray,
    v: np.ndarray,
    omega: np.ndarray,
    terrain: Any,
    duration: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cheap look-ahead for planners: one arc of ``duration`` seconds under (v, omega).

    The same arc and slope-factor model as :func:`step`, with the slope factor taken
    at the start only (one terrain lookup instead of two per sub-step, no limits, no
    border flags). Returns the predicted position (..., 2), heading and gradient
    (..., 2). The tilt stabiliser evaluates many candidate yaw rates with it.
    """
    dt = psi.dtype
    dpsi = omega * dt.type(duration)
    c0 = _slope_factor(grad[..., 0], grad[..., 1], psi)
    x, y = _arc(pos[..., 0], pos[..., 1], psi, v * dt.type(duration) * c0, dpsi)
    x, y = terrain.bounds.clip(x, y)
    _, gx, gy = terrain.evaluate(x, y)
    return _stack2(x, y), psi + dpsi, _stack2(gx, gy)


# ---------------------------------------------------------------------- robot step


def step_with_pose(state: RobotState, v: Any, omega: Any, terrain: Any, robot: Any, sim: Any,
                   active: np.ndarray | None = None) -> tuple[RobotState, Pose]:
    """Reference of :func:`undulating_marl.core.robot.step_with_pose`."""
    dt = state.psi.dtype
    shape = state.psi.shape
    v = np.asarray(v, dtype=dt)
    omega = np.asarray(omega, dtype=dt)
    if v.shape != shape:
        v = np.broadcast_to(v, shape)
    if omega.shape != shape:
        omega = np.broadcast_to(omega, shape)
    v, omega = limit_commands(v, omega, robot)
    moving = None if active is None else np.asarray(active, dtype=bool)
    if sim.freeze_toppled:
        moving = ~state.toppled if moving is None else moving & ~state.toppled
    if moving is not None:
        v = v * moving
        omega = omega * moving

    h = dt.type(sim.dt / sim.substeps)
    dpsi = omega * h
    # The turn is the same in every sub-step, so are the chord factor and the offset of
    # the mean heading. Driving backwards (v < 0) moves along heading + pi, turning the
    # same way: a signed chord.
    chord = (v * h) * _chord_factor(dpsi)
    half_turn = 0.5 * dpsi
    b = terrain.bounds
    x, y = state.pos[..., 0], state.pos[..., 1]
    gx, gy = state.grad[..., 0], state.grad[..., 1]
    psi = state.psi
    oob = None
    z = state.z
    c, sn = np.cos(psi), np.sin(psi)
    for _ in range(sim.substeps):
        psi_end = psi + dpsi
        mid = psi + half_turn
        cm, sm = np.cos(mid) * chord, np.sin(mid) * chord
        sf = gx * c + gy * sn
        c0 = 1.0 / np.sqrt(1.0 + sf * sf)
        xp, yp = b.clip(x + cm * c0, y + sm * c0)
        _, gxp, gyp = terrain.evaluate(xp, yp)
        c, sn = np.cos(psi_end), np.sin(psi_end)
        sf = gxp * c + gyp * sn
        k = 0.5 * (c0 + 1.0 / np.sqrt(1.0 + sf * sf))
        xn, yn = x + cm * k, y + sm * k
        x, y = b.clip(xn, yn)
        out = (x != xn) | (y != yn)
        oob = out if oob is None else oob | out
        z, gx, gy = terrain.evaluate(x, y)
        psi = psi_end
    psi = np.mod(psi + dt.type(np.pi), dt.type(2 * np.pi)) - dt.type(np.pi)
    psi = psi.astype(dt, copy=False)
    p = _pose(psi, gx, gy, state.toppled, robot, c, sn)
    new = RobotState(
        pos=_stack2(x, y),
        psi=psi,
        z=z,
        grad=_stack2(gx, gy),
        v=v,  # fresh arrays: limit_commands never returns its input
        omega=omega,
        distance=state.distance + np.abs(v) * dt.type(sim.dt),
        toppled=p.toppled,
        out_of_bounds=oob,
        slip=state.slip,
        slip_lateral=state.slip_lateral,
        slip_yaw=state.slip_yaw,
    )
    return new, p


# ---------------------------------------------------------------------- hills terrain


def hills_evaluate(self: GaussianHillsTerrain, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference of :meth:`GaussianHillsTerrain.evaluate`."""
    x, y = _prepare(x, y)
    dt = x.dtype
    inv2s2 = 0.5 / self.widths**2
    cx, cy = self.centers[:, 0].astype(dt), self.centers[:, 1].astype(dt)
    amp, neg_inv, k_mul = self.heights.astype(dt), (-inv2s2).astype(dt), (-2.0 * inv2s2).astype(dt)
    shape = x.shape
    x, y = x.reshape(-1), y.reshape(-1)
    # g_i = a_i exp(-r_i^2 / (2 s_i^2)); d g_i / dx = -2 g_i dx_i inv_i = g_i k_i dx_i,
    # summed in hill order with one rounding per operation.
    dx, dy, g, tmp = (np.empty_like(x) for _ in range(4))
    h = hx = hy = None
    for i in range(len(cx)):
        np.subtract(x, cx[i], out=dx)
        np.subtract(y, cy[i], out=dy)
        np.multiply(dx, dx, out=g)
        np.multiply(dy, dy, out=tmp)
        g += tmp
        g *= neg_inv[i]
        np.exp(g, out=g)
        g *= amp[i]
        h = g.copy() if h is None else np.add(h, g, out=h)
        g *= k_mul[i]
        np.multiply(g, dx, out=tmp)
        hx = tmp.copy() if hx is None else np.add(hx, tmp, out=hx)
        np.multiply(g, dy, out=tmp)
        hy = tmp.copy() if hy is None else np.add(hy, tmp, out=hy)
    if h is None:
        h, hx, hy = np.zeros_like(x), np.zeros_like(x), np.zeros_like(x)
    h = (h + dt.type(self.base)).astype(dt, copy=False)
    return h.reshape(shape), hx.reshape(shape), hy.reshape(shape)


# ---------------------------------------------------------------------- eq. (4)


def neighbour_pairs(pos: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Follower pairs (i, j), i < j, in lexicographic order, where j is among i's ``k``
    nearest robots or i among j's (nearest by ground distance, ties by lower index)."""
    n = len(pos)
    gx = pos[:, None, 0] - pos[None, :, 0]
    gy = pos[:, None, 1] - pos[None, :, 1]
    gap = gx * gx + gy * gy
    np.fill_diagonal(gap, np.inf)
    near = np.argsort(gap, axis=1, kind="stable")[:, :k]
    i = np.repeat(np.arange(n), k)
    j = near.ravel()
    codes = np.unique(np.minimum(i, j) * n + np.maximum(i, j))  # sorted: lexicographic
    i, j = np.divmod(codes, n)
    keep = i >= 1  # the leader keeps slot 0
    return i[keep], j[keep]


def swap_pass_pairs(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray, pi: np.ndarray,
                    pj: np.ndarray) -> np.ndarray:
    """The eq. (4) pass over the pairs (pi[p], pj[p]) in order, for one environment.
    Distances are ``sqrt(dx*dx + dy*dy)`` in float64, as in :func:`distance_matrix`."""
    a = asg.tolist()
    P, S = pos.tolist(), slots.tolist()
    sqrt = math.sqrt
    for i, j in zip(pi.tolist(), pj.tolist(), strict=True):
        x, y = a[i], a[j]
        (xi, yi), (xj, yj), (ux, uy), (vx, vy) = P[i], P[j], S[x], S[y]
        if (sqrt((xi - vx) * (xi - vx) + (yi - vy) * (yi - vy)) + sqrt((xj - ux) * (xj - ux) + (yj - uy) * (yj - uy))
                < sqrt((xi - ux) * (xi - ux) + (yi - uy) * (yi - uy)) + sqrt((xj - vx) * (xj - vx) + (yj - vy) * (yj - vy))):
            a[i], a[j] = y, x
    return np.asarray(a, dtype=np.intp)


def allocate_pairwise_swap(pos: np.ndarray, slots: np.ndarray, assignment: np.ndarray,
                           neighbours: int = 0) -> np.ndarray:
    """Reference of :func:`undulating_marl.core.formation.allocate_pairwise_swap`: the
    pass on Python lists, one environment at a time."""
    asg = np.array(assignment, dtype=np.intp, copy=True)
    n = asg.shape[-1]
    if n < 3:
        return asg
    pos64 = np.asarray(pos, dtype=np.float64)
    slots64 = np.asarray(slots, dtype=np.float64)
    if 0 < neighbours < n - 1:
        for b in range(asg.shape[0]):
            pi, pj = neighbour_pairs(pos64[b], neighbours)
            asg[b] = swap_pass_pairs(pos64[b], slots64[b], asg[b], pi, pj)
        return asg
    dm = distance_matrix(pos64, slots64)
    for b, (d, a) in enumerate(zip(dm.tolist(), asg.tolist(), strict=True)):
        for i in range(1, n):
            di = d[i]
            for j in range(i + 1, n):
                ai, aj = a[i], a[j]
                dj = d[j]
                if di[aj] + dj[ai] < di[ai] + dj[aj]:
                    a[i], a[j] = aj, ai
        asg[b] = a
    return asg


# ---------------------------------------------------------------------- the step's stages


def nearest(pos: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reference of ``_kernels.nearest_from_positions``: all n^2 offsets, a stable sort of
    each row (ties by lower index); ``order, rx, ry, d2``, each (B, n, k)."""
    dx = pos[:, None, :, 0] - pos[:, :, None, 0]
    dy = pos[:, None, :, 1] - pos[:, :, None, 1]
    d2 = dx * dx + dy * dy
    idx = np.arange(pos.shape[1])
    d2[:, idx, idx] = np.inf
    order = np.argsort(d2, axis=-1, kind="stable")[..., :k]
    return order, *(np.take_along_axis(a, order, axis=-1) for a in (dx, dy, d2))


def compiled_terms(inputs: Any, pose_after: Any, alive: np.ndarray, out: np.ndarray, names: tuple[str, ...]) -> list[int]:
    """Reference of ``step._compiled_terms``: every term of ``names`` by its numpy function."""
    alive_f = alive.astype(np.float32)
    compute_terms(inputs, alive_f, out, names)
    return []


def combine_block(block: np.ndarray, params: Any) -> np.ndarray:
    return combine(dict(zip(REWARD_TERMS, block, strict=True)), params.config.reward_weights.as_dict())


def done_flags(robots: Any, task: Any, steps: np.ndarray, params: Any) -> tuple[np.ndarray, np.ndarray]:
    cfg = params.config
    batch, n = robots.psi.shape
    term = np.broadcast_to((task.phase == DONE)[:, None], (batch, n))
    if cfg.topple == "terminate":
        term = term | robots.toppled
    if params.sim.boundary == "terminate":
        term = term | robots.out_of_bounds
    term = np.array(term, copy=True)
    trunc = (steps >= cfg.max_cycles)[:, None] & ~term
    return term, trunc


_PHASE_ONE_HOT = np.eye(3, dtype=np.float32)


def observe_parts(state: Any, params: Any) -> np.ndarray:
    """Reference of the observation (the layout of ``core.observations``) but the patch."""
    from undulating_marl.core import observations as obs_layout

    ix = {f.name: obs_layout.index(f.name) for f in obs_layout.FIELDS if isinstance(f.width, int)}
    r, cfg, p = state.robots, params.config, state.pose
    rc = cfg.robot
    batch, n = r.psi.shape
    inv_s = 1.0 / cfg.obs_scale
    out = np.empty((batch, n, cfg.obs_size), dtype=np.float32)
    c, sn = np.cos(r.psi), np.sin(r.psi)
    goals = state.goals
    dx = goals[..., 0] - r.pos[..., 0]
    dy = goals[..., 1] - r.pos[..., 1]
    fwd = dx * c + dy * sn
    left = dy * c - dx * sn
    dist = np.sqrt(fwd * fwd + left * left)
    far = dist > 1e-6
    safe = np.where(far, dist, 1.0)
    out[..., ix["speed"]] = r.v * (1.0 / rc.v_max)
    out[..., ix["yaw_rate"]] = r.omega * (1.0 / rc.omega_max)
    out[..., ix["goal_direction"]] = np.where(far, fwd / safe, 1.0)
    out[..., ix["goal_direction"] + 1] = np.where(far, left / safe, 0.0)  # sin of the angle, + to the left
    out[..., ix["goal_distance"]] = np.tanh(dist * inv_s)
    out[..., ix["pitch"]] = p.pitch
    out[..., ix["roll"]] = p.roll
    out[..., ix["theta"]] = p.theta
    out[..., ix["margin"]] = p.margin
    gx, gy = r.grad[..., 0], r.grad[..., 1]
    out[..., ix["slope"]] = np.arctan(gx * c + gy * sn)
    out[..., ix["slope"] + 1] = np.arctan(gx * sn - gy * c)
    lx = r.pos[:, :1, 0] - r.pos[..., 0]
    ly = r.pos[:, :1, 1] - r.pos[..., 1]
    out[..., ix["leader_position"]] = np.tanh((lx * c + ly * sn) * inv_s)
    out[..., ix["leader_position"] + 1] = np.tanh((lx * sn - ly * c) * inv_s)
    dpsi = r.psi[:, :1] - r.psi
    out[..., ix["leader_heading"]] = np.cos(dpsi)
    out[..., ix["leader_heading"] + 1] = np.sin(dpsi)
    out[..., ix["phase"]:ix["phase"] + 3] = _PHASE_ONE_HOT[state.task.phase][:, None, :]
    k = cfg.n_neighbours
    if k:
        kk = min(k, n - 1)
        _, rx, ry, _ = nearest(r.pos, kk)
        blk = out[..., obs_layout.FIXED:obs_layout.FIXED + 3 * k]
        c2, s2 = c[..., None], sn[..., None]
        blk[..., 0:3 * kk:3] = np.tanh((rx * c2 + ry * s2) * inv_s)
        blk[..., 1:3 * kk:3] = np.tanh((rx * s2 - ry * c2) * inv_s)
        blk[..., 2:3 * kk:3] = 1.0
        blk[..., 3 * kk:] = 0.0
    return out


# ---------------------------------------------------------------------- guidance laws


def chase_rate(pos: np.ndarray, psi: np.ndarray, goal: np.ndarray, sigma: float) -> np.ndarray:
    """Eq. (1): omega = sigma * sign(e x f) * sin(arccos(e . f)) = sigma * sin(alpha).

    ``e`` is the heading and ``f`` the unit vector to the goal, in the ground plane;
    alpha is the signed angle from e to f (positive: goal on the left, turn left).
    Zero when the robot is on its goal.
    """
    d = goal - pos
    dist = np.sqrt((d * d).sum(axis=-1))
    cross = np.cos(psi) * d[..., 1] - np.sin(psi) * d[..., 0]
    return sigma * np.where(dist > 1e-9, cross / np.maximum(dist, 1e-9), 0.0).astype(psi.dtype)


def consensus_speeds(distances: np.ndarray, v_max: float, d0: float, dt: float) -> np.ndarray:
    """Eq. (5) speeds (B, n) from each robot's distance to its slot (B, n).

    Leader (column 0): v_max / (1 + max_j d_j / d0). Follower i: v_max * d_i / max_j d_j,
    so the farthest moves at v_max and all arrive together; 0 when every follower is
    on its slot (the division is guarded). No follower overshoots its slot in one step:
    its speed is capped at d_i / dt here.
    """
    dist_f = distances[:, 1:]
    dmax = dist_f.max(axis=-1, keepdims=True) if dist_f.shape[-1] else np.zeros_like(distances[:, :1])
    leader = v_max / (1.0 + dmax / d0)
    follow = v_max * dist_f / np.maximum(dmax, 1e-9)
    follow = np.minimum(follow, dist_f / dt)
    return np.concatenate([leader, follow], axis=-1).astype(distances.dtype, copy=False)



# ---------------------------------------------------------------------- task update


def _small(distances: np.ndarray, cfg: Any) -> np.ndarray:
    n_f = max(distances.shape[-1] - 1, 1)
    return distances[:, 1:].sum(axis=-1) / n_f <= cfg.formation_tolerance


def update_task(task: TaskState, pos: np.ndarray, psi: np.ndarray, formation: Formation,
                cfg: TaskConfig, step_count: np.ndarray) -> TaskState:
    """After a physics step: reallocate targets, then advance phases and waypoints.

    ``step_count`` (B,) is the number of steps taken so far in each environment (used
    to record the first step at which the formation was reached).
    """
    slots = formation_targets(pos[:, 0], psi[:, 0], formation.offsets)
    asg = allocate(cfg.allocation, pos, slots, task.assignment, cfg.swap_neighbours)
    targets = assigned_targets(slots, asg)
    d = target_distances(pos, targets)
    small = _small(d, cfg)
    phase = task.phase.copy()
    waypoint = task.waypoint.copy()
    passed = task.waypoints_passed.copy()
    first = small & ~task.formation_reached
    steps_to = np.where(first, step_count, task.steps_to_formation)
    reached = task.formation_reached | small

    gathering = phase == GATHERING
    if cfg.kind == "gathering":
        phase = np.where(gathering & small, DONE, phase)
    else:
        phase = np.where(gathering & small, PATH_FOLLOWING, phase)
        following = task.phase == PATH_FOLLOWING
        wp = cfg.route[np.minimum(waypoint, len(cfg.route) - 1)]
        near = np.linalg.norm(pos[:, 0] - wp.astype(pos.dtype), axis=-1) <= cfg.waypoint_radius
        advance = following & near & small
        waypoint = waypoint + advance
        passed = passed + advance
        phase = np.where(following & (waypoint >= len(cfg.route)), DONE, phase)
        waypoint = np.minimum(waypoint, len(cfg.route) - 1)
    return TaskState(
        assignment=asg,
        targets=targets,
        distances=d,
        phase=phase,
        waypoint=waypoint,
        formation_reached=reached,
        steps_to_formation=steps_to,
        waypoints_passed=passed,
    )



def steering_goals(robots: RobotState, task: TaskState, task_cfg: TaskConfig) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's steering goal (B, n, 2) and whether it has one (B, n).

    Followers steer to their allocated slots. The leader steers to the current
    waypoint while path following and has no goal otherwise (Figure 2: the followers
    gather around a leader that waits; its "goal" is then its own position)."""
    goals = task.targets.copy()
    has = np.ones(task.distances.shape, dtype=bool)
    following = task.phase == PATH_FOLLOWING
    if task_cfg.kind == "mission" and following.any():
        wp = task_cfg.route[task.waypoint].astype(goals.dtype)
        goals[following, 0] = wp[following]
    has[:, 0] = following
    return goals, has



def team_slot_distances(distances: np.ndarray) -> np.ndarray:
    """(B, n) a copy of the slot distances with every follower's replaced by the
    followers' mean (the formation error, in metres, of ``TaskConfig.formation_tolerance``):
    what each follower is paid on with ``TaskConfig.self_allocation``."""
    out = distances.copy()
    if out.shape[1] > 1:
        out[:, 1:] = distances[:, 1:].mean(axis=1, keepdims=True)
    return out


def progress_potential(robots: RobotState, task: TaskState, task_cfg: TaskConfig) -> np.ndarray:
    """(B, n) each robot's distance still to go (m), the potential whose change is the
    ``progress`` reward term: a follower's distance to its allocated slot; the leader's,
    in the mission task, the distance to its current waypoint plus the length of the
    route from there to the last waypoint (0 in the gathering task, where the leader
    has no goal of its own). Slot motion and reallocation are part of the change, so
    the term's sum over an episode telescopes to (start - end potential): a goal that
    moves cannot be farmed (a spinning leader's followers gain nothing by chasing).
    With ``task_cfg.self_allocation`` every follower's is the team's, the followers' mean."""
    pot = team_slot_distances(task.distances) if task_cfg.self_allocation else task.distances.copy()
    if task_cfg.kind == "mission":
        route = task_cfg.route
        seg = np.sqrt(((route[1:] - route[:-1]) ** 2).sum(axis=-1))
        rest = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])  # route length from waypoint w on
        wp = route[task.waypoint]
        d = wp - robots.pos[:, 0].astype(np.float64)
        pot[:, 0] = np.sqrt((d * d).sum(axis=-1)) + rest[task.waypoint]
    else:
        pot[:, 0] = 0.0
    return pot



def advance_task(task: Any, pos: np.ndarray, psi: np.ndarray, params: Any,
                 steps: np.ndarray) -> tuple[TaskState, dict[str, np.ndarray]]:
    """step._advance_task's reference: the task update, then the new state's goals,
    distances to go and formation-term distances, each by its numpy function above."""
    cfg = params.task
    new = update_task(task, pos, psi, params.formation, cfg, steps)
    robots = types.SimpleNamespace(pos=pos)
    slot_d = team_slot_distances(new.distances) if cfg.self_allocation else new.distances
    return new, {"goals": steering_goals(robots, new, cfg)[0], "potential": progress_potential(robots, new, cfg),
                 "slot_distance": slot_d}


def slot_block(state: Any, params: Any) -> np.ndarray:
    """(B, n, 2 (n - 1)) float32: every follower slot in each robot's body frame, nearest
    first, as (forward, right) pairs of tanh(. / obs_scale) (the layout's ``slots``). Reference
    of ``_step_kernels.slot_block``."""
    r = state.robots
    slots = state.task.targets[:, 1:]  # (B, n - 1, 2): the slots, whoever holds them
    d = slots[:, None, :, :] - r.pos[:, :, None, :]  # (B, n, n - 1, 2)
    c, sn = np.cos(r.psi)[..., None], np.sin(r.psi)[..., None]
    fwd = d[..., 0] * c + d[..., 1] * sn
    right = d[..., 0] * sn - d[..., 1] * c
    order = np.argsort(fwd * fwd + right * right, axis=-1, kind="stable")
    fwd = np.take_along_axis(fwd, order, axis=-1)
    right = np.take_along_axis(right, order, axis=-1)
    inv = 1.0 / params.config.obs_scale
    return np.tanh(np.stack([fwd, right], axis=-1) * inv).reshape(d.shape[0], d.shape[1], -1).astype(np.float32)


_MIX = (np.uint64(0x9E3779B97F4A7C15), np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB))


def _splitmix(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser, elementwise on uint64 (wrapping arithmetic)."""
    z = z + _MIX[0]
    z = (z ^ (z >> np.uint64(30))) * _MIX[1]
    z = (z ^ (z >> np.uint64(27))) * _MIX[2]
    return z ^ (z >> np.uint64(31))  # type: ignore[no-any-return]


def limit_sensing(out: np.ndarray, state: Any, params: Any) -> None:
    """Blank the neighbour entries beyond ``sensing_range`` or lost to ``sensing_dropout``
    (all three entries 0: not present). Reference of ``step._sensing_kernel``
    (``_step_kernels.limit_sensing``)."""
    cfg = params.config
    k = cfg.n_neighbours
    kk = min(k, cfg.n_robots - 1)
    hidden = np.zeros(state.near[3].shape[:2] + (kk,), dtype=bool)
    if cfg.sensing_range is not None:
        hidden |= state.near[3][..., :kk] > cfg.sensing_range ** 2
    if cfg.sensing_dropout > 0:
        b, n = hidden.shape[:2]
        with np.errstate(over="ignore"):
            code = (state.key[:, None, None] ^ (state.steps.astype(np.uint64)[:, None, None] << np.uint64(40))
                    ^ (np.arange(n, dtype=np.uint64)[None, :, None] << np.uint64(20))
                    ^ state.near[0][..., :kk].astype(np.uint64))
            u = (_splitmix(code) >> np.uint64(11)).astype(np.float64) * (1.0 / 2**53)
        hidden |= u < cfg.sensing_dropout
    for c in range(3):  # forward, right, present of each neighbour
        out[..., obs_layout.FIXED + c:obs_layout.FIXED + 3 * kk:3][hidden] = 0.0


def slot_kernel(pos: np.ndarray, psi: np.ndarray, slots: np.ndarray, obs_scale: float, col: int,
                out: np.ndarray) -> None:
    """Reference of ``step._slot_kernel``: ``step.slot_block``'s numpy statement."""
    state = types.SimpleNamespace(robots=types.SimpleNamespace(pos=pos, psi=psi),
                                  task=types.SimpleNamespace(targets=np.concatenate([pos[:, :1], slots], axis=1)))
    out[..., col:] = slot_block(state, types.SimpleNamespace(config=types.SimpleNamespace(obs_scale=obs_scale)))


# ---------------------------------------------------------------------- grids

# Catmull-Rom cubic convolution weights for the 4 samples i-1, i, i+1, i+2 at fraction t
# in [0, 1], and their derivatives. The resulting surface is C1: height and gradient are
# continuous across cells, and the gradient is the exact derivative of the height.
# Written out term by term on flat arrays: numpy's batched 4x4 matmul is several times
# slower than these elementwise operations at the sizes the simulation uses.
def _catmull_rom(t: np.ndarray) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    t2 = t * t
    t3 = t2 * t
    w = (
        0.5 * (-t3 + 2.0 * t2 - t),
        1.5 * t3 - 2.5 * t2 + 1.0,
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    )
    dw = (
        -1.5 * t2 + 2.0 * t - 0.5,
        4.5 * t2 - 5.0 * t,
        -4.5 * t2 + 4.0 * t + 0.5,
        1.5 * t2 - t,
    )
    return w, dw


def bicubic_numpy(flat: np.ndarray, offsets: np.ndarray, shape: tuple[int, int], origin: Any, cell_size: Any,
            x: np.ndarray, y: np.ndarray, base: np.ndarray | int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference of ``interpolation.bicubic`` (the compiled grid query): Catmull-Rom height and gradient at (x, y) (one shape, one float dtype) from a
    padded grid ``flat`` (raveled, one cell of linear extrapolation on every side, see
    ``_pad_linear``) of ``shape`` (ny, nx) samples, with ``offsets`` the 16 flat
    offsets of a cell's samples. ``base`` is added to every flat index: a grid's start
    in a bank of grids, per point (``x.shape``) or one for all."""
    shape_q = x.shape
    dt = x.dtype
    ny, nx = shape
    # Grid coordinates in cells; stay in the query dtype (no float64 upcast).
    u = (x.ravel() - dt.type(origin[0])) * dt.type(1.0 / cell_size[0])
    w = (y.ravel() - dt.type(origin[1])) * dt.type(1.0 / cell_size[1])
    u = np.clip(u, dt.type(0.0), dt.type(nx - 1))
    w = np.clip(w, dt.type(0.0), dt.type(ny - 1))
    iu = np.minimum(u.astype(np.intp), nx - 2)
    iw = np.minimum(w.astype(np.intp), ny - 2)
    tu = u - iu.astype(dt)
    tw = w - iw.astype(dt)
    # p[4 * row + col]: the 4x4 samples around each point, row along y (padded grid
    # index iw + row, iu + col is sample iw - 1 + row, iu - 1 + col).
    start = iw * (nx + 2) + iu
    if not isinstance(base, int) or base:
        start = start + (np.ravel(base) if np.ndim(base) else base)
    p = flat.take(offsets + start[None, :])
    (a0, a1, a2, a3), (b0, b1, b2, b3) = _catmull_rom(tu)
    (c0, c1, c2, c3), (d0, d1, d2, d3) = _catmull_rom(tw)
    rows = [a0 * p[4 * j] + a1 * p[4 * j + 1] + a2 * p[4 * j + 2] + a3 * p[4 * j + 3] for j in range(4)]
    drows = [b0 * p[4 * j] + b1 * p[4 * j + 1] + b2 * p[4 * j + 2] + b3 * p[4 * j + 3] for j in range(4)]
    h = c0 * rows[0] + c1 * rows[1] + c2 * rows[2] + c3 * rows[3]
    hx = (c0 * drows[0] + c1 * drows[1] + c2 * drows[2] + c3 * drows[3]) * dt.type(1.0 / cell_size[0])
    hy = (d0 * rows[0] + d1 * rows[1] + d2 * rows[2] + d3 * rows[3]) * dt.type(1.0 / cell_size[1])
    return h.reshape(shape_q), hx.reshape(shape_q), hy.reshape(shape_q)


# ---------------------------------------------------------------------- swap them in


def install(monkeypatch: Any) -> None:
    """Run every compiled stage of the core through its numpy reference above, for
    the rest of the test (``monkeypatch`` undoes it)."""
    monkeypatch.setattr(robot_mod, "step_with_pose", step_with_pose)
    monkeypatch.setattr(step_mod, "step_with_pose", step_with_pose)
    monkeypatch.setattr(GaussianHillsTerrain, "evaluate", hills_evaluate)
    monkeypatch.setattr(formation_mod, "allocate_pairwise_swap", allocate_pairwise_swap)
    monkeypatch.setattr(step_mod, "_nearest", nearest)
    monkeypatch.setattr(step_mod, "_compiled_terms", compiled_terms)
    monkeypatch.setattr(step_mod, "_combine", combine_block)
    monkeypatch.setattr(step_mod, "_done_flags", done_flags)
    monkeypatch.setattr(step_mod, "_observe_parts", observe_parts)
    monkeypatch.setattr(step_mod, "_advance_task", advance_task)
    monkeypatch.setattr(step_mod, "_slot_kernel", slot_kernel)
    monkeypatch.setattr(step_mod, "_sensing_kernel", limit_sensing)
    for mod in (guidance_mod, step_mod):
        monkeypatch.setattr(mod, "steering_goals", steering_goals)
        monkeypatch.setattr(mod, "progress_potential", progress_potential)
    monkeypatch.setattr(guidance_mod, "chase_rate", chase_rate)
    monkeypatch.setattr(guidance_mod, "consensus_speeds", consensus_speeds)
    # the height patch then takes step.height_patch, numpy on the terrain's evaluate
    monkeypatch.setattr(_step_kernels, "height_patch", lambda *args: False)
