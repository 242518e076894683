"""The statistics of every report: one module for ``undulating-marl evaluate``,
``baselines/benchmark.py`` and the reproduction.

* :func:`mean_ci`: the mean over episodes with its 95% t-interval (measures such as a
  time or a tilt).
* :func:`wilson`: the 95% Wilson score interval of a proportion (success over episodes).
  Unlike a t-interval it stays inside [0, 1] and is not empty at 0 or 1 of n.
* :func:`bootstrap`: the 95% percentile-bootstrap interval of a statistic over
  independent training runs, stratified by task as rliable does; NaN with fewer than
  two runs, which cannot show spread.
* :func:`iqm`: rliable's interquartile mean.

rliable's aggregates over runs x tasks (IQM and mean with their intervals, performance
profiles, the probability of improvement) are in :mod:`undulating_marl.tools.aggregates`,
whose resampling and IQM these two use.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from undulating_marl.tools.aggregates import iqm_of, stratified_resample

__all__ = ["mean_ci", "wilson", "bootstrap", "iqm", "Z95"]

#: The z of two-sided 95% intervals (the normal's 97.5% quantile, to the usual 1.96).
Z95 = 1.96


def mean_ci(values: Sequence[float | None]) -> dict[str, float | int]:
    """Mean, 95% t-interval half-width, and count of the non-missing values (None and
    NaN are missing); the half-width is NaN for fewer than two values."""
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


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95% Wilson score interval (low, high) of a rate k / n; (NaN, NaN) for n = 0."""
    if isinstance(k, bool) or isinstance(n, bool) or not (0 <= k <= n):
        raise ValueError(f"wilson: need 0 <= k <= n, got k={k!r}, n={n!r}")
    if n == 0:
        return math.nan, math.nan
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def bootstrap(values: Any, stat: Callable[[np.ndarray], float] = np.mean, reps: int = 10_000,
              seed: int = 0) -> tuple[float, float]:
    """95% percentile-bootstrap interval of ``stat`` over independent runs: ``values``
    (runs,) or (tasks, runs), runs resampled within each task (stratified, as rliable
    does). (NaN, NaN) with fewer than two runs: one run has no spread to resample, and
    its "interval" would be the point itself."""
    v = np.atleast_2d(np.asarray(values, dtype=np.float64))
    if v.shape[1] < 2:
        return math.nan, math.nan
    replicates = stratified_resample(v.T, reps, np.random.default_rng(seed))  # (reps, runs, tasks)
    res = np.array([stat(r.T.ravel()) for r in replicates])
    return float(np.percentile(res, 2.5)), float(np.percentile(res, 97.5))


def iqm(x: Any) -> float:
    """Interquartile mean (rliable's IQM): the mean of the middle 50% of the values
    (:func:`undulating_marl.tools.aggregates.iqm_of`)."""
    return float(iqm_of(np.ravel(np.asarray(x, dtype=np.float64))[None, :]))
