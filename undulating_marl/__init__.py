"""undulating_marl: multi-agent formation control of wheeled robots on undulating terrain.

The physics core (``terrain``, ``robot``, ``formation``) is pure and batched over
``(batch, robots, ...)`` arrays; environments and the scripted controller build on it.
"""

from undulating_marl.formation import Formation, make_formation
from undulating_marl.robot import RobotConfig, RobotState, SimConfig
from undulating_marl.terrain import Terrain, make_terrain

__version__ = "0.1.0"

__all__ = [
    "Formation",
    "RobotConfig",
    "RobotState",
    "SimConfig",
    "Terrain",
    "make_formation",
    "make_terrain",
    "__version__",
]
