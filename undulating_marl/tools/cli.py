"""Command line: ``undulating-marl <command>`` (also ``python -m undulating_marl.tools.cli``).

``evaluate``
    The main job: compare policies on a task (by default ``paper_gather``, the paper's
    gathering, on a fixed seed set; a suite task on its pinned fields) and write
    tables, plots and GIFs (:mod:`undulating_marl.tools.evaluation`; ``--help`` for options).
``train``
    The PPO training baseline, ``baselines/train_ppo.py`` (needs the repository
    checkout and the ``training`` extra).
``train-rllib``
    Multi-agent PPO on Ray RLlib, ``baselines/train_rllib.py`` (the ``rllib`` extra).
``reproduce``
    The paper's Section 4 experiment, ``baselines/reproduce_paper.py``.
``check``
    The shipped test battery (:mod:`undulating_marl.tools.checks`) on the env built from
    ``--set key=value`` settings and ``--wrapper`` reward wrappers; exits 1 if a check
    failed::

        undulating-marl check --set kind=mission --set terrain=procedural \\
            --wrapper reweight:tilt=-2 --wrapper cost:collision,toppled --wrapper team
"""

from __future__ import annotations

import argparse
import json
import os
import runpy
import sys
from typing import Any

from undulating_marl.envs.settings import parse_settings

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run_baseline(script: str, argv: list[str]) -> int:
    """Run ``baselines/<script>`` of the repository checkout with ``argv``."""
    path = os.path.join(ROOT, "baselines", script)
    if not os.path.exists(path):
        print(f"undulating-marl: {script} ships with the repository (baselines/), not with the installed "
              "package; run it from a checkout", file=sys.stderr)
        return 2
    old = sys.argv
    sys.argv = [path, *argv]
    try:
        runpy.run_path(path, run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else (print(exc.code, file=sys.stderr) or 1)
    finally:
        sys.argv = old
    return 0


def build_wrappers(specs: list[str]):
    """A function env -> wrapped env from specs like ``reweight:tilt=-2,collision=-5``,
    ``cost`` / ``cost:collision,toppled`` and ``team`` / ``team:sum``, applied in order."""
    from undulating_marl.envs.wrappers import CostChannel, ReweightTerms, TeamReward

    steps = []
    for spec in specs:
        name, _, arg = spec.partition(":")
        if name == "reweight":
            pairs = [p for p in arg.split(",") if p]
            if not pairs:
                raise ValueError(f"--wrapper {spec!r}: reweight needs term=weight pairs, e.g. reweight:tilt=-2")
            try:
                weights = parse_settings(pairs)
            except ValueError as exc:
                raise ValueError(f"--wrapper {spec!r}: reweight expects term=weight pairs, e.g. reweight:tilt=-2") \
                    from exc
            if len(weights) != len(pairs):
                raise ValueError(f"--wrapper {spec!r}: a term is given twice")
            steps.append(lambda e, w=weights: ReweightTerms(e, w))
        elif name == "cost":
            terms = [t for t in arg.split(",") if t] or ["collision", "toppled"]
            if len(set(terms)) != len(terms):
                raise ValueError(f"--wrapper {spec!r}: a term is given twice")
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
    from undulating_marl.tools.checks import run_checks

    if json_path is not None:  # before the battery runs, not after
        from undulating_marl.tools.report import check_out_file

        check_out_file(json_path, "--json")
        if os.path.lexists(json_path):
            raise ValueError(f"--json {json_path!r} exists; not overwriting it")
    wrap = build_wrappers(wrappers)
    wrap(um.parallel_env(**settings))  # bad settings and wrapper arguments fail here, named

    def make_env(**kwargs: Any):
        return wrap(um.parallel_env(**{**settings, **kwargs}))

    print(f"checking parallel_env({settings}) with wrappers {wrappers or 'none'}", flush=True)
    report = run_checks(make_env, checks=only, steps=steps, progress=lambda m: print("  " + m, flush=True))
    print(report)
    if json_path:
        try:
            os.makedirs(os.path.dirname(os.path.abspath(json_path)), exist_ok=True)
            with open(json_path, "x") as f:
                json.dump({"settings": {k: repr(v) for k, v in settings.items()}, "wrappers": wrappers,
                           **report.as_dict()}, f, indent=2)
        except OSError as exc:  # the report above is printed; say why the file is not there
            raise ValueError(f"--json {json_path!r} could not be written ({exc.strerror or exc}); the report "
                             "is printed above") from exc
    return 0 if report.ok else 1


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"evaluate", "train", "train-rllib", "reproduce", "check"}
    if not argv or argv[0] not in commands:
        print("usage: undulating-marl {evaluate,train,train-rllib,reproduce,check} [options]   "
              "(--help after a command)",
              file=sys.stderr)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    command, rest = argv[0], argv[1:]
    if command == "evaluate":
        from undulating_marl.tools.evaluation import main as evaluate_main

        return evaluate_main(rest)
    if command == "train":
        return run_baseline("train_ppo.py", rest)
    if command == "train-rllib":
        return run_baseline("train_rllib.py", rest)
    if command == "reproduce":
        return run_baseline("reproduce_paper.py", rest)
    ap = argparse.ArgumentParser(prog="undulating-marl check", description="Run the env test battery on a config.")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="an EnvConfig setting (value read as JSON if it parses), repeatable")
    ap.add_argument("--wrapper", action="append", default=[], metavar="SPEC",
                    help="reweight:term=w,... | cost[:term,...] | team[:mean|sum], applied in order")
    ap.add_argument("--steps", type=int, default=20_000, help="robot-steps of the random_steps check")
    ap.add_argument("--only", default=None, help="comma-separated check names (default: all)")
    ap.add_argument("--json", default=None, help="also write the report to this JSON file (never overwritten)")
    from undulating_marl.tools.plugins import add_import_argument, import_plugins

    add_import_argument(ap)
    args = ap.parse_args(rest)
    try:
        import_plugins(args.imports)  # a user's reward terms, terrains or robot models, before the settings
        settings = parse_settings(args.set)
        return check(settings, args.wrapper, args.steps,
                     args.only.split(",") if args.only else None, args.json)
    except ValueError as exc:
        print(f"undulating-marl check: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
