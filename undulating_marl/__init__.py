"""undulating_marl: multi-agent formation control of wheeled robots on undulating terrain.

The physics core (``terrain``, ``robot``, ``formation``) is pure and batched over
``(batch, robots, ...)`` arrays; environments and the scripted controller build on it.
"""

from typing import Any

from undulating_marl import formation_v1
from undulating_marl.env import FormationEnv
from undulating_marl.formation import Formation, make_formation
from undulating_marl.gym_env import ENV_ID, CentralisedFormationEnv
from undulating_marl.gym_env import register as _register_gymnasium
from undulating_marl.robot import RobotConfig, RobotState, SimConfig
from undulating_marl.terrain import Terrain, make_terrain
from undulating_marl.vector import FormationVecEnv

__version__ = "0.2.0"


def parallel_env(render_mode: str | None = None, **settings: Any) -> FormationEnv:
    """Short form of ``formation_v1.parallel_env``."""
    return formation_v1.parallel_env(render_mode=render_mode, **settings)


_register_gymnasium()  # gymnasium.make("UndulatingFormation-v0") after import

__all__ = [
    "FormationEnv",
    "FormationVecEnv",
    "CentralisedFormationEnv",
    "ENV_ID",
    "formation_v1",
    "parallel_env",
    "Formation",
    "RobotConfig",
    "RobotState",
    "SimConfig",
    "Terrain",
    "make_formation",
    "make_terrain",
    "__version__",
]
