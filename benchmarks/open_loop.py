"""The open-loop baseline on every suite task: does a task need its observations at all?

SMACv2 asks it of every benchmark: a policy that sees only the time step (and which robot
it is), trained like the others, shows which tasks a fixed plan of moves can solve. Such
a task does not test coordination or perception. Here the policy is
``baselines/train_fast.py --open-loop`` (MAPPO: the centralised critic still reads the
state, the actor only ``open_loop_features``), trained on the task's train split for
``--robot-steps``, ``--seeds`` runs; each run's deterministic policy then meets the task's
40 test fields (``benchmark.run_cell``, one episode per field). The table gives success
and the normalised score (``envs.tasks.task_score``) per run and their means.

Resumable by cell: each (task, seed) lands in ``benchmarks/results/open_loop.json`` as it
finishes and is skipped when the file holds it (``--fresh`` starts over).

    python benchmarks/open_loop.py                       # 7 tasks x 2 seeds x 3 M robot-steps
    python benchmarks/open_loop.py --tasks gather --seeds 1 --robot-steps 300000   # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "baselines"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

OUT = os.path.join(ROOT, "benchmarks", "results", "open_loop")


def cell(task: str, seed: int, robot_steps: int) -> dict[str, object]:
    """Train one open-loop run and evaluate it on the task's 40 test fields."""
    import benchmark
    import train_fast

    from undulating_marl.envs.tasks import TASKS

    with tempfile.TemporaryDirectory() as tmp:
        run = os.path.join(tmp, "run")
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "baselines/train_fast.py", "--task", task, "--algo", "mappo", "--open-loop",
                        "--robot-steps", str(robot_steps), "--seed", str(seed), "--out", run], check=True, cwd=ROOT,
                       capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        act = benchmark.actor_policy(train_fast.load_actor(os.path.join(run, "policy_net.pt")))  # open-loop
        with open(os.path.join(run, "timing.json")) as f:
            trained = json.load(f)["robot_steps"]

    t = TASKS[task]
    fields = benchmark._fields("test", t, 40)
    res = benchmark.run_cell(task, "test", act, fields)
    return {"task": t.id, "seed": seed, "robot_steps": trained, "train_seconds": seconds, "fields": len(fields),
            "success": float(np.mean(res["success"])), "score": float(np.mean(res["score"]))}


def main(argv: list[str] | None = None) -> int:
    from _common import machine

    from undulating_marl.envs.tasks import TASKS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--robot-steps", type=int, default=3_000_000)
    ap.add_argument("--out", default=OUT, help="path without extension: .json (the cells) and .md (the table)")
    ap.add_argument("--fresh", action="store_true", help="discard the cells already in --out.json")
    args = ap.parse_args(argv)
    import benchmark

    try:
        tasks = benchmark.suite_tasks(args.tasks)
    except ValueError as exc:
        ap.error(str(exc))
    data: dict[str, object] = {"cells": []}
    if os.path.exists(args.out + ".json") and not args.fresh:
        with open(args.out + ".json") as f:
            data = json.load(f)
    cells: list[dict] = data["cells"]  # type: ignore[assignment]
    for task in tasks:
        for seed in range(args.seeds):
            if any(c["task"] == TASKS[task].id and c["seed"] == seed and c["robot_steps"] >= args.robot_steps
                   for c in cells):
                continue
            c = cell(task, seed, args.robot_steps)
            cells.append(c)
            print(f"{c['task']} seed {seed}: success {c['success']:.2f}, score {c['score']:.2f} "
                  f"({c['train_seconds']:.0f} s of training)", flush=True)
            data.update(machine=machine(), command="python benchmarks/open_loop.py " + " ".join(argv or []))
            with open(args.out + ".json", "w") as f:  # each finished cell lands at once
                json.dump(data, f, indent=1)
    lines = ["# The open-loop baseline", "",
             "`python benchmarks/open_loop.py`: `baselines/train_fast.py --open-loop` (MAPPO; the actor sees only the "
             "time step and its robot's index), trained on each task's train split; each run's deterministic policy "
             "on the task's 40 test fields (held out). Machine: "
             f"{data['machine']['cpu']} ({data['machine']['cores']} cores).", "",  # type: ignore[index]
             "| task | robot-steps per run | success per run | mean | score per run | mean |",
             "|---|---:|---|---:|---|---:|"]
    by_task: dict[str, list[dict]] = {}
    for c in cells:
        by_task.setdefault(c["task"], []).append(c)
    for tid, cs in by_task.items():
        cs = sorted(cs, key=lambda c: c["seed"])
        succ = ", ".join(f"{c['success']:.2f}" for c in cs)
        score = ", ".join(f"{c['score']:.2f}" for c in cs)
        lines.append(f"| `{tid}` | {cs[0]['robot_steps']:,} | {succ} | {np.mean([c['success'] for c in cs]):.2f} | "
                     f"{score} | {np.mean([c['score'] for c in cs]):.2f} |")
    lines += ["", "Score: 0 at the random policy's mean, 1 at the best scripted policy's "
              "(`undulating_marl/envs/task_scores.json`). A task that this policy solves does not test "
              "perception or coordination.", ""]
    with open(args.out + ".md", "w") as f:
        f.write("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
