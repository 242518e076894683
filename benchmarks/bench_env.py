"""Speed of one ParallelEnv (10 robots, random actions) and of the batched scripted
controller. Medians over repeats.

    python benchmarks/bench_env.py [--quick]

Targets (issues 3 and 4, 2-core machine): >= 5,000 env-steps/s for the single env;
>= 500,000 robot-steps/s for the scripted controller (tilt on, 21 candidates) at B=1024.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, median_rate, write_results  # noqa: E402

import undulating_marl as um  # noqa: E402
from undulating_marl.controller import control, controller_variant  # noqa: E402
from undulating_marl.world import EnvConfig, World  # noqa: E402


def bench_parallel_env(repeats: int) -> dict:
    env = um.parallel_env(max_cycles=10**9)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents} for _ in range(64)]
    box = {"k": 0}

    def one() -> None:
        env.step(acts[box["k"] % 64])
        box["k"] += 1

    return median_rate(one, 1, repeats=repeats)


def bench_controller(batch: int, variant: str, repeats: int) -> dict:
    world = World(EnvConfig(), batch=batch)
    world.reset(seed=0)
    cfg = controller_variant(variant)

    def one() -> None:
        control(world.robots, world.task, world.terrain, world.robot_cfg, world.sim, world.task_cfg, cfg)

    return median_rate(one, batch * world.n, repeats=repeats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    rep = 3 if args.quick else 7
    env_r = bench_parallel_env(rep)
    print(f"ParallelEnv: {env_r['median']:,.0f} env-steps/s", flush=True)
    ctrl = []
    for variant in ("paper", "paper_no_tilt"):
        for b in (1, 64, 1024):
            r = bench_controller(b, variant, rep)
            ctrl.append({"variant": variant, "batch": b, **r})
            print(f"controller {variant} B={b}: {r['median']:,.0f} robot-steps/s", flush=True)
    info = machine()
    md = ["# Env and controller benchmark", "",
          f"Machine: {info['cpu']}, {info['cores']} cores; Python {info['python']}; {info['date']}.", "",
          f"Single ParallelEnv, 10 robots, random actions: **{env_r['median']:,.0f} env-steps/s** "
          f"(min {env_r['min']:,.0f}, max {env_r['max']:,.0f}); target 5,000: "
          f"{'met' if env_r['median'] >= 5000 else 'MISSED'} ({env_r['median'] / 5000:.2f}x).", "",
          "Scripted controller `control()` alone (gathering phase, default config):", "",
          "| variant | batch | robot-steps/s (median) | min | max |", "|---|---:|---:|---:|---:|"]
    for r in ctrl:
        md.append(f"| {r['variant']} | {r['batch']} | {r['median']:,.0f} | {r['min']:,.0f} | {r['max']:,.0f} |")
    hit = next(r for r in ctrl if r["variant"] == "paper" and r["batch"] == 1024)["median"]
    md += ["", f"Target 500,000 robot-steps/s with tilt on at B=1024: "
           f"{'met' if hit >= 500000 else 'MISSED'} ({hit / 500000:.2f}x)."]
    write_results("env", {"machine": info, "parallel_env": env_r, "controller": ctrl}, "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
