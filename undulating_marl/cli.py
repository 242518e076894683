"""Command line: ``undulating-marl demo | check`` (also ``python -m undulating_marl.cli``).

``check`` runs the shipped test battery (:mod:`undulating_marl.checks`) on the env
built from ``--set key=value`` settings and ``--wrapper`` reward wrappers, prints a
report and exits 1 if a check failed::

    undulating-marl check --set task=mission --set terrain=procedural \
        --wrapper reweight:tilt=-2 --wrapper cost:collision,toppled --wrapper team

``demo`` runs the random policy and the scripted controller variants through the
ParallelEnv on the default scenario (gathering, 10 robots, the paper's formation,
seeded hills) over a fixed seed set, and writes ``results.md``, ``results.json`` and
``formation_error.png`` to ``--out``. It is the main job until the full evaluation
script lands.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Any

import numpy as np

DEMO_SEEDS = tuple(range(1000, 1005))
POLICIES = ("random", "paper_no_tilt", "paper", "lookahead")


def run_episode(policy_name: str, seed: int, settings: dict[str, Any]) -> dict[str, Any]:
    """One episode through the ParallelEnv; returns its measures and P/Q traces."""
    import undulating_marl as um
    from undulating_marl.policies import RandomPolicy, ScriptedPolicy
    from undulating_marl.rewards import REWARD_TERMS

    env = um.parallel_env(**settings)
    policy = RandomPolicy(env, seed=seed) if policy_name == "random" else ScriptedPolicy(env, policy_name)
    obs, info = env.reset(seed=seed)
    P, Q, theta = [], [], []
    ret = 0.0
    terms = dict.fromkeys(REWARD_TERMS, 0.0)
    collisions = 0
    for _ in range(env.config.max_cycles):  # capped by max_cycles
        obs, rew, term, trunc, info = env.step(policy(obs))
        m = env.world.measures()
        P.append(float(m["P"][0]))
        Q.append(float(m["Q"][0]))
        theta.append(float(np.mean([i["reward_terms"]["tilt"] for i in info.values()])) if info else math.nan)
        ret += sum(rew.values())
        for i in info.values():
            for k in REWARD_TERMS:
                terms[k] += i["reward_terms"][k]
        collisions += int(m["Q"][0] < 2 * env.config.robot.body_radius)
        if not env.agents:
            break
    steps_to = int(env.world.task.steps_to_formation[0])
    return {
        "policy": policy_name, "seed": seed, "steps": len(P),
        "success": bool(env.world.task.phase[0] == 2),
        "time_to_formation_s": steps_to * env.config.dt if steps_to >= 0 else None,
        "final_P": P[-1], "min_Q": min(Q), "mean_theta": float(np.nanmean(theta)),
        "collision_steps": collisions, "toppled": int(env.world.robots.toppled[0].sum()),
        "return": ret, "reward_terms": terms, "P": P, "Q": Q,
    }


def _ci(values: list[float]) -> tuple[float, float]:
    a = np.asarray([v for v in values if v is not None], dtype=float)
    if len(a) == 0:
        return math.nan, math.nan
    half = 1.96 * a.std(ddof=1) / math.sqrt(len(a)) if len(a) > 1 else math.nan
    return float(a.mean()), float(half)


def demo(out: str, seeds: tuple[int, ...] = DEMO_SEEDS, max_cycles: int = 600) -> dict[str, Any]:
    settings = {"max_cycles": max_cycles}
    os.makedirs(out, exist_ok=True)
    results: dict[str, list] = {}
    t0 = time.perf_counter()
    for name in POLICIES:
        results[name] = []
        for seed in seeds:
            results[name].append(run_episode(name, seed, settings))
            print(f"\r{name:14s} seed {seed}  ({time.perf_counter() - t0:5.1f} s)", end="", flush=True)
    print()
    cols = [("success", "success rate"), ("time_to_formation_s", "time to formation (s)"),
            ("mean_theta", "mean theta"), ("min_Q", "min Q (m)"), ("collision_steps", "collision steps"),
            ("final_P", "final P (m)"), ("return", "return")]
    lines = [f"# Demo: scripted baselines on the default scenario (gathering), seeds {list(seeds)}", "",
             "Mean +/- 95% interval (1.96 standard errors) over seeds; time to formation over the "
             "episodes that reached it.", "",
             "| policy | " + " | ".join(c[1] for c in cols) + " |", "|---|" + "---:|" * len(cols)]
    summary = {}
    for name, eps in results.items():
        row, summ = [], {}
        for key, _ in cols:
            vals = [float(e[key]) if e[key] is not None else None for e in eps]
            mean, half = _ci(vals)
            summ[key] = {"mean": mean, "ci95": half}
            row.append(f"{mean:.3f} +/- {half:.3f}" if not math.isnan(half) else f"{mean:.3f}")
        summary[name] = summ
        lines.append(f"| {name} | " + " | ".join(row) + " |")
    table = "\n".join(lines) + "\n"
    with open(os.path.join(out, "results.md"), "w") as f:
        f.write(table)
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump({"settings": settings, "seeds": list(seeds), "summary": summary,
                   "episodes": {k: [{kk: vv for kk, vv in e.items() if kk not in ("P", "Q")} for e in v]
                                for k, v in results.items()}}, f, indent=2)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        for name, eps in results.items():
            e = eps[0]
            t = np.arange(1, len(e["P"]) + 1) * 1.2
            a1.plot(t, e["P"], label=name)
            a2.plot(t, e["Q"], label=name)
        a1.set_ylabel("formation error P(k) (m)")
        a2.set_ylabel("shortest distance Q(k) (m)")
        a2.axhline(2.0, color="r", lw=0.8, ls="--", label="collision distance")
        a2.set_xlabel("time (s)")
        a1.legend()
        a1.set_title(f"seed {seeds[0]}")
        fig.tight_layout()
        fig.savefig(os.path.join(out, "formation_error.png"), dpi=100)
        plt.close(fig)
    except ImportError:
        print("matplotlib missing: no plot (pip install 'undulating_marl[render]')", file=sys.stderr)
    print(table)
    return summary


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_settings(pairs: list[str]) -> dict[str, Any]:
    """``["n_robots=5", "task=mission"]`` -> ``{"n_robots": 5, "task": "mission"}`` (values
    are read as JSON where they parse, else as strings)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects key=value, got {pair!r}")
        out[key.strip()] = _parse_value(value.strip())
    return out


def build_wrappers(specs: list[str]):
    """A function env -> wrapped env from specs like ``reweight:tilt=-2,collision=-5``,
    ``cost`` / ``cost:collision,toppled`` and ``team`` / ``team:sum``, applied in order."""
    from undulating_marl.wrappers import CostChannel, ReweightTerms, TeamReward

    steps = []
    for spec in specs:
        name, _, arg = spec.partition(":")
        if name == "reweight":
            weights = parse_settings([p for p in arg.split(",") if p])
            steps.append(lambda e, w=weights: ReweightTerms(e, w))
        elif name == "cost":
            terms = [t for t in arg.split(",") if t] or ["collision", "toppled"]
            steps.append(lambda e, t=terms: CostChannel(e, t))
        elif name == "team":
            steps.append(lambda e, m=(arg or "mean"): TeamReward(e, m))
        else:
            raise ValueError(f"unknown wrapper {name!r}; use reweight:term=w,..., cost[:terms], team[:mean|sum]")

    def wrap(env):
        for f in steps:
            env = f(env)
        return env

    return wrap


def check(settings: dict[str, Any], wrappers: list[str], steps: int, only: list[str] | None,
          json_path: str | None) -> int:
    import undulating_marl as um
    from undulating_marl.checks import run_checks

    wrap = build_wrappers(wrappers)
    um.parallel_env(**settings)  # bad settings fail here, with the field named

    def make_env(**kwargs: Any):
        return wrap(um.parallel_env(**{**settings, **kwargs}))

    print(f"checking parallel_env({settings}) with wrappers {wrappers or 'none'}", flush=True)
    report = run_checks(make_env, checks=only, steps=steps, progress=lambda m: print("  " + m, flush=True))
    print(report)
    if json_path:
        if os.path.exists(json_path):
            raise SystemExit(f"{json_path} exists; not overwriting it")
        with open(json_path, "w") as f:
            json.dump({"settings": {k: repr(v) for k, v in settings.items()}, "wrappers": wrappers,
                       **report.as_dict()}, f, indent=2)
    return 0 if report.ok else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="undulating-marl", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="scripted baselines on the default scenario")
    d.add_argument("--out", default="out/demo", help="output folder")
    d.add_argument("--seeds", type=int, default=len(DEMO_SEEDS), help="number of seeds from 1000 on")
    d.add_argument("--max-cycles", type=int, default=600)
    c = sub.add_parser("check", help="run the env test battery on a config")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="an EnvConfig setting (value read as JSON if it parses), repeatable")
    c.add_argument("--wrapper", action="append", default=[], metavar="SPEC",
                   help="reweight:term=w,... | cost[:term,...] | team[:mean|sum], applied in order")
    c.add_argument("--steps", type=int, default=20_000, help="robot-steps of the random_steps check")
    c.add_argument("--only", default=None, help="comma-separated check names (default: all)")
    c.add_argument("--json", default=None, help="also write the report to this JSON file (never overwritten)")
    args = ap.parse_args(argv)
    if args.command == "demo":
        demo(args.out, tuple(range(1000, 1000 + args.seeds)), args.max_cycles)
        return 0
    try:
        settings = parse_settings(args.set)
        return check(settings, args.wrapper, args.steps,
                     args.only.split(",") if args.only else None, args.json)
    except ValueError as exc:
        print(f"undulating-marl check: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
