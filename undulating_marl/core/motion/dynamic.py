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
  (gravity and its acceleration: the specific force of the last sub-step) points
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
  ends an episode is the dynamic margin: the same support-rectangle margin along the
  specific force instead of gravity (the force-angle stability measure of Papadopoulos
  & Rey, ICRA 1996, on a rectangle), below 0 at the end of any sub-step, i.e. a side of
  the support about to lift. At rest the two margins are equal.
* **Integration.** Semi-implicit Euler with sub-steps of ``Dynamic.substep`` seconds
  (0.05 s: 24 per 1.2 s control step; it must divide ``SimConfig.dt``), one terrain
  query per sub-step. The friction impulses keep it stable at any sub-step; a shorter
  one follows quick changes of load more closely.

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
from undulating_marl.core._kernels import _numba, _pick, _twin
from undulating_marl.core._validation import check_choice, check_positive, set_field
from undulating_marl.core.motion.base import MotionResult, motion_model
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
    substep: float = 0.05
    """Integration sub-step (s); must divide ``SimConfig.dt``."""

    def __post_init__(self) -> None:
        for name in ("mass", "yaw_inertia", "wheel_torque", "substep"):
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
        return k


# rows of the dynamic model's constants
_G, _MU, _XA, _XC, _HW, _COG, _HC, _K2, _PT, _H, _ONE, _ZERO, _HALF, _TINY = range(14)


def _constants(robot: Any, dyn: Dynamic, h: float, dt: np.dtype) -> np.ndarray:
    xa = dyn.axle_x(robot)
    c = np.array([GRAVITY, dyn.friction, xa, -xa, 0.5 * robot.track_width, robot.cog_offset, robot.cog_height,
                  dyn.yaw_inertia / dyn.mass, dyn.wheel_torque / (robot.r2 * dyn.mass), h, 1.0, 0.0, 0.5, 1e-9])
    return c.astype(dt)


def _substep(x: Any, y: Any, psi: Any, u: Any, w: Any, r: Any, gx: Any, gy: Any, fx: Any, fy: Any, vl: Any,
             vr: Any, stop: Any, dc: Any, mc: Any, dist: Any, lifted: Any, off: Any) -> None:  # pragma: no cover
    """One sub-step of every robot, in place: gravity, the wheels' friction impulses, the
    move on the surface. ``fx``, ``fy``: the specific force along the body (forward, left)
    of the last sub-step, per unit mass, for the loads; updated."""
    for q in _numba.prange(x.size):
        if stop[q]:
            u[q] = dc[_ZERO]
            w[q] = dc[_ZERO]
            r[q] = dc[_ZERO]
            fx[q] = dc[_ZERO]
            fy[q] = dc[_ZERO]
            continue
        h = dc[_H]
        one = dc[_ONE]
        s, c = fsincos(psi[q])
        sf = gx[q] * c + gy[q] * s  # slopes along the heading and to the left
        sl = -gx[q] * s + gy[q] * c
        ginv = one / math.sqrt(one + gx[q] * gx[q] + gy[q] * gy[q])
        inv_f = one / math.sqrt(one + sf * sf)
        ez = sf * inv_f  # vertical components of the forward and left axes, and of the normal
        lz = sl * inv_f * ginv
        nz = ginv
        g = dc[_G]
        fn = g * nz  # the normal's share of gravity (per unit mass)
        # loads from the last sub-step's specific force: centre of pressure, lever rule
        xp = dc[_COG] - dc[_HC] * fx[q] / fn
        yp = -dc[_HC] * fy[q] / fn
        axle = (xp - dc[_XC]) / (dc[_XA] - dc[_XC])
        axle = min(max(axle, dc[_ZERO]), one)
        side = yp / (dc[_HW] + dc[_HW])
        nl = fn * axle * min(max(dc[_HALF] + side, dc[_ZERO]), one)
        nr = fn * axle * min(max(dc[_HALF] - side, dc[_ZERO]), one)
        # gravity along the surface, and the rotating frame
        u0 = u[q]
        w0 = w[q]
        r0 = r[q]
        uq = u0 + h * (-g * ez + r0 * w0)
        wq = w0 + h * (-g * lz - r0 * u0)
        rq = r0
        # the driven wheels' contacts: (x_a, +W/2) left, (x_a, -W/2) right. Lateral: one
        # constraint at the axle's midpoint (the two wheels' sideways forces act only through
        # their sum), shared by the wheels in proportion to their loads; longitudinal: each
        # wheel's servo speed. Each wheel within its friction circle and torque limit.
        xa = dc[_XA]
        k2 = dc[_K2]
        hw = dc[_HW]
        capl = dc[_MU] * nl * h
        capr = dc[_MU] * nr * h
        total = nl + nr
        shl = nl / total if total > dc[_TINY] else dc[_HALF]
        shr = one - shl
        lim = dc[_PT] * h
        pxl = dc[_ZERO]
        pxr = dc[_ZERO]
        py = dc[_ZERO]
        a_lat = one + xa * xa / k2
        a_lon = one + hw * hw / k2
        for _sweep in range(SWEEPS):
            # lateral, at the axle
            cy = wq + rq * xa
            room_l = math.sqrt(max(capl * capl - pxl * pxl, dc[_ZERO]))
            room_r = math.sqrt(max(capr * capr - pxr * pxr, dc[_ZERO]))
            pmax = min(room_l / shl if shl > dc[_TINY] else room_r / shr,
                       room_r / shr if shr > dc[_TINY] else room_l / shl)
            p1 = min(max(py - cy / a_lat, -pmax), pmax)
            d = p1 - py
            py = p1
            wq += d
            rq += xa * d / k2
            # longitudinal, wheel by wheel
            for side_i in range(2):
                yi = hw if side_i == 0 else -hw
                target = vl[q] if side_i == 0 else vr[q]
                cap = capl if side_i == 0 else capr
                share = shl if side_i == 0 else shr
                p0 = pxl if side_i == 0 else pxr
                cx = uq - rq * yi - target
                lat = py * share
                room = min(math.sqrt(max(cap * cap - lat * lat, dc[_ZERO])), lim)
                p1 = min(max(p0 - cx / a_lon, -room), room)
                d = p1 - p0
                uq += d
                rq -= yi * d / k2
                if side_i == 0:
                    pxl = p1
                else:
                    pxr = p1
        pyl = py * shl
        pyr = py * shr
        fx[q] = (pxl + pxr) / h
        fy[q] = (pyl + pyr) / h
        # the dynamic margin along the specific force (forward, right, normal), the
        # static formula's arguments
        if F.stability_margin(fx[q] + dc[_ZERO], -(fy[q]), fn, mc) < dc[_ZERO]:
            lifted[q] = True
        u[q] = uq
        w[q] = wq
        r[q] = rq
        # move on the surface: forward axis (c, s, sf) / |.|, left axis n x e
        ex = c * inv_f
        ey = s * inv_f
        # left = n x e with n = (-gx, -gy, 1) ginv
        nx = -gx[q] * ginv
        ny = -gy[q] * ginv
        lx = ny * ez - nz * ey
        ly = nz * ex - nx * ez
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
    v = np.broadcast_to(np.asarray(v, dtype=dt), shape)
    omega = np.broadcast_to(np.asarray(omega, dtype=dt), shape)
    if not (np.isfinite(v).all() and np.isfinite(omega).all()):
        raise ValueError("commands v and omega must be finite (got NaN or inf)")
    v, omega = _robot_kernels.limit(v, omega, robot)
    stop = np.zeros(shape, dtype=bool) if active is None else ~np.broadcast_to(np.asarray(active, dtype=bool), shape)
    if sim.freeze_toppled:
        stop = stop | toppled0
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
    # the loads of the first sub-step: the specific force that holds the robot still
    # there (the last step's is not kept in the state)
    c, sn = np.cos(psi), np.sin(psi)
    sf = gx * c + gy * sn
    inv_f = 1.0 / np.sqrt(1.0 + sf * sf)
    fx = (GRAVITY * sf * inv_f).astype(dt)
    fy = (GRAVITY * (-gx * sn + gy * c) * inv_f / np.sqrt(1.0 + gx * gx + gy * gy)).astype(dt)
    dist = np.ascontiguousarray(distance, dtype=dt).reshape(-1).copy()
    lifted = np.zeros(x.size, dtype=bool)
    off = np.zeros(x.size, dtype=bool)
    ta = TK.compiled_terrain(terrain, nb, dt)
    kernel = _pick(_SUBSTEP, nb)
    z = None
    for _ in range(k):
        kernel(x, y, psi, u, w, r, gx, gy, fx, fy, vl, vr, st, dc, mc, dist, lifted, off)
        z, gx, gy = _query(terrain, ta, x, y, shape, dt)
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
