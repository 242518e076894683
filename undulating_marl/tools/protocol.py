"""The evaluation protocol's records, in marl-eval's JSON layout (Gorsane et al., NeurIPS 2022).

A training run is evaluated at fixed intervals on its task's held-out ``test`` fields with
a fixed number of episodes (:func:`eval_fields`), in both policy modes (:data:`MODES`):
``stochastic`` (actions sampled from the policy) and ``deterministic`` (its mean action).
At the end, its best evaluated policy (:func:`best_step`: by the mean normalised score of
the :data:`HEADLINE` mode) is evaluated again with :data:`ABSOLUTE_FACTOR` times the
episodes: the **absolute metric**. ``baselines/train_fast.py --eval-every`` records a run
so, and ``baselines/benchmark.py`` merges the runs.

marl-eval's raw layout (its README, "Data Structure for Raw Experiment data")::

    {env: {task: {algorithm: {run: {"step_0": {"step_count": robot-steps, metric: [one value per episode], ...},
                                    ...,
                                    "step_k": {...},
                                    "absolute_metrics": {metric: [10 x the episodes]}}}}}}

with ``env`` :data:`ENV`, ``task`` the task's id (``gather-v1``), ``algorithm`` e.g.
``MAPPO``, ``run`` ``seed_<seed>`` (as marl-eval's ``JsonLogger`` names it), the steps in
order and ``absolute_metrics`` last. The metrics of a step are ``<quantity>_<mode>`` for
the quantities :data:`QUANTITIES`: ``success`` (0 or 1), ``score`` (the task's normalised
score, :func:`undulating_marl.envs.tasks.task_score`; left out where the task has no
references) and ``return`` (the episode return per controlled robot). The score is
normalised already, so marl-eval needs no ``metrics_to_normalize``.

marl-eval aggregates only a rectangle: the same algorithms, runs and number of
evaluation steps on every task of an environment. :func:`check_layout` refuses anything
else, naming what differs; :func:`score_matrix` and :func:`curves` read the (runs, tasks)
matrices of :mod:`undulating_marl.tools.aggregates` and the learning curves out of it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["ENV", "MODES", "HEADLINE", "QUANTITIES", "ABSOLUTE", "ABSOLUTE_FACTOR", "metric_name", "eval_fields",
           "step_entry", "absolute_entry", "best_step", "run_layout", "merge", "check_layout", "runs_of",
           "score_matrix", "curves"]

#: marl-eval's environment name for every task of the suite.
ENV = "undulating_marl"
#: The policy modes evaluated: actions sampled from the policy, and its mean action.
MODES = ("stochastic", "deterministic")
#: The mode that picks a run's best policy and heads the tables, unless a task's card says otherwise.
HEADLINE = "stochastic"
#: What each evaluation episode records.
QUANTITIES = ("success", "score", "return")
#: marl-eval's key of the absolute metric, last in every run.
ABSOLUTE = "absolute_metrics"
#: The absolute metric's episodes, as a multiple of an interval evaluation's.
ABSOLUTE_FACTOR = 10


def metric_name(quantity: str, mode: str) -> str:
    """The key of ``quantity`` in ``mode`` in a step's metrics: ``score_stochastic``."""
    if quantity not in QUANTITIES or mode not in MODES:
        raise ValueError(f"no metric {quantity!r} in mode {mode!r}: quantities {QUANTITIES}, modes {MODES}")
    return f"{quantity}_{mode}"


def eval_fields(task: str, episodes: int) -> np.ndarray:
    """The ``test`` fields of ``episodes`` evaluation episodes of suite task ``task``, one
    episode per entry: up to the size of the task's pool, that many spread evenly over
    its difficulty range (:func:`~undulating_marl.envs.tasks.task_fields`; 40 gives the
    benchmark tables' fields); beyond it, every field of the pool in turn, each as often
    as the others or once more (their episodes differ by their start poses)."""
    from undulating_marl.envs.tasks import ALL_TASKS, task_fields, task_name

    if isinstance(episodes, bool) or not isinstance(episodes, int | np.integer) or episodes < 1:
        raise ValueError(f"evaluation episodes must be an integer >= 1, got {episodes!r}")
    if ALL_TASKS[task_name(task)].terrain == "paper":
        raise ValueError(f"task {task!r} is a paper task: it has no held-out test fields to evaluate on; "
                         "give a suite task")
    pool = np.asarray(task_fields(task, "test"))
    if episodes <= len(pool):
        return np.asarray(task_fields(task, "test", int(episodes)))
    return pool[(np.arange(episodes) * len(pool)) // episodes]


def _metrics(cells: Mapping[str, Mapping[str, Any]]) -> dict[str, list[float]]:
    """``{<quantity>_<mode>: [per episode]}`` from one evaluation's results per mode (each
    with ``success``, ``score`` and ``return`` per episode, as ``benchmark.run_cell``
    returns them); a score with a missing value (no references) is left out."""
    out: dict[str, list[float]] = {}
    for mode, cell in cells.items():
        for q in QUANTITIES:
            values = list(cell[q])
            if q == "score" and any(v is None for v in values):
                continue
            out[metric_name(q, mode)] = [float(v) for v in values]
    return out


def step_entry(step_count: int, cells: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """One evaluation step of a run: ``{"step_count": robot-steps trained, metrics...}``."""
    return {"step_count": int(step_count), **_metrics(cells)}


def absolute_entry(cells: Mapping[str, Mapping[str, Any]]) -> dict[str, list[float]]:
    """The run's ``absolute_metrics``: the best policy's metrics over the 10x episodes."""
    return _metrics(cells)


def best_step(steps: Sequence[Mapping[str, Any]], mode: str = HEADLINE) -> int:
    """The index of a run's best evaluation step: the highest mean normalised score in
    ``mode`` (the mean success where a step has no score), the earliest of equals."""
    if not steps:
        raise ValueError("best_step: the run has no evaluation step")
    key = metric_name("score", mode)
    if not all(key in s for s in steps):
        key = metric_name("success", mode)
    means = [float(np.mean(s[key])) for s in steps]
    return int(np.argmax(means))


def run_layout(task_id: str, algo: str, seed: int, steps: Sequence[Mapping[str, Any]],
               absolute: Mapping[str, Any] | None) -> dict[str, Any]:
    """One run in marl-eval's layout, ``{ENV: {task_id: {algo: {"seed_<seed>": {"step_0",
    ..., "absolute_metrics"}}}}}``; a run still training has no ``absolute_metrics`` yet."""
    record: dict[str, Any] = {f"step_{k}": dict(s) for k, s in enumerate(steps)}
    if absolute is not None:
        record[ABSOLUTE] = dict(absolute)
    return {ENV: {task_id: {algo: {f"seed_{seed}": record}}}}


def merge(layouts: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """One marl-eval file from per-run ones (as marl-eval's ``concatenate_files``);
    ``ValueError`` where two hold the same run."""
    out: dict[str, Any] = {}
    for data in layouts:
        for env, tasks in data.items():
            for task, algos in tasks.items():
                for algo, runs in algos.items():
                    into = out.setdefault(env, {}).setdefault(task, {}).setdefault(algo, {})
                    for run, record in runs.items():
                        if run in into:
                            raise ValueError(f"merge: run {env}/{task}/{algo}/{run} is given twice")
                        into[run] = record
    return out


def _steps_of(record: Mapping[str, Any], where: str) -> list[str]:
    keys = list(record)
    if not keys or keys[-1] != ABSOLUTE:
        raise ValueError(f"{where}: no {ABSOLUTE!r} last (a run still training, or not this layout)")
    steps = keys[:-1]
    if steps != [f"step_{k}" for k in range(len(steps))]:
        raise ValueError(f"{where}: the steps must be step_0 ... step_{len(steps) - 1} in order, got {steps}")
    counts = [record[s]["step_count"] for s in steps]
    if counts != sorted(counts) or len(set(counts)) != len(counts):
        raise ValueError(f"{where}: step counts must rise from step to step, got {counts}")
    return steps


def check_layout(data: Mapping[str, Any]) -> None:
    """``ValueError`` naming the first difference that stops marl-eval from aggregating
    ``data``: within an environment, every task must have the same algorithms, every
    algorithm the same number of runs, every run the same number of evaluation steps
    and the same metrics, with its absolute metrics last."""
    for env, tasks in data.items():
        shape: tuple[Any, ...] | None = None
        for task, algos in tasks.items():
            for algo, runs in algos.items():
                for run, record in runs.items():
                    where = f"{env}/{task}/{algo}/{run}"
                    steps = _steps_of(record, where)
                    metrics = sorted(k for k in record[steps[0]] if k != "step_count") if steps else []
                    this = (sorted(algos), len(runs), len(steps), metrics, sorted(record[ABSOLUTE]))
                    if shape is None:
                        shape, first = this, where
                    elif this != shape:
                        names = ("algorithms", "runs", "evaluation steps", "metrics", "absolute metrics")
                        what = next(n for n, a, b in zip(names, this, shape, strict=True) if a != b)
                        raise ValueError(f"marl-eval needs the same {what} everywhere in {env!r}: {where} has "
                                         f"{this[names.index(what)]}, {first} has {shape[names.index(what)]}")


def runs_of(data: Mapping[str, Any], task_id: str, algo: str, env: str = ENV) -> dict[str, Any]:
    """The runs of ``algo`` on ``task_id``, by run name in seed order (``ValueError`` if none)."""
    try:
        runs = data[env][task_id][algo]
    except KeyError:
        raise ValueError(f"no runs of {algo!r} on {task_id!r} in {env!r}") from None

    def order(name: str) -> tuple[int, Any]:
        tail = name.rsplit("_", 1)[-1]
        return (0, int(tail)) if tail.isdigit() else (1, name)

    return {name: runs[name] for name in sorted(runs, key=order)}


def score_matrix(data: Mapping[str, Any], algo: str, task_ids: Sequence[str], metric: str,
                 env: str = ENV) -> np.ndarray:
    """rliable's (runs, tasks) matrix of ``algo``: per run and task, the mean over episodes
    of ``metric`` in the run's absolute metrics; ``ValueError`` where the tasks' numbers
    of runs differ or a run lacks the metric."""
    cols = []
    for task in task_ids:
        runs = runs_of(data, task, algo, env)
        col = []
        for name, record in runs.items():
            if metric not in record.get(ABSOLUTE, {}):
                raise ValueError(f"{env}/{task}/{algo}/{name} has no absolute metric {metric!r}")
            col.append(float(np.mean(record[ABSOLUTE][metric])))
        cols.append(col)
    if len({len(c) for c in cols}) > 1:
        raise ValueError(f"{algo}: the tasks {list(task_ids)} have different numbers of runs {[len(c) for c in cols]}")
    return np.array(cols).T


def curves(data: Mapping[str, Any], task_id: str, algo: str, metric: str, env: str = ENV) -> list[dict[str, np.ndarray]]:
    """Per run of ``algo`` on ``task_id``, ``{"robot_steps", metric}``: the step counts of
    its evaluation steps and the mean over episodes of ``metric`` at each (the curves of
    :mod:`undulating_marl.tools.curves`)."""
    out = []
    for record in runs_of(data, task_id, algo, env).values():
        steps = [record[k] for k in record if k != ABSOLUTE]
        out.append({"robot_steps": np.array([s["step_count"] for s in steps], dtype=np.float64),
                    metric: np.array([np.mean(s[metric]) if metric in s else np.nan for s in steps])})
    return out
