"""The benchmark suite: our environment side by side with peers, and how cost grows.

    make bench                      # installs the benchmarks extra, runs everything
    python benchmarks/bench_suite.py [--quick] [--only single,batched,training,controller,growth,bank]

Each figure is the median of several timed repeats after a warm-up (see
``_common.median_rate``); ratios ours/peer are measured in the same run. Writes
``benchmarks/RESULTS.md`` and ``benchmarks/results/suite.json``; a partial run (``--only``)
writes ``benchmarks/results/<sections>.md`` and its ``.json`` instead, so that it never
replaces the whole suite's report (``--out`` names another file).

Sections
    single      one environment, 10 robots/agents, random actions: our ParallelEnv,
                mpe2 ``simple_spread_v3`` and ``simple_formation_v2`` (PettingZoo API),
                VMAS (one environment: our 10-robot diff-drive scenario and
                ``navigation``)
    batched     our FormationVecEnv against VMAS (CPU) at B = 1, 64, 1024, 8192
    training    SB3 PPO timesteps per second: our SB3VecEnv against mpe2
                ``simple_spread_v3`` through SuperSuit, same policy and hyperparameters
    controller  the scripted controller, batched, with and without tilt stabilisation
    growth      cost per robot-step against the number of robots and the heightmap
                size; a single env with 300 robots; memory per environment
    bank        per-environment terrain (a bank of fields) against one shared field
    tasks       every suite task at B = 1024 with its own settings, against the default
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time
import tracemalloc
from importlib import metadata
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, median_rate  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
TARGETS = {
    "single_vs_spread": 8.0,  # x mpe2 simple_spread_v3 env-steps/s
    "batched_robot_steps": 2_000_000,  # robot-steps/s at B=1024
    "batched_vs_vmas_diff_drive": 1.5,
    "training_vs_supersuit": 1.5,
    "controller_tilt_1024": 500_000,
    "controller_safe_1024": 200_000,
    "single_env_steps": 5_000,
    "single_300_robots": 500,
}


def _versions() -> dict[str, str | None]:
    out = {}
    for pkg in ("numpy", "numba", "torch", "stable_baselines3", "supersuit", "mpe2", "vmas", "pettingzoo", "gymnasium"):
        try:
            out[pkg] = metadata.version(pkg.replace("_", "-"))
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def _skip(name: str, exc: BaseException) -> dict[str, Any]:
    print(f"  {name}: skipped ({type(exc).__name__}: {exc})", flush=True)
    return {"skipped": f"{type(exc).__name__}: {exc}"}


# ---------------------------------------------------------------------- single env
def _pz_rate(env: Any, repeats: int) -> dict[str, Any]:
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = []
    for _ in range(16):
        d = {}
        for a in env.agents:
            sp = env.action_space(a)
            d[a] = rng.uniform(sp.low, sp.high).astype(sp.dtype)
        acts.append(d)
    box = {"k": 0}

    def one() -> None:
        env.step(acts[box["k"] % 16])
        box["k"] += 1

    r = median_rate(one, 1, repeats=repeats)
    r["agents"] = len(env.agents)
    return r


def _vmas_rate(scenario: str, batch: int, n: int, repeats: int) -> dict[str, Any]:
    import torch
    from peers import vmas_env

    torch.manual_seed(0)
    env = vmas_env(scenario, batch, n)
    env.reset()
    acts = [[torch.rand(batch, 2) * 2 - 1 for _ in env.agents] for _ in range(4)]
    box = {"k": 0}

    def one() -> None:
        env.step(acts[box["k"] % 4])
        box["k"] += 1

    return median_rate(one, batch, repeats=repeats)


def section_single(repeats: int) -> dict[str, Any]:
    from peers import mpe2_parallel

    import undulating_marl as um

    out: dict[str, Any] = {}
    print("single environment, 10 robots, random actions", flush=True)
    out["ours"] = _pz_rate(um.parallel_env(max_cycles=10**9, controlled="all"), repeats)  # 10 agents, as mpe2 N=10
    print(f"  ours ParallelEnv: {out['ours']['median']:,.0f} env-steps/s", flush=True)
    for name in ("simple_spread_v3", "simple_formation_v2"):
        try:
            out[f"mpe2_{name}"] = _pz_rate(mpe2_parallel(name, 10), repeats)
            print(f"  mpe2 {name}: {out[f'mpe2_{name}']['median']:,.0f} env-steps/s", flush=True)
        except Exception as exc:  # a missing or broken peer skips its row
            out[f"mpe2_{name}"] = _skip(name, exc)
    for scen in ("diff_drive", "navigation"):
        try:
            out[f"vmas_{scen}"] = _vmas_rate(scen, 1, 10, repeats)
            print(f"  VMAS {scen} (1 env): {out[f'vmas_{scen}']['median']:,.0f} env-steps/s", flush=True)
        except Exception as exc:
            out[f"vmas_{scen}"] = _skip(f"vmas {scen}", exc)
    return out


# ---------------------------------------------------------------------- batched
def _ours_batched(batch: int, n: int, repeats: int, **settings: Any) -> dict[str, Any]:
    from undulating_marl.envs.vector import FormationVecEnv

    env = FormationVecEnv(batch, max_cycles=10**9, n_robots=n, **{"controlled": "all", **settings})
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (batch, n, 2)).astype(np.float32) for _ in range(4)]
    box = {"k": 0}

    def one() -> None:
        env.step(acts[box["k"] % 4])
        box["k"] += 1

    return median_rate(one, batch * n, repeats=repeats)


def section_batched(repeats: int, batches: tuple[int, ...]) -> dict[str, Any]:
    print("batched, 10 robots per environment (robot-steps/s)", flush=True)
    out: dict[str, Any] = {}
    for b in batches:
        row: dict[str, Any] = {"ours": _ours_batched(b, 10, repeats)}
        for scen in ("diff_drive", "navigation"):
            if scen == "navigation" and b > 1024:
                row[f"vmas_{scen}"] = {"skipped": "navigation's lidar makes B=8192 take minutes per repeat here"}
                continue
            try:
                r = _vmas_rate(scen, b, 10, repeats)
                row[f"vmas_{scen}"] = {k: (v * 10 if k in ("median", "min", "max") else v) for k, v in r.items()}
            except Exception as exc:
                row[f"vmas_{scen}"] = _skip(f"vmas {scen}", exc)
        out[str(b)] = row
        print(f"  B={b}: ours {row['ours']['median']:,.0f}; VMAS diff-drive "
              f"{row['vmas_diff_drive'].get('median', float('nan')):,.0f}", flush=True)
    return out


# ---------------------------------------------------------------------- training
PPO_KW = {"n_steps": 64, "batch_size": 1280, "n_epochs": 5, "learning_rate": 3e-4, "gamma": 0.98,
          "policy_kwargs": {"net_arch": [64, 64]}, "device": "cpu", "seed": 0, "verbose": 0}


def _ppo_rate(make: Any, repeats: int, seeded: bool = True) -> dict[str, Any]:
    from stable_baselines3 import PPO

    env = make()
    # SuperSuit's ConcatVecEnv has no seed(), which PPO(seed=...) calls: unseeded there.
    model = PPO("MlpPolicy", env, **{**PPO_KW, "seed": PPO_KW["seed"] if seeded else None})
    per_iter = PPO_KW["n_steps"] * env.num_envs
    model.learn(per_iter)  # warm-up
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.learn(2 * per_iter, reset_num_timesteps=False)
        rates.append(2 * per_iter / (time.perf_counter() - t0))
    env.close()
    rates.sort()
    return {"median": rates[len(rates) // 2], "min": rates[0], "max": rates[-1], "repeats": repeats,
            "slots": env.num_envs}


def section_training(repeats: int) -> dict[str, Any]:
    print("SB3 PPO training, 8 environments x 10 agents = 80 slots, same hyperparameters", flush=True)
    out: dict[str, Any] = {"hyperparameters": {k: v for k, v in PPO_KW.items() if k != "policy_kwargs"}}

    def ours():
        from undulating_marl.envs.sb3 import SB3VecEnv
        from undulating_marl.envs.tasks import task_settings

        return SB3VecEnv(8, **task_settings("paper_gather_lead"))

    def supersuit_mpe2():
        import mpe2.simple_spread_v3 as spread
        import supersuit as ss

        env = spread.parallel_env(N=10, max_cycles=25, continuous_actions=True)
        env = ss.pettingzoo_env_to_vec_env_v1(env)
        return ss.concat_vec_envs_v1(env, 8, num_cpus=0, base_class="stable_baselines3")

    for name, make in (("ours", ours), ("supersuit_mpe2_simple_spread_v3", supersuit_mpe2)):
        try:
            out[name] = _ppo_rate(make, repeats, seeded=name == "ours")
            print(f"  {name}: {out[name]['median']:,.0f} timesteps/s", flush=True)
        except Exception as exc:
            out[name] = _skip(name, exc)
    return out


# ---------------------------------------------------------------------- controller
CONTROLLER_ROWS = ("paper", "paper_no_tilt", "safe_lookahead", "safe")


def section_controller(repeats: int) -> dict[str, Any]:
    from undulating_marl.core.world import EnvConfig, World
    from undulating_marl.policies.controller import control, controller_variant

    print("scripted controller, batched (robot-steps/s of control())", flush=True)
    out: dict[str, Any] = {}
    for variant in CONTROLLER_ROWS:
        for b in (1, 64, 1024):
            world = World(EnvConfig(), batch=b)
            world.reset(seed=0)
            cfg = controller_variant(variant)
            r = median_rate(lambda w=world, c=cfg: control(w.robots, w.task, w.terrain, w.robot_cfg, w.sim,
                                                           w.task_cfg, c), b * world.n, repeats=repeats)
            out[f"{variant}@{b}"] = r
            print(f"  {variant} B={b}: {r['median']:,.0f}", flush=True)
    return out


# ---------------------------------------------------------------------- growth
def section_growth(repeats: int, quick: bool) -> dict[str, Any]:
    import undulating_marl as um
    from undulating_marl.core.terrain import GaussianHillsTerrain, HeightmapTerrain

    print("growth", flush=True)
    out: dict[str, Any] = {"robots": {}, "robots_near": {}, "single_env": {}, "heightmap": {}, "memory": {}}
    for n in (3, 10, 30, 100, 300, 1000):
        b = max(1, 3000 // n)
        spread = max(60.0, 6.0 * np.sqrt(n))
        r = _ours_batched(b, n, repeats, formation="grid", start_spread=spread)
        out["robots"][str(n)] = {"batch": b, "robot_steps_per_s": r["median"], "us_per_robot_step": 1e6 / r["median"]}
        print(f"  n={n} (B={b}): {1e6 / r['median']:.2f} us per robot-step", flush=True)
        if n >= 30:  # eq. (4) over each robot's 8 nearest only: the neighbour structure end to end
            r = _ours_batched(b, n, repeats, formation="grid", start_spread=spread, swap_neighbours=8)
            out["robots_near"][str(n)] = {"batch": b, "robot_steps_per_s": r["median"],
                                          "us_per_robot_step": 1e6 / r["median"]}
            print(f"  n={n} (B={b}), swap_neighbours=8: {1e6 / r['median']:.2f} us per robot-step", flush=True)
    for label, extra in (("swap", {}), ("swap_neighbours=8", {"swap_neighbours": 8}),
                         ("fixed", {"allocation": "fixed"})):
        env = um.parallel_env(max_cycles=10**9, n_robots=300, formation="grid", start_spread=150.0,
                              controlled="all", **extra)
        r = _pz_rate(env, repeats)
        out["single_env"][label] = r
        print(f"  300 robots, one ParallelEnv, allocation {label}: {r['median']:,.0f} env-steps/s", flush=True)
    base = GaussianHillsTerrain.random(seed=0, n_hills=14)
    for side in (64, 256, 1024) if quick else (64, 256, 1024, 4096):
        hm = HeightmapTerrain.from_terrain(base, side)
        r = _ours_batched(1024, 10, repeats, terrain=hm)
        out["heightmap"][str(side)] = {"robot_steps_per_s": r["median"], "us_per_robot_step": 1e6 / r["median"],
                                      "heights_mb": hm.heights.nbytes / 1e6}
        print(f"  heightmap {side}^2: {1e6 / r['median']:.2f} us per robot-step", flush=True)
        del hm
        gc.collect()
    from undulating_marl.envs.vector import FormationVecEnv

    for b in (1, 1024):
        gc.collect()
        tracemalloc.start()
        env = FormationVecEnv(b, max_cycles=10**9, controlled="all")
        env.reset(seed=0)
        acts = np.zeros((b, 10, 2), np.float32)
        for _ in range(5):
            env.step(acts)
        cur, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        out["memory"][str(b)] = {"peak_bytes": peak, "held_bytes": cur, "peak_kb_per_env": peak / b / 1e3,
                                 "held_kb_per_env": cur / b / 1e3}
        print(f"  memory B={b}: peak {peak / b / 1e3:.1f} kB/env, held {cur / b / 1e3:.1f} kB/env", flush=True)
        del env
    return out


# ---------------------------------------------------------------------- per-environment terrain
def section_bank(repeats: int) -> dict[str, Any]:
    """B = 1024 with every environment on its own field of the train split against all of
    them on one field of it (the same grid, so the same interpolation work): the cost of
    per-environment terrain. Interleaved repeats, so that machine drift hits both alike."""
    from undulating_marl.core.splits import split_bank
    from undulating_marl.core.terrain import HeightmapTerrain

    print("per-environment terrain, B=1024, 10 robots (robot-steps/s)", flush=True)
    bank = split_bank("train", size=64)
    one = HeightmapTerrain(heights=bank.heights[bank.choose(np.random.default_rng(0), 1, 0.5)[0]],
                           cell_size=bank.cell_size, origin=bank.origin)
    out: dict[str, Any] = {"bank": [], "shared": []}
    for _ in range(2):  # interleave
        out["bank"].append(_ours_batched(1024, 10, repeats, terrain=bank, terrain_params={"difficulty": 0.5})["median"])
        out["shared"].append(_ours_batched(1024, 10, repeats, terrain=one)["median"])
    out["bank_median"] = float(np.median(out["bank"]))
    out["shared_median"] = float(np.median(out["shared"]))
    out["cost"] = out["shared_median"] / out["bank_median"]
    print(f"  own field per environment: {out['bank_median']:,.0f}; one shared field: {out['shared_median']:,.0f}; "
          f"cost {out['cost']:.2f}x", flush=True)
    return out


def section_tasks(repeats: int) -> dict[str, Any]:
    """Every suite task batched at B = 1024 with its own settings on its train split (field
    bank, height patch, self-allocation slots, sensing), random actions, against the
    default task in the same run: the cost per robot-step of each task, relative."""
    from undulating_marl.envs.tasks import TASKS, task_settings
    from undulating_marl.envs.vector import FormationVecEnv

    print("every suite task, B=1024, its own settings (robot-steps/s)", flush=True)

    def rate(settings: dict[str, Any]) -> float:
        env = FormationVecEnv(1024, **{**settings, "max_cycles": 10**9})
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        acts = [rng.uniform(-1, 1, (1024, env.n, 2)).astype(np.float32) for _ in range(4)]
        box = {"k": 0}

        def one() -> None:
            env.step(acts[box["k"] % 4])
            box["k"] += 1

        return float(median_rate(one, 1024 * env.n, repeats=repeats)["median"])

    out: dict[str, Any] = {"default": rate({})}
    for name in TASKS:
        out[name] = rate(dict(task_settings(name, "train")))
        print(f"  {name}: {out[name]:,.0f} ({out['default'] / out[name]:.2f}x the default's cost)", flush=True)
    return out


# ---------------------------------------------------------------------- report
def _m(x: Any) -> float:
    return float(x["median"]) if isinstance(x, dict) and "median" in x else float("nan")


def _verdict(value: float, target: float) -> str:
    if np.isnan(value):
        return "not measured"
    return f"met ({value / target:.2f}x of target)" if value >= target else \
        f"MISSED by {100 * (1 - value / target):.0f}% ({value / target:.2f}x of target)"


def report(res: dict[str, Any]) -> str:
    info = res["machine"]
    lines = ["# Benchmark results", "",
             f"Produced by `python benchmarks/bench_suite.py{' --quick' if res['quick'] else ''}"
             f"{' --only ' + res['only'] if res.get('only') else ''}` on "
             f"{info['date']}: {info['cpu']}, {info['cores']} cores, Python {info['python']}.", "",
             "Versions: " + ", ".join(f"{k} {v}" for k, v in res["versions"].items() if v), "",
             "Medians over repeats after a warm-up (min - max in brackets); ratios are ours / peer, "
             "measured in the same run.", ""]
    targets = []
    if "single" in res:
        s = res["single"]
        ours = _m(s["ours"])
        lines += ["## Single environment, 10 robots, random actions", "",
                  "| env | env-steps/s | agent-steps/s | ours / it |", "|---|---:|---:|---:|"]
        for key, label in (("ours", "undulating_marl ParallelEnv"), ("mpe2_simple_spread_v3", "mpe2 simple_spread_v3"),
                           ("mpe2_simple_formation_v2", "mpe2 simple_formation_v2"),
                           ("vmas_diff_drive", "VMAS diff-drive (ours, 1 env)"), ("vmas_navigation", "VMAS navigation (1 env)")):
            r = s.get(key, {})
            if "median" not in r:
                lines.append(f"| {label} | skipped | | |")
                continue
            lines.append(f"| {label} | {r['median']:,.0f} ({r['min']:,.0f} - {r['max']:,.0f}) | "
                         f"{10 * r['median']:,.0f} | {ours / r['median']:.1f}x |")
        targets.append(("single env >= 5,000 env-steps/s (issue 4)", _verdict(ours, TARGETS["single_env_steps"])))
        targets.append(("single env >= 8x mpe2 simple_spread_v3 (issue 6)",
                        _verdict(ours / _m(s.get("mpe2_simple_spread_v3")), TARGETS["single_vs_spread"])))
        lines.append("")
    if "batched" in res:
        lines += ["## Batched, 10 robots per environment (robot-steps/s)", "",
                  "| B | ours | VMAS diff-drive | ours / VMAS diff-drive | VMAS navigation |", "|---:|---:|---:|---:|---:|"]
        for b, row in res["batched"].items():
            o, v, nv = _m(row["ours"]), _m(row.get("vmas_diff_drive")), _m(row.get("vmas_navigation"))
            lines.append(f"| {b} | {o:,.0f} | {v:,.0f} | {o / v:.2f}x | {nv:,.0f} |")
        r1024 = res["batched"].get("1024", {})
        targets.append(("batched B=1024 >= 2,000,000 robot-steps/s (issues 5, 6)",
                        _verdict(_m(r1024.get("ours")), TARGETS["batched_robot_steps"])))
        targets.append(("batched B=1024 >= 1.5x VMAS diff-drive (issue 6)",
                        _verdict(_m(r1024.get("ours")) / _m(r1024.get("vmas_diff_drive")),
                                 TARGETS["batched_vs_vmas_diff_drive"])))
        lines.append("")
    if "training" in res:
        t = res["training"]
        o, p = _m(t.get("ours")), _m(t.get("supersuit_mpe2_simple_spread_v3"))
        lines += ["## SB3 PPO training (timesteps/s, 80 slots, MlpPolicy 64x64, same hyperparameters)", "",
                  f"Hyperparameters: `{t['hyperparameters']}`.", "",
                  "| env | timesteps/s |", "|---|---:|",
                  f"| undulating_marl SB3VecEnv (gathering_all, 8 envs x 10 robots) | {o:,.0f} |",
                  f"| mpe2 simple_spread_v3 (N=10) via SuperSuit (8 envs x 10 agents) | {p:,.0f} |",
                  "", f"Ratio ours / SuperSuit + mpe2: **{o / p:.2f}x**.", ""]
        targets.append(("PPO >= 1.5x SuperSuit + mpe2 (issues 5, 6)", _verdict(o / p, TARGETS["training_vs_supersuit"])))
    if "controller" in res:
        lines += ["## Scripted controller, batched (robot-steps/s of `control()`)", "",
                  "| variant | B=1 | B=64 | B=1024 |", "|---|---:|---:|---:|"]
        for v in CONTROLLER_ROWS:
            lines.append(f"| {v} | " + " | ".join(f"{_m(res['controller'].get(f'{v}@{b}')):,.0f}"
                                                   for b in (1, 64, 1024)) + " |")
        targets.append(("controller, tilt on (21 candidates), B=1024 >= 500,000 (issue 3)",
                        _verdict(_m(res["controller"].get("paper@1024")), TARGETS["controller_tilt_1024"])))
        targets.append(("controller `safe`, B=1024 >= 200,000 (issue 15)",
                        _verdict(_m(res["controller"].get("safe@1024")), TARGETS["controller_safe_1024"])))
        lines.append("")
    if "growth" in res:
        g = res["growth"]
        near = g.get("robots_near", {})
        lines += ["## Growth", "", "Cost per robot-step against robots per environment (B x n ~ 3000 robots, "
                  "random actions; default allocation = eq. (4) over all pairs, and eq. (4) over each "
                  "robot's 8 nearest, `swap_neighbours=8`):", "",
                  "| robots n | B | us per robot-step, eq. (4) all pairs | us per robot-step, swap_neighbours=8 |",
                  "|---:|---:|---:|---:|"]
        for n, r in g["robots"].items():
            nr = f"{near[n]['us_per_robot_step']:.2f}" if n in near else ""
            lines.append(f"| {n} | {r['batch']} | {r['us_per_robot_step']:.2f} | {nr} |")
        lines += ["", "Eq. (4) over all pairs. " + " ".join(_growth_fit(g["robots"]))]
        if near:
            lines += ["", "With `swap_neighbours=8` (n >= 30). " + " ".join(_growth_fit(near))]
        lines += ["", "One ParallelEnv with 300 robots (env-steps/s):", "", "| allocation | env-steps/s |", "|---|---:|"]
        for k, r in g["single_env"].items():
            lines.append(f"| {k} | {_m(r):,.0f} |")
        best = max((_m(r) for r in g["single_env"].values()), default=float("nan"))
        targets.append(("300 robots in one env >= 500 env-steps/s (issue 6), best allocation",
                        _verdict(best, TARGETS["single_300_robots"])))
        targets.append(("300 robots in one env, default eq. (4) over all pairs",
                        _verdict(_m(g["single_env"].get("swap")), TARGETS["single_300_robots"])))
        lines += ["", "Heightmap terrain (B=1024, 10 robots):", "", "| cells a side | heights (MB) | us per robot-step |",
                  "|---:|---:|---:|"]
        for side, r in g["heightmap"].items():
            lines.append(f"| {side} | {r['heights_mb']:.1f} | {r['us_per_robot_step']:.2f} |")
        lines += ["", "Memory (tracemalloc, numpy arrays included), 10 robots:", "",
                  "| B | peak kB per env | held kB per env |", "|---:|---:|---:|"]
        for b, r in g["memory"].items():
            lines.append(f"| {b} | {r['peak_kb_per_env']:.1f} | {r['held_kb_per_env']:.1f} |")
        lines.append("")
    if "tasks" in res:
        tk = res["tasks"]
        worst = max(tk["default"] / v for k, v in tk.items() if k != "default")
        lines += ["## Every suite task (B=1024, its own train settings, random actions)", "",
                  "| task | robot-steps/s | cost per robot-step against the default task |", "|---|---:|---:|",
                  f"| default (`paper_gather`) | {tk['default']:,.0f} | 1.00x |"]
        lines += [f"| `{k}` | {v:,.0f} | {tk['default'] / v:.2f}x |" for k, v in tk.items() if k != "default"]
        lines.append("")
        targets.append(("every suite task at most 1.5x the default task's cost per robot-step (B=1024)",
                        "met" if worst <= 1.5 else f"MISSED (worst {worst:.2f}x)"))
    if "bank" in res:
        bk = res["bank"]
        lines += ["## Per-environment terrain (B=1024, 10 robots, robot-steps/s)", "",
                  "Every environment on its own field of the `train` split (64 fields on one 129 x 129 grid, "
                  "difficulty <= 0.5), against all of them on one field of it:", "",
                  "| terrain | robot-steps/s |", "|---|---:|",
                  f"| own field per environment (TerrainBank) | {bk['bank_median']:,.0f} |",
                  f"| one shared field (HeightmapTerrain) | {bk['shared_median']:,.0f} |", "",
                  f"Cost of per-environment terrain: **{bk['cost']:.2f}x** (target: at most 1.3x).", ""]
        targets.append(("per-environment terrain at B=1024 costs at most 1.3x one shared terrain (issue 14)",
                        "met" if bk["cost"] <= 1.3 else f"MISSED ({bk['cost']:.2f}x)"))
    lines += ["## Targets", "", "| target | result |", "|---|---|"] + [f"| {a} | {b} |" for a, b in targets]
    spread = _m(res.get("single", {}).get("mpe2_simple_spread_v3"))
    if spread == spread:  # not NaN
        lines += ["", f"The absolute targets (5,000 env-steps/s, 2 M robot-steps/s, 500 k controller robot-steps/s, "
                  f"500 env-steps/s) were set on "
                  f"the machine of the issues, where mpe2 `simple_spread_v3` ran about 550 env-steps/s; on this "
                  f"machine it ran {spread:,.0f}, so this machine runs the same code at about {spread / 550:.2f}x "
                  "the speed of that one. The ratio targets compare like with like on any machine."]
    lines += ["", "## What limits each figure", "", *_IN_THE_WAY]
    return "\n".join(lines) + "\n"


def _growth_fit(robots: dict[str, Any]) -> list[str]:
    """Least-squares fit of the cost per robot-step c(n) = a + b n (a per-robot part and
    a part per other robot, i.e. pairwise), and what it says about growth."""
    ns = np.array([float(n) for n in robots])
    us = np.array([r["us_per_robot_step"] for r in robots.values()])
    if len(ns) < 3:
        return []
    b, a = np.polyfit(ns, us, 1)
    worst = float(np.max(np.abs(a + b * ns - us) / us))
    head = (f"Fit of the cost per robot-step c(n) = a + b n: a = {a:.2f} us, b = {1000 * b:.2f} ns per other "
            f"robot; largest relative misfit {100 * worst:.0f}%.")
    if b <= 0 or a <= 0:
        return [head + " No pairwise growth is visible over this range."]
    half = a / b
    return [head + f" A step of one environment costs n (a + b n): linear while n << a / b = {half:,.0f}, "
            f"quadratic beyond (the pairwise part then more than half). By the fit, 1,000 robots cost "
            f"{a + b * 1000:.1f} us per robot-step ({a + b * 1000:.0f} ms per environment step) and 3,000 "
            f"robots {a + b * 3000:.1f} us ({(a + b * 3000) * 3:.0f} ms)."]


_IN_THE_WAY = [
    "- Batched (B = 1024; formation_v3, cProfile of 50 steps on the Intel machine, 2026-12-18 17:00 UTC, "
    "3.0 ms a profiled step): the observation kernel 0.48 ms, the fused robot step with its terrain queries "
    "0.46 ms, the neighbour search 0.44 ms, the task update (slots, eq. (4), phases, goals, distances to go) "
    "0.24 ms, the term kernel, sum and flags 0.1 ms, all parallel over environments; numpy's reductions, "
    "copies and the step's Python about 0.6 ms. What is left between this and the machine's limit is one "
    "kernel of all of it (the stages' passes over memory and their launches). On this VM a figure moves by "
    "up to 40% from one run to the next (three runs of this suite on 2026-12-18 gave B = 1024 at 3.0, 4.8 "
    "and 3.1 M): compare ratios, and repeat.",
    "- Every suite task: the steep tasks' 5 x 5 height patch on a bank of fields is most of their cost. "
    "It asks for heights alone, in two passes per patch point (every robot's cell and bicubic weights in a "
    "loop that vectorises, then the 16 samples), 64 robots at a time: 2.3 ms at B = 1024 on `gather_steep` "
    "(kernel alone, training paused, 2026-12-18 20:00 UTC), of which the samples' loads are about 1.2 ms "
    "and the points, weights and tanh 1.1 ms; it took 5.7 ms before (one bicubic query with gradient per "
    "point). The rest of a steep task's excess is the step's own grid queries. gather_alloc's slots block "
    "and gather_sparse's limited sensing are compiled. Two runs of this suite, minutes apart, put the "
    "worst task at 2.40x and 3.21x.",
    "- One environment (B = 1): the step is a few dozen small numpy calls and kernel launches; under "
    "formation_v2 (AMD machine, 2026-12-13, 445 us per step) the physics step with its pose took 82 us, "
    "eq. (2) targets + eq. (4) + phases 81 us, the PettingZoo info dicts 46 us, the observation dict "
    "24 us, the action check 20 us, the rest about 190 us.",
    "- 300 robots in one env: eq. (4) over all pairs is O(n^2) sequential comparisons per step by its "
    "definition (compiled). The neighbour features, the collision term and Q(k) come from a "
    "cell-grid neighbour search (about O(n k)), and `swap_neighbours=k` restricts eq. (4) to pairs found "
    "the same way, so the whole step is near-linear. What remains is the PettingZoo API's per-agent "
    "plumbing: under cProfile (2026-12-13) building the 300 info dicts of named terms took 0.9 ms of a "
    "4.6 ms profiled step, the observation, reward and flag dicts another 0.45 ms.",
]


#: RESULTS.md keeps everything from this line on across runs: the history of earlier
#: machines and sessions, written by hand, that the README no longer carries.
HISTORY_MARKER = "<!-- history: kept across runs of bench_suite.py -->"


def kept_history(path: str) -> str:
    """The hand-written history section of an existing RESULTS.md (marker included)."""
    if not os.path.exists(path):
        return HISTORY_MARKER + "\n"
    text = open(path).read()
    return text[text.index(HISTORY_MARKER):] if HISTORY_MARKER in text else HISTORY_MARKER + "\n"


SECTIONS = ("single", "batched", "training", "controller", "growth", "bank", "tasks")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, smaller sizes")
    ap.add_argument("--only", default=",".join(SECTIONS))
    ap.add_argument("--out", default=None,
                    help="Markdown report, with its .json beside it (default: benchmarks/RESULTS.md with "
                         "results/suite.json for the whole suite; results/<sections>.md for a partial run (--only), "
                         "so that a partial run never overwrites the whole suite's report)")
    args = ap.parse_args(argv)
    sections = args.only.split(",")
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        print(f"unknown sections {sorted(unknown)}", file=sys.stderr)
        return 2
    picked = [s for s in SECTIONS if s in sections]  # in the suite's order
    whole = len(picked) == len(SECTIONS)
    if args.out is None and not whole:
        args.out = os.path.join(HERE, "results", "_".join(picked) + ".md")
    rep = 3 if args.quick else 5
    res: dict[str, Any] = {"machine": machine(), "versions": _versions(), "quick": args.quick,
                           "only": None if whole else ",".join(picked)}
    t0 = time.perf_counter()
    if "single" in sections:
        res["single"] = section_single(rep)
    if "batched" in sections:
        res["batched"] = section_batched(rep, (1, 64, 1024) if args.quick else (1, 64, 1024, 8192))
    if "controller" in sections:
        res["controller"] = section_controller(rep)
    if "growth" in sections:
        res["growth"] = section_growth(rep, args.quick)
    if "bank" in sections:
        res["bank"] = section_bank(rep)
    if "tasks" in sections:
        res["tasks"] = section_tasks(rep)
    # last: torch's threads (SB3) in this process slowed the numba sections run after them
    # (safe 264 k against 387 k robot-steps/s alone, 300 robots 482 against 850 env-steps/s)
    if "training" in sections:
        res["training"] = section_training(rep)
    res["seconds"] = time.perf_counter() - t0
    md = report(res)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    path = args.out or os.path.join(HERE, "RESULTS.md")
    json_path = os.path.join(HERE, "results", "suite.json") if args.out is None else os.path.splitext(path)[0] + ".json"
    with open(json_path, "w") as f:
        json.dump(res, f, indent=1, default=float)
    if args.out is None:
        md = md.rstrip() + "\n\n" + kept_history(path)
    with open(path, "w") as f:
        f.write(md)
    print(md)
    print(f"total {res['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
