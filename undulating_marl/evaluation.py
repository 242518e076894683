"""Evaluate policies on a fixed, named set of seeds and summarise with 95% intervals.

Each episode runs through the PettingZoo env (the interface a user's policy sees),
one env per seed, so a policy's numbers do not depend on what else was evaluated.

Policies by name (:func:`make_policy`): ``random``, the scripted variants
(``paper``, ``paper_no_tilt``, ``lookahead``, ``lookahead_pf``, ``safe_lookahead``; see
:mod:`undulating_marl.controller`),
or the path of a saved Stable-Baselines3 model (``.zip``; PPO unless written
``a2c:path.zip`` and so on), or ``rllib:<checkpoint folder>`` for an RLlib checkpoint
(:mod:`undulating_marl.rllib`). A model acts deterministically on each robot's own
observation.

Measures of one episode (:data:`MEASURES`), then every reward term's episode sum:

=========================  =========================================================
``success``                1 if the task was completed (gathering: formation reached;
                           mission: last waypoint passed)
``time_to_formation_s``    first time the mean follower distance to its slot was within
                           the tolerance (s); missing if never
``mission_time_s``         time at which the task was completed (s); missing if never
``mean_theta``             the paper's tilt, mean over steps and robots
``max_theta``              its maximum
``min_Q_m``                shortest distance between two robots over the episode (m)
``collision_steps``        steps with two robots closer than two body radii
``topples``                robots toppled by the end
``final_formation_error_m`` mean follower distance to its slot at the end, P / (n - 1)
``cross_track_m``          mission only: the leader's mean distance from the closed
                           polyline of waypoints while path following; missing otherwise
``return``                 sum over steps of the mean reward of the agents
``term/<name>``            sum over steps of the mean of each named reward term
=========================  =========================================================

Intervals are the t-distribution's 95% interval of the mean over seeds (episodes
where a measure is missing are left out of that measure, and the count is given).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from undulating_marl.policies import TRUST_WARNING, SB3Policy, make_policy
from undulating_marl.rewards import REWARD_TERMS
from undulating_marl.seeds import EVAL_SEEDS, QUICK_SEEDS, parse_seeds

__all__ = ["EVAL_SEEDS", "QUICK_SEEDS", "MEASURES", "make_policy", "SB3Policy", "run_episode",
           "evaluate", "summarise", "mean_ci", "policy_labels", "report_paths"]

MEASURES = ("success", "time_to_formation_s", "mission_time_s", "mean_theta", "max_theta", "min_Q_m",
            "collision_steps", "topples", "final_formation_error_m", "cross_track_m", "return")


def _cross_track(p: np.ndarray, waypoints: np.ndarray) -> float:
    """Distance from point p (2,) to the closed polyline through the waypoints."""
    a = waypoints
    b = np.roll(waypoints, -1, axis=0)
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    d = a + t[:, None] * ab - p
    return float(np.sqrt((d * d).sum(-1)).min())


def run_episode(settings: dict[str, Any], policy_spec: str, seed: int, render: bool = False,
                keep_positions: bool = False) -> dict[str, Any]:
    """One episode of ``policy_spec`` on ``parallel_env(**settings)`` from ``seed``.

    Returns the measures, the reward-term sums, traces of P, Q, mean theta, phase and
    waypoint per step, with ``keep_positions`` the robots' positions and headings
    (steps + 1, n, ...) from the start on, and with ``render`` the RGB frames."""
    import undulating_marl as um
    from undulating_marl.task import DONE, PATH_FOLLOWING

    env = um.parallel_env(render_mode="rgb_array" if render else None, **settings)
    policy = make_policy(policy_spec, env, seed=seed)
    obs, info = env.reset(seed=seed)
    w = env.world
    frames = [env.render()] if render else []
    P, Q, theta_trace, phases, wps = [], [], [], [], []
    positions = [w.robots.pos[0].astype(float).copy()] if keep_positions else []
    headings = [w.robots.psi[0].astype(float).copy()] if keep_positions else []
    thetas: list[float] = []
    ret = 0.0
    terms = dict.fromkeys(REWARD_TERMS, 0.0)
    collisions, done_step = 0, None
    cross: list[float] = []
    r2 = 2.0 * env.config.robot.body_radius
    for k in range(env.config.max_cycles):
        obs, rew, term, trunc, info = env.step(policy(obs))
        m = w.measures()
        P.append(float(m["P"][0]))
        Q.append(float(m["Q"][0]))
        acted = list(info)
        th = [info[a]["reward_terms"]["tilt"] for a in acted]
        thetas.extend(th)
        theta_trace.append(float(np.mean(th)) if th else math.nan)
        if acted:
            ret += float(np.mean([rew[a] for a in acted]))
            for t in REWARD_TERMS:
                terms[t] += float(np.mean([info[a]["reward_terms"][t] for a in acted]))
        collisions += int(Q[-1] < r2)
        phases.append(int(w.task.phase[0]))
        wps.append(int(w.task.waypoint[0]))
        if keep_positions:
            positions.append(w.robots.pos[0].astype(float).copy())
            headings.append(w.robots.psi[0].astype(float).copy())
        if w.task_cfg.kind == "mission" and int(w.task.phase[0]) == PATH_FOLLOWING:
            cross.append(_cross_track(w.robots.pos[0, 0].astype(float), w.task_cfg.waypoints))
        if done_step is None and int(w.task.phase[0]) == DONE:
            done_step = k + 1
        if render:
            frames.append(env.render())
        if not env.agents:
            break
    env.close()
    dt = env.config.dt
    stf = int(w.task.steps_to_formation[0])
    n_f = max(env.config.n_robots - 1, 1)
    out = {
        "policy": policy_spec, "seed": seed, "steps": len(P),
        "success": float(int(w.task.phase[0]) == DONE),
        "time_to_formation_s": stf * dt if stf >= 0 else None,
        "mission_time_s": done_step * dt if done_step is not None else None,
        "mean_theta": float(np.mean(thetas)) if thetas else None,
        "max_theta": float(np.max(thetas)) if thetas else None,
        "min_Q_m": float(np.min(Q)) if Q else None,
        "collision_steps": float(collisions),
        "topples": float(w.robots.toppled[0].sum()),
        "final_formation_error_m": P[-1] / n_f if P else None,
        "cross_track_m": float(np.mean(cross)) if cross else None,
        "return": ret,
        **{f"term/{t}": v for t, v in terms.items()},
        "trace": {"P": P, "Q": Q, "theta": theta_trace, "phase": phases, "waypoint": wps},
    }
    if keep_positions:
        out["positions"] = np.array(positions)
        out["headings"] = np.array(headings)
    if render:
        out["frames"] = frames
    return out


def mean_ci(values: Sequence[float | None]) -> dict[str, float | int]:
    """Mean, 95% t-interval half-width, and count of the non-missing values."""
    a = np.asarray([v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))],
                   dtype=float)
    n = len(a)
    if n == 0:
        return {"mean": math.nan, "ci95": math.nan, "n": 0}
    if n == 1:
        return {"mean": float(a[0]), "ci95": math.nan, "n": 1}
    from scipy.stats import t

    half = float(t.ppf(0.975, n - 1) * a.std(ddof=1) / math.sqrt(n))
    return {"mean": float(a.mean()), "ci95": half, "n": n}


def summarise(episodes: list[dict[str, Any]]) -> dict[str, dict[str, float | int]]:
    keys = [*MEASURES, *(f"term/{t}" for t in REWARD_TERMS)]
    return {k: mean_ci([e[k] for e in episodes]) for k in keys}


@dataclasses.dataclass
class EvalResult:
    settings: dict[str, Any]
    seeds: tuple[int, ...]
    episodes: dict[str, list[dict[str, Any]]]
    summary: dict[str, dict[str, dict[str, float | int]]]
    specs: dict[str, str] = dataclasses.field(default_factory=dict)
    """label -> policy spec (the keys of ``episodes`` and ``summary`` are labels)."""


def _default_label(spec: str) -> str:
    """Row label of a policy spec: its name, a model file's name without ``.zip`` (its
    run folder's name for ``final_model.zip``, run folder and name for a checkpoint),
    ``rllib_<folder>`` for an RLlib checkpoint."""
    if spec.startswith("rllib:"):
        return "rllib_" + os.path.basename(os.path.normpath(spec[len("rllib:"):]))
    if not spec.endswith(".zip"):
        return spec
    algo, sep, path = spec.partition(":")
    if sep and not os.path.exists(spec):
        spec = path
    path = os.path.normpath(os.path.abspath(spec))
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
             progress: Callable[[int, int, str], None] | None = None) -> EvalResult:
    """Every policy on every seed; ``progress(done, total, label)`` after each episode.

    ``policies`` are specs (``paper``, ``runs/a/final_model.zip``, ``label=spec``) or a
    ``label -> spec`` dict; results are keyed by label (:func:`policy_labels`)."""
    labels = dict(policies) if isinstance(policies, dict) else policy_labels(policies)
    episodes: dict[str, list[dict[str, Any]]] = {}
    total, done = len(labels) * len(seeds), 0
    for label, spec in labels.items():
        episodes[label] = []
        for s in seeds:
            episodes[label].append(run_episode(settings, spec, s))
            done += 1
            if progress is not None:
                progress(done, total, f"{label} seed {s}")
    return EvalResult(dict(settings), tuple(seeds), episodes, {p: summarise(e) for p, e in episodes.items()},
                      labels)


# ---------------------------------------------------------------------- report
#: Columns of the Markdown table: (measure, header, format).
TABLE = (("success", "success", "{:.2f}"), ("time_to_formation_s", "time to formation (s)", "{:.1f}"),
         ("mission_time_s", "mission time (s)", "{:.1f}"), ("mean_theta", "mean theta", "{:.4f}"),
         ("max_theta", "max theta", "{:.3f}"), ("min_Q_m", "min Q (m)", "{:.2f}"),
         ("collision_steps", "collision steps", "{:.1f}"), ("topples", "topples", "{:.2f}"),
         ("final_formation_error_m", "final formation error (m)", "{:.2f}"),
         ("cross_track_m", "leader cross-track (m)", "{:.2f}"), ("return", "return", "{:.1f}"))


def format_stat(stat: dict[str, Any], fmt: str, n_total: int) -> str:
    """``mean ± ci95`` of a :func:`mean_ci` result, with ``(n=k)`` when values are missing."""
    if stat["n"] == 0:
        return "-"
    text = fmt.format(stat["mean"])
    if not math.isnan(stat["ci95"]):
        text += " ± " + fmt.format(stat["ci95"])
    if stat["n"] < n_total:
        text += f" (n={stat['n']})"
    return text


def _seed_text(seeds: Sequence[int]) -> str:
    if list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}"
    return ", ".join(map(str, seeds[:12])) + (", ..." if len(seeds) > 12 else "")


def markdown_table(result: EvalResult, title: str) -> str:
    n = len(result.seeds)
    cols = [c for c in TABLE if any(result.summary[p][c[0]]["n"] for p in result.summary)]
    lines = [f"# {title}", "",
             f"{n} seeds ({_seed_text(result.seeds)}); mean ± 95% t-interval over seeds; "
             "(n=k): the measure exists in k episodes only.", "",
             "| policy | " + " | ".join(c[1] for c in cols) + " |", "|---|" + "---:|" * len(cols)]
    for p, summ in result.summary.items():
        lines.append(f"| {p} | " + " | ".join(format_stat(summ[c[0]], c[2], n) for c in cols) + " |")
    lines += ["", "Reward terms (episode sums, mean over agents):", "",
              "| policy | " + " | ".join(REWARD_TERMS) + " |", "|---|" + "---:|" * len(REWARD_TERMS)]
    for p, summ in result.summary.items():
        lines.append(f"| {p} | " + " | ".join(format_stat(summ[f"term/{t}"], "{:.2f}", n)
                                                      for t in REWARD_TERMS) + " |")
    return "\n".join(lines) + "\n"


#: The files :func:`write_report` writes besides the GIFs, by kind.
REPORT_FILES = {"markdown": "results.md", "json": "results.json", "csv": "episodes.csv",
                "marl_eval": "marl_eval.json", "measures_plot": "measures.png", "traces_plot": "traces.png"}


def gif_name(label: str, seed: int) -> str:
    return f"episode_{label}_seed{seed}.gif"


def report_paths(out: str, gif_labels: Sequence[str] = (), gif_seed: int | None = None) -> list[str]:
    """Every path :func:`write_report` would write into ``out``."""
    paths = [os.path.join(out, name) for name in REPORT_FILES.values()]
    if gif_labels:
        paths += [os.path.join(out, gif_name(lab, gif_seed)) for lab in gif_labels]
    return paths


def check_out_dir(out: str, planned: Sequence[str], overwrite: bool) -> None:
    """Fail before any work if ``out`` cannot take the report: it is a file, cannot be
    made or written, or (without ``overwrite``) already holds a file of ``planned``."""
    if os.path.exists(out) and not os.path.isdir(out):
        raise ValueError(f"--out {out!r} is a file, not a folder")
    if not overwrite:
        clash = [p for p in planned if os.path.lexists(p)]
        if clash:
            raise ValueError(f"{out} already holds {', '.join(os.path.basename(c) for c in clash)}; pass "
                             "--overwrite to replace them or choose another --out")
    try:
        os.makedirs(out, exist_ok=True)
        import tempfile

        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise ValueError(f"--out {out!r} cannot be written: {exc.strerror or exc}") from exc
    dirs = [p for p in planned if os.path.isdir(p)]
    if dirs:
        raise ValueError(f"{dirs[0]!r} is a folder where the report writes a file")


def write_report(result: EvalResult, out: str, title: str, gif_policies: Sequence[str] = (),
                 gif_seed: int | None = None, overwrite: bool = False) -> dict[str, str]:
    """Markdown, JSON, CSV and marl-eval-style JSON tables, plots and a GIF per label of
    ``gif_policies`` into ``out``. Refuses (``ValueError``, before writing anything) if
    one of those files exists, unless ``overwrite``. Returns the written paths by kind."""
    import csv
    import json

    seed = result.seeds[0] if gif_seed is None else gif_seed
    unknown = [g for g in gif_policies if g not in result.episodes]
    if unknown:
        raise ValueError(f"GIFs asked for {unknown}, which are not labels of this result ({list(result.episodes)})")
    check_out_dir(out, report_paths(out, gif_policies, seed), overwrite)
    paths: dict[str, str] = {k: os.path.join(out, v) for k, v in REPORT_FILES.items()}
    table = markdown_table(result, title)
    with open(paths["markdown"], "w") as f:
        f.write(table)
    slim = {p: [{k: v for k, v in e.items() if k not in ("trace", "frames", "positions", "headings")}
                for e in eps]
            for p, eps in result.episodes.items()}
    with open(paths["json"], "w") as f:
        json.dump({"settings": {k: repr(v) if not isinstance(v, int | float | str | bool | None) else v
                                for k, v in result.settings.items()},
                   "seeds": list(result.seeds), "policies": result.specs, "summary": result.summary,
                   "episodes": slim}, f, indent=1)
    keys = ["policy", "seed", "steps", *MEASURES, *(f"term/{t}" for t in REWARD_TERMS)]
    with open(paths["csv"], "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(keys)
        for label, eps in slim.items():
            for e in eps:
                wr.writerow([label if k == "policy" else ("" if e[k] is None else e[k]) for k in keys])
    # marl-eval's raw layout: env -> task -> algorithm -> run -> {"absolute_metrics": ...}
    task = str(result.settings.get("task", "gathering"))
    marl = {"undulating_marl": {task: {p: {
        f"seed_{e['seed']}": {"absolute_metrics": {
            k.replace("/", "_"): [float(e[k])] for k in keys[3:] if e[k] is not None}}
        for e in eps} for p, eps in slim.items()}}}
    with open(paths["marl_eval"], "w") as f:
        json.dump(marl, f, indent=1)
    try:
        _plots(result, out)
    except ImportError as exc:
        print(f"no plots: {exc} (pip install 'undulating_marl[render]')")
        del paths["measures_plot"], paths["traces_plot"]
    for label in gif_policies:
        from undulating_marl.rendering import save_video

        ep = run_episode(result.settings, result.specs.get(label, label), seed, render=True)
        paths[f"gif_{label}"] = save_video(ep["frames"][::2], os.path.join(out, gif_name(label, seed)), fps=8,
                                           overwrite=overwrite)
    return paths


def _plots(result: EvalResult, out: str) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = {}
    main = [("success", "success rate"), ("time_to_formation_s", "time to formation (s)"),
            ("mean_theta", "mean theta"), ("min_Q_m", "min Q (m)"), ("collision_steps", "collision steps"),
            ("final_formation_error_m", "final formation error (m)")]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5))
    names = list(result.summary)
    for ax, (key, label) in zip(axes.ravel(), main, strict=True):
        means = [result.summary[p][key]["mean"] for p in names]
        errs = [result.summary[p][key]["ci95"] for p in names]
        errs = [0.0 if math.isnan(e) else e for e in errs]
        ax.bar(range(len(names)), means, yerr=errs, capsize=3, color=[f"C{i}" for i in range(len(names))])
        ax.set_xticks(range(len(names)), [p for p in names], rotation=25, ha="right", fontsize=8)
        ax.set_title(label, fontsize=9)
    fig.suptitle(f"{len(result.seeds)} seeds, mean and 95% interval", fontsize=10)
    fig.tight_layout()
    paths["measures_plot"] = os.path.join(out, REPORT_FILES["measures_plot"])
    fig.savefig(paths["measures_plot"], dpi=100)
    plt.close(fig)

    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    dt = float(result.settings.get("dt", 1.2))
    for i, p in enumerate(names):
        tr = result.episodes[p][0]["trace"]
        t = np.arange(1, len(tr["P"]) + 1) * dt
        a1.plot(t, tr["P"], color=f"C{i}", label=p)
        a2.plot(t, tr["Q"], color=f"C{i}")
        a3.plot(t, tr["theta"], color=f"C{i}")
    a1.set_ylabel("P(k): formation error (m)")
    a2.set_ylabel("Q(k): shortest distance (m)")
    a2.axhline(2.0, color="r", lw=0.8, ls="--")
    a3.set_ylabel("mean theta")
    a3.set_xlabel("time (s)")
    a1.legend(fontsize=8)
    a1.set_title(f"seed {result.seeds[0]}", fontsize=9)
    fig.tight_layout()
    paths["traces_plot"] = os.path.join(out, REPORT_FILES["traces_plot"])
    fig.savefig(paths["traces_plot"], dpi=100)
    plt.close(fig)
    return paths


def default_policies() -> list[str]:
    """random, the paper's controller with and without tilt stabilisation, the
    ``lookahead`` and ``safe_lookahead`` variants, and the shipped PPO model when present."""
    pols = ["random", "paper_no_tilt", "paper", "lookahead", "safe_lookahead"]
    if os.path.exists(SHIPPED_MODEL):
        try:
            import stable_baselines3  # noqa: F401

            pols.append(SHIPPED_MODEL)
        except ImportError:
            pass
    return pols


#: The PPO model trained by ``baselines/train_ppo.py`` with its defaults, if shipped.
SHIPPED_MODEL = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                             "baselines", "models", "ppo_gathering.zip")


def main(argv: list[str] | None = None) -> int:
    """``undulating-marl evaluate`` / ``python baselines/evaluate.py``."""
    import argparse
    import sys
    import time

    from undulating_marl.scenarios import DEFAULT_SCENARIO, SCENARIOS, parse_settings, scenario_settings
    from undulating_marl.seeds import SEED_SETS

    ap = argparse.ArgumentParser(prog="undulating-marl evaluate",
                                 description="Compare policies on a fixed seed set of a named scenario.",
                                 epilog=f"Warning: {TRUST_WARNING}.")
    ap.add_argument("--scenario", default=DEFAULT_SCENARIO, choices=sorted(SCENARIOS))
    ap.add_argument("--policies", default=None,
                    help="comma-separated policies (default: random, paper_no_tilt, paper, lookahead, "
                         "safe_lookahead and the shipped PPO model); a .zip path is an SB3 model, "
                         "rllib:<folder> an RLlib checkpoint, label=spec names a row")
    ap.add_argument("--model", action="append", default=[],
                    help="add a saved SB3 model (.zip, or label=path.zip), repeatable; load only models you trust")
    ap.add_argument("--full", action="store_true", help=f"the full seed set ({len(EVAL_SEEDS)} seeds) "
                    f"instead of the quick one ({len(QUICK_SEEDS)})")
    ap.add_argument("--seeds", default=None,
                    help="seeds: a set name (" + ", ".join(SEED_SETS) + "), NAME:K for its first K, a range "
                         "a-b, a comma-separated list of these and seeds, or a lone K for the first K of the "
                         "default set (see undulating_marl.seeds)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a setting")
    ap.add_argument("--out", default="out/evaluation", help="output folder")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace report files already in --out (nothing else there is touched)")
    ap.add_argument("--no-gif", action="store_true", help="skip the per-policy GIFs")
    args = ap.parse_args(argv)
    try:
        settings = scenario_settings(args.scenario, **parse_settings(args.set))
        specs = args.policies.split(",") if args.policies else default_policies()
        labels = policy_labels([*specs, *args.model])
        default = EVAL_SEEDS if args.full else QUICK_SEEDS
        seeds = parse_seeds(args.seeds, EVAL_SEEDS) if args.seeds is not None else default
        import undulating_marl as um

        probe = um.parallel_env(**settings)
        for spec in labels.values():
            make_policy(spec, probe)  # unknown names and mismatched models fail before any work
        gifs = () if args.no_gif else tuple(labels)
        check_out_dir(args.out, report_paths(args.out, gifs, seeds[0]), args.overwrite)
    except ValueError as exc:
        print(f"evaluate: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()

    def progress(done: int, total: int, label: str) -> None:
        bar = "#" * int(30 * done / total)
        print(f"\r[{bar:30s}] {done}/{total} episodes  {label:28s} {time.perf_counter() - t0:6.1f} s",
              end="" if done < total else "\n", flush=True)

    result = evaluate(settings, labels, seeds, progress)
    title = f"Evaluation: scenario `{args.scenario}`"
    paths = write_report(result, args.out, title, gifs, overwrite=args.overwrite)
    print(markdown_table(result, title))
    print("wrote " + ", ".join(sorted(paths.values())))
    print(f"total {time.perf_counter() - t0:.0f} s")
    return 0
