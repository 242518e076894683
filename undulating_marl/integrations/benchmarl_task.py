"""The task suite as BenchMARL tasks: a ``TaskClass``, a ``Task`` enum and YAML configs.

BenchMARL (https://github.com/facebookresearch/BenchMARL) trains MAPPO, IPPO, MASAC, QMIX
and the rest on any task that gives it a batched TorchRL env and a few specs. Ours is
:class:`~undulating_marl.integrations.torchrl_native.FormationTorchRLEnv` (``batch_size
= [num_envs]``, one call of the batched core per step), so BenchMARL collects it without
``SerialEnv``. From Python, in the structure of BenchMARL's ``examples/running``::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from undulating_marl.integrations.benchmarl_task import UndulatingMarlTask

    task = UndulatingMarlTask.GATHER.get_from_yaml()      # our YAML, shipped in the package
    experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(),
                            seed=0, config=ExperimentConfig.get_from_yaml())
    experiment.run()

and from BenchMARL's own hydra runner (its ``benchmarl/run.py``, with our task registered
and our config folder on hydra's search path)::

    python -m undulating_marl.integrations.benchmarl_task algorithm=mappo task=undulating_marl/gather
    python -m undulating_marl.integrations.benchmarl_task algorithm=ippo task=undulating_marl/gather_steep \\
        task.split=test experiment.max_n_frames=300000

Every task of :mod:`undulating_marl.envs.tasks` is a member (``GATHER``, ``GATHER_SPARSE``, ``GATHER_ALLOC``,
``GATHER_LEAD``, ``GATHER_STEEP``, ``MISSION_LEAD``, ``MISSION_STEEP``); its YAML
(``benchmarl_conf/task/undulating_marl/<task>.yaml``) has three keys:

=============  ==========================================================================
``split``      the terrain split, ``train`` (default), ``test`` or ``real``
``max_steps``  the episode length (and BenchMARL's evaluation rollout length)
``settings``   any other :class:`~undulating_marl.core.config.EnvConfig` setting on top of
               the task's (``{n_robots: 6}``, ``{action_type: discrete}``)
=============  ==========================================================================

and one optional key, ``group_map``: ``one`` (default; one group ``robots``) or
``leader_followers`` (groups ``leader`` and ``followers``, one policy each; only where
the leader is an agent: ``task=undulating_marl/gather_lead +task.group_map=leader_followers``).

A key BenchMARL does not know is refused with a ``ValueError`` naming it, and so is a bad
setting (the same check as every other entry point).

What BenchMARL sees: one group, ``robots`` (the controlled robots: the followers, or all
ten where the leader is an agent), or ``leader`` and ``followers``; ``(robots, observation)`` as the models' input;
``state`` (``World.state``) for centralised critics such as MAPPO's; every reward term
under ``(robots, info)``, and the team's success rate logged as
``undulating_marl/success`` by :meth:`UndulatingMarlClass.log_info`. BenchMARL has no
per-agent loss mask: a robot that toppled gets reward 0 and ``done`` until its team ends,
which its losses read as an ended agent (``baselines/train_mappo_torchrl.py`` masks the
loss instead).

Versions: BenchMARL 1.5.2 pins ``torchrl<0.12``. It runs in the RLlib environment of
``make test`` (``.venv-rllib``: torchrl 0.11, extra ``benchmarl``), where
``tests/integrations/test_benchmarl.py`` trains MAPPO and IPPO for one short iteration;
the first environment keeps torchrl 0.15 and skips it.
"""

from __future__ import annotations

import enum
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

try:
    import torch
    from benchmarl.environments import Task, TaskClass, task_config_registry
    from benchmarl.environments import tasks as _benchmarl_tasks
    from benchmarl.utils import _read_yaml_config
    from tensordict import TensorDictBase
    from torchrl.data import Composite
    from torchrl.envs import EnvBase
except ImportError as exc:  # pragma: no cover - exercised without the extra
    raise ImportError("the BenchMARL task needs benchmarl: pip install torch==2.13.0 && "
                      "pip install 'undulating_marl[benchmarl]'") from exc

from undulating_marl.envs import tasks as _tasks
from undulating_marl.integrations.torchrl_native import GROUP_MAPS

__all__ = ["UndulatingMarlClass", "UndulatingMarlTask", "CONF_DIR", "register", "main"]

#: The folder that holds ``task/undulating_marl/<task>.yaml`` (hydra's search path entry).
CONF_DIR = Path(__file__).with_name("benchmarl_conf")
ENV_NAME = "undulating_marl"
_KEYS = ("split", "max_steps", "settings", "group_map")


def _settings(name: str, config: dict[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(config) - set(_KEYS))
    if unknown:
        raise ValueError(f"undulating_marl/{name}: unknown task config key(s) {unknown}; known: {list(_KEYS)}")
    extra = dict(config.get("settings") or {})
    max_steps = config.get("max_steps")
    if max_steps is not None:
        if "max_cycles" in extra:
            raise ValueError(f"undulating_marl/{name}: give the episode length as max_steps or as "
                             "settings.max_cycles, not both")
        extra["max_cycles"] = max_steps
    return _tasks.task_settings(name, config.get("split", "train"), **extra)


class UndulatingMarlClass(TaskClass):
    """How BenchMARL builds one of our tasks: the native batched TorchRL env."""

    def __init__(self, name: str, config: dict[str, Any] | None):
        super().__init__(name, config)
        self.settings = _settings(name.lower(), self.config)  # a bad config fails here, named
        group_map = self.config.get("group_map") or "one"
        if group_map not in GROUP_MAPS:
            raise ValueError(f"undulating_marl/{name.lower()}: group_map must be one of {GROUP_MAPS}, "
                             f"got {group_map!r}")
        if group_map == "leader_followers" and self.settings.get("controlled") != "all":
            raise ValueError(f"undulating_marl/{name.lower()}: group_map 'leader_followers' needs a task whose "
                             "leader is an agent (gather_lead, mission_lead, mission_steep)")

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        from undulating_marl.integrations.torchrl_native import FormationTorchRLEnv

        settings = dict(self.settings)
        settings["action_type"] = "continuous" if continuous_actions else "discrete"
        group_map = self.config.get("group_map") or "one"
        return lambda: FormationTorchRLEnv(num_envs=num_envs, device=device, seed=seed, group_map=group_map,
                                           **settings)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(env.config.max_cycles)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {g: [f"robot_{c}" for c in cols] for g, cols in env.groups.items()}

    @staticmethod
    def _without(env: EnvBase, *group_keys: str) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        for key in ("state", "info", *((g, k) for g in env.groups for k in group_keys)):
            del spec[key]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._without(env, "info", "mask")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return self._without(env, "observation", "mask")

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return ENV_NAME

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """The success rate of the episodes that ended in ``batch`` (NaN-free: 0 where none)."""
        nxt = batch.get("next")
        done = nxt.get("done").squeeze(-1)
        if not bool(done.any()):
            return {}
        groups = [k for k in nxt.keys() if isinstance(k, str) and (k, "info", "success") in nxt.keys(True)]
        success = torch.cat([nxt.get((g, "info", "success")) for g in groups], dim=-1).amax(-1)
        return {"undulating_marl/success": float(success[done].float().mean())}


class UndulatingMarlTask(Task):
    """The task suite (:mod:`undulating_marl.envs.tasks`) as a BenchMARL task enum."""

    GATHER = None
    GATHER_SPARSE = None
    GATHER_ALLOC = None
    GATHER_LEAD = None
    GATHER_STEEP = None
    MISSION_LEAD = None
    MISSION_STEEP = None

    @staticmethod
    def associated_class() -> type[TaskClass]:
        return UndulatingMarlClass

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """This task with its config from ``path``, by default our packaged YAML."""
        if path is None:
            path = str(CONF_DIR / "task" / ENV_NAME / f"{self.name.lower()}.yaml")
        return self.get_task(config=_read_yaml_config(path))


def register() -> None:
    """Make ``task=undulating_marl/<task>`` known to BenchMARL's hydra loader (idempotent)."""
    if UndulatingMarlTask not in _benchmarl_tasks:
        _benchmarl_tasks.append(UndulatingMarlTask)
    for task in UndulatingMarlTask:
        task_config_registry[f"{ENV_NAME}/{task.name.lower()}"] = task


def main(argv: list[str] | None = None) -> None:
    """BenchMARL's own hydra runner (``benchmarl/run.py``) with our tasks registered and
    our config folder on hydra's search path; arguments are hydra overrides."""
    from benchmarl.run import hydra_experiment

    register()
    args = list(sys.argv[1:] if argv is None else argv)
    if not any(a.startswith("hydra.searchpath") for a in args):
        args.append(f"hydra.searchpath=[file://{CONF_DIR}]")
    sys.argv = [sys.argv[0], *args]
    hydra_experiment()


# The enum members must match the suite; a task added there without one here fails loudly.
# (Where benchmarl is a stand-in, as in the docs build's autodoc mocks, the class is no enum.)
_missing = (sorted(set(_tasks.TASKS) - {t.name.lower() for t in UndulatingMarlTask})
            if isinstance(UndulatingMarlTask, enum.EnumMeta) else [])
if _missing:  # pragma: no cover - a guard for the next task added to the suite
    raise RuntimeError(f"UndulatingMarlTask lacks the suite's task(s) {_missing}")

if __name__ == "__main__":
    main()
