"""The motion-model signature and its registry (see :mod:`undulating_marl.core.motion`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

__all__ = ["MotionResult", "MotionModel", "MOTION_MODELS", "motion_model", "get_motion_model"]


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
    """The model's slip speed along the heading (0 where the model has none)."""


#: The signature every motion model's step has: ``step(pos, psi, grad, distance, toppled,
#: slip, v, omega, terrain, robot, sim, active) -> MotionResult`` over (B, n) arrays
#: (``pos``, ``grad`` (B, n, 2)); ``v`` and ``omega`` the commands (broadcast to (B, n),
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
