"""rliable's aggregates over training runs and tasks, in numpy (Agarwal et al., NeurIPS 2021).

The input of every function is a score matrix of one algorithm, shaped
``(runs, tasks)`` as rliable's ``score_dict`` values are: one number per training run
and task, e.g. the mean normalised score of a run's absolute-metric episodes
(:mod:`undulating_marl.tools.protocol`). Two algorithms compared must have the same
tasks, in the same order; their numbers of runs may differ.

* :func:`iqm_of` and :func:`mean_of`: the interquartile mean (25% trimmed from each end
  of all runs x tasks, ``scipy.stats.trim_mean``'s rule, which rliable uses) and the
  mean, of a matrix or of a stack of them (``(..., runs, tasks)``).
* :func:`interval`: a statistic with its percentile interval from the **stratified
  bootstrap**: each replicate resamples, within every task on its own, as many runs
  with replacement as the task has (rliable's ``StratifiedBootstrap``).
* :func:`aggregate`: IQM and mean of one algorithm, each with its interval.
* :func:`performance_profile`: the fraction of runs x tasks whose score is above each
  threshold tau, with bootstrap bands.
* :func:`probability_of_improvement`: P(X > Y), the chance that a run of X scores above
  a run of Y on the same task (Mann-Whitney's U over the pairs, a tie counting 1/2),
  per task and averaged over tasks for the suite; X's and Y's runs are resampled
  independently within each task.

With fewer than two runs of an algorithm on a task there is no spread to resample: the
intervals are NaN and the point estimates stand. Bad input (empty, not 2-D, NaN or
infinite values, different tasks) raises ``ValueError`` naming the problem. Every
interval is reproducible from its ``seed``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["Interval", "check_scores", "iqm_of", "mean_of", "stratified_resample", "interval", "aggregate",
           "performance_profile", "probability_of_improvement", "REPS"]

#: Bootstrap replicates by default (rliable's examples use 2,000-50,000).
REPS = 10_000


@dataclasses.dataclass(frozen=True)
class Interval:
    """A point estimate with its percentile-bootstrap interval (NaN bounds: no spread to resample)."""

    point: float
    low: float
    high: float

    def as_dict(self) -> dict[str, float | None]:
        """``{"point", "low", "high"}``, NaN as None (JSON has no NaN)."""
        return {k: (None if math.isnan(v) else v) for k, v in dataclasses.asdict(self).items()}


def check_scores(scores: Any, name: str = "scores") -> np.ndarray:
    """``scores`` as a float (runs, tasks) array; ``ValueError`` naming ``name`` when it is
    not a 2-D array of numbers, is empty, or holds a NaN or an infinite value."""
    try:
        a = np.asarray(scores, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a (runs, tasks) array of numbers: {exc}") from None
    if a.ndim != 2:
        raise ValueError(f"{name} must be a (runs, tasks) array, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} is empty (shape {a.shape}): need at least one run and one task")
    bad = np.argwhere(~np.isfinite(a))
    if len(bad):
        run, task = bad[0]
        raise ValueError(f"{name} holds {len(bad)} NaN or infinite value(s), the first at run {run}, task {task}: "
                         "leave a missing run out rather than filling it")
    return a


def _check_bootstrap(reps: int, confidence: float) -> None:
    if isinstance(reps, bool) or not isinstance(reps, int | np.integer) or reps < 1:
        raise ValueError(f"reps must be an integer >= 1, got {reps!r}")
    if not (isinstance(confidence, float | int) and 0.0 < confidence < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")


def mean_of(x: np.ndarray) -> np.ndarray:
    """The mean over runs and tasks of ``x`` (..., runs, tasks)."""
    return np.asarray(x).mean(axis=(-2, -1))


def iqm_of(x: np.ndarray) -> np.ndarray:
    """The interquartile mean over runs and tasks of ``x`` (..., runs, tasks): the mean of
    what is left after ``int(0.25 * n)`` of the n values are cut from each end (as
    ``scipy.stats.trim_mean(x, 0.25)``, rliable's IQM)."""
    x = np.asarray(x, dtype=np.float64)
    flat = np.sort(x.reshape(*x.shape[:-2], -1), axis=-1)
    cut = int(0.25 * flat.shape[-1])
    return flat[..., cut:flat.shape[-1] - cut].mean(axis=-1)


def stratified_resample(scores: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """``reps`` stratified-bootstrap replicates of ``scores`` (runs, tasks), shaped (reps,
    runs, tasks): for every task, its runs drawn with replacement, independently of the
    other tasks."""
    runs, tasks = scores.shape
    idx = rng.integers(0, runs, size=(reps, runs, tasks))
    return scores[idx, np.arange(tasks)]


def _percentiles(replicates: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    tail = 50.0 * (1.0 - confidence)
    lo, hi = np.percentile(replicates, [tail, 100.0 - tail], axis=0)
    return lo, hi


def interval(scores: Any, stat: Callable[[np.ndarray], Any] = iqm_of, reps: int = REPS, seed: int = 0,
             confidence: float = 0.95) -> Interval:
    """``stat`` of ``scores`` (runs, tasks) with its ``confidence`` percentile interval over
    ``reps`` stratified-bootstrap replicates. ``stat`` reduces the last two axes of a
    (..., runs, tasks) array (:func:`iqm_of`, :func:`mean_of`)."""
    a = check_scores(scores)
    _check_bootstrap(reps, confidence)
    point = float(stat(a))
    if a.shape[0] < 2:
        return Interval(point, math.nan, math.nan)
    lo, hi = _percentiles(stat(stratified_resample(a, reps, np.random.default_rng(seed))), confidence)
    return Interval(point, float(lo), float(hi))


def aggregate(scores: Any, reps: int = REPS, seed: int = 0, confidence: float = 0.95) -> dict[str, Interval]:
    """``{"iqm", "mean"}`` of ``scores`` (runs, tasks), each with its stratified-bootstrap interval."""
    return {"iqm": interval(scores, iqm_of, reps, seed, confidence),
            "mean": interval(scores, mean_of, reps, seed, confidence)}


def _fraction_above(x: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """(..., runs, tasks) -> (..., taus): the fraction of runs x tasks scoring above each tau."""
    return (x[..., None] > taus).mean(axis=(-3, -2))


def performance_profile(scores: Any, taus: Sequence[float], reps: int = REPS, seed: int = 0,
                        confidence: float = 0.95) -> dict[str, np.ndarray]:
    """rliable's run-score profile of ``scores`` (runs, tasks): at each threshold of
    ``taus``, the fraction of runs x tasks whose score is above it (strictly), with the
    ``confidence`` band of the stratified bootstrap (NaN with fewer than two runs).
    Returns ``{"tau", "fraction", "low", "high"}``, arrays over ``taus``."""
    a = check_scores(scores)
    _check_bootstrap(reps, confidence)
    t = np.asarray(taus, dtype=np.float64)
    if t.ndim != 1 or t.size == 0 or not np.isfinite(t).all():
        raise ValueError(f"taus must be a non-empty 1-D sequence of finite numbers, got {taus!r}")
    frac = _fraction_above(a, t)
    if a.shape[0] < 2:
        nan = np.full_like(frac, np.nan)
        return {"tau": t, "fraction": frac, "low": nan, "high": nan.copy()}
    lo, hi = _percentiles(_fraction_above(stratified_resample(a, reps, np.random.default_rng(seed)), t), confidence)
    return {"tau": t, "fraction": frac, "low": lo, "high": hi}


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(..., nx, tasks), (..., ny, tasks) -> (..., tasks): per task, the share of the pairs
    (a run of X, a run of Y) where X's score is above Y's, a tie counting one half."""
    xs, ys = x[..., :, None, :], y[..., None, :, :]
    return (xs > ys).mean(axis=(-3, -2)) + 0.5 * (xs == ys).mean(axis=(-3, -2))


def probability_of_improvement(x: Any, y: Any, reps: int = REPS, seed: int = 0,
                               confidence: float = 0.95) -> dict[str, Any]:
    """P(X > Y) of algorithm X's scores ``x`` (runs of X, tasks) over Y's ``y`` (runs of Y,
    the same tasks): ``{"per_task": [Interval per task], "suite": Interval}``, the suite's
    being the mean over tasks. Each bootstrap replicate resamples X's and Y's runs within
    every task, independently (rliable's ``StratifiedIndependentBootstrap``); the
    intervals are NaN where X or Y has fewer than two runs."""
    a, b = check_scores(x, "x"), check_scores(y, "y")
    _check_bootstrap(reps, confidence)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"x and y must score the same tasks: x has {a.shape[1]} task(s), y has {b.shape[1]}")
    per = _improvement(a, b)
    if min(a.shape[0], b.shape[0]) < 2:
        return {"per_task": [Interval(float(p), math.nan, math.nan) for p in per],
                "suite": Interval(float(per.mean()), math.nan, math.nan)}
    rng = np.random.default_rng(seed)
    boot = _improvement(stratified_resample(a, reps, rng), stratified_resample(b, reps, rng))  # (reps, tasks)
    lo, hi = _percentiles(boot, confidence)
    slo, shi = _percentiles(boot.mean(axis=-1), confidence)
    return {"per_task": [Interval(float(p), float(lo_), float(hi_)) for p, lo_, hi_ in zip(per, lo, hi, strict=True)],
            "suite": Interval(float(per.mean()), float(slo), float(shi))}
