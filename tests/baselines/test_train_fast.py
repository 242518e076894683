"""baselines/train_fast.py: the single-file IPPO/MAPPO trainer's maths, outputs, determinism and resume."""

import json
import os
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "baselines"))
import train_fast  # noqa: E402

SMALL = ["--task", "gather", "--num-envs", "8", "--steps", "16", "--minibatch", "32", "--epochs", "2",
         "--env", '{"max_cycles": 20}', "--threads", "1"]


def test_gae_matches_a_plain_loop_with_bootstraps_and_cut_traces():
    g = torch.Generator().manual_seed(0)
    t, b = 7, 5
    r, v, nv = (torch.randn(t, b, generator=g) for _ in range(3))
    term = torch.rand(t, b, generator=g) < 0.15
    done = term | (torch.rand(t, b, generator=g) < 0.15)
    got = train_fast.gae(r, v, nv, term, done, 0.9, 0.8)
    want = np.zeros((t, b))
    for j in range(b):
        last = 0.0
        for i in reversed(range(t)):
            boot = 0.0 if term[i, j] else float(nv[i, j])
            delta = float(r[i, j]) + 0.9 * boot - float(v[i, j])
            last = delta + (0.0 if done[i, j] else 0.9 * 0.8 * last)
            want[i, j] = last
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-5, atol=1e-6)


def test_log_prob_is_the_tanh_normals():
    from torch.distributions import Normal, TanhTransform, TransformedDistribution

    g = torch.Generator().manual_seed(1)
    loc, scale = torch.randn(64, 2, generator=g), torch.rand(64, 2, generator=g) + 0.1
    u = loc + scale * torch.randn(64, 2, generator=g)
    want = TransformedDistribution(Normal(loc, scale), [TanhTransform()]).log_prob(torch.tanh(u)).sum(-1)
    np.testing.assert_allclose(train_fast.log_prob(loc, scale, u).numpy(), want.numpy(), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_a_short_run_writes_its_outputs_and_repeats_itself(tmp_path, algo):
    from undulating_marl.tools.curves import read_curve

    runs = []
    for name in ("a", "b"):
        out = tmp_path / name
        args = train_fast.parse_args([*SMALL, "--algo", algo, "--robot-steps", "3456", "--out", str(out)])
        timing = train_fast.train(args)
        assert timing["robot_steps"] == 3 * 16 * 8 * 9 and timing["stopped"] == "completed"
        runs.append(out)
    curve = read_curve(runs[0] / "learning_curve.csv")
    np.testing.assert_array_equal(curve["robot_steps"], [1152, 2304, 3456])
    # 20-step episodes: none ends in the first batch of 16 steps, some in every later one
    assert np.isnan(curve["episode_return"][0]) and np.isfinite(curve["episode_return"][1:]).all()
    assert (curve["success_rate"][1:] >= 0).all()
    a, b = (torch.load(r / "policy_net.pt", weights_only=True)["state_dict"] for r in runs)
    assert all(torch.equal(a[k], b[k]) for k in a)  # deterministic for a seed
    cols = [line.split(",")[:4] for line in (runs[0] / "learning_curve.csv").read_text().splitlines()]
    assert cols == [line.split(",")[:4] for line in (runs[1] / "learning_curve.csv").read_text().splitlines()]
    act = train_fast.load_actor(str(runs[0] / "policy_net.pt"))
    out = act(np.zeros((2, 9, 30), np.float32))  # gather's observation: 30 numbers per robot
    assert out.shape == (2, 9, 2) and (np.abs(out) <= 1).all()


def test_resume_continues_the_run_as_if_it_had_not_stopped(tmp_path):
    whole = tmp_path / "whole"
    train_fast.train(train_fast.parse_args([*SMALL, "--robot-steps", "2304", "--out", str(whole)]))
    part = tmp_path / "part"
    train_fast.train(train_fast.parse_args([*SMALL, "--robot-steps", "1152", "--out", str(part)]))
    with pytest.raises(ValueError, match="already holds a run"):
        train_fast.parse_args([*SMALL, "--out", str(part)])
    train_fast.train(train_fast.parse_args([*SMALL, "--robot-steps", "2304", "--out", str(part), "--resume"]))
    a, b = (torch.load(r / "policy_net.pt", weights_only=True)["state_dict"] for r in (whole, part))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert len((part / "learning_curve.csv").read_text().splitlines()) == 3  # header + one row per batch
    assert json.loads((part / "timing.json").read_text())["robot_steps"] == 2304


@pytest.mark.parametrize("argv, message", [
    (["--robot-steps", "0"], "--robot-steps must be >= 1"),
    (["--gamma", "1.5"], "--gamma must be a finite number in"),
    (["--lr", "nan"], "--lr must be a finite number"),
    (["--task", "gather_fast"], "unknown task"),
    (["--env", '{"action_type": "discrete"}'], "continuous actions"),
    (["--resume"], "no checkpoint.pt"),
    (["--resume", "--overwrite"], "give one of them"),
])
def test_bad_arguments_are_refused_before_any_work(tmp_path, argv, message, capsys):
    assert train_fast.main([*argv, "--out", str(tmp_path / "r")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_the_open_loop_policy_sees_only_the_time_and_its_index(tmp_path):
    f = train_fast.open_loop_features(np.array([0, 150]), 300, 3)
    np.testing.assert_array_equal(f[1], [[0.5, 1, 0, 0], [0.5, 0, 1, 0], [0.5, 0, 0, 1]])
    assert f.shape == (2, 3, 4) and f.dtype == np.float32 and (f[0, :, 0] == 0).all()
    out = tmp_path / "ol"
    timing = train_fast.train(train_fast.parse_args([*SMALL, "--open-loop", "--robot-steps", "1152", "--out", str(out)]))
    assert timing["open_loop"] is True
    act = train_fast.load_actor(str(out / "policy_net.pt"))
    assert act.open_loop
    obs_a, obs_b = np.zeros((2, 9, 30), np.float32), np.ones((2, 9, 30), np.float32)
    steps = np.array([3, 3])
    np.testing.assert_array_equal(act(obs_a, steps), act(obs_b, steps))  # the observation does not matter
    assert not np.array_equal(act(None, np.array([0, 0])), act(None, np.array([19, 19])))  # the time does
    with pytest.raises(ValueError, match="open-loop policy: give each environment's steps"):
        act(obs_a)
