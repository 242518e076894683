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
SCRIPT = os.path.join(ROOT, "baselines", "train_ppo.py")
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
