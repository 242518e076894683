"""Robot models: how a policy's two action entries become motion commands.

Every robot moves by the core's one motion model (:func:`undulating_marl.core.robot.step`:
exact arcs on the ground under forward speed ``v`` and yaw rate ``omega``, within the
robot's speed, yaw-rate and wheel-speed limits). A robot model says what the two
action entries in [-1, 1] mean, turning them into ``(v, omega)``, and back again for
scripted policies, like VMAS's ``Dynamics.process_action``.

==================  ====================================================================
name                the two action entries
==================  ====================================================================
``diff_drive``      forward speed and yaw rate, as fractions of ``v_max`` and
                    ``omega_max`` (the paper's robot; the default)
``ackermann``       forward speed and steering angle, as fractions of ``v_max`` and
                    ``max_steer``: a car-like robot that cannot turn on the spot
==================  ====================================================================

A new model is one file in this folder: a frozen dataclass subclassing
:class:`~undulating_marl.core.robots.base.RobotModel`, registered with ``@robot_model("name")``. This package imports
every module beside it, so nothing else needs to change; ``EnvConfig(robot_model=...)``
takes the name or an instance.
"""

from __future__ import annotations

import importlib
import pkgutil

from undulating_marl.core.robots.base import ROBOT_MODELS, RobotModel, make_robot_model, robot_model

__all__ = ["ROBOT_MODELS", "RobotModel", "robot_model", "make_robot_model"]

for _module in pkgutil.iter_modules(__path__):
    if _module.name != "base":
        importlib.import_module(f"{__name__}.{_module.name}")
