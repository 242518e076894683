"""BenchMARL: our tasks as a BenchMARL TaskClass/Task enum with YAML configs; MAPPO from
BenchMARL's Python API and IPPO from its own hydra runner each train one short iteration.
Runs where the `benchmarl` extra is installed (CI's second environment, torchrl 0.11)."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("benchmarl.experiment")

import yaml  # noqa: E402  (hydra's dependency)
from benchmarl.algorithms import MappoConfig  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models.mlp import MlpConfig  # noqa: E402

from undulating_marl.envs import tasks  # noqa: E402
from undulating_marl.integrations import benchmarl_task as bt  # noqa: E402

SHORT = {"max_n_iters": 2, "on_policy_collected_frames_per_batch": 400, "on_policy_n_envs_per_worker": 4,
         "on_policy_minibatch_size": 200, "on_policy_n_minibatch_iters": 1, "evaluation_interval": 400,
         "evaluation_episodes": 2, "loggers": ["csv"], "render": False, "checkpoint_at_end": False}


def test_every_task_has_a_member_and_a_yaml_that_matches_the_suite():
    assert {t.name.lower() for t in bt.UndulatingMarlTask} == set(tasks.TASKS)
    for member in bt.UndulatingMarlTask:
        name = member.name.lower()
        raw = yaml.safe_load((bt.CONF_DIR / "task" / "undulating_marl" / f"{name}.yaml").read_text())
        assert raw == {"split": "train", "max_steps": tasks.TASKS[name].settings["max_cycles"], "settings": {}}
        task = member.get_from_yaml()
        assert task.settings == tasks.task_settings(name, "train")


def test_specs_and_group_map_are_what_benchmarl_reads():
    task = bt.UndulatingMarlTask.GATHER_LEAD.get_task({"split": "test", "max_steps": 20,
                                                        "settings": {"n_robots": 4, "formation": "wedge"}})
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=0, device="cpu")()
    assert env.batch_size == (3,)
    assert task.group_map(env) == {"robots": ["robot_0", "robot_1", "robot_2", "robot_3"]}
    assert task.max_steps(env) == 20
    assert set(task.observation_spec(env).keys(True, True)) == {("robots", "observation")}
    info = set(task.info_spec(env).keys(True, True))
    assert ("robots", "info", "success") in info and ("robots", "observation") not in info
    assert set(task.state_spec(env).keys()) == {"state"}
    assert ("robots", "action") in task.action_spec(env).keys(True, True)
    discrete = task.get_env_fun(num_envs=2, continuous_actions=False, seed=0, device="cpu")()
    assert discrete.config.action_type == "discrete"
    assert env.config.terrain == "test"


def test_leader_and_followers_as_two_groups_train_with_one_policy_each(tmp_path):
    task = bt.UndulatingMarlTask.GATHER_LEAD.get_task({"max_steps": 30, "group_map": "leader_followers"})
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    assert task.group_map(env) == {"leader": ["robot_0"], "followers": [f"robot_{i}" for i in range(1, 10)]}
    assert set(task.observation_spec(env).keys(True, True)) == {("leader", "observation"),
                                                               ("followers", "observation")}
    cfg = ExperimentConfig.get_from_yaml()
    for k, v in {**SHORT, "max_n_iters": 1, "evaluation": False, "share_policy_params": True}.items():
        setattr(cfg, k, v)
    cfg.save_folder = str(tmp_path)
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    exp.run()
    assert set(exp.group_map) == {"leader", "followers"}
    assert len(_scalar(tmp_path, "train_leader_loss_objective")) == 1
    assert len(_scalar(tmp_path, "train_followers_loss_objective")) == 1


def test_bad_task_configs_are_refused_by_name():
    with pytest.raises(ValueError, match="max_step"):
        bt.UndulatingMarlTask.GATHER.get_task({"split": "train", "max_step": 10})
    with pytest.raises(ValueError, match="split"):
        bt.UndulatingMarlTask.GATHER.get_task({"split": "validation"})
    with pytest.raises(ValueError, match="n_robots"):
        bt.UndulatingMarlTask.GATHER.get_task({"settings": {"n_robots": 0}})
    with pytest.raises(ValueError, match="group_map must be one of"):
        bt.UndulatingMarlTask.GATHER_LEAD.get_task({"group_map": "pairs"})
    with pytest.raises(ValueError, match="leader is an agent"):
        bt.UndulatingMarlTask.GATHER.get_task({"group_map": "leader_followers"})
    with pytest.raises(ValueError, match="not both"):
        bt.UndulatingMarlTask.GATHER.get_task({"max_steps": 10, "settings": {"max_cycles": 20}})


def _scalar(folder: Path, name: str) -> list[float]:
    (path,) = folder.rglob(f"scalars/{name}.csv")
    with path.open() as f:
        return [float(row[1]) for row in csv.reader(f)]


def test_mappo_trains_from_the_python_api(tmp_path):
    cfg = ExperimentConfig.get_from_yaml()
    for k, v in SHORT.items():
        setattr(cfg, k, v)
    cfg.save_folder = str(tmp_path)
    task = bt.UndulatingMarlTask.GATHER.get_task({"split": "train", "max_steps": 50, "settings": {}})
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    exp.run()
    assert exp.total_frames == 800
    assert len(_scalar(tmp_path, "train_robots_loss_objective")) == 2
    rewards = _scalar(tmp_path, "eval_reward_episode_reward_mean")
    assert rewards and all(r == r for r in rewards)  # evaluated, no NaN
    success = _scalar(tmp_path, "undulating_marl_success")  # our log_info: episodes of 50 steps end in a batch
    assert success and all(0.0 <= s <= 1.0 for s in success)
    # the critic read the global state (MAPPO's centralised critic), not the concatenated observations
    assert exp.algorithm.state_spec is not None


def test_ippo_trains_from_benchmarls_hydra_runner(tmp_path):
    overrides = ["algorithm=ippo", "task=undulating_marl/gather_steep", "task.max_steps=40",
                 "experiment.max_n_iters=1", "experiment.on_policy_collected_frames_per_batch=320",
                 "experiment.on_policy_n_envs_per_worker=4", "experiment.on_policy_minibatch_size=160",
                 "experiment.on_policy_n_minibatch_iters=1", "experiment.evaluation=false",
                 "experiment.loggers=[csv]", "experiment.render=false", f"hydra.run.dir={tmp_path}/run"]
    out = subprocess.run([sys.executable, "-m", "undulating_marl.integrations.benchmarl_task", *overrides],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Algorithm: ippo, Task: undulating_marl/gather_steep" in out.stdout
    assert len(_scalar(tmp_path / "run", "train_robots_loss_objective")) == 1
    bad = subprocess.run([sys.executable, "-m", "undulating_marl.integrations.benchmarl_task", "algorithm=ippo",
                          "task=undulating_marl/gather", "+task.max_step=3", f"hydra.run.dir={tmp_path}/bad"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert bad.returncode != 0 and "max_step" in bad.stderr
