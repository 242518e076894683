"""Evaluate policies on a fixed, named set of seeds and summarise with 95% intervals.

Each episode runs through the PettingZoo env (the interface a user's policy sees),
one env per seed, so a policy's numbers do not depend on what else was evaluated.

Policies by name (:func:`~undulating_marl.tools.measures.make_policy`): ``random``, the scripted variants
(``paper``, ``paper_no_tilt``, ``lookahead``, ``lookahead_pf``, ``safe_lookahead``, ``safe``; see
:mod:`undulating_marl.policies.registry`),
or the path of a saved Stable-Baselines3 model (``.zip``; PPO unless written
``a2c:path.zip`` and so on), or ``rllib:<checkpoint folder>`` for an RLlib checkpoint
(:mod:`undulating_marl.integrations.rllib`). A model acts deterministically on each robot's own
observation.

The measures and their statistics are in :mod:`undulating_marl.tools.measures`, the reports
in :mod:`undulating_marl.tools.report`; this module labels the policies, runs them
(:func:`evaluate`) and is the ``undulating-marl evaluate`` command (:func:`main`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

from undulating_marl.policies.policies import TRUST_WARNING, SB3Policy
from undulating_marl.tools.measures import (
    MEASURES,
    STOCHASTIC,
    EvalResult,
    make_policy,
    mean_ci,
    model_spec,
    run_episode,
    summarise,
)
from undulating_marl.tools.report import (
    check_out_dir,
    format_stat,
    markdown_table,
    report_paths,
    write_report,
)
from undulating_marl.tools.seeds import EVAL_SEEDS, QUICK_SEEDS, parse_seeds

__all__ = ["EVAL_SEEDS", "QUICK_SEEDS", "MEASURES", "make_policy", "SB3Policy", "run_episode",
           "evaluate", "summarise", "mean_ci", "policy_labels", "report_paths", "check_out_dir", "format_stat",
           "markdown_table", "write_report", "EvalResult", "default_policies", "SHIPPED_MODEL", "main"]


def _default_label(spec: str) -> str:
    """Row label of a policy spec: its name, a model file's name without ``.zip`` (its
    run folder's name for ``final_model.zip``, run folder and name for a checkpoint),
    ``rllib_<folder>`` for an RLlib checkpoint."""
    if spec.startswith("rllib:"):
        return "rllib_" + os.path.basename(os.path.normpath(spec[len("rllib:"):]))
    if spec.startswith(STOCHASTIC) and spec.endswith(".zip"):
        return _default_label(spec[len(STOCHASTIC):]) + "_stochastic"
    if not spec.endswith(".zip"):
        return spec
    path = os.path.normpath(os.path.abspath(model_spec(spec)[1]))
    folder, stem = os.path.dirname(path), os.path.splitext(os.path.basename(path))[0]
    if os.path.basename(folder) == "checkpoints":  # <run>/checkpoints/ppo_500000_steps.zip
        return f"{os.path.basename(os.path.dirname(folder))}_{stem}"
    if stem == "final_model":  # every train_ppo run saves this name: the run folder tells them apart
        return os.path.basename(folder) or stem
    return stem


def policy_labels(policies: Sequence[str]) -> dict[str, str]:
    """``label -> spec`` for policy specs, each ``spec`` or ``label=spec``; ``ValueError``
    if two policies would get one label (their rows, JSON entries and GIFs would collide)."""
    out: dict[str, str] = {}
    for item in policies:
        item = item.strip()
        label, sep, rest = item.partition("=")
        if sep and label and rest and not any(c in label for c in "/\\:"):
            spec = rest
        else:
            label, spec = _default_label(item), item
        if not label or any(c in label for c in "/\\\n|") or label.startswith("."):
            raise ValueError(f"policy label {label!r} (of {item!r}) is not a usable name")
        if label in out:
            raise ValueError(f"policies {out[label]!r} and {spec!r} would both be labelled {label!r}; "
                             f"name them apart with label=path, e.g. {label}_2={spec}")
        out[label] = spec
    if not out:
        raise ValueError("no policy given")
    return out


def evaluate(settings: dict[str, Any], policies: Sequence[str] | dict[str, str], seeds: Sequence[int],
             progress: Callable[[int, int, str], None] | None = None, fields: Sequence[int] | None = None,
             meta: dict[str, Any] | None = None) -> EvalResult:
    """Every policy on every seed; ``progress(done, total, label)`` after each episode.

    ``policies`` are specs (``paper``, ``runs/a/final_model.zip``, ``label=spec``) or a
    ``label -> spec`` dict; results are keyed by label (:func:`policy_labels`). With
    ``fields`` (one per seed) episode k runs on field ``fields[k]`` of the terrain bank
    or split, so every policy meets the same fields. ``meta`` is what the report names."""
    labels = dict(policies) if isinstance(policies, dict) else policy_labels(policies)
    if fields is not None and len(fields) != len(seeds):
        raise ValueError(f"evaluate: {len(fields)} fields for {len(seeds)} seeds; give one field per seed")
    pinned = [None] * len(seeds) if fields is None else [int(f) for f in fields]
    episodes: dict[str, list[dict[str, Any]]] = {}
    total, done = len(labels) * len(seeds), 0
    for label, spec in labels.items():
        episodes[label] = []
        for s, f in zip(seeds, pinned, strict=True):
            episodes[label].append(run_episode(settings, spec, s, field=f))
            done += 1
            if progress is not None:
                progress(done, total, f"{label} seed {s}" + ("" if f is None else f" field {f}"))
    add_scores(episodes, dict(meta or {}))
    return EvalResult(dict(settings), tuple(seeds), episodes, {p: summarise(e) for p, e in episodes.items()},
                      labels, None if fields is None else tuple(pinned), dict(meta or {}))


def add_scores(episodes: dict[str, list[dict[str, Any]]], meta: dict[str, Any]) -> None:
    """Each episode's normalised ``score`` (:func:`undulating_marl.envs.tasks.task_score`)
    where ``meta`` names a task and split with references; None elsewhere."""
    from undulating_marl.envs.tasks import ALL_TASKS, task_name, task_score

    name = meta.get("name")
    try:
        t = ALL_TASKS[task_name(name)] if isinstance(name, str) else None
    except ValueError:
        t = None
    key = t.score_measure[0] if t is not None else None
    for eps in episodes.values():
        for e in eps:
            e["score"] = task_score(t.name, meta.get("split"), e.get(key)) if t is not None else None


def default_policies(task: str | None = None) -> list[str]:
    """random, the paper's controller with and without tilt stabilisation, the
    ``lookahead``, ``safe_lookahead`` and ``safe`` variants, and the shipped PPO model when
    present and ``task`` is the one it was trained on (:data:`SHIPPED_MODEL_TASK`; None
    counts as that task): its observations fit no other task's."""
    pols = ["random", "paper_no_tilt", "paper", "lookahead", "safe_lookahead", "safe"]
    if os.path.exists(SHIPPED_MODEL) and task in (None, SHIPPED_MODEL_TASK):
        try:
            import stable_baselines3  # noqa: F401

            pols.append(SHIPPED_MODEL)
        except ImportError:
            pass
    return pols


def task_field_list(task: str, split: str, spec: str | None) -> list[int]:
    """The fields of ``evaluate --task`` from ``--fields``: None for every field of the
    task's range on ``split``, ``N`` for N of them spread evenly, ``a-b`` or ``a,b,c``
    for those indices of the split (each must lie in the task's range)."""
    from undulating_marl.envs.tasks import task_fields

    pool = [int(f) for f in task_fields(task, split)]
    if spec is None:
        return pool
    text = spec.strip()
    if text.isascii() and text.isdigit():
        count = int(text)
        if count < 1:
            raise ValueError(f"--fields {spec!r}: give at least one field")
        if count > len(pool):
            raise ValueError(f"--fields {spec!r}: task {task!r} has {len(pool)} fields on the {split} split; "
                             "give at most that many, or leave --fields out for all of them")
        return [int(f) for f in task_fields(task, split, count)]
    chosen: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        if not (lo.isascii() and lo.isdigit() and (not sep or (hi.isascii() and hi.isdigit()))):
            raise ValueError(f"--fields {spec!r}: expected N, a-b or a,b,c (field indices), got {part!r}")
        a = int(lo)
        b = int(hi) if sep else a
        if b < a:
            raise ValueError(f"--fields {spec!r}: the range {part!r} runs backwards")
        if b > pool[-1] or a < pool[0]:  # before the range is built: it may be huge
            raise ValueError(f"--fields {spec!r}: {part!r} leaves task {task!r}'s range on the {split} split "
                             f"({len(pool)} fields: {pool[0]}..{pool[-1]})")
        chosen += range(a, b + 1)
    outside = sorted(set(chosen) - set(pool))
    if outside:
        raise ValueError(f"--fields {spec!r}: field(s) {outside[:8]}{' ...' if len(outside) > 8 else ''} are not "
                         f"in task {task!r}'s range on the {split} split ({len(pool)} fields: {pool[0]}..{pool[-1]})")
    if len(set(chosen)) != len(chosen):
        raise ValueError(f"--fields {spec!r}: a field is given twice")
    return chosen


#: The PPO model trained by ``baselines/train_ppo.py`` with its defaults, if shipped.
SHIPPED_MODEL = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                             "baselines", "models", "ppo_gathering.zip")
#: The task the shipped model was trained on (its config.json: the former scenario ``gathering``).
SHIPPED_MODEL_TASK = "paper_gather"


def main(argv: list[str] | None = None) -> int:
    """``undulating-marl evaluate`` / ``python baselines/evaluate.py``."""
    import argparse
    import sys
    import time

    from undulating_marl.envs.scenarios import SCENARIO_ALIASES, scenario_task
    from undulating_marl.envs.settings import parse_settings
    from undulating_marl.envs.tasks import (
        ALL_TASKS,
        DEFAULT_TASK,
        PAPER_TASKS,
        TASKS,
        task_name,
        task_settings,
    )
    from undulating_marl.tools.plugins import add_import_argument, import_plugins
    from undulating_marl.tools.seeds import SEED_SETS

    ap = argparse.ArgumentParser(prog="undulating-marl evaluate",
                                 description="Compare policies on a task: on the pinned fields of a suite task's "
                                             "split, or on a fixed seed set of a paper task.",
                                 epilog=f"Warning: {TRUST_WARNING}.")
    ap.add_argument("--task", default=None,
                    help=f"a task (default {DEFAULT_TASK}). A suite task (" + ", ".join(t.id for t in TASKS.values())
                         + "): every policy meets the same pinned fields of --split, one episode per field, whose "
                         "seed is the field's index. A paper task (" + ", ".join(t.id for t in PAPER_TASKS.values())
                         + "): the paper's one field, one episode per seed of --seeds. The plain name takes this "
                         "release's version")
    ap.add_argument("--scenario", default=None, choices=sorted(SCENARIO_ALIASES),
                    help="deprecated (goes in 1.0): a former scenario, i.e. the paper task it is now ("
                         + ", ".join(f"{k} = {v}" for k, v in SCENARIO_ALIASES.items()) + ")")
    ap.add_argument("--split", default=None, choices=("train", "test", "real", "paper"),
                    help="with a suite task: the terrain split (test and real are held out; default test)")
    ap.add_argument("--fields", default=None,
                    help="with a suite task: N (N fields spread evenly over the task's range), a-b or a,b,c "
                         "(those field indices of the split, each in the task's range; one field k is k-k); "
                         "default: every field of the range")
    ap.add_argument("--policies", default=None,
                    help="comma-separated policies (default: random, paper_no_tilt, paper, lookahead, "
                         "safe_lookahead, safe and the shipped PPO model); a .zip path is an SB3 model, "
                         "rllib:<folder> an RLlib checkpoint, label=spec names a row")
    ap.add_argument("--model", action="append", default=[],
                    help="add a saved SB3 model (.zip, or label=path.zip), repeatable; load only models you trust")
    ap.add_argument("--stochastic", action="store_true",
                    help="evaluate every SB3 model twice: its deterministic action and actions sampled from its "
                         "distribution (a row <label>_stochastic; torch seeded with each episode's seed)")
    ap.add_argument("--full", action="store_true", help=f"the full seed set ({len(EVAL_SEEDS)} seeds) "
                    f"instead of the quick one ({len(QUICK_SEEDS)})")
    ap.add_argument("--seeds", default=None,
                    help="seeds: a set name (" + ", ".join(SEED_SETS) + "), NAME:K for its first K, a range "
                         "a-b, a comma-separated list of these and seeds, or a lone K for the first K of the "
                         "default set (see undulating_marl.tools.seeds)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a setting")
    ap.add_argument("--out", default="out/evaluation", help="output folder")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace report files already in --out (nothing else there is touched)")
    ap.add_argument("--no-gif", action="store_true", help="skip the per-policy GIFs")
    add_import_argument(ap)
    args = ap.parse_args(argv)
    try:
        import_plugins(args.imports)  # a user's terms, terrains and robot models, before the settings are read
        overrides = parse_settings(args.set)
        fields = None
        if args.task is not None and args.scenario is not None:
            raise ValueError("give --task or --scenario, not both")
        task = task_name(args.task if args.task is not None else
                         scenario_task(args.scenario, "--scenario") if args.scenario is not None else DEFAULT_TASK)
        t = ALL_TASKS[task]
        if t.terrain == "paper":
            for flag, given in (("--fields", args.fields is not None),
                                ("--split", args.split not in (None, "paper"))):
                if given:
                    raise ValueError(f"{flag} is for a suite task; {t.id} runs on the paper's one field, one "
                                     "episode per seed (--seeds, --full)")
            settings = task_settings(task, **overrides)
            default = EVAL_SEEDS if args.full else QUICK_SEEDS
            seeds = parse_seeds(args.seeds, EVAL_SEEDS) if args.seeds is not None else default
            split = None
        else:
            if args.seeds is not None or args.full:
                raise ValueError(f"on the suite task {t.id} the episodes are the fields (--fields): the episode on "
                                 "field f starts from seed f; --seeds and --full are for the paper tasks")
            split = args.split or "test"
            settings = task_settings(task, split, **overrides)
            fields = task_field_list(task, split, args.fields)
            seeds = list(fields)
        name = t.id
        specs = args.policies.split(",") if args.policies else default_policies(task)
        labels = policy_labels([*specs, *args.model])
        if args.stochastic:
            models = {k: v for k, v in labels.items() if v.endswith(".zip") and not v.startswith(STOCHASTIC)}
            if not models:
                raise ValueError("--stochastic samples the actions of SB3 models: give one (--model or a .zip policy)")
            for k, v in models.items():
                labels = policy_labels([*(f"{a}={b}" for a, b in labels.items()),
                                        f"{k}_stochastic={STOCHASTIC}{v}"])
        import undulating_marl as um

        probe = um.parallel_env(**settings)
        gifs = () if args.no_gif else tuple(labels)
        # every argument and output is checked before a model file is read: loading an SB3
        # .zip unpickles it, so nothing of an untrusted file runs for a command that fails anyway
        made = not os.path.exists(args.out)
        check_out_dir(args.out, report_paths(args.out, gifs, seeds[0]), args.overwrite)
        try:
            for spec in labels.values():
                make_policy(spec, probe)  # unknown names and mismatched models fail before any work
        except ValueError:
            if made and os.path.isdir(args.out) and not os.listdir(args.out):
                os.rmdir(args.out)  # leave no empty folder behind for a refused command
            raise
    except ValueError as exc:
        print(f"evaluate: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()

    def progress(done: int, total: int, label: str) -> None:
        bar = "#" * int(30 * done / total)
        print(f"\r[{bar:30s}] {done}/{total} episodes  {label:28s} {time.perf_counter() - t0:6.1f} s",
              end="" if done < total else "\n", flush=True)

    import shlex

    from undulating_marl.envs.gymnasium_env import PETTINGZOO_ID

    meta = {"name": name, "kind": "task", "split": split,
            "overrides": overrides, "version": um.__version__, "env_id": PETTINGZOO_ID,
            "command": "undulating-marl evaluate " + shlex.join(argv if argv is not None else sys.argv[1:])}
    result = evaluate(settings, labels, seeds, progress, fields=fields, meta=meta)
    title = f"Evaluation: task `{name}`" + (f", {split} split" if split else " (the paper's field)")
    paths = write_report(result, args.out, title, gifs, overwrite=args.overwrite)
    print(markdown_table(result, title))
    print("wrote " + ", ".join(sorted(paths.values())))
    print(f"total {time.perf_counter() - t0:.0f} s")
    return 0
