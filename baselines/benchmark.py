"""The task suite's baseline table: every task, every scripted baseline, on the test and
real splits, and the learned baselines under the evaluation protocol of Gorsane et al.
(2022) -> ``benchmarks/BASELINES.md`` (``make benchmark``; ``make benchmark-quick``).

    python baselines/benchmark.py [--fields 40] [--tasks gather,...] [--learned all] [--quick] [--reuse]

**Scripted baselines.** For each task (:mod:`undulating_marl.envs.tasks`) and each
scripted controller variant, one episode on each of the first ``--fields`` test fields
at most as hard as the task (pinned with ``reset(options={"fields": ...})``, so every
policy meets the same fields) and on every real DEM crop, all in one batched env.
Reported per cell: success rate with a 95% Wilson interval, mean time to success (s)
over the successful episodes, toppled robots per episode, and collision steps per robot
per episode. The test and real fields are held out: nothing in the repository is tuned
on them.

**Learned baselines** (``--learned TASKS``; ``make benchmark`` passes ``all``). IPPO and
MAPPO are ``baselines/train_fast.py --algo ippo|mappo``, trained on the task's train
split, ``seeds`` runs per task and algorithm (one *cell* each), under a protocol
(:data:`PROTOCOLS`): the full one (30 M robot-steps per cell, 5 seeds, 20 evaluations of
40 episodes), or ``--quick`` (3 M, 3 seeds, 10 of 20) to check the pipeline; the flags
``--robot-steps``, ``--seeds``, ``--evals`` and ``--eval-episodes`` change a preset. Each
run is evaluated at equal intervals of whole batches (:func:`protocol_budget`, so every
task and algorithm has the same evaluation steps), the last at the end, on the task's
test fields, with the stochastic and the deterministic policy; its best policy (by mean
stochastic score) then plays 10x the episodes: the absolute metric
(:mod:`undulating_marl.tools.protocol`). The best policy also meets the 56 real crops.

Reported: per task, success and normalised score per mode over runs (mean with a 95%
stratified-bootstrap interval, IQM, per run) for the absolute metric, the last
evaluation and the real crops; over the suite, rliable's aggregates
(:mod:`undulating_marl.tools.aggregates`): IQM and mean with intervals, the probability
that MAPPO improves on IPPO per task and over the suite, and the performance profiles.
The headline is the stochastic policy; the deterministic one is reported beside it.
Written beside ``--out`` in ``results/``: ``marl_eval_baselines.json`` (every run in
marl-eval's layout, checked by :func:`~undulating_marl.tools.protocol.check_layout`),
``baselines_runs.json`` (per-run numbers), ``aggregates.json``, the learning curves of
success and score against robot-steps for both algorithms on the same axes (median and
interquartile band over runs; ``learning_curves.png`` stochastic,
``learning_curves_deterministic.png``) and ``performance_profiles.png``, each with a PDF.

Resumable by cell: the runs live in ``--runs`` (``runs/benchmark/full`` or
``runs/benchmark/quick``), one folder per cell; with ``--reuse`` a finished cell of the
same protocol is kept, an unfinished one (a killed benchmark, the checkpoint of its last
evaluation) resumed, and a run of other settings refused. The outputs are written whole
at the end. Every argument, every cell's trainer command line and every output path is
checked before any work; existing outputs are replaced only with ``--overwrite``.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import os
import platform
import sys
import time
from typing import Any

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

POLICIES = ("paper", "paper_no_tilt", "lookahead", "safe_lookahead", "safe")

from undulating_marl.tools.stats import wilson  # noqa: E402  (after the path set-up)


def _fields(split: str, task: Any, count: int) -> np.ndarray:
    """The train or test fields of the task's difficulty range, ``count`` of them evenly
    spread over it (all of them if fewer); every real crop."""
    from undulating_marl.envs.tasks import task_fields

    return task_fields(task.name, split, None if split == "real" else count)  # type: ignore[no-any-return]


def scripted(variant: str) -> Any:
    """An ``act(vec, obs)`` for the scripted controller ``variant``."""
    from undulating_marl.policies.policies import ScriptedPolicy

    cache: dict[int, Any] = {}

    def act(vec: Any, obs: np.ndarray) -> np.ndarray:
        if id(vec) not in cache:
            cache.clear()
            cache[id(vec)] = ScriptedPolicy(vec, variant)
        return cache[id(vec)].act_batch(vec.world)  # type: ignore[no-any-return]

    return act


def actor_policy(actor: Any) -> Any:
    """An ``act(vec, obs)`` from an actor ``(obs (B, m, obs)) -> actions (B, m, 2)`` of the
    controlled robots (a ``load_actor`` of either MAPPO script); an open-loop actor
    (``actor.open_loop``) is given each environment's steps since its reset instead."""
    open_loop = bool(getattr(actor, "open_loop", False))

    def act(vec: Any, obs: np.ndarray) -> np.ndarray:
        cols = np.flatnonzero(vec.agent_mask)
        full = np.zeros((vec.num_envs, vec.n, 2), np.float32)
        full[:, cols] = actor(None, vec.world.steps) if open_loop else actor(obs[:, cols])
        return full

    return act


def suite_tasks(text: str, flag: str = "--tasks") -> list[str]:
    """Comma-separated suite task names (``all``: every one), in order; ``ValueError``
    naming the flag and the unknown ones."""
    from undulating_marl.envs.tasks import TASKS

    tasks = list(TASKS) if text == "all" else [t for t in text.split(",") if t]
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        raise ValueError(f"unknown {flag} task(s) {unknown}; known: {sorted(TASKS)}")
    return tasks


def run_cell(task: str, split: str, act: Any, fields: np.ndarray, seed: int = 0,
             overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """One episode per field of ``fields`` with the policy ``act(vec, obs) -> actions`` on
    ``task`` (a scripted variant's name is accepted for ``act``), the env's settings those
    of the task on ``split`` with ``overrides`` on top (a trainer's ``--env``); ``score`` is
    each episode's normalised score (``tasks.task_score``; None without references)."""
    from undulating_marl.core.task import DONE, PATH_FOLLOWING
    from undulating_marl.envs.tasks import TASKS, task_score, task_settings
    from undulating_marl.envs.vector import FormationVecEnv

    if isinstance(act, str):
        act = scripted(act)
    b = len(fields)
    vec = FormationVecEnv(b, **task_settings(task, split, **(overrides or {})))
    obs, _ = vec.reset(seed=seed, options={"fields": fields})
    done = np.zeros(b, bool)
    returns = np.zeros(b)
    success = np.zeros(b, bool)
    length = np.zeros(b)
    topples = np.zeros(b)
    collisions = np.zeros(b)
    error = np.zeros(b)
    passed = np.zeros(b)
    n = vec.n
    route = len(vec.world.task_cfg.route)
    while not done.all():
        obs, rew, term, trunc, info = vec.step(act(vec, obs))
        live = ~done
        returns[live] += rew[live][:, vec.agent_mask].mean(axis=1)
        collisions[live] += info["terms"]["collision"][live].sum(axis=1)
        topples[live] += info["terms"]["toppled"][live].sum(axis=1)
        ended = info["_final"] & live
        if ended.any():
            fm = info["final_measures"]
            phase = fm["phase"]
            success[ended] = phase[ended] == DONE
            length[ended] = info["episode_length"][ended]
            error[ended] = fm["P"][ended] / max(n - 1, 1)
            # waypoints passed in formation: the current one's index while following, all once done
            passed[ended] = np.where(phase[ended] == DONE, route, np.where(phase[ended] == PATH_FOLLOWING,
                                                                             fm["waypoint"][ended], 0))
            done |= ended
    dt = vec.config.sim.dt
    out = {"episodes": b, "success": success, "time": length * dt, "topples": topples,
           "collision_steps": collisions / n, "return": returns, "final_formation_error_m": error,
           "waypoints_passed": passed}
    out["score"] = [task_score(task, split, v) for v in out[TASKS[task].score_measure[0]]]
    return out


def _fmt(r: dict[str, Any]) -> str:
    k, n = int(r["success"].sum()), r["episodes"]
    lo, hi = wilson(k, n)
    t = r["time"][r["success"]]
    ts = f"{t.mean():.0f}" if t.size else "-"
    return (f"{k / n:.2f} [{lo:.2f}, {hi:.2f}] | {ts} | {r['topples'].mean():.2f} | "
            f"{r['collision_steps'].mean():.1f}")


def run_budgets(models: list[str]) -> list[dict[str, Any]]:
    """What each run really trained, from the ``timing.json`` beside its model:
    ``timesteps`` (robot-steps), ``seconds`` and ``stopped`` (``completed``,
    ``time_budget``, ``running`` or ``interrupted``); None where a run folder has no such file."""
    out = []
    for m in models:
        path = os.path.join(os.path.dirname(os.path.abspath(m)), "timing.json")
        try:
            with open(path) as f:
                t = json.load(f)
            steps = t.get("total_timesteps", t["timesteps"])  # a resumed IPPO run: its whole training
            out.append({"timesteps": int(steps), "seconds": float(t["seconds"]),
                        "stopped": str(t.get("stopped", "unknown"))})
        except (OSError, ValueError, KeyError, TypeError):
            out.append({"timesteps": None, "seconds": None, "stopped": "unknown"})
    return out


def budget_text(budgets: list[dict[str, Any]], asked: int) -> str:
    """One sentence: the robot-steps the runs really trained (from their ``timing.json``),
    against the budget asked, and how many stopped early."""
    steps = [b["timesteps"] for b in budgets if b["timesteps"] is not None]
    secs = [b["seconds"] for b in budgets if b["seconds"] is not None]
    if not steps:
        return f"The runs' own budgets are unknown (no timing.json); {asked:,} robot-steps were asked."
    early = sum(b["stopped"] != "completed" for b in budgets)
    span = f"{min(steps):,}" if min(steps) == max(steps) else f"{min(steps):,}-{max(steps):,}"
    took = f"{min(secs):.0f}" if round(min(secs)) == round(max(secs)) else f"{min(secs):.0f}-{max(secs):.0f}"
    text = f"Trained {span} robot-steps per run in {took} s (from each run's timing.json; {asked:,} asked)"
    if early:
        text += f"; {early} of {len(budgets)} run(s) stopped early (time budget or interrupt), so their cells " \
                "are of a shorter training than asked"
    return text + "."




# --- the learned baselines: the evaluation protocol (Gorsane et al. 2022) with train_fast.py as the trainer

#: The protocols: robot-steps asked per cell, training runs (seeds 0..N-1) per task and
#: algorithm, evaluations per run (equal intervals, the last at the end) and episodes per
#: evaluation (the absolute metric plays 10x as many).
PROTOCOLS: dict[str, dict[str, int]] = {
    "full": {"robot_steps": 30_000_000, "seeds": 5, "evals": 20, "eval_episodes": 40},
    "quick": {"robot_steps": 3_000_000, "seeds": 3, "evals": 10, "eval_episodes": 20},
}
ALGOS = ("ippo", "mappo")
#: train_fast.py flags that the benchmark sets itself, refused in --train-args.
CELL_FLAGS = ("--task", "--algo", "--seed", "--robot-steps", "--eval-every", "--eval-episodes", "--out", "--resume",
              "--overwrite", "--open-loop", "--time-budget")
#: train_fast.py arguments that may differ between a kept run and the benchmark's (they change no result).
FREE_ARGS = ("robot_steps", "threads", "time_budget")
#: The performance profiles' thresholds on the normalised score.
TAUS = tuple(np.round(np.linspace(0.0, 1.0, 21), 2))

ALGO_TEXT = {
    "ippo": "IPPO: `baselines/train_fast.py --algo ippo` (a shared actor and a critic per robot on its own "
            "observation)",
    "mappo": "MAPPO: `baselines/train_fast.py --algo mappo` (a shared actor, a centralised critic on `state()`)",
}


def protocol_budget(robot_steps: int, evals: int, batch: int) -> tuple[int, int]:
    """``(eval_every, robot_steps)`` of a cell: ``evals`` evaluations at equal intervals of
    whole batches of ``batch`` robot-steps, the last at the end, over at least
    ``robot_steps``. Every task and algorithm then has the same number of evaluation
    steps, which marl-eval needs; the budget grows by less than one interval."""
    per = math.ceil(math.ceil(robot_steps / batch) / evals)
    return per * batch, per * batch * evals


@dataclasses.dataclass(frozen=True)
class Cell:
    """One training run of the protocol: its folder, its train_fast.py command line and
    what the benchmark does with it (``done``: kept; ``resume``: continued from its
    checkpoint; ``new``: trained from scratch, replacing a run there)."""

    task: str
    algo: str
    seed: int
    out: str
    argv: tuple[str, ...]
    state: str


def _read_json(path: str) -> Any:
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def cell_state(out: str, argv: list[str], reuse: bool) -> str:
    """What to do with the run folder ``out`` for the command line ``argv``: without
    ``reuse`` always ``new``; with it, ``done`` for a complete run of these settings,
    ``resume`` for an unfinished one, ``new`` for none. A run of other settings is refused
    (``ValueError`` naming the cell and the setting): its evaluations are not this protocol's."""
    import train_fast

    timing = _read_json(os.path.join(out, "timing.json"))
    if not reuse or timing is None:
        return "new"
    from undulating_marl.envs.tasks import ALL_TASKS, task_name

    asked = train_fast.run_args(train_fast.parser().parse_args(argv))
    now = ALL_TASKS[task_name(asked["task"])].id
    if timing.get("task_id") != now:  # another version of the task: its env returned other numbers
        raise ValueError(f"--reuse: the run in {out!r} was trained on {timing.get('task_id') or 'an older version'}, "
                         f"the suite's task is {now}; give another --runs, or drop --reuse to train it again")
    before = timing.get("args") or {}
    differ = [k for k in asked if k not in FREE_ARGS and before.get(k) != asked[k]]
    if differ:
        k = differ[0]
        raise ValueError(f"--reuse: the run in {out!r} was trained with {k}={before.get(k)!r}, the protocol asks "
                         f"{asked[k]!r}; give another --runs, or drop --reuse to train it again")
    complete = (timing.get("stopped") == "completed" and timing.get("robot_steps", 0) >= asked["robot_steps"]
                and os.path.exists(os.path.join(out, "metrics.json")))
    if complete:
        return "done"
    return "resume" if os.path.exists(os.path.join(out, "checkpoint.pt")) else "new"


def plan_cells(tasks: list[str], algos: list[str], proto: dict[str, int], runs: str, reuse: bool,
               train_args: list[str]) -> list[Cell]:
    """Every cell's command line and state, checked before any training (``ValueError``)."""
    import train_fast

    from undulating_marl.envs.tasks import TASKS

    given = [a.split("=", 1)[0] for a in train_args if a.startswith("--")]
    clash = [a for a in given if a in CELL_FLAGS]
    if clash:
        raise ValueError(f"--train-args must not set {clash}: the protocol sets them (--robot-steps, --seeds, "
                         "--evals, --eval-episodes)")
    cells = []
    for task in tasks:
        for algo in algos:
            for seed in range(proto["seeds"]):
                out = os.path.join(runs, task, f"{algo}_seed{seed}")
                base = [*train_args, "--task", task, "--algo", algo, "--seed", str(seed), "--out", out]
                ns = train_fast.parser().parse_args(base)
                batch = max(ns.steps * ns.num_envs, 1) * TASKS[task].n_agents  # a bad size: refused below
                every, steps = protocol_budget(proto["robot_steps"], proto["evals"], batch)
                argv = [*base, "--robot-steps", str(steps), "--eval-every", str(every), "--eval-episodes",
                        str(proto["eval_episodes"])]
                state = cell_state(out, argv, reuse)
                if state != "done":
                    held = any(os.path.exists(os.path.join(out, n)) for n in train_fast.RUN_FILES)
                    argv += ["--resume"] if state == "resume" else (["--overwrite"] if held else [])
                    train_fast.parse_args(argv)  # every check of the trainer, before any training
                cells.append(Cell(task, algo, seed, out, tuple(argv), state))
    return cells


def train_cell(cell: Cell) -> None:
    """Train (or continue) one cell with train_fast.py; a kept cell is left as it is."""
    import train_fast

    if cell.state == "done":
        print(f"{cell.task} {cell.algo} seed {cell.seed}: kept ({cell.out})", flush=True)
        return
    print(f"{cell.task} {cell.algo} seed {cell.seed}: {'resuming' if cell.state == 'resume' else 'training'}",
          flush=True)
    if train_fast.main(list(cell.argv)) != 0:
        raise RuntimeError(f"train_fast.py refused {' '.join(cell.argv)}")


def real_evaluation(cell: Cell) -> dict[str, dict[str, Any]]:
    """A cell's best policy (``best_policy.pt``) on the 56 real crops, both modes, with
    the trainer's env settings (one episode per crop)."""
    import train_fast

    from undulating_marl.envs.settings import parse_json_settings
    from undulating_marl.envs.tasks import TASKS
    from undulating_marl.tools.protocol import MODES

    overrides = parse_json_settings(train_fast.parser().parse_args(list(cell.argv)).env)
    fields = _fields("real", TASKS[cell.task], 0)
    best = os.path.join(cell.out, "best_policy.pt")
    with train_fast.one_torch_thread():
        return {mode: run_cell(cell.task, "real", actor_policy(train_fast.load_actor(best, mode == "stochastic",
                                                                                     cell.seed)),
                               fields, 0, overrides) for mode in MODES}


def _over_runs(values: list[float], reps: int) -> str:
    """Mean over runs with its 95% bootstrap interval: ``0.52 [0.40, 0.61]``."""
    from undulating_marl.tools.aggregates import interval, mean_of

    est = interval(np.asarray(values, dtype=np.float64)[:, None], mean_of, reps)
    if math.isnan(est.low):
        return f"{est.point:.2f}"
    return f"{est.point:.2f} [{est.low:.2f}, {est.high:.2f}]"


def run_values(data: dict[str, Any], task_id: str, algo: str, metric: str, which: str) -> list[float]:
    """Per run of ``algo`` on ``task_id``, the mean of ``metric`` over the episodes of its
    ``which`` evaluation: ``absolute`` (its best policy, 10x the episodes) or ``final``
    (its last interval evaluation)."""
    from undulating_marl.tools.protocol import ABSOLUTE, runs_of

    out = []
    for record in runs_of(data, task_id, algo).values():
        entry = record[ABSOLUTE] if which == "absolute" else record[[k for k in record if k != ABSOLUTE][-1]]
        out.append(float(np.mean(entry[metric])))
    return out


def learned_table(task_id: str, algo: str, data: dict[str, Any], real: list[dict[str, Any]], proto: dict[str, int],
                  reps: int) -> list[str]:
    """The rows of one algorithm on one task: per policy mode, its runs' absolute metric,
    last evaluation and best policy on the real crops."""
    from undulating_marl.tools.aggregates import iqm_of
    from undulating_marl.tools.protocol import ABSOLUTE_FACTOR, MODES, metric_name

    rows = []
    for mode in MODES:
        succ, score = metric_name("success", mode), metric_name("score", mode)
        kinds = (("test, absolute", "absolute", ABSOLUTE_FACTOR * proto["eval_episodes"]),
                 ("test, last evaluation", "final", proto["eval_episodes"]))
        for label, which, episodes in kinds:
            s, c = run_values(data, task_id, algo.upper(), succ, which), run_values(data, task_id, algo.upper(), score,
                                                                                      which)
            rows.append(f"| {algo.upper()} | {mode} | {label} | {episodes} | {_over_runs(s, reps)} | "
                        f"{_over_runs(c, reps)} | {float(iqm_of(np.array(c)[:, None])):.2f} | "
                        + " ".join(f"{x:.2f}" for x in c) + " |")
        s = [float(np.mean(r[mode]["success"])) for r in real]
        c = [float(np.mean([v for v in r[mode]["score"] if v is not None])) for r in real]
        rows.append(f"| {algo.upper()} | {mode} | real, best policy | {len(real[0][mode]['success'])} | "
                    f"{_over_runs(s, reps)} | {_over_runs(c, reps)} | {float(iqm_of(np.array(c)[:, None])):.2f} | "
                    + " ".join(f"{x:.2f}" for x in c) + " |")
    return rows


def suite_aggregates(data: dict[str, Any], task_ids: list[str], algos: list[str], reps: int) -> dict[str, Any]:
    """rliable's aggregates of the absolute metrics over runs x tasks, per policy mode:
    IQM and mean of success and score per algorithm, the score's performance profile,
    and P(MAPPO > IPPO) on the score per task and over the suite (with both algorithms)."""
    from undulating_marl.tools.aggregates import aggregate, performance_profile, probability_of_improvement
    from undulating_marl.tools.protocol import MODES, metric_name, score_matrix

    out: dict[str, Any] = {"tasks": task_ids, "taus": list(TAUS), "reps": reps, "modes": {}}
    for mode in MODES:
        by: dict[str, Any] = {}
        mats = {a: {q: score_matrix(data, a.upper(), task_ids, metric_name(q, mode)) for q in ("success", "score")}
                for a in algos}
        for q in ("success", "score"):
            by[q] = {a.upper(): {k: v.as_dict() for k, v in aggregate(mats[a][q], reps).items()} for a in algos}
        by["profile"] = {a.upper(): {k: [None if math.isnan(x) else float(x) for x in v] for k, v in
                                     performance_profile(mats[a]["score"], TAUS, reps).items()} for a in algos}
        if set(algos) == set(ALGOS):
            poi = probability_of_improvement(mats["mappo"]["score"], mats["ippo"]["score"], reps)
            by["mappo_over_ippo"] = {"per_task": {t: e.as_dict() for t, e in zip(task_ids, poi["per_task"],
                                                                               strict=True)},
                                     "suite": poi["suite"].as_dict()}
        out["modes"][mode] = by
    return out


def _est(e: dict[str, float | None]) -> str:
    if e["low"] is None:
        return f"{e['point']:.2f}"
    return f"{e['point']:.2f} [{e['low']:.2f}, {e['high']:.2f}]"


def aggregate_lines(agg: dict[str, Any]) -> list[str]:
    """The suite's aggregates as Markdown: a table per policy mode."""
    from undulating_marl.tools.protocol import HEADLINE

    lines = [f"Over {len(agg['tasks'])} task(s), each run's absolute metric (the mean over its episodes); 95% "
             f"stratified-bootstrap intervals ({agg['reps']:,} replicates, runs resampled within each task, as "
             f"rliable does). The headline is the {HEADLINE} policy; the deterministic one is reported beside it.", ""]
    for mode, by in agg["modes"].items():
        lines += [f"**{mode}**{' (headline)' if mode == HEADLINE else ''}:", "",
                  "| algorithm | score IQM | score mean | success IQM | success mean |", "|---|---|---|---|---|"]
        for algo in by["score"]:
            lines.append(f"| {algo} | {_est(by['score'][algo]['iqm'])} | {_est(by['score'][algo]['mean'])} | "
                         f"{_est(by['success'][algo]['iqm'])} | {_est(by['success'][algo]['mean'])} |")
        if "mappo_over_ippo" in by:
            poi = by["mappo_over_ippo"]
            per = ", ".join(f"`{t}` {_est(e)}" for t, e in poi["per_task"].items())
            lines += ["", f"P(MAPPO > IPPO) on the score: {_est(poi['suite'])} over the suite; per task: {per}. "
                      "0.5: neither is better; an interval clear of 0.5 separates them."]
        lines.append("")
    return lines


def plot_protocol(data: dict[str, Any], task_ids: list[str], algos: list[str], agg: dict[str, Any],
                  paths: dict[str, str]) -> list[str]:
    """The protocol's figures: learning curves of success and score on the test fields per
    policy mode (the median over runs, the band their interquartile range), and the
    score's performance profiles. Returns the PNGs written."""
    from undulating_marl.tools.curves import plot_curves, plot_profiles
    from undulating_marl.tools.protocol import MODES, curves, metric_name

    made = []
    for mode in MODES:
        keys = {metric_name("success", mode): "success (test)", metric_name("score", mode): "normalised score (test)"}
        groups: dict[str, dict[str, list[dict[str, np.ndarray]]]] = {}
        for t in task_ids:
            for a in algos:
                runs = [curves(data, t, a.upper(), k) for k in keys]
                groups.setdefault(t, {})[a.upper()] = [{**s, **c} for s, c in zip(*runs, strict=True)]
        png = paths["curves_png"] if mode == "stochastic" else paths["curves_det_png"]
        made += plot_curves(groups, png, f"{mode} policy on the test fields: median over runs, band = interquartile "
                                         "range", keys, band="iqr")[:1]
    profiles = {f"{a} {mode}": {k: np.array([np.nan if x is None else x for x in v], dtype=np.float64)
                                for k, v in agg["modes"][mode]["profile"][a].items()}
                for mode in MODES for a in agg["modes"][mode]["profile"]}
    made += plot_profiles(profiles, paths["profile_png"], "performance profiles (absolute metric)")[:1]
    return made


def check_outputs(out: str, learned: bool, overwrite: bool, runs: str) -> dict[str, str]:
    """The files this run writes, checked before any work (``ValueError`` naming the
    flag): the table at ``out`` and, with learned baselines, its JSON files and figures
    in ``results/`` beside it (``benchmarks/results/`` for the default ``--out``), and the
    training runs under ``runs``. Nothing is written anywhere else; an existing file is
    replaced only with ``overwrite``."""
    from undulating_marl.tools.report import check_out_file, check_out_path

    check_out_file(out, "--out")
    results = os.path.join(os.path.dirname(os.path.abspath(out)), "results")
    paths = {"table": out}
    if learned:
        check_out_path(results)
        check_out_path(runs, "--runs")
        names = {"runs_json": "baselines_runs.json", "marl_eval_json": "marl_eval_baselines.json",
                 "aggregates_json": "aggregates.json", "curves_png": "learning_curves.png",
                 "curves_pdf": "learning_curves.pdf", "curves_det_png": "learning_curves_deterministic.png",
                 "curves_det_pdf": "learning_curves_deterministic.pdf", "profile_png": "performance_profiles.png",
                 "profile_pdf": "performance_profiles.pdf"}
        paths.update({k: os.path.join(results, v) for k, v in names.items()})
    dirs = [p for p in paths.values() if os.path.isdir(p)]
    if dirs:
        raise ValueError(f"{dirs[0]!r} is a folder where the benchmark writes a file")
    existing = [p for p in paths.values() if os.path.exists(p)]
    if existing and not overwrite:
        raise ValueError(f"{', '.join(existing)} exist{'s' if len(existing) == 1 else ''}; pass --overwrite to "
                         "replace, or another --out")
    return paths


def _write(path: str, text: str) -> None:
    """Write ``path`` whole or not at all (a killed benchmark leaves the old file)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + ".tmp", "w") as f:
        f.write(text)
    os.replace(path + ".tmp", path)


def parse_args(argv: list[str] | None) -> tuple[argparse.ArgumentParser, argparse.Namespace, dict[str, Any]]:
    """The arguments and the protocol they ask for (``--quick``'s or the full one, with
    any of ``--robot-steps``, ``--seeds``, ``--evals``, ``--eval-episodes`` over it);
    argparse's error (exit 2) for anything bad, before any work."""
    from undulating_marl.envs.tasks import TASKS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=int, default=40, help="test fields per task for the scripted tables (default 40)")
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task names")
    ap.add_argument("--policies", default=",".join(POLICIES))
    ap.add_argument("--out", default=None, help="the table (default benchmarks/BASELINES.md; with --quick "
                    "out/benchmark_quick/BASELINES.md); results/ beside it")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace the table at --out (and, with --learned, results/ beside it) if they exist")
    ap.add_argument("--learned", default="", help="tasks (comma-separated, or 'all': those of --tasks) to train "
                    "and evaluate the learned baselines (--algos) on with the protocol")
    ap.add_argument("--quick", action="store_true",
                    help=f"the quick protocol, to check the pipeline: {PROTOCOLS['quick']} (default: the full one, "
                         f"{PROTOCOLS['full']})")
    ap.add_argument("--robot-steps", "--timesteps", dest="robot_steps", type=int, default=None,
                    help="robot-steps per learned run (rounded up to whole evaluation intervals)")
    ap.add_argument("--seeds", type=int, default=None, help="training runs (seeds 0..N-1) per task and algorithm")
    ap.add_argument("--evals", type=int, default=None, help="evaluations per run, at equal intervals, the last at "
                    "the end")
    ap.add_argument("--eval-episodes", type=int, default=None, help="episodes per evaluation (the absolute metric: "
                    "10x)")
    ap.add_argument("--train-args", default="", help="more train_fast.py flags for every run, e.g. '--num-envs 64' "
                    "(recorded with each run; the protocol's own flags are refused)")
    ap.add_argument("--reps", type=int, default=10_000, help="bootstrap replicates of every interval")
    ap.add_argument("--runs", default=None, help="where the training runs go (default runs/benchmark/full or "
                    "runs/benchmark/quick)")
    ap.add_argument("--reuse", action="store_true", help="keep the finished runs of this protocol under --runs and "
                    "resume the unfinished ones (a killed benchmark goes on where it stopped)")
    ap.add_argument("--algos", default=",".join(ALGOS), help="learned baselines: ippo and/or mappo (train_fast.py)")
    ap.add_argument("--cells-only", action="store_true",
                    help="train (or resume) the --learned cells under --runs and stop: no scripted part, no table "
                         "(to run the protocol over several sittings; the last run without it writes the table)")
    args = ap.parse_args(argv)
    name = "quick" if args.quick else "full"
    proto = {k: (getattr(args, k) if getattr(args, k) is not None else v) for k, v in PROTOCOLS[name].items()}
    try:
        args.tasks_list = suite_tasks(args.tasks)
        args.learn = args.tasks_list if args.learned == "all" else suite_tasks(args.learned, "--learned")
    except ValueError as exc:
        ap.error(str(exc))
    for k, v in (("fields", args.fields), ("reps", args.reps), *proto.items()):
        if v < 1:
            ap.error(f"--{k.replace('_', '-')} must be >= 1, got {v}")
    args.algo_list = [a for a in args.algos.split(",") if a]
    if not args.algo_list or set(args.algo_list) - set(ALGOS):
        ap.error(f"--algos must name ippo and/or mappo, got {args.algos!r}")
    args.out = args.out or os.path.join(ROOT, *(("out", "benchmark_quick") if args.quick else ("benchmarks",)),
                                        "BASELINES.md")
    args.runs = args.runs or os.path.join(ROOT, "runs", "benchmark", name)
    if set(args.learn) - set(args.tasks_list):
        ap.error(f"--learned tasks {sorted(set(args.learn) - set(args.tasks_list))} are not in --tasks")
    if args.cells_only and not args.learn:
        ap.error("--cells-only trains the --learned cells: name them (--learned TASKS or all)")
    return ap, args, {"name": name, **proto}


def learned_part(args: argparse.Namespace, proto: dict[str, Any], cells: list[Cell], best_test: dict[str, float],
                 paths: dict[str, str]) -> tuple[list[str], dict[str, list[str]]]:
    """Train every cell, then the protocol's outputs: marl-eval's JSON, the per-run JSON,
    the aggregates and the figures. Returns the summary lines (for the table's head) and
    each task's learned tables."""
    from undulating_marl.envs.tasks import TASKS
    from undulating_marl.tools.protocol import ABSOLUTE_FACTOR, HEADLINE, check_layout, merge

    for cell in cells:
        train_cell(cell)
    data = merge(_read_json(os.path.join(c.out, "metrics.json")) for c in cells)
    check_layout(data)
    ids = [TASKS[t].id for t in args.learn]
    real = {(c.task, c.algo): [] for c in cells}
    for c in cells:
        real[(c.task, c.algo)].append(real_evaluation(c))
    per_task: dict[str, list[str]] = {}
    per_run: dict[str, Any] = {}
    for task, tid in zip(args.learn, ids, strict=True):
        lines, per_run[task] = [], {}
        for algo in args.algo_list:
            budgets = run_budgets([os.path.join(c.out, "policy_net.pt") for c in cells if (c.task, c.algo) ==
                                   (task, algo)])
            lines += [f"{ALGO_TEXT[algo]}, {proto['seeds']} runs on the train split. "
                      + budget_text(budgets, proto["robot_steps"]), "",
                      "| policy | mode | evaluation | episodes per run | success [95% CI] | score [95% CI] | score IQM "
                      "| score per run |", "|---|---|---|---:|---|---|---:|---|",
                      *learned_table(tid, algo, data, real[(task, algo)], proto, args.reps), ""]
            per_run[task][algo] = run_summary(data, tid, algo, real[(task, algo)], budgets)
        per_task[task] = lines
    agg = suite_aggregates(data, ids, args.algo_list, args.reps)
    runs_word = "run" if proto["seeds"] == 1 else "runs"
    head = [f"Each cell: {proto['seeds']} {runs_word} of `baselines/train_fast.py` of at least {proto['robot_steps']:,} "
            f"robot-steps on the task's train split, evaluated {proto['evals']} times at equal intervals (the last "
            f"at the end) with {proto['eval_episodes']} episodes on its held-out test fields, in both policy modes; "
            f"the absolute metric: each run's best policy (by its mean {HEADLINE} score) over "
            f"{ABSOLUTE_FACTOR * proto['eval_episodes']} episodes (Gorsane et al. 2022). Score: the task's normalised "
            "score (0 random, 1 best scripted). Headline: the stochastic policy. Below: each algorithm's absolute "
            "metric, the mean over runs [95% stratified-bootstrap interval]; P(MAPPO > IPPO) on the score.", "",
            *glance_table(args, data, ids, agg, best_test), "", "### The suite", "", *aggregate_lines(agg)]
    layout = json.dumps(data, indent=1)
    _write(paths["marl_eval_json"], layout)
    _write(paths["runs_json"], json.dumps({"protocol": {**proto, "train_args": args.train_args}, "runs": per_run},
                                          indent=1))
    _write(paths["aggregates_json"], json.dumps(agg, indent=1))
    for png in plot_protocol(data, ids, args.algo_list, agg, paths):
        head += [f"![{os.path.splitext(os.path.basename(png))[0]}](results/{os.path.basename(png)})", ""]
    return head, per_task


def run_summary(data: dict[str, Any], task_id: str, algo: str, real: list[dict[str, Any]],
                budgets: list[dict[str, Any]]) -> dict[str, Any]:
    """The per-run numbers of ``baselines_runs.json``: ``test`` (the headline's absolute
    metric, as ``envs.tasks``' level test reads it), ``test_<mode>`` and
    ``test_final_<mode>`` per mode, ``real_<mode>``, and the budgets."""
    from undulating_marl.tools.protocol import HEADLINE, MODES, metric_name

    out: dict[str, Any] = {"budgets": budgets}
    for mode in MODES:
        succ, score = metric_name("success", mode), metric_name("score", mode)
        for key, which in ((f"test_{mode}", "absolute"), (f"test_final_{mode}", "final")):
            values = [run_values(data, task_id, algo.upper(), m, which) for m in (succ, score)]
            out[key] = [{"success_rate": s, "score": c} for s, c in zip(*values, strict=True)]
        out[f"real_{mode}"] = [{"success_rate": float(np.mean(r[mode]["success"])),
                                "score": float(np.mean([v for v in r[mode]["score"] if v is not None]))}
                               for r in real]
    out["test"] = out[f"test_{HEADLINE}"]
    return out


def glance_table(args: argparse.Namespace, data: dict[str, Any], ids: list[str], agg: dict[str, Any],
                 best_test: dict[str, float]) -> list[str]:
    """The head's table: per task, each algorithm's headline score and success (absolute
    metric, mean over runs with its interval), P(MAPPO > IPPO) and the best scripted success."""
    from undulating_marl.tools.protocol import HEADLINE, metric_name

    poi = agg["modes"][HEADLINE].get("mappo_over_ippo")
    cols = [f"{a.upper()} {q}" for a in args.algo_list for q in ("score", "success")]
    lines = [f"| task | {' | '.join(cols)} |{' P(MAPPO > IPPO) |' if poi else ''} best scripted success, test |",
             "|---|" + "---|" * (len(cols) + bool(poi)) + "---:|"]
    for task, tid in zip(args.learn, ids, strict=True):
        cells = [_over_runs(run_values(data, tid, a.upper(), metric_name(q, HEADLINE), "absolute"), args.reps)
                 for a in args.algo_list for q in ("score", "success")]
        extra = f" {_est(poi['per_task'][tid])} |" if poi else ""
        lines.append(f"| `{task}` | {' | '.join(cells)} |{extra} {best_test[task]:.2f} |")
    return lines


def scripted_part(args: argparse.Namespace, best_test: dict[str, float]) -> dict[str, list[str]]:
    """Each task's card and scripted tables (test and real); fills ``best_test``."""
    from undulating_marl.envs.tasks import TASKS, card

    out = {}
    for name in args.tasks_list:
        t = TASKS[name]
        lines = [f"## `{name}` ({t.level})", "", card(name), "",
                 "| policy | split | success [95% CI] | time (s) | topples | collision steps |",
                 "|---|---|---|---:|---:|---:|"]
        for split in ("test", "real"):
            fields = _fields(split, t, args.fields)
            for variant in args.policies.split(","):
                r = run_cell(name, split, variant, fields)
                if split == "test":
                    best_test[name] = max(best_test.get(name, 0.0), float(r["success"].mean()))
                lines.append(f"| `{variant}` | {split} ({len(fields)}) | {_fmt(r)} |")
                print(f"{name} {split} {variant}: {_fmt(r)}", flush=True)
        out[name] = [*lines, ""]
    return out


def protocol_text(proto: dict[str, Any]) -> str:
    """The protocol in a few words, naming its preset and whether flags changed it."""
    preset = PROTOCOLS[proto["name"]]
    changed = {k for k in preset if proto[k] != preset[k]}
    return (f"protocol: {proto['robot_steps']:,} robot-steps x {proto['seeds']} seeds per cell, {proto['evals']} "
            f"evaluations of {proto['eval_episodes']} episodes (the {proto['name']} preset"
            + (f", with {', '.join(sorted(changed))} changed" if changed else "") + ")")


def main(argv: list[str] | None = None) -> int:
    import shlex

    ap, args, proto = parse_args(argv)
    try:
        paths = None if args.cells_only else check_outputs(args.out, bool(args.learn), args.overwrite, args.runs)
        sys.path.insert(0, HERE)
        cells = plan_cells(args.learn, args.algo_list, proto, args.runs, args.reuse, shlex.split(args.train_args))
    except ValueError as exc:
        ap.error(str(exc))
    t0 = time.perf_counter()
    if args.cells_only:
        for cell in cells:
            train_cell(cell)
        done = sum(cell_state(c.out, list(c.argv), True) == "done" for c in cells)
        print(f"{done} of {len(cells)} cells done under {args.runs} ({time.perf_counter() - t0:.0f} s)")
        return 0
    best_test: dict[str, float] = {}
    sections = scripted_part(args, best_test)
    head, learned = learned_part(args, proto, cells, best_test, paths) if args.learn else ([], {})
    lines = ["# Baselines of the task suite", "",
             f"Generated by `python baselines/benchmark.py {' '.join(argv if argv is not None else sys.argv[1:])}` "
             f"on {datetime.date.today()}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
             f"Python {platform.python_version()}, numpy {np.__version__}"
             + (f"; {protocol_text(proto)}" if args.learn else "") + ".", "",
             f"Scripted baselines: one episode per field. **test**: {args.fields} frozen test fields spread "
             "evenly over the task's difficulty range; **real**: the 56 real DEM crops. Held out: nothing is tuned "
             "on them. Cells: success rate [95% Wilson interval] | mean time to success (s) | toppled robots per "
             "episode | collision steps per robot per episode.", ""]
    if head:
        lines += ["## Learned baselines at a glance", "", *head]
    for name in args.tasks_list:
        lines += sections[name] + learned.get(name, [])
    lines.append(f"Total {time.perf_counter() - t0:.0f} s.")
    _write(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
