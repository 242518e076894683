"""Speed of the start-position search (``undulating_marl.core.starts.sample_starts``) and
of a whole env reset, for large teams, against the O(n^2) search it replaced.

n = 100, 500, 1500, 5000 and 10000 robots (3 m apart, the default body radius) on the
default field's kind (14 seeded Gaussian hills), in a start square 6 sqrt(n) m wide (at
least 60 m) on a field at least that wide (the default 200 m field up to n = 1111), so the
robots cover about a fifth of the square. Each timing is the median over ``--repeats``
seeds (the same seeds for both searches, which draw the same points: the script checks
that), after one untimed warm-up of the new search. The old search (kept as the test
reference, ``quadratic_starts`` in ``tests/core/test_starts.py``) runs only up to
``--old-max`` robots: its cost grows as n^2 (8 s a team at n = 1500 on a 2-core Xeon).
A default reset also runs the first eq. (4) allocation over all pairs (O(n^2), outside
the search); the last column is a reset with ``swap_neighbours=8``. Prints a table;
writes nothing.

    python benchmarks/bench_starts.py [--repeats 5] [--old-max 1500] [--sizes 100,500,...]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine  # noqa: E402

import undulating_marl as um  # noqa: E402
from undulating_marl.core import step as step_mod  # noqa: E402
from undulating_marl.core.robot import RobotConfig, SimConfig  # noqa: E402
from undulating_marl.core.starts import sample_starts  # noqa: E402
from undulating_marl.core.terrain import Bounds, GaussianHillsTerrain  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _quadratic() -> Callable:
    path = os.path.join(ROOT, "tests", "core", "test_starts.py")
    spec = importlib.util.spec_from_file_location("_starts_reference", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.quadratic_starts  # type: ignore[no-any-return]


def setting(n: int) -> tuple[GaussianHillsTerrain, float]:
    spread = max(60.0, 6.0 * float(np.sqrt(n)))
    half = max(100.0, 0.5 * spread)
    return GaussianHillsTerrain.random(seed=0, n_hills=14, bounds=Bounds(-half, half, -half, half)), spread


def median_time(fn: Callable[[int], object], seeds: range) -> tuple[float, list[object]]:
    times, outs = [], []
    for s in seeds:
        t0 = time.perf_counter()
        outs.append(fn(s))
        times.append(time.perf_counter() - t0)
    return statistics.median(times), outs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="seeds timed per size (median)")
    ap.add_argument("--old-max", type=int, default=1500, help="largest team the O(n^2) search runs for")
    ap.add_argument("--sizes", default="100,500,1500,5000,10000")
    args = ap.parse_args()
    quadratic = _quadratic()
    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['versions']['numpy']}")
    print(f"median of {args.repeats} seeds; 'search' is sample_starts for one env, 'reset' a whole env reset")
    rc, sim = RobotConfig(), SimConfig()
    head = f"{'n':>6} {'field m':>8} {'spread m':>8} | {'search new s':>12} {'search old s':>12} {'x':>6} |" \
           f" {'reset new s':>11} {'reset old s':>11} | {'reset near8 s':>13}"
    print(head)
    print("-" * len(head))
    seeds = range(args.repeats)
    for n in (int(s) for s in args.sizes.split(",")):
        terrain, spread = setting(n)

        def new(s: int, n: int = n, terrain: GaussianHillsTerrain = terrain, spread: float = spread) -> object:
            return sample_starts(np.random.default_rng(s), 1, n, terrain, rc, sim, spread, 0.3)

        new(1000)  # warm-up: the terrain's compiled kernels
        t_new, outs_new = median_time(new, seeds)
        env = um.parallel_env(n_robots=n, formation="grid", terrain=terrain, start_spread=spread)
        env.reset(seed=1000)
        t_reset, _ = median_time(lambda s, env=env: env.reset(seed=s), seeds)
        near8 = um.parallel_env(n_robots=n, formation="grid", terrain=terrain, start_spread=spread, swap_neighbours=8)
        near8.reset(seed=1000)
        t_near8, _ = median_time(lambda s, env=near8: env.reset(seed=s), seeds)
        t_old = t_reset_old = float("nan")
        if n <= args.old_max:
            def old(s: int, n: int = n, terrain: GaussianHillsTerrain = terrain, spread: float = spread) -> object:
                return quadratic(np.random.default_rng(s), 1, n, terrain, rc, sim, spread, 0.3)

            t_old, outs_old = median_time(old, seeds)
            for a, b in zip(outs_new, outs_old, strict=True):  # the same points, bit for bit
                np.testing.assert_array_equal(a[0], b[0])  # type: ignore[index]
            saved = step_mod.sample_starts  # a reset with the old search: the old search plus the rest
            step_mod.sample_starts = quadratic
            try:
                t_reset_old, _ = median_time(lambda s, env=env: env.reset(seed=s), seeds)
            finally:
                step_mod.sample_starts = saved
        print(f"{n:>6} {terrain.bounds.size[0]:>8.0f} {spread:>8.0f} | {t_new:>12.4f} {t_old:>12.4f} "
              f"{t_old / t_new:>6.0f} | {t_reset:>11.4f} {t_reset_old:>11.4f} | {t_near8:>13.4f}", flush=True)
    print("nan: not run (the O(n^2) search at that size would take minutes to hours)")
    print("reset near8: a reset with swap_neighbours=8 (the first eq. (4) allocation over each robot's 8 nearest")
    print("  instead of all pairs, which is O(n^2) and most of a default reset's time from n = 5000 on)")


if __name__ == "__main__":
    main()
