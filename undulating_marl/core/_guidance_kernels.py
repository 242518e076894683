"""The guidance laws compiled: eq. (1) target chasing and eq. (5) speed consensus.

One kernel each, elementwise over robots (eq. 1) and per environment (eq. 5), in the
dtype of their inputs. :mod:`undulating_marl.core.guidance` wraps them; the env's
scripted leader, the ``paper`` controller and ``safe`` all call those wrappers, so each
law exists once. The numpy statement of both is ``tests/reference/numpy_routes.py``
(``tests/core/test_guidance.py`` compares them).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from undulating_marl.core._kernels import _numba, _pick, _twin

__all__ = ["chase_rate", "consensus_speeds"]


def _chase(pos: Any, psi: Any, goal: Any, sigma: Any, out: Any) -> None:  # pragma: no cover
    tiny = psi.dtype.type(1e-9)
    zero = psi.dtype.type(0.0)
    for q in _numba.prange(psi.shape[0]):
        dx = goal[q, 0] - pos[q, 0]
        dy = goal[q, 1] - pos[q, 1]
        dist = np.sqrt(dx * dx + dy * dy)
        cross = np.cos(psi[q]) * dy - np.sin(psi[q]) * dx
        out[q] = sigma * (cross / max(dist, tiny)) if dist > tiny else zero


_CHASE = _twin(_chase)


def _consensus(dist: Any, v_max: Any, d0: Any, dt: Any, out: Any) -> None:  # pragma: no cover
    bsz, n = dist.shape
    one = dist.dtype.type(1.0)
    tiny = dist.dtype.type(1e-9)
    for b in _numba.prange(bsz):
        dmax = dist.dtype.type(0.0)
        if n > 1:
            dmax = dist[b, 1]
            for i in range(2, n):
                dmax = max(dmax, dist[b, i])
        out[b, 0] = v_max / (one + dmax / d0)
        for i in range(1, n):
            out[b, i] = min(v_max * dist[b, i] / max(dmax, tiny), dist[b, i] / dt)


_CONSENSUS = _twin(_consensus)


def chase_rate(pos: np.ndarray, psi: np.ndarray, goal: np.ndarray, sigma: float) -> np.ndarray:
    """Eq. (1) turn rates, shaped and typed as ``psi`` (see ``guidance.chase_rate``)."""
    psi = np.asarray(psi)
    dt = psi.dtype if psi.dtype.kind == "f" else np.dtype(np.float64)
    shape = psi.shape

    def flat2(a: Any) -> np.ndarray:
        a = np.asarray(a)
        if a.shape != shape + (2,):
            a = np.broadcast_to(a, shape + (2,))
        return np.ascontiguousarray(a, dtype=dt).reshape(-1, 2)

    p, g = flat2(pos), flat2(goal)
    h = np.ascontiguousarray(psi, dtype=dt).reshape(-1)
    out = np.empty(h.shape, dtype=dt)
    _pick(_CHASE, h.size // 16)(p, h, g, dt.type(sigma), out)
    return out.reshape(shape)


def consensus_speeds(distances: np.ndarray, v_max: float, d0: float, dt: float) -> np.ndarray:
    """Eq. (5) speeds (B, n) in the dtype of ``distances`` (see ``guidance.consensus_speeds``)."""
    d = np.ascontiguousarray(distances)
    if d.dtype.kind != "f":
        d = d.astype(np.float64)
    out = np.empty(d.shape, dtype=d.dtype)
    t = d.dtype.type
    _pick(_CONSENSUS, d.shape[0])(d, t(v_max), t(d0), t(dt), out)
    return out
