"""Motion models: how a robot moves over the ground under its (v, omega) commands.

==============  ============================================================================
name            the model
==============  ============================================================================
``kinematic``   exact arcs on the ground at the commanded speed along the surface, turning
                about the robot's centre; it never slips (the paper's robot; the default)
``traction``    turns about its driven axle, and slides along its heading where friction
                cannot hold it on a slope (fitted to the MuJoCo fidelity study)
``dynamic``     a rigid body on the surface with its velocities in the state: tyre friction
                circles at the driven wheels, load transfer, free casters that swing
                downhill; it topples when a side of its support lifts
==============  ============================================================================

``RobotConfig(motion=name)`` chooses one (``RobotConfig(traction=Traction(...))`` picks
``traction`` with those settings). Every model is one file in this folder: a step
function with the signature of :data:`~undulating_marl.core.motion.base.StepFunction`,
registered with ``@motion_model("name", summary)``. It takes the robots' state as
(B, n) arrays, its :class:`~undulating_marl.core.motion.base.MotionState` (the last
commands and the slips from them) and the new commands, and returns a
:class:`~undulating_marl.core.motion.base.MotionResult`: the new state and the pose.
This package imports every module beside it, so nothing else needs to change. A model
computes its formulas through :mod:`undulating_marl.core._formulas` (limits, arcs, pose
and margin) so that the command limits and the margin mean the same in every model.
"""

from __future__ import annotations

import importlib
import pkgutil

from undulating_marl.core.motion.base import (
    MOTION_MODELS,
    MotionModel,
    MotionResult,
    MotionState,
    get_motion_model,
    motion_model,
)

__all__ = ["MOTION_MODELS", "MotionModel", "MotionResult", "MotionState", "motion_model", "get_motion_model"]

for _module in pkgutil.iter_modules(__path__):
    if _module.name != "base":
        importlib.import_module(f"{__name__}.{_module.name}")
