"""The env step under each of numba's threading layers, and in a forked child.

    python benchmarks/bench_threading.py [--repeats 5] [--out benchmarks/results/threading.md]

numba picks GNU OpenMP (``omp``) on Linux wherever libgomp is present. libgomp is not
fork safe, so a child forked from a process that launched it runs the serial kernels
(``undulating_marl.core._kernels._SERIAL_AFTER_FORK``). This measures what that choice
costs and saves: ``FormationVecEnv`` stepped with random actions at B = 64, 1024 and 8192
(10 robots), once per layer (``NUMBA_THREADING_LAYER``, each in a fresh interpreter), and
in a child forked from an ``omp`` parent. Every figure is the median over ``--repeats``
timed blocks after a warm-up; compare figures of one run only.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

CHILD = r"""
import json, os, sys, time
import numpy as np
from undulating_marl.envs.vector import FormationVecEnv

def measure(batches, repeats):
    out = {}
    for b in batches:
        v = FormationVecEnv(b)
        v.reset(seed=0)
        a = np.random.default_rng(0).uniform(-1, 1, (b, 10, 2)).astype(np.float32)
        for _ in range(5):
            v.step(a)
        n = max(3, 20000 // b)
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            for _ in range(n):
                v.step(a)
            times.append((time.perf_counter() - t) / n)
        out[b] = b * 10 / float(np.median(times))
    return out

batches, repeats, fork = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "fork"
parent = measure(batches, repeats)
import numba
layer = numba.threading_layer()
if fork:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        from undulating_marl.core import _kernels
        res = {"serial": _kernels._SERIAL_AFTER_FORK, "rates": measure(batches, repeats)}
        os.write(w, json.dumps(res).encode())
        os._exit(0)
    os.close(w)
    data = b""
    while chunk := os.read(r, 65536):
        data += chunk
    os.waitpid(pid, 0)
    print(json.dumps({"layer": layer, "parent": parent, "child": json.loads(data)}))
else:
    print(json.dumps({"layer": layer, "parent": parent}))
"""


def run(layer: str, batches: list[int], repeats: int, fork: bool) -> dict | None:
    env = {**os.environ, "NUMBA_THREADING_LAYER": layer, "PYTHONPATH": ROOT}
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(batches), str(repeats), "fork" if fork else ""],
                         env=env, capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        print(f"{layer}: not available ({out.stderr.strip().splitlines()[-1] if out.stderr else out.returncode})")
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batches", default="64,1024,8192")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "threading.md"))
    args = ap.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",")]
    rows = []
    results = {}
    for layer in ("omp", "workqueue", "tbb"):
        r = run(layer, batches, args.repeats, fork=(layer == "omp"))
        if r is None:
            continue
        results[layer] = r
        rows.append((f"`{layer}`", r["parent"]))
        if "child" in r:
            label = "forked child of an `omp` parent (" + ("serial kernels" if r["child"]["serial"] else "parallel") + ")"
            rows.append((label, r["child"]["rates"]))
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    lines = ["# The env step under numba's threading layers", "",
             f"`python benchmarks/bench_threading.py` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
             f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}. `FormationVecEnv`, 10 robots, "
             f"random actions; robot-steps/s, median of {args.repeats} blocks. One run: compare within it.", "",
             "| route | " + " | ".join(f"B = {b}" for b in batches) + " |", "|---|" + "---:|" * len(batches)]
    for label, rates in rows:
        lines.append(f"| {label} | " + " | ".join(f"{rates[str(b)] if str(b) in rates else rates[b]:,.0f}"
                                                   for b in batches) + " |")
    if "omp" in results and "workqueue" in results:
        o, w = results["omp"]["parent"], results["workqueue"]["parent"]
        lines += ["", "workqueue / omp: " + ", ".join(f"B = {b}: {w[str(b)] / o[str(b)]:.2f}x" for b in batches)]
    lines.append("")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        f.write("\n".join(lines))
    with open(os.path.splitext(args.out)[0] + ".json", "w") as f:
        json.dump(results, f, indent=1)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
