"""baselines/train_ppo.py never mixes runs, checks --resume first, and always saves."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("stable_baselines3")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BASELINES = os.path.join(ROOT, "baselines")
SCRIPT = os.path.join(BASELINES, "train_ppo.py")
SMALL = ["--num-envs", "2", "--n-steps", "16", "--n-minibatches", "2", "--n-epochs", "1",
         "--checkpoint-every", "300", "--no-progress-bar", "--env", '{"max_cycles": 20}']


def _train(*args, timeout=300):
    return subprocess.run([sys.executable, SCRIPT, *args, *SMALL], capture_output=True, text=True, timeout=timeout)


def test_an_unfinished_run_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "ppo_300_steps.zip").write_text("an old checkpoint")
    (out / "config.json").write_text('{"the": "old run"}')
    (out / "my_notes.txt").write_text("mine")
    r = _train("--total-timesteps", "600", "--out", str(out))
    assert r.returncode == 2 and "already holds a run" in r.stderr
    assert (out / "config.json").read_text() == '{"the": "old run"}'
    r = _train("--total-timesteps", "600", "--out", str(out), "--overwrite")
    assert r.returncode == 0, r.stderr
    old = out / "checkpoints" / "ppo_300_steps.zip"
    assert not old.exists() or old.read_bytes() != b"an old checkpoint"  # deleted, or a new run's own
    assert json.loads((out / "config.json").read_text())["args"]["overwrite"] is True
    assert (out / "my_notes.txt").read_text() == "mine"  # only a run's own files are deleted
    f = tmp_path / "a_file"
    f.write_text("x")
    r = _train("--out", str(f))
    assert r.returncode == 2 and "is a file" in r.stderr


def test_a_missing_resume_file_fails_at_once_with_the_path_as_given(tmp_path):
    out = tmp_path / "new"
    r = _train("--out", str(out), "--resume", "runs/nothing/ppo_5_steps")
    assert r.returncode == 2 and "'runs/nothing/ppo_5_steps'" in r.stderr and ".zip.zip" not in r.stderr
    assert not out.exists()


def test_a_time_budget_still_writes_the_model_curve_and_timing(tmp_path):
    out = tmp_path / "run"
    r = _train("--total-timesteps", "10000000", "--out", str(out), "--time-budget", "3", timeout=120)
    assert r.returncode == 0, r.stderr
    timing = json.loads((out / "timing.json").read_text())
    assert timing["stopped"] == "time_budget" and 0 < timing["timesteps"] < 10_000_000
    assert (out / "final_model.zip").exists() and (out / "learning_curve.csv").exists()


def test_ctrl_c_still_writes_the_model_curve_and_timing(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, SCRIPT, "--total-timesteps", "10000000", "--out", str(out), *SMALL],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "checkpoints").exists() and time.monotonic() < deadline:  # training has started
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "stopping after this step" in stdout  # a graceful stop: never in the middle of writing a checkpoint
    timing = json.loads((out / "timing.json").read_text())
    assert timing["stopped"] == "interrupted" and timing["timesteps"] > 0
    assert (out / "final_model.zip").exists() and (out / "learning_curve.csv").exists()


def test_a_task_trains_on_its_train_split_with_a_curriculum(tmp_path):
    import sys

    sys.path.insert(0, BASELINES)
    import train_ppo

    out = tmp_path / "cur"
    args = train_ppo.parse_args(["--task", "gather", "--curriculum", "0.1,0.9", "--total-timesteps", "4000",
                                 "--num-envs", "4", "--n-steps", "16", "--out", str(out), "--no-progress-bar",
                                 "--env", '{"terrain_params": {"size": 8, "difficulty": 0.35}}'])
    train_ppo.train(args)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["env_settings"]["terrain"] == "train"
    with pytest.raises(ValueError, match="START,END"):
        train_ppo.parse_args(["--curriculum", "0.5", "--out", str(tmp_path / "x")])
    with pytest.raises(ValueError, match="curriculum raises a terrain bank"):
        train_ppo.train(train_ppo.parse_args(["--curriculum", "0,1", "--total-timesteps", "100",
                                              "--out", str(tmp_path / "y")]))


def test_the_curriculum_callback_raises_the_difficulty_of_every_environment():
    import sys

    sys.path.insert(0, BASELINES)
    import train_ppo
    from stable_baselines3 import PPO

    from undulating_marl.envs.sb3 import SB3VecEnv

    env = SB3VecEnv(2, terrain="train", terrain_params={"size": 8})
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=36, n_epochs=1, verbose=0)
    model.learn(18 * 8 * 3, callback=train_ppo.curriculum_callback("0.2,0.8", 18 * 8 * 4))
    assert env.vec.world.difficulty == pytest.approx(0.2 + 0.6 * 0.75, abs=0.16)
    assert env.vec.world.difficulty > 0.2


def test_weights_and_biases_logs_offline_into_the_run_folder(tmp_path):
    pytest.importorskip("wandb")
    out = tmp_path / "wb"
    r = _train("--total-timesteps", "600", "--out", str(out), "--wandb", "undulating-marl-test",
               "--wandb-mode", "offline")
    assert r.returncode == 0, r.stderr[-2000:]
    runs = list((out / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and any(runs[0].rglob("*.wandb"))
    r = _train("--out", str(tmp_path / "x"), "--wandb", "p", "--wandb-mode", "sometimes")
    assert r.returncode != 0 and "--wandb-mode" in r.stderr


def test_out_under_a_file_and_a_resume_that_is_no_model_fail_before_any_work(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    args = dict(out=str(f / "x"))
    sys.path.insert(0, BASELINES)
    import train_ppo

    with pytest.raises(ValueError, match="lies under the file"):
        train_ppo.check_out(train_ppo.Args(**args))
    not_zip = tmp_path / "model.zip"
    not_zip.write_text("not a zip")
    with pytest.raises(ValueError, match="--resume: .* is not an SB3 model"):
        train_ppo.parse_args(["--out", str(tmp_path / "new"), "--resume", str(not_zip)])
    import zipfile

    with zipfile.ZipFile(tmp_path / "other.zip", "w") as z:
        z.writestr("readme.txt", "hello")
    with pytest.raises(ValueError, match="lacks data, policy.pth"):
        train_ppo.parse_args(["--out", str(tmp_path / "new"), "--resume", str(tmp_path / "other.zip")])
    assert not (tmp_path / "new").exists()


def test_a_deprecated_scenario_is_recorded_as_the_task_it_names(tmp_path):
    sys.path.insert(0, BASELINES)
    try:
        import train_ppo
    finally:
        sys.path.remove(BASELINES)
    with pytest.warns(FutureWarning, match="it is the task 'paper_mission'"):
        args = train_ppo.parse_args(["--scenario", "mission", "--out", str(tmp_path / "r")])
    assert args.task == "paper_mission" and train_ppo.env_settings(args)["kind"] == "mission"
    with pytest.raises(ValueError, match="not both"):
        train_ppo.parse_args(["--scenario", "mission", "--task", "gather", "--out", str(tmp_path / "r")])
