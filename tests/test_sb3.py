"""The SB3 VecEnv (parameter sharing), PPO's seeding on it, SuperSuit compatibility,
and the training baseline end to end."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.policies import ScriptedPolicy
from undulating_marl.sb3 import SB3VecEnv

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_slots_shapes_and_time_limit_truncation():
    env = SB3VecEnv(3, max_cycles=6, controlled="followers")
    assert env.num_envs == 3 * 9
    obs = env.reset()
    assert obs.shape == (27, env.config.obs_size) and obs.dtype == np.float32
    for _k in range(6):
        env.step_async(np.zeros((27, 2), np.float32))
        obs, rew, dones, infos = env.step_wait()
        assert rew.shape == (27,) and dones.dtype == bool
    assert dones.all()
    assert all(i["TimeLimit.truncated"] for i in infos)
    assert all(i["terminal_observation"].shape == (env.config.obs_size,) for i in infos)
    assert infos[0]["episode"]["l"] == 6
    assert set(infos[0]["terms"]) == set(um.world.REWARD_TERMS)


def test_task_completion_is_termination_not_truncation():
    env = SB3VecEnv(2, terrain="flat", max_cycles=400)
    env.reset()
    pol = ScriptedPolicy(um.parallel_env(), "paper_no_tilt")
    for _ in range(400):
        acts = pol.act_batch(env.vec.world)[:, env.cols].reshape(-1, 2)
        env.step_async(acts)
        _, _, dones, infos = env.step_wait()
        if dones.any():
            break
    k = int(np.flatnonzero(dones)[0])
    assert not infos[k]["TimeLimit.truncated"]
    assert infos[k]["final_measures"]["phase"] == 2.0


def test_ppo_seed_makes_training_reproducible():
    from stable_baselines3 import PPO

    params = []
    for _ in range(2):
        model = PPO("MlpPolicy", SB3VecEnv(2, max_cycles=20), n_steps=16, batch_size=64, n_epochs=1, seed=7)
        model.learn(2 * 10 * 16 * 2)
        params.append(np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()]))
    np.testing.assert_array_equal(params[0], params[1])


def test_supersuit_converters_still_work():
    ss = pytest.importorskip("supersuit")
    env = um.parallel_env(max_cycles=8, n_robots=4, formation="wedge", controlled="all")
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 2, num_cpus=0,
                                base_class="stable_baselines3")
    obs = vec.reset()
    assert obs.shape == (8, env.config.obs_size)
    for _ in range(9):
        obs, rew, dones, infos = vec.step(np.zeros((8, 2), np.float32))
    assert np.isfinite(obs).all() and rew.shape == (8,)


def test_training_baseline_end_to_end_and_resume(tmp_path):
    out = tmp_path / "run"
    script = os.path.join(ROOT, "baselines", "train_ppo.py")
    common = ["--num-envs", "2", "--n-steps", "16", "--n-minibatches", "2", "--n-epochs", "1",
              "--checkpoint-every", "600", "--no-progress-bar", "--env", '{"max_cycles": 20}']
    r = subprocess.run([sys.executable, script, "--total-timesteps", "1200", "--out", str(out), *common],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (out / "final_model.zip").exists() and (out / "tb").is_dir()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["seed"] == 0 and cfg["env_settings"]["controlled"] == "followers"
    ckpts = sorted((out / "checkpoints").glob("*.zip"))
    assert ckpts
    lines = (out / "learning_curve.csv").read_text().splitlines()
    assert lines[0].startswith("timesteps,")
    # refuses to overwrite a finished run, resumes from a checkpoint
    r = subprocess.run([sys.executable, script, "--total-timesteps", "1200", "--out", str(out), *common],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode != 0 and "already holds" in r.stderr
    r = subprocess.run([sys.executable, script, "--total-timesteps", "2400", "--out", str(out),
                        "--resume", str(ckpts[-1]), *common], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    from stable_baselines3 import PPO

    assert PPO.load(out / "final_model.zip").num_timesteps >= 2400
    r = subprocess.run([sys.executable, script, "--env", "[1]", "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "JSON object" in r.stderr
