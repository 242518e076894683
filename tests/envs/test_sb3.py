"""The SB3 VecEnv (parameter sharing), PPO's seeding on it, SuperSuit compatibility,
and the training baseline end to end."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.envs.sb3 import SB3VecEnv
from undulating_marl.policies.policies import ScriptedPolicy

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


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
    assert set(infos[0]["terms"]) == set(um.core.rewards.REWARD_TERMS)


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


def test_attribute_and_method_calls_address_slots():
    env = SB3VecEnv(3, max_cycles=10)  # 3 envs x 9 followers = 27 slots
    assert env.get_attr("num_envs") == [3] * 27
    assert env.get_attr("num_envs", indices=[0, 26]) == [3, 3]
    assert env.get_attr("slot", indices=[0, 9, 26]) == [(0, 1), (1, 1), (2, 9)]
    with pytest.raises(IndexError, match="27 slots"):
        env.get_attr("num_envs", indices=[27])
    with pytest.raises(ValueError, match="all slots"):
        env.set_attr("render_mode", None, indices=[0])
    env.set_attr("render_mode", None)
    with pytest.raises(ValueError, match="all slots"):
        env.env_method("state", indices=[1, 2])
    states = env.env_method("reset", seed=0)
    assert len(states) == 27
    assert env.env_is_wrapped(object, indices=[3]) == [False]


@pytest.mark.parametrize("bad, message", [
    (3.7, "whole number"), (np.nan, "integer"), (9, r"\[0, 9\)"), (-1, r"\[0, 9\)"),
])
def test_bad_discrete_actions_are_refused_not_truncated(bad, message):
    env = SB3VecEnv(2, max_cycles=10, action_type="discrete")
    env.reset()
    acts = np.zeros(env.num_envs, dtype=np.float64)
    acts[4] = bad
    env.step_async(acts)
    with pytest.raises(ValueError, match=message) as info:
        env.step_wait()
    assert "slot 4 (env 0, robot_5)" in str(info.value) and "-9223372036854775808" not in str(info.value)
    env.step_async(np.zeros(env.num_envs, dtype=np.float64))  # whole numbers as floats are fine
    env.step_wait()


def test_wrong_action_shapes_name_the_expected_shape():
    env = SB3VecEnv(2, max_cycles=10)
    env.reset()
    env.step_async(np.zeros((17, 2), np.float32))
    with pytest.raises(ValueError, match=r"\(18, 2\)"):
        env.step_wait()
    acts = np.zeros((18, 2), np.float32)
    acts[11, 1] = np.nan
    env.step_async(acts)
    with pytest.raises(ValueError, match=r"slot 11 \(env 1, robot_3\)"):
        env.step_wait()
    d = SB3VecEnv(2, max_cycles=10, action_type="discrete")
    d.reset()
    d.step_async(np.zeros((18, 2), np.int64))
    with pytest.raises(ValueError, match=r"\(18,\)"):
        d.step_wait()
