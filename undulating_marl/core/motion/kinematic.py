"""The kinematic robot (the default motion model): exact arcs on the ground, compiled.

Under commands (v, omega), limited by ``_formulas.limit_command``, the robot drives
``sim.substeps`` exact arcs per step at speed v along the surface, turning about its
centre; each sub-step's horizontal chord is corrected for the slope along the heading
by a Heun step (``_formulas.heun_predict`` / ``heun_correct``), and the pose (pitch,
roll, theta, the stability margin) comes from ``_formulas.pose_of`` on the gradient under
the robot. It never slips: ``slip`` passes through.

:func:`step` is one fused kernel when the terrain has a compiled form (flat, plane,
hills, heightmap, procedural, a bank of fields): commands, every sub-step's arcs and
terrain queries, and the pose, in one pass over memory, parallel over environments from
``_kernels.PARALLEL_MIN_BATCH`` on. A terrain without one (a Python
:class:`~undulating_marl.core.terrain.Terrain`, sinusoid, terraces) gets the staged
route: the same formulas, with the step leaving the kernels at each terrain query to
call the terrain's ``evaluate``. The readable numpy statement of the same step is
``tests/reference/numpy_routes.py``; the two agree within the tolerance that
``tests/core/test_step_kernels.py`` states.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from undulating_marl.core import _formulas as F
from undulating_marl.core import _terrain_kernels as TK
from undulating_marl.core._fastmath import fsincos
from undulating_marl.core._kernels import CHUNK, _jit, _numba, _pick, _twin
from undulating_marl.core.motion.base import MotionResult, commands, motion_model

__all__ = ["step"]


@_jit
def _begin(v: float, w: float, stop: bool, mc: Any) -> tuple[float, float, float, float]:  # pragma: no cover
    """Limited (v, omega) of one robot, its heading change per sub-step and the chord of
    each sub-step's arc."""
    a, b = F.limit_command(v, w, mc)
    if stop:
        a = mc[F.ZERO]
        b = mc[F.ZERO]
    dpsi = b * mc[F.H]
    return a, b, dpsi, F.arc_chord(a * mc[F.H], mc[F.HALF] * dpsi)


@_jit
def _finish(q: int, x: Any, y: Any, psi: Any, z: Any, gx: Any, gy: Any, a: Any, w: Any, off: bool, theta: Any,
            margin: Any, pitch: Any, roll: Any, dist: Any, top0: Any, mc: Any, out_pos: Any, out_f: Any,
            out_grad: Any, out_top: Any, out_oob: Any) -> None:  # pragma: no cover
    """Write robot ``q``'s new state and pose (flat arrays; ``psi`` wrapped). ``out_f``
    rows: psi, z, v, omega, distance, pitch, roll, theta, margin."""
    out_pos[q, 0] = x
    out_pos[q, 1] = y
    out_grad[q, 0] = gx
    out_grad[q, 1] = gy
    out_f[0, q] = psi
    out_f[1, q] = z
    out_f[2, q] = a
    out_f[3, q] = w
    out_f[4, q] = dist[q] + abs(a) * mc[F.DT]
    out_f[5, q] = pitch
    out_f[6, q] = roll
    out_f[7, q] = theta
    out_f[8, q] = margin
    out_top[q] = top0[q] or margin < 0
    out_oob[q] = off


# Rows of the fused step's scratch: one 2-D array indexed [row, robot], so that LLVM sees one
# base pointer for every quantity and vectorises the loops over a chunk's robots.
_X, _Y, _GX, _GY, _P, _A, _W, _DPSI, _CHORD, _CM, _SM, _C0, _XP, _YP, _Z, _OFF = range(16)
_THETA, _MARGIN, _PITCH, _ROLL, _PSI = range(16, 21)
_ROWS = 21


def _fused(pos: Any, psi0: Any, grad: Any, dist: Any, top0: Any, v: Any, om: Any, stop: Any, mc: Any,
           nsub: int, n: int, code: int, hp: Any, base: Any, flat: Any, gi: Any, gf: Any, start: Any,
           out_pos: Any, out_f: Any, out_grad: Any, out_top: Any, out_oob: Any) -> None:  # pragma: no cover
    """The whole robot step and pose on a compiled terrain, over flat (B n) arrays, chunk by
    chunk of robots: each stage a loop over the chunk's robots."""
    total = psi0.size
    for c in _numba.prange((total + CHUNK - 1) // CHUNK):
        lo = c * CHUNK
        m = min(total, lo + CHUNK) - lo
        sc = np.empty((_ROWS, CHUNK), dtype=mc.dtype)
        at = np.empty(CHUNK, dtype=np.int64)
        wt = np.empty((16, CHUNK), dtype=mc.dtype)  # the terrain queries' scratch
        cell = np.empty(CHUNK, dtype=np.int64)
        # _begin's formulas written out as two loops: a call per robot here kept the loop
        # from vectorising (the fused kernel ran 15-25% slower at B = 1024 with it)
        for j in range(m):
            q = lo + j
            a, w = F.limit_command(v[q], om[q], mc)
            if stop[q]:
                a = mc[F.ZERO]
                w = mc[F.ZERO]
            sc[_A, j] = a
            sc[_W, j] = w
            sc[_DPSI, j] = w * mc[F.H]
        for j in range(m):
            sc[_CHORD, j] = F.arc_chord(sc[_A, j] * mc[F.H], mc[F.HALF] * sc[_DPSI, j])
        for j in range(m):
            q = lo + j
            sc[_X, j] = pos[q, 0]
            sc[_Y, j] = pos[q, 1]
            sc[_GX, j] = grad[q, 0]
            sc[_GY, j] = grad[q, 1]
            sc[_P, j] = psi0[q]
            sc[_OFF, j] = mc[F.ZERO]
        for j in range(m):
            at[j] = start[(lo + j) // n]
        for _s in range(nsub):
            for j in range(m):
                sn, cs = fsincos(sc[_P, j] + mc[F.HALF] * sc[_DPSI, j])
                sc[_CM, j] = cs * sc[_CHORD, j]
                sc[_SM, j] = sn * sc[_CHORD, j]
            for j in range(m):
                sc[_XP, j], sc[_YP, j], sc[_C0, j] = F.heun_predict(sc[_X, j], sc[_Y, j], sc[_GX, j], sc[_GY, j],
                                                                    sc[_P, j], sc[_CM, j], sc[_SM, j], mc)
            TK.terrain_points(code, hp, base, flat, gi, gf, at, sc[_XP], sc[_YP], m, sc[_Z], sc[_GX], sc[_GY], wt, cell)
            for j in range(m):
                p1 = sc[_P, j] + sc[_DPSI, j]
                sc[_P, j] = p1
                x1, y1, clipped = F.heun_correct(sc[_X, j], sc[_Y, j], sc[_GX, j], sc[_GY, j], p1, sc[_CM, j],
                                                 sc[_SM, j], sc[_C0, j], mc)
                sc[_X, j] = x1
                sc[_Y, j] = y1
                if clipped:
                    sc[_OFF, j] = mc[F.ONE]
            TK.terrain_points(code, hp, base, flat, gi, gf, at, sc[_X], sc[_Y], m, sc[_Z], sc[_GX], sc[_GY], wt, cell)
        for j in range(m):
            sc[_THETA, j], sc[_MARGIN, j], sc[_PITCH, j], sc[_ROLL, j] = F.pose_of(sc[_GX, j], sc[_GY, j], sc[_P, j],
                                                                                 mc)
            sc[_PSI, j] = F.wrap_angle(sc[_P, j], mc)
        for j in range(m):
            q = lo + j
            _finish(q, sc[_X, j], sc[_Y, j], sc[_PSI, j], sc[_Z, j], sc[_GX, j], sc[_GY, j], sc[_A, j], sc[_W, j],
                    sc[_OFF, j] > 0, sc[_THETA, j], sc[_MARGIN, j], sc[_PITCH, j], sc[_ROLL, j], dist, top0, mc,
                    out_pos, out_f, out_grad, out_top, out_oob)


_FUSED = _twin(_fused)


# The staged route: the same formulas over flat (B n) arrays, state between stages in
# ``st`` rows x, y, gx, gy, psi, a, w, dpsi, chord, cm, sm, c0; ``off`` the border flags.
def _stage_begin(pos: Any, psi0: Any, grad: Any, v: Any, om: Any, stop: Any, mc: Any, st: Any,
                 off: Any) -> None:  # pragma: no cover
    for q in _numba.prange(psi0.size):
        st[5, q], st[6, q], st[7, q], st[8, q] = _begin(v[q], om[q], stop[q], mc)
        st[0, q] = pos[q, 0]
        st[1, q] = pos[q, 1]
        st[2, q] = grad[q, 0]
        st[3, q] = grad[q, 1]
        st[4, q] = psi0[q]
        off[q] = False


def _stage_predict(st: Any, mc: Any, pred: Any) -> None:  # pragma: no cover
    for q in _numba.prange(st.shape[1]):
        sn, cs = fsincos(st[4, q] + mc[F.HALF] * st[7, q])
        st[9, q] = cs * st[8, q]
        st[10, q] = sn * st[8, q]
        pred[0, q], pred[1, q], st[11, q] = F.heun_predict(st[0, q], st[1, q], st[2, q], st[3, q], st[4, q],
                                                           st[9, q], st[10, q], mc)


def _stage_correct(st: Any, gxp: Any, gyp: Any, mc: Any, pts: Any, off: Any) -> None:  # pragma: no cover
    for q in _numba.prange(st.shape[1]):
        p = st[4, q] + st[7, q]
        x, y, clipped = F.heun_correct(st[0, q], st[1, q], gxp[q], gyp[q], p, st[9, q], st[10, q], st[11, q], mc)
        st[0, q] = x
        st[1, q] = y
        st[4, q] = p
        pts[0, q] = x
        pts[1, q] = y
        off[q] = off[q] or clipped


def _stage_finish(st: Any, z: Any, gx: Any, gy: Any, off: Any, dist: Any, top0: Any, mc: Any, out_pos: Any,
                  out_f: Any, out_grad: Any, out_top: Any, out_oob: Any) -> None:  # pragma: no cover
    for q in _numba.prange(st.shape[1]):
        theta, margin, pitch, roll = F.pose_of(gx[q], gy[q], st[4, q], mc)
        _finish(q, st[0, q], st[1, q], F.wrap_angle(st[4, q], mc), z[q], gx[q], gy[q], st[5, q], st[6, q], off[q],
                theta, margin, pitch, roll, dist, top0, mc, out_pos, out_f, out_grad, out_top, out_oob)


_BEGIN, _PREDICT, _CORRECT, _FINISH = (_twin(f) for f in (_stage_begin, _stage_predict, _stage_correct,
                                                             _stage_finish))

_CONST_CACHE: dict[int, tuple[Any, ...]] = {}


def _constants(robot: Any, sim: Any, bounds: Any, dt: np.dtype) -> np.ndarray:
    """``_formulas.motion_constants``, cached by identity (the configs are frozen)."""
    key = hash((id(robot), id(sim), id(bounds), dt.char))
    got = _CONST_CACHE.get(key)
    if got is None or got[0] is not robot or got[1] is not sim or got[2] is not bounds or got[3] != dt:
        if len(_CONST_CACHE) > 64:
            _CONST_CACHE.clear()
        got = _CONST_CACHE[key] = (robot, sim, bounds, dt, F.motion_constants(robot, sim, bounds, dt))
    return got[4]  # type: ignore[no-any-return]


@motion_model("kinematic", "exact arcs at the commanded speed along the surface, turning about the centre; "
                           "no slip (the default)")
def step(pos: np.ndarray, psi0: np.ndarray, grad: np.ndarray, distance: np.ndarray, toppled0: np.ndarray,
         motion: Any, v: Any, omega: Any, terrain: Any, robot: Any, sim: Any, active: Any) -> MotionResult:
    """The kinematic robot step on (B, n) arrays (the signature of
    :mod:`undulating_marl.core.motion`): a fresh :class:`~undulating_marl.core.motion.base.MotionResult`; the slips of
    ``motion`` are returned as they came (this robot never slips). :func:`undulating_marl.core.robot.step_with_pose`
    wraps it in its dataclasses."""
    dt = psi0.dtype
    shape = psi0.shape
    v, omega, stop = commands(v, omega, toppled0, active, sim, dt)
    mc = _constants(robot, sim, terrain.bounds, dt)
    nb, n = shape
    total = nb * n

    def flat(a: Any) -> np.ndarray:
        return np.ascontiguousarray(a).reshape(total, *a.shape[2:])

    pos, psi0, grad, distance, toppled0, v, omega, stop = (
        flat(a) for a in (pos, psi0, grad, distance, toppled0, v, omega, stop))
    out_pos = np.empty((total, 2), dtype=dt)
    out_grad = np.empty((total, 2), dtype=dt)
    out_f = np.empty((9, total), dtype=dt)
    out_top = np.empty(total, dtype=bool)
    out_oob = np.empty(total, dtype=bool)
    ta = TK.compiled_terrain(terrain, nb, dt)
    if ta is not None:
        _pick(_FUSED, nb)(pos, psi0, grad, distance, toppled0, v, omega, stop, mc, sim.substeps, n, ta.code, ta.hp,
                          ta.base, ta.flat, ta.gi, ta.gf, ta.start, out_pos, out_f, out_grad, out_top, out_oob)
    else:
        st = np.empty((12, total), dtype=dt)
        off = np.empty(total, dtype=bool)
        pts = np.empty((2, total), dtype=dt)
        _pick(_BEGIN, nb)(pos, psi0, grad, v, omega, stop, mc, st, off)
        for _ in range(sim.substeps):
            _pick(_PREDICT, nb)(st, mc, pts)
            _, gxp, gyp = _lookup(terrain, pts[0].reshape(shape), pts[1].reshape(shape), dt, shape)
            _pick(_CORRECT, nb)(st, flat(gxp), flat(gyp), mc, pts, off)
            z, gx, gy = _lookup(terrain, pts[0].reshape(shape), pts[1].reshape(shape), dt, shape)
        _pick(_FINISH, nb)(st, flat(z), flat(gx), flat(gy), off, distance, toppled0, mc, out_pos, out_f, out_grad,
                           out_top, out_oob)
    f = out_f.reshape(9, nb, n)
    return MotionResult(out_pos.reshape(nb, n, 2), f[0], f[1], out_grad.reshape(nb, n, 2), f[2], f[3], f[4],
                        out_top.reshape(shape), out_oob.reshape(shape), f[5], f[6], f[7], f[8], motion.slip,
                        motion.slip_lateral, motion.slip_yaw)


def _lookup(terrain: Any, x: np.ndarray, y: np.ndarray, dt: np.dtype, shape: tuple[int, ...]
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A terrain's (z, gx, gy) at (x, y), in the state's dtype and shape: where the staged
    step leaves the kernels, so that a Python terrain plugs in. A terrain that answers in
    another dtype is rounded to the state's."""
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
