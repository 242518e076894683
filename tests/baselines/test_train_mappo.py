"""baselines/train_mappo_torchrl.py: MAPPO on the native batched TorchRL env runs, writes
its outputs, and keeps finished robots out of the loss."""

import json
import os
import sys

import pytest

pytest.importorskip("torchrl")
import torch  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "baselines"))
import train_mappo_torchrl as mappo  # noqa: E402


def test_masked_mean_ignores_finished_robots():
    x = torch.tensor([[1.0, 100.0], [3.0, 100.0]])
    mask = torch.tensor([[True, False], [True, False]])
    assert mappo.masked_mean(x, mask).item() == pytest.approx(2.0)
    assert mappo.masked_mean(x[..., None], mask).item() == pytest.approx(2.0)  # (B, m, 1) against (B, m)
    assert mappo.masked_mean(x, torch.zeros_like(mask)).item() == 0.0


def test_a_short_run_trains_and_writes_its_outputs(tmp_path):
    out = tmp_path / "mappo"
    args = mappo.parse_args(["--task", "gather_steep", "--num-envs", "8", "--frames", "512",
                             "--frames-per-batch", "256", "--minibatch", "128", "--epochs", "1", "--out", str(out),
                             "--env", '{"terrain_params": {"size": 4, "difficulty": 1.0, "min_difficulty": 0.6}}'])
    timing = mappo.train(args)
    assert timing["frames"] == 512 and timing["timesteps"] == 512 * 9
    lines = (out / "learning_curve.csv").read_text().splitlines()
    assert lines[0].startswith("frames,mean_reward") and len(lines) == 3
    assert json.loads((out / "timing.json").read_text())["stopped"] == "completed"
    assert (out / "policy.pt").exists()
    with pytest.raises(SystemExit):
        mappo.parse_args(["--out", str(out)])  # holds a run: refused without --overwrite


def test_weights_and_biases_logs_offline(tmp_path):
    pytest.importorskip("wandb")
    out = tmp_path / "wb"
    mappo.train(mappo.parse_args(["--num-envs", "8", "--frames", "256", "--frames-per-batch", "256",
                                  "--minibatch", "128", "--epochs", "1", "--out", str(out), "--wandb", "test",
                                  "--wandb-mode", "offline"]))
    assert list((out / "wandb").glob("offline-run-*"))
