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


def test_episode_returns_sum_each_robots_rewards_across_batches():
    acc = mappo.EpisodeReturns(num_envs=2, n_agents=2)
    mask = torch.ones(2, 3, 2, dtype=torch.bool)
    mask[1, 2, 1] = False  # robot 1 of env 1 has left its episode: its reward does not count
    reward = torch.arange(12, dtype=torch.float32).reshape(2, 3, 2)
    done = torch.zeros(2, 3, dtype=torch.bool)
    done[0, 1] = True  # env 0's episode ends at the second step of this batch
    assert acc.add(reward, mask, done) == [pytest.approx(((0 + 2) + (1 + 3)) / 2)]
    done2 = torch.zeros(2, 3, dtype=torch.bool)
    done2[1, 0] = True  # env 1's episode spans both batches
    ended = acc.add(torch.ones(2, 3, 2), torch.ones(2, 3, 2, dtype=torch.bool), done2)
    assert ended == [pytest.approx(((6 + 8 + 10 + 1) + (7 + 9 + 1)) / 2)]
    assert acc.running[0].tolist() == [7.0, 8.0]  # env 0's new episode: its last step (4, 5), then 3 ones


def test_a_short_run_trains_and_writes_its_outputs(tmp_path):
    out = tmp_path / "mappo"
    args = mappo.parse_args(["--task", "gather_steep", "--num-envs", "8", "--frames", "512",
                             "--frames-per-batch", "256", "--minibatch", "128", "--epochs", "1", "--out", str(out),
                             "--env", '{"terrain_params": {"size": 4, "difficulty": 1.0, "min_difficulty": 0.6}}'])
    timing = mappo.train(args)
    assert timing["frames"] == 512 and timing["timesteps"] == 512 * 9
    lines = (out / "learning_curve.csv").read_text().splitlines()
    assert lines[0].startswith("frames,mean_reward") and len(lines) == 3
    assert lines[0].endswith(",robot_steps,episode_return")  # the columns IPPO's curve has too
    assert json.loads((out / "timing.json").read_text())["stopped"] == "completed"
    assert (out / "policy.pt").exists()
    with pytest.raises(SystemExit):
        mappo.parse_args(["--out", str(out)])  # holds a run: refused without --overwrite
    act = mappo.load_actor(str(out / "policy_net.pt"))  # a genuine file loads as weights only
    assert act(torch.zeros(2, 9, args_obs_dim(args)).numpy()).shape == (2, 9, 2)


def args_obs_dim(args):
    from undulating_marl.core.config import EnvConfig
    from undulating_marl.envs.tasks import task_settings

    return EnvConfig.from_settings(task_settings(args.task, "train", **json.loads(args.env))).obs_size


def test_load_actor_refuses_a_file_that_pickles_code(tmp_path):
    marker = tmp_path / "ran"
    net = mappo.build_policy_net(5, 3)

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    path = tmp_path / "policy_net.pt"
    torch.save({"state_dict": net.state_dict(), "obs_dim": 5, "n_agents": 3, "task": Evil()}, path)
    with pytest.raises(ValueError, match="weights only"):
        mappo.load_actor(str(path))
    assert not marker.exists()
    torch.save({"state_dict": net.state_dict(), "obs_dim": 5, "n_agents": 3, "task": "gather"}, path)
    assert mappo.load_actor(str(path))(torch.zeros(1, 3, 5).numpy()).shape == (1, 3, 2)
    torch.save({"state_dict": net.state_dict(), "obs_dim": 6, "n_agents": 3}, path)
    with pytest.raises(ValueError, match="do not fit"):
        mappo.load_actor(str(path))
    torch.save({"obs_dim": 5, "n_agents": 3}, path)
    with pytest.raises(ValueError, match="state_dict"):
        mappo.load_actor(str(path))
    path.write_text("not a torch file")
    with pytest.raises(ValueError, match="weights only"):
        mappo.load_actor(str(path))
    # weights that broadcast into the network, complex ones, a header out of bounds, odd paths
    good = net.state_dict()
    flat = {k: torch.full((1,), 0.5) if isinstance(v, torch.Tensor) else v for k, v in good.items()}
    torch.save({"state_dict": flat, "obs_dim": 5, "n_agents": 3}, path)
    with pytest.raises(ValueError, match="do not fit"):
        mappo.load_actor(str(path))
    cplx = {k: v.to(torch.complex64) if isinstance(v, torch.Tensor) else v for k, v in good.items()}
    torch.save({"state_dict": cplx, "obs_dim": 5, "n_agents": 3}, path)
    with pytest.raises(ValueError, match="do not fit"):
        mappo.load_actor(str(path))
    torch.save({"state_dict": good, "obs_dim": 10**12, "n_agents": 3}, path)
    with pytest.raises(ValueError, match="obs_dim"):
        mappo.load_actor(str(path))
    torch.save({"state_dict": good, "obs_dim": 5, "n_agents": 3}, path)
    cut = tmp_path / "cut.pt"
    cut.write_bytes(path.read_bytes()[:200])
    for bad in (str(cut), str(tmp_path / "missing.pt"), str(tmp_path), None):
        with pytest.raises(ValueError):
            mappo.load_actor(bad)


@pytest.mark.parametrize("argv,message", [
    (["--env", "{bad"], "--env must be a JSON object"),
    (["--env", "[1]"], "--env must be a JSON object"),
    (["--task", "nope"], "unknown task 'nope'"),
    (["--time-budget", "-5"], "--time-budget must be >= 0"),
    (["--time-budget", "nan"], "--time-budget must be >= 0"),
    (["--frames-per-batch", "30", "--num-envs", "4"], "must be a multiple of --num-envs"),
    (["--minibatch", "9000", "--frames-per-batch", "8192"], "--minibatch (9000) must be at most"),
    (["--lr", "inf"], "--lr must be a finite number"),
    (["--gamma", "5"], "--gamma must be a finite number in (0, 1]"),
    (["--lmbda", "7"], "--lmbda must be"),
    (["--clip", "-3"], "--clip must be"),
    (["--entropy", "-100"], "--entropy must be"),
    (["--lr", "0"], "--lr must be"),
    (["--frames", "1"], "--frames (1) must be at least --frames-per-batch"),
    (["--seed", "-1"], "--seed must be in [0, 2**63)"),
    (["--env", '{"action_type": "discrete"}'], "continuous actions"),
])
def test_bad_arguments_are_refused_up_front(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        mappo.parse_args([*argv, "--out", str(tmp_path / "run")])
    assert exc.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_an_out_that_is_a_file_or_holds_a_users_files_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    for out, message in ((f, "is a file"), (f / "x", "lies under the file")):
        with pytest.raises(SystemExit):
            mappo.parse_args(["--out", str(out)])
        assert message in capsys.readouterr().err
    for name in ("policy.pt", "timing.json", "policy_net.pt"):
        run = tmp_path / name.replace(".", "_")
        run.mkdir()
        (run / name).write_text("mine")
        with pytest.raises(SystemExit):
            mappo.parse_args(["--out", str(run)])
        assert "already holds a run" in capsys.readouterr().err
        assert (run / name).read_text() == "mine"
        mappo.parse_args(["--out", str(run), "--overwrite"])  # replacing it is asked for


def test_weights_and_biases_logs_offline(tmp_path):
    pytest.importorskip("wandb")
    out = tmp_path / "wb"
    mappo.train(mappo.parse_args(["--num-envs", "8", "--frames", "256", "--frames-per-batch", "256",
                                  "--minibatch", "128", "--epochs", "1", "--out", str(out), "--wandb", "test",
                                  "--wandb-mode", "offline"]))
    assert list((out / "wandb").glob("offline-run-*"))
