"""undulating_marl: multi-agent formation control of wheeled robots on undulating terrain.

The package is in layers, each importing only from those below it:

=====================  ==============================================================
``core/``              terrain, robot (motion, pose) and ``robots/`` (models), formation,
                       task, guidance laws, reward terms, observation layout, the
                       batched ``world``, spaces: pure and batched over (B, n, ...)
``envs/``              the PettingZoo env (``parallel_env.py``, ``formation_v3.py``), the
                       vector env, the SB3 VecEnv, the Gymnasium env, wrappers,
                       named tasks (``tasks.py``), rendering
``policies/``          the paper's scripted controller, its variants and the policy classes
``integrations/``      Ray RLlib and TorchRL (optional extras)
``tools/``             evaluation (measures, reports), the check battery, seed sets, CLI
=====================  ==============================================================

The names most users need are here: ``parallel_env``, ``formation_v3``,
``FormationVecEnv``, ``EnvConfig``, ``make_task``, ``task_settings``, ...
"""

from typing import Any

from undulating_marl.core.formation import Formation, make_formation
from undulating_marl.core.robot import RobotConfig, RobotState, SimConfig
from undulating_marl.core.terrain import Terrain, make_terrain
from undulating_marl.core.world import EnvConfig
from undulating_marl.envs import formation_v3
from undulating_marl.envs.gymnasium_env import ENV_ID, CentralisedFormationEnv
from undulating_marl.envs.gymnasium_env import register as _register_gymnasium
from undulating_marl.envs.parallel_env import FormationEnv
from undulating_marl.envs.tasks import make_task, task_settings
from undulating_marl.envs.vector import FormationVecEnv

__version__ = "0.10.0"


def parallel_env(render_mode: str | None = None, **settings: Any) -> FormationEnv:
    """Short form of ``formation_v3.parallel_env``."""
    return formation_v3.parallel_env(render_mode=render_mode, **settings)


_register_gymnasium()  # gymnasium.make("UndulatingFormation-v3") after import

__all__ = [
    "EnvConfig",
    "FormationEnv",
    "FormationVecEnv",
    "CentralisedFormationEnv",
    "ENV_ID",
    "formation_v3",
    "parallel_env",
    "make_task",
    "task_settings",
    "Formation",
    "RobotConfig",
    "RobotState",
    "SimConfig",
    "Terrain",
    "make_formation",
    "make_terrain",
    "__version__",
]
