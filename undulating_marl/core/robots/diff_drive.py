"""The paper's robot: differential drive, the two actions are speed and yaw rate."""

from __future__ import annotations

import dataclasses

import numpy as np

from undulating_marl.core.robot import RobotConfig
from undulating_marl.core.robots.base import RobotModel, robot_model

__all__ = ["DiffDrive"]


@robot_model("diff_drive")
@dataclasses.dataclass(frozen=True)
class DiffDrive(RobotModel):
    """Action (a_v, a_omega) in [-1, 1]^2: v = a_v v_max, omega = a_omega omega_max. Two
    driven wheels on one axle: it turns on the spot, and the wheel-speed limit scales
    both commands down together (``robot.limit_commands``)."""

    action_meaning = ("forward speed / v_max", "yaw rate / omega_max")

    def commands(self, a: np.ndarray, robot: RobotConfig) -> tuple[np.ndarray, np.ndarray]:
        return a[..., 0] * robot.v_max, a[..., 1] * robot.omega_max

    def actions(self, v: np.ndarray, omega: np.ndarray, robot: RobotConfig) -> np.ndarray:
        return np.stack([v / robot.v_max, omega / robot.omega_max], axis=-1)
