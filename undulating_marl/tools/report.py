"""Reports of an evaluation: Markdown, JSON, CSV and marl-eval tables, plots and GIFs.

The figures (each as PNG and PDF) name the task and split (a paper task: its field) and the
episodes (:func:`figure_heading`): ``measures`` has a bar per policy with its 95%
interval, ``traces`` the median and interquartile band of P(k), Q(k) and the mean tilt
over every episode (:func:`~undulating_marl.tools.measures.trace_band`). The GIFs
(:func:`write_gif`) are cropped to the team, with a scale bar and the tilt colour bar.

:func:`write_report` writes them into a folder and refuses, before writing anything,
to replace a file that is already there unless asked (:func:`check_out_dir`, which the
command lines also call before the first episode).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from undulating_marl.tools.measures import MEASURES, TRACES, EvalResult, run_episode, trace_bands

__all__ = ["TABLE", "REPORT_FILES", "PLOT_FILES", "format_stat", "markdown_table", "gif_name", "report_paths", "check_out_dir", "check_out_path",
           "check_out_file", "figure_heading", "write_report", "write_gif"]

#: Columns of the Markdown table: (measure, header, format).
TABLE = (("success", "success", "{:.2f}"), ("score", "score", "{:.2f}"), ("time_to_formation_s", "time to formation (s)", "{:.1f}"),
         ("mission_time_s", "mission time (s)", "{:.1f}"), ("mean_theta", "mean theta", "{:.4f}"),
         ("max_theta", "max theta", "{:.3f}"), ("min_Q_m", "min Q (m)", "{:.2f}"),
         ("collision_steps", "collision steps", "{:.1f}"), ("topples", "topples", "{:.2f}"),
         ("final_formation_error_m", "final formation error (m)", "{:.2f}"),
         ("waypoints_passed", "waypoints passed", "{:.1f}"),
         ("cross_track_m", "leader cross-track (m)", "{:.2f}"), ("return", "return", "{:.1f}"))


def format_stat(stat: dict[str, Any], fmt: str, n_total: int) -> str:
    """``mean ± ci95`` of a :func:`~undulating_marl.tools.stats.mean_ci` result (``mean [low,
    high]`` where it has a Wilson interval), with ``(n=k)`` when values are missing."""
    if stat["n"] == 0:
        return "-"
    text = fmt.format(stat["mean"])
    if "low" in stat:  # a proportion: its Wilson interval
        text += f" [{fmt.format(stat['low'])}, {fmt.format(stat['high'])}]"
    elif not math.isnan(stat["ci95"]):
        text += " ± " + fmt.format(stat["ci95"])
    if stat["n"] < n_total:
        text += f" (n={stat['n']})"
    return text


def _seed_text(seeds: Sequence[int]) -> str:
    if list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}"
    return ", ".join(map(str, seeds[:12])) + (", ..." if len(seeds) > 12 else "")


def _about(result: EvalResult) -> list[str]:
    """The lines that say what was evaluated, for whoever reproduces it."""
    m = result.meta
    if not m:
        return []
    what = f"{m.get('kind', 'task')} `{m.get('name')}`" + (f", {m['split']} split" if m.get("split") else
                                                           ", the paper's field (seeds draw the starts)")
    over = ", ".join(f"`{k}={v!r}`" for k, v in (m.get("overrides") or {}).items()) or "none"
    lines = [f"- what: {what}; env `{m.get('env_id')}`, undulating_marl {m.get('version')}",
             f"- overrides: {over}"]
    if result.fields is not None:
        lines.append(f"- fields: {len(result.fields)} ({_seed_text(result.fields)}), one episode each, "
                     "pinned: every policy meets the same fields; the episode on field f starts from seed f")
    if any(e.get("score") is not None for eps in result.episodes.values() for e in eps):
        from undulating_marl.envs.tasks import ALL_TASKS, score_refs, task_name

        t = ALL_TASKS[task_name(m["name"])]
        ref = score_refs()[t.id][m["split"]]
        key = t.score_measure[0]
        lines.append(f"- score: the task's normalised score, 0 at the random policy's mean {key} "
                     f"({ref['random']:.3g}) and 1 at the best scripted policy's (`{ref['scripted_policy']}`, "
                     f"{ref['scripted']:.3g}) on the task's {ref['fields']} {m['split']} fields "
                     "(undulating_marl.envs.tasks.task_score)")
    if any(spec.startswith("stochastic:") for spec in result.specs.values()):
        lines.append("- policies: an SB3 model's row is its deterministic action (the mean); a `_stochastic` row "
                     "samples from its distribution, torch seeded with each episode's seed")
    if m.get("command"):
        lines.append(f"- command: `{m['command']}`")
    return [*lines, ""]


def markdown_table(result: EvalResult, title: str) -> str:
    n = len(result.seeds)
    cols = [c for c in TABLE if any(result.summary[p][c[0]]["n"] for p in result.summary)]
    unit = "episodes" if result.fields is not None else "seeds"
    terms = result.term_names
    lines = [f"# {title}", "", *_about(result),
             f"{n} {unit} ({_seed_text(result.seeds)}); mean ± 95% t-interval over {unit}, success: rate "
             "[95% Wilson interval]; (n=k): the measure exists in k episodes only.", "",
             "| policy | " + " | ".join(c[1] for c in cols) + " |", "|---|" + "---:|" * len(cols)]
    for p, summ in result.summary.items():
        lines.append(f"| {p} | " + " | ".join(format_stat(summ[c[0]], c[2], n) for c in cols) + " |")
    lines += ["", "Reward terms (episode sums, mean over agents):", "",
              "| policy | " + " | ".join(terms) + " |", "|---|" + "---:|" * len(terms)]
    for p, summ in result.summary.items():
        lines.append(f"| {p} | " + " | ".join(format_stat(summ[f"term/{t}"], "{:.2f}", n)
                                                      for t in terms) + " |")
    return "\n".join(lines) + "\n"


#: The files :func:`write_report` writes besides the GIFs, by kind: each figure as PNG
#: and as PDF (vector, for a paper).
REPORT_FILES = {"markdown": "results.md", "json": "results.json", "csv": "episodes.csv",
                "marl_eval": "marl_eval.json", "measures_plot": "measures.png", "measures_pdf": "measures.pdf",
                "traces_plot": "traces.png", "traces_pdf": "traces.pdf"}
#: The kinds of :data:`REPORT_FILES` that are figures (left out where matplotlib is missing).
PLOT_FILES = ("measures_plot", "measures_pdf", "traces_plot", "traces_pdf")


def _what(result: EvalResult, title: str | None = None) -> str:
    m = result.meta
    if m.get("name"):
        return f"{m.get('kind', 'task')} {m['name']}" + (f", {m['split']} split" if m.get("split") else ", the paper's field")
    return (title or "evaluation").replace("`", "")


def figure_heading(result: EvalResult, title: str | None = None) -> str:
    """What every figure of a report names: the task and split (a paper task: its field) and the
    episodes, e.g. ``task gather_steep-v1, test split: 4 episodes per policy on pinned
    fields 0, 9, 18, 27``. Without ``result.meta`` (an ``evaluate`` from Python) the
    ``title`` stands for the task."""
    what = _what(result, title)
    n = len(result.seeds)
    if result.fields is not None:
        return f"{what}: {n} episode{'s' * (n != 1)} per policy on pinned fields {_seed_text(result.fields)}"
    return f"{what}: {n} episode{'s' * (n != 1)} per policy, seeds {_seed_text(result.seeds)}"


def gif_name(label: str, seed: int) -> str:
    return f"episode_{label}_seed{seed}.gif"


def report_paths(out: str, gif_labels: Sequence[str] = (), gif_seed: int | None = None) -> list[str]:
    """Every path :func:`write_report` would write into ``out``."""
    paths = [os.path.join(out, name) for name in REPORT_FILES.values()]
    if gif_labels:
        paths += [os.path.join(out, gif_name(lab, gif_seed)) for lab in gif_labels]
    return paths


def check_out_path(out: str, flag: str = "--out") -> None:
    """Fail (``ValueError`` naming ``flag``) if ``out`` cannot become a folder to write
    in: it is a file, lies under a file, or its nearest existing folder is not writable.
    Nothing is created."""
    if not out:
        raise ValueError(f"{flag} must name a folder, got an empty path")
    if os.path.exists(out) and not os.path.isdir(out):
        raise ValueError(f"{flag} {out!r} is a file, not a folder")
    path = os.path.abspath(out)
    while not os.path.exists(path):
        parent = os.path.dirname(path)
        if parent == path:
            break
        path = parent
    if not os.path.isdir(path):
        raise ValueError(f"{flag} {out!r} lies under the file {path!r}, so no folder can be made there")
    if not os.access(path, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {out!r} cannot be written: {path!r} is not writable")


def check_out_file(path: str, flag: str) -> None:
    """Fail (``ValueError`` naming ``flag``) if ``path`` cannot become a file to write: it
    is empty or a folder (or ends in a separator), lies under a file, or the nearest
    existing folder above it is not writable. Nothing is created."""
    if not path or path.endswith(("/", os.sep)) or os.path.isdir(path):
        raise ValueError(f"{flag} {path!r} is a folder, not a file to write")
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise ValueError(f"{flag} {path!r} lies under the file {folder!r}, so it cannot be written")
    check_out_path(folder, f"{flag}'s folder")


def check_out_dir(out: str, planned: Sequence[str], overwrite: bool) -> None:
    """Fail before any work if ``out`` cannot take the report: it is a file, cannot be
    made or written, or (without ``overwrite``) already holds a file of ``planned``."""
    check_out_path(out)
    links = [p for p in planned if os.path.islink(p)]
    if links:  # --overwrite would write through it, outside --out
        raise ValueError(f"{links[0]!r} is a symbolic link; the report does not write through links (remove it)")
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
                   "seeds": list(result.seeds), "fields": None if result.fields is None else list(result.fields),
                   "meta": result.meta, "policies": result.specs, "summary": result.summary,
                   "episodes": slim}, f, indent=1, default=repr)
    keys = ["policy", "seed", "field", "steps", *MEASURES, "score", *(f"term/{t}" for t in result.term_names)]
    with open(paths["csv"], "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(keys)
        for label, eps in slim.items():
            for e in eps:
                wr.writerow([label if k == "policy" else ("" if e.get(k) is None else e[k]) for k in keys])
    # marl-eval's raw layout: env -> task -> algorithm -> run -> {"absolute_metrics": {metric: [one value per
    # evaluation episode]}}. Runs are training runs: a policy evaluated here is one run ("seed_0"), and its
    # episodes are the entries of each list (a measure missing in an episode is left out of that list).
    task = str(result.meta.get("name") or result.settings.get("kind", "gathering"))
    metrics = keys[4:]
    marl = {"undulating_marl": {task: {p: {"seed_0": {"absolute_metrics": {
        k.replace("/", "_"): [float(e[k]) for e in eps if e.get(k) is not None] for k in metrics}}}
        for p, eps in slim.items()}}}
    with open(paths["marl_eval"], "w") as f:
        json.dump(marl, f, indent=1)
    try:
        _plots(result, out, title)
    except ImportError as exc:
        print(f"no plots: {exc} (pip install 'undulating_marl[render]')")
        for kind in PLOT_FILES:
            del paths[kind]
    for label in gif_policies:
        paths[f"gif_{label}"] = write_gif(result, label, seed, os.path.join(out, gif_name(label, seed)),
                                          overwrite=overwrite)
    return paths


def write_gif(result: EvalResult, label: str, seed: int, path: str, overwrite: bool = False,
              every: int = 2, size: int = 512) -> str:
    """The GIF of policy ``label`` of ``result`` on ``seed`` (on the seed's pinned field
    for a task): cropped to the team and with a legend.

    The episode runs twice, the same both times (one seed, one episode): first without
    drawing, to find the window that holds every robot over the whole episode
    (:func:`~undulating_marl.envs.rendering.team_view`), then drawn in that window with
    the legend strip (scale bar, tilt colour bar, what was run); every ``every``-th frame
    and the last go into the GIF (8 frames a second)."""
    import undulating_marl as um
    from undulating_marl.envs.rendering import Renderer, save_video, team_view

    spec = result.specs.get(label, label)
    field = None
    if result.fields is not None and seed in result.seeds:
        field = result.fields[result.seeds.index(seed)]
    first = run_episode(result.settings, spec, seed, keep_positions=True, field=field)
    env = um.parallel_env(**result.settings)  # the terrain of that episode, for its bounds
    env.reset(seed=seed, options=None if field is None else {"field": field})
    bounds = env.world.terrain.bounds
    env.close()
    where = f"seed {seed}" + ("" if first.get("field") is None else f", field {first['field']}")
    title = f"{label}  |  {_what(result) + ', ' if result.meta.get('name') else ''}{where}"
    view = team_view(first["positions"], bounds)
    ep = run_episode(result.settings, spec, seed, render=True, field=field,
                     render_options={"view": view, "legend": True, "title": title, "size": size})
    frames = ep["frames"]
    keep = frames[::every] + ([frames[-1]] if (len(frames) - 1) % every else [])
    return save_video(keep, path, fps=8, overwrite=overwrite, keep_colors=Renderer.legend_colors())


def _save(fig: Any, png: str, pdf: str) -> None:
    """A figure as PNG and as PDF (TrueType fonts, no creation date: the same run gives
    the same bytes)."""
    import matplotlib

    fig.savefig(png, dpi=100)
    with matplotlib.rc_context({"pdf.fonttype": 42}):
        fig.savefig(pdf, metadata={"CreationDate": None})


def _plots(result: EvalResult, out: str, title: str | None = None) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = {k: os.path.join(out, REPORT_FILES[k]) for k in PLOT_FILES}
    heading = figure_heading(result, title)
    main = [("success", "success rate"), ("time_to_formation_s", "time to formation (s)"),
            ("mean_theta", "mean theta"), ("min_Q_m", "min Q (m)"), ("collision_steps", "collision steps"),
            ("final_formation_error_m", "final formation error (m)")]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.8))
    names = list(result.summary)
    for ax, (key, label) in zip(axes.ravel(), main, strict=True):
        means = [result.summary[p][key]["mean"] for p in names]
        if key == "success":  # the Wilson interval, which is not symmetric: (2, policies) below and above
            m = np.asarray(means, dtype=float)
            lo, hi = (np.array([result.summary[p][key][b] for p in names]) for b in ("low", "high"))
            errs: Any = np.nan_to_num(np.clip([m - lo, hi - m], 0.0, None))
        else:
            errs = [result.summary[p][key]["ci95"] for p in names]
            errs = [0.0 if math.isnan(e) else e for e in errs]
        ax.bar(range(len(names)), means, yerr=errs, capsize=3, color=[f"C{i}" for i in range(len(names))])
        ax.set_xticks(range(len(names)), [p for p in names], rotation=25, ha="right", fontsize=8)
        ax.set_title(label + (" (95% Wilson interval)" if key == "success" else ""), fontsize=9)
    fig.suptitle(f"{heading}\nmean and 95% t-interval over episodes; success: rate and 95% Wilson interval",
                 fontsize=10)
    fig.tight_layout()
    _save(fig, paths["measures_plot"], paths["measures_pdf"])
    plt.close(fig)

    fig, (a1, a2, a3, a4) = plt.subplots(4, 1, figsize=(7, 10), sharex=True,
                                         gridspec_kw={"height_ratios": (3, 3, 3, 1.6)})
    dt = float(result.settings.get("dt", 1.2))
    bands = {key: trace_bands(result, key) for key in TRACES}
    for i, p in enumerate(names):
        for ax, key in ((a1, "P"), (a2, "Q"), (a3, "theta")):
            b = bands[key][p]
            t = b["step"] * dt
            ax.fill_between(t, b["low"], b["high"], color=f"C{i}", alpha=0.18, lw=0)
            ax.plot(t, b["median"], color=f"C{i}", lw=1.3, label=p if key == "P" else None)
        b = bands["P"][p]
        a4.plot(b["step"] * dt, 100.0 * b["running"] / max(b["n"], 1), color=f"C{i}", lw=1.3)
    a1.set_ylabel("P(k): formation error (m)")
    a2.set_ylabel("Q(k): shortest distance (m)")
    a2.axhline(2.0, color="r", lw=0.8, ls="--")
    a3.set_ylabel("mean theta")
    a4.set_ylabel("episodes\nrunning (%)")
    a4.set_ylim(-3, 103)
    a4.set_xlabel("time (s)")
    a1.legend(fontsize=8)
    n = len(result.seeds)
    fig.suptitle(f"{heading}\nmedian (line) and interquartile range (band) over the {n} episodes of each policy;\n"
                 "an episode that has ended holds its last value (bottom: the share still running)", fontsize=9)
    fig.tight_layout()
    _save(fig, paths["traces_plot"], paths["traces_pdf"])
    plt.close(fig)
    return paths
