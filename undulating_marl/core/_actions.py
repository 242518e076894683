"""Validation of batched action arrays, shared by every array-level entry point.

The vector env, the SB3 adapter and the Gymnasium env take actions as arrays; each
calls :func:`check_continuous` or :func:`check_discrete` with the shape it expects and a
function that names an element (``"env 0 robot_3"``, ``"slot 5 (env 0, robot_6)"``), so
that a bad action raises ``ValueError`` naming the culprit, the expected shape and the
bad value, before any state changes. (The PettingZoo env checks its action dict itself
and names agents.)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["check_continuous", "check_discrete"]


def _where(mask: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(mask)[0])


def check_continuous(actions: Any, shape: tuple[int, ...], name_of: Callable[[tuple[int, ...]], str]
                     ) -> np.ndarray:
    """``actions`` as a float32 array of ``shape`` (last axis: v, omega), every value
    finite; values outside [-1, 1] are left for the core to clip."""
    try:
        a = np.asarray(actions, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"actions must be a numeric array of shape {shape}, got {type(actions).__name__}") from exc
    if a.shape != shape:
        raise ValueError(f"actions must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():  # one pass; the per-robot reduction only to name the culprit
        idx = _where(~np.isfinite(a).all(axis=-1))
        raise ValueError(f"action of {name_of(idx)} is not finite: {a[idx].tolist()}")
    return a


def check_discrete(actions: Any, shape: tuple[int, ...], n: int, name_of: Callable[[tuple[int, ...]], str],
                   accept: tuple[tuple[int, ...], ...] = ()) -> np.ndarray:
    """``actions`` as an ``intp`` array of ``shape``, every value a whole number in
    [0, n). Float arrays are accepted where they hold whole numbers (some libraries hand
    integer actions as floats); 3.7, NaN or inf are refused, never truncated. ``accept``
    lists other shapes that hold the same elements (e.g. (k, 1) for (k,))."""
    a = np.asarray(actions)
    if a.shape != shape:
        if a.shape in accept:
            a = a.reshape(shape)
        else:
            raise ValueError(f"actions must have shape {shape} (one integer in [0, {n}) each), got {a.shape}")
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a)
        if bad.any():
            idx = _where(bad)
            raise ValueError(f"action of {name_of(idx)} must be an integer in [0, {n}), got {float(a[idx])}")
        frac = a != np.round(a)
        if frac.any():
            idx = _where(frac)
            raise ValueError(f"action of {name_of(idx)} must be a whole number in [0, {n}), got {float(a[idx])!r}")
    elif a.dtype.kind not in "iu":
        raise ValueError(f"actions must be integers in [0, {n}), got an array of {a.dtype}")
    out_of_range = (a < 0) | (a >= n)
    if out_of_range.any():
        idx = _where(out_of_range)
        value = a[idx].item()
        raise ValueError(f"action of {name_of(idx)} must be in [0, {n}), got {value:g}" if isinstance(value, float)
                         else f"action of {name_of(idx)} must be in [0, {n}), got {value}")
    return a.astype(np.intp, copy=False)
