"""Learning curves of training runs, on the same axes for every algorithm.

Both training scripts write ``learning_curve.csv`` in their run folder, one row per
rollout or batch, and both rows carry the same three quantities:

* robot-steps trained so far (``timesteps`` in ``train_ppo.py``, ``robot_steps`` in
  ``train_mappo_torchrl.py``; frames times the agents where a run predates that column);
* the mean episode return per robot of the episodes that ended (``mean_return`` /
  ``episode_return``: SB3's per-slot return, and the same sum per robot in MAPPO);
* their success rate (``success_rate``: the task completed).

:func:`read_curve` reads either file into those three, :func:`curve_band` gives the
median and a band over runs on a common grid (lowest to highest run, or the
interquartile range), and :func:`plot_curves` draws them per task, every algorithm on
the same axes, as PNG and PDF: by default success and return from the training logs;
``baselines/benchmark.py`` also draws the protocol's evaluation curves (success and
normalised score on the test fields, :func:`undulating_marl.tools.protocol.curves`).
``train_ppo.py`` uses them too. :func:`plot_profiles` draws rliable's performance
profiles (:func:`undulating_marl.tools.aggregates.performance_profile`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["QUANTITIES", "BANDS", "read_curve", "curve_band", "plot_curves", "plot_profiles"]

#: What a curve holds, with its axis label.
QUANTITIES = {"success_rate": "success rate", "episode_return": "episode return per robot"}
#: The bands of :func:`curve_band`, with what they span.
BANDS = {"range": "lowest to highest run", "iqr": "interquartile range over runs"}


def read_curve(path: str | os.PathLike, agents: int | None = None) -> dict[str, np.ndarray] | None:
    """``{"robot_steps", "episode_return", "success_rate"}`` (arrays; NaN where a row has
    no value, e.g. no episode ended in it) from a run's ``learning_curve.csv`` of either
    training script; ``agents`` converts an old MAPPO file's frames to robot-steps. None
    for a file with fewer than two rows."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    if data.size < 2:
        return None
    data = np.atleast_1d(data)
    names = data.dtype.names or ()

    def col(*options: str) -> np.ndarray:
        for o in options:
            if o in names:
                return np.asarray(data[o], dtype=np.float64)
        return np.full(len(data), np.nan)

    if "timesteps" in names or "robot_steps" in names:
        steps = col("robot_steps", "timesteps")
    elif "frames" in names and agents:
        steps = np.asarray(data["frames"], dtype=np.float64) * agents
    else:
        raise ValueError(f"{os.fspath(path)!r}: no robot-step column (timesteps, robot_steps, or frames with agents)")
    return {"robot_steps": steps, "episode_return": col("episode_return", "mean_return"),
            "success_rate": col("success_rate")}


def curve_band(curves: Sequence[Mapping[str, np.ndarray]], key: str, points: int = 100,
               band: str = "range") -> dict[str, np.ndarray]:
    """Median and band (``low``, ``high``) of quantity ``key`` over ``curves`` (runs), step
    by step: on the runs' own robot-steps where every run has the same ones (the
    protocol's evaluation steps), else on ``points`` robot-steps up to where the shortest
    run ends, each run interpolated; rows without a value are left out of each run.
    ``band`` is ``"range"`` (lowest to highest run) or ``"iqr"`` (25th to 75th
    percentile). Empty arrays when no run has the quantity."""
    if band not in BANDS:
        raise ValueError(f"curve_band: band must be one of {sorted(BANDS)}, got {band!r}")
    usable = []
    for c in curves:
        ok = np.isfinite(c[key]) & np.isfinite(c["robot_steps"])
        if ok.sum() >= 2:
            usable.append((c["robot_steps"][ok], c[key][ok]))
    if not usable:
        empty = np.zeros(0)
        return {"x": empty, "median": empty, "low": empty, "high": empty, "runs": 0}
    if all(np.array_equal(x, usable[0][0]) for x, _ in usable):
        grid = usable[0][0]
        ys = np.array([y for _, y in usable])
    else:
        end = min(x[-1] for x, _ in usable)
        start = max(x[0] for x, _ in usable)
        grid = np.linspace(start, end, points) if end > start else np.array([end])
        ys = np.array([np.interp(grid, x, y) for x, y in usable])
    low, high = (ys.min(axis=0), ys.max(axis=0)) if band == "range" else np.percentile(ys, [25, 75], axis=0)
    return {"x": grid, "median": np.median(ys, axis=0), "low": low, "high": high, "runs": len(usable)}


def plot_curves(groups: Mapping[str, Mapping[str, Sequence[Mapping[str, np.ndarray]]]], path: str,
                title: str, quantities: Mapping[str, str] = QUANTITIES, band: str = "range",
                limits: Mapping[str, tuple[float, float]] | None = None) -> list[str]:
    """One column per group (a task), one row per quantity of ``quantities`` (key -> axis
    label; by default success rate and episode return per robot), every algorithm of a
    group on the same axes: the median over its runs and ``band`` (:func:`curve_band`).
    ``limits`` fixes a row's y-range (a ``success...`` row's is [0, 1] unless given). Writes ``path`` (PNG) and
    the same figure as PDF beside it; returns both paths ([] without matplotlib or
    curves)."""
    plt = _pyplot()
    groups = {g: algos for g, algos in groups.items() if any(algos.values())}
    if plt is None or not groups:
        return []
    fig, axes = plt.subplots(len(quantities), len(groups), figsize=(3.3 * len(groups) + 0.6, 2.8 * len(quantities)),
                             squeeze=False)
    for c, (group, algos) in enumerate(groups.items()):
        for r, (key, label) in enumerate(quantities.items()):
            ax = axes[r, c]
            for i, (algo, curves) in enumerate(algos.items()):
                b = curve_band(curves, key, band=band)
                if not b["runs"]:
                    continue
                color = f"C{i}"
                ax.plot(b["x"] / 1e6, b["median"], color=color, label=f"{algo} ({b['runs']} run{'s' * (b['runs'] != 1)})")
                if b["runs"] > 1:
                    ax.fill_between(b["x"] / 1e6, b["low"], b["high"], color=color, alpha=0.25, linewidth=0)
            lim = (limits or {}).get(key) or ((-0.03, 1.03) if key.startswith("success") else None)
            if lim:
                ax.set_ylim(*lim)
            if r == 0:
                ax.set_title(group, fontsize=9)
            ax.set_ylabel(label, fontsize=8)
            ax.set_xlabel("robot-steps (M)", fontsize=8)
            ax.tick_params(labelsize=7)
            if ax.lines:
                ax.legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    paths = _save(fig, path)
    plt.close(fig)
    return paths


def _pyplot():
    """matplotlib's pyplot on the Agg backend, or None without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def _save(fig, path: str) -> list[str]:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pdf = os.path.splitext(path)[0] + ".pdf"
    fig.savefig(pdf, metadata={"CreationDate": None})
    return [path, pdf]


def plot_profiles(profiles: Mapping[str, Mapping[str, np.ndarray]], path: str, title: str,
                  xlabel: str = "normalised score tau") -> list[str]:
    """Performance profiles on one axes: per label (an algorithm, or an algorithm and a
    policy mode; a label ending in ``deterministic`` is dashed), the fraction of runs x
    tasks above tau with its bootstrap band (``{"tau", "fraction", "low", "high"}``, as
    :func:`~undulating_marl.tools.aggregates.performance_profile` returns). Writes
    ``path`` (PNG) and a PDF beside it; returns both paths ([] without matplotlib or
    profiles)."""
    plt = _pyplot()
    if plt is None or not profiles:
        return []
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    colors: dict[str, str] = {}
    for label, prof in profiles.items():
        base = label.split()[0]
        color = colors.setdefault(base, f"C{len(colors)}")
        style = "--" if label.endswith("deterministic") else "-"
        ax.plot(prof["tau"], prof["fraction"], style, color=color, label=label)
        if np.isfinite(prof["low"]).all():
            ax.fill_between(prof["tau"], prof["low"], prof["high"], color=color, alpha=0.15, linewidth=0)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel("fraction of runs x tasks above tau", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title, fontsize=9)
    paths = _save(fig, path)
    plt.close(fig)
    return paths
