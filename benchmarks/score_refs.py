"""The references of every suite task's normalised score, into ``undulating_marl/envs/task_scores.json``.

A task's score (:func:`undulating_marl.envs.tasks.task_score`) is 0 at the random policy's
mean of the task's score measure and 1 at the best scripted policy's, on the task's own
fields of a split: the 40 test fields ``baselines/benchmark.py`` uses (spread evenly over
the task's difficulty range) and the 56 real crops. The measure is what the task asks
(``tasks.SCORE_MEASURES``): the final mean follower distance to its slot when gathering,
the waypoints passed in formation on a mission. One episode per field, batched
(``benchmark.run_cell``), seed 0; the random policy draws uniform actions from a
generator seeded 0. The five scripted variants are each measured and the best mean is
kept, with its name.

The references are constants of a task version: rerun this when a task, the env or a
scripted baseline changes, and commit the file. Deterministic: the same release writes
the same file.

    python benchmarks/score_refs.py            # every suite task, test and real (minutes)
    python benchmarks/score_refs.py --check    # recompute and compare with the committed file
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "baselines"))

from benchmark import POLICIES, run_cell, suite_tasks  # noqa: E402

SPLITS = ("test", "real")
FIELDS = 40


def random_act(seed: int = 0) -> Any:
    """An ``act(vec, obs)`` drawing uniform actions in [-1, 1] from a generator seeded ``seed``."""
    rng = np.random.default_rng(seed)

    def act(vec: Any, obs: np.ndarray) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, (vec.num_envs, vec.n, 2)).astype(np.float32)

    return act


def refs_of(name: str, split: str, log: Any = print) -> dict[str, Any]:
    """The references of task ``name`` on ``split``: the random policy's and the best
    scripted policy's mean score measure, and every scripted policy's."""
    from undulating_marl.envs.tasks import TASKS, task_fields

    t = TASKS[name]
    key, higher = t.score_measure
    fields = task_fields(name, split, None if split == "real" else FIELDS)
    t0 = time.perf_counter()
    rand = float(np.mean(run_cell(name, split, random_act(0), fields)[key]))
    scripted = {p: float(np.mean(run_cell(name, split, p, fields)[key])) for p in POLICIES}
    best = (max if higher else min)(scripted, key=scripted.__getitem__)
    log(f"{t.id} {split}: random {rand:.3f}, best scripted {best} {scripted[best]:.3f} "
        f"({time.perf_counter() - t0:.0f} s)")
    return {"measure": key, "higher_is_better": higher, "random": rand, "scripted": scripted[best],
            "scripted_policy": best, "scripted_all": scripted, "fields": len(fields)}


def compute(tasks: list[str], log: Any = print) -> dict[str, Any]:
    import undulating_marl
    from undulating_marl.core.splits import SPLITS_VERSION
    from undulating_marl.envs.gymnasium_env import PETTINGZOO_ID
    from undulating_marl.envs.tasks import TASKS

    return {"package": undulating_marl.__version__, "env_id": PETTINGZOO_ID, "splits_version": SPLITS_VERSION,
            "command": "python benchmarks/score_refs.py",
            "refs": {TASKS[n].id: {s: refs_of(n, s, log) for s in SPLITS} for n in tasks}}


def main(argv: list[str] | None = None) -> int:
    from undulating_marl.envs.tasks import SCORE_REFS_FILE, TASKS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated suite tasks (default: all)")
    ap.add_argument("--out", default=SCORE_REFS_FILE, help="the JSON file to write")
    ap.add_argument("--check", action="store_true", help="recompute and compare with --out instead of writing")
    args = ap.parse_args(argv)
    try:
        tasks = suite_tasks(args.tasks)
    except ValueError as exc:
        ap.error(str(exc))
    data = compute(tasks)
    if args.check:
        with open(args.out) as f:
            old = json.load(f)["refs"]
        bad = [(tid, s) for tid, by in data["refs"].items() for s, r in by.items()
               if old.get(tid, {}).get(s, {}).get("random") != r["random"]
               or old.get(tid, {}).get(s, {}).get("scripted") != r["scripted"]]
        print("score references: " + ("match" if not bad else f"differ for {bad}"))
        return 1 if bad else 0
    if set(tasks) != set(TASKS) and os.path.exists(args.out):  # a partial run keeps the other tasks' refs
        with open(args.out) as f:
            data["refs"] = {**json.load(f)["refs"], **data["refs"]}
    with open(args.out, "w") as f:
        json.dump(data, f, indent=1, sort_keys=False)
        f.write("\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
