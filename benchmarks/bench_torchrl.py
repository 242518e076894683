"""TorchRL collection speed: the native batched env against the PettingZooWrapper route
and TorchRL's own VMAS env, in one run.

    python benchmarks/bench_torchrl.py [--quick]

Each env is collected by TorchRL's ``Collector`` with random actions (``policy=None``),
10 robots per environment, all of them agents; the figure is agent-steps per second
(frames x agents / s), the median over repeats after a warm-up batch:

* ``native``: :class:`undulating_marl.integrations.torchrl_native.FormationTorchRLEnv`
  at B = 1024 (and B = 64);
* ``pettingzoo``: ``make_torchrl_env`` (TorchRL's ``PettingZooWrapper`` over one
  ParallelEnv), the route before the native env;
* ``vmas``: TorchRL's ``VmasWrapper`` over the 10-robot VMAS diff-drive scenario of
  ``peers.py``, at the same B.

Writes ``benchmarks/results/torchrl.json`` and ``benchmarks/results/torchrl.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from typing import Any

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

from _common import machine  # noqa: E402

warnings.filterwarnings("ignore")


def _collect_rate(env: Any, frames: int, repeats: int, agents: int) -> dict[str, Any]:
    from torchrl.collectors import Collector

    rates = []
    col = Collector(env, policy=None, frames_per_batch=frames, total_frames=frames * (repeats + 1))
    t = time.perf_counter()
    for k, batch in enumerate(col):
        now = time.perf_counter()
        if k > 0:  # the first batch warms up
            rates.append(batch.numel() * agents / (now - t))
        t = time.perf_counter()
    col.shutdown()
    rates.sort()
    return {"median": rates[len(rates) // 2], "min": rates[0], "max": rates[-1], "repeats": len(rates)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    repeats = 3 if args.quick else 5
    res: dict[str, Any] = {"machine": machine(), "rows": {}}
    from undulating_marl.integrations.torchrl_native import FormationTorchRLEnv

    for b in (64, 1024):
        env = FormationTorchRLEnv(num_envs=b, seed=0, controlled="all", max_cycles=300)
        r = _collect_rate(env, b * 20, repeats, 10)
        res["rows"][f"native B={b}"] = r
        print(f"native B={b}: {r['median']:,.0f} agent-steps/s", flush=True)
    from undulating_marl.integrations.torchrl_env import make_torchrl_env

    env = make_torchrl_env(controlled="all", max_cycles=300)
    r = _collect_rate(env, 200, repeats, 10)
    res["rows"]["pettingzoo (1 env)"] = r
    print(f"PettingZooWrapper: {r['median']:,.0f} agent-steps/s", flush=True)
    try:
        from peers import vmas_env
        from torchrl.envs.libs.vmas import VmasWrapper

        for b in (64, 1024):
            venv = VmasWrapper(vmas_env("diff_drive", b, 10))
            r = _collect_rate(venv, b * 20, repeats, 10)
            res["rows"][f"vmas B={b}"] = r
            print(f"TorchRL VmasWrapper B={b}: {r['median']:,.0f} agent-steps/s", flush=True)
    except Exception as exc:  # a missing peer skips its rows
        res["rows"]["vmas"] = {"skipped": f"{type(exc).__name__}: {exc}"}
        print(f"vmas: skipped ({exc})")
    rows = res["rows"]
    m = {k: v.get("median", float("nan")) for k, v in rows.items()}
    lines = ["# TorchRL collection speed", "",
             f"`python benchmarks/bench_torchrl.py` on {res['machine'].get('date', '')}, "
             f"{res['machine'].get('cpu', '')}, {res['machine'].get('cores', '')} cores. TorchRL `Collector`, "
             "random actions, 10 robots per environment, all agents; agent-steps/s, median over repeats.", "",
             "| env | agent-steps/s |", "|---|---:|", *[f"| {k} | {v:,.0f} |" for k, v in m.items()], ""]
    if "native B=1024" in m and "pettingzoo (1 env)" in m:
        lines.append(f"Native at B = 1024 against the PettingZooWrapper route: "
                     f"**{m['native B=1024'] / m['pettingzoo (1 env)']:.1f}x** (target: 20x).")
    if "vmas B=1024" in m:
        lines.append(f"Native against TorchRL's VMAS env at B = 1024: **{m['native B=1024'] / m['vmas B=1024']:.2f}x**"
                     " (target: 1.5x).")
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "torchrl.json"), "w") as f:
        json.dump(res, f, indent=1)
    with open(os.path.join(HERE, "results", "torchrl.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
