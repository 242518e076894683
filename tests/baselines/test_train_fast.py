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
    (["--eval-every", "0"], "--eval-every must be >= 1"),
    (["--eval-every", "-73728"], "--eval-every must be >= 1"),
    (["--eval-every", "100000"], r"multiple of the batch, --steps x --num-envs x 9 agents = 32 x 256 x 9 = 73,728"),
    (["--eval-every", "73728", "--eval-episodes", "0"], "--eval-episodes must be >= 1"),
    (["--eval-episodes", "5"], "--eval-episodes needs --eval-every"),
    (["--task", "paper_gather", "--eval-every", "73728"], "paper task 'paper_gather' has none"),
    (["--task", "gather_fast", "--eval-every", "73728"], "unknown task"),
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
    timing = train_fast.train(train_fast.parse_args([*SMALL, "--open-loop", "--robot-steps", "1152", "--out", str(out),
                                                     "--eval-every", "1152", "--eval-episodes", "2"]))
    assert timing["open_loop"] is True
    runs = json.loads((out / "metrics.json").read_text())["undulating_marl"]["gather-v2"]
    assert list(runs) == ["MAPPO_open_loop"] and len(runs["MAPPO_open_loop"]["seed_0"]["step_0"]["success_stochastic"]) == 2
    assert train_fast.load_actor(str(out / "best_policy.pt")).open_loop
    act = train_fast.load_actor(str(out / "policy_net.pt"))
    assert act.open_loop
    obs_a, obs_b = np.zeros((2, 9, 30), np.float32), np.ones((2, 9, 30), np.float32)
    steps = np.array([3, 3])
    np.testing.assert_array_equal(act(obs_a, steps), act(obs_b, steps))  # the observation does not matter
    assert not np.array_equal(act(None, np.array([0, 0])), act(None, np.array([19, 19])))  # the time does
    with pytest.raises(ValueError, match="open-loop policy: give each environment's steps"):
        act(obs_a)


EVAL = ["--eval-every", "1152", "--eval-episodes", "3"]


def _weights(path):
    return torch.load(path, weights_only=True)["state_dict"]


def _same_weights(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_evaluations_leave_the_training_unchanged_and_write_marl_evals_layout(tmp_path):
    plain, evald = tmp_path / "plain", tmp_path / "eval"
    train_fast.train(train_fast.parse_args([*SMALL, "--robot-steps", "3456", "--out", str(plain)]))
    timing = train_fast.train(train_fast.parse_args([*SMALL, *EVAL, "--robot-steps", "3456", "--out", str(evald)]))
    assert _same_weights(_weights(plain / "policy_net.pt"), _weights(evald / "policy_net.pt"))
    rows = [[line.split(",")[:4] for line in (r / "learning_curve.csv").read_text().splitlines()] for r in (plain, evald)]
    assert rows[0] == rows[1]
    cks = [torch.load(r / "checkpoint.pt", weights_only=False) for r in (plain, evald)]
    assert torch.equal(cks[0]["torch_rng"], cks[1]["torch_rng"])  # so a resumed run goes on alike
    assert cks[0]["env_rng"].bit_generator.state == cks[1]["env_rng"].bit_generator.state
    assert not (plain / "metrics.json").exists() and json.loads((plain / "timing.json").read_text())["eval"] is None

    data = json.loads((evald / "metrics.json").read_text())
    run = data["undulating_marl"]["gather-v2"]["MAPPO"]["seed_0"]
    assert list(run) == ["step_0", "step_1", "step_2", "absolute_metrics"]  # marl-eval: absolute metrics last
    assert [run[f"step_{k}"]["step_count"] for k in range(3)] == [1152, 2304, 3456]
    names = {f"{q}_{m}" for q in ("success", "score", "return") for m in ("stochastic", "deterministic")}
    for k in range(3):
        step = run[f"step_{k}"]
        assert set(step) == names | {"step_count"} and all(len(step[n]) == 3 for n in names)
        assert set(step["success_stochastic"]) <= {0.0, 1.0}
    assert set(run["absolute_metrics"]) == names and all(len(v) == 30 for v in run["absolute_metrics"].values())
    from undulating_marl.tools.protocol import best_step, check_layout

    check_layout(data)
    best = best_step([run[f"step_{k}"] for k in range(3)])
    ev = timing["eval"]
    assert ev["evaluations"] == 3 and ev["best_step_count"] == 1152 * (best + 1) and ev["absolute_episodes"] == 30
    assert ev["step_counts"] == [1152, 2304, 3456] and timing["stopped"] == "completed"
    ck = torch.load(evald / "checkpoint.pt", weights_only=False)
    assert len(ck["evals"]["weights"]) == 3
    assert _same_weights(_weights(evald / "best_policy.pt"), ck["evals"]["weights"][best])
    assert _same_weights(ck["evals"]["weights"][2], _weights(evald / "policy_net.pt"))  # the last is the final policy
    # the stochastic policy is not the deterministic one; both are reproducible
    modes = {m: run["step_2"][f"return_{m}"] for m in ("stochastic", "deterministic")}
    assert modes["stochastic"] != modes["deterministic"]
    # best_policy.pt is the policy of the absolute metric: played again, the same episodes
    import benchmark

    from undulating_marl.tools.protocol import eval_fields

    cell = benchmark.run_cell("gather", "test", benchmark.actor_policy(train_fast.load_actor(str(evald /
                                                                                             "best_policy.pt"))),
                              eval_fields("gather", 30), train_fast.EVAL_SEED, {"max_cycles": 20})
    assert cell["score"] == run["absolute_metrics"]["score_deterministic"]


def test_a_run_stopped_and_resumed_records_what_an_unbroken_one_does(tmp_path, monkeypatch):
    """Off the grid, a shorter budget's final evaluation is dropped when the run goes on;
    a time-budget stop and a kill after an evaluation resume to the same record."""
    flags = [*SMALL, "--eval-every", "2304", "--eval-episodes", "2"]
    whole = tmp_path / "whole"
    train_fast.train(train_fast.parse_args([*flags, "--robot-steps", "6912", "--out", str(whole)]))
    part = tmp_path / "part"
    train_fast.train(train_fast.parse_args([*flags, "--robot-steps", "1152", "--out", str(part)]))
    first = json.loads((part / "metrics.json").read_text())["undulating_marl"]["gather-v2"]["MAPPO"]["seed_0"]
    assert first["step_0"]["step_count"] == 1152 and "absolute_metrics" in first  # complete at its own budget
    # on to 3456 with a time budget that stops after a batch: the evaluation at 2304 is kept, no absolute metric
    t = train_fast.train(train_fast.parse_args([*flags, "--robot-steps", "6912", "--time-budget", "1e-9", "--resume",
                                                "--out", str(part)]))
    assert t["stopped"] == "time_budget" and t["robot_steps"] == 2304
    mid = json.loads((part / "metrics.json").read_text())["undulating_marl"]["gather-v2"]["MAPPO"]["seed_0"]
    assert list(mid) == ["step_0"] and mid["step_0"]["step_count"] == 2304
    # killed in the batches after the evaluation at 4608: resumed from that evaluation's checkpoint
    calls = []
    real = train_fast.Evaluator.record

    def record(self, actor, step_count):
        calls.append(step_count)
        if step_count == 6912:
            raise KeyboardInterrupt  # after the batches past 4608 were trained and logged
        return real(self, actor, step_count)

    monkeypatch.setattr(train_fast.Evaluator, "record", record)
    with pytest.raises(KeyboardInterrupt):
        train_fast.train(train_fast.parse_args([*flags, "--robot-steps", "6912", "--resume", "--out", str(part)]))
    assert calls == [4608, 6912]
    assert json.loads((part / "timing.json").read_text())["stopped"] == "running"
    assert len((part / "learning_curve.csv").read_text().splitlines()) == 1 + 6  # rows past the checkpoint
    monkeypatch.setattr(train_fast.Evaluator, "record", real)
    train_fast.train(train_fast.parse_args([*flags, "--robot-steps", "6912", "--resume", "--out", str(part)]))
    assert (part / "metrics.json").read_text() == (whole / "metrics.json").read_text()
    for name in ("policy_net.pt", "best_policy.pt"):
        assert _same_weights(_weights(part / name), _weights(whole / name))
    rows = [[line.split(",")[:4] for line in (r / "learning_curve.csv").read_text().splitlines()] for r in (whole, part)]
    assert rows[0] == rows[1]  # the batches run twice appear once


def test_resume_refuses_other_evaluation_settings(tmp_path, capsys):
    out = tmp_path / "r"
    train_fast.train(train_fast.parse_args([*SMALL, *EVAL, "--robot-steps", "1152", "--out", str(out)]))
    argv = [*SMALL, "--eval-every", "1152", "--eval-episodes", "4", "--robot-steps", "2304", "--resume", "--out",
            str(out)]
    assert train_fast.main(argv) == 2
    assert "was trained with --eval-episodes 3, not 4" in capsys.readouterr().err
    assert train_fast.main([*SMALL, "--robot-steps", "2304", "--resume", "--out", str(out)]) == 2
    assert "--eval-every 1152, not None" in capsys.readouterr().err


def test_the_stochastic_policy_samples_from_its_own_generator(tmp_path):
    out = tmp_path / "r"
    train_fast.train(train_fast.parse_args([*SMALL, "--robot-steps", "1152", "--out", str(out)]))
    obs = np.random.default_rng(0).normal(size=(4, 9, 30)).astype(np.float32)
    before = torch.get_rng_state()
    a = train_fast.load_actor(str(out / "policy_net.pt"), stochastic=True, seed=7)(obs)
    b = train_fast.load_actor(str(out / "policy_net.pt"), stochastic=True, seed=7)(obs)
    c = train_fast.load_actor(str(out / "policy_net.pt"), stochastic=True, seed=8)(obs)
    mean = train_fast.load_actor(str(out / "policy_net.pt"))(obs)
    assert torch.equal(before, torch.get_rng_state())  # torch's global stream did not move
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and not np.array_equal(a, mean)
    assert np.array_equal(mean, train_fast.load_actor(str(out / "policy_net.pt"))(obs))
