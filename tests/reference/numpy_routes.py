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
from typing import Any

import numpy as np

from undulating_marl.core import _step_kernels
from undulating_marl.core import formation as formation_mod
from undulating_marl.core import robot as robot_mod
from undulating_marl.core import step as step_mod
from undulating_marl.core.formation import distance_matrix
from undulating_marl.core.rewards import COMPILED_TERMS, REWARD_TERMS, combine, compute_terms
from undulating_marl.core.robot import Pose, RobotState, _chord_factor, _pose, _stack2, limit_commands
from undulating_marl.core.task import DONE
from undulating_marl.core.terrain import GaussianHillsTerrain, _prepare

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


def compiled_terms(inputs: Any, pose_after: Any, alive: np.ndarray, out: np.ndarray) -> None:
    """The built-in terms from their functions in ``core.rewards``."""
    alive_f = alive.astype(np.float32) if not alive.all() else np.float32(1.0)
    compute_terms(inputs, alive_f, out, COMPILED_TERMS)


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
    # the height patch then takes step.height_patch, numpy on the terrain's evaluate
    monkeypatch.setattr(_step_kernels, "height_patch", lambda *args: False)
