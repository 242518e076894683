"""The dynamic robot: velocities in the state, tyre slip, load transfer and caster swing.

The motion model ``dynamic`` (``RobotConfig(motion="dynamic")``, settings
``RobotConfig.dynamic``, a :class:`Dynamic`). The kinematic robot drives exactly the
commanded arc; this one is a rigid body on the ground's tangent plane whose driven
wheels push it through friction, so that it lags, slides and swings where the ground and
its inertia say so:

* **State.** Beside the pose, the body's velocity on the surface: forward ``u`` and
  lateral ``w`` (left positive) speeds and the yaw rate ``r``, kept in ``RobotState`` as
  slips from the command (``slip = u - v``, ``slip_lateral = w``, ``slip_yaw = r -
  omega``: all 0 for the kinematic robot).
* **Wheels.** The commands stay (v, omega) set-points: the two driven wheels' servos hold
  their surface speeds at ``v -+ omega W / 2`` (stiff velocity servos, as the MuJoCo
  robot's), pushing with at most ``wheel_torque / r2`` each. A driven wheel's contact
  can take any force inside its friction circle, ``friction * N_i`` (Coulomb friction,
  solved as impulses on the contact velocities, :data:`SWEEPS` Gauss-Seidel sweeps per
  sub-step: a wheel that grips follows its servo, one that slides pushes at the circle's
  edge). Sideways the axle is one constraint at its midpoint, shared by the two wheels in
  proportion to their loads (their sideways forces act on the body only through their
  sum). The casters are free: they take no force along the ground (as in the MuJoCo
  study), so across a slope the casters' end swings downhill and the robot yaws about its
  driven axle.
* **Loads.** Each contact's share of the load comes from where the force on the body
  (gravity and its acceleration: the specific force of the wheels' impulses, updated
  sweep by sweep, so that nothing is carried between steps and the control step's
  length does not change the physics) points
  through the support rectangle: the centre of pressure at ``x_p = c - h f_x / f_n``,
  ``y_p = -h f_y / f_n`` (``c`` = ``cog_offset``, ``h`` = ``cog_height``), split between
  the driven axle and the casters by the lever rule along the body and equally between
  the sides but for ``y_p``. Braking nose down unloads a rear axle; turning fast loads the
  outer wheels. This is the quasi-static load transfer of vehicle dynamics, e.g.
  Wong, *Theory of Ground Vehicles*, ch. 3; the friction-circle wheel model of a
  differential-drive robot follows Yu, Chuy, Collins & Hollis, "Analysis and
  experimental verification for dynamic modeling of a skid-steered wheeled vehicle",
  IEEE T-RO 26(2), 2010, with the lateral force at the two driven wheels only.
* **Gravity** along the surface pulls the body's centre of gravity (``g`` times the
  vertical components of its forward and lateral axes).
* **Toppling.** The pose (pitch, roll, theta) and the ``margin`` observation keep the
  kinematic robot's meaning: the static margin of the ground under the centre. What
  ends an episode is the static margin below 0, or the dynamic margin: the same
  support-rectangle margin along the specific force instead of gravity (the
  force-angle stability measure of Papadopoulos & Rey, ICRA 1996, on a rectangle) below
  0, i.e. a side of the support lifting, for ``Dynamic.lift_time`` (0.3 s) of sub-steps
  in a row within a control step. At rest the two margins are equal.
* **Integration.** Semi-implicit Euler with sub-steps of ``Dynamic.substep`` seconds
  (0.1 s: 12 per 1.2 s control step; it must divide ``SimConfig.dt``; the kinematic
  robot's ``SimConfig.substeps`` does not apply here), one terrain query per sub-step.
  The friction impulses keep it stable at any sub-step. Where the robot grips, the
  default sub-step is converged; where it slides, paths are sensitive to it: after 5
  steps of random commands on a 10-degree plane, positions moved 0.72 m (sub-step 0.1 s),
  0.49 m (0.05 s) and 0.09 m (0.02 s) from those of 0.005 s sub-steps. A shorter
  sub-step costs proportionally more.

Defaults: the MuJoCo robot of ``benchmarks/fidelity_mujoco.py`` (60 kg of body, two
2 kg driven wheels and two 0.5 kg casters: 65 kg; yaw inertia 23.65 kg m^2 about the
centre: its body's box about its centre of gravity, 0.2 m ahead, plus the wheels and
casters at the support's corners; tyre friction 0.9; servo torque limit 150 N m).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from undulating_marl.core import _formulas as F
from undulating_marl.core import _robot_kernels
from undulating_marl.core import _terrain_kernels as TK
from undulating_marl.core._fastmath import fsincos
from undulating_marl.core._kernels import CHUNK, _numba, _pick, _twin
from undulating_marl.core._validation import check_choice, check_positive, set_field
from undulating_marl.core.motion.base import MotionResult, commands, motion_model
from undulating_marl.core.motion.traction import AXLES, GRAVITY

__all__ = ["Dynamic", "step"]

#: Gauss-Seidel sweeps over the driven wheels' contacts per sub-step.
SWEEPS = 10


@dataclasses.dataclass(frozen=True)
class Dynamic:
    """The dynamic model's settings (``RobotConfig.dynamic``)."""

    mass: float = 65.0
    """Whole robot (kg)."""
    yaw_inertia: float = 23.65
    """About the vertical through the robot's centre (kg m^2)."""
    friction: float = 0.9
    """Tyre-ground friction coefficient of the driven wheels, in (0, 2]."""
    axle: str = "rear"
    """Where the driven axle sits: ``"rear"`` (casters in front) or ``"front"``."""
    wheel_torque: float = 150.0
    """Largest torque of each driven wheel's servo (N m)."""
    substep: float = 0.1
    """Integration sub-step (s); must divide ``SimConfig.dt``, at most 1000 per step."""
    lift_time: float = 0.3
    """How long (s) a side of the support must stay off the ground, sub-step after
    sub-step within one control step, for the robot to topple: a hard stop that lifts the
    rear wheels for one sub-step rocks the body without rolling it over."""

    def __post_init__(self) -> None:
        for name in ("mass", "yaw_inertia", "wheel_torque", "substep", "lift_time"):
            set_field(self, name, check_positive("Dynamic", name, getattr(self, name)))
        set_field(self, "friction", check_positive("Dynamic", "friction", self.friction))
        if self.friction > 2.0:
            raise ValueError(f"Dynamic.friction must be in (0, 2], got {self.friction}")
        set_field(self, "axle", check_choice("Dynamic", "axle", self.axle, AXLES))

    def axle_x(self, robot: Any) -> float:
        """Forward offset (m) of the driven axle's midpoint from the robot's centre."""
        return -0.5 * robot.wheelbase if self.axle == "rear" else 0.5 * robot.wheelbase

    def substeps(self, dt: float) -> int:
        """Sub-steps per control step of ``dt`` seconds; ``ValueError`` where the
        sub-step does not divide it."""
        k = int(round(dt / self.substep))
        if k < 1 or abs(k * self.substep - dt) > 1e-9 * max(1.0, dt):
            raise ValueError(f"Dynamic.substep ({self.substep} s) must divide SimConfig.dt ({dt} s)")
        if k > 1000:
            raise ValueError(f"Dynamic.substep ({self.substep} s) makes {k} sub-steps of SimConfig.dt ({dt} s); "
                             "at most 1000")
        return k


# rows of the dynamic model's constants
_G, _MU, _XA, _XC, _HW, _COG, _HC, _K2, _PT, _H, _ONE, _ZERO, _HALF, _TINY, _LIFT, _ILEN, _IW = range(17)


def _constants(robot: Any, dyn: Dynamic, h: float, dt: np.dtype) -> np.ndarray:
    xa = dyn.axle_x(robot)
    c = np.array([GRAVITY, dyn.friction, xa, -xa, 0.5 * robot.track_width, robot.cog_offset, robot.cog_height,
                  dyn.yaw_inertia / dyn.mass, dyn.wheel_torque / (robot.r2 * dyn.mass), h, 1.0, 0.0, 0.5, 1e-9,
                  dyn.lift_time - 0.5 * h, 1.0 / (2.0 * xa), 1.0 / robot.track_width])
    return c.astype(dt)


# rows of a chunk's scratch (one 2-D array indexed [row, robot], as the kinematic kernel's)
(_C, _S, _EZ, _LZ, _GINV, _INVF, _FN, _CAPL, _CAPR, _SHL, _SHR, _IL, _IR, _UQ, _WQ, _RQ, _PXL, _PXR, _PY,
 _IFN) = range(20)
_ROWS = 20


@_numba.njit(inline="always", nogil=True, fastmath=False, error_model="numpy")
def _set_loads(sc: Any, j: int, fxv: Any, fyv: Any, fn: Any, dc: Any) -> None:  # pragma: no cover
    """Each driven wheel's friction circle (``capl``, ``capr``: its load times the friction
    coefficient times h) and share of the sideways force, for the specific force
    (``fxv`` forward, ``fyv`` left, ``fn`` normal, per unit mass) on the body: the centre
    of pressure, then the lever rule along the body and across it."""
    one = dc[_ONE]
    zero = dc[_ZERO]
    tiny = dc[_TINY]
    ifn = sc[_IFN, j]
    axle = min(max((dc[_COG] - dc[_HC] * fxv * ifn - dc[_XC]) * dc[_ILEN], zero), one)
    # the left wheel's share: the lever rule across, 1/2 + y_p / W within [0, 1], y_p = -h f_y / f_n
    shl = min(max(dc[_HALF] - dc[_HC] * fyv * ifn * dc[_IW], zero), one)
    nl = fn * axle * shl
    nr = fn * axle * (one - shl)
    sc[_CAPL, j] = dc[_MU] * nl * dc[_H]
    sc[_CAPR, j] = dc[_MU] * nr * dc[_H]
    sc[_SHL, j] = shl
    sc[_SHR, j] = one - shl
    # the lateral impulse's bound is each loaded wheel's room over its share
    sc[_IL, j] = one / shl if shl > tiny else zero
    sc[_IR, j] = one / (one - shl) if one - shl > tiny else zero


@_numba.njit(inline="always", nogil=True, fastmath=False, error_model="numpy")
def _advance(lo: int, m: int, sc: Any, x: Any, y: Any, psi: Any, u: Any, w: Any, r: Any, gx: Any, gy: Any, fx: Any,
             fy: Any, vl: Any, vr: Any, stop: Any, dc: Any, mc: Any, dist: Any, lifted: Any,
             lift: Any, off: Any) -> None:  # pragma: no cover
    """One sub-step of robots ``lo`` to ``lo + m``, in place: gravity, the wheels' friction
    impulses, the move on the surface. The wheels' loads follow the impulses sweep by
    sweep (the first sweep's from the force that would hold the robot still), so no force
    is carried from one sub-step to the next; ``fx``, ``fy`` receive the sub-step's
    specific force along the body (forward, left, per unit mass). Each stage is a loop
    over the robots (which vectorises), on the scratch rows ``sc``."""
    h = dc[_H]
    one = dc[_ONE]
    zero = dc[_ZERO]
    g = dc[_G]
    xa = dc[_XA]
    hw = dc[_HW]
    ik2 = one / dc[_K2]
    ia_lat = one / (one + xa * xa * ik2)
    ia_lon = one / (one + hw * hw * ik2)
    lim = dc[_PT] * h
    for j in range(m):
        sn, cs = fsincos(psi[lo + j])
        sc[_S, j] = sn
        sc[_C, j] = cs
    for j in range(m):
        q = lo + j
        sf = gx[q] * sc[_C, j] + gy[q] * sc[_S, j]  # slopes along the heading and to the left
        sl = -gx[q] * sc[_S, j] + gy[q] * sc[_C, j]
        ginv = one / math.sqrt(one + gx[q] * gx[q] + gy[q] * gy[q])
        inv_f = one / math.sqrt(one + sf * sf)
        ez = sf * inv_f  # vertical components of the forward and left axes
        lz = sl * inv_f * ginv
        fn = g * ginv  # the normal's share of gravity (per unit mass)
        sc[_EZ, j] = ez
        sc[_LZ, j] = lz
        sc[_GINV, j] = ginv
        sc[_INVF, j] = inv_f
        sc[_FN, j] = fn
        sc[_IFN, j] = one / fn
        # the loads' first guess: the specific force that would hold the robot still
        _set_loads(sc, j, g * ez, g * lz, fn, dc)
        # gravity along the surface, and the rotating frame; frozen robots stop
        u0 = u[q]
        w0 = w[q]
        r0 = r[q]
        keep = zero if stop[q] else one
        sc[_UQ, j] = keep * (u0 + h * (-g * ez + r0 * w0))
        sc[_WQ, j] = keep * (w0 + h * (-g * lz - r0 * u0))
        sc[_RQ, j] = keep * r0
        sc[_PXL, j] = zero
        sc[_PXR, j] = zero
        sc[_PY, j] = zero
    # the driven wheels' contacts: (x_a, +W/2) left, (x_a, -W/2) right. Sideways, one
    # constraint at the axle's midpoint shared by the wheels in proportion to their
    # loads; along, each wheel's servo speed; each wheel within its friction circle and
    # torque limit. Gauss-Seidel, SWEEPS times.
    ih = one / h
    for sweep in range(SWEEPS):
        if sweep > 0:  # the loads from the specific force of the impulses so far
            for j in range(m):
                _set_loads(sc, j, (sc[_PXL, j] + sc[_PXR, j]) * ih, sc[_PY, j] * ih, sc[_FN, j], dc)
        for j in range(m):
            capl = sc[_CAPL, j]
            capr = sc[_CAPR, j]
            pxl = sc[_PXL, j]
            pxr = sc[_PXR, j]
            big = capl + capr + lim
            room_l = math.sqrt(max(capl * capl - pxl * pxl, zero))
            room_r = math.sqrt(max(capr * capr - pxr * pxr, zero))
            bl = room_l * sc[_IL, j] if sc[_IL, j] > zero else big
            br = room_r * sc[_IR, j] if sc[_IR, j] > zero else big
            pmax = min(bl, br)
            py = sc[_PY, j]
            p1 = min(max(py - (sc[_WQ, j] + sc[_RQ, j] * xa) * ia_lat, -pmax), pmax)
            d = p1 - py
            sc[_PY, j] = p1
            sc[_WQ, j] += d
            sc[_RQ, j] += xa * d * ik2
        for j in range(m):
            capl = sc[_CAPL, j]
            lat = sc[_PY, j] * sc[_SHL, j]
            room = min(math.sqrt(max(capl * capl - lat * lat, zero)), lim)
            p0 = sc[_PXL, j]
            p1 = min(max(p0 - (sc[_UQ, j] - sc[_RQ, j] * hw - vl[lo + j]) * ia_lon, -room), room)
            d = p1 - p0
            sc[_PXL, j] = p1
            sc[_UQ, j] += d
            sc[_RQ, j] -= hw * d * ik2
        for j in range(m):
            capr = sc[_CAPR, j]
            lat = sc[_PY, j] * sc[_SHR, j]
            room = min(math.sqrt(max(capr * capr - lat * lat, zero)), lim)
            p0 = sc[_PXR, j]
            p1 = min(max(p0 - (sc[_UQ, j] + sc[_RQ, j] * hw - vr[lo + j]) * ia_lon, -room), room)
            d = p1 - p0
            sc[_PXR, j] = p1
            sc[_UQ, j] += d
            sc[_RQ, j] += hw * d * ik2
    for j in range(m):
        q = lo + j
        if stop[q]:  # a frozen robot: at rest, where it is
            u[q] = zero
            w[q] = zero
            r[q] = zero
            fx[q] = zero
            fy[q] = zero
            continue
        fxq = (sc[_PXL, j] + sc[_PXR, j]) * ih
        fyq = sc[_PY, j] * ih
        fx[q] = fxq
        fy[q] = fyq
        # the dynamic margin along the specific force (forward, right, normal): the
        # static formula's arguments
        if F.stability_margin(fxq, -fyq, sc[_FN, j], mc) < zero:
            lift[q] += h
            if lift[q] >= dc[_LIFT]:
                lifted[q] = True
        else:
            lift[q] = zero
        uq = sc[_UQ, j]
        wq = sc[_WQ, j]
        rq = sc[_RQ, j]
        u[q] = uq
        w[q] = wq
        r[q] = rq
        # move on the surface: forward axis (c, s, sf) / |.|, left axis n x e
        inv_f = sc[_INVF, j]
        ginv = sc[_GINV, j]
        ez = sc[_EZ, j]
        ex = sc[_C, j] * inv_f
        ey = sc[_S, j] * inv_f
        nx = -gx[q] * ginv
        ny = -gy[q] * ginv
        lx = ny * ez - ginv * ey
        ly = ginv * ex - nx * ez
        xn = x[q] + h * (uq * ex + wq * lx)
        yn = y[q] + h * (uq * ey + wq * ly)
        xc = min(max(xn, mc[F.XMIN]), mc[F.XMAX])
        yc = min(max(yn, mc[F.YMIN]), mc[F.YMAX])
        if xc != xn or yc != yn:
            off[q] = True
        x[q] = xc
        y[q] = yc
        psi[q] = psi[q] + h * rq
        dist[q] += h * math.sqrt(uq * uq + wq * wq)


def _substep(x: Any, y: Any, psi: Any, u: Any, w: Any, r: Any, gx: Any, gy: Any, fx: Any, fy: Any,
             vl: Any, vr: Any, stop: Any, dc: Any, mc: Any, dist: Any, lifted: Any, lift: Any,
             off: Any) -> None:  # pragma: no cover
    """One sub-step of every robot (:func:`_advance`): the staged route, for a terrain
    without a compiled form, which is queried between sub-steps."""
    total = x.size
    for c in _numba.prange((total + CHUNK - 1) // CHUNK):
        lo = c * CHUNK
        sc = np.empty((_ROWS, CHUNK), dtype=x.dtype)
        _advance(lo, min(total, lo + CHUNK) - lo, sc, x, y, psi, u, w, r, gx, gy, fx, fy, vl, vr, stop, dc, mc,
                 dist, lifted, lift, off)


def _fused(x: Any, y: Any, psi: Any, u: Any, w: Any, r: Any, gx: Any, gy: Any, fx: Any, fy: Any, vl: Any, vr: Any,
           stop: Any, dc: Any, mc: Any, dist: Any, lifted: Any, lift: Any, off: Any, z: Any, nsub: int, n: int, code: int, hp: Any,
           base: Any, flat: Any, gi: Any, gf: Any, start: Any) -> None:  # pragma: no cover
    """Every sub-step of every robot on a compiled terrain, chunk by chunk of robots: the
    chunk's sub-step, then its terrain query, in one pass."""
    total = x.size
    for c in _numba.prange((total + CHUNK - 1) // CHUNK):
        lo = c * CHUNK
        m = min(total, lo + CHUNK) - lo
        at = np.empty(CHUNK, dtype=np.int64)
        wt = np.empty((16, CHUNK), dtype=x.dtype)
        cell = np.empty(CHUNK, dtype=np.int64)
        sc = np.empty((_ROWS, CHUNK), dtype=x.dtype)
        for j in range(m):
            at[j] = start[(lo + j) // n]
        for _s in range(nsub):
            _advance(lo, m, sc, x, y, psi, u, w, r, gx, gy, fx, fy, vl, vr, stop, dc, mc, dist, lifted, lift, off)
            TK.terrain_points(code, hp, base, flat, gi, gf, at, x[lo:lo + m], y[lo:lo + m], m, z[lo:lo + m],
                              gx[lo:lo + m], gy[lo:lo + m], wt, cell)


_FUSED = _twin(_fused)



_SUBSTEP = _twin(_substep)


def _finish(psi: Any, gx: Any, gy: Any, mc: Any, theta: Any, margin: Any, pitch: Any, roll: Any,
            wrapped: Any) -> None:  # pragma: no cover
    for q in _numba.prange(psi.size):
        theta[q], margin[q], pitch[q], roll[q] = F.pose_of(gx[q], gy[q], psi[q], mc)
        wrapped[q] = F.wrap_angle(psi[q], mc)


_FINISH = _twin(_finish)


def _query(terrain: Any, ta: Any, x: np.ndarray, y: np.ndarray, shape: tuple[int, int],
           dt: np.dtype) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if ta is not None:
        z, gx, gy = TK.evaluate_points(ta, x.reshape(shape), y.reshape(shape), dt)
    else:
        from undulating_marl.core.motion.kinematic import _lookup

        z, gx, gy = _lookup(terrain, x.reshape(shape), y.reshape(shape), dt, shape)
    return z.reshape(-1), np.ascontiguousarray(gx).reshape(-1), np.ascontiguousarray(gy).reshape(-1)


@motion_model("dynamic", "a rigid body on the surface: velocities in the state, tyre friction circles, load "
                         "transfer, free casters; topples when a side of its support lifts")
def step(pos: np.ndarray, psi0: np.ndarray, grad: np.ndarray, distance: np.ndarray, toppled0: np.ndarray,
         motion: Any, v: Any, omega: Any, terrain: Any, robot: Any, sim: Any, active: Any) -> MotionResult:
    """The dynamic robot step on (B, n) arrays (the signature of
    :mod:`undulating_marl.core.motion`): its velocities are the last commands plus the
    slips of ``motion``."""
    dyn: Dynamic = robot.dynamic
    dt = psi0.dtype
    shape = psi0.shape
    nb = shape[0]
    v, omega, stop = commands(v, omega, toppled0, active, sim, dt)
    v, omega = _robot_kernels.limit(v, omega, robot)
    k = dyn.substeps(sim.dt)
    h = sim.dt / k
    dc = _constants(robot, dyn, h, dt)
    mc = F.motion_constants(robot, None, terrain.bounds, dt)
    x, y, psi = (np.ascontiguousarray(a, dtype=dt).reshape(-1).copy() for a in (pos[..., 0], pos[..., 1], psi0))
    # the velocities the last step ended with: its commands plus the slips from them
    u = (np.broadcast_to(np.asarray(motion.v, dtype=dt) + np.asarray(motion.slip, dtype=dt), shape)).reshape(-1).copy()
    w = np.broadcast_to(np.asarray(motion.slip_lateral, dtype=dt), shape).reshape(-1).copy()
    r = (np.broadcast_to(np.asarray(motion.omega, dtype=dt) + np.asarray(motion.slip_yaw, dtype=dt),
                         shape)).reshape(-1).copy()
    gx = np.ascontiguousarray(grad[..., 0], dtype=dt).reshape(-1).copy()
    gy = np.ascontiguousarray(grad[..., 1], dtype=dt).reshape(-1).copy()
    half = 0.5 * robot.track_width
    vl = (v - omega * dt.type(half)).astype(dt).reshape(-1)
    vr = (v + omega * dt.type(half)).astype(dt).reshape(-1)
    st = stop.reshape(-1)
    fx = np.zeros_like(x)
    fy = np.zeros_like(x)
    dist = np.ascontiguousarray(distance, dtype=dt).reshape(-1).copy()
    lifted = np.zeros(x.size, dtype=bool)
    lift = np.zeros(x.size, dtype=dt)  # how long a side has been off the ground
    off = np.zeros(x.size, dtype=bool)
    ta = TK.compiled_terrain(terrain, nb, dt)
    if ta is not None:
        z = np.empty(x.size, dtype=dt)
        _pick(_FUSED, nb)(x, y, psi, u, w, r, gx, gy, fx, fy, vl, vr, st, dc, mc, dist, lifted, lift, off, z, k,
                          shape[1], ta.code, ta.hp, ta.base, ta.flat, ta.gi, ta.gf, ta.start)
    else:
        kernel = _pick(_SUBSTEP, nb)
        for _ in range(k):
            kernel(x, y, psi, u, w, r, gx, gy, fx, fy, vl, vr, st, dc, mc, dist, lifted, lift, off)
            z, gx, gy = _query(terrain, None, x, y, shape, dt)
            gx, gy = gx.copy(), gy.copy()
    out = [np.empty(x.size, dtype=dt) for _ in range(5)]
    _pick(_FINISH, nb)(psi, gx, gy, mc, *out)
    theta, margin, pitch, roll, wrapped = (a.reshape(shape) for a in out)
    new_pos = np.empty(shape + (2,), dtype=dt)
    new_pos[..., 0], new_pos[..., 1] = x.reshape(shape), y.reshape(shape)
    new_grad = np.empty(shape + (2,), dtype=dt)
    new_grad[..., 0], new_grad[..., 1] = gx.reshape(shape), gy.reshape(shape)
    toppled = toppled0 | (margin < 0) | lifted.reshape(shape)
    slips = ((u.reshape(shape) - v).astype(dt), w.reshape(shape), (r.reshape(shape) - omega).astype(dt))
    return MotionResult(new_pos, wrapped, z.reshape(shape), new_grad, v.astype(dt), omega.astype(dt),
                        dist.reshape(shape), toppled, off.reshape(shape), pitch, roll, theta, margin, *slips)
