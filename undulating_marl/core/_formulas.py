"""Each formula of the robot model, written once as a compiled scalar function.

The compiled step (:mod:`undulating_marl.core._step_kernels`), the traction model and the
scripted controllers call these; the readable statement of each is in
:mod:`undulating_marl.core.robot`'s docstring and the numpy reference in
``tests/reference/numpy_routes.py``. They compute in the state's dtype (float32 by default)
and use the vectorisable transcendental functions of :mod:`undulating_marl.core._fastmath`,
so since ``formation_v3`` the step agrees with the reference within a stated tolerance
rather than bit for bit (``tests/core/test_step_kernels.py``).

The robot's constants reach them as one array of the state's dtype, indexed by the names
below (:func:`motion_constants` builds it from a ``RobotConfig``, a ``SimConfig`` and the
terrain's bounds).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from undulating_marl.core._fastmath import fasin, fsincos
from undulating_marl.core._kernels import _jit

__all__ = ["motion_constants", "limit_command", "arc_chord", "heun_predict", "heun_correct",
           "stability_margin", "pose_of", "wrap_angle"]

# Rows of the constants array.
V_MAX, W_MAX, HALF_TRACK, INV_R2, WHEEL_MAX, H, DT = 0, 1, 2, 3, 4, 5, 6
COG_H, COG_OFF, HALF_L, INV_FRONT, INV_REAR, INV_HALF_W = 7, 8, 9, 10, 11, 12
XMIN, XMAX, YMIN, YMAX = 13, 14, 15, 16
ZERO, HALF, ONE, TINY, PI, TWO_PI = 17, 18, 19, 20, 21, 22
N_CONSTANTS = 23


def motion_constants(robot: Any, sim: Any, bounds: Any, dtype: Any = np.float64) -> np.ndarray:
    """The constants array of one (robot, sim, bounds) (sim and bounds may be None: no
    time step, no bounds), in the state's dtype: the
    formulas compute in the dtype of their arguments, and every constant they use comes
    from here (a Python float literal would promote float32 to float64)."""
    half_l = 0.5 * robot.wheelbase
    c = np.empty(N_CONSTANTS, dtype=np.float64)
    c[ZERO], c[HALF], c[ONE], c[TINY], c[PI], c[TWO_PI] = 0.0, 0.5, 1.0, 1e-12, np.pi, 2.0 * np.pi
    c[V_MAX], c[W_MAX] = robot.v_max, robot.omega_max
    c[HALF_TRACK], c[INV_R2], c[WHEEL_MAX] = 0.5 * robot.track_width, 1.0 / robot.r2, robot.wheel_speed_max
    c[H], c[DT] = (sim.dt / sim.substeps, sim.dt) if sim is not None else (0.0, 0.0)
    c[COG_H], c[COG_OFF], c[HALF_L] = robot.cog_height, robot.cog_offset, half_l
    c[INV_FRONT], c[INV_REAR] = 1.0 / (half_l - robot.cog_offset), 1.0 / (half_l + robot.cog_offset)
    c[INV_HALF_W] = 1.0 / (0.5 * robot.track_width)
    if bounds is None:  # the array kernels of _robot_kernels: unbounded
        c[XMIN], c[XMAX], c[YMIN], c[YMAX] = -np.inf, np.inf, -np.inf, np.inf
    else:
        c[XMIN], c[XMAX], c[YMIN], c[YMAX] = bounds.xmin, bounds.xmax, bounds.ymin, bounds.ymax
    return c.astype(dtype)


@_jit
def limit_command(v: float, w: float, mc: Any) -> tuple[float, float]:  # pragma: no cover
    """(v, omega) clipped to +-v_max and +-omega_max, then both scaled by one factor where
    a wheel would exceed ``wheel_speed_max`` (which keeps the path's curvature)."""
    a = min(max(v, -mc[V_MAX]), mc[V_MAX])
    b = min(max(w, -mc[W_MAX]), mc[W_MAX])
    wheel = (abs(a) + abs(b) * mc[HALF_TRACK]) * mc[INV_R2]
    scale = min(mc[WHEEL_MAX] / max(wheel, mc[TINY]), mc[ONE])
    return a * scale, b * scale


@_jit
def arc_chord(step: float, half: float) -> float:  # pragma: no cover
    """Chord of a circular arc of length ``step`` that turns by ``2 half``: step sin(half) / half."""
    if half == 0:
        return step
    return step * (fsincos(half)[0] / half)


@_jit
def heun_predict(x: float, y: float, gx: float, gy: float, psi: float, cm: float, sm: float,
                 mc: Any) -> tuple[float, float, float]:  # pragma: no cover
    """A sub-step's predicted end point (clipped to the bounds) and the slope factor
    1 / sqrt(1 + s^2) at its start; (cm, sm) is the chord along the mid heading."""
    sn, c = fsincos(psi)
    sf = gx * c + gy * sn
    c0 = mc[ONE] / math.sqrt(mc[ONE] + sf * sf)
    xp = min(max(x + cm * c0, mc[XMIN]), mc[XMAX])
    yp = min(max(y + sm * c0, mc[YMIN]), mc[YMAX])
    return xp, yp, c0


@_jit
def heun_correct(x: float, y: float, gxp: float, gyp: float, psi1: float, cm: float, sm: float,
                 c0: float, mc: Any) -> tuple[float, float, bool]:  # pragma: no cover
    """A sub-step's end point by Heun's rule (the mean of the slope factors at the start
    and at the predicted end, heading ``psi1``), clipped; True where it was clipped."""
    sn, c = fsincos(psi1)
    sf = gxp * c + gyp * sn
    k = mc[HALF] * (c0 + mc[ONE] / math.sqrt(mc[ONE] + sf * sf))
    xn = x + cm * k
    yn = y + sm * k
    a = min(max(xn, mc[XMIN]), mc[XMAX])
    b = min(max(yn, mc[YMIN]), mc[YMAX])
    return a, b, (a != xn) or (b != yn)


@_jit
def stability_margin(fz: float, lz: float, nz: float, mc: Any) -> float:  # pragma: no cover
    """The static stability margin in [-1, 1]: the centre of gravity projected along
    gravity onto the support rectangle, each edge's distance over its flat-ground value,
    the smallest. ``fz``, ``lz``: the vertical components of the forward and lateral
    axes; ``nz``: that of the ground normal."""
    k = mc[COG_H] / nz
    f = mc[COG_OFF] - k * fz
    front = (mc[HALF_L] - f) * mc[INV_FRONT]
    rear = (mc[HALF_L] + f) * mc[INV_REAR]
    side = mc[ONE] - abs(k * lz) * mc[INV_HALF_W]
    return min(max(min(front, rear, side), -mc[ONE]), mc[ONE])


@_jit
def pose_of(gx: float, gy: float, psi: float, mc: Any) -> tuple[float, float, float, float]:  # pragma: no cover
    """(theta, margin, pitch, roll) of a robot heading ``psi`` on ground of gradient (gx, gy)."""
    s, c = fsincos(psi)
    sf = gx * c + gy * s
    sr = gx * s - gy * c
    inv_f = mc[ONE] / math.sqrt(mc[ONE] + sf * sf)
    nz = mc[ONE] / math.sqrt(mc[ONE] + gx * gx + gy * gy)
    fz = sf * inv_f
    lz = sr * inv_f * nz
    margin = stability_margin(fz, lz, nz, mc)
    pitch = fasin(min(max(fz, -mc[ONE]), mc[ONE]))
    roll = -fasin(min(max(lz, -mc[ONE]), mc[ONE]))
    return abs(fz), margin, pitch, roll


@_jit
def wrap_angle(a: float, mc: Any) -> float:  # pragma: no cover
    """``a`` wrapped to [-pi, pi)."""
    m = np.fmod(a + mc[PI], mc[TWO_PI])
    if m < 0:
        m += mc[TWO_PI]
    return m - mc[PI]
