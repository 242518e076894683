"""The robot-model interface and its registry (see :mod:`undulating_marl.core.robots`)."""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from undulating_marl.core.robot import RobotConfig

__all__ = ["RobotModel", "ROBOT_MODELS", "robot_model", "make_robot_model"]

#: name -> model class, filled by ``@robot_model``.
ROBOT_MODELS: dict[str, type[RobotModel]] = {}


class RobotModel(abc.ABC):
    """Maps the policy's actions to motion commands and back.

    ``commands(a, robot)`` takes actions (..., 2), already clipped to [-1, 1], and
    returns ``(v, omega)`` in m/s and rad/s in the actions' dtype; the core then applies
    the robot's limits. ``actions(v, omega, robot)`` is its inverse, used by scripted
    policies that compute physical commands; it may return values outside [-1, 1]
    (the caller clips).
    """

    name: ClassVar[str]
    #: What the two action entries mean, for documentation and the env's docstring.
    action_meaning: ClassVar[tuple[str, str]]

    @abc.abstractmethod
    def commands(self, a: np.ndarray, robot: RobotConfig) -> tuple[np.ndarray, np.ndarray]:
        """(v, omega) from clipped actions (..., 2)."""

    @abc.abstractmethod
    def actions(self, v: np.ndarray, omega: np.ndarray, robot: RobotConfig) -> np.ndarray:
        """Actions (..., 2) that ask for commands (v, omega) (as near as the model can)."""


def robot_model(name: str) -> Callable[[type[RobotModel]], type[RobotModel]]:
    """Class decorator: register a :class:`RobotModel` under ``name``."""
    def register(cls: type[RobotModel]) -> type[RobotModel]:
        if name in ROBOT_MODELS:
            raise ValueError(f"robot model {name!r} is registered twice")
        cls.name = name
        ROBOT_MODELS[name] = cls
        return cls

    return register


def make_robot_model(spec: Any) -> RobotModel:
    """A model from its name (default parameters) or an instance."""
    if isinstance(spec, RobotModel):
        return spec
    if isinstance(spec, str) and spec in ROBOT_MODELS:
        return ROBOT_MODELS[spec]()
    raise ValueError(f"EnvConfig.robot_model must be one of {sorted(ROBOT_MODELS)} or a RobotModel, got {spec!r}")
