"""The robot model's formulas over arrays: command limits, pose, arcs and the look-ahead.

Each kernel here is a loop over robots around one scalar function of
:mod:`undulating_marl.core._formulas`, the same functions the compiled step calls, so
that :mod:`undulating_marl.core.robot` (``limit_commands``, ``pose``, ``predict``,
``worst_margin``), the traction model and the scripted controllers compute each formula
through the one statement of it. Inputs of any shape are flattened; outputs take the
dtype of the inputs (float32 or float64). From ``_kernels.PARALLEL_MIN_BATCH`` x 16
elements on they run in parallel.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from undulating_marl.core import _formulas as F
from undulating_marl.core._fastmath import fsincos
from undulating_marl.core._kernels import _numba, _pick, _twin

__all__ = ["constants", "limit", "pose", "theta", "chord_factor", "arc", "slope_factor"]


def _run(pair: tuple[Any, Any], size: int) -> Any:
    return _pick(pair, size // 16)


_CACHE: dict[tuple[int, str], tuple[Any, np.ndarray]] = {}


def constants(robot: Any, dtype: Any) -> np.ndarray:
    """``_formulas.motion_constants`` of a robot alone (no sim, no bounds: the rows these
    kernels do not read are 0 or unbounded), cached by identity (configs are frozen)."""
    dt = np.dtype(dtype)
    key = (id(robot), dt.char)
    got = _CACHE.get(key)
    if got is None or got[0] is not robot:
        if len(_CACHE) > 64:
            _CACHE.clear()
        got = _CACHE[key] = (robot, F.motion_constants(robot, None, None, dt))
    return got[1]


def _limit(v: Any, w: Any, mc: Any, ov: Any, ow: Any) -> None:  # pragma: no cover
    for q in _numba.prange(v.shape[0]):
        ov[q], ow[q] = F.limit_command(v[q], w[q], mc)


def _pose(psi: Any, gx: Any, gy: Any, mc: Any, theta: Any, margin: Any, pitch: Any,
          roll: Any) -> None:  # pragma: no cover
    for q in _numba.prange(psi.shape[0]):
        theta[q], margin[q], pitch[q], roll[q] = F.pose_of(gx[q], gy[q], psi[q], mc)


def _chord(dpsi: Any, mc: Any, out: Any) -> None:  # pragma: no cover
    for q in _numba.prange(dpsi.shape[0]):
        out[q] = F.arc_chord(mc[F.ONE], mc[F.HALF] * dpsi[q])


def _arc(x: Any, y: Any, psi: Any, length: Any, dpsi: Any, mc: Any, ox: Any, oy: Any) -> None:  # pragma: no cover
    for q in _numba.prange(x.shape[0]):
        half = mc[F.HALF] * dpsi[q]
        chord = F.arc_chord(length[q], half)
        s, c = fsincos(psi[q] + half)
        ox[q] = x[q] + chord * c
        oy[q] = y[q] + chord * s


def _slope(gx: Any, gy: Any, psi: Any, mc: Any, out: Any) -> None:  # pragma: no cover
    for q in _numba.prange(psi.shape[0]):
        s, c = fsincos(psi[q])
        sf = gx[q] * c + gy[q] * s
        out[q] = mc[F.ONE] / np.sqrt(mc[F.ONE] + sf * sf)


_LIMIT, _POSE, _CHORD, _ARC, _SLOPE = (_twin(f) for f in (_limit, _pose, _chord, _arc, _slope))


def _flat(dt: np.dtype, shape: tuple[int, ...], *arrays: Any) -> list[np.ndarray]:
    return [np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=dt), shape)).reshape(-1) for a in arrays]


def _dtype(*arrays: Any) -> np.dtype:
    dt = np.result_type(*[np.asarray(a) for a in arrays])
    return dt if dt.kind == "f" else np.dtype(np.float64)


def limit(v: Any, omega: Any, robot: Any) -> tuple[np.ndarray, np.ndarray]:
    """(v, omega) limited by ``_formulas.limit_command``, broadcast to one shape."""
    dt = _dtype(v, omega)
    shape = np.broadcast_shapes(np.shape(v), np.shape(omega))
    fv, fw = _flat(dt, shape, v, omega)
    ov, ow = np.empty_like(fv), np.empty_like(fw)
    _run(_LIMIT, fv.size)(fv, fw, constants(robot, dt), ov, ow)
    return ov.reshape(shape), ow.reshape(shape)


def pose(psi: Any, gx: Any, gy: Any, robot: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(theta, margin, pitch, roll) by ``_formulas.pose_of``, broadcast to one shape."""
    dt = _dtype(psi, gx, gy)
    shape = np.broadcast_shapes(np.shape(psi), np.shape(gx), np.shape(gy))
    p, x, y = _flat(dt, shape, psi, gx, gy)
    out = [np.empty_like(p) for _ in range(4)]
    _run(_POSE, p.size)(p, x, y, constants(robot, dt), *out)
    return tuple(o.reshape(shape) for o in out)  # type: ignore[return-value]


def theta(psi: Any, gx: Any, gy: Any) -> np.ndarray:
    """The paper's tilt ``theta = |e_z|`` by ``_formulas.pose_of`` (it reads no robot
    constant), broadcast to one shape."""
    return pose(psi, gx, gy, _UNIT)[0]


def chord_factor(dpsi: Any) -> np.ndarray:
    """sin(dpsi / 2) / (dpsi / 2), 1 at 0: chord over arc length of a turn by ``dpsi``."""
    dt = _dtype(dpsi)
    shape = np.shape(dpsi)
    (d,) = _flat(dt, shape, dpsi)
    out = np.empty_like(d)
    _run(_CHORD, d.size)(d, constants(_UNIT, dt), out)
    return out.reshape(shape)


def arc(x: Any, y: Any, psi: Any, length: Any, dpsi: Any) -> tuple[np.ndarray, np.ndarray]:
    """End point of a planar arc of ``length`` from (x, y) heading ``psi``, turning by
    ``dpsi`` (exact, any dpsi)."""
    dt = _dtype(x, y, psi, length, dpsi)
    shape = np.broadcast_shapes(*(np.shape(a) for a in (x, y, psi, length, dpsi)))
    fx, fy, fp, fl, fd = _flat(dt, shape, x, y, psi, length, dpsi)
    ox, oy = np.empty_like(fx), np.empty_like(fy)
    _run(_ARC, fx.size)(fx, fy, fp, fl, fd, constants(_UNIT, dt), ox, oy)
    return ox.reshape(shape), oy.reshape(shape)


def slope_factor(gx: Any, gy: Any, psi: Any) -> np.ndarray:
    """``1 / sqrt(1 + s^2)`` with s the slope along heading ``psi``: horizontal distance
    per unit of surface distance."""
    dt = _dtype(gx, gy, psi)
    shape = np.broadcast_shapes(np.shape(gx), np.shape(gy), np.shape(psi))
    x, y, p = _flat(dt, shape, gx, gy, psi)
    out = np.empty_like(p)
    _run(_SLOPE, p.size)(x, y, p, constants(_UNIT, dt), out)
    return out.reshape(shape)


class _Unit:
    """Stand-in robot for the kernels that read no robot constant (only ONE and HALF, and
    theta, which ``pose_of`` computes before any robot constant enters)."""

    v_max = omega_max = track_width = r2 = wheel_speed_max = 1.0
    cog_height = 1.0
    cog_offset = 0.0
    wheelbase = 2.0


_UNIT = _Unit()
