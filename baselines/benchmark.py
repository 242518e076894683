"""The task suite's baseline table: every task, every scripted baseline, on the test and
real splits -> ``benchmarks/BASELINES.md`` (``make benchmark``).

    python baselines/benchmark.py [--fields 40] [--tasks gather,...] [--out benchmarks/BASELINES.md]

For each task (:mod:`undulating_marl.envs.tasks`) and each scripted controller variant,
one episode on each of the first ``--fields`` test fields at most as hard as the task
(pinned with ``reset(options={"fields": ...})``, so every policy meets the same fields)
and on every real DEM crop, all in one batched env. Reported per cell: success rate with
a 95% Wilson interval, mean time to success (s) over the successful episodes, toppled
robots per episode, and collision steps per robot per episode. The test and real fields
are held out: nothing in the repository is tuned on them.

Learned baselines (IPPO on the batched SB3 env, MAPPO on TorchRL) over training seeds are
not in this table yet (see the issue notes).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
from typing import Any

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

POLICIES = ("paper", "paper_no_tilt", "lookahead", "safe_lookahead")


def _fields(split: str, task: Any, count: int) -> np.ndarray:
    """The test fields of the task's difficulty range, ``count`` of them evenly spread
    over it (all of them if fewer); every real crop."""
    from undulating_marl.core.splits import split_bank

    bank = split_bank(split)
    if split != "test":
        return np.arange(len(bank))
    pool = bank.pool(task.difficulty, task.min_difficulty)
    if len(pool) <= count:
        return pool
    return pool[np.round(np.linspace(0, len(pool) - 1, count)).astype(int)]


def run_cell(task: str, split: str, variant: str, fields: np.ndarray, seed: int = 0) -> dict[str, Any]:
    """One episode per field of ``fields`` for the scripted ``variant`` on ``task``."""
    from undulating_marl.baselines.policies import ScriptedPolicy
    from undulating_marl.core.task import DONE
    from undulating_marl.envs.tasks import task_settings
    from undulating_marl.envs.vector import FormationVecEnv

    b = len(fields)
    vec = FormationVecEnv(b, **task_settings(task, split))
    vec.reset(seed=seed, options={"fields": fields})
    policy = ScriptedPolicy(vec, variant)
    done = np.zeros(b, bool)
    success = np.zeros(b, bool)
    length = np.zeros(b)
    topples = np.zeros(b)
    collisions = np.zeros(b)
    n = vec.n
    while not done.all():
        _, _, term, trunc, info = vec.step(policy.act_batch(vec.world))
        live = ~done
        collisions[live] += info["terms"]["collision"][live].sum(axis=1)
        topples[live] += info["terms"]["toppled"][live].sum(axis=1)
        ended = info["_final"] & live
        if ended.any():
            phase = info["final_measures"]["phase"]
            success[ended] = phase[ended] == DONE
            length[ended] = info["episode_length"][ended]
            done |= ended
    dt = vec.config.sim.dt
    return {"episodes": b, "success": success, "time": length * dt, "topples": topples,
            "collision_steps": collisions / n}


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a rate k / n."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return mid - half, mid + half


def _fmt(r: dict[str, Any]) -> str:
    k, n = int(r["success"].sum()), r["episodes"]
    lo, hi = wilson(k, n)
    t = r["time"][r["success"]]
    ts = f"{t.mean():.0f}" if t.size else "-"
    return (f"{k / n:.2f} [{lo:.2f}, {hi:.2f}] | {ts} | {r['topples'].mean():.2f} | "
            f"{r['collision_steps'].mean():.1f}")


def main(argv: list[str] | None = None) -> int:
    from undulating_marl.envs.tasks import TASKS, card

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=int, default=40, help="test fields per task (default 40)")
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task names")
    ap.add_argument("--policies", default=",".join(POLICIES))
    ap.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "BASELINES.md"))
    ap.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    args = ap.parse_args(argv)
    tasks = args.tasks.split(",")
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        ap.error(f"unknown task(s) {unknown}; known: {sorted(TASKS)}")
    if args.fields < 1:
        ap.error("--fields must be at least 1")
    if os.path.exists(args.out) and not args.overwrite and os.path.abspath(args.out) != os.path.abspath(
            os.path.join(ROOT, "benchmarks", "BASELINES.md")):
        ap.error(f"{args.out} exists; pass --overwrite to replace it")
    t0 = time.perf_counter()
    lines = ["# Baselines of the task suite", "",
             f"Generated by `python baselines/benchmark.py --fields {args.fields}` (`make benchmark`) on "
             f"{datetime.date.today()}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
             f"Python {platform.python_version()}, numpy {np.__version__}.", "",
             f"Scripted baselines only; one episode per field. **test**: {args.fields} frozen test fields spread "
             "evenly over the task's difficulty range; **real**: the 56 real DEM crops. "
             "Held out: nothing is tuned on them. Cells: success rate [95% Wilson interval] | mean time to "
             "success (s) | toppled robots per episode | collision steps per robot per episode.", ""]
    for name in tasks:
        t = TASKS[name]
        lines += [f"## `{name}` ({t.level})", "", card(name), "",
                  "| policy | split | success [95% CI] | time (s) | topples | collision steps |",
                  "|---|---|---|---:|---:|---:|"]
        for split in ("test", "real"):
            fields = _fields(split, t, args.fields)
            for variant in args.policies.split(","):
                r = run_cell(name, split, variant, fields)
                lines.append(f"| `{variant}` | {split} ({len(fields)}) | {_fmt(r)} |")
                print(f"{name} {split} {variant}: {_fmt(r)}", flush=True)
        lines.append("")
    lines.append(f"Total {time.perf_counter() - t0:.0f} s.")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
