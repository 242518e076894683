"""The trainers' speed end to end, against each other and against the learner's own ceiling.

Three numbers in one run, robot-steps per second of the learning agents (median of
``--repeats``):

* ``baselines/train_mappo_torchrl.py`` (TorchRL collector over the native env);
* ``baselines/train_fast.py --algo mappo`` (the single-file trainer), with the same
  environments, batch, epochs, minibatches and networks;
* the **learner's ceiling**: the same networks doing only what learning needs, with no
  env and no plumbing: one actor and one critic forward per collected sample (inference
  mode), then the same update epochs over synthetic data of the rollout's shapes.

Each trainer runs in a fresh process (``--robot-steps`` each, on ``--task``); the ceiling
runs here. Writes ``benchmarks/results/trainer.md`` and ``.json``.

    python benchmarks/bench_trainer.py                  # 3 repeats of 1.2 M robot-steps (minutes)
    python benchmarks/bench_trainer.py --robot-steps 300000 --repeats 1    # a quick look
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "baselines"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

NUM_ENVS, STEPS, EPOCHS, MINIBATCH = 256, 32, 4, 2048


def whole_batches(robot_steps: int, m: int) -> int:
    """Frames of whole batches (``NUM_ENVS`` x ``STEPS``) for at least ``robot_steps``
    robot-steps of ``m`` agents, and at least one batch."""
    return max(1, math.ceil(robot_steps / m / (NUM_ENVS * STEPS))) * NUM_ENVS * STEPS


def _run(cmd: list[str], keep: str | None = None) -> float:
    """Robot-steps per second of a trainer run (its own timing.json); the run folder is
    kept at ``keep`` if given."""
    with tempfile.TemporaryDirectory() as tmp:
        out = keep or os.path.join(tmp, "run")
        subprocess.run([sys.executable, *cmd, "--out", out], check=True, cwd=ROOT, capture_output=True, text=True)
        with open(os.path.join(out, "timing.json")) as f:
            return float(json.load(f)["timesteps_per_s"])


def agreement(task: str, robot_steps: int, seeds: int) -> dict[str, object]:
    """Both trainers at the same budget and seeds, each run's deterministic policy on the
    task's 40 test fields (``benchmark.run_cell``): mean success and normalised score
    per trainer, with the runs' values."""
    import benchmark
    import train_fast
    import train_mappo_torchrl

    from undulating_marl.envs.tasks import TASKS

    fields = benchmark._fields("test", TASKS[task], 40)
    m = TASKS[task].n_agents
    frames = whole_batches(robot_steps, m)
    out: dict[str, dict[str, list[float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(seeds):
            for name, cmd, loader in (
                    ("train_mappo_torchrl.py", ["baselines/train_mappo_torchrl.py", "--frames", str(frames),
                                                "--frames-per-batch", str(NUM_ENVS * STEPS)],
                     train_mappo_torchrl.load_actor),
                    ("train_fast.py --algo mappo", ["baselines/train_fast.py", "--algo", "mappo", "--robot-steps",
                                                    str(frames * m), "--steps", str(STEPS)], train_fast.load_actor)):
                run = os.path.join(tmp, f"{seed}_{name.split()[0]}")
                _run([*cmd, "--task", task, "--num-envs", str(NUM_ENVS), "--epochs", str(EPOCHS), "--minibatch",
                      str(MINIBATCH), "--seed", str(seed)], keep=run)
                act = benchmark.actor_policy(loader(os.path.join(run, "policy_net.pt")))  # deterministic
                cell = benchmark.run_cell(task, "test", act, fields)
                r = out.setdefault(name, {"success": [], "score": []})
                r["success"].append(float(np.mean(cell["success"])))
                r["score"].append(float(np.mean(cell["score"])))
                print(f"{name} seed {seed}: success {r['success'][-1]:.2f}, score {r['score'][-1]:.2f}", flush=True)
    return {"task": task, "robot_steps": frames * m, "seeds": seeds, "fields": len(fields), "runs": out}


def ceiling(task: str, robot_steps: int) -> float:
    """Robot-steps/s of the learner alone: a forward per sample, then the update epochs."""
    import torch
    import train_fast
    from torch import nn

    from undulating_marl.core.config import EnvConfig
    from undulating_marl.envs.tasks import task_settings

    cfg = EnvConfig.from_settings(task_settings(task))
    m = cfg.n_agents
    d, s = cfg.obs_size, cfg.state_size
    torch.manual_seed(0)
    actor, critic = train_fast.Actor(d), train_fast.Critic(s, m, 128)
    params = [*actor.parameters(), *critic.parameters()]
    optim = torch.optim.Adam(params, 3e-4)
    frames = NUM_ENVS * STEPS
    obs, state = torch.randn(frames, m, d), torch.randn(frames, s)
    u, logp, adv, ret = torch.randn(frames, m, 2), torch.randn(frames, m), torch.randn(frames, m), torch.randn(frames, m)
    batches = max(1, math.ceil(robot_steps / (frames * m)))
    t0 = time.perf_counter()
    for _ in range(batches):
        with torch.inference_mode():  # the rollout's forwards, one step of every environment at a time
            for t in range(STEPS):
                sl = slice(t * NUM_ENVS, (t + 1) * NUM_ENVS)
                loc, scale = actor(obs[sl])
                train_fast.log_prob(loc, scale, loc + scale * torch.randn_like(loc))
                critic(state[sl])
        for _ in range(EPOCHS):
            order = torch.randperm(frames)
            for start in range(0, frames, MINIBATCH):
                idx = order[start:start + MINIBATCH]
                loc, scale = actor(obs[idx])
                ratio = torch.exp(train_fast.log_prob(loc, scale, u[idx]) - logp[idx])
                pg = -torch.min(ratio * adv[idx], ratio.clamp(0.8, 1.2) * adv[idx]).mean()
                vloss = nn.functional.smooth_l1_loss(critic(state[idx]), ret[idx])
                loss = pg + vloss - 1e-4 * torch.log(scale).mean()
                optim.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(params, 1.0)
                optim.step()
    return batches * frames * m / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    from _common import machine

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="gather")
    ap.add_argument("--robot-steps", type=int, default=1_200_000, help="robot-steps per measured run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--agree", type=int, default=0, metavar="SEEDS",
                    help="also train both trainers SEEDS times at --agree-steps and compare their test success")
    ap.add_argument("--agree-steps", type=int, default=1_000_000)
    ap.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "trainer"),
                    help="path without extension: writes .md and .json")
    args = ap.parse_args(argv)
    from undulating_marl.envs.tasks import ALL_TASKS, task_name

    m = ALL_TASKS[task_name(args.task)].n_agents
    frames = whole_batches(args.robot_steps, m)
    torchrl_cmd = ["baselines/train_mappo_torchrl.py", "--task", args.task, "--num-envs", str(NUM_ENVS),
                   "--frames", str(frames), "--frames-per-batch", str(NUM_ENVS * STEPS), "--epochs", str(EPOCHS),
                   "--minibatch", str(MINIBATCH)]
    fast_cmd = ["baselines/train_fast.py", "--task", args.task, "--algo", "mappo", "--num-envs", str(NUM_ENVS),
                "--steps", str(STEPS), "--robot-steps", str(frames * m), "--epochs", str(EPOCHS),
                "--minibatch", str(MINIBATCH)]
    rows: dict[str, list[float]] = {"train_mappo_torchrl.py": [], "train_fast.py --algo mappo": [], "ceiling": []}
    for r in range(args.repeats):  # interleaved, so that a slow spell of the machine hits all three
        rows["train_mappo_torchrl.py"].append(_run(torchrl_cmd))
        rows["train_fast.py --algo mappo"].append(_run(fast_cmd))
        rows["ceiling"].append(ceiling(args.task, frames * m))
        print(f"repeat {r + 1}: " + ", ".join(f"{k} {v[-1]:,.0f}" for k, v in rows.items()), flush=True)
    med = {k: float(np.median(v)) for k, v in rows.items()}
    data = {"machine": machine(), "python": platform.python_version(), "task": args.task,
            "robot_steps_per_run": frames * m, "repeats": args.repeats, "num_envs": NUM_ENVS, "steps": STEPS,
            "epochs": EPOCHS, "minibatch_frames": MINIBATCH, "runs": rows, "median": med,
            "fast_over_torchrl": med["train_fast.py --algo mappo"] / med["train_mappo_torchrl.py"],
            "fast_over_ceiling": med["train_fast.py --algo mappo"] / med["ceiling"],
            "torchrl_over_ceiling": med["train_mappo_torchrl.py"] / med["ceiling"],
            "date": time.strftime("%Y-%m-%d"), "command": "python benchmarks/bench_trainer.py " + " ".join(argv or [])}
    if args.agree:
        data["agreement"] = agreement(args.task, args.agree_steps, args.agree)
    with open(args.out + ".json", "w") as f:
        json.dump(data, f, indent=1)
    lines = ["# Trainer speed", "",
             f"`python benchmarks/bench_trainer.py` on {data['machine']['cpu']} ({data['machine']['cores']} cores), "
             f"{data['date']}: MAPPO on `{args.task}`, "
             f"{NUM_ENVS} envs x {STEPS} steps per batch, {EPOCHS} epochs of minibatches of {MINIBATCH} frames, "
             f"{frames * m:,} robot-steps per run; median of {args.repeats} interleaved repeats, robot-steps/s.", "",
             "| trainer | robot-steps/s | of the ceiling |", "|---|---:|---:|"]
    for k, v in med.items():
        lines.append(f"| {k} | {v:,.0f} | {v / med['ceiling']:.2f} |")
    lines += ["", f"`train_fast.py` runs {data['fast_over_torchrl']:.2f}x the TorchRL script. The ceiling is the "
              "same networks with one forward per sample and the same update epochs over synthetic data, with no "
              "env (`ceiling()` in this file).", ""]
    if args.agree:
        ag = data["agreement"]
        lines += [f"Same learning per sample: both trainers at {ag['robot_steps']:,} robot-steps, seeds 0-{ag['seeds'] - 1}, "
                  f"each run's deterministic policy on `{args.task}`'s {ag['fields']} test fields:", "",
                  "| trainer | success per run | mean | score per run | mean |", "|---|---|---:|---|---:|"]
        for k, r in ag["runs"].items():
            lines.append(f"| {k} | {', '.join(f'{x:.2f}' for x in r['success'])} | {np.mean(r['success']):.2f} | "
                         f"{', '.join(f'{x:.2f}' for x in r['score'])} | {np.mean(r['score']):.2f} |")
        lines.append("")
    with open(args.out + ".md", "w") as f:
        f.write("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
