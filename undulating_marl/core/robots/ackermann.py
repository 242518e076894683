"""A car-like robot: speed and steering angle, no turning on the spot."""

from __future__ import annotations

import dataclasses

import numpy as np

from undulating_marl.core._validation import check_range, set_field
from undulating_marl.core.robot import RobotConfig
from undulating_marl.core.robots.base import RobotModel, robot_model

__all__ = ["Ackermann", "MAX_STEER_LIMIT"]

#: The largest ``max_steer`` accepted (rad, about 80 degrees), well inside pi/2. Near pi/2
#: tan(delta) grows without bound, and an angle a hair below pi/2 in float64 rounds above
#: it in float32 (the env's dtype), where tan flips sign and full left lock turns right.
MAX_STEER_LIMIT = 1.4


@robot_model("ackermann")
@dataclasses.dataclass(frozen=True)
class Ackermann(RobotModel):
    """Ackermann (bicycle) steering. Action (a_v, a_steer) in [-1, 1]^2: v = a_v v_max,
    steering angle delta = a_steer max_steer (rad), yaw rate omega = v tan(delta) / L with
    L the robot's ``wheelbase``. Standing still it cannot turn; its smallest turning
    radius is L / tan(max_steer) (1.75 m for the default robot), and the yaw-rate limit
    ``omega_max`` still applies. The inverse asks for the steering that gives omega at
    speed v, and full lock toward omega at v = 0.
    """

    max_steer: float = 0.6
    """Largest steering angle (rad), in (0, :data:`MAX_STEER_LIMIT`]."""

    action_meaning = ("forward speed / v_max", "steering angle / max_steer")

    def __post_init__(self) -> None:
        steer = check_range("Ackermann", "max_steer", self.max_steer, 0.0, np.pi / 2, inclusive=False)
        if steer > MAX_STEER_LIMIT:
            raise ValueError(f"Ackermann.max_steer must be at most {MAX_STEER_LIMIT} rad (about 80 degrees; near "
                             f"pi/2 the float32 steering angle rounds past pi/2 and reverses), got {steer!r}")
        set_field(self, "max_steer", steer)

    def min_turning_radius(self, robot: RobotConfig) -> float:
        return float(robot.wheelbase / np.tan(self.max_steer))

    def commands(self, a: np.ndarray, robot: RobotConfig) -> tuple[np.ndarray, np.ndarray]:
        dt = a.dtype.type
        v = a[..., 0] * robot.v_max
        omega = v * np.tan(a[..., 1] * dt(self.max_steer)) * dt(1.0 / robot.wheelbase)
        return v, omega

    def actions(self, v: np.ndarray, omega: np.ndarray, robot: RobotConfig) -> np.ndarray:
        forward = np.where(v < 0, -1.0, 1.0)
        delta = np.arctan2(omega * robot.wheelbase * forward, np.abs(v))
        return np.stack([v / robot.v_max, delta / self.max_steer], axis=-1)
