"""Compiled robot step, pose, Gaussian-hills terrain, observations, reward terms and done flags.

:func:`undulating_marl.core.robot.step_with_pose` and
:meth:`undulating_marl.core.terrain.GaussianHillsTerrain.evaluate` run here; on one
environment of 10 robots a numpy call costs more than the arithmetic it does, so this
is what the single environment's speed rests on. The step is split only at the
terrain lookups (:func:`_lookup`), so that any Python :class:`Terrain` plugs in.

This is the only runtime route (see :mod:`undulating_marl.core._kernels` for why). It
gives the numbers of the readable numpy reference in ``tests/reference/numpy_routes.py``
bit for bit (``tests/core/test_step_kernels.py`` checks it on random states, every
terrain kind, both dtypes, several sub-steps, and whole rollouts):

* The kernels do only what IEEE 754 rounds exactly one way: ``+ - * /``, ``sqrt``,
  comparisons, ``abs``, min/max and ``fmod``, in the reference's order, one rounding
  per operation in the state's dtype (numba compiles without fast-math: no
  reassociation, no fused multiply-add). Every constant is handed in as an array of the
  state's dtype, rounded exactly as numpy rounds a Python float against a float32 array.
* Every transcendental function (sin, cos, exp, arcsin) is numpy's own ufunc, called
  between kernels on a buffer that holds all its arguments of that stage. numba's
  ``math.sin`` and friends would call the C library, whose float32 results differ from
  numpy's SIMD ones in the last bit for a good fraction of inputs.

A terrain whose ``evaluate`` answers in another dtype than it was asked in is rounded
to the state's dtype at the lookup.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from undulating_marl.core import _kernels
from undulating_marl.core import observations as obs_layout

__all__ = ["step_arrays", "hills_evaluate", "observations", "reward_terms", "combine", "done_flags"]

_jit = _kernels._jit

@_jit
def _k_commands(v: Any, om: Any, psi: Any, stop: Any, kc: Any, nsub: int, ang: Any,
                vw: Any) -> bool:  # pragma: no cover
    """Limits, freezing, and every angle of the step (rows of ``ang``: half turn,
    psi_0, then mid_s and psi_{s+1} for each sub-step); the limited (v, omega) go
    to ``vw``. False on a non-finite command (nothing written then)."""
    # kc: -vmax, vmax, -wmax, wmax, track/2, 1/r2, 1, wheel_max, 1e-12, h, 0.5, 0
    nb, n = psi.shape
    for b in range(nb):
        for i in range(n):
            if not (np.isfinite(v[b, i]) and np.isfinite(om[b, i])):
                return False
    for b in range(nb):
        for i in range(n):
            a = v[b, i]
            a = a if a > kc[0] else kc[0]
            a = a if a < kc[1] else kc[1]
            w = om[b, i]
            w = w if w > kc[2] else kc[2]
            w = w if w < kc[3] else kc[3]
            wheel = (abs(a) + abs(w) * kc[4]) * kc[5]
            q = kc[7] / (wheel if wheel > kc[8] else kc[8])
            scale = q if q < kc[6] else kc[6]
            a = a * scale
            w = w * scale
            if stop[b, i]:
                a = a * kc[11]
                w = w * kc[11]
            vw[0, b, i] = a
            vw[1, b, i] = w
            dpsi = w * kc[9]
            half = kc[10] * dpsi
            ang[0, b, i] = half
            p = psi[b, i]
            ang[1, b, i] = p
            for s in range(nsub):
                ang[2 + 2 * s, b, i] = p + half
                p = p + dpsi
                ang[3 + 2 * s, b, i] = p
    return True

@_jit
def _k_predict(s: int, xy: Any, g: Any, vw: Any, ang: Any, sinv: Any, cosv: Any, kc: Any,
               bnd: Any, pred: Any, scr: Any) -> None:  # pragma: no cover
    """Sub-step ``s``, first half: the predicted end point pred = (xp, yp), clipped.
    ``xy`` and ``g`` are (2, B, n): position and gradient at the sub-step's start."""
    nb, n = vw.shape[1], vw.shape[2]
    for b in range(nb):
        for i in range(n):
            half = ang[0, b, i]
            z = kc[6] if half == 0 else kc[11]
            chord = (vw[0, b, i] * kc[9]) * (sinv[0, b, i] / (half + z) + z)
            c = cosv[2 * s, b, i]
            sn = sinv[1 + 2 * s, b, i]
            cm = cosv[1 + 2 * s, b, i] * chord
            sm = sinv[2 + 2 * s, b, i] * chord
            sf = g[0, b, i] * c + g[1, b, i] * sn
            c0 = kc[6] / np.sqrt(kc[6] + sf * sf)
            a = xy[0, b, i] + cm * c0
            a = a if a > bnd[0] else bnd[0]
            pred[0, b, i] = a if a < bnd[1] else bnd[1]
            a = xy[1, b, i] + sm * c0
            a = a if a > bnd[2] else bnd[2]
            pred[1, b, i] = a if a < bnd[3] else bnd[3]
            scr[0, b, i] = c0
            scr[1, b, i] = cm
            scr[2, b, i] = sm

@_jit
def _k_correct(s: int, xy: Any, gxp: Any, gyp: Any, sinv: Any, cosv: Any, kc: Any, bnd: Any,
               scr: Any, oob: Any) -> None:  # pragma: no cover
    """Sub-step ``s``, second half: Heun's slope factor, the end point into ``xy``
    (clipped), border flags."""
    nb, n = oob.shape
    for b in range(nb):
        for i in range(n):
            c = cosv[2 + 2 * s, b, i]
            sn = sinv[3 + 2 * s, b, i]
            sf = gxp[b, i] * c + gyp[b, i] * sn
            k = kc[10] * (scr[0, b, i] + kc[6] / np.sqrt(kc[6] + sf * sf))
            xn = xy[0, b, i] + scr[1, b, i] * k
            yn = xy[1, b, i] + scr[2, b, i] * k
            a = xn if xn > bnd[0] else bnd[0]
            a = a if a < bnd[1] else bnd[1]
            c2 = yn if yn > bnd[2] else bnd[2]
            c2 = c2 if c2 < bnd[3] else bnd[3]
            if a != xn or c2 != yn:
                oob[b, i] = True
            xy[0, b, i] = a
            xy[1, b, i] = c2

@_jit
def _k_pose(nsub: int, ang: Any, sinv: Any, cosv: Any, xy: Any, gx: Any, gy: Any, vw: Any,
            dist: Any, toppled: Any, kc: Any, pc: Any, blk: Any, pos: Any, grad: Any,
            topl_out: Any) -> None:  # pragma: no cover
    """Wrapped heading and pose; ``blk`` rows: psi, theta, margin, distance, and the
    arcsin arguments of pitch and roll."""
    # pc: pi, 2 pi, cog_h, cog_off, half_l, 1/(half_l - cog_off), 1/(half_l + cog_off),
    #     1/half_w, -1, 1, sim dt
    last = 1 + 2 * nsub
    nb, n = toppled.shape
    for b in range(nb):
        for i in range(n):
            m = np.fmod(ang[last, b, i] + pc[0], pc[1])
            if m != 0:
                if (pc[1] < 0) != (m < 0):
                    m = m + pc[1]
            else:
                m = kc[11]  # +0, as numpy's copysign(0, 2 pi)
            blk[0, b, i] = m - pc[0]
            c = cosv[last - 1, b, i]
            s = sinv[last, b, i]
            g0 = gx[b, i]
            g1 = gy[b, i]
            sf = g0 * c + g1 * s
            sr = g0 * s - g1 * c
            inv_f = kc[6] / np.sqrt(kc[6] + sf * sf)
            nz = kc[6] / np.sqrt(kc[6] + g0 * g0 + g1 * g1)
            fz = sf * inv_f
            lz = sr * inv_f * nz
            k = pc[2] / nz
            f = pc[3] - k * fz
            front = (pc[4] - f) * pc[5]
            rear = (pc[4] + f) * pc[6]
            side = kc[6] - abs(k * lz) * pc[7]
            mg = front if front < rear else rear
            mg = mg if mg < side else side
            mg = mg if mg > pc[8] else pc[8]
            mg = mg if mg < pc[9] else pc[9]
            blk[1, b, i] = abs(fz)
            blk[2, b, i] = mg
            blk[3, b, i] = dist[b, i] + abs(vw[0, b, i]) * pc[10]
            a = fz if fz > pc[8] else pc[8]
            blk[4, b, i] = a if a < pc[9] else pc[9]
            a = lz if lz > pc[8] else pc[8]
            blk[5, b, i] = a if a < pc[9] else pc[9]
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
    for i in range(x.size):
        sh = base[1]  # 0 in the dtype (no hills)
        sx = sh
        sy = sh
        for k in range(cx.size):
            dx = x[i] - cx[k]
            dy = y[i] - cy[k]
            g = e[k, i] * amp[k]
            if k == 0:
                sh = g
            else:
                sh = sh + g
            g = g * k_mul[k]
            if k == 0:
                sx = g * dx
                sy = g * dy
            else:
                sx = sx + g * dx
                sy = sy + g * dy
        h[i] = sh + base[0]
        hx[i] = sx
        hy[i] = sy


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
    # oc: 1/v_max, 1/omega_max, 1e-6, 1/obs_scale, 1, 0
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
            out[b, i, ix[0]] = v[b, i] * oc[0]
            out[b, i, ix[1]] = om[b, i] * oc[1]
            if dist > oc[2]:
                out[b, i, ix[2]] = fwd / dist
                out[b, i, ix[2] + 1] = left / dist
            else:
                out[b, i, ix[2]] = oc[4]
                out[b, i, ix[2] + 1] = oc[5]
            tanh_in[0, b, i] = dist * oc[3]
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
            tanh_in[1, b, i] = (lx * c + ly * sn) * oc[3]
            tanh_in[2, b, i] = (lx * sn - ly * c) * oc[3]
            out[b, i, ix[10]] = cosv[1, b, i]
            out[b, i, ix[10] + 1] = sinv[1, b, i]
            for q in range(3):
                out[b, i, ix[11] + q] = oc[4] if q == ph else oc[5]
            for j in range(kk):
                a = rx[b, i, j]
                e = ry[b, i, j]
                tanh_in[3 + 2 * j, b, i] = (a * c + e * sn) * oc[3]
                tanh_in[4 + 2 * j, b, i] = (a * sn - e * c) * oc[3]
                out[b, i, ix[12] + 2 + 3 * j] = oc[4]
            for j in range(kk, k):
                out[b, i, ix[12] + 3 * j] = oc[5]
                out[b, i, ix[12] + 1 + 3 * j] = oc[5]
                out[b, i, ix[12] + 2 + 3 * j] = oc[5]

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


_CONST_CACHE: dict[int, tuple[Any, ...]] = {}


def _consts(robot: Any, sim: Any, bounds: Any, dt: np.dtype) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constants of one (robot, sim, bounds, dtype), cached by identity (the configs are
    frozen)."""
    key = hash((id(robot), id(sim), id(bounds), dt.char))
    got = _CONST_CACHE.get(key)
    if got is None or got[0] is not robot or got[1] is not sim or got[2] is not bounds or got[3] != dt:
        t = dt.type
        h = t(sim.dt / sim.substeps)
        kc = np.array([t(-robot.v_max), t(robot.v_max), t(-robot.omega_max), t(robot.omega_max),
                       t(0.5 * robot.track_width), t(1.0 / robot.r2), t(1.0), t(robot.wheel_speed_max),
                       t(1e-12), h, t(0.5), t(0.0)], dtype=dt)
        half_l = 0.5 * robot.wheelbase
        half_w = 0.5 * robot.track_width
        pc = np.array([t(np.pi), t(2 * np.pi), t(robot.cog_height), t(robot.cog_offset), t(half_l),
                       t(1.0 / (half_l - robot.cog_offset)), t(1.0 / (half_l + robot.cog_offset)),
                       t(1.0 / half_w), t(-1.0), t(1.0), t(sim.dt)], dtype=dt)
        bnd = np.array([bounds.xmin, bounds.xmax, bounds.ymin, bounds.ymax], dtype=dt)
        if len(_CONST_CACHE) > 64:
            _CONST_CACHE.clear()
        got = _CONST_CACHE[key] = (robot, sim, bounds, dt, kc, pc, bnd)
    return got[4], got[5], got[6]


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
    kc, pc, bnd = _consts(robot, sim, terrain.bounds, dt)
    nsub = sim.substeps
    nb, n = shape
    ang = np.empty((2 + 2 * nsub, nb, n), dtype=dt)
    vw = np.empty((2, nb, n), dtype=dt)
    if not _k_commands(v, omega, psi0, stop, kc, nsub, ang, vw):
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
        _k_predict(s, xy, g, vw, ang, sinv, cosv, kc, bnd, pred, scr)
        _, gxp, gyp = _lookup(terrain, pred[0], pred[1], dt, shape)
        _k_correct(s, xy, gxp, gyp, sinv, cosv, kc, bnd, scr, oob)
        z, gx, gy = _lookup(terrain, xy[0], xy[1], dt, shape)
        if s + 1 < nsub:
            g[0] = gx
            g[1] = gy
    blk = np.empty((6, nb, n), dtype=dt)
    new_pos = np.empty((nb, n, 2), dtype=dt)
    new_grad = np.empty((nb, n, 2), dtype=dt)
    toppled = np.empty(shape, dtype=bool)
    _k_pose(nsub, ang, sinv, cosv, xy, gx, gy, vw, distance, toppled0, kc, pc, blk, new_pos,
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

_OBS_CONSTS: dict[tuple[float, float, float, str], np.ndarray] = {}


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
        oc = _OBS_CONSTS[key] = np.array([1.0 / rc.v_max, 1.0 / rc.omega_max, 1e-6, 1.0 / cfg.obs_scale,
                                          1.0, 0.0], dtype=dt)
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
