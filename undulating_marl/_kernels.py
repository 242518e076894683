"""Compiled kernels for the sequential parts of the core, when numba is installed.

Two parts of a step do not vectorise well in numpy: the eq. (4) swap pass (each swap
changes the later comparisons, so it is a loop over pairs) and picking the k nearest
neighbours of every robot (a sort of many short rows). With the optional extra
``fast`` (``pip install "undulating_marl[fast]"``, i.e. numba) they run as compiled
loops; without it the callers in :mod:`undulating_marl.formation` and
:mod:`undulating_marl.world` take their numpy / Python routes.

The kernels give the same results as those routes, bit for bit: they do the same
float64 (or float32) operations in the same order, numba compiles without fast-math
(no reassociation, no fused multiply-add), and ``tests/test_kernels.py`` compares the
two on random cases. The one documented difference: among neighbours at exactly the
same distance, the kernel lists the lower index first, where ``np.argsort`` leaves the
order unspecified.

Set the environment variable ``UNDULATING_MARL_NO_NUMBA=1`` before import to use the
numpy routes even where numba is installed (for comparison, or to skip compilation).
Compiled code is cached on disk next to this file, so only the first import on a
machine pays the compile time (about 2 s).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

__all__ = ["HAVE_NUMBA", "swap_pass", "swap_pass_pairs", "nearest"]


def _load() -> Any:
    if os.environ.get("UNDULATING_MARL_NO_NUMBA", "") not in ("", "0"):
        return None
    try:
        import numba
    except Exception:  # not installed, or built against another numpy: use numpy
        return None
    return numba


_numba = _load()
HAVE_NUMBA: bool = _numba is not None
"""True when the compiled kernels are in use."""

if _numba is not None:

    def _jit(func: Any) -> Any:
        """Compile lazily, cached on disk where numba finds a writable place for it."""
        try:
            return _numba.njit(cache=True, nogil=True, fastmath=False)(func)
        except Exception:  # no writable cache location: compile per process instead
            return _numba.njit(cache=False, nogil=True, fastmath=False)(func)

    @_jit
    def _swap_pass(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray) -> None:  # pragma: no cover
        bsz, n = asg.shape
        d = np.empty((n, n), dtype=np.float64)
        for b in range(bsz):
            for i in range(n):
                for s in range(n):
                    dx = pos[b, i, 0] - slots[b, s, 0]
                    dy = pos[b, i, 1] - slots[b, s, 1]
                    d[i, s] = np.sqrt(dx * dx + dy * dy)
            for i in range(1, n):
                for j in range(i + 1, n):
                    ai = asg[b, i]
                    aj = asg[b, j]
                    if d[i, aj] + d[j, ai] < d[i, ai] + d[j, aj]:
                        asg[b, i] = aj
                        asg[b, j] = ai

    @_jit
    def _swap_pass_pairs(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray, pi: np.ndarray,
                         pj: np.ndarray) -> None:  # pragma: no cover
        for p in range(pi.shape[0]):
            i = pi[p]
            j = pj[p]
            x = asg[i]
            y = asg[j]
            xi, yi = pos[i, 0], pos[i, 1]
            xj, yj = pos[j, 0], pos[j, 1]
            ux, uy = slots[x, 0], slots[x, 1]
            vx, vy = slots[y, 0], slots[y, 1]
            if (np.sqrt((xi - vx) * (xi - vx) + (yi - vy) * (yi - vy))
                    + np.sqrt((xj - ux) * (xj - ux) + (yj - uy) * (yj - uy))
                    < np.sqrt((xi - ux) * (xi - ux) + (yi - uy) * (yi - uy))
                    + np.sqrt((xj - vx) * (xj - vx) + (yj - vy) * (yj - vy))):
                asg[i] = y
                asg[j] = x

    @_jit
    def _nearest(d2: np.ndarray, k: int, out: np.ndarray) -> None:  # pragma: no cover
        bsz, n, _ = d2.shape
        best = np.empty(k, dtype=d2.dtype)
        for b in range(bsz):
            for i in range(n):
                m = 0  # insertion into the k best so far, ascending; ties keep index order
                for j in range(n):
                    if j == i:
                        continue
                    v = d2[b, i, j]
                    if m == k:
                        if not v < best[k - 1]:
                            continue
                        q = k - 1  # the worst kept one drops out
                    else:
                        q = m
                        m += 1
                    while q > 0 and v < best[q - 1]:
                        best[q] = best[q - 1]
                        out[b, i, q] = out[b, i, q - 1]
                        q -= 1
                    best[q] = v
                    out[b, i, q] = j


def swap_pass(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray) -> None:
    """The eq. (4) pass over all follower pairs, in place on ``asg`` (B, n) intp, with
    distances from ``pos`` and ``slots`` (B, n, 2) float64. Compiled route only."""
    _swap_pass(np.ascontiguousarray(pos, dtype=np.float64), np.ascontiguousarray(slots, dtype=np.float64), asg)


def swap_pass_pairs(pos: np.ndarray, slots: np.ndarray, asg: np.ndarray, pi: np.ndarray,
                    pj: np.ndarray) -> None:
    """The pass over the pairs (pi[p], pj[p]) of one environment, in place on ``asg``
    (n,) intp; ``pos``, ``slots`` (n, 2) float64. Compiled route only."""
    _swap_pass_pairs(pos, slots, asg, np.ascontiguousarray(pi, dtype=np.intp), np.ascontiguousarray(pj, dtype=np.intp))


def nearest(d2: np.ndarray, k: int) -> np.ndarray:
    """(B, n, k) indices of each robot's k nearest others by ``d2`` (B, n, n), nearest
    first, ties by lower index; needs k <= n - 1. Compiled route only."""
    out = np.empty(d2.shape[:2] + (k,), dtype=np.intp)
    _nearest(np.ascontiguousarray(d2), k, out)
    return out
