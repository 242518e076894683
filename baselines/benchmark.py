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

With ``--learned TASKS`` (``make benchmark`` passes ``all``) it also trains IPPO (SB3 PPO
with parameter sharing on the batched ``SB3VecEnv``, on the task's train split) for
``--seeds`` runs of ``--timesteps`` each (a wall-clock cap ``--budget``), evaluates each
final model on train, test and real fields, and reports success over runs (mean with a
95% bootstrap interval over runs, and rliable's IQM), with the per-run numbers in
``results/baselines_runs.json`` beside ``--out`` (``benchmarks/results/`` for the
default) and marl-eval's raw layout in ``results/marl_eval_baselines.json``. Every
output path is checked before any work; existing files are replaced only with
``--overwrite``. MAPPO (TorchRL) is not in the table yet.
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

POLICIES = ("paper", "paper_no_tilt", "lookahead", "safe_lookahead", "safe")

from undulating_marl.tools.stats import bootstrap, iqm, wilson  # noqa: E402  (after the path set-up)


def _fields(split: str, task: Any, count: int) -> np.ndarray:
    """The train or test fields of the task's difficulty range, ``count`` of them evenly
    spread over it (all of them if fewer); every real crop."""
    from undulating_marl.envs.tasks import task_fields

    return task_fields(task.name, split, None if split == "real" else count)  # type: ignore[no-any-return]


def scripted(variant: str) -> Any:
    """An ``act(vec, obs)`` for the scripted controller ``variant``."""
    from undulating_marl.baselines.policies import ScriptedPolicy

    cache: dict[int, Any] = {}

    def act(vec: Any, obs: np.ndarray) -> np.ndarray:
        if id(vec) not in cache:
            cache.clear()
            cache[id(vec)] = ScriptedPolicy(vec, variant)
        return cache[id(vec)].act_batch(vec.world)  # type: ignore[no-any-return]

    return act


def learned(model_path: str) -> Any:
    """An ``act(vec, obs)`` for an SB3 model trained with parameter sharing (deterministic)."""
    from stable_baselines3 import PPO

    model = PPO.load(model_path, device="cpu")

    def act(vec: Any, obs: np.ndarray) -> np.ndarray:
        cols = np.flatnonzero(vec.agent_mask)
        a, _ = model.predict(obs[:, cols].reshape(-1, obs.shape[-1]), deterministic=True)
        full = np.zeros((vec.num_envs, vec.n, 2), np.float32)
        full[:, cols] = np.asarray(a, np.float32).reshape(vec.num_envs, len(cols), 2)
        return full

    return act


def mappo(policy_net: str) -> Any:
    """An ``act(vec, obs)`` for a MAPPO run's ``policy_net.pt`` (deterministic)."""
    import train_mappo_torchrl

    return actor_policy(train_mappo_torchrl.load_actor(policy_net))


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


def train_ippo(task: str, seed: int, timesteps: int, budget: float, runs: str, reuse: bool) -> str:
    """One IPPO run (SB3 PPO with parameter sharing on the batched SB3VecEnv, the task's
    train split, ``baselines/train_ppo.py``'s defaults) of ``timesteps``, stopped earlier
    after ``budget`` seconds; returns the final model's path."""
    import train_ppo

    out = os.path.join(runs, task, f"ippo_seed{seed}")
    final = os.path.join(out, "final_model.zip")
    if reuse and os.path.exists(final):
        return final
    argv = ["--task", task, "--seed", str(seed), "--time-budget", str(budget), "--total-timesteps",
            str(timesteps), "--out", out, "--no-progress-bar", "--checkpoint-every", str(10**9)]
    if os.path.exists(out):
        argv.append("--overwrite")
    return str(train_ppo.train(train_ppo.parse_args(argv)))


def train_mappo(task: str, seed: int, timesteps: int, budget: float, runs: str, reuse: bool) -> str:
    """One MAPPO run (``baselines/train_mappo_torchrl.py``'s defaults on the native TorchRL
    env, the task's train split) of ``timesteps`` robot-steps (capped at ``budget``
    seconds); returns the path of its ``policy_net.pt``."""
    import train_mappo_torchrl

    from undulating_marl.envs.tasks import TASKS

    out = os.path.join(runs, task, f"mappo_seed{seed}")
    final = os.path.join(out, "policy_net.pt")
    if reuse and os.path.exists(final):
        return final
    agents = TASKS[task].n_agents
    argv = ["--task", task, "--seed", str(seed), "--frames", str(max(timesteps // agents, 8192)),
            "--time-budget", str(budget), "--out", out, "--overwrite"]
    train_mappo_torchrl.train(train_mappo_torchrl.parse_args(argv))
    return final


def run_budgets(models: list[str]) -> list[dict[str, Any]]:
    """What each run really trained, from the ``timing.json`` beside its model:
    ``timesteps`` (robot-steps), ``seconds`` and ``stopped`` (``completed``,
    ``time_budget`` or ``interrupted``); None where a run folder has no such file."""
    import json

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
    text = (f"Trained {span} robot-steps per run in {min(secs):.0f}-{max(secs):.0f} s (from each run's "
            f"timing.json; {asked:,} asked)")
    if early:
        text += f"; {early} of {len(budgets)} run(s) stopped early (time budget or interrupt), so their cells " \
                "are of a shorter training than asked"
    return text + "."


def learned_rows(task: Any, models: list[str], count: int, algo: str = "IPPO") -> tuple[list[str], dict[str, Any]]:
    """Evaluate each run's final model on the train, test and real fields; the table rows
    (aggregated over runs) and the per-run numbers."""
    per: dict[str, Any] = {}
    make = learned if algo == "IPPO" else mappo
    for split in ("train", "test", "real"):
        fields = _fields(split, task, count)
        per[split] = [run_cell(task.name, split, make(m), fields) for m in models]
    rows = []
    for split, runs in per.items():
        succ = np.array([r["success"].mean() for r in runs])
        ret = np.array([r["return"].mean() for r in runs])
        lo, hi = bootstrap(succ)
        t = np.concatenate([r["time"][r["success"]] for r in runs])
        time_s = f"{t.mean():.0f}" if t.size else "-"
        rows.append(f"| {algo} ({len(runs)} runs) | {split} ({len(runs[0]['success'])}) | {succ.mean():.2f} "
                    f"[{lo:.2f}, {hi:.2f}] | {iqm(succ):.2f} | {ret.mean():.1f} | {time_s} | "
                    f"{np.mean([r['topples'].mean() for r in runs]):.2f} | "
                    + " ".join(f"{x:.2f}" for x in succ) + " |")
    out = {split: [{"success_rate": float(r["success"].mean()), "mean_return": float(r["return"].mean()),
                    "success": r["success"].astype(int).tolist(), "return": r["return"].tolist()}
                   for r in runs] for split, runs in per.items()}
    return rows, out


def plot_curves(runs: str, tasks: list[str], seeds: int, path: str) -> str | None:
    """Learning curves over training runs (``undulating_marl.tools.curves``): per task,
    the success rate and the episode return per robot against robot-steps, IPPO and
    MAPPO on the same axes, the median over runs with the band from the lowest to the
    highest run; PNG and PDF. Returns the PNG's path (None without matplotlib or runs).
    A MAPPO run from before 0.10 has no episode return: it shows in the success row only."""
    from undulating_marl.envs.tasks import TASKS
    from undulating_marl.tools.curves import plot_curves as draw
    from undulating_marl.tools.curves import read_curve

    groups: dict[str, dict[str, list[dict[str, np.ndarray]]]] = {}
    for task in tasks:
        agents = TASKS[task].n_agents
        for algo in ("ippo", "mappo"):
            for seed in range(seeds):
                f = os.path.join(runs, task, f"{algo}_seed{seed}", "learning_curve.csv")
                curve = read_curve(f, agents) if os.path.exists(f) else None
                if curve is not None:
                    groups.setdefault(task, {}).setdefault(algo.upper(), []).append(curve)
    made = draw(groups, path, f"Learning curves: median over up to {seeds} training runs per algorithm, band = "
                              "lowest to highest run")
    return made[0] if made else None


ALGO_TEXT = {
    "ippo": "IPPO: SB3 PPO with parameter sharing on `SB3VecEnv` (32 envs), trained on the train split "
            "({seeds} seeds), deterministic actions.",
    "mappo": "MAPPO: `baselines/train_mappo_torchrl.py` on the native TorchRL env (256 envs; centralised critic on "
             "`state()`, finished robots masked out of the loss), trained on the train split ({seeds} seeds), "
             "deterministic actions (tanh of the mean).",
}


def check_outputs(out: str, learned: bool, overwrite: bool, runs: str) -> dict[str, str]:
    """The files this run writes, checked before any work (``ValueError`` naming the
    flag): the table at ``out`` and, with learned baselines, its JSON files and curves in
    ``results/`` beside it (``benchmarks/results/`` for the default ``--out``), and the
    training runs under ``runs``. Nothing is written anywhere else; an existing file is
    replaced only with ``overwrite``."""
    from undulating_marl.tools.report import check_out_file, check_out_path

    check_out_file(out, "--out")
    results = os.path.join(os.path.dirname(os.path.abspath(out)), "results")
    paths = {"table": out}
    if learned:
        check_out_path(results)
        check_out_path(runs, "--runs")
        paths.update(runs_json=os.path.join(results, "baselines_runs.json"),
                     marl_eval_json=os.path.join(results, "marl_eval_baselines.json"),
                     curves_png=os.path.join(results, "learning_curves.png"),
                     curves_pdf=os.path.join(results, "learning_curves.pdf"))
    dirs = [p for p in paths.values() if os.path.isdir(p)]
    if dirs:
        raise ValueError(f"{dirs[0]!r} is a folder where the benchmark writes a file")
    existing = [p for p in paths.values() if os.path.exists(p)]
    if existing and not overwrite:
        raise ValueError(f"{', '.join(existing)} exist{'s' if len(existing) == 1 else ''}; pass --overwrite to "
                         "replace, or another --out")
    return paths


def main(argv: list[str] | None = None) -> int:
    from undulating_marl.envs.tasks import TASKS, card

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=int, default=40, help="test fields per task (default 40)")
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task names")
    ap.add_argument("--policies", default=",".join(POLICIES))
    ap.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "BASELINES.md"))
    ap.add_argument("--overwrite", action="store_true",
                    help="replace the table at --out (and, with --learned, results/ beside it) if they exist")
    ap.add_argument("--learned", default="", help="tasks (comma-separated, or 'all') to train and evaluate the "
                    "learned baselines (--algos) on")
    ap.add_argument("--seeds", type=int, default=3, help="IPPO training runs (seeds 0..N-1) per task")
    ap.add_argument("--timesteps", type=int, default=3_000_000, help="timesteps (robot-steps) per learned run")
    ap.add_argument("--budget", type=float, default=600.0,
                    help="wall-clock cap (s) per IPPO training run: it stops at --timesteps or at this")
    ap.add_argument("--runs", default=os.path.join(ROOT, "runs", "benchmark"), help="where the IPPO runs go")
    ap.add_argument("--reuse", action="store_true", help="evaluate existing runs instead of training again")
    ap.add_argument("--algos", default="ippo,mappo", help="learned baselines: ippo (SB3), mappo (TorchRL)")
    args = ap.parse_args(argv)
    try:
        tasks = suite_tasks(args.tasks)
        learn = suite_tasks(args.learned, "--learned")
    except ValueError as exc:
        ap.error(str(exc))
    if args.fields < 1:
        ap.error("--fields must be at least 1")
    t0 = time.perf_counter()
    lines = ["# Baselines of the task suite", "",
             f"Generated by `python baselines/benchmark.py --fields {args.fields}` (`make benchmark`) on "
             f"{datetime.date.today()}{' with `--learned ' + args.learned + '`' if args.learned else ''}, "
             f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
             f"Python {platform.python_version()}, numpy {np.__version__}.", "",
             f"One episode per field. **test**: {args.fields} frozen test fields spread "
             "evenly over the task's difficulty range; **real**: the 56 real DEM crops. "
             "Held out: nothing is tuned on them. Cells: success rate [95% Wilson interval] | mean time to "
             "success (s) | toppled robots per episode | collision steps per robot per episode.", ""]
    if args.seeds < 1 or args.budget <= 0:
        ap.error("--seeds must be >= 1 and --budget > 0")
    algos = [a for a in args.algos.split(",") if a]
    if not algos or set(algos) - {"ippo", "mappo"}:
        ap.error(f"--algos must name ippo and/or mappo, got {args.algos!r}")
    try:
        paths = check_outputs(args.out, bool(learn), args.overwrite, args.runs)
    except ValueError as exc:
        ap.error(str(exc))
    sys.path.insert(0, HERE)
    per_run: dict[str, Any] = {}
    best_test: dict[str, float] = {}
    summary: list[str] = []
    for name in tasks:
        t = TASKS[name]
        lines += [f"## `{name}` ({t.level})", "", card(name), "",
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
        lines.append("")
        if name in learn:
            cells = []
            per_run[name] = {}
            for algo in algos:
                train_fn = train_ippo if algo == "ippo" else train_mappo
                models = [train_fn(name, seed, args.timesteps, args.budget, args.runs, args.reuse)
                          for seed in range(args.seeds)]
                rows, per_run[name][algo] = learned_rows(t, models, args.fields, algo.upper())
                budgets = run_budgets(models)
                per_run[name][algo]["budgets"] = budgets
                lines += [ALGO_TEXT[algo].format(seeds=args.seeds) + " " + budget_text(budgets, args.timesteps) +
                          " Success: mean over runs [95% bootstrap interval over runs] and IQM over runs; train: "
                          f"{args.fields} train fields of the task's range.", "",
                          "| policy | split | success [95% CI] | IQM | mean return | time (s) | topples | per run |",
                          "|---|---|---|---:|---:|---:|---:|---|", *rows, ""]
                for split in ("train", "test", "real"):
                    cells.append(f"{np.mean([r['success_rate'] for r in per_run[name][algo][split]]):.2f}")
            summary.append(f"| `{name}` | " + " | ".join(cells) + f" | {best_test[name]:.2f} |")
    if summary:
        head = " | ".join(f"{a.upper()} {sp}" for a in algos for sp in ("train", "test", "real"))
        lines[6:6] = ["## Learned baselines at a glance", "", f"Mean success over {args.seeds} training runs of "
                      f"{args.timesteps:,} robot-steps asked each (what each run really trained is under its task; "
                      "train: fields of the training split; test and real held out), against the best scripted "
                      "baseline on test:", "",
                      f"| task | {head} | best scripted, test |", "|---|" + "---:|" * (3 * len(algos) + 1),
                      *summary, ""]
        import json

        os.makedirs(os.path.dirname(paths["runs_json"]), exist_ok=True)
        with open(paths["runs_json"], "w") as f:
            json.dump({"timesteps_asked": args.timesteps, "budget_s": args.budget, "seeds": args.seeds,
                       "runs": per_run}, f, indent=1)
        # marl-eval's raw layout: env -> task -> algorithm -> training run -> absolute metrics, one value per
        # test episode
        raw = {"undulating_marl": {task: {algo: {f"seed_{k}": {"absolute_metrics": {
            "success": [float(x) for x in r["test"][k]["success"]], "return": list(r["test"][k]["return"])}}
            for k in range(args.seeds)} for algo, r in by_algo.items()} for task, by_algo in per_run.items()}}
        with open(paths["marl_eval_json"], "w") as f:
            json.dump(raw, f, indent=1)
    if learn:
        png = plot_curves(args.runs, learn, args.seeds, paths["curves_png"])
        if png:
            lines += ["## Learning curves", "", "![learning curves](results/learning_curves.png)", ""]
    lines.append(f"Total {time.perf_counter() - t0:.0f} s.")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
