"""The motion-model signature and its registry (see :mod:`undulating_marl.core.motion`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

__all__ = ["MotionState", "MotionResult", "MotionModel", "MOTION_MODELS", "motion_model", "get_motion_model",
           "check_result", "commands"]


class MotionState(NamedTuple):
    """The robots' motion as the last step left it, (B, n) arrays: the limited commands
    ``v`` and ``omega`` and the slips from them, ``slip`` (forward, m/s), ``slip_lateral``
    (left, m/s) and ``slip_yaw`` (rad/s). The body moves at ``v + slip`` forward,
    ``slip_lateral`` to its left and turns at ``omega + slip_yaw``; every slip is 0 for
    the kinematic robot, the traction model has a forward slip, the dynamic one all three."""

    v: np.ndarray
    omega: np.ndarray
    slip: np.ndarray
    slip_lateral: np.ndarray
    slip_yaw: np.ndarray


class MotionResult(NamedTuple):
    """What one motion step returns: the robots' new state and pose, each a fresh (B, n)
    array (``pos`` and ``grad`` (B, n, 2)) in the state's dtype."""

    pos: np.ndarray
    psi: np.ndarray
    """Heading, wrapped to [-pi, pi)."""
    z: np.ndarray
    """Height of the ground under the robot's centre."""
    grad: np.ndarray
    """The ground's gradient there."""
    v: np.ndarray
    """The commanded forward speed after the robot's limits (0 for a robot held still)."""
    omega: np.ndarray
    """The commanded yaw rate after the robot's limits."""
    distance: np.ndarray
    """Distance travelled along the surface since reset."""
    toppled: np.ndarray
    """Toppled before, or the margin below 0 now."""
    out_of_bounds: np.ndarray
    """Held at the terrain's border during this step."""
    pitch: np.ndarray
    roll: np.ndarray
    theta: np.ndarray
    margin: np.ndarray
    slip: np.ndarray
    """The body's speed along its heading beyond ``v`` (0 where the model has none)."""
    slip_lateral: np.ndarray
    """The body's speed to its left (0 where the model has none)."""
    slip_yaw: np.ndarray
    """The body's yaw rate beyond ``omega`` (0 where the model has none)."""


#: The signature every motion model's step has: ``step(pos, psi, grad, distance, toppled,
#: motion, v, omega, terrain, robot, sim, active) -> MotionResult`` over (B, n) arrays
#: (``pos``, ``grad`` (B, n, 2)); ``motion`` a :class:`MotionState` (the last step's
#: commands and slips); ``v`` and ``omega`` the new commands (broadcast to (B, n),
#: in the state's dtype, not yet limited); ``active`` None or a (B, n) bool array of the
#: robots that may move; ``robot`` a ``RobotConfig``, ``sim`` a ``SimConfig``.
StepFunction = Callable[..., MotionResult]


@dataclasses.dataclass(frozen=True)
class MotionModel:
    """A registered motion model: its ``name`` (``RobotConfig.motion``), its ``step``
    (the signature above) and a one-line ``summary`` for the docs."""

    name: str
    step: StepFunction
    summary: str


#: name -> model, filled by ``@motion_model``.
MOTION_MODELS: dict[str, MotionModel] = {}


def motion_model(name: str, summary: str) -> Callable[[StepFunction], StepFunction]:
    """Decorator: register a step function (the signature above) as the motion model
    ``name``, chosen by ``RobotConfig(motion=name)``. The results of a model defined
    outside this package are checked at every step (:func:`check_result`)."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"motion_model: the name must be a Python identifier (a string), got {name!r}")
    if not isinstance(summary, str):
        raise ValueError(f"motion_model {name!r}: the summary must be a string, got {summary!r}")

    def register(step: StepFunction) -> StepFunction:
        if not callable(step):
            raise ValueError(f"motion_model {name!r} decorates {step!r}, which is not callable")
        if name in MOTION_MODELS:
            raise ValueError(f"motion model {name!r} is registered twice")
        MOTION_MODELS[name] = MotionModel(name=name, step=step, summary=summary)
        return step

    return register


def built_in(model: MotionModel) -> bool:
    """Whether ``model`` is one of this package's (whose results are not checked)."""
    return getattr(model.step, "__module__", "").startswith("undulating_marl.core.motion.")


def check_result(model: MotionModel, out: Any, shape: tuple[int, ...], dtype: np.dtype) -> MotionResult:
    """``out`` as a :class:`MotionResult` of (B, n) arrays (``pos``, ``grad`` (B, n, 2)) in
    ``dtype`` (bool flags), every number finite; a ``ValueError`` naming the model and the
    field otherwise."""
    if not isinstance(out, tuple) or len(out) != len(MotionResult._fields):
        raise ValueError(f"motion model {model.name!r} must return a MotionResult of {len(MotionResult._fields)} "
                         f"arrays, got {type(out).__name__}"
                         + (f" of {len(out)}" if isinstance(out, tuple) else ""))
    fixed = []
    for field, a in zip(MotionResult._fields, out, strict=True):
        a = np.asarray(a)
        want = shape + (2,) if field in ("pos", "grad") else shape
        if a.shape != want:
            raise ValueError(f"motion model {model.name!r} returned {field} of shape {a.shape}, expected {want}")
        if field in ("toppled", "out_of_bounds"):
            if a.dtype != bool:
                raise ValueError(f"motion model {model.name!r} returned {field} of dtype {a.dtype}, expected bool")
        else:
            if a.dtype.kind != "f":
                raise ValueError(f"motion model {model.name!r} returned {field} of dtype {a.dtype}, expected {dtype}")
            if not np.isfinite(a).all():
                raise ValueError(f"motion model {model.name!r} returned a non-finite {field}")
            a = a.astype(dtype, copy=False)
        fixed.append(a)
    return MotionResult(*fixed)


def commands(v: Any, omega: Any, toppled: np.ndarray, active: Any, sim: Any,
             dtype: np.dtype) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every model's first step: the new commands broadcast to the state's (B, n) shape in
    its dtype (not yet limited), ``ValueError`` where one is not finite, and which robots
    are held still (``active`` False, or toppled under ``sim.freeze_toppled``)."""
    shape = toppled.shape
    v = np.asarray(v, dtype=dtype)
    omega = np.asarray(omega, dtype=dtype)
    if v.shape != shape:
        v = np.broadcast_to(v, shape)
    if omega.shape != shape:
        omega = np.broadcast_to(omega, shape)
    if not (np.isfinite(v).all() and np.isfinite(omega).all()):
        raise ValueError("commands v and omega must be finite (got NaN or inf)")
    if active is None:
        stop = toppled if sim.freeze_toppled else np.zeros(shape, dtype=bool)
    else:
        moving = np.asarray(active, dtype=bool)
        if moving.shape != shape:
            moving = np.broadcast_to(moving, shape)
        stop = (~moving | toppled) if sim.freeze_toppled else ~moving
    return v, omega, stop


def get_motion_model(name: Any) -> MotionModel:
    """The registered model ``name``; ``ValueError`` naming the known ones otherwise."""
    try:
        return MOTION_MODELS[name]
    except (KeyError, TypeError):
        raise ValueError(f"RobotConfig.motion must be one of {sorted(MOTION_MODELS)}, got {name!r}") from None
