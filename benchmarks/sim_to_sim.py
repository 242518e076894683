"""Sim-to-sim: learned baselines trained on one robot model, tested on the other.

A policy trained in a simulator meets another. Every finished cell of the full protocol
(``benchmarks/results/protocol_v3/<task>/<algo>_seed<k>/``, trained on the kinematic
robot of ``formation_v3``), and every cell trained the same way on the dynamic robot
(``benchmarks/results/sim_to_sim_dynamic/``: ``train_fast.py`` with the protocol's
arguments and ``--env '{"robot": {"motion": "dynamic"}}'``), plays its task's 40 test
fields twice: on the kinematic robot and on ``RobotConfig(motion="dynamic")``
(``undulating_marl.core.motion.dynamic``: velocities in the state, tyre friction, load
transfer, free casters), in both policy modes, with its best policy (``best_policy.pt``,
the one the absolute metric uses) and the trainer's env settings (its robot replaced). The scripted ``paper`` and ``safe`` controllers meet the same
fields on both robots, for scale. Reported per task and algorithm: success and the
normalised score on each robot (mean over seeds with a 95% t-interval) and the paired
change, dynamic minus kinematic (mean over seeds with its t-interval).

The test fields are held out: neither the policies nor the dynamic model were tuned on
them (the dynamic model's settings are the MuJoCo robot's of ``fidelity_mujoco.py``).

Resumable by cell: each (cell, robot, mode) lands in ``benchmarks/results/sim_to_sim.json``
as it finishes and is skipped when the file holds it; the table
(``benchmarks/results/sim_to_sim.md``) is rewritten from the file each time.

    python benchmarks/sim_to_sim.py                    # every finished cell
    python benchmarks/sim_to_sim.py --tasks gather_lead
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time
from typing import Any

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "baselines"))
sys.path.insert(0, ROOT)

RUNS = ",".join(os.path.join(ROOT, "benchmarks", "results", f) for f in ("protocol_v3", "sim_to_sim_dynamic"))
OUT = os.path.join(ROOT, "benchmarks", "results", "sim_to_sim")
ROBOTS = {"kinematic": {}, "dynamic": {"robot": {"motion": "dynamic"}}}
SCRIPTED = ("paper", "safe")


def finished_cells(runs: str, tasks: list[str] | None) -> list[dict[str, Any]]:
    """The cells of ``runs`` (comma-separated folders) whose training completed, in a
    stable order, each with the robot it was trained on (``trained``)."""
    from undulating_marl.envs.settings import parse_json_settings

    out = []
    paths = sorted(p for r in runs.split(",") if r for p in glob.glob(os.path.join(r, "*", "*_seed*", "timing.json")))
    for timing in paths:
        with open(timing) as f:
            t = json.load(f)
        folder = os.path.dirname(timing)
        if t.get("stopped") != "completed" or not os.path.exists(os.path.join(folder, "best_policy.pt")):
            continue
        if tasks and t["task"] not in tasks:
            continue
        env = t["args"].get("env") or "{}"
        robot = parse_json_settings(env).get("robot") or {}
        trained = robot.get("motion") or ("dynamic" if robot.get("dynamic") else
                                          "traction" if robot.get("traction") else "kinematic")
        out.append({"folder": folder, "task": t["task"], "task_id": t["task_id"], "algo": t["algo"],
                    "seed": int(t["args"]["seed"]), "env": env, "trained": trained})
    return out


def evaluate(cell: dict[str, Any], robot: str, mode: str) -> dict[str, Any]:
    """One cell's best policy on its task's 40 test fields with ``robot``, in ``mode``."""
    import benchmark
    import train_fast

    from undulating_marl.envs.settings import parse_json_settings
    from undulating_marl.envs.tasks import TASKS

    overrides = {k: v for k, v in parse_json_settings(cell["env"]).items() if k != "robot"}
    overrides.update(ROBOTS[robot])
    fields = benchmark._fields("test", TASKS[cell["task"]], 40)
    with train_fast.one_torch_thread():
        act = benchmark.actor_policy(train_fast.load_actor(os.path.join(cell["folder"], "best_policy.pt"),
                                                           mode == "stochastic", cell["seed"]))
        res = benchmark.run_cell(cell["task"], "test", act, fields, 0, overrides)
    return _summary(res)


def evaluate_scripted(task: str, variant: str, robot: str) -> dict[str, Any]:
    import benchmark

    from undulating_marl.envs.tasks import TASKS

    fields = benchmark._fields("test", TASKS[task], 40)
    return _summary(benchmark.run_cell(task, "test", variant, fields, 0, ROBOTS[robot]))


def _summary(res: dict[str, Any]) -> dict[str, Any]:
    score = [s for s in res["score"] if s is not None]
    return {"episodes": int(res["episodes"]), "success": float(np.mean(res["success"])),
            "score": float(np.mean(score)) if score else None,
            "topples": float(np.mean(res["topples"])), "collision_steps": float(np.mean(res["collision_steps"]))}


def _key(*parts: Any) -> str:
    return "/".join(str(p) for p in parts)


def table(results: dict[str, Any]) -> str:
    from undulating_marl.tools.stats import mean_ci

    def ci(values: list[float]) -> str:
        m = mean_ci(values)
        if m["n"] == 0:
            return "-"
        return f"{m['mean']:.2f}" + (f" +- {m['ci95']:.2f}" if m["n"] > 1 else "")

    cells: dict[tuple[str, str, str, str], dict[int, dict[str, Any]]] = {}
    for key, r in results.items():
        if not key.startswith("cell/"):
            continue
        _, task_id, algo, trained, seed, robot, mode = key.split("/")
        cells.setdefault((task_id, algo, trained, mode), {}).setdefault(int(seed), {})[robot] = r
    md = ["# Sim-to-sim: trained on one robot model, tested on the other", "",
          "Generated by `python benchmarks/sim_to_sim.py` from the finished cells of `benchmarks/results/protocol_v3/` "
          "(trained on the kinematic robot) and `benchmarks/results/sim_to_sim_dynamic/` (trained the same way on "
          "the dynamic robot), 30 M robot-steps each: each cell's best policy on its task's 40 held-out test fields, "
          "on the kinematic robot and on `RobotConfig(motion=\"dynamic\")`. Mean over seeds with a 95% t-interval; "
          "the change is dynamic minus kinematic, paired by seed.", "",
          "| task | algorithm | trained on | mode | seeds | success: kinematic | success: dynamic | change | "
          "score: kinematic | score: dynamic | change |", "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for (task_id, algo, trained, mode), seeds in sorted(cells.items()):
        both = [s for s in seeds.values() if "kinematic" in s and "dynamic" in s]
        if not both:
            continue
        sk = [s["kinematic"]["success"] for s in both]
        sd = [s["dynamic"]["success"] for s in both]
        ck = [s["kinematic"]["score"] for s in both if s["kinematic"]["score"] is not None]
        cd = [s["dynamic"]["score"] for s in both if s["dynamic"]["score"] is not None]
        dsucc = [b - a for a, b in zip(sk, sd, strict=True)]
        dscore = [s["dynamic"]["score"] - s["kinematic"]["score"] for s in both
                  if s["kinematic"]["score"] is not None and s["dynamic"]["score"] is not None]
        md.append(f"| `{task_id}` | {algo.upper()} | {trained} | {mode} | {len(both)} | {ci(sk)} | {ci(sd)} | "
                  f"{ci(dsucc)} | "
                  f"{ci(ck)} | {ci(cd)} | {ci(dscore)} |")
    scripted = sorted({tuple(k.split("/")[1:3]) for k in results if k.startswith("scripted/")})
    if scripted:
        md += ["", "Scripted controllers on the same fields (one run each):", "",
               "| task | controller | success: kinematic | success: dynamic | score: kinematic | score: dynamic | "
               "topples per episode: kinematic / dynamic |", "|---|---|---:|---:|---:|---:|---|"]
        for task, variant in scripted:
            k = results.get(_key("scripted", task, variant, "kinematic"))
            d = results.get(_key("scripted", task, variant, "dynamic"))
            if not (k and d):
                continue
            f = (lambda x: "-" if x is None else f"{x:.2f}")  # noqa: E731
            md.append(f"| `{task}` | `{variant}` | {k['success']:.2f} | {d['success']:.2f} | {f(k['score'])} | "
                      f"{f(d['score'])} | {k['topples']:.2f} / {d['topples']:.2f} |")
    return "\n".join(md) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default=RUNS, help="comma-separated folders of cells (default: "
                    "benchmarks/results/protocol_v3 and benchmarks/results/sim_to_sim_dynamic)")
    ap.add_argument("--tasks", default="", help="comma-separated tasks (default: every task with a finished cell)")
    ap.add_argument("--out", default=OUT, help="writes <out>.json and <out>.md")
    ap.add_argument("--modes", default="stochastic,deterministic")
    args = ap.parse_args(argv)
    from undulating_marl.tools.protocol import MODES

    modes = [m for m in args.modes.split(",") if m]
    bad = [m for m in modes if m not in MODES]
    if bad:
        raise SystemExit(f"--modes: unknown {bad}; known: {list(MODES)}")
    tasks = [t for t in args.tasks.split(",") if t] or None
    path = args.out + ".json"
    results: dict[str, Any] = {}
    if os.path.exists(path):
        with open(path) as f:
            results = json.load(f)
        for key in [k for k in results if k.startswith("cell/") and k.count("/") == 5]:
            # a key of before the trained robot was part of it: those cells were all kinematic
            parts = key.split("/")
            results["/".join(parts[:3] + ["kinematic"] + parts[3:])] = results.pop(key)

    def save() -> None:
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(results, f, indent=1, sort_keys=True)
        os.replace(tmp, path)
        with open(args.out + ".md", "w") as f:
            f.write(table(results))

    cells = finished_cells(args.runs, tasks)
    for cell in cells:
        for robot in ROBOTS:
            for mode in modes:
                key = _key("cell", cell["task_id"], cell["algo"], cell["trained"], cell["seed"], robot, mode)
                if key in results:
                    continue
                t0 = time.perf_counter()
                results[key] = {**evaluate(cell, robot, mode), "seconds": time.perf_counter() - t0}
                save()
                print(f"{key}: success {results[key]['success']:.2f} score {results[key]['score']}", flush=True)
    for task in sorted({c["task"] for c in cells}):
        for variant in SCRIPTED:
            for robot in ROBOTS:
                key = _key("scripted", task, variant, robot)
                if key not in results:
                    results[key] = evaluate_scripted(task, variant, robot)
                    save()
                    print(f"{key}: success {results[key]['success']:.2f}", flush=True)
    save()
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
