"""Reproduce the paper's Section 4 experiment ("Optimized Formation Control in Undulating
Fields"): 10 robots, the paper's formation, sampling interval 1.2 s, the default
undulating field, random start poses; gathering with and without tilt stabilisation,
then path following along 8 waypoints on a 40 m circle.

    python baselines/reproduce_paper.py --out out/paper          # ~10 min on 2 cores (--no-comparison: ~40 s)
    undulating-marl reproduce --seeds 20 --out out/paper20

Writes to ``--out``:

* ``fig3_gathering_PQ.png``: P(k) and Q(k) while gathering, with and without tilt
  stabilisation (the paper's Figure 3);
* ``fig4_paths_tilt.png`` / ``fig5_paths_no_tilt.png``: the gathering paths over the
  shaded relief with contours (Figures 4 and 5);
* ``fig6_path_following.png``: the paths while following the circle, with formation
  snapshots (Figure 6);
* ``fig7_path_following_PQ.png``: P(k) and Q(k) while following the path, new waypoints
  marked (Figure 7);
* ``fig_allocation.png``: gathering paths under fixed, pairwise-swap and optimal
  allocation, with their path crossings;
* ``results.md`` / ``results.json``: the tables over the seeds (mean and 95% t-interval):
  each controller variant (the paper's with and without tilt stabilisation, and our
  ``lookahead``, ``lookahead_pf``, ``safe_lookahead`` and ``safe``), and each allocation
  kind with the paper's controller;
* ``scripted.md`` / ``scripted.json`` (skipped with ``--no-comparison``): every variant on
  four terrains (:data:`COMPARISON_TERRAINS`), on the script's own seeds and on held-out
  seeds (``--heldout``, default the first 20 of ``heldout``: never tuned on), with the
  paired difference ``safe - other`` of each measure and its 95% t-interval.

Every robot runs the named controller (``controlled="all"``), so a variant's leader
law applies to the leader too. The seeds (20000...) are disjoint from the evaluation's
and the training's.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numpy as np

from undulating_marl.envs.tasks import task_settings
from undulating_marl.tools.measures import mean_ci, run_episode
from undulating_marl.tools.report import check_out_dir, format_stat
from undulating_marl.tools.seeds import PAPER_SEEDS, SEED_SETS, parse_seeds

SEEDS = PAPER_SEEDS
#: Every file the script writes into --out (refused if any exists, unless --overwrite).
OUTPUTS = ("results.md", "results.json", "fig3_gathering_PQ.png", "fig4_paths_tilt.png", "fig5_paths_no_tilt.png",
           "fig6_path_following.png", "fig7_path_following_PQ.png", "fig_allocation.png", "scripted.md",
           "scripted.json")
VARIANTS = ("paper_no_tilt", "paper", "lookahead", "lookahead_pf", "safe_lookahead", "safe")
#: The four terrains of the scripted-baseline comparison (``scripted.md``): the paper's
#: default hills, a drivable procedural field, and two crops of the real DEM (the
#: ``real`` split's fields 10 and 40, scaled to the robot). Fixed before any result.
COMPARISON_TERRAINS = ("hills", "procedural", "dem_10", "dem_40")
#: Measures of the comparison: key, label, format, and whether lower is better.
COMPARISON_ROWS = (("success", "mission completed", "{:.2f}", False),
                   ("no_collision", "episodes without a collision step", "{:.2f}", False),
                   ("collision_steps", "collision steps", "{:.1f}", True),
                   ("time_to_formation_s", "time to formation (s)", "{:.0f}", True),
                   ("mission_time_s", "mission time (s)", "{:.0f}", True),
                   ("gathering_mean_theta", "mean theta, gathering", "{:.4f}", True),
                   ("mean_theta", "mean theta, mission", "{:.4f}", True),
                   ("max_theta", "max theta", "{:.3f}", True),
                   ("topples", "topples", "{:.2f}", True))
ALLOCATIONS = ("fixed", "swap", "optimal")
PAPER_MINUTES = {"paper": 188.0, "paper_no_tilt": 111.0}  # the paper's whole-operation times


def experiment_settings(allocation: str = "swap", **overrides: Any) -> dict[str, Any]:
    return task_settings("paper_mission", controlled="all", allocation=allocation, **overrides)


def _segments_cross(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Proper intersections between every segment a (K, 2) and every segment b (L, 2)."""
    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    A0, A1 = a0[:, None], a1[:, None]
    B0, B1 = b0[None], b1[None]
    d1 = orient(A0, A1, B0)
    d2 = orient(A0, A1, B1)
    d3 = orient(B0, B1, A0)
    d4 = orient(B0, B1, A1)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def comparison_settings(terrain: str) -> dict[str, Any]:
    """The experiment's settings on one of :data:`COMPARISON_TERRAINS`."""
    if terrain == "hills":
        return experiment_settings()
    if terrain == "procedural":
        return experiment_settings(terrain="procedural", terrain_params={"seed": 4242, "steepness": 12.0})
    if terrain.startswith("dem_"):
        from undulating_marl.core.splits import split_bank
        from undulating_marl.core.terrain import HeightmapTerrain

        bank = split_bank("real")
        k = int(terrain[4:])
        return experiment_settings(terrain=HeightmapTerrain(heights=bank.heights[k], cell_size=bank.cell_size,
                                                            origin=bank.origin))
    raise ValueError(f"unknown comparison terrain {terrain!r}; known: {COMPARISON_TERRAINS}")


def _measures(ep: dict[str, Any]) -> dict[str, Any]:
    g = gathering_steps(ep)
    th = np.asarray(ep["trace"]["theta"][:g])
    out = {r[0]: ep.get(r[0]) for r in COMPARISON_ROWS}
    out["gathering_mean_theta"] = float(np.nanmean(th)) if len(th) and np.isfinite(th).any() else None
    out["no_collision"] = float(ep["collision_steps"] == 0)
    out["success"] = float(ep["success"])
    out["seed"] = ep["seed"]
    return out


def run_comparison(seed_sets: dict[str, tuple[int, ...]], terrains: tuple[str, ...] = COMPARISON_TERRAINS,
                   progress: bool = True) -> dict[str, dict[str, dict[str, list[dict[str, Any]]]]]:
    """Every variant on every terrain and seed set: set -> terrain -> variant -> measures per seed."""
    out: dict[str, dict[str, dict[str, list[dict[str, Any]]]]] = {}
    total = sum(len(v) for v in seed_sets.values()) * len(terrains) * len(VARIANTS)
    done, t0 = 0, time.perf_counter()
    for set_name, seeds in seed_sets.items():
        for terrain in terrains:
            settings = comparison_settings(terrain)
            for v in VARIANTS:
                rows = []
                for s in seeds:
                    rows.append(_measures(run_episode(settings, v, s)))
                    done += 1
                    if progress:
                        print(f"\r[{'#' * int(30 * done / total):30s}] {done}/{total} {set_name} {terrain} {v} "
                              f"{time.perf_counter() - t0:5.0f} s", end="", flush=True)
                out.setdefault(set_name, {}).setdefault(terrain, {})[v] = rows
    if progress:
        print()
    return out


def paired(a: list[dict[str, Any]], b: list[dict[str, Any]], key: str) -> dict[str, float | int]:
    """Mean and 95% t-interval of the per-seed difference a - b of ``key`` (seeds where both have it)."""
    diffs = [x[key] - y[key] for x, y in zip(a, b, strict=True)
             if x[key] is not None and y[key] is not None and np.isfinite(x[key]) and np.isfinite(y[key])]
    return mean_ci(diffs)


def comparison_tables(runs: dict[str, dict[str, dict[str, list[dict[str, Any]]]]]) -> tuple[str, dict[str, Any]]:
    """``scripted.md``: per seed set and terrain, ``safe`` and every variant, then the
    paired difference ``safe - other`` of each measure with its 95% t-interval; a
    difference whose interval excludes 0 is marked better or worse."""
    others = [v for v in VARIANTS if v != "safe"]
    md = ["# Scripted baselines: `safe` against the paper's controller and the other variants", "",
          "Every robot runs the variant (`controlled=\"all\"`), the paper's mission (gather, then 8 waypoints, at "
          "most 1500 steps). Mean ± 95% t-interval over seeds; then `safe - other`, paired by seed, with its "
          "95% t-interval: **better** / *worse* where the interval excludes 0 (- where neither). The "
          "`heldout` seeds (900000...) are never tuned on: `safe`'s parameters were set on the `paper` seeds "
          "(20000...) of these four terrains, and its margin floor and fallbacks on the task suite's train fields.", ""]
    summary: dict[str, Any] = {}
    for set_name, by_terrain in runs.items():
        for terrain, by_variant in by_terrain.items():
            n = len(next(iter(by_variant.values())))
            seeds = [r["seed"] for r in next(iter(by_variant.values()))]
            md += [f"## {terrain}, {set_name} seeds ({n}: {seeds[0]}..{seeds[-1]})", "",
                   "| measure | " + " | ".join(VARIANTS) + " | " + " | ".join(f"safe - {o}" for o in others) + " |",
                   "|---|" + "---:|" * (len(VARIANTS) + len(others))]
            cell: dict[str, Any] = {}
            for key, label, fmt, lower in COMPARISON_ROWS:
                vals = {v: mean_ci([r[key] for r in by_variant[v]]) for v in VARIANTS}
                diffs = {o: paired(by_variant["safe"], by_variant[o], key) for o in others}
                cell[key] = {"values": vals, "safe_minus": diffs}
                texts = []
                for o in others:
                    d = diffs[o]
                    t = "-" if d["n"] == 0 else fmt.replace(":.", ":+.").format(d["mean"]) + (
                        "" if not np.isfinite(d["ci95"]) else " ± " + fmt.format(d["ci95"])) + (
                        f" (n={d['n']})" if d["n"] < n else "")
                    if d["n"] > 1 and np.isfinite(d["ci95"]) and abs(d["mean"]) > d["ci95"]:
                        good = (d["mean"] < 0) == lower
                        t = f"**{t}** better" if good else f"*{t}* worse"
                    texts.append(t)
                md.append(f"| {label} | " + " | ".join(format_stat(vals[v], fmt, n) for v in VARIANTS) + " | "
                          + " | ".join(texts) + " |")
            md.append("")
            summary.setdefault(set_name, {})[terrain] = cell
    return "\n".join(md) + "\n", summary


def path_crossings(positions: np.ndarray, steps: int) -> int:
    """How often two robots' paths cross over the first ``steps`` steps (each
    intersection of a segment of one robot's path with one of another's counts once)."""
    p = positions[: steps + 1]
    n = p.shape[1]
    total = 0
    for i in range(n):
        for j in range(i + 1, n):
            total += int(_segments_cross(p[:-1, i], p[1:, i], p[:-1, j], p[1:, j]).sum())
    return total


def gathering_steps(ep: dict[str, Any]) -> int:
    ph = ep["trace"]["phase"]
    return next((k + 1 for k, v in enumerate(ph) if v != 0), len(ph))


def run(seeds: tuple[int, ...], progress: bool = True) -> dict[str, Any]:
    jobs = [("variant", v, "swap") for v in VARIANTS] + [("allocation", "paper", a) for a in ALLOCATIONS]
    episodes: dict[str, list[dict[str, Any]]] = {}
    t0 = time.perf_counter()
    total, done = len(jobs) * len(seeds), 0
    for kind, policy, alloc in jobs:
        key = f"{kind}:{policy}:{alloc}"
        if kind == "allocation" and alloc == "swap" and f"variant:{policy}:swap" in episodes:
            episodes[key] = episodes[f"variant:{policy}:swap"]  # the same runs
            done += len(seeds)
            continue
        episodes[key] = []
        for s in seeds:
            ep = run_episode(experiment_settings(alloc), policy, s, keep_positions=True)
            g = gathering_steps(ep)
            th = np.asarray(ep["trace"]["theta"][:g])
            ep["gathering_mean_theta"] = float(np.nanmean(th)) if len(th) else None
            ep["gathering_max_theta"] = None  # per-robot max is in max_theta (whole episode)
            ep["path_crossings"] = float(path_crossings(ep["positions"], g))
            ep["gathering_collision_steps"] = float(np.sum(np.asarray(ep["trace"]["Q"][:g]) < 2.0))
            episodes[key].append(ep)
            done += 1
            if progress:
                print(f"\r[{'#' * int(30 * done / total):30s}] {done}/{total} {key} seed {s} "
                      f"{time.perf_counter() - t0:5.0f} s", end="", flush=True)
    if progress:
        print()
    return episodes


ROWS = (("success", "mission completed", "{:.2f}"), ("time_to_formation_s", "time to formation (s)", "{:.0f}"),
        ("mission_time_s", "mission time (s)", "{:.0f}"), ("gathering_mean_theta", "mean theta, gathering", "{:.4f}"),
        ("mean_theta", "mean theta, mission", "{:.4f}"), ("max_theta", "max theta", "{:.3f}"),
        ("min_Q_m", "min Q (m)", "{:.2f}"), ("collision_steps", "collision steps", "{:.1f}"),
        ("path_crossings", "path crossings, gathering", "{:.1f}"),
        ("final_formation_error_m", "final formation error (m)", "{:.2f}"),
        ("cross_track_m", "leader cross-track (m)", "{:.2f}"))


def tables(episodes: dict[str, list[dict[str, Any]]], seeds: tuple[int, ...]) -> tuple[str, dict[str, Any]]:
    n = len(seeds)
    summary = {k: {r[0]: mean_ci([e[r[0]] for e in eps]) for r in ROWS} for k, eps in episodes.items()}
    md = ["# Reproduction of the paper's Section 4 experiment", "",
          f"{n} seeds ({seeds[0]}..{seeds[-1]}), 10 robots, the paper's formation, dt = 1.2 s, the default "
          "hills, gathering then 8 waypoints on a 40 m circle (at most 1500 steps). Mean ± 95% t-interval "
          "over seeds; (n=k): the measure exists in k episodes only.", "",
          "## Tilt stabilisation (pairwise-swap allocation)", "",
          "| measure | " + " | ".join(VARIANTS) + " |", "|---|" + "---:|" * len(VARIANTS)]
    for key, label, fmt in ROWS:
        md.append(f"| {label} | " + " | ".join(format_stat(summary[f'variant:{v}:swap'][key], fmt, n)
                                              for v in VARIANTS) + " |")
    md += ["", "## Allocation (the paper's controller, tilt stabilisation on)", "",
           "| measure | " + " | ".join(ALLOCATIONS) + " |", "|---|" + "---:|" * len(ALLOCATIONS)]
    for key, label, fmt in ROWS:
        if key in ("path_crossings", "collision_steps", "min_Q_m", "time_to_formation_s", "mission_time_s",
                   "success"):
            md.append(f"| {label} | " + " | ".join(format_stat(summary[f'allocation:paper:{a}'][key], fmt, n)
                                                  for a in ALLOCATIONS) + " |")
    t_tilt = summary["variant:paper:swap"]["time_to_formation_s"]["mean"]
    t_none = summary["variant:paper_no_tilt:swap"]["time_to_formation_s"]["mean"]
    md += ["", "## Against the paper", "",
           f"Gathering time with tilt stabilisation over without: {t_tilt / t_none:.2f}x here "
           f"({t_tilt:.0f} s against {t_none:.0f} s); the paper: "
           f"{PAPER_MINUTES['paper'] / PAPER_MINUTES['paper_no_tilt']:.2f}x (188 against 111 minutes, on "
           "its own field, which it does not specify)."]
    return "\n".join(md) + "\n", summary


# ---------------------------------------------------------------------- figures
def _relief(ax: Any, terrain: Any) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.colors import LightSource

    b = terrain.bounds
    xs, ys, z = terrain.sample_grid(200, 200)
    shade = LightSource(azdeg=315, altdeg=45).shade(z, cmap=plt.cm.gist_earth, vert_exag=3, blend_mode="soft")
    ax.imshow(shade, origin="lower", extent=(b.xmin, b.xmax, b.ymin, b.ymax))
    ax.contour(xs, ys, z, levels=10, colors="k", linewidths=0.3, alpha=0.35)


def _paths(ax: Any, pos: np.ndarray, upto: int, title: str) -> None:
    p = pos[: upto + 1]
    for i in range(p.shape[1]):
        ax.plot(p[:, i, 0], p[:, i, 1], "-", lw=0.9, color=f"C{i % 10}")
        ax.plot(p[0, i, 0], p[0, i, 1], "o", ms=3, color=f"C{i % 10}")
        ax.plot(p[-1, i, 0], p[-1, i, 1], "s", ms=3, mec="k", color=f"C{i % 10}")
    ax.set_title(title, fontsize=9)
    lo, hi = p.reshape(-1, 2).min(0) - 8, p.reshape(-1, 2).max(0) + 8
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")


def _formation_snapshots(ax: Any, pos: np.ndarray, start: int, end: int, waypoints: np.ndarray, dt: float,
                         instants: int = 5, trail: int = 15) -> None:
    """The paper's Figure 6 style: the formation as a connected shape at a few instants
    (the leader joined to each follower, the followers' outline around it), the leader's
    path, and each robot's short trail before each instant."""
    import matplotlib.pyplot as plt

    ax.plot(np.r_[waypoints[:, 0], waypoints[:1, 0]], np.r_[waypoints[:, 1], waypoints[:1, 1]], "w--", lw=0.8)
    ax.plot(waypoints[:, 0], waypoints[:, 1], "wx", ms=7, mew=1.5)
    ax.plot(pos[start:end + 1, 0, 0], pos[start:end + 1, 0, 1], "-", color="w", lw=1.6, alpha=0.9)
    colours = plt.cm.plasma(np.linspace(0.05, 0.85, instants))
    for c, k in zip(colours, np.linspace(start, end, instants).astype(int), strict=True):
        p = pos[k]
        lead, fol = p[0], p[1:]
        centre = p.mean(axis=0)
        order = np.argsort(np.arctan2(fol[:, 1] - centre[1], fol[:, 0] - centre[0]))
        ring = fol[order]
        ax.fill(ring[:, 0], ring[:, 1], color=c, alpha=0.25, lw=0)
        ax.plot(np.r_[ring[:, 0], ring[:1, 0]], np.r_[ring[:, 1], ring[:1, 1]], "-", color=c, lw=1.2)
        for f in fol:
            ax.plot([lead[0], f[0]], [lead[1], f[1]], "-", color=c, lw=0.5, alpha=0.8)
        lo = max(start, k - trail)
        for i in range(p.shape[0]):
            ax.plot(pos[lo:k + 1, i, 0], pos[lo:k + 1, i, 1], "-", color=c, lw=0.8, alpha=0.9)
        ax.scatter(fol[:, 0], fol[:, 1], s=16, color=c, edgecolors="k", linewidths=0.4, zorder=3)
        ax.plot(lead[0], lead[1], "*", color="r", mec="k", mew=0.5, ms=12, zorder=4)
        ax.annotate(f"{k * dt:.0f} s", lead, xytext=(6, 6), textcoords="offset points", fontsize=7, color="w",
                    weight="bold")
    seg = pos[start:end + 1].reshape(-1, 2)
    lo, hi = seg.min(0) - 12, seg.max(0) + 12
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")


def figures(episodes: dict[str, list[dict[str, Any]]], out: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import undulating_marl as um

    terrain = um.parallel_env(**experiment_settings()).world.terrain
    paths = []
    tilt, none = episodes["variant:paper:swap"][0], episodes["variant:paper_no_tilt:swap"][0]
    dt = 1.2

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for ep, label, c in ((tilt, "with tilt stabilisation", "C0"), (none, "without", "C1")):
        g = gathering_steps(ep)
        t = np.arange(1, g + 1) * dt
        a1.plot(t, ep["trace"]["P"][:g], color=c, label=label)
        a2.plot(t, ep["trace"]["Q"][:g], color=c)
    a2.axhline(2.0, color="r", ls="--", lw=0.8, label="collision distance (2 body radii)")
    a1.set_ylabel("P(k): formation error (m)")
    a2.set_ylabel("Q(k): shortest distance (m)")
    a2.set_xlabel("time (s)")
    a1.legend(fontsize=8)
    a2.legend(fontsize=8)
    a1.set_title(f"Gathering, seed {tilt['seed']} (cf. the paper's Figure 3)", fontsize=9)
    fig.tight_layout()
    paths.append(os.path.join(out, "fig3_gathering_PQ.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    for ep, name, label in ((tilt, "fig4_paths_tilt.png", "with tilt stabilisation (cf. Figure 4)"),
                            (none, "fig5_paths_no_tilt.png", "without tilt stabilisation (cf. Figure 5)")):
        fig, ax = plt.subplots(figsize=(6.5, 6.5))
        _relief(ax, terrain)
        g = gathering_steps(ep)
        _paths(ax, ep["positions"], g, f"Gathering paths {label}; seed {ep['seed']}, "
                                       f"{g * dt:.0f} s, mean theta {ep['gathering_mean_theta']:.3f}")
        fig.tight_layout()
        paths.append(os.path.join(out, name))
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)

    ep = tilt
    g = gathering_steps(ep)
    end = ep["steps"]
    fig, ax = plt.subplots(figsize=(7, 7))
    _relief(ax, terrain)
    wp = experiment_settings().get("waypoints")
    wp = np.asarray(wp) if wp is not None else um.parallel_env(**experiment_settings()).world.task_cfg.waypoints
    _formation_snapshots(ax, ep["positions"], g, end, wp, dt)
    ax.set_title(f"Path following, paper's controller, seed {ep['seed']} (cf. Figure 6)\nthe formation at five "
                 "instants (leader: red star), the leader's path (white), each robot's last 15 steps", fontsize=8)
    fig.tight_layout()
    paths.append(os.path.join(out, "fig6_path_following.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    t = np.arange(1, end + 1) * dt
    a1.plot(t[g:], ep["trace"]["P"][g:end], color="C0")
    a2.plot(t[g:], ep["trace"]["Q"][g:end], color="C0")
    wps = np.asarray(ep["trace"]["waypoint"])
    for k in np.flatnonzero(np.diff(wps) > 0) + 1:
        a1.axvline(t[k], color="grey", lw=0.6, ls=":")
    a2.axhline(2.0, color="r", ls="--", lw=0.8)
    a1.set_ylabel("P(k): formation error (m)")
    a2.set_ylabel("Q(k): shortest distance (m)")
    a2.set_xlabel("time (s); dotted: a new waypoint")
    a1.set_title(f"Path following, seed {ep['seed']} (cf. Figure 7)", fontsize=9)
    fig.tight_layout()
    paths.append(os.path.join(out, "fig7_path_following_PQ.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(15, 5.2))
    for ax, a in zip(axes, ALLOCATIONS, strict=True):
        ep = episodes[f"allocation:paper:{a}"][0]
        _relief(ax, terrain)
        g = gathering_steps(ep)
        _paths(ax, ep["positions"], g, f"{a}: {int(ep['path_crossings'])} path crossings, "
                                       f"{g * dt:.0f} s to formation")
    fig.tight_layout()
    paths.append(os.path.join(out, "fig_allocation.png"))
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="10",
                    help="a lone K: the first K seeds from 20000 on (default 10, the tables' size); or a set name ("
                         + ", ".join(SEED_SETS) + "), NAME:K, a range a-b or a comma-separated list "
                         "(see undulating_marl.tools.seeds)")
    ap.add_argument("--heldout", default="heldout:20",
                    help="the held-out seeds of the scripted comparison (scripted.md; never tuned on)")
    ap.add_argument("--comparison-seeds", default="10",
                    help="the own seeds of the scripted comparison (a lone K: the first K from 20000 on)")
    ap.add_argument("--no-comparison", action="store_true",
                    help="skip the scripted comparison over four terrains (scripted.md)")
    ap.add_argument("--out", default="out/paper", help="output folder")
    ap.add_argument("--overwrite", action="store_true", help="replace the script's files already in --out")
    args = ap.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds, SEEDS)
        heldout = parse_seeds(args.heldout, SEEDS)
        own = parse_seeds(args.comparison_seeds, SEEDS)
        if set(heldout) & set(own):
            raise ValueError("--heldout and --comparison-seeds share seeds")
        check_out_dir(args.out, [os.path.join(args.out, n) for n in OUTPUTS], args.overwrite)
    except ValueError as exc:
        print(f"reproduce_paper: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    episodes = run(seeds)
    md, summary = tables(episodes, seeds)
    with open(os.path.join(args.out, "results.md"), "w") as f:
        f.write(md)
    slim = {k: [{kk: vv for kk, vv in e.items() if kk not in ("positions", "headings", "trace")} for e in eps]
            for k, eps in episodes.items()}
    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump({"seeds": list(seeds), "summary": summary, "episodes": slim}, f, indent=1)
    try:
        written = figures(episodes, args.out)
    except ImportError as exc:
        written = []
        print(f"no figures: {exc} (pip install 'undulating_marl[render]')")
    print(md)
    if not args.no_comparison:
        runs = run_comparison({"paper": own, "heldout": heldout})
        cmd, csum = comparison_tables(runs)
        with open(os.path.join(args.out, "scripted.md"), "w") as f:
            f.write(cmd)
        with open(os.path.join(args.out, "scripted.json"), "w") as f:
            json.dump({"seed_sets": {"paper": list(own), "heldout": list(heldout)}, "summary": csum, "runs": runs},
                      f, indent=1)
        written += [os.path.join(args.out, n) for n in ("scripted.md", "scripted.json")]
        print(cmd)
    print("wrote", ", ".join([os.path.join(args.out, "results.md"), *written]))
    print(f"total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
