"""The motion-model signature and its registry (see :mod:`undulating_marl.core.motion`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

__all__ = ["MotionState", "MotionResult", "MotionModel", "MOTION_MODELS", "motion_model", "get_motion_model"]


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
    ``name``, chosen by ``RobotConfig(motion=name)``."""
    def register(step: StepFunction) -> StepFunction:
        if name in MOTION_MODELS:
            raise ValueError(f"motion model {name!r} is registered twice")
        MOTION_MODELS[name] = MotionModel(name=name, step=step, summary=summary)
        return step

    return register


def get_motion_model(name: Any) -> MotionModel:
    """The registered model ``name``; ``ValueError`` naming the known ones otherwise."""
    try:
        return MOTION_MODELS[name]
    except (KeyError, TypeError):
        raise ValueError(f"RobotConfig.motion must be one of {sorted(MOTION_MODELS)}, got {name!r}") from None
