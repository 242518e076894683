"""Validation helpers shared by every config dataclass.

Every public config is a frozen dataclass that calls these from ``__post_init__`` so
that a bad value raises ``ValueError`` naming the field and the value, at construction
time, never deep inside numpy later.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

#: Largest magnitude any real setting may have. The simulation runs in float32 by
#: default (largest finite value 3.4e38); squares and products of settings up to 1e9
#: stay finite, so a setting past this fails here, named, instead of as a NaN later.
MAX_ABS = 1e9
#: Smallest value a positive setting may have (its inverse and square stay finite).
MIN_POSITIVE = 1e-9
#: Largest height or amplitude of a terrain (m); real DEMs stay below 1e4.
MAX_HEIGHT = 1e5
#: Largest length scale (m) of a terrain feature.
MAX_LENGTH = MAX_ABS
#: Largest side of a procedural grid (4097^2 float64 samples are 134 MB).
MAX_RESOLUTION = 4097


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, bool
    )


def check_real(owner: str, name: str, value: Any) -> float:
    """Require a finite real number; return it as ``float``."""
    if not _is_real(value):
        raise ValueError(f"{owner}.{name} must be a real number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:  # an int beyond float's range (2**2000)
        raise ValueError(f"{owner}.{name} must be within ±{MAX_ABS:g}, got an integer of "
                         f"{int(value).bit_length()} bits") from None
    if not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    if abs(value) > MAX_ABS:
        raise ValueError(f"{owner}.{name} must be within ±{MAX_ABS:g} (larger values overflow the float32 "
                         f"simulation), got {value!r}")
    return value


def check_positive(owner: str, name: str, value: Any, maximum: float | None = None) -> float:
    """Require a finite number > 0 (at least :data:`MIN_POSITIVE`), optionally <= maximum."""
    value = check_real(owner, name, value)
    if value <= 0.0:
        raise ValueError(f"{owner}.{name} must be > 0, got {value!r}")
    if value < MIN_POSITIVE:
        raise ValueError(f"{owner}.{name} must be at least {MIN_POSITIVE:g} (its inverse must stay finite in "
                         f"float32), got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{owner}.{name} must be <= {maximum:g}, got {value!r}")
    return value


def check_non_negative(owner: str, name: str, value: Any) -> float:
    """Require a finite number >= 0."""
    value = check_real(owner, name, value)
    if value < 0.0:
        raise ValueError(f"{owner}.{name} must be >= 0, got {value!r}")
    return value


def check_range(
    owner: str, name: str, value: Any, low: float, high: float, *, inclusive: bool = True
) -> float:
    """Require a finite number in [low, high] (or (low, high) when not inclusive)."""
    value = check_real(owner, name, value)
    ok = low <= value <= high if inclusive else low < value < high
    if not ok:
        br = "[]" if inclusive else "()"
        raise ValueError(
            f"{owner}.{name} must be in {br[0]}{low}, {high}{br[1]}, got {value!r}"
        )
    return value


def check_int(owner: str, name: str, value: Any, minimum: int | None = None,
              maximum: int | None = None) -> int:
    """Require an integer (not a bool), optionally in [minimum, maximum]."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{owner}.{name} must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{owner}.{name} must be >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{owner}.{name} must be <= {maximum} (a sane upper bound on a size), got {value!r}")
    return value


def check_choice(owner: str, name: str, value: Any, choices: Iterable[str]) -> str:
    """Require one of a fixed set of strings."""
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"{owner}.{name} must be one of {choices}, got {value!r}")
    return value


def check_bool(owner: str, name: str, value: Any) -> bool:
    """Require a real bool (numpy bools accepted)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{owner}.{name} must be a bool, got {value!r}")
    return bool(value)


def check_array(
    owner: str,
    name: str,
    value: Any,
    *,
    ndim: int | None = None,
    shape: tuple[int | None, ...] | None = None,
    finite: bool = True,
) -> np.ndarray:
    """Convert to a float64 array and check its dimensions, shape and finiteness."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{owner}.{name} must be numeric, got {value!r}") from exc
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(
            f"{owner}.{name} must have {ndim} dimension(s), got shape {arr.shape}"
        )
    if shape is not None:
        if len(shape) != arr.ndim or any(
            s is not None and s != a for s, a in zip(shape, arr.shape, strict=False)
        ):
            want = tuple("any" if s is None else s for s in shape)
            raise ValueError(f"{owner}.{name} must have shape {want}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} must be finite (no NaN or inf)")
    if finite and arr.size and float(np.max(np.abs(arr))) > MAX_ABS:
        raise ValueError(f"{owner}.{name} must be within ±{MAX_ABS:g} (larger values overflow the float32 "
                         "simulation)")
    arr.setflags(write=False)
    return arr


def set_field(obj: Any, name: str, value: Any) -> None:
    """Set a field on a frozen dataclass during ``__post_init__`` normalisation."""
    object.__setattr__(obj, name, value)


def from_mapping(cls: type[T], mapping: Mapping[str, Any] | None, **overrides: Any) -> T:
    """Build a config dataclass from a mapping, refusing unknown keys by name.

    ``dataclasses`` would raise ``TypeError`` for an unknown keyword; we raise
    ``ValueError`` listing the unknown and the accepted names, which is what a user
    who misspelled a setting needs to see.
    """
    values: dict[str, Any] = dict(mapping or {})
    values.update(overrides)
    known = {f.name for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(
            f"unknown {cls.__name__} setting(s) {unknown}; accepted: {sorted(known)}"
        )
    return cls(**values)


def check_field_indices(option: str, value: Any, count: int, n_fields: int) -> np.ndarray:
    """``count`` field indices of a bank of ``n_fields`` from a reset option (named
    ``option`` in every error): integers only (not bools, floats such as 1.7, strings,
    NaN or inf), each in [0, n_fields). Returns them as int64 (count,)."""
    if isinstance(value, np.ma.MaskedArray) and np.ma.count_masked(value):
        raise ValueError(f"reset option {option!r} holds masked entries: give plain field indices")
    if value is None or isinstance(value, (dict, set, str, bytes)):
        raise ValueError(f"reset option {option!r} must be a field index or a sequence of them, got {value!r}")
    try:
        arr = np.asarray(value, dtype=object)
    except ValueError as exc:  # a ragged nested list
        raise ValueError(f"reset option {option!r} must be a flat sequence of field indices, got {value!r}") from exc
    if arr.ndim > 1:
        raise ValueError(f"reset option {option!r} must be a flat sequence of field indices, got shape {arr.shape}")
    items = [arr.item()] if arr.ndim == 0 else arr.tolist()
    if arr.ndim == 0 and count != 1:
        raise ValueError(f"reset option {option!r} must hold {count} field indices, one per environment, "
                         f"got one: {value!r}")
    if len(items) != count:
        raise ValueError(f"reset option {option!r} must hold {count} field index(es), one per environment, "
                         f"got {len(items)}")
    out = np.empty(count, np.int64)
    for i, v in enumerate(items):
        if hasattr(v, "item") and getattr(v, "ndim", None) == 0 and not isinstance(v, (int, np.integer)):
            v = v.item()  # a 0-d array or tensor of an integer
        if isinstance(v, np.ndarray) or (hasattr(v, "shape") and not isinstance(v, np.generic)):
            raise ValueError(f"reset option {option!r} must be a flat sequence of field indices, got {value!r}")
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"reset option {option!r}: field indices must be integers, got {v!r}"
                             f"{f' at position {i}' if count > 1 else ''}")
        if not 0 <= int(v) < n_fields:
            raise ValueError(f"reset option {option!r}: field index {int(v)} is outside [0, {n_fields})")
        out[i] = int(v)
    return out


def user_stacklevel() -> int:
    """The ``stacklevel`` for ``warnings.warn`` called here that names the first frame
    outside this package: the user's line that caused the warning."""
    import sys

    frame, level = sys._getframe(1), 1
    # by module name, not file: dataclasses' generated __init__ runs with its module's globals;
    # the libraries that build our envs for the user (gymnasium.make, TorchRL, ...) are skipped too
    while frame is not None and str(frame.f_globals.get("__name__", "")).split(".")[0] in _LIBRARY_PACKAGES:
        frame, level = frame.f_back, level + 1
        # warnings.warn itself passes over the import system's frames (a warning raised while a
        # module is imported): they take no level
        while frame is not None and "importlib" in frame.f_code.co_filename and "_bootstrap" in frame.f_code.co_filename:
            frame = frame.f_back
    return level


_LIBRARY_PACKAGES = frozenset({"undulating_marl", "gymnasium", "pettingzoo", "torchrl", "tensordict", "torch",
                               "stable_baselines3", "supersuit", "ray", "benchmarl", "hydra", "importlib"})
