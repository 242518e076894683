"""Compiled robot step, pose, Gaussian-hills terrain, observations, reward terms and done flags.

:func:`undulating_marl.core.robot.step_with_pose` and
``GaussianHillsTerrain.evaluate`` run here; on one
environment of 10 robots a numpy call costs more than the arithmetic it does, so this
is what the single environment's speed rests on. The step is split only at the
terrain lookups (``_lookup``), so that any Python :class:`~undulating_marl.core.terrain.Terrain` plugs in.

This is the only runtime route (see :mod:`undulating_marl.core._kernels` for why). It
gives the numbers of the readable numpy reference in ``tests/reference/numpy_routes.py``
bit for bit (``tests/core/test_step_kernels.py`` checks it on random states, every
terrain kind, both dtypes, several sub-steps, and whole rollouts):

* The kernels do only what IEEE 754 rounds exactly one way: ``+ - * /``, ``sqrt``,
  comparisons, ``abs``, min/max and ``fmod``, in the reference's order, one rounding
  per operation in the state's dtype (numba compiles without fast-math: no
  reassociation, no fused multiply-add). Every constant is handed in by name, in a record
  (:class:`StepConsts`, :class:`Box`, :class:`ObsConsts`) of scalars of the state's
  dtype, rounded exactly as numpy rounds a Python float against a float32 array.
* Every transcendental function (sin, cos, exp, arcsin) is numpy's own ufunc, called
  between kernels on a buffer that holds all its arguments of that stage. numba's
  ``math.sin`` and friends would call the C library, whose float32 results differ from
  numpy's SIMD ones in the last bit for a good fraction of inputs.

A terrain whose ``evaluate`` answers in another dtype than it was asked in is rounded
to the state's dtype at the lookup.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from undulating_marl.core import _kernels
from undulating_marl.core import observations as obs_layout

__all__ = ["step_arrays", "hills_evaluate", "observations", "reward_terms", "combine", "done_flags"]

_jit = _kernels._jit

@_jit
def _k_commands(v: Any, om: Any, psi: Any, stop: Any, sc: Any, nsub: int, ang: Any,
                vw: Any) -> bool:  # pragma: no cover
    """Limits, freezing, and every angle of the step (rows of ``ang``: half turn,
    psi_0, then mid_s and psi_{s+1} for each sub-step); the limited (v, omega) go
    to ``vw``. False on a non-finite command (nothing written then)."""
    nb, n = psi.shape
    for b in range(nb):
        for i in range(n):
            if not (np.isfinite(v[b, i]) and np.isfinite(om[b, i])):
                return False
    for b in range(nb):
        for i in range(n):
            a = v[b, i]
            a = a if a > sc[0].v_lo else sc[0].v_lo
            a = a if a < sc[0].v_hi else sc[0].v_hi
            w = om[b, i]
            w = w if w > sc[0].w_lo else sc[0].w_lo
            w = w if w < sc[0].w_hi else sc[0].w_hi
            wheel = (abs(a) + abs(w) * sc[0].half_track) * sc[0].inv_r2
            q = sc[0].wheel_max / (wheel if wheel > sc[0].tiny else sc[0].tiny)
            scale = q if q < sc[0].one else sc[0].one
            a = a * scale
            w = w * scale
            if stop[b, i]:
                a = a * sc[0].zero
                w = w * sc[0].zero
            vw[0, b, i] = a
            vw[1, b, i] = w
            dpsi = w * sc[0].h
            half = sc[0].half * dpsi
            ang[0, b, i] = half
            p = psi[b, i]
            ang[1, b, i] = p
            for s in range(nsub):
                ang[2 + 2 * s, b, i] = p + half
                p = p + dpsi
                ang[3 + 2 * s, b, i] = p
    return True

@_jit
def _k_predict(s: int, xy: Any, g: Any, vw: Any, ang: Any, sinv: Any, cosv: Any, sc: Any,
               box: Any, pred: Any, scr: Any) -> None:  # pragma: no cover
    """Sub-step ``s``, first half: the predicted end point pred = (xp, yp), clipped.
    ``xy`` and ``g`` are (2, B, n): position and gradient at the sub-step's start."""
    nb, n = vw.shape[1], vw.shape[2]
    for b in range(nb):
        for i in range(n):
            half = ang[0, b, i]
            z = sc[0].one if half == 0 else sc[0].zero
            chord = (vw[0, b, i] * sc[0].h) * (sinv[0, b, i] / (half + z) + z)
            c = cosv[2 * s, b, i]
            sn = sinv[1 + 2 * s, b, i]
            cm = cosv[1 + 2 * s, b, i] * chord
            sm = sinv[2 + 2 * s, b, i] * chord
            sf = g[0, b, i] * c + g[1, b, i] * sn
            c0 = sc[0].one / np.sqrt(sc[0].one + sf * sf)
            a = xy[0, b, i] + cm * c0
            a = a if a > box[0].xmin else box[0].xmin
            pred[0, b, i] = a if a < box[0].xmax else box[0].xmax
            a = xy[1, b, i] + sm * c0
            a = a if a > box[0].ymin else box[0].ymin
            pred[1, b, i] = a if a < box[0].ymax else box[0].ymax
            scr[0, b, i] = c0
            scr[1, b, i] = cm
            scr[2, b, i] = sm

@_jit
def _k_correct(s: int, xy: Any, gxp: Any, gyp: Any, sinv: Any, cosv: Any, sc: Any, box: Any,
               scr: Any, oob: Any) -> None:  # pragma: no cover
    """Sub-step ``s``, second half: Heun's slope factor, the end point into ``xy``
    (clipped), border flags."""
    nb, n = oob.shape
    for b in range(nb):
        for i in range(n):
            c = cosv[2 + 2 * s, b, i]
            sn = sinv[3 + 2 * s, b, i]
            sf = gxp[b, i] * c + gyp[b, i] * sn
            k = sc[0].half * (scr[0, b, i] + sc[0].one / np.sqrt(sc[0].one + sf * sf))
            xn = xy[0, b, i] + scr[1, b, i] * k
            yn = xy[1, b, i] + scr[2, b, i] * k
            a = xn if xn > box[0].xmin else box[0].xmin
            a = a if a < box[0].xmax else box[0].xmax
            c2 = yn if yn > box[0].ymin else box[0].ymin
            c2 = c2 if c2 < box[0].ymax else box[0].ymax
            if a != xn or c2 != yn:
                oob[b, i] = True
            xy[0, b, i] = a
            xy[1, b, i] = c2

@_jit
def _k_pose(nsub: int, ang: Any, sinv: Any, cosv: Any, xy: Any, gx: Any, gy: Any, vw: Any,
            dist: Any, toppled: Any, sc: Any, blk: Any, pos: Any, grad: Any,
            topl_out: Any) -> None:  # pragma: no cover
    """Wrapped heading and pose; ``blk`` rows: psi, theta, margin, distance, and the
    arcsin arguments of pitch and roll."""
    last = 1 + 2 * nsub
    nb, n = toppled.shape
    for b in range(nb):
        for i in range(n):
            m = np.fmod(ang[last, b, i] + sc[0].pi, sc[0].two_pi)
            if m != 0:
                if (sc[0].two_pi < 0) != (m < 0):
                    m = m + sc[0].two_pi
            else:
                m = sc[0].zero  # +0, as numpy's copysign(0, 2 pi)
            blk[0, b, i] = m - sc[0].pi
            c = cosv[last - 1, b, i]
            s = sinv[last, b, i]
            g0 = gx[b, i]
            g1 = gy[b, i]
            sf = g0 * c + g1 * s
            sr = g0 * s - g1 * c
            inv_f = sc[0].one / np.sqrt(sc[0].one + sf * sf)
            nz = sc[0].one / np.sqrt(sc[0].one + g0 * g0 + g1 * g1)
            fz = sf * inv_f
            lz = sr * inv_f * nz
            k = sc[0].cog_h / nz
            f = sc[0].cog_off - k * fz
            front = (sc[0].half_l - f) * sc[0].inv_front
            rear = (sc[0].half_l + f) * sc[0].inv_rear
            side = sc[0].one - abs(k * lz) * sc[0].inv_half_w
            mg = front if front < rear else rear
            mg = mg if mg < side else side
            mg = mg if mg > sc[0].minus_one else sc[0].minus_one
            mg = mg if mg < sc[0].plus_one else sc[0].plus_one
            blk[1, b, i] = abs(fz)
            blk[2, b, i] = mg
            blk[3, b, i] = dist[b, i] + abs(vw[0, b, i]) * sc[0].dt
            a = fz if fz > sc[0].minus_one else sc[0].minus_one
            blk[4, b, i] = a if a < sc[0].plus_one else sc[0].plus_one
            a = lz if lz > sc[0].minus_one else sc[0].minus_one
            blk[5, b, i] = a if a < sc[0].plus_one else sc[0].plus_one
            topl_out[b, i] = toppled[b, i] or mg < 0
            pos[b, i, 0] = xy[0, b, i]
            pos[b, i, 1] = xy[1, b, i]
            grad[b, i, 0] = g0
            grad[b, i, 1] = g1

@_jit
def _k_hills_arg(x: Any, y: Any, cx: Any, cy: Any, neg_inv: Any, arg: Any) -> None:  # pragma: no cover
    for k in range(cx.size):
        for i in range(x.size):
            dx = x[i] - cx[k]
            dy = y[i] - cy[k]
            arg[k, i] = (dx * dx + dy * dy) * neg_inv[k]

@_jit
def _k_hills_sum(x: Any, y: Any, cx: Any, cy: Any, amp: Any, k_mul: Any, base: Any, e: Any,
                 h: Any, hx: Any, hy: Any) -> None:  # pragma: no cover
    # Hill by hill over all points (contiguous, so the inner loops vectorise); each point
    # sums its hills in the same order and with the same roundings as one loop per point.
    n = x.size
    if cx.size == 0:
        for i in range(n):
            h[i] = base[1] + base[0]
            hx[i] = base[1]
            hy[i] = base[1]
        return
    for i in range(n):
        g = e[0, i] * amp[0]
        h[i] = g
        g = g * k_mul[0]
        hx[i] = g * (x[i] - cx[0])
        hy[i] = g * (y[i] - cy[0])
    for k in range(1, cx.size):
        for i in range(n):
            g = e[k, i] * amp[k]
            h[i] = h[i] + g
            g = g * k_mul[k]
            hx[i] = hx[i] + g * (x[i] - cx[k])
            hy[i] = hy[i] + g * (y[i] - cy[k])
    for i in range(n):
        h[i] = h[i] + base[0]


@_jit
def _k_obs_angles(psi: Any, ang: Any) -> None:  # pragma: no cover
    nb, n = psi.shape
    for b in range(nb):
        for i in range(n):
            ang[0, b, i] = psi[b, i]
            ang[1, b, i] = psi[b, 0] - psi[b, i]

@_jit
def _k_obs(sinv: Any, cosv: Any, pos: Any, goals: Any, v: Any, om: Any, grad: Any, pitch: Any,
           roll: Any, theta: Any, margin: Any, phase: Any, rx: Any, ry: Any, kk: int, k: int,
           oc: Any, ix: Any, out: Any, atan_in: Any, tanh_in: Any) -> None:  # pragma: no cover
    """Everything of the observation but its arctan and tanh, whose arguments go to
    ``atan_in`` (2, B, n) and ``tanh_in`` (3 + 2 kk, B, n). ``ix`` holds the start of
    each part, from the layout table (``_OBS_INDEX``)."""
    nb, n = v.shape
    for b in range(nb):
        ph = phase[b]
        for i in range(n):
            c = cosv[0, b, i]
            sn = sinv[0, b, i]
            dx = goals[b, i, 0] - pos[b, i, 0]
            dy = goals[b, i, 1] - pos[b, i, 1]
            fwd = dx * c + dy * sn
            left = dy * c - dx * sn
            dist = np.sqrt(fwd * fwd + left * left)
            out[b, i, ix[0]] = v[b, i] * oc[0].inv_vmax
            out[b, i, ix[1]] = om[b, i] * oc[0].inv_wmax
            if dist > oc[0].eps:
                out[b, i, ix[2]] = fwd / dist
                out[b, i, ix[2] + 1] = left / dist
            else:
                out[b, i, ix[2]] = oc[0].one
                out[b, i, ix[2] + 1] = oc[0].zero
            tanh_in[0, b, i] = dist * oc[0].inv_s
            out[b, i, ix[4]] = pitch[b, i]
            out[b, i, ix[5]] = roll[b, i]
            out[b, i, ix[6]] = theta[b, i]
            out[b, i, ix[7]] = margin[b, i]
            gx = grad[b, i, 0]
            gy = grad[b, i, 1]
            atan_in[0, b, i] = gx * c + gy * sn
            atan_in[1, b, i] = gx * sn - gy * c
            lx = pos[b, 0, 0] - pos[b, i, 0]
            ly = pos[b, 0, 1] - pos[b, i, 1]
            tanh_in[1, b, i] = (lx * c + ly * sn) * oc[0].inv_s
            tanh_in[2, b, i] = (lx * sn - ly * c) * oc[0].inv_s
            out[b, i, ix[10]] = cosv[1, b, i]
            out[b, i, ix[10] + 1] = sinv[1, b, i]
            for q in range(3):
                out[b, i, ix[11] + q] = oc[0].one if q == ph else oc[0].zero
            for j in range(kk):
                a = rx[b, i, j]
                e = ry[b, i, j]
                tanh_in[3 + 2 * j, b, i] = (a * c + e * sn) * oc[0].inv_s
                tanh_in[4 + 2 * j, b, i] = (a * sn - e * c) * oc[0].inv_s
                out[b, i, ix[12] + 2 + 3 * j] = oc[0].one
            for j in range(kk, k):
                out[b, i, ix[12] + 3 * j] = oc[0].zero
                out[b, i, ix[12] + 1 + 3 * j] = oc[0].zero
                out[b, i, ix[12] + 2 + 3 * j] = oc[0].zero

@_jit
def _k_obs_scatter(atan_v: Any, tanh_v: Any, kk: int, ix: Any, out: Any) -> None:  # pragma: no cover
    nb, n = atan_v.shape[1], atan_v.shape[2]
    for b in range(nb):
        for i in range(n):
            out[b, i, ix[3]] = tanh_v[0, b, i]
            out[b, i, ix[8]] = atan_v[0, b, i]
            out[b, i, ix[8] + 1] = atan_v[1, b, i]
            out[b, i, ix[9]] = tanh_v[1, b, i]
            out[b, i, ix[9] + 1] = tanh_v[2, b, i]
            for j in range(kk):
                out[b, i, ix[12] + 3 * j] = tanh_v[3 + 2 * j, b, i]
                out[b, i, ix[12] + 1 + 3 * j] = tanh_v[4 + 2 * j, b, i]


@_jit
def _k_terms(pot0: Any, pot1: Any, formation: Any, theta: Any, margin: Any,
             top_before: Any, topple_ends: bool, phase1: Any, phase0: Any, done: int,
             collision: Any, effort: Any, alive: Any, one: Any, block: Any) -> None:  # pragma: no cover
    """The reward-term block (terms in rewards.COMPILED_TERMS order, B, n), float32."""
    nb, n = theta.shape
    for b in range(nb):
        done_now = phase1[b] == done and phase0[b] != done
        for i in range(n):
            al = one[0] if alive[b, i] else one[1]
            toppled = margin[b, i] < 0
            if topple_ends and top_before[b, i]:
                toppled = False
            block[0, b, i] = formation[b, i] * al
            block[1, b, i] = (pot0[b, i] - pot1[b, i]) * al
            block[2, b, i] = theta[b, i] * al
            block[3, b, i] = (one[0] if collision[b, i] else one[1]) * al
            block[4, b, i] = (one[0] if toppled else one[1]) * al
            block[5, b, i] = effort[b, i] * al
            block[6, b, i] = (one[0] if done_now else one[1]) * al

@_jit
def _k_combine(block: Any, w: Any, out: Any) -> None:  # pragma: no cover
    """sum_k w_k block_k, in order (as rewards.combine)."""
    nb, n = out.shape
    for b in range(nb):
        for i in range(n):
            t = w[0] * block[0, b, i]
            for k in range(1, w.size):
                t = t + w[k] * block[k, b, i]
            out[b, i] = t

@_jit
def _k_done(phase: Any, done: int, toppled: Any, oob: Any, topple_ends: bool, boundary_ends: bool,
            steps: Any, max_cycles: int, term: Any, trunc: Any) -> None:  # pragma: no cover
    nb, n = term.shape
    for b in range(nb):
        over = steps[b] >= max_cycles
        for i in range(n):
            t = phase[b] == done
            if topple_ends and toppled[b, i]:
                t = True
            if boundary_ends and oob[b, i]:
                t = True
            term[b, i] = t
            trunc[b, i] = over and not t


class StepConsts(NamedTuple):
    """The names of the step kernels' constants of one (robot, sim, dtype); each is a
    scalar of the state's dtype, rounded as numpy rounds a Python float against an array
    of it. The kernels get them as a structured scalar (``_record``)."""

    v_lo: Any  # -v_max
    v_hi: Any  # v_max
    w_lo: Any  # -omega_max
    w_hi: Any  # omega_max
    half_track: Any  # track_width / 2
    inv_r2: Any  # 1 / r2 (wheel speed per unit of |v| + |omega| track / 2)
    one: Any
    wheel_max: Any  # wheel_speed_max
    tiny: Any  # 1e-12: below it the wheel speed counts as 0
    h: Any  # sub-step length dt / substeps (s)
    half: Any  # 0.5
    zero: Any
    pi: Any
    two_pi: Any
    cog_h: Any  # cog_height
    cog_off: Any  # cog_offset
    half_l: Any  # wheelbase / 2
    inv_front: Any  # 1 / (half_l - cog_off)
    inv_rear: Any  # 1 / (half_l + cog_off)
    inv_half_w: Any  # 1 / (track_width / 2)
    minus_one: Any
    plus_one: Any
    dt: Any  # the control step (s)


class Box(NamedTuple):
    """The terrain's bounds in the state's dtype."""

    xmin: Any
    xmax: Any
    ymin: Any
    ymax: Any


class ObsConsts(NamedTuple):
    """The observation kernels' constants in the state's dtype."""

    inv_vmax: Any
    inv_wmax: Any
    eps: Any  # 1e-6: nearer than this, the goal direction is (1, 0)
    inv_s: Any  # 1 / obs_scale
    one: Any
    zero: Any


def _record(values: Any, dt: np.dtype) -> Any:
    """``values`` (a NamedTuple) as a one-element numpy structured array with the same
    field names, each of dtype ``dt``: what the kernels receive (they read
    ``sc[0].name``). A
    structured dtype, not the NamedTuple itself, so that numba's on-disk cache index
    holds only built-in types (a cached signature naming a class of this module breaks
    any other version of the module that meets the cache)."""
    rec = np.dtype([(name, dt) for name in type(values)._fields])
    return np.array([tuple(values)], dtype=rec)  # one element: an array unboxes faster than a scalar


_CONST_CACHE: dict[int, tuple[Any, ...]] = {}


def _consts(robot: Any, sim: Any, bounds: Any, dt: np.dtype) -> tuple[Any, Any]:
    """Constants of one (robot, sim, bounds, dtype), cached by identity (the configs are
    frozen)."""
    key = hash((id(robot), id(sim), id(bounds), dt.char))
    got = _CONST_CACHE.get(key)
    if got is None or got[0] is not robot or got[1] is not sim or got[2] is not bounds or got[3] != dt:
        t = dt.type
        half_l = 0.5 * robot.wheelbase
        half_w = 0.5 * robot.track_width
        sc = StepConsts(
            v_lo=t(-robot.v_max), v_hi=t(robot.v_max), w_lo=t(-robot.omega_max), w_hi=t(robot.omega_max),
            half_track=t(0.5 * robot.track_width), inv_r2=t(1.0 / robot.r2), one=t(1.0),
            wheel_max=t(robot.wheel_speed_max), tiny=t(1e-12), h=t(sim.dt / sim.substeps), half=t(0.5),
            zero=t(0.0), pi=t(np.pi), two_pi=t(2 * np.pi), cog_h=t(robot.cog_height), cog_off=t(robot.cog_offset),
            half_l=t(half_l), inv_front=t(1.0 / (half_l - robot.cog_offset)),
            inv_rear=t(1.0 / (half_l + robot.cog_offset)), inv_half_w=t(1.0 / half_w), minus_one=t(-1.0),
            plus_one=t(1.0), dt=t(sim.dt))
        box = Box(t(bounds.xmin), t(bounds.xmax), t(bounds.ymin), t(bounds.ymax))
        sc, box = _record(sc, dt), _record(box, dt)
        if len(_CONST_CACHE) > 64:
            _CONST_CACHE.clear()
        got = _CONST_CACHE[key] = (robot, sim, bounds, dt, sc, box)
    return got[4], got[5]


def step_arrays(pos: np.ndarray, psi0: np.ndarray, grad: np.ndarray, distance: np.ndarray,
                toppled0: np.ndarray, v: Any, omega: Any, terrain: Any, robot: Any, sim: Any,
                active: Any) -> tuple[np.ndarray, ...]:
    """The robot step on (B, n) arrays: returns ``(pos, psi, z, grad, v, omega, distance,
    toppled, out_of_bounds, pitch, roll, theta, margin)`` of the new state, each a fresh
    array. :func:`undulating_marl.core.robot.step_with_pose` wraps it in its dataclasses."""
    dt = psi0.dtype
    shape = psi0.shape
    v = np.asarray(v, dtype=dt)
    omega = np.asarray(omega, dtype=dt)
    if v.shape != shape:
        v = np.broadcast_to(v, shape)
    if omega.shape != shape:
        omega = np.broadcast_to(omega, shape)
    if active is None:
        stop = toppled0 if sim.freeze_toppled else np.zeros(shape, dtype=bool)
    else:
        moving = np.asarray(active, dtype=bool)
        if moving.shape != shape:
            moving = np.broadcast_to(moving, shape)
        stop = (~moving | toppled0) if sim.freeze_toppled else ~moving
    sc, box = _consts(robot, sim, terrain.bounds, dt)
    nsub = sim.substeps
    nb, n = shape
    ang = np.empty((2 + 2 * nsub, nb, n), dtype=dt)
    vw = np.empty((2, nb, n), dtype=dt)
    if not _k_commands(v, omega, psi0, stop, sc, nsub, ang, vw):
        raise ValueError("commands v and omega must be finite (got NaN or inf)")
    sinv = np.sin(ang)
    cosv = np.cos(ang[1:])
    xy = np.empty((2, nb, n), dtype=dt)
    xy[0] = pos[..., 0]
    xy[1] = pos[..., 1]
    g = np.empty((2, nb, n), dtype=dt)
    g[0] = grad[..., 0]
    g[1] = grad[..., 1]
    pred = np.empty((2, nb, n), dtype=dt)
    scr = np.empty((3, nb, n), dtype=dt)
    oob = np.zeros(shape, dtype=bool)
    for s in range(nsub):
        _k_predict(s, xy, g, vw, ang, sinv, cosv, sc, box, pred, scr)
        _, gxp, gyp = _lookup(terrain, pred[0], pred[1], dt, shape)
        _k_correct(s, xy, gxp, gyp, sinv, cosv, sc, box, scr, oob)
        z, gx, gy = _lookup(terrain, xy[0], xy[1], dt, shape)
        if s + 1 < nsub:
            g[0] = gx
            g[1] = gy
    blk = np.empty((6, nb, n), dtype=dt)
    new_pos = np.empty((nb, n, 2), dtype=dt)
    new_grad = np.empty((nb, n, 2), dtype=dt)
    toppled = np.empty(shape, dtype=bool)
    _k_pose(nsub, ang, sinv, cosv, xy, gx, gy, vw, distance, toppled0, sc, blk, new_pos,
            new_grad, toppled)
    asin = blk[4:]
    np.arcsin(asin, out=asin)
    np.negative(blk[5], out=blk[5])
    return (new_pos, blk[0], z, new_grad, vw[0], vw[1], blk[3], toppled, oob, blk[4], blk[5], blk[1],
            blk[2])


def _lookup(terrain: Any, x: np.ndarray, y: np.ndarray, dt: np.dtype, shape: tuple[int, ...]
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A terrain's (z, gx, gy) at (x, y), in the state's dtype and shape: the one place
    where the step leaves the kernels, so that a Python terrain plugs in. A terrain that
    answers in another dtype is rounded to the state's."""
    out = terrain.evaluate(x, y)
    res = []
    for name, a in zip(("height", "grad_x", "grad_y"), out, strict=True):
        a = np.asarray(a)
        if a.shape != shape:
            try:
                a = np.broadcast_to(a, shape)
            except ValueError:
                raise ValueError(f"{type(terrain).__name__}.evaluate returned {name} of shape {a.shape} "
                                 f"for points of shape {shape}") from None
        if a.dtype != dt:
            a = a.astype(dt)
        res.append(a)
    return res[0], res[1], res[2]


_HILLS_CHUNK = 8192


def hills_evaluate(x: np.ndarray, y: np.ndarray, cx: np.ndarray, cy: np.ndarray, amp: np.ndarray,
                   neg_inv: np.ndarray, k_mul: np.ndarray, base: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hills' evaluate on flat contiguous x, y (one dtype);
    ``base`` is (base, 0) in that dtype."""
    n = x.size
    h = np.empty(n, dtype=x.dtype)
    hx = np.empty(n, dtype=x.dtype)
    hy = np.empty(n, dtype=x.dtype)
    arg = np.empty((cx.size, min(n, _HILLS_CHUNK)), dtype=x.dtype)
    if n <= _HILLS_CHUNK:
        _k_hills_arg(x, y, cx, cy, neg_inv, arg)
        np.exp(arg, out=arg)
        _k_hills_sum(x, y, cx, cy, amp, k_mul, base, arg, h, hx, hy)
        return h, hx, hy
    for lo in range(0, n, _HILLS_CHUNK):
        hi = min(n, lo + _HILLS_CHUNK)
        a = arg if hi - lo == arg.shape[1] else arg[:, : hi - lo].copy()
        _k_hills_arg(x[lo:hi], y[lo:hi], cx, cy, neg_inv, a)
        np.exp(a, out=a)
        _k_hills_sum(x[lo:hi], y[lo:hi], cx, cy, amp, k_mul, base, a, h[lo:hi], hx[lo:hi], hy[lo:hi])
    return h, hx, hy


#: Start of each part of the observation, from the layout table, in the order the
#: observation kernels index it (the neighbour block starts at ``FIXED``).
_OBS_PARTS = ("speed", "yaw_rate", "goal_direction", "goal_distance", "pitch", "roll", "theta", "margin",
              "slope", "leader_position", "leader_heading", "phase")
_OBS_INDEX = np.array([obs_layout.index(f) for f in _OBS_PARTS] + [obs_layout.FIXED], dtype=np.int64)

_OBS_CONSTS: dict[tuple[float, float, float, str], Any] = {}


def observations(state: Any, cfg: Any) -> np.ndarray:
    """The observations of a ``step.WorldState`` under EnvConfig ``cfg``, every part of
    the layout table (:mod:`undulating_marl.core.observations`) but the height patch, in
    two kernels around numpy's arctan and tanh. The patch's entries are left unset."""
    r, rc, p = state.robots, cfg.robot, state.pose
    psi = r.psi
    dt = psi.dtype
    nb, n = psi.shape
    key = (rc.v_max, rc.omega_max, cfg.obs_scale, dt.char)
    oc = _OBS_CONSTS.get(key)
    if oc is None:  # python floats against the state's arrays: rounded as numpy does
        if len(_OBS_CONSTS) > 64:
            _OBS_CONSTS.clear()
        t = dt.type
        oc = _OBS_CONSTS[key] = _record(ObsConsts(t(1.0 / rc.v_max), t(1.0 / rc.omega_max), t(1e-6),
                                                  t(1.0 / cfg.obs_scale), t(1.0), t(0.0)), dt)
    out = np.empty((nb, n, cfg.obs_size), dtype=np.float32)
    ang = np.empty((2, nb, n), dtype=dt)
    _k_obs_angles(psi, ang)
    sinv = np.sin(ang)
    cosv = np.cos(ang)
    k = cfg.n_neighbours
    kk = min(k, n - 1)
    if kk:
        _, rx, ry, _ = state.near
    else:
        rx = ry = np.zeros((nb, n, 1), dtype=dt)
    atan_in = np.empty((2, nb, n), dtype=dt)
    tanh_in = np.empty((3 + 2 * kk, nb, n), dtype=dt)
    _k_obs(sinv, cosv, r.pos, state.goals, r.v, r.omega, r.grad, p.pitch, p.roll, p.theta, p.margin,
           state.task.phase, rx, ry, kk, k, oc, _OBS_INDEX, out, atan_in, tanh_in)
    np.arctan(atan_in, out=atan_in)
    np.tanh(tanh_in, out=tanh_in)
    _k_obs_scatter(atan_in, tanh_in, kk, _OBS_INDEX, out)
    return out


_ONE = np.array([1.0, 0.0], dtype=np.float32)


def reward_terms(pot0: np.ndarray, pot1: np.ndarray, formation: np.ndarray, pose: Any,
                 top_before: np.ndarray, topple_ends: bool, phase1: np.ndarray, phase0: np.ndarray,
                 done: int, collision: np.ndarray, effort: np.ndarray, alive: np.ndarray,
                 out: np.ndarray | None = None) -> np.ndarray:
    """The terms ``rewards.COMPILED_TERMS`` of one step, into ``out`` (7, B, n) float32
    if given: ``formation`` is the given (``rewards.formation_term``), ``progress`` is
    ``pot0 - pot1``."""
    block = np.empty((7,) + alive.shape, dtype=np.float32) if out is None else out
    _k_terms(pot0, pot1, formation, pose.theta, pose.margin, top_before, topple_ends, phase1, phase0,
             done, collision, effort if effort.shape == alive.shape else np.broadcast_to(effort, alive.shape),
             alive, _ONE, block)
    return block


def combine(block: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted sum of the term block (weights float32, in the block's order)."""
    out = np.empty(block.shape[1:], dtype=np.float32)
    _k_combine(block, weights, out)
    return out


def done_flags(phase: np.ndarray, done: int, toppled: np.ndarray, oob: np.ndarray, topple_ends: bool,
               boundary_ends: bool, steps: np.ndarray, max_cycles: int) -> tuple[np.ndarray, np.ndarray]:
    term = np.empty(toppled.shape, dtype=bool)
    trunc = np.empty(toppled.shape, dtype=bool)
    _k_done(phase, done, toppled, oob, topple_ends, boundary_ends, steps, max_cycles, term, trunc)
    return term, trunc
